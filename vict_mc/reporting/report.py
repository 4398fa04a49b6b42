"""``vict-mc report DIR [--out REPORT_DIR]``: a finished run turned into numbers and figures.

Reads the run's Parquet tables and writes a self-contained report: ``report.md`` and
``report.html`` (figures embedded, opens in a browser with no server), every figure as PNG
(300 dpi) and PDF, every table as CSV. Statistics come from :mod:`vict_mc.numerics.stats`, figures use
:mod:`vict_mc.reporting.style`. Contents: summary of every metric with quantile intervals; histograms
with a fitted density and the empirical CDF; exceedance of the study's ``[report] limits``
and exceedance curves; Monte-Carlo convergence; extreme-value fits with return levels;
sensitivity (Spearman, PRCC, Sobol for a ``saltelli`` design); metrics against swept inputs.

Failed, warned and missing values
---------------------------------
An instance's ``status`` is ``ok``, ``warning: ...`` (it ran, but its result is not to be
trusted) or anything else (``invalid: key: why``, ``diverged at t = ...``: it *failed*). Only
``ok`` instances enter an estimate: a warned instance is left out exactly like a failed one, but
counted separately, so every table shows ``n`` (values used), ``n_failed``, ``n_warned`` and
``n_nonfinite`` (ok instances whose metric is NaN or infinite, also left out; the missing-value
rule of :mod:`vict_mc.numerics.stats`). Leaving them out is unbiased only if failing does not depend on
the response, which a diverged instance makes doubtful; so the exceedance table also gives
``p_worst = (k + n_failed + n_warned + n_nonfinite)/N`` (N = all instances) and its upper bound
``hi_95_worst``, which count every one of them as an exceedance: where they differ from
``p_hat``/``hi_95``, the failures could change the answer.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats as sps

from ..design.study import Study, load_run_study
from ..engine.metric_table import LABELS, metric_spec, summary_metrics
from ..errors import RunError
from ..model import fields as tf
from ..numerics import stats
from ..running import reliability_run, results, rundir
from ..running.tables import GOVERNING
from . import reliability as report_reliability
from . import style

LOCAL_OUTPUT = "rail_seat_force_max_kN"
"""The output whose sensitivity to the governing sleeper's own inputs the report shows."""
_LOCAL = {"Kp_N_m": "its pad stiffness", "spacing_before_m": "its distance to the sleeper before it",
          "spacing_after_m": "its distance to the sleeper after it", "damaged": "1/0 for a damaged fastening",
          "voided": "1/0 for a void under it"}  # fmt: skip
LOCAL_INPUTS = tuple(GOVERNING + c for c in _LOCAL)
"""The governing sleeper's local inputs (instances.parquet, :data:`vict_mc.running.tables.GOVERNING_COLUMNS`)."""

MAX_EXTRAPOLATION = 10
"""Return levels are given for return periods up to this many times the values fitted."""
MIN_CONVERGENCE_N = 10
"""The running mean is drawn from this many values on (below it its interval is wider than the data)."""
KEY_METRICS = ("p1_kN", "p2_kN", "force_max_kN", "wheelset_accel_max_g", "rail_accel_max_g", "ballast_accel_max_g")
EXTREMES = ("p1_kN", "p2_kN", "force_max_kN")


@dataclass
class Report:
    """The report being built: sections of (title, markdown text, figure stems)."""

    out: Path
    sections: list[tuple[str, str, list[Path]]] = field(default_factory=list)
    progress: Callable[[str], None] | None = None
    """Told each section's title as it is added (the CLI prints them with the time taken)."""

    def add(self, title: str, text: str = "", figures: tuple = ()) -> None:
        self.sections.append((title, text, list(figures)))
        if self.progress is not None:
            self.progress(title)

    def table(self, df: pd.DataFrame, name: str, floatfmt: str = ".4g") -> str:
        """Write ``name.csv`` and return the table as markdown."""
        df.to_csv(self.out / f"{name}.csv", index=False)
        cols = list(df.columns)
        rows = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
        for _, r in df.iterrows():
            cells = [format(v, floatfmt) if isinstance(v, float | np.floating) else str(v) for v in r]
            rows.append("| " + " | ".join(cells) + " |")
        return "\n".join(rows) + f"\n\n(table: [`{name}.csv`]({name}.csv))"


def load_run(run_dir: Path) -> tuple[Study, pd.DataFrame]:
    """The study and instances table of a run; a part file made by other code than the run's
    is a :class:`RunError` (:func:`vict_mc.running.rundir.check_part`), not mixed into the table,
    and so is a run folder holding a symbolic link (:func:`vict_mc.running.rundir.check_contained`)."""
    rundir.check_contained(Path(run_dir))  # it lists and reads the tables, and writes RUN/report
    study = load_run_study(run_dir)
    rundir.check_parts(Path(run_dir))
    df = results.read_dataset(run_dir / "instances.parquet")
    if df.empty:
        raise RunError(f"{run_dir}: no finished chunk yet")
    return study, df


def make_report(run_dir: Path, out: Path | None = None, progress: Callable[[str], None] | None = None) -> Path:
    """Write the report of the run in ``run_dir``; returns the path of report.html.

    ``progress``, if given, is called with each section's title once that section is done."""
    study, df = load_run(run_dir)
    out = out or run_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    rep = Report(out, progress=progress)
    estimates = reliability_run.load(run_dir)
    if estimates is not None:  # Markov-chain samples, not a sample of the inputs: no statistics of them
        return _reliability_report(rep, study, estimates)
    data = trusted(df)
    metrics = [c for c in summary_metrics() if c in data and _finite(data[c]).any()]
    counts = Counts.of(df, metrics)
    rep.add(f"Report: {study.name}", _intro(study, counts, metrics))
    _random_inputs(rep, study)
    if not study.layout(0).blocks:  # nothing random: each instance is a case of its own
        supports_path = run_dir / "supports.parquet"
        supports = results.read_dataset(supports_path) if supports_path.exists() else None
        _cases(rep, df, study, metrics, supports)
        if study.sweep:
            _sweeps(rep, df, data, study, metrics)
        return _write(rep, study)
    _summary(rep, data, metrics, counts)
    chosen = study.report.get("metrics")  # [report] metrics: these get every analysis
    key = [m for m in (chosen or KEY_METRICS) if m in metrics]
    impacts = [m for m in (chosen or ("p1_kN", "p2_kN")) if m in metrics]
    _distributions(rep, data, key)
    _exceedance(rep, data, study, key, counts)
    _convergence(rep, data, impacts or key[:1])
    _extremes(rep, data, [m for m in (chosen or EXTREMES) if m in metrics], counts)
    _sensitivity(rep, data, study, impacts, counts)
    if study.sweep:
        _sweeps(rep, df, data, study, metrics)
    return _write(rep, study)


def _reliability_report(rep: Report, study: Study, estimates: list[dict]) -> Path:
    n = sum(reliability_run.instances(e) for e in estimates)
    rep.add(f"Report: {study.name}", f"Reliability analysis, {len(estimates)} grid point(s), {n} instances, "
            f"seed {study.seed}; estimates also in `reliability.json` of the run.")  # fmt: skip
    _random_inputs(rep, study)
    text, figures = report_reliability.section(estimates, study, rep.table, lambda fig, name: _save(rep, fig, name))
    rep.add("Reliability", text, figures)
    return _write(rep, study)


def status_class(status: pd.Series) -> pd.Series:
    """``ok``, ``warned`` (status starting with "warning") or ``failed`` (anything else)."""
    text = status.astype(str)
    return pd.Series(np.where(text == "ok", "ok", np.where(text.str.startswith("warning"), "warned", "failed")),
                     index=status.index)  # fmt: skip


def trusted(df: pd.DataFrame) -> pd.DataFrame:
    """The run's table with every metric of a warned or failed instance set to NaN (missing)."""
    out = df.copy()
    cols = [c for c in out if metric_spec(c) is not None and c not in LABELS]  # a train's wheels too
    out[cols] = out[cols].apply(pd.to_numeric, errors="coerce").astype(float)
    out.loc[status_class(df["status"]) != "ok", cols] = np.nan
    return out


def _finite(col: pd.Series) -> pd.Series:
    return pd.Series(np.isfinite(pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)), index=col.index)


@dataclass
class Counts:
    """Instances left out of the estimates: failed, warned, and per metric non-finite ok ones."""

    total: int
    failed: int
    warned: int
    nonfinite: dict[str, int]

    @classmethod
    def of(cls, df: pd.DataFrame, metrics: list[str]) -> Counts:
        cls_ = status_class(df["status"])
        ok = df[cls_ == "ok"]
        nonfinite = {m: int((~_finite(ok[m])).sum()) for m in metrics}
        return cls(len(df), int((cls_ == "failed").sum()), int((cls_ == "warned").sum()), nonfinite)

    def columns(self, metric: str) -> dict[str, int]:
        """The counts shown beside every estimate of ``metric``."""
        return {"n_failed": self.failed, "n_warned": self.warned, "n_nonfinite": self.nonfinite.get(metric, 0)}

    @property
    def ok(self) -> int:
        return self.total - self.failed - self.warned


def _intro(study: Study, counts: Counts, metrics: list[str]) -> str:
    bad = {m: k for m, k in counts.nonfinite.items() if k}
    text = (
        f"{counts.total} instances: {counts.ok} ok, {counts.warned} warned, {counts.failed} failed (invalid or "
        f"diverged); design `{study.design}`, seed {study.seed}. Warned and failed instances are left out of every "
        "estimate and counted beside it (`n_warned`, `n_failed`), as are ok instances whose metric is NaN or "
        "infinite (`n_nonfinite`); `n` is the number of values used."
    )
    if bad:
        text += " Non-finite values dropped: " + ", ".join(f"{m} {k}" for m, k in bad.items()) + "."
    return text


def _cases(rep: Report, df: pd.DataFrame, study: Study, metrics: list[str], supports: pd.DataFrame | None) -> None:
    """Every instance's metrics, for a study without random inputs: its instances are different
    cases (grid points), so no statistic over them is a statistic of anything. With several
    wheels' P1/P2 (a train), a table of them by wheel; with sleeper peaks, their profile along
    the rail."""
    columns = ["instance", *study.sweep, "status", *metrics]
    text = ("No input is random, so each instance is a case of its own (a grid point of the sweep): "
            "distributions, exceedance, convergence, extremes and sensitivity would pool different cases and are "
            "left out. Every instance's metrics:\n\n")  # fmt: skip
    text += rep.table(df[[c for c in columns if c in df]], "instances")
    wheels = sorted({int(m.group(1)) for c in df if (m := re.fullmatch(r"p1_w(\d+)_kN", c))})
    if len(wheels) > 4:
        rows = [{"instance": r["instance"], **{k: r[k] for k in study.sweep}, "wheel": j,
                 "p1_kN": r[f"p1_w{j}_kN"], "p2_kN": r[f"p2_w{j}_kN"]}
                for _, r in df.iterrows() for j in wheels]  # fmt: skip
        text += ("\n\nP1 and P2 of every wheel of the train (NaN for a wheel that did not meet the defect):\n\n"
                 + rep.table(pd.DataFrame(rows), "wheels"))  # fmt: skip
    stems = []
    if supports is not None and "rail_seat_force_max_kN" in supports:
        stems.append(_sleeper_profile(rep, df, study, supports))
        text += ("\n\nThe largest rail-seat (pad) force of every sleeper over the run, along the rail "
                 "(`supports.parquet`).")  # fmt: skip
    rep.add("Every instance", text, stems)


def _sleeper_profile(rep: Report, df: pd.DataFrame, study: Study, supports: pd.DataFrame) -> Path:
    """Each instance's sleeper peaks of rail-seat force along the rail, one line an instance."""
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.35) as (fig, ax):
        for _, r in df.sort_values("instance").iterrows():
            s = supports[supports["instance"] == r["instance"]]
            name = ", ".join(style.value_label(k, r[k]) for k in study.sweep) or f"instance {r['instance']}"
            ax.plot(s["x_m"], s["rail_seat_force_max_kN"], ".-", ms=3, lw=0.8, label=name)
        ax.set_xlabel("position on the rail [m]")
        ax.set_ylabel("largest rail-seat force [kN]")
        if len(df) > 1:
            ax.legend()
        return _save(rep, fig, "sleepers_rail_seat_force_max_kN")


def _random_inputs(rep: Report, study: Study) -> None:
    """A section listing every random input with its distribution, in the order of u's blocks."""
    rows = []
    layout = study.layout(0)
    for name, size in layout.blocks:
        rows.append({"input": name, "scope": layout.scope(name), "u_coordinates": size,
                     "distribution": _distribution_text(study, name)})  # fmt: skip
    if not rows:
        rep.add("Random inputs", "None: every instance of a grid point is the same.")
        return
    rep.add("Random inputs", "Every random input, with its scope (`site`: fixed over a site's life, met alike by "
            "every pass over it; `pass`: drawn anew at each vehicle pass), its distribution as the study gives it, "
            "and how many standard-normal coordinates of u it takes (per-sleeper fields and selections: one a "
            "sleeper slot; random profiles: two a wave).\n\n"
            + rep.table(pd.DataFrame(rows), "random_inputs"))  # fmt: skip


def _distribution_text(study: Study, name: str) -> str:
    """The distribution of the random input ``name`` (a dotted study path) as the study states it."""
    if name in study.random:
        d = study.random[name]
        return f"{d.kind} " + ", ".join(f"{k} = {v:g}" for k, v in d.params.items())
    node: object = study.base
    for part in name.split("."):
        node = node[int(part)] if isinstance(node, list) else node.get(part) if isinstance(node, dict) else None
    if isinstance(node, dict):
        return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in node.items())
    return str(node)


def _summary(rep: Report, data: pd.DataFrame, metrics: list[str], counts: Counts) -> None:
    s = stats.summary(data, metrics)
    s.index.name = "metric"
    s = s.reset_index()
    extra = pd.DataFrame([counts.columns(m) for m in s["metric"]])
    s = pd.concat([s[["metric", "n"]], extra, s.drop(columns=["metric", "n"])], axis=1)
    qs = [c for c in s.columns if c.startswith("q") and not c.endswith(("_lo", "_hi"))]
    cols = ["metric", "n", "n_failed", "n_warned", "n_nonfinite", "mean", "std", "cov", "min", "max", *qs]
    text = rep.table(s[cols], "summary")
    s.to_csv(rep.out / "summary_with_intervals.csv", index=False)
    shown = pd.DataFrame({"metric": s["metric"]})
    for q in qs:
        shown[q] = [f"{v:.4g} [{lo:.4g}, {hi:.4g}]" for v, lo, hi in zip(s[q], s[f"{q}_lo"], s[f"{q}_hi"], strict=True)]
    rep.add(
        "Summary of every metric",
        text + "\n\nQuantiles with distribution-free 95 % order-statistic intervals [x_(r), x_(s)] (coverage at "
        "least 95 % for any continuous distribution; NaN where the sample cannot bound them: a bound beyond the "
        "largest observation is not invented):\n\n"
        + rep.table(shown, "summary_quantile_intervals")
        + "\n\nEvery column with its interval (mean: Student-t): "
        "[`summary_with_intervals.csv`](summary_with_intervals.csv).",
    )


def _distributions(rep: Report, data: pd.DataFrame, metrics: list[str]) -> None:
    stems = []
    for m in metrics:
        x = data[m][_finite(data[m])].to_numpy(dtype=float)
        with style.figure(width=style.DOUBLE_COLUMN, aspect=0.3, ncols=2) as (fig, (ax1, ax2)):
            ax1.hist(x, bins="auto", density=True, color=style.OKABE_ITO[5], alpha=0.7, label="instances")
            gev = stats.fit_extremes(x, kind="gev", intervals="none")["dist"]
            if gev is not None:
                grid = np.linspace(x.min(), x.max(), 200)
                ax1.plot(grid, sps.gaussian_kde(x)(grid), color=style.OKABE_ITO[1], label="kernel density")
                ax1.plot(grid, gev.pdf(grid), "--", color=style.OKABE_ITO[2], label="GEV fit")
            ax1.set_xlabel(style.label(m))
            unit = metric_spec(m).unit
            ax1.set_ylabel(f"density [1/{unit}]" if unit else "density")
            ax1.legend()
            xs = np.sort(x)
            ax2.step(xs, np.arange(1, len(xs) + 1) / len(xs), where="post")
            ax2.set_xlabel(style.label(m))
            ax2.set_ylabel("empirical CDF")
            stems.append(_save(rep, fig, f"distribution_{m}"))
    rep.add(
        "Distributions",
        "Histogram with a Gaussian kernel density and the maximum-likelihood GEV fit (drawn for at least "
        f"{stats.MIN_EXTREMES_N} values, not all equal), and the empirical CDF.",
        stems,
    )


def _exceedance_rows(data: pd.DataFrame, limits: dict, counts: Counts) -> list[dict]:
    rows = []
    for m, levels in limits.items():
        if m not in data:
            continue
        for level in levels:
            for method in ("wilson", "clopper-pearson"):
                e = stats.exceedance(data[m], level, method=method)
                rows.append({"metric": m, "limit": level, "method": method, "k": e.k, "n": e.n}
                            | counts.columns(m)
                            | {"p_hat": e.p_hat, "lo_95": e.lo, "hi_95": e.hi, "p_worst": e.p_worst,
                               "hi_95_worst": e.hi_worst})  # fmt: skip
    return rows


def _exceedance(rep: Report, data: pd.DataFrame, study: Study, metrics: list[str], counts: Counts) -> None:
    limits = study.report.get("limits", {})
    rows = _exceedance_rows(data, limits, counts)
    text = rep.table(pd.DataFrame(rows), "exceedance") if rows else "No `[report] limits` in the study."
    stems = []
    for m in metrics[:2]:
        curve = stats.exceedance_curve(data[m])
        curve.to_csv(rep.out / f"exceedance_curve_{m}.csv", index=False)
        with style.figure() as (fig, ax):
            pos = curve["p_hat"] > 0
            ax.step(curve["level"][pos], curve["p_hat"][pos], where="post", label="P(metric > level)")
            ax.fill_between(curve["level"], curve["lo"].clip(1e-12), curve["hi"], step="post", alpha=0.25, lw=0,
                            label="95 % interval (Wilson)")  # fmt: skip
            if curve["n_missing"].iloc[0] > 0:
                ax.step(curve["level"], curve["hi_worst"], where="post", ls=":", color=style.OKABE_ITO[3],
                        label="upper bound, failed/warned counted as exceeding")  # fmt: skip
            for level in limits.get(m, []):
                ax.axvline(level, color=style.OKABE_ITO[1], lw=0.6, ls="--")
            ax.set_yscale("log")
            ax.set_ylim(bottom=0.3 * curve["hi"][curve["hi"] > 0].min())  # the k = 0 upper bound, not 1e-12
            ax.set_xlabel(style.label(m))
            ax.set_ylabel("exceedance probability")
            ax.legend()
            stems.append(_save(rep, fig, f"exceedance_{m}"))
    rep.add(
        "Exceedance",
        text + "\n\n`p_hat = k/n` over the values used, with its two-sided 95 % interval `[lo_95, hi_95]`. With "
        "no exceedance (k = 0) the interval's upper bound is reported, not zero. `p_worst = (k + n_failed + "
        "n_warned + n_nonfinite)/N` (N = all instances) counts every instance left out as an exceedance and "
        "`hi_95_worst` is its upper bound: where it is well above `hi_95`, the instances left out could change "
        "the answer. Coverage (`reports/coverage.md`): Clopper-Pearson at least 95 %; Wilson less where "
        "n p < 1, through its lower bound (its upper bound does not miss there).",
        stems,
    )


def _convergence(rep: Report, data: pd.DataFrame, metrics: list[str]) -> None:
    stems = []
    for m in metrics:
        r = stats.running_statistics(data.sort_values("instance")[m].to_numpy(dtype=float), q=0.99)
        r.to_csv(rep.out / f"convergence_{m}.csv", index=False)
        mean = r[(r["n"] >= MIN_CONVERGENCE_N) & np.isfinite(r["mean_lo"]) & np.isfinite(r["mean_hi"])]
        quant = r[np.isfinite(r["q_lo"]) & np.isfinite(r["q_hi"])]
        with style.figure(width=style.DOUBLE_COLUMN, aspect=0.3, ncols=2) as (fig, (a, b)):
            for ax, part, (y, lo, hi), what in ((a, mean, ("mean", "mean_lo", "mean_hi"), "mean"),
                                                (b, quant, ("quantile", "q_lo", "q_hi"), "99 % quantile")):  # fmt: skip
                if len(part):
                    ax.plot(part["n"], part[y])
                    ax.fill_between(part["n"], part[lo], part[hi], alpha=0.25, lw=0)
                else:
                    ax.text(0.5, 0.5, "too few values to bound it", ha="center", transform=ax.transAxes)
                ax.set_xlabel("instances")
                ax.set_ylabel(f"running {what} of {style.label(m)}")
            stems.append(_save(rep, fig, f"convergence_{m}"))
    rep.add(
        "Monte-Carlo convergence",
        f"Running mean (Student-t interval, from {MIN_CONVERGENCE_N} values on) and running 99 % quantile "
        "(order-statistic interval, from the first sample size that bounds it on both sides) in run order, counting "
        "the values used (failed, warned and non-finite ones skipped): flat curves with narrow bands mean the run "
        "was long enough. The CSV has every sample size.",
        stems,
    )


def _extremes(rep: Report, data: pd.DataFrame, metrics: list[str], counts: Counts) -> None:
    rows, stems, refused = [], [], []
    for m in metrics:
        fit = stats.fit_extremes(data[m], kind="gev")
        if fit["reason"] is not None:
            refused.append(f"{m}: {fit['reason']}")
            continue
        levels = fit["return_levels"].rename(columns={"return_period": "return_period_instances"})
        levels = levels[levels["return_period_instances"] <= MAX_EXTRAPOLATION * fit["n"]]
        levels = levels.assign(extrapolated=levels["return_period_instances"] > fit["n"])
        rows += [{"metric": m} | r | {"n": fit["n"]} | counts.columns(m) for r in levels.to_dict("records")]
        pp = fit["probability_plot"].rename(columns={"empirical": "observed"})
        with style.figure() as (fig, ax):
            ax.plot(pp["fitted"], pp["observed"], "o", ms=2.5, label="instances")
            lim = [min(pp["fitted"].min(), pp["observed"].min()), max(pp["fitted"].max(), pp["observed"].max())]
            ax.plot(lim, lim, color=style.OKABE_ITO[1], lw=0.8, label="GEV fit")
            ax.set_xlabel(f"fitted quantile: {style.label(m)}")
            ax.set_ylabel(f"observed: {style.label(m)}")
            ax.legend()
            stems.append(_save(rep, fig, f"extremes_{m}"))
    text = rep.table(pd.DataFrame(rows), "return_levels") if rows else "No metric could be fitted."
    if refused:
        text += "\n\nNot fitted: " + "; ".join(refused) + "."
    rep.add(
        "Extreme values",
        "GEV fit of the per-instance peaks (maximum likelihood), return levels for return periods counted in "
        "instances, with 95 % profile-likelihood intervals (Coles 2001, §3.3.3; an end the likelihood does not "
        "close is NaN); probability plot at Gringorten positions. Measured coverage of these intervals "
        "(simulation, `reports/coverage.md`): 0.93-0.95, typically 0.94, for 20-200 GEV maxima, the upper "
        "bound falling below the true level up to 4.6 % of the time instead of 2.5 %. A return period beyond the "
        f"number of values used (`n`) is an extrapolation (`extrapolated`); none beyond {MAX_EXTRAPOLATION} n is "
        "given, as the fitted tail's shape then dominates the level.\n\n" + text,
        stems,
    )


def _inputs(data: pd.DataFrame, study: Study) -> list[str]:
    """Varying numeric inputs: the sampled ones, then the per-sleeper summaries of random fields.
    A summary that repeats an input (the damaged count, the mean of a field that is a scalar)
    stays in the table with a note: :func:`vict_mc.numerics.stats.rank_sensitivity` leaves it out of the
    regressions. Summaries that are functions of other inputs (:func:`_derived`) are left out."""
    cand = list(study.random) + [c for c in data.columns if c.startswith("track.") and c not in study.random]
    derived = _derived(study)
    return [
        c
        for c in dict.fromkeys(cand)
        if c in data and c not in derived and pd.api.types.is_numeric_dtype(data[c]) and data[c].nunique() >= 2
    ]


def _derived(study: Study) -> set[str]:
    """Per-sleeper summaries fixed by other inputs: the sleeper count (by the spacing), a property
    without a random field of its own, and the ballast pyramid's mass and stiffness (by the
    density and spacing)."""
    fields_random = {name for name, _ in study.layout(0).blocks if name.startswith("track.")}
    pyramid = "ballast_density_kg_m3" in study.base.get("track", {})
    out = set()
    for column, prop in tf.SUMMARY_PROPERTY.items():
        if prop is None or f"track.{prop}" not in fields_random or (pyramid and prop in tf.PYRAMID_PROPERTIES):
            out.add(column)
    return out


def _sensitivity(rep: Report, data: pd.DataFrame, study: Study, outputs: list[str], counts: Counts) -> None:
    inputs = _inputs(data, study)
    if not inputs or counts.ok < len(inputs) + 4:
        rep.add("Sensitivity", "No varying inputs (or too few instances) for a sensitivity analysis.")
        return
    stems, text = [], ""
    for y in outputs:
        s = stats.rank_sensitivity(data, inputs, y, seed=study.seed).reset_index()
        s["n_failed"], s["n_warned"] = counts.failed, counts.warned
        text += f"\n\n**{y}**\n\n" + rep.table(s, f"sensitivity_{y}")
        stems.append(_tornado(rep, s, y, f"tornado_{y}", style.OKABE_ITO[0]))
        top = s["input"].tolist()[:3]
        with style.figure(width=style.DOUBLE_COLUMN, aspect=0.3, ncols=len(top)) as (fig, axes):
            for ax, name in zip(np.atleast_1d(axes), top, strict=False):
                ax.plot(data[name], data[y], "o", ms=2)
                ax.set_xlabel(style.label(name))
                ax.set_ylabel(style.label(y))
            stems.append(_save(rep, fig, f"scatter_{y}"))
        if study.design == "saltelli":
            text += _sobol(rep, data, study, y, counts)
    intro = (
        "Spearman rank correlation and partial rank correlation (PRCC) of each varying input with the output "
        "(rows with a failed, warned or non-finite value left out: `n` used, `n_missing` left out); "
        "tornado chart of PRCC with its interval and scatter plots of the top inputs. An input whose ranks repeat "
        "another's, or "
        "a PRCC without degrees of freedom, has no PRCC and a `note` saying why. Intervals, 95 %: `prcc_lo`/`prcc_hi` "
        "Fisher z (assumes normal rank residuals); `prcc_boot_lo`/`prcc_boot_hi` and the tornado whiskers: "
        "percentile bootstrap over the instances (1000 resamples, re-ranked, seeded by the study's seed)."
    )
    local_text, local_stems = _local_sensitivity(rep, data, study, inputs, counts)
    text += local_text
    stems += local_stems
    left_out = sorted(c for c in _derived(study) if c in data and data[c].nunique() >= 2)
    if left_out:
        intro += (f" Left out as functions of other inputs: {', '.join(f'`{c}`' for c in left_out)} (the sleeper "
                  "count follows from the spacing; the ballast pyramid's mass and stiffness from the density and "
                  "spacing; a mean over sleepers of a property without a random field, from the spacing).")  # fmt: skip
    rep.add("Sensitivity", intro + text, stems)


def _tornado(rep: Report, s: pd.DataFrame, y: str, name: str, color: str) -> Path:
    """The tornado chart of a :func:`vict_mc.numerics.stats.rank_sensitivity` table: PRCC bars with their
    bootstrap intervals, largest on top; an input without a PRCC stays in the table only."""
    with style.figure() as (fig, ax):
        shown = s[np.isfinite(s["prcc"].to_numpy(dtype=float))].iloc[::-1]
        prcc, lo, hi = (shown[c].to_numpy(dtype=float) for c in ("prcc", "prcc_boot_lo", "prcc_boot_hi"))
        ax.barh(shown["input"].tolist(), prcc, xerr=np.vstack([prcc - lo, hi - prcc]), color=color,
                ecolor="k", error_kw={"lw": 0.6, "capsize": 1.5})  # fmt: skip
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel(f"PRCC with {style.name(y)} (95 % bootstrap interval)")
        return _save(rep, fig, name)


def _local_sensitivity(rep: Report, data: pd.DataFrame, study: Study, inputs: list[str],
                       counts: Counts) -> tuple[str, list[Path]]:  # fmt: skip
    """The largest rail-seat force against the study's inputs and the governing sleeper's own
    (its Kp, its spacings to both neighbours, damaged, voided: :data:`LOCAL_INPUTS`), where
    those vary; ("", []) otherwise."""
    local = [c for c in LOCAL_INPUTS if c in data and pd.api.types.is_numeric_dtype(data[c]) and data[c].nunique() >= 2]
    y = LOCAL_OUTPUT
    if not local or y not in data or not _finite(data[y]).any() or counts.ok < len(inputs) + len(local) + 4:
        return "", []
    s = stats.rank_sensitivity(data, inputs + local, y, seed=study.seed).reset_index()
    s["n_failed"], s["n_warned"] = counts.failed, counts.warned
    stem = _tornado(rep, s, y, f"tornado_local_{y}", style.OKABE_ITO[1])
    text = (
        f"\n\n**{y} and the governing sleeper's own inputs**\n\n"
        f"`{y}` is the largest rail-seat (pad) force of any sleeper of an instance; the sleeper that carried it "
        "is the instance's *governing* sleeper (`governing.sleeper` in instances.parquet, its row of "
        "supports.parquet). Beside the study's inputs, this analysis takes that sleeper's own inputs: "
        f"{'; '.join(f'`{c}` ({_LOCAL[c[len(GOVERNING) :]]})' for c in local)}. These are local, not track "
        "averages; but they are chosen by the response (the sleeper is the one that carried the most), so a "
        "correlation says what the worst-loaded sleeper tends to look like, not that changing one sleeper's "
        "input moves the maximum by as much (a damaged, softer pad sheds load to its neighbours: the "
        f"governing sleeper is rarely a damaged one). Inputs that do not vary here are left out: "
        f"{', '.join(f'`{c}`' for c in LOCAL_INPUTS if c not in local) or 'none'}.\n\n"
        + rep.table(s, f"sensitivity_local_{y}")
    )
    return text, [stem]


def _sobol(rep: Report, data: pd.DataFrame, study: Study, y: str, counts: Counts) -> str:
    d, n = len(study.random), study.replicates
    if len(study.points()) != 1:
        return "\n\nSobol indices need a single-point saltelli design."
    values = data.set_index("instance")[y].reindex(range(study.n_instances)).to_numpy(dtype=float)
    s = stats.sobol_from_outputs(values, d, n, names=list(study.random)).reset_index()
    dropped = int(s["n_missing"].iloc[0])
    return (
        f"\n\nSobol indices of **{y}** (first order S1, total ST, bootstrap 95 %), from {n - dropped} of {n} "
        f"design groups (a group = base row j of A, B and every AB_i; {dropped} dropped for holding one of the "
        f"{counts.failed} failed, {counts.warned} warned or {counts.nonfinite.get(y, 0)} non-finite instances, "
        "or a missing one). Per-sleeper fields, damaged and voided selections and random profiles are an input "
        "group that is never swapped: each AB_i row takes its A row's, and B rows have their own "
        "(`Study.noise_row`). So they add no noise to the indices; S1 is each input's first-order index, ST "
        "includes its interactions with that group, and the group's own share is in 1 - ΣS1.\n\n"
        + rep.table(s, f"sobol_{y}")
    )


def _sweeps(rep: Report, df: pd.DataFrame, data: pd.DataFrame, study: Study, metrics: list[str]) -> None:
    swept = list(study.sweep)
    table = stats.sweep_summary(data, swept, metrics)
    cls_ = status_class(df["status"])
    per_point = (
        pd.DataFrame({"n_failed": cls_ == "failed", "n_warned": cls_ == "warned"})
        .groupby([df[c] for c in swept], dropna=False)
        .sum()
        .reset_index()
    )
    table = table.merge(per_point, on=swept, how="left")
    text = rep.table(table, "sweep_summary")
    stems = []
    x = swept[0]
    for m in metrics:
        t = table[table["metric"] == m].sort_values(x)
        with style.figure() as (fig, ax):
            groups = t.groupby(swept[1:]) if len(swept) > 1 else [(None, t)]
            for key, g in groups:
                line = ax.plot(g[x], g["mean"], "o-", label=None if key is None else f"{swept[1:]} = {key}")[0]
                if "q0.05" in g and study.per_point > 1:
                    ax.fill_between(g[x], g["q0.05"], g["q0.95"], color=line.get_color(), alpha=0.25, lw=0)
            ax.set_xlabel(style.label(x))
            ax.set_ylabel(style.label(m))
            if len(swept) > 1:
                ax.legend()
            stems.append(_save(rep, fig, f"sweep_{m}"))
    rep.add(
        "Metrics against the swept inputs",
        (
            "One instance a grid point: its values. "
            if study.per_point == 1
            else "Mean over the replicates with their 5-95 % band; "
        )
        + "`n_missing` instances of a grid point left out (`n_failed` failed, `n_warned` warned, the rest "
        "non-finite).\n\n" + text,
        stems,
    )


def _save(rep: Report, fig, name: str) -> Path:
    style.save(fig, rep.out / name)
    return rep.out / name


def _write(rep: Report, study: Study) -> Path:
    md, body = [], []
    for i, (title, text, figures) in enumerate(rep.sections):
        level = "#" if i == 0 else "##"
        md.append(f"{level} {title}\n\n{text}\n")
        body.append(f"<h{len(level)}>{html.escape(title)}</h{len(level)}>\n{_md_to_html(text)}")
        for stem in figures:
            md.append(f"![{stem.name}]({stem.name}.png) ([PDF]({stem.name}.pdf))\n")
            data = base64.b64encode(stem.with_suffix(".png").read_bytes()).decode()
            caption = f'<figcaption>{stem.name} (<a href="{stem.name}.pdf">PDF</a>)</figcaption>'
            body.append(f'<figure><img alt="{stem.name}" src="data:image/png;base64,{data}">{caption}</figure>')
    (rep.out / "report.md").write_text("\n".join(md))
    page = (
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(study.name)}</title>"
        "<style>body{font-family:sans-serif;max-width:60em;margin:auto;padding:1em}table{border-collapse:collapse;"
        "font-size:85%}td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%}</style></head><body>"
        + "\n".join(body)
        + "</body></html>"
    )
    path = rep.out / "report.html"
    path.write_text(page)
    return path


def _md_to_html(text: str) -> str:
    """The small subset of markdown the report writes: pipe tables, bold, code, links, paragraphs."""
    import re

    out, table = [], []

    def inline(s: str) -> str:
        s = html.escape(s)
        s = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", s)
        s = re.sub(r"\[`(.+?)`\]\((.+?)\)", r'<a href="\2"><code>\1</code></a>', s)
        return re.sub(r"`(.+?)`", r"<code>\1</code>", s)

    def flush() -> None:
        if table:
            rows = [r for r in table if not set(r.replace("|", "")) <= {"-"}]
            cells = [[c.strip() for c in r.strip("|").split("|")] for r in rows]
            head = "".join(f"<th>{inline(c)}</th>" for c in cells[0])
            rest = "".join("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in r) + "</tr>" for r in cells[1:])
            out.append(f"<table><tr>{head}</tr>{rest}</table>")
            table.clear()

    for line in text.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.strip():
            out.append(f"<p>{inline(line)}</p>")
    flush()
    return "\n".join(out)

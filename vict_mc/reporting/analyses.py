"""The statistical sections of a Monte-Carlo report: every metric's summary, distributions,
exceedance, convergence, extreme values and sensitivity.

Each function takes the run's :class:`~vict_mc.reporting.run_data.Context` and returns a
:class:`~vict_mc.reporting.document.Section` (text, tables as CSV beside it, one figure per
analysis with a panel per metric). Statistics come from :mod:`vict_mc.numerics.stats`; every
label, unit and colour from :mod:`vict_mc.reporting.labels` and :mod:`vict_mc.reporting.style`.
Which instances count is :mod:`vict_mc.reporting.run_data`'s rule.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats as sps

from ..numerics import stats
from ..running.tables import GOVERNING
from . import labels, style
from .document import Figure, Section, table
from .run_data import Context, finite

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
QUANTILES = (0.5, 0.9, 0.95, 0.99, 0.999)
"""The quantiles of the summary table."""
PER_INSTANCE = ("per instance: one passage of the vehicle over one track drawn from the study's population of "
                "instances")  # fmt: skip
"""What every probability of a Monte-Carlo report is of."""


def key_metrics(ctx: Context) -> list[str]:
    """The metrics that get distributions and exceedance curves."""
    return [m for m in (ctx.chosen or KEY_METRICS) if m in ctx.metrics]


def impact_metrics(ctx: Context) -> list[str]:
    """The metrics that get convergence, sensitivity and the headline (P1 and P2 by default)."""
    chosen = [m for m in (ctx.chosen or ("p1_kN", "p2_kN")) if m in ctx.metrics]
    return chosen or key_metrics(ctx)[:1]


def _h(column: str) -> str:
    """A table cell naming a metric or input: its label and, beside it, its column."""
    return labels.header(column)


def _grid(n: int, ncols: int = 2) -> tuple[int, int]:
    return max(1, math.ceil(n / ncols)), min(n, ncols)


def _panels(axes, n: int) -> list:
    """The first n axes of a grid; the others are hidden."""
    flat = list(np.atleast_1d(axes).ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return flat[:n]


# ---------------------------------------------------------------- summary


def summary_section(ctx: Context) -> Section:
    s = stats.summary(ctx.data, ctx.metrics, quantiles=QUANTILES)
    s.index.name = "metric"
    s = s.reset_index()
    extra = pd.DataFrame([ctx.counts.columns(m) for m in s["metric"]])
    s = pd.concat([s[["metric", "n"]], extra, s.drop(columns=["metric", "n"])], axis=1)
    qs = [c for c in s.columns if c.startswith("q") and not c.endswith(("_lo", "_hi"))]
    cols = ["metric", "n", "n_failed", "n_warned", "n_nonfinite", "mean", "std", "cov", "min", "max", *qs]
    s[cols].to_csv(ctx.out / "summary.csv", index=False)
    s.to_csv(ctx.out / "summary_with_intervals.csv", index=False)
    named = s.assign(metric=[_h(m) for m in s["metric"]])
    moments = table(ctx.out, named[["metric", "n", "n_failed", "n_warned", "n_nonfinite", "mean", "std", "min",
                                    "max"]], None)  # fmt: skip
    shown = pd.DataFrame({"metric": named["metric"]})
    for q in qs:
        shown[q] = _intervals(s[q], s[f"{q}_lo"], s[f"{q}_hi"])
    shown.assign(metric=s["metric"]).to_csv(ctx.out / "summary_quantile_intervals.csv", index=False)
    quant = table(ctx.out, shown, None, {q: f"{q} [95 % interval]" for q in qs})
    text = (
        "Every metric over the instances used (`n`; warned, failed and non-finite ones left out and counted). "
        "Each value is in the metric's unit.\n\n" + moments + "\n\nAll values: [`summary.csv`](summary.csv).\n\n"
        "Quantiles with distribution-free 95 % order-statistic intervals [x_(r), x_(s)] (coverage at least 95 % "
        "for any continuous distribution; a dash where the sample cannot bound them: a bound beyond the largest "
        "observation is not invented):\n\n" + quant + "\n\nEvery column with its interval (mean: Student-t): "
        "[`summary_with_intervals.csv`](summary_with_intervals.csv)."
    )
    return Section("Every metric", text)


def _intervals(values, lo, hi) -> list[str]:
    """``value [lo, hi]`` for each row."""
    return [interval(v, a, b) for v, a, b in zip(values, lo, hi, strict=True)]


def interval(v: float, lo: float, hi: float) -> str:
    def f(x: float) -> str:
        return f"{x:.4g}" if np.isfinite(x) else "–"

    return f"{f(v)} [{f(lo)}, {f(hi)}]"


# ---------------------------------------------------------------- distributions


def distributions_section(ctx: Context) -> Section:
    metrics = key_metrics(ctx)
    nrows, ncols = _grid(len(metrics))
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.27 * nrows, nrows=nrows, ncols=ncols) as (fig, axes):
        for ax, m in zip(_panels(axes, len(metrics)), metrics, strict=True):
            x = ctx.data[m][finite(ctx.data[m])].to_numpy(dtype=float)
            colour = style.color(m, style.OKABE_ITO[5])
            ax.hist(x, bins="auto", density=True, color=colour, alpha=0.35, label="instances", gid=m)
            gev = stats.fit_extremes(x, kind="gev", intervals="none")["dist"]
            grid = np.linspace(x.min(), x.max(), 200)
            if gev is not None:
                ax.plot(grid, sps.gaussian_kde(x)(grid), "-", color=colour, label="kernel density", gid=m)
                ax.plot(grid, gev.pdf(grid), "--", color="k", lw=0.8, label="GEV fit")
            ax.set_xlabel(labels.label(m))
            unit = labels.quantity(m).unit
            ax.set_ylabel(f"density [1/{unit}]" if unit else "density [–]")
        fig.legend(*_proxies(), loc="outside lower center", ncols=3)
        style.save(fig, ctx.out / "distributions", report=True)
    caption = (
        "Distribution of each metric over the instances used: histogram (bars), Gaussian kernel density (solid) "
        f"and the maximum-likelihood GEV fit (dashed; drawn from {stats.MIN_EXTREMES_N} values on, not all equal). "
        "A long right tail is what the exceedance and extreme-value sections quantify."
    )
    return Section("Distributions", "", [Figure("distributions", caption)])


def _proxies():
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(color=style.GREY, alpha=0.5), Line2D([], [], color=style.GREY, ls="-"),
               Line2D([], [], color="k", ls="--", lw=0.8)]  # fmt: skip
    return handles, ["instances", "kernel density", "GEV fit"]


# ---------------------------------------------------------------- exceedance


def exceedance_rows(ctx: Context) -> list[dict]:
    """Every ``[report] limits`` value's exceedance, by both interval methods."""
    rows = []
    for m, levels in ctx.study.report.get("limits", {}).items():
        if m not in ctx.data:
            continue
        for level in levels:
            for method in ("clopper-pearson", "wilson"):
                e = stats.exceedance(ctx.data[m], level, method=method)
                rows.append({"metric": m, "limit": level, "method": method, "k": e.k, "n": e.n}
                            | ctx.counts.columns(m)
                            | {"p_hat": e.p_hat, "lo_95": e.lo, "hi_95": e.hi, "p_worst": e.p_worst,
                               "hi_95_worst": e.hi_worst})  # fmt: skip
    return rows


def exceedance_section(ctx: Context) -> Section:
    rows = exceedance_rows(ctx)
    limits = ctx.study.report.get("limits", {})
    if rows:
        e = pd.DataFrame(rows)
        cp = e[e["method"] == "clopper-pearson"].assign(metric=lambda d: [_h(m) for m in d["metric"]])
        cols = ["metric", "limit", "k", "n", "p_hat", "lo_95", "hi_95", "p_worst", "hi_95_worst"]
        text = table(ctx.out, cp[cols], "exceedance", {"p_hat": "p̂ = k/n", "lo_95": "lower 95 %",
                     "hi_95": "upper 95 %", "p_worst": "p_worst", "hi_95_worst": "upper 95 %, worst case"},
                     csv=e)  # fmt: skip
    else:
        text = "No `[report] limits` in the study."
    metrics = key_metrics(ctx)[:2]
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.4, ncols=len(metrics)) as (fig, axes):
        for ax, m in zip(_panels(axes, len(metrics)), metrics, strict=True):
            _exceedance_panel(ctx, ax, m, limits.get(m, []))
        style.save(fig, ctx.out / "exceedance", report=True)
    caption = (
        f"Probability that each metric exceeds a level, {PER_INSTANCE} (steps: k/n), with its pointwise 95 % "
        "Clopper-Pearson interval (band; it covers at least 95 % everywhere, where Wilson's falls to 0.85-0.92 "
        "for n p below about 1, `reports/coverage.md`). Dashed vertical lines: the study's `[report] limits`. "
        "Where the estimate reaches zero the band's top is the largest probability the data cannot rule out."
    )
    return Section("Exceedance", text + "\n\n" + _exceedance_notes(), [Figure("exceedance", caption)])


def _exceedance_notes() -> str:
    return (
        f"Probabilities are {PER_INSTANCE}. `p̂ = k/n` over the values used, with its two-sided 95 % "
        "Clopper-Pearson interval (coverage at least 95 %, `reports/coverage.md`; the CSV also has Wilson's, "
        "which covers less where n p < 1, through its lower bound). With no exceedance (k = 0) the interval's "
        "upper bound is reported, not zero. `p_worst = (k + n_failed + n_warned + n_nonfinite)/N` (N = all "
        "instances) counts every instance left out as an exceedance and its upper bound is the worst case's: "
        "where it is well above the upper bound, the instances left out could change the answer."
    )


def _exceedance_panel(ctx: Context, ax, m: str, limits: list[float]) -> None:
    curve = stats.exceedance_curve(ctx.data[m], method="clopper-pearson")
    wilson = stats.exceedance_curve(ctx.data[m], method="wilson")
    curve.assign(wilson_lo=wilson["lo"], wilson_hi=wilson["hi"]).to_csv(ctx.out / f"exceedance_curve_{m}.csv",
                                                                         index=False)  # fmt: skip
    colour = style.color(m)
    pos = curve["p_hat"] > 0
    ax.step(curve["level"][pos], curve["p_hat"][pos], where="post", color=colour, label="estimate k/n", gid=m)
    ax.fill_between(curve["level"], curve["lo"].clip(1e-12), curve["hi"], step="post", color=colour, alpha=0.25,
                    lw=0, label="95 % interval (Clopper-Pearson)", gid=m)  # fmt: skip
    if curve["n_missing"].iloc[0] > 0:
        ax.step(curve["level"], curve["hi_worst"], where="post", ls=":", color=style.GREY,
                label="upper bound, instances left out counted as exceeding")  # fmt: skip
    for level in limits:
        ax.axvline(level, color="k", lw=0.6, ls="--", label="limit")
    ax.set_yscale("log")
    ax.set_ylim(bottom=0.3 * curve["hi"][curve["hi"] > 0].min())  # the k = 0 upper bound, not 1e-12
    ax.set_xlabel(labels.label(m))
    ax.set_ylabel("exceedance probability per instance [–]")
    handles, names = ax.get_legend_handles_labels()
    unique = dict(zip(names, handles, strict=True))
    ax.legend(unique.values(), unique.keys(), fontsize=6.5)


# ---------------------------------------------------------------- convergence


def convergence_section(ctx: Context) -> Section:
    metrics = impact_metrics(ctx)
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.27 * len(metrics), nrows=len(metrics),
                      ncols=2) as (fig, axes):  # fmt: skip
        axes = np.atleast_2d(axes)
        for row, m in zip(axes, metrics, strict=True):
            r = stats.running_statistics(ctx.data.sort_values("instance")[m].to_numpy(dtype=float), q=0.99)
            r.to_csv(ctx.out / f"convergence_{m}.csv", index=False)
            mean = r[(r["n"] >= MIN_CONVERGENCE_N) & np.isfinite(r["mean_lo"]) & np.isfinite(r["mean_hi"])]
            quant = r[np.isfinite(r["q_lo"]) & np.isfinite(r["q_hi"])]
            name = labels.quantity(m)
            panels = ((row[0], mean, ("mean", "mean_lo", "mean_hi"), "running mean"),
                      (row[1], quant, ("quantile", "q_lo", "q_hi"), "running 99 % quantile"))  # fmt: skip
            for ax, part, (y, lo, hi), what in panels:
                if len(part):
                    ax.plot(part["n"], part[y], color=style.color(m), gid=m)
                    ax.fill_between(part["n"], part[lo], part[hi], color=style.color(m), alpha=0.25, lw=0, gid=m)
                else:
                    ax.text(0.5, 0.5, "too few values to bound it", ha="center", transform=ax.transAxes)
                ax.set_xlabel("instances used [count]")
                ax.set_ylabel(f"{what} [{name.unit}]")
                ax.set_title(name.name)
        style.save(fig, ctx.out / "convergence", report=True)
    caption = (
        f"Running mean (left; Student-t 95 % band, from {MIN_CONVERGENCE_N} values on) and running 99 % quantile "
        "(right; order-statistic 95 % band, from the first sample size that bounds it on both sides) against the "
        "number of instances used, in run order. Flat curves with bands as narrow as needed mean the run was long "
        "enough; a band still shrinking fast says more instances would change the answer."
    )
    return Section("Monte-Carlo convergence", "The CSV files `convergence_<metric>.csv` have every sample size.",
                   [Figure("convergence", caption)])  # fmt: skip


# ---------------------------------------------------------------- extremes


def extremes_section(ctx: Context) -> Section:
    rows, refused, fits = [], [], []
    for m in [m for m in (ctx.chosen or EXTREMES) if m in ctx.metrics]:
        fit = stats.fit_extremes(ctx.data[m], kind="gev", parameter_intervals=False)
        if fit["reason"] is not None:
            refused.append(f"{labels.metric_name(m)} (`{m}`): {fit['reason']}")
            continue
        levels = fit["return_levels"].rename(columns={"return_period": "return_period_instances"})
        levels = levels[levels["return_period_instances"] <= MAX_EXTRAPOLATION * fit["n"]]
        levels = levels.assign(extrapolated=levels["return_period_instances"] > fit["n"])
        rows += [{"metric": m} | r | {"n": fit["n"]} | ctx.counts.columns(m) for r in levels.to_dict("records")]
        fits.append((m, fit))
    if rows:
        rl = pd.DataFrame(rows)
        shown = rl.assign(metric=[_h(m) for m in rl["metric"]], level=_intervals(rl["level"], rl["lo"], rl["hi"]),
                          extrapolated=rl["extrapolated"].map({True: "yes", False: "no"}))  # fmt: skip
        text = table(ctx.out, shown[["metric", "return_period_instances", "level", "extrapolated", "n"]],
                     "return_levels", {"return_period_instances": "one instance in T", "level":
                                       "level [95 % profile interval]"}, csv=rl)  # fmt: skip
    else:
        text = "No metric could be fitted."
    if refused:
        text += "\n\nNot fitted: " + "; ".join(refused) + "."
    figures = [Figure("extremes", _extremes_figure(ctx, fits))] if fits else []
    intro = (
        "A parametric extrapolation over the study's population of instances: a GEV distribution fitted by "
        "maximum likelihood to the per-instance peaks, and its return level for T, the level one instance in T "
        "of this population exceeds. The instances differ in their inputs (speed, defect, track), so this is not "
        "a block maximum of one repeated process, and the fitted tail is an assumption beyond the data: a level "
        "for a T beyond the number of values used (`n`) is marked `extrapolated`, and none beyond "
        f"{MAX_EXTRAPOLATION} n is given. Intervals: 95 % profile-likelihood intervals (Coles 2001, §3.3.3; a "
        "dash where the "
        "likelihood does not close); measured coverage (`reports/coverage.md`) 0.93-0.95 for 20-200 values, the "
        "upper bound falling below the true level up to 4.6 % of the time instead of 2.5 %.\n\n"
    )
    return Section("Extreme values", intro + text, figures)


def _extremes_figure(ctx: Context, fits: list) -> str:
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.3, ncols=len(fits)) as (fig, axes):
        for ax, (m, fit) in zip(_panels(axes, len(fits)), fits, strict=True):
            pp = fit["probability_plot"]
            ax.plot(pp["fitted"], pp["empirical"], "o", ms=2.5, color=style.color(m), label="instances", gid=m)
            lim = [min(pp["fitted"].min(), pp["empirical"].min()), max(pp["fitted"].max(), pp["empirical"].max())]
            ax.plot(lim, lim, "-", color="k", lw=0.8, label="GEV fit (1:1)")
            q = labels.quantity(m)
            ax.set_title(q.name)
            ax.set_xlabel(f"fitted GEV quantile [{q.unit}]")
            ax.set_ylabel(f"observed value [{q.unit}]")
            ax.legend()
        style.save(fig, ctx.out / "extremes", report=True)
    return (
        "GEV probability plots: each instance's peak (sorted, at its Gringorten plotting position) against the "
        "fitted GEV's quantile there. Points on the 1:1 line mean the fit describes the data; points bending away "
        "at the top right mean the fitted tail, and so the extrapolated return levels, are in doubt."
    )


# ---------------------------------------------------------------- sensitivity


def _inputs(ctx: Context) -> list[str]:
    """Varying numeric inputs: the sampled ones, then the per-sleeper summaries of random fields.
    A summary that repeats an input (the damaged count, the mean of a field that is a scalar)
    stays in the table with a note: :func:`vict_mc.numerics.stats.rank_sensitivity` leaves it out of the
    regressions. Summaries that are functions of other inputs (:func:`derived`) are left out."""
    data, study = ctx.data, ctx.study
    cand = list(study.random) + [c for c in data.columns if c.startswith("track.") and c not in study.random]
    left = derived(study)
    return [
        c
        for c in dict.fromkeys(cand)
        if c in data and c not in left and pd.api.types.is_numeric_dtype(data[c]) and data[c].nunique() >= 2
    ]


def derived(study) -> set[str]:
    """Per-sleeper summaries fixed by other inputs: the sleeper count (by the spacing), a property
    without a random field of its own, and the ballast pyramid's mass and stiffness (by the
    density and spacing)."""
    from ..model import fields as tf

    fields_random = {name for name, _ in study.layout(0).blocks if name.startswith("track.")}
    pyramid = "ballast_density_kg_m3" in study.base.get("track", {})
    out = set()
    for column, prop in tf.SUMMARY_PROPERTY.items():
        if prop is None or f"track.{prop}" not in fields_random or (pyramid and prop in tf.PYRAMID_PROPERTIES):
            out.add(column)
    return out


def _sensitivity_table(ctx: Context, s: pd.DataFrame, name: str) -> str:
    shown = s.assign(
        input=[_h(c) for c in s["input"]], prcc_boot=_intervals(s["prcc"], s["prcc_boot_lo"], s["prcc_boot_hi"])
    )
    cols = ["input", "spearman", "prcc_boot", "prcc_p", "n", "note"]
    return table(ctx.out, shown[cols], name, {"spearman": "Spearman", "prcc_boot": "PRCC [95 % bootstrap]",
                                              "prcc_p": "PRCC p-value"},
                 floatfmt=".3g", csv=s)  # fmt: skip


def sensitivity_section(ctx: Context) -> Section:
    inputs, outputs = _inputs(ctx), impact_metrics(ctx)
    if not inputs or ctx.counts.ok < len(inputs) + 4:
        return Section("Sensitivity", "No varying inputs (or too few instances) for a sensitivity analysis.")
    text, tornados = "", []
    for y in outputs:
        s = stats.rank_sensitivity(ctx.data, inputs, y, seed=ctx.study.seed).reset_index()
        s["n_failed"], s["n_warned"] = ctx.counts.failed, ctx.counts.warned
        text += f"\n\n**{labels.label(y)}** (`{y}`)\n\n" + _sensitivity_table(ctx, s, f"sensitivity_{y}")
        tornados.append((y, s))
        if ctx.study.design == "saltelli":
            text += _sobol(ctx, y)
    local_text, local = _local_sensitivity(ctx, inputs)
    if local is not None:
        tornados.append((LOCAL_OUTPUT, local))
    figures = [Figure("tornado", _tornado(ctx, tornados))]
    intro = (
        "Spearman rank correlation and partial rank correlation (PRCC) of each varying input with the output "
        "(rows with a failed, warned or non-finite value left out: `n` used, `n_missing` left out in the CSV). "
        "An input whose ranks repeat another's, or a PRCC without degrees of freedom, has no PRCC and a `note` "
        "saying why. PRCC intervals, 95 %: percentile bootstrap over the instances (1000 resamples, re-ranked, "
        "seeded by the study's seed; in the table and the tornado chart); the CSV also has the Fisher-z interval "
        "`prcc_lo`/`prcc_hi`, which assumes normal rank residuals."
    )
    left_out = sorted(c for c in derived(ctx.study) if c in ctx.data and ctx.data[c].nunique() >= 2)
    if left_out:
        intro += (f" Left out as functions of other inputs: {', '.join(f'`{c}`' for c in left_out)} (the sleeper "
                  "count follows from the spacing; the ballast pyramid's mass and stiffness from the density and "
                  "spacing; a mean over sleepers of a property without a random field, from the spacing).")  # fmt: skip
    return Section("Sensitivity", intro + text + local_text, figures)


def scatter_section(ctx: Context) -> Section | None:
    """The sensitivity section's scatter plots: each output against its three inputs of largest
    |PRCC| (the ranking of :func:`sensitivity_section`, without its bootstrap); None where that
    section has no analysis."""
    inputs, outputs = _inputs(ctx), impact_metrics(ctx)
    if not inputs or ctx.counts.ok < len(inputs) + 4:
        return None
    ranked = [(y, stats.rank_sensitivity(ctx.data, inputs, y, n_resamples=0).index.tolist()[:3]) for y in outputs]
    return Section("Sensitivity", "", [Figure("scatter", _scatter(ctx, ranked))])


def _tornado(ctx: Context, tables: list[tuple[str, pd.DataFrame]]) -> str:
    """PRCC bars with their bootstrap intervals, largest on top, a panel per output; an input
    without a PRCC stays in the table only."""
    shown = [(y, s[np.isfinite(s["prcc"].to_numpy(dtype=float))].iloc[::-1]) for y, s in tables]
    heights = [max(len(s), 1) for _, s in shown]
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.028 * sum(heights) + 0.09 * len(shown),
                      nrows=len(shown), gridspec_kw={"height_ratios": heights}) as (fig, axes):  # fmt: skip
        for ax, (y, s) in zip(np.atleast_1d(axes), shown, strict=True):
            prcc, lo, hi = (s[c].to_numpy(dtype=float) for c in ("prcc", "prcc_boot_lo", "prcc_boot_hi"))
            names = [labels.quantity(c).name for c in s["input"]]
            ax.barh(names, prcc, xerr=np.vstack([prcc - lo, hi - prcc]), color=style.color(y, style.OKABE_ITO[4]),
                    ecolor="k", error_kw={"lw": 0.6, "capsize": 1.5}, gid=y)  # fmt: skip
            ax.axvline(0, color="k", lw=0.5)
            ax.set_xlim(-1, 1)
            ax.set_xlabel(f"partial rank correlation with {labels.metric_name(y)} [–]")
        style.save(fig, ctx.out / "tornado", report=True)
    return (
        "Tornado charts: each input's partial rank correlation (PRCC) with the output named under the panel, "
        "with its 95 % bootstrap interval (whiskers), largest on top (the panel of the largest rail-seat force "
        "takes the governing sleeper's own inputs too). A bar whose whiskers cross zero is an input "
        "whose influence the run cannot tell from none; the sign says whether the output rises (+) or falls (−) "
        "with the input, the others held."
    )


def _scatter(ctx: Context, panels: list[tuple[str, list[str]]]) -> str:
    ncols = max(len(x) for _, x in panels)
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.27 * len(panels), nrows=len(panels), ncols=ncols,
                      squeeze=False) as (fig, axes):  # fmt: skip
        for row, (y, xs) in zip(axes, panels, strict=True):
            for ax, x in zip(row, xs, strict=False):
                q = labels.quantity(x, ctx.study)
                ax.plot(q.value(ctx.data[x].to_numpy(dtype=float)), ctx.data[y], "o", ms=2, color=style.color(y),
                        gid=y)  # fmt: skip
                ax.set_xlabel(q.label)
                ax.set_ylabel(labels.label(y))
            for ax in row[len(xs) :]:
                ax.set_visible(False)
        style.save(fig, ctx.out / "scatter", report=True)
    return (
        "Each output against its three inputs of largest |PRCC|, one point an instance: the shape of the "
        "dependence the correlations summarise (a rank correlation sees a monotone trend, not its form)."
    )


def _local_sensitivity(ctx: Context, inputs: list[str]) -> tuple[str, pd.DataFrame | None]:
    """The largest rail-seat force against the study's inputs and the governing sleeper's own
    (its Kp, its spacings to both neighbours, damaged, voided: :data:`LOCAL_INPUTS`), where
    those vary; ("", None) otherwise."""
    data = ctx.data
    local = [c for c in LOCAL_INPUTS if c in data and pd.api.types.is_numeric_dtype(data[c]) and data[c].nunique() >= 2]
    y = LOCAL_OUTPUT
    if not local or y not in data or not finite(data[y]).any() or ctx.counts.ok < len(inputs) + len(local) + 4:
        return "", None
    s = stats.rank_sensitivity(data, inputs + local, y, seed=ctx.study.seed).reset_index()
    s["n_failed"], s["n_warned"] = ctx.counts.failed, ctx.counts.warned
    text = (
        f"\n\n**{labels.label(y)} (`{y}`) and the governing sleeper's own inputs**\n\n"
        f"`{y}` is the largest rail-seat (pad) force of any sleeper of an instance; the sleeper that carried it "
        "is the instance's *governing* sleeper (`governing.sleeper` in instances.parquet, its row of "
        "supports.parquet). Beside the study's inputs, this analysis takes that sleeper's own inputs: "
        f"{'; '.join(f'`{c}` ({_LOCAL[c[len(GOVERNING) :]]})' for c in local)}. These are local, not track "
        "averages; but they are chosen by the response (the sleeper is the one that carried the most), so a "
        "correlation says what the worst-loaded sleeper tends to look like, not that changing one sleeper's "
        "input moves the maximum by as much (a damaged, softer pad sheds load to its neighbours: the "
        f"governing sleeper is rarely a damaged one). Inputs that do not vary here are left out: "
        f"{', '.join(f'`{c}`' for c in LOCAL_INPUTS if c not in local) or 'none'}.\n\n"
        + _sensitivity_table(ctx, s, f"sensitivity_local_{y}")
    )
    return text, s


def _sobol(ctx: Context, y: str) -> str:
    study, counts = ctx.study, ctx.counts
    d, n = len(study.random), study.replicates
    if len(study.points()) != 1:
        return "\n\nSobol indices need a single-point saltelli design."
    values = ctx.data.set_index("instance")[y].reindex(range(study.n_instances)).to_numpy(dtype=float)
    s = stats.sobol_from_outputs(values, d, n, names=list(study.random)).reset_index()
    dropped = int(s["n_missing"].iloc[0])
    shown = s.assign(input=[_h(c) for c in s["input"]], S1=_intervals(s["S1"], s["S1_lo"], s["S1_hi"]),
                     ST=_intervals(s["ST"], s["ST_lo"], s["ST_hi"]))  # fmt: skip
    return (
        f"\n\nSobol indices of **{labels.metric_name(y)}** (first order S1, total ST, bootstrap 95 %), from "
        f"{n - dropped} of {n} design groups (a group = base row j of A, B and every AB_i; {dropped} dropped for "
        f"holding one of the {counts.failed} failed, {counts.warned} warned or {counts.nonfinite.get(y, 0)} "
        "non-finite instances, or a missing one). Per-sleeper fields, damaged and voided selections and random "
        "profiles are an input group that is never swapped: each AB_i row takes its A row's, and B rows have "
        "their own (`Study.noise_row`). So they add no noise to the indices; S1 is each input's first-order "
        "index, ST includes its interactions with that group, and the group's own share is in 1 - ΣS1.\n\n"
        + table(ctx.out, shown[["input", "S1", "ST", "n"]], f"sobol_{y}", {"S1": "S1 [95 %]", "ST": "ST [95 %]"}, csv=s)
    )

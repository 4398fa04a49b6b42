"""``vict-mc report DIR [--out REPORT_DIR]``: a run turned into an answer, numbers and figures.

Reads the run's Parquet tables and writes a self-contained report: ``report.md`` and
``report.html`` (:mod:`vict_mc.reporting.document`: figures embedded, opens in a browser with no
server and prints to PDF), every figure as PNG (:data:`vict_mc.reporting.style.REPORT_DPI`) and
vector PDF, every table as CSV.

The report opens with the answer: what the study asks and its answers with their intervals
(for a Monte-Carlo study the chosen metrics' median and upper quantiles, and the exceedance
probability of every ``[report] limits`` value; for a reliability study pf, β, the risk per
year), then the run's facts, and a contents list. An unfinished run is reported as what it is,
``k of n`` instances, from its first lines on (:mod:`vict_mc.reporting.run_data`).

A Monte-Carlo study's sections (:mod:`vict_mc.reporting.analyses`): every metric with quantile
intervals; distributions; exceedance; convergence; extreme values; sensitivity (Spearman, PRCC,
Sobol for a ``saltelli`` design); statistics along the rail (:mod:`vict_mc.reporting.rail`);
metrics against swept inputs. A study without random inputs lists its cases instead, in one
compact table and one figure per metric group. Which instances count (failed, warned and
non-finite ones are left out and counted) is :mod:`vict_mc.reporting.run_data`'s rule.

The sections are independent, and are computed in worker processes (two on two cores),
forked from this process when that is safe (no other thread started here, no Taichi loaded),
else started from a clean server process; the numbers do not depend on it.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
import threading
import tomllib
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from ..design.random_inputs import random_inputs
from ..design.study import Study, load_run_study
from ..engine.metric_table import summary_metrics
from ..errors import RunError
from ..numerics import stats
from ..running import reliability_run, results, rundir
from . import analyses, labels, rail, style
from . import reliability as report_reliability
from .document import Document, Figure, Section, table, write
from .run_data import Completeness, Context, Counts, completeness, finite, status_class, trusted

__all__ = ["Completeness", "completeness", "load_run", "make_report", "status_class", "trusted", "unfinished"]

HEADLINE_QUANTILES = (0.5, 0.99, 0.999)
"""The quantiles the headline states (each where the sample can bound it)."""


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


def make_report(run_dir: Path, out: Path | None = None, progress: Callable[[str], None] | None = None,
                workers: int | None = None) -> Path:  # fmt: skip
    """Write the report of the run in ``run_dir``; returns the path of report.html.

    ``progress``, if given, is called with each section's title once that section is done.
    ``workers``: processes computing the sections (default: the usable cores, at most four; 1
    computes them here)."""
    run_dir = Path(run_dir)
    pool = _Pool(workers)  # started before anything else runs here: a fork then copies no thread
    try:
        study, df = load_run(run_dir)
        out = Path(out or run_dir / "report")
        out.mkdir(parents=True, exist_ok=True)
        done = completeness(run_dir, study, df["instance"])
        tell = progress or (lambda title: None)
        estimates = reliability_run.load(run_dir)
        if estimates is not None:  # Markov-chain samples, not a sample of the inputs: no statistics of them
            return _reliability_report(out, run_dir, study, df, estimates, done, tell)
        data = trusted(df)
        metrics = [c for c in summary_metrics() if c in data and finite(data[c]).any()]
        supports_path = run_dir / "supports.parquet"
        supports = results.read_dataset(supports_path) if supports_path.exists() else None
        ctx = Context(out, study, df, data, metrics, Counts.of(df, metrics), supports, done)
        doc = Document(f"Report: {study.name}", warnings=done.notes())
        random = bool(study.layout(0).blocks)
        sections = pool.run(_sections(random, study), ctx)  # started now, the headline meanwhile
        doc.headline = (_headline(ctx) if random else _cases_headline(ctx)) + "\n\n" + _facts(ctx, run_dir)
        tell(doc.title)
        for section in sections:
            if section is None:
                continue
            if doc.sections and doc.sections[-1].title == section.title:  # a section computed in parts
                doc.sections[-1].text += section.text
                doc.sections[-1].figures += section.figures
                continue
            if doc.sections:
                tell(doc.sections[-1].title)
            doc.sections.append(section)
        if doc.sections:
            tell(doc.sections[-1].title)
        return write(doc, out)
    finally:
        pool.close()


def unfinished(run_dir: Path) -> list[str]:
    """What the report of a run that did not finish says first (empty for a finished one or a
    reliability run, whose instances are not a fixed design)."""
    if reliability_run.load(Path(run_dir)) is not None:
        return []
    return completeness(Path(run_dir), load_run_study(Path(run_dir))).notes()


def _sections(random: bool, study: Study) -> list[Callable[[Context], Section | None]]:
    """The sections of the report, in the order they are shown."""
    if not random:  # nothing random: each instance is a case of its own, its table and group figures
        return [_random_inputs, _cases, *([_sweeps] if study.sweep and study.per_point > 1 else [])]
    return [_random_inputs, analyses.summary_section, analyses.distributions_section, analyses.exceedance_section,
            analyses.convergence_section, analyses.extremes_section, analyses.sensitivity_section,
            analyses.scatter_section, rail.section,
            *([_sweeps] if study.sweep else [])]  # fmt: skip


# ---------------------------------------------------------------- computing the sections

COST = {analyses.sensitivity_section: 3.0, analyses.distributions_section: 3.0, analyses.extremes_section: 2.5,
        rail.section: 2.0, analyses.exceedance_section: 2.0, analyses.convergence_section: 2.0,
        analyses.scatter_section: 1.5}  # fmt: skip
"""Relative CPU time of the costlier sections (measured on mc_p1p2_risk), to start them first."""


class _Pool:
    """Worker processes for the sections: forked once, before the run's tables are read, when
    this process holds no other thread and no Taichi (a fork copies no lock held elsewhere);
    otherwise from a forkserver that has imported this module. One worker: the sections are
    computed here, in order."""

    def __init__(self, workers: int | None) -> None:
        if workers is None:
            cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
            workers = min(4, cores)
        self.workers, self.executor, self.forked = workers, None, False
        if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
            self.workers = 1
            return
        self.forked = threading.active_count() == 1 and "taichi" not in sys.modules
        if self.forked:  # fork the workers now, while this process is still single-threaded
            self._start("fork")
            for f in [self.executor.submit(int, 0) for _ in range(workers)]:
                f.result()

    def _start(self, method: str) -> None:
        ctx = multiprocessing.get_context(method)
        if method == "forkserver":
            ctx.set_forkserver_preload([__name__])
        self.executor = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)

    def run(self, tasks: list[Callable[[Context], Section | None]], ctx: Context) -> Iterator[Section | None]:
        """Start every task now, the costliest first (:data:`COST`); returns their sections in the
        order of ``tasks``, each as it is done."""
        if self.workers == 1:
            return (task(ctx) for task in tasks)
        if self.executor is None:  # not forked: workers from a server process, started now
            self._start("forkserver")
        order = sorted(range(len(tasks)), key=lambda i: -COST.get(tasks[i], 1.0))
        futures = {i: self.executor.submit(tasks[i], ctx) for i in order}  # the context travels pickled
        return (futures[i].result() for i in range(len(tasks)))

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(cancel_futures=True)


# ---------------------------------------------------------------- the headline


def _question(study: Study, what: str) -> str:
    """What the study asks: its ``[study] description``, or a sentence made from its inputs."""
    own = tomllib.loads(study.text).get("study", {}).get("description")
    if own:
        return str(own).strip()
    inputs = [labels.quantity(name, study).name for name, _ in study.layout(0).blocks]
    how = f"{study.design} design, seed {study.seed}"
    if not inputs:
        swept = ", ".join(labels.quantity(k, study).name for k in study.sweep)
        return f"What {what} come to in {study.n_instances} cases" + (f" of {swept}" if swept else "") + "."
    verb = "is" if len(inputs) == 1 else "are"
    text = (
        f"How large {what} get over {study.n_instances} instances whose {_and(inputs)} {verb} drawn at random ({how})."
    )
    if study.sweep:
        swept = _and([labels.quantity(k, study).name for k in study.sweep])
        text += (f" The instances of the {len(study.points())} grid points of the sweep over {swept} are pooled here; "
                 "the section *Against the swept inputs* gives each point's.")  # fmt: skip
    return text


def _and(words: list[str]) -> str:
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


def _headline(ctx: Context) -> str:
    metrics = analyses.impact_metrics(ctx)
    names = _and([labels.metric_name(m) for m in metrics])
    s = stats.summary(ctx.data, metrics, quantiles=HEADLINE_QUANTILES)
    shown = [q for q in HEADLINE_QUANTILES if np.isfinite(s[f"q{q:g}_hi"]).any() or q < 0.999]
    rows = []
    for m in metrics:
        r = s.loc[m]
        rows.append({"metric": labels.header(m), "n": int(r["n"]),
                     **{f"q{q:g}": analyses.interval(r[f"q{q:g}"], r[f"q{q:g}_lo"], r[f"q{q:g}_hi"])
                        for q in shown}})  # fmt: skip
    heads = {"q0.5": "median [95 %]", "q0.99": "99 % quantile [95 %]", "q0.999": "99.9 % quantile [95 %]"}
    text = [f"**The question.** {_question(ctx.study, names)}", "",
            f"**The answers**, {analyses.PER_INSTANCE} (95 % distribution-free intervals):", "",
            table(ctx.out, pd.DataFrame(rows), None, heads)]  # fmt: skip
    n = int(s["n"].min())
    if not np.isfinite(s["q0.99_hi"]).all():
        text += ["", f"A dash: {n} values cannot bound the 99 % quantile from above (that needs "
                     f"{_needed(0.99)}); the largest value observed is the most the data say."]  # fmt: skip
    if 0.999 not in shown:
        text += ["", f"The 99.9 % quantile is not stated: a 95 % interval of it needs at least {_needed(0.999)} "
                     f"instances (here {n}); the tail beyond the data is the extreme-value section's parametric "
                     "extrapolation."]  # fmt: skip
    rows = [r for r in analyses.exceedance_rows(ctx) if r["method"] == "clopper-pearson"]
    if rows:
        text += ["", "**Exceedance of the study's limits**, per instance (95 % Clopper-Pearson interval):", ""]
        limits = [{"metric": labels.header(r["metric"]), "limit": f"{r['limit']:g}",
                   "instances over it": f"{r['k']} of {r['n']}",
                   "probability [95 %]": analyses.interval(r["p_hat"], r["lo_95"], r["hi_95"]),
                   "worst case [upper 95 %]": f"{r['p_worst']:.3g} [{r['hi_95_worst']:.3g}]"}
                  for r in rows]  # fmt: skip
        text.append(table(ctx.out, pd.DataFrame(limits), None))
    return "\n".join(text)


def _needed(q: float) -> int:
    """The fewest values whose largest bounds the q-quantile from above at 95 % (two-sided)."""
    return int(np.ceil(np.log(0.025) / np.log(q)))


def _cases_headline(ctx: Context) -> str:
    metrics = analyses.impact_metrics(ctx)
    names = _and([labels.metric_name(m) for m in metrics])
    ok = ctx.data[finite(ctx.data[metrics[0]])] if metrics else ctx.data
    text = [f"**The question.** {_question(ctx.study, names)}", ""]
    for m in metrics:
        v = ok[m]
        if len(v):
            lo, hi = ok.loc[v.idxmin()], ok.loc[v.idxmax()]
            where = f" (least at {_case(ctx, lo)}, largest at {_case(ctx, hi)})" if ctx.study.sweep else ""
            text.append(f"- {labels.metric_name(m)}: {v.min():.4g} to {v.max():.4g} {labels.quantity(m).unit}{where}.")
    text += ["", "No input is random: each instance is one case, and no probability or quantile over them is "
                 "stated (it would pool different cases)."]  # fmt: skip
    return "\n".join(text)


def _case(ctx: Context, row: pd.Series) -> str:
    """A case by its swept values: ``80 km/h, 3 damaged fastenings``."""
    return ", ".join(labels.value_text(k, row[k], ctx.study) for k in ctx.study.sweep)


def _facts(ctx: Context, run_dir: Path) -> str:
    c, done = ctx.counts, ctx.done
    manifest = rundir.manifest(run_dir) or {}
    code = manifest.get("code", {})
    run = f"{c.total} instances" if done.complete else f"{done.done} of {done.total} instances (unfinished)"
    facts = [
        f"{run}: {c.ok} ok, {c.warned} warned, {c.failed} failed (invalid or diverged); design `{ctx.study.design}`, "
        f"seed {ctx.study.seed}.",
        "Warned and failed instances are left out of every estimate and counted beside it (`n_warned`, "
        "`n_failed`), as are ok instances whose metric is NaN or infinite (`n_nonfinite`); `n` is the number of "
        "values used.",
    ]
    bad = {m: k for m, k in c.nonfinite.items() if k}
    if bad:
        facts.append("Non-finite values left out: " + ", ".join(f"{labels.metric_name(m)} (`{m}`) {k}"
                                                                 for m, k in bad.items()) + ".")  # fmt: skip
    if manifest.get("code_sha256"):
        versions = ", ".join(f"{k} {v}" for k, v in code.items() if k != "files_sha256")
        facts.append(f"Code: `{manifest['code_sha256'][:12]}` ({versions}).")
    machine = manifest.get("machine") or manifest.get("timing", {}).get("machine")
    facts.append(f"Machine: {machine}." if machine else "Machine: not recorded by this run.")
    facts.append(f"Run finished (last part written): {_finished(run_dir)}.")
    return "**The run.** " + " ".join(facts)


def _finished(run_dir: Path) -> str:
    parts = list(results.part_files(run_dir / "instances.parquet").values())
    if not parts:
        return "unknown"
    stamp = max(p.stat().st_mtime for p in parts)
    return datetime.fromtimestamp(stamp, UTC).strftime("%Y-%m-%d %H:%M UTC")


# ---------------------------------------------------------------- sections of every report


def _random_inputs(ctx: Context) -> Section:
    rows = random_inputs(ctx.study)
    if not rows:
        return Section("Random inputs", "None: every instance of a grid point is the same.")
    df = pd.DataFrame(rows)
    shown = df.assign(input=[labels.header(k) if labels.quantity(k, ctx.study).unit else f"`{k}`"
                             for k in df["input"]])  # fmt: skip
    text = ("Every random input, with its scope (`site`: fixed over a site's life, met alike by every pass over it; "
            "`pass`: drawn anew at each vehicle pass), its distribution as the study gives it (in the study file's "
            "units), and the standard-normal coordinates of u it takes (per-sleeper fields and selections: one a "
            "sleeper slot; random profiles: two a wave).\n\n"
            + table(ctx.out, shown[["input", "scope", "u", "distribution"]], "random_inputs", {"u": "coordinates of u"},
                    csv=df))  # fmt: skip
    return Section("Random inputs", text)


# ---------------------------------------------------------------- studies without random inputs

GROUPS = (("forces", "kN"), ("accelerations", "g"), ("deflections", "mm"), ("times", "ms"))
"""Metric groups of the compact case report, by the unit they share (one figure each)."""


def _groups(metrics: list[str]) -> list[tuple[str, list[str]]]:
    out = []
    for name, unit in GROUPS:
        members = [m for m in metrics if labels.quantity(m).unit == unit]
        if members:
            out.append((name, members))
    return out


def _cases(ctx: Context) -> Section:
    """Every instance's metrics, for a study without random inputs: its instances are different
    cases (grid points), so no statistic over them is a statistic of anything. With several
    wheels' P1/P2 (a train), a table of them by wheel; with sleeper peaks, their profile along
    the rail."""
    study, df = ctx.study, ctx.df.sort_values("instance")
    columns = ["instance", *study.sweep, "status", *ctx.metrics]
    df[[c for c in columns if c in df]].to_csv(ctx.out / "instances.csv", index=False)
    names = [", ".join(labels.value_text(k, r[k], study) for k in study.sweep) or f"instance {r['instance']}"
             for _, r in df.iterrows()]  # fmt: skip
    compact = pd.DataFrame({"metric": [labels.header(m) for m in ctx.metrics]})
    for name, (_, r) in zip(names, df.iterrows(), strict=True):
        compact[name] = [r[m] if r["status"] == "ok" else np.nan for m in ctx.metrics]
    text = ("No input is random, so each instance is a case of its own (a grid point of the sweep): "
            "distributions, exceedance, convergence, extremes and sensitivity would pool different cases and are "
            "left out. Every case's metrics (one column a case; a dash for a failed or warned one):\n\n"
            + table(ctx.out, compact, None)
            + "\n\nAll values, one row an instance: [`instances.csv`](instances.csv).")  # fmt: skip
    failed = df[df["status"] != "ok"]
    if len(failed):
        text += "\n\nNot ok: " + "; ".join(f"instance {r['instance']}: {r['status']}" for _, r in failed.iterrows())
    wheels = sorted({int(c[4:-3]) for c in df if c.startswith("p1_w") and c.endswith("_kN")})
    if len(wheels) > 4:
        rows = [{"instance": r["instance"], **{k: r[k] for k in study.sweep}, "wheel": j,
                 "p1_kN": r[f"p1_w{j}_kN"], "p2_kN": r[f"p2_w{j}_kN"]}
                for _, r in df.iterrows() for j in wheels]  # fmt: skip
        w = pd.DataFrame(rows)
        shown = w.pivot_table(index="wheel", columns="instance", values=["p1_kN", "p2_kN"], dropna=False)
        shown.columns = [f"{labels.metric_name(m)}, {names[list(df['instance']).index(i)]}" for m, i in shown.columns]
        text += ("\n\nP1 and P2 of every wheelset of the train [kN] (a dash for a wheel that did not meet the "
                 "defect):\n\n" + table(ctx.out, shown.reset_index(), "wheels", csv=w))  # fmt: skip
    figures = []
    if ctx.supports is not None and "rail_seat_force_max_kN" in ctx.supports:
        figures.append(_sleeper_profile(ctx, df, names))
    if study.sweep and study.per_point == 1 and df[next(iter(study.sweep))].nunique() > 1:
        tab = stats.sweep_summary(ctx.data, list(study.sweep), ctx.metrics)
        figures += [_group_figure(ctx, tab, name, members) for name, members in _groups(ctx.metrics)]
    return Section("Every case", text, figures)


def _sleeper_profile(ctx: Context, df: pd.DataFrame, names: list[str]) -> Figure:
    """Each case's sleeper peaks of rail-seat force along the rail, one line a case."""
    supports, defects = ctx.supports, rail.defects_on_rail(ctx.study)
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.32) as (fig, ax):
        for i, (name, (_, r)) in enumerate(zip(names, df.iterrows(), strict=True)):
            s = supports[supports["instance"] == r["instance"]]
            ax.plot(s["x_m"], s["rail_seat_force_max_kN"], ".-", ms=3, lw=0.8, label=name,
                    color=style.OKABE_ITO[i % 8])  # fmt: skip
        for kind, x in defects:
            ax.axvline(x, color="k", ls=":", lw=0.8, label=kind)
        ax.set_xlabel(labels.label("x_m", table="supports"))
        ax.set_ylabel(labels.label("rail_seat_force_max_kN", table="supports"))
        ax.set_ylim(bottom=0)
        if len(ax.lines) > 1:
            ax.legend(ncols=2)
        style.save(fig, ctx.out / "along_rail", report=True)
    return Figure("along_rail", "The largest rail-seat (pad) force each sleeper carried during the run, along "
                  "the rail (`supports.parquet`), one line a case; the dotted line marks the defect. Read it for "
                  "how far from the defect the sleepers feel it, and which sleeper carries most.")  # fmt: skip


def _sweeps(ctx: Context) -> Section:
    """The metrics against the swept inputs: one compact table, and one figure per metric group
    (forces, accelerations, deflections, times) with a line per metric."""
    study, data = ctx.study, ctx.data
    swept = list(study.sweep)
    tab = stats.sweep_summary(data, swept, ctx.metrics)
    cls_ = status_class(ctx.df["status"])
    per_point = (
        pd.DataFrame({"n_failed": cls_ == "failed", "n_warned": cls_ == "warned"})
        .groupby([ctx.df[c] for c in swept], dropna=False).sum().reset_index()
    )  # fmt: skip
    tab = tab.merge(per_point, on=swept, how="left")
    tab.to_csv(ctx.out / "sweep_summary.csv", index=False)
    wide = tab.pivot_table(index="metric", columns=swept, values="mean", sort=False)
    keys = [key if isinstance(key, tuple) else (key,) for key in wide.columns]
    wide.columns = [", ".join(labels.value_text(k, v, study) for k, v in zip(swept, key, strict=True)) for key in keys]
    wide.index = [labels.header(m) for m in wide.index]
    what = (
        "One instance a grid point: its values"
        if study.per_point == 1
        else (f"Mean over the {study.per_point} replicates of each grid point (the CSV has their 5-95 % band)")
    )
    text = (what + "; `n_missing` instances of a grid point left out (`n_failed` failed, `n_warned` warned, the "
            "rest non-finite; all in the CSV).\n\n" + table(ctx.out, wide.reset_index(names="metric"), None)
            + "\n\nAll values: [`sweep_summary.csv`](sweep_summary.csv).")  # fmt: skip
    figures = []
    if len(tab[swept[0]].unique()) > 1:
        figures = [_group_figure(ctx, tab, name, members) for name, members in _groups(ctx.metrics)]
    return Section("Against the swept inputs", text, figures)


MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*")


def _group_figure(ctx: Context, tab: pd.DataFrame, name: str, members: list[str]) -> Figure:
    study = ctx.study
    swept = list(study.sweep)
    x = swept[0]
    qx = labels.quantity(x, study)
    unit = labels.quantity(members[0]).unit
    others = tab.groupby(swept[1:]) if len(swept) > 1 else [((), tab)]
    others = list(others)[:4]
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.3 + 0.03 * math.ceil(len(members) / 4), ncols=len(others),
                      squeeze=False) as (fig, axes):  # fmt: skip
        for ax, (key, part) in zip(axes[0], others, strict=True):
            for i, m in enumerate(members):
                t = part[part["metric"] == m].sort_values(x)
                ax.plot(qx.value(t[x].to_numpy(dtype=float)), t["mean"], "-", marker=MARKERS[i % len(MARKERS)],
                        color=style.color(m, style.OKABE_ITO[i % 8]), label=labels.metric_name(m), gid=m)  # fmt: skip
                if study.per_point > 1 and "q0.05" in t:
                    ax.fill_between(qx.value(t[x].to_numpy(dtype=float)), t["q0.05"], t["q0.95"], alpha=0.2, lw=0,
                                    color=style.color(m, style.OKABE_ITO[i % 8]), gid=m)  # fmt: skip
            ax.set_xlabel(qx.label)
            ax.set_ylabel(f"{name} [{unit}]")
            if unit == "g" and (part.loc[part["metric"].isin(members), "mean"] > 0).all():
                ax.set_yscale("log")
            else:
                ax.set_ylim(bottom=min(0.0, float(np.nanmin(part.loc[part["metric"].isin(members), "mean"]))))
            if key != ():
                keys = key if isinstance(key, tuple) else (key,)
                ax.set_title(", ".join(labels.value_text(k, v, study) for k, v in zip(swept[1:], keys, strict=True)))
        handles, names = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, names, loc="outside lower center", ncols=min(4, len(members)), fontsize=6.5)
        style.save(fig, ctx.out / f"sweep_{name}", report=True)
    band = ", with the 5-95 % band of the replicates" if study.per_point > 1 else ""
    axis = "a log axis: accelerations span decades" if ax.get_yscale() == "log" else "an axis from zero"
    return Figure(f"sweep_{name}", f"The {name} metrics [{unit}] against {qx.name}, one line a metric{band}, on "
                  f"{axis}. The table above has the numbers.")  # fmt: skip


# ---------------------------------------------------------------- reliability


def _reliability_report(out: Path, run_dir: Path, study: Study, df: pd.DataFrame, estimates: list[dict],
                        done: Completeness, tell: Callable[[str], None]) -> Path:  # fmt: skip
    n = sum(reliability_run.instances(e) for e in estimates)
    ctx = Context(out, study, df, trusted(df), [], Counts.of(df, []), None, done)
    doc = Document(f"Report: {study.name}")
    doc.headline = (report_reliability.headline(estimates, study) + "\n\n**The run.** "
                    f"Reliability analysis, {len(estimates)} grid point(s), {n} instances, seed {study.seed}; "
                    "estimates also in `reliability.json` of the run.")  # fmt: skip
    tell(doc.title)
    doc.sections.append(_random_inputs(ctx))
    tell("Random inputs")

    def save(fig, name: str) -> Path:
        style.save(fig, out / name, report=True)
        return out / name

    text, figures = report_reliability.section(estimates, study, lambda d, name: table(out, d, name), save)
    doc.sections.append(Section("Reliability", text, [Figure(Path(f).name, report_reliability.caption(Path(f).name))
                                                      for f in figures]))  # fmt: skip
    tell("Reliability")
    return write(doc, out)

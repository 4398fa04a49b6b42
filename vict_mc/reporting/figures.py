"""Figure sets: run every study of a folder and draw the figure its ``[report]`` asks for.

``vict-mc figures studies/zhai1997 --out reports/zhai1997`` runs each study (resuming what is
already there), writes ``<name>.png`` (300 dpi), ``<name>.pdf`` and ``<name>.csv`` per study,
and a ``README.md`` that compares each figure with what Zhai & Cai (1997) state, with every
number of ours computed from the runs.

``[report] figure = "sweep"``: metrics ``y`` against the swept input ``x`` (with the 5-95 %
band of the replicates when there are several). ``figure = "histories"``: the history
``channel`` of every instance, against the time since wheelset 1 reached the first discrete
defect (or the time since the start without one), in ``window_ms``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from ..design.study import Study, load_study
from ..engine.metrics import lowpass_zero_phase
from ..model.assembly import assemble
from ..running import results, runner
from . import labels, style


def run_study(study: Study, out: Path, restart: bool = False) -> Path:
    """Run (or resume, unless ``restart``) a study into ``out/runs/<name>``."""
    run_dir = out / "runs" / study.name
    runner.run(study, run_dir, quiet=True, restart=restart)
    return run_dir


MARKERS = ("o", "s", "^", "v", "D")
"""Markers of the metrics of one panel, in order (colour tells them apart too)."""


def _width(study: Study) -> float:
    """The figure's width: ``[report] width`` (``single``, ``one-and-a-half`` or ``double`` column)."""
    return style.WIDTHS[study.report.get("width", "single")]


def sweep_figure(study: Study, df: pd.DataFrame, stem: Path) -> pd.DataFrame:
    """Metrics ``y`` against the swept input ``x``, one panel per unit; every y axis from zero
    (a change of a few per cent reads as one)."""
    rep = study.report
    x, ys = rep["x"], list(rep["y"])
    ok = df[results.has_metrics(df["status"])]
    grouped = ok.groupby(x)[ys]
    mean, lo, hi = grouped.mean(), grouped.quantile(0.05), grouped.quantile(0.95)
    qx = labels.quantity(x, study)
    xs = qx.value(mean.index.to_numpy(dtype=float))
    panels = _panels(ys)  # one axis per unit: never two units on one axis
    aspect = 0.75 if len(panels) == 1 else 0.55 * len(panels)
    with style.figure(width=_width(study), aspect=aspect, nrows=len(panels), sharex=True) as (fig, axes):
        axes = np.atleast_1d(axes)
        for ax, (ylabel, names) in zip(axes, panels, strict=True):
            for i, (y, name) in enumerate(names):
                color = style.color(y, style.OKABE_ITO[2 + ys.index(y) % 6])
                marker = {"p1_kN": "o", "p2_kN": "s"}.get(y, MARKERS[i % len(MARKERS)])  # P1 and P2 as everywhere
                ax.plot(xs, mean[y], "-", marker=marker, color=color, label=name, gid=y)
                if study.replicates > 1:
                    ax.fill_between(xs, lo[y], hi[y], color=color, alpha=0.25, lw=0, gid=y)
            ax.set_ylabel(ylabel)
            if float(np.nanmin(lo[[y for y, _ in names]].to_numpy())) >= 0:
                ax.set_ylim(bottom=0)
            if len(names) > 1:
                ax.legend()
            ax.set_xscale(rep.get("xscale", "linear"))
        if rep.get("xscale") == "log":
            style.log_ticks(axes[-1])
        axes[-1].set_xlabel(qx.label)
        style.save(fig, stem)
    table = mean.add_suffix("_mean").join(lo.add_suffix("_q05")).join(hi.add_suffix("_q95")).reset_index()
    table.to_csv(stem.with_suffix(".csv"), index=False)
    return table


def _panels(ys: list[str]) -> list[tuple[str, list[tuple[str, str]]]]:
    """The columns grouped by unit, in order: (axis label, [(column, legend name)]) per panel.
    Columns sharing a unit share an axis labelled with it ("force [kN]" for forces)."""
    groups: dict[str, list[tuple[str, str]]] = {}
    for y in ys:
        q = labels.quantity(y)
        groups.setdefault(q.unit, []).append((y, q.name))
    out = []
    for unit, names in groups.items():
        if len(names) == 1:
            out.append((labels.label(names[0][0]), names))
        else:
            what = "force" if unit == "kN" else "acceleration" if unit == "g" else "value"
            out.append((f"{what} [{unit}]", [(y, n.removesuffix(" force")) for y, n in names]))
    return out


def _t_ref(study: Study, i: int) -> float:
    m = assemble(study.instance(i).case)
    return m.passages[0].travel_m / m.v if m.passages else 0.0


FORCE_STYLES = (
    ("-", "None", "wheel/rail force"),
    ("--", "None", "low-pass filtered (the P2 filter)"),
    (":", "None", "P2 (the filtered force's peak)"),
    ("None", "v", "P1 (the first contact peak)"),
)
"""How a force history is drawn, (line style, marker, what it is): one legend entry each."""


ACC_CUTOFF_HZ = 100.0
"""Cut-off of the low-pass line drawn over an acceleration history [Hz] (the P2 filter's: the
wheel's passage, without the rail's own vibration above it)."""


ACC_STYLES = (("-", "None", "as recorded (thin)", 0.25),
              ("-", "None", f"low-pass filtered, {ACC_CUTOFF_HZ:g} Hz (bold)", 1.2))  # fmt: skip
"""How an acceleration history is drawn: the trace as recorded (its rail vibration near 1 kHz
makes a band over a passage of 100 ms and more) and its low-pass line."""


def _style_legend(fig, styles) -> None:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="k" if ls == "-" else style.GREY, ls=ls, marker=mk, ms=4, lw=lw[0] if lw else 1)
               for ls, mk, _, *lw in styles]  # fmt: skip
    fig.legend(handles, [what for _, _, what, *_ in styles], loc="outside upper center", ncols=2, fontsize=6.5)


def _channel_quantity(ch: str):
    return labels.quantity(ch, table="histories")


def history_figure(study: Study, df: pd.DataFrame, hist: pd.DataFrame, stem: Path) -> pd.DataFrame:
    """The history ``channel`` (or channels, one panel each) of every instance against the time
    since wheelset 1 reached the first discrete defect; each channel in its registry unit
    (accelerations in g, deflections in mm). A force channel also shows its low-pass filtered
    force (the P2 filter), P2 and P1, with a legend for those line styles; an acceleration is
    drawn thin over its low-pass envelope, so that a trace of many cycles stays readable."""
    rep = study.report
    channels = rep["channel"] if isinstance(rep["channel"], list) else [rep["channel"]]
    lo_ms, hi_ms = rep.get("window_ms", [-math.inf, math.inf])
    label_col = next(iter(study.sweep), None)
    case = study.case()
    opts = case.metrics
    rows = []
    forces = any(ch.startswith("force_") for ch in channels)
    with style.figure(width=_width(study), aspect=0.45 * len(channels) + 0.3 + 0.1 * forces, nrows=len(channels),
                      sharex=True) as (fig, axes):  # fmt: skip
        axes = np.atleast_1d(axes)
        for k, (i, g) in enumerate(hist.groupby("instance")):
            t = (g["t_s"].to_numpy() - _t_ref(study, i)) * 1e3
            keep = (t >= lo_ms) & (t <= hi_ms)
            value = df.loc[df["instance"] == i, label_col].iloc[0] if label_col else i
            name = style.value_label(label_col, value, study) if label_col else f"instance {i}"
            colour = style.OKABE_ITO[k % len(style.OKABE_ITO)]
            for ax, ch in zip(axes, channels, strict=True):
                q = _channel_quantity(ch)
                ax.set_ylabel(q.label)
                y = q.value(g[ch].to_numpy())
                rows.append({"instance": i, "channel": ch, "max": float(np.max(g[ch].to_numpy()[keep]))})
                dt = float(np.diff(g["t_s"].to_numpy()).mean()) if len(t) > 1 else math.nan
                if "_acc" in ch and len(t) > 1:  # a thin trace as recorded under its low-pass line
                    ax.plot(t[keep], y[keep], "-", color=colour, lw=0.25, alpha=0.5)
                    low = lowpass_zero_phase(y, dt, ACC_CUTOFF_HZ, 4)
                    ax.plot(t[keep], low[keep], "-", color=colour, lw=1.2, label=name)
                    continue
                ax.plot(t[keep], y[keep], "-", color=colour, label=name)
                if ch.startswith("force_") and len(t) > 1:
                    low = lowpass_zero_phase(g[ch].to_numpy() * 1e3, dt, opts.p2_cutoff_hz, opts.p2_filter_order) / 1e3
                    ax.plot(t[keep], low[keep], "--", color=colour, lw=0.6)
                    sel = df["instance"] == i
                    p1_ms = df.loc[sel, "p1_time_ms"].iloc[0] if "p1_time_ms" in df else math.nan
                    if math.isfinite(p1_ms):  # P1 where it happens
                        ax.plot([p1_ms], [df.loc[sel, "p1_kN"].iloc[0]], "v", color=colour, ms=3)
                    ax.axhline(df.loc[sel, "p2_kN"].iloc[0], color=colour, lw=0.4, ls=":")
        defect = any(getattr(x, "discrete", False) for x in case.irregularities)
        axes[-1].set_xlabel("time since wheelset 1 reached the defect [ms]" if defect else "time [ms]")
        if forces:  # one column at the top right, where the forces have fallen back
            axes[-1].legend(loc="upper right", fontsize=6.5)
        else:
            axes[-1].legend(ncols=2 if len(df) > 4 else 1)  # the last panel: the most room
        if forces:
            _style_legend(fig, FORCE_STYLES)
        elif any("_acc" in ch for ch in channels):
            _style_legend(fig, ACC_STYLES)
        style.save(fig, stem)
    table = pd.DataFrame(rows)
    table.to_csv(stem.with_suffix(".csv"), index=False)
    return table


# ---- what each figure shows, in numbers: the study's [report] summary ----


def _metric(col: str) -> tuple[str, str]:
    """A table column's metric name and unit: ``p2_kN_mean`` -> ("P2 force", "kN")."""
    q = labels.quantity(col.removesuffix("_mean"))
    return q.name, q.unit


def _at(study: Study, x: str, value: float) -> str:
    """``x = value`` in words: ``unsprung mass per axle = 3500 kg``."""
    return f"{labels.quantity(x, study).name} = {labels.value_text(x, value, study)}"


def _monotone(t: pd.DataFrame, col: str) -> str:
    d = np.diff(t[col].to_numpy())
    trend = "rises monotonically" if np.all(d > 0) else "falls monotonically" if np.all(d < 0) else "is not monotonic"
    name, unit = _metric(col)
    return f"{name} {trend}, {t[col].iloc[0]:.4g} to {t[col].iloc[-1]:.4g} {unit}"


def _trend(study: Study, t: pd.DataFrame, x: str, ys: list[str]) -> str:
    return "; ".join(_monotone(t, f"{y}_mean") for y in ys) + "."


def _crossing(study: Study, t: pd.DataFrame, x: str, ys: list[str]) -> str:
    """Where the second y first exceeds the first (interpolated), and their growth rates' ratio."""
    a, b = (t[f"{y}_mean"].to_numpy() for y in ys[:2])
    first, second = (labels.metric_name(y) for y in ys[:2])
    xs, gap = t[x].to_numpy(dtype=float), b - a
    up = np.flatnonzero((gap[:-1] <= 0) & (gap[1:] > 0))
    if len(up):
        i = up[0]
        at = xs[i] + (xs[i + 1] - xs[i]) * -gap[i] / (gap[i + 1] - gap[i])
        cross = (f"{second} exceeds {first} from {_at(study, x, xs[i + 1])} on the grid (crossing at about "
                 f"{labels.value_text(x, at, study)})")  # fmt: skip
    else:
        name = labels.quantity(x, study).name
        cross = f"{second} exceeds {first} at every {name}" if gap[0] > 0 else f"{second} stays below {first}"
    slope = np.polyfit(xs, b, 1)[0] / np.polyfit(xs, a, 1)[0]
    return f"{cross}; {second} grows {slope:.2g}x as fast as {first} (linear fits)."


def _minimum(study: Study, t: pd.DataFrame, x: str, ys: list[str]) -> str:
    return "; ".join(f"{labels.metric_name(y)} is lowest at {_at(study, x, t[x].iloc[int(t[f'{y}_mean'].idxmin())])}"
                     for y in ys) + "."  # fmt: skip


def _change(study: Study, t: pd.DataFrame, x: str, ys: list[str]) -> str:
    def pct(y: str) -> str:
        v = t[f"{y}_mean"]
        return f"{labels.metric_name(y)} changes by {100 * (v.iloc[-1] / v.iloc[0] - 1):+.1f} %"

    return (f"From {_at(study, x, t[x].iloc[0])} to {labels.value_text(x, t[x].iloc[-1], study)}: "
            + ", ".join(pct(y) for y in ys) + ".")  # fmt: skip


def _peaks(study: Study, t: pd.DataFrame) -> str:
    parts = []
    for ch, v in t.groupby("channel")["max"]:
        q = labels.quantity(ch, table="histories")
        parts.append(f"{q.name}: peak {q.value(v.min()):.4g} to {q.value(v.max()):.4g} {q.unit}")
    return "; ".join(parts) + "."


def _ratio(study: Study, t: pd.DataFrame) -> str:
    """Each channel's peak in the last instance against the first."""
    parts = []
    for ch, g in t.groupby("channel", sort=False):
        v = g["max"].to_numpy()
        parts.append(f"{labels.quantity(ch, table='histories').name} peak {100 * (v[-1] / v[0] - 1):+.0f} %")
    return "last instance against the first: " + ", ".join(parts) + "."


SWEEP_SUMMARIES = {"trend": _trend, "crossing": _crossing, "minimum": _minimum, "change": _change}
"""``[report] summary`` of a sweep figure: what its "Numbers" line says (default ``trend``)."""
HISTORY_SUMMARIES = {"peaks": _peaks, "ratio": _ratio}
"""``[report] summary`` of a histories figure (default ``peaks``)."""


def summary_text(study: Study, table: pd.DataFrame) -> str:
    """The figure's numbers in one line, by the study's ``[report] summary`` (a name or a list)."""
    rep = study.report
    names = rep.get("summary", "trend" if rep.get("figure", "sweep") == "sweep" else "peaks")
    names = names if isinstance(names, list) else [names]
    if rep.get("figure", "sweep") == "histories":
        return " ".join(HISTORY_SUMMARIES[n](study, table) for n in names)
    return " ".join(SWEEP_SUMMARIES[n](study, table, rep["x"], list(rep["y"])) for n in names)


def figure_set(folder: Path, out: Path, progress: Callable[[str], None] = print, restart: bool = False) -> Path:
    """Run and draw every study in ``folder``; returns the README path. The runs in ``out/runs``
    resume, unless ``restart``; after a change to the code resuming them is refused (their code
    hash differs, :func:`vict_mc.running.runner.prepare`) and ``restart`` runs them again."""
    out.mkdir(parents=True, exist_ok=True)
    sections = []
    for path in sorted(Path(folder).glob("*.toml")):
        study = load_study(path)
        run_dir = run_study(study, out, restart)
        df = results.read_dataset(run_dir / "instances.parquet")
        stem = out / study.name
        if study.report.get("figure", "sweep") == "histories":
            hist = results.read_dataset(run_dir / "histories.parquet")
            table = history_figure(study, df, hist, stem)
        else:
            table = sweep_figure(study, df, stem)
        claim = study.report.get("claim")
        sections.append(
            f"## {study.report.get('caption', study.name)}\n\n![{study.name}]({stem.name}.png)\n\n"
            f"Study: `{path}`; data: [`{stem.name}.csv`]({stem.name}.csv), "
            f"vector: [`{stem.name}.pdf`]({stem.name}.pdf).\n\n"
            + (f"- **Stated:** {claim}\n" if claim else "")
            + f"- **Here:** {summary_text(study, table)}\n"
        )
        progress(f"{study.name}: {len(df)} instances -> {stem}.png")
    readme = out / "README.md"
    readme.write_text(_readme_head(folder) + "\n".join(sections) + _readme_tail(folder))
    return readme


INTRO, NOTES = "figures_intro.md", "figures_notes.md"
"""Optional files of a study folder: the README's opening text, and its closing notes."""


def _readme_head(folder: Path) -> str:
    made = f"Generated by `vict-mc figures {folder} --out <this folder>` (do not edit by hand)."
    intro = Path(folder) / INTRO
    if intro.exists():
        return intro.read_text().rstrip() + f"\n\n{made}\n\n"
    return f'# Figures of `{folder}`\n\n{made} Every number under "Here" is computed from the runs in `runs/`.\n\n'


def _readme_tail(folder: Path) -> str:
    notes = Path(folder) / NOTES
    return "\n" + notes.read_text() if notes.exists() else ""

"""Quick-look figures of one simulation or one run, for notebooks (``Simulation.plot``,
``Run.plot``, ``Run.plot_along_rail`` call these). Each returns its matplotlib Figure, drawn in
the report's house style (:mod:`vict_mc.reporting.style`: its sizes, palette and axis labels);
``style.save(fig, stem)`` writes it as the report's figures are written.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats as sps

from ..numerics import stats
from . import labels, style
from .rail import along_rail as along_rail_table
from .run_data import trusted


def wheel_forces(histories: pd.DataFrame, row: dict, impacts: dict[int, list[float]],
                 p2_filter: tuple[float, int] | None = None):  # fmt: skip
    """Every wheel's wheel/rail force against time, with the instance's P1 and P2 marked.

    Parameters
    ----------
    histories : pandas.DataFrame
        The instance's histories: ``t_s`` and ``force_wK_kN`` per wheel K.
    row : dict
        Its row of ``instances.parquet`` (``p1_kN``, ``p1_time_ms``, ``p2_kN``, ``p2_time_ms``,
        ``impact_wheel``, ``dt_s``).
    impacts : dict
        For each wheel number, the times [s] at which it reaches a defect (P1 and P2 are timed
        from the one of the impact wheel's passages where P1 was measured).
    p2_filter : (cutoff_hz, order), optional
        The P2 low-pass filter: the impact wheel's filtered force is drawn dashed beside it.
    """
    from ..engine.metrics import lowpass_zero_phase

    wheels = sorted(int(c[len("force_w") : -len("_kN")]) for c in histories if c.startswith("force_w"))
    time = labels.quantity("t_s", table="histories")  # in ms, as every history figure
    t = histories["t_s"].to_numpy()
    impact = int(row.get("impact_wheel", 0))
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.4) as (fig, ax):
        for k, colour in zip(wheels, style.OKABE_ITO, strict=False):
            ax.plot(time.value(t), histories[f"force_w{k}_kN"], color=colour, lw=0.8, label=f"wheelset {k}")
        if impact in wheels and np.isfinite(row.get("p1_kN", np.nan)):
            force = histories[f"force_w{impact}_kN"].to_numpy()
            t_ref = _passage(t, force, impacts.get(impact, []), row)
            if p2_filter is not None and len(force) > 3 * (p2_filter[1] + 1):
                slow = lowpass_zero_phase(force, row["dt_s"], *p2_filter)
                ax.plot(time.value(t), slow, "--", color="0.35", lw=0.8,
                        label=f"wheelset {impact}, low-passed at {p2_filter[0]:g} Hz")  # fmt: skip
            ax.plot(time.value(t_ref + row["p1_time_ms"] * 1e-3), row["p1_kN"], "v", color=style.color("p1_kN"),
                    ms=5, label=f"P1 = {row['p1_kN']:.1f} kN", gid="p1_kN")  # fmt: skip
            ax.plot(time.value(t_ref + row["p2_time_ms"] * 1e-3), row["p2_kN"], "o", mfc="none",
                    color=style.color("p2_kN"), ms=5, label=f"P2 = {row['p2_kN']:.1f} kN", gid="p2_kN")  # fmt: skip
        ax.set_xlabel(time.label)
        ax.set_ylabel(labels.label("force_kN", table="histories"))
        ax.legend(ncols=2)
        return fig


def _passage(t: np.ndarray, force: np.ndarray, starts: list[float], row: dict) -> float:
    """The reference time of the passage whose P1 the row reports: the one whose P1 instant
    carries a force closest to P1 (P1 is a sample of the force, not a filtered value)."""
    if not starts:
        return float("nan")

    def miss(t_ref: float) -> float:
        return abs(np.interp(t_ref + row["p1_time_ms"] * 1e-3, t, force) - row["p1_kN"])

    return min(starts, key=miss)


def distribution(table: pd.DataFrame, metric: str):
    """A metric's distribution over a run's instances (histogram and kernel density) and its
    exceedance probability P(metric > level) per instance with the pointwise 95 %
    Clopper-Pearson interval (Wilson's under-covers where n p < 1), on a log axis, in the
    metric's colour. Only ``ok`` instances are drawn (warned and failed ones are missing, as in
    the report); the title says how many."""
    if metric not in table:
        raise KeyError(f"{metric!r} is not a column of instances.parquet")
    values = trusted(table)[metric].to_numpy(float)
    x = values[np.isfinite(values)]
    q = labels.quantity(metric)
    colour = style.color(metric, style.OKABE_ITO[5])
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.32, ncols=2) as (fig, (ax1, ax2)):
        ax1.hist(x, bins="auto", density=True, color=colour, alpha=0.35, label="instances", gid=metric)
        if x.size >= 2 and np.ptp(x) > 0:
            grid = np.linspace(x.min(), x.max(), 200)
            ax1.plot(grid, sps.gaussian_kde(x)(grid), color=colour, label="kernel density", gid=metric)
        ax1.set_xlabel(q.label)
        ax1.set_ylabel(f"density [1/{q.unit}]" if q.unit else "density [–]")
        ax1.legend()
        curve = stats.exceedance_curve(x, method="clopper-pearson")
        pos = curve["p_hat"] > 0
        ax2.step(curve["level"][pos], curve["p_hat"][pos], where="post", color=colour, gid=metric,
                 label=f"P({q.name} > level)")  # fmt: skip
        ax2.fill_between(curve["level"], curve["lo"].clip(1e-12), curve["hi"], step="post", alpha=0.25, lw=0,
                         color=colour, gid=metric, label="95 % interval (Clopper-Pearson)")  # fmt: skip
        ax2.set_yscale("log")
        if (curve["hi"] > 0).any():
            ax2.set_ylim(bottom=0.3 * curve["hi"][curve["hi"] > 0].min())
        ax2.set_xlabel(q.label)
        ax2.set_ylabel("exceedance probability per instance [–]")
        ax2.legend()
        fig.suptitle(f"{x.size} of {len(table)} instances (status ok, finite {metric})")
        return fig


def along_rail(supports: pd.DataFrame, columns: Sequence[str] = ("rail_seat_force_max_kN",),
               quantiles: Sequence[float] = (0.5, 0.99)):  # fmt: skip
    """Per-sleeper statistics over a run's instances against position on the rail: for each
    column of ``supports.parquet`` (a panel each), its quantiles over the instances at each
    sleeper (by sleeper number; the position is the sleepers' median ``x_m``: the numbers of
    :func:`vict_mc.reporting.along_rail`, as the report's), drawn one line a quantile, with the
    range of the instances shaded."""
    columns = list(columns)
    for c in columns:
        if c not in supports:
            raise KeyError(f"{c!r} is not a column of supports.parquet")
    table = along_rail_table(supports, peaks=columns, quantiles=quantiles)
    by = supports.groupby("sleeper")
    x = table["x_m"].to_numpy()
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.32 * len(columns), nrows=len(columns), sharex=True,
                      squeeze=False) as (fig, axes):  # fmt: skip
        for ax, c in zip(axes[:, 0], columns, strict=True):
            ax.fill_between(x, by[c].min(), by[c].max(), color=style.OKABE_ITO[5], alpha=0.2, lw=0,
                            label="range of the instances")  # fmt: skip
            for q, colour in zip(quantiles, style.OKABE_ITO, strict=False):
                name = "median" if q == 0.5 else f"q{q:g}"
                ax.plot(x, table[f"{c}_q{q:g}"], ".-", ms=2.5, color=colour, label=name)
            ax.set_ylabel(labels.label(c, table="supports"))
            ax.legend(ncols=3)
        axes[0, 0].set_title(f"each sleeper's peak over the passage, across {supports['instance'].nunique()} instances")
        axes[-1, 0].set_xlabel(labels.label("x_m", table="supports"))
        return fig

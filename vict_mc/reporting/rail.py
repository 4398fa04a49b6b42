"""Statistics along the rail: each sleeper's peaks over the instances of a study.

:func:`along_rail` is the one computation, for the report's section and for the API
(``vm.open_run(path).supports`` gives its input): per sleeper, the median and upper quantiles of
its peak rail-seat (pad) force, sleeper displacement and ballast force over the instances,
from ``supports.parquet`` (one row per sleeper of each instance). Sleepers are matched by
their index from the rail's start; with a random spacing a sleeper's position varies between
instances, so the table gives its median position and the spread of it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd

from . import labels, style
from .document import Figure, Section, table
from .run_data import Context

PEAKS = ("rail_seat_force_max_kN", "sleeper_displacement_max_mm", "ballast_force_max_kN")
"""The per-sleeper peaks :func:`along_rail` summarises (columns of ``supports.parquet``)."""
QUANTILES = (0.5, 0.99)
"""The quantiles over the instances it gives: the median and the 99th percentile."""
SHOWN = 12
"""Sleepers listed in the report's table (around the defect); the CSV has all."""


def _qname(q: float) -> str:
    return f"q{q:g}"


def along_rail(supports: pd.DataFrame, instances: Iterable[int] | None = None,
               peaks: Sequence[str] = PEAKS, quantiles: Sequence[float] = QUANTILES) -> pd.DataFrame:  # fmt: skip
    """Per sleeper (its index along the rail), the quantiles over instances of its peaks.

    ``supports`` is ``supports.parquet`` (:attr:`vict_mc.api.Run.supports`); ``instances``, if
    given, the instances to use (the report passes the ok ones). A non-finite peak (a
    diverged instance's) is left out, as everywhere in the statistics. Columns: ``sleeper``,
    ``n`` (instances with that sleeper), ``x_m`` (its median position [m]), ``x_min_m`` and
    ``x_max_m``, then ``<peak>_q<q>`` for each peak and quantile (linear interpolation between
    order statistics, ``numpy.quantile``'s default, the same as the summary's), in the peak's
    unit."""
    s = supports if instances is None else supports[supports["instance"].isin(list(instances))]
    peaks = [p for p in peaks if p in s]
    values = s[["sleeper", "x_m", *peaks]].copy()
    values[peaks] = values[peaks].where(np.isfinite(values[peaks].astype(float)))
    grouped = values.groupby("sleeper", sort=True)
    out = pd.DataFrame({"n": grouped.size(), "x_m": grouped["x_m"].median(), "x_min_m": grouped["x_m"].min(),
                        "x_max_m": grouped["x_m"].max()})  # fmt: skip
    for p in peaks:
        for q in quantiles:
            out[f"{p}_{_qname(q)}"] = grouped[p].quantile(q)
    return out.reset_index()


def defects_on_rail(study, point: dict | None = None) -> list[tuple[str, float]]:
    """The discrete defects of a grid point's case, each as (its kind, its position on the rail [m],
    measured like ``supports.parquet``'s ``x_m``)."""
    from ..model.assembly import geometry

    case = study.case(point)
    x_w0, _, _ = geometry(case)
    out = []
    for item in case.irregularities:
        if getattr(item, "discrete", False) and hasattr(item, "position_m"):
            out.append((item.kind.replace("_", " "), float(x_w0[0] + item.position_m)))
    return out


def section(ctx: Context) -> Section | None:
    """The report's section: the table around the defect and the figure along the rail."""
    if ctx.supports is None or not set(PEAKS) & set(ctx.supports.columns):
        return None
    ok = ctx.df.loc[ctx.df["status"].astype(str) == "ok", "instance"]
    stats = along_rail(ctx.supports, ok)
    stats.to_csv(ctx.out / "along_rail.csv", index=False)
    defects = defects_on_rail(ctx.study)
    centre = defects[0][1] if defects else float(stats.loc[stats[f"{PEAKS[0]}_q0.99"].idxmax(), "x_m"])
    near = stats.iloc[np.argsort(np.abs(stats["x_m"].to_numpy() - centre), kind="stable")[:SHOWN]].sort_values(
        "sleeper"
    )
    shown = ["sleeper", "x_m", "n", *(c for c in near.columns if c.startswith(PEAKS))]
    headers = {"sleeper": "sleeper", "x_m": "median position [m]", "n": "instances"}
    for p in PEAKS:
        for q in QUANTILES:
            what = "median" if q == 0.5 else f"{100 * q:g} % quantile"
            headers[f"{p}_{_qname(q)}"] = f"{labels.label(p, table='supports')}, {what}"
    where = (f"the {SHOWN} sleepers nearest the {defects[0][0]} at {centre:.2f} m" if defects
             else f"the {SHOWN} sleepers nearest the largest 99 % quantile of rail-seat force")  # fmt: skip
    text = (
        f"Each sleeper's peaks over the {len(ok)} ok instances, from `supports.parquet` (sleepers counted from "
        "the rail's start; with a random spacing a sleeper's position varies between instances, and the table "
        f"gives its median). The table lists {where}; `along_rail.csv` has every sleeper, with the spread of "
        "its position. The same numbers come from `vict_mc.reporting.along_rail(vm.open_run(path).supports)`.\n\n"
        + table(ctx.out, near[shown], None, headers, floatfmt=".4g")
        + "\n\nAll values: [`along_rail.csv`](along_rail.csv)."
    )
    stem = _figure(ctx, stats, defects)
    caption = ("Each sleeper's peak rail-seat force, sleeper displacement and ballast force along the rail: the "
               f"median over the {len(ok)} instances (solid) and the 99 % quantile (dashed), at the sleeper's "
               "median position. The dotted vertical line marks the defect. Read the dashed line as the level one "
               "instance in a hundred exceeds at that sleeper.")  # fmt: skip
    return Section("Along the rail", text, [Figure(stem, caption)])


def _figure(ctx: Context, stats: pd.DataFrame, defects: list[tuple[str, float]]) -> str:
    peaks = [p for p in PEAKS if f"{p}_q0.5" in stats]
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.2 * len(peaks) + 0.08, nrows=len(peaks),
                      sharex=True) as (fig, axes):  # fmt: skip
        axes = np.atleast_1d(axes)
        for ax, p in zip(axes, peaks, strict=True):
            colour = style.OKABE_ITO[{0: 4, 1: 2, 2: 3}[PEAKS.index(p)]]
            ax.plot(stats["x_m"], stats[f"{p}_q0.5"], "-", color=colour, label="median over instances")
            ax.plot(stats["x_m"], stats[f"{p}_q0.99"], "--", color=colour, label="99 % quantile over instances")
            for kind, x in defects:
                ax.axvline(x, color="k", ls=":", lw=0.8, label=kind)
            ax.set_ylabel(labels.label(p, table="supports"))
            ax.set_ylim(bottom=0)
        axes[0].legend(ncols=3, loc="upper right")
        axes[-1].set_xlabel(labels.label("x_m", table="supports"))
        stem = "along_rail"
        style.save(fig, ctx.out / stem, report=True)
    return stem

"""The run folder's tables, row by row: one instance's row of ``instances.parquet``, its
sleepers' rows of ``supports.parquet``, its passages' rows of ``passages.parquet`` and its
rows of ``histories.parquet``.

The orchestration (:mod:`vict_mc.running.runner`), a single re-run (:mod:`vict_mc.running.rerun`) and the Python
interface (:mod:`vict_mc.api`) all build their tables here, so the schema is written once.
Units are in the column names (SI unless a name says otherwise).

``supports.parquet`` holds, for every sleeper of every instance that was built, its inputs
(position, properties, the spacing to each neighbour, whether a damaged-fastenings selection
hit it, whether it is voided) beside its peaks (:data:`vict_mc.engine.metrics.SLEEPER_COLUMNS`,
defined in :func:`vict_mc.engine.metrics.sleeper_metrics`: maxima at every step over the whole run
after the static start, forces compression positive). ``instances.parquet`` names the
*governing* sleeper, the one with the largest ``rail_seat_force_max_kN``, and repeats its
inputs (:data:`GOVERNING_COLUMNS`), so a sensitivity study can use the local inputs of the
sleeper that carried the load rather than the track's averages.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..engine import layout as L
from ..engine import metrics
from ..engine.batch import RawResult
from ..engine.metric_table import metric_columns
from ..model.assembly import Model
from ..model.track import Supports

SUPPORT_PROPERTIES = ("Kp", "Cp", "Ms", "Kb", "Cb", "Mb", "Kf", "Cf")
"""Per-sleeper properties written to ``supports.parquet`` (SI units, as :class:`vict_mc.model.assembly.Supports`)."""

GOVERNING = "governing."
GOVERNING_COLUMNS = tuple(GOVERNING + c for c in ("sleeper", "x_m", "Kp_N_m", "spacing_before_m", "spacing_after_m",
                                                  "damaged", "voided"))  # fmt: skip
"""Columns of ``instances.parquet`` on the governing sleeper (the argmax of ``supports.parquet``'s
``rail_seat_force_max_kN``, the first on a tie): its number (-1 where the instance has no
peaks: not built, or diverged), position on the rail, pad stiffness, the spacing to the
sleeper before and after it (NaN at the rail's ends), and 1.0/0.0 for damaged and voided
(floats, so a sensitivity regression takes them and a missing value is NaN)."""


def instance_row(index: int, inputs: dict[str, Any], status: str, model: Model | None, raw: RawResult | None) -> dict:
    """One row of ``instances.parquet``: the instance's number, status, inputs and metrics.

    ``status`` is the build's (used when ``raw`` is None: the instance did not run); with a
    result it is ``diverged at ...``, ``ok`` or ``warning: ...`` (:func:`vict_mc.engine.metrics.instance_status`).
    Metrics are NaN (``impact_wheel`` and ``impact_passages`` 0) where there are none.
    """
    row: dict = {"instance": index}
    values = dict.fromkeys(metric_columns(), np.nan) | {"impact_wheel": 0, "impact_passages": 0}
    if raw is None:
        row["status"] = status
    elif raw.failed_step >= 0:
        row["status"] = f"diverged at t = {raw.failed_step * raw.model.dt:.6f} s (step {raw.failed_step})"
    else:
        values = metrics.instance_metrics(raw)
        row["status"] = metrics.instance_status(metrics.instance_warnings(raw, values))
    row |= inputs | values
    peaks = metrics.sleeper_metrics(raw) if raw is not None and raw.failed_step < 0 else None
    row |= governing_columns(model.supports if model else None, peaks)
    row |= {"dt_s": model.dt if model else np.nan, "dof": model.ndof if model else 0, "modes": model.K if model else 0}
    row["kernel"] = raw.kernel if raw is not None else ""  # the kernels' results differ in the last bits
    return row


def support_columns(index: int, supports: Supports, raw: RawResult | None = None) -> dict[str, np.ndarray]:
    """The rows of ``supports.parquet`` of one instance, as columns: every sleeper's position
    ``x_m`` on the rail and properties, its gap ``gap_m``, the rail's length, the spacing to the
    sleeper before and after it (NaN at the rail's ends), ``damaged`` and ``voided`` (bool), and
    its peaks (:data:`vict_mc.engine.metrics.SLEEPER_COLUMNS`; NaN without ``raw`` or for a diverged
    instance)."""
    s = supports
    cols = {"instance": np.full(s.n, index), "sleeper": np.arange(s.n), "x_m": s.x}
    cols |= {name: getattr(s, name) for name in SUPPORT_PROPERTIES}
    cols |= {"gap_m": s.gap, "rail_length_m": np.full(s.n, s.length)}
    before, after = _spacings(s)
    cols |= {"spacing_before_m": before, "spacing_after_m": after, "damaged": s.damaged.copy(), "voided": s.gap > 0}
    if raw is None:
        return cols | {c: np.full(s.n, np.nan) for c in metrics.SLEEPER_COLUMNS}
    return cols | metrics.sleeper_metrics(raw)


def _spacings(s: Supports) -> tuple[np.ndarray, np.ndarray]:
    """Each sleeper's distance to the one before and the one after it [m] (NaN: none)."""
    gaps = np.diff(s.x)
    return np.concatenate([[np.nan], gaps]), np.concatenate([gaps, [np.nan]])


def governing_columns(supports: Supports | None, peaks: dict[str, np.ndarray] | None) -> dict[str, Any]:
    """:data:`GOVERNING_COLUMNS` of one instance from its supports and its sleepers' peaks
    (:func:`vict_mc.engine.metrics.sleeper_metrics`); -1 and NaN where either is None."""
    if supports is None or peaks is None:
        return {GOVERNING + "sleeper": -1} | dict.fromkeys(GOVERNING_COLUMNS[1:], np.nan)
    i = int(np.argmax(peaks["rail_seat_force_max_kN"]))
    before, after = _spacings(supports)
    values = (i, supports.x[i], supports.Kp[i], before[i], after[i], float(supports.damaged[i]),
              float(supports.gap[i] > 0))  # fmt: skip
    return {c: (v if c == GOVERNING + "sleeper" else float(v)) for c, v in zip(GOVERNING_COLUMNS, values, strict=True)}


def concat_columns(parts: list[dict[str, np.ndarray]]) -> pd.DataFrame:
    """One frame of the parts' columns end to end (one frame, not a frame per part concatenated;
    the index is not written)."""
    return pd.DataFrame({name: np.concatenate([p[name] for p in parts]) for name in parts[0]})


def history_frame(index: int, raw: RawResult) -> pd.DataFrame:
    """The rows of ``histories.parquet`` of one instance: time ``t_s``, the four wheel/rail
    forces [kN] (4 a car of a train), the vehicles' accelerations and, per probe ``p<k>``, the rail's displacement
    and acceleration, the sleeper's and the ballast's acceleration, the rail-seat (pad) force
    [kN, compression positive], the sleeper's displacement [mm, downward] and the ballast force
    [kN] at the probe's nearest sleeper, and the probe's position. Every ``solver.output_every``-th
    step: a decimated force under-reads a sub-millisecond peak (``vict-mc rerun --output-every 1``
    records every step)."""
    m = raw.model
    cols: dict = {"instance": np.full(len(raw.t_hist), index), "t_s": raw.t_hist}
    C = m.n_cars
    for j in range(4 * C):
        cols[f"force_w{j + 1}_kN"] = raw.forces[:, j] / 1e3
    names = []  # the vehicles' channels in the kernel's order (layout.hist_slots), numbered from 1
    for channel, n in L.hist_slots(C)[1:]:
        body = channel.removesuffix("_acc")
        names += [f"{body}_acc_m_s2"] if n == 1 else [f"{body}{k + 1}_acc_m_s2" for k in range(n)]
    for c, name in enumerate(names):
        cols[name] = raw.vehicle_acc[:, c]
    for p, x in enumerate(m.probes_x):
        probe, tag = raw.probe(p), f"p{p}"
        cols[f"rail_disp_m_{tag}"] = probe["rail_disp"]
        cols[f"rail_acc_m_s2_{tag}"] = probe["rail_acc"]
        cols[f"sleeper_acc_m_s2_{tag}"] = probe["sleeper_acc"]
        cols[f"ballast_acc_m_s2_{tag}"] = probe["ballast_acc"]
        cols[f"rail_seat_force_kN_{tag}"] = probe["rail_seat_force"] / 1e3
        cols[f"sleeper_disp_mm_{tag}"] = probe["sleeper_disp"] * 1e3
        cols[f"ballast_force_kN_{tag}"] = probe["ballast_force"] / 1e3
        cols[f"probe_s_m_{tag}"] = np.full(len(raw.t_hist), x - m.x_w0[0])
    return pd.DataFrame(cols)


def passage_rows(index: int, raw: RawResult) -> list[dict[str, Any]]:
    """The rows of ``passages.parquet`` of one instance: P1 and P2 of every counted meeting of
    a wheel with the first discrete defect (:func:`vict_mc.engine.metrics.passage_impacts`: a
    wheel flat's turns, or each wheelset over a joint), ``instance`` first."""
    return [{"instance": index} | row for row in metrics.passage_impacts(raw)]

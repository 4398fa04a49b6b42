"""Impact forces P1 and P2 from a wheel's recorded wheel/rail contact force (pure NumPy/SciPy).

Definitions
-----------
British Rail named two peaks of the wheel/rail force at a dipped joint or similar defect
(docs/p1-p2.md). Here both are measured from ``t_ref``, the moment the wheel reaches the defect's
reference point (the kink of a dipped joint, the edge of a step, the centre of a wheel flat),
with the parameters of :class:`vict_mc.model.params.MetricOptions` (study section ``[metrics]``):

* **P1** is the *first contact peak* of the *raw* contact force between
  ``t_ref + p1_window_ms[0]`` and ``t_ref + p1_window_ms[1]`` (default 0-2 ms): the first local
  maximum there above the static wheel load ``P0`` whose prominence is at least
  ``p1_peak_prominence`` (default 0.05) of the largest prominence among those maxima. (A peak's
  prominence, as in ``scipy.signal.peak_prominences`` over the whole record, is its height above
  the higher of the lowest points that separate it from higher force on either side.) It is the
  sharp peak, some tenths of a millisecond after the impact, of the wheel and the rail head
  bouncing on the stiff Hertz contact spring. Not the window's maximum: with a heavy wheelset
  (``Mw`` of 2 t and more) the force dips after that peak and is already climbing the P2 hump by
  the window's end, so the maximum would be a later oscillation peak or the window's edge (2-18 %
  above the contact peak) and would move with the window. Not simply the first local maximum
  either: at high speed the impact's rise has a shoulder (a local maximum a tenth of a
  millisecond in, with a dip of 0.1-8 kN after it, 0.04-2.4 % of the contact peak's prominence
  in ``tests/test_metrics.py``'s cases), and roughness leaves ripples above ``P0`` before the
  impact; the prominence fraction passes over both, while the contact peak of a heavy wheelset,
  the window's most prominent, always passes. With no local maximum above ``P0`` in the window
  (a force still rising at its end, or a step down) P1 is the window's maximum, and
  :attr:`Impact.p1_edge` says if that lies on an edge. ``p1_time_ms`` is its time after
  ``t_ref``. No filtering: P1 is as fine as the time step resolves it, so a
  spike only a few steps wide is under-read by up to ``A1 (1 - cos²(π dt / 2w))`` for a
  raised-cosine spike of width ``w`` (about 4 % at dt = 40 µs, w = 0.3 ms).
* **P2** is the largest *low-pass filtered* force between ``t_ref + p2_window_ms[0]`` and
  ``t_ref + p2_window_ms[1]`` (default 0-20 ms). It is the slower peak, some milliseconds after
  the impact, of the unsprung mass and the track mass moving together on the track stiffness
  (tens of Hz). The filter is a Butterworth low-pass of order ``p2_filter_order`` (default 4)
  with cut-off ``p2_cutoff_hz`` (default 100 Hz), run forward and backward over the whole
  recorded window (``scipy.signal.sosfiltfilt``). Running it both ways cancels the phase lag, so
  the filtered peak stays where it happens; the net gain is ``|H(f)|² = 1 / (1 + (f/fc)^(2n))``
  for order n: 1/2 (-6 dB) at the cut-off, falling as ``f^-8`` above it for n = 4.
  ``p2_time_ms`` is the time of that maximum after ``t_ref``.
* **The reported wheel** (``impact_wheel``) is the one that meets the defect first: wheelset 1
  at a track defect, the flat's own wheel at a wheel flat, whatever the run's length. Every
  wheel that passed the defect also has its own ``p1_w<j>_kN`` and ``p2_w<j>_kN`` (NaN for a
  wheel that did not pass it within the run). ``p1_max_kN`` and ``p2_max_kN`` are the largest of
  those over every wheel of the vehicle or train (NaN only if no wheel has one): the P1 and P2 of
  a vehicle's (or train's) pass, where ``p1_kN`` and ``p2_kN`` are those of its first wheel.
* **A wheel flat** meets the rail once per turn of its wheel; each meeting is a passage with its
  own ``t_ref``, and P1 and P2 are the largest over the run's passages (where each hit lands
  between the sleepers moves P1 by several per cent), ``impact_passages`` how many there were
  (1 at a track defect).

A value is NaN when its window is not fully inside the recorded samples (a run that stops
before the window ends, a defect met before the record could start).

Warnings
--------
:func:`instance_warnings` lists why an instance's numbers, though computed, are not to be
trusted as they stand (:data:`WARNING_REASONS`): the defect not reached within the run, P2's
window not recorded, P1 on an edge of its window (the peak lies outside it), and the wheel in
the air when the measurement starts (:data:`CONTACT_LOSS_LIMIT_MS`). The runner records them
in the instance's status, ``"warning: <reason>; <reason>"`` (:func:`instance_status`).

Why P1 and P2 can merge (the paper's C62A car, Table 2)
--------------------------------------------------------
The two peaks are separate only when the fast contact oscillation (P1, well under a
millisecond) has died down before the slow oscillation of the unsprung and track masses (P2)
reaches its top. docs/p1-p2.md warns that with the Table 2 values (C62A, 1200 kg wheelsets) they
can merge into one plateau: the force jumps at the impact and stays high for some
milliseconds, with no dip between the two peaks. Then the raw maximum in the P1 window may be
just the plateau's height (or its value at the window's end), and P2 is whatever the filter
leaves of the plateau, so it moves with the cut-off: a higher cut-off lets more of the P1
spike through (for a spike much shorter than ``1/cut-off`` the filtered spike height grows in
proportion to the cut-off), a lower one flattens the slow hump as well. The filter can also
overshoot: a 100 Hz cut-off reads a lone 16 ms half-sine hump about 2 % high, because the
Butterworth's step response rings. Report P2 with its cut-off, and look at how it moves with
``p2_cutoff_hz`` (and the windows) before reading much into it.

Edge handling
-------------
``sosfiltfilt`` needs values beyond both ends of the record. Here the record is extended on each
side by its own edge value (the force held constant, which is what the record shows before the
defect: the static wheel load), for long enough that the filter's slowest pole has decayed by
``EDGE_DECAY`` (typically a few thousand samples); the filter starts from its steady state at
that value. The result is the zero-phase filtered force of a record that held its first and
last values for ever: adding or removing steady record at either end changes nothing (to
rounding), and the result does not depend on the time step through the padding.
(SciPy's own padding must be shorter than the record and is 15 samples by default,
0.6 ms at a 40 µs step, far shorter than the filter's memory; with a 25 Hz cut-off it reads P2
of the synthetic test force about 1.2 kN low.)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..model.params import MetricOptions
from .metric_table import (
    INSTANCE,
    SLEEPER,
    UNITS,
    WHEEL,
    metric_columns,
    metric_specs,
    sleeper_columns,
    summary_metrics,
    wheel_columns,
)

WHEEL_COLUMNS = wheel_columns(4)
"""Per-wheel P1 and P2 [kN] of one car (``p1_w1_kN``, ``p2_w1_kN``, ... ``p2_w4_kN``), NaN for
a wheel that did not pass the defect; a train's rows carry :func:`wheel_columns` of its wheels."""

METRIC_COLUMNS = metric_columns(4)
"""The metric columns of ``instances.parquet`` of one car, in order, as the table of metrics
(:data:`vict_mc.engine.metric_table.METRICS`) has them; :func:`metric_columns` also holds the
metrics registered at run time. ``impact_wheel`` and ``impact_passages`` are labels and the wheel
columns detail: :data:`SUMMARY_METRICS` are the ones a report summarises."""

SUMMARY_METRICS = summary_metrics()
"""The built-in metric columns a report summarises (all but the labels and the per-wheel
detail); :func:`summary_metrics` also holds the metrics registered at run time."""

EDGE_DECAY = 1e-12
"""The edge padding lasts until the slowest filter pole has decayed by this factor."""

_GRID_SLACK = 1e-6
"""Window ends within this fraction of a time step of a sample count as on that sample."""


def _check_force(force: np.ndarray) -> np.ndarray:
    x = np.asarray(force, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"force: expected a non-empty 1-D array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.isfinite(x))
        raise ValueError(f"force: non-finite samples at indices {bad[:5].tolist()}")
    return x


def _check_dt(dt: float) -> float:
    if not (isinstance(dt, int | float | np.floating) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a finite time step > 0 [s], got {dt!r}")
    return float(dt)


def _check_time(value: float, name: str) -> float:
    if not (isinstance(value, int | float | np.floating) and math.isfinite(value)):
        raise ValueError(f"{name}: expected a finite time [s], got {value!r}")
    return float(value)


def lowpass_zero_phase(force: np.ndarray, dt: float, cutoff_hz: float, order: int) -> np.ndarray:
    """Zero-phase Butterworth low-pass of a force history, same length and units as ``force``.

    ``dt`` is the sample interval [s], ``cutoff_hz`` the cut-off [Hz] (below the Nyquist
    frequency 1/(2 dt)), ``order`` the Butterworth order; the filter runs forward and backward,
    so the net gain is ``|H(f)|²``. Outside the record the force is taken as held at its first
    and last values (see the module docstring, "Edge handling").
    """
    x = _check_force(force)
    dt = _check_dt(dt)
    if not (isinstance(order, int) and order >= 1):
        raise ValueError(f"order: expected an integer >= 1, got {order!r}")
    nyquist = 0.5 / dt
    if not (math.isfinite(cutoff_hz) and 0 < cutoff_hz < nyquist):
        raise ValueError(f"cutoff_hz: expected 0 < cut-off < Nyquist frequency {nyquist:.6g} Hz, got {cutoff_hz!r}")
    sos, n_pad = _lowpass_design(order, float(cutoff_hz), dt)
    padded = np.pad(x, n_pad, mode="edge")
    # padtype=None: no further padding; sosfiltfilt still starts each pass in the steady state
    # of its first sample, which the long constant pad makes exact at both ends.
    return signal.sosfiltfilt(sos.copy(), padded, padtype=None)[n_pad : n_pad + x.size]


def edge_pad_length(order: int, cutoff_hz: float, dt: float) -> int:
    """Samples of edge padding after which the filter's slowest pole has decayed by EDGE_DECAY."""
    return _lowpass_design(order, float(cutoff_hz), float(dt))[1]


@functools.lru_cache(maxsize=1024)
def _lowpass_design(order: int, cutoff_hz: float, dt: float) -> tuple[np.ndarray, int]:
    """The Butterworth low-pass as second-order sections, and its edge pad length.

    One design for both (``butter(..., output="sos")`` makes its sections from the same zeros
    and poles), cached for the instances that share a time step (``solver.dt``, or ``dt_max``
    where the stable limit does not set it)."""
    z, poles, k = signal.butter(order, cutoff_hz, btype="low", fs=1.0 / dt, output="zpk")
    sos = signal.zpk2sos(z, poles, k)
    sos.flags.writeable = False  # shared by the cache's callers (who filter with a copy)
    r = float(np.max(np.abs(poles)))
    return sos, max(1, math.ceil(math.log(EDGE_DECAY) / math.log(r)))


def _window_indices(n: int, dt: float, t0: float, t_ref: float, window_ms: tuple[float, float]) -> slice | None:
    """Samples inside [t_ref + window_ms[0], t_ref + window_ms[1]] (ms), or None if the window
    is not fully inside the record t0 ... t0 + (n - 1) dt."""
    lo = (t_ref + window_ms[0] * 1e-3 - t0) / dt
    hi = (t_ref + window_ms[1] * 1e-3 - t0) / dt
    if lo < -_GRID_SLACK or hi > n - 1 + _GRID_SLACK:
        return None
    i0, i1 = math.ceil(lo - _GRID_SLACK), math.floor(hi + _GRID_SLACK)
    return slice(max(i0, 0), min(i1, n - 1) + 1) if i0 <= i1 else None


@dataclass(frozen=True)
class Impact:
    """One wheel's P1 and P2 at a defect (module docstring), NaN where a window is not recorded.

    ``p1``, ``p2`` [N]; ``p1_time``, ``p2_time`` [s] after ``t_ref``; ``p1_edge``: "start" or
    "end" when P1 is the window's maximum on that edge and the force just outside it is at
    least as large (the peak lies outside the window), else None; ``p1_landing``: P1 is the
    wheel's landing from a flight (:func:`landing_flight`).
    """

    p1: float
    p1_time: float
    p2: float
    p2_time: float
    p1_edge: str | None = None
    p1_landing: bool = False
    """The wheel was off the rail in P1's lead-up (:func:`landing_flight`): P1 is its landing."""


def impact_peaks(
    force: np.ndarray, dt: float, t_ref: float, options: MetricOptions, P0: float, t0: float = 0.0
) -> Impact:
    """P1 and P2 of one wheel's contact force with their times, as defined in the module docstring.

    ``force[n]`` is the wheel/rail contact force [N] at time ``t0 + n dt`` [s], at full rate;
    ``t_ref`` [s] is when the wheel reaches the defect's reference point; ``P0`` [N] the static
    wheel load. A value is NaN if its window does not lie fully inside the record (or holds no
    sample). The filter for P2 runs over the whole given record, so pass the whole recorded
    window, not just the P2 window.
    """
    x, dt, t_ref, t0, P0 = _checked(force, dt, t_ref, t0, P0)
    p1, p1_time, edge = _p1(x, dt, t_ref, options, P0, t0)
    landing = math.isfinite(p1_time) and landing_flight(x, dt, t_ref, p1_time, options, t0) is not None
    w2 = _window_indices(x.size, dt, t0, t_ref, options.p2_window_ms)
    if w2 is None:
        return Impact(p1, p1_time, math.nan, math.nan, edge, landing)
    y = lowpass_zero_phase(x, dt, options.p2_cutoff_hz, options.p2_filter_order)
    k = w2.start + int(np.argmax(y[w2]))
    return Impact(p1, p1_time, float(y[k]), t0 + k * dt - t_ref, edge, landing)


def _checked(force, dt, t_ref, t0, P0) -> tuple[np.ndarray, float, float, float, float]:
    x = _check_force(force)
    return x, _check_dt(dt), _check_time(t_ref, "t_ref"), _check_time(t0, "t0"), _check_time(P0, "P0")


def _p1(x: np.ndarray, dt: float, t_ref: float, options: MetricOptions, P0: float, t0: float):
    """(P1 [N], its time after t_ref [s], its edge) of a checked record; NaN, NaN, None if the
    P1 window is not recorded. No filtering: P2 is not needed for these."""
    w1 = _window_indices(x.size, dt, t0, t_ref, options.p1_window_ms)
    if w1 is None:
        return math.nan, math.nan, None
    i = _first_peak(x, w1, P0, options.p1_peak_prominence)
    return float(x[i]), t0 + i * dt - t_ref, _edge(x, w1, i)


def impact_forces(
    force: np.ndarray, dt: float, t_ref: float, options: MetricOptions, P0: float, t0: float = 0.0
) -> tuple[float, float]:
    """(P1, P2) [N] of :func:`impact_peaks` (same arguments)."""
    imp = impact_peaks(force, dt, t_ref, options, P0, t0)
    return imp.p1, imp.p2


def _first_peak(x: np.ndarray, w: slice, P0: float, fraction: float) -> int:
    """Index of the first contact peak in ``x[w]``: the first local maximum above ``P0`` whose
    prominence (over the whole record) is at least ``fraction`` of the largest such; the
    window's maximum if there is none."""
    peaks, props = signal.find_peaks(x, prominence=0.0)
    keep = (peaks >= w.start) & (peaks < w.stop) & (x[peaks] > P0)
    if keep.any():
        peaks, prom = peaks[keep], props["prominences"][keep]
        return int(peaks[np.argmax(prom >= fraction * prom.max())])
    return w.start + int(np.argmax(x[w]))


def _edge(x: np.ndarray, w: slice, i: int) -> str | None:
    """Which edge of the window ``w`` sample ``i`` lies on with the force beyond it at least as large."""
    if i == w.start and (i == 0 or x[i - 1] >= x[i]):
        return "start"
    if i == w.stop - 1 and (i == x.size - 1 or x[i + 1] >= x[i]):
        return "end"
    return None


def _recorded(force: np.ndarray) -> np.ndarray | None:
    """``force`` without its trailing NaN samples (not recorded); None if nothing is left."""
    x = np.asarray(force, dtype=float)
    if x.ndim != 1:
        return x  # let impact_forces reject it with its message
    n = x.size
    while n and np.isnan(x[n - 1]):
        n -= 1
    return x[:n] if n else None


def summarise_impacts(
    forces: Sequence[np.ndarray | None] | np.ndarray,
    window_starts_s: Sequence[float] | np.ndarray,
    dt: float,
    t_refs: Sequence[float | Sequence[float]] | np.ndarray,
    options: MetricOptions,
    P0: float | Sequence[float],
) -> dict[str, float | int]:
    """P1 and P2 of the wheel that meets the defect first, and of every wheel.

    Entry j (wheel j + 1, numbered 1.. like ``DefectPassage.wheel``) gives that wheel's recorded
    force window ``forces[j]`` [N], the time of its first sample ``window_starts_s[j]`` [s] and
    its reference time ``t_refs[j]`` [s], or a sequence of them, one per passage (a wheel flat
    meets the rail once per turn); ``P0`` [N] is the static wheel load, one for all or one a
    wheel (a train of different cars). A wheel that did not
    pass the defect has a NaN (or empty) ``t_refs[j]`` (or a NaN window start, or ``None`` as
    its force) and is skipped unchecked. Trailing NaN samples mark force the run did not record
    and are cut off first.

    A wheel's P1 and P2 are the largest over its passages (each with its time after its own
    passage). Returns ``p1_kN``, ``p2_kN``, ``p1_time_ms``, ``p2_time_ms`` of the wheel with
    the earliest passage (the first on a tie), ``impact_wheel`` its number and
    ``impact_passages`` how many of its passages have a P1 (0 and NaN values if none, or no
    wheel passed), ``p1_w<j>_kN``, ``p2_w<j>_kN`` per wheel (:func:`wheel_columns` of
    len(forces), at least 4), and ``p1_max_kN``, ``p2_max_kN``, the largest of those over the
    wheels (NaN only where no wheel has one).
    """
    if not (len(forces) == len(window_starts_s) == len(t_refs)):
        raise ValueError(
            f"forces, window_starts_s and t_refs: expected one entry per wheel, got lengths "
            f"{len(forces)}, {len(window_starts_s)}, {len(t_refs)}"
        )
    out: dict[str, float | int] = dict(_NO_IMPACT) | dict.fromkeys(wheel_columns(max(len(forces), 4)), math.nan)
    loads = np.broadcast_to(np.asarray(P0, float), (len(forces),))
    first = math.inf
    for j, (force, start, refs) in enumerate(zip(forces, window_starts_s, t_refs, strict=True)):
        refs = [float(t) for t in np.atleast_1d(refs) if math.isfinite(t)]
        if force is None or not refs or not math.isfinite(start):
            continue
        x = _recorded(force)
        found = [impact_peaks(x, dt, t, options, float(loads[j]), float(start)) for t in refs] if x is not None else []
        wheel = _worst(found, j + 1)
        out[f"p1_w{j + 1}_kN"], out[f"p2_w{j + 1}_kN"] = wheel["p1_kN"], wheel["p2_kN"]
        if min(refs) < first:
            first = min(refs)
            out |= wheel if wheel["impact_passages"] else _NO_IMPACT
    for k in (1, 2):  # the vehicle's (or train's) pass: the largest over its wheels
        found = [out[f"p{k}_w{j}_kN"] for j in range(1, len(forces) + 1) if math.isfinite(out[f"p{k}_w{j}_kN"])]
        out[f"p{k}_max_kN"] = max(found) if found else math.nan
    return out


def passage_impacts(raw) -> list[dict[str, float | int]]:
    """P1 and P2 of every counted passage of every wheel over the first discrete defect, one
    row each, in the order of :attr:`vict_mc.model.assembly.Model.passages`: ``wheel``,
    ``passage`` (1.. for that wheel: a wheel flat's turns, up to its ``passages``),
    ``t_ref_ms`` (when the wheel reached the defect's reference point), ``p1_kN``,
    ``p1_time_ms``, ``p2_kN``, ``p2_time_ms`` (NaN where a window is not recorded). A wheel's
    ``p1_w<j>_kN`` and ``p2_w<j>_kN`` are the largest of its rows."""
    m = raw.model
    rows, seen = [], {}
    kN, ms = UNITS["kN"].from_si, UNITS["ms"].from_si
    for p in m.passages:
        seen[p.wheel] = seen.get(p.wheel, 0) + 1
        start, t_ref = m.window_start[p.wheel - 1], p.travel_m / m.v
        x = _recorded(raw.windows[p.wheel - 1]) if start >= 0 else None
        P0 = m.wheel_P0(p.wheel)
        imp = impact_peaks(x, m.dt, t_ref, m.case.metrics, P0, start * m.dt) if x is not None else None
        values = (math.nan,) * 4 if imp is None else (kN(imp.p1), ms(imp.p1_time), kN(imp.p2), ms(imp.p2_time))
        rows.append({"wheel": p.wheel, "passage": seen[p.wheel], "t_ref_ms": ms(t_ref)}
                    | dict(zip(("p1_kN", "p1_time_ms", "p2_kN", "p2_time_ms"), values, strict=True)))  # fmt: skip
    return rows


_NO_IMPACT = {"p1_kN": math.nan, "p2_kN": math.nan, "p1_time_ms": math.nan, "p2_time_ms": math.nan,
              "impact_wheel": 0, "impact_passages": 0, "p1_landing": math.nan}  # fmt: skip


def _worst(found: list[Impact], wheel: int) -> dict[str, float | int]:
    """The largest P1 and the largest P2 over a wheel's passages, with their times."""
    with_p1 = [imp for imp in found if math.isfinite(imp.p1)]
    if not with_p1:
        return dict(_NO_IMPACT)
    a = max(with_p1, key=lambda imp: imp.p1)
    with_p2 = [imp for imp in with_p1 if math.isfinite(imp.p2)]
    b = max(with_p2, key=lambda imp: imp.p2) if with_p2 else Impact(math.nan, math.nan, math.nan, math.nan)
    kN, ms = UNITS["kN"].from_si, UNITS["ms"].from_si
    return {"p1_kN": kN(a.p1), "p2_kN": kN(b.p2), "p1_time_ms": ms(a.p1_time), "p2_time_ms": ms(b.p2_time),
            "impact_wheel": wheel, "impact_passages": len(with_p1), "p1_landing": float(a.p1_landing)}  # fmt: skip


SLEEPER_COLUMNS = sleeper_columns()
"""Every sleeper's peaks, columns of ``supports.parquet`` (:func:`sleeper_metrics`)."""


def sleeper_metrics(raw) -> dict[str, np.ndarray]:
    """Every sleeper's peaks, by the names of :data:`SLEEPER_COLUMNS`, each (N,), sleepers in
    order along the rail; NaN for an instance that diverged.

    Definitions (the kernel keeps them, :attr:`vict_mc.engine.batch.RawResult.sleeper_peaks`):
    maxima over every time step from the first after the static start to the run's end, the
    steps the other running metrics cover, taken at every step (not from the decimated
    histories, which would under-read them). Forces are per rail seat, compression positive,
    and their maxima signed: the largest compression, negative only if that support pulled
    throughout. ``rail_seat_force_max_kN`` is the pad's force (spring and damper) between rail
    and sleeper; ``ballast_force_max_kN`` the sleeper-ballast force (zero while a voided sleeper
    hangs); ``subgrade_force_max_kN`` the ballast-subgrade force. ``sleeper_displacement_max_mm``
    is the largest downward displacement from the unloaded position, ``sleeper_accel_max_g``
    the largest |acceleration| in g (:data:`vict_mc.model.params.G_ACC`). Unlike the instance's track metrics
    (``pad_force_max_kN`` ..., over the monitored sleepers, ``metrics.monitor_half_width_m``),
    these cover every sleeper of the model; over the monitored ones their largest values are
    those metrics.
    """
    n = raw.model.N
    if raw.failed_step >= 0 or raw.sleeper_max is None:
        return {col: np.full(n, np.nan) for col in SLEEPER_COLUMNS}
    peaks = raw.sleeper_peaks
    return {spec.column: spec.to_column(peaks[spec.slot]) for spec in metric_specs(SLEEPER)}


def instance_metrics(raw) -> dict[str, float | int]:
    """The metrics of one instance from the engine's raw result, by column, in the order of
    :func:`vict_mc.engine.metric_table.metric_columns` (every entry of the table of metrics: what
    the kernel kept, converted to the column's unit, and the post-processing).

    ``raw`` is a :class:`vict_mc.engine.batch.RawResult`. Forces are in kN, accelerations in
    g, deflection in mm, time without contact in ms (the longest total of any one wheel).
    Track responses are taken at the monitored sleepers (``metrics.monitor_half_width_m``),
    but ``rail_seat_force_max_kN``: the largest rail-seat (pad) force of any sleeper
    (:func:`sleeper_metrics`), that of the governing sleeper of ``instances.parquet``.
    """
    m, pk = raw.model, raw.peaks
    wheels = len(m.x_w0)  # 4 a car
    starts = np.full(wheels, np.nan)
    t_refs: list[list[float]] = [[] for _ in range(wheels)]
    for p in m.passages:
        starts[p.wheel - 1] = m.window_start[p.wheel - 1] * m.dt
        t_refs[p.wheel - 1].append(p.travel_m / m.v)
    P0 = m.P0 if m.n_cars == 1 else m.P0_wheels
    impacts = summarise_impacts(list(raw.windows), starts, m.dt, t_refs, m.case.metrics, P0)
    out: dict[str, float | int] = {}
    for spec in metric_specs():
        if spec.kind == WHEEL:
            out |= {col: impacts[col] for col in spec.columns(wheels)}
        elif spec.kind == INSTANCE:
            out[spec.column] = (
                impacts[spec.column]
                if spec.where == "post-processing" and spec.compute is None
                else spec.to_column(_si_value(spec, raw, pk))
            )
    return {col: out[col] for col in metric_columns(wheels)}


def _si_value(spec, raw, pk) -> float:
    """A metric's SI value from the raw result: its kernel slot or sleeper row (the largest over
    the wheels or the sleepers where it keeps one a wheel or a sleeper; steps times the time
    step where it counts steps), or its own post-processing."""
    if spec.compute is not None:
        return float(spec.compute(raw))
    value = raw.sleeper_peaks[spec.slot] if spec.where == SLEEPER else getattr(pk, spec.slot)
    if spec.over is not None:
        value = float(np.max(value))
    return value * raw.model.dt if spec.counts_steps else value


# --- Warnings: results that ran but are not to be trusted as they stand ------------------------

CONTACT_LOSS_LIMIT_MS = 1.0
"""Longest loss of contact [ms] at the start of the measurement that does not make a warning.

A loss counts if it overlaps the P1 window or spans the P2 window's start: the wheel is then
in the air when P1 and P2 begin to be measured. The P1 oscillation of the wheel on the Hertz
spring and the rail head is about 1 kHz (:attr:`vict_mc.model.params.Solver.dt_max`), so a loss of
less than about one period (1 ms) is the wheel bouncing in a trough of that oscillation: part
of the impact P1 and P2 measure. A longer one means the wheel flew over the defect and the
impact is its landing, which follows t_ref by the flight time: P1's window (0-2 ms by default)
sees the wheel in the air or only the start of the landing, and P2 follows the landing, not
the impact at the defect. Losses that begin later (the wheel unloading after the impact, which
heavy wheelsets and high speeds show 15-25 ms after t_ref) leave P1 and P2 as measured and are
not reported (``contact_loss_ms`` still counts them)."""

WARN_NOT_REACHED = "defect not reached"
WARN_P2_NOT_RECORDED = "P2 window not recorded"
WARN_P1_AT_EDGE = "P1 at the window's edge"
WARN_CONTACT_LOST = "contact lost at the defect"
WARN_P1_LANDING = "P1 is a landing"
WARNING_REASONS = (WARN_NOT_REACHED, WARN_P2_NOT_RECORDED, WARN_P1_AT_EDGE, WARN_CONTACT_LOST, WARN_P1_LANDING)
"""What :func:`instance_warnings` can report, each reason starting with one of these:

* ``defect not reached``: the case has a discrete defect, but no wheel reaches it within the
  run with its whole P1 window recorded, so P1 and P2 are NaN (a defect beyond
  ``solver.run_distance_m``, or too near the run's end);
* ``P2 window not recorded``: the reported wheel's P1 is there but the run ends before its P2
  window does, so P2 is NaN (raise ``solver.after_defect_m`` or ``solver.run_distance_m``);
* ``P1 at the window's edge``: the reported wheel has no contact peak inside the P1 window,
  and its largest force there is on the window's first or last sample with the force just
  outside that end at least as large: the peak lies outside ``metrics.p1_window_ms`` and P1 is
  only the force at its edge (the P1 and P2 peaks merged into one rising plateau; or the
  impact came before the window);
* ``contact lost at the defect``: a wheel that passed the defect was off the rail, without a
  break, for longer than :data:`CONTACT_LOSS_LIMIT_MS`, in a loss that overlaps the P1 window
  or spans the P2 window's start;
* ``P1 is a landing``: the reported wheel was off the rail for longer than
  :data:`CONTACT_LOSS_LIMIT_MS` in P1's lead-up (:func:`landing_flight`): it flew over the
  start of the defect (a dip's falling side at high speed) and its P1 is the force of its
  landing, not of the wheel running into the defect (``p1_landing`` = 1).
"""

LANDING_LEAD_MS = 2.0
"""How long before the P1 window's start a flight may end and still make P1 its landing [ms]:
two periods of the 1 kHz P1 oscillation (:data:`CONTACT_LOSS_LIMIT_MS`), the time a landing's
own peak takes to come and go."""


def landing_flight(
    force: np.ndarray, dt: float, t_ref: float, p1_time: float, options: MetricOptions, t0: float = 0.0
) -> tuple[float, float] | None:
    """The flight P1 lands from, as (its start relative to ``t_ref`` [s], its duration [s]): the
    longest loss of contact longer than :data:`CONTACT_LOSS_LIMIT_MS` that ends in P1's lead-up,
    from :data:`LANDING_LEAD_MS` before the P1 window's start to P1 itself (``p1_time`` [s]
    after ``t_ref``); None if there is none. Other arguments as for :func:`impact_forces`."""
    lead_lo = t_ref + (options.p1_window_ms[0] - LANDING_LEAD_MS) * 1e-3
    hits = [
        (first - t_ref, last - first + dt)
        for first, last in contact_losses(force, dt, t0)
        if lead_lo <= last < t_ref + p1_time and (last - first + dt) * 1e3 > CONTACT_LOSS_LIMIT_MS
    ]
    return max(hits, key=lambda h: h[1]) if hits else None


def _recorded_passages(raw) -> list[tuple[int, np.ndarray, float, float]]:
    """(wheel, recorded force [N], time of its first sample [s], t_ref [s]) of every wheel
    that passed the defect with some force recorded."""
    m = raw.model
    out = []
    for p in m.passages:
        start = m.window_start[p.wheel - 1]
        x = _recorded(raw.windows[p.wheel - 1]) if start >= 0 else None
        if x is not None:
            out.append((p.wheel, x, start * m.dt, p.travel_m / m.v))
    return out


def _covers(force: np.ndarray, t0: float, t_ref: float, dt: float) -> str:
    """ "covers <a> to <b> ms": the recorded span of a wheel's force around t_ref [ms]."""
    return f"covers {(t0 - t_ref) * 1e3:.1f} to {(t0 + (len(force) - 1) * dt - t_ref) * 1e3:.1f} ms"


def _not_reached(raw, passages: list) -> str:
    """The reason why no wheel has a P1: the defect lies beyond the run, or its P1 window does
    not lie in any wheel's record (too near the run's end)."""
    from ..model import irregularity as irr

    m = raw.model
    run_m = m.n_steps * m.dt * m.v
    if not m.passages:
        first = irr.first_defect_passages(m.case.irregularities, m.case.wheel_offsets)
        travel = min(p.travel_m for p in first)
        return (
            f"{WARN_NOT_REACHED} (the first discrete defect, {first[0].kind}, is met after "
            f"{travel:.3f} m of travel, the run is {run_m:.3f} m)"
        )
    lo, hi = m.case.metrics.p1_window_ms
    where = f"wheel {passages[0][0]}'s {_covers(passages[0][1], *passages[0][2:], m.dt)}, " if passages else ""
    return (
        f"{WARN_NOT_REACHED} (no wheel's record holds its P1 window, {lo:g} to {hi:g} ms from reaching the "
        f"defect: {where}the run is {run_m:.3f} m)"
    )


def p1_edge(
    force: np.ndarray, dt: float, t_ref: float, options: MetricOptions, P0: float, t0: float = 0.0
) -> str | None:
    """:attr:`Impact.p1_edge` of :func:`impact_peaks` (same arguments): "start" or "end" when
    P1 has no contact peak inside its window and lies on that edge with the force beyond it at
    least as large; None otherwise (also when the window is not inside the record)."""
    x, dt, t_ref, t0, P0 = _checked(force, dt, t_ref, t0, P0)
    return _p1(x, dt, t_ref, options, P0, t0)[2]


def contact_losses(force: np.ndarray, dt: float, t0: float = 0.0) -> list[tuple[float, float]]:
    """(first, last) sample time [s] of each run of zero force (the wheel off the rail) in a
    force record ``force`` [N] at ``t0 + n dt`` [s]. A run of n samples lasts n dt (each sample
    stands for one step without contact, as the kernel's ``contact_loss_ms`` counts)."""
    x = _check_force(force)
    dt, t0 = _check_dt(dt), _check_time(t0, "t0")
    off = np.concatenate([[False], x <= 0.0, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(off))
    return [(t0 + a * dt, t0 + (b - 1) * dt) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def flight_at_defect(
    force: np.ndarray, dt: float, t_ref: float, options: MetricOptions, t0: float = 0.0
) -> tuple[float, float] | None:
    """The longest loss of contact that overlaps the P1 window or spans the P2 window's start,
    as (start relative to ``t_ref`` [s], duration [s]); None if there is none. Arguments as for
    :func:`impact_forces`."""
    p1_lo, p1_hi = (t_ref + v * 1e-3 for v in options.p1_window_ms)
    p2_lo = t_ref + options.p2_window_ms[0] * 1e-3
    hits = [
        (first - t_ref, last - first + dt)
        for first, last in contact_losses(force, dt, t0)
        if (first <= p1_hi and last >= p1_lo) or first <= p2_lo <= last
    ]
    return max(hits, key=lambda h: h[1]) if hits else None


def instance_warnings(raw, values: dict | None = None) -> tuple[str, ...]:
    """Why the metrics of one instance that ran are not to be trusted as they stand: a tuple of
    reasons, each starting with one of :data:`WARNING_REASONS` and saying what was found; empty
    if none. ``raw`` is a :class:`vict_mc.engine.batch.RawResult` (not diverged); ``values`` its
    :func:`instance_metrics`, if already computed (else they are computed here). Without a
    discrete defect there is nothing to check (P1 and P2 are NaN by design)."""
    m = raw.model
    if not any(item.discrete for item in m.case.irregularities):
        return ()
    values = instance_metrics(raw) if values is None else values
    wheel = int(values["impact_wheel"])
    if wheel == 0:
        return (_not_reached(raw, _recorded_passages(raw)),)
    opt = m.case.metrics
    passages = _recorded_passages(raw)
    reported = next(p for p in passages if p[0] == wheel and _p1_kN(raw, *p) == values["p1_kN"])
    out = _reported_wheel_warnings(*reported, raw, float(values["p2_kN"]))
    flights: dict[int, tuple[float, float]] = {}  # the longest over each wheel's passages
    for j, force, t0, t_ref in passages:
        flight = flight_at_defect(force, m.dt, t_ref, opt, t0)
        if flight is not None and flight[1] * 1e3 > CONTACT_LOSS_LIMIT_MS and flight[1] > flights.get(j, (0, 0))[1]:
            flights[j] = flight
    for j, (start, lasted) in sorted(flights.items()):
        out.append(
            f"{WARN_CONTACT_LOST} (wheel {j}: off the rail for {lasted * 1e3:.2f} ms from {start * 1e3:.2f} ms "
            f"after reaching it, limit {CONTACT_LOSS_LIMIT_MS:g} ms)"
        )
    return tuple(out)


def _p1_kN(raw, wheel: int, force: np.ndarray, t0: float, t_ref: float) -> float:
    m = raw.model
    return _p1(force, m.dt, t_ref, m.case.metrics, m.wheel_P0(wheel), t0)[0] / 1e3  # a recorded, checked force


def _reported_wheel_warnings(j: int, force: np.ndarray, t0: float, t_ref: float, raw, p2_kN: float) -> list[str]:
    """The reasons about the reported wheel j's own P1 and P2 (see WARNING_REASONS)."""
    m, opt, out = raw.model, raw.model.case.metrics, []
    if math.isnan(p2_kN):
        lo, hi = opt.p2_window_ms
        out.append(
            f"{WARN_P2_NOT_RECORDED} (wheel {j}: its record {_covers(force, t0, t_ref, m.dt)} from reaching "
            f"the defect, the P2 window is {lo:g} to {hi:g} ms)"
        )
    p1, p1_time, edge = _p1(force, m.dt, t_ref, opt, m.wheel_P0(j), t0)
    flight = landing_flight(force, m.dt, t_ref, p1_time, opt, t0) if math.isfinite(p1_time) else None
    if flight is not None:
        start, lasted = flight
        out.append(
            f"{WARN_P1_LANDING} (wheel {j}: off the rail for {lasted * 1e3:.2f} ms from {start * 1e3:.2f} ms, "
            f"it lands {(start + lasted) * 1e3:.2f} ms from reaching the defect; its P1, {p1 / 1e3:.1f} kN at "
            f"{p1_time * 1e3:.2f} ms, is the landing's force)"
        )
    if edge is not None:
        at = opt.p1_window_ms[0 if edge == "start" else 1]
        trend = "falls from before" if edge == "start" else "still rises at"
        out.append(f"{WARN_P1_AT_EDGE} (wheel {j}: the force {trend} {at:g} ms, the window's {edge})")
    return out


def instance_status(warnings: Sequence[str]) -> str:
    """The ``status`` of an instance that ran: "ok", or "warning: <reason>; <reason>" for the
    reasons of :func:`instance_warnings` (which hold no ";", so the status splits back into them)."""
    return f"warning: {'; '.join(warnings)}" if warnings else "ok"

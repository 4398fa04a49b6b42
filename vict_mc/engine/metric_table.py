"""The table of metrics: one :class:`MetricSpec` per metric, the one place a metric is named.

Each entry says what a metric is (its column with the unit's suffix, its label in a railway
engineer's words, its unit, whether it is one value an instance, one a wheel or one a
sleeper) and where it comes from: a running value the kernel keeps (a slot of ``met``, or a
row of the per-sleeper maxima, with the value the kernel starts it from), or post-processing
of the kernel's raw result (P1 and P2, from the force windows). Everything else is derived
from :data:`METRICS`:

* the kernel's slots of ``met`` and their start values (:func:`met_slots`, read by
  :func:`vict_mc.engine.layout.met_slots` and the packing in :mod:`vict_mc.engine.batch`), and
  the rows of per-sleeper maxima (:data:`SLEEPER_ROWS`, :data:`vict_mc.engine.layout.SLEEPER_PEAKS`);
* the fields of :class:`vict_mc.engine.batch.Peaks`;
* the columns of ``instances.parquet`` and ``supports.parquet`` and the values in them
  (:func:`metric_columns`, :func:`vict_mc.engine.metrics.instance_metrics`,
  :func:`vict_mc.engine.metrics.sleeper_metrics`), the SI-to-column conversion included;
* the Parquet files' units metadata and the reports' axis labels (:func:`metric_spec`).

The independent reference (:mod:`vict_mc.model.reference`) computes its own values and shares
none of this arithmetic.

A post-processing metric can also be added at run time, from outside the package, with
:func:`register_metric` (docs/architecture.md, *Adding a metric*); it then appears in every
table a run writes, and in the code fingerprint of the run (:mod:`vict_mc.running.provenance`).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..model.params import G_ACC
from . import load_stats

INSTANCE, WHEEL, SLEEPER = "instance", "wheel", "sleeper"
"""The kinds of metric: one value an instance (a column of ``instances.parquet``), one a wheel
(``instances.parquet``, a column a wheel, ``{j}`` in the name its number from 1) or one a
sleeper (a column of ``supports.parquet``)."""

BIG = 1e300
"""The kernel's start value of a signed running maximum (-BIG) or minimum (+BIG)."""


@dataclass(frozen=True)
class Unit:
    """A column's unit: its name (the column's suffix), the SI unit inside, and the conversion."""

    name: str
    """As the column's name ends and an axis shows it: ``kN``; "" for a count or a label."""
    si: str
    """The SI unit the engine computes in: ``N``."""
    from_si: Callable[[Any], Any]
    """SI value (or array) to the column's unit (one operation, so that every column of a
    quantity is converted alike to the last bit)."""


UNITS: dict[str, Unit] = {
    "kN": Unit("kN", "N", lambda x: x / 1e3),
    "mm": Unit("mm", "m", lambda x: x * 1e3),
    "ms": Unit("ms", "s", lambda x: x * 1e3),
    "g": Unit("g", "m/s²", lambda x: x / G_ACC),  # the package's one gravity constant
    "": Unit("", "", lambda x: x),
}
"""The units of the metric columns, by name."""


@dataclass(frozen=True)
class MetricSpec:
    """One metric (see the module docstring); the table is :data:`METRICS`."""

    column: str
    """Its column, ending in the unit's suffix (``p2_kN``); a per-wheel metric's holds ``{j}``,
    the wheel's number (``p2_w{j}_kN``)."""
    label: str
    """What an axis or a table calls it, in a railway engineer's words (``P2 force``); a
    per-wheel metric's holds ``{j}``."""
    unit: str
    """A key of :data:`UNITS`: ``kN``, ``g``, ``mm``, ``ms``, or "" (a count, a label)."""
    kind: str = INSTANCE
    """:data:`INSTANCE`, :data:`WHEEL` or :data:`SLEEPER`."""
    kernel: str | None = None
    """Where the kernel keeps it: ``met.<slot>`` (a running value of the instance in ``met``, SI),
    ``sleeper.<row>`` (a row of every sleeper's running maxima, SI); None: post-processing
    of the raw result, by :attr:`compute`, or for the P1/P2 family by
    :func:`vict_mc.engine.metrics.summarise_impacts`."""
    start: float | None = None
    """The value the kernel starts its slot or row from (0 for a magnitude's maximum, -BIG for
    a signed maximum, BIG for a minimum); None where the metric reads a slot or row that
    another entry declares, or is not kept by the kernel."""
    over: str | None = None
    """``wheels``: the slot holds one value a wheel and the metric is their largest;
    ``sleepers``: the metric is the largest of a sleeper row; None: one value."""
    counts_steps: bool = False
    """The kernel counts time steps: the SI value is the count times the time step [s]."""
    compute: Callable[[Any], float] | None = None
    """A post-processing metric's SI value from a :class:`vict_mc.engine.batch.RawResult`
    (None for the P1/P2 family and for what the kernel keeps)."""
    doc: str = ""
    """Its definition, in a sentence or two."""

    @property
    def to_column(self) -> Callable[[Any], Any]:
        """The SI-to-column conversion of its unit."""
        return UNITS[self.unit].from_si

    @property
    def where(self) -> str:
        """``met``, ``sleeper`` or ``post-processing``."""
        return self.kernel.split(".", 1)[0] if self.kernel else "post-processing"

    @property
    def slot(self) -> str | None:
        """The name of its slot of ``met`` or its sleeper row, None for post-processing."""
        return self.kernel.split(".", 1)[1] if self.kernel else None

    def columns(self, wheels: int = 4) -> tuple[str, ...]:
        """Its columns: one, or one per wheel of a train of ``wheels`` wheels."""
        if self.kind != WHEEL:
            return (self.column,)
        return tuple(self.column.format(j=j) for j in range(1, wheels + 1))

    def label_of(self, column: str) -> str:
        """The label of one of its columns (a per-wheel one with its wheel's number)."""
        if self.kind != WHEEL:
            return self.label
        return self.label.format(j=_wheel_pattern(self.column).fullmatch(column).group(1))


def _wheel_pattern(template: str) -> re.Pattern:
    head, tail = template.split("{j}")
    return re.compile(re.escape(head) + r"(\d+)" + re.escape(tail))


def _quantile(index: int) -> Callable[[Any], float]:
    """The compute function of entry ``index`` of :func:`load_stats.force_quantiles` (q0.99, q0.999)."""

    def compute(raw) -> float:
        return float(load_stats.force_quantiles(raw)[index])

    return compute


_MONITORED = "at the monitored sleepers (``metrics.monitor_half_width_m`` either side of the defect)"

METRICS: tuple[MetricSpec, ...] = (
    # P1/P2: post-processing of the force windows (vict_mc.engine.metrics, docs/p1-p2.md)
    MetricSpec("p1_kN", "P1 force", "kN", doc="P1 of the wheel that meets the defect first (the reported wheel)."),
    MetricSpec("p2_kN", "P2 force", "kN", doc="P2 of the reported wheel (low-pass filtered peak)."),
    MetricSpec("p1_time_ms", "time of P1 after reaching the defect", "ms", doc="When P1 happens after t_ref."),
    MetricSpec("p2_time_ms", "time of P2 after reaching the defect", "ms", doc="When P2 happens after t_ref."),
    MetricSpec("impact_wheel", "reported wheelset", "", doc="The wheelset of p1_kN and p2_kN (0: none)."),
    MetricSpec("impact_passages", "passages over the defect", "",
               doc="Passages of the reported wheel with a P1 (a wheel flat meets the rail once a turn)."),
    MetricSpec("p1_landing", "P1 a landing (1/0)", "",
               doc="1 where the reported wheel was off the rail in P1's lead-up, so that its P1 is the force of "
                   "its landing from a flight over the defect's start (vict_mc.engine.metrics.landing_flight), "
                   "0 where not, NaN without a P1."),
    MetricSpec("p1_max_kN", "largest P1 force of any wheel", "kN",
               doc="The largest P1 over every wheel of the vehicle or train (NaN only if no wheel has one): "
                   "the P1 of a vehicle's (or train's) pass."),
    MetricSpec("p2_max_kN", "largest P2 force of any wheel", "kN",
               doc="The largest P2 over every wheel of the vehicle or train (NaN only if no wheel has one): "
                   "the P2 of a vehicle's (or train's) pass."),
    MetricSpec("p1_w{j}_kN", "P1 force, wheelset {j}", "kN", WHEEL, doc="P1 of wheelset j (NaN: it did not pass)."),
    MetricSpec("p2_w{j}_kN", "P2 force, wheelset {j}", "kN", WHEEL, doc="P2 of wheelset j (NaN: it did not pass)."),
    # running values the kernel keeps in met
    MetricSpec("force_max_kN", "peak wheel/rail force", "kN", kernel="met.force_max", start=0.0,
               doc="The largest contact force of any wheel at any step."),
    MetricSpec("force_min_kN", "minimum wheel/rail force", "kN", kernel="met.force_min", start=BIG,
               doc="The smallest contact force of any wheel at any step (0: a wheel lost contact)."),
    MetricSpec("contact_loss_ms", "time without contact", "ms", kernel="met.loss_steps", start=0.0, over="wheels",
               counts_steps=True, doc="The longest total time without contact of any one wheel."),
    MetricSpec("wheelset_accel_max_g", "peak wheelset acceleration", "g", kernel="met.wheelset_acc_max", start=0.0,
               doc="The largest |acceleration| of any wheelset."),
    MetricSpec("rail_accel_max_g", "peak rail acceleration", "g", kernel="met.rail_acc_max", start=0.0,
               doc=f"The largest |acceleration| of the rail {_MONITORED}."),
    MetricSpec("sleeper_accel_max_g", "peak sleeper acceleration", "g", kernel="met.sleeper_acc_max", start=0.0,
               doc=f"The largest |acceleration| of a sleeper {_MONITORED}."),
    MetricSpec("ballast_accel_max_g", "peak ballast acceleration", "g", kernel="met.ballast_acc_max", start=0.0,
               doc=f"The largest |acceleration| of the ballast {_MONITORED}."),
    MetricSpec("rail_deflection_max_mm", "peak rail deflection", "mm", kernel="met.rail_deflection_max", start=-BIG,
               doc=f"The largest downward rail deflection {_MONITORED}."),
    MetricSpec("pad_force_max_kN", "peak rail pad force", "kN", kernel="met.pad_force_max", start=-BIG,
               doc=f"The largest rail-seat (pad) force {_MONITORED}, compression positive."),
    MetricSpec("ballast_force_max_kN", "peak ballast force", "kN", kernel="met.ballast_force_max", start=-BIG,
               doc=f"The largest sleeper-ballast force {_MONITORED}, compression positive."),
    MetricSpec("subgrade_force_max_kN", "peak subgrade force", "kN", kernel="met.subgrade_force_max", start=-BIG,
               doc=f"The largest ballast-subgrade force {_MONITORED}, compression positive."),
    MetricSpec("carbody_accel_max_g", "peak car body acceleration", "g", kernel="met.carbody_acc_max", start=0.0,
               doc="The largest |acceleration| of any car body."),
    # post-processing that answers without a discrete defect (a random profile alone) too
    MetricSpec("dynamic_load_factor", "dynamic load factor", "", compute=load_stats.dynamic_load_factor,
               doc="The peak wheel/rail force of any wheel (force_max_kN, full rate) over the static wheel load "
                   "P0 (vict_mc.engine.load_stats.dynamic_load_factor)."),
    MetricSpec("force_q99_kN", "wheel/rail force, 99 % quantile", "kN", compute=_quantile(0),
               doc="The 0.99 quantile of every wheel's force at every decimated history sample after the start's "
                   "transient (vict_mc.engine.load_stats.force_quantiles)."),
    MetricSpec("force_q999_kN", "wheel/rail force, 99.9 % quantile", "kN",
               compute=_quantile(1),
               doc="The 0.999 quantile of the same samples (vict_mc.engine.load_stats.force_quantiles)."),
    MetricSpec("rail_seat_force_max_kN", "peak rail-seat force, any sleeper", "kN", kernel="sleeper.rail_seat_force",
               over="sleepers", doc="The largest rail-seat (pad) force of any sleeper of the model: that of the "
                                    "governing sleeper."),
    # every sleeper's running maxima (rows of st at "mx"), columns of supports.parquet
    MetricSpec("rail_seat_force_max_kN", "peak rail-seat force", "kN", SLEEPER, "sleeper.rail_seat_force", -BIG,
               doc="The sleeper's largest pad force (spring and damper) between rail and sleeper, compression "
                   "positive, signed."),
    MetricSpec("sleeper_displacement_max_mm", "peak sleeper displacement", "mm", SLEEPER, "sleeper.sleeper_disp",
               -BIG, doc="The sleeper's largest downward displacement from the unloaded position."),
    MetricSpec("sleeper_accel_max_g", "peak sleeper acceleration", "g", SLEEPER, "sleeper.sleeper_acc", 0.0,
               doc="The sleeper's largest |acceleration|."),
    MetricSpec("ballast_force_max_kN", "peak ballast force", "kN", SLEEPER, "sleeper.ballast_force", -BIG,
               doc="The largest sleeper-ballast force under the sleeper, compression positive (zero while a "
                   "voided sleeper hangs)."),
    MetricSpec("subgrade_force_max_kN", "peak subgrade force", "kN", SLEEPER, "sleeper.subgrade_force", -BIG,
               doc="The largest ballast-subgrade force under the sleeper, compression positive."),
)  # fmt: skip
"""The built-in metrics, in the order of their columns (and, for what the kernel keeps, of
its slots: the per-wheel slots first)."""

LABELS = ("impact_wheel", "impact_passages", "p1_landing")
"""The columns that label an instance's impact rather than measure it (a report does not
summarise them)."""

_REGISTERED: list[MetricSpec] = []


def metric_specs(kind: str | None = None) -> tuple[MetricSpec, ...]:
    """The table (:data:`METRICS`, then what :func:`register_metric` added), of one kind or all."""
    return tuple(s for s in (*METRICS, *_REGISTERED) if kind is None or s.kind == kind)


def registered() -> tuple[MetricSpec, ...]:
    """The metrics added at run time by :func:`register_metric`."""
    return tuple(_REGISTERED)


def instance_specs() -> tuple[MetricSpec, ...]:
    """The metrics of ``instances.parquet`` (instance and per-wheel ones), in column order."""
    return tuple(s for s in metric_specs() if s.kind != SLEEPER)


def metric_columns(wheels: int = 4) -> tuple[str, ...]:
    """The metric columns of ``instances.parquet`` for a train of ``wheels`` wheels (4 a car),
    in order: per-wheel columns wheel by wheel (``p1_w1_kN``, ``p2_w1_kN``, ``p1_w2_kN``, ...)."""
    out: list[str] = []
    run: list[MetricSpec] = []  # a run of per-wheel metrics, written wheel by wheel
    for spec in (*instance_specs(), None):
        if spec is not None and spec.kind == WHEEL:
            run.append(spec)
            continue
        out += [s.column.format(j=j) for j in range(1, wheels + 1) for s in run]
        run = []
        if spec is not None:
            out.append(spec.column)
    return tuple(out)


def wheel_columns(wheels: int = 4) -> tuple[str, ...]:
    """The per-wheel columns of a train of ``wheels`` wheels, wheel by wheel."""
    specs = metric_specs(WHEEL)
    return tuple(s.column.format(j=j) for j in range(1, wheels + 1) for s in specs)


def summary_metrics() -> tuple[str, ...]:
    """The metric columns a report summarises: all of one car's but the labels
    (:data:`LABELS`) and the per-wheel detail."""
    return tuple(s.column for s in instance_specs() if s.kind == INSTANCE and s.column not in LABELS)


def sleeper_columns() -> tuple[str, ...]:
    """The per-sleeper columns of ``supports.parquet``."""
    return tuple(s.column for s in metric_specs(SLEEPER))


def metric_spec(column: str, kind: str | None = None) -> MetricSpec | None:
    """The entry of a metric column (a per-wheel one of any wheel: ``p2_w7_kN``), None if the
    column is no metric. A column of both tables (``sleeper_accel_max_g``) is the instance's
    unless ``kind`` is :data:`SLEEPER`."""
    specs = metric_specs(kind) if kind else (*instance_specs(), *metric_specs(SLEEPER))
    for spec in specs:
        if spec.column == column or (spec.kind == WHEEL and _wheel_pattern(spec.column).fullmatch(column)):
            return spec
    return None


def register_metric(spec: MetricSpec) -> MetricSpec:
    """Add a post-processing metric to the table at run time: ``spec.compute(raw)`` gives its SI
    value from an instance's :class:`vict_mc.engine.batch.RawResult`. It becomes a column of
    ``instances.parquet`` (after the built-in ones), with its unit in the file's metadata and its
    label on the report's axes, and part of the code fingerprint of a run (a run resumes only
    with the same metrics registered). A metric the kernel keeps is an entry of
    :data:`METRICS` instead, with its update in the kernel (docs/architecture.md). Returns
    ``spec``; a bad entry raises ValueError saying what is wrong."""
    if spec.kernel is not None or spec.compute is None or spec.kind != INSTANCE:
        raise ValueError(f"{spec.column}: a metric added at run time is one value an instance computed after the "
                         "run (kind 'instance', a compute function, no kernel slot); a kernel metric is an entry "
                         "of METRICS")  # fmt: skip
    _check(spec)
    if metric_spec(spec.column, INSTANCE) is not None:
        raise ValueError(f"{spec.column}: already a metric column")
    _REGISTERED.append(spec)
    return spec


def unregister_metric(column: str) -> None:
    """Remove a metric :func:`register_metric` added (no error if there is none)."""
    _REGISTERED[:] = [s for s in _REGISTERED if s.column != column]


def _check(spec: MetricSpec) -> None:
    if spec.unit not in UNITS:
        raise ValueError(f"{spec.column}: unit {spec.unit!r} is none of {sorted(UNITS)}")
    if spec.unit and not spec.column.endswith(f"_{spec.unit}"):
        raise ValueError(f"{spec.column}: a column's name ends in its unit, '_{spec.unit}'")
    if spec.kind not in (INSTANCE, WHEEL, SLEEPER):
        raise ValueError(f"{spec.column}: kind {spec.kind!r} is none of instance, wheel, sleeper")
    if (spec.kind == WHEEL) != ("{j}" in spec.column):
        raise ValueError(f"{spec.column}: a per-wheel metric's column holds '{{j}}', and only its")


# --- what the kernel keeps, derived from the table ----------------------------------------------


@dataclass(frozen=True)
class KernelSlot:
    """A running value the kernel keeps: a slot of ``met`` or a row of per-sleeper maxima."""

    name: str
    """Its name (the field of :class:`vict_mc.engine.batch.Peaks`, the key of ``sleeper_peaks``)."""
    start: float
    """The value it starts from, before the first step."""
    per_wheel: bool
    """One value a wheel (4 C slots for C cars), else one."""
    doc: str
    """What it holds, with its SI unit."""


def _kernel_slots(where: str) -> tuple[KernelSlot, ...]:
    out = []
    for spec in METRICS:
        if spec.where != where or spec.start is None:
            continue
        unit = "steps" if spec.counts_steps else UNITS[spec.unit].si
        per = ", per wheel" if spec.over == "wheels" else ""
        out.append(KernelSlot(spec.slot, spec.start, spec.over == "wheels", f"{spec.label}{per} [{unit}]"))
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise ValueError(f"a kernel {where} slot declared twice with a start value: {names}")
    return tuple(out)


MET_METRIC_SLOTS = tuple(sorted(_kernel_slots("met"), key=lambda s: not s.per_wheel))
"""The metrics' slots of the kernel's ``met``: the per-wheel ones, then the others, each group
in table order (:func:`vict_mc.engine.layout.met_slots` puts them between the kernel's own)."""

SLEEPER_ROWS = _kernel_slots("sleeper")
"""The rows of every sleeper's running maxima the kernel keeps, in table order
(:data:`vict_mc.engine.layout.SLEEPER_PEAKS`)."""


def _check_table() -> None:
    for spec in METRICS:
        _check(spec)
        if spec.kernel and spec.start is None:
            declared = {s.name for s in (MET_METRIC_SLOTS if spec.where == "met" else SLEEPER_ROWS)}
            if spec.slot not in declared:
                raise ValueError(f"{spec.column}: reads {spec.kernel}, which no entry declares with a start value")
    columns = [(s.kind == SLEEPER, s.column) for s in METRICS]
    if len(set(columns)) != len(columns):
        raise ValueError("a metric column named twice in one table")


_check_table()

"""One human label and unit for every quantity a report, table or figure shows.

:func:`quantity` is the single lookup: any column of a run's tables (``instances``, ``supports``,
``histories``) or any dotted study key gives a :class:`Quantity` with a name a railway engineer
reads ("pad stiffness"), the unit it is *shown* in ("MN/m") and the factor from the stored SI
value to the shown one. Every figure axis, legend entry, table header and caption takes its
words from here, so one quantity reads the same everywhere and is shown in one unit:

- stiffnesses in MN/m, dampings in kN s/m, angles in mrad, accelerations in g (histories store
  m/s²: they are divided by :data:`vict_mc.model.params.G_ACC`, the metrics' own g), rail and
  sleeper deflections in mm, times of a history in ms;
- a count reads ``[count]``, a ratio or a flag ``[–]``.

Inputs are keyed by their dotted study path (``track.Kp``, ``track.damaged_fastenings.count``,
``irregularity.0.angle_rad``: an irregularity's keys by its kind, which the study gives), the
per-sleeper summaries and governing-sleeper columns of ``instances.parquet`` by their column.
Metrics take the labels and units of the table of metrics (:mod:`vict_mc.engine.metric_table`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

from ..engine.metric_table import SLEEPER, metric_spec
from ..model.params import G_ACC

DIMENSIONLESS = "–"
"""The unit written for a ratio, a factor or a 1/0 flag."""
COUNT = "count"
"""The unit written for a number of things (sleepers, damaged fastenings)."""


@dataclass(frozen=True)
class Quantity:
    """How a stored quantity is shown: ``name`` and ``unit`` as a reader reads them, and
    ``scale``, the factor from the stored (SI or column) value to the shown one."""

    name: str
    unit: str
    scale: float = 1.0

    @property
    def label(self) -> str:
        """The axis label and table header: ``pad stiffness [MN/m]``."""
        return f"{self.name} [{self.unit}]" if self.unit else self.name

    def value(self, stored: float) -> float:
        """A stored value in the shown unit."""
        return stored * self.scale

    def value_text(self, stored: float) -> str:
        """One value with its unit, as a legend entry or a table cell: ``120 MN/m``,
        ``3 damaged fastenings``, ``stiffness factor 0.05``."""
        v = f"{self.value(stored):.4g}"
        if self.unit == COUNT:
            return f"{v} {self.name}"
        if self.unit in (DIMENSIONLESS, ""):
            return f"{self.name} {v}"
        return f"{v} {self.unit}"


DISPLAY = {
    "N/m": ("MN/m", 1e-6), "N s/m": ("kN s/m", 1e-3), "N m^2": ("MN m²", 1e-6), "kg m^2": ("kg m²", 1.0),
    "kg/m^3": ("kg/m³", 1.0), "kg/m": ("kg/m", 1.0), "rad": ("mrad", 1e3), "m/s^2": ("g", 1.0 / G_ACC),
    "Pa": ("MPa", 1e-6), "deg": ("°", 1.0),
}  # fmt: skip
"""The unit each SI unit of a stored value is shown in, and the factor to it."""


def _si(name: str, si_unit: str) -> Quantity:
    unit, scale = DISPLAY.get(si_unit, (si_unit, 1.0))
    return Quantity(name, unit, scale)


# ---- inputs: (name, SI unit of the stored value), by dotted study key ----

_SECTIONS = {
    "vehicle": {
        "speed_kmh": ("speed", "km/h"), "Mc": ("car body mass", "kg"), "Jc": ("car body pitch inertia", "kg m^2"),
        "Mt": ("bogie frame mass", "kg"), "Jt": ("bogie pitch inertia", "kg m^2"),
        "Mw": ("unsprung mass per axle", "kg"), "Ks1": ("primary suspension stiffness", "N/m"),
        "Cs1": ("primary suspension damping", "N s/m"), "Ks2": ("secondary suspension stiffness", "N/m"),
        "Cs2": ("secondary suspension damping", "N s/m"), "lc": ("half distance between bogie centres", "m"),
        "lt": ("half bogie wheelbase", "m"), "length_m": ("car length", "m"), "gap_m": ("gap to the car ahead", "m"),
    },
    "track": {
        "m": ("rail mass", "kg/m"), "EI": ("rail bending stiffness", "N m^2"), "spacing_m": ("sleeper spacing", "m"),
        "Ms": ("sleeper mass", "kg"), "Mb": ("ballast mass", "kg"), "Kp": ("pad stiffness", "N/m"),
        "Cp": ("pad damping", "N s/m"), "Kb": ("ballast stiffness", "N/m"), "Cb": ("ballast damping", "N s/m"),
        "Kf": ("subgrade stiffness", "N/m"), "Cf": ("subgrade damping", "N s/m"),
        "Kw": ("ballast shear stiffness", "N/m"), "Cw": ("ballast shear damping", "N s/m"),
        "ballast_density_kg_m3": ("ballast density", "kg/m^3"), "min_spacing_m": ("smallest sleeper spacing", "m"),
    },
    "contact": {"R": ("wheel radius", "m")},
    "track.ballast": {
        "depth_m": ("ballast depth under the sleeper", "m"), "stress_angle_deg": ("ballast stress angle", "deg"),
        "support_length_m": ("supporting length of half a sleeper", "m"),
        "sleeper_width_m": ("width of the sleeper's bottom", "m"), "modulus_Pa": ("ballast modulus", "Pa"),
        "reference_density_kg_m3": ("reference ballast density", "kg/m^3"),
        "modulus_density_exponent": ("exponent of the ballast modulus in density", DIMENSIONLESS),
    },
}  # fmt: skip

_SELECTIONS = {"damaged_fastenings": "damaged fastenings", "voided_sleepers": "voided sleepers"}
_SELECTION_KEYS = {
    "probability": ("probability of {what} at a sleeper", DIMENSIONLESS), "near_m": ("position of the {what}", "m"),
    "stiffness_factor": ("pad stiffness factor of a damaged fastening", DIMENSIONLESS),
    "damping_factor": ("pad damping factor of a damaged fastening", DIMENSIONLESS),
}  # fmt: skip

_IRREGULARITY = {
    "dipped_joint": {"angle_rad": ("dip angle 2α", "rad"), "position_m": ("joint position", "m"),
                     "half_length_m": ("dip half-length a", "m"), "rounding_m": ("dip rounding length", "m")},
    "step_joint": {"height_m": ("step height", "mm", 1e3), "position_m": ("step position", "m"),
                   "R": ("wheel radius", "m")},
    "corrugation": {"wavelength_m": ("corrugation wavelength", "m"), "depth_m": ("corrugation depth", "mm", 1e3),
                    "start_m": ("start of the corrugation", "m"), "length_m": ("corrugated length", "m")},
    "wheel_flat": {"length_m": ("wheel flat length", "mm", 1e3), "position_m": ("wheel flat position", "m"),
                   "R": ("wheel radius", "m")},
    "random_profile": {"sd_mm": ("track profile SD", "mm"), "d1_sd_mm": ("track profile SD, D1 band", "mm"),
                       "scale": ("profile amplitude factor", DIMENSIONLESS), "dx_m": ("profile grid step", "m"),
                       "quality_speed_kmh": ("line speed of the quality class", "km/h"),
                       "quality_fraction": ("place in the quality class", DIMENSIONLESS)},
}  # fmt: skip
"""An irregularity's keys by its kind: (name, unit shown[, factor from the stored SI value])."""

_SUMMARIES = {
    "track.sleepers": ("sleepers", COUNT), "track.spacing_mean_m": ("mean sleeper spacing", "m"),
    "track.spacing_std_m": ("SD of the sleeper spacing", "mm", 1e3), "track.Kp_mean_N_m": ("mean pad stiffness", "N/m"),
    "track.Kb_mean_N_m": ("mean ballast stiffness", "N/m"), "track.Mb_mean_kg": ("mean ballast mass", "kg"),
    "track.n_damaged": ("damaged fastenings", COUNT), "track.n_voided": ("voided sleepers", COUNT),
    "governing.sleeper": ("governing sleeper (index)", COUNT), "governing.x_m": ("governing sleeper's position", "m"),
    "governing.Kp_N_m": ("governing sleeper's pad stiffness", "N/m"),
    "governing.spacing_before_m": ("governing sleeper's spacing to the one before", "m"),
    "governing.spacing_after_m": ("governing sleeper's spacing to the one after", "m"),
    "governing.damaged": ("governing sleeper's fastening damaged (1/0)", DIMENSIONLESS),
    "governing.voided": ("governing sleeper voided (1/0)", DIMENSIONLESS),
}  # fmt: skip
"""Columns of ``instances.parquet`` that summarise the per-sleeper inputs and the governing sleeper."""

_SUPPORTS = {
    "x_m": ("position along the rail", "m"), "sleeper": ("sleeper (index)", COUNT),
    "spacing_before_m": ("spacing to the sleeper before", "m"),
    "spacing_after_m": ("spacing to the sleeper after", "m"),
    "gap_m": ("void gap under the sleeper", "mm", 1e3), "damaged": ("fastening damaged (1/0)", DIMENSIONLESS),
    "voided": ("sleeper voided (1/0)", DIMENSIONLESS), "rail_length_m": ("modelled rail length", "m"),
}  # fmt: skip
"""Columns of ``supports.parquet`` that are no metric (one row per sleeper; its properties take the
track's labels, its metrics the table of metrics')."""

_HISTORIES = {
    "rail_disp_m": ("rail deflection", "mm", 1e3), "rail_acc_m_s2": ("rail acceleration", "m/s^2"),
    "sleeper_acc_m_s2": ("sleeper acceleration", "m/s^2"), "ballast_acc_m_s2": ("ballast acceleration", "m/s^2"),
    "rail_seat_force_kN": ("rail-seat force", "kN"), "sleeper_disp_mm": ("sleeper displacement", "mm"),
    "ballast_force_kN": ("ballast force", "kN"), "probe_s_m": ("probe position", "m"),
}  # fmt: skip
"""History channels at a probe (``<channel>_p<k>``), :func:`vict_mc.running.tables.history_frame`."""


def _entry(spec: tuple) -> Quantity:
    name, unit, *scale = spec
    if scale:
        return Quantity(name, unit, scale[0])
    return _si(name, unit)


def _metric(column: str, table: str) -> Quantity | None:
    """A metric column's name and unit from the table of metrics (a ``supports`` column: the
    sleeper's own metric of that name)."""
    spec = metric_spec(column, SLEEPER if table == "supports" else None)
    if spec is None:
        return None
    return Quantity(spec.label_of(column), spec.unit or DIMENSIONLESS)  # a ratio or a flag: [–]


def _history(column: str) -> Quantity | None:
    if column == "t_s":
        return Quantity("time", "ms", 1e3)
    if column == "force_kN":  # any wheel's
        return Quantity("wheel/rail force", "kN")
    m = re.fullmatch(r"force_w(\d+)_kN", column)
    if m:
        return Quantity(f"wheel/rail force, wheelset {m.group(1)}", "kN")
    m = re.fullmatch(r"(wheelset|bogie|carbody)(\d*)_acc_m_s2", column)
    if m:
        what = {"wheelset": "wheelset", "bogie": "bogie", "carbody": "car body"}[m.group(1)]
        return _si(f"{what}{' ' + m.group(2) if m.group(2) else ''} acceleration", "m/s^2")
    m = re.fullmatch(r"(\w+?)_p(\d+)", column)
    if m and m.group(1) in _HISTORIES:
        q = _entry(_HISTORIES[m.group(1)])
        k = int(m.group(2))
        return Quantity(q.name + (f", probe {k + 1}" if k else ""), q.unit, q.scale)
    return None


def _input(key: str, kinds: tuple[str, ...]) -> Quantity | None:
    key = re.sub(r"^vehicle\.0\.", "vehicle.", key)  # a train's first car stands for the train
    car = re.fullmatch(r"vehicle\.(\d+)\.(\w+)", key)
    if car and car.group(2) in _SECTIONS["vehicle"]:
        q = _entry(_SECTIONS["vehicle"][car.group(2)])
        return Quantity(f"{q.name}, car {int(car.group(1)) + 1}", q.unit, q.scale)
    if key in _SUMMARIES:
        return _entry(_SUMMARIES[key])
    section, _, rest = key.rpartition(".")
    if section in _SECTIONS and rest in _SECTIONS[section]:
        return _entry(_SECTIONS[section][rest])
    m = re.fullmatch(r"track\.(damaged_fastenings|voided_sleepers)\.(\w+)", key)
    if m:
        what, sub = _SELECTIONS[m.group(1)], m.group(2)
        if sub == "count":
            return Quantity(what, COUNT)
        if sub == "gap_m":
            return Quantity("void gap", "mm", 1e3)
        if sub in _SELECTION_KEYS:
            name, unit = _SELECTION_KEYS[sub]
            return Quantity(name.format(what=what), unit)
    m = re.fullmatch(r"irregularity\.(\d+)", key)
    if m:  # an irregularity drawn at random as a whole (a random profile's block of u)
        kind = kinds[int(m.group(1))] if int(m.group(1)) < len(kinds) else ""
        return Quantity({"random_profile": "track profile"}.get(kind, "irregularity"), "")
    m = re.fullmatch(r"track\.(damaged_fastenings|voided_sleepers)", key)
    if m:  # a selection's block of u: which sleepers it takes
        what = {"damaged_fastenings": "which fastenings are damaged", "voided_sleepers": "which sleepers are voided"}
        return Quantity(what[m.group(1)], "")
    m = re.fullmatch(r"irregularity\.(\d+)\.(\w+)", key)
    if m:
        j, field = int(m.group(1)), m.group(2)
        kind = kinds[j] if j < len(kinds) else None
        table = _IRREGULARITY.get(kind) or next((t for t in _IRREGULARITY.values() if field in t), {})
        if field in table:
            return _entry(table[field])
    m = re.fullmatch(r"governing\.(\w+)", key)
    if m and m.group(1) in _SECTIONS["track"]:
        q = _entry(_SECTIONS["track"][m.group(1)])
        return Quantity(f"governing sleeper's {q.name}", q.unit, q.scale)
    return None


def _humane(column: str) -> Quantity:
    """A column the registry does not know: its words without the code's punctuation and no
    unit (the figure check flags a label without one)."""
    words = re.sub(r"[._]+", " ", re.sub(r"^(vehicle|track|irregularity|contact|solver)\.(\d+\.)?", "", column))
    return Quantity(words.strip(), "")


@lru_cache(maxsize=4096)
def _lookup(column: str, kinds: tuple[str, ...], table: str) -> Quantity:
    if table == "supports" and column in _SUPPORTS:
        return _entry(_SUPPORTS[column])
    if table == "supports" and column in _SECTIONS["track"]:  # a sleeper's own property (Kp, Mb, ...)
        return _entry(_SECTIONS["track"][column])
    return _metric(column, table) or _history(column) or _input(column, kinds) or _humane(column)


def kinds_of(study) -> tuple[str, ...]:
    """The kinds of a study's irregularities, in order (``irregularity.<j>`` is the j-th)."""
    if study is None:
        return ()
    return tuple(str(item.get("kind", "")) for item in study.base.get("irregularity", []))


def quantity(column: str, study=None, table: str = "instances") -> Quantity:
    """How ``column`` is shown: any column of a run's ``table`` (``instances``, ``supports``,
    ``histories``) or dotted study key. ``study`` resolves ``irregularity.<j>.<key>`` by the
    j-th irregularity's kind; without it, by the key where one kind has it."""
    return _lookup(column, kinds_of(study), table)


def label(column: str, study=None, table: str = "instances") -> str:
    """The label with its unit: ``track.Kp`` -> ``pad stiffness [MN/m]``."""
    return quantity(column, study, table).label


def value_text(column: str, value: float, study=None, table: str = "instances") -> str:
    """One value of ``column`` with its unit (a legend entry): ``vehicle.speed_kmh``, 80 ->
    ``80 km/h``; ``track.damaged_fastenings.count``, 3 -> ``3 damaged fastenings``."""
    return quantity(column, study, table).value_text(value)


def header(column: str, study=None, table: str = "instances") -> str:
    """A table header: the label, with the raw column beside it in code type so that a reader
    finds the column in the CSV and Parquet files (markdown)."""
    return f"{label(column, study, table)} `{column}`"


def metric_name(column: str) -> str:
    """A metric's name without its unit (``p2_kN`` -> ``P2 force``), for sentences."""
    return quantity(column).name

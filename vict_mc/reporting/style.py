"""The publication figure style: one place for fonts, sizes, colours and output formats.

Every figure of vict-mc is drawn inside :func:`figure` and written by :func:`save`, so a
journal's column width or font size changes here only. Colours are the Okabe & Ito (2008)
colour-blind-safe palette; axis labels carry their units (:func:`label`).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
from collections.abc import Iterator
from pathlib import Path

import matplotlib

# Files only, no display: except in a Jupyter kernel, whose backend is the notebook's to choose
# (``%matplotlib inline`` even under MPLBACKEND=Agg), so that importing vict_mc never stops the
# notebook's figures from showing.
if "ipykernel" not in sys.modules and "inline" not in os.environ.get("MPLBACKEND", ""):
    matplotlib.use("Agg")
import matplotlib.pyplot as plt

from ..engine.metric_table import SLEEPER, metric_spec

MM = 1 / 25.4
"""One millimetre in inches."""
SINGLE_COLUMN = 88 * MM
"""Width of a single journal column [in] (Elsevier: 90 mm; 88 leaves room)."""
DOUBLE_COLUMN = 180 * MM
"""Width of a double journal column [in] (Elsevier: 190 mm)."""

OKABE_ITO = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")
"""Okabe & Ito's colour-blind-safe palette (blue, vermillion, green, purple, orange, sky, yellow, black)."""

RC = {
    "font.family": "DejaVu Sans",
    "font.size": 8,
    "axes.labelsize": 8,
    "axes.titlesize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "axes.prop_cycle": matplotlib.cycler(color=OKABE_ITO),
    "axes.grid": True,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.5,
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.0,
    "lines.markersize": 3.5,
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.02,
    "pdf.fonttype": 42,  # embed TrueType: editable text in the PDF
    "svg.fonttype": "none",
}

UNITS = {"kN": "kN", "g": "g", "mm": "mm", "ms": "ms", "kmh": "km/h", "m": "m", "s": "s", "kg": "kg", "rad": "rad"}

LABELS = {
    "vehicle.speed_kmh": "speed",
    "vehicle.Mw": "unsprung mass per axle",
    "track.Kp": "rail pad stiffness",
    "track.ballast_density_kg_m3": "ballast density",
    "irregularity.0.wavelength_m": "corrugation wavelength",
    "rail_acc_m_s2": "rail acceleration",
    "rail_disp_m": "rail deflection",
    "force_w1_kN": "wheel/rail force, wheelset 1",
    "t_s": "time",
    "force_kN": "wheel/rail force",
}
"""Labels of inputs and history channels; a metric's label and unit are its entry's in the table
of metrics (:func:`vict_mc.engine.metric_table.metric_spec`)."""
UNIT_OF = {"vehicle.Mw": "kg", "track.Kp": "N/m"}


SUPPORTS = "supports."
"""A column of ``supports.parquet`` named with this prefix (``supports.sleeper_accel_max_g``) is
labelled as the sleeper's own metric (``instances.parquet``'s of the same name differ)."""


def _metric(column: str):
    """The table of metrics' entry of a column and the column without its prefix (None, column)."""
    if column.startswith(SUPPORTS):
        bare = column[len(SUPPORTS) :]
        return metric_spec(bare, SLEEPER), bare
    return metric_spec(column), column


def name(column: str) -> str:
    """What a column is, without its unit: a metric's label (``p2_kN`` -> ``P2 force``), else
    :data:`LABELS`' entry, else the column itself."""
    spec, bare = _metric(column)
    return spec.label_of(bare) if spec is not None else LABELS.get(bare, bare)


def label(column: str) -> str:
    """An axis label with its unit from a column name: ``p2_kN`` -> ``P2 force [kN]``. A train's
    first car stands for the train (``vehicle.0.speed_kmh`` is ``vehicle.speed_kmh``); a
    ``supports.`` column is the sleeper's own (:data:`SUPPORTS`)."""
    spec, column = _metric(column)
    if spec is not None:
        return f"{spec.label_of(column)} [{spec.unit}]" if spec.unit else spec.label_of(column)
    column = re.sub(r"^vehicle\.0\.", "vehicle.", column)
    shown = LABELS.get(column, column)
    if column.endswith((".sd_mm", ".d1_sd_mm")):  # a random profile's track quality
        return "track profile SD, D1 band [mm]" if column.endswith("d1_sd_mm") else "track profile SD [mm]"
    if column in UNIT_OF:
        return f"{shown} [{UNIT_OF[column]}]"
    unit = column.rsplit("_", 1)[-1] if "_" in column else ""
    if unit in UNITS:
        return f"{shown} [{UNITS[unit]}]"
    for suffix, u in (("_N_m", "N/m"), ("_m_s2", "m/s²"), ("_kg_m3", "kg/m³"), ("_m", "m")):
        if column.endswith(suffix):
            return f"{LABELS.get(column, column[: -len(suffix)])} [{u}]"
    return shown


def log_ticks(ax) -> None:
    """Readable ticks on a log x axis: across less than two decades, plain numbers (0.05, not
    5×10⁻²) at 1, 2 and 5 times each power of ten; across more, the powers of ten alone. No
    other minor labels (they overlap)."""
    from matplotlib import ticker

    lo, hi = ax.get_xlim()
    if hi / lo < 100:
        plain = ticker.FuncFormatter(lambda v, _: f"{v:g}")
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_locator(ticker.LogLocator(subs=(2.0, 5.0)))
        ax.xaxis.set_minor_formatter(plain)
    else:  # powers of ten only
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())


def value_label(column: str, value: float) -> str:
    """A legend entry for one value of a swept column: ``vehicle.speed_kmh``, 80 -> ``80 km/h``;
    without a unit ``track.damaged_fastenings.count``, 3 -> ``damaged fastenings count = 3``."""
    unit = label(column).rsplit(" [", 1)
    if len(unit) == 2:
        return f"{value:g} {unit[1].rstrip(']')}"
    shown = LABELS.get(column) or column.split(".", 1)[-1].replace("_", " ").replace(".", " ")
    return f"{shown} = {value:g}"


@contextlib.contextmanager
def figure(width: float = SINGLE_COLUMN, aspect: float = 0.75, nrows: int = 1, ncols: int = 1, **kw) -> Iterator:
    """A figure of the given width [in] and height = aspect x width, in the house style."""
    with plt.rc_context(RC):
        fig, ax = plt.subplots(nrows, ncols, figsize=(width, width * aspect), constrained_layout=True, **kw)
        try:
            yield fig, ax
        finally:
            plt.close(fig)


def save(fig, stem: Path) -> list[Path]:
    """Write ``stem.png`` (300 dpi) and ``stem.pdf`` (vector); returns the paths. The PDF carries
    no creation date, so a figure drawn again from the same numbers is the same file."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    with plt.rc_context(RC):
        fig.savefig(paths[0], dpi=300)
        fig.savefig(paths[1], metadata={"CreationDate": None})
    return paths

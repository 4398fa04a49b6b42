"""The publication figure style: one place for fonts, sizes, colours and output formats.

Every figure of vict-mc is drawn inside :func:`figure` and written by :func:`save`, so a
journal's column width or font size changes here only. Colours are the Okabe & Ito (2008)
colour-blind-safe palette; axis labels carry their units (:func:`label`).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

# Files only, no display: except in a Jupyter kernel, whose backend is the notebook's to choose
# (``%matplotlib inline`` even under MPLBACKEND=Agg), so that importing vict_mc never stops the
# notebook's figures from showing.
if "ipykernel" not in sys.modules and "inline" not in os.environ.get("MPLBACKEND", ""):
    matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib import category, colors
from matplotlib.container import ErrorbarContainer
from matplotlib.lines import Line2D

from . import labels

if TYPE_CHECKING:
    from matplotlib.text import Text


MM = 1 / 25.4
"""One millimetre in inches."""
SINGLE_COLUMN = 90 * MM
"""Width of a single journal column [in]: 90 mm (Elsevier, "Artwork sizing", the publisher's
author instructions: single column 90 mm, one and a half 140 mm, double 190 mm)."""
ONE_AND_HALF_COLUMN = 140 * MM
"""Width of one and a half journal columns [in]: 140 mm (Elsevier, "Artwork sizing")."""
DOUBLE_COLUMN = 190 * MM
"""Width of a double journal column, the full text width [in]: 190 mm (Elsevier, "Artwork sizing")."""
WIDTHS = {"single": SINGLE_COLUMN, "one-and-a-half": ONE_AND_HALF_COLUMN, "double": DOUBLE_COLUMN}
"""The column widths a study's ``[report] width`` may name."""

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
    "savefig.bbox": "standard",  # the figure's own size: exactly the column width (the layout keeps text inside)
    "pdf.fonttype": 42,  # embed TrueType: editable text in the PDF
    "svg.fonttype": "none",
}

GREY = "#999999"
"""A neutral grey beside the palette (its yellow is too pale for a line on white)."""

TOL = {"indigo": "#332288", "wine": "#882255", "green": "#117733", "olive": "#999933"}
"""Four colours of Paul Tol's colour-blind-safe qualitative scheme (SRON technical note
SRON/EPS/TN/09-002, "Colour Schemes"), for the forces group's metrics beyond Okabe & Ito's eight."""

METRIC_COLORS = {
    "p1_kN": OKABE_ITO[0], "p2_kN": OKABE_ITO[1], "p1_time_ms": OKABE_ITO[0], "p2_time_ms": OKABE_ITO[1],
    "force_max_kN": OKABE_ITO[7], "force_min_kN": OKABE_ITO[5], "pad_force_max_kN": OKABE_ITO[2],
    "rail_seat_force_max_kN": OKABE_ITO[4], "ballast_force_max_kN": OKABE_ITO[3], "subgrade_force_max_kN": GREY,
    "contact_loss_ms": OKABE_ITO[7], "wheelset_accel_max_g": OKABE_ITO[2], "rail_accel_max_g": OKABE_ITO[3],
    "sleeper_accel_max_g": OKABE_ITO[4], "ballast_accel_max_g": OKABE_ITO[5], "carbody_accel_max_g": OKABE_ITO[7],
    "rail_deflection_max_mm": OKABE_ITO[2], "force_q99_kN": TOL["wine"], "force_q999_kN": TOL["indigo"],
    "p1_max_kN": TOL["green"], "p2_max_kN": TOL["olive"],
}  # fmt: skip
"""One colour per metric in every figure: P1 always blue and P2 always vermillion (and their
times with them); within a metric group (forces, accelerations) no two metrics share one."""


def color(column: str, default: str = OKABE_ITO[0]) -> str:
    """The colour of a metric in every figure (:data:`METRIC_COLORS`); ``default`` for others."""
    return METRIC_COLORS.get(column, default)


def label(column: str, study=None) -> str:
    """An axis label with its unit (:func:`vict_mc.reporting.labels.label`): ``p2_kN`` ->
    ``P2 force [kN]``, ``track.Kp`` -> ``pad stiffness [MN/m]``."""
    return labels.label(column, study)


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


def value_label(column: str, value: float, study=None) -> str:
    """A legend entry for one value of a swept column (:func:`vict_mc.reporting.labels.value_text`):
    ``vehicle.speed_kmh``, 80 -> ``80 km/h``; ``track.damaged_fastenings.count``, 3 -> ``3 damaged fastenings``."""
    return labels.value_text(column, value, study)


@contextlib.contextmanager
def figure(width: float = SINGLE_COLUMN, aspect: float = 0.75, nrows: int = 1, ncols: int = 1, **kw) -> Iterator:
    """A figure of the given width [in] and height = aspect x width, in the house style."""
    with plt.rc_context(RC):
        fig, ax = plt.subplots(nrows, ncols, figsize=(width, width * aspect), constrained_layout=True, **kw)
        try:
            yield fig, ax
        finally:
            plt.close(fig)


PUBLICATION_DPI = 300
"""The PNG resolution of a figure set's figures (`vict-mc figures`): a journal's for line art in colour."""
REPORT_DPI = 200
"""The PNG resolution of a report's figures: sharp on a screen and in a printed page (their PDFs are vector)."""
REPORT_PDF_FONTTYPE = 3
"""A report's PDFs carry their glyphs as vector Type 3 procedures (no TrueType subset to build for
each file: the report takes seconds, not tens of them); a figure set's, for a journal, embed
TrueType (Type 42) fonts, as publishers ask (:data:`RC`)."""

FIGURE_KEY = "vict-mc figure"
"""The PNG text chunk that carries a figure's :func:`describe` (read by :mod:`vict_mc.reporting.figcheck`)."""


def _axis(ax, which: str) -> dict:
    axis = ax.xaxis if which == "x" else ax.yaxis
    siblings = (ax.get_shared_x_axes() if which == "x" else ax.get_shared_y_axes()).get_siblings(ax)
    shared = [s for s in siblings if s is not ax]
    text = axis.get_label().get_text()
    names = [t.get_text() for t in axis.get_ticklabels() if t.get_text()]
    worded = bool(names) and not any(_number(t) for t in names)  # ticks named in words, not numbers
    categorical = worded or isinstance(axis.get_converter(), category.StrCategoryConverter)
    ticks = names if categorical else []
    shared_labels = [(s.xaxis if which == "x" else s.yaxis).get_label().get_text() for s in shared]
    return {"label": text, "categorical": categorical, "ticks": ticks,
            "shared_label": next((t for t in shared_labels if t), "")}  # fmt: skip


def _number(text: str) -> bool:
    """Whether a tick label is a number (``0.5``, ``−2``, ``10²`` in mathtext), not words."""
    bare = re.sub(r"\\mathdefault|\\times|[${}^]", "", text)
    return bool(re.fullmatch(r"[\d.,\s+\-−e]*", bare)) and bool(re.search(r"\d", bare))


def _style(artist) -> dict:
    return {"linestyle": str(artist.get_linestyle()), "marker": str(artist.get_marker())}


def _lines(ax) -> list[dict]:
    caps = {id(line) for c in ax.containers if isinstance(c, ErrorbarContainer) for line in c.lines[1]}
    out = []
    for line in ax.lines:
        if not line.get_visible() or id(line) in caps or len(line.get_xdata()) == 0:
            continue
        out.append({"label": str(line.get_label()), "gid": line.get_gid() or "", "n": len(line.get_xdata()),
                    "color": colors.to_hex(line.get_color()), **_style(line)})  # fmt: skip
    return out


def _patches(ax) -> list[dict]:
    """Filled areas and bars with their colour and metric tag (bands, histograms)."""
    out = []
    for c in ax.collections:
        fc = c.get_facecolor()
        if len(fc):
            out.append({"label": str(c.get_label()), "gid": c.get_gid() or "", "color": colors.to_hex(fc[0])})
    return out


def _legend(legend) -> dict:
    handles = getattr(legend, "legend_handles", [])
    return {"texts": [t.get_text() for t in legend.get_texts()],
            "styles": [_style(h) for h in handles if isinstance(h, Line2D)]}  # fmt: skip


def describe(fig) -> dict:
    """What a drawn figure shows, for :mod:`vict_mc.reporting.figcheck`: per axes its title,
    both axes (label, whether categorical, a shared axis's label), its lines (label, metric
    tag ``gid``, colour, style), filled areas and legend; and the figure's own legends."""
    axes = []
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            continue
        legend = ax.get_legend()
        axes.append({
            "title": ax.get_title(), "x": _axis(ax, "x"), "y": _axis(ax, "y"), "lines": _lines(ax),
            "areas": _patches(ax), "bars": len(ax.patches), "legend": _legend(legend) if legend else None,
            "texts": [t.get_text() for t in ax.texts],
        })  # fmt: skip
    return {"axes": axes, "legends": [_legend(lg) for lg in fig.legends], "suptitle": fig.get_suptitle(),
            "outside": _outside(fig)}  # fmt: skip


def _drawn_texts(fig) -> list[Text]:
    """The figure's texts that are drawn: labels, titles, texts, legends, and the tick labels
    inside each axis's view (ticks beyond it exist but are not drawn)."""
    texts = list(fig.texts) + [t for lg in fig.legends for t in lg.get_texts()]
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        texts += [ax.xaxis.label, ax.yaxis.label, ax.title, *ax.texts]
        if ax.get_legend() is not None:
            texts += ax.get_legend().get_texts()
        for axis, (lo, hi) in ((ax.xaxis, sorted(ax.get_xlim())), (ax.yaxis, sorted(ax.get_ylim()))):
            texts += [t.label1 for t in axis.get_major_ticks() if lo <= t.get_loc() <= hi]
    return texts


def _outside(fig) -> list[str]:
    """The texts that reach beyond the figure's edge (cut off in the file), by a point or more."""
    renderer = fig.canvas.get_renderer()
    edge, tol = fig.bbox, fig.dpi / 72
    out = []
    for t in _drawn_texts(fig):
        if not t.get_visible() or not t.get_text().strip():
            continue
        b = t.get_window_extent(renderer)
        if b.x0 < edge.x0 - tol or b.y0 < edge.y0 - tol or b.x1 > edge.x1 + tol or b.y1 > edge.y1 + tol:
            out.append(t.get_text())
    return out


def save(fig, stem: Path, formats: tuple[str, ...] = ("png", "pdf"), report: bool = False) -> list[Path]:
    """Write ``stem.png`` (:data:`PUBLICATION_DPI`) and ``stem.pdf`` (vector, fonts embedded as
    TrueType) at the figure's own size (a journal column's width, not cropped); returns the
    paths. A ``report`` figure: :data:`REPORT_DPI` and :data:`REPORT_PDF_FONTTYPE`. The layout
    is computed once, then each file is drawn once; the PNG carries the figure's
    :func:`describe` in its text chunk :data:`FIGURE_KEY`, and the PDF no creation date, so a
    figure drawn again from the same numbers is the same file."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(f".{ext}") for ext in formats]
    dpi = REPORT_DPI if report else PUBLICATION_DPI
    with plt.rc_context(RC | ({"pdf.fonttype": REPORT_PDF_FONTTYPE} if report else {})):
        fig.draw_without_rendering()  # the constrained layout, once
        fig.set_layout_engine(None)
        for path in paths:
            meta = {FIGURE_KEY: json.dumps(describe(fig))} if path.suffix == ".png" else {"CreationDate": None}
            fig.savefig(path, dpi=dpi, metadata=meta)
    return paths

"""The figure check: what a reader needs from every figure, checked on the figures as drawn.

:func:`vict_mc.reporting.style.save` records in each PNG what its figure shows
(:func:`vict_mc.reporting.style.describe`); :func:`problems` reads that record and lists what a
reviewer would reject:

- an axis without a label, or a label without a unit in brackets (``[kN]``; a ratio ``[–]``, a
  count ``[count]``), unless the axis is categorical (bar names) or shares a labelled axis;
- a raw column or study key in any text (``irregularity.0.angle_rad``, ``p2_kN``);
- more than one line on an axes without a legend that names each line and shows each line
  style used (a dashed filtered force needs its own legend entry);
- a text cut off at the figure's edge;
- P1 or P2 in another colour than theirs (:data:`vict_mc.reporting.style.METRIC_COLORS`), found
  by the line's metric tag (``gid``) or by its legend text.

``tests/test_figures.py`` runs it on every committed figure under ``reports/``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from matplotlib import colors

from . import labels, style

UNIT = re.compile(r"\[[^\]]+\]")
"""A unit in brackets."""
RAW_KEY = re.compile(r"\b(?:vehicle|track|irregularity|contact|solver|governing|metrics)\.[A-Za-z0-9_.]+"
                     r"|\b[a-z][a-z0-9]*(?:_[A-Za-z0-9]+)+\b")  # fmt: skip
"""A dotted study key or a snake_case column name."""
CHECKED = ("p1_kN", "p2_kN")
"""The metrics whose colour the check enforces by name (any metric tagged by ``gid`` is checked too)."""


def read(png: Path) -> dict | None:
    """The description a PNG written by :func:`vict_mc.reporting.style.save` carries, or None."""
    from PIL import Image

    with Image.open(png) as img:
        text = img.text.get(style.FIGURE_KEY)  # type: ignore[attr-defined]
    return json.loads(text) if text else None


def check_file(png: Path) -> list[str]:
    """:func:`problems` of a saved figure; a PNG without a description is one problem."""
    png = Path(png)
    desc = read(png)
    if desc is None:
        return [f"{png.name}: no figure description (not written by vict_mc.reporting.style.save)"]
    return [f"{png.name}: {p}" for p in problems(desc)]


def _raw(text: str) -> list[str]:
    return RAW_KEY.findall(text or "")


def _axis_problems(where: str, axis: dict, has_data: bool) -> list[str]:
    out = []
    text = axis["label"] or axis["shared_label"]
    if axis["categorical"]:
        out += [f"{where}: raw key {k!r} in a tick label" for t in axis["ticks"] for k in _raw(t)]
    elif has_data and not text:
        out.append(f"{where}: no label")
    elif has_data and not UNIT.search(text):
        out.append(f"{where}: label {text!r} has no unit in brackets")
    return out + [f"{where}: raw key {k!r} in the label" for k in _raw(axis["label"])]


def _metric_of(item: dict) -> str | None:
    """The metric a line or area stands for: its tag, else a legend text that names P1 or P2."""
    if item["gid"] in style.METRIC_COLORS:
        return item["gid"]
    text = re.sub(r"\s*\[.*?\]\s*$", "", item["label"]).strip()
    for metric in CHECKED:
        name = labels.metric_name(metric)
        if text in (name, name.split()[0]):
            return metric
    return None


def _legend_problems(where: str, ax: dict, legends: list[dict]) -> list[str]:
    lines = ax["lines"]
    if len(lines) < 2:
        return []
    if not legends:
        return [f"{where}: {len(lines)} lines and no legend"]
    texts = {t for lg in legends for t in lg["texts"]}
    styles = {(s["linestyle"], s["marker"]) for lg in legends for s in lg["styles"]}
    out = [f"{where}: line {ln['label']!r} not in the legend" for ln in lines
           if not ln["label"].startswith("_") and ln["label"] not in texts]  # fmt: skip
    unnamed = {(ln["linestyle"], ln["marker"]) for ln in lines} - styles
    out += [f"{where}: line style {ls!r} with marker {mk!r} has no legend entry" for ls, mk in sorted(unnamed)]
    return out


def problems(desc: dict) -> list[str]:
    """What the figure described by ``desc`` (:func:`vict_mc.reporting.style.describe`) lacks."""
    out: list[str] = []
    legends = [lg for ax in desc["axes"] if ax["legend"] for lg in [ax["legend"]]] + desc["legends"]
    for i, ax in enumerate(desc["axes"]):
        where = f"axes {i + 1}"
        has_data = bool(ax["lines"] or ax["areas"] or ax["bars"])
        out += _axis_problems(f"{where} x axis", ax["x"], has_data)
        out += _axis_problems(f"{where} y axis", ax["y"], has_data)
        for text in (ax["title"], *ax["texts"]):
            out += [f"{where}: raw key {k!r} in {text!r}" for k in _raw(text)]
        out += _legend_problems(where, ax, legends)
        for item in ax["lines"] + ax["areas"]:
            metric = _metric_of(item)
            if metric is not None and item["color"] != colors.to_hex(style.color(metric)):
                out.append(f"{where}: {labels.metric_name(metric)} drawn in {item['color']}, not its "
                           f"{style.color(metric)}")  # fmt: skip
    for lg in legends:
        out += [f"legend: raw key {k!r} in {t!r}" for t in lg["texts"] for k in _raw(t)]
    out += [f"text {t!r} reaches beyond the figure's edge (cut off)" for t in desc.get("outside", [])]
    return list(dict.fromkeys(out))

"""The study file's schema: its sections and keys, and the validation of a parsed file.

A study file has the sections ``[study]``, ``[vehicle]``, ``[track]`` (with the sub-tables
``[track.ballast]``, ``[track.damaged_fastenings]``, ``[track.voided_sleepers]``),
``[contact]``, ``[solver]``, ``[metrics]``, ``[histories]``, ``[[irregularity]]`` (any number),
``[sweep]``, ``[report]`` and ``[reliability]``. Parameter keys are the fields of the parameter
dataclasses (:mod:`vict_mc.model.params`), the paper's symbols in SI units (``track.Kp = 6.0e7``); a
``preset`` key in ``[vehicle]``/``[track]`` fills in the rest. Any scalar may instead be a
distribution table (``{ dist = "uniform", low = 60.0, high = 120.0 }``, see
:mod:`vict_mc.numerics.sampling`); in ``[track]``, ``per = "sleeper"`` makes it a per-sleeper field
(:mod:`vict_mc.model.fields`) where the field's metadata allows it. ``[sweep]`` maps dotted paths to
lists. Every error names the file and the key (:class:`StudyError`).

The keys are read off the dataclasses (their fields and field metadata), so this module holds
no list of parameter names: :data:`TRACK_EXTRA`, :data:`TRACK_TABLES`, :data:`PER_SLEEPER` and
:data:`LIST_KEYS` are derived. :func:`validate` turns a parsed file into a :class:`Validated`
(plain resolved tables); :mod:`vict_mc.design.study` makes the study of it.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import os
import re
import stat
import tomllib
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..engine.metric_table import summary_metrics
from ..model import fields as tf
from ..model import kinds
from ..model.irregularity import WheelIrregularity
from ..model.params import (
    Contact,
    Histories,
    MetricOptions,
    ParameterError,
    Solver,
    Track,
    Vehicle,
    preset_names,
    preset_values,
)
from ..numerics.sampling import DESIGNS, SCOPE_KEY, SCOPES, Distribution, is_distribution
from . import budget, limits

PARAM_SECTIONS: dict[str, type] = {
    "vehicle": Vehicle,
    "track": Track,
    "contact": Contact,
    "solver": Solver,
    "metrics": MetricOptions,
    "histories": Histories,
}
"""The parameter sections and the dataclass each one builds."""
STUDY_KEYS = ("name", "seed", "description", "instances", "design", "chunk_size", "max_hours")
SECTIONS = ("study", *PARAM_SECTIONS, "irregularity", "sweep", "report", "reliability")
REPORT_KEYS = ("figure", "x", "y", "xscale", "caption", "channel", "window_ms", "limits", "metrics", "claim", "summary",
               "width")  # fmt: skip
"""``[report]``: how `vict-mc report` and `vict-mc figures` present the run (vict_mc.reporting.report)."""
WIDTHS = ("single", "one-and-a-half", "double")
"""``[report] width``: the journal column width of a `vict-mc figures` figure (vict_mc.reporting.style.WIDTHS)."""
SUMMARIES = {"sweep": ("trend", "crossing", "minimum", "change"), "histories": ("peaks", "ratio")}
"""``[report] summary``: the numbers `vict-mc figures` states under a figure (vict_mc.reporting.figures)."""
PRESET_KIND = {"vehicle": "vehicles", "track": "tracks"}
"""Sections that take a ``preset``, and the preset folder each reads."""
GAP_KEY = "gap_m"
"""``[[vehicle]]`` key of the cars behind the first: the distance from the previous car's last
wheelset to this car's first [m] (Case.gaps_m); without it, both cars' ``length_m``."""

_TRACK_FIELDS = [f for f in fields(tf.TrackFields) if "key" in f.metadata]
TRACK_EXTRA = tuple(f.metadata["key"] for f in _TRACK_FIELDS)
"""[track] keys beyond the Track's own fields: those of :class:`vict_mc.model.fields.TrackFields`."""
TRACK_TABLES = {f.metadata["key"]: f.metadata["table"] for f in _TRACK_FIELDS if "table" in f.metadata}
"""[track] sub-tables and the dataclass each builds."""
TRACK_FIELD_NAME = {f.metadata["key"]: f.name for f in _TRACK_FIELDS}
"""The TrackFields field that each of :data:`TRACK_EXTRA` sets."""
PER_SLEEPER = tuple(
    f.name if cls is Track else f.metadata["key"]
    for cls in (Track, tf.TrackFields)
    for f in fields(cls)
    if f.metadata.get("per_sleeper")
)
"""[track] keys that may be per-sleeper fields (``per = "sleeper"``)."""
LIST_KEYS = frozenset(f.name for cls in PARAM_SECTIONS.values() for f in fields(cls) if "tuple" in str(f.type))
"""Parameter keys whose value is a list (``probes_m``, ``p1_window_ms``): never distributions."""


class StudyError(ValueError):
    """A study file is invalid: ``file: key: message``."""

    def __init__(self, file: str | Path, key: str, message: str):
        super().__init__(f"{file}: {key}: {message}")
        self.file, self.key, self.message = str(file), key, message

    def __reduce__(self):  # rebuilt from its fields: a build process sends it back pickled
        return type(self), (self.file, self.key, self.message)


RETIRED = {"solver.mode_table": "removed: the mode-shape table is always float64 (float32 ran slower); delete the key"}
"""Keys earlier versions accepted, with what to do instead."""


def _unknown(file, key: str, name: str, valid) -> StudyError:
    if key in RETIRED:
        return StudyError(file, key, RETIRED[key])
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {sorted(valid)}"
    return StudyError(file, key, f"unknown key{hint}")


def field_names(cls) -> list[str]:
    return [f.name for f in fields(cls)]


def irregularity_kinds() -> dict[str, type]:
    """The irregularity kinds a study file may name (the one registry, :data:`vict_mc.model.kinds.KINDS`)."""
    return kinds.KINDS


def plain(value):
    """NumPy scalars to Python ones (for dataclasses and TOML)."""
    return value.item() if isinstance(value, np.generic) else value


def toml_ready(value):
    if isinstance(value, dict):
        return {k: toml_ready(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [toml_ready(v) for v in value]
    return value


MAX_STUDY_BYTES = 2**20
"""Largest study file read [bytes]: a study is a few kB (a sweep of a thousand values is some
ten), and measured data go in profile CSV files; a larger file is more likely the wrong one,
and 10 MB of TOML take seconds to parse before anything could be refused."""
MAX_DEPTH = 10
"""Deepest nesting of tables and lists in a study (and parts of a dotted key): a study's
deepest value, a distribution of a ``[track.damaged_fastenings]`` key or a list in one, is
five deep; far deeper nesting exhausts Python's recursion before any key could be checked."""


def apply_overrides(raw: dict[str, Any], overrides: Sequence[str], path: Path) -> dict[str, Any]:
    """A copy of the parsed study ``raw`` with each ``"KEY=VALUE"`` of ``overrides`` set (see
    :func:`load_study`); a malformed one (no ``=``, more than one line, a value nested deeper
    than :data:`MAX_DEPTH`) raises :class:`StudyError` naming it."""
    out = copy.deepcopy(raw)
    for item in overrides:
        key, sep, text = item.partition("=")
        label = f"--set {_shown(item, 80)}"
        if not sep:
            raise StudyError(path, label, "expected SECTION.KEY=VALUE, e.g. vehicle.speed_kmh=120")
        if "\n" in item or "\r" in item:  # TOML would take what follows as more keys, and drop them
            raise StudyError(path, label, "expected one line, SECTION.KEY=VALUE; give each value its own --set")
        set_value(out, key.strip(), _toml_value(text.strip(), path, label), path, label)
    check_depth(out, path)
    return out


def set_value(raw: dict[str, Any], key: str, value: Any, path: Path, label: str | None = None) -> None:
    """Set the dotted ``key`` (``vehicle.speed_kmh``, ``irregularity.0.angle_rad``) of the parsed
    study ``raw`` to ``value``, making tables as needed; a key that names no value raises
    :class:`StudyError` with ``label`` (default ``key``) as its key."""
    label = label or _shown(key, 80)
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise StudyError(path, label, "expected SECTION.KEY, e.g. vehicle.speed_kmh")
    if len(parts) > MAX_DEPTH:
        raise StudyError(path, label, f"a key of {len(parts)} parts; a study's keys have at most {MAX_DEPTH}")
    node = raw
    for i, part in enumerate(parts[:-1]):
        node = _override_step(node, part, path, label, nxt=parts[i + 1])
    if isinstance(node, list):
        raise StudyError(path, label, f"{key!r} names a table, not a value")
    node[parts[-1]] = value


def _override_step(node: Any, part: str, path: Path, label: str, nxt: str) -> Any:
    """One step down a dotted key: into a table (made if missing) or an ``[[irregularity]]``
    entry by its index."""
    if isinstance(node, list):
        if not part.isdigit() or int(part) >= len(node):
            raise StudyError(path, label, f"expected an index 0..{len(node) - 1} at {part!r}")
        return node[int(part)]
    child = node.setdefault(part, [] if nxt.isdigit() else {})
    if not isinstance(child, dict | list):
        raise StudyError(path, label, f"{part!r} is a value, not a table")
    return child


def _toml_value(text: str, path: Path, label: str) -> Any:
    """``text`` read as a TOML value; a bare word that is not one is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise StudyError(path, label, f"a value nested deeper than the {MAX_DEPTH} levels of a study") from None


def _shown(text: str, width: int) -> str:
    """``text`` on one line (newlines escaped) and at most ``width`` characters."""
    one = text.replace("\r", "\\r").replace("\n", "\\n")
    return one if len(one) <= width else one[: width - 3] + "..."


def check_depth(raw: dict[str, Any], path: Path) -> None:
    """Refuse tables and lists nested deeper than :data:`MAX_DEPTH`, naming the key where they
    start (a walk with its own stack: it cannot exhaust Python's recursion itself)."""
    todo: list[tuple[Any, tuple[str, ...]]] = [(raw, ())]
    while todo:
        node, where = todo.pop()
        if len(where) > MAX_DEPTH:
            key = ".".join(where[: 3 if where[1].isdigit() else 2])  # [[irregularity]] entries by index
            raise StudyError(path, _shown(key, 80), f"nested more than {MAX_DEPTH} levels deep (tables or lists in "
                             f"one another); a study's values nest at most {MAX_DEPTH}")  # fmt: skip
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        todo.extend((value, (*where, str(k))) for k, value in items)


NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
"""A study name: it names the default run folder ``runs/NAME``, so it is one safe path part."""


class Validated(NamedTuple):
    """A study file's content, every key checked and every default and preset filled in."""

    name: str
    seed: int
    replicates: int
    design: str
    chunk_size: int | None
    max_hours: float
    base: dict[str, Any]
    """Resolved parameters: one dict per section, ``irregularity`` a list of dicts."""
    sweep: dict[str, list]
    random: dict[str, Distribution]
    scopes: dict[str, str]
    """The scope (:data:`vict_mc.numerics.sampling.SCOPES`) of each scalar random input and
    per-sleeper field (``track.<key>``), by dotted path: the table's ``scope``, or
    :func:`default_scope`."""
    report: dict[str, Any]
    reliability: limits.ReliabilitySpec | None
    reliability_table: dict[str, Any]


def read_study_file(path: Path) -> tuple[dict[str, Any], str]:
    """The parsed TOML of the study file at ``path`` and its text (newlines as ``read_text``
    gives them, a UTF-8 byte-order mark dropped); anything but a regular file of at most
    :data:`MAX_STUDY_BYTES` (a folder, ``/dev/zero``, a pipe), a non-UTF-8, binary or malformed
    file, or one nested deeper than :data:`MAX_DEPTH` raises :class:`StudyError`."""
    try:
        text = _study_bytes(path).decode("utf-8-sig").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError as exc:
        raise StudyError(path, "file", f"not UTF-8 text (byte {exc.start}); a study file is TOML in UTF-8") from None
    if "\x00" in text:
        raise StudyError(path, "file", "holds NUL characters (a binary file?); a study file is TOML in UTF-8")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(path, "toml", str(exc)) from None
    except RecursionError:  # tomllib parses nested values recursively
        line, key = _deepest_line(text)
        raise StudyError(path, key, f"nested more than {MAX_DEPTH} levels deep (line {line}); a study's values "
                         f"nest at most {MAX_DEPTH}") from None  # fmt: skip
    check_depth(raw, path)
    return raw, text


def _study_bytes(path: Path) -> bytes:
    """The bytes of a study file, checked to be a regular file of a sane size before a byte is
    read (``/dev/zero`` or a pipe would be read forever, or wait for a writer)."""
    try:  # without blocking: a FIFO would wait here for a writer
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise StudyError(path, "file", f"cannot read: {exc.strerror}") from None
    too_large = (
        f"larger than {MAX_STUDY_BYTES // 2**20} MiB; a study file is a few kB of TOML (data go in files it names)"
    )
    mode, problem = os.fstat(fd), None
    if stat.S_ISDIR(mode.st_mode):
        problem = "is a folder, expected a TOML study file"
    elif not stat.S_ISREG(mode.st_mode):
        problem = "not a regular file (a device or a pipe?); expected a TOML study file"
    elif mode.st_size > MAX_STUDY_BYTES:
        problem = f"{mode.st_size / 2**20:.1f} MiB, {too_large}"
    if problem:
        os.close(fd)
        raise StudyError(path, "file", problem)
    try:
        with os.fdopen(fd, "rb") as f:
            data = f.read(MAX_STUDY_BYTES + 1)
    except OSError as exc:
        raise StudyError(path, "file", f"cannot read: {exc.strerror}") from None
    if len(data) > MAX_STUDY_BYTES:  # it grew since
        raise StudyError(path, "file", too_large)
    return data


def _deepest_line(text: str) -> tuple[int, str]:
    """For the message of a file too deeply nested to parse: the line with the most opening
    brackets and its key (under its ``[table]`` header), as far as a glance can tell."""
    table, best = "", (0, 1, "toml")
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        header = re.fullmatch(r"\[\[?\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?", stripped)
        if header:
            table = header.group(1).replace('"', "").replace("'", "")
            continue
        opening = line.count("{") + line.count("[")
        if opening > best[0]:
            name = stripped.partition("=")[0].strip().strip("\"'") if "=" in stripped else ""
            key = ".".join(k for k in (table, name) if k) or "toml"
            best = (opening, number, _shown(key, 80))
    return best[1], best[2]


def validate(raw: dict[str, Any], path: Path) -> Validated:
    """Check every section and key of the parsed study ``raw`` (file ``path``, for errors) and
    resolve presets and defaults. The parameter values themselves are checked when the cases
    are built (:func:`vict_mc.design.instances.build_case`)."""
    for section in raw:
        if section not in SECTIONS:
            raise _unknown(path, section, section, SECTIONS)
    for section in ("study", "sweep", "report"):
        if not isinstance(raw.get(section, {}), dict):
            raise StudyError(path, section, f"expected a [{section}] table, got {_shown(repr(raw[section]), 60)}")
    head = raw.get("study", {})
    for key in head:
        if key not in STUDY_KEYS:
            raise _unknown(path, f"study.{key}", key, STUDY_KEYS)
    replicates = _int(head.get("instances", 1), path, "study.instances", 1)
    chunk = head.get("chunk_size")
    if chunk is not None:
        chunk = _int(chunk, path, "study.chunk_size", 1)
    design = head.get("design", "monte-carlo")
    if design not in DESIGNS:
        raise StudyError(path, "study.design", f"unknown design {design!r}; expected one of {list(DESIGNS)}")
    if design == "saltelli" and replicates & (replicates - 1):
        raise StudyError(path, "study.instances", f"a saltelli design needs a power of 2, got {replicates}")
    # in PARAM_SECTIONS' order: the random inputs are numbered in the tree's order (the design's columns)
    base = {
        s: _resolve_vehicles(raw.get(s, {}), path) if s == "vehicle" else _resolve_section(raw.get(s, {}), s, path)
        for s in PARAM_SECTIONS
    }
    irregularities = raw.get("irregularity", [])
    if not isinstance(irregularities, list):
        raise StudyError(path, "irregularity", "expected [[irregularity]] tables")
    base["irregularity"] = [_resolve_irregularity(t, i, path) for i, t in enumerate(irregularities)]
    if replicates > 1 or "reliability" in raw:
        _random_flat_phase(base)
        _random_quality_fraction(base)
    sweep = raw.get("sweep", {})
    for key, values in sweep.items():
        if not isinstance(values, list) or not values:
            raise StudyError(
                path, f"sweep.{key}", f"expected a non-empty list of values, got {_shown(repr(values), 60)}"
            )
        _check_path(base, key, path)
    _check_grid(sweep, path)
    reliability = None
    if "reliability" in raw:
        try:
            reliability = limits.parse(raw["reliability"])
        except ParameterError as exc:
            raise StudyError(path, exc.key, exc.message) from None
    return Validated(
        name=_study_name(head, path),
        seed=_int(head.get("seed", 0), path, "study.seed", 0),
        replicates=replicates,
        design=design,
        chunk_size=chunk,
        max_hours=_positive(head.get("max_hours", budget.DEFAULT_MAX_HOURS), path, "study.max_hours"),
        base=base,
        sweep=dict(sweep),
        random=_random_inputs(base, path),
        scopes=_scopes(base),
        report=_report_section(raw.get("report", {}), path),
        reliability=reliability,
        reliability_table=dict(raw.get("reliability", {})),
    )


def _study_name(head: dict, path: Path) -> str:
    """``[study] name``, or the file's stem made safe; a name that is not one path part (``/x``,
    ``../x``, spaces) is refused, so a run never writes outside its folder."""
    if "name" not in head:
        return re.sub(r"[^A-Za-z0-9._-]+", "-", path.stem).strip("-.") or "study"
    name = head["name"]
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or ".." in name:
        slug = re.sub(r"[^A-Za-z0-9._-]+", "-", str(name)).replace("..", ".").strip("-.")[:100] or "study"
        raise StudyError(path, "study.name", f"expected letters, digits, '.', '_' or '-' (it names the run "
                         f"folder runs/NAME), got {name!r}; for example {slug!r}")  # fmt: skip
    return name


def _report_section(table: dict, path: Path) -> dict:
    for key in table:
        if key not in REPORT_KEYS:
            raise _unknown(path, f"report.{key}", key, REPORT_KEYS)
    if table.get("figure", "sweep") not in ("sweep", "histories"):
        raise StudyError(path, "report.figure", f"expected 'sweep' or 'histories', got {table['figure']!r}")
    if not isinstance(table.get("limits", {}), dict):
        raise StudyError(path, "report.limits", f"expected a table of metric = [levels], got {table['limits']!r}")
    for metric, levels in table.get("limits", {}).items():
        _metric_name(metric, path, f"report.limits.{metric}")
        ok = isinstance(levels, list) and levels and all(isinstance(v, int | float) for v in levels)
        if not ok:
            raise StudyError(path, f"report.limits.{metric}", f"expected a list of numbers, got {levels!r}")
    summary = table.get("summary", [])
    kinds = SUMMARIES[table.get("figure", "sweep")]
    for i, name in enumerate(summary if isinstance(summary, list) else [summary]):
        if name not in kinds:
            raise _unknown(path, f"report.summary[{i}]", str(name), kinds)
    if table.get("width", "single") not in WIDTHS:
        raise StudyError(path, "report.width", f"expected one of {list(WIDTHS)}, got {table['width']!r}")
    if not isinstance(table.get("claim", ""), str):
        raise StudyError(path, "report.claim", f"expected text, got {table['claim']!r}")
    chosen = table.get("metrics", [])
    if not (isinstance(chosen, list) and all(isinstance(m, str) for m in chosen)):
        raise StudyError(path, "report.metrics", f"expected a list of metric names, got {chosen!r}")
    for i, metric in enumerate(chosen):
        _metric_name(metric, path, f"report.metrics[{i}]")
    return dict(table)


def _metric_name(name: str, path: Path, key: str) -> None:
    """A metric the report can present (metric_table.summary_metrics), or a one-line error with a guess."""
    known = summary_metrics()
    if name not in known:
        close = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else f"; metrics: {', '.join(known)}"
        raise StudyError(path, key, f"unknown metric {name!r}{hint}")


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _positive(value, path, key: str) -> float:
    if not isinstance(value, int | float) or isinstance(value, bool) or not 0 < value < math.inf:
        raise StudyError(path, key, f"expected a number > 0, got {value!r}")
    return float(value)


def _int(value, path, key: str, minimum: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise StudyError(path, key, f"expected an integer >= {minimum}, got {value!r}")
    return value


def _random_inputs(tree: dict, path: Path) -> dict[str, Distribution]:
    """Scalar distributions by dotted path; per-sleeper ones are checked and left in place."""
    found: dict[str, Distribution] = {}

    def walk(node, prefix: str) -> None:
        items = enumerate(node) if isinstance(node, list) else node.items()
        for key, value in items:
            here = f"{prefix}.{key}" if prefix else str(key)
            if is_distribution(value):
                try:
                    dist = Distribution.from_table(value, here)
                except ParameterError as exc:
                    raise StudyError(path, exc.key, exc.message) from None
                per = value.get("per")
                if per is None:
                    found[here] = dist
                elif per != "sleeper":
                    raise StudyError(path, f"{here}.per", f"expected 'sleeper', got {per!r}")
                elif not (prefix == "track" and key in PER_SLEEPER):
                    raise StudyError(
                        path,
                        f"{here}.per",
                        f"per-sleeper fields exist for track.{list(PER_SLEEPER)}",
                    )
            elif isinstance(value, dict | list) and key not in LIST_KEYS:
                walk(value, here)

    walk(tree, "")
    return found


PASS_SECTIONS = ("vehicle", "contact")
"""Sections whose random inputs are a pass's by default: the vehicle and its wheels' contact."""


def default_scope(dotted: str, tree: dict) -> str:
    """The scope of a random input without a ``scope`` key: ``pass`` in :data:`PASS_SECTIONS` and
    in a wheel irregularity such as a ``wheel_flat`` (a defect of the vehicle's wheel, which
    meets the rail at a new phase at every pass), ``site`` everywhere else (the track, its per-sleeper fields and
    selections, the track's irregularities and profiles, the model's own settings)."""
    parts = dotted.split(".")
    if parts[0] in PASS_SECTIONS:
        return "pass"
    if parts[0] == "irregularity" and len(parts) > 1 and parts[1].isdigit():
        cls = irregularity_kinds().get(tree["irregularity"][int(parts[1])].get("kind"))
        return "pass" if cls is not None and issubclass(cls, WheelIrregularity) else "site"
    return SCOPES[0]


def _scopes(tree: dict) -> dict[str, str]:
    """Each distribution table's scope by dotted path (its ``scope`` key, checked by
    Distribution.from_table, or :func:`default_scope`)."""
    found: dict[str, str] = {}

    def walk(node, prefix: str) -> None:
        items = enumerate(node) if isinstance(node, list) else node.items()
        for key, value in items:
            here = f"{prefix}.{key}" if prefix else str(key)
            if is_distribution(value):
                found[here] = value.get(SCOPE_KEY, default_scope(here, tree))
            elif isinstance(value, dict | list) and key not in LIST_KEYS:
                walk(value, here)

    walk(tree, "")
    return found


def _resolve_vehicles(table: dict | list, path: Path) -> dict | list[dict]:
    """``[vehicle]`` (one car: a table) or ``[[vehicle]]`` (a train, front to back: a list of
    tables, each a preset with overrides; the cars behind the first may give ``gap_m`` and run
    at the first car's ``speed_kmh``, so they may not give their own)."""
    if not isinstance(table, list):
        return _resolve_section(table, "vehicle", path)
    if not table:
        raise StudyError(path, "vehicle", "expected at least one [[vehicle]] table")
    out = []
    for c, car in enumerate(table):
        if c > 0 and isinstance(car, dict) and "speed_kmh" in car:
            raise StudyError(path, f"vehicle.{c}.speed_kmh", "the train runs at vehicle.0.speed_kmh; remove this key")
        extra = [GAP_KEY] if c > 0 else []
        out.append(_resolve_section(car, "vehicle", path, f"vehicle.{c}", extra))
    return out


def _resolve_section(table: dict, section: str, path: Path, label: str | None = None, extra=()) -> dict:
    """One parameter section's table with its preset and defaults filled in; ``label`` names it
    in errors (default ``section``), ``extra`` are keys it takes beyond its dataclass's."""
    label = label or section
    if not isinstance(table, dict):
        raise StudyError(path, label, "expected a table")
    cls = PARAM_SECTIONS[section]
    valid = field_names(cls) + (list(TRACK_EXTRA) if section == "track" else []) + list(extra)
    values: dict[str, Any] = {}
    if section in PRESET_KIND:
        kind = PRESET_KIND[section]
        name = table.get("preset")
        if name is None:
            missing = [f.name for f in fields(cls) if f.default is dataclasses.MISSING and f.name not in table]
            if missing:
                raise StudyError(path, label, f"missing {missing}; or give a preset ({preset_names(kind)})")
        else:
            try:
                values = preset_values(kind, name)
            except ParameterError as exc:
                raise StudyError(path, f"{label}.preset", exc.message) from None
    for key, value in table.items():
        if key == "preset" and section in PRESET_KIND:
            continue
        if key not in valid:
            raise _unknown(path, f"{label}.{key}", key, valid)
        if key in LIST_KEYS and not (isinstance(value, list) and all(_is_number(v) for v in value)):
            raise StudyError(path, f"{label}.{key}", f"expected a list of numbers, got {_shown(repr(value), 60)}")
        if section == "track" and key in TRACK_TABLES:
            if not isinstance(value, dict):
                raise StudyError(path, f"track.{key}", "expected a table")
            sub_valid = field_names(TRACK_TABLES[key])
            for sub in value:
                if sub not in sub_valid:
                    raise _unknown(path, f"track.{key}.{sub}", sub, sub_valid)
        values[key] = value
    defaults = {f.name: f.default for f in fields(cls) if f.default is not dataclasses.MISSING}
    return defaults | values


def _resolve_irregularity(table: dict, index: int, path: Path) -> dict:
    key = f"irregularity.{index}"
    known = irregularity_kinds()
    if not isinstance(table, dict) or "kind" not in table:
        raise StudyError(path, f"{key}.kind", f"expected one of {sorted(known)}")
    kind = table["kind"]
    if not isinstance(kind, str) or kind not in known:
        raise StudyError(path, f"{key}.kind", f"unknown kind {kind!r}; expected one of {sorted(known)}")
    cls = known[kind]
    valid = ["kind", *cls.study_keys()]
    for name in table:
        if name not in valid:
            raise _unknown(path, f"{key}.{name}", name, valid)
    return dict(table)


def _random_flat_phase(base: dict) -> None:
    """In a Monte-Carlo or reliability study a wheel flat given no ``position_m`` meets the rail
    at a random phase of its wheel's turn: ``position_m ~ U(0, 2πR)``, R the study's wheel radius
    (its nominal value where R is itself random). Where each hit lands between the sleepers moves
    P1 by several per cent, so a fixed phase would bias the distribution."""
    R = base["contact"].get("R", Contact.R)
    R = R if isinstance(R, int | float) and not isinstance(R, bool) else Contact.R
    for table in base["irregularity"]:
        if table["kind"] == "wheel_flat" and "position_m" not in table:
            table["position_m"] = {"dist": "uniform", "low": 0.0, "high": 2 * math.pi * R}


def _random_quality_fraction(base: dict) -> None:
    """In a Monte-Carlo or reliability study a random profile given a ``quality_class`` and no
    ``quality_fraction`` lies anywhere in its class: ``quality_fraction ~ U(0, 1)``, so its D1
    standard deviation is uniform over the class's interval (vict_mc.model.spectra)."""
    for table in base["irregularity"]:
        if table["kind"] == "random_profile" and "quality_class" in table and "quality_fraction" not in table:
            table["quality_fraction"] = {"dist": "uniform", "low": 0.0, "high": 1.0}


def _check_grid(sweep: dict[str, list], path: Path) -> None:
    """Refuse a sweep of more than :data:`vict_mc.design.budget.MAX_POINTS` grid points from its
    lists' lengths alone (before a point is made), naming the list that alone is too long."""
    points = math.prod(len(values) for values in sweep.values())
    if points <= budget.MAX_POINTS:
        return
    longest = max(sweep, key=lambda k: len(sweep[k]))
    key = f"sweep.{longest}" if len(sweep[longest]) > budget.MAX_POINTS else "sweep"
    raise StudyError(path, key, f"{budget.format_count(points)} grid points, over the {budget.MAX_POINTS:,} a sweep "
                     "may have; to cover a range that densely make the input random (a distribution)")  # fmt: skip


def _check_path(tree: dict, dotted: str, path: Path) -> None:
    parts = dotted.split(".")
    node: Any = tree
    for depth, part in enumerate(parts):
        here = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise StudyError(path, f"sweep.{dotted}", f"{here}: no such [[{parts[0]}]] (have {len(node)})")
            node = node[int(part)]
        elif isinstance(node, dict):
            valid = _valid_keys(tree, parts[:depth])
            if part not in valid:
                raise _unknown(path, f"sweep.{dotted}", part, valid)
            node = node.get(part)
        else:
            raise StudyError(path, f"sweep.{dotted}", f"{here} is not a table")
    if len(parts) == 1 or (isinstance(node, dict | list) and not is_distribution(node)):
        raise StudyError(path, f"sweep.{dotted}", f"{dotted} is a table; a sweep sets values (e.g. vehicle.speed_kmh)")


def _valid_keys(tree: dict, prefix: list[str]) -> list[str]:
    if not prefix:
        return [*PARAM_SECTIONS, "irregularity"]
    if len(prefix) == 1 and prefix[0] in PARAM_SECTIONS:
        extra = list(TRACK_EXTRA) if prefix[0] == "track" else []
        return field_names(PARAM_SECTIONS[prefix[0]]) + extra
    if len(prefix) == 2 and prefix[0] == "track" and prefix[1] in TRACK_TABLES:
        return field_names(TRACK_TABLES[prefix[1]])
    if len(prefix) == 2 and prefix[0] == "vehicle":  # a car of a [[vehicle]] train
        return field_names(Vehicle) + ([GAP_KEY] if prefix[1] != "0" else [])
    if len(prefix) == 2 and prefix[0] == "irregularity":
        kind = tree["irregularity"][int(prefix[1])]["kind"]
        return list(irregularity_kinds()[kind].study_keys())
    return []


def set_path(tree: dict, dotted: str, value: Any) -> None:
    """Set a dotted path (list items by index) in ``tree``, copying each table or list on the
    way down first, so that the children ``tree`` shares with another stay as they were."""
    parts = dotted.split(".")
    node: Any = tree
    for part in parts[:-1]:
        key = int(part) if isinstance(node, list) else part
        child = node[key] if isinstance(node, list) else node.setdefault(key, {})
        child = node[key] = type(child)(child)
        node = child
    key = int(parts[-1]) if isinstance(node, list) else parts[-1]
    node[key] = plain(value)

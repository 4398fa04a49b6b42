"""The study-file reference, generated from the schema the parser validates against.

Every key a study file may hold comes from the same constants and dataclasses that
:func:`vict_mc.design.schema.validate` checks keys against (:data:`vict_mc.design.schema.STUDY_KEYS`,
:data:`vict_mc.design.schema.PARAM_SECTIONS`, :data:`vict_mc.design.schema.TRACK_TABLES`, the irregularity
kinds, :func:`vict_mc.design.limits.section_keys`, ...). A parameter's text is its field's docstring in the
code (the string under the field), its default the dataclass default, its range the
plausibility bound of :data:`vict_mc.model.params.PLAUSIBLE`. Keys that are not dataclass fields
(``[study]``, ``[report]``) are described here, ``[reliability]``'s by
:mod:`vict_mc.design.limits` and by each method's settings (:mod:`vict_mc.numerics.methods`), and
``tests/test_study_reference.py`` requires that every key the parser accepts has a text and
that no text is left for a key that is gone. The documentation build writes
:func:`markdown` into the site (``docs/gen_pages.py``), so the reference cannot drift from the
code.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import re
import textwrap
from dataclasses import dataclass
from typing import Any

from ..model import fields as tf
from ..model.params import PLAUSIBLE, preset_names
from ..numerics import methods
from ..numerics.sampling import DESIGNS
from . import budget, limits, schema

STUDY_TEXT = {
    "name": "The study's name (letters, digits, `.`, `_`, `-`); default: the file's name without "
    "`.toml`. It names the default run folder `runs/<name>`.",
    "seed": "Root seed of every random number of the study (an integer >= 0). Same seed, same "
    "results, bit for bit, whatever the chunk size, thread count or executor.",
    "description": "Free text, shown in the report.",
    "instances": "Random replicates per grid point of `[sweep]` (for a `saltelli` design a power of 2: "
    "the base sample size). With 1 and no distribution, the study is deterministic.",
    "design": "How the random inputs are sampled: " + ", ".join(f"`{d}`" for d in DESIGNS) + ". "
    "`latin-hypercube` and scrambled `sobol` come from `scipy.stats.qmc`; `saltelli` is the design "
    "of Sobol indices (first-order and total).",
    "chunk_size": "Instances per kernel launch and per part file. Memory per chunk is "
    "this times the memory per instance (`vict-mc validate` prints both).",
    "max_hours": "A run estimated to take longer than this is refused before it starts (default "
    f"{budget.DEFAULT_MAX_HOURS:g} h).",
}

REPORT_TEXT = {
    "figure": "Which figure `vict-mc figures` draws: `sweep` (a metric against a swept key) or "
    "`histories` (force histories of the grid points).",
    "x": "The swept key on the x axis of a `sweep` figure (a dotted path of `[sweep]`).",
    "y": "The metrics on the y axis of a `sweep` figure.",
    "xscale": "`linear` or `log` x axis.",
    "caption": "The figure's caption.",
    "channel": "Which history a `histories` figure shows (a history column, e.g. the force of a wheel).",
    "window_ms": "The time window of a `histories` figure, [start, end] in ms from the impact.",
    "limits": "Limit levels to mark on the report's figures: a table `metric = [level, ...]`.",
    "metrics": "Which metrics the report presents (default: all of its summary metrics).",
    "claim": "What the paper states about this figure, printed beside the regenerated one.",
    "width": "The column width of a `vict-mc figures` figure: `single` (90 mm), `one-and-a-half` (140 mm) or "
    "`double` (190 mm), Elsevier's artwork sizes; its PNG (300 dpi) and vector PDF (fonts embedded) have it.",
    "summary": "The numbers stated under a figure: for `sweep` any of "
    + ", ".join(f"`{s}`" for s in schema.SUMMARIES["sweep"])
    + "; for `histories` any of "
    + ", ".join(f"`{s}`" for s in schema.SUMMARIES["histories"])
    + ".",
}


GAP_TEXT = (
    "In `[[vehicle]]`, a car behind the first: the distance from the previous car's last wheelset "
    "to this car's first [m]; without it both cars' `length_m` set it."
)
"""``gap_m``: the one ``[[vehicle]]`` key beyond the Vehicle's own fields."""

TRACK_EXTRA_TEXT = {
    "min_spacing_m": "Smallest sleeper spacing a random spacing may produce [m] (default 0.3); a spacing "
    "distribution whose 1e-9 quantile lies below it is refused.",
    "ballast_density_kg_m3": "Ballast density [kg/m^3]; when given (a number, a distribution or a "
    "per-sleeper field), Mb and Kb follow from the ballast pyramid model of `[track.ballast]` "
    "instead of Table 2's values.",
}

PRESET_TEXT = "A named parameter set filling in every key of the section (any key given beside it wins): "


@dataclass(frozen=True)
class Key:
    """One key of a study file."""

    section: str
    """The section as written in the file: ``vehicle``, ``track.ballast``, ``irregularity (dipped_joint)``."""
    name: str
    """The key within the section."""
    type: str
    """Its type, as annotated in the code."""
    default: str
    """Its default, or ``required``."""
    text: str
    """What it is (the field's docstring)."""
    bounds: str = ""
    """Its plausible range, where the parameter checks one."""


def field_docs(cls: type) -> dict[str, str]:
    """The docstrings under the fields of a dataclass (and its bases), by field name."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        body = tree.body[0].body  # type: ignore[attr-defined]
        for node, nxt in itertools.pairwise(body):
            target = node.target if isinstance(node, ast.AnnAssign) else None
            doc = nxt.value.value if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) else None
            if isinstance(target, ast.Name) and isinstance(doc, str):
                out[target.id] = " ".join(inspect.cleandoc(doc).split())
    return out


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        return "none" if f.default is None else f"`{f.default!r}`" if isinstance(f.default, str) else f"`{f.default}`"
    if f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
        return f"`{value}`" if value not in ((), [], {}) else "none"
    return "required"


def _bounds(bound) -> str:
    if bound is None:
        return ""
    text = f"{bound.lo:g} to {bound.hi:g} {bound.unit}"
    if bound.magnitude:
        text = f"\\|x\\| {text}"
    return f"{text}, or 0" if bound.zero_ok else text


def _dataclass_keys(section: str, cls: type, prefix: str, skip: tuple[str, ...] = ()) -> list[Key]:
    docs = field_docs(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        bound = PLAUSIBLE.get(f"{prefix}.{f.name}")
        bounds = _bounds(bound)
        out.append(Key(section, f.name, str(f.type), _default(f), docs.get(f.name, ""), bounds))
    return out


def _plain(section: str, texts: dict[str, str], names: tuple[str, ...], defaults: dict[str, str]) -> list[Key]:
    return [Key(section, n, "", defaults.get(n, ""), texts.get(n, "")) for n in names]


def all_keys() -> list[Key]:
    """Every key of a study file, section by section, as the parser accepts them."""
    out = _plain("study", STUDY_TEXT, schema.STUDY_KEYS, {
        "seed": "`0`", "instances": "`1`", "design": "`'monte-carlo'`", "chunk_size": f"`{budget.DEFAULT_CHUNK}`",
        "max_hours": f"`{budget.DEFAULT_MAX_HOURS:g}`", "name": "the file's name", "description": "none",
    })  # fmt: skip
    for section, cls in schema.PARAM_SECTIONS.items():
        if section in schema.PRESET_KIND:
            names = ", ".join(f"`{n}`" for n in preset_names(schema.PRESET_KIND[section]))
            out.append(Key(section, "preset", "str", "none", PRESET_TEXT + names + "."))
        given = _dataclass_keys(section, cls, section)
        if section in schema.PRESET_KIND:  # a preset supplies what the file does not give
            given = [dataclasses.replace(k, default="from the preset") if k.default == "required" else k
                     for k in given]  # fmt: skip
        out += given
        if section == "vehicle":
            out.append(Key("vehicle", schema.GAP_KEY, "float", "from `length_m`", GAP_TEXT, "> 0 m"))
        if section == "track":
            fields_docs = {f.name: f for f in dataclasses.fields(tf.TrackFields)}
            for name in schema.TRACK_EXTRA:
                if name in schema.TRACK_TABLES:
                    continue
                f = fields_docs.get("min_spacing_m") if name == "min_spacing_m" else None
                bound = PLAUSIBLE.get(f"track.{name}")
                bounds = _bounds(bound)
                out.append(Key("track", name, "float", _default(f) if f else "none", TRACK_EXTRA_TEXT.get(name, ""),
                               bounds))  # fmt: skip
            for table, sub in schema.TRACK_TABLES.items():
                out += _dataclass_keys(f"track.{table}", sub, f"track.{table}")
    for kind, cls in sorted(schema.irregularity_kinds().items()):
        out += _kind_keys(kind, cls)
    out += _reliability_keys()
    out += _plain("report", REPORT_TEXT, schema.REPORT_KEYS, {
        "figure": "`'sweep'`", "xscale": "`'linear'`", "summary": "`trend` / `peaks`", "metrics": "all",
        "width": "`'single'`",
    })  # fmt: skip
    return out


def _kind_keys(kind: str, cls: type) -> list[Key]:
    """The keys of an ``[[irregularity]]`` of one kind: ``kind``, then its study keys (its
    fields', with their docstrings, or those of its ``key_text``; a key that is no field, such
    as a file-based kind's ``file``, a required string)."""
    section = f"irregularity ({kind})"
    fields = {k.name: k for k in _dataclass_keys(section, cls, f"irregularity.{kind}")}
    out = [Key(section, "kind", "str", "required", f'`"{kind}"`: {_first_line(cls)}')]
    for name in cls.study_keys():
        key = fields.get(name, Key(section, name, "str", "required", ""))
        out.append(dataclasses.replace(key, text=cls.key_text.get(name, key.text)))
    return out


def _reliability_keys() -> list[Key]:
    """``[reliability]``: its common keys (:data:`vict_mc.design.limits.COMMON_TEXT`) and every
    registered method's settings, each saying which methods take it; then
    ``[[reliability.limit]]``."""
    names = "; ".join(f"`{m.name}`: {m.description}" for m in methods.METHODS.values())
    common = {"max_instances": "`20000`", "passes_per_year": "none", "sites": "none", "limit": "required"}
    out = [Key("reliability", "method", "", "`'subset'`", f"{limits.COMMON_TEXT['method']} {names}.")]
    for key, first in methods.all_settings().items():
        texts = [f"`{m.name}`: {s.text}" for m in methods.METHODS.values() for s in m.settings if s.key == key]
        stop = " A stopping rule: a resumed run may change it." if first.stopping else ""
        out.append(Key("reliability", key, "", f"`{first.default!r}`", " ".join(texts) + stop))
    out += [Key("reliability", k, "", common[k], limits.COMMON_TEXT[k]) for k in limits.COMMON_KEYS[1:]]
    return out + [Key("reliability.limit", n, "", "required", limits.LIMIT_TEXT[n]) for n in limits.LIMIT_KEYS]


def _first_line(cls: type) -> str:
    doc = inspect.cleandoc(cls.__doc__ or "")
    return " ".join(doc.split("\n\n")[0].split())


def _cell(text: str) -> str:
    """Docstring text as a Markdown table cell: reST roles and literals as code, pipes escaped."""
    text = re.sub(r":(?:data|func|class|mod|meth|attr):`~?([^`]+)`", r"`\1`", text)
    return text.replace("``", "`").replace("|", "\\|")


def markdown() -> str:
    """The study-file reference as a Markdown page."""
    lines = [
        "# Study-file reference",
        "",
        "Generated from the code when the documentation is built (`vict_mc/design/study_reference.py`): the "
        "keys are those the study parser accepts, each text the docstring of its field, each default "
        "the dataclass default, each range the plausibility check the parameter runs. Units are SI "
        "unless the key's name says otherwise (`_kmh`, `_mm`, `_ms`, `_deg`). Any number may instead be a "
        'distribution table (`{ dist = "uniform", low = 60.0, high = 120.0 }`; see the '
        "[Monte-Carlo guide](../guides/monte-carlo.md)), and any key may be swept in `[sweep]`. A distribution "
        'table may also say `scope = "site"` (fixed over a site\'s life) or `scope = "pass"` (drawn anew at each '
        "vehicle pass); by default `[vehicle]`, `[contact]` and wheel flats are a pass's, the rest a site's (see "
        "the [reliability guide](../guides/reliability.md#site-and-pass-inputs)).",
        "",
        f"A study file is a regular file of UTF-8 TOML (a byte-order mark is allowed) of at most "
        f"{schema.MAX_STUDY_BYTES // 2**20} MiB, its tables and lists nested at most {schema.MAX_DEPTH} deep; "
        f"one instance may take at most {budget.format_count(budget.MAX_STEPS)} time steps (a run at rest "
        "needs a `solver.run_distance_m` of millimetres). A study outside these is refused in one line "
        "naming the file and the key.",
        "",
    ]
    current = None
    for key in all_keys():
        if key.section != current:
            current = key.section
            if current.startswith("irregularity"):
                head, text = f'`[[irregularity]]` kind = "{key.text.split(chr(96))[1].strip(chr(34))}"', ""
            else:
                table = f"[[{current}]]" if current == "reliability.limit" else f"[{current}]"
                head, text = f"`{table}`", SECTION_TEXT.get(current, "")
            lines += ["", f"## {head}", "", text, "", "| key | default | range | meaning |", "|---|---|---|---|"]
        lines.append(f"| `{key.name}` | {key.default} | {key.bounds} | {_cell(key.text)} |")
    lines += ["", "## `[sweep]`", "", SECTION_TEXT["sweep"], ""]
    return "\n".join(lines) + "\n"


SECTION_TEXT = {
    "study": "What the study is and how it is sampled.",
    "vehicle": "The 10-DOF vehicle, whole-car values (the model halves masses and inertias for its one "
    "rail; the suspension constants are per side). `[[vehicle]]`, a list of such tables, is a train, "
    "front to back; each car but the first may give `gap_m`, the distance from the previous car's last "
    "wheelset to its first [m] (else both cars' `length_m` set it); they run at the first car's `speed_kmh` and "
    "give none. Keys of car c are `vehicle.<c>.<key>`.",
    "track": "The track per rail seat. In `[track]`, `Kp, Cp, Kb, Cb, Kf, Cf, Ms, Mb`, `spacing_m` and "
    '`ballast_density_kg_m3` may also be per-sleeper fields: a distribution table with `per = "sleeper"` '
    "and an optional `correlation_m`.",
    "track.ballast": "The ballast pyramid's geometry, used when `track.ballast_density_kg_m3` is given.",
    "track.damaged_fastenings": "Pads whose stiffness and damping are scaled down at chosen sleepers.",
    "track.voided_sleepers": "Hanging sleepers: a gap before the sleeper meets the ballast.",
    "contact": "The nonlinear Hertz wheel/rail contact.",
    "solver": "Time step, modes, model length and Zhai's scheme.",
    "metrics": "How P1, P2 and the other metrics are extracted (see [P1 and P2](../p1-p2.md)).",
    "histories": "Which time histories a run keeps.",
    "irregularity": "",
    "reliability": "A reliability analysis instead of the design's instances (see the "
    "[reliability guide](../guides/reliability.md)).",
    "reliability.limit": "One limit state.",
    "report": "How `vict-mc report` and `vict-mc figures` present the run; it changes no number.",
    "sweep": 'A table of dotted keys to lists of values, e.g. `"vehicle.speed_kmh" = [40, 80, 120]` or '
    '`"irregularity.0.angle_rad" = [0.01, 0.02]`: the study runs every point of their cartesian '
    f"product, each with `[study] instances` replicates; at most {budget.MAX_POINTS:,} points (a range "
    "covered more densely is a random input, a distribution, instead).",
}


def undocumented() -> list[str]:
    """Keys with no text (``section.key``): the test wants none."""
    return [f"{k.section}.{k.name}" for k in all_keys() if not k.text.strip()]


def as_dict() -> dict[str, Any]:
    """The keys by section, for tests and tools: ``{section: [key, ...]}``."""
    out: dict[str, list[str]] = {}
    for k in all_keys():
        out.setdefault(k.section, []).append(k.name)
    return out

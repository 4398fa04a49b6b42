"""Instance realisation: a Case from a resolved parameter tree, with its per-sleeper fields
and random profiles realised from the instance's standard normals.

The tree is a study's resolved parameters with the instance's inputs set
(:meth:`vict_mc.design.study.Study.resolved`); the normals are the instance's blocks of its vector u
(:mod:`vict_mc.numerics.sampling`), so the instance is a function of u alone. Errors name the study
file and the key (:class:`vict_mc.design.schema.StudyError`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..model import fields as tf
from ..model.assembly import geometry
from ..model.irregularity import StudyDefaults
from ..model.params import Case, ParameterError, Track, Vehicle, consist_offsets
from ..numerics.sampling import Distribution, is_distribution
from .schema import (
    GAP_KEY,
    PARAM_SECTIONS,
    TRACK_EXTRA,
    TRACK_FIELD_NAME,
    TRACK_TABLES,
    StudyError,
    irregularity_kinds,
)


@dataclass(frozen=True)
class Instance:
    """One instance, ready to assemble: its case and the inputs that describe it."""

    index: int
    case: Case
    inputs: dict[str, Any]
    """Swept and sampled scalar inputs by dotted path, and per-sleeper summaries."""


def realise_profiles(case: Case, normals: dict[str, np.ndarray] | np.random.Generator) -> tuple[Case, dict[str, float]]:
    """The case with its random profiles realised from their blocks ``irregularity.<j>`` (or
    drawn from a Generator), and each one's D1 standard deviation ``irregularity.<j>.d1_sd_mm``
    over the modelled rail."""
    _, run, _ = geometry(case)
    realised, sds = [], {}
    for j, item in enumerate(case.irregularities):
        if item.random:  # realised from its block of normals (rule 6 of irregularity.Irregularity)
            z = normals if isinstance(normals, np.random.Generator) else normals[f"irregularity.{j}"]
            item, d1 = item.realise_with_sd(z, -case.wheel_offsets[-1] - 0.5, run + 0.5)
            sds[f"irregularity.{j}.d1_sd_mm"] = d1 * 1e3
        realised.append(item)
    return dataclasses.replace(case, irregularities=tuple(realised)), sds


def _typed(cls, values: dict) -> dict:
    """Lists become tuples where the dataclass field is a tuple."""
    out = dict(values)
    for f in fields(cls):
        if f.name in out and isinstance(out[f.name], list) and "tuple" in str(f.type):
            out[f.name] = tuple(out[f.name])
    return out


def _construct(cls, values: dict, file: Path, section: str):
    try:
        return cls(**_typed(cls, values))
    except ParameterError as exc:
        key = exc.key if exc.key.startswith(section) else f"{section}.{exc.key}"
        raise StudyError(file, key, exc.message) from None
    except TypeError as exc:
        raise StudyError(file, section, str(exc)) from None


@functools.lru_cache(maxsize=256)
def _distribution(table_json: str, key: str) -> Distribution:
    """Distribution.from_table, once per table: each instance re-reads its [track] table, and a
    Distribution keeps its frozen SciPy distribution (costly to make)."""
    return Distribution.from_table(json.loads(table_json), key)


def _track_fields(table: dict, file: Path) -> tuple[dict, tf.TrackFields]:
    """Split [track] into the Track's nominal scalars and its per-sleeper fields."""
    nominal = {k: v for k, v in table.items() if k not in TRACK_EXTRA}
    spec: dict[str, Any] = {"scatter": {}}
    for key, value in table.items():
        if not (is_distribution(value) and value.get("per") == "sleeper"):
            continue
        dist = _distribution(json.dumps(value, sort_keys=True), f"track.{key}")
        fld = tf.SleeperField(dist, value.get("correlation_m"))
        if key in nominal:  # the nominal value is the field's median
            nominal[key] = float(fld.dist.median)
        if key == "spacing_m":
            spec["spacing"] = fld
        elif key == "ballast_density_kg_m3":
            spec["density"] = fld
        else:
            spec["scatter"][key] = fld
    if "ballast_density_kg_m3" in table and "density" not in spec:
        spec["density"] = table["ballast_density_kg_m3"]
    if "min_spacing_m" in table:
        spec["min_spacing_m"] = table["min_spacing_m"]
    for key, cls in TRACK_TABLES.items():
        if key in table:
            spec[TRACK_FIELD_NAME[key]] = _construct(cls, table[key], file, f"track.{key}")
    try:
        fields_spec = tf.TrackFields(**spec)
        fields_spec.validate()
    except ParameterError as exc:
        raise StudyError(file, exc.key, exc.message) from None
    return nominal, fields_spec


def build_case(tree: dict[str, Any], file: Path) -> tuple[Case, tf.TrackFields]:
    """A Case (without its per-sleeper fields realised) and its track fields, from a resolved
    parameter tree (see :meth:`Study.resolved`)."""
    nominal, fields_spec = _track_fields(tree["track"], file)
    objs = {s: _construct(cls, tree[s], file, s) for s, cls in PARAM_SECTIONS.items() if s not in ("track", "vehicle")}
    cars, gaps = _train(tree["vehicle"], file)
    objs["vehicle"] = cars[0]
    objs["track"] = _construct(Track, nominal, file, "track")
    irregularities = tuple(
        _build_irregularity(t, i, file, objs["contact"].R, objs["vehicle"].speed_kmh)
        for i, t in enumerate(tree["irregularity"])
    )
    case = Case(
        vehicle=objs["vehicle"],
        track=objs["track"],
        contact=objs["contact"],
        solver=objs["solver"],
        irregularities=irregularities,
        metrics=objs["metrics"],
        histories=objs["histories"],
        trailing=cars[1:],
        gaps_m=gaps,
    )
    return case, fields_spec


def _train(tree: dict | list, file: Path) -> tuple[tuple[Vehicle, ...], tuple[float | None, ...]]:
    """The cars of ``[vehicle]`` (one) or ``[[vehicle]]`` (a train) and the gaps before the cars
    behind the first (None: from the cars' length_m); a bad train raises StudyError naming
    the key (``vehicle.1.gap_m``)."""
    if isinstance(tree, dict):
        return (_construct(Vehicle, tree, file, "vehicle"),), ()
    cars, gaps = [], []
    for c, table in enumerate(tree):
        values = {k: v for k, v in table.items() if k != GAP_KEY}
        if c:  # the train runs at its first car's speed
            values["speed_kmh"] = tree[0]["speed_kmh"]
        try:
            cars.append(_construct(Vehicle, values, file, "vehicle"))
        except StudyError as exc:  # its key names the car: vehicle.<c>.<key>
            raise StudyError(file, exc.key.replace("vehicle", f"vehicle.{c}", 1), exc.message) from None
        gap = table.get(GAP_KEY) if c else None
        if gap is not None and (not isinstance(gap, int | float) or isinstance(gap, bool)):
            raise StudyError(file, f"vehicle.{c}.{GAP_KEY}", f"expected a number [m], got {gap!r}")
        if c:
            gaps.append(gap)
    try:
        consist_offsets(tuple(cars), tuple(gaps))
    except ParameterError as exc:
        raise StudyError(file, exc.key, exc.message) from None
    return tuple(cars), tuple(gaps)


def _build_irregularity(table: dict, index: int, file: Path, R: float, speed_kmh: float):
    """Entry ``index`` of ``[[irregularity]]``, built by its kind
    (:meth:`vict_mc.model.irregularity.Irregularity.from_study`), with the study's defaults: the
    contact's wheel radius ``R`` [m] and the vehicle's ``speed_kmh``."""
    key = f"irregularity.{index}"
    cls = irregularity_kinds()[table["kind"]]
    values = {k: v for k, v in table.items() if k != "kind"}
    try:
        return cls.from_study(_typed(cls, values), file.parent, StudyDefaults(R, speed_kmh))
    except ParameterError as exc:
        field = exc.key.rsplit(".", 1)[-1]
        raise StudyError(file, f"{key}.{field}", exc.message) from None
    except TypeError as exc:
        raise StudyError(file, key, str(exc)) from None


@dataclass(frozen=True)
class Presampled:
    """A batch's uncorrelated per-sleeper field values at every slot (:func:`vict_mc.model.fields.presample`),
    with the field descriptions they were sampled from."""

    spec: tf.TrackFields
    values: dict[str, np.ndarray]
    """By block name, one row per instance of the batch."""

    def row(self, spec: tf.TrackFields, k: int) -> dict[str, np.ndarray]:
        """Instance k's values, of the fields whose description in ``spec`` (its own) is the batch's."""
        mine, theirs = _field_specs(spec), _field_specs(self.spec)
        return {key: v[k] for key, v in self.values.items() if mine.get(key) == theirs[key]}


def _field_specs(spec: tf.TrackFields) -> dict[str, Any]:
    return {f"track.{name}": fld for name, fld in spec.scatter.items()} | {
        "track.ballast_density_kg_m3": spec.density, "track.spacing_m": spec.spacing}  # fmt: skip


def presample(tree: dict[str, Any], file: Path, blocks: dict[str, np.ndarray]) -> Presampled:
    """The per-sleeper field values of a batch whose instances share the fields of the resolved
    ``tree``, from the batch's blocks by name (one row per instance)."""
    _, fields_spec = build_case(tree, file)
    return Presampled(fields_spec, tf.presample(fields_spec, blocks) if fields_spec.active else {})


def realise(
    index: int,
    tree: dict[str, Any],
    file: Path,
    blocks: dict[str, np.ndarray],
    inputs: dict[str, Any],
    batch: tuple[Presampled, int] | None = None,
) -> Instance:
    """Instance ``index`` of the resolved tree: its random profiles and per-sleeper fields
    realised from its normals by block name (``blocks``), and its inputs (the swept and
    sampled ones given) with the profiles' D1 standard deviations and the per-sleeper
    summaries added. ``batch``: the batch's presampled per-sleeper values and this
    instance's row in them (:meth:`Presampled.row`)."""
    case, fields_spec = build_case(tree, file)
    case, sds = realise_profiles(case, blocks)
    inputs = inputs | sds
    x_w0, run, need = geometry(case)
    if fields_spec.active:
        zone = (x_w0[-1], x_w0[0] + run)
        try:
            sampled = batch[0].row(fields_spec, batch[1]) if batch else None
            sup, counts = tf.realise_supports(case.track, fields_spec, blocks, need, x_w0[0], zone, sampled)
        except ParameterError as exc:
            raise StudyError(file, exc.key, exc.message) from None
        case = dataclasses.replace(case, supports=sup)
        inputs = inputs | tf.summarise(sup) | counts
    return Instance(index, case, inputs)

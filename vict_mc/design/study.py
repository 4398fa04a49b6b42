"""The validated study and its design: grid points, random inputs, one row per instance.

:func:`load_study` reads and validates a study file (:mod:`vict_mc.design.schema` owns the keys), and
the :class:`Study` it returns expands the sweep and the random inputs into instances: the
design's standard normals per instance (:mod:`vict_mc.numerics.sampling`), the per-sleeper and profile
blocks keyed on the instance, and :meth:`Study.instance`, realised by
:mod:`vict_mc.design.instances`. Every error names the file and the key (:class:`StudyError`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w

from ..model import fields as tf
from ..model.assembly import defect_coverage, geometry
from ..model.params import Case, ParameterError
from ..numerics.sampling import STREAM_NOISE, Distribution, ULayout, design_normals, instance_rng, noise_normals
from . import budget, limits
from .instances import Instance, build_case, presample, realise, realise_profiles
from .schema import (
    StudyError,
    apply_overrides,
    check_depth,
    irregularity_kinds,
    plain,
    read_study_file,
    set_path,
    set_value,
    toml_ready,
    validate,
)

__all__ = ["Instance", "Study", "StudyError", "StudySource", "load_run_study", "load_study", "parse_study"]


@dataclass(frozen=True)
class Study:
    """A validated study: resolved base parameters, the sweep and the random inputs."""

    path: Path
    name: str
    seed: int
    base: dict[str, Any]
    """Resolved parameters: one dict per section, ``irregularity`` a list of dicts."""
    sweep: dict[str, list]
    text: str
    """The study file as read (its hash identifies the study)."""
    replicates: int = 1
    design: str = "monte-carlo"
    chunk_size: int | None = None
    random: dict[str, Distribution] = dataclasses.field(default_factory=dict)
    """Scalar random inputs by dotted path (per-sleeper fields are not here)."""
    report: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The ``[report]`` section (presentation only; it changes no number)."""
    max_hours: float = budget.DEFAULT_MAX_HOURS
    """A run estimated to take longer is refused (:mod:`vict_mc.design.budget`) [h]."""
    reliability: limits.ReliabilitySpec | None = None
    """The ``[reliability]`` section: the run estimates its failure probability per grid point
    (:mod:`vict_mc.running.reliability_run`) instead of running the design's instances."""
    reliability_table: dict[str, Any] = dataclasses.field(default_factory=dict)
    """That section as written (for the resolved study file)."""
    scopes: dict[str, str] = dataclasses.field(default_factory=dict)
    """Each random input's scope, ``site`` or ``pass``, by dotted path (scalar inputs and
    per-sleeper fields; :func:`vict_mc.design.schema.default_scope` where the study gives none):
    see :meth:`layout`."""

    @property
    def sha256(self) -> str:
        """SHA-256 of the study file's text (what identifies the study)."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    @property
    def resolved_sha256(self) -> str:
        """SHA-256 of :meth:`resolved_toml`: the study with the presets and defaults of the code
        that read it (the same text read by code with another preset gives another hash)."""
        return hashlib.sha256(self.resolved_toml().encode()).hexdigest()

    @property
    def resume_sha256(self) -> str:
        """What a run folder must have been started with for this study to resume it: the
        study file's hash, but for a reliability study the hash of :meth:`resolved_toml`
        without the section's stopping rules (:attr:`ReliabilitySpec.stopping_keys`), so that a
        run resumed with a larger ``max_instances`` continues."""
        if self.reliability is None:
            return self.sha256
        doc = tomllib.loads(self.resolved_toml())
        for key in self.reliability.stopping_keys:
            doc["reliability"].pop(key, None)
        return hashlib.sha256(tomli_w.dumps(doc).encode()).hexdigest()

    @classmethod
    def from_dict(cls, raw: dict[str, Any], path: str | Path = "study.toml") -> Study:
        """A study from a dict laid out as a study file, validated as the file would be.

        Parameters
        ----------
        raw : dict
            Sections as in a study file: ``{"study": {...}, "vehicle": {...},
            "irregularity": [{...}]}``.
        path : str or pathlib.Path, optional
            The name the study goes by in errors and in the run folder.

        Returns
        -------
        Study
            The validated study.

        Raises
        ------
        StudyError
            Naming the key that is wrong.
        """
        check_depth(raw, Path(path))
        text = tomli_w.dumps(toml_ready(raw))
        return parse_study(tomllib.loads(text), Path(path), text)

    def with_values(self, values: dict[str, Any]) -> Study:
        """This study with some values changed, validated anew (the CLI's ``--set``).

        Parameters
        ----------
        values : dict
            Dotted keys as in the study file, ``[[irregularity]]`` entries by index:
            ``{"vehicle.speed_kmh": 120.0, "study.instances": 16, "irregularity.0.angle_rad": 0.01}``.

        Returns
        -------
        Study
            A new study; this one is unchanged.
        """
        raw = tomllib.loads(self.text)
        for key, value in values.items():
            set_value(raw, key, value, self.path)
        check_depth(raw, self.path)
        shown = ", ".join(f"{k} = {v!r}" for k, v in values.items())
        text = f"# {self.path.name} with {shown}\n" + tomli_w.dumps(toml_ready(raw))
        return parse_study(tomllib.loads(text), self.path, text)

    def points(self) -> list[dict[str, Any]]:
        """The sweep's grid points (cartesian product), each {dotted path: value}."""
        keys = list(self.sweep)
        return [dict(zip(keys, c, strict=True)) for c in itertools.product(*self.sweep.values())]

    @property
    def per_point(self) -> int:
        """Instances per grid point: the replicates, or N (d + 2) for a Saltelli design."""
        return self.replicates * (len(self.random) + 2 if self.design == "saltelli" else 1)

    @property
    def is_random(self) -> bool:
        """Whether any input is random: a scalar random input, a per-sleeper field or a random
        profile (any block of u)."""
        return bool(self.random) or self.layout(0).d > 0

    def identical_instances_warning(self) -> str | None:
        """One line when ``study.instances`` asks for more than one instance per grid point but
        no input is random, so that those instances are all the same; None otherwise."""
        if self.replicates == 1 or self.reliability is not None or self.is_random:
            return None
        return (f"{self.path}: study.instances = {self.replicates} but no input is random, so the "
                f"{self.replicates} instances of each grid point are identical (add a [random] section or a "
                "random profile, or set study.instances = 1)")  # fmt: skip

    def no_defect_note(self) -> str | None:
        """One line when the study's irregularities (at its first grid point) hold no discrete
        defect: P1 and P2 need one, and which metrics answer instead over what run; None
        otherwise."""
        case = self.case()
        if any(item.discrete for item in case.irregularities):
            return None
        discrete = ", ".join(name for name, cls in irregularity_kinds().items() if cls.discrete)
        _, run, _ = geometry(case)
        given = "solver.run_distance_m" if case.solver.run_distance_m is not None else "the default without one"
        return (f"no discrete defect ({discrete}): P1 and P2 need one and are NaN here; this study's answers are "
                f"dynamic_load_factor, force_q99_kN and force_q999_kN (instances.parquet) and every sleeper's "
                f"rail-seat force (supports.parquet), over a run of {run:g} m ({given})")  # fmt: skip

    @property
    def n_points(self) -> int:
        """Grid points of the sweep (1 without one)."""
        return math.prod(len(v) for v in self.sweep.values())

    @property
    def n_instances(self) -> int:
        return self.n_points * self.per_point

    def budget_problem(
        self, chunk: int | None = None, workers: int = 1, every_point: bool = True
    ) -> budget.Problem | None:
        """Why this study cannot run on this machine (memory, steps, or time over ``max_hours``),
        judged from every grid point's case (random inputs at their medians; building them checks
        each point's values), or with ``every_point=False`` from the first point's alone, before
        the sweep is expanded; None if it can."""
        chunk = chunk or self.chunk_size or budget.DEFAULT_CHUNK
        n, keys = self.n_instances, budget.Keys()
        if self.reliability is not None:  # at most max_instances an estimate, in batches of the method's
            r = self.reliability
            n = r.max_instances * self.n_points * limits.estimates(r, self.layout(0))
            chunk, keys = r.estimator.batch(r.options), budget.RELIABILITY_KEYS
        first = {k: v[0] for k, v in self.sweep.items()}
        cases = self._point_sizes if every_point else [budget.sizes(self.case(first))]
        return budget.check(cases, n, self.n_points, chunk, workers, self.max_hours, keys=keys)

    @cached_property
    def _point_sizes(self) -> list[budget.Sizes]:
        """The sizes of each grid point's case (each built once, which checks its values)."""
        return [budget.sizes(self.case(point)) for point in self._points]

    @cached_property
    def design_table(self) -> pd.DataFrame:
        """One row per instance: ``instance``, the grid point's values, the sampled values."""
        points = self._points
        n, per = len(points) * self.per_point, self.per_point
        cols: dict[str, Any] = {"instance": np.arange(n)}
        for key in self.sweep:
            cols[key] = [points[i // per][key] for i in range(n)]
        for j, (key, dist) in enumerate(self.random.items()):
            cols[key] = dist.at_normal(self._design_u[:, j])
        return pd.DataFrame(cols)

    def inputs(self, i: int) -> dict[str, Any]:
        return {k: plain(col[i]) for k, col in self._design_columns.items()}

    @cached_property
    def _design_columns(self) -> dict[str, np.ndarray]:
        # column by column: a row would upcast integers to floats; arrays, as pandas' per-cell
        # access costs more than the rest of reading an instance's inputs
        table = self.design_table
        return {k: table[k].to_numpy() for k in table.columns if k != "instance"}

    def resolved(self, point: dict[str, Any] | None = None) -> dict[str, Any]:
        """The base parameters with some dotted paths set: the tables and lists on those paths
        are new, the rest is the base's own (read only: not deep-copied)."""
        tree = dict(self.base)
        for path, value in (point or {}).items():
            set_path(tree, path, value)
        return tree

    def case(self, point: dict[str, Any] | None = None) -> Case:
        """The Case of a grid point with the random inputs at their medians, uniform sleepers
        and one fixed realisation of its random profiles: for checks and quick looks."""
        case = build_case(self.resolved(self._medians | (point or {})), self.path)[0]
        return realise_profiles(case, instance_rng(self.seed, STREAM_NOISE, 0))[0]

    def defect_coverage(self) -> tuple[int, int, float] | None:
        """The first grid point's :func:`vict_mc.model.assembly.defect_coverage` at the random
        inputs' medians: the wheelsets that pass the last defect within the run, of how many,
        and the run that lets them all pass [m]."""
        return defect_coverage(self.case({k: v[0] for k, v in self.sweep.items()}))

    def noise_row(self, i: int) -> int:
        """The instance whose per-sleeper fields, damaged/voided selection and random profiles
        instance i gets (their streams are keyed on it): i itself, except for the AB_k rows of
        a Saltelli design, which take those of their A row. The fields then act as one more
        input group that AB_k never swaps (B rows have their own), so they add no noise to
        f(A) - f(AB_k), and S1 and ST remain the indices of the design's inputs in the model
        with its fields (Saltelli et al. 2010, the pick-freeze scheme over (x, fields))."""
        if self.design != "saltelli":
            return i
        n, per = self.replicates, self.per_point
        point, row = divmod(i, per)
        return i if row < 2 * n else point * per + row % n

    def layout(self, point: int = 0) -> ULayout:
        """The blocks of the standard-normal vector u of grid point ``point``'s instances (see
        :mod:`vict_mc.numerics.sampling`): the scalar random inputs in order, then the per-sleeper blocks
        (sized for its median case's rail, :func:`vict_mc.model.fields.track_blocks`) and one block
        per random profile; each with its scope (:attr:`scopes`; selections and profiles are the
        site's)."""
        memo = self.__dict__.setdefault("_layouts", {})  # (frozen: the instance dict, as cached_property)
        if point not in memo:
            case, spec = build_case(self.resolved(self._medians | self._points[point]), self.path)
            _, _, need = geometry(case)
            blocks = [(key, 1) for key in self.random]
            blocks += tf.track_blocks(case.track, spec, need) if spec.active else ()
            blocks += [(f"irregularity.{j}", item.n_normals) for j, item in enumerate(case.irregularities)
                       if item.random]  # fmt: skip
            memo[point] = ULayout(tuple(blocks), tuple(self.scopes.get(name, "site") for name, _ in blocks))
        return memo[point]

    def u(self, i: int) -> np.ndarray:
        """Instance i's standard-normal vector: its design coordinates, then the normals of its
        other blocks (keyed on :meth:`noise_row`). :meth:`instance_from_u` of it is instance i."""
        layout = self.layout(i // self.per_point)
        return np.concatenate([self._design_u[i], noise_normals(self.seed, self.noise_row(i), layout.d - self._d)])

    def instance(self, i: int) -> Instance:
        """Instance i: its inputs set, its per-sleeper fields and random profiles realised from
        its normals (keyed on :meth:`noise_row`, so it is the same whatever else runs)."""
        layout = self.layout(i // self.per_point)
        noise = noise_normals(self.seed, self.noise_row(i), layout.d - self._d)
        return self._instance(i, self.inputs(i), layout, noise)

    def instance_from_u(self, i: int, u: np.ndarray, point: int = 0) -> Instance:
        """The instance of grid point ``point`` at the standard-normal vector ``u`` (its
        :meth:`layout`), numbered ``i``: every random input is a function of u."""
        layout = self.layout(point)
        inputs = dict(self._points[point]) | self.inputs_at(u)
        return self._instance(i, inputs, layout, np.asarray(u, float)[self._d :])

    def instances_from_u(
        self, first: int | Sequence[int], u: np.ndarray, point: int = 0
    ) -> list[Instance | StudyError]:
        """The instances of grid point ``point`` at the rows of ``u`` (shape (n, d) in its
        :meth:`layout`), numbered from ``first`` (or by the sequence ``first``): each the
        :meth:`instance_from_u` of its row, bit for bit, or the StudyError that refused it. What
        is element by element over the batch (the scalar inputs' and the uncorrelated
        per-sleeper fields' inverse CDFs) is done once for the batch; the rest instance by
        instance."""
        layout = self.layout(point)
        numbers = range(first, first + len(u)) if isinstance(first, int) else list(first)
        u = np.asarray(u, float)
        u = u.reshape(len(u), layout.d)  # (n, 0) where nothing is random
        base = dict(self._points[point])
        columns = {key: dist.at_normal(u[:, j]) for j, (key, dist) in enumerate(self.random.items())}
        noise = ULayout(layout.blocks[self._d :])
        batch = noise.split_rows(u[:, self._d :])
        pre = presample(self.resolved(base | self._medians), self.path, batch)
        out: list[Instance | StudyError] = []
        for k in range(len(u)):
            inputs = base | {key: plain(col[k]) for key, col in columns.items()}
            blocks = {name: z[k] for name, z in batch.items()}
            try:
                out.append(realise(numbers[k], self.resolved(inputs), self.path, blocks, inputs, (pre, k)))
            except StudyError as exc:
                out.append(exc)
        return out

    def instance_with(self, i: int, inputs: dict[str, Any], point: int = 0, realisation: int | None = None) -> Instance:
        """Instance ``i`` of grid point ``point`` with its scalar random inputs set to ``inputs``
        (by dotted path, in their units) and its other random blocks (per-sleeper fields, random
        profiles) those of instance ``realisation`` (default: the point's first instance). With
        instance r's own inputs and ``realisation = r`` it is instance r."""
        layout = self.layout(point)
        r = point * self.per_point if realisation is None else realisation
        noise = noise_normals(self.seed, self.noise_row(r), layout.d - self._d)
        return self._instance(i, dict(self._points[point]) | inputs, layout, noise)

    def inputs_at(self, u: np.ndarray) -> dict[str, Any]:
        """The scalar random inputs at u (its first coordinates, one per input)."""
        z = np.asarray(u, float)
        return {key: plain(dist.at_normal(z[j : j + 1])[0]) for j, (key, dist) in enumerate(self.random.items())}

    def _instance(self, i: int, inputs: dict[str, Any], layout: ULayout, noise: np.ndarray) -> Instance:
        blocks = ULayout(layout.blocks[self._d :]).split(noise)
        return realise(i, self.resolved(inputs), self.path, blocks, inputs)

    @property
    def _d(self) -> int:
        """Coordinates of u that belong to the design (one per scalar random input)."""
        return len(self.random)

    @cached_property
    def _points(self) -> list[dict[str, Any]]:
        return self.points()

    @cached_property
    def _medians(self) -> dict[str, Any]:
        return {k: plain(d.ppf(np.array([0.5]))[0]) for k, d in self.random.items()}

    @cached_property
    def _design_u(self) -> np.ndarray:
        """The design's coordinates of u, one row per instance."""
        per, d = self.per_point, self._d
        if self.design == "monte-carlo":  # each instance its own stream, also across grid points
            return design_normals(self.design, self.n_instances, d, self.seed)
        return np.tile(design_normals(self.design, per, d, self.seed), (self.n_points, 1))

    def resolved_toml(self) -> str:
        """The study with every default filled in, as TOML."""
        head = {
            "name": self.name,
            "seed": self.seed,
            "instances": self.replicates,
            "design": self.design,
        }
        if self.chunk_size:
            head["chunk_size"] = self.chunk_size
        if self.max_hours != budget.DEFAULT_MAX_HOURS:
            head["max_hours"] = self.max_hours
        doc = {"study": head} | {k: toml_ready(v) for k, v in self.base.items()}
        if self.sweep:
            doc["sweep"] = self.sweep
        if self.report:
            doc["report"] = self.report
        if self.reliability_table:
            doc["reliability"] = self.reliability_table
        return tomli_w.dumps(doc)


@dataclass(frozen=True)
class StudySource:
    """What another process needs to rebuild a study: the file's text and absolute path.

    Only these strings cross a process boundary, never a :class:`Study`: a Study fills its
    cached tables on first use, and pickling it in one thread while another fills them raised
    "dictionary changed size during iteration" (the build pool's feeder thread did)."""

    path: str
    text: str
    sha256: str

    @classmethod
    def of(cls, study: Study) -> StudySource:
        return cls(str(study.path.resolve()), study.text, study.sha256)

    def load(self) -> Study:
        """The study, parsed once per process (the last few are kept)."""
        return _load_source(self.path, self.text)


@functools.lru_cache(maxsize=4)
def _load_source(path: str, text: str) -> Study:
    return parse_study(tomllib.loads(text), Path(path), text)


def load_study(path: str | Path, overrides: Sequence[str] = ()) -> Study:
    """Read and validate a study file (every grid point is built once to check it).

    Parameters
    ----------
    path : str or pathlib.Path
        A TOML study file (the keys: the study-file reference of the documentation).
    overrides : sequence of str, optional
        ``"KEY=VALUE"`` strings (the CLI's ``--set``), each replacing or adding one value
        before validation: ``KEY`` dotted as in the file (``vehicle.speed_kmh``,
        ``study.instances``, ``irregularity.0.angle_rad``), ``VALUE`` a TOML value (``120``,
        ``"C62A"``, ``{ dist = "uniform", low = 60, high = 120 }``; a bare word is taken as a
        string). The study is then that of the resolved text
        (:func:`vict_mc.design.schema.apply_overrides`), which the run folder records.

    Returns
    -------
    Study
        The validated study.

    Raises
    ------
    StudyError
        ``file: key: message`` for the first thing wrong.
    """
    path = Path(path)
    raw, text = read_study_file(path)
    if overrides:
        raw = apply_overrides(raw, overrides, path)
        text = f"# {path.name} with --set {' --set '.join(overrides)}\n" + tomli_w.dumps(raw)
    return parse_study(raw, path, text)


def parse_study(raw: dict[str, Any], path: Path, text: str = "") -> Study:
    """The study of the parsed study file ``raw`` (read from ``path``, whose text is ``text``):
    validated (:func:`vict_mc.design.schema.validate`), every grid point's case built once to
    check its values, and refused if too large for this machine (:mod:`vict_mc.design.budget`,
    from its first point before the sweep is expanded, then from every point)."""
    v = validate(raw, path)
    study = Study(path=path, text=text, **v._asdict())  # the validated record's fields are the Study's
    if study.reliability is not None:
        try:
            limits.check_risk(study.reliability, study.layout(0))
        except ParameterError as exc:
            raise StudyError(path, exc.key, exc.message) from None
    for every_point in (False, True):  # the first point's alone before the sweep is expanded, then every point's
        problem = study.budget_problem(every_point=every_point)
        if problem:
            raise StudyError(path, problem.key, problem.message)
    if study.reliability is not None and study.layout(0).d + len(study.reliability.random_limits) == 0:
        raise StudyError(path, "reliability", "a reliability analysis needs at least one random input (a "
                         "distribution, a per-sleeper field or a random profile) or a random threshold; this study "
                         "has none")  # fmt: skip
    return study


def load_run_study(run_dir: Path) -> Study:
    """The study of a run directory, from the run's own copy (relative paths, e.g. of profile
    CSV files, resolve against the original study file's folder, recorded in run.json)."""

    manifest = Path(run_dir) / "run.json"
    if not manifest.exists():
        raise StudyError(run_dir, "run.json", "not a vict-mc run directory")
    info = json.loads(manifest.read_text())
    text = (Path(run_dir) / "study.toml").read_text()
    return parse_study(tomllib.loads(text), Path(info["study_path"]), text)

"""One chunk of a run: its instances built, run in one kernel launch, and written as part files.

What the local runner (:mod:`vict_mc.running.runner`) and the Dask executor (:mod:`vict_mc.running.distributed`)
share: building an instance (or the reason it could not be), computing a chunk's tables, writing
them atomically (the instances part last: it marks the chunk complete), laying out or checking
the run folder, and the part files' metadata. No orchestration lives here.
"""

from __future__ import annotations

import itertools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..design.study import Instance, Study, StudyError
from ..engine import runtime
from ..engine.batch import run_models
from ..errors import RunError
from ..faults import kill_point
from ..model.assembly import Model, assemble, single_threaded_blas
from ..model.params import ParameterError
from . import provenance, results, rundir, tables


@dataclass(frozen=True)
class Built:
    """An instance assembled, or the reason it could not be."""

    instance: Instance
    model: Model | None
    error: Exception | None = None

    @property
    def status(self) -> str:
        """``ok``; ``invalid: KEY: MESSAGE`` for a value the parameters refuse; ``error: TYPE:
        MESSAGE`` for anything else that stopped its assembly (the rest of the run goes on)."""
        exc = self.error
        if exc is None:
            return "ok"
        if isinstance(exc, ParameterError | StudyError):
            return f"invalid: {exc.key}: {exc.message}"
        first = str(exc).splitlines()[0] if str(exc) else ""
        return f"error: {type(exc).__name__}: {first}"


def chunk_ranges(n: int, chunk_size: int) -> list[range]:
    return [range(s, min(s + chunk_size, n)) for s in range(0, n, chunk_size)]


def build(study: Study, i: int) -> Built:
    """Instance i assembled; a non-physical sampled value or an unstable dt stays local.

    BLAS runs on one thread here (see :func:`vict_mc.model.assembly.assemble`)."""
    return _assembled(lambda: study.instance(i), lambda: Instance(i, None, study.inputs(i)))


def build_at(study: Study, i: int, u: np.ndarray, point: int = 0) -> Built:
    """The instance of grid point ``point`` at the standard-normal vector ``u`` (numbered i),
    assembled, or the reason it could not be (as :func:`build`)."""

    return _assembled(lambda: study.instance_from_u(i, u, point), lambda: Instance(i, None, study.inputs_at(u)))


def build_batch_at(study: Study, first: int, u: np.ndarray, point: int = 0) -> list[Built]:
    """The instances of grid point ``point`` at the rows of ``u``, numbered from ``first``, each
    what :func:`build_at` of its row gives (realised as a batch: :meth:`Study.instances_from_u`)."""
    return _built_rows(study, list(range(first, first + len(u))), u, point,
                       lambda k: Instance(first + k, None, study.inputs_at(u[k])))  # fmt: skip


def _built_rows(study: Study, numbers: list[int], u: np.ndarray, point: int, inputs_only) -> list[Built]:
    """The instances of ``point`` at the rows of u, numbered ``numbers``, assembled;
    ``inputs_only(k)``: row k's record where its values were refused."""
    if len(u) == 0:
        return []
    with single_threaded_blas():
        made = study.instances_from_u(numbers, u, point)
    return [_assembled(lambda m=m: _raise_or(m), lambda k=k: inputs_only(k)) for k, m in enumerate(made)]


def _raise_or(made: Instance | StudyError) -> Instance:
    if isinstance(made, StudyError):
        raise made
    return made


def build_with(study: Study, i: int, inputs: dict, point: int = 0, realisation: int | None = None) -> Built:
    """The instance of :meth:`Study.instance_with` (numbered i): grid point ``point`` with the
    scalar random inputs ``inputs`` and the other random blocks of instance ``realisation``,
    assembled, or the reason it could not be (as :func:`build`)."""
    return _assembled(lambda: study.instance_with(i, inputs, point, realisation), lambda: Instance(i, None, inputs))


def _assembled(make, inputs_only) -> Built:
    with single_threaded_blas():
        try:
            inst = make()
        except StudyError as exc:  # a sampled value the parameter objects refuse
            return Built(inputs_only(), None, exc)
        try:
            return Built(inst, assemble(inst.case))
        except MemoryError:
            raise
        except Exception as exc:  # one instance's failure is its status, not the run's
            return Built(inst, None, exc)


def check(study: Study) -> Model:
    """Assemble every grid point with its random inputs at their medians: an unstable user dt
    or a wheel leaving the rail fails the study here, before anything is written. (A sampled
    value that is invalid fails only its own instance.)"""
    first = None
    with single_threaded_blas():
        for point in study.points():
            try:
                model = assemble(study.case(point))
            except ParameterError as exc:
                where = f" (at {point})" if point else ""
                raise StudyError(study.path, exc.key, exc.message + where) from None
            first = first or model
    return first


@dataclass(frozen=True)
class ChunkTables:
    """One chunk's results before they are written (what a Dask task returns)."""

    instances: pd.DataFrame
    supports: pd.DataFrame | None
    histories: pd.DataFrame | None
    seconds: dict[str, float] = field(default_factory=dict)
    """What computing them took, by part of :data:`vict_mc.running.timing.PARTS` [s]."""
    passages: pd.DataFrame | None = None
    """``passages.parquet``'s rows: P1 and P2 of each counted meeting of a wheel with the defect."""


def build_chunk(study: Study, idx: range) -> list[Built]:
    """The instances ``idx`` built (runs in the runner's build process, or here): each what
    :func:`build` gives, realised a grid point's rows at a time from their vectors u
    (:meth:`Study.u`, :meth:`Study.instances_from_u`)."""
    out: list[Built] = []
    for point, rows in itertools.groupby(idx, key=lambda i: i // study.per_point):
        numbers = list(rows)
        u = np.stack([study.u(i) for i in numbers])
        out += _built_rows(study, numbers, u, point, lambda k, n=numbers: Instance(n[k], None, study.inputs(n[k])))
    return out


def compute_chunk(study: Study, idx: range, threads: int, built: list[Built] | None = None) -> ChunkTables:
    """Build (unless given ``built``) and run the instances ``idx`` in one batch (Taichi
    initialised on this thread). Its ``seconds`` say what building (if done here), the kernel
    and the metrics took."""
    t0 = time.perf_counter()
    seconds = {}
    if built is None:
        built = build_chunk(study, idx)
        seconds["build_s"] = time.perf_counter() - t0
    ok = [b for b in built if b.model is not None]
    t1 = time.perf_counter()
    raws = dict(zip((b.instance.index for b in ok), run_models([b.model for b in ok], threads), strict=True))
    t2 = time.perf_counter()
    rows = [tables.instance_row(b.instance.index, b.instance.inputs, b.status, b.model, raws.get(b.instance.index))
            for b in built]  # fmt: skip
    supports = [tables.support_columns(b.instance.index, b.model.supports, raws[b.instance.index]) for b in ok]
    hist = [tables.history_frame(i, r) for i, r in raws.items() if r.model.case.histories.enabled]
    passages = [row for i, r in raws.items() for row in tables.passage_rows(i, r)]
    frames = (pd.DataFrame(rows), tables.concat_columns(supports) if supports else None,
              pd.concat(hist) if hist else None)  # fmt: skip
    return ChunkTables(*frames, seconds | {"kernel_s": t2 - t1, "metrics_s": time.perf_counter() - t2},
                       pd.DataFrame(passages) if passages else None)  # fmt: skip


def write_chunk(tables: ChunkTables, out: Path, c: int, meta: dict) -> None:
    """Write chunk c's part files, the instances part last (it marks the chunk complete)."""
    if tables.histories is not None:
        results.write_table_atomic(tables.histories, results.part_path(out / "histories.parquet", c), meta)
    if tables.supports is not None:
        units = {"units": results.units_json(tables.supports, "sleeper")}
        results.write_table_atomic(tables.supports, results.part_path(out / "supports.parquet", c), meta | units)
    if tables.passages is not None:
        units = {"units": results.units_json(tables.passages)}
        results.write_table_atomic(tables.passages, results.part_path(out / "passages.parquet", c), meta | units)
    kill_point(f"parts:{c}")
    units = {"units": results.units_json(tables.instances)}
    results.write_table_atomic(tables.instances, results.part_path(out / "instances.parquet", c), meta | units)


def prepare(out: Path, study: Study, chunk: int, restart: bool) -> int:
    """Check or lay out the run folder (holding its lock, see :mod:`vict_mc.running.rundir`); returns
    the chunk size in force. A folder started with another study file (:attr:`Study.resume_sha256`:
    a reliability study's stopping rules may differ, and the folder's study files are then
    rewritten), chunk size or code (:mod:`vict_mc.running.provenance`) is refused with a
    one-line error that says what to do."""
    if restart:
        rundir.clear(out)
    info = rundir.manifest(out)
    if info is not None:
        if info.get("resume_sha256", info["study_sha256"]) != study.resume_sha256:
            raise RunError(f"{out}: holds a run of a different study file; use another --out or --restart")
        if info.get("code_sha256") != provenance.code_sha256():
            raise RunError(f"{out}: was started by other vict-mc code ({provenance.difference(info.get('code'))}); "
                           "resume it with that code, or use --restart to run it again with this one")  # fmt: skip
        if info["chunk_size"] != chunk:
            raise RunError(
                f"{out}: was started with chunk size {info['chunk_size']}; resume with "
                f"--chunk-size {info['chunk_size']} or use --restart"
            )
        if info["study_sha256"] != study.sha256:  # the same run with other stopping rules: it continues
            _write_layout(out, study, chunk)
        return chunk
    rundir.clear(out)  # a fresh folder, or a layout that was interrupted: it holds no results
    kill_point("folder")
    _write_layout(out, study, chunk)
    return chunk


def _write_layout(out: Path, study: Study, chunk: int) -> None:
    """The run folder's study files, design and manifest (the manifest last: a complete layout)."""
    rundir.write_text(out / "study.toml", study.text)
    kill_point("study")
    rundir.write_text(out / "study.resolved.toml", study.resolved_toml())
    results.write_table_atomic(study.design_table, out / "design.parquet", {"study_sha256": study.sha256})
    kill_point("design")
    info = {"study_sha256": study.sha256, "resume_sha256": study.resume_sha256, "chunk_size": chunk,
            "instances": study.n_instances, "study_path": str(study.path.resolve()),
            "resolved_study_sha256": study.resolved_sha256, "code_sha256": provenance.code_sha256(),
            "code": provenance.fingerprint()}  # fmt: skip
    rundir.write_text(out / rundir.MANIFEST, json.dumps(info, indent=1))  # last: a complete layout
    kill_point("manifest")


def metadata(study: Study, threads: int) -> dict[str, str]:
    """The key-value metadata of the part files this process writes (or, on a Dask worker,
    computes): the study's hashes as given and resolved, the code's hash
    (:func:`vict_mc.running.provenance.code_sha256`), seed, version, Taichi's flags and threads."""
    return {
        "study_sha256": study.sha256,
        "resolved_study_sha256": study.resolved_sha256,
        "code_sha256": provenance.code_sha256(),
        "study_name": study.name,
        "seed": str(study.seed),
        "vict_mc_version": __version__,
        "taichi_config": json.dumps(runtime.config(), default=str),
        "threads": str(threads),
    }

"""Running a study: instances in Taichi batches (chunks), each chunk one kernel launch and one
part file per table.

Before the first chunk the run writes the study (as given and resolved), the design table and
a manifest. Every part file is written atomically and the instances part last, so a chunk
whose instances part exists is complete: an interrupted run keeps every chunk that finished,
and running again into the same directory does only the missing ones. Memory per chunk is
``chunk_size`` times :func:`vict_mc.engine.batch.memory_per_instance` (about 1-2 MB for the
Table 2 model over a 7 m run, plus the full-rate histories if requested).
"""

from __future__ import annotations

import itertools
import json
import multiprocessing
import os
import shutil
import sys
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from . import __version__, metrics, results
from .engine import runtime
from .engine.batch import RawResult, memory_per_instance, run_models
from .model import Model, assemble, single_threaded_blas
from .params import ParameterError
from .study import Instance, Study, StudyError

DEFAULT_CHUNK = 64
OUTPUTS = ("instances.parquet", "supports.parquet", "histories.parquet", "design.parquet",
           "study.toml", "study.resolved.toml", "run.json")  # fmt: skip


class RunError(RuntimeError):
    """The output directory cannot take this run."""


@dataclass(frozen=True)
class Built:
    """An instance assembled, or the reason it could not be."""

    instance: Instance
    model: Model | None
    error: ParameterError | StudyError | None = None

    @property
    def status(self) -> str:
        return f"invalid: {self.error.key}: {self.error.message}" if self.error else "ok"


def chunk_ranges(n: int, chunk_size: int) -> list[range]:
    return [range(s, min(s + chunk_size, n)) for s in range(0, n, chunk_size)]


def build(study: Study, i: int) -> Built:
    """Instance i assembled; a non-physical sampled value or an unstable dt stays local.

    BLAS runs on one thread here (see :func:`vict_mc.model.assemble`)."""
    with single_threaded_blas():
        try:
            inst = study.instance(i)
        except StudyError as exc:  # a sampled value the parameter objects refuse
            return Built(Instance(i, None, study.inputs(i)), None, exc)
        try:
            return Built(inst, assemble(inst.case))
        except ParameterError as exc:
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


def default_build_workers() -> int:
    """Build processes for a run here: a quarter of the usable cores, at least one.

    The kernel's threads (one a core) and the build processes share the cores, so w build
    processes keep the kernel fed when w / C >= b / k (C cores, b and k the core time of an
    instance's build and of its kernel run). For the Monte-Carlo study here b / k is about 1/2
    (6.5 ms against 15 ms), which would make it C / 2; the default stays at C / 4 because that
    model is measured on 2 cores only (where both give one process) and each build process holds
    about 270 MB. A run whose kernel waited for builds says so (:class:`BuildWaits`)."""
    return max(1, runtime.default_threads() // 4)


def run(study: Study, out: Path, *, chunk_size: int | None = None, threads: int | None = None,
        quiet: bool = False, restart: bool = False, dask: str | None = None,
        build_workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Run (or resume) a study into ``out``; returns the instances table.

    With ``dask`` (a scheduler address or ``local:N``) the chunks run on a Dask cluster and
    come back here to be written (:mod:`vict_mc.distributed`); without it, in this process,
    with ``build_workers`` processes (default :func:`default_build_workers`) building the
    next chunks while the kernel runs."""
    check(study)
    if chunk_size is not None and chunk_size < 1:
        raise StudyError(study.path, "chunk_size", f"expected >= 1, got {chunk_size}")
    if build_workers is not None and build_workers < 1:
        raise ValueError(f"build_workers: expected >= 1, got {build_workers}")
    out = Path(out)
    chunk = _prepare(out, study, chunk_size or study.chunk_size or DEFAULT_CHUNK, restart)
    dataset = out / "instances.parquet"
    ranges = chunk_ranges(study.n_instances, chunk)
    done = results.completed_chunks(dataset)
    todo = {c: idx for c, idx in enumerate(ranges) if c not in done}
    bar = tqdm(total=study.n_instances, unit="inst", disable=quiet or not sys.stderr.isatty())
    bar.update(sum(len(ranges[c]) for c in done if c < len(ranges)))
    if dask:
        from . import distributed

        distributed.run_chunks(dask, study, out, todo, threads=threads, bar=bar, quiet=quiet)
    else:
        workers = build_workers or default_build_workers()
        waits, meta = BuildWaits(), None
        for c, idx, built in waits.timed(_prefetched_builds(study, todo, workers)):
            if meta is None:  # Taichi starts after the build processes, which import for a second
                threads = runtime.init(threads)
                meta = _metadata(study, threads)
            write_chunk(compute_chunk(study, idx, threads, built), out, c, meta)
            bar.update(len(idx))
        hint = waits.hint(workers, runtime.default_threads())
        if hint and not quiet:
            print(hint, file=sys.stderr)
    bar.close()
    return results.read_dataset(dataset)


@dataclass(frozen=True)
class ChunkTables:
    """One chunk's results before they are written (what a Dask task returns)."""

    instances: pd.DataFrame
    supports: pd.DataFrame | None
    histories: pd.DataFrame | None


def build_chunk(study: Study, idx: range) -> list[Built]:
    """The instances ``idx`` built (runs in the runner's build process, or here)."""
    return [build(study, i) for i in idx]


def _prefetched_builds(study: Study, todo: dict[int, range], workers: int = 1):
    """(c, idx, built) for the chunks to do, in order; chunks c + 1 .. c + workers are built in
    ``workers`` other processes while the caller runs chunk c's kernel. Building takes about
    half of a Monte-Carlo run's CPU time; overlapped with the kernel, the run's wall time is
    about the sum of the two's CPU time over the cores. The first chunk is built here, while
    those processes start (a second or so of imports) and build the next ones.

    Taichi holds the GIL for the whole of a launch, so the pool's threads send a request (and
    take in a result) only between launches: keep what goes to these processes small. Sending
    them each chunk's results to make its tables left them idle (reports/performance.md, 36b)."""
    items = list(todo.items())
    if len(items) < 2:
        for c, idx in items:
            yield c, idx, build_chunk(study, idx)
        return
    workers = min(workers, len(items) - 1)
    ctx = multiprocessing.get_context("spawn")  # not fork: this process runs Taichi's threads
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending = deque(pool.submit(build_chunk, study, idx) for _, idx in items[1 : 1 + workers])
        c, idx = items[0]
        yield c, idx, build_chunk(study, idx)
        for k in range(1, len(items)):
            built = pending.popleft().result()
            if k + workers < len(items):
                pending.append(pool.submit(build_chunk, study, items[k + workers][1]))
            yield items[k][0], items[k][1], built


@dataclass
class BuildWaits:
    """How long a run's kernel waited for built chunks [s], from the third chunk on (the first
    is built in the run's process, the second's wait includes the build process's start)."""

    waited: float = 0.0
    run_s: float = 0.0

    def timed(self, items):
        """``items`` (the prefetched builds), timing each wait for the next one."""
        start, it = time.perf_counter(), iter(items)
        for k in itertools.count():
            t0 = time.perf_counter()
            item = next(it, None)
            if item is None:
                break
            if k >= 2:
                self.waited += time.perf_counter() - t0
            yield item
        self.run_s = time.perf_counter() - start

    def hint(self, workers: int, cores: int, min_run_s: float = 10.0) -> str | None:
        """A suggestion to build in more processes, where the kernel waited for a tenth of a
        run of at least ``min_run_s`` and there are cores to spare (see default_build_workers)."""
        if self.run_s < min_run_s or self.waited < 0.1 * self.run_s or workers >= cores:
            return None
        share = 100 * self.waited / self.run_s
        return (f"vict-mc: the kernel waited {self.waited:.1f} s ({share:.0f} % of the run) for instances "
                f"to be built; --build-workers {min(2 * workers, cores)} may be faster")  # fmt: skip


def compute_chunk(study: Study, idx: range, threads: int, built: list[Built] | None = None) -> ChunkTables:
    """Build (unless given ``built``) and run the instances ``idx`` in one batch (Taichi
    initialised on this thread)."""
    built = build_chunk(study, idx) if built is None else built
    ok = [b for b in built if b.model is not None]
    raws = dict(zip((b.instance.index for b in ok), run_models([b.model for b in ok], threads), strict=True))
    rows = [_row(b, raws.get(b.instance.index)) for b in built]
    supports = [_support_columns(b) for b in ok]
    hist = [_history_frame(i, r) for i, r in raws.items() if r.model.case.histories.enabled]
    return ChunkTables(pd.DataFrame(rows), _concat_columns(supports) if supports else None,
                       pd.concat(hist) if hist else None)  # fmt: skip


def write_chunk(tables: ChunkTables, out: Path, c: int, meta: dict) -> None:
    """Write chunk c's part files, the instances part last (it marks the chunk complete)."""
    if tables.histories is not None:
        results.write_table_atomic(tables.histories, results.part_path(out / "histories.parquet", c), meta)
    if tables.supports is not None:
        results.write_table_atomic(tables.supports, results.part_path(out / "supports.parquet", c), meta)
    units = {"units": results.units_json(tables.instances)}
    results.write_table_atomic(tables.instances, results.part_path(out / "instances.parquet", c), meta | units)


def _prepare(out: Path, study: Study, chunk: int, restart: bool) -> int:
    """Check or lay out the output directory; returns the chunk size in force."""
    manifest = out / "run.json"
    if restart:
        for name in OUTPUTS:
            p = out / name
            shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
    if manifest.exists():
        previous = json.loads(manifest.read_text())
        if previous["study_sha256"] != study.sha256:
            raise RunError(f"{out}: holds a run of a different study file; use another --out or --restart")
        if previous["chunk_size"] != chunk:
            raise RunError(
                f"{out}: was started with chunk size {previous['chunk_size']}; resume with "
                f"--chunk-size {previous['chunk_size']} or use --restart"
            )
        return chunk
    if out.exists() and any(out.iterdir()) and not restart:
        raise RunError(f"{out}: exists and is not a vict-mc run; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    for name, text in (("study.toml", study.text), ("study.resolved.toml", study.resolved_toml())):
        _write_text(out / name, text)
    results.write_table_atomic(study.design_table, out / "design.parquet", {"study_sha256": study.sha256})
    info = {"study_sha256": study.sha256, "chunk_size": chunk, "instances": study.n_instances,
            "study_path": str(study.path.resolve())}  # fmt: skip
    _write_text(manifest, json.dumps(info, indent=1))  # last: marks a complete layout
    return chunk


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _metadata(study: Study, threads: int) -> dict[str, str]:
    return {
        "study_sha256": study.sha256,
        "study_name": study.name,
        "seed": str(study.seed),
        "vict_mc_version": __version__,
        "taichi_config": json.dumps(runtime.config(), default=str),
        "threads": str(threads),
    }


METRIC_COLUMNS = (
    "p1_kN", "p2_kN", "impact_wheel", "force_max_kN", "force_min_kN", "contact_loss_ms",
    "wheelset_accel_max_g", "rail_accel_max_g", "sleeper_accel_max_g", "ballast_accel_max_g",
    "rail_deflection_max_mm", "pad_force_max_kN", "ballast_force_max_kN", "subgrade_force_max_kN",
    "carbody_accel_max_g",
)  # fmt: skip


def _row(b: Built, raw: RawResult | None) -> dict:
    row: dict = {"instance": b.instance.index}
    values = dict.fromkeys(METRIC_COLUMNS, np.nan) | {"impact_wheel": 0}
    if raw is None:
        row["status"] = b.status
    elif raw.failed_step >= 0:
        m = raw.model
        row["status"] = f"diverged at t = {raw.failed_step * m.dt:.6f} s (step {raw.failed_step})"
    else:
        row["status"] = "ok"
        values = metrics.instance_metrics(raw)
    row |= b.instance.inputs | values
    m = b.model
    row |= {"dt_s": m.dt if m else np.nan, "dof": m.ndof if m else 0, "modes": m.K if m else 0}
    return row


def _support_columns(b: Built) -> dict[str, np.ndarray]:
    s = b.model.supports
    cols = {"instance": np.full(s.n, b.instance.index), "sleeper": np.arange(s.n), "x_m": s.x}
    cols |= {name: getattr(s, name) for name in ("Kp", "Cp", "Ms", "Kb", "Cb", "Mb", "Kf", "Cf")}
    return cols | {"gap_m": s.gap, "rail_length_m": np.full(s.n, s.length)}


def _concat_columns(parts: list[dict[str, np.ndarray]]) -> pd.DataFrame:
    """One frame of the parts' columns end to end (a frame a part and pd.concat took 0.15 ms a
    part; the index is not written)."""
    return pd.DataFrame({name: np.concatenate([p[name] for p in parts]) for name in parts[0]})


def _history_frame(instance: int, raw: RawResult) -> pd.DataFrame:
    m, h = raw.model, raw.hist
    cols: dict = {"instance": np.full(len(raw.t_hist), instance), "t_s": raw.t_hist}
    for j in range(4):
        cols[f"force_w{j + 1}_kN"] = h[:, j] / 1e3
    names = [f"wheelset{j + 1}_acc_m_s2" for j in range(4)]
    names += ["bogie1_acc_m_s2", "bogie2_acc_m_s2", "carbody_acc_m_s2"]
    for c, name in enumerate(names):
        cols[name] = h[:, 4 + c]
    for p, x in enumerate(m.probes_x):
        base, tag = 11 + 4 * p, f"p{p}"
        cols[f"rail_disp_m_{tag}"] = h[:, base]
        cols[f"rail_acc_m_s2_{tag}"] = h[:, base + 1]
        cols[f"sleeper_acc_m_s2_{tag}"] = h[:, base + 2]
        cols[f"ballast_acc_m_s2_{tag}"] = h[:, base + 3]
        cols[f"probe_s_m_{tag}"] = np.full(len(raw.t_hist), x - m.x_w0[0])
    return pd.DataFrame(cols)


def estimate(study: Study, first: Model) -> dict:
    """What a run would take here: instance-steps, memory per chunk, and a time estimate from
    a short timed batch of the first instance (compile excluded) and timed builds of a few.

    The build processes share the cores with the kernel's threads, so the run takes about the
    kernel's time plus the build's core time spread over the cores, or the build's time in its
    processes where they are too few to keep up (see :func:`default_build_workers`). It is
    rough: for ``studies/mc_random_track.toml`` at 1024 instances, chunks of 16, it said
    14-15 s on this 2-core machine, and the run took 16-17 s (before, kernel plus build over the
    build processes, it said 19-29 s for a run of 20 s)."""
    import dataclasses

    steps = first.n_steps * study.n_instances
    n = min(first.n_steps, 2000)  # long enough that packing a launch is a small part of it
    short = dataclasses.replace(first, n_steps=n, z0=first.z0[:, : n + 1])
    cores = runtime.default_threads()
    batch = 4 * cores  # a few instances a thread, as in a chunk
    run_models([short])
    t0 = time.perf_counter()
    run_models([short] * batch)
    per_step = (time.perf_counter() - t0) / (batch * n)
    build(study, 0)  # its first build fills caches (distributions, fields): untimed
    some = range(1, min(9, study.n_instances)) or range(1)  # instances differ (bisection or not)
    t0 = time.perf_counter()
    for i in some:
        build(study, i)
    build_s = (time.perf_counter() - t0) / len(some) * study.n_instances  # core time
    kernel_s, workers = steps * per_step, default_build_workers()
    return {
        "instance_steps": steps,
        "memory_per_instance_MB": memory_per_instance(first, first.case.histories.enabled) / 1e6,
        "kernel_s": kernel_s,
        "build_s": build_s,
        "build_workers": workers,
        "estimated_s": max(kernel_s + build_s / cores, build_s / workers),
    }

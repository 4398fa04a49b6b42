"""Running a study: instances in Taichi batches (chunks), each chunk one kernel launch and one
part file per table.

Before the first chunk the run writes the study (as given and resolved), the design table and
a manifest. Every part file is written atomically and the instances part last, so a chunk
whose instances part exists is complete: an interrupted run keeps every chunk that finished,
and running again into the same directory does only the missing ones. Memory per chunk is
``chunk_size`` times :func:`vict_mc.engine.batch.memory_per_instance` (for the Table 2 model
about 0.3 MB over ``studies/quickstart.toml``'s run and 0.5 MB over ``studies/mc_random_track.toml``'s;
more with full-rate histories; ``vict-mc validate`` prints it).
"""

from __future__ import annotations

import itertools
import json
import os
import sys
import threading
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from ..design.budget import DEFAULT_CHUNK
from ..design.study import Study, StudyError, StudySource
from ..engine import runtime
from ..engine.batch import memory_per_instance, run_models
from ..errors import RunError
from ..faults import kill_point
from ..model.assembly import Model
from . import distributed, processes, results, rundir
from .chunks import (
    Built,
    build,
    build_batch_at,
    build_chunk,
    check,
    chunk_ranges,
    compute_chunk,
    metadata,
    prepare,
    write_chunk,
)
from .timing import Timing

OUTPUTS = rundir.OUTPUTS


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
        quiet: bool = False, restart: bool = False, dask: str | distributed.Options | None = None,
        build_workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Run (or resume) a study into ``out``; returns the instances table.

    With ``dask`` (a scheduler address or ``local:N``, or :class:`vict_mc.running.distributed.Options`)
    the chunks run on the workers of a Dask cluster that run this code and come back here to be
    written (:mod:`vict_mc.running.distributed`); the client connects before the folder is touched, so
    a cluster it cannot use leaves nothing written. Without it, the chunks run in this process,
    with ``build_workers`` processes (default :func:`default_build_workers`; 0: none, each
    chunk is built here before its kernel) building the next chunks while the kernel runs.

    The folder is locked while the run writes into it; a run killed at any moment resumes
    (:mod:`vict_mc.running.rundir`). A study too large for this machine, an unwritable folder or a full
    disk raise :class:`StudyError` or :class:`RunError` with one line that says what to do."""
    if chunk_size is not None and chunk_size < 1:
        raise StudyError(study.path, "chunk_size", f"expected >= 1, got {chunk_size}")
    if build_workers is not None and build_workers < 0:
        raise ValueError(f"build_workers: expected >= 0, got {build_workers}")
    workers = 0 if dask else default_build_workers() if build_workers is None else build_workers
    problem = study.budget_problem(chunk_size, workers)
    if problem:
        raise StudyError(study.path, problem.key, problem.message)
    check(study)
    out = Path(out)
    rundir.check_writable(out)
    with distributed.connected(dask, quiet) as cluster, rundir.writing(out):
        chunk = prepare(out, study, chunk_size or study.chunk_size or DEFAULT_CHUNK, restart)
        ranges = chunk_ranges(study.n_instances, chunk)
        done = rundir.finished(out, ranges)
        todo = {c: idx for c, idx in enumerate(ranges) if c not in done}
        bar = tqdm(total=study.n_instances, unit="inst", disable=quiet or not sys.stderr.isatty())
        bar.update(sum(len(ranges[c]) for c in done))
        timing = Timing()
        try:
            if cluster is not None:
                timing.threads = (threads or 1) * max(1, len(cluster.workers()))
                distributed.run_chunks(cluster, study, out, todo, threads=threads, bar=bar, n_chunks=len(ranges),
                                       timing=timing)  # fmt: skip
            else:
                _run_here(study, out, todo, threads, workers, quiet, bar, timing)
        except OSError as exc:  # a full disk, a folder gone read-only: the finished chunks stay
            finished = len(rundir.finished(out, ranges))
            where = f" {exc.filename}" if exc.filename else ""
            raise RunError(f"{out}: cannot write{where}: {exc.strerror or exc}; {finished} of {len(ranges)} "
                           "chunks are finished and kept; fix that and run again to resume") from None  # fmt: skip
        finally:
            bar.close()
        _record_timing(out, timing, quiet)
        kill_point("end")
    return results.read_dataset(out / "instances.parquet")


def _record_timing(out: Path, timing: Timing, quiet: bool) -> None:
    """``run.json``'s ``timing`` (this session's: a resumed run's is that of the part it ran),
    and the line that says the kernel's share of the wall time."""
    info = rundir.manifest(out) or {}
    rundir.write_text(out / rundir.MANIFEST, json.dumps(info | {"timing": timing.record()}, indent=1))
    if not quiet:
        print(timing.line(), file=sys.stderr)


def _run_here(study: Study, out: Path, todo: dict[int, range], threads: int | None, workers: int, quiet: bool,
              bar, timing: Timing | None = None) -> None:  # fmt: skip
    """The chunks ``todo`` in this process, built ahead in ``workers`` processes (0: each chunk
    here, before its kernel); ``timing`` collects the seconds of each part."""
    waits, meta, timing = BuildWaits(), None, timing or Timing()
    for c, idx, built, build_s in waits.timed(_prefetched_builds(study, todo, workers)):
        if meta is None:  # Taichi starts after the build processes, which import for a second
            threads = runtime.init(threads)
            meta = metadata(study, threads)
            timing.threads = threads + workers
        timing.add("build_s", build_s)
        tables = compute_chunk(study, idx, threads, built)
        for part, seconds in tables.seconds.items():
            timing.add(part, seconds)
        kill_point(f"chunk:{c}")
        with timing.timed("write_s"):
            write_chunk(tables, out, c, meta)
        bar.update(len(idx))
    hint = waits.hint(workers, runtime.default_threads())
    if hint and not quiet:
        print(hint, file=sys.stderr)


def _build_remote(source: StudySource, idx: range) -> tuple[list[Built], float]:
    """:func:`build_chunk` in a build process, from the study's source (see StudySource), and
    its seconds."""
    return _timed_build(source.load(), idx)


def _timed_build(study: Study, idx: range) -> tuple[list[Built], float]:
    t0 = time.perf_counter()
    built = build_chunk(study, idx)
    return built, time.perf_counter() - t0


def _exit_with(parent: int) -> None:
    """In a build process: exit once the run's process is gone (a SIGKILL gives it no chance to
    stop its pool), instead of lingering with a few hundred MB."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="vict-mc-parent-watch").start()


def _started_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` build processes, every one of them started now, with Ctrl-C held
    off (:func:`vict_mc.running.processes.sigint_held`): an interrupt reaches this process alone,
    which stops the run cleanly (the processes finish their chunk and exit, with no traceback
    of theirs).

    A pool starts a process at a submit that finds none idle, up to ``workers`` (and none
    after: one that dies breaks the pool), so ``workers`` submits in a row start them all.
    Ctrl-C used to be ignored (SIG_IGN) around every submit instead, which lost one that came
    as the next chunk was queued, in a window of 10-30 ms right after each part file is written
    (a test that pressed it as the first part appeared saw the run end with status 0 in two of
    five tries on a loaded machine)."""
    context = processes.spawn_context()
    with processes.sigint_held():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_exit_with,
                                   initargs=(os.getpid(),))  # fmt: skip
        for _ in range(workers):
            pool.submit(int)  # a task of nothing: its submit starts a process
    return pool


def _prefetched_builds(study: Study, todo: dict[int, range], workers: int = 1):
    """(c, idx, built, build_s) for the chunks to do, in order (build_s: the build's seconds);
    chunks c + 1 .. c + workers are built in
    ``workers`` other processes while the caller runs chunk c's kernel. Building takes about
    half of a Monte-Carlo run's CPU time; overlapped with the kernel, the run's wall time is
    about the sum of the two's CPU time over the cores. The first chunk is built here, while
    those processes start (a second or so of imports) and build the next ones.

    Taichi holds the GIL for the whole of a launch, so the pool's threads send a request (and
    take in a result) only between launches: keep what goes to these processes small (the
    tables are made here, not there: reports/performance_log.md, 36b)."""
    items = list(todo.items())
    if len(items) < 2 or workers < 1:
        for c, idx in items:
            yield c, idx, *_timed_build(study, idx)
        return
    workers = min(workers, len(items) - 1)
    source = StudySource.of(study)
    pool = _started_pool(workers)
    try:
        pending = deque(pool.submit(_build_remote, source, idx) for _, idx in items[1 : 1 + workers])
        c, idx = items[0]
        yield c, idx, *_timed_build(study, idx)
        for k in range(1, len(items)):
            built, build_s = pending.popleft().result()
            if k + workers < len(items):
                pending.append(pool.submit(_build_remote, source, items[k + workers][1]))
            yield items[k][0], items[k][1], built, build_s
    finally:  # interrupted or failed: drop the queued chunks instead of waiting for them
        pool.shutdown(wait=True, cancel_futures=True)


class BuildPool:
    """Build processes that share out the building of one batch of instances at points u
    (:func:`build_batch_at`) with the calling process, for batches that must be built before their
    launch (a reliability level's chain steps). A context manager; ``workers`` = 0 builds
    everything here."""

    def __init__(self, study: Study, workers: int):
        self.study, self.workers, self.pool = study, workers, None
        self.source = StudySource.of(study)

    def __enter__(self) -> BuildPool:
        if self.workers > 0:
            self.pool = _started_pool(self.workers)
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def build(self, u: np.ndarray, point: int) -> list[Built]:
        """The instances at the rows of ``u``, numbered by row; shares of the rows are built in
        the processes while this one builds the first."""
        shares = np.array_split(np.arange(len(u)), 1 + (self.workers if self.pool is not None else 0))
        futures = [self.pool.submit(_build_at_remote, self.source, int(rows[0]), u[rows], point)
                   for rows in shares[1:] if len(rows)]  # fmt: skip
        here = build_batch_at(self.study, 0, u[shares[0]], point)
        return here + [b for f in futures for b in f.result()]


def _build_at_remote(source: StudySource, first: int, u: np.ndarray, point: int) -> list[Built]:
    return build_batch_at(source.load(), first, u, point)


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


def estimate(study: Study, first: Model) -> dict:
    """What a run would take here: instance-steps, memory per chunk, and a time estimate from
    a short timed batch of the first instance (compile excluded) and timed builds of a few.

    The build processes share the cores with the kernel's threads, so the run takes about the
    kernel's time plus the build's core time spread over the cores, or the build's time in its
    processes where they are too few to keep up (see :func:`default_build_workers`). It is
    rough: for ``studies/mc_random_track.toml`` at 1024 instances, chunks of 16, it said
    14-15 s on a 2-core machine, and the run took 16-17 s."""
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

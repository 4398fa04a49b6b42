"""Chunks on a Dask cluster: ``vict-mc run STUDY --dask ADDRESS`` (or ``--dask local:N``).

A chunk is a pure function of (study, chunk index): each task gets the study file's text and
path, rebuilds the :class:`~vict_mc.design.study.Study` (once per worker process), runs
:func:`vict_mc.running.chunks.compute_chunk` and **returns** the chunk's tables to the client, which
writes the part files atomically into ``--out`` exactly as a local run does
(:func:`vict_mc.running.chunks.write_chunk`). So the workers need no shared file system, only the same
Python environment (a study that reads a measured profile from a CSV file also needs that file
at the same absolute path on the workers). Resuming works as locally: chunks whose part files
exist are not submitted.

Only workers that run the client's code compute. On connecting, the client registers a worker
plugin (:func:`_gate`) that gives each worker whose :func:`vict_mc.running.provenance.fingerprint` is
the client's one unit of the Dask resource :attr:`Cluster.resource`, and every task asks for
that resource: a worker from another environment or a changed source tree, including one that
joins later, is never sent a task. The client names each such worker and what differs on one
line, and the run goes on on the others, with the same numbers; a cluster whose workers all run
other code is refused before anything is written.

The client connects and checks the workers before the run folder is made, so an unreachable
scheduler is a one-line error within :data:`CONNECT_TIMEOUT_S` that leaves nothing behind. A
scheduler lost mid-run is one line too (how many chunks are kept, how to resume). Dask's own
log messages and tracebacks stay off the terminal unless ``verbose`` (``--verbose``).

Taichi is not thread-safe and a Dask worker runs tasks on a thread pool, so every chunk of a
worker process runs on one dedicated thread of that process, where Taichi is initialised
lazily by the first chunk (:func:`vict_mc.engine.runtime.init`). Run workers with one thread
each (``--nthreads 1``) and as many worker processes as cores; ``--threads T`` gives each chunk
T Taichi threads instead (then run cores / T worker processes).

A worker that dies mid-chunk (killed, out of memory, node lost) has its chunk re-run on
another worker by the scheduler (up to ``distributed.scheduler.allowed-failures`` times); a
chunk that raises is retried :data:`RETRIES` times. Either way the client writes each chunk
once, so the table holds each instance exactly once.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import itertools
import logging
import os
import sys
import threading
import time
import urllib.request
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import CancelledError, ThreadPoolExecutor
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..design.study import Study, StudySource
from ..engine import runtime
from ..errors import RunError
from . import chunks, processes, provenance
from .timing import Timing

if TYPE_CHECKING:
    from distributed import Client, WorkerPlugin

RETRIES = 2
"""Re-runs of a chunk whose task raised (a lost worker is handled by the scheduler)."""
CONNECT_TIMEOUT_S = 10.0
"""How long the client tries to reach a scheduler before the run fails (nothing written)."""
LOST_GRACE_S = 5.0
"""Seconds a failed task's client may take to notice that its scheduler is gone."""
LOCAL_DASHBOARD = "127.0.0.1:8787"
"""Where a ``local:N`` cluster serves its dashboard (another port if that one is taken)."""
DASHBOARD_PROBE_S = 30.0
"""How long the dashboard's first page may take to answer before it is reported as not serving
[s] (its first page renders slowly on a loaded machine: 5 s was not always enough)."""
STALL_ENV = "VICT_MC_DASK_TEST_STALL"
"""Test hook, ``CHUNK:MARKER:SECONDS``: the first task of chunk CHUNK writes its process id to
the file MARKER and sleeps SECONDS before computing (so a test can kill its worker)."""
_DASK_LOGGERS = ("distributed", "tornado", "bokeh", "asyncio")


@dataclass(frozen=True)
class Options:
    """How to reach a Dask cluster: ``address`` (a scheduler address, a scheduler file ending in
    ``.json``, or ``local:N``), whether a dashboard is wanted (``local:N`` starts one, on the
    loopback interface) and whether Dask's log messages and tracebacks are shown."""

    address: str
    dashboard: bool = True
    verbose: bool = False

    @classmethod
    def of(cls, dask: str | Options) -> Options:
        return dask if isinstance(dask, Options) else cls(dask)


def local_workers(address: str) -> int | None:
    """N for ``local:N`` (``local``: one worker per usable core), None for a scheduler address."""
    if address != "local" and not address.startswith("local:"):
        return None
    n = address.partition(":")[2]
    if not n:
        return runtime.default_threads()
    if not n.isdigit() or int(n) < 1:
        raise RunError(f"--dask {address}: expected local:N with N >= 1 workers")
    return int(n)


def connected(dask: str | Options | None, quiet: bool = False) -> AbstractContextManager[Cluster | None]:
    """:func:`connect` for ``dask``, or without it a context that gives None (a run here)."""
    return connect(dask, quiet) if dask else contextlib.nullcontext()


@contextlib.contextmanager
def connect(dask: str | Options, quiet: bool = False) -> Iterator[Cluster]:
    """The :class:`Cluster` at ``dask``, connected and with its workers checked
    (:meth:`Cluster.admit`); ``local:N`` starts a LocalCluster of N spawned worker processes
    with one thread each, bound to 127.0.0.1, for the block's duration. Prints the scheduler
    (and a dashboard that serves) unless ``quiet``; a scheduler it cannot reach, or whose
    workers all run other code, is a one-line :class:`RunError`."""
    import dask as dask_config
    import distributed  # noqa: F401  (before _dask_logs: importing it makes Dask's loggers)

    options = Options.of(dask)
    # spawn, never fork: a child forked after ti.init hangs (TAICHI_NOTES.md); also for the
    # workers a nanny restarts later, so the setting holds for the cluster's whole life.
    spawn = {"distributed.worker.multiprocessing-method": "spawn"}
    with _dask_logs(options.verbose) as logs, dask_config.config.set(spawn), _client(options) as client:
        cluster = Cluster(client, options.address)
        try:
            cluster.admit()
            if not quiet:
                cluster.describe(options.dashboard)
            yield cluster
        finally:  # a client that lost its scheduler goes on logging its reconnection after it is closed
            logs.keep_off = cluster.gone


@contextlib.contextmanager
def _client(options: Options) -> Iterator[Client]:
    from distributed import Client, LocalCluster

    address, n = options.address, local_workers(options.address)
    if n is not None:
        processes.start_resource_tracker()  # quiet, before the nannies make their queues
        with warnings.catch_warnings(), processes.sigint_held():  # Ctrl-C is the client's alone
            if not options.verbose:  # "port 8787 is already in use": another one is taken, and printed
                warnings.simplefilter("ignore")
            local = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                 dashboard_address=LOCAL_DASHBOARD if options.dashboard else None,
                                 silence_logs=logging.WARNING if options.verbose else logging.CRITICAL)  # fmt: skip
        with local, Client(local) as client:
            yield client
        return
    scheduler_file = address.endswith(".json")
    if scheduler_file and not Path(address).is_file():  # Dask would wait for it to appear
        raise RunError(f"--dask {address}: no such scheduler file (`dask scheduler --scheduler-file` "
                              "writes it)")  # fmt: skip
    try:
        client = (Client(scheduler_file=address, timeout=CONNECT_TIMEOUT_S) if scheduler_file
                  else Client(address, timeout=CONNECT_TIMEOUT_S))  # fmt: skip
    except (OSError, ValueError, TypeError) as exc:
        raise RunError(f"--dask {address}: cannot reach the Dask scheduler ({_first_line(exc)}); check "
                              "the address and that the scheduler is running") from None  # fmt: skip
    with client:
        yield client


@dataclass
class _Logs:
    keep_off: bool = False
    """Leave Dask's loggers off after the block (set where the scheduler was lost)."""


@contextlib.contextmanager
def _dask_logs(verbose: bool) -> Iterator[_Logs]:
    """Dask's (and its web and event-loop libraries') loggers in this process, off for the
    block unless ``verbose`` (and after it, if the block sets ``keep_off``): a lost scheduler is
    one line of ours, not pages of theirs."""
    logs = _Logs()
    if verbose:
        yield logs
        return
    names = {n for n in logging.root.manager.loggerDict if n.split(".")[0] in _DASK_LOGGERS} | set(_DASK_LOGGERS)
    loggers = [logging.getLogger(n) for n in sorted(names)]
    before = [lg.disabled for lg in loggers]
    for lg in loggers:
        lg.disabled = True
    try:
        yield logs
    finally:
        if not logs.keep_off:
            for lg, was in zip(loggers, before, strict=True):
                lg.disabled = was


class Cluster:
    """A connected Dask client whose tasks go only to the workers that run this process's code
    (those holding :attr:`resource`, see :meth:`admit`)."""

    def __init__(self, client: Client, address: str):
        self.client, self.address = client, address
        self.resource = f"vict-mc-code-{provenance.code_sha256()[:16]}"
        """The Dask resource of the workers that run this code (one unit each: one chunk at a time)."""
        self.refused: dict[str, str] = {}
        """The workers left out so far, with why."""
        self.gone = False
        """Whether the client lost its scheduler (see :meth:`failure`)."""
        self._lock = threading.Lock()

    def admit(self) -> None:
        """Register the code gate (:func:`_gate`) on the cluster's workers, present and future,
        and name each worker it leaves out on one line; a :class:`RunError` if there are workers
        and it leaves out every one (with none yet, tasks wait for workers to connect)."""
        topic = f"{self.resource}-refused"
        plugin, probe = _gate(provenance.fingerprint(), self.resource, topic)
        self.client.subscribe_topic(topic, lambda event: self.refuse(event[1]["worker"], event[1]["reason"]))
        self.client.register_plugin(plugin, name=self.resource)
        answers = {w: r for w, r in self.client.run(probe, on_error="return").items()
                   if not isinstance(r, BaseException)}  # fmt: skip # a worker that left meanwhile
        for worker, reason in sorted(answers.items()):
            if reason is not None:
                self.refuse(worker, reason)
        if answers and all(r is not None for r in answers.values()):
            raise RunError(f"--dask {self.address}: no worker there runs this vict-mc's code ({len(answers)} "
                                  "left out, each named above); start workers in this Python environment")  # fmt: skip

    def refuse(self, worker: str, reason: str) -> None:
        """Note (once, on one line) that ``worker`` gets no task, and why."""
        with self._lock:
            if worker in self.refused:
                return
            self.refused[worker] = reason
        print(f"vict-mc: Dask worker {worker} left out, no chunk goes to it: it runs other code ({reason})",
              file=sys.stderr)  # fmt: skip

    def submit(self, fn, *args, key: str | None = None):
        """``fn(*args)`` as a task for a worker that runs this code (retried :data:`RETRIES` times)."""
        return self.client.submit(fn, *args, key=key, pure=False, retries=RETRIES, resources={self.resource: 1})

    def workers(self) -> list[str]:
        """The workers that run this code now."""
        try:
            info = self.client.scheduler_info(n_workers=-1)
        except TypeError:  # pragma: no cover - distributed before 2025 lists every worker anyway
            info = self.client.scheduler_info()
        return sorted(a for a, w in info["workers"].items() if self.resource in (w.get("resources") or {}))

    def failure(self, exc: BaseException, what: str, kept: str) -> RunError:
        """The one-line error for a task that did not come back: the scheduler lost, or ``what``
        (the task's failure, with Dask's reason); ``kept`` says what stays in the run folder."""
        if self.lost(exc):
            self.gone = True
            return RunError(f"lost the connection to the Dask scheduler {self.address}; {kept}; run the same "
                                   "command again to resume (or without --dask, to finish here)")  # fmt: skip
        return RunError(f"{what} on the Dask cluster ({type(exc).__name__}: {_first_line(exc)}); {kept}; "
                               "run again to resume")  # fmt: skip

    def lost(self, exc: BaseException) -> bool:
        """Whether ``exc`` means that the client lost its scheduler: its futures cancelled, or a
        closed connection (Dask's CommClosedError is an OSError) to the scheduler's address, or
        one after which the client stops running within a few seconds (it notices late)."""
        if isinstance(exc, CancelledError) and getattr(exc, "reason", "") == "scheduler-connection-lost":
            return True
        if not isinstance(exc, CancelledError | OSError):
            return False
        scheduler = getattr(self.client.scheduler, "address", "") or self.address
        if isinstance(exc, OSError) and scheduler and f"remote={scheduler}" in str(exc):
            return True
        deadline = time.monotonic() + LOST_GRACE_S
        while self.client.status == "running" and time.monotonic() < deadline:
            time.sleep(0.1)
        return self.client.status != "running"

    def describe(self, dashboard: bool) -> None:
        """Print the scheduler, its workers and, if one serves, the dashboard's address."""
        nthreads = self.client.nthreads()
        line = f"dask: scheduler {self.client.scheduler.address}, {len(nthreads)} workers"
        if self.refused:
            line += f" ({len(self.refused)} left out)"
        if not nthreads:
            line += " (tasks wait until workers connect)"
        link = _dashboard(self.client) if dashboard else None
        if link:
            line += f", dashboard {link}"
        print(line, file=sys.stderr)
        if any(n > 1 for n in nthreads.values()):
            print("dask: workers with several threads run one chunk at a time each (Taichi is not thread-safe); "
                  "start them with --nthreads 1 --nworkers <cores>", file=sys.stderr)  # fmt: skip


def _gate(expected: dict[str, str], resource: str, topic: str) -> tuple[WorkerPlugin, Callable[[], str | None]]:
    """The worker plugin that gives a worker one unit of ``resource`` if its code's fingerprint
    is ``expected`` (else it logs why under the event topic ``topic``), and the probe that says
    why a worker is left out (None: it is not).

    Both are made in here, so that Dask ships them by value (cloudpickle): they load on a worker
    of any vict-mc, or none, where a class of this module would not unpickle on a worker without
    it and would stop that worker's registration with the scheduler."""
    from distributed import WorkerPlugin

    def probe() -> str | None:
        try:
            from vict_mc.running import provenance

            return provenance.refusal(expected)
        except Exception as exc:  # no vict-mc there, or one from before this check
            return f"cannot check its vict-mc code: {type(exc).__name__}: {exc}"

    class CodeGate(WorkerPlugin):
        async def setup(self, worker) -> None:
            reason = probe()
            if reason is None:
                await worker.set_resources(**{resource: 1})
            else:
                worker.log_event(topic, {"worker": worker.address, "reason": reason})

    return CodeGate(), probe


def _dashboard(client: Client) -> str | None:
    """The dashboard's address where one really serves: the scheduler has bokeh and the page
    answers. A scheduler without bokeh, or started with ``--no-dashboard``, still lists the
    HTTP service, with a page that asks for bokeh or with none."""
    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None

    def has_bokeh() -> bool:  # made in here: shipped by value, as the scheduler may have no vict-mc
        import importlib.util

        return importlib.util.find_spec("bokeh") is not None

    try:
        if not client.run_on_scheduler(has_bokeh):
            return None
        no_proxy = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        with no_proxy.open(client.dashboard_link, timeout=DASHBOARD_PROBE_S) as page:
            return client.dashboard_link if page.status == 200 else None
    except Exception:  # an unreachable page or a scheduler that runs no code of ours: no dashboard line
        return None


def run_chunks(cluster: Cluster, study: Study, out: Path, todo: dict[int, range], *, threads: int | None,
               bar, n_chunks: int, timing: Timing | None = None) -> None:  # fmt: skip
    """Run the chunks ``todo`` ({chunk index: instances}) of the run's ``n_chunks`` on ``cluster`` and
    write each one's part files into ``out`` as it completes (``bar`` counts instances; ``timing``
    adds the workers' seconds and the writing's). A chunk that fails, or the scheduler lost, is
    a one-line :class:`RunError`; the written chunks stay."""
    timing = timing or Timing()
    if not todo:
        return
    from dask.base import tokenize
    from distributed import as_completed

    threads = threads or 1
    source = StudySource.of(study)
    futures = {}
    for c, idx in todo.items():
        key = f"vict-mc-chunk-{c:05d}-{tokenize(source.sha256, source.path, idx, threads, provenance.code_sha256())}"
        futures[cluster.submit(chunk_task, source, c, idx, threads, key=key)] = c
    pending = set(futures)
    try:
        for future in as_completed(futures):
            c = futures[future]
            try:
                tables, meta = future.result()
            except Exception as exc:
                kept = f"{n_chunks - len(pending)} of {n_chunks} chunks are finished and kept"
                raise cluster.failure(exc, f"chunk {c} failed", kept) from exc
            _check(meta, study, c)
            for part, seconds in tables.seconds.items():
                timing.add(part, seconds)
            with timing.timed("write_s"):
                chunks.write_chunk(tables, out, c, meta)
            pending.discard(future)
            future.release()
            bar.update(len(todo[c]))
    finally:
        if pending and cluster.client.status == "running":  # interrupted or failed: the cluster may outlive us
            with contextlib.suppress(Exception):
                cluster.client.cancel(list(pending))


def _check(meta: dict, study: Study, c: int) -> None:
    """A returned chunk was made by this code (the gate's promise) from this study."""
    if meta.get("code_sha256") != provenance.code_sha256():  # pragma: no cover - the gate let a worker through
        raise RunError(f"chunk {c} came back from a Dask worker that runs other code "
                              f"({meta.get('code_sha256')}); nothing of it was written")  # fmt: skip
    if meta["study_sha256"] != study.sha256:  # pragma: no cover - a task got another study
        raise RunError("a Dask worker returned a chunk of another study")


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


# ---- worker side -------------------------------------------------------------------------

_LOCK = threading.Lock()
_TAICHI: list[ThreadPoolExecutor] = []
_MMAP_THRESHOLD = 32 * 2**20  # glibc's own upper bound for its dynamic mmap threshold (64-bit)


def chunk_task(source: StudySource, c: int, idx: range, threads: int) -> tuple[chunks.ChunkTables, dict]:
    """The Dask task: chunk ``c`` (instances ``idx``) of the study, its tables and the part
    files' metadata. It runs on this process's one Taichi thread, whatever Dask thread calls."""
    return _taichi_thread().submit(_compute, source, c, idx, threads).result()


def points_task(source: StudySource, point: int, first: int, u: np.ndarray, threads: int) -> chunks.ChunkTables:
    """The Dask task of a reliability batch's share: the instances of grid point ``point`` at
    the rows of ``u``, numbered from ``first`` (see :class:`PointBatches`)."""
    return _taichi_thread().submit(_compute_points, source, point, first, u, threads).result()


def _taichi_thread() -> ThreadPoolExecutor:
    with _LOCK:
        if not _TAICHI:
            _restore_malloc_thresholds()
            _TAICHI.append(ThreadPoolExecutor(1, thread_name_prefix="vict-mc-taichi"))
    return _TAICHI[0]


def _compute_points(source: StudySource, point: int, first: int, u: np.ndarray, threads: int) -> chunks.ChunkTables:
    study = source.load()
    threads = runtime.init(threads)
    t0 = time.perf_counter()
    built = chunks.build_batch_at(study, first, u, point)
    build_s = time.perf_counter() - t0
    tables = chunks.compute_chunk(study, range(first, first + len(u)), threads, built)
    return dataclasses.replace(tables, seconds=tables.seconds | {"build_s": build_s})


class PointBatches:
    """Reliability batches on a Dask cluster: each batch of points is split into one share per
    worker that runs this code, computed there and returned in order (the same tables as in
    this process, as each instance's numbers do not depend on what else its launch holds)."""

    def __init__(self, cluster: Cluster, study: Study, threads: int | None):
        self.cluster, self.source, self.threads = cluster, StudySource.of(study), threads or 1

    def __call__(self, point: int, u: np.ndarray) -> chunks.ChunkTables:
        try:
            workers = max(1, len(self.cluster.workers()))
            bounds = np.linspace(0, len(u), min(workers, len(u)) + 1).astype(int)
            futures = [self.cluster.submit(points_task, self.source, point, int(a), u[a:b], self.threads)
                       for a, b in itertools.pairwise(bounds)]  # fmt: skip
            parts = self.cluster.client.gather(futures)
        except Exception as exc:
            raise self.cluster.failure(exc, "a reliability batch failed", "finished batches are kept") from exc
        sup = [p.supports for p in parts if p.supports is not None]
        seconds = {k: sum(p.seconds.get(k, 0.0) for p in parts) for k in {k for p in parts for k in p.seconds}}
        return chunks.ChunkTables(pd.concat([p.instances for p in parts], ignore_index=True),
                                  pd.concat(sup, ignore_index=True) if sup else None, None, seconds)  # fmt: skip


def _compute(source: StudySource, c: int, idx: range, threads: int) -> tuple[chunks.ChunkTables, dict]:
    _stall_for_tests(c)
    study = source.load()
    threads = runtime.init(threads)  # lazily, on this thread; a no-op after the first chunk
    return chunks.compute_chunk(study, idx, threads), chunks.metadata(study, threads)


def _restore_malloc_thresholds() -> None:
    """Undo what ``MALLOC_TRIM_THRESHOLD_`` does to NumPy in this process.

    Dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_=65536``
    (``distributed.nanny.pre-spawn-environ``), which also freezes glibc's mmap threshold at
    128 KiB: every array above that is mmap'ed and page-faulted afresh, which slows building
    instances (assembly, statics) in such a worker (reports/performance_log.md); large thresholds
    restore the plain-process speed."""
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, _MMAP_THRESHOLD)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 2 * _MMAP_THRESHOLD)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass


def _stall_for_tests(c: int) -> None:
    spec = os.environ.get(STALL_ENV)
    if not spec:
        return
    chunk, rest = spec.split(":", 1)
    marker, seconds = rest.rsplit(":", 1)
    if int(chunk) != c:
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:  # a re-run after the stalled worker was killed
        return
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    time.sleep(float(seconds))

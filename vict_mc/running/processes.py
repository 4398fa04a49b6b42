"""The processes a run starts beside itself: its build processes (:mod:`vict_mc.running.runner`)
and a ``--dask local:N`` cluster's (:mod:`vict_mc.running.distributed`).

They are spawned, never forked: the run's process runs Taichi's threads, and a child forked
from it can hang. Spawned processes share their queues' locks by name, so multiprocessing
creates them as named POSIX semaphores and registers each with its resource tracker, a process
it starts once that unlinks whatever is still registered when every process holding its pipe
has gone. A build pool holds five (its task queue's two locks and bounded semaphore, its result
queue's two locks); a ``local:2`` cluster twelve (two queues of three in each of its two
nannies). A run that ends, or stops on an error or Ctrl-C, releases them itself. A run that is
SIGKILLed cannot: the tracker, outliving it by the second or so its children take to exit,
then unlinks them, as it should, and prints "There appear to be 5 leaked semaphore objects to
clean up at shutdown" onto the terminal the run was started from, after the shell's prompt.
So :func:`start_resource_tracker` starts the tracker with its warnings off (its cleanup
stays), before any of those semaphores exists.

Ctrl-C typed into the terminal reaches the terminal's whole process group: the run's process
and every process it started. Only the run's should take it (it stops the run cleanly, and
stops its build processes or cluster with it); the others would print their own tracebacks.
So they are started with SIGINT blocked (:func:`sigint_held`): a spawned child keeps the mask
of the thread that started it, and so does a thread, so a local cluster's nannies, started in
that window, start their workers (also those they restart later) with it blocked too. Blocked,
not ignored: a Ctrl-C typed in the window is delivered when it closes instead of being lost.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from collections.abc import Iterator
from multiprocessing import resource_tracker
from multiprocessing.context import SpawnContext

QUIET_TRACKER = "ignore::UserWarning:multiprocessing.resource_tracker"
"""The warnings filter the resource tracker is started with (``PYTHONWARNINGS``): it keeps
every other filter the user set, and affects the tracker's own warnings only."""


def spawn_context() -> SpawnContext:
    """The start method of the run's processes, the resource tracker started first
    (:func:`start_resource_tracker`)."""
    start_resource_tracker()
    return multiprocessing.get_context("spawn")


def start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker, quiet (see the module docstring), unless it
    runs already (a tracker this process started before, through other code, is kept as it is)."""
    if os.name != "posix":  # no named semaphores, no tracker
        return
    before = os.environ.get("PYTHONWARNINGS")
    os.environ["PYTHONWARNINGS"] = f"{before},{QUIET_TRACKER}" if before else QUIET_TRACKER
    try:  # the tracker reads its filters from its environment when it starts, and only then
        resource_tracker.ensure_running()
    finally:
        if before is None:
            del os.environ["PYTHONWARNINGS"]
        else:
            os.environ["PYTHONWARNINGS"] = before


@contextlib.contextmanager
def sigint_held() -> Iterator[None]:
    """SIGINT blocked in this thread for the block: the processes and threads it starts inherit
    that and never take Ctrl-C; one that comes meanwhile is delivered to this process when the
    block ends (or to another of its threads at once), never lost. Start the resource tracker
    first (:func:`start_resource_tracker`): starting it unblocks SIGINT in the thread that does."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)

"""Taichi initialisation: once per process, with the flags this project depends on.

See ``shared/TAICHI_NOTES.md`` (measured on Taichi 1.7.4, CPU):

* ``cache_loop_invariant_global_vars=False``: the default silently miscompiles a serial loop
  that writes an ndarray and then reads it back (taichi#8576, #8578).
* ``make_cpu_multithreading_loop=False``: the default hands a batch of < 512 instances per
  thread to one thread.
* the offline cache ignores some init flags, so its folder name hashes all of them (and the
  kernels' linked bitcode, vecops.bc).
* Taichi is not thread-safe: init, first launch and later launches stay on one thread.
* Taichi prints a banner on import and a line on init whatever the log level, and logs at info
  level from its import on (in a Jupyter kernel, a line about the wrapped stdout): all three
  are kept out of a run's and a notebook's output (the versions are in each run's provenance).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import threading
from pathlib import Path

_STATE: dict = {}


def _cache_dir(flags: dict, bitcode: bytes | None = None) -> str:
    """The offline-cache folder for these init flags and linked bitcode (default: vecops.bc)."""
    import taichi as ti

    # the kernels link vecops.bc: Taichi's cache would not notice a change in it
    if bitcode is None:
        bitcode = Path(__file__).with_name("vecops.bc").read_bytes()
    key = repr((ti.__version__, sorted(flags.items()), hashlib.sha256(bitcode).hexdigest()))
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    root = Path(os.environ.get("VICT_MC_CACHE", Path.home() / ".cache" / "vict-mc"))
    return str(root / f"taichi-{digest}")


def default_threads() -> int:
    """Cores this process may use (affinity-aware, unlike Taichi's default)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def init(threads: int | None = None) -> int:
    """Initialise Taichi on the CPU (f64) with ``threads`` threads; re-init only if it changes.

    Returns the thread count in use.
    """
    threads = threads or default_threads()
    if _STATE.get("threads") == threads and _STATE.get("thread") == threading.get_ident():
        return threads
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # Taichi's banner on import (ours: provenance)
    os.environ.setdefault("TI_LOG_LEVEL", "warn")  # from the import on (a Jupyter kernel gets an info line there)
    import taichi as ti

    flags = dict(
        cpu_max_num_threads=threads,
        make_cpu_multithreading_loop=False,
        cache_loop_invariant_global_vars=False,
        default_fp="f64",
        fast_math=True,
    )
    if _STATE:
        ti.reset()
    with contextlib.redirect_stdout(io.StringIO()):  # its "[Taichi] Starting on arch=x64", printed whatever the level
        ti.init(
            arch=ti.cpu,
            **{k: (ti.f64 if k == "default_fp" else v) for k, v in flags.items()},
            offline_cache=True,
            offline_cache_file_path=_cache_dir(flags),
        )
    _STATE.update(threads=threads, thread=threading.get_ident(), flags=flags)
    return threads


def config() -> dict:
    """The Taichi flags in force (for provenance in output metadata)."""
    import taichi as ti

    return {
        "taichi_version": ti.__version__,
        **_STATE.get("flags", {}),
        "threads": _STATE.get("threads"),
    }

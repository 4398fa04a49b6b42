"""What a study will need, before anything is built: memory and time, from its sizes alone.

The estimate takes microseconds (no assembly, no Taichi), so :func:`vict_mc.design.study.parse_study`
makes it from the first grid point before it expands the sweep (whose size is capped first,
:data:`MAX_POINTS`), then from every grid point's case as it checks them, and the runner again
with the run's chunk size and build processes. A study that cannot fit this machine's memory,
or one instance of more than :data:`MAX_STEPS` time steps, is refused
(:class:`vict_mc.design.study.StudyError` naming the key that makes it so); one whose estimated time
exceeds ``[study] max_hours`` (default :data:`DEFAULT_MAX_HOURS`) is refused until that key
is raised on purpose.

The sizes of one instance follow from the case: N sleepers over the rail it needs, K modes,
n_dof = K + 2 N + 10, and T steps over the run (at ``solver.dt``, or at ``dt_max``, a lower
bound of T when dt is automatic). The cost constants are rough on purpose (a factor of a few);
``vict-mc validate`` prints a timed estimate.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

from ..engine.layout import SLEEPER_LEN, hist_channels
from ..model.assembly import geometry
from ..model.params import PLAUSIBLE, Case

DEFAULT_CHUNK = 64
"""Instances per chunk (one kernel launch, one part file) unless the study or run says."""
DEFAULT_MAX_HOURS = 24.0
"""A run estimated to take longer is refused unless ``[study] max_hours`` allows it [h]."""
MAX_POINTS = 10_000
"""Most grid points a ``[sweep]`` may have: a full-factorial grid of four inputs at ten values
each. Each point's case is built and checked when the study is read (a millisecond each, a
few with a random profile); a range covered more densely is a random input (a distribution)."""
MAX_STEPS = 1e7
"""Most time steps one instance may take: 350 s of motion at the Table 2 model's 35 µs step, a
kilometre and a half at 15 km/h, and 140 times the longest run of the studies here
(``studies/train_sleepers.toml``, 71,000 steps). More come from a speed in the wrong unit or
a crawl over a whole run (0.01 km/h over the 2.5 m of a joint's passage is 26 million steps,
a quarter of an hour of motion that one kernel launch would step through without a word); the
vehicle at rest needs a run of millimetres (``solver.run_distance_m``)."""
MEMORY_SHARE = 0.8
"""Share of the machine's memory a run may plan to use."""
PROCESS_BYTES = 300e6
"""Memory of a process that has imported the package (a build process holds about 270 MB)."""
DENSE_COPIES = 8
"""Dense n_dof x n_dof float64 arrays alive at once while an instance is assembled (mass,
damping, stiffness, the stability pencil, its factorisation and work arrays)."""
STEP_S_PER_NK = 1.6e-10
"""Kernel core time per step and per sleeper-mode pair [s]: 4.2e5 instance-steps/s on two
cores at N = 122, K = 244 (reports/performance_log.md) is 4.8 µs a core step, / (N K)."""
STEP_S_MIN = 1.5e-6
"""Kernel core time per step that does not grow with N K (vehicle, contact, launch) [s]:
2.1e-6 s a core step measured at N = 42-56 on the 2-core development machine (and 8.3e-6 s at
N = 148, K = 296, where this model says 8.5e-6 s): ``benchmarks/budget_calibration.py``."""
BUILD_S_500 = 5e-3
"""Core time to build an instance of about 500 DOF [s] (4.9 ms, reports/performance_log.md); it
grows as n_dof³ (the stable step's factorisations)."""
ROW_BYTES = 800
"""Memory of one instance's row in the design and results tables [B] (about 100 columns)."""
SUPPORT_ROW_FLOATS = 22
"""Values in one sleeper's row of supports.parquet (22 columns: inputs and peaks), held
with the chunk's results until its part file is written."""


@dataclass(frozen=True)
class Sizes:
    """One instance's sizes, the memory and time it takes, and the keys that make it so."""

    N: int
    """Sleepers."""
    K: int
    """Rail modes."""
    T: float
    """Time steps (a float: a hostile speed makes it larger than any integer array could hold)."""
    assembly_bytes: float
    """Peak memory while it is assembled [B]."""
    kernel_bytes: float
    """Memory of its model and kernel arrays while its chunk waits and runs [B]."""
    core_s: float
    """Core time to build and run it [s]."""
    run: str = ""
    """Its run, T = run / (v dt), in words ("2.5 m at 0.01 km/h, dt 3.5e-05 s")."""
    size_key: str = "solver.margin_m"
    """The key that makes it large: the modes, the time step or the run length."""
    steps_key: str = "vehicle.speed_kmh"
    """The key that sets its number of steps: of the speed, the time step and the run, the one
    furthest from its usual value."""

    @property
    def ndof(self) -> int:
        return self.K + 2 * self.N + 10

    @property
    def total_bytes(self) -> float:
        return self.assembly_bytes + self.kernel_bytes


def sizes(case: Case) -> Sizes:
    """The estimated sizes of one instance of ``case``."""
    _, run, need = geometry(case)
    N = math.ceil(need / case.track.spacing_m) + 1
    sol = case.solver
    K = sol.modes if sol.modes is not None else max(1, round(sol.modes_per_bay * N))
    dt = sol.dt or sol.dt_max
    T = float(math.ceil(min(run / (case.vehicle.v * dt), 1e300)))
    ndof = K + 2 * N + 10
    channels = hist_channels(case.histories.enabled, max(1, len(case.histories.probes_m)))
    per_step = 4 + channels / sol.output_every  # profiles under the wheels, recorded histories
    # state (st, under 16 ndof), the per-sleeper running maxima, and their rows of supports.parquet
    kernel = 8.0 * (T * per_step + 3 * N * K + 16 * ndof + SLEEPER_LEN * N + SUPPORT_ROW_FLOATS * N)
    assembly = 8.0 * (DENSE_COPIES * ndof**2 + 3 * N * K) + kernel
    core_s = BUILD_S_500 * max(1.0, (ndof / 500) ** 3) + T * (STEP_S_PER_NK * N * K + STEP_S_MIN)
    words = f"{run:.3g} m at {case.vehicle.speed_kmh:.3g} km/h, dt {dt:.3g} s"
    ratios = {  # T = run / (v dt): each factor against its usual value (the studies' runs are 2-40 m)
        "vehicle.speed_kmh": PLAUSIBLE["vehicle.speed_kmh"].typical / case.vehicle.speed_kmh,
        "solver.dt": sol.dt_max / dt,
        "solver.run_distance_m" if sol.run_distance_m is not None else "solver.after_defect_m": run / 10.0,
    }
    size = Sizes(N, K, T, assembly, kernel, core_s, words, steps_key=max(ratios, key=ratios.get))
    return dataclasses.replace(size, size_key=_size_key(case, size))


def machine_memory() -> float | None:
    """This machine's memory [B] (its cgroup's limit where lower), or None where unknown."""
    try:
        total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - no sysconf
        return None
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        if limit.isdigit():
            total = min(total, float(limit))
    except OSError:
        pass
    return total


def cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@dataclass(frozen=True)
class Problem:
    """Why a study cannot run here: the key to change and the one-line reason."""

    key: str
    message: str


@dataclass(frozen=True)
class Keys:
    """The keys that set a run's number of instances and its batch size: a study's, or a
    reliability analysis's (``reliability.max_instances`` and ``samples_per_level``)."""

    instances: str = "study.instances"
    chunk: str = "study.chunk_size"
    batches: str = "chunks"
    """What the run's batches are called."""


RELIABILITY_KEYS = Keys("reliability.max_instances", "reliability.samples_per_level", "levels")


def check(case: Case | Sequence[Sizes], n_instances: int, n_points: int, chunk: int, workers: int, max_hours: float,
          memory: float | None = None, n_cores: int | None = None, keys: Keys = Keys()) -> Problem | None:  # fmt: skip
    """The first reason a study of ``n_instances`` instances like ``case`` (``n_points`` grid
    points, chunks of ``chunk``, ``workers`` build processes) cannot run here, or None.
    ``case`` is one case standing for every grid point, or the :func:`sizes` of each grid
    point's case, in order: the largest instance sets the memory, each point's own the time."""
    every = [sizes(case)] if isinstance(case, Case) else list(case)
    longest = max(every, key=lambda z: z.T)
    if longest.T > MAX_STEPS:
        return Problem(longest.steps_key, f"one instance would take {format_count(longest.T)} time steps "
                       f"({longest.run}), over the {format_count(MAX_STEPS)} an instance may take; the vehicle at "
                       "rest needs a run of millimetres (solver.run_distance_m)")  # fmt: skip
    s = max(every, key=lambda z: z.total_bytes)  # the largest instance
    memory = machine_memory() if memory is None else memory
    n_cores = n_cores or cores()
    if memory is not None:
        room = MEMORY_SHARE * memory - (1 + workers) * PROCESS_BYTES
        tables = ROW_BYTES * (n_instances + n_points)
        if tables > room:
            return Problem(keys.instances, f"{n_instances:,} instances need about {_gb(tables)} for their "
                           f"tables alone; this machine has {_gb(memory)}")  # fmt: skip
        procs = 1 + workers  # the kernel's chunk and one being built in each build process

        def need(c: int) -> float:
            return procs * s.assembly_bytes + 2 * procs * c * s.kernel_bytes + tables

        if need(1) > room:
            return Problem(s.size_key, f"one instance needs about {_gb(s.total_bytes)} ({s.N} sleepers, {s.K} "
                           f"modes, {format_count(s.T)} steps), {_gb(need(1))} in a run with {workers} build "
                           f"process(es); this machine has {_gb(memory)}")  # fmt: skip
        chunk = min(chunk, n_instances)
        if need(chunk) > room:
            fit = int((room - need(0)) / (2 * procs * s.kernel_bytes))
            name = keys.chunk.rsplit(".", 1)[1]
            return Problem(keys.chunk, f"{keys.batches} of {chunk:,} need about {_gb(need(chunk))} with {workers} "
                           f"build process(es); this machine has {_gb(memory)}: use {name} <= {fit}")  # fmt: skip
    # each instance, and each point's case once more (checked when the study is read)
    per_case = n_instances / n_points + 1 if len(every) == n_points else (n_instances + n_points) / len(every)
    hours = per_case * sum(z.core_s for z in every) / n_cores / 3600
    if hours > max_hours:
        return Problem("study.max_hours", f"the run would take about {hours:,.3g} h on {n_cores} cores "
                       f"({n_instances:,} instances of up to {format_count(longest.T)} steps, {s.ndof} DOF), over "
                       f"max_hours = {max_hours:g}; make the study smaller, or raise [study] max_hours to run it "
                       "on purpose")  # fmt: skip
    return None


def _size_key(case: Case, s: Sizes) -> str:
    """The key that makes one instance too large: the modes, the time step or the run length."""
    sol = case.solver
    if sol.modes is not None and s.K > 4 * s.N:
        return "solver.modes"
    steps = 8.0 * s.T * 4
    if sol.dt is not None and steps > 0.5 * s.kernel_bytes and s.ndof < 5000:
        return "solver.dt"
    if sol.run_distance_m is not None:
        return "solver.run_distance_m"
    discrete = [(item.position_m, j) for j, item in enumerate(case.irregularities) if item.discrete]
    if discrete:
        return f"irregularity.{max(discrete)[1]}.position_m"
    return "solver.run_distance_m" if case.irregularities else "solver.margin_m"  # the 30 m default run


def format_count(n: float) -> str:
    """A count with thousands separators, or in three digits where it is astronomical."""
    return f"{n:,.0f}" if n < 1e12 else f"{n:.3g}"


def _gb(b: float) -> str:
    return f"{b / 1e9:,.3g} GB"

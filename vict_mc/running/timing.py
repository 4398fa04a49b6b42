"""Where a run's wall time goes: the seconds inside the kernel's launches, building instances,
measuring them (metrics rows and tables) and writing part files.

A :class:`Timing` collects them as a run goes; :meth:`Timing.record` is what ``run.json``
(Monte Carlo) and ``reliability.json`` (per estimate) record under ``timing``. The parts are
seconds of the process doing them: building in build processes runs beside the kernel, so the
parts may add up to more than the wall time, but not to more than the wall time times the
cores in use (the kernel's ``threads``, its build processes beside it).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

PARTS = ("kernel_s", "build_s", "metrics_s", "write_s")
"""The timed parts [s]: inside kernel launches (with packing the batch's arrays and reading its
results back), building instances (in this process and in build processes), metrics rows and
tables, and writing part files."""


@dataclass
class Timing:
    """The seconds of a run by part, from its start (:data:`PARTS`)."""

    threads: int = 1
    """The kernel's threads."""
    parts: dict[str, float] = field(default_factory=lambda: dict.fromkeys(PARTS, 0.0))
    start: float = field(default_factory=time.perf_counter)

    def add(self, part: str, seconds: float) -> None:
        """Add ``seconds`` to ``part`` (one of :data:`PARTS`)."""
        self.parts[part] += max(0.0, seconds)

    @contextmanager
    def timed(self, part: str) -> Iterator[None]:
        """Time the block into ``part``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(part, time.perf_counter() - t0)

    @property
    def wall_s(self) -> float:
        return time.perf_counter() - self.start

    def record(self) -> dict[str, float | int]:
        """``wall_s``, each part and ``threads``: what the run's files record."""
        return {"wall_s": self.wall_s} | dict(self.parts) | {"threads": self.threads}

    def line(self) -> str:
        """The progress line that ends a run: the wall time and the kernel's share of it."""
        wall = self.wall_s
        share = 100 * self.parts["kernel_s"] / wall if wall > 0 else 0.0
        return (f"vict-mc: {wall:.1f} s, the kernel {share:.0f} % of it (building {self.parts['build_s']:.1f} s, "
                f"metrics {self.parts['metrics_s']:.1f} s, writing {self.parts['write_s']:.1f} s)")  # fmt: skip

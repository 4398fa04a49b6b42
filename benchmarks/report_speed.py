"""Wall time of `vict-mc report` on one run: this tree against a base revision, interleaved.

Run: ``python benchmarks/report_speed.py [--run runs/mc_p1p2_risk] [--base main] [--rounds 3]``.
Without the run folder it is made first (``vict-mc run studies/mc_p1p2_risk.toml``, 512
instances, a few minutes). Checks the base revision out into a temporary git worktree and
alternates ``vict-mc report RUN`` between it and this tree, each in a fresh process
(``PYTHONPATH`` picks the package; both read the same run, whose parts both accept), so a shared,
noisy machine loads both alike. Prints each round's wall time and the CPU time of the report's
processes (workers included), the best of each, the CPU and the load average before and after.
The numbers go to reports/report_speed.md by hand, with the machine and its load.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from worktree import ROOT, worktree


def _cpu_name() -> str:
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown"


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _report(src: Path, run: Path, out: Path) -> tuple[float, float]:
    """Wall and CPU seconds of one `vict-mc report` by the package in ``src``."""
    env = dict(os.environ, PYTHONPATH=str(src), TI_SKIP_VERSION_CHECK="ON")
    cmd = [sys.executable, "-c", "import sys; from vict_mc.cli import main; sys.exit(main(sys.argv[1:]))",
           "report", str(run), "--out", str(out), "--quiet"]  # fmt: skip
    cpu, t0 = _children_cpu(), time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=src, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"{src}: vict-mc report failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - t0, _children_cpu() - cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=ROOT / "runs" / "mc_p1p2_risk")
    ap.add_argument("--base", default="main", help="the revision to compare with (default: main)")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    args.run = args.run.resolve()
    if not (args.run / "run.json").exists():
        subprocess.run([sys.executable, "-m", "vict_mc", "run", str(ROOT / "studies" / "mc_p1p2_risk.toml"), "--out",
                        str(args.run), "--quiet"], check=True, cwd=ROOT)  # fmt: skip
    print(f"CPU: {_cpu_name()}, {os.cpu_count()} logical cores; load average {os.getloadavg()}")
    best: dict[str, tuple[float, float]] = {}
    with worktree(args.base) as base, tempfile.TemporaryDirectory() as tmp:
        variants = {f"{args.base}": base, "this tree": ROOT}
        for r in range(args.rounds):
            for name, src in variants.items():
                wall, cpu = _report(src, args.run, Path(tmp) / f"{r}-{name.replace(' ', '_')}")
                if name not in best or wall < best[name][0]:
                    best[name] = (wall, cpu)
                print(f"round {r + 1}: {name:10s} {wall:6.1f} s wall, {cpu:6.1f} s CPU", flush=True)
    print(f"load average after: {os.getloadavg()}")
    print("\nbest of the rounds (wall, and the CPU of that round):")
    for name, (wall, cpu) in best.items():
        print(f"{name:10s} {wall:6.1f} s wall, {cpu:6.1f} s CPU")


if __name__ == "__main__":
    main()

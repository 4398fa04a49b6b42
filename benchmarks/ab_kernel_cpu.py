"""The kernel's CPU time an instance-step at two git revisions, interleaved: for a loaded machine.

Run: ``python benchmarks/ab_kernel_cpu.py --base REV [--rounds 8] [--kernel vector]`` (a few
minutes). ``benchmarks/ab_revisions.py`` compares wall-clock throughput, which a machine shared
with other work blurs by tens of per cent; this one runs the kernel on one thread and takes the
process's CPU time (``time.process_time``), which other processes change far less (they still
share the caches and the memory bus). Checks REV out into a temporary git worktree and
alternates, each in its own process (``PYTHONPATH`` picks the package), a batch of the
representative model of ``vict-mc bench`` (about 500 DOF) at both revisions; prints each
round and the best of the rounds, CPU time per instance-step and their ratio. Quoted in
reports/performance_log.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from worktree import ROOT, worktree

_PROBE = """
import json, sys, time
from vict_mc.bench import throughput as bench
from vict_mc.engine.batch import run_models
steps, batch, repeat, kernel = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
m = bench.representative_model(66.0, steps, kernel=kernel)
run_models([m], threads=1)  # compile and warm up, untimed
times = []
for _ in range(repeat):
    t0 = time.process_time()
    run_models([m] * batch, threads=1)
    times.append(time.process_time() - t0)
print(json.dumps({"cpu_s_per_instance_step": min(times) / (batch * m.n_steps), "N": m.N, "K": m.K}))
"""


def _probe(src: Path, args) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), VICT_MC_CACHE=str(src / ".bench-cache"))
    cmd = [sys.executable, "-c", _PROBE, str(args.steps), str(args.batch), str(args.repeat), args.kernel]
    out = subprocess.run(cmd, env=env, cwd=src, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the revision to compare with")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=2000, help="time steps of each instance")
    ap.add_argument("--batch", type=int, default=4, help="instances a launch (on one thread)")
    ap.add_argument("--repeat", type=int, default=3, help="timed launches a process (the best counts)")
    ap.add_argument("--kernel", default="vector", choices=("vector", "portable"))
    args = ap.parse_args()
    best: dict[str, float] = {}
    with worktree(args.base) as base:
        trees = {args.base: base, "this tree": ROOT}
        for r in range(args.rounds):
            for name, src in trees.items():
                res = _probe(src, args)
                t = res["cpu_s_per_instance_step"]
                best[name] = min(best.get(name, t), t)
                print(f"round {r + 1}: {name:12s} {t * 1e6:8.2f} µs CPU an instance-step "
                      f"(N = {res['N']}, K = {res['K']}, {args.kernel} kernel, one thread)", flush=True)  # fmt: skip
    a, b = best[args.base], best["this tree"]
    print(f"\nbest of {args.rounds} rounds: {args.base} {a * 1e6:.2f} µs, this tree {b * 1e6:.2f} µs "
          f"(this tree / base = {b / a:.3f})")  # fmt: skip


if __name__ == "__main__":
    main()

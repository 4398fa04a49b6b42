"""Building a reliability batch: CPU time an instance, instance by instance and as a batch, here
and under another revision, interleaved.

Run: ``python benchmarks/build_batch.py [--study studies/reliability_p2.toml] [--instances 300]
[--rounds 3] [--base house]`` (a minute or two). Builds the instances at the same random u
vectors (rows of a seeded standard-normal matrix) with ``chunks.build_at`` row by row (the
path before batching: the only one of ``--base``) and with ``chunks.build_batch_at`` (this tree),
each in its own process, alternating, and prints the best CPU time an instance of each
(``time.process_time``, BLAS on one thread, so CPU time is this process's work). Quoted in
reports/performance_build.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from worktree import ROOT, worktree

CHILD = """
import json, sys, time, numpy as np
from vict_mc.design.study import load_study
from vict_mc.running import chunks
study, n, mode = load_study(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
u = np.random.default_rng(2027).standard_normal((n + 1, study.layout(0).d))
chunks.build_at(study, 0, u[0])  # imports and caches, untimed
t0 = time.process_time()
if mode == "batch":
    built = chunks.build_batch_at(study, 1, u[1:])
else:
    built = [chunks.build_at(study, 1 + k, u[1 + k]) for k in range(n)]
ms = 1e3 * (time.process_time() - t0) / n
print(json.dumps({"ms": ms, "ok": sum(b.model is not None for b in built)}))
"""


def _run(src: Path, study: Path, n: int, mode: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), VICT_MC_CACHE=str(src / ".bench-cache"),
               OPENBLAS_NUM_THREADS="1")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", CHILD, str(study.resolve()), str(n), mode], env=env, cwd=src,
                         capture_output=True, text=True, check=True)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, default=Path("studies/reliability_p2.toml"))
    ap.add_argument("--instances", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--base", default="house", help="the revision to compare with")
    args = ap.parse_args()
    best: dict[str, float] = {}
    with worktree(args.base) as base:
        variants = {f"{args.base}, instance by instance": (base, "each"),
                    "this tree, instance by instance": (ROOT, "each"),
                    "this tree, as a batch": (ROOT, "batch")}  # fmt: skip
        for r in range(args.rounds):
            for name, (src, mode) in variants.items():
                res = _run(src, args.study, args.instances, mode)
                best[name] = min(best.get(name, float("inf")), res["ms"])
                print(f"round {r + 1}: {name:34s} {res['ms']:.2f} ms an instance ({res['ok']} ok)", flush=True)
    print(f"\nbest of {args.rounds} rounds, {args.instances} instances of {args.study}, CPU time an instance:")
    for name, ms in best.items():
        print(f"{name:34s} {ms:.2f} ms")


if __name__ == "__main__":
    main()

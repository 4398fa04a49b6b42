"""Where building an instance goes: cProfile of ``runner.build_chunk`` on a study's instances.

Run: ``python benchmarks/build_profile.py [--study studies/mc_random_track.toml] [--instances 64]``
(a few seconds). Prints the build time an instance without and with the profiler, then the
profile's functions by cumulative time. Quoted in reports/performance.md.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
import tomllib
from pathlib import Path

from vict_mc import runner
from vict_mc.study import parse_study


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, default=Path("studies/mc_random_track.toml"))
    ap.add_argument("--instances", type=int, default=64)
    ap.add_argument("--rows", type=int, default=25, help="functions listed")
    args = ap.parse_args()
    text = args.study.read_text()
    study = parse_study(tomllib.loads(text), args.study, text)
    n = min(args.instances, study.n_instances - 1)
    runner.build_chunk(study, range(1))  # imports and caches, untimed
    t0 = time.perf_counter()
    runner.build_chunk(study, range(1, n + 1))
    plain = (time.perf_counter() - t0) / n
    profile = cProfile.Profile()
    t0 = time.perf_counter()
    profile.runcall(runner.build_chunk, study, range(1, n + 1))
    profiled = (time.perf_counter() - t0) / n
    print(f"{args.study}: {n} instances, {1e3 * plain:.2f} ms an instance ({1e3 * profiled:.2f} under the profiler)")
    pstats.Stats(profile).sort_stats("cumulative").print_stats(args.rows)


if __name__ == "__main__":
    main()

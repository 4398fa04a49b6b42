"""Where building an instance goes: cProfile of ``chunks.build_chunk`` on a study's instances.

Run: ``python benchmarks/build_profile.py [--study studies/mc_random_track.toml] [--instances 64]
[--metrics]`` (a few seconds; a reliability study's instances are built as one batch at seeded
random points u). Prints the build time an instance without and with the profiler,
then the profile's functions by cumulative time. With ``--metrics``, the same for what the run's
process does with an instance after the kernel (its metrics row: P1, P2, ...) instead, and the
time of the chunk's supports table. Quoted in reports/performance_log.md.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
import timeit
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

from vict_mc.design.study import parse_study
from vict_mc.running import chunks, tables


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, default=Path("studies/mc_random_track.toml"))
    ap.add_argument("--instances", type=int, default=64)
    ap.add_argument("--rows", type=int, default=25, help="functions listed")
    ap.add_argument("--metrics", action="store_true", help="profile the metrics rows instead of the build")
    args = ap.parse_args()
    text = args.study.read_text()
    study = parse_study(tomllib.loads(text), args.study, text)
    chunks.build_chunk(study, range(1))  # imports and caches, untimed
    if study.reliability is not None:  # its instances are points u: a batch at seeded random ones
        n = args.instances
        u = np.random.default_rng(2027).standard_normal((n, study.layout(0).d))

        def build():
            return chunks.build_batch_at(study, 1, u)
    else:
        n = min(args.instances, study.n_instances - 1)

        def build():
            return chunks.build_chunk(study, range(1, n + 1))

    if args.metrics:
        _profile_metrics(study, build(), args.rows)
        return
    t0 = time.perf_counter()
    build()
    plain = (time.perf_counter() - t0) / n
    profile = cProfile.Profile()
    t0 = time.perf_counter()
    profile.runcall(build)
    profiled = (time.perf_counter() - t0) / n
    print(f"{args.study}: {n} instances, {1e3 * plain:.2f} ms an instance ({1e3 * profiled:.2f} under the profiler)")
    pstats.Stats(profile).sort_stats("cumulative").print_stats(args.rows)


def _profile_metrics(study, built: list, rows: int) -> None:
    from vict_mc.engine import runtime
    from vict_mc.engine.batch import run_models

    built = [b for b in built if b.model is not None]
    raws = run_models([b.model for b in built], runtime.init(None))
    pairs = list(zip(built, raws, strict=True))

    def rows_of():
        return [tables.instance_row(b.instance.index, b.instance.inputs, b.status, b.model, r) for b, r in pairs]

    t0 = time.perf_counter()
    rows_of()  # the first pass fills the filter design cache, as the run's first chunk does
    first = (time.perf_counter() - t0) / len(pairs)
    t0 = time.perf_counter()
    rows_of()
    again = (time.perf_counter() - t0) / len(pairs)
    profile = cProfile.Profile()
    profile.runcall(rows_of)
    print(f"{study.path}: {len(pairs)} instances' metrics rows, {1e3 * first:.2f} ms an instance "
          f"({1e3 * again:.2f} ms again, the filter designs cached)")  # fmt: skip

    def support(b):
        return tables.support_columns(b.instance.index, b.model.supports)

    columns = min(timeit.repeat(lambda: tables.concat_columns([support(b) for b in built]), number=1, repeat=5))
    frames = min(timeit.repeat(lambda: pd.concat([pd.DataFrame(support(b)) for b in built]), number=1, repeat=5))
    print(f"the supports table: {1e3 * columns / len(built):.3f} ms an instance from column arrays, "
          f"{1e3 * frames / len(built):.3f} ms as a frame an instance and pd.concat (before)")  # fmt: skip
    pstats.Stats(profile).sort_stats("cumulative").print_stats(rows)


if __name__ == "__main__":
    main()

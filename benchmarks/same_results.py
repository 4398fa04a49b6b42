"""Are this tree's results bit for bit those of another revision? And how long do builds take?

Run: ``python benchmarks/same_results.py --base REV [--instances 40]`` (about a minute). Checks
REV out into a temporary git worktree; in each tree, in its own process, builds the first
instances of the Monte-Carlo studies (``studies/mc_*.toml``) and the representative model of
``vict-mc bench`` at two sizes, runs them through the kernel, and saves the built models'
initial states and time steps, the kernel's histories, running metrics and force windows, and
the metrics table's values, column by column.
Prints whether every array is equal to the last bit (else the largest difference relative to
the array's largest value) and each tree's build time an instance; a metric column only this
tree has is listed, not compared (one only the base has is a difference). For kernel or assembly
changes that should leave the numbers alone; quoted in reports/performance_log.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from worktree import ROOT, worktree

STUDIES = ("mc_random_track", "mc_p1p2_risk", "mc_sobol")

_PROBE = """
import sys, time, tomllib
from pathlib import Path
import numpy as np
from vict_mc.bench import throughput as bench
from vict_mc.engine.batch import run_models
try:  # the package in layer folders
    from vict_mc.design.study import parse_study
    from vict_mc.engine import metrics
    from vict_mc.running import chunks
except ImportError:  # a base revision from before them
    from vict_mc import chunks, metrics
    from vict_mc.study import parse_study

n, out, arrays, models, build_s = int(sys.argv[1]), sys.argv[2], {}, [], 0.0
for name in sys.argv[3:]:
    path = Path("studies") / f"{name}.toml"
    text = path.read_text()
    study = parse_study(tomllib.loads(text), path, text)
    chunks.build_chunk(study, range(1))  # imports and caches, untimed
    t0 = time.perf_counter()
    built = chunks.build_chunk(study, range(min(n, study.n_instances)))
    build_s += time.perf_counter() - t0
    for b in built:
        if b.model is not None:
            key = f"{name}[{b.instance.index}]"
            arrays[key + ".X0"], arrays[key + ".dt"] = b.model.X0, np.array([b.model.dt])
            models.append((key, b.model))
models += [(f"bench{rail:.0f}m", bench.representative_model(rail, 300)) for rail in (24.0, 66.0)]
for (key, _), raw in zip(models, run_models([m for _, m in models])):
    arrays[key + ".hist"], arrays[key + ".met"], arrays[key + ".windows"] = raw.hist, raw.met, raw.windows
    if not key.startswith("bench"):  # the metrics table's values (P1, P2, ...), by column
        for col, value in metrics.instance_metrics(raw).items():
            arrays[f"{key}.metric.{col}"] = np.array([float(value)])
arrays["build_s_per_instance"] = np.array([build_s / (len(models) - 2)])
np.savez(out, **arrays)
"""


def _probe(src: Path, n: int, out: Path) -> dict[str, np.ndarray]:
    env = dict(os.environ, PYTHONPATH=str(src), VICT_MC_CACHE=str(src / ".bench-cache"))
    subprocess.run([sys.executable, "-c", _PROBE, str(n), str(out), *STUDIES], env=env, cwd=src, check=True,
                   capture_output=True)  # fmt: skip
    with np.load(out) as data:
        return dict(data)


def _difference(a: np.ndarray, b: np.ndarray) -> float:
    """0 for equal to the last bit (NaN where both are NaN), else max |a - b| / max |b|."""
    if a.shape == b.shape and np.array_equal(a, b, equal_nan=True):
        return 0.0
    if a.shape != b.shape:
        return np.inf
    scale = np.nanmax(np.abs(b)) or 1.0
    return float(np.nanmax(np.abs(a - b)) / scale)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the revision to compare with")
    ap.add_argument("--instances", type=int, default=40, help="instances of each study")
    ap.add_argument("--list", action="store_true", help="list every array that differs")
    args = ap.parse_args()
    with worktree(args.base) as base, tempfile.TemporaryDirectory() as tmp:
        old = _probe(base, args.instances, Path(tmp) / "base.npz")
        new = _probe(ROOT, args.instances, Path(tmp) / "this.npz")
    timing = "build_s_per_instance"
    keys = sorted((set(old) | set(new)) - {timing})
    added = sorted({k.split(".metric.", 1)[1] for k in keys if ".metric." in k and k not in old})
    missing = [k for k in keys if k not in new or (k not in old and ".metric." not in k)]
    diffs = {k: _difference(new[k], old[k]) for k in keys if k in old and k in new}
    worst = max(diffs, key=diffs.get)
    same = not missing and diffs[worst] == 0.0
    n_models = sum(k.endswith(".hist") for k in keys)
    print(f"{len(diffs)} arrays compared (the kernel's outputs of {n_models} models, the built states, the metrics)")
    if same:
        print(f"bit for bit the same as {args.base}")
    else:
        print(f"NOT the same as {args.base}: largest relative difference {diffs[worst]:.3g} in {worst}"
              + (f"; only in one tree: {missing[:5]}" if missing else ""))  # fmt: skip
    if added:
        print(f"metric columns only in this tree (not compared): {', '.join(added)}")
    if args.list:
        for k in sorted(k for k, d in diffs.items() if d):
            print(f"  {k}: {diffs[k]:.3g}")
    print(f"build: {1e3 * old[timing][0]:.2f} ms an instance at {args.base}, {1e3 * new[timing][0]:.2f} ms here")


if __name__ == "__main__":
    main()

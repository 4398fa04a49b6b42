"""Reliability on the VICT model: subset simulation against adaptive crude Monte Carlo near
pf = 1e-2, and subset simulation alone near 1e-4 and 1e-5, on ``studies/reliability_p2.toml``
(its threshold and sample sizes changed per case, its traffic left out: the per-pass estimate
only; the site-year one is in ``benchmarks/site_year_vict.py``). Records evaluations, wall time, the kernel's
share of it and what crude Monte Carlo would need, 1 / (pf CoV²), in
``reports/reliability_vict.md``.

Run: ``python benchmarks/reliability_vict.py [--quick]`` (about 4 minutes on 2 cores; --quick:
smaller samples, for a look).
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import tempfile
import time
from pathlib import Path

from vict_mc.design.study import load_study
from vict_mc.engine import runtime
from vict_mc.running import chunks, reliability_run

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "reliability_p2.toml"
REPORT = ROOT / "reports" / "reliability_vict.md"
KERNEL = {"s": 0.0}


def timed_kernel():
    real = chunks.run_models  # compute_chunk's launches

    def wrapper(*args, **kw):
        t0 = time.perf_counter()
        try:
            return real(*args, **kw)
        finally:
            KERNEL["s"] += time.perf_counter() - t0

    chunks.run_models = wrapper


def case(tmp: Path, name: str, method: str, threshold: float, n: int, max_instances: int, target_cov: float = 0.3):
    text = STUDY.read_text().replace("max_instances =", f"target_cov = {target_cov}\nmax_instances =")
    text = re.sub(r'method = "subset"', f'method = "{method}"', text)
    text = re.sub(r"threshold = [0-9.]+", f"threshold = {threshold}", text)
    text = re.sub(r"samples_per_level = \d+", f"samples_per_level = {n}", text)
    text = re.sub(r"max_instances = \d+", f"max_instances = {max_instances}", text)
    text = text.replace('name = "reliability-p2"', f'name = "{name}"')
    text = re.sub(r"\n(passes_per_year|sites) = [^\n]*", "", text)  # the per-pass estimate only
    path = tmp / f"{name}.toml"
    path.write_text(text)
    KERNEL["s"] = 0.0
    t0 = time.perf_counter()
    est = reliability_run.run(load_study(path), tmp / name, quiet=True)[0]
    wall = time.perf_counter() - t0
    return est | {"wall_s": wall, "kernel_s": KERNEL["s"], "case": name, "threshold": threshold, "n": n}


def row(r: dict) -> str:
    lo, hi = r["pf_ci95"]
    crude = 1 / (r["pf"] * r["cov"] ** 2) if r["pf"] > 0 and r["cov"] > 0 else float("nan")
    return (f"| {r['case']} | {r['threshold']:g} | {r['method']} | {r['n']} | {r['pf']:.3g} | [{lo:.3g}, {hi:.3g}] | "
            f"{r['cov']:.2f} | {r['cov_au_beck']:.2f} | {r['beta']:.2f} | {r['evaluations']} | {crude:,.0f} | "
            f"{r['wall_s']:.0f} | "
            f"{100 * r['kernel_s'] / r['wall_s']:.0f} % |")  # fmt: skip


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def level_row(k: int, lv: dict) -> str:
    acc = lv["acceptance_rate"]
    threshold = next((v for key, v in lv.items() if key.startswith("threshold_")), float("nan"))  # the one limit's
    return (f"| {k} | {threshold:.1f} | {lv['conditional_probability']:.3g} | "
            f"{'-' if acc is None else f'{acc:.2f}'} |")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    scale = 0.2 if args.quick else 1.0
    load = os.getloadavg()[0]
    runtime.init(None)
    timed_kernel()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows.append(case(tmp, "near-1e-2-subset", "subset", 235.0, int(500 * scale), 6000))
        mc = case(tmp, "near-1e-2-monte-carlo", "monte-carlo", 235.0, int(500 * scale), int(3000 * scale), 0.1)
        rows.append(mc)
        # N chosen for a CoV near 0.3 (the CoV falls as 1/sqrt(N))
        rows.append(case(tmp, "near-1e-4-subset", "subset", 330.0, int(1500 * scale), 12000))
        rows.append(case(tmp, "near-1e-5-subset", "subset", 380.0, int(1500 * scale), 12000))
    a, b = rows[0]["pf_ci95"], rows[1]["pf_ci95"]
    verdict = "overlap" if a[0] <= b[1] and b[0] <= a[1] else "DO NOT overlap"
    lines = [
        "# Reliability on the VICT model",
        "",
        f"Made by `python benchmarks/reliability_vict.py{' --quick' if args.quick else ''}` on "
        f"{cpu_name()} ({runtime.default_threads()} threads), from "
        "`studies/reliability_p2.toml` with the threshold, method and sample sizes of each row. Subset "
        "simulation: adaptive conditional sampling, p0 = 0.1; its CoV is estimated from the chains' genealogy "
        "(the levels' correlation included) and Au & Beck's sum over the levels, which leaves it out, is shown "
        "beside it (`vict_mc/numerics/reliability.py`). The crude Monte Carlo column is what crude Monte Carlo would "
        "need for the same CoV, 1 / (pf CoV²). Kernel share: "
        "the part of the wall time spent in kernel launches (each batch of chains is one launch; the rest is "
        "building the instances in this process, and the metrics).",
        "",
        f"Load average (1 min) at the start: {load:.1f} on {os.cpu_count()} CPUs (other work inflates wall times).",
        "",
        "| case | P2 limit [kN] | method | N | pf | 95 % interval | CoV | CoV (Au & Beck) | β | evaluations "
        "| crude MC for that CoV | wall [s] | kernel share |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *[row(r) for r in rows],
        "",
        f"Near 1e-2 the intervals of subset simulation and crude Monte Carlo {verdict}: "
        f"[{a[0]:.3g}, {a[1]:.3g}] and [{b[0]:.3g}, {b[1]:.3g}].",
        "",
        "Levels of the deepest case (intermediate P2 thresholds, conditional probabilities, acceptance rates):",
        "",
        "| level | P2 threshold [kN] | conditional probability | acceptance rate |",
        "|---|---|---|---|",
        *[level_row(k, lv) for k, lv in enumerate(rows[-1]["levels"])],
        "",
    ]
    REPORT.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()

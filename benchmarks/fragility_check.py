"""Crude Monte Carlo against the fragility sweep at one speed.

``studies/reliability_p2_fragility.toml`` estimates, by subset simulation at each speed of its
sweep, the probability that a vehicle pass exceeds the P2 limit and the probability that a site
does in a year. Here the same study at one speed (``--speed``, default 200 km/h, where both are
largest) is estimated again by adaptive crude Monte Carlo, both per pass and per site-year (the
same conditional quantile of the pass input, by the other method), and the intervals are
compared with those of the sweep's run (``--run``, its run folder). Writes
``reports/reliability_p2_fragility_check.md``.

Run, after the sweep: ``vict-mc run studies/reliability_p2_fragility.toml --out
runs/reliability_p2_fragility`` then ``python benchmarks/fragility_check.py`` (about 5 to 10
minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
import time
from pathlib import Path

from vict_mc.design.study import load_study
from vict_mc.running import reliability_run

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "reliability_p2_fragility.toml"
REPORT = ROOT / "reports" / "reliability_p2_fragility_check.md"


def one_speed(speed: float, target_cov: float, max_instances: int) -> str:
    text = STUDY.read_text()
    text = re.sub(r"\[sweep\]\n[^\n]*\n", "", text)
    text = text.replace('preset = "C62A"\n', f'preset = "C62A"\nspeed_kmh = {speed}\n', 1)
    text = text.replace('method = "subset"', 'method = "monte-carlo"')
    text = re.sub(r"samples_per_level = \d+", "samples_per_level = 500", text)
    text = re.sub(r"p0 = [0-9.]+\n", f"target_cov = {target_cov}\n", text)
    return re.sub(r"max_instances = \d+", f"max_instances = {max_instances}", text)


def overlap(a, b) -> bool:
    return a[0] <= b[1] and b[0] <= a[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speed", type=float, default=200.0)
    ap.add_argument("--run", type=Path, default=ROOT / "runs" / "reliability_p2_fragility")
    ap.add_argument("--target-cov", type=float, default=0.1)
    ap.add_argument("--max-instances", type=int, default=4000)
    args = ap.parse_args()
    sweep = json.loads((args.run / reliability_run.RESULT).read_text())
    sus = next(e for e in sweep if e["point"]["vehicle.speed_kmh"] == args.speed)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "one_speed.toml"
        path.write_text(one_speed(args.speed, args.target_cov, args.max_instances))
        t0 = time.perf_counter()
        mc = reliability_run.run(load_study(path), Path(d) / "run", quiet=True)[0]
        wall = time.perf_counter() - t0
    rows = [
        ("per vehicle pass", sus["pf"], sus["pf_ci95"], sus["evaluations"], mc["pf"], mc["pf_ci95"],
         mc["evaluations"]),
        ("per site-year", sus["site_year"]["p_exceed"], sus["site_year"]["p_exceed_ci95"],
         sus["site_year"]["estimate"]["evaluations"], mc["site_year"]["p_exceed"], mc["site_year"]["p_exceed_ci95"],
         mc["site_year"]["estimate"]["evaluations"]),
    ]  # fmt: skip
    lines = [
        "# Fragility sweep against crude Monte Carlo at one speed",
        "",
        f"Made by `python benchmarks/fragility_check.py --speed {args.speed:g} --target-cov {args.target_cov:g} "
        f"--max-instances {args.max_instances}` from the run of `studies/reliability_p2_fragility.toml` "
        f"(its report: `reports/reliability_p2_fragility/`); load average {load:.1f} on {os.cpu_count()} CPUs at "
        f"the start, crude Monte Carlo's wall time {wall:.0f} s. The probability that the C62A car's P2 exceeds "
        f"322 kN at {args.speed:g} km/h: subset simulation (the sweep's run) against adaptive crude Monte Carlo "
        '(the same study at that speed, `method = "monte-carlo"`, its own random numbers), per vehicle pass and '
        "per site over a year of 12,500 passes (both by the conditional quantile of the car's load).",
        "",
        "| probability | subset simulation | 95 % interval | instances | crude Monte Carlo | 95 % interval | instances "
        "| intervals |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, p, ci, n, q, cq, m in rows:
        lines.append(f"| {name} | {p:.3g} | [{ci[0]:.3g}, {ci[1]:.3g}] | {n} | {q:.3g} | [{cq[0]:.3g}, {cq[1]:.3g}] | "
                     f"{m} | {'overlap' if overlap(ci, cq) else 'DO NOT overlap'} |")  # fmt: skip
    lines.append("")
    REPORT.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""The site-year probability on the VICT model against a brute-force nested Monte Carlo.

``studies/reliability_p2.toml`` with a few passes a year (``--passes``, default 10) and a P2
limit (``--threshold``) where the probability that a site sees an exceedance in a year is near
1e-2. The run estimates it as the study does (subset simulation on the conditional quantile of
the one pass input, the speed: :mod:`vict_mc.numerics.risk`). The brute force assumes nothing:
it draws ``--sites`` sites (every site coordinate: the dip angle, the pads of every sleeper,
the rail's profile) and for each of them a year of ``passes`` independent passes (speeds),
runs every pass on the model, and counts the sites with at least one exceedance
(Clopper-Pearson interval). Failed instances (no metrics) are counted apart. Writes
``reports/site_year_vict.md``.

Run: ``python benchmarks/site_year_vict.py`` (about 5 to 15 minutes on 2 cores, most of it the
brute force's sites x passes instances; ``--sites 300`` for a look).
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from vict_mc.design.study import load_study
from vict_mc.numerics.reliability import clopper_pearson
from vict_mc.numerics.risk import year_probability
from vict_mc.running import reliability_run, runner

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "reliability_p2.toml"
REPORT = ROOT / "reports" / "site_year_vict.md"


def study_text(threshold: float, passes: float, n: int) -> str:
    text = STUDY.read_text()
    text = re.sub(r"threshold = [0-9.]+", f"threshold = {threshold}", text)
    text = re.sub(r"passes_per_year = [^\n#]+", f"passes_per_year = {passes} ", text)
    text = re.sub(r"\nsites = [^\n]*", "", text)
    return re.sub(r"samples_per_level = \d+", f"samples_per_level = {n}", text)


def brute_force(study, out: Path, sites: int, passes: int, seed: int, batch: int, workers: int) -> dict:
    """Sites x passes instances: each site's coordinates drawn once, each pass's speed afresh."""
    rng = np.random.default_rng(seed)
    with runner.BuildPool(study, workers) as pool:
        g = reliability_run.limit_state(study, out, evaluate=pool)
        site, pass_ = g.layout.coordinates("site"), g.layout.coordinates("pass")
        assert pass_.size == 1, "the brute force here is for one pass input"
        u = np.empty((sites * passes, g.d))
        u[:, site] = np.repeat(rng.standard_normal((sites, site.size)), passes, axis=0)
        u[:, pass_] = rng.standard_normal((sites * passes, 1))
        margins = np.concatenate([g(u[a : a + batch]) for a in range(0, len(u), batch)]).reshape(sites, passes)
    exceeded = np.nanmin(np.where(np.isnan(margins), np.inf, margins), axis=1) <= 0.0
    k = int(exceeded.sum())
    return {"sites": sites, "passes": passes, "k": k, "p": k / sites, "ci": clopper_pearson(k, sites),
            "failed": int(np.isnan(margins).sum()), "pass_k": int((margins <= 0).sum())}  # fmt: skip


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threshold", type=float, default=280.0, help="P2 limit [kN]")
    ap.add_argument("--passes", type=int, default=10, help="vehicle passes a year")
    ap.add_argument("--sites", type=int, default=2000, help="sites of the brute force")
    ap.add_argument("--n", type=int, default=500, help="subset simulation's samples per level")
    ap.add_argument("--seed", type=int, default=7, help="the brute force's seed")
    ap.add_argument("--out", type=Path, default=REPORT)
    args = ap.parse_args()
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "site_year.toml"
        path.write_text(study_text(args.threshold, args.passes, args.n))
        study = load_study(path)
        t0 = time.perf_counter()
        est = reliability_run.run(study, Path(d) / "run", quiet=True)[0]
        t_sus = time.perf_counter() - t0
        t0 = time.perf_counter()
        brute = brute_force(study, Path(d) / "brute", args.sites, args.passes, args.seed, 500,
                            runner.default_build_workers())  # fmt: skip
        t_brute = time.perf_counter() - t0
    year = est["site_year"]
    lo, hi = year["p_exceed_ci95"]
    blo, bhi = brute["ci"]
    overlap = lo <= bhi and blo <= hi
    naive = year_probability(est["pf"], args.passes)
    check = year["monotone_check"]
    lines = [
        "# The site-year probability on the VICT model against a brute-force nested Monte Carlo",
        "",
        f"Made by `python benchmarks/site_year_vict.py --threshold {args.threshold:g} --passes {args.passes} "
        f"--sites {args.sites} --n {args.n} --seed {args.seed}` on {cpu_name()} ({os.cpu_count()} CPUs; load "
        f"average {load:.1f} at the start, other work running). Study: `studies/reliability_p2.toml` with "
        f"a P2 limit of {args.threshold:g} kN, {args.passes} vehicle passes a year and N = {args.n} per level.",
        "",
        "The quantity: the probability that a site drawn from the population (its dip angle, the pad stiffness "
        "of every sleeper and its rail profile, drawn once) sees at least one P2 above the limit in a year of "
        f"{args.passes} vehicle passes (each at a speed drawn anew), E_site[1 - (1 - p(site))^n]. Failed "
        "instances (no metrics) count as no exceedance in both.",
        "",
        "| estimate | probability | 95 % interval | instances | wall [s] |",
        "|---|---|---|---|---|",
        f"| site-year, conditional quantile of the speed (subset simulation) | {year['p_exceed']:.3g} | "
        f"[{lo:.3g}, {hi:.3g}] | {year['estimate']['evaluations']} (+ {check['points']} for its check) | "
        f"{t_sus:.0f} (with the per-pass run) |",
        f"| site-year, brute force: {brute['k']} of {brute['sites']} sites exceeded | {brute['p']:.3g} | "
        f"[{blo:.3g}, {bhi:.3g}] | {brute['sites'] * brute['passes']} | {t_brute:.0f} |",
        f"| per pass, subset simulation | {est['pf']:.3g} | [{est['pf_ci95'][0]:.3g}, {est['pf_ci95'][1]:.3g}] | "
        f"{est['evaluations']} | |",
        f"| 1 - (1 - pf)^n: passes over ever-new sites (not the site-year risk) | {naive:.3g} | | | |",
        "",
        f"The intervals of the site-year estimate and of the brute force {'overlap' if overlap else 'DO NOT overlap'}. "
        f"Monotonicity check of the conditional quantile: {check['kept']} of {check['points']} failure samples, "
        f"moved {check['step_u']} further into the speed's tail, still failed. The brute force met "
        f"{brute['failed']} failed instances and {brute['pass_k']} exceeding passes.",
        "",
    ]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()

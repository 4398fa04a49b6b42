"""Reliability analysis of a study (``[reliability]``): limit states parsed with one-line errors,
a deterministic and resumable subset simulation on the VICT model, each stored instance
reproducible from its u, a random threshold as one more coordinate, and risk per year."""

import dataclasses
import json
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import assert_timing
from scipy import stats

from vict_mc import faults
from vict_mc.design.limits import Limit, ReliabilitySpec
from vict_mc.design.study import StudyError, load_study
from vict_mc.engine.batch import run_models
from vict_mc.engine.metrics import WARNING_REASONS, instance_metrics
from vict_mc.numerics.sampling import Distribution
from vict_mc.running import chunks, reliability_run

ROOT = Path(__file__).resolve().parents[1]
STUDY = """
[study]
name = "rel"
seed = 4

[vehicle]
preset = "C62A"
speed_kmh = {{ dist = "truncnorm", mean = 80.0, std = 15.0, low = 30.0, high = 160.0 }}

[track]
preset = "zhai1997"
Kp = {{ dist = "lognormal", mean = 1.2e8, cov = 0.25, per = "sleeper" }}

[solver]
margin_m = 3.0

[[irregularity]]
kind = "dipped_joint"
angle_rad = {{ dist = "lognormal", mean = 0.015, cov = 0.4 }}
position_m = 1.5

[reliability]
method = "{method}"
samples_per_level = 40
p0 = 0.1
max_instances = 160
passes_per_year = 1000.0
sites = 50
{extra}
[[reliability.limit]]
metric = "p2_kN"
threshold = {threshold}
"""


def study_file(tmp_path: Path, method: str = "subset", threshold: str = "200.0", extra: str = "",
               traffic: bool = True) -> Path:  # fmt: skip
    """The test study; without ``traffic``, its per-pass estimate only (no passes_per_year, sites)."""
    p = tmp_path / "rel.toml"
    text = textwrap.dedent(STUDY.format(method=method, threshold=threshold, extra=extra))
    p.write_text(text if traffic else text.replace("passes_per_year = 1000.0\nsites = 50\n", ""))
    return p


def cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vict_mc", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, **(env or {})}, timeout=600)  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "key", "words"),
    [
        (('metric = "p2_kN"', 'metric = "p2_kn"'), "reliability.limit.0.metric", "did you mean 'p2_kN'?"),
        (("p0 = 0.1", "p0 = 0.7"), "reliability.p0", "expected a number in (0, 0.5]"),
        (("p0 = 0.1", "p0 = 0.11"), "reliability.p0", "must be a whole number"),
        (('method = "subset"', 'method = "form"'), "reliability.method", "expected one of"),
        (("max_instances = 160", "max_instance = 160"), "reliability.max_instance", "did you mean 'max_instances'?"),
        (("threshold = 200.0", "threshold = -1.0"), "reliability.limit.0.threshold", "expected a number > 0"),
    ],
)
def test_a_bad_reliability_section_is_a_one_line_error_naming_the_key(tmp_path, edit, key, words):
    path = study_file(tmp_path)
    path.write_text(path.read_text().replace(*edit))
    with pytest.raises(StudyError) as info:
        load_study(path)
    assert info.value.key == key and words in info.value.message and "\n" not in str(info.value)


def test_a_study_with_site_inputs_and_two_pass_inputs_is_refused_in_one_line_naming_them(tmp_path):
    path = study_file(tmp_path)
    path.write_text(path.read_text().replace("mean = 0.015, cov = 0.4 }", 'mean = 0.015, cov = 0.4, scope = "pass" }'))
    with pytest.raises(StudyError) as info:
        load_study(path)
    assert info.value.key == "reliability.passes_per_year" and "\n" not in str(info.value)
    assert "vehicle.speed_kmh, irregularity.0.angle_rad" in info.value.message


def test_a_bad_scope_and_sites_without_traffic_are_one_line_errors(tmp_path):
    path = study_file(tmp_path)
    text = path.read_text()
    path.write_text(text.replace("high = 160.0 }", 'high = 160.0, scope = "train" }'))
    with pytest.raises(StudyError, match=r"vehicle\.speed_kmh\.scope: expected one of \['site', 'pass'\]"):
        load_study(path)
    path.write_text(text.replace("passes_per_year = 1000.0\n", ""))
    with pytest.raises(StudyError, match=r"reliability\.sites: needs passes_per_year"):
        load_study(path)


def test_inputs_take_their_default_scope_and_validate_says_each_one_line_per_fact(tmp_path):
    from vict_mc.design import limits

    study = load_study(study_file(tmp_path))
    layout = study.layout(0)
    assert dict(zip([n for n, _ in layout.blocks], layout.scopes, strict=True)) == {
        "vehicle.speed_kmh": "pass", "irregularity.0.angle_rad": "site", "track.Kp": "site"}  # fmt: skip
    lines = limits.facts(study.reliability, layout)
    assert "pass inputs (drawn anew at each vehicle pass): vehicle.speed_kmh" in lines
    assert any(line.startswith("site inputs (fixed over a site's life): irregularity.0.angle_rad, track.Kp (")
               for line in lines)  # fmt: skip
    assert any("conditional quantile of vehicle.speed_kmh" in line for line in lines)
    assert any(line.startswith("note: p2_kN is one wheel's") for line in lines)
    assert all("\n" not in line for line in lines)


def test_a_limit_on_every_wheels_p2_says_how_many_wheelsets_the_run_lets_pass_the_defect(tmp_path):
    from vict_mc.design import limits
    from vict_mc.model.assembly import defect_coverage, geometry

    path = study_file(tmp_path)
    path.write_text(path.read_text().replace('metric = "p2_kN"', 'metric = "p2_max_kN"'))
    study = load_study(path)
    case = study.case()
    passed, total, run_all = defect_coverage(case)
    offsets = np.asarray(case.wheel_offsets)
    assert (passed, total) == (1, 4) and run_all > geometry(case)[1] + offsets[-1] - offsets[1]
    note = limits.coverage_note(study.reliability, (passed, total, run_all))
    assert note.startswith("p2_max_kN is the largest over the wheelsets that pass the defect within the run: 1 of 4")
    assert f"note: {note}" in limits.facts(study.reliability, study.layout(0), study.defect_coverage())
    longer = dataclasses.replace(case, solver=dataclasses.replace(case.solver, run_distance_m=run_all))
    shorter = dataclasses.replace(case, solver=dataclasses.replace(case.solver, run_distance_m=run_all - 0.01))
    assert defect_coverage(longer)[:2] == (4, 4) and defect_coverage(shorter)[:2] == (3, 4)
    assert limits.coverage_note(study.reliability, defect_coverage(longer)) is None


def test_contact_loss_may_be_a_limit_of_its_own_in_a_series_system(tmp_path):
    path = study_file(tmp_path)
    path.write_text(path.read_text() + '\n[[reliability.limit]]\nmetric = "contact_loss_ms"\nthreshold = 5.0\n')
    spec = load_study(path).reliability
    assert [lim.metric for lim in spec.limits] == ["p2_kN", "contact_loss_ms"]
    g = spec.margin({"p2_kN": np.array([100.0, 100.0]), "contact_loss_ms": np.array([1.0, 6.0])}, np.zeros((2, 0)))
    assert list(g <= 0) == [False, True]


def test_settings_of_another_method_are_accepted_and_said_to_be_unused(tmp_path):
    study = load_study(study_file(tmp_path, method="monte-carlo"))
    assert study.reliability.unused == ("p0",) and study.reliability.options["target_cov"] == 0.3


def test_the_series_margin_fails_exactly_when_a_limit_is_exceeded():
    spec = ReliabilitySpec((Limit("p1_kN", 300.0), Limit("p2_kN", Distribution("uniform", {"low": 150, "high": 250}))))
    metrics = {"p1_kN": np.array([290.0, 310.0, 200.0, np.nan]), "p2_kN": np.array([190.0, 100.0, 240.0, 100.0])}
    u_cap = np.array([[0.0], [0.0], [0.0], [0.0]])  # the threshold's median: 200 kN
    g = spec.margin(metrics, u_cap)
    np.testing.assert_allclose(g[:3], [min(1 - 290 / 300, 1 - 190 / 200), 1 - 310 / 300, 1 - 240 / 200])
    assert list(g[:3] <= 0) == [False, True, True] and math.isnan(g[3])


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rel")
    path = study_file(tmp)
    est = reliability_run.run(load_study(path), tmp / "out", quiet=True)
    return path, tmp / "out", est


def test_a_subset_run_writes_its_estimate_with_levels_site_year_and_drivers(finished):
    _, out, _ = finished
    e = json.loads((out / reliability_run.RESULT).read_text())[0]
    assert e["method"] == "subset" and 0 < e["pf"] < 0.5 and e["evaluations"] <= 160
    lo, hi = e["pf_ci95"]
    assert lo < e["pf"] < hi and e["beta"] == pytest.approx(-stats.norm.ppf(e["pf"]))
    assert e["levels"][-1]["threshold_p2_kN"] == pytest.approx(200.0)
    assert all(a["threshold_p2_kN"] < b["threshold_p2_kN"] for a, b in zip(e["levels"], e["levels"][1:], strict=False))
    year = e["site_year"]
    assert year["passes_per_year"] == 1000.0 and year["pass_inputs"] == ["vehicle.speed_kmh"]
    assert e["pf"] <= year["p_exceed"] <= 1 - (1 - e["pf"]) ** 1000  # between a fixed site and ever-new sites
    assert year["estimate"]["method"] == "subset" and year["monotone_check"]["points"] >= 1
    top = e["drivers"]["inputs"][0]
    assert top["input"] == "irregularity.0.angle_rad" and top["shift_u"] > 0  # a deeper dip makes P2 large
    assert top["failure_mean"] > top["prior_median"] and top["scope"] == "site" and top["noise_u"] > 0
    assert [b["block"] for b in e["drivers"]["blocks"]] == ["track.Kp"]
    rows = pd.read_parquet(out / "instances.parquet")
    assert rows["instance"].is_unique
    own = rows[rows["reliability.estimate"] == "pass"]
    assert len(own) == e["evaluations"] and set(own["reliability.level"]) == set(range(len(e["levels"])))
    assert len(rows[rows["reliability.estimate"] == "year"]) == year["estimate"]["evaluations"]
    assert e["network"]["expected_sites"] == pytest.approx(50 * year["p_exceed"])
    assert set(e["failure_warnings"]) == set(WARNING_REASONS)
    assert e["failure_samples"]["n"] == round(e["levels"][-1]["conditional_probability"] * 40)
    assert e["failed_instances"]["n"] == 40 and e["converged"] in (True, False)
    curve = e["exceedance"]
    assert curve["metric"] == "p2_kN" and min(curve["value"]) < 200.0 < max(curve["value"])


def test_a_reliability_run_records_where_its_wall_time_went_beside_its_estimates(finished):
    """Per grid point, in ``reliability.timing.json`` (``reliability.json`` stays the same
    file byte for byte whether the run was resumed or not)."""
    _, out, _ = finished
    timings = json.loads((out / reliability_run.TIMING).read_text())
    assert [t["point"] for t in timings] == [{}]
    assert_timing(timings[0]["timing"])
    assert "timing" not in (out / reliability_run.RESULT).read_text()


def test_every_stored_instance_reruns_alone_from_its_u_bit_for_bit(finished):
    path, out, _ = finished
    study = load_study(path)
    rows = pd.read_parquet(out / "instances.parquet").sort_values("instance")
    part = sorted((out / "u.parquet").glob("part-*.parquet"))[-1]
    u = reliability_run.read_u(part)
    ids = pd.read_parquet(part, columns=["instance"])["instance"].to_numpy()
    for k in (0, len(ids) - 1):
        b = chunks.build_at(study, int(ids[k]), u[k, : study.layout(0).d])
        fresh = instance_metrics(run_models([b.model])[0])
        stored = rows[rows["instance"] == ids[k]].iloc[0]
        assert fresh["p2_kN"] == stored["p2_kN"] and fresh["p1_kN"] == stored["p1_kN"]


@pytest.mark.slow
def test_a_reliability_run_killed_mid_level_resumes_to_the_same_estimate_bit_for_bit(finished, tmp_path):
    path, clean, _ = finished
    out = tmp_path / "killed"
    stages = ("batch:0:pass:L0-S0", "batch:0:pass:L1-S8", "batch:0:year:L0-S0", "batch:0:check:M0", "end-of-nothing")
    for stage in stages:
        proc = cli("run", str(path), "--out", str(out), "--quiet", env={faults.KILL_ENV: stage})
        expect = 0 if stage == "end-of-nothing" else -signal.SIGKILL
        assert proc.returncode == expect, (stage, proc.stderr[-1500:])
    assert (out / reliability_run.RESULT).read_text() == (clean / reliability_run.RESULT).read_text()
    a = pd.read_parquet(clean / "instances.parquet").sort_values("instance").reset_index(drop=True)
    b = pd.read_parquet(out / "instances.parquet").sort_values("instance").reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_adaptive_monte_carlo_runs_batches_until_its_budget_and_counts_the_warnings_of_its_failures(tmp_path):
    path = study_file(tmp_path, method="monte-carlo", traffic=False)
    est = reliability_run.run(load_study(path), tmp_path / "mc", quiet=True)[0]
    assert est["method"] == "monte-carlo" and est["evaluations"] == 160
    k = round(est["pf"] * 160)
    assert est["pf_ci95"][0] <= k / 160 <= est["pf_ci95"][1]
    rows = pd.read_parquet(tmp_path / "mc" / "instances.parquet")
    fail = rows[(rows["reliability.estimate"] == "pass") & (rows["reliability.g"] <= 0)]  # each failure once
    assert est["failure_samples"]["n"] == len(fail) == k
    for kind, share in est["failure_warnings"].items():
        assert share == pytest.approx(fail["status"].str.contains(kind, regex=False).mean() if len(fail) else 0.0)


def test_a_random_threshold_is_one_more_coordinate_of_u(tmp_path):
    path = study_file(tmp_path, threshold='{ dist = "normal", mean = 200.0, std = 10.0 }', traffic=False)
    study = load_study(path)
    est = reliability_run.run(study, tmp_path / "out", quiet=True)[0]
    u = reliability_run.read_u(sorted((tmp_path / "out" / "u.parquet").glob("part-*.parquet"))[0])
    assert u.shape[1] == study.layout(0).d + 1
    low = next(d for d in est["drivers"]["inputs"] if d["input"] == "reliability.limit.0.threshold")
    assert low["shift_u"] < 0  # failures come with low capacities


def vict_case(tmp_path: Path, method: str, threshold: float, n: int, max_instances: int, target_cov: float = 0.3):
    text = (ROOT / "studies" / "reliability_p2.toml").read_text()
    text = text.replace('method = "subset"', f'method = "{method}"').replace(
        "threshold = 322.0", f"threshold = {threshold}"
    )
    text = text.replace("samples_per_level = 500", f"samples_per_level = {n}")
    text = re.sub(r"\n(passes_per_year|sites) = [^\n]*", "", text)  # the per-pass estimate only
    text = text.replace("max_instances = 6000", f"target_cov = {target_cov}\nmax_instances = {max_instances}")
    path = tmp_path / f"{method}-{threshold}.toml"
    path.write_text(text)
    return reliability_run.run(load_study(path), tmp_path / path.stem, quiet=True)[0]


@pytest.mark.long
def test_on_the_vict_model_subset_simulation_and_crude_monte_carlo_agree_near_1e_2(tmp_path):
    """About 40 s (result recorded in reports/reliability_vict.md)."""
    sus = vict_case(tmp_path, "subset", 235.0, 500, 6000)
    mc = vict_case(tmp_path, "monte-carlo", 235.0, 500, 3000, target_cov=0.1)
    assert 2e-3 < mc["pf"] < 5e-2 and mc["evaluations"] == 3000
    (a, b), (c, d) = sus["pf_ci95"], mc["pf_ci95"]
    assert a <= d and c <= b  # the intervals overlap


@pytest.mark.long
def test_on_the_vict_model_subset_simulation_reaches_1e_5_with_cov_035_in_6n_evaluations(tmp_path):
    """About 60 s (result recorded in reports/reliability_vict.md)."""
    n = 1500
    est = vict_case(tmp_path, "subset", 380.0, n, 12000)
    assert 3e-6 < est["pf"] < 1e-4 and est["cov"] <= 0.35 and est["evaluations"] <= 6 * n


@pytest.mark.slow
def test_a_reliability_run_on_dask_gives_the_same_estimate_bit_for_bit(finished, tmp_path):
    pytest.importorskip("distributed")
    path, clean, _ = finished
    proc = cli("run", str(path), "--out", str(tmp_path / "dask"), "--dask", "local:2", "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "dask" / reliability_run.RESULT).read_text() == (clean / reliability_run.RESULT).read_text()
    assert_timing(json.loads((tmp_path / "dask" / reliability_run.TIMING).read_text())[0]["timing"])


@pytest.mark.slow
def test_a_swept_reliability_study_gives_a_fragility_curve_in_its_report(tmp_path):
    from vict_mc.reporting.report import make_report

    path = study_file(tmp_path, extra="")
    path.write_text(path.read_text() + '\n[sweep]\n"vehicle.Mw" = [1000.0, 2400.0]\n')
    est = reliability_run.run(load_study(path), tmp_path / "out", quiet=True)
    assert [e["point"]["vehicle.Mw"] for e in est] == [1000.0, 2400.0]
    assert est[1]["pf"] > est[0]["pf"]  # a heavier unsprung mass raises P2 at a dipped joint
    html = make_report(tmp_path / "out")
    md = (html.parent / "report.md").read_text()
    assert "reliability_fragility.png" in md and "reliability_exceedance.png" in md
    assert (html.parent / "reliability_fragility.pdf").exists() and (html.parent / "reliability_estimates.csv").exists()


def test_a_reliability_run_built_in_its_own_process_gives_the_same_estimate(finished, tmp_path):
    path, clean, _ = finished
    reliability_run.run(load_study(path), tmp_path / "serial", quiet=True, build_workers=0)
    assert (tmp_path / "serial" / reliability_run.RESULT).read_text() == (clean / reliability_run.RESULT).read_text()


@pytest.mark.slow
def test_with_only_site_inputs_the_site_year_risk_is_pf_and_with_only_pass_inputs_1_minus_1_minus_pf_to_the_n(tmp_path):
    site = study_file(tmp_path)
    site.write_text(site.read_text().replace("high = 160.0 }", 'high = 160.0, scope = "site" }'))
    e = reliability_run.run(load_study(site), tmp_path / "site", quiet=True)[0]
    assert e["site_year"]["p_exceed"] == e["pf"] and e["site_year"]["p_exceed_ci95"] == e["pf_ci95"]
    assert e["site_year"]["pass_inputs"] == [] and "estimate" not in e["site_year"]
    passes = tmp_path / "passes" / "rel.toml"
    passes.parent.mkdir()
    text = site.read_text().replace(', scope = "site" }', " }").replace("cov = 0.4 }", 'cov = 0.4, scope = "pass" }')
    passes.write_text(text.replace('Kp = { dist = "lognormal", mean = 1.2e8, cov = 0.25, per = "sleeper" }\n', ""))
    e = reliability_run.run(load_study(passes), tmp_path / "pass", quiet=True)[0]
    assert e["site_year"]["pass_inputs"] == ["vehicle.speed_kmh", "irregularity.0.angle_rad"]
    assert e["pf"] > 0 and e["site_year"]["p_exceed"] == pytest.approx(1 - (1 - e["pf"]) ** 1000, rel=1e-12)
    assert e["site_year"]["p_exceed_ci95"] == pytest.approx([1 - (1 - p) ** 1000 for p in e["pf_ci95"]], rel=1e-12)


@pytest.mark.slow
def test_failed_instances_away_from_the_limit_are_flagged_in_reliability_json_and_the_report(tmp_path):
    """Speeds ~ N(50, 25) km/h: about 2 % of the passes are at 0 km/h or less, invalid instances,
    where the limit (high P2: high speeds) is not approached. Level 0 meets them, the chains do
    not: reliability.json flags it and the report says so in a sentence."""
    from vict_mc.reporting.report import make_report

    path = study_file(tmp_path)
    text = path.read_text().replace("passes_per_year = 1000.0\nsites = 50\n", "")
    text = text.replace('{ dist = "truncnorm", mean = 80.0, std = 15.0, low = 30.0, high = 160.0 }',
                        '{ dist = "normal", mean = 50.0, std = 25.0 }')  # fmt: skip
    path.write_text(text.replace("samples_per_level = 40", "samples_per_level = 200").replace("= 160\n", "= 380\n"))
    e = reliability_run.run(load_study(path), tmp_path / "out", quiet=True)[0]
    failed = e["failed_instances"]
    assert failed["k"] > 0 and failed["met_by_chains"] == 0 and failed["away_from_failure"]
    assert failed["p_ci95"][0] <= stats.norm.cdf(-2.0) <= failed["p_ci95"][1]
    rows = pd.read_parquet(tmp_path / "out" / "instances.parquet")
    level0 = rows[rows["reliability.level"] == 0]
    assert failed["k"] == int(level0["status"].str.startswith("invalid: vehicle.speed_kmh").sum())
    md = (make_report(tmp_path / "out").parent / "report.md").read_text()
    assert f"Level 0 met {failed['k']} failed instances in 200" in md and "the chains none" in md


@pytest.mark.slow
def test_a_reliability_run_resumed_with_a_larger_max_instances_continues_to_the_same_estimate(finished, tmp_path):
    path, clean, _ = finished
    short = tmp_path / "short.toml"
    short.write_text(path.read_text().replace("max_instances = 160", "max_instances = 60"))
    e = reliability_run.run(load_study(short), tmp_path / "out", quiet=True)[0]
    assert not e["converged"] and e["evaluations"] == 40  # level 0 only: no budget for a level of chains
    reliability_run.run(load_study(path), tmp_path / "out", quiet=True)
    assert (tmp_path / "out" / reliability_run.RESULT).read_text() == (clean / reliability_run.RESULT).read_text()
    assert (tmp_path / "out" / "study.toml").read_text() == path.read_text()


@pytest.mark.long
def test_on_the_vict_model_the_site_year_risk_agrees_with_a_brute_force_nested_monte_carlo_near_1e_2(tmp_path):
    """About 15-25 minutes on 2 cores (the numbers: reports/site_year_vict.md, by the same code)."""
    import importlib.util

    from vict_mc.running import runner

    spec = importlib.util.spec_from_file_location("site_year_vict", ROOT / "benchmarks" / "site_year_vict.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    path = tmp_path / "site_year.toml"
    path.write_text(bench.study_text(250.0, 10, 500))
    study = load_study(path)
    year = reliability_run.run(study, tmp_path / "run", quiet=True)[0]["site_year"]
    brute = bench.brute_force(study, tmp_path / "brute", 1500, 10, 7, 500, runner.default_build_workers())
    assert 3e-3 < brute["p"] < 5e-2 and year["monotone_check"]["holds"]
    (a, b), (c, d) = year["p_exceed_ci95"], brute["ci"]
    assert a <= d and c <= b  # the intervals overlap


@pytest.mark.slow
def test_a_grid_point_whose_instances_all_fail_stops_the_run_with_one_line_naming_their_status(tmp_path):
    path = study_file(tmp_path)
    # a run that ends before the joint: every instance is warned "defect not reached", no P2
    path.write_text(path.read_text().replace("margin_m = 3.0", "margin_m = 3.0\nrun_distance_m = 1.0"))
    proc = cli("run", str(path), "--out", str(tmp_path / "out"), "--quiet")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr[-2000:]
    assert "level 0: more than 36 of 40 values are +inf or NaN" in proc.stderr
    assert "the most common status of its instances: 'warning: defect not reached' (40 of them)" in proc.stderr

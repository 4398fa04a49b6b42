"""Reliability analysis of a study (``[reliability]``): limit states parsed with one-line errors,
a deterministic and resumable subset simulation on the VICT model, each stored instance
reproducible from its u, a random threshold as one more coordinate, and risk per year."""

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from vict_mc import faults
from vict_mc.design.limits import Limit, ReliabilitySpec
from vict_mc.design.study import StudyError, load_study
from vict_mc.engine.batch import run_models
from vict_mc.engine.metrics import instance_metrics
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
{extra}
[[reliability.limit]]
metric = "p2_kN"
threshold = {threshold}
"""


def study_file(tmp_path: Path, method: str = "subset", threshold: str = "200.0", extra: str = "") -> Path:
    p = tmp_path / "rel.toml"
    p.write_text(textwrap.dedent(STUDY.format(method=method, threshold=threshold, extra=extra)))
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


def test_the_series_margin_fails_exactly_when_a_limit_is_exceeded():
    spec = ReliabilitySpec((Limit("p1_kN", 300.0), Limit("p2_kN", Distribution("uniform", {"low": 150, "high": 250}))))
    metrics = {"p1_kN": np.array([290.0, 310.0, 200.0, np.nan]), "p2_kN": np.array([190.0, 100.0, 240.0, 100.0])}
    u_cap = np.array([[0.0], [0.0], [0.0], [0.0]])  # the threshold's median: 200 kN
    g = spec.margin(metrics, u_cap)
    np.testing.assert_allclose(g[:3], [min(1 - 290 / 300, 1 - 190 / 200), 1 - 310 / 300, 1 - 240 / 200])
    assert list(g[:3] <= 0) == [False, True, True] and math.isnan(g[3])


def test_risk_per_year_is_one_minus_the_chance_of_no_exceedance_in_n_passes():
    from decimal import Decimal, localcontext

    r = reliability_run.per_year(1e-5, (5e-6, 2e-5), 5e4)
    with localcontext() as ctx:  # the exact value, to 40 digits
        ctx.prec = 40
        exact = float(1 - (1 - Decimal("1e-5")) ** 50000)
    assert r["p_exceed_year"] == pytest.approx(exact, rel=1e-13)
    assert r["return_period_years"] == pytest.approx(2.0) and r["return_period_years_ci95"] == pytest.approx([1, 4])
    assert r["p_exceed_year_ci95"][0] < r["p_exceed_year"] < r["p_exceed_year_ci95"][1]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rel")
    path = study_file(tmp)
    est = reliability_run.run(load_study(path), tmp / "out", quiet=True)
    return path, tmp / "out", est


def test_a_subset_run_writes_its_estimate_with_levels_per_year_and_drivers(finished):
    _, out, _ = finished
    e = json.loads((out / reliability_run.RESULT).read_text())[0]
    assert e["method"] == "subset_simulation" and 0 < e["pf"] < 0.5 and e["evaluations"] <= 160
    lo, hi = e["pf_ci95"]
    assert lo < e["pf"] < hi and e["beta"] == pytest.approx(-stats.norm.ppf(e["pf"]))
    assert e["levels"][-1]["threshold_p2_kN"] == pytest.approx(200.0)
    assert all(a["threshold_p2_kN"] < b["threshold_p2_kN"] for a, b in zip(e["levels"], e["levels"][1:], strict=False))
    assert e["per_year"]["passes_per_year"] == 1000.0
    top = e["drivers"]["inputs"][0]
    assert top["input"] == "irregularity.0.angle_rad" and top["shift_u"] > 0  # a deeper dip makes P2 large
    assert top["failure_mean"] > top["prior_median"]
    assert [b["block"] for b in e["drivers"]["blocks"]] == ["track.Kp"]
    rows = pd.read_parquet(out / "instances.parquet")
    assert len(rows) == e["evaluations"] and rows["instance"].is_unique
    assert set(rows["reliability.level"]) == set(range(len(e["levels"])))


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
    for stage in ("batch:0:L0-S0", "batch:0:L1-S2", "batch:0:L1-S8", "end-of-nothing"):
        proc = cli("run", str(path), "--out", str(out), "--quiet", env={faults.KILL_ENV: stage})
        expect = 0 if stage == "end-of-nothing" else -signal.SIGKILL
        assert proc.returncode == expect, (stage, proc.stderr[-1500:])
    assert (out / reliability_run.RESULT).read_text() == (clean / reliability_run.RESULT).read_text()
    a = pd.read_parquet(clean / "instances.parquet").sort_values("instance").reset_index(drop=True)
    b = pd.read_parquet(out / "instances.parquet").sort_values("instance").reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_adaptive_monte_carlo_runs_batches_until_its_budget(tmp_path):
    est = reliability_run.run(load_study(study_file(tmp_path, method="monte-carlo")), tmp_path / "mc", quiet=True)[0]
    assert est["method"] == "monte_carlo" and est["evaluations"] == 160
    k = round(est["pf"] * 160)
    assert est["pf_ci95"][0] <= k / 160 <= est["pf_ci95"][1]


def test_a_random_threshold_is_one_more_coordinate_of_u(tmp_path):
    path = study_file(tmp_path, threshold='{ dist = "normal", mean = 200.0, std = 10.0 }')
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

"""`vict-mc report` on a small real run: every file, and an HTML page a browser opens."""

import json
import re
import shutil
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from vict_mc.cli import main
from vict_mc.numerics import stats
from vict_mc.reporting import figcheck

STUDY = """
[study]
name = "rep"
seed = 3
instances = 24
design = "latin-hypercube"
[vehicle]
preset = "C62A"
speed_kmh = { dist = "uniform", low = 60.0, high = 120.0 }
[track]
preset = "zhai1997"
Kp = { dist = "lognormal", mean = 1.2e8, cov = 0.3 }
[solver]
margin_m = 3.0
[[irregularity]]
kind = "dipped_joint"
angle_rad = { dist = "uniform", low = 0.005, high = 0.03 }
position_m = 1.5
[report]
limits = { p2_kN = [150.0, 1000.0] }
"""


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rep")
    path = tmp / "s.toml"
    path.write_text(textwrap.dedent(STUDY))
    assert main(["run", str(path), "--out", str(tmp / "run"), "--quiet"]) == 0
    assert main(["report", str(tmp / "run"), "--out", str(tmp / "report")]) == 0
    return tmp / "report"


def test_every_file_is_written(report_dir):
    for name in ("report.md", "report.html", "summary.csv", "exceedance.csv", "return_levels.csv", "along_rail.csv",
                 "sensitivity_p1_kN.csv", "sensitivity_p2_kN.csv", "convergence_p2_kN.csv"):  # fmt: skip
        assert (report_dir / name).stat().st_size > 0, name
    for stem in ("distributions", "exceedance", "convergence", "extremes", "tornado", "scatter", "along_rail"):
        assert (report_dir / f"{stem}.png").stat().st_size > 0 and (report_dir / f"{stem}.pdf").exists(), stem


def test_exceedance_rows_and_zero_count_upper_bound(report_dir):
    e = pd.read_csv(report_dir / "exceedance.csv")
    none = e[e["limit"] == 1000.0]
    assert (none["k"] == 0).all() and (none["hi_95"] > 0).all() and (none["p_hat"] == 0).all()
    assert set(e["method"]) == {"wilson", "clopper-pearson"}


def test_speed_and_angle_drive_p2(report_dir):
    s = pd.read_csv(report_dir / "sensitivity_p2_kN.csv")
    top = set(s.sort_values("prcc", key=abs, ascending=False)["input"].head(2))
    assert top == {"vehicle.speed_kmh", "irregularity.0.angle_rad"}, s


def test_sensitivity_table_carries_bootstrap_bounds_around_each_prcc(report_dir):
    s = pd.read_csv(report_dir / "sensitivity_p2_kN.csv").dropna(subset=["prcc"])
    assert len(s) >= 2
    assert (s["prcc_boot_lo"] < s["prcc"]).all() and (s["prcc"] < s["prcc_boot_hi"]).all()
    assert "percentile bootstrap" in (report_dir / "report.md").read_text()


def test_html_opens_in_headless_chromium(report_dir):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("Chromium is not installed here (.ci/run installs it)")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={report_dir / '.chromium'}", "--enable-logging=stderr", "--v=0"]  # fmt: skip
    url = (report_dir / "report.html").resolve().as_uri()
    res = subprocess.run([exe, *flags, "--dump-dom", url], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Report: rep" in res.stdout and res.stdout.count("<img") >= 7
    console = [line for line in res.stderr.splitlines() if "CONSOLE" in line or "Uncaught" in line]
    assert not console, console
    pdf = report_dir / "printed.pdf"  # and it prints: pages of A4 from the page's print style
    res = subprocess.run([exe, *flags, "--no-pdf-header-footer", f"--print-to-pdf={pdf}", url], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert res.returncode == 0 and len(re.findall(rb"/Type\s*/Page[^s]", pdf.read_bytes())) >= 3, res.stderr[-2000:]


@pytest.mark.slow
def test_sobol_indices_for_a_saltelli_design(tmp_path):
    study = tmp_path / "sobol.toml"
    text = STUDY.replace('instances = 24\ndesign = "latin-hypercube"', 'instances = 8\ndesign = "saltelli"')
    study.write_text(textwrap.dedent(text.replace('Kp = { dist = "lognormal", mean = 1.2e8, cov = 0.3 }\n', "")))
    assert main(["run", str(study), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    assert len(pd.read_parquet(tmp_path / "run" / "instances.parquet")) == 8 * (2 + 2)
    assert main(["report", str(tmp_path / "run"), "--out", str(tmp_path / "report")]) == 0
    s = pd.read_csv(tmp_path / "report" / "sobol_p2_kN.csv")
    assert set(s["input"]) == {"vehicle.speed_kmh", "irregularity.0.angle_rad"}
    assert s[["S1", "ST"]].notna().all().all()


@pytest.mark.slow
def test_sweep_reports_every_metric_with_bands(tmp_path):
    study = tmp_path / "sweep.toml"
    text = STUDY.replace("instances = 24", "instances = 4").replace(
        'speed_kmh = { dist = "uniform", low = 60.0, high = 120.0 }', "speed_kmh = 80.0"
    )
    study.write_text(textwrap.dedent(text) + '[sweep]\n"vehicle.speed_kmh" = [40, 100]\n')
    assert main(["run", str(study), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    assert main(["report", str(tmp_path / "run"), "--out", str(tmp_path / "report")]) == 0
    s = pd.read_csv(tmp_path / "report" / "sweep_summary.csv")
    assert sorted(set(s["vehicle.speed_kmh"])) == [40, 100] and (s["n"] + s["n_missing"] == 4).all()
    # the force quantiles start 0.1 s in (load_stats.QUANTILE_SKIP_S): the 100 km/h runs end before
    short = s["metric"].isin(["force_q99_kN", "force_q999_kN"]) & (s["vehicle.speed_kmh"] == 100)
    assert (s.loc[~short, "n"] == 4).all() and (s.loc[short, "n_missing"] == 4).all()
    for group in ("forces", "accelerations", "deflections", "times"):  # one figure a metric group
        assert (tmp_path / "report" / f"sweep_{group}.png").exists(), group
    shown = figcheck.read(tmp_path / "report" / "sweep_forces.png")
    assert {"P1 force", "P2 force", "peak subgrade force"} <= set(shown["legends"][0]["texts"])
    assert not list((tmp_path / "report").glob("sweep_*_kN.png"))  # no figure a metric
    p2 = s[s["metric"] == "p2_kN"].set_index("vehicle.speed_kmh")["mean"]
    assert p2[100] > p2[40]


@pytest.mark.slow
def test_a_study_without_random_inputs_reports_its_cases_not_statistics_over_them(tmp_path):
    """The quickstart sweeps Kp over two values, nothing random: a quantile over its two
    instances would mix two tracks. Its report lists the instances and the sleepers' rail-seat
    peaks along the rail instead."""
    root = Path(__file__).resolve().parents[1]
    assert main(["run", str(root / "studies" / "quickstart.toml"), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    assert main(["report", str(tmp_path / "run"), "--out", str(tmp_path / "report"), "--quiet"]) == 0
    text = (tmp_path / "report" / "report.md").read_text()
    assert "## Every case" in text and "## Distributions" not in text and "## Sensitivity" not in text
    assert "## Every metric" not in text and "## Against the swept inputs" not in text  # one compact table
    assert "No input is random" in text.split("## Contents")[0]  # said in the headline
    cases = pd.read_csv(tmp_path / "report" / "instances.csv")
    stored = pd.read_parquet(tmp_path / "run" / "instances.parquet").sort_values("instance")
    np.testing.assert_array_equal(cases["p2_kN"].round(3), stored["p2_kN"].round(3))  # the table's 4 digits
    assert (tmp_path / "report" / "along_rail.png").exists()
    pngs = sorted(p.name for p in (tmp_path / "report").glob("*.png"))
    assert pngs == ["along_rail.png", "sweep_accelerations.png", "sweep_deflections.png", "sweep_forces.png",
                    "sweep_times.png"]  # 5 figures, not one of 2 points a metric  # fmt: skip


# ---------------------------------------------------------------- a synthetic run (no simulation)

SYNTHETIC = """
[study]
name = "synthetic"
seed = 5
instances = {instances}
design = "{design}"
[vehicle]
preset = "C62A"
speed_kmh = {{ dist = "uniform", low = 60.0, high = 120.0 }}
[track]
preset = "zhai1997"
{kp}
[[irregularity]]
kind = "dipped_joint"
angle_rad = {{ dist = "uniform", low = 0.005, high = 0.03 }}
position_m = 1.5
[report]
limits = {{ p2_kN = [150.0, 1000.0] }}
"""
FAILED = {0: "diverged at t = 0.012000 s (step 240)", 1: "diverged at t = 0.020000 s (step 400)",
          2: "invalid: track.Kp: must be positive", 3: "warning: time step near the stability limit",
          4: "warning: energy drift 2 %"}  # fmt: skip


def _quick_save(fig, stem, **_):
    """style.save at 10 dpi and without the PDF: these tests check numbers, not figures (what the
    figure shows is in ``stem.json``)."""
    from vict_mc.reporting import style

    fig.savefig(stem.with_suffix(".png"), dpi=10)
    stem.with_suffix(".pdf").touch()
    stem.with_suffix(".json").write_text(json.dumps(style.describe(fig)))


def _synthetic_run(
    tmp_path, monkeypatch, design="latin-hypercube", instances=64, kp=True, report_lines="", track_lines="", extra=None
):
    """Make the report of a made-up run: the study's own design table, metrics from a formula,
    some failed and warned instances (warned ones with absurd values that must not count), an ok
    instance with a NaN P2 and one with an infinite P1."""
    from vict_mc.design.study import load_study
    from vict_mc.engine.metrics import METRIC_COLUMNS
    from vict_mc.reporting import report

    path = tmp_path / "s.toml"
    kp_line = 'Kp = { dist = "lognormal", mean = 1.2e8, cov = 0.3 }' if kp else ""
    path.write_text(
        SYNTHETIC.format(instances=instances, design=design, kp=kp_line + "\n" + track_lines) + report_lines
    )
    study = load_study(path)
    df = study.design_table.copy()
    noise = np.random.default_rng(0).normal(size=len(df))
    v, a = df["vehicle.speed_kmh"], df["irregularity.0.angle_rad"]
    kp_term = 1e-7 * df["track.Kp"] if kp else 0.0
    df["p2_kN"] = 60 + 0.8 * v + 2000 * a + kp_term + 3 * noise
    df["p1_kN"] = df["p2_kN"] * 1.2
    df["force_max_kN"] = df["p1_kN"] + 5
    if kp:  # a per-sleeper summary equal to the scalar input up to one ulp
        df["track.Kp_mean_N_m"] = df["track.Kp"] * (1 + np.finfo(float).eps * (df.index % 3 - 1))
    for c in METRIC_COLUMNS:
        df[c] = df.get(c, np.nan)
    df["impact_wheel"] = 0
    if extra is not None:
        extra(df)
    df["status"] = [FAILED.get(i, "ok") for i in df["instance"]]
    bad = df["status"].str.startswith(("diverged", "invalid"))
    df.loc[bad, ["p1_kN", "p2_kN", "force_max_kN"]] = np.nan
    df.loc[df["status"].str.startswith("warning"), ["p1_kN", "p2_kN", "force_max_kN"]] = 1e5
    df.loc[5, "p2_kN"], df.loc[6, "p1_kN"] = np.nan, np.inf
    with monkeypatch.context() as patched:  # only for this report (a module fixture's would outlive it)
        patched.setattr(report, "load_run", lambda run_dir: (study, df))
        patched.setattr(report.style, "save", _quick_save)
        report.make_report(tmp_path / "run", tmp_path / "report", workers=1)
    return tmp_path / "report", study, df


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    try:
        yield _synthetic_run(tmp_path_factory.mktemp("syn"), mp)
    finally:
        mp.undo()


def _used(df, metric):
    """The values a statistic may use: ok instances with a finite value."""
    x = df.loc[df["status"] == "ok", metric].to_numpy(dtype=float)
    return x[np.isfinite(x)]


@pytest.mark.slow
def test_report_headline_quantile_intervals_are_the_order_statistic_ones(synthetic):
    out, _, df = synthetic
    assert not (out / "summary_bootstrap.csv").exists()
    shown = pd.read_csv(out / "summary_quantile_intervals.csv").set_index("metric")
    x = _used(df, "p2_kN")
    s = stats.summary(pd.DataFrame({"m": x}), ["m"]).loc["m"]

    def f(v):  # a bound the sample cannot give is a dash, not "nan"
        return f"{v:.4g}" if np.isfinite(v) else "–"

    for q in ("q0.5", "q0.9", "q0.95"):
        assert shown.loc["p2_kN", q] == f"{f(s[q])} [{f(s[q + '_lo'])}, {f(s[q + '_hi'])}]"
    assert shown.loc["p2_kN", "q0.95"].endswith("–]")  # 58 values cannot bound the 95 % quantile from above
    # order statistics: the bounds are observations (the percentile bootstrap's are not, in general)
    lo, hi = (float(b) for b in shown.loc["p2_kN", "q0.9"].split("[")[1].rstrip("]").split(","))
    assert np.min(np.abs(x - lo)) <= 5e-4 * abs(lo) and np.min(np.abs(x - hi)) <= 5e-4 * abs(hi)
    assert "order-statistic" in (out / "report.md").read_text()


def test_report_counts_failed_and_warned_instances_beside_every_estimate(synthetic):
    out, _, df = synthetic
    md = (out / "report.md").read_text()
    assert "64 instances: 59 ok, 2 warned, 3 failed" in md
    summ = pd.read_csv(out / "summary.csv").set_index("metric")
    assert (summ[["n_failed", "n_warned"]] == [3, 2]).all().all()
    assert summ.loc["p2_kN", "n_nonfinite"] == 1 and summ.loc["p1_kN", "n_nonfinite"] == 1
    assert summ.loc["p2_kN", "n"] == 58 and summ.loc["p2_kN", "max"] < 1e5  # warned values left out
    e = pd.read_csv(out / "exceedance.csv")
    row = e[(e["limit"] == 150.0) & (e["method"] == "clopper-pearson")].iloc[0]
    k = int((_used(df, "p2_kN") > 150.0).sum())
    assert (row["k"], row["n"], row["n_failed"], row["n_warned"], row["n_nonfinite"]) == (k, 58, 3, 2, 1)
    assert row["p_worst"] == pytest.approx((k + 3 + 2 + 1) / 64)
    ci = sps.binomtest(k + 6, 64).proportion_ci(confidence_level=0.95, method="exact")
    assert row["hi_95_worst"] == pytest.approx(ci.high) and row["hi_95_worst"] > row["hi_95"]
    rl = pd.read_csv(out / "return_levels.csv")
    assert (rl[["n_failed", "n_warned"]] == [3, 2]).all().all()
    assert set(rl.loc[rl["metric"] == "p2_kN", "n_nonfinite"]) == {1}
    sens = pd.read_csv(out / "sensitivity_p2_kN.csv")
    assert (sens["n"] == 58).all() and (sens["n_missing"] == 6).all() and (sens["n_failed"] == 3).all()
    conv = pd.read_csv(out / "convergence_p2_kN.csv")
    assert conv["n"].iloc[-1] == 58 and (conv["n_missing"] == 6).all()


def test_report_survives_non_finite_metrics_in_ok_rows(synthetic):
    out, _, df = synthetic
    md = (out / "report.md").read_text()
    assert "Non-finite values left out: P1 force (`p1_kN`) 1, P2 force (`p2_kN`) 1" in md
    summ = pd.read_csv(out / "summary.csv").set_index("metric")
    assert np.isfinite(summ.loc["p1_kN", ["mean", "max", "q0.5"]]).all()
    assert summ.loc["p1_kN", "mean"] == pytest.approx(_used(df, "p1_kN").mean())


def test_report_prcc_with_a_per_sleeper_mean_that_repeats_a_scalar_input(synthetic):
    out, _, _ = synthetic
    s = pd.read_csv(out / "sensitivity_p2_kN.csv", keep_default_na=False).set_index("input")
    assert "spanned by track.Kp" in s.loc["track.Kp_mean_N_m", "note"]
    assert s.loc["track.Kp_mean_N_m", "prcc"] == ""  # NaN, written empty
    assert float(s.loc["track.Kp", "prcc"]) > 0.5 and float(s.loc["track.Kp", "prcc_p"]) < 1e-3


def test_report_extreme_values_use_profile_likelihood(synthetic):
    out, _, df = synthetic
    rl = pd.read_csv(out / "return_levels.csv")
    fit = stats.fit_extremes(_used(df, "p2_kN"), kind="gev")
    mine = rl[rl["metric"] == "p2_kN"]
    within = fit["return_levels"][fit["return_levels"]["return_period"] <= 10 * fit["n"]]
    assert len(within) < len(fit["return_levels"])  # the 1000-instance level of ~60 values is left out
    cols = ["level", "lo", "hi"]
    np.testing.assert_allclose(mine[cols].to_numpy(), within[cols].to_numpy(), rtol=1e-9)
    assert list(mine["extrapolated"]) == list(mine["return_period_instances"] > fit["n"])
    assert "profile-likelihood" in (out / "report.md").read_text()


@pytest.mark.slow
def test_report_sobol_drops_incomplete_groups_and_says_what_is_shared(tmp_path, monkeypatch):
    out, study, df = _synthetic_run(tmp_path, monkeypatch, design="saltelli", instances=16, kp=False)
    assert len(df) == 16 * 4 and list(study.random) == ["vehicle.speed_kmh", "irregularity.0.angle_rad"]
    s = pd.read_csv(out / "sobol_p2_kN.csv")
    # instances 0-6 are failed, warned or non-finite for p2: groups 0-5 (rows 0-5 of A) are dropped
    assert (s["n"] == 10).all() and (s["n_missing"] == 6).all()
    assert s[["S1", "ST"]].notna().all().all()
    md = (out / "report.md").read_text()
    assert "each AB_i row takes its A row's" in md and "10 of 16 design groups" in md


@pytest.mark.slow
def test_report_metrics_choose_what_gets_distributions_extremes_and_sensitivity(tmp_path, monkeypatch):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()

    def shown(out, stem):  # the x axis labels of the figure's panels
        return [ax["x"]["label"] for ax in json.loads((out / f"{stem}.json").read_text())["axes"]]

    out, _, _ = _synthetic_run(tmp_path / "a", monkeypatch, instances=32)
    assert "P2 force [kN]" in shown(out, "distributions")
    chosen = 'metrics = ["force_max_kN"]\n'
    out, study, _ = _synthetic_run(tmp_path / "b", monkeypatch, instances=32, report_lines=chosen)
    assert study.report["metrics"] == ["force_max_kN"]
    assert shown(out, "distributions") == ["peak wheel/rail force [kN]"]
    assert set(pd.read_csv(out / "return_levels.csv")["metric"]) == {"force_max_kN"}
    assert not (out / "sensitivity_p2_kN.csv").exists() and (out / "sensitivity_force_max_kN.csv").exists()
    assert "p2_kN" in pd.read_csv(out / "summary.csv")["metric"].tolist()  # the summary keeps every metric


@pytest.mark.slow
def test_sensitivity_leaves_out_summaries_that_are_functions_of_other_inputs(tmp_path, monkeypatch):
    """The ballast pyramid's mean mass follows from the (random) density, the sleeper count from the
    spacing: neither is an input of its own, so neither gets a PRCC (they once got +-0.23)."""

    def derived(df):
        df["track.Mb_mean_kg"] = 0.2 * df["track.ballast_density_kg_m3"]
        df["track.sleepers"] = 40 + df.index % 3

    density = 'ballast_density_kg_m3 = { dist = "normal", mean = 1800.0, std = 120.0 }'
    out, _, _ = _synthetic_run(tmp_path, monkeypatch, instances=32, track_lines=density, extra=derived)
    rows = pd.read_csv(out / "sensitivity_p2_kN.csv")["input"].tolist()
    assert "track.ballast_density_kg_m3" in rows and "track.Kp" in rows
    assert "track.Mb_mean_kg" not in rows and "track.sleepers" not in rows
    assert (
        "Left out as functions of other inputs: `track.Mb_mean_kg`, `track.sleepers`" in (out / "report.md").read_text()
    )


def test_report_lists_every_random_input_with_its_distribution(synthetic):
    out, study, _ = synthetic
    table = pd.read_csv(out / "random_inputs.csv").set_index("input")
    assert list(table.index) == list(study.random)  # scalar inputs only in this study
    assert table.loc["vehicle.speed_kmh", "distribution"] == "uniform low = 60, high = 120"
    assert table.loc["track.Kp", "distribution"] == "lognormal mean = 1.2e+08, cov = 0.3"
    assert (table["u_coordinates"] == 1).all() and "## Random inputs" in (out / "report.md").read_text()


@pytest.mark.slow
def test_sensitivity_of_the_rail_seat_force_takes_the_governing_sleepers_own_inputs(tmp_path, monkeypatch):
    """A made-up run whose largest rail-seat force follows the governing sleeper's own Kp and
    void: the local analysis ranks those first, the P1/P2 analyses do not take them, and the
    text says where they come from."""

    def local(df):
        rng = np.random.default_rng(5)
        df["governing.Kp_N_m"] = 1.2e8 * rng.lognormal(0.0, 0.3, len(df))
        df["governing.spacing_before_m"] = rng.normal(0.545, 0.02, len(df))
        df["governing.spacing_after_m"] = rng.normal(0.545, 0.02, len(df))
        df["governing.damaged"] = 0.0
        df["governing.voided"] = (rng.random(len(df)) < 0.3).astype(float)
        df["rail_seat_force_max_kN"] = 60 + 2e-7 * df["governing.Kp_N_m"] - 15 * df["governing.voided"]
        df["rail_seat_force_max_kN"] += rng.normal(0, 1, len(df))

    out, _, _ = _synthetic_run(tmp_path, monkeypatch, instances=48, extra=local)
    s = pd.read_csv(out / "sensitivity_local_rail_seat_force_max_kN.csv")
    assert set(s["input"].head(2)) == {"governing.Kp_N_m", "governing.voided"}, s
    assert "governing.damaged" not in set(s["input"])  # constant: not an input here
    assert not any(c.startswith("governing.") for c in pd.read_csv(out / "sensitivity_p2_kN.csv")["input"])
    text = (out / "report.md").read_text()
    assert "governing sleeper's own inputs" in text and "`governing.Kp_N_m`" in text
    panels = json.loads((out / "tornado.json").read_text())["axes"]
    assert panels[-1]["x"]["label"] == "partial rank correlation with peak rail-seat force, any sleeper [–]"
    assert "governing sleeper's pad stiffness" in panels[-1]["y"]["ticks"]


# ---------------------------------------------------------------- what a reader meets first


def test_the_report_opens_with_the_question_and_its_answers_with_intervals(report_dir):
    """Before the contents: what the study asks, P1's and P2's median and 99 % quantile with the
    order-statistic intervals of the summary, and the exceedance of every [report] limits value."""
    md = (report_dir / "report.md").read_text()
    head = md.split("## Contents")[0]
    assert "**The question.**" in head and "**The answers**" in head and "**The run.** 24 instances" in head
    full = pd.read_csv(report_dir / "summary_with_intervals.csv").set_index("metric")
    for m in ("p1_kN", "p2_kN"):
        r = full.loc[m]
        assert f"{r['q0.5']:.4g} [{r['q0.5_lo']:.4g}, {r['q0.5_hi']:.4g}]" in head, m
    e = pd.read_csv(report_dir / "exceedance.csv")
    cp = e[(e["method"] == "clopper-pearson") & (e["limit"] == 150.0)].iloc[0]
    assert f"{cp['k']} of {cp['n']}" in head and "per instance" in head
    assert "99.9 % quantile is not stated" in head  # 24 values cannot bound it
    sections = re.findall(r"^## (.+)$", md.split("## Contents")[1], flags=re.M)
    for i, title in enumerate(sections, 1):  # the contents list links every section
        anchor = re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-")
        assert f"{i}. [{title}](#{anchor})" in md and f'id="{anchor}"' in (report_dir / "report.html").read_text()


def test_the_along_the_rail_table_is_the_quantiles_of_supports_parquet(report_dir):
    """along_rail.csv, and reporting.along_rail of vm.open_run(...).supports, are each sleeper's
    median and 99 % quantile over the ok instances, computed here straight from the Parquet file."""
    import vict_mc as vm
    from vict_mc.reporting import along_rail

    sup = pd.read_parquet(report_dir.parent / "run" / "supports.parquet")
    ok = pd.read_parquet(report_dir.parent / "run" / "instances.parquet").query("status == 'ok'")["instance"]
    sup = sup[sup["instance"].isin(ok)]
    table = pd.read_csv(report_dir / "along_rail.csv").set_index("sleeper")
    for col in ("rail_seat_force_max_kN", "sleeper_displacement_max_mm", "ballast_force_max_kN"):
        for q in (0.5, 0.99):
            direct = sup.groupby("sleeper")[col].quantile(q)
            np.testing.assert_allclose(table[f"{col}_q{q:g}"], direct.loc[table.index], rtol=1e-12)
    # every ok instance that has the sleeper (the run, and so the rail, is longer at higher speed)
    assert (table["n"] == sup.groupby("sleeper")["instance"].nunique().loc[table.index]).all()
    assert table["n"].max() == len(ok)
    api = along_rail(vm.open_run(report_dir.parent / "run").supports, ok).set_index("sleeper")
    pd.testing.assert_frame_equal(api, table, check_exact=False, rtol=1e-12, check_dtype=False)
    assert "along_rail.png" in (report_dir / "report.md").read_text()


EXTERNAL = re.compile(r"""(?:src|href|action|poster|data)\s*=\s*["']?\s*(?:https?:)?//|url\(\s*["']?\s*(?:https?:)?//"""
                      r"""|@import|<script|<link""", re.I)  # fmt: skip
"""Anything that would make a page fetch from elsewhere (or run a script)."""


def _external(html: str) -> list[str]:
    return EXTERNAL.findall(html)


def test_no_report_page_loads_anything_from_elsewhere(report_dir):
    """This report's page and every committed one: no http(s) resource, no script, no link
    element, no CSS import; the figures are embedded."""
    html = (report_dir / "report.html").read_text()
    assert not _external(html) and html.count('src="data:image/png;base64,') >= 7
    assert _external('<img src="https://example.org/a.png">') and _external("<style>@import url(//x/y.css)</style>")
    committed = sorted((Path(__file__).resolve().parents[1] / "reports").glob("*/report.html"))
    assert committed
    for page in committed:
        assert not _external(page.read_text()), page


def test_an_unfinished_run_is_reported_as_k_of_n_and_not_stratified():
    from vict_mc.reporting.run_data import Completeness

    done = Completeness(done=144, total=256, chunk_size=16, missing=list(range(9, 16)), design="latin-hypercube")
    first, second = done.notes()
    assert first.startswith("Unfinished run: 144 of 256 instances. Chunks 9-15 of 16")
    assert "not a latin-hypercube design of 144" in second
    assert Completeness(256, 256, 16).notes() == []
    assert len(Completeness(144, 256, 16, list(range(9, 16)), "monte-carlo").notes()) == 1  # nothing to unbalance


KILLED = """
[study]
name = "killed"
seed = 5
instances = 6
design = "latin-hypercube"
chunk_size = 2
[vehicle]
preset = "C62A"
speed_kmh = { dist = "uniform", low = 60.0, high = 120.0 }
[track]
preset = "zhai1997"
[solver]
margin_m = 3.0
[[irregularity]]
kind = "dipped_joint"
angle_rad = { dist = "uniform", low = 0.005, high = 0.03 }
position_m = 1.0
"""


@pytest.mark.slow
def test_the_report_of_a_killed_run_says_k_of_n_first_and_in_its_exit_message(tmp_path, capsys):
    """A run killed after its first chunk (of three) keeps 2 of its 6 instances; its report
    still writes, says "2 of 6 instances" and which chunks are missing in its first lines, and so
    does `vict-mc report` on stderr."""
    import os
    import sys

    from vict_mc import faults

    study = tmp_path / "killed.toml"
    study.write_text(textwrap.dedent(KILLED))
    env = {**os.environ, faults.KILL_ENV: "chunk:1"}
    cmd = [sys.executable, "-m", "vict_mc", "run", str(study), "--out", str(tmp_path / "run"), "--quiet"]
    proc = subprocess.run([*cmd, "--build-workers", "0"], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and len(pd.read_parquet(tmp_path / "run" / "instances.parquet")) == 2
    assert main(["report", str(tmp_path / "run"), "--out", str(tmp_path / "report"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "vict-mc: warning: Unfinished run: 2 of 6 instances. Chunks 1-2 of 3" in err
    assert "not a latin-hypercube design of 2" in err
    md = (tmp_path / "report" / "report.md").read_text()
    top = md.splitlines()[:4]
    assert any("Unfinished run: 2 of 6 instances" in line for line in top), top
    assert "**The run.** 2 of 6 instances (unfinished)" in md
    html = (tmp_path / "report" / "report.html").read_text()
    assert html.index("Unfinished run: 2 of 6 instances") < html.index("<nav")

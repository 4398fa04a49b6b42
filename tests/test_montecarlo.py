"""Monte-Carlo studies: determinism across chunking and threads, resume after SIGKILL,
failures that stay local, rerun, and bad study files."""

import copy
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pandas as pd
import pytest
from helpers import assert_timing

from vict_mc.cli import main
from vict_mc.design.study import StudyError, load_study
from vict_mc.running import runner

MC = """
[study]
name = "mc-small"
seed = 7
instances = {n}
design = "{design}"

[vehicle]
preset = "C62A"
speed_kmh = {{ dist = "uniform", low = 60.0, high = 120.0 }}

[track]
preset = "zhai1997"
spacing_m = {{ dist = "normal", mean = 0.545, std = 0.02, per = "sleeper" }}
ballast_density_kg_m3 = {{ dist = "normal", mean = 1800.0, std = 100.0 }}

[track.damaged_fastenings]
count = {{ dist = "integers", low = 0, high = 4 }}
stiffness_factor = 0.05
near_m = 1.5

[solver]
margin_m = 3.0

[[irregularity]]
kind = "dipped_joint"
angle_rad = {{ dist = "uniform", low = 0.005, high = 0.03 }}
position_m = 1.5

[[irregularity]]
kind = "random_profile"
spectrum = "fra-5"
wavelength_m = [1.0, 30.0]
"""


def study_file(tmp_path, n=10, design="latin-hypercube", extra="", name="mc.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(MC.format(n=n, design=design)) + extra)
    return p


def table(out):
    return pd.read_parquet(out / "instances.parquet").sort_values("instance").reset_index(drop=True)


def supports_table(out):
    return pd.read_parquet(out / "supports.parquet").sort_values(["instance", "sleeper"]).reset_index(drop=True)


@pytest.mark.slow
def test_same_numbers_whatever_the_chunk_size_and_threads(tmp_path):
    study = load_study(study_file(tmp_path))
    a = runner.run(study, tmp_path / "a", chunk_size=5, threads=1, quiet=True)
    b = runner.run(study, tmp_path / "b", chunk_size=16, threads=2, quiet=True)
    c = runner.run(study, tmp_path / "c", chunk_size=2, threads=2, quiet=True, build_workers=3)
    assert len(a) == 10 and set(a["status"]) == {"ok"}
    pd.testing.assert_frame_equal(a, b)
    pd.testing.assert_frame_equal(a, c)  # chunks built by three processes, out of turn
    sup = [supports_table(tmp_path / k) for k in "abc"]  # and every sleeper's peaks
    pd.testing.assert_frame_equal(sup[0], sup[1])
    pd.testing.assert_frame_equal(sup[0], sup[2])
    assert a["vehicle.speed_kmh"].nunique() == 10 and a["track.spacing_std_m"].nunique() == 10


def test_a_run_that_waited_for_its_builds_suggests_more_build_processes():
    def slow_builds():  # the run's process waits 0.05 s for each chunk
        for c in range(5):
            time.sleep(0.05)
            yield c

    waits = runner.BuildWaits()
    assert list(waits.timed(slow_builds())) == list(range(5))
    assert 0.149 < waits.waited <= waits.run_s  # chunks 2-4 counted (a loaded machine sleeps longer)
    assert "--build-workers 2" in waits.hint(1, cores=4, min_run_s=0.0)
    assert waits.hint(4, cores=4, min_run_s=0.0) is None  # no cores to spare
    assert waits.hint(1, cores=4) is None  # too short a run to matter
    fed = runner.BuildWaits()  # builds ready at once; the kernel's 0.05 s a chunk is the run
    for _ in fed.timed(range(5)):
        time.sleep(0.05)
    assert fed.hint(1, cores=4, min_run_s=0.0) is None


@pytest.mark.parametrize("design", ["monte-carlo", "latin-hypercube", "sobol"])
def test_designs_cover_the_marginals(tmp_path, design):
    study = load_study(study_file(tmp_path, n=64, design=design))
    d = study.design_table
    assert list(d["instance"]) == list(range(64))
    speed = d["vehicle.speed_kmh"]
    sigma_mean = 60 / np.sqrt(12) / 8  # std of the mean of 64 independent U(60, 120)
    bound = 4 * sigma_mean if design == "monte-carlo" else 1.0  # stratified designs: much tighter
    assert speed.between(60, 120).all() and abs(speed.mean() - 90) < bound
    counts = d["track.damaged_fastenings.count"]
    assert set(counts) <= {0, 1, 2, 3, 4} and counts.dtype.kind == "i"
    if design == "latin-hypercube":  # one sample in each of the 64 equal-probability strata
        strata = np.floor((speed - 60) / 60 * 64).astype(int)
        assert sorted(strata) == list(range(64))


def test_an_instance_leaves_the_study_as_it_was(tmp_path):
    # Study.resolved copies only the tables on the paths it sets: instances must not see each other
    study = load_study(study_file(tmp_path, n=4))
    before = copy.deepcopy(study.base)

    def plain(i):  # the instance's scalar parameters (its arrays compare by identity)
        c = study.instance(i).case
        return c.vehicle, c.track, c.solver, c.irregularities[0]

    cases = [plain(i) for i in range(4)]
    assert study.base == before
    assert len({v.v for v, *_ in cases}) == 4 and len({joint.angle_rad for *_, joint in cases}) == 4
    tree = study.resolved({"irregularity.0.angle_rad": 0.02, "vehicle.speed_kmh": 99.0})
    assert tree["irregularity"][0]["angle_rad"] == 0.02 and tree["vehicle"]["speed_kmh"] == 99.0
    assert tree["track"] is study.base["track"]  # not on a set path: shared
    assert study.base == before
    assert [plain(i) for i in range(4)] == cases  # the same again


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_table(tmp_path):
    path = study_file(tmp_path, n=12)
    full = tmp_path / "full"
    runner.run(load_study(path), full, chunk_size=3, quiet=True)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "vict_mc", "run", str(path), "--out", str(out), "--chunk-size", "3", "--quiet"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parts = out / "instances.parquet"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(parts.glob("part-*.parquet"))) < 1:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = sorted(p.name for p in parts.glob("part-*.parquet"))
    assert 1 <= len(done) < 4, done  # killed mid-way
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "3", "--quiet"]) == 0
    a, b = table(full), table(out)
    assert list(b["instance"]) == list(range(12))
    pd.testing.assert_frame_equal(a, b)
    assert not list(out.rglob(".*.tmp*"))


def test_changed_study_is_refused_unless_restart(tmp_path, capsys):
    path = study_file(tmp_path, n=2)
    out = tmp_path / "o"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    path.write_text(path.read_text().replace("seed = 7", "seed = 8"))
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    assert "different study" in capsys.readouterr().err
    assert main(["run", str(path), "--out", str(out), "--quiet", "--restart"]) == 0
    assert load_study(out / "study.toml").seed == 8


def test_invalid_instances_stay_local(tmp_path):
    path = study_file(tmp_path, n=12, design="monte-carlo")
    scatter = 'preset = "zhai1997"\nKf = { dist = "normal", mean = 2e7, std = 3e7 }'
    path.write_text(path.read_text().replace('preset = "zhai1997"', scatter))
    study = load_study(path)
    df = runner.run(study, tmp_path / "o", quiet=True)
    bad = df[df["status"] != "ok"]
    good = df[df["status"] == "ok"]
    assert len(bad) and len(good)
    assert bad["status"].str.contains("track.Kf").all() and bad["p1_kN"].isna().all()
    assert (study.design_table.loc[bad["instance"], "track.Kf"] <= 0).all()
    assert good["p1_kN"].notna().all()


def test_rerun_reproduces_an_instance(tmp_path, capsys):
    path = study_file(tmp_path, n=3)
    out = tmp_path / "o"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    assert main(["rerun", str(out), "--instance", "2", "--histories"]) == 0
    assert "identical to the stored metrics" in capsys.readouterr().out
    h = pd.read_parquet(out / "rerun" / "instance-000002" / "histories.parquet")
    assert len(h) > 100 and h["force_w1_kN"].max() > 103


def test_rerun_says_when_the_run_was_made_by_other_code(tmp_path, capsys):
    path = study_file(tmp_path, n=2)
    out = tmp_path / "o"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    assert main(["rerun", str(out), "--instance", "1"]) == 0
    assert "other vict-mc code" not in capsys.readouterr().err
    manifest = out / "run.json"
    info = json.loads(manifest.read_text())
    info["code_sha256"], info["code"]["files_sha256"] = "0" * 64, "f" * 64
    manifest.write_text(json.dumps(info))
    assert main(["rerun", str(out), "--instance", "1"]) == 0  # the same code ran it, in fact
    err = capsys.readouterr().err
    assert "was made by other vict-mc code (package files ffffffffffff vs" in err and err.count("\n") == 1


def test_outputs_record_provenance_and_supports(tmp_path):
    from vict_mc.running.results import metadata

    path = study_file(tmp_path, n=3)
    out = tmp_path / "o"
    runner.run(load_study(path), out, quiet=True)
    meta = metadata(next((out / "instances.parquet").glob("part-*")))
    assert meta["seed"] == "7" and len(meta["study_sha256"]) == 64 and "taichi_version" in meta["taichi_config"]
    units = json.loads(meta["units"])  # every metric column's unit, from the table of metrics
    expected = {"p1_kN": "kN", "p1_time_ms": "ms", "p2_max_kN": "kN", "p2_w4_kN": "kN", "rail_seat_force_max_kN": "kN"}
    assert {c: units[c] for c in expected} == expected
    sup_units = json.loads(metadata(next((out / "supports.parquet").glob("part-*")))["units"])
    assert sup_units["sleeper_displacement_max_mm"] == "mm" and sup_units["sleeper_accel_max_g"] == "g"
    sup = pd.read_parquet(out / "supports.parquet")
    inst = table(out)
    for i, g in sup.groupby("instance"):
        gaps = np.diff(g["x_m"].to_numpy())
        assert gaps.std() == pytest.approx(inst.loc[i, "track.spacing_std_m"])
        assert int((g["Kp"] < 0.5 * 1.2e8).sum()) == inst.loc[i, "track.n_damaged"]
    design = pd.read_parquet(out / "design.parquet")
    np.testing.assert_array_equal(design["vehicle.speed_kmh"], inst["vehicle.speed_kmh"])
    assert_timing(json.loads((out / "run.json").read_text())["timing"])


VOIDS = """
[track.voided_sleepers]
count = 2
gap_m = 0.5e-3
near_m = 1.5
"""


def test_the_governing_sleeper_is_the_argmax_of_supports_and_carries_its_inputs(tmp_path):
    """instances.parquet's governing sleeper is the one with the largest rail_seat_force_max_kN
    in supports.parquet, and its local inputs there are its row's; the flags say which sleepers
    the damaged and voided selections chose; every sleeper has its peaks."""
    from vict_mc.engine.metrics import SLEEPER_COLUMNS
    from vict_mc.running.tables import GOVERNING

    out = tmp_path / "o"
    runner.run(load_study(study_file(tmp_path, n=4, extra=VOIDS)), out, quiet=True)
    sup, inst = supports_table(out), table(out)
    assert sup[list(SLEEPER_COLUMNS)].notna().all().all()
    for i, g in sup.groupby("instance"):
        g = g.reset_index(drop=True)
        row = inst.loc[i]
        k = int(np.argmax(g["rail_seat_force_max_kN"].to_numpy()))
        assert row[GOVERNING + "sleeper"] == g.loc[k, "sleeper"] == k
        assert row["rail_seat_force_max_kN"] == g["rail_seat_force_max_kN"].max()
        assert row["rail_seat_force_max_kN"] >= row["pad_force_max_kN"]
        same = {"x_m": "x_m", "Kp_N_m": "Kp", "spacing_before_m": "spacing_before_m",
                "spacing_after_m": "spacing_after_m", "damaged": "damaged", "voided": "voided"}  # fmt: skip
        for col, src in same.items():
            assert row[GOVERNING + col] == float(g.loc[k, src]), col
        x = g["x_m"].to_numpy()
        np.testing.assert_array_equal(g["spacing_before_m"].to_numpy()[1:], np.diff(x))
        np.testing.assert_array_equal(g["spacing_after_m"].to_numpy()[:-1], np.diff(x))
        assert g["damaged"].sum() == row["track.n_damaged"] and g["voided"].sum() == row["track.n_voided"] == 2
        assert (g["voided"] == (g["gap_m"] > 0)).all() and (g.loc[g["damaged"], "Kp"] < 0.5 * 1.2e8).all()
        # down under the wheels (a sleeper beyond them may be lifted throughout: signed maxima)
        assert g.loc[k, "sleeper_displacement_max_mm"] > 0.5 and g.loc[k, "subgrade_force_max_kN"] > 20


def test_rerun_writes_full_rate_histories_on_request(tmp_path, capsys):
    """--output-every 1: every time step, the supports' channels at the probes too; the largest
    recorded force is then the run's force_max_kN, which the decimated history under-reads."""
    path = study_file(tmp_path, n=2)
    out = tmp_path / "o"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    where = out / "rerun" / "instance-000001" / "histories.parquet"
    assert main(["rerun", str(out), "--instance", "1", "--histories"]) == 0
    decimated = pd.read_parquet(where)
    assert main(["rerun", str(out), "--instance", "1", "--output-every", "1"]) == 0
    assert "identical to the stored metrics" in capsys.readouterr().out
    full = pd.read_parquet(where)
    assert len(full) == 10 * (len(decimated) - 1) + 1 or len(full) > 9 * len(decimated)
    np.testing.assert_allclose(np.diff(full["t_s"]), full["t_s"].iloc[1], rtol=1e-9)
    force_max = table(out).loc[1, "force_max_kN"]
    assert full[[f"force_w{j}_kN" for j in range(1, 5)]].max().max() == pytest.approx(force_max, rel=1e-12)
    assert decimated["force_w1_kN"].max() < full["force_w1_kN"].max()
    assert {"rail_seat_force_kN_p0", "sleeper_disp_mm_p0", "ballast_force_kN_p0"} <= set(full.columns)


@pytest.mark.parametrize(
    "old, new, key, words",
    [
        ('dist = "uniform", low = 60.0', 'dist = "uniformly", low = 60.0', "vehicle.speed_kmh.dist", "uniform"),
        ("std = 100.0", "std = -100.0", "track.ballast_density_kg_m3.std", "> 0"),
        ("std = 0.02", "std = 0.05", "track.spacing_m", "min_spacing_m"),
        ('"fra-5"', '"fra-9"', "irregularity.1.spectrum", "fra-5"),
        ("near_m = 1.5", "nearby = 1.5", "track.damaged_fastenings.nearby", "near_m"),
        ('per = "sleeper"', 'per = "meter"', "track.spacing_m.per", "sleeper"),
    ],
)
def test_bad_study_files(tmp_path, old, new, key, words):
    path = study_file(tmp_path)
    path.write_text(path.read_text().replace(old, new, 1))
    with pytest.raises(StudyError) as err:
        load_study(path)
    assert str(path) in str(err.value) and key in str(err.value) and words in str(err.value), str(err.value)


def test_saltelli_design_layout(tmp_path):
    path = study_file(tmp_path, n=8, design="saltelli")
    study = load_study(path)
    d = len(study.random)
    u = study.design_table[list(study.random)].to_numpy()
    assert study.n_instances == 8 * (d + 2) and u.shape == (8 * (d + 2), d)
    A, B = u[:8], u[8:16]
    for i in range(d):
        AB = u[(2 + i) * 8 : (3 + i) * 8]
        expected = A.copy()
        expected[:, i] = B[:, i]
        np.testing.assert_array_equal(AB, expected)
    with pytest.raises(StudyError, match="power of 2"):
        load_study(study_file(tmp_path, n=6, design="saltelli", name="bad.toml"))

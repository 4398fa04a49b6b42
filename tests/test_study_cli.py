"""Study files and the command line: what runs, and what bad input gets."""

import json
import math
import subprocess
import sys
import textwrap

import pandas as pd
import pytest
from helpers import MINIMAL_STUDY

from vict_mc.cli import main
from vict_mc.design.study import StudyError, load_study

GOOD = "\n" + MINIMAL_STUDY


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.mark.parametrize(
    "patch, key, words",
    [
        (("[track]\n", "[track]\nKpp = 1e8\n"), "track.Kpp", "did you mean 'Kp'"),
        (
            ("[vehicle]\n", "[vehicle]\nspeed_kmh = 'fast'\n"),
            "vehicle.speed_kmh",
            "expected a number",
        ),
        (("[track]\n", "[track]\nMs = -237.0\n"), "track.Ms", "> 0"),
        (("[solver]\n", "[solver]\ndt = 1e-3\n"), "solver.dt", "stable limit"),
        (
            ("angle_rad = 0.02", "angle_rad = 0.02\nangle = 1"),
            "irregularity.0.angle",
            "did you mean",
        ),
        (('kind = "dipped_joint"', 'kind = "dipped"'), "irregularity.0.kind", "unknown kind"),
        (
            ("[study]", '[sweep]\n"vehicle.sped_kmh" = [40]\n[study]'),
            "sweep.vehicle.sped_kmh",
            "speed_kmh",
        ),
        (('[track]\npreset = "zhai1997"', '[track]\npreset = "zhai"'), "track.preset", "unknown"),
        (("[study]", "[solvr]\n[study]"), "solvr", "did you mean 'solver'"),
        (("[study]", '[report]\nmetrics = ["p2_kn"]\n[study]'), "report.metrics[0]", "did you mean 'p2_kN'"),
        (("[study]", "[report]\nlimits = { p2kN = [300.0] }\n[study]"), "report.limits.p2kN", "did you mean 'p2_kN'"),
    ],
)
def test_bad_input_is_one_clear_line_and_writes_nothing(tmp_path, capsys, patch, key, words):
    study = write(tmp_path, GOOD.replace(*patch))
    out = tmp_path / "out"
    code = main(["run", str(study), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert len(err.splitlines()) == 1, err
    assert str(study) in err and key in err and words in err, err
    assert not out.exists()


def test_nan_is_refused(tmp_path):
    study = write(tmp_path, GOOD.replace("[track]\n", "[track]\nKp = nan\n"))
    with pytest.raises(StudyError, match=r"track\.Kp.*finite"):
        load_study(study)


def test_wheels_leaving_the_rail_are_refused(tmp_path):
    from vict_mc.model.assembly import layout
    from vict_mc.model.params import Case, Solver, track_preset, vehicle_preset
    from vict_mc.model.track import Supports

    tr = track_preset("zhai1997")
    case = Case(
        vehicle_preset("C62A"),
        tr,
        solver=Solver(run_distance_m=20.0),
        supports=Supports.uniform(tr, 25.0),
    )
    from vict_mc.model.params import ParameterError

    with pytest.raises(ParameterError, match="leave the modelled rail"):
        layout(case)


def test_run_writes_tables_and_resolved_study(tmp_path):
    study = write(tmp_path, GOOD + '[sweep]\n"vehicle.speed_kmh" = [40, 80]\n"track.Kp" = [6e7, 1.2e8]\n')
    out = tmp_path / "out"
    assert main(["run", str(study), "--out", str(out), "--quiet"]) == 0
    df = pd.read_parquet(out / "instances.parquet")
    assert len(df) == 4 and list(df["instance"]) == [0, 1, 2, 3]
    assert set(df["status"]) == {"ok"}
    for col in (
        "vehicle.speed_kmh",
        "track.Kp",
        "p1_kN",
        "p2_kN",
        "force_max_kN",
        "force_min_kN",
        "contact_loss_ms",
        "wheelset_accel_max_g",
        "rail_accel_max_g",
        "sleeper_accel_max_g",
        "ballast_accel_max_g",
        "rail_deflection_max_mm",
        "pad_force_max_kN",
        "ballast_force_max_kN",
        "subgrade_force_max_kN",
        "carbody_accel_max_g",
    ):
        assert col in df.columns and df[col].notna().all(), col
    resolved = load_study(out / "study.resolved.toml")
    assert resolved.base["track"]["Kb"] == 2.4e8 and resolved.base["solver"]["margin_m"] == 3.0
    assert resolved.sweep == {"vehicle.speed_kmh": [40, 80], "track.Kp": [6e7, 1.2e8]}


def test_python_dash_m_and_validate(tmp_path):
    study = write(tmp_path, GOOD)
    res = subprocess.run(
        [sys.executable, "-m", "vict_mc", "validate", str(study)],
        capture_output=True,
        text=True,
        timeout=600,  # a guard against a hang
    )
    assert res.returncode == 0, res.stderr
    assert "instances 1" in res.stdout and "dt" in res.stdout


@pytest.mark.slow
def test_bench_json_is_one_json_object_with_consistent_keys():
    """``vict-mc bench --json`` output is parsed by scripts: no Taichi banner on stdout."""
    res = subprocess.run(
        [sys.executable, "-m", "vict_mc", "bench", "--json", "--batch", "2", "--steps", "20"],
        capture_output=True,
        text=True,
        timeout=1800,  # a guard against a hang only: its reference measurements took 185 s under a load of 9
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)  # the whole of stdout
    rate, flops = out["instance_steps_per_s"], out["flops_per_instance_step"]
    assert rate > 0 and out["batch"] == 2 and out["steps"] == 20
    assert out["kernel_gflops"] == pytest.approx(rate * flops / 1e9, rel=1e-12)
    assert out["kernel_share_of_dgemm"] == pytest.approx(out["kernel_gflops"] / out["dgemm_gflops"], rel=1e-12)
    assert out["achieved_us_per_instance_step"] == pytest.approx(1e6 / rate, rel=1e-12)


def test_set_overrides_give_the_numbers_of_a_file_holding_those_values(tmp_path):
    """--set vehicle.speed_kmh=100 --set irregularity.0.angle_rad=0.015 on GOOD, against GOOD
    with those values written in: the same metrics bit for bit; the run folder's study records
    the overrides."""
    base = write(tmp_path, GOOD)
    edited = write(tmp_path, GOOD.replace("[vehicle]\n", "[vehicle]\nspeed_kmh = 100.0\n").replace(
        "angle_rad = 0.02", "angle_rad = 0.015"), name="edited.toml")  # fmt: skip
    sets = ["--set", "vehicle.speed_kmh=100.0", "--set", "irregularity.0.angle_rad=0.015"]
    assert main(["run", str(base), "--out", str(tmp_path / "a"), "--quiet", *sets]) == 0
    assert main(["run", str(edited), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    a, b = (pd.read_parquet(tmp_path / d / "instances.parquet") for d in "ab")
    metrics = ["p1_kN", "p2_kN", "force_max_kN", "rail_accel_max_g"]
    pd.testing.assert_frame_equal(a[metrics], b[metrics])
    recorded = (tmp_path / "a" / "study.toml").read_text()
    assert "--set vehicle.speed_kmh=100.0" in recorded and load_study(base, sets[1::2]).text == recorded


@pytest.mark.parametrize(
    ("item", "words"),
    [
        ("vehicle", "expected SECTION.KEY=VALUE"),
        ("vehicle.sped_kmh=100", "did you mean 'speed_kmh'"),
        ("irregularity.4.angle_rad=0.01", "expected an index 0..0"),
        ("vehicle.speed_kmh=fast", "expected a number"),
    ],
)
def test_a_bad_set_is_one_clear_line_and_writes_nothing(tmp_path, capsys, item, words):
    study = write(tmp_path, GOOD)
    code = main(["run", str(study), "--out", str(tmp_path / "out"), "--quiet", "--set", item])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and str(study) in err and words in err, err
    assert not (tmp_path / "out").exists()


FLAT_STUDY = """
[study]
name = "flat"
instances = 8
[vehicle]
preset = "C62A"
[track]
preset = "zhai1997"
[contact]
R = 0.45
[[irregularity]]
kind = "wheel_flat"
length_m = 0.05
"""


def test_a_wheel_flat_without_a_position_meets_the_rail_at_a_random_phase_in_a_monte_carlo_study(tmp_path):
    study = load_study(write(tmp_path, FLAT_STUDY))
    dist = study.random["irregularity.0.position_m"]
    assert (dist.kind, dist.params) == ("uniform", {"low": 0.0, "high": 2 * math.pi * 0.45})
    positions = [study.instance(i).case.irregularities[0].position_m for i in range(8)]
    assert len(set(positions)) == 8 and all(0 <= p < 2 * math.pi * 0.45 for p in positions)


def test_a_wheel_flat_keeps_its_position_when_given_or_in_a_single_instance(tmp_path):
    fixed = load_study(write(tmp_path, FLAT_STUDY.replace("length_m = 0.05", "length_m = 0.05\nposition_m = 0.7")))
    single = load_study(write(tmp_path, FLAT_STUDY.replace("instances = 8", "instances = 1"), name="one.toml"))
    assert not fixed.random and not single.random
    assert fixed.instance(3).case.irregularities[0].position_m == 0.7
    assert single.instance(0).case.irregularities[0].position_m == 1.0


def test_a_random_track_of_random_quality_reports_each_instances_realised_d1_sd(tmp_path):
    profile = '[[irregularity]]\nkind = "random_profile"\nspectrum = "german-low"\n'
    profile += 'sd_mm = { dist = "uniform", low = 0.5, high = 2.5 }\n'
    text = GOOD.replace('name = "t"', 'name = "t"\ninstances = 4') + profile
    study = load_study(write(tmp_path, text))
    for i in range(4):
        inputs = study.instance(i).inputs
        assert inputs["irregularity.1.d1_sd_mm"] == pytest.approx(inputs["irregularity.1.sd_mm"], rel=1e-12)


def test_retired_mode_table_key_says_what_to_do(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[vehicle]\npreset = "C62A"\n[track]\npreset = "zhai1997"\n[solver]\nmode_table = "float32"\n')
    with pytest.raises(StudyError, match=r"s\.toml: solver\.mode_table: removed: .*float64.*delete the key"):
        load_study(path)


def test_study_keys_are_read_off_the_parameter_dataclasses():
    """[track] accepts the Track's fields and the TrackFields' keyed fields; per-sleeper fields
    exactly where the field metadata allows them."""
    import dataclasses
    from pathlib import Path

    from vict_mc.design import schema
    from vict_mc.model import fields as tf
    from vict_mc.model.params import Track

    keyed = {f.metadata["key"] for f in dataclasses.fields(tf.TrackFields) if "key" in f.metadata}
    assert set(schema.TRACK_EXTRA) == keyed and set(schema.TRACK_TABLES) <= keyed
    field = {"dist": "normal", "mean": 1.0, "std": 0.01, "per": "sleeper"}
    for f in dataclasses.fields(Track):
        raw = {"vehicle": {"preset": "C62A"}, "track": {"preset": "zhai1997", f.name: field}}
        if f.metadata.get("per_sleeper"):
            schema.validate(raw, Path("s.toml"))
        else:
            with pytest.raises(StudyError, match=rf"track\.{f.name}\.per: per-sleeper fields exist for"):
                schema.validate(raw, Path("s.toml"))


RANDOM_TRACK = """
[study]
name = "random-track"
instances = 4
[vehicle]
preset = "C62A"
speed_kmh = { dist = "uniform", low = 60.0, high = 120.0 }
[track]
preset = "zhai1997"
Kp = { dist = "lognormal", mean = 1.2e8, cov = 0.25, per = "sleeper" }
[track.damaged_fastenings]
count = 2
placement = "independent"
[solver]
margin_m = 3.0
[[irregularity]]
kind = "dipped_joint"
angle_rad = 0.02
position_m = 1.5
[[irregularity]]
kind = "random_profile"
spectrum = "fra-4"
wavelength_m = [1.0, 30.0]
"""


def test_validate_lists_every_random_input_with_its_coordinates_of_u(tmp_path, capsys):
    """Not only the scalar distributions: the per-sleeper field, the damaged-fastening selection
    and the random profile too, each with its slice of u (in the order of Study.layout)."""
    path = write(tmp_path, RANDOM_TRACK)
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr().out
    layout = load_study(path).layout(0)
    slices = layout.slices()
    assert f"random inputs (4; u of {layout.d} coordinates):" in out
    for name, expect in (("vehicle.speed_kmh", "uniform low = 60, high = 120"), ("track.Kp", "per = sleeper"),
                         ("track.damaged_fastenings", "placement = independent"),
                         ("irregularity.1", "spectrum = fra-4")):  # fmt: skip
        s = slices[name]
        where = f"u[{s.start}]" if s.stop - s.start == 1 else f"u[{s.start}:{s.stop}]"
        line = next(line for line in out.splitlines() if line.strip().startswith(name + " "))
        assert where in line and expect in line, line
    assert "random inputs: none" not in out

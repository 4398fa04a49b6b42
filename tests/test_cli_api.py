"""The command line runs on the Python API: ``vict-mc validate`` prints ``vm.describe``, and
``vict-mc run`` is ``vm.run`` (one branch between a reliability study and a plain run)."""

import textwrap

from test_reliability_study import study_file

from vict_mc import api
from vict_mc.cli import main
from vict_mc.design.study import load_study


def test_validate_prints_the_apis_description_of_a_reliability_study(tmp_path, capsys):
    path = study_file(tmp_path)
    assert main(["validate", str(path)]) == 0
    printed = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("[Taichi]")]
    lines = api.describe(load_study(path))
    assert printed == [f"study 'rel' ({path}): valid", *(f"  {line}" for line in lines)]
    facts = api.describe_reliability(load_study(path))
    assert lines[-len(facts) :] == facts
    assert facts[0].startswith(
        "reliability: subset (N = 40 per level, p0 = 0.1, sampler acs), failure when p2_kN > 200; "
    )


def test_a_chunk_size_for_a_reliability_study_is_refused_by_the_api_for_the_cli_too(tmp_path, capsys):
    path, out = study_file(tmp_path), tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "2", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--chunk-size) does not apply to a [reliability] study" in err
    assert not out.exists()


def test_a_study_is_built_from_its_validated_record_by_keyword(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        textwrap.dedent("""
        [study]
        name = "kw"
        seed = 11
        instances = 2
        chunk_size = 3
        max_hours = 2.0
        [vehicle]
        preset = "C62A"
        speed_kmh = { dist = "uniform", low = 60.0, high = 90.0 }
        [track]
        preset = "zhai1997"
        [report]
        metrics = ["p2_kN"]
        [[irregularity]]
        kind = "dipped_joint"
        angle_rad = 0.01
        position_m = 1.5
    """)
    )
    s = load_study(path)
    assert (s.name, s.seed, s.replicates, s.chunk_size, s.max_hours) == ("kw", 11, 2, 3, 2.0)
    assert list(s.random) == ["vehicle.speed_kmh"] and s.report == {"metrics": ["p2_kN"]} and s.reliability is None

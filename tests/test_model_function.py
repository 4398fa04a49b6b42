"""vm.model_function: a study as a vectorised function for outside UQ tools; its rows are the
run's instances bit for bit, in x and in u, with fields held at one instance's realisation."""

import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_montecarlo import study_file

import vict_mc as vm
from vict_mc.errors import RunError

SCALAR_ONLY = """
[study]
name = "mf"
seed = 11
instances = 6
design = "latin-hypercube"

[vehicle]
preset = "C62A"
speed_kmh = { dist = "uniform", low = 60.0, high = 120.0 }

[track]
preset = "zhai1997"
ballast_density_kg_m3 = { dist = "normal", mean = 1800.0, std = 100.0 }

[track.damaged_fastenings]
count = { dist = "integers", low = 0, high = 3 }
stiffness_factor = 0.05
near_m = 1.5

[solver]
margin_m = 3.0

[[irregularity]]
kind = "dipped_joint"
angle_rad = { dist = "uniform", low = 0.005, high = 0.03 }
position_m = 1.5
"""
OUTPUTS = ["p1_kN", "p2_kN", "wheelset_accel_max_g"]


@pytest.fixture(scope="module")
def scalar_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mf")
    (tmp / "mf.toml").write_text(textwrap.dedent(SCALAR_ONLY))
    study = vm.load_study(tmp / "mf.toml")
    return study, vm.run(study, out=tmp / "run", chunk_size=4).sort_values("instance").reset_index(drop=True)


def test_rows_in_x_are_the_runs_instances_bit_for_bit(scalar_run):
    study, table = scalar_run
    f = vm.model_function(study, OUTPUTS, batch=4)  # two launches for six rows
    assert f.inputs == list(study.random)
    y = f(table[f.inputs].to_numpy())
    assert y.shape == (len(table), len(OUTPUTS)) and f.last_status == list(table["status"])
    np.testing.assert_array_equal(y, table[OUTPUTS].to_numpy(float))
    assert len(np.unique(y[:, 1])) == len(table)  # six different instances, not one


def test_rows_in_u_are_the_runs_instances_bit_for_bit(scalar_run):
    study, table = scalar_run
    f = vm.model_function(study, OUTPUTS, space="u")
    u = np.array([study.u(i) for i in range(study.n_instances)])
    assert u.shape[1] == len(f.inputs)  # no fields or profiles: u is the scalar inputs' alone
    np.testing.assert_array_equal(f(u), table[OUTPUTS].to_numpy(float))


def test_fields_and_profiles_are_held_at_the_realisation_asked_for(tmp_path):
    """The study's per-sleeper spacing and random profile are instance 3's in every row: with
    instance 3's inputs the row is instance 3 bit for bit, and changing an input changes it."""
    study = vm.load_study(study_file(tmp_path, n=4))
    table = vm.run(study, out=tmp_path / "run").sort_values("instance").reset_index(drop=True)
    f = vm.model_function(study, ["p2_kN"], realisation=3)
    x = table.loc[[3], f.inputs].to_numpy()
    faster = x.copy()
    faster[0, f.inputs.index("vehicle.speed_kmh")] += 10.0
    y = f(np.vstack([x, faster]))
    assert y[0, 0] == table.loc[3, "p2_kN"] and y[1, 0] != y[0, 0]
    again = vm.model_function(study, ["p2_kN"], realisation=0)(x)
    assert again[0, 0] != y[0, 0]  # another realisation of the fields, another P2


def test_bad_arguments_are_one_line_errors(scalar_run, tmp_path):
    study, _ = scalar_run
    with pytest.raises(RunError, match=r"space: expected one of \('x', 'u'\)"):
        vm.model_function(study, space="z")
    f = vm.model_function(study)
    with pytest.raises(RunError, match=r"expected an array of shape \(n, 4\)"):
        f(np.zeros((2, 3)))
    with pytest.raises(RunError, match=r"track\.damaged_fastenings\.count: expected an integer"):
        f(np.array([[80.0, 1800.0, 1.5, 0.01]]))
    with pytest.raises(RunError, match="'p3_kN' is not a column"):
        vm.model_function(study, ["p3_kN"])(pd.DataFrame([[80.0, 1800.0, 1, 0.01]]).to_numpy())
    plain = vm.load_study(Path(__file__).parents[1] / "studies" / "quickstart.toml")
    with pytest.raises(RunError, match="no scalar random input"):
        vm.model_function(plain)

"""Studies without a discrete defect (issue 28.5): the one-line note of validate and run, and
the metrics that answer instead of P1 and P2 (the dynamic load factor, the wheel-rail force's
quantiles) over a default run long enough for them."""

import math
import textwrap

import numpy as np
import pytest

from vict_mc.cli import main
from vict_mc.design.study import load_study
from vict_mc.engine import load_stats, metrics
from vict_mc.engine.batch import run_models
from vict_mc.model.assembly import NO_DEFECT_RUN_M, SMOOTH_RUN_M, assemble, geometry

RANDOM_ONLY = """
[study]
name = "random-only"
seed = 7

[vehicle]
preset = "C62A"
speed_kmh = 120.0

[track]
preset = "zhai1997"

[[irregularity]]
kind = "random_profile"
spectrum = "fra-5"
wavelength_m = [1.0, 30.0]
"""


def _study(tmp_path, text=RANDOM_ONLY):
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(text))
    return path


def test_a_study_without_a_discrete_defect_says_so_in_one_line_with_what_answers_instead(tmp_path):
    study = load_study(_study(tmp_path))
    note = study.no_defect_note()
    assert note is not None and "\n" not in note
    assert note.startswith("no discrete defect (dipped_joint, step_joint, wheel_flat): P1 and P2 need one")
    for column in ("dynamic_load_factor", "force_q99_kN", "force_q999_kN", "supports.parquet"):
        assert column in note
    assert f"over a run of {NO_DEFECT_RUN_M:g} m (the default without one)" in note
    joint = RANDOM_ONLY + '\n[[irregularity]]\nkind = "dipped_joint"\nangle_rad = 0.02\nposition_m = 3.0\n'
    assert load_study(_study(tmp_path, joint)).no_defect_note() is None


def test_the_default_run_without_a_discrete_defect_is_30_m_and_2_m_on_a_smooth_rail(tmp_path):
    case = load_study(_study(tmp_path)).case()
    assert geometry(case)[1] == NO_DEFECT_RUN_M == 30.0
    smooth = load_study(_study(tmp_path, RANDOM_ONLY.split("[[irregularity]]")[0])).case()
    assert geometry(smooth)[1] == SMOOTH_RUN_M


@pytest.mark.slow
def test_a_random_profile_alone_gives_a_finite_load_factor_and_force_quantiles(tmp_path, capsys):
    """Issue 28.5's acceptance: validate's note, then the instance's metrics: P1 and P2 NaN
    without a warning, the dynamic load factor above 1 (a rough track loads the wheels more
    than their weight), q0.99 < q0.999 <= the peak, the quantiles those of the histories'
    samples after QUANTILE_SKIP_S, and the run 30 m long."""
    path = _study(tmp_path)
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr().out
    assert sum("P1 and P2 need one" in line for line in out.splitlines()) == 1
    study = load_study(path)
    m = assemble(study.instance(0).case)
    assert m.n_steps * m.dt * m.v == pytest.approx(NO_DEFECT_RUN_M, abs=m.v * m.dt)
    raw = run_models([m])[0]
    row = metrics.instance_metrics(raw)
    assert math.isnan(row["p1_kN"]) and math.isnan(row["p2_kN"]) and metrics.instance_warnings(raw, row) == ()
    assert 1.0 < row["dynamic_load_factor"] == pytest.approx(row["force_max_kN"] * 1e3 / m.P0, rel=1e-12)
    assert m.P0 / 1e3 < row["force_q99_kN"] < row["force_q999_kN"] <= row["force_max_kN"]
    later = raw.forces[raw.t_hist >= load_stats.QUANTILE_SKIP_S].ravel()
    assert later.size > 5_000 and row["force_q999_kN"] == pytest.approx(np.quantile(later, 0.999) / 1e3)

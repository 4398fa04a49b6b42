"""The Taichi engine against the independent SciPy reference (vict_mc.model.reference).

Small model: 40 sleepers, K = 40 modes, the C62A car at 80 km/h.
"""

import pytest
from helpers import check_against_reference

from vict_mc.engine.batch import run_models
from vict_mc.model.assembly import assemble
from vict_mc.model.irregularity import DippedJoint, WheelFlat
from vict_mc.model.params import Case, Solver, track_preset, vehicle_preset
from vict_mc.model.reference import simulate_reference


def _case(irr):
    return Case(
        vehicle_preset("C62A", speed_kmh=80.0),
        track_preset("zhai1997"),
        solver=Solver(margin_m=4.2, modes=40, output_every=1, run_distance_m=2.5),  # 40 sleepers
        irregularities=(irr,),
    )


@pytest.fixture(scope="module", params=["dipped_joint", "wheel_flat"])
def pair(request):
    irr = DippedJoint(0.02, 1.5) if request.param == "dipped_joint" else WheelFlat(0.06, wheel=1, position_m=1.0)
    case = _case(irr)
    model = assemble(case)
    assert (model.N, model.K) == (40, 40)
    raw = run_models([model])[0]
    ref = simulate_reference(case, t_eval=raw.t_hist, t_end=raw.t_hist[-1])
    return case, model, raw, ref


def test_forces_and_p1_p2_agree_within_1_percent(pair):
    check_against_reference(*pair)

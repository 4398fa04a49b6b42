"""Trains of several cars (Case.trailing): the engine against itself, the reference and statics."""

import dataclasses

import numpy as np
import pytest

from vict_mc.engine import layout as L
from vict_mc.engine import metrics
from vict_mc.engine.batch import run_models
from vict_mc.model.assembly import assemble, layout
from vict_mc.model.irregularity import DippedJoint
from vict_mc.model.params import Case, ParameterError, Solver, track_preset, vehicle_preset
from vict_mc.model.reference import simulate_reference, static_state_reference

SHORT = {"lc": 2.5, "lt": 0.875}  # a short car: a two-car train the reference integrates in seconds


def _train(*cars, gaps=(), **solver):
    options = {"margin_m": 3.0, "output_every": 1} | solver
    return Case(
        cars[0],
        track_preset("zhai1997"),
        solver=Solver(**options),
        irregularities=(DippedJoint(0.02, 1.0),),
        trailing=tuple(cars[1:]),
        gaps_m=tuple(gaps),
    )


def test_one_car_layout_is_the_single_cars():
    """The C = 1 layouts are the module's constants: a one-car train packs every array as the
    single car always did (benchmarks/same_results.py checks the outputs bit for bit)."""
    lo = L.kernel_layout(1)
    assert (lo.ip_st, lo.ip_y, lo.ip_fence, lo.ip_fence_read, lo.ip_probe) == (
        L.IP_ST, L.IP_Y, L.IP_FENCE, L.IP_FENCE_READ, L.IP_PROBE)  # fmt: skip
    assert tuple(lo.vp) == L.vp_slots(1) and lo.vp.end == L.VP_LEN == 24
    assert lo.met.end == L.MET_LEN and lo.hist.probes == L.HIST_VEH
    assert L.st_offsets(16, 32, 1) == L.st_offsets(16, 32)


def test_one_car_train_is_the_single_car_bit_for_bit():
    """A train given as one car with empty trailing and gaps is the single car's run, every
    output array to the last bit."""
    veh = vehicle_preset("C62A")
    single = Case(
        veh, track_preset("zhai1997"), solver=Solver(run_distance_m=1.5), irregularities=(DippedJoint(0.02, 1.0),)
    )
    train = dataclasses.replace(single, trailing=(), gaps_m=())
    a, b = run_models([assemble(single), assemble(train)])
    for name in ("hist", "met", "sleeper_max"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert np.array_equal(a.windows, b.windows, equal_nan=True)


def test_static_wheel_loads_are_exact_for_a_mixed_train():
    """C62A + China Star: at t = 0 each wheel carries its own car's P0, in the model's static
    state, the engine's first step and the reference's static state."""
    cars = (vehicle_preset("C62A"), vehicle_preset("ChinaStar", speed_kmh=80.0))
    case = _train(*cars, gaps=(3.0,), run_distance_m=0.5)
    m = assemble(case)
    P0 = np.repeat([c.P0 for c in cars], 4)
    assert m.n_cars == 2 and m.ndof == 20 + m.K + 2 * m.N and not np.allclose(P0[0], P0[4])
    np.testing.assert_array_equal(m.P0_wheels, P0)
    q = m.X0[20 : 20 + m.K]
    wheels = np.r_[6:10, 16:20]
    delta = m.X0[wheels] - m.rail_mode_shapes(m.x_w0) @ q - m.z0[:, 0]
    np.testing.assert_allclose((delta / m.G) ** 1.5, P0, rtol=1e-12)
    raw = run_models([m])[0]
    np.testing.assert_allclose(raw.forces[0], P0, rtol=1e-12)
    np.testing.assert_allclose(static_state_reference(case), m.X0, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_two_car_train_agrees_with_the_reference_within_1_percent():
    """Two short cars over a dipped joint: every wheel's force within 1 % (relative L2, a window
    around its own passage), and P1, P2 of wheels 1 and 5 (each car's first) within 1 %."""
    veh = vehicle_preset("C62A", **SHORT)
    case = _train(veh, veh, gaps=(1.5,), modes=None)
    m = assemble(case)
    raw = run_models([m])[0]
    ref = simulate_reference(case, t_eval=raw.t_hist, t_end=raw.t_hist[-1])
    assert raw.forces.shape[1] == ref.force.shape[0] == 8
    for p in m.passages:
        t_ref, j = p.travel_m / m.v, p.wheel - 1
        w = (raw.t_hist >= t_ref - 5e-3) & (raw.t_hist <= t_ref + 20e-3)
        if not w.any():
            continue
        fe, fr = raw.forces[w, j], ref.force[j, w]
        assert np.linalg.norm(fe - fr) / np.linalg.norm(fr) < 0.01, p.wheel
    for p in (m.passages[0], m.passages[4]):
        t_ref, j = p.travel_m / m.v, p.wheel - 1
        pe = metrics.impact_forces(raw.forces[:, j], m.dt, t_ref, case.metrics, m.P0)
        pr = metrics.impact_forces(ref.force[j], m.dt, t_ref, case.metrics, m.P0)
        np.testing.assert_allclose(pe, pr, rtol=0.01)
        assert pe[0] > 1.3 * m.P0


def test_every_wheel_that_meets_the_defect_has_its_p1_p2_and_wheel_1_is_reported():
    veh = vehicle_preset("C62A", **SHORT)
    m = assemble(_train(veh, veh, gaps=(1.5,), output_every=10))
    row = metrics.instance_metrics(run_models([m])[0])
    assert set(metrics.wheel_columns(8)) <= set(row)
    assert row["impact_wheel"] == 1 and row["p1_kN"] == row["p1_w1_kN"]
    assert np.isfinite(row["p1_w5_kN"]) and row["p1_w5_kN"] > 1.3 * m.P0 / 1e3
    for k in (1, 2):  # the train's pass: the largest over the wheels that passed
        passed = [row[f"p{k}_w{j}_kN"] for j in range(1, 9) if np.isfinite(row[f"p{k}_w{j}_kN"])]
        assert len(passed) >= 2 and row[f"p{k}_max_kN"] == max(passed)


def test_run_distance_and_rail_follow_from_the_train():
    """The rail holds the whole train at the start; the run lasts until the last car's first
    wheelset is ``after_defect_m`` past the defect."""
    veh = vehicle_preset("C62A")
    case = _train(veh, veh, veh, gaps=(2.0, 3.0))
    m = assemble(case)
    off = np.array(case.wheel_offsets)
    assert (
        len(off) == 12 and off[4] == pytest.approx(veh.length + 2.0) and off[8] == pytest.approx(2 * veh.length + 5.0)
    )
    np.testing.assert_allclose(m.x_w0, m.x_w0[-1] + off[-1] - off)
    spacing = case.track.spacing_m
    assert case.solver.margin_m <= m.x_w0[-1] < case.solver.margin_m + spacing
    assert np.min(np.abs(m.supports.x - m.x_w0[0])) < 1e-9  # the origin: a sleeper
    assert m.n_steps * m.dt * m.v == pytest.approx(1.0 + case.solver.after_defect_m + off[8], abs=m.v * m.dt)
    assert m.supports.length >= m.x_w0[0] + m.n_steps * m.dt * m.v


def test_a_defect_lies_at_the_same_point_of_its_sleeper_bay_whatever_the_train_and_margin():
    """Track coordinates: the joint's place among the sleepers is the same for one car, a
    two-car train and another margin (the origin is a sleeper, whole bays from the rail's first)."""
    veh = vehicle_preset("C62A")
    cases = (_train(veh), _train(veh, veh, gaps=(3.0,)), _train(veh, veh, gaps=(20.0,), margin_m=4.3))
    where = []
    for case in cases:
        sup, x_w0, _ = layout(case)
        joint = x_w0[0] + case.irregularities[0].position_m
        where.append(joint - sup.x[sup.x < joint][-1])  # from the sleeper before it
    np.testing.assert_allclose(where, where[0], atol=1e-9)


@pytest.mark.slow
def test_a_second_car_three_metres_behind_leaves_wheel_1s_p1_within_0_3_percent():
    """Issue 28.1's acceptance: one car and a two-car train (gap 3 m) over the same joint."""
    veh = vehicle_preset("C62A")
    rows = []
    for case in (_train(veh, output_every=10), _train(veh, veh, gaps=(3.0,), output_every=10)):
        rows.append(metrics.instance_metrics(run_models([assemble(case)])[0]))
    assert rows[0]["p1_w1_kN"] == pytest.approx(rows[1]["p1_w1_kN"], rel=3e-3)
    assert rows[0]["p2_w1_kN"] == pytest.approx(rows[1]["p2_w1_kN"], rel=3e-3)


def test_car_spacing_from_length_over_couplers():
    a, b = vehicle_preset("C62A", length_m=14.0), vehicle_preset("C62A", length_m=15.0)
    off = Case(a, track_preset("zhai1997"), trailing=(b,)).wheel_offsets
    assert off[4] - off[3] == pytest.approx((14.0 - a.length) / 2 + (15.0 - b.length) / 2)


@pytest.mark.parametrize(
    ("first", "back", "gaps", "key"),
    [
        ({}, {}, (), "vehicle.0.length_m"),  # no length over couplers, no gap
        ({}, {}, (-1.0,), "vehicle.1.gap_m"),
        ({}, {"speed_kmh": 100.0}, (2.0,), "vehicle.1.speed_kmh"),
        ({"length_m": 5.0}, {"length_m": 14.0}, (), "vehicle.0.length_m"),  # shorter than its wheelsets' span
    ],
)
def test_bad_train_is_refused_in_one_line_naming_the_key(first, back, gaps, key):
    with pytest.raises(ParameterError) as err:
        Case(
            vehicle_preset("C62A", **first),
            track_preset("zhai1997"),
            trailing=(vehicle_preset("C62A", **back),),
            gaps_m=gaps,
        )
    assert err.value.key == key and "\n" not in str(err.value)


_STUDY = """
[study]
name = "train"
[track]
preset = "zhai1997"
[solver]
run_distance_m = 1.0
[[irregularity]]
kind = "dipped_joint"
angle_rad = 0.02
position_m = 0.5
"""


def _built(tables: str):
    import tomllib
    from pathlib import Path

    from vict_mc.design.study import parse_study
    from vict_mc.running import chunks

    text = _STUDY + tables
    return chunks.build_chunk(parse_study(tomllib.loads(text), Path("train.toml"), text), range(1))[0]


def test_one_vehicle_array_table_is_the_vehicle_table():
    assert _built('[[vehicle]]\npreset = "C62A"\n').model.case == _built('[vehicle]\npreset = "C62A"\n').model.case


def test_a_vehicle_array_is_a_train_front_to_back_with_its_gaps():
    b = _built('[[vehicle]]\npreset = "C62A"\n[[vehicle]]\npreset = "ChinaStar"\ngap_m = 3.0\n')
    case = b.model.case  # China Star's preset speed is 200 km/h: the train runs at the first car's
    assert [c.Mc for c in case.cars] == [77000.0, 59364.2] and case.gaps_m == (3.0,)
    assert [c.speed_kmh for c in case.cars] == [80.0, 80.0]
    assert case.wheel_offsets[4] - case.wheel_offsets[3] == 3.0 and b.model.n_cars == 2


@pytest.mark.parametrize(
    ("tables", "key"),
    [
        ('[[vehicle]]\npreset = "C62A"\n[[vehicle]]\npreset = "C62A"\n', "vehicle.0.length_m"),
        ('[[vehicle]]\npreset = "C62A"\n[[vehicle]]\npreset = "C62A"\ngap_m = -2.0\n', "vehicle.1.gap_m"),
        ('[[vehicle]]\npreset = "C62A"\ngap_m = 2.0\n', "vehicle.0.gap_m"),  # no car before the first
        ('[[vehicle]]\npreset = "C62A"\n[[vehicle]]\npreset = "C62A"\nMc = -3.0\ngap_m = 2.0\n', "vehicle.1.Mc"),
        ('[[vehicle]]\npreset = "C62A"\n[[vehicle]]\npreset = "C62A"\nspeed_kmh = 90.0\n', "vehicle.1.speed_kmh"),
    ],
)
def test_a_bad_vehicle_array_is_refused_in_one_line_naming_file_and_key(tables, key):
    from vict_mc.design.schema import StudyError

    with pytest.raises(StudyError) as err:
        _built(tables)
    assert err.value.key == key and err.value.file == "train.toml" and "\n" not in str(err.value)


def test_histories_of_a_mixed_train_hold_every_car_and_start_at_rest():
    """Histories of C62A + China Star: 8 forces, 8 wheelset, 4 bogie and 2 car-body
    accelerations, each car's at rest at t = 0 (its own static state); the forces are those of
    the run without histories, bit for bit; the table names every channel."""
    from vict_mc.running.tables import history_frame

    cars = (vehicle_preset("C62A"), vehicle_preset("ChinaStar", speed_kmh=80.0))
    case = _train(*cars, gaps=(3.0,), run_distance_m=0.5)
    with_h = dataclasses.replace(case, histories=dataclasses.replace(case.histories, enabled=True))
    plain, hist = run_models([assemble(case), assemble(with_h)])
    assert hist.forces.shape[1] == 8 and hist.vehicle_acc.shape[1] == 14
    assert np.array_equal(plain.forces, hist.forces)
    assert np.max(np.abs(hist.vehicle_acc[0])) < 1e-6  # m/s², every DOF of both cars in equilibrium
    assert np.max(np.abs(hist.vehicle_acc[1:, 4:8])) > 1e-3  # the second car's wheelsets do move
    frame = history_frame(0, hist)
    assert {"force_w8_kN", "wheelset8_acc_m_s2", "bogie4_acc_m_s2", "carbody2_acc_m_s2"} <= set(frame.columns)
    np.testing.assert_array_equal(frame["carbody2_acc_m_s2"], hist.vehicle_acc[:, 13])


@pytest.mark.parametrize("table", ["[vehicle]", "[[vehicle]]"])
def test_random_inputs_keep_the_sections_order_with_vehicle_first(table):
    """The design's columns follow the tree's order: [vehicle] (or a one-car [[vehicle]]) stays
    the first section, so a study samples the same instances as before trains existed."""
    import tomllib
    from pathlib import Path

    from vict_mc.design.schema import validate

    text = f"""
[study]
instances = 4
{table}
preset = "C62A"
speed_kmh = {{ dist = "uniform", low = 40.0, high = 120.0 }}
[track]
preset = "zhai1997"
Kb = {{ dist = "uniform", low = 1e8, high = 3e8 }}
[contact]
R = {{ dist = "uniform", low = 0.4, high = 0.45 }}
"""
    first = "vehicle.speed_kmh" if table == "[vehicle]" else "vehicle.0.speed_kmh"
    assert list(validate(tomllib.loads(text), Path("t.toml")).random) == [first, "track.Kb", "contact.R"]

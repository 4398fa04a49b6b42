"""Checks of the independent SciPy reference (vict_mc.model.reference) against the model statement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vict_mc.model.assembly import layout
from vict_mc.model.irregularity import DippedJoint, Profile, WheelFlat
from vict_mc.model.params import G_ACC, Case, Solver, track_preset, vehicle_preset
from vict_mc.model.reference import ReferenceResult, simulate_reference, static_state_reference, system_matrices
from vict_mc.model.track import Supports

TRACK = track_preset("zhai1997")
C62A = vehicle_preset("C62A")
# indices of the vehicle DOFs
ZC, BC, ZT1, BT1, ZT2, BT2 = range(6)
ZW = (6, 7, 8, 9)
NV = 10


def small_case(speed_kmh: float = 80.0, irregularities=(), **solver) -> Case:
    """A short track (26 sleepers, one mode per bay): cheap enough for many runs."""
    options = dict(run_distance_m=1.2, margin_m=1.0, modes_per_bay=1.0) | solver
    veh = vehicle_preset("C62A", speed_kmh=speed_kmh)
    return Case(veh, TRACK, solver=Solver(**options), irregularities=tuple(irregularities))


def scattered_supports(case: Case, seed: int = 1) -> Supports:
    """The case's sleepers with every property scattered by ±30 % per sleeper."""
    sup, _, _ = layout(case)
    rng = np.random.default_rng(seed)
    fields = ("Kp", "Cp", "Ms", "Kb", "Cb", "Mb", "Kf", "Cf")
    return sup.replace(**{f: getattr(sup, f) * rng.uniform(0.7, 1.3, sup.n) for f in fields})


def modes(case: Case, x) -> np.ndarray:
    """Y_k(x) = sqrt(2/(m l)) sin(kπx/l), (len(x), K), written here from docs/model.md, *The track*."""
    sup, _, _ = layout(case)
    M, _, _ = system_matrices(case)
    K = len(M) - NV - 2 * sup.n
    k = np.arange(1, K + 1)
    l = sup.length
    return math.sqrt(2 / (TRACK.m * l)) * np.sin(np.outer(np.asarray(x, float), k) * math.pi / l)


def hertz_forces(case: Case, X: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """P_j = (δ_j/G)^1.5, δ_j = Zw_j - Zr(x_wj) - z0_j, from a state X at t = 0."""
    _, x_w0, _ = layout(case)
    Yw = modes(case, x_w0)
    delta = X[list(ZW)] - Yw @ X[NV : NV + Yw.shape[1]] - z0
    return np.where(delta > 0, np.abs(delta / case.contact.G) ** 1.5, 0.0)


# (1) the static state is an equilibrium -------------------------------------------------------


@pytest.mark.parametrize(
    "irregularities, scatter",
    [((), False), ((DippedJoint(0.02, position_m=0.2),), True)],  # wheel 1 starts in the dip
)
def test_static_state_is_an_equilibrium(irregularities, scatter):
    case = small_case(irregularities=irregularities)
    if scatter:
        case = Case(case.vehicle, TRACK, solver=case.solver, irregularities=case.irregularities,
                    supports=scattered_supports(case))  # fmt: skip
    M, _, K = system_matrices(case)
    X = static_state_reference(case)
    z0 = np.zeros(4)
    if irregularities:
        z0[0] = irregularities[0].track_z0(np.array([0.0]))[0]
        assert z0[0] > 1e-3  # the check is not vacuous: the wheel starts 3 mm deep in the dip
    P = hertz_forces(case, X, z0)
    np.testing.assert_allclose(P, C62A.P0, rtol=1e-9)
    _, x_w0, _ = layout(case)
    Yw = modes(case, x_w0)
    f = -K @ X  # the residual of M Ẍ = F_g - K X + F_H at rest
    f[[ZC, ZT1, ZT2]] += G_ACC * M[[ZC, ZT1, ZT2]]
    f[list(ZW)] += G_ACC * M[list(ZW)] - P
    f[NV : NV + Yw.shape[1]] += Yw.T @ P
    assert np.max(np.abs(f)) < 1e-9 * C62A.P0


def test_forces_stay_at_p0_at_rest():
    case = small_case(speed_kmh=1e-9)  # moves < 1e-10 m: the rail slope under it does not matter
    res = simulate_reference(case, np.linspace(0.0, 0.05, 251), t_end=0.05)
    assert isinstance(res, ReferenceResult)
    assert res.force.shape == (4, 251) and res.X.shape == res.V.shape
    np.testing.assert_allclose(res.X[:, 0], static_state_reference(case), rtol=0, atol=0)
    assert np.max(np.abs(res.force / C62A.P0 - 1)) < 1e-9
    assert np.max(np.abs(res.V)) < 1e-9


# (2) the static wheel load ----------------------------------------------------------------------


def test_static_wheel_load_is_103_kn():
    assert abs(C62A.P0 - 103.0e3) < 50.0  # docs/model.md, *The vehicle*: 103.0 kN (a 21 t axle load)
    case = small_case()
    M, _, _ = system_matrices(case)
    # the one-rail model carries half the car: its weight is shared by the four wheels
    half_car = M[ZC] + M[ZT1] + M[ZT2] + M[list(ZW)].sum()
    assert abs(half_car * G_ACC / 4 - 103.0e3) < 50.0
    P = hertz_forces(case, static_state_reference(case), np.zeros(4))
    assert np.all(np.abs(P - 103.0e3) < 50.0)


# (3) the assembled matrices ---------------------------------------------------------------------


def test_matrices_symmetric_and_definite():
    case = Case(C62A, TRACK, solver=Solver(run_distance_m=1.2, margin_m=1.0, modes_per_bay=1.5))
    case = Case(C62A, TRACK, solver=case.solver, supports=scattered_supports(case))
    M, C, K = system_matrices(case)
    assert M.shape == (len(K),) and np.all(M > 0)
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(C, C.T, rtol=0, atol=1e-9 * np.abs(C).max())
    np.linalg.cholesky(K[NV:, NV:])  # the track alone is supported: positive definite
    assert np.linalg.eigvalsh(C).min() > -1e-9 * np.abs(C).max()
    # without the contact the vehicle floats (10 DOFs, 6 springs): four zero-stiffness modes,
    # its bounce and pitch, and each bogie pitching with its wheels on the primary springs
    Kv = K[:NV, :NV]
    ev = np.linalg.eigvalsh(Kv)
    assert np.sum(ev < 1e-9 * ev.max()) == 4
    lc, lt = C62A.lc, C62A.lt
    bounce = np.array([1, 0, 1, 0, 1, 0, 1, 1, 1, 1.0])
    pitch = np.array([0, 1, lc, 1, -lc, 1, lc + lt, lc - lt, -lc + lt, -lc - lt])
    bogie1 = np.array([0, 0, 0, 1, 0, 0, lt, -lt, 0, 0])
    bogie2 = np.array([0, 0, 0, 0, 0, 1, 0, 0, lt, -lt])
    for mode in (bounce, pitch, bogie1, bogie2):
        assert np.max(np.abs(Kv @ mode)) < 1e-9 * np.abs(Kv).max()
        assert np.max(np.abs(C[:NV, :NV] @ mode)) < 1e-9 * np.abs(C).max()
    # with the (linearised) Hertz springs the whole system is positive definite
    _, x_w0, _ = layout(case)
    Yw = modes(case, x_w0)
    kH = 1.5 * C62A.P0 ** (1 / 3) / case.contact.G
    Kc = K.copy()
    for j in range(4):
        g = np.zeros(len(K))
        g[ZW[j]], g[NV : NV + Yw.shape[1]] = 1.0, -Yw[j]
        Kc += kH * np.outer(g, g)
    np.linalg.cholesky(Kc)


def test_matrices_match_hand_assembly_of_a_toy():
    """2 sleepers, 2 modes: every entry of M, C, K written out from docs/model.md: the vehicle and the track."""
    length, x = 12.0, np.array([4.0, 7.5])  # rail length [m], sleeper positions [m]
    sup = Supports.from_positions(TRACK, x, length).replace(
        Kp=np.array([1.1e8, 0.4e8]), Cp=np.array([1.3e5, 0.9e5]), Ms=np.array([230.0, 250.0]),
        Kb=np.array([2.2e8, 2.6e8]), Cb=np.array([5e4, 6e4]), Mb=np.array([600.0, 700.0]),
        Kf=np.array([6e7, 7e7]), Cf=np.array([3e4, 3.5e4]),
    )  # fmt: skip
    case = Case(C62A, TRACK, solver=Solver(modes=2, margin_m=0.5, run_distance_m=0.1), supports=sup)
    M, C, K = system_matrices(case)
    Q1, Q2, S1, S2, B1, B2 = range(NV, NV + 6)
    W1, W2, W3, W4 = ZW
    n = NV + 6
    assert M.shape == (n,)
    Mc, Jc, Mt, Jt, Mw = C62A.Mc / 2, C62A.Jc / 2, C62A.Mt / 2, C62A.Jt / 2, C62A.Mw / 2
    expect_M = [Mc, Jc, Mt, Jt, Mt, Jt, Mw, Mw, Mw, Mw, 1, 1, 230, 250, 600, 700]
    np.testing.assert_allclose(M, expect_M, rtol=1e-15)
    lc, lt = C62A.lc, C62A.lt
    a, L = math.sqrt(2 / (TRACK.m * length)), length
    Y = a * np.array([[math.sin(math.pi * xi / L), math.sin(2 * math.pi * xi / L)] for xi in x])
    w2 = [TRACK.EI / TRACK.m * (k * math.pi / L) ** 4 for k in (1, 2)]

    def hand(k1, k2, kp, kb, kf, kw, bending):
        E = np.zeros((n, n))
        E[ZC, ZC], E[BC, BC] = 2 * k2, 2 * k2 * lc**2
        E[ZC, ZT1], E[ZC, ZT2] = -k2, -k2
        E[BC, ZT1], E[BC, ZT2] = -k2 * lc, k2 * lc
        E[ZT1, ZT1] = E[ZT2, ZT2] = k2 + 2 * k1
        E[BT1, BT1] = E[BT2, BT2] = 2 * k1 * lt**2
        E[ZT1, W1], E[ZT1, W2], E[ZT2, W3], E[ZT2, W4] = -k1, -k1, -k1, -k1
        E[BT1, W1], E[BT1, W2], E[BT2, W3], E[BT2, W4] = -k1 * lt, k1 * lt, -k1 * lt, k1 * lt
        E[W1, W1] = E[W2, W2] = E[W3, W3] = E[W4, W4] = k1
        E[Q1, Q1] = bending[0] + kp[0] * Y[0, 0] ** 2 + kp[1] * Y[1, 0] ** 2
        E[Q2, Q2] = bending[1] + kp[0] * Y[0, 1] ** 2 + kp[1] * Y[1, 1] ** 2
        E[Q1, Q2] = kp[0] * Y[0, 0] * Y[0, 1] + kp[1] * Y[1, 0] * Y[1, 1]
        E[Q1, S1], E[Q2, S1] = -kp[0] * Y[0, 0], -kp[0] * Y[0, 1]
        E[Q1, S2], E[Q2, S2] = -kp[1] * Y[1, 0], -kp[1] * Y[1, 1]
        E[S1, S1], E[S2, S2] = kp[0] + kb[0], kp[1] + kb[1]
        E[S1, B1], E[S2, B2] = -kb[0], -kb[1]
        E[B1, B1], E[B2, B2] = kb[0] + kf[0] + 2 * kw, kb[1] + kf[1] + 2 * kw
        E[B1, B2] = -kw
        return np.triu(E) + np.triu(E, 1).T

    v = C62A
    expect_K = hand(v.Ks1, v.Ks2, sup.Kp, sup.Kb, sup.Kf, TRACK.Kw, w2)
    expect_C = hand(v.Cs1, v.Cs2, sup.Cp, sup.Cb, sup.Cf, TRACK.Cw, [0.0, 0.0])
    np.testing.assert_allclose(K, expect_K, rtol=1e-12, atol=1e-12 * np.abs(expect_K).max())
    np.testing.assert_allclose(C, expect_C, rtol=1e-12, atol=1e-12 * np.abs(expect_C).max())


def test_matrices_reproduce_the_equations_of_motion():
    """-(K X + C V) equals the spring-damper forces of docs/model.md: the vehicle and the track, for random X, V."""
    case = small_case()
    sup = scattered_supports(case, seed=7)
    case = Case(case.vehicle, TRACK, solver=case.solver, supports=sup)
    _, C, K = system_matrices(case)
    n, N = len(K), sup.n
    nk = n - NV - 2 * N
    rng = np.random.default_rng(3)
    X, V = rng.normal(size=n) * 1e-3, rng.normal(size=n) * 1e-2
    lc, lt, v = C62A.lc, C62A.lt, C62A

    def dof(i):  # a (displacement, velocity) pair
        return X[i], V[i]

    def spring(k, c, e, edot):
        return k * e + c * edot

    (zc, zcd), (bc, bcd) = dof(ZC), dof(BC)
    f = np.zeros(n)
    F2 = []
    for b, (zt_i, bt_i, s) in enumerate(((ZT1, BT1, 1), (ZT2, BT2, -1))):
        (zt, ztd), (bt, btd) = dof(zt_i), dof(bt_i)
        F2.append(spring(v.Ks2, v.Cs2, zc + s * lc * bc - zt, zcd + s * lc * bcd - ztd))
        F1 = []
        for w_i, sw in ((ZW[2 * b], 1), (ZW[2 * b + 1], -1)):
            zw, zwd = dof(w_i)
            F1.append(spring(v.Ks1, v.Cs1, zt + sw * lt * bt - zw, ztd + sw * lt * btd - zwd))
            f[w_i] = F1[-1]
        f[zt_i] = F2[-1] - F1[0] - F1[1]
        f[bt_i] = -lt * (F1[0] - F1[1])
    f[ZC], f[BC] = -F2[0] - F2[1], -lc * (F2[0] - F2[1])
    q, qd = X[NV : NV + nk], V[NV : NV + nk]
    zs, zsd = X[NV + nk : NV + nk + N], V[NV + nk : NV + nk + N]
    zb, zbd = X[NV + nk + N :], V[NV + nk + N :]
    Y = modes(case, sup.x)
    Frs = sup.Kp * (Y @ q - zs) + sup.Cp * (Y @ qd - zsd)
    Fsb = sup.Kb * (zs - zb) + sup.Cb * (zsd - zbd)
    pad = np.pad(zb, 1), np.pad(zbd, 1)  # the missing neighbours at the ends are fixed
    shear = sup.Kw * (2 * zb - pad[0][:-2] - pad[0][2:])
    shear = shear + sup.Cw * (2 * zbd - pad[1][:-2] - pad[1][2:])
    w2 = TRACK.EI / TRACK.m * (np.arange(1, nk + 1) * math.pi / sup.length) ** 4
    f[NV : NV + nk] = -w2 * q - Y.T @ Frs
    f[NV + nk : NV + nk + N] = Frs - Fsb
    f[NV + nk + N :] = Fsb - sup.Kf * zb - sup.Cf * zbd - shear
    np.testing.assert_allclose(-(K @ X + C @ V), f, rtol=1e-10, atol=1e-10 * np.abs(f).max())


# (4) a dipped joint -----------------------------------------------------------------------------

JOINT = DippedJoint(angle_rad=0.02, position_m=0.6)  # V from 0.1 m to 1.1 m, kink at 0.6 m


def test_dipped_joint_impact():
    case = small_case(irregularities=(JOINT,))
    v, P0 = case.vehicle.v, C62A.P0
    t = np.arange(0.0, 1.2 / v, 2e-5)
    res = simulate_reference(case, t)
    f = res.force[0]
    t_kink = JOINT.position_m / v
    before, after = f[(t > 0.2 / v) & (t < t_kink)], f[(t >= t_kink) & (t < t_kink + 3e-3)]
    assert before.min() < 0.9 * P0  # the wheel is unloaded running down into the dip
    # the wheel meets a velocity change 2α v (0.44 m/s) against the Hertz spring (1.35e9 N/m)
    # and the rail's mass (tens of kg): P1 - P0 ~ 2α v sqrt(k_H m) ~ P0; ask for half of that
    assert after.max() > 1.5 * P0
    assert t[np.argmax(f)] >= t_kink  # the peak comes after the kink, not before it
    assert np.all(np.isfinite(res.force)) and res.force.min() >= 0.0
    # wheelsets 3, 4 have not reached the joint: only the static load and small ripple
    assert np.max(np.abs(res.force[2:] / P0 - 1)) < 0.05


def test_dipped_joint_loss_of_contact_at_high_speed():
    # at 250 km/h the wheel leaves the rail at the dip's entry corner and lands near the kink
    case = small_case(speed_kmh=250.0, irregularities=(DippedJoint(0.02, position_m=0.8),),
                      run_distance_m=1.5)  # fmt: skip
    v = case.vehicle.v
    t = np.arange(0.0, 1.5 / v, 1e-5)
    res = simulate_reference(case, t)
    f = res.force[0]
    assert np.all(np.isfinite(res.force)) and res.force.min() >= 0.0
    air = (t > 0.3 / v) & (t < 0.8 / v)
    assert np.any(f[air] == 0.0)  # contact lost on the down slope ...
    assert f[t > 0.8 / v].max() > 2.0 * C62A.P0  # ... and a hard landing after the kink
    # in the air the wheelset is in free flight: Mw Z̈w = Mw g + F1 (no pull from the rail)
    inner = np.flatnonzero(air & (f == 0.0))[5:-5]
    (X, V), dt = (res.X, res.V), t[1] - t[0]
    acc = (V[ZW[0], inner + 1] - V[ZW[0], inner - 1]) / (2 * dt)
    Mw, lt = C62A.Mw / 2, C62A.lt
    F1 = C62A.Ks1 * (X[ZT1] + lt * X[BT1] - X[ZW[0]]) + C62A.Cs1 * (V[ZT1] + lt * V[BT1] - V[ZW[0]])
    np.testing.assert_allclose(acc, G_ACC + F1[inner] / Mw, rtol=0, atol=1e-3 * C62A.P0 / Mw)


def test_kink_times():
    """Segment edges: every time a wheel meets a kink of the V or a vertex of a polyline."""
    from vict_mc.model.reference import _instance, _kink_times

    p, a = JOINT.position_m, JOINT.half_length_m
    vee = Profile(s_m=(p - a, p, p + a), z_m=(0.0, 1e-3, 0.0))
    for irr in (JOINT, vee):
        case = small_case(irregularities=(irr,), run_distance_m=3.0)
        v, t_end = case.vehicle.v, 2.5 / case.vehicle.v
        found = _kink_times(_instance(case), t_end)
        offsets = np.array(C62A.wheel_offsets)
        expect = np.sort([(s + off) / v for off in offsets for s in (p - a, p, p + a)])
        np.testing.assert_allclose(found, expect[expect < t_end], rtol=1e-12)


def test_wheel_flat_loads_its_own_wheel_only():
    flat = WheelFlat(length_m=0.06, wheel=2, position_m=0.5)  # 1.07 mm deep, chordal
    case = small_case(irregularities=(flat,), run_distance_m=0.8)
    v, P0 = case.vehicle.v, C62A.P0
    t = np.arange(0.0, 0.8 / v, 2e-5)
    res = simulate_reference(case, t)
    hit = (t >= 0.5 / v) & (t < 0.5 / v + 3e-3)  # from the flat's centre on
    assert res.force[1, hit].max() > 1.5 * P0
    assert res.force[1, t < (0.5 - 0.03) / v].max() < 1.05 * P0  # nothing before the flat
    # wheelset 1 feels it through the bogie (the primary dampers) and the rail, less strongly;
    # the other bogie's wheelsets only see the static load and a small ripple
    assert res.force[0].max() < 0.5 * res.force[1].max()
    assert np.max(np.abs(res.force[2:] / P0 - 1)) < 0.05
    assert res.force.min() >= 0.0


def test_profile_polyline_reproduces_the_dipped_joint():
    # the same V given as a user profile: its vertices are kinks the integrator must respect
    p, a, alpha = JOINT.position_m, JOINT.half_length_m, JOINT.angle_rad / 2
    vee = Profile(s_m=(p - a, p, p + a), z_m=(0.0, alpha * a, 0.0))
    t = np.arange(0.0, 1.0 / (80 / 3.6), 5e-5)
    joint = simulate_reference(small_case(irregularities=(JOINT,)), t)
    poly = simulate_reference(small_case(irregularities=(vee,)), t)
    np.testing.assert_allclose(poly.force, joint.force, rtol=0, atol=1e-6 * C62A.P0)


# (5) convergence --------------------------------------------------------------------------------


def test_peak_force_converged_in_rtol():
    case = small_case(irregularities=(JOINT,))
    t = np.arange(0.0, 1.2 / case.vehicle.v, 2e-5)
    coarse = simulate_reference(case, t, rtol=1e-9)
    fine = simulate_reference(case, t, rtol=1e-11, atol=1e-14)
    assert fine.nfev > coarse.nfev  # the tighter run did more work
    peak_c, peak_f = coarse.force.max(), fine.force.max()
    assert abs(peak_c - peak_f) < 1e-6 * peak_f
    assert np.max(np.abs(coarse.force - fine.force)) < 1e-6 * C62A.P0


@pytest.mark.slow
def test_implicit_method_agrees():
    """Radau with the analytic Jacobian reproduces the explicit DOP853 solution."""
    case = small_case(irregularities=(JOINT,), run_distance_m=0.8)
    t = np.arange(0.0, 0.8 / case.vehicle.v, 5e-5)
    explicit = simulate_reference(case, t)
    implicit = simulate_reference(case, t, method="Radau", atol=1e-13)
    np.testing.assert_allclose(implicit.force, explicit.force, rtol=0, atol=1e-6 * C62A.P0)


def test_default_output_is_the_solver_steps():
    case = small_case(run_distance_m=0.3, irregularities=(JOINT,))
    res = simulate_reference(case)
    assert res.t[0] == 0.0 and res.t[-1] == pytest.approx(0.3 / case.vehicle.v, rel=1e-12)
    assert np.all(np.diff(res.t) > 0)  # segments joined without repeating their end points
    assert res.force.shape == (4, len(res.t)) and res.X.shape[1] == len(res.t)
    with pytest.raises(ValueError, match="leaves the modelled rail"):
        simulate_reference(case, t_end=10.0)

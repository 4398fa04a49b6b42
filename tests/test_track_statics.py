"""The track against closed-form results: beam on elastic foundation, pinned-pinned frequency."""

import math

import numpy as np
import pytest

from vict_mc.model.assembly import N_VEH, assemble, track_matrices
from vict_mc.model.params import Case, Solver, track_preset, vehicle_preset
from vict_mc.model.track import Supports, beam_on_elastic_foundation, mode_shapes, pinned_pinned_frequency


def _boef_deflection(track, P, x, loads_at):
    """Superposed BOEF deflection w(x) = Σ Pβ/(2k) e^{-β|x-a|}(cos β|x-a| + sin β|x-a|)."""
    w0, _ = beam_on_elastic_foundation(track, P)
    beta = beta_from(track)
    r = np.abs(x - np.asarray(loads_at))
    return np.sum(w0 * np.exp(-beta * r) * (np.cos(beta * r) + np.sin(beta * r)))


def beta_from(track):
    Ks = 1.0 / (1.0 / track.Kp + 1.0 / track.Kb + 1.0 / track.Kf)
    return (Ks / track.spacing_m / (4 * track.EI)) ** 0.25


def _static_rail_under_wheel1(track):
    case = Case(vehicle_preset("C62A"), track, solver=Solver(margin_m=8.0, run_distance_m=1.0))
    m = assemble(case)
    q = m.X0[N_VEH : N_VEH + m.K]
    return m, float((m.rail_mode_shapes(m.x_w0[:1]) @ q)[0])


def test_table2_numbers_of_the_smeared_track():
    w0, stiffness = beam_on_elastic_foundation(track_preset("zhai1997"), 103.0e3)
    assert w0 == pytest.approx(1.10e-3, rel=0.01) and stiffness == pytest.approx(94e6, rel=0.01)


def test_static_deflection_matches_beam_on_elastic_foundation_without_shear():
    track = track_preset("zhai1997", Kw=0.0, Cw=0.0)
    m, w = _static_rail_under_wheel1(track)
    expected = _boef_deflection(track, m.P0, m.x_w0[0], m.x_w0)
    assert w == pytest.approx(expected, rel=0.015)


def test_shear_layer_lowers_the_static_rail_deflection_by_a_few_percent():
    """The ballast shear springs (Kw) share a wheel load with the neighbouring ballast masses:
    the rail under the wheel sinks about 6 % less with Table 2's Kw than without."""
    _, free = _static_rail_under_wheel1(track_preset("zhai1997", Kw=0.0, Cw=0.0))
    _, sheared = _static_rail_under_wheel1(track_preset("zhai1997"))
    assert 0.03 < 1 - sheared / free < 0.2


def _midspan_receptance_peak(K: int, n_sleepers: int = 40) -> float:
    """Frequency [Hz] of the largest rail receptance at mid-span in 0.8-2.2 kHz."""
    track = track_preset("zhai1997")
    sup = Supports.uniform(track, n_sleepers * track.spacing_m)
    Y = mode_shapes(sup.x, K, track.m, sup.length)
    omega2 = track.EI / track.m * (np.arange(1, K + 1) * math.pi / sup.length) ** 4
    M, C, Kt = track_matrices(sup, Y, omega2)
    x_mid = sup.x[n_sleepers // 2] + track.spacing_m / 2
    f_load = np.zeros(len(M))
    f_load[:K] = mode_shapes(np.array([x_mid]), K, track.m, sup.length)[0]
    freqs = np.linspace(800.0, 2200.0, 281)
    w = 2 * math.pi * freqs
    mag = [abs(f_load @ np.linalg.solve(Kt - wi**2 * np.diag(M) + 1j * wi * C, f_load)) for wi in w]
    return float(freqs[int(np.argmax(mag))])


@pytest.mark.slow
def test_pinned_pinned_resonance_needs_more_modes_than_bays():
    """40 bays. With sleepers half a bay from the ends, mode K = 40 has its antinodes at the
    sleepers, so the pinned-pinned shape (nodes at the sleepers) needs K >= 41."""
    track = track_preset("zhai1997")
    f_pp = pinned_pinned_frequency(track.EI, track.m, track.spacing_m)
    assert f_pp == pytest.approx(1.5e3, rel=0.05)
    for K in (41, 80):
        assert _midspan_receptance_peak(K) == pytest.approx(f_pp, rel=0.02)
    for K in (20, 40):
        assert abs(_midspan_receptance_peak(K) / f_pp - 1) > 0.2  # no such peak


def test_sleeper_peaks_of_a_slow_car_on_a_smooth_track_are_its_static_loads():
    """At 5 km/h over 1 mm of smooth rail the track stays in its static state: every sleeper's
    largest rail-seat force is its static pad force, the rail-seat, ballast and subgrade
    forces each sum to the four wheel loads (gravity acts on the vehicle alone, no shear), and
    the largest is the share of a beam on elastic foundation under the bogie's two wheels."""
    from vict_mc.engine.batch import run_models

    track = track_preset("zhai1997", Kw=0.0, Cw=0.0)
    case = Case(vehicle_preset("C62A", speed_kmh=5.0), track, solver=Solver(margin_m=8.0, run_distance_m=1e-3))
    m = assemble(case)
    peaks = run_models([m])[0].sleeper_peaks
    K, N, P0 = m.K, m.N, m.P0
    q, zs = m.X0[N_VEH : N_VEH + K], m.X0[N_VEH + K : N_VEH + K + N]
    static = m.supports.Kp * (m.Y @ q - zs)
    seat = peaks["rail_seat_force"]
    assert np.max(np.abs(seat - static)) < 5e-3 * static.max()
    for name in ("rail_seat_force", "ballast_force", "subgrade_force"):
        assert peaks[name].sum() == pytest.approx(4 * P0, rel=5e-3), name
    Ks = 1.0 / (1.0 / track.Kp + 1.0 / track.Kb + 1.0 / track.Kf)
    i = int(np.argmax(seat))
    share = Ks * _boef_deflection(track, P0, m.supports.x[i], m.x_w0)
    assert seat[i] == pytest.approx(share, rel=0.02)
    assert 0.3 * P0 < seat[i] < 0.45 * P0  # not an empty agreement: about 37 % of a wheel's load
    assert peaks["sleeper_disp"][i] == pytest.approx(zs[i], rel=5e-3)

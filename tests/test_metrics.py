"""P1/P2 extraction (vict_mc.engine.metrics) on synthetic forces whose answers are known independently.

The synthetic wheel/rail force, with u = t - t_ref, is

    F(t) = P0 + A1 cos²(π (u - u1) / w)   for |u - u1| < w/2   (the "P1" spike, w = 0.3 ms)
              + A2 sin(π u / T)           for 0 <= u <= T      (the "P2" hump, T = 16 ms: a
                                                                 half period of a 31 Hz sine)

Expected values come from the formula itself (for P1) or from its Fourier transform and the
filter's magnitude response ``|H(f)|²`` from ``scipy.signal.sosfreqz`` (for P2), never from the
function under test. Every bound below is derived in the test that uses it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy import integrate, optimize, signal

from vict_mc.engine.metrics import (
    CONTACT_LOSS_LIMIT_MS,
    LANDING_LEAD_MS,
    WARN_CONTACT_LOST,
    WARN_NOT_REACHED,
    WARN_P1_AT_EDGE,
    WARN_P1_LANDING,
    WARN_P2_NOT_RECORDED,
    WARNING_REASONS,
    contact_losses,
    edge_pad_length,
    flight_at_defect,
    impact_forces,
    impact_peaks,
    instance_metrics,
    instance_status,
    instance_warnings,
    landing_flight,
    lowpass_zero_phase,
    p1_edge,
    passage_impacts,
    summarise_impacts,
)
from vict_mc.model.irregularity import Corrugation, DippedJoint, StepJoint, WheelFlat
from vict_mc.model.params import MetricOptions, Solver

P0, A1, A2 = 100e3, 100e3, 50e3
"""Static load, spike and hump amplitudes [N]."""
W, U1, T = 0.3e-3, 0.4e-3, 16e-3
"""Spike width, spike centre after t_ref, hump duration [s]."""
T_REF = 0.05
"""Reference time [s] (not zero, so that offsets between t0 and t_ref matter)."""
PRE, POST = 30e-3, 40e-3
"""Record from t_ref - PRE to t_ref + POST [s] (the MetricOptions defaults)."""
OPT = MetricOptions()


def force(t: np.ndarray, a1: float = A1, a2: float = A2) -> np.ndarray:
    """The synthetic force [N] at times t [s]."""
    u = np.asarray(t, dtype=float) - T_REF
    spike = np.where(np.abs(u - U1) < W / 2, np.cos(np.pi * (u - U1) / W) ** 2, 0.0)
    hump = np.where((u >= 0) & (u <= T), np.sin(np.pi * np.clip(u, 0, T) / T), 0.0)
    return P0 + a1 * spike + a2 * hump


def record(dt: float, a1=A1, a2=A2, shift: float = 0.0, post: float = POST):
    """(t0, samples) of the force from t_ref - PRE + shift to about t_ref + post."""
    t0 = T_REF - PRE + shift
    n = round((PRE + post - shift) / dt) + 1
    return t0, force(t0 + np.arange(n) * dt, a1, a2)


# --- Fourier transforms of the two components (unit amplitude), and their large-f envelopes --


def spike_ft(f: np.ndarray) -> np.ndarray:
    """|FT| [s] of cos²(π u / w) on |u| < w/2 (= 1/2 + cos(2π u / w) / 2)."""
    x = np.asarray(f) * W
    return np.abs(W / 2 * np.sinc(x) + W / 4 * (np.sinc(x - 1) + np.sinc(x + 1)))


def hump_ft_centred(f: np.ndarray) -> np.ndarray:
    """FT [s] of sin(π u / T) on [0, T] times exp(iπ f T), which is real: the hump centred."""
    x = np.asarray(f) * T
    return T / 2 * (np.sinc(x - 0.5) + np.sinc(x + 0.5))


def spike_env(f: np.ndarray) -> np.ndarray:
    """Upper bound of spike_ft for f w > 1: (w/2) / (π x (x² - 1)), x = f w."""
    x = np.asarray(f) * W
    return W / 2 / (np.pi * x * (x**2 - 1))


def hump_env(f: np.ndarray) -> np.ndarray:
    """Upper bound of |hump FT| for 2 f T > 1: (2T/π) / (4 f² T² - 1)."""
    return 2 * T / np.pi / (4 * (np.asarray(f) * T) ** 2 - 1)


def spike_tail(F: float) -> float:
    """Closed form of ∫ spike_env over |f| > F (both signs) [1]."""
    x = F * W
    return math.log(x**2 / (x**2 - 1)) / (2 * np.pi)


def hump_tail(F: float) -> float:
    """Closed form of ∫ hump_env over |f| > F (both signs) [1]."""
    u = 2 * T * F
    return math.log((u + 1) / (u - 1)) / np.pi


def butter(fc: float, dt: float, order: int = 4) -> np.ndarray:
    return signal.butter(order, fc, fs=1 / dt, output="sos")


def gain2(sos: np.ndarray, f: np.ndarray, dt: float) -> np.ndarray:
    """|H(f)|² of the digital filter: the gain of the forward-backward pass."""
    return np.abs(signal.sosfreqz(sos, worN=np.asarray(f, float), fs=1 / dt)[1]) ** 2


def alias_bound(fc: float, dt: float, a1: float, a2: float) -> float:
    """Bound [N] on what the spectral images k/dt (k != 0) of the sampled force add to the
    filtered force: ∫ |H|² Σ_k |X(f - k/dt)| df over the baseband. For |f| <= F (F well below
    1/(2 dt)), |f - k/dt| >= k/dt - F and the envelopes are decreasing; above F, |H|² <= |H(F)|²
    and the images cover |f| > 1/(2 dt) once."""
    fs = 1 / dt
    F = min(fs / 4, 200 * fc)
    f = np.linspace(0, F, 20001)
    g_l1 = 2 * integrate.trapezoid(gain2(butter(fc, dt), f, dt), f)
    k = np.arange(1, 100_001)
    images = 2 * np.sum(a1 * spike_env(k * fs - F) + a2 * hump_env(k * fs - F))
    far = gain2(butter(fc, dt), [F], dt)[0] * (a1 * spike_tail(fs / 2) + a2 * hump_tail(fs / 2))
    return g_l1 * images + far


# --- P1 ---------------------------------------------------------------------------------------


def spike_peak() -> float:
    """Supremum [N] of the continuous force over the P1 window (found on the spike: outside it
    the force is at most P0 + A2, far below P0 + A1)."""
    assert A2 < A1
    res = optimize.minimize_scalar(
        lambda t: -force(np.array([t]))[0],
        bounds=(T_REF + U1 - W / 2, T_REF + U1 + W / 2),
        method="bounded",
        options={"xatol": 1e-13},
    )
    return -res.fun


def test_p1_is_the_raw_peak_of_the_force():
    """With a sample exactly on the spike centre, F(t_ref + u1) <= P1 <= sup F (a 2 N bracket:
    the hump's slope moves the true maximum a fraction of a microsecond)."""
    dt = 2.5e-5
    t0, x = record(dt)
    p1, _ = impact_forces(x, dt, T_REF, OPT, P0, t0=t0)
    on_centre = force(np.array([T_REF + U1]))[0]
    sup = spike_peak()
    assert sup - on_centre < 5.0  # the bracket is narrow, so the test is sharp
    assert on_centre * (1 - 1e-12) <= p1 <= sup * (1 + 1e-12)


def test_p1_dt_independence_within_sampling_bound():
    """P1 at 10 µs and 40 µs steps, the spike centre on neither grid. Each sampled maximum lies
    in [L(dt), sup F], where L(dt) is the least the nearest sample (within dt/2 of the centre)
    can read: P0 + A1 cos²(π dt / 2w) + A2 sin(π (u1 - dt/2) / T). So the two P1 differ by at
    most sup F - min L (about 4.4 kN here: a 0.3 ms spike is only 7.5 samples of 40 µs wide)."""
    sup = spike_peak()
    p1s, lows = [], []
    for dt in (1e-5, 4e-5):
        t0, x = record(dt, shift=0.37 * 4e-5)
        p1s.append(impact_forces(x, dt, T_REF, OPT, P0, t0=t0)[0])
        spike_low = A1 * math.cos(math.pi * dt / (2 * W)) ** 2
        lows.append(P0 + spike_low + A2 * math.sin(math.pi * (U1 - dt / 2) / T))
        assert lows[-1] * (1 - 1e-12) <= p1s[-1] <= sup * (1 + 1e-12)
    assert abs(p1s[0] - p1s[1]) <= sup - min(lows)


# --- P2 ---------------------------------------------------------------------------------------


def heavy_record(dt: float, ripple: float = 0.0):
    """(t0, samples): the spike, then a hump of 200 kN over 8 ms that is above the spike's top by
    the P1 window's end (2 ms), as the P2 rise of a heavy wheelset is; ``ripple`` [N]: a small
    bump at 0.1 ms, before the spike."""
    t0 = T_REF - PRE
    t = t0 + np.arange(round((PRE + POST) / dt) + 1) * dt
    u = t - T_REF
    hump = 200e3 * np.where((u >= 0) & (u <= 8e-3), np.sin(np.pi * np.clip(u, 0, 8e-3) / 8e-3), 0.0)
    bump = ripple * np.where(np.abs(u - 0.1e-3) < 0.05e-3, np.cos(np.pi * (u - 0.1e-3) / 0.1e-3) ** 2, 0.0)
    return t0, force(t, a2=0.0) + hump + bump


def test_p1_is_the_first_contact_peak_not_the_p2_flank_at_the_window_end():
    dt = 2.5e-5
    t0, x = heavy_record(dt)
    u = t0 + np.arange(x.size) * dt - T_REF
    spike = (u > U1 - W / 2) & (u < U1 + W / 2)
    imp = impact_peaks(x, dt, T_REF, OPT, P0, t0=t0)
    assert imp.p1 == np.max(x[spike]) and abs(imp.p1_time - U1) < W / 4 and imp.p1_edge is None
    in_window = (u >= -1e-9) & (u <= 2e-3 + 1e-9)
    assert np.max(x[in_window]) == x[in_window][-1] > imp.p1 * 1.03  # the window's maximum: the P2 flank


def test_p1_does_not_move_with_the_end_of_its_window():
    dt = 2.5e-5
    t0, x = heavy_record(dt)
    p1s = {end: impact_forces(x, dt, T_REF, MetricOptions(p1_window_ms=(0.0, end)), P0, t0=t0)[0]
           for end in (1.0, 2.0, 3.0)}  # fmt: skip
    assert p1s[1.0] == p1s[2.0] == p1s[3.0]


def test_p1_skips_a_ripple_above_p0_before_the_impact():
    dt = 2.5e-5
    t0, x = heavy_record(dt, ripple=2e3)
    imp = impact_peaks(x, dt, T_REF, OPT, P0, t0=t0)
    assert abs(imp.p1_time - U1) < W / 4 and imp.p1 > P0 + 0.9 * A1


def test_p2_time_is_the_filtered_peak_time_of_the_hump():
    dt = 2.5e-5
    t0, x = record(dt)
    imp = impact_peaks(x, dt, T_REF, OPT, P0, t0=t0)
    y = lowpass_zero_phase(x, dt, OPT.p2_cutoff_hz, OPT.p2_filter_order)
    assert imp.p2 == pytest.approx(float(np.max(y)))
    assert abs(imp.p2_time - T / 2) < 0.5e-3  # the 16 ms hump peaks at 8 ms


def zero_phase_reference(x: np.ndarray, base: float, fc: float, dt: float, order: int = 4):
    """Exact zero-phase filtering of an infinite record equal to ``base`` outside ``x``: DFT of
    x - base zero-padded by 4 s (the impulse response of |H|² decays far faster), times |H(f)|²
    at the DFT frequencies, inverse DFT."""
    n = x.size + round(4.0 / dt)
    spectrum = np.fft.rfft(x - base, n)
    f = np.fft.rfftfreq(n, dt)
    return base + np.fft.irfft(spectrum * gain2(butter(fc, dt, order), f, dt), n)[: x.size]


@pytest.mark.parametrize(("fc", "dt"), [(100.0, 4e-5), (100.0, 1e-5), (25.0, 4e-5)])
def test_p2_equals_exact_zero_phase_filtering(fc, dt):
    """P2 = max over the P2 window of the reference above, to rounding (0.01 N on 150 kN).
    At 25 Hz the filter's memory (slowest pole decays as exp(-60 t)) is longer than the record's
    static lead-in, so this also checks the edge handling: SciPy's default padding (15 samples)
    reads P2 about 1.2 kN low here."""
    opt = MetricOptions(p2_cutoff_hz=fc)
    t0, x = record(dt)
    _, p2 = impact_forces(x, dt, T_REF, opt, P0, t0=t0)
    t = t0 + np.arange(x.size) * dt
    inside = (t >= T_REF - 1e-9) & (t <= T_REF + 20e-3 + 1e-9)
    expected = zero_phase_reference(x, P0, fc, dt)[inside].max()
    assert abs(p2 - expected) <= 1e-7 * P0


def test_p2_of_a_slow_hump_from_the_magnitude_response():
    """The hump alone (no spike): P2 = P0 + A2 κ, with κ the filtered hump at its centre,
    κ = 2 ∫_0^{1/2dt} X_c(f) |H(f)|² df, X_c the centred hump's (real) transform. Tolerance:
    the images of the sampled hump (alias_bound) plus the quadrature's own change on halving
    the frequency step.

    Note κ is not the gain at 31 Hz (1 - 9e-5): the hump's kinks at its ends put content near
    and above the cut-off, and the Butterworth's ringing reads the hump about 2 % high. The
    last assertion pins that statement of the module docstring."""
    dt = 2.5e-5
    t0, x = record(dt, a1=0.0)
    _, p2 = impact_forces(x, dt, T_REF, OPT, P0, t0=t0)

    def kappa(df: float) -> float:
        f = np.arange(0.0, 0.5 / dt + df / 2, df)
        return 2 * integrate.trapezoid(hump_ft_centred(f) * gain2(butter(100.0, dt), f, dt), f)

    k_fine, k_coarse = kappa(0.05), kappa(0.1)
    tol = alias_bound(100.0, dt, 0.0, A2) + 2 * A2 * abs(k_fine - k_coarse)
    assert tol < 10.0
    assert abs(p2 - (P0 + A2 * k_fine)) <= tol
    assert 0.01 < k_fine - 1 < 0.03


def spike_bounds(fc: float, dt: float) -> tuple[float, float]:
    """[L, U] for P2 - P0 of the spike alone. The filtered samples are
    y_n - P0 = Σ_m (x_m - P0) g_k, k = n - m, g_k = 2 dt ∫_0^{1/2dt} |H|² cos(2π f k dt) df, and
    x_m - P0 >= 0. Upper: g_k <= g_0 for all k. Lower, at the sample on the spike centre: for
    |k dt| <= w/2, cos z >= 1 - z²/2 gives g_k >= dt (G0 - 2π² (w/2)² G2), with
    G0 = 2∫|H|² df, G2 = 2∫ f² |H|² df. S = dt Σ (x_m - P0) is the sampled spike area."""
    f = np.linspace(0.0, 0.5 / dt, 400_001)
    g = gain2(butter(fc, dt), f, dt)
    G0, G2 = 2 * integrate.trapezoid(g, f), 2 * integrate.trapezoid(f**2 * g, f)
    _, x = record(dt, a2=0.0)
    S = dt * np.sum(x - P0)
    return S * (G0 - 2 * np.pi**2 * (W / 2) ** 2 * G2), S * G0


def test_spike_alone_leaves_p2_well_below_p1():
    """A spike of area A1 w/2 = 15 N s seen through the 100 Hz filter rises only
    ~ 15 N s x 205 Hz ≈ 3 kN above P0, against A1 = 100 kN for P1 (spike_bounds)."""
    dt = 2.5e-5
    t0, x = record(dt, a2=0.0)
    p1, p2 = impact_forces(x, dt, T_REF, OPT, P0, t0=t0)
    lo, hi = spike_bounds(100.0, dt)
    assert lo * (1 - 1e-9) <= p2 - P0 <= hi * (1 + 1e-9)
    assert p2 - P0 < 0.05 * (p1 - P0)


def test_p2_falls_monotonically_with_the_cutoff_for_a_spike():
    """Why: the spike is much shorter than 1/fc, so the filter sees an impulse of area S and
    the filtered peak is S G0 (spike_bounds), where G0 = 2∫|H(f)|² df grows in proportion to
    the cut-off (1.026 x 2 fc for order 4). Lowering the cut-off spreads the same impulse over
    a longer time, so the peak falls. The brackets at neighbouring cut-offs are disjoint, so the
    strict ordering is a consequence of the bounds, not of luck. (With the 16 ms hump added the
    order breaks: the hump's overshoot peaks near a 100 Hz cut-off.)"""
    dt = 1e-5
    t0, x = record(dt, a2=0.0)
    cutoffs = (400.0, 200.0, 100.0, 50.0, 25.0)
    p2s, brackets = [], []
    for fc in cutoffs:
        p2s.append(impact_forces(x, dt, T_REF, MetricOptions(p2_cutoff_hz=fc), P0, t0=t0)[1] - P0)
        brackets.append(spike_bounds(fc, dt))
        lo, hi = brackets[-1]
        assert lo * (1 - 1e-9) <= p2s[-1] <= hi * (1 + 1e-9)
    assert all(b_low[1] < b_high[0] for b_high, b_low in itertools.pairwise(brackets))
    assert all(a > b for a, b in itertools.pairwise(p2s))


def test_p2_dt_independence_within_spectral_bound():
    """P2 at dt_f = 10 µs and dt_c = 40 µs (the coarse grid a subset of the fine one). With
    y_f, y_c the two filtered records and X the force's transform (less P0):
    |y_f - y_c| on the coarse grid <= ∫_{|f|<1/2dt_c} |X| | |H_f|² - |H_c|² | df
      + |H_f(1/2dt_c)|² ∫_{|f|>1/2dt_c} |X| df + alias_bound(dt_f) + alias_bound(dt_c),
    and the fine maximum exceeds the fine record's maximum on the coarse grid by at most
    sup|z''| dt_c² / 8, z the band-limited interpolant of y_f, because the continuous maximum
    is interior (the hump's top, near t_ref + 8 ms, where z' = 0) and a coarse sample lies
    within dt_c / 2 of it; sup|z''| <= (2π)² (∫_{|f|<1/2dt_c} f² |X| |H_f|² df
    + (1/2dt_f)² (band + alias_bound(dt_f))). |X| <= A1 |spike FT| + A2 |hump FT|."""
    fc, dt_f, dt_c = 100.0, 1e-5, 4e-5
    shift = 0.37 * dt_c
    p2 = {}
    for dt in (dt_f, dt_c):
        t0, x = record(dt, shift=shift)
        p2[dt] = impact_forces(x, dt, T_REF, OPT, P0, t0=t0)[1]
    f = np.linspace(0.0, 0.5 / dt_c, 250_001)
    x_abs = A1 * spike_ft(f) + A2 * np.abs(hump_ft_centred(f))
    g_f, g_c = gain2(butter(fc, dt_f), f, dt_f), gain2(butter(fc, dt_c), f, dt_c)
    filters = 2 * integrate.trapezoid(x_abs * np.abs(g_f - g_c), f)
    band = g_f[-1] * (A1 * spike_tail(0.5 / dt_c) + A2 * hump_tail(0.5 / dt_c))
    alias_f, alias_c = alias_bound(fc, dt_f, A1, A2), alias_bound(fc, dt_c, A1, A2)
    curvature = (2 * np.pi) ** 2 * (
        2 * integrate.trapezoid(f**2 * x_abs * g_f, f) + (0.5 / dt_f) ** 2 * (band + alias_f)
    )
    bound = filters + band + alias_f + alias_c + curvature * dt_c**2 / 8
    assert bound < 1e-3 * (p2[dt_f] - P0)  # the bound is meaningful: under 0.1 % of P2 - P0
    assert abs(p2[dt_f] - p2[dt_c]) <= bound


# --- edges, windows, validation ---------------------------------------------------------------


def test_constant_force_gives_the_constant():
    dt, c = 3.7e-5, 98_765.4321
    x = np.full(1900, c)
    p1, p2 = impact_forces(x, dt, T_REF, OPT, P0, t0=T_REF - PRE)
    assert p1 == c
    assert abs(p2 - c) <= 1e-12 * c


def test_p2_does_not_depend_on_the_static_lead_in():
    """Holding the edge value outside the record makes a shorter static lead-in (5 ms instead
    of 30 ms, far less than the filter's memory at 25 Hz) change P2 by rounding only."""
    dt, opt = 4e-5, MetricOptions(p2_cutoff_hz=25.0)
    t0, x = record(dt)
    cut = round(25e-3 / dt)
    p2_long = impact_forces(x, dt, T_REF, opt, P0, t0=t0)[1]
    p2_short = impact_forces(x[cut:], dt, T_REF, opt, P0, t0=t0 + cut * dt)[1]
    assert abs(p2_long - p2_short) <= 1e-7 * P0


def test_windows_outside_the_record_give_nan():
    dt = 4e-5
    t0, x = record(dt, post=10e-3)  # ends 10 ms after t_ref: P1 window inside, P2 window not
    p1, p2 = impact_forces(x, dt, T_REF, OPT, P0, t0=t0)
    assert math.isfinite(p1) and math.isnan(p2)
    t0, x = record(dt, shift=PRE + 0.5e-3)  # starts 0.5 ms after t_ref: neither window inside
    p1, p2 = impact_forces(x, dt, T_REF, OPT, P0, t0=t0)
    assert math.isnan(p1) and math.isnan(p2)


def test_window_ending_on_the_last_sample_counts_as_inside():
    dt = 4e-5
    t0, x = record(dt, post=20e-3)  # last sample exactly at t_ref + 20 ms
    assert math.isfinite(impact_forces(x, dt, T_REF, OPT, P0, t0=t0)[1])
    assert math.isnan(impact_forces(x[:-1], dt, T_REF, OPT, P0, t0=t0)[1])


def test_windows_bound_the_search():
    """Larger forces just outside the windows do not count; a sample on a window's end does.
    Raw, without the spike: a local maximum 5 kN up on the P1 window's last sample (t_ref + 2 ms)
    and 50 kN spikes two samples before t_ref and two after the window's end. Filtered: a 16 ms
    hump of 2 A2 centred at t_ref + 32 ms, whose filtered peak lies outside the P2 window; P2 is
    the exact filtered maximum within it."""
    dt = 4e-5
    t0, x = record(dt, a1=0.0)
    t = t0 + np.arange(x.size) * dt
    i_ref, i_end = round((T_REF - t0) / dt), round((T_REF + 2e-3 - t0) / dt)
    x[i_end] += 5e3
    x[[i_ref - 2, i_end + 2]] += 50e3
    x = x + 2 * A2 * np.where(np.abs(t - T_REF - 32e-3) < T / 2, np.cos(np.pi * (t - T_REF - 32e-3) / T), 0)
    p1, p2 = impact_forces(x, dt, T_REF, OPT, P0, t0=t0)
    assert p1 == x[i_end]
    y = zero_phase_reference(x, P0, 100.0, dt)
    inside = (t >= T_REF - 1e-9) & (t <= T_REF + 20e-3 + 1e-9)
    assert y.max() > y[inside].max() + 10e3  # the test is sharp: outside, y is much larger
    assert abs(p2 - y[inside].max()) <= 1e-7 * P0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -1e-5}, "dt"),
        ({"dt": math.nan}, "dt"),
        ({"force": np.array([1.0, math.nan, 2.0])}, "non-finite"),
        ({"force": np.ones((2, 10))}, "1-D"),
        ({"force": np.array([])}, "1-D"),
        ({"t_ref": math.inf}, "t_ref"),
        ({"P0": math.nan}, "P0"),
        ({"options": MetricOptions(p2_cutoff_hz=20e3)}, "Nyquist"),
    ],
)
def test_invalid_input_is_rejected(kwargs, match):
    args = {"force": np.full(2000, P0), "dt": 4e-5, "t_ref": T_REF, "options": OPT, "P0": P0}
    args["t0"] = T_REF - PRE
    with pytest.raises(ValueError, match=match):
        impact_forces(**(args | kwargs))


def test_edge_padding_outlasts_the_filter_memory():
    """The pad covers the slowest pole's decay to 1e-12: at 100 Hz, 40 µs, the poles' real part
    is -ω_c sin(π/8), so the pad is about ln(1e12) / (2π 100 sin(π/8) 40e-6) ≈ 2900 samples."""
    n = edge_pad_length(4, 100.0, 4e-5)
    expected = math.log(1e12) / (2 * math.pi * 100 * math.sin(math.pi / 8) * 4e-5)
    assert abs(n - expected) <= 0.01 * expected


def test_filter_holds_each_edge_value_outside_the_record():
    """A short record (8 ms) that starts at 1 and ends at 2 filters as the same record with
    its edge values held for 4 s on each side (filtered there with SciPy's defaults, whose
    edge effects are then 4 s away and long decayed)."""
    dt, hold = 4e-5, round(4.0 / 4e-5)
    x = np.r_[np.full(100, 1.0), np.full(100, 2.0)] + 0.1 * np.sin(np.arange(200) / 7)
    held = np.r_[np.full(hold, x[0]), x, np.full(hold, x[-1])]
    reference = signal.sosfiltfilt(butter(100.0, dt), held)[hold : hold + x.size]
    assert np.max(np.abs(lowpass_zero_phase(x, dt, 100.0, 4) - reference)) <= 1e-9


# --- summarise_impacts ------------------------------------------------------------------------


def test_summarise_reports_the_wheel_that_meets_the_defect_first_and_every_wheel_in_its_columns():
    """Wheel 1 (first at the defect): spike 80 kN; wheel 2: 120 kN; wheel 3 did not pass (NaN
    t_ref, junk force); wheel 4: 100 kN, recorded only 10 ms past t_ref (trailing NaN). Wheel 1
    is reported although wheel 2 hits harder; each wheel's own P1 and P2 are in its columns."""
    dt = 4e-5
    t_ref = np.array([T_REF, T_REF + 0.1, math.nan, T_REF + 0.3])
    windows, starts = [], []
    for j, a1 in enumerate((80e3, 120e3, 0.0, 100e3)):
        t0, x = record(dt, a1=a1)
        windows.append(x)
        starts.append(t0 + (t_ref[j] - T_REF if j != 2 else 0.0))
    windows[2] = np.full_like(windows[2], math.nan)
    windows[3] = windows[3].copy()
    windows[3][round((PRE + 10e-3) / dt) :] = math.nan
    out = summarise_impacts(np.array(windows), starts, dt, t_ref, OPT, P0)
    assert out["impact_wheel"] == 1
    for j in (1, 2):
        imp = impact_peaks(windows[j - 1], dt, t_ref[j - 1], OPT, P0, t0=starts[j - 1])
        assert out[f"p1_w{j}_kN"] == imp.p1 / 1e3 and out[f"p2_w{j}_kN"] == imp.p2 / 1e3
    assert (out["p1_kN"], out["p2_kN"]) == (out["p1_w1_kN"], out["p2_w1_kN"])
    assert out["p1_time_ms"] == pytest.approx(U1 * 1e3, abs=dt * 1e3)
    assert out["p1_w2_kN"] > P0 / 1e3 + 110 and math.isnan(out["p1_w3_kN"]) and math.isnan(out["p2_w3_kN"])
    assert math.isfinite(out["p1_w4_kN"]) and math.isnan(out["p2_w4_kN"])


def test_a_vehicles_pass_is_the_largest_p1_and_p2_of_any_wheel_and_nan_only_without_one():
    """p1_max_kN and p2_max_kN: the largest per-wheel P1 and P2 (here wheel 4's P1, the hardest
    spike, and wheel 2's P2, the largest hump, though wheel 1 is reported), over the wheels that
    have one (wheel 4's P2 is not recorded, wheel 3 did not pass); NaN where no wheel passed."""
    dt = 4e-5
    t_ref = np.array([T_REF, T_REF + 0.1, math.nan, T_REF + 0.3])
    windows, starts = [], []
    for j, (a1, a2) in enumerate(((80e3, A2), (120e3, 1.5 * A2), (0.0, A2), (200e3, A2))):
        t0, x = record(dt, a1=a1, a2=a2)
        windows.append(x)
        starts.append(t0 + (t_ref[j] - T_REF if j != 2 else 0.0))
    windows[3] = windows[3].copy()
    windows[3][round((PRE + 10e-3) / dt) :] = math.nan  # wheel 4: P1 recorded, P2 not
    out = summarise_impacts(windows, starts, dt, t_ref, OPT, P0)
    assert out["impact_wheel"] == 1 and out["p2_max_kN"] > out["p2_kN"]
    assert out["p1_max_kN"] == max(out[f"p1_w{j}_kN"] for j in (1, 2, 4)) == out["p1_w4_kN"]
    assert out["p2_max_kN"] == max(out[f"p2_w{j}_kN"] for j in (1, 2)) == out["p2_w2_kN"]
    none = summarise_impacts([None, None], [math.nan, math.nan], dt, [math.nan, math.nan], OPT, P0)
    assert math.isnan(none["p1_max_kN"]) and math.isnan(none["p2_max_kN"])


def test_summarise_does_not_switch_wheels_when_the_first_one_is_cut_short():
    """Wheel 1's record ends before its P2 window does: its P2 is NaN, and wheel 2 (complete,
    and harder) is still not reported in its place."""
    dt = 4e-5
    t0, x = record(dt, post=10e-3)
    t0b, xb = record(dt, a1=150e3)
    out = summarise_impacts([x, xb], [t0, t0b + 0.1], dt, [T_REF, T_REF + 0.1], OPT, P0)
    assert out["impact_wheel"] == 1 and math.isnan(out["p2_kN"]) and math.isfinite(out["p2_w2_kN"])


def test_summarise_with_no_wheel_passing():
    out = summarise_impacts([None, np.full(10, P0)], [0.0, math.nan], 4e-5, [math.nan, 0.0], OPT, P0)
    assert out["impact_wheel"] == 0 and math.isnan(out["p1_kN"]) and math.isnan(out["p2_kN"])


def test_summarise_tie_goes_to_the_first_wheel():
    dt = 4e-5
    t0, x = record(dt)
    out = summarise_impacts([x, 2 * x], [t0, t0], dt, [T_REF, T_REF], OPT, P0)
    assert out["impact_wheel"] == 1 and out["p1_kN"] == out["p1_w1_kN"] < out["p1_w2_kN"]


def test_summarise_rejects_mismatched_lengths():
    with pytest.raises(ValueError, match="one entry per wheel"):
        summarise_impacts([np.ones(5)], [0.0, 0.0], 4e-5, [0.0], OPT, P0)


# --- warnings: where the edges of P1's window, and the wheel leaving the rail, are seen ---------


def test_p1_edge_is_none_when_the_peak_lies_inside_the_window():
    dt = 2.5e-5
    t0, x = record(dt)
    assert p1_edge(x, dt, T_REF, OPT, P0, t0=t0) is None


def test_p1_edge_is_the_end_while_the_force_still_rises_there():
    """The spike peaks at u1 = 0.4 ms; a window ending at 0.3 ms ends on its rising flank."""
    dt = 2.5e-5
    t0, x = record(dt)
    assert p1_edge(x, dt, T_REF, MetricOptions(p1_window_ms=(0.0, 0.3)), P0, t0=t0) == "end"


def test_p1_edge_is_the_start_when_the_force_falls_from_before_it():
    """A window starting at 0.5 ms, after the spike's peak, starts on its falling flank."""
    dt = 2.5e-5
    t0, x = record(dt)
    assert p1_edge(x, dt, T_REF, MetricOptions(p1_window_ms=(0.5, 2.0)), P0, t0=t0) == "start"


def test_p1_edge_is_none_for_a_window_outside_the_record():
    dt = 2.5e-5
    t0, x = record(dt, post=1e-3)
    assert p1_edge(x, dt, T_REF, OPT, P0, t0=t0) is None


def test_contact_losses_are_the_runs_of_zero_force_with_their_sample_times():
    x = np.array([1.0, 0.0, 0.0, 2.0, 0.0, 3.0, 0.0, 0.0, 0.0])
    assert contact_losses(x, 0.5, t0=10.0) == [(10.5, 11.0), (12.0, 12.0), (13.0, 14.0)]
    assert contact_losses(np.ones(4), 0.5) == []


def test_flight_at_defect_takes_losses_overlapping_the_p1_window_or_spanning_the_p2_start():
    """Samples every 0.1 ms from t_ref - 5 ms; off the rail from -3 to -1 ms (before both
    windows: not counted), from 1.5 to 4.4 ms (overlaps P1's 0-2 ms) and 10-11.9 ms (after)."""
    dt, t0 = 1e-4, T_REF - 5e-3
    u = (t0 + np.arange(300) * dt - T_REF) * 1e3
    off = ((u >= -3) & (u < -1)) | ((u >= 1.5) & (u < 4.45)) | ((u >= 10) & (u < 11.95))
    x = np.where(off, 0.0, P0)
    start, lasted = flight_at_defect(x, dt, T_REF, OPT, t0=t0)
    assert start == pytest.approx(1.5e-3) and lasted == pytest.approx(3.0e-3)
    spans_p2_start = MetricOptions(p2_window_ms=(10.5, 20.0))
    assert flight_at_defect(x, dt, T_REF, spans_p2_start, t0=t0)[0] == pytest.approx(1.5e-3)
    late = np.where((u >= 10) & (u < 11.95), 0.0, P0)
    assert flight_at_defect(late, dt, T_REF, OPT, t0=t0) is None
    assert flight_at_defect(late, dt, T_REF, spans_p2_start, t0=t0) == pytest.approx((10e-3, 2e-3))


def test_instance_status_is_ok_or_the_warnings_joined():
    assert instance_status(()) == "ok"
    assert instance_status(("a (x)", "b (y)")) == "warning: a (x); b (y)"


# Constructed cases, run once together (Table 2 / C62A model, 3 m margins, 80 km/h).
WARNING_CASES = {
    "clean": ({"irregularities": [DippedJoint(0.02, 1.0)]}, ()),
    "corrugation only": (
        {"irregularities": [Corrugation(0.1, 3e-4, 1.0, 1.0)], "solver": Solver(margin_m=3.0, run_distance_m=2.5)},
        (),
    ),
    "beyond the run": (
        {"irregularities": [DippedJoint(0.02, 3.0)], "solver": Solver(margin_m=3.0, run_distance_m=1.0)},
        (WARN_NOT_REACHED,),
    ),
    "P1 window past the run": (
        {"irregularities": [DippedJoint(0.02, 1.0)], "solver": Solver(margin_m=3.0, run_distance_m=1.02)},
        (WARN_NOT_REACHED,),
    ),
    "P2 window past the run": (
        {"irregularities": [DippedJoint(0.02, 1.0)], "solver": Solver(margin_m=3.0, run_distance_m=1.1)},
        (WARN_P2_NOT_RECORDED,),
    ),
    "P1 window ends on the rise": (
        {"irregularities": [DippedJoint(0.02, 1.0)], "metrics": MetricOptions(p1_window_ms=(0.0, 0.1))},
        (WARN_P1_AT_EDGE,),
    ),
    "step up: the impact is where the wheel touches the corner": ({"irregularities": [StepJoint(1e-3, 1.0)]}, ()),
    "step down: the wheel flies off it": (
        {"irregularities": [StepJoint(-2e-3, 1.0)]},
        (WARN_P1_AT_EDGE, WARN_CONTACT_LOST),
    ),
}


@pytest.fixture(scope="module")
def warning_runs():
    from helpers import make_case

    from vict_mc.engine.batch import run_models
    from vict_mc.model.assembly import assemble

    cases = {name: make_case(80.0, **kw) for name, (kw, _) in WARNING_CASES.items()}
    raws = run_models([assemble(c) for c in cases.values()], threads=2)
    return dict(zip(cases, raws, strict=True))


@pytest.mark.parametrize("name", list(WARNING_CASES))
def test_instance_warnings_of_constructed_cases(warning_runs, name):
    raw = warning_runs[name]
    values = instance_metrics(raw)
    found = instance_warnings(raw, values)
    assert tuple(w.split(" (")[0] for w in found) == WARNING_CASES[name][1], found
    assert instance_warnings(raw) == found  # the metrics computed here give the same
    assert all(w.startswith(WARNING_REASONS) and "\n" not in w and ";" not in w for w in found)


def test_an_unreached_defect_says_where_it_is_and_how_far_the_run_goes(warning_runs):
    (reason,) = instance_warnings(warning_runs["beyond the run"])
    assert "dipped_joint, is met after 3.000 m of travel, the run is 1.000 m" in reason
    assert math.isnan(instance_metrics(warning_runs["beyond the run"])["p1_kN"])


def test_a_wheel_flying_off_a_step_down_is_reported_with_its_flight(warning_runs):
    """2 mm down at 80 km/h: the wheel leaves the rail just after the edge and lands some
    3 ms later, so P1 (the static load at the edge) and P2 measure a landing."""
    raw = warning_runs["step down: the wheel flies off it"]
    reason = next(w for w in instance_warnings(raw) if w.startswith(WARN_CONTACT_LOST))
    lasted = float(reason.split("off the rail for ")[1].split(" ms")[0])
    assert lasted > CONTACT_LOSS_LIMIT_MS and raw.model.case.metrics.p1_window_ms[1] > 0
    assert instance_metrics(raw)["p1_kN"] == pytest.approx(raw.model.P0 / 1e3, rel=0.02)


# --- P1 on the model: the first contact peak, the step's corner ---------------------------------


@pytest.fixture(scope="module")
def impact_runs():
    """80 km/h: a dipped joint under a 3000 kg wheelset (P1 and the P2 rise within 2 ms), a 1 mm
    step up, a wheel flat over three turns; and a dipped joint at 250 km/h."""
    import dataclasses

    from helpers import make_case

    from vict_mc.engine.batch import run_models
    from vict_mc.model.assembly import assemble

    heavy = make_case(80.0, irregularities=[DippedJoint(0.02, 1.0)])
    heavy = dataclasses.replace(heavy, vehicle=dataclasses.replace(heavy.vehicle, Mw=3000.0))
    step = make_case(80.0, irregularities=[StepJoint(1e-3, 1.0)])
    flat = make_case(
        80.0,
        irregularities=[WheelFlat(0.05, position_m=0.5, passages=3)],
        solver=Solver(margin_m=3.0, run_distance_m=6.5),
    )
    fast = make_case(250.0, irregularities=[DippedJoint(0.02, 3.0)], solver=Solver())  # as fig07's
    cases = {"heavy": heavy, "step": step, "flat": flat, "fast": fast}
    return dict(zip(cases, run_models([assemble(c) for c in cases.values()], threads=2), strict=True))


def _wheel1(raw, options: MetricOptions):
    m = raw.model
    t_ref = m.passages[0].travel_m / m.v
    x = raw.windows[0][~np.isnan(raw.windows[0])]  # the run may end before the record does
    return impact_peaks(x, m.dt, t_ref, options, m.P0, t0=m.window_start[0] * m.dt)


def test_on_the_model_a_heavy_wheelsets_p1_is_its_contact_peak_whatever_the_window_end(impact_runs):
    raw = impact_runs["heavy"]
    imp = {end: _wheel1(raw, MetricOptions(p1_window_ms=(0.0, end))) for end in (1.5, 2.0, 3.0)}
    assert imp[1.5].p1 == imp[2.0].p1 == imp[3.0].p1 and imp[2.0].p1_edge is None
    assert 0.0 < imp[2.0].p1_time < 1.5e-3 and imp[2.0].p1 > 1.3 * raw.model.P0
    m = raw.model
    u = (m.window_start[0] + np.arange(m.window_len)) * m.dt - m.passages[0].travel_m / m.v
    assert np.max(raw.windows[0][(u >= 0) & (u <= 2e-3)]) > 1.03 * imp[2.0].p1  # the window's maximum: later
    assert instance_metrics(raw)["p1_kN"] == imp[2.0].p1 / 1e3


def test_a_step_up_is_met_where_the_wheel_touches_its_corner_and_p1_follows_at_once(impact_runs):
    step = StepJoint(1e-3, 1.0, R=0.42)
    assert step.reference_m == pytest.approx(1.0 - math.sqrt(2 * 0.42 * 1e-3 - 1e-6), rel=1e-12)
    assert StepJoint(-1e-3, 1.0).reference_m == 1.0 and DippedJoint(0.02, 1.0).reference_m == 1.0
    raw = impact_runs["step"]
    values = instance_metrics(raw)
    assert 0.0 < values["p1_time_ms"] < 1.0 and values["p1_kN"] * 1e3 > 1.3 * raw.model.P0


def test_a_wheel_flat_is_measured_at_every_counted_turn_and_the_largest_hit_reported(impact_runs):
    """0.5 m, then every 2πR = 2.64 m: three passages in 6.5 m, each landing elsewhere in its bay."""
    flat = WheelFlat(0.05, position_m=0.5, passages=3)
    assert flat.passages_m(6.5) == pytest.approx([0.5, 0.5 + 2 * math.pi * 0.42, 0.5 + 4 * math.pi * 0.42])
    assert flat.passages_m(20.0) == flat.passages_m(None) == flat.passages_m(6.5)  # three counted
    assert WheelFlat(0.05, position_m=0.5).passages_m(20.0) == [0.5]  # by default the first meeting
    raw = impact_runs["flat"]
    m, values = raw.model, instance_metrics(raw)
    assert [p.wheel for p in m.passages] == [1, 1, 1] and values["impact_passages"] == 3
    x = raw.windows[0][~np.isnan(raw.windows[0])]  # the run ends before the record does
    hits = [impact_peaks(x, m.dt, p.travel_m / m.v, m.case.metrics, m.P0, m.window_start[0] * m.dt)
            for p in m.passages]  # fmt: skip
    assert values["p1_kN"] == max(h.p1 for h in hits) / 1e3 and values["p2_kN"] == max(h.p2 for h in hits) / 1e3
    rows = passage_impacts(raw)
    assert [(r["wheel"], r["passage"]) for r in rows] == [(1, 1), (1, 2), (1, 3)]
    assert [r["p1_kN"] for r in rows] == [h.p1 / 1e3 for h in hits] and [r["p2_kN"] for r in rows] == [
        h.p2 / 1e3 for h in hits
    ]
    assert max(h.p1 for h in hits) > 1.01 * min(h.p1 for h in hits)  # where the hit lands matters
    assert values["impact_wheel"] == 1 and all(math.isnan(values[f"p1_w{j}_kN"]) for j in (2, 3, 4))


@pytest.mark.slow
def test_a_flats_p1_and_p2_do_not_change_when_the_run_goes_on_past_its_counted_turns():
    """Issue 28.2's acceptance: two counted meetings; runs of 6.5 m (three meetings in it) and
    9 m (four) on the same rail report the same P1 and P2, to the last bit (the meetings after
    the counted ones are run but not counted; the same rail, so that only the run differs)."""
    from helpers import make_case

    from vict_mc.engine.batch import run_models
    from vict_mc.model.assembly import assemble, layout

    flat = WheelFlat(0.05, position_m=0.5, passages=2)
    longer = make_case(80.0, irregularities=[flat], solver=Solver(margin_m=3.0, run_distance_m=9.0, output_every=20))
    rail = layout(longer)[0]
    cases = [dataclasses.replace(longer, supports=rail, solver=dataclasses.replace(longer.solver, run_distance_m=r))
             for r in (6.5, 9.0)]  # fmt: skip
    rows = [instance_metrics(raw) for raw in run_models([assemble(c) for c in cases], threads=2)]
    assert rows[0]["impact_passages"] == rows[1]["impact_passages"] == 2
    assert rows[0]["p1_kN"] == rows[1]["p1_kN"] and rows[0]["p2_kN"] == rows[1]["p2_kN"]
    assert math.isfinite(rows[0]["p2_kN"]) and rows[0]["p1_kN"] > 1.3 * cases[0].vehicle.P0 / 1e3


def test_a_dipped_joint_at_250_kmh_with_the_default_run_has_its_p2(impact_runs):
    """Issue 28.3's acceptance: the default run goes on past the joint for record_post_ms (2.8 m
    at 250 km/h, beyond after_defect_m's 1 m), so P2's 20 ms window is recorded."""
    raw = impact_runs["fast"]
    values = instance_metrics(raw)
    assert math.isfinite(values["p2_kN"]) and values["p2_kN"] * 1e3 > raw.model.P0
    assert not any(w.startswith(WARN_P2_NOT_RECORDED) for w in instance_warnings(raw))
    m = raw.model
    past = m.n_steps * m.dt * m.v - m.passages[0].travel_m
    assert past >= m.v * m.case.metrics.record_post_ms * 1e-3 - m.v * m.dt > m.case.solver.after_defect_m


def test_fig7s_250_kmh_joint_is_a_landing_of_wheel_1_and_says_so(impact_runs):
    """Issue 28.4's acceptance: at 250 km/h wheel 1 flies over the dip's falling side (some 7 ms)
    and lands at the kink, so its P1 is a landing: flagged in p1_landing and a warning naming
    wheel 1; a wheel that keeps contact (80 km/h) is not."""
    raw = impact_runs["fast"]
    m, values = raw.model, instance_metrics(raw)
    assert values["impact_wheel"] == 1 and values["p1_landing"] == 1.0
    (reason,) = [w for w in instance_warnings(raw, values) if w.startswith(WARN_P1_LANDING)]
    assert reason.startswith(f"{WARN_P1_LANDING} (wheel 1: off the rail for ")
    x = raw.windows[0][~np.isnan(raw.windows[0])]
    t_ref, t0 = m.passages[0].travel_m / m.v, m.window_start[0] * m.dt
    start, lasted = landing_flight(x, m.dt, t_ref, values["p1_time_ms"] * 1e-3, m.case.metrics, t0)
    assert lasted * 1e3 > CONTACT_LOSS_LIMIT_MS and start < 0 < values["p1_time_ms"] * 1e-3
    assert np.all(x[: round((t_ref + start + lasted - t0) / m.dt)][-5:] <= 0.0)  # off the rail until then
    assert instance_metrics(impact_runs["heavy"])["p1_landing"] == 0.0


def test_a_landing_is_found_only_in_p1s_lead_up():
    """A constructed record: a 3 ms flight that ends 1 ms before t_ref is P1's landing; the same
    flight ending 5 ms before (beyond LANDING_LEAD_MS) or lasting 0.5 ms (a bounce) is not."""
    dt, opt = 1e-5, MetricOptions()
    t = np.arange(-0.02, 0.03, dt)

    def record(end_ms, length_ms):
        x = np.full(t.size, P0) + A1 * np.exp(-(((t - 0.5e-3) / 2e-4) ** 2))
        x[(t > (end_ms - length_ms) * 1e-3) & (t <= end_ms * 1e-3)] = 0.0
        return x

    assert landing_flight(record(-1.0, 3.0), dt, 0.0, 0.5e-3, opt, t[0]) is not None
    assert impact_peaks(record(-1.0, 3.0), dt, 0.0, opt, P0, t[0]).p1_landing
    assert landing_flight(record(-1.0 - LANDING_LEAD_MS - 2.0, 3.0), dt, 0.0, 0.5e-3, opt, t[0]) is None
    assert landing_flight(record(-1.0, 0.5), dt, 0.0, 0.5e-3, opt, t[0]) is None


def test_at_high_speed_p1_passes_over_the_shoulder_of_the_rise_to_the_contact_peak(impact_runs):
    """At 250 km/h the force's rise has a local maximum about 0.27 ms in, 5 kN above the dip that
    follows; the contact peak comes some 0.4 ms later and is the largest force of the first ms."""
    raw = impact_runs["fast"]
    m, imp = raw.model, _wheel1(impact_runs["fast"], MetricOptions())
    u = (m.window_start[0] + np.arange(m.window_len)) * m.dt - m.passages[0].travel_m / m.v
    first_ms = raw.windows[0][(u >= 0) & (u <= 1e-3)]
    peaks, _ = signal.find_peaks(first_ms)
    assert len(peaks) >= 2 and first_ms[peaks[0]] < imp.p1  # a shoulder comes first
    assert imp.p1 == first_ms.max() and 0.4e-3 < imp.p1_time < 1e-3


def test_a_runs_passages_table_holds_each_counted_meeting_and_the_wheels_p1_is_their_largest(tmp_path):
    """Issue 28.2: the per-passage values in the run folder (``passages.parquet``)."""
    import vict_mc as vm

    path = tmp_path / "flat.toml"
    path.write_text(
        '[study]\nname = "flat"\n[vehicle]\npreset = "C62A"\n[track]\npreset = "zhai1997"\n[solver]\nmargin_m = 3.0\n'
        '[[irregularity]]\nkind = "wheel_flat"\nlength_m = 0.05\nposition_m = 0.5\npassages = 2\n'
    )
    table = vm.run(vm.load_study(path), out=tmp_path / "out", quiet=True)
    passages = vm.open_run(tmp_path / "out").passages
    assert list(passages["passage"]) == [1, 2] and set(passages["wheel"]) == {1}
    assert (passages["instance"] == 0).all() and np.isfinite(passages[["p1_kN", "p2_kN"]].to_numpy()).all()
    assert table.loc[0, "p1_w1_kN"] == passages["p1_kN"].max() and table.loc[0, "p2_w1_kN"] == passages["p2_kN"].max()

"""vict_mc.numerics.risk: the probability that a site sees an exceedance in a year of n passes.

The analytic cases are g = β - (a·u_site + b·u_pass), for which p(site) = Φ((a z - β)/b) with
z = u_site·a/|a| and the site-year probability E_z[1 - (1 - p(z))^n] follow by one-dimensional
quadrature; the estimator is the study's, subset simulation, on the conditional quantile of
the pass coordinate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special, stats

from vict_mc.numerics import methods
from vict_mc.numerics.reliability import monte_carlo, subset_simulation
from vict_mc.numerics.risk import (
    YearMaximum,
    direction,
    monotone_check,
    network,
    pass_only,
    site_only,
    year_probability,
)

D_SITE = 3


def linear_site_pass(a: float, b: float, beta: float):
    """``g = β - (a·s + b w)`` over u = (s_1, s_2, s_3, w), |a| = a spread over the site coordinates."""
    normal = np.r_[np.full(D_SITE, a / math.sqrt(D_SITE)), b]
    return lambda u: beta - u @ normal


def site_year_truth(a: float, b: float, beta: float, n: float) -> float:
    """``E_z[1 - (1 - p(z))^n]``, ``1 - p(z) = Φ((β - a z)/b)``, by quadrature."""

    def integrand(z: float) -> float:
        return stats.norm.pdf(z) * -math.expm1(n * special.log_ndtr((beta - a * z) / b))

    return integrate.quad(integrand, -12, 12, points=[beta / a], limit=200, epsabs=0)[0]


@pytest.mark.parametrize(("a", "b"), [(0.8, 0.6), (0.4, 0.9)])
@pytest.mark.parametrize("n", [10.0, 1e4])
def test_site_year_interval_covers_the_quadrature_truth_in_at_least_90_percent_of_50_runs(a, b, n):
    beta = 4.5
    g, truth = linear_site_pass(a, b, beta), site_year_truth(a, b, beta, n)
    transform = YearMaximum(D_SITE, n)
    runs = [subset_simulation(g, D_SITE + 1, n_per_level=500, seed=s, nan="safe", transform=transform, stream=(1,))
            for s in range(50)]  # fmt: skip
    covered = np.mean([r.pf_ci95[0] <= truth <= r.pf_ci95[1] for r in runs])
    assert covered >= 0.90, (covered, truth)
    per_pass = stats.norm.sf(beta / math.hypot(a, b))
    assert per_pass < truth <= year_probability(per_pass, n)  # between a fixed site and ever-new sites


def test_the_year_maximum_transform_has_the_law_of_the_largest_of_n_standard_normals():
    n = 1000
    v = np.random.default_rng(0).standard_normal(20000)
    t = YearMaximum(0, n).quantile(v)
    largest = np.random.default_rng(1).standard_normal((4000, n)).max(axis=1)
    assert stats.ks_2samp(t, largest).pvalue > 0.01
    assert stats.kstest(t, lambda x: np.exp(n * special.log_ndtr(x))).pvalue > 0.01
    low = YearMaximum(0, n, -1).quantile(v)  # the smallest of n: the mirror image, increasing in v
    assert np.array_equal(low, -YearMaximum(0, n).quantile(-v)) and np.all(np.diff(low[np.argsort(v)]) >= 0)


def test_the_year_maximum_is_exact_far_in_the_tail_and_for_one_pass():
    v = np.array([-8.0, 0.0, 6.0, 9.0])
    np.testing.assert_allclose(YearMaximum(0, 1).quantile(v), v, rtol=1e-12, atol=1e-12)  # one pass: itself
    t = YearMaximum(0, 5e4).quantile(v)
    np.testing.assert_allclose(np.exp(5e4 * special.log_ndtr(t)), special.ndtr(v), rtol=1e-9)  # Φ(T)^n = Φ(v)


def test_site_year_identities_are_exact():
    pf, ci = 3.2e-4, (1.6e-4, 7.3e-4)
    assert site_only(pf, ci) == (pf, ci)
    p, (lo, hi) = pass_only(pf, ci, 5e4)
    assert p == year_probability(pf, 5e4) and lo == year_probability(ci[0], 5e4) and hi == year_probability(ci[1], 5e4)
    exact = -math.expm1(5e4 * math.log1p(-pf))
    assert p == pytest.approx(exact, rel=1e-14)
    assert year_probability(1.0, 10) == 1.0 and year_probability(0.0, 10) == 0.0


def test_a_line_of_independent_sites_expects_m_p_exceedances_and_at_least_one_with_1_minus_1_minus_p_to_the_m():
    out = network(1e-3, (5e-4, 2e-3), 200)
    assert out["expected_sites"] == pytest.approx(0.2) and out["expected_sites_ci95"] == pytest.approx([0.1, 0.4])
    assert out["p_any"] == pytest.approx(1 - (1 - 1e-3) ** 200, rel=1e-12)
    assert out["p_any_ci95"][0] < out["p_any"] < out["p_any_ci95"][1]


def test_the_monotonicity_check_passes_a_monotone_limit_state_and_catches_one_that_falls_in_the_tail():
    n, beta = 100.0, 4.0
    transform = YearMaximum(D_SITE, n)
    g = linear_site_pass(0.8, 0.6, beta)
    r = subset_simulation(g, D_SITE + 1, n_per_level=300, seed=2, nan="safe", transform=transform)
    ok = monotone_check(g, r, transform)
    assert ok["holds"] and ok["points"] == min(50, len(np.unique(r.failure_u, axis=0))) and ok["kept"] == ok["points"]

    def humped(u):  # failure only for a pass coordinate near 2.5: P2 that peaks at a resonance speed
        return beta - 0.8 * u[:, :D_SITE].sum(axis=1) / math.sqrt(D_SITE) - 3.0 * np.exp(-8 * (u[:, D_SITE] - 2.5) ** 2)

    r = subset_simulation(humped, D_SITE + 1, n_per_level=300, seed=2, nan="safe", transform=transform)
    bad = monotone_check(humped, r, transform, step_u=0.8)
    assert not bad["holds"] and bad["kept"] < bad["points"]


def test_the_site_year_batches_resume_from_their_own_store_bit_for_bit():
    g, transform = linear_site_pass(0.8, 0.6, 4.0), YearMaximum(D_SITE, 1e3)
    kw = {"n_per_level": 200, "seed": 5, "nan": "safe", "transform": transform, "stream": (1,)}
    fresh = subset_simulation(g, D_SITE + 1, **kw)
    store: dict = {}
    subset_simulation(g, D_SITE + 1, max_levels=2, store=store, **kw)
    calls = []
    resumed = subset_simulation(lambda u: calls.append(len(u)) or g(u), D_SITE + 1, store=store, **kw)
    assert resumed.to_dict() == fresh.to_dict() and sum(calls) == fresh.evaluations - 200 - 180
    assert store["meta"]["transform"] == transform.identity and store["meta"]["stream"] == [1]
    assert np.array_equal(store["L0-S0"]["u"], fresh.points.u[:200])  # the points g saw: transformed
    assert set(store["L1-S1"]) == {"g", "u", "level", "step", "chain"} and store["L1-S1"]["level"] == 1


def test_an_estimate_on_another_stream_uses_other_random_numbers():
    g = linear_site_pass(0.8, 0.6, 3.0)
    a = subset_simulation(g, D_SITE + 1, n_per_level=100)
    b = subset_simulation(g, D_SITE + 1, n_per_level=100, stream=(1,))
    assert not np.array_equal(a.points.u[:100], b.points.u[:100])
    mc = monte_carlo(g, D_SITE + 1, batch=100, max_evaluations=100, stream=(1,))
    assert not np.array_equal(mc.points.u, monte_carlo(g, D_SITE + 1, batch=100, max_evaluations=100).points.u)


def test_every_registered_method_estimates_the_site_year_probability_through_the_same_adapter():
    a, b, beta, n = 0.8, 0.6, 3.0, 10.0
    truth = site_year_truth(a, b, beta, n)
    for method in methods.METHODS.values():
        options = methods.options(method, {})
        r = method.estimate(linear_site_pass(a, b, beta), D_SITE + 1, options, budget=60000, seed=1,
                            transform=YearMaximum(D_SITE, n))  # fmt: skip
        assert r.pf_ci95[0] <= truth <= r.pf_ci95[1], (method.name, r.pf_ci95, truth)


def test_a_pass_input_whose_small_values_fail_is_taken_at_the_years_smallest_and_the_truth_still_covered():
    a, b, beta, n = 0.8, 0.6, 4.0, 1e3
    normal = np.r_[np.full(D_SITE, a / math.sqrt(D_SITE)), -b]  # failure at low w: a low speed, say
    g = lambda u: beta - u @ normal  # noqa: E731
    first = subset_simulation(g, D_SITE + 1, n_per_level=500, seed=0)
    rising = subset_simulation(linear_site_pass(a, b, beta), D_SITE + 1, n_per_level=500, seed=0)
    assert direction(first, D_SITE) == -1 and direction(rising, D_SITE) == 1
    truth = site_year_truth(a, b, beta, n)
    runs = [subset_simulation(g, D_SITE + 1, n_per_level=500, seed=s, transform=YearMaximum(D_SITE, n, -1))
            for s in range(20)]  # fmt: skip
    assert np.mean([r.pf_ci95[0] <= truth <= r.pf_ci95[1] for r in runs]) >= 0.85

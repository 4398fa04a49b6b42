"""vict_mc.numerics.reliability: subset simulation and adaptive Monte Carlo against known failure probabilities,
OpenTURNS, and the contracts of NaN handling, determinism, resume and validation.

Coverage checks use seeded repetitions (seeds 0..49); the larger ones behind
reports/reliability_methods.md are in benchmarks/reliability_coverage.py.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest
from scipy import stats

from vict_mc.numerics.reliability import (
    ReliabilityResult,
    chain_gamma,
    clopper_pearson,
    exceedance_curve,
    failed_probability,
    failure_drivers,
    genealogy_variance,
    lognormal_interval,
    monte_carlo,
    noise_band,
    subset_simulation,
)

REPS = 50
N = 1000


def linear(beta: float, d: int, a: np.ndarray | None = None):
    """``g(u) = β - a·u/|a|``: pf = Φ(-β) exactly."""
    a = np.ones(d) if a is None else np.asarray(a, dtype=float)
    a = a / np.linalg.norm(a)
    return (lambda u: beta - u @ a), float(stats.norm.sf(beta))


def chi_square(pf: float, d: int):
    """Failure when ``|u|² > c``: pf = chi2.sf(c, d)."""
    c = float(stats.chi2.isf(pf, d))
    return (lambda u: c - np.einsum("ij,ij->i", u, u)), pf


@functools.cache
def repetitions(kind: str, d: int, level: float, sampler: str = "acs", reps: int = REPS) -> dict[str, np.ndarray]:
    g, pf = linear(level, d) if kind == "linear" else chi_square(level, d)
    res = [subset_simulation(g, d, n_per_level=N, seed=s, sampler=sampler) for s in range(reps)]
    pfs = np.array([r.pf for r in res])
    lo, hi = np.array([r.pf_ci95 for r in res]).T
    return {"truth": pf, "pf": pfs, "cov": np.array([r.cov for r in res]), "covered": (lo <= pf) & (pf <= hi)}


def same(r1: ReliabilityResult, r2: ReliabilityResult) -> None:
    """Bit for bit: the summary, every evaluated point and value, and the failure sample."""
    assert r1.to_dict() == r2.to_dict()
    assert r1.level_info == r2.level_info or all(
        a == b or (math.isnan(a) and math.isnan(b))
        for x, y in zip(r1.level_info, r2.level_info, strict=True)
        for a, b in zip(vars(x).values(), vars(y).values(), strict=True)
    )
    p1, p2 = r1.points, r2.points
    assert np.array_equal(p1.u, p2.u) and np.array_equal(p1.g, p2.g, equal_nan=True)
    for name in ("level", "chain", "step", "accepted"):
        assert np.array_equal(getattr(p1, name), getattr(p2, name))
    assert np.array_equal(r1.failure_u, r2.failure_u)


class Counting:
    """A limit-state function that counts its calls and points, and raises after ``kill_after`` calls."""

    def __init__(self, g, kill_after: int | None = None):
        self.g, self.kill_after, self.calls, self.points, self.shapes = g, kill_after, 0, 0, []

    def __call__(self, u):
        if self.kill_after is not None and self.calls >= self.kill_after:
            raise KeyboardInterrupt("killed")
        self.calls += 1
        self.points += u.shape[0]
        self.shapes.append(u.shape)
        return self.g(u)


CASES = [(2, 2.0), (2, 3.5), (2, 4.75), (300, 2.0), (300, 3.5)]
# ----------------------------------------------------------------------------- accuracy


@pytest.mark.parametrize(("d", "beta"), [*CASES, (300, 4.75)])
def test_linear_pf_within_its_95_interval_in_at_least_90_percent_of_50_runs(d, beta):
    rep = repetitions("linear", d, beta)
    assert rep["covered"].mean() >= 0.90


@pytest.mark.parametrize(("d", "beta"), [*CASES, (300, 4.75)])
def test_linear_stated_cov_within_factor_1_5_of_the_spread_of_50_runs(d, beta):
    rep = repetitions("linear", d, beta)
    spread = rep["pf"].std(ddof=1) / rep["pf"].mean()
    assert 1 / 1.5 <= spread / rep["cov"].mean() <= 1.5


@pytest.mark.parametrize(("d", "beta"), [*CASES, (300, 4.75)])
def test_linear_mean_of_50_runs_within_3_standard_errors_of_pf(d, beta):
    rep = repetitions("linear", d, beta)
    se = rep["pf"].std(ddof=1) / math.sqrt(REPS)
    assert abs(rep["pf"].mean() - rep["truth"]) <= 3 * se


@pytest.mark.parametrize(("d", "pf"), [(2, 1e-4), (300, 1e-5)])
def test_chi_square_tail_within_its_95_interval_in_at_least_90_percent_of_50_runs(d, pf):
    rep = repetitions("chi2", d, pf)
    assert rep["covered"].mean() >= 0.90
    assert abs(rep["pf"].mean() - pf) <= 3 * rep["pf"].std(ddof=1) / math.sqrt(REPS)


@pytest.mark.parametrize("d", [2, 300])
def test_mmh_sampler_mean_of_50_runs_within_3_standard_errors_of_pf(d):
    rep = repetitions("linear", d, 3.5, "mmh")
    assert abs(rep["pf"].mean() - rep["truth"]) <= 3 * rep["pf"].std(ddof=1) / math.sqrt(REPS)


def test_genealogy_cov_follows_the_spread_at_p0_0_5_where_au_beck_misses_it_by_a_factor_2():
    """20 levels of 2-state chains: the levels' correlation dominates, which Au & Beck's sum leaves out."""
    g, pf = linear(4.75, 2)
    res = [subset_simulation(g, 2, n_per_level=N, p0=0.5, seed=s) for s in range(REPS)]
    est = np.array([r.pf for r in res])
    spread = est.std(ddof=1) / est.mean()
    assert spread / np.mean([r.cov_au_beck for r in res]) > 1.5
    assert 1 / 1.5 <= spread / np.mean([r.cov for r in res]) <= 1.5
    assert np.mean([r.pf_ci95[0] <= pf <= r.pf_ci95[1] for r in res]) >= 0.90


def test_genealogy_cov_is_the_binomial_one_when_level_0_is_the_last():
    g, _ = linear(0.5, 3)
    r = subset_simulation(g, 3, n_per_level=1000)
    assert len(r.level_info) == 1 and r.level_info[0].ancestors == 1000
    assert r.cov == pytest.approx(math.sqrt(math.expm1((1 - r.pf) / (1000 * r.pf))), rel=1e-12)
    assert r.cov_au_beck == pytest.approx(math.sqrt((1 - r.pf) / (1000 * r.pf)), rel=1e-12)


def test_genealogy_dof_of_independent_normal_influences_is_their_number_less_one():
    psi = np.random.default_rng(0).standard_normal(20000)
    s2, dof = genealogy_variance(psi)
    assert s2 == pytest.approx(np.sum(psi**2)) and dof == pytest.approx(19999, rel=0.05)
    assert genealogy_variance(np.r_[1.0, np.zeros(99)])[1] == 2.0  # one family: 3 - 1
    assert genealogy_variance(np.zeros(10)) == (0.0, math.inf)


def test_ancestors_shrink_from_n_to_at_most_the_chains_and_never_grow():
    g, _ = linear(4.0, 10)
    anc = subset_simulation(g, 10, n_per_level=1000).levels["ancestors"].to_numpy()
    assert anc[0] == 1000 and np.all(anc[1:] <= 100) and np.all(np.diff(anc) <= 0) and anc[-1] >= 1


def test_interval_uses_the_student_quantile_of_its_degrees_of_freedom():
    lo, hi = lognormal_interval(1e-4, 0.3, 5.0)
    s = math.sqrt(math.log1p(0.09))
    assert math.log(hi / lo) == pytest.approx(2 * stats.t.ppf(0.975, 5) * s)
    assert lognormal_interval(1e-4, 0.3) == pytest.approx(lognormal_interval(1e-4, 0.3, 1e12))


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "d", "level"), [("linear", d, b) for d, b in [*CASES, (300, 4.75)]]
                         + [("chi2", 2, 1e-4), ("chi2", 300, 1e-5)])  # fmt: skip
def test_coverage_over_200_runs_not_significantly_below_90_percent(kind, d, level):
    """One-sided binomial test at 2.5 %: reject "coverage >= 0.90" only if too few of 200 runs cover."""
    covered = repetitions(kind, d, level, "acs", 200)["covered"]
    assert stats.binom.cdf(int(covered.sum()), 200, 0.90) >= 0.025


def test_agrees_with_openturns_subset_sampling():
    """Same problems, N = 1000, p0 = 0.1: the 95 % intervals overlap (OpenTURNS: its normal interval)."""
    ot = pytest.importorskip("openturns")
    problems = [linear(3.5, 2), linear(4.75, 300), chi_square(1e-4, 2)]
    for (g, pf), d in zip(problems, (2, 300, 2), strict=True):
        ours = subset_simulation(g, d, seed=3)
        fun = ot.PythonFunction(d, 1, func_sample=lambda x, g=g: np.asarray(g(np.asarray(x)))[:, None])
        event = ot.ThresholdEvent(ot.CompositeRandomVector(fun, ot.RandomVector(ot.Normal(d))), ot.LessOrEqual(), 0.0)
        ot.RandomGenerator.SetSeed(3)
        algo = ot.SubsetSampling(event)
        algo.setMaximumOuterSampling(10)
        algo.setBlockSize(100)
        algo.setConditionalProbability(0.1)
        algo.run()
        res = algo.getResult()
        p, half = res.getProbabilityEstimate(), 1.96 * res.getProbabilityEstimate() * res.getCoefficientOfVariation()
        assert ours.pf_ci95[0] <= p + half and p - half <= ours.pf_ci95[1], (d, ours.pf_ci95, p, half, pf)


def test_monte_carlo_reaches_target_cov_and_clopper_pearson_covers_pf_1e_2():
    g, pf = linear(float(stats.norm.isf(1e-2)), 5)
    res = [monte_carlo(g, 5, target_cov=0.3, seed=s) for s in range(100)]
    assert all(r.converged and r.cov <= 0.3 and r.evaluations % 1000 == 0 for r in res)
    assert np.mean([r.pf_ci95[0] <= pf <= r.pf_ci95[1] for r in res]) >= 0.90
    assert all(r.pf_ci95 == clopper_pearson(round(r.pf * r.evaluations), r.evaluations) for r in res)
    need = (1 - pf) / (pf * 0.3**2)  # crude MC's evaluations for CoV 0.3
    assert need <= np.mean([r.evaluations for r in res]) <= 2 * need


def test_monte_carlo_stops_at_max_evaluations_without_a_failure():
    g, _ = linear(8.0, 3)
    r = monte_carlo(g, 3, max_evaluations=2500, batch=1000)
    assert (r.evaluations, r.pf, r.cov, r.beta, r.converged) == (2500, 0.0, math.inf, math.inf, False)
    assert r.pf_ci95 == (0.0, pytest.approx(1 - 0.025 ** (1 / 2500)))
    assert r.failure_u.shape == (0, 3)
    full = monte_carlo(g, 3, max_evaluations=3000, batch=1000)
    assert np.array_equal(r.points.u, full.points.u[:2500])  # the last batch is a prefix, not new numbers
    assert np.array_equal(r.points.chain, np.arange(2500)) and not r.points.level.any()
    json.dumps(r.to_dict(), allow_nan=False)


# ----------------------------------------------------------------------------- results


def test_levels_thresholds_decrease_to_zero_with_p0_in_between():
    g, _ = linear(4.0, 10)
    r = subset_simulation(g, 10, n_per_level=500, p0=0.2)
    t = r.levels["threshold"].to_numpy()
    assert np.all(np.diff(t) < 0) and t[-1] == 0.0 and r.converged
    p = r.levels["conditional_probability"].to_numpy()[:-1]
    assert p[0] == 0.2 and np.all((p >= 0.2) & (p < 0.25))  # above p0 only where a rejected state's copies tie at b
    assert r.pf == pytest.approx(np.prod(r.levels["conditional_probability"]))
    n_levels = len(r.level_info)
    assert r.evaluations == 500 + (n_levels - 1) * 400 == r.levels["evaluations"].sum() == len(r.points.g)
    assert r.beta == pytest.approx(-stats.norm.ppf(r.pf))
    assert r.beta_ci95 == (pytest.approx(stats.norm.isf(r.pf_ci95[1])), pytest.approx(stats.norm.isf(r.pf_ci95[0])))
    assert r.cov_au_beck == pytest.approx(math.sqrt(np.sum(r.levels["cov"] ** 2))) and r.dof >= 1.0
    assert r.pf_ci95[0] < r.pf < r.pf_ci95[1]
    assert 0.2 < r.levels["acceptance_rate"].iloc[1:].mean() < 0.7
    assert np.all(g(r.failure_u) <= 0) and len(r.failure_u) == round(r.level_info[-1].conditional_probability * 500)


def test_g_called_once_per_batch_with_one_point_per_chain():
    g, _ = linear(3.0, 7)
    cg = Counting(g)
    r = subset_simulation(cg, 7, n_per_level=200, p0=0.25)
    levels = len(r.level_info)
    assert cg.shapes == [(200, 7)] + [(50, 7)] * ((levels - 1) * 3)
    p = r.points
    assert np.array_equal(p.level[:200], np.zeros(200)) and np.array_equal(p.chain[:200], np.arange(200))
    later = p.level > 0
    assert np.array_equal(np.unique(p.chain[later]), np.arange(50)) and set(p.step[later]) == {1, 2, 3}
    assert p.accepted[later].mean() == pytest.approx(r.levels["acceptance_rate"].iloc[1:].mean())
    frame = p.to_frame()
    assert list(frame.columns[:5]) == ["level", "chain", "step", "accepted", "g"] and frame.shape == (len(p.g), 12)


def test_g_receives_read_only_points():
    def g(u):
        u[0, 0] = 0.0
        return u[:, 0]

    with pytest.raises(ValueError, match="read-only"):
        subset_simulation(g, 2, n_per_level=100)


def test_g_returning_the_wrong_number_of_values_is_refused():
    with pytest.raises(ValueError, match="g must return one value per point: got 1 values for 100 points"):
        subset_simulation(lambda u: [1.0], 2, n_per_level=100)


def test_to_dict_is_json_ready_with_the_documented_keys():
    g, _ = linear(3.0, 4)
    r = subset_simulation(g, 4, n_per_level=500)
    out = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert {"pf", "pf_ci95", "cov", "beta", "evaluations", "levels", "method", "settings"} <= set(out)
    assert set(out["levels"][0]) >= {"threshold", "conditional_probability", "acceptance_rate", "samples"}
    assert out["levels"][0]["acceptance_rate"] is None and out["method"] == "subset"
    assert out["settings"] == {"d": 4, "n_per_level": 500, "p0": 0.1, "seed": 0, "sampler": "acs", "nan": "failure",
                               "max_levels": 20, "n_chains": 50, "chain_length": 10}  # fmt: skip
    assert list(r.levels.columns) == ["threshold", "conditional_probability", "acceptance_rate", "samples",
                                      "evaluations", "cov", "gamma", "proposal_scale", "ancestors",
                                      "failed"]  # fmt: skip


def test_chain_gamma_is_zero_for_independent_states_and_grows_with_repeats():
    rng = np.random.default_rng(1)
    iid = rng.uniform(size=(2000, 10)) < 0.1
    assert abs(chain_gamma(iid)) < 0.1
    stuck = np.repeat(rng.uniform(size=(2000, 1)) < 0.1, 10, axis=1)  # every chain constant: γ = Ns - 1
    assert chain_gamma(stuck) == pytest.approx(9.0, rel=0.02)


def test_max_levels_reached_is_not_converged():
    g, _ = linear(6.0, 3)
    r = subset_simulation(g, 3, n_per_level=200, max_levels=2)
    assert not r.converged and len(r.level_info) == 2 and r.level_info[-1].threshold == 0.0
    assert r.pf == 0.0 and r.cov == math.inf and r.pf_ci95[0] == 0.0
    assert r.pf_ci95[1] == pytest.approx(0.1 * (1 - 0.025 ** (1 / 200)))


# ----------------------------------------------------------------------------- NaN


def _nan_beyond(beta: float, cut: float):
    """``g = β - u0``, NaN where ``u1 > cut``."""
    return lambda u: np.where(u[:, 1] > cut, np.nan, beta - u[:, 0])


@pytest.mark.parametrize("method", ["subset", "monte-carlo"])
def test_nan_counts_as_failure_by_default_and_as_safe_on_request(method):
    q = stats.norm.sf(3.0)
    truth = {"failure": 1 - (1 - q) ** 2, "safe": q * (1 - q)}
    g = _nan_beyond(3.0, 3.0)
    for nan, pf in truth.items():
        if method == "subset":
            r = subset_simulation(g, 2, seed=4, **({} if nan == "failure" else {"nan": nan}))
        else:
            r = monte_carlo(g, 2, target_cov=0.1, max_evaluations=200_000, batch=20_000, seed=4, nan=nan)
        assert r.pf_ci95[0] <= pf <= r.pf_ci95[1], (nan, r.pf_ci95, pf)
        assert r.n_nan == np.isnan(r.points.g).sum() > 0
    assert r.settings["nan"] == "safe"


def test_nan_failure_when_every_value_is_nan_gives_pf_1():
    r = subset_simulation(lambda u: np.full(len(u), np.nan), 3, n_per_level=100)
    assert (r.pf, r.n_nan, len(r.level_info), r.converged) == (1.0, 100, 1, True)


def test_nan_raise_names_the_batch():
    with pytest.raises(ValueError, match=r"NaN value\(s\) in batch 'L0-S0' \(nan='raise'\)"):
        subset_simulation(_nan_beyond(3.0, 2.0), 2, n_per_level=100, nan="raise")
    with pytest.raises(ValueError, match="batch 'B0'"):
        monte_carlo(_nan_beyond(3.0, 2.0), 2, nan="raise")


def test_nan_safe_with_too_many_nans_leaves_no_threshold():
    with pytest.raises(ValueError, match=r"level 0: more than 90 of 100 values are \+inf or NaN"):
        subset_simulation(lambda u: np.full(len(u), np.nan), 3, n_per_level=100, nan="safe")


# ----------------------------------------------------------------------------- determinism and resume


@pytest.mark.parametrize("sampler", ["acs", "mmh"])
def test_same_seed_gives_identical_result_and_another_seed_a_different_one(sampler):
    g, _ = linear(3.5, 20)
    a, b = (subset_simulation(g, 20, n_per_level=300, seed=7, sampler=sampler) for _ in range(2))
    same(a, b)
    c = subset_simulation(g, 20, n_per_level=300, seed=8, sampler=sampler)
    assert c.pf != a.pf and not np.array_equal(c.points.u[:300], a.points.u[:300])


@pytest.mark.parametrize(("sampler", "kill_after"), [("acs", 0), ("acs", 1), ("acs", 13), ("acs", 36), ("mmh", 20)])
def test_resume_after_a_kill_replays_bit_for_bit_and_evaluates_only_missing_batches(sampler, kill_after):
    g, _ = linear(4.0, 30)
    kw = {"n_per_level": 400, "seed": 11, "sampler": sampler}
    fresh = subset_simulation(g, 30, **kw)
    batches = 1 + (len(fresh.level_info) - 1) * 9
    assert kill_after < batches
    store: dict = {}
    with pytest.raises(KeyboardInterrupt):
        subset_simulation(Counting(g, kill_after), 30, store=store, **kw)
    assert len(store) == kill_after + 1  # the batches evaluated, and "meta"
    cg = Counting(g)
    resumed = subset_simulation(cg, 30, store=store, **kw)
    same(resumed, fresh)
    assert cg.calls == batches - kill_after
    assert cg.points == fresh.evaluations - (400 + (kill_after - 1) * 40 if kill_after else 0)
    cg = Counting(g)
    same(subset_simulation(cg, 30, store=store, **kw), fresh)  # a complete store: no call at all
    assert cg.calls == 0


def test_resume_with_a_larger_max_levels_continues_the_run():
    g, _ = linear(4.5, 5)
    store: dict = {}
    short = subset_simulation(g, 5, n_per_level=300, max_levels=3, store=store)
    assert not short.converged
    cg = Counting(g)
    longer = subset_simulation(cg, 5, n_per_level=300, store=store)
    same(longer, subset_simulation(g, 5, n_per_level=300))
    assert cg.calls == (len(longer.level_info) - 3) * 9


def test_monte_carlo_resume_after_a_kill_replays_bit_for_bit():
    g, _ = linear(2.5, 4)
    kw = {"target_cov": 0.1, "batch": 500, "seed": 2}
    fresh = monte_carlo(g, 4, **kw)
    assert fresh.evaluations > 2000
    store: dict = {}
    with pytest.raises(KeyboardInterrupt):
        monte_carlo(Counting(g, 3), 4, store=store, **kw)
    cg = Counting(g)
    same(monte_carlo(cg, 4, store=store, **kw), fresh)
    assert cg.points == fresh.evaluations - 1500


def test_store_of_another_run_or_with_other_points_is_refused():
    g, _ = linear(3.0, 2)
    store: dict = {}
    subset_simulation(g, 2, n_per_level=100, store=store)
    with pytest.raises(ValueError, match="store holds batches of another run"):
        subset_simulation(g, 2, n_per_level=100, seed=1, store=store)
    other = {"L0-S0": {"g": np.zeros(100), "u": np.zeros((100, 2))}}
    with pytest.raises(ValueError, match=r"store\['L0-S0'\] holds other points"):
        subset_simulation(g, 2, n_per_level=100, store=other)
    with pytest.raises(ValueError, match=r"store\['L0-S0'\] holds 3 values, the batch has 100 points"):
        subset_simulation(g, 2, n_per_level=100, store={"L0-S0": np.zeros(3)})


def test_store_entry_with_matching_points_is_replayed():
    g, _ = linear(3.0, 2)
    fresh = subset_simulation(g, 2, n_per_level=100)
    store = {"L0-S0": {"g": fresh.points.g[:100], "u": fresh.points.u[:100]}}
    cg = Counting(g)
    same(subset_simulation(cg, 2, n_per_level=100, store=store), fresh)
    assert cg.shapes[0] == (10, 2)


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"p0": 0.7}, r"p0 must be in \(0, 0.5\], got 0.7"),
        ({"p0": 0.0}, r"p0 must be in \(0, 0.5\], got 0.0"),
        ({"p0": 0.3}, r"p0 must be 1/k for an integer k >= 2"),
        ({"n_per_level": 1005}, r"n_per_level \* p0 must be an integer >= 1, got 1005 \* 0.1 = 100.5"),
        ({"n_per_level": 5}, r"n_per_level \* p0 must be an integer >= 1, got 5 \* 0.1 = 0.5"),
        ({"n_per_level": 1}, "n_per_level must be an integer >= 2, got 1"),
        ({"n_per_level": 100.0}, "n_per_level must be an integer >= 2, got 100.0"),
        ({"d": 0}, "d must be an integer >= 1, got 0"),
        ({"seed": -1}, "seed must be an integer >= 0, got -1"),
        ({"max_levels": 0}, "max_levels must be an integer >= 1, got 0"),
        ({"sampler": "mh"}, "sampler must be one of 'acs', 'mmh', got 'mh'"),
        ({"nan": "ignore"}, "nan must be one of 'failure', 'safe', 'raise', got 'ignore'"),
        ({"store": []}, r"store must be a mutable mapping \(a dict works\) or None, got list"),
        ({"g": 3.0}, r"g must be a callable"),
    ],
)
def test_invalid_subset_simulation_argument_raises_a_one_line_value_error_naming_it(kwargs, message):
    args = {"g": linear(3.0, 2)[0], "d": 2} | kwargs
    with pytest.raises(ValueError, match=message) as err:
        subset_simulation(args.pop("g"), args.pop("d"), **args)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"target_cov": 0}, "target_cov must be a number > 0, got 0"),
        ({"max_evaluations": 0}, "max_evaluations must be an integer >= 1, got 0"),
        ({"batch": 0}, "batch must be an integer >= 1, got 0"),
        ({"nan": None}, "nan must be one of"),
    ],
)
def test_invalid_monte_carlo_argument_raises_a_one_line_value_error_naming_it(kwargs, message):
    with pytest.raises(ValueError, match=message) as err:
        monte_carlo(linear(3.0, 2)[0], 2, **kwargs)
    assert "\n" not in str(err.value)


# ----------------------------------------------------------------------------- failure drivers


@pytest.mark.parametrize("method", ["subset", "monte-carlo"])
def test_failure_drivers_rank_inputs_along_the_design_point_direction(method):
    a = np.array([0.0, 0.6, 0.0, 0.8, 0.0, 0.0])
    g, _ = linear(3.0, 6, a)
    if method == "subset":
        r = subset_simulation(g, 6, seed=5)
    else:
        r = monte_carlo(g, 6, target_cov=0.05, max_evaluations=10**6, batch=10**5, seed=5)
    names = [f"x{i}" for i in range(6)]
    drivers = failure_drivers(r.failure_u, names)
    assert list(drivers.index[:2]) == ["x3", "x1"] and list(drivers["rank"]) == [1, 2, 3, 4, 5, 6]
    mean_excess = stats.norm.pdf(3.0) / stats.norm.sf(3.0)  # E[a·u | a·u >= 3]
    np.testing.assert_allclose(drivers.loc[["x3", "x1"], "shift"], mean_excess * np.array([0.8, 0.6]), rtol=0.1)
    np.testing.assert_allclose(drivers.loc[["x3", "x1"], "importance"], [0.64, 0.36], atol=0.05)
    assert drivers["shift"].iloc[2:].abs().max() < 0.3 and drivers.attrs["n"] == len(r.failure_u)


def test_failure_drivers_validates_its_input():
    with pytest.raises(ValueError, match=r"u_fail must be an \(n, d\) array with n >= 1, got shape \(0, 3\)"):
        failure_drivers(np.empty((0, 3)))
    with pytest.raises(ValueError, match=r"names must have one name per input \(3\), got 2"):
        failure_drivers(np.ones((4, 3)), ["a", "b"])
    assert list(failure_drivers(np.ones((4, 3))).index) == ["u0", "u1", "u2"]


# ----------------------------------------------------------------------------- the drivers' noise band


def test_inert_coordinates_lie_inside_the_stated_noise_band_at_least_90_percent_of_the_time():
    """g = β - u_0 in d = 60: the 59 other coordinates cannot matter; each one's failure mean
    must lie in its stated 95 % band in at least 90 % of the cases (20 runs pooled)."""
    g, _ = linear(3.5, 60, np.r_[1.0, np.zeros(59)])
    inside, old = [], []
    for seed in range(20):
        r = subset_simulation(g, 60, n_per_level=500, seed=seed)
        drivers = failure_drivers(r.failure_u, clusters=r.failure_root).drop(index="u0")
        inside.append(np.mean(drivers["shift"].abs() <= drivers["noise"]))
        old.append(np.mean(drivers["shift"].abs() <= 1.96 / math.sqrt(50)))  # 1/sqrt(chains), as before
    assert np.mean(inside) >= 0.90 and min(inside) >= 0.75
    assert np.mean(old) < 0.85  # the band this one replaced was too narrow
    mc = monte_carlo(g, 60, target_cov=0.1, batch=20_000, max_evaluations=400_000, seed=1)
    n = len(mc.failure_u)
    band = failure_drivers(mc.failure_u).drop(index="u0")["noise"]  # independent samples: t/sqrt(n) on average
    assert band.mean() == pytest.approx(stats.t.ppf(0.975, n - 1) / math.sqrt(n), rel=0.05)


def test_the_noise_band_has_one_cluster_per_root_and_student_degrees_of_freedom():
    u = np.array([[1.0, 2.0], [3.0, -2.0], [-1.0, 0.0], [1.0, 0.0]])
    band, dof = noise_band(u, np.array([7, 7, 2, 2]))  # two clusters: sums (4, 0) and (0, 0)
    assert dof == 1.0
    np.testing.assert_allclose(band, stats.t.ppf(0.975, 1) * np.array([4.0, 0.0]) / 4)
    band, dof = noise_band(u)
    assert dof == 3.0 and band == pytest.approx(stats.t.ppf(0.975, 3) * np.sqrt((u**2).sum(axis=0)) / 4)
    wide = np.random.default_rng(0).standard_normal((400, 30))
    wide[:, 0] += 3.0  # one coordinate that matters does not widen the common band
    band, dof = noise_band(wide)
    assert np.all(band == band[0]) and band[0] == pytest.approx(1.966 / 20, rel=0.1) and dof == 399


# ----------------------------------------------------------------------------- failed evaluations, warnings


def test_failed_evaluations_away_from_the_limit_are_seen_at_level_0_and_not_by_the_chains():
    """NaN where u1 < -2 and u0 < -1, the limit at u0 > 3.5: level 0 meets some, the chains none."""

    def g(u):
        return np.where((u[:, 1] < -2.0) & (u[:, 0] < -1.0), np.nan, 3.5 - u[:, 0])

    r = subset_simulation(g, 3, n_per_level=1000, seed=0, nan="safe")
    failed = failed_probability(r)
    q = stats.norm.cdf(-2.0) * stats.norm.cdf(-1.0)
    assert failed["k"] == r.level_info[0].failed > 0 and failed["met_by_chains"] == 0 and failed["n"] == 1000
    assert failed["p_ci95"][0] <= q <= failed["p_ci95"][1] and failed["p"] == failed["k"] / 1000
    assert r.pf_ci95[0] <= stats.norm.sf(3.5) <= r.pf_ci95[1]  # pf among the evaluations with a value
    assert sum(lv.failed for lv in r.level_info) == r.n_nan == np.isnan(r.points.g).sum()


def test_each_failure_sample_knows_the_batch_and_row_it_was_evaluated_at():
    """Statuses as a known function of u ('contact lost' where u1 > 0.5): the shares at the
    failure samples found through their points equal those counted from the samples' own u."""
    from vict_mc.engine.metrics import WARN_CONTACT_LOST, WARNING_REASONS
    from vict_mc.running.reliability_run import failure_statuses, failure_warnings

    store: dict = {}
    g, _ = linear(3.0, 4, np.array([1.0, 0.5, 0.0, 0.0]))
    r = subset_simulation(g, 4, n_per_level=500, seed=3, store=store)
    statuses = {key: np.where(rec["u"][:, 1] > 0.5, f"warning: {WARN_CONTACT_LOST} (wheel 1: 2 ms)", "ok")
                for key, rec in store.items() if key != "meta"}  # fmt: skip
    shares = failure_warnings(failure_statuses(r, statuses))
    assert set(shares) == set(WARNING_REASONS)
    assert shares[WARN_CONTACT_LOST] == np.mean(r.failure_u[:, 1] > 0.5) > 0.3
    assert all(v == 0.0 for k, v in shares.items() if k != WARN_CONTACT_LOST)
    np.testing.assert_array_equal(r.points.u[r.failure_index], r.failure_u)


# ----------------------------------------------------------------------------- the exceedance curve


def test_the_exceedance_curve_is_pf_at_the_limit_and_its_band_covers_the_true_curve():
    """g = 4 - a·u: P(g <= x) = Φ(x - 4); over 20 runs the band holds the truth at about 95 %
    of the curve's points, from level 0's range to beyond the limit."""
    g, _ = linear(4.0, 10)
    held, points = 0, 0
    for seed in range(20):
        r = subset_simulation(g, 10, n_per_level=500, seed=seed)
        c = exceedance_curve(r)
        at_limit = c[c["x"] == 0.0].iloc[0]
        assert at_limit["p"] == pytest.approx(r.pf, rel=1e-12)
        assert (at_limit["lo"], at_limit["hi"]) == pytest.approx(r.pf_ci95, rel=1e-12)
        assert np.all(np.diff(c["x"]) <= 0) and np.all(np.diff(c["p"]) <= 1e-15)  # x falls, P(g <= x) with it
        assert c["x"].max() > 2.0 and c["x"].min() < 0.0 and set(c["level"]) == set(range(len(r.level_info)))
        truth = stats.norm.cdf(c["x"] - 4.0)
        held += int(np.sum((c["lo"] <= truth) & (truth <= c["hi"])))
        points += len(c)
    assert held / points >= 0.90


def test_the_monte_carlo_exceedance_curve_is_the_empirical_share_with_clopper_pearson():
    g, _ = linear(2.0, 3)
    r = monte_carlo(g, 3, target_cov=0.1, batch=1000, seed=2)
    c = exceedance_curve(r)
    y = r.states[0].g
    for _, row in c.iloc[:: max(1, len(c) // 5)].iterrows():
        k = int(np.sum(y <= row["x"]))
        assert row["p"] == k / r.evaluations and (row["lo"], row["hi"]) == clopper_pearson(k, r.evaluations)

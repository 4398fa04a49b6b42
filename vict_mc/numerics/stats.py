"""Statistics of Monte-Carlo results: summaries, exceedance, convergence, extremes, sensitivity.

Pure NumPy/SciPy/pandas; every function takes plain arrays or a results table (one row per
instance, metric columns such as ``p1_kN`` and sampled-input columns such as
``vehicle.speed_kmh``). Units are those of the column passed in.

Missing values
--------------
One rule for every function: a value that is not finite (NaN, +inf or -inf) is *missing*. It is
dropped before any estimate and counted: ``n`` is the number of values used and ``n_missing``
the number dropped (a column of every returned table, a field of :class:`Exceedance`, a key of
the :func:`fit_extremes` dict). Statistics of several columns drop whole rows:
:func:`rank_sensitivity` a row with any missing input or output, :func:`sobol_from_outputs` a
design group (row j of A, B and every AB_i) with any missing output. Dropping is unbiased only
if whether a value goes missing does not depend on the value; :func:`exceedance` and
:func:`exceedance_curve` therefore also give the worst case ``p_worst = (k + m)/(n + m)``, m =
``n_missing``, which counts every missing value as an exceedance, with its upper bound
``hi_worst``. Callers mark an instance whose value cannot be trusted as NaN: the report does so
for failed and warned instances (:mod:`vict_mc.reporting.report` says how it counts them).

Method choices
--------------
* **Quantile intervals** (:func:`summary`, :func:`running_statistics`): the distribution-free
  order-statistic interval ``[x_(r), x_(s)]`` (David & Nagaraja 2003, *Order Statistics*,
  §7.1). With ``B ~ Binomial(n, q)`` the number of samples below the true q-quantile,
  ``P(x_(r) <= ξ_q <= x_(s)) = P(r <= B <= s-1)``; ``r`` and ``s`` are the equal-tailed binomial
  ranks, so the coverage is *at least* the nominal level for any continuous distribution (a
  little more, as B is discrete). When a tail cannot be bounded (``q^n > α/2`` for the upper
  side, ``(1-q)^n > α/2`` for the lower) the bound is NaN, not a made-up number: a 95 % upper
  bound of the 0.999 quantile needs ``n >= ln(0.025)/ln(0.999) = 3688`` instances. A percentile
  bootstrap (``scipy.stats.bootstrap``) is offered as an option for comparison only: its
  coverage of upper quantiles is below nominal at the sample sizes of a study (measured in
  ``reports/coverage.md``), so the report does not show it.
* **Exceedance probability** (:func:`exceedance`, :func:`exceedance_curve`): binomial
  proportion intervals, Wilson (1927) score (default) or Clopper & Pearson (1934) exact
  (``scipy.stats.beta`` quantiles, identical to ``scipy.stats.binomtest(...).proportion_ci``);
  see Brown, Cai & DasGupta (2001), Statist. Sci. 16:101-133, for their coverage. With ``k = 0``
  the upper bound is positive: Clopper-Pearson ``1 - (α/2)^(1/n)`` (0.0362 for n = 100 at
  95 %), close to the one-sided "rule of three" ``3/n`` at 95 % one-sided.
* **Extremes** (:func:`fit_extremes`): maximum-likelihood GEV or Gumbel fit with
  profile-likelihood intervals for the parameters and the return levels (Coles 2001, *An
  Introduction to Statistical Modeling of Extreme Values*, §2.6.6 and §3.3.3). Their
  χ²-calibration is asymptotic: measured coverage of 95 % GEV return-level intervals is
  0.93-0.95 (typically 0.94) for n = 20-200, Gumbel 0.95 (``reports/coverage.md``). A
  parametric percentile bootstrap is an option; it covers less (0.90-0.92 for Gumbel return
  levels at n = 100). Fewer than
  :data:`MIN_EXTREMES_N` values, or values all equal, are refused (NaN with a reason).
* **Sensitivity** (:func:`rank_sensitivity`): Spearman and partial rank correlation (PRCC;
  Marino et al. 2008, J. Theor. Biol. 254:178-196). An input whose rank column is spanned by
  the others' is left out of the regressions and said so; a PRCC is never computed from a
  singular regression or without degrees of freedom. Sobol' indices (:func:`saltelli_design`,
  :func:`sobol_from_outputs`): Saltelli (2010) and Jansen (1999) estimators, the same as
  ``scipy.stats.sobol_indices``, with seeded bootstrap intervals.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal, NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, stats

__all__ = [
    "MIN_EXTREMES_N",
    "SPAN_TOL",
    "Exceedance",
    "exceedance",
    "exceedance_curve",
    "fit_extremes",
    "rank_sensitivity",
    "running_statistics",
    "saltelli_design",
    "sobol_from_outputs",
    "summary",
    "sweep_summary",
]

DEFAULT_QUANTILES = (0.5, 0.9, 0.95, 0.99, 0.999)


def _finite(values: ArrayLike) -> tuple[NDArray[np.float64], int]:
    """The finite values (as float) and how many missing ones (NaN, ±inf) were dropped."""
    x = np.asarray(values, dtype=float).ravel()
    keep = np.isfinite(x)
    return x[keep], int((~keep).sum())


def _qname(q: float) -> str:
    return f"q{q:g}"


def _order_statistic_ranks(n: ArrayLike, q: float, confidence: float) -> tuple[NDArray, NDArray]:
    """1-based ranks ``(r, s)`` of the equal-tailed order-statistic interval of the q-quantile.

    ``r = 0`` means the lower side is unbounded, ``s = n + 1`` the upper side.
    """
    n = np.asarray(n)
    alpha = 1.0 - confidence
    # r: smallest k with F(k) >= α/2, so P(B <= r-1) < α/2; s-1: smallest k with F(k) >= 1-α/2.
    r = stats.binom.ppf(alpha / 2, n, q).astype(int)
    s = stats.binom.ppf(1 - alpha / 2, n, q).astype(int) + 1
    return r, s


def _quantile_ci(sorted_x: NDArray, q: float, confidence: float) -> tuple[float, float]:
    """Order-statistic interval of the q-quantile from sorted finite data (NaN = unbounded side)."""
    n = sorted_x.size
    if n == 0:
        return np.nan, np.nan
    r, s = (int(v) for v in _order_statistic_ranks(n, q, confidence))
    lo = sorted_x[r - 1] if r >= 1 else np.nan
    hi = sorted_x[s - 1] if s <= n else np.nan
    return float(lo), float(hi)


def _mean_ci(mean: ArrayLike, std: ArrayLike, n: ArrayLike, confidence: float) -> tuple[NDArray, NDArray]:
    """Student-t interval of the mean, ``mean ± t_{1-α/2, n-1} std/√n`` (NaN for n < 2)."""
    n = np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        half = stats.t.ppf(0.5 + confidence / 2, np.where(n > 1, n - 1, np.nan)) * np.asarray(std) / np.sqrt(n)
    return np.asarray(mean) - half, np.asarray(mean) + half


def _bootstrap_quantile_ci(
    xs: NDArray, quantiles: Sequence[float], confidence: float, n_resamples: int, rng: np.random.Generator
) -> tuple[NDArray, NDArray]:
    """Percentile-bootstrap bounds of the quantiles (under-covers upper quantiles: comparison only)."""
    res = stats.bootstrap(
        (xs,),
        lambda s, axis: np.quantile(s, list(quantiles), axis=axis),
        n_resamples=n_resamples,
        method="percentile",
        confidence_level=confidence,
        vectorized=True,
        batch=max(1, int(2e7 // max(xs.size, 1))),
        rng=rng,
    )
    return np.atleast_1d(res.confidence_interval.low), np.atleast_1d(res.confidence_interval.high)


def summary(
    df: pd.DataFrame,
    columns: Sequence[str],
    quantiles: Sequence[float] = DEFAULT_QUANTILES,
    confidence: float = 0.95,
    method: Literal["order-statistic", "bootstrap"] = "order-statistic",
    n_resamples: int = 2000,
    seed: int = 0,
) -> pd.DataFrame:
    """Per-metric summary statistics with confidence intervals.

    One row per column (index = column name). Columns: ``n`` (finite values), ``n_missing``
    (NaN or ±inf, excluded), ``mean`` with ``mean_lo``/``mean_hi`` (Student-t interval), ``std``
    (ddof = 1), ``cov`` (std/mean, dimensionless), ``min``, ``max`` and for each quantile q
    ``q{q}`` (linear interpolation, ``numpy.quantile`` default) with ``q{q}_lo``/``q{q}_hi``.
    Values are in the column's own unit.

    ``method="order-statistic"`` (default) gives the distribution-free binomial interval,
    coverage >= ``confidence``; ``"bootstrap"`` a percentile bootstrap with ``n_resamples``
    resamples seeded by ``seed``, whose upper bound of a 0.9-0.98 quantile falls below the
    true quantile more often than α/2 at n = 50-200 (``reports/coverage.md``): use it for
    comparison only. Either way a bound the data cannot support (e.g. the upper bound of
    q = 0.999 with fewer than 3688 instances at 95 %) is NaN.
    """
    if method not in ("order-statistic", "bootstrap"):
        raise ValueError(f"unknown method {method!r}")
    rows = {}
    rng = np.random.default_rng(seed)
    for col in columns:
        x, n_missing = _finite(df[col].to_numpy())
        xs = np.sort(x)
        n = xs.size
        row: dict[str, float] = {"n": n, "n_missing": n_missing}
        mean = float(xs.mean()) if n else np.nan
        std = float(xs.std(ddof=1)) if n > 1 else np.nan
        lo, hi = _mean_ci(mean, std, n, confidence)
        row |= {"mean": mean, "mean_lo": float(lo), "mean_hi": float(hi), "std": std}
        row["cov"] = std / mean if mean != 0 else np.nan
        row["min"] = float(xs[0]) if n else np.nan
        row["max"] = float(xs[-1]) if n else np.nan
        boot = None
        if method == "bootstrap" and n > 1:
            boot = _bootstrap_quantile_ci(xs, quantiles, confidence, n_resamples, rng)
        for i, q in enumerate(quantiles):
            name = _qname(q)
            row[name] = float(np.quantile(xs, q)) if n else np.nan
            qlo, qhi = _quantile_ci(xs, q, confidence)
            if boot is not None:  # keep NaN where the order statistics say "unbounded"
                qlo = qlo if np.isnan(qlo) else float(boot[0][i])
                qhi = qhi if np.isnan(qhi) else float(boot[1][i])
            row[f"{name}_lo"], row[f"{name}_hi"] = qlo, qhi
        rows[col] = row
    return pd.DataFrame.from_dict(rows, orient="index")


class Exceedance(NamedTuple):
    """``k`` of ``n`` finite values exceed the limit; ``p_hat = k/n`` and its interval.

    ``n_missing`` values were dropped (NaN, ±inf). ``p_worst = (k + n_missing)/(n + n_missing)``
    counts every one of them as an exceedance, and ``hi_worst`` is the upper bound of the same
    interval at ``(k + n_missing, n + n_missing)``: when it differs much from ``hi``, the missing
    instances could change the answer.
    """

    k: int
    n: int
    p_hat: float
    lo: float
    hi: float
    n_missing: int = 0
    p_worst: float = np.nan
    hi_worst: float = np.nan


def _proportion_ci(
    k: ArrayLike, n: ArrayLike, confidence: float, method: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two-sided binomial proportion interval, vectorised over ``k`` (and ``n``)."""
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    alpha = 1.0 - confidence
    if method == "wilson":
        z = stats.norm.ppf(1 - alpha / 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            centre = (k + z**2 / 2) / (n + z**2)
            half = z / (n + z**2) * np.sqrt(k * (n - k) / n + z**2 / 4)
        # exact 0 and 1 at k = 0 and k = n (centre ∓ half leaves a rounding residue there)
        lo, hi = np.where(k > 0, centre - half, 0.0), np.where(k < n, centre + half, 1.0)
        return np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)
    if method == "clopper-pearson":
        with np.errstate(invalid="ignore"):
            lo = np.where(k > 0, stats.beta.ppf(alpha / 2, np.maximum(k, 1), n - k + 1), 0.0)
            hi = np.where(k < n, stats.beta.ppf(1 - alpha / 2, k + 1, np.maximum(n - k, 1)), 1.0)
        return lo, hi
    raise ValueError(f"method must be 'wilson' or 'clopper-pearson', not {method!r}")


def _ratio(k: ArrayLike, n: ArrayLike) -> NDArray[np.float64]:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(k, dtype=float) / np.asarray(n, dtype=float)


def exceedance(
    values: ArrayLike,
    limit: float,
    confidence: float = 0.95,
    method: Literal["wilson", "clopper-pearson"] = "wilson",
) -> Exceedance:
    """Probability that the metric exceeds ``limit`` (strictly ``>``), with a two-sided interval.

    Missing values (NaN, ±inf) are excluded from ``n`` and counted in ``n_missing``; the worst
    case that counts them as exceedances is ``p_worst``/``hi_worst`` (see :class:`Exceedance`).
    With ``k = 0`` the upper bound is still positive: Wilson ``z²/(n+z²)``, Clopper-Pearson
    ``1 - (α/2)^(1/n)`` (0.0362 for n = 100 at 95 %; compare the one-sided 95 % "rule of three"
    ``≈ 3/n``).
    """
    x, m = _finite(values)
    n = x.size
    k = int((x > limit).sum())
    lo, hi = _proportion_ci(k, n, confidence, method)
    _, hi_worst = _proportion_ci(k + m, n + m, confidence, method)
    return Exceedance(k, n, float(_ratio(k, n)), float(lo), float(hi), m, float(_ratio(k + m, n + m)), float(hi_worst))


def exceedance_curve(
    values: ArrayLike,
    confidence: float = 0.95,
    method: Literal["wilson", "clopper-pearson"] = "wilson",
    levels: ArrayLike | None = None,
) -> pd.DataFrame:
    """Exceedance curve ``P(X > level)`` with pointwise intervals, for a log-probability axis.

    ``levels`` default to the distinct finite values, so the curve steps down to ``p_hat = 0`` at
    the maximum, where ``hi`` stays positive. Columns: ``level``, ``k``, ``n``, ``p_hat``, ``lo``,
    ``hi``, ``n_missing``, ``p_worst`` and ``hi_worst`` (every missing value counted as an
    exceedance, as in :func:`exceedance`); p_hat, lo and hi are non-increasing in level.
    """
    x, m = _finite(values)
    xs = np.sort(x)
    lev = np.unique(xs) if levels is None else np.sort(np.asarray(levels, dtype=float))
    n = xs.size
    k = n - np.searchsorted(xs, lev, side="right")
    lo, hi = _proportion_ci(k, n, confidence, method)
    _, hi_worst = _proportion_ci(k + m, n + m, confidence, method)
    return pd.DataFrame(
        {"level": lev, "k": k, "n": n, "p_hat": _ratio(k, n), "lo": lo, "hi": hi, "n_missing": m,
         "p_worst": _ratio(k + m, n + m), "hi_worst": hi_worst}
    )  # fmt: skip


def running_statistics(
    values: ArrayLike,
    q: float = 0.99,
    confidence: float = 0.95,
    n_points: int | None = 1000,
) -> pd.DataFrame:
    """Running mean and running q-quantile with intervals against the number of instances.

    ``values`` in run order; missing values (NaN, ±inf) are skipped, so ``n`` counts finite
    instances, and ``n_missing`` (the same in every row) is how many were skipped in all. Rows
    are evaluated at every n = 1..N when ``N <= n_points`` (or ``n_points=None``), else at about
    ``n_points`` log-spaced n, always including N. Columns: ``n``, ``mean`` with
    ``mean_lo``/``mean_hi`` (running std, Student-t factor, normal theory), ``std``, ``quantile``
    with ``q_lo``/``q_hi`` (order-statistic interval, NaN where unbounded), ``n_missing``. A run
    is long enough when the bands have settled and are as narrow as needed.
    """
    x, n_missing = _finite(values)
    N = x.size
    if N == 0:
        cols = ["n", "mean", "mean_lo", "mean_hi", "std", "quantile", "q_lo", "q_hi", "n_missing"]
        return pd.DataFrame(columns=cols)
    if n_points is None or n_points >= N:
        ns = np.arange(1, N + 1)
    else:
        ns = np.unique(np.round(np.geomspace(1, N, n_points)).astype(int))
    shifted = x - x[0]  # shift for a stable cumulative variance
    s1, s2 = np.cumsum(shifted)[ns - 1], np.cumsum(shifted**2)[ns - 1]
    mean = s1 / ns + x[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.maximum(s2 - s1**2 / ns, 0.0) / (ns - 1)
    std = np.where(ns > 1, np.sqrt(var), np.nan)
    mlo, mhi = _mean_ci(mean, std, ns, confidence)
    quant, qlo, qhi = (np.empty(ns.size) for _ in range(3))
    r, s = _order_statistic_ranks(ns, q, confidence)  # every n's ranks at once (as _quantile_ci)
    prefix = np.empty(0)
    prev = 0
    for j, m in enumerate(ns):
        # merging a sorted run into a sorted array is O(n) for NumPy's stable (tim)sort
        prefix = np.sort(np.concatenate([prefix, np.sort(x[prev:m])]), kind="stable")
        prev = m
        quant[j] = np.quantile(prefix, q)
        qlo[j] = prefix[r[j] - 1] if r[j] >= 1 else np.nan
        qhi[j] = prefix[s[j] - 1] if s[j] <= m else np.nan
    return pd.DataFrame(
        {"n": ns, "mean": mean, "mean_lo": mlo, "mean_hi": mhi, "std": std, "quantile": quant, "q_lo": qlo,
         "q_hi": qhi, "n_missing": n_missing}
    )  # fmt: skip


# ---------------------------------------------------------------- extremes

MIN_EXTREMES_N = 10
"""Fewest finite values :func:`fit_extremes` fits. Below it (or when all values are equal) the
fit is refused: NaN estimates and a ``reason``. Ten is a floor, not a recommendation: the
coverage of the intervals at small n is measured in ``reports/coverage.md``."""

_NM = {"xatol": 1e-6, "fatol": 1e-9, "maxiter": 3000, "maxfev": 3000}
"""Nelder-Mead tolerances, in the standardised units the likelihood is maximised in (a regular
fit converges in a few hundred evaluations; the cap stops the slide towards ξ = -1)."""


def _nelder_mead(f: Callable[[NDArray], float], start: NDArray, **options: object) -> optimize.OptimizeResult:
    with np.errstate(invalid="ignore"):  # the simplex may straddle the support's edge (inf - inf)
        return optimize.minimize(f, start, method="Nelder-Mead", options=_NM | options)


def _nll(theta: NDArray, x: NDArray) -> float:
    """Negative log-likelihood of the GEV, θ = (ξ, μ, log σ), or the Gumbel, θ = (μ, log σ).

    Coles (2001) eqs. 3.7 and 3.9, written with ``u = log1p(ξ s)/ξ`` so that it tends to the
    Gumbel form as ξ -> 0. Infinite outside the support (1 + ξ s <= 0) and for ξ <= -1, where the
    GEV likelihood is unbounded (Smith 1985, Biometrika 72:67-90).
    """
    xi, mu, log_s = (0.0, *theta) if theta.size == 2 else theta
    if xi <= -1.0:
        return np.inf
    s = (x - mu) * np.exp(-log_s)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        if xi == 0.0:
            return float(x.size * log_s + s.sum() + np.exp(-s).sum())
        if np.any(xi * s <= -1.0):
            return np.inf
        lt = np.log1p(xi * s)
        u = lt / xi
        return float(x.size * log_s + lt.sum() + u.sum() + np.exp(-u).sum())


def _growth(xi: float, log_y: float) -> float:
    """``(y^-ξ - 1)/ξ``, y = -ln(1 - 1/T): the return level is ``μ + σ·growth`` (-ln y at ξ = 0)."""
    return -log_y if xi == 0.0 else float(np.expm1(-xi * log_y) / xi)


def _to_theta(w: NDArray, log_y: float | None) -> NDArray:
    """θ from working coordinates: w itself, or (with ``log_y``) w holding z_T in μ's place."""
    if log_y is None:
        return w
    th = w.copy()
    xi = w[0] if w.size == 3 else 0.0
    th[-2] = w[-2] - np.exp(w[-1]) * _growth(xi, log_y)
    return th


def _to_working(theta: NDArray, log_y: float | None) -> NDArray:
    """Inverse of :func:`_to_theta`: μ replaced by the return level z_T = μ + σ·growth."""
    if log_y is None:
        return theta
    w = theta.copy()
    xi = theta[0] if theta.size == 3 else 0.0
    w[-2] = theta[-2] + np.exp(theta[-1]) * _growth(xi, log_y)
    return w


def _simplex(start: NDArray, size: float = 0.02) -> NDArray:
    """A Nelder-Mead start simplex of edge ``size`` (standardised units) around ``start``."""
    return np.vstack([start, start + size * np.eye(start.size)])


def _minimise(f: Callable[[NDArray], float], start: NDArray) -> optimize.OptimizeResult:
    """Nelder-Mead, restarted once from its own answer (a collapsed simplex stops it early)."""
    return _nelder_mead(f, _nelder_mead(f, start).x)


def _mle(x: NDArray, kind: str) -> tuple[NDArray, float]:
    """Maximum-likelihood θ of standardised data (mean 0, std 1), best of a few starts."""
    sigma = np.sqrt(6.0) / np.pi  # Gumbel moment estimates of (μ, σ) for mean 0, std 1
    gumbel = np.array([-np.euler_gamma * sigma, np.log(sigma)])
    starts = [gumbel] if kind == "gumbel" else [np.r_[xi, gumbel] for xi in (0.0, 0.1, -0.1)]
    best = None
    for start in starts:
        if not np.isfinite(_nll(start, x)):
            continue
        res = _minimise(lambda th: _nll(th, x), start)
        if best is None or res.fun < best.fun:
            best = res
    if best is None or not np.isfinite(best.fun):
        raise RuntimeError("no finite likelihood")
    return best.x, float(best.fun)


def _hessian(f: Callable[[NDArray], float], w: NDArray) -> NDArray:
    """Central-difference Hessian of f at w."""
    h = 1e-4 * np.maximum(1.0, np.abs(w))
    k = w.size
    H = np.empty((k, k))
    for i in range(k):
        for j in range(i, k):
            ei, ej = np.eye(k)[i] * h[i], np.eye(k)[j] * h[j]
            d = f(w + ei + ej) - f(w + ei - ej) - f(w - ei + ej) + f(w - ei - ej)
            H[i, j] = H[j, i] = d / (4 * h[i] * h[j])
    return H


def _wald_se(f: Callable[[NDArray], float], w: NDArray) -> NDArray:
    """Standard errors from the observed information (NaN where it is not positive definite)."""
    H = _hessian(f, w)
    if not np.all(np.isfinite(H)):
        return np.full(w.size, np.nan)
    try:
        np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        return np.full(w.size, np.nan)
    return np.sqrt(np.diag(np.linalg.inv(H)))


def _feasible(f: Callable[[NDArray], float], w: NDArray, fixed: int) -> NDArray:
    """A start with a finite likelihood: w, else w with ξ = 0 (always inside the support), else
    with σ raised (1 + ξ s -> 1 as σ grows). Coordinate ``fixed`` is left alone."""
    if np.isfinite(f(w)):
        return w
    w = w.copy()
    if w.size == 3 and fixed != 0:
        w[0] = 0.0
    for _ in range(60):
        if np.isfinite(f(w)) or fixed == w.size - 1:
            break
        w[-1] += 0.5
    return w


class _Profile:
    """Profile deviance ``2 (min_ν nll(a, ν) - nll_hat)`` of working coordinate ``i``."""

    def __init__(self, f: Callable[[NDArray], float], w_hat: NDArray, nll_hat: float, i: int) -> None:
        self.f, self.w_hat, self.nll_hat, self.i = f, w_hat, nll_hat, i
        self.others = np.delete(np.arange(w_hat.size), i)

    def full(self, a: float, nu: NDArray) -> NDArray:
        w = np.empty(self.w_hat.size)
        w[self.i], w[self.others] = a, nu
        return w

    def __call__(self, a: float, nuisance: NDArray) -> tuple[float, NDArray]:
        """Deviance at w_i = a, maximising over the other coordinates from ``nuisance``."""

        def g(nu: NDArray) -> float:
            return self.f(self.full(a, nu))

        start = _feasible(self.f, self.full(a, nuisance), self.i)[self.others]
        res = _nelder_mead(g, start, initial_simplex=_simplex(start))
        return max(2.0 * (float(res.fun) - self.nll_hat), 0.0), res.x


def _endpoint(dev: _Profile, sign: int, step: float, crit: float) -> float:
    """Where the profile deviance reaches ``crit`` on one side of the estimate (NaN if not found).

    Steps outwards from the estimate (the first step at the Wald bound), bracketing the crossing
    with continued nuisance values, then Brent's method inside the bracket on the signed root
    deviance, which is close to linear in the parameter.
    """
    a_hat = float(dev.w_hat[dev.i])
    a0, nu0 = a_hat, dev.w_hat[dev.others]
    h = step
    for _ in range(40):
        a1 = a_hat + sign * h
        d1, nu1 = dev(a1, nu0)
        if d1 >= crit:
            return _crossing(dev, a0, a1, nu0, crit, 1e-4 * step)
        a0, nu0 = a1, nu1
        h *= float(np.clip(1.1 * np.sqrt(crit / max(d1, 1e-12)), 1.25, 4.0))
    return np.nan


def _crossing(dev: _Profile, a0: float, a1: float, nu0: NDArray, crit: float, xtol: float) -> float:
    """The root of ``sqrt(deviance) - sqrt(crit)`` in [a0, a1], nuisance started from nu0."""

    def g(a: float) -> float:
        return float(np.sqrt(min(dev(a, nu0)[0], 1e6)) - np.sqrt(crit))

    return float(optimize.brentq(g, a0, a1, xtol=xtol))


def _profile_interval(
    f: Callable[[NDArray], float], w_hat: NDArray, nll_hat: float, i: int, confidence: float
) -> tuple[float, float]:
    """Profile-likelihood interval of working coordinate i: ``{a : deviance(a) <= χ²_1(conf)}``
    (Coles 2001, §2.6.6, Theorem 2.6)."""
    crit = float(stats.chi2.ppf(confidence, 1))
    se = _wald_se(f, w_hat)[i]
    step = float(np.sqrt(crit) * se) if np.isfinite(se) and se > 0 else 0.5
    dev = _Profile(f, w_hat, nll_hat, i)
    return _endpoint(dev, -1, step, crit), _endpoint(dev, +1, step, crit)


def _profile_intervals(
    x: NDArray, theta: NDArray, nll_hat: float, log_ys: NDArray, confidence: float, parameters: bool = True
) -> tuple[NDArray, NDArray]:
    """Profile intervals of θ's coordinates (NaN unless ``parameters``), then of each return
    level (standardised units): rows (lo, hi), columns θ's coordinates followed by one per
    return period."""
    out = []
    for i in range(theta.size):
        nan = (np.nan, np.nan)
        out.append(_profile_interval(lambda th: _nll(th, x), theta, nll_hat, i, confidence) if parameters else nan)
    for log_y in log_ys:
        w = _to_working(theta, float(log_y))
        f = _make_working_nll(x, float(log_y))
        out.append(_profile_interval(f, w, nll_hat, theta.size - 2, confidence))
    arr = np.array(out, dtype=float).T
    return arr[0], arr[1]


def _make_working_nll(x: NDArray, log_y: float) -> Callable[[NDArray], float]:
    def f(w: NDArray) -> float:
        return _nll(_to_theta(w, log_y), x)

    return f


def _return_level(theta: NDArray, log_y: NDArray) -> NDArray:
    """z_T = μ + σ·growth for every log_y (standardised units)."""
    return np.array([_to_working(theta, float(v))[-2] for v in log_y])


def _bootstrap_intervals(
    x: NDArray, theta: NDArray, kind: str, log_ys: NDArray, confidence: float, n_boot: int, seed: int
) -> tuple[NDArray, NDArray, int]:
    """Parametric-bootstrap percentile bounds of θ and the return levels, and the refits kept."""
    dist = (
        stats.genextreme(-theta[0], theta[1], np.exp(theta[2]))
        if kind == "gev"
        else stats.gumbel_r(theta[0], np.exp(theta[1]))
    )
    rng = np.random.default_rng(seed)
    reps = []
    for _ in range(n_boot):
        xb = dist.rvs(size=x.size, random_state=rng)
        try:
            th = _nelder_mead(lambda t, xb=xb: _nll(t, xb), theta).x
        except (RuntimeError, ValueError, FloatingPointError):
            continue
        est = np.r_[th, _return_level(th, log_ys)]
        if np.all(np.isfinite(est)):
            reps.append(est)
    if not reps:
        nan = np.full(theta.size + log_ys.size, np.nan)
        return nan, nan, 0
    alpha = 1.0 - confidence
    lo, hi = np.quantile(np.array(reps), [alpha / 2, 1 - alpha / 2], axis=0)
    return lo, hi, len(reps)


def _refusal(x: NDArray) -> str | None:
    if x.size < MIN_EXTREMES_N:
        return f"{x.size} finite values; an extreme-value fit needs at least {MIN_EXTREMES_N}"
    if np.ptp(x) == 0:
        return "all values are equal (zero range): no scale to fit"
    return None


def _natural(th: NDArray, centre: float, scale: float, kind: str) -> NDArray:
    """Reported parameters (ξ, μ, σ) or (μ, σ) in data units from standardised θ."""
    mu, sigma = centre + scale * th[-2], scale * np.exp(th[-1])
    return np.array([th[0], mu, sigma] if kind == "gev" else [mu, sigma])


def _fit_result(kind: str, names: list[str], T: NDArray, n_missing: int, confidence: float, **kw) -> dict:
    nan_p, nan_t = np.full(len(names), np.nan), np.full(T.size, np.nan)
    params = pd.DataFrame(
        {"estimate": kw.get("estimate", nan_p), "lo": kw.get("plo", nan_p), "hi": kw.get("phi", nan_p)},
        index=pd.Index(names, name="parameter"),
    )
    levels = pd.DataFrame(
        {"return_period": T, "level": kw.get("level", nan_t), "lo": kw.get("rlo", nan_t), "hi": kw.get("rhi", nan_t)}
    )
    empty = pd.DataFrame(columns=["p", "empirical", "fitted", "reduced_variate"], dtype=float)
    return {
        "kind": kind,
        "n": kw.get("n", 0),
        "n_missing": n_missing,
        "dist": kw.get("dist"),
        "params": params,
        "return_levels": levels,
        "probability_plot": kw.get("pplot", empty),
        "loglik": kw.get("loglik", np.nan),
        "intervals": kw.get("intervals", "none"),
        "n_boot": kw.get("n_boot", 0),
        "confidence": confidence,
        "reason": kw.get("reason"),
    }


def fit_extremes(
    values: ArrayLike,
    kind: Literal["gev", "gumbel"] = "gev",
    return_periods: Sequence[float] = (10, 100, 1000),
    confidence: float = 0.95,
    intervals: Literal["profile", "bootstrap", "none"] = "profile",
    n_boot: int = 500,
    seed: int = 0,
    parameter_intervals: bool = True,
) -> dict:
    """Maximum-likelihood extreme-value fit of per-instance (block) maxima, with return levels.

    ``kind="gev"`` fits the GEV with shape ξ in the usual convention (ξ > 0 heavy Fréchet tail,
    ξ = 0 Gumbel, ξ < 0 bounded Weibull tail; SciPy's ``genextreme`` shape is ``c = -ξ``),
    restricted to ξ > -1 where the likelihood is bounded; ``kind="gumbel"`` the Gumbel (loc,
    scale). The likelihood is maximised by Nelder-Mead from several starts on standardised data.
    The return level for return period T (counted in instances/blocks, T > 1) is the
    ``1 - 1/T`` quantile of the fitted distribution: the level exceeded on average once in T
    instances.

    ``intervals="profile"`` (default): profile-likelihood intervals, ``{a : 2(ℓ̂ - ℓ_p(a)) <=
    χ²_1(confidence)}``, for each parameter and each return level, the latter by writing μ in
    terms of z_T (Coles 2001, §2.6.6 and §3.3.3). They follow the skewed likelihood of a
    long-period return level, which the Wald and percentile-bootstrap intervals do not; an end
    the likelihood does not close within reach is NaN, and ξ's lower end stops at the edge -1.
    ``"bootstrap"``: parametric-bootstrap percentiles of ``n_boot`` refits of samples drawn from
    the fit (seeded by ``seed``; they cover less than the profile intervals, e.g. 0.90-0.92 for
    Gumbel return levels at n = 100, ``reports/coverage.md``). ``"none"``: NaN.
    ``parameter_intervals=False`` leaves the parameters' profile intervals NaN (the return
    levels' are computed all the same; each is its own profile, so they do not change).

    Missing values (NaN, ±inf) are dropped and counted. Fewer than :data:`MIN_EXTREMES_N`
    finite values, or values all equal, are not fitted: every number is NaN, ``dist`` is None
    and ``reason`` says why (it is None for a fit).

    Returns a dict: ``kind``, ``n``, ``n_missing``, ``dist`` (frozen SciPy distribution),
    ``params`` (DataFrame, index xi/loc/scale or loc/scale; columns estimate, lo, hi),
    ``return_levels`` (DataFrame: return_period, level, lo, hi), ``probability_plot``
    (DataFrame: ``p`` Gringorten plotting position ``(i - 0.44)/(n + 0.12)``, ``empirical``
    sorted values, ``fitted`` = fitted quantile at p, ``reduced_variate`` = ``-ln(-ln p)`` for a
    Gumbel-paper axis), ``loglik``, ``intervals``, ``n_boot`` (successful refits),
    ``confidence``, ``reason``.
    """
    if kind not in ("gev", "gumbel"):
        raise ValueError(f"kind must be 'gev' or 'gumbel', not {kind!r}")
    if intervals not in ("profile", "bootstrap", "none"):
        raise ValueError(f"intervals must be 'profile', 'bootstrap' or 'none', not {intervals!r}")
    T = np.asarray(return_periods, dtype=float)
    if np.any(T <= 1):
        raise ValueError("return periods must be > 1")
    names = ["xi", "loc", "scale"] if kind == "gev" else ["loc", "scale"]
    x, n_missing = _finite(values)
    reason = _refusal(x)
    if reason is not None:
        return _fit_result(kind, names, T, n_missing, confidence, n=x.size, reason=reason)
    centre, scale = float(x.mean()), float(x.std())
    xs = (x - centre) / scale
    theta, nll_hat = _mle(xs, kind)
    log_ys = np.log(-np.log1p(-1.0 / T))
    k = theta.size
    lo = hi = np.full(k + T.size, np.nan)
    kept = 0
    if intervals == "profile":
        lo, hi = _profile_intervals(xs, theta, nll_hat, log_ys, confidence, parameter_intervals)
    elif intervals == "bootstrap" and n_boot > 0:
        lo, hi, kept = _bootstrap_intervals(xs, theta, kind, log_ys, confidence, n_boot, seed)
    est = _natural(theta, centre, scale, kind)
    plo, phi = _natural(lo[:k], centre, scale, kind), _natural(hi[:k], centre, scale, kind)
    frozen = stats.genextreme(-est[0], est[1], est[2]) if kind == "gev" else stats.gumbel_r(est[0], est[1])
    i = np.arange(1, x.size + 1)
    p = (i - 0.44) / (x.size + 0.12)
    pplot = pd.DataFrame(
        {"p": p, "empirical": np.sort(x), "fitted": frozen.ppf(p), "reduced_variate": -np.log(-np.log(p))}
    )
    return _fit_result(
        kind, names, T, n_missing, confidence, n=x.size, dist=frozen, estimate=est, plo=plo, phi=phi,
        level=frozen.ppf(1.0 - 1.0 / T), rlo=centre + scale * lo[k:], rhi=centre + scale * hi[k:], pplot=pplot,
        loglik=-(nll_hat + x.size * np.log(scale)), intervals=intervals, n_boot=kept,
    )  # fmt: skip


# ---------------------------------------------------------------- rank sensitivity

SPAN_TOL = 1e-6
"""An input's centred rank column counts as spanned by others when its least-squares residual on
them (with intercept) is below ``SPAN_TOL`` times its norm, i.e. R² > 1 - 1e-12 (VIF > 1e12).
Real inputs are nowhere near; a per-sleeper summary equal to a scalar input up to rounding has
identical ranks and a residual at rounding level (~1e-14)."""


def _residual(v: NDArray, Z: NDArray) -> NDArray:
    """v minus its least-squares fit on an intercept and the columns of Z."""
    A = np.column_stack([np.ones(v.size), Z])
    return v - A @ np.linalg.lstsq(A, v, rcond=None)[0]


def _spanned(v: NDArray, Z: NDArray, tol: float) -> bool:
    """Whether v's centred column lies in the span of Z's (relative residual below tol)."""
    centred = np.linalg.norm(v - v.mean())
    return bool(np.linalg.norm(_residual(v, Z)) <= tol * centred)


def _spanning_names(v: NDArray, Z: NDArray, names: list[str]) -> list[str]:
    """The columns of Z that carry weight in v's least-squares fit (the ones it duplicates)."""
    A = np.column_stack([np.ones(v.size), Z])
    beta = np.linalg.lstsq(A, v, rcond=None)[0][1:]
    weight = np.abs(beta) * np.linalg.norm(Z - Z.mean(axis=0), axis=0)
    return [nm for nm, wt in zip(names, weight, strict=True) if wt > 1e-3 * np.linalg.norm(v - v.mean())]


def _independent_inputs(X: NDArray, inputs: Sequence[str], tol: float) -> tuple[list[int], dict[int, str]]:
    """Greedy in input order: keep an input unless it is constant or its ranks are spanned by the
    kept ones'. Returns the kept column indices and a note for each left-out one."""
    kept: list[int] = []
    notes: dict[int, str] = {}
    for j in range(len(inputs)):
        if np.ptp(X[:, j]) == 0:
            notes[j] = "constant input"
        elif _spanned(X[:, j], X[:, kept], tol):
            by = ", ".join(_spanning_names(X[:, j], X[:, kept], [inputs[i] for i in kept]))
            notes[j] = f"ranks spanned by {by}: left out of the PRCC regressions"
        else:
            kept.append(j)
    return kept, notes


def _prcc(x: NDArray, y: NDArray, Z: NDArray, confidence: float, tol: float) -> tuple[dict[str, float], str]:
    """PRCC of rank column x with rank output y given the other inputs' rank columns Z, or NaN
    and why: no degrees of freedom (checked first), x or y a function of Z (singular)."""
    n, p = x.size, Z.shape[1]
    nan = dict.fromkeys(["prcc", "prcc_p", "prcc_lo", "prcc_hi"], np.nan)
    dof = n - 2 - p
    if dof < 1:
        return nan, f"no degrees of freedom: {n} rows for {p} other inputs (a PRCC needs n >= p + 3)"
    if _spanned(x, Z, tol):
        return nan, "ranks spanned by the other inputs' (singular regression)"
    if _spanned(y, Z, tol):
        return nan, "output ranks are a function of the other inputs' (partial correlation undefined)"
    rx, ry = _residual(x, Z), _residual(y, Z)
    r = float(np.clip(np.dot(rx, ry) / np.sqrt(np.dot(rx, rx) * np.dot(ry, ry)), -1.0, 1.0))
    out = nan | {"prcc": r}
    if abs(r) == 1.0:  # exact monotone relation
        return out | {"prcc_p": 0.0, "prcc_lo": r, "prcc_hi": r}, ""
    out["prcc_p"] = float(2 * stats.t.sf(abs(r) * np.sqrt(dof / (1.0 - r * r)), dof))
    if dof > 1:
        half = stats.norm.ppf(0.5 + confidence / 2) / np.sqrt(dof - 1)
        out["prcc_lo"], out["prcc_hi"] = np.tanh(np.arctanh(r) - half), np.tanh(np.arctanh(r) + half)
    return out, ""


def _partial_correlations(R: NDArray, w: NDArray) -> NDArray:
    """Partial correlations of the last column of R (..., n, k + 1) with each of the others given
    the rest, over rows weighted by w (..., n; a resample's multiplicities), from the inverse of
    the columns' correlation matrix: -P_jy / sqrt(P_jj P_yy). The same number as correlating
    the two least-squares residuals (:func:`_prcc`) of the rows repeated w times. NaN where a
    column is constant or the correlation matrix is singular."""
    mean = (w[..., None, :] @ R)[..., 0, :] / w.sum(axis=-1)[..., None]
    Z = R - mean[..., None, :]
    C = np.swapaxes(Z * w[..., None], -1, -2) @ Z
    d = np.sqrt(np.diagonal(C, axis1=-2, axis2=-1))
    ok = (d > 0).all(axis=-1)
    C = C / np.where(ok[..., None], d, 1.0)[..., :, None] / np.where(ok[..., None], d, 1.0)[..., None, :]
    ok &= np.linalg.cond(C) < 1e12
    C[~ok] = np.eye(C.shape[-1])
    P = np.linalg.inv(C)
    r = -P[..., :-1, -1] / np.sqrt(np.diagonal(P, axis1=-2, axis2=-1)[..., :-1] * P[..., -1:, -1])
    r[~ok] = np.nan
    return r


class _Ranker:
    """Average ranks of a column within resamples of its rows, from the resamples' row counts
    alone: a row's rank is the count of resampled rows below its value plus half of (its value's
    count + 1). The same numbers as ``scipy.stats.rankdata`` of the resampled column, without
    sorting each resample."""

    def __init__(self, x: NDArray) -> None:
        self.order = np.argsort(x, kind="stable")
        xs = x[self.order]
        new = np.concatenate([[True], xs[1:] != xs[:-1]])
        self.starts = np.flatnonzero(new)
        self.group = np.empty(x.size, dtype=np.intp)
        self.group[self.order] = np.cumsum(new) - 1

    def __call__(self, counts: NDArray) -> NDArray:
        per_value = np.add.reduceat(counts[:, self.order], self.starts, axis=1)
        rank = np.cumsum(per_value, axis=1) - (per_value - 1) / 2
        return rank[:, self.group]


def _bootstrap_prcc(R: NDArray, confidence: float, n_resamples: int, seed: int) -> tuple[NDArray, NDArray]:
    """Percentile-bootstrap bounds of the PRCC of each input column of R (n, k + 1; the output
    last) over resampled rows, re-ranked in each resample. NaN for an input whose resamples are
    degenerate (a constant column, a singular regression) more than a tenth of the time."""
    rng = np.random.default_rng(seed)
    n, k = R.shape[0], R.shape[1] - 1
    rankers = [_Ranker(R[:, j]) for j in range(k + 1)]
    block = max(1, int(4e6 // (n * (k + 1))))
    boot = []
    for start in range(0, n_resamples, block):
        b = min(block, n_resamples - start)
        idx = rng.integers(0, n, size=(b, n))
        counts = np.bincount((idx + n * np.arange(b)[:, None]).ravel(), minlength=b * n).reshape(b, n).astype(float)
        ranks = np.empty((b, n, k + 1))
        for j, rank in enumerate(rankers):
            ranks[:, :, j] = rank(counts)
        boot.append(_partial_correlations(ranks, counts))
    b = np.concatenate(boot)
    alpha = (1 - confidence) / 2
    valid = np.isfinite(b).mean(axis=0) >= 0.9
    with np.errstate(all="ignore"):
        lo, hi = (np.nanquantile(np.where(np.isfinite(b), b, np.nan), q, axis=0) for q in (alpha, 1 - alpha))
    return np.where(valid, lo, np.nan), np.where(valid, hi, np.nan)


def _rank_correlations(
    X: NDArray, y: NDArray, inputs: Sequence[str], confidence: float, tol: float, n_resamples: int, seed: int
) -> dict[str, dict]:
    """Spearman and PRCC (with notes and bootstrap bounds) of every rank column of X with rank
    output y."""
    kept, notes = _independent_inputs(X, inputs, tol)
    out: dict[str, dict] = {}
    for j, name in enumerate(inputs):
        row: dict = {"note": notes.get(j, "")}
        if np.ptp(X[:, j]) > 0:
            sp = stats.spearmanr(X[:, j], y)
            row |= {"spearman": float(sp.statistic), "spearman_p": float(sp.pvalue)}
        if j in kept:
            values, row["note"] = _prcc(X[:, j], y, X[:, [i for i in kept if i != j]], confidence, tol)
            row |= values
        out[name] = row
    finite = [j for j in kept if np.isfinite(out[inputs[j]]["prcc"]) and abs(out[inputs[j]]["prcc"]) < 1]
    if n_resamples > 0 and finite:
        lo, hi = _bootstrap_prcc(np.column_stack([X[:, kept], y]), confidence, n_resamples, seed)
        for j, a, b in zip(kept, lo, hi, strict=True):
            if j in finite:
                out[inputs[j]] |= {"prcc_boot_lo": float(a), "prcc_boot_hi": float(b)}
    return out


def rank_sensitivity(
    df: pd.DataFrame,
    inputs: Sequence[str],
    output: str,
    confidence: float = 0.95,
    tol: float = SPAN_TOL,
    n_resamples: int = 1000,
    seed: int = 0,
) -> pd.DataFrame:
    """Spearman rank correlation and partial rank correlation (PRCC) of each input with the output.

    Rows with a missing value (NaN, ±inf) in the output or an input are dropped (``n`` = rows
    used, ``n_missing`` = rows dropped). PRCC of input i (Marino et al. 2008): rank-transform
    everything, regress rank(x_i) and rank(y) on the ranks of the other inputs (least squares
    with intercept), correlate the two residuals. Its p-value is the t test with ``n - 2 - p``
    degrees of freedom (p = number of other inputs) and its interval the Fisher-z interval
    ``tanh(atanh(r) ± z/√(n - 3 - p))``; Spearman's p-value is ``scipy.stats.spearmanr``'s.
    ``prcc_boot_lo``/``prcc_boot_hi`` are percentile-bootstrap bounds (``n_resamples`` resamples
    of the rows, seeded by ``seed``, each re-ranked; 0 skips them, NaN): they need no normality
    of the ranks' residuals, which the Fisher interval assumes (the percentile interval,
    Davison & Hinkley 1997, eq. 5.18).

    Inputs are screened in the order given: a constant input, or one whose centred rank column is
    spanned by the columns kept before it (relative residual below ``tol``, :data:`SPAN_TOL`;
    e.g. a per-sleeper mean equal to a scalar input up to rounding), gets a NaN PRCC, is left out
    of the others' regressions and its ``note`` says why. A PRCC is also NaN, with a note, when
    there are no degrees of freedom (``n - 2 - p < 1``, checked first) or when x_i or y is a
    function of the other inputs' ranks (a singular regression). Sorted by |PRCC|, largest first
    (tornado-chart order), NaN last. Index: input; columns: spearman, spearman_p, prcc, prcc_p,
    prcc_lo, prcc_hi, prcc_boot_lo, prcc_boot_hi, n, n_missing, note.
    """
    data = df[[*inputs, output]].astype(float)
    finite = np.isfinite(data.to_numpy()).all(axis=1)
    n, n_missing = int(finite.sum()), int((~finite).sum())
    cols = ["spearman", "spearman_p", "prcc", "prcc_p", "prcc_lo", "prcc_hi", "prcc_boot_lo", "prcc_boot_hi"]
    out = {name: dict.fromkeys(cols, np.nan) | {"n": n, "n_missing": n_missing, "note": ""} for name in inputs}
    if n < 3:
        for row in out.values():
            row["note"] = f"{n} complete rows: too few for a rank correlation"
    elif np.ptp(data[output].to_numpy()[finite]) == 0:
        for row in out.values():
            row["note"] = "constant output"
    else:
        ranks = data[finite].rank().to_numpy()
        correlations = _rank_correlations(ranks[:, :-1], ranks[:, -1], inputs, confidence, tol, n_resamples, seed)
        for name, values in correlations.items():
            out[name] |= values
    res = pd.DataFrame.from_dict(out, orient="index")
    res.index.name = "input"
    return res.iloc[np.argsort(-res["prcc"].abs().fillna(-1).to_numpy(), kind="stable")]


# ---------------------------------------------------------------- Sobol


def _check_pow2(n: int) -> None:
    if n < 2 or n & (n - 1):
        raise ValueError(f"n must be a power of 2 (Sobol' balance, scipy.stats.sobol_indices), got {n}")


def saltelli_design(d: int, n: int, seed: int = 0) -> NDArray[np.float64]:
    """Saltelli design in the unit hypercube, shape ``(n*(d+2), d)``, values in [0, 1).

    ``A`` and ``B`` are the first and last d columns of a scrambled Sobol' sequence of dimension 2d
    (n points, n a power of 2). Row layout, each block n rows:
    ``[0, n)`` = A; ``[n, 2n)`` = B; ``[(2+i)n, (3+i)n)`` = AB_i = A with column i taken from B,
    i = 0..d-1. Map each column through its input's inverse CDF, run every row, and pass the
    outputs in the same row order to :func:`sobol_from_outputs`.
    """
    _check_pow2(n)
    AB = stats.qmc.Sobol(d=2 * d, scramble=True, bits=64, rng=np.random.default_rng(seed)).random(n)
    return saltelli_blocks(AB[:, :d], AB[:, d:])


def saltelli_blocks(A: NDArray, B: NDArray) -> NDArray:
    """The rows [A; B; AB_0; ...; AB_(d-1)] of a Saltelli design from its two base samples
    (n, d): AB_i is A with column i taken from B (row layout as :func:`saltelli_design`)."""
    blocks = [A, B]
    for i in range(A.shape[1]):
        Ai = A.copy()
        Ai[:, i] = B[:, i]
        blocks.append(Ai)
    return np.vstack(blocks)


def _saltelli_2010(fA: NDArray, fB: NDArray, fAB: NDArray) -> NDArray:
    """S1 (Saltelli 2010) and ST (Jansen) stacked, the same estimators as ``scipy.stats.sobol_indices``.

    fA, fB: (..., n); fAB: (d, ..., n); returns (2d, ...).
    """
    var = np.var(np.concatenate([fA, fB], axis=-1), axis=-1)
    s1 = np.mean(fB * (fAB - fA), axis=-1) / var
    st = 0.5 * np.mean((fA - fAB) ** 2, axis=-1) / var
    return np.concatenate([s1, st], axis=0)


def _sobol_bootstrap(
    cA: NDArray, cB: NDArray, cAB: NDArray, confidence: float, n_resamples: int, seed: int
) -> tuple[NDArray, NDArray]:
    """Percentile-bootstrap bounds of (S1, ST) over the design groups."""
    m, d = cA.size, cAB.shape[0]

    def statistic(idx: NDArray, axis: int = -1) -> NDArray:
        idx = idx.astype(int)
        return _saltelli_2010(cA[idx], cB[idx], cAB[:, idx])

    boot = stats.bootstrap(
        (np.arange(m),),
        statistic,
        n_resamples=n_resamples,
        method="percentile",
        confidence_level=confidence,
        vectorized=True,
        batch=max(1, int(2e7 // (m * (d + 2)))),
        rng=np.random.default_rng(seed),
    )
    return boot.confidence_interval.low, boot.confidence_interval.high


def sobol_from_outputs(
    y: ArrayLike,
    d: int,
    n: int,
    confidence: float = 0.95,
    names: Sequence[str] | None = None,
    n_resamples: int = 1000,
    seed: int = 0,
) -> pd.DataFrame:
    """First-order (S1) and total (ST) Sobol' indices from the outputs of a :func:`saltelli_design`.

    ``y`` has ``n*(d+2)`` values in the design's row order. A design group is row j of A, B and
    every AB_i; a group with any missing output (NaN, ±inf) is dropped whole (``n`` groups used,
    ``n_missing`` dropped). The indices are then plain Monte-Carlo estimates over the remaining
    groups: unbiased if what failed does not depend on the inputs, and no longer with the
    balance of the full Sobol' sequence. S1 by Saltelli (2010), ST by Jansen (1999), on outputs
    centred by their mean, the estimators of ``scipy.stats.sobol_indices``. Intervals are
    ``scipy.stats.bootstrap`` percentile intervals over the groups, seeded by ``seed``;
    ``n_resamples=0`` skips them (NaN). Bootstrap treats the QMC points as independent, so the
    intervals tend to be conservative. Fewer than 2 complete groups, or a constant output, give
    NaN. Columns: S1, S1_lo, S1_hi, ST, ST_lo, ST_hi, n, n_missing; index = ``names`` or
    x0..x{d-1}.
    """
    _check_pow2(n)
    f = np.asarray(y, dtype=float).ravel()
    if f.size != n * (d + 2):
        raise ValueError(f"expected n*(d+2) = {n * (d + 2)} outputs, got {f.size}")
    groups = f.reshape(d + 2, n)
    keep = np.isfinite(groups).all(axis=0)
    g = groups[:, keep]
    est = lo = hi = np.full(2 * d, np.nan)
    if keep.sum() >= 2 and np.ptp(g[:2]) > 0:
        c = g - g[:2].mean()
        est = _saltelli_2010(c[0], c[1], c[2:])
        if n_resamples > 0:
            lo, hi = _sobol_bootstrap(c[0], c[1], c[2:], confidence, n_resamples, seed)
    index = list(names) if names is not None else [f"x{i}" for i in range(d)]
    return pd.DataFrame(
        {"S1": est[:d], "S1_lo": lo[:d], "S1_hi": hi[:d], "ST": est[d:], "ST_lo": lo[d:], "ST_hi": hi[d:],
         "n": int(keep.sum()), "n_missing": int((~keep).sum())},
        index=pd.Index(index, name="input"),
    )  # fmt: skip


def sweep_summary(
    df: pd.DataFrame,
    swept_columns: Sequence[str],
    metrics: Sequence[str],
    quantiles: Sequence[float] = (0.05, 0.5, 0.95),
    confidence: float = 0.95,
) -> pd.DataFrame:
    """Per-grid-point statistics of the replicates, for bands in sweep plots (long format).

    One row per (grid point, metric): the swept columns, ``metric``, ``n`` (finite replicates),
    ``n_missing`` (NaN or ±inf, dropped), ``mean`` with ``mean_lo``/``mean_hi`` (Student-t
    interval), ``std`` (ddof = 1) and the quantiles ``q{q}`` of the replicates (linear
    interpolation). Metric units as in ``df``.
    """
    frames = []
    finite = df[list(metrics)].apply(pd.to_numeric, errors="coerce")
    finite = finite.where(np.isfinite(finite))
    grouped = pd.concat([df[list(swept_columns)], finite], axis=1).groupby(list(swept_columns), sort=True, dropna=False)
    for m in metrics:
        g = grouped[m]
        count = g.count()
        out = pd.DataFrame({"n": count, "n_missing": g.size() - count, "mean": g.mean(), "std": g.std(ddof=1)})
        out["mean_lo"], out["mean_hi"] = _mean_ci(out["mean"], out["std"], out["n"], confidence)
        for q in quantiles:
            out[_qname(q)] = g.quantile(q)
        out.insert(0, "metric", m)
        frames.append(out.reset_index())
    return pd.concat(frames, ignore_index=True)

"""Statistics of Monte-Carlo results: summaries, exceedance, convergence, extremes, sensitivity.

Pure NumPy/SciPy/pandas; every function takes plain arrays or a results table (one row per
instance, metric columns such as ``p1_kN`` and sampled-input columns such as
``vehicle.speed_kmh``). Units are those of the column passed in. NaN marks a failed instance: it
is left out of every estimate and counted (``n_nan``) where a table is returned.

Method choices
--------------
* **Quantile intervals** (:func:`summary`, :func:`running_statistics`): the distribution-free
  order-statistic interval ``[x_(r), x_(s)]``. With ``B ~ Binomial(n, q)`` the number of samples
  below the true q-quantile, ``P(x_(r) <= ξ_q <= x_(s)) = P(r <= B <= s-1)``; ``r`` and ``s``
  are the equal-tailed binomial ranks, so the coverage is *at least* the nominal level for any
  continuous distribution (a little more, as B is discrete). When a tail cannot be bounded
  (``q^n > α/2`` for the upper side, ``(1-q)^n > α/2`` for the lower) the bound is NaN, not a
  made-up number: a 95 % upper bound of the 0.999 quantile needs ``n >= ln(0.025)/ln(0.999) =
  3688`` instances. A percentile bootstrap (``scipy.stats.bootstrap``) is offered as an option
  (BCa is not used: its jackknife acceleration is inconsistent for quantiles); it gets the same
  NaN where the order-statistic interval is unbounded, because a resample can never exceed the
  sample maximum.
* **Exceedance probability** (:func:`exceedance`, :func:`exceedance_curve`): binomial
  proportion intervals, Wilson score (default) or Clopper-Pearson exact (``scipy.stats.beta``
  quantiles, identical to ``scipy.stats.binomtest(...).proportion_ci``). With ``k = 0`` the upper
  bound is positive: Clopper-Pearson ``1 - (α/2)^(1/n)`` (0.0362 for n = 100 at 95 %), close to
  the one-sided "rule of three" ``3/n`` at 95 % one-sided.
* **Extremes** (:func:`fit_extremes`): maximum-likelihood GEV or Gumbel fit
  (``scipy.stats.genextreme`` / ``gumbel_r``), parametric-bootstrap percentile intervals.
* **Sensitivity** (:func:`rank_sensitivity`): Spearman and partial rank correlation (PRCC).
  Sobol' indices (:func:`saltelli_design`, :func:`sobol_from_outputs`): Saltelli (2010)
  estimators through ``scipy.stats.sobol_indices`` fed with precomputed outputs, with seeded
  bootstrap intervals.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats

__all__ = [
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
    """The non-NaN values (as float) and how many NaNs were dropped."""
    x = np.asarray(values, dtype=float).ravel()
    keep = ~np.isnan(x)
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

    One row per column (index = column name). Columns: ``n`` (finite values), ``n_nan`` (failed
    instances, excluded), ``mean`` with ``mean_lo``/``mean_hi`` (Student-t interval), ``std``
    (ddof = 1), ``cov`` (std/mean, dimensionless), ``min``, ``max`` and for each quantile q
    ``q{q}`` (linear interpolation, ``numpy.quantile`` default) with ``q{q}_lo``/``q{q}_hi``.
    Values are in the column's own unit.

    ``method="order-statistic"`` (default) gives the distribution-free binomial interval,
    coverage >= ``confidence``; ``"bootstrap"`` a percentile bootstrap with ``n_resamples``
    resamples seeded by ``seed``. Either way a bound the data cannot support (e.g. the upper
    bound of q = 0.999 with fewer than 3688 instances at 95 %) is NaN.
    """
    rows = {}
    rng = np.random.default_rng(seed)
    for col in columns:
        x, n_nan = _finite(df[col].to_numpy())
        xs = np.sort(x)
        n = xs.size
        row: dict[str, float] = {"n": n, "n_nan": n_nan}
        mean = float(xs.mean()) if n else np.nan
        std = float(xs.std(ddof=1)) if n > 1 else np.nan
        lo, hi = _mean_ci(mean, std, n, confidence)
        row |= {"mean": mean, "mean_lo": float(lo), "mean_hi": float(hi), "std": std}
        row["cov"] = std / mean if mean != 0 else np.nan
        row["min"] = float(xs[0]) if n else np.nan
        row["max"] = float(xs[-1]) if n else np.nan
        boot = None
        if method == "bootstrap" and n > 1:
            res = stats.bootstrap(
                (xs,),
                lambda s, axis: np.quantile(s, list(quantiles), axis=axis),
                n_resamples=n_resamples,
                method="percentile",
                confidence_level=confidence,
                vectorized=True,
                batch=max(1, int(2e7 // max(n, 1))),
                rng=rng,
            )
            boot = np.atleast_1d(res.confidence_interval.low), np.atleast_1d(res.confidence_interval.high)
        elif method not in ("order-statistic", "bootstrap"):
            raise ValueError(f"unknown method {method!r}")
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
    """``k`` of ``n`` finite values exceed the limit; ``p_hat = k/n`` and its interval."""

    k: int
    n: int
    p_hat: float
    lo: float
    hi: float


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
        return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)
    if method == "clopper-pearson":
        with np.errstate(invalid="ignore"):
            lo = np.where(k > 0, stats.beta.ppf(alpha / 2, np.maximum(k, 1), n - k + 1), 0.0)
            hi = np.where(k < n, stats.beta.ppf(1 - alpha / 2, k + 1, np.maximum(n - k, 1)), 1.0)
        return lo, hi
    raise ValueError(f"method must be 'wilson' or 'clopper-pearson', not {method!r}")


def exceedance(
    values: ArrayLike,
    limit: float,
    confidence: float = 0.95,
    method: Literal["wilson", "clopper-pearson"] = "wilson",
) -> Exceedance:
    """Probability that the metric exceeds ``limit`` (strictly ``>``), with a two-sided interval.

    NaNs are excluded from ``n``. With ``k = 0`` the upper bound is still positive: Wilson
    ``z²/(n+z²)``, Clopper-Pearson ``1 - (α/2)^(1/n)`` (0.0362 for n = 100 at 95 %; compare the
    one-sided 95 % "rule of three" ``≈ 3/n``).
    """
    x, _ = _finite(values)
    n = x.size
    k = int((x > limit).sum())
    lo, hi = _proportion_ci(k, n, confidence, method)
    return Exceedance(k, n, k / n if n else np.nan, float(lo), float(hi))


def exceedance_curve(
    values: ArrayLike,
    confidence: float = 0.95,
    method: Literal["wilson", "clopper-pearson"] = "wilson",
    levels: ArrayLike | None = None,
) -> pd.DataFrame:
    """Exceedance curve ``P(X > level)`` with pointwise intervals, for a log-probability axis.

    ``levels`` default to the distinct finite values, so the curve steps down to ``p_hat = 0`` at
    the maximum, where ``hi`` stays positive. Columns: ``level``, ``k``, ``n``, ``p_hat``, ``lo``,
    ``hi``; p_hat, lo and hi are non-increasing in level.
    """
    x, _ = _finite(values)
    xs = np.sort(x)
    lev = np.unique(xs) if levels is None else np.sort(np.asarray(levels, dtype=float))
    n = xs.size
    k = n - np.searchsorted(xs, lev, side="right")
    lo, hi = _proportion_ci(k, n, confidence, method)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
    return pd.DataFrame({"level": lev, "k": k, "n": n, "p_hat": p, "lo": lo, "hi": hi})


def running_statistics(
    values: ArrayLike,
    q: float = 0.99,
    confidence: float = 0.95,
    n_points: int | None = 1000,
) -> pd.DataFrame:
    """Running mean and running q-quantile with intervals against the number of instances.

    ``values`` in run order; NaNs are skipped, so ``n`` counts finite instances. Rows are
    evaluated at every n = 1..N when ``N <= n_points`` (or ``n_points=None``), else at about
    ``n_points`` log-spaced n, always including N. Columns: ``n``, ``mean`` with
    ``mean_lo``/``mean_hi`` (running std, Student-t factor, normal theory), ``std``, ``quantile``
    with ``q_lo``/``q_hi`` (order-statistic interval, NaN where unbounded). A run is long enough
    when the bands have settled and are as narrow as needed.
    """
    x, _ = _finite(values)
    N = x.size
    if N == 0:
        return pd.DataFrame(columns=["n", "mean", "mean_lo", "mean_hi", "std", "quantile", "q_lo", "q_hi"])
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
    prefix = np.empty(0)
    prev = 0
    for j, m in enumerate(ns):
        # merging a sorted run into a sorted array is O(n) for NumPy's stable (tim)sort
        prefix = np.sort(np.concatenate([prefix, np.sort(x[prev:m])]), kind="stable")
        prev = m
        quant[j] = np.quantile(prefix, q)
        qlo[j], qhi[j] = _quantile_ci(prefix, q, confidence)
    return pd.DataFrame(
        {"n": ns, "mean": mean, "mean_lo": mlo, "mean_hi": mhi, "std": std, "quantile": quant, "q_lo": qlo, "q_hi": qhi}
    )


def _fit(dist: stats.rv_continuous, x: NDArray, start: tuple[float, ...] | None = None) -> tuple[float, ...]:
    if start is None:
        return tuple(float(v) for v in dist.fit(x))
    *shape, loc, scale = start
    return tuple(float(v) for v in dist.fit(x, *shape, loc=loc, scale=scale))


def fit_extremes(
    values: ArrayLike,
    kind: Literal["gev", "gumbel"] = "gev",
    return_periods: Sequence[float] = (10, 100, 1000),
    confidence: float = 0.95,
    n_boot: int = 500,
    seed: int = 0,
) -> dict:
    """Maximum-likelihood extreme-value fit of per-instance (block) maxima, with return levels.

    ``kind="gev"`` fits ``scipy.stats.genextreme``; SciPy's shape is ``c = -ξ``, and the result
    reports ``xi`` in the usual convention (ξ > 0 heavy Fréchet tail, ξ = 0 Gumbel, ξ < 0 bounded
    Weibull tail). ``kind="gumbel"`` fits ``gumbel_r`` (loc, scale). The return level for return
    period T (counted in instances/blocks, T > 1) is the ``1 - 1/T`` quantile of the fitted
    distribution: the level exceeded on average once in T instances. Intervals are parametric
    bootstrap percentiles: ``n_boot`` samples of size n drawn from the fit and refitted (fits that
    fail are dropped and counted).

    Returns a dict: ``kind``, ``n``, ``n_nan``, ``dist`` (frozen SciPy distribution), ``params``
    (DataFrame, index xi/loc/scale or loc/scale; columns estimate, lo, hi), ``return_levels``
    (DataFrame: return_period, level, lo, hi), ``probability_plot`` (DataFrame: ``p`` Gringorten
    plotting position ``(i - 0.44)/(n + 0.12)``, ``empirical`` sorted values, ``fitted`` =
    fitted quantile at p, ``reduced_variate`` = ``-ln(-ln p)`` for a Gumbel-paper axis),
    ``loglik``, ``n_boot`` (successful refits), ``confidence``.
    """
    x, n_nan = _finite(values)
    n = x.size
    if kind == "gev":
        dist, names = stats.genextreme, ["xi", "loc", "scale"]
    elif kind == "gumbel":
        dist, names = stats.gumbel_r, ["loc", "scale"]
    else:
        raise ValueError(f"kind must be 'gev' or 'gumbel', not {kind!r}")
    T = np.asarray(return_periods, dtype=float)
    if np.any(T <= 1):
        raise ValueError("return periods must be > 1")
    p_T = 1.0 - 1.0 / T
    theta = _fit(dist, x)
    frozen = dist(*theta)

    def report(th: Sequence[float]) -> list[float]:  # scipy's c -> ξ = -c
        return [-th[0], *th[1:]] if kind == "gev" else list(th)

    rng = np.random.default_rng(seed)
    boot_p, boot_rl = [], []
    for _ in range(n_boot):
        xb = frozen.rvs(size=n, random_state=rng)
        try:
            th = _fit(dist, xb, theta)
        except (RuntimeError, ValueError, FloatingPointError):
            continue
        if np.all(np.isfinite(th)):
            boot_p.append(report(th))
            boot_rl.append(dist.ppf(p_T, *th))
    alpha = 1.0 - confidence
    if boot_p:
        plo, phi = np.nanquantile(np.array(boot_p), [alpha / 2, 1 - alpha / 2], axis=0)
        rlo, rhi = np.nanquantile(np.array(boot_rl), [alpha / 2, 1 - alpha / 2], axis=0)
    else:
        plo = phi = np.full(len(names), np.nan)
        rlo = rhi = np.full(T.size, np.nan)
    params = pd.DataFrame({"estimate": report(theta), "lo": plo, "hi": phi}, index=pd.Index(names, name="parameter"))
    levels = pd.DataFrame({"return_period": T, "level": frozen.ppf(p_T), "lo": rlo, "hi": rhi})
    i = np.arange(1, n + 1)
    p = (i - 0.44) / (n + 0.12)
    pplot = pd.DataFrame(
        {"p": p, "empirical": np.sort(x), "fitted": frozen.ppf(p), "reduced_variate": -np.log(-np.log(p))}
    )
    return {
        "kind": kind,
        "n": n,
        "n_nan": n_nan,
        "dist": frozen,
        "params": params,
        "return_levels": levels,
        "probability_plot": pplot,
        "loglik": float(np.sum(frozen.logpdf(x))),
        "n_boot": len(boot_p),
        "confidence": confidence,
    }


def rank_sensitivity(df: pd.DataFrame, inputs: Sequence[str], output: str, confidence: float = 0.95) -> pd.DataFrame:
    """Spearman rank correlation and partial rank correlation (PRCC) of each input with the output.

    Rows with a NaN in the output or an input are dropped (``n`` = rows used). PRCC of input i:
    rank-transform everything, regress rank(x_i) and rank(y) on the ranks of the other inputs
    (least squares with intercept), correlate the two residuals. Its p-value is the t test with
    ``n - 2 - p`` degrees of freedom (p = number of other inputs) and its interval the Fisher-z
    interval ``tanh(atanh(r) ± z/√(n - 3 - p))``; Spearman's p-value is ``scipy.stats.spearmanr``'s.
    A constant input gets NaN and is left out of the others' regressions. Sorted by |PRCC|,
    largest first (tornado-chart order). Index: input; columns: spearman, spearman_p, prcc,
    prcc_p, prcc_lo, prcc_hi, n.
    """
    data = df[[*inputs, output]].astype(float).dropna()
    n = len(data)
    ranks = data.rank().to_numpy()
    y = ranks[:, -1]
    X = ranks[:, :-1]
    varying = [j for j in range(len(inputs)) if np.ptp(X[:, j]) > 0]
    z = stats.norm.ppf(0.5 + confidence / 2)
    out = {}
    for j, name in enumerate(inputs):
        row = dict.fromkeys(["spearman", "spearman_p", "prcc", "prcc_p", "prcc_lo", "prcc_hi"], np.nan)
        row["n"] = n
        if j in varying and np.ptp(y) > 0:
            sp = stats.spearmanr(X[:, j], y)
            row["spearman"], row["spearman_p"] = float(sp.statistic), float(sp.pvalue)
            others = [i for i in varying if i != j]
            Z = np.column_stack([np.ones(n), X[:, others]])
            rx = X[:, j] - Z @ np.linalg.lstsq(Z, X[:, j], rcond=None)[0]
            ry = y - Z @ np.linalg.lstsq(Z, y, rcond=None)[0]
            r = float(np.clip(np.dot(rx, ry) / np.sqrt(np.dot(rx, rx) * np.dot(ry, ry)), -1.0, 1.0))
            dof = n - 2 - len(others)
            row["prcc"] = r
            if abs(r) == 1.0:  # exact monotone relation
                row["prcc_p"], row["prcc_lo"], row["prcc_hi"] = 0.0, r, r
            else:
                if dof > 0:
                    row["prcc_p"] = float(2 * stats.t.sf(abs(r) * np.sqrt(dof / (1.0 - r * r)), dof))
                if dof > 1:
                    half = z / np.sqrt(dof - 1)
                    row["prcc_lo"], row["prcc_hi"] = np.tanh(np.arctanh(r) - half), np.tanh(np.arctanh(r) + half)
        out[name] = row
    res = pd.DataFrame.from_dict(out, orient="index")
    res.index.name = "input"
    return res.iloc[np.argsort(-res["prcc"].abs().fillna(-1).to_numpy(), kind="stable")]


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

    ``y`` has ``n*(d+2)`` values in the design's row order, all finite (rerun failed rows first).
    Point estimates come from ``scipy.stats.sobol_indices`` (func given as the precomputed
    ``f_A``, ``f_B``, ``f_AB``): S1 by Saltelli (2010), ST by Jansen (1999). Intervals are
    ``scipy.stats.bootstrap`` percentile intervals over the n design groups (a group = row j of A,
    B and every AB_i), seeded by ``seed``; ``n_resamples=0`` skips them (NaN). Bootstrap treats the
    QMC points as independent, so the intervals tend to be conservative. Columns: S1, S1_lo,
    S1_hi, ST, ST_lo, ST_hi; index = ``names`` or x0..x{d-1}.
    """
    _check_pow2(n)
    f = np.asarray(y, dtype=float).ravel()
    if f.size != n * (d + 2):
        raise ValueError(f"expected n*(d+2) = {n * (d + 2)} outputs, got {f.size}")
    if not np.all(np.isfinite(f)):
        raise ValueError(f"{int((~np.isfinite(f)).sum())} outputs are not finite; rerun those rows")
    fA, fB, fAB = f[:n], f[n : 2 * n], f[2 * n :].reshape(d, n)
    res = stats.sobol_indices(func={"f_A": fA[None], "f_B": fB[None], "f_AB": fAB[:, None]}, n=n)
    s1, st = np.reshape(res.first_order, d), np.reshape(res.total_order, d)
    lo = hi = np.full(2 * d, np.nan)
    if n_resamples > 0:
        mean = np.mean(np.concatenate([fA, fB]))
        cA, cB, cAB = fA - mean, fB - mean, fAB - mean

        def statistic(idx: NDArray, axis: int = -1) -> NDArray:
            idx = idx.astype(int)
            return _saltelli_2010(cA[idx], cB[idx], cAB[:, idx])

        boot = stats.bootstrap(
            (np.arange(n),),
            statistic,
            n_resamples=n_resamples,
            method="percentile",
            confidence_level=confidence,
            vectorized=True,
            batch=max(1, int(2e7 // (n * (d + 2)))),
            rng=np.random.default_rng(seed),
        )
        lo, hi = boot.confidence_interval.low, boot.confidence_interval.high
    index = list(names) if names is not None else [f"x{i}" for i in range(d)]
    return pd.DataFrame(
        {"S1": s1, "S1_lo": lo[:d], "S1_hi": hi[:d], "ST": st, "ST_lo": lo[d:], "ST_hi": hi[d:]},
        index=pd.Index(index, name="input"),
    )


def sweep_summary(
    df: pd.DataFrame,
    swept_columns: Sequence[str],
    metrics: Sequence[str],
    quantiles: Sequence[float] = (0.05, 0.5, 0.95),
    confidence: float = 0.95,
) -> pd.DataFrame:
    """Per-grid-point statistics of the replicates, for bands in sweep plots (long format).

    One row per (grid point, metric): the swept columns, ``metric``, ``n`` (finite replicates),
    ``n_nan``, ``mean`` with ``mean_lo``/``mean_hi`` (Student-t interval), ``std`` (ddof = 1) and
    the quantiles ``q{q}`` of the replicates (linear interpolation). Metric units as in ``df``.
    """
    frames = []
    grouped = df.groupby(list(swept_columns), sort=True, dropna=False)
    for m in metrics:
        g = grouped[m]
        out = pd.DataFrame({"n": g.count(), "n_nan": g.size() - g.count(), "mean": g.mean(), "std": g.std(ddof=1)})
        out["mean_lo"], out["mean_hi"] = _mean_ci(out["mean"], out["std"], out["n"], confidence)
        for q in quantiles:
            out[_qname(q)] = g.quantile(q)
        out.insert(0, "metric", m)
        frames.append(out.reset_index())
    return pd.concat(frames, ignore_index=True)

"""Risk over a year of traffic and over a line, from a limit state in standard-normal space.

The inputs ``u`` of a limit state split into *site* coordinates ``s``, fixed over a site's life
(the joint's dip, its pads, the rail's profile: every axle over it meets the same ones), and
*pass* coordinates ``w``, drawn anew at every pass (the vehicle's speed, its loads). For a
site, ``p(s) = P(g(s, W) <= 0)`` is the probability that a pass exceeds the limit; a year of
``n`` independent passes over that site exceeds it at least once with probability
``1 - (1 - p(s))^n``. The risk of a site drawn from the population over a year is

    ``p_exceed = E_s[1 - (1 - p(s))^n]``,

which lies between ``pf = E_s[p(s)]`` (the per-pass probability) and ``1 - (1 - pf)^n`` (what
independent passes over ever-new sites would give). This module computes it exactly in the
three cases a study can give:

* **No pass input**: ``p(s)`` is 0 or 1, so ``p_exceed = pf`` exactly, whatever ``n``
  (:func:`site_only`).
* **No site input**: ``p(s) = pf`` for every site, so ``p_exceed = 1 - (1 - pf)^n`` exactly
  (:func:`year_probability`, mapped over ``pf``'s interval, which it keeps: it is increasing).
* **One scalar pass input** ``w`` (the common case: the speed), by the *conditional quantile*
  (:class:`YearMaximum`). If failure at ``(s, w)`` implies failure at every ``(s, w')`` further
  into ``w``'s tail (the response does not fall as the speed rises), the year exceeds the limit
  exactly when its most extreme pass does, and the most extreme of ``n`` independent standard
  normals is ``T_n(v) = Φ⁻¹(Φ(v)^(1/n))`` with ``v ~ N(0, 1)`` (its CDF is ``Φ^n``). So
  ``p_exceed = P(g(s, T_n(v)) <= 0)`` over ``(s, v) ~ N(0, I)``: the same estimator, on a
  limit state of the same dimension, with its own validated CoV and interval. The assumption
  is checked on the estimate's failure samples (:func:`monotone_check`: each moved further
  into the tail must still fail); the tail is the one failure lies in (:func:`direction`).

Several pass coordinates have no such reduction (the year's worst pass is then no function of
one coordinate): a nested estimate would need ``p(s)`` at each failure sample's site to the
precision of ``1/n`` (tens of thousands of passes), which costs a rare-event estimate per site;
the study layer refuses such a study with a one-line error naming its pass inputs.

:func:`network` turns a site's yearly risk into a line's: the expected number of its ``m``
similar sites that see an exceedance in a year, and the probability that at least one does
(sites independent: they share no input).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, MutableMapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import special, stats

from . import reliability as rel


def year_probability(p: float, passes: float) -> float:
    """``1 - (1 - p)^passes``: at least one exceedance in ``passes`` independent passes of probability ``p``."""
    if p >= 1.0:
        return 1.0
    return float(-math.expm1(passes * math.log1p(-p)))


def site_only(pf: float, ci: tuple[float, float]) -> tuple[float, tuple[float, float]]:
    """A site-year probability where every input is a site's: ``pf`` itself, and its interval."""
    return pf, (ci[0], ci[1])


def pass_only(pf: float, ci: tuple[float, float], passes: float) -> tuple[float, tuple[float, float]]:
    """A site-year probability where every input is a pass's: ``1 - (1 - pf)^n`` and the
    interval ``pf``'s maps to (the map is increasing)."""
    return year_probability(pf, passes), (year_probability(ci[0], passes), year_probability(ci[1], passes))


@dataclass(frozen=True)
class YearMaximum:
    """The conditional-quantile transform of one pass coordinate over a year of ``passes`` passes.

    Column ``coordinate`` of each point becomes ``T(v) = Φ⁻¹(Φ(v)^(1/n))`` (``direction`` +1:
    the year's largest of ``n`` standard normals) or ``-T(-v)`` (``direction`` -1: its
    smallest), the other columns unchanged. Computed from ``log Φ(T) = log Φ(v) / n`` as
    ``-Φ⁻¹(-expm1(log Φ(T)))`` where ``Φ(T) > 1/2`` (exact where it is within rounding of 1, as
    for tens of thousands of passes) and as ``Φ⁻¹(exp(log Φ(T)))`` below.
    """

    coordinate: int
    passes: float
    direction: int = 1

    def __post_init__(self) -> None:
        if not self.passes >= 1:
            raise ValueError(f"passes must be >= 1, got {self.passes!r}")
        if self.direction not in (1, -1):
            raise ValueError(f"direction must be 1 or -1, got {self.direction!r}")

    def quantile(self, v: np.ndarray) -> np.ndarray:
        """``T(v)`` in the transform's direction."""
        z = self.direction * np.asarray(v, np.float64)
        log_p = special.log_ndtr(z) / self.passes  # log Φ(T)
        upper = -special.ndtri(-np.expm1(log_p))  # from 1 - Φ(T): exact where Φ(T) is near 1
        lower = special.ndtri(np.exp(log_p))  # from Φ(T): exact where it is small
        return self.direction * np.where(log_p > math.log(0.5), upper, lower)

    def __call__(self, u: np.ndarray) -> np.ndarray:
        x = np.array(u, dtype=np.float64)
        x[:, self.coordinate] = self.quantile(x[:, self.coordinate])
        return x

    @property
    def identity(self) -> dict[str, Any]:
        """What the estimator's store records of it."""
        return {"kind": "year-maximum", "coordinate": self.coordinate, "passes": float(self.passes),
                "direction": self.direction}  # fmt: skip


def direction(result: rel.ReliabilityResult, coordinate: int) -> int:
    """Which tail of a pass coordinate failure lies in: +1 where the margin falls as it rises, by
    the sign of the rank correlation of the coordinate with ``-g`` over the estimate's first
    batch (level 0 of subset simulation: a random sample of the inputs, the same whatever the
    budget, so a resumed run takes the same direction); +1 where it is 0 or undefined."""
    p = result.points
    first = p.batch == p.batch[0] if p.batch.size else np.zeros(0, bool)
    x, y = p.u[first, coordinate], p.g[first]
    ok = np.isfinite(y)
    if ok.sum() < 3 or np.ptp(y[ok]) == 0:
        return 1
    rho = stats.spearmanr(x[ok], -y[ok]).statistic
    return -1 if rho < 0 else 1


def monotone_check(
    g: rel.LimitState, result: rel.ReliabilityResult, transform: YearMaximum, *, step_u: float = 0.5,
    most: int = 50, store: MutableMapping | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Check the conditional quantile's assumption on a site-year estimate's failure samples.

    Each distinct failure sample (at most ``most``, spread evenly over them) is evaluated again
    with its pass coordinate moved ``step_u`` further into the tail (in u: beyond the year's
    extreme pass it stood for); under the assumption every one still fails. One batch of ``g``,
    through ``store`` under the key ``"M0"`` (a stored check of other points, from a run
    resumed with another budget, is deleted and done again). Returns ``points`` (checked), ``kept`` (still
    failing), ``failed`` (NaN), ``step_u`` and ``holds`` (``kept + failed == points``).
    """
    k = transform.coordinate
    distinct = np.unique(result.failure_u, axis=0) if len(result.failure_u) else result.failure_u
    pick = distinct[np.unique(np.linspace(0, len(distinct) - 1, min(most, len(distinct))).round().astype(int))]
    out = {"points": len(pick), "kept": 0, "failed": 0, "step_u": step_u, "holds": True}
    if not len(pick):
        return out
    x = transform(pick)
    x[:, k] += transform.direction * step_u
    identity = {"method": "monotone-check", "d": int(x.shape[1]), "step_u": step_u, "transform": transform.identity}
    if store is not None and "M0" in store and not _holds_points(store["M0"], x):
        del store["M0"]  # a check of another result (a run resumed with another budget): done again
    loop = rel.BatchLoop(g, store, identity, "safe")
    raw = loop.evaluate("M0", x, 0, 0, np.arange(len(x)))
    loop.record(np.ones(len(x), bool))
    out["kept"], out["failed"] = int(np.sum(raw <= 0.0)), int(np.isnan(raw).sum())
    out["holds"] = out["kept"] + out["failed"] == out["points"]
    return out


def _holds_points(record: Any, x: np.ndarray) -> bool:
    u = np.asarray(record["u"]) if isinstance(record, Mapping) and "u" in record else None
    return u is not None and u.shape == x.shape and np.array_equal(u, x)


def network(p: float, ci: tuple[float, float], sites: int) -> dict[str, Any]:
    """A line of ``sites`` similar sites, each with the site-year probability ``p`` (interval
    ``ci``): ``expected_sites`` = ``sites · p`` (the expected number that see an exceedance in a
    year) and ``p_any`` = ``1 - (1 - p)^sites`` (at least one does; independent sites), each
    with the interval ``ci`` maps to."""
    return {"sites": sites, "expected_sites": sites * p, "expected_sites_ci95": [sites * ci[0], sites * ci[1]],
            "p_any": year_probability(p, sites),
            "p_any_ci95": [year_probability(ci[0], sites), year_probability(ci[1], sites)]}  # fmt: skip

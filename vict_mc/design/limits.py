"""The ``[reliability]`` section of a study: its limit states and how their probability is
estimated (run by :mod:`vict_mc.running.reliability_run`, estimated by :mod:`vict_mc.numerics.reliability`).

```toml
[reliability]
method = "subset"            # "subset" (subset simulation) | "monte-carlo" (adaptive, crude)
samples_per_level = 1000     # N, subset simulation's samples per level
p0 = 0.1                     # its conditional probability per level
target_cov = 0.3             # monte-carlo: stop at this coefficient of variation ...
max_instances = 20000        # ... or after this many instances (both methods)
passes_per_year = 5.0e4      # optional: axle passes a year over the defect, for risk per year

[[reliability.limit]]        # several: a series system (failure when any is exceeded)
metric = "p2_kN"             # a column of instances.parquet
threshold = 322.0            # failure when metric > threshold; may be a distribution
```

Each limit k has the dimensionless margin g_k = 1 - metric_k / threshold_k (so limits in
different units compare), and the system's margin is g = min_k g_k: failure is g <= 0, exactly
when some metric exceeds its threshold. An instance whose status is not ``ok`` or a warning
(invalid, error, diverged) has no metrics: it counts as a failure (conservative), and the
analysis reports how many there were.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..engine.metrics import METRIC_COLUMNS
from ..model.params import ParameterError
from ..numerics.sampling import Distribution, is_distribution

METHODS = ("subset", "monte-carlo")
KEYS = ("method", "samples_per_level", "p0", "target_cov", "max_instances", "passes_per_year", "sampler", "limit")
LIMIT_KEYS = ("metric", "threshold")
LIMIT_METRICS = tuple(m for m in METRIC_COLUMNS if m not in ("impact_wheel", "impact_passages"))


@dataclass(frozen=True)
class Limit:
    """One limit state: failure when ``metric`` exceeds ``threshold`` (in the metric's unit)."""

    metric: str
    threshold: float | Distribution
    """A number, or a distribution: a random capacity, one more coordinate of u."""

    def capacity(self, u: float | None) -> float:
        """The threshold, at the standard normal ``u`` where it is random."""
        if isinstance(self.threshold, Distribution):
            return float(self.threshold.at_normal(np.array([u]))[0])
        return float(self.threshold)


@dataclass(frozen=True)
class ReliabilitySpec:
    """A validated ``[reliability]`` section (see the module docstring)."""

    limits: tuple[Limit, ...]
    method: str = "subset"
    samples_per_level: int = 1000
    p0: float = 0.1
    target_cov: float = 0.3
    max_instances: int = 20000
    passes_per_year: float | None = None
    sampler: str = "acs"

    @property
    def random_limits(self) -> list[int]:
        """Indices of the limits whose threshold is random (each one more coordinate of u)."""
        return [k for k, lim in enumerate(self.limits) if isinstance(lim.threshold, Distribution)]

    def margin(self, metrics: dict[str, np.ndarray], u_capacity: np.ndarray) -> np.ndarray:
        """The system's margins g = min_k (1 - metric_k / threshold_k) of a batch (``metrics``:
        one array per metric; ``u_capacity``: (m, number of random limits)); NaN where a metric
        is (a failed instance)."""
        g = None
        random = {k: j for j, k in enumerate(self.random_limits)}
        for k, lim in enumerate(self.limits):
            values = np.asarray(metrics[lim.metric], float)
            if k in random:
                cap = lim.threshold.at_normal(u_capacity[:, random[k]])
            else:
                cap = np.full(len(values), lim.capacity(None))
            gk = 1.0 - values / cap
            g = gk if g is None else np.where(np.isnan(g) | np.isnan(gk), np.nan, np.minimum(g, gk))
        return g


def parse(table: Any) -> ReliabilitySpec:
    """A ReliabilitySpec from the ``[reliability]`` table; ParameterError names the key."""
    if not isinstance(table, dict):
        raise ParameterError("reliability", "expected a table")
    for key in table:
        if key not in KEYS:
            raise ParameterError(f"reliability.{key}", _unknown(key, KEYS))
    limits = table.get("limit")
    if not isinstance(limits, list) or not limits:
        raise ParameterError("reliability.limit", "expected at least one [[reliability.limit]] table")
    out: dict[str, Any] = {"limits": tuple(_limit(t, k) for k, t in enumerate(limits))}
    method = table.get("method", "subset")
    if method not in METHODS:
        raise ParameterError("reliability.method", f"expected one of {list(METHODS)}, got {method!r}")
    out["method"] = method
    out["samples_per_level"] = _int(table, "samples_per_level", 1000, 10)
    out["max_instances"] = _int(table, "max_instances", 20000, 1)
    out["p0"] = _number(table, "p0", 0.1, 0.0, 0.5)
    out["target_cov"] = _number(table, "target_cov", 0.3, 0.0, 1.0)
    if "passes_per_year" in table:
        out["passes_per_year"] = _number(table, "passes_per_year", 1.0, 0.0, math.inf)
    sampler = table.get("sampler", "acs")
    if sampler not in ("acs", "mmh"):
        raise ParameterError("reliability.sampler", f"expected 'acs' or 'mmh', got {sampler!r}")
    out["sampler"] = sampler
    n, most = out["samples_per_level"], out["max_instances"]
    if method == "subset" and n > most:  # its first level alone would be more
        raise ParameterError("reliability.samples_per_level", f"{n:,} samples a level, more than max_instances = "
                             f"{most:,} in all; lower it or raise max_instances")  # fmt: skip
    nc = out["samples_per_level"] * out["p0"]
    if abs(nc - round(nc)) > 1e-9 or round(nc) < 1:
        raise ParameterError("reliability.p0", f"samples_per_level * p0 must be a whole number >= 1, got {nc:g}")
    return ReliabilitySpec(**out)


def _limit(table: Any, k: int) -> Limit:
    key = f"reliability.limit.{k}"
    if not isinstance(table, dict):
        raise ParameterError(key, "expected a table")
    for name in table:
        if name not in LIMIT_KEYS:
            raise ParameterError(f"{key}.{name}", _unknown(name, LIMIT_KEYS))
    metric = table.get("metric")
    if metric not in LIMIT_METRICS:
        raise ParameterError(f"{key}.metric", f"unknown metric {metric!r}; " + _unknown(str(metric), LIMIT_METRICS))
    threshold = table.get("threshold")
    if is_distribution(threshold):
        dist = Distribution.from_table(threshold, f"{key}.threshold")
        if dist.lower(1e-9) <= 0:
            raise ParameterError(f"{key}.threshold", "a random threshold must be > 0 (its 1e-9 quantile is not)")
        return Limit(metric, dist)
    ok = isinstance(threshold, int | float) and not isinstance(threshold, bool) and 0 < threshold < math.inf
    if not ok:
        raise ParameterError(f"{key}.threshold", f"expected a number > 0 or a distribution, got {threshold!r}")
    return Limit(metric, float(threshold))


def _unknown(name: str, valid) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    return f"did you mean {close[0]!r}?" if close else f"expected one of {sorted(valid)}"


def _int(table: dict, key: str, default: int, low: int) -> int:
    value = table.get(key, default)
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ParameterError(f"reliability.{key}", f"expected an integer >= {low}, got {value!r}")
    return value


def _number(table: dict, key: str, default: float, lo: float, hi: float) -> float:
    value = table.get(key, default)
    ok = isinstance(value, int | float) and not isinstance(value, bool) and lo < value <= hi
    if not ok:
        raise ParameterError(f"reliability.{key}", f"expected a number in ({lo:g}, {hi:g}], got {value!r}")
    return float(value)

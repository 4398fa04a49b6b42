"""The ``[reliability]`` section of a study: its limit states, how their probability is
estimated (run by :mod:`vict_mc.running.reliability_run`, estimated by the method the
registry :mod:`vict_mc.numerics.methods` names), and the traffic that turns it into a risk.

```toml
[reliability]
method = "subset"            # a method of vict_mc.numerics.methods.METHODS: "subset", "monte-carlo"
samples_per_level = 1000     # the method's own settings (subset: samples_per_level, p0, sampler;
p0 = 0.1                     #   monte-carlo: samples_per_level, target_cov)
max_instances = 20000        # the most instances each estimate may spend
passes_per_year = 5.0e4      # optional: vehicle passes a year over the site, for the site-year risk
sites = 200                  # optional: similar sites on the line, for the network risk

[[reliability.limit]]        # several: a series system (failure when any is exceeded)
metric = "p2_kN"             # a column of instances.parquet
threshold = 322.0            # failure when metric > threshold; may be a distribution
```

Each limit k has the dimensionless margin g_k = 1 - metric_k / threshold_k (so limits in
different units compare), and the system's margin is g = min_k g_k: failure is g <= 0, exactly
when some metric exceeds its threshold. An instance whose status is not ``ok`` or a warning
(invalid, error, diverged) has no metrics, and one whose limit's metric is NaN (the warnings
``defect not reached``, ``P2 window not recorded``) none for that limit: either is a *failed
instance*, an event of its own (its margin is NaN and the run estimates its probability
beside pf; see :mod:`vict_mc.numerics.reliability`), not a failure.

Every random input is a site's or a pass's (:data:`vict_mc.numerics.sampling.SCOPES`; a
random threshold is the site's unless its table says ``scope = "pass"``). With
``passes_per_year`` the run also estimates the probability that a site sees an exceedance in
a year (:mod:`vict_mc.numerics.risk`), which it can do exactly with at most one pass
coordinate: :func:`check_risk` refuses more, naming them.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..engine.metrics import METRIC_COLUMNS, WHEEL_COLUMNS
from ..model.params import ParameterError
from ..numerics import methods
from ..numerics.sampling import SCOPE_KEY, SCOPES, Distribution, ULayout, is_distribution

COMMON_KEYS = ("method", "max_instances", "passes_per_year", "sites", "limit")
"""The keys of ``[reliability]`` that every method shares (the others are the methods' settings)."""
COMMON_TEXT = {
    "method": "The estimator, by the name of a registered method (each setting below says which methods take "
    "it; default `subset`).",
    "max_instances": "The most model evaluations each estimate may spend (the per-pass one, and the site-year one "
    "where it needs its own run); a run resumed with a larger value continues (default 20000).",
    "passes_per_year": "Optional: vehicle passes a year over the site (a train of several cars is one pass; a limit "
    "on a metric of one wheel, such as `p2_kN`, then covers that wheel only). The run then estimates the "
    "probability that a site sees at least one exceedance in a year.",
    "sites": "Optional, with `passes_per_year`: the number of similar sites on the line (for example joints); the "
    "run then gives the expected number of them with an exceedance in a year, and the probability of any.",
    "limit": "One or more `[[reliability.limit]]` tables, a series system: failure when any metric exceeds its "
    "threshold.",
}
LIMIT_KEYS = ("metric", "threshold")
LIMIT_TEXT = {
    "metric": "A metric column of `instances.parquet` (e.g. `p2_kN`, `contact_loss_ms`).",
    "threshold": "Failure when the metric exceeds it (the metric's unit); a number, or a distribution table for a "
    'random capacity (a site\'s, unless it says `scope = "pass"`).',
}
LIMIT_METRICS = tuple(m for m in METRIC_COLUMNS if m not in ("impact_wheel", "impact_passages", "p1_landing"))
ONE_WHEEL_METRICS = ("p1_kN", "p2_kN", "p1_time_ms", "p2_time_ms", *WHEEL_COLUMNS)
"""Metrics of one wheel (the reported one, or wheel j), not of the whole vehicle's pass."""
MAX_INSTANCES = 10**7
"""The most instances an estimate may spend (the run layer numbers them below it)."""


def section_keys() -> tuple[str, ...]:
    """Every key ``[reliability]`` takes: the common ones and every registered method's settings."""
    return COMMON_KEYS[:-1] + tuple(methods.all_settings()) + COMMON_KEYS[-1:]


@dataclass(frozen=True)
class Limit:
    """One limit state: failure when ``metric`` exceeds ``threshold`` (in the metric's unit)."""

    metric: str
    threshold: float | Distribution
    """A number, or a distribution: a random capacity, one more coordinate of u."""
    scope: str = "site"
    """A random threshold's scope (:data:`vict_mc.numerics.sampling.SCOPES`)."""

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
    options: Mapping[str, Any] = field(default_factory=dict)
    """The method's settings, validated, defaults filled in (:func:`vict_mc.numerics.methods.options`)."""
    max_instances: int = 20000
    passes_per_year: float | None = None
    sites: int | None = None
    unused: tuple[str, ...] = ()
    """Keys given that are settings of other methods than this one (they change nothing)."""

    def __post_init__(self) -> None:
        if not self.options:
            object.__setattr__(self, "options", methods.options(self.estimator, {}))

    @property
    def estimator(self) -> methods.ReliabilityMethod:
        """The method object (:data:`vict_mc.numerics.methods.METHODS`)."""
        return methods.get(self.method)

    @property
    def stopping_keys(self) -> tuple[str, ...]:
        """The keys that only stop the run (a resumed run may change them)."""
        return ("max_instances", *(s.key for s in self.estimator.settings if s.stopping))

    @property
    def random_limits(self) -> list[int]:
        """Indices of the limits whose threshold is random (each one more coordinate of u)."""
        return [k for k, lim in enumerate(self.limits) if isinstance(lim.threshold, Distribution)]

    def describe(self) -> str:
        """The method and its settings in one phrase."""
        return f"{self.method} ({self.estimator.summary(self.options)})"

    def failure_text(self) -> str:
        """The failure event in words: ``p2_kN > 322``; several: ``any of ...``."""
        parts = [f"{lim.metric} > {_threshold_text(lim)}" for lim in self.limits]
        return parts[0] if len(parts) == 1 else "any of " + ", ".join(parts)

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

    def layout(self, study_layout: ULayout) -> ULayout:
        """The layout of a point of the analysis: the study's, then one coordinate per random
        threshold (``reliability.limit.K.threshold``) with its scope."""
        extra = [(f"reliability.limit.{k}.threshold", 1) for k in self.random_limits]
        scopes = study_layout.scopes or ("site",) * len(study_layout.blocks)
        extra_scopes = tuple(self.limits[k].scope for k in self.random_limits)
        return ULayout(study_layout.blocks + tuple(extra), scopes + extra_scopes)

    def one_wheel_limits(self) -> list[str]:
        """The limits' metrics that belong to one wheel, not to the whole vehicle's pass."""
        return [lim.metric for lim in self.limits if lim.metric in ONE_WHEEL_METRICS]


def _threshold_text(lim: Limit) -> str:
    t = lim.threshold
    return f"{t:g}" if isinstance(t, float) else f"a {t.kind} capacity {t.params}"


def parse(table: Any) -> ReliabilitySpec:
    """A ReliabilitySpec from the ``[reliability]`` table; ParameterError names the key."""
    if not isinstance(table, dict):
        raise ParameterError("reliability", "expected a table")
    valid = section_keys()
    for key in table:
        if key not in valid:
            raise ParameterError(f"reliability.{key}", _unknown(key, valid))
    limits = table.get("limit")
    if not isinstance(limits, list) or not limits:
        raise ParameterError("reliability.limit", "expected at least one [[reliability.limit]] table")
    out: dict[str, Any] = {"limits": tuple(_limit(t, k) for k, t in enumerate(limits))}
    method = methods.get(table.get("method", "subset"))
    out["method"] = method.name
    out["options"] = methods.options(method, table)
    own = {s.key for s in method.settings}
    out["unused"] = tuple(k for k in table if k not in own and k not in COMMON_KEYS)
    out["max_instances"] = _int(table, "max_instances", 20000, 1, MAX_INSTANCES)
    if "passes_per_year" in table:
        out["passes_per_year"] = _number(table, "passes_per_year", 1.0, 1.0, math.inf, closed=True)
    if "sites" in table:
        if "passes_per_year" not in table:
            raise ParameterError("reliability.sites", "needs passes_per_year (a site's risk over a year)")
        out["sites"] = _int(table, "sites", 1, 1, None)
    n, most = out["options"].get("samples_per_level"), out["max_instances"]
    if method.name == "subset" and n > most:  # its first level alone would be more
        raise ParameterError("reliability.samples_per_level", f"{n:,} samples a level, more than max_instances = "
                             f"{most:,} in all; lower it or raise max_instances")  # fmt: skip
    return ReliabilitySpec(**out)


def estimates(spec: ReliabilitySpec, layout: ULayout) -> int:
    """How many runs of the method a grid point takes: the per-pass estimate, and the site-year
    one where it needs a run of its own (site and pass inputs both present)."""
    if spec.passes_per_year is None:
        return 1
    full = spec.layout(layout)
    return 2 if full.coordinates("site").size and full.coordinates("pass").size else 1


def check_risk(spec: ReliabilitySpec, layout: ULayout) -> None:
    """ParameterError where the site-year risk cannot be computed exactly: site inputs and more
    than one pass coordinate (see :mod:`vict_mc.numerics.risk`); the message names the pass inputs."""
    if spec.passes_per_year is None:
        return
    full = spec.layout(layout)
    passes = [(name, size) for (name, size), scope in zip(full.blocks, full.scopes, strict=True) if scope == "pass"]
    if sum(size for _, size in passes) > 1 and full.coordinates("site").size:
        names = ", ".join(name if size == 1 else f"{name} ({size} coordinates)" for name, size in passes)
        raise ParameterError("reliability.passes_per_year", f"the site-year risk takes at most one scalar pass input, "
                             f"this study has {names}; give all but one `scope = \"site\"`, or remove "
                             "passes_per_year")  # fmt: skip


def facts(spec: ReliabilitySpec, layout: ULayout) -> list[str]:
    """What ``vict-mc validate`` says of the section, one fact a line."""
    full = spec.layout(layout)
    out = [f"reliability: {spec.describe()}, failure when {spec.failure_text()}; u of {full.d} coordinates; "
           f"at most {spec.max_instances:,} instances an estimate"]  # fmt: skip
    for scope, words in (("site", "fixed over a site's life"), ("pass", "drawn anew at each vehicle pass")):
        pairs = zip(full.blocks, full.scopes, strict=True)
        blocks = [n if s == 1 else f"{n} ({s})" for (n, s), sc in pairs if sc == scope]
        out.append(f"{scope} inputs ({words}): {', '.join(blocks) or 'none'}")
    if spec.unused:
        out.append(f"unused by {spec.method}: {', '.join(f'reliability.{k}' for k in spec.unused)}")
    if spec.passes_per_year is not None:
        out.append(f"site-year risk over {spec.passes_per_year:g} vehicle passes a year: {_risk_method(full)}")
        wheel = spec.one_wheel_limits()
        if wheel:
            out.append(f"note: {', '.join(wheel)} is one wheel's; a vehicle pass has more wheels, so the site-year "
                       "risk covers that wheel's impacts only")  # fmt: skip
    if spec.sites is not None:
        out.append(f"network: {spec.sites} similar sites on the line")
    return out


def _risk_method(layout: ULayout) -> str:
    passes = [name for (name, _), sc in zip(layout.blocks, layout.scopes, strict=True) if sc == "pass"]
    if not passes:
        return "no pass input, so it is the per-pass probability itself (a site exceeds, or does not)"
    if not layout.coordinates("site").size:
        return "no site input, so it is 1 - (1 - pf)^n"
    return (f"conditional quantile of {passes[0]}, the year's most extreme pass (assumes the response does not "
            "fall further into its tail; checked on the failure samples)")  # fmt: skip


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
        return Limit(metric, dist, threshold.get(SCOPE_KEY, SCOPES[0]))
    ok = isinstance(threshold, int | float) and not isinstance(threshold, bool) and 0 < threshold < math.inf
    if not ok:
        raise ParameterError(f"{key}.threshold", f"expected a number > 0 or a distribution, got {threshold!r}")
    return Limit(metric, float(threshold))


def _unknown(name: str, valid) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    return f"did you mean {close[0]!r}?" if close else f"expected one of {sorted(valid)}"


def _int(table: dict, key: str, default: int, low: int, high: int | None) -> int:
    value = table.get(key, default)
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= low and (high is None or value <= high)
    if not ok:
        upper = f" and <= {high:,}" if high is not None else ""
        raise ParameterError(f"reliability.{key}", f"expected an integer >= {low}{upper}, got {value!r}")
    return value


def _number(table: dict, key: str, default: float, lo: float, hi: float, closed: bool = False) -> float:
    value = table.get(key, default)
    ok = isinstance(value, int | float) and not isinstance(value, bool) and (lo <= value if closed else lo < value)
    if not ok or not value <= hi:
        bracket = "[" if closed else "("
        raise ParameterError(f"reliability.{key}", f"expected a number in {bracket}{lo:g}, {hi:g}], got {value!r}")
    return float(value)

"""Failure probabilities in standard-normal space: subset simulation and adaptive crude Monte Carlo.

Every random input of an instance is a deterministic function of a standard-normal vector
``u ~ N(0, I_d)``; the model is a *limit-state function* ``g``, a batched function of points
``u``. Two estimators of ``pf = P(g(u) <= 0)`` share one result type, :class:`ReliabilityResult`:

* :func:`subset_simulation`: subset simulation (Au & Beck 2001), for small ``pf``;
* :func:`monte_carlo`: crude Monte Carlo in batches, stopped at a target coefficient of variation.

:func:`exceedance_curve` gives ``P(g <= x)`` over the whole range of ``x`` that a run's samples
cover, with its band; :func:`failure_drivers` ranks the inputs by how far the failure samples
moved their mean in ``u``, beside the noise band an input that does not matter shows. The
registry of methods that the study layer chooses from by name is
:mod:`vict_mc.numerics.methods`.

Conventions
-----------
* **Sign.** Failure is ``g(u) <= 0`` (the equality counts as failure). The study layer writes
  ``g = capacity - demand``, e.g. ``g = threshold_kN - p2_kN``, so ``g`` is a safety margin.
* **Batches.** ``g`` receives a read-only ``(m, d)`` float64 array and returns ``m`` values; it is
  called once per batch. Subset simulation's level 0 is one batch of ``n_per_level`` points;
  every later batch holds one point per Markov chain, all chains advancing one step together, so
  one call is one batched kernel launch of the real model.
* **Transform.** With ``transform`` (a map of ``(m, d)`` arrays, such as
  :class:`vict_mc.numerics.risk.YearMaximum`), the chains move in ``u`` and ``g`` is evaluated at
  ``transform(u)``: the estimate is that of ``P(g(transform(u)) <= 0)``. The evaluated points
  (:attr:`ReliabilityResult.points`, the store) are the transformed ones, what ``g`` saw; the
  failure samples (:attr:`ReliabilityResult.failure_u`) are chain states, in ``u``.
* **NaN** (a failed simulation) is an event of its own: how many the run met, at each level, is
  in :attr:`Level.failed`, and level 0 (a random sample of the inputs) estimates its
  probability (:func:`failed_probability`). How the estimate treats it: ``nan="safe"`` counts it
  as a safe point, ``g = +inf`` (a Markov chain rejects it), so ``pf`` is the probability of a
  failure among the points that have a value; ``nan="failure"`` (default) counts it as a
  failure, ``g = -inf``, so it also lies in every intermediate domain; ``nan="raise"`` raises
  :class:`ValueError` naming the batch. Neither of the first two is conservative under subset
  simulation: the chains go where ``g`` falls, so NaN points that lie elsewhere are met (and
  counted) only where level 0 happens to draw one, and a level-0 NaN point counted as a failure
  seeds chains that stay on it; the estimate then swings between ignoring that region and
  weighting it by chance. :attr:`EvaluatedPoints.g` keeps NaN as NaN.
* **Determinism.** The result is a pure function of ``(g, d, settings, seed)``: the random
  numbers of a batch come from ``PCG64(SeedSequence(seed, spawn_key=stream + key))``, with key
  ``(level, step)`` for subset simulation and ``(batch,)`` for Monte Carlo (``stream`` is empty
  unless given, so that two estimates of one seed can use other numbers), so they do not depend
  on how earlier batches were computed, nor on the machine, thread count or run order.
* **Store and resume.** ``store`` is any mutable mapping (a ``dict`` works) from a batch key
  (``"L{level}-S{step}"``, ``"B{batch}"``) to that batch's record, written by the batch loop:
  a mapping with the raw ``g`` values (``"g"``, float64, NaN kept), the evaluated points
  (``"u"``) and the points' tags (``"level"``, ``"step"``, ``"chain"``: one chain number per
  point, as in :class:`EvaluatedPoints`), so that a store that files each batch away (the run
  layer's part files) reads what it needs from the record and parses nothing back from the key.
  A plain array of ``g`` values is also read. The loop looks each batch up before calling ``g``
  and writes every batch it evaluates, so a run killed at any moment and restarted with the
  same store replays the stored batches (their points checked against the batch's), calls
  ``g`` only for the missing ones, and returns the same result bit for bit. The key ``"meta"``
  holds the run's identity (method, ``d``, seed and every setting that changes a point); a
  store of another run raises :class:`ValueError`. Stopping rules (``max_levels``,
  ``target_cov``, ``max_evaluations``) are not part of the identity: a run can be continued
  with a larger budget (Monte Carlo's last batch, cut short by the smaller budget, is then
  completed under the key ``"B{batch}+{m}"``, its points from ``m`` on).

Method choices
--------------
* **Subset simulation** (Au & Beck 2001, *Probabilistic Engineering Mechanics* 16(4):263-277).
  Level 0 is crude Monte Carlo with ``N = n_per_level`` points. From the ``N`` values of a level
  the intermediate threshold ``b`` is the midpoint of the ``Nc``-th and ``(Nc+1)``-th smallest
  values, ``Nc = p0 N``; its ``Nc`` smallest states (ties in index order) seed ``Nc`` Markov
  chains of ``Ns = 1/p0`` states each (the seed is the first state and is not re-evaluated),
  which sample the next level conditional on ``g <= b``. When ``b <= 0`` the level is the last:
  its conditional probability is the share of its ``N`` states with ``g <= 0``, and ``pf`` is
  the product of the levels' conditional probabilities (a level's is ``#{g <= b}/N``, which is
  ``p0`` unless values tie: a rejected step repeats a state, so copies can tie at ``b``).
* **Conditional samplers.** ``"acs"`` (default): the adaptive conditional sampling of
  Papaioannou, Betz, Zwirglmaier & Straub (2015), *Probabilistic Engineering Mechanics*
  41:89-103: a candidate ``v = ρ u + σ ε``, ``ε ~ N(0, I)``, ``ρ = sqrt(1 - σ²)``, leaves
  ``N(0, I)`` invariant, so it is accepted if and only if ``g(v) <= b``; ``σ = min(λ, 1)`` in
  every component, and ``λ`` (start 0.6) follows the Robbins-Monro rule
  ``log λ += (â - 0.44)/sqrt(i)`` after the ``i``-th adaptation, ``â`` the acceptance rate. The
  paper adapts after each group of chains run one after another; here all chains advance
  together, so ``λ`` adapts after each step, from the acceptance of all chains at that step, and
  carries over to the next level. Its efficiency does not degrade with ``d`` (the paper's
  point), which suits ``d`` in the hundreds. The paper also offers ``σ_k = min(λ σ0_k, 1)``
  with ``σ0_k`` the sample standard deviation of the seeds' ``k``-th component; that makes a
  chain's kernel depend on its own seed, so a kernel that leaves ``N(0, I)`` invariant for
  fixed ``σ`` no longer keeps the chains' distribution, a little in every component and a lot
  over many (``|u|² > c`` in ``d = 100``, ``pf = 1e-5``, 40 runs measured while writing this
  module: mean estimate 0.58 ``pf`` and 50 % coverage, against 1.06 ``pf`` and 90 % with
  ``σ0 = 1``). Here ``σ0 = 1``, the standard deviation of every input, so the kernel depends on
  the past only through ``λ``. ``"mmh"``: the component-wise modified
  Metropolis-Hastings of Au & Beck (2001): each component proposes ``ξ_k ~ U(u_k - 1, u_k + 1)``
  (their width-2 uniform), kept with probability ``min(1, φ(ξ_k)/φ(u_k))``; the candidate is
  accepted if ``g <= b``. Every chain is evaluated at every step, also when no component moved.
* **Au & Beck's coefficient of variation** (``cov_au_beck``, Au & Beck 2001; OpenTURNS'
  ``SubsetSampling`` reports it). Level ``j`` with conditional probability ``p_j``:
  ``δ_j² = (1 - p_j)/(N p_j) · (1 + γ_j)``, with ``γ_j = 2 Σ_{k=1}^{Ns-1} (1 - k/Ns) ρ_j(k)``
  from the indicator's autocorrelation along the chains, ``ρ_j(k) = R_j(k)/R_j(0)``,
  ``R_j(k) = Σ I_{c,l} I_{c,l+k}/(N - k Nc) - p_j²``; ``γ_0 = 0`` (independent points), and
  ``cov_au_beck = sqrt(Σ δ_j²)``. It treats the levels' estimates, and the chains of one level,
  as uncorrelated. They are not: each level's chains start from the previous level's states,
  so a level-0 point whose descendants run deep contributes to every later level. Measured
  (``reports/reliability_methods.md``): the spread of repeated runs is up to 1.3 times
  ``cov_au_beck`` at six or seven levels (2.1 times with ``p0 = 0.5``), and its interval covers
  ``pf = 1e-6`` in about 90 % of runs.
* **Coefficient of variation** (``cov``): from the genealogy. Every state descends, through the
  seeds of its chain and of its chain's ancestors, from one level-0 point, its *root*; with the
  thresholds held fixed the roots' families are independent (the ancestry argument of Chan &
  Lai 2013, *Annals of Statistics* 41(6):2877-2904, and Lee & Whiteley 2018, "Variance
  estimation in the particle filter", *Biometrika* 105(3):609-625, for particle filters, of
  which subset simulation is one). By the delta method ``ln pf_hat = Σ_j ln p_j`` has the
  influence ``ψ_r = Σ_j Σ_{s ∈ level j, root r} (I_s - p_j)/(N p_j)`` per root, and
  ``s² = Σ_r ψ_r²`` estimates its variance, chains' autocorrelation, chains sharing a root and
  the levels' correlation included; ``cov = sqrt(exp(s²) - 1)``. The families shrink to a few
  roots at the deep levels (``Level.ancestors``), so ``s²`` rests on few independent terms:
  its degrees of freedom, by Satterthwaite's (1946) moment match with normal ``ψ``
  (``Var ψ² = 2/3 E ψ⁴``), are ``ν = 3 (Σψ_r²)² / Σψ_r⁴``, and ``dof = max(1, ν - 1)`` (one
  for the estimated mean, like the ``t_{G-1}`` of ``G`` clusters in Cameron & Miller 2015,
  "A practitioner's guide to cluster-robust inference", *J. Human Resources* 50(2):317-372).
  Measured in the report for aCS (200 runs a case, pf from 2e-2 to 1e-6, d from 2 to 300,
  p0 from 0.1 to 0.5): spread/``cov`` 0.95-1.17 and coverage 0.925-0.975, where Au & Beck's
  CoV with the normal quantile gives 1.03-2.11 and 0.705-0.945.
* **Interval of pf** (subset simulation): lognormal with a Student-t quantile. ``pf_hat`` is
  taken as (asymptotically) unbiased, ``ln pf_hat ~ ln pf - s²/2 + s t_dof``; the pivot gives
  ``pf_ci95 = pf_hat exp(s²/2) exp(∓ t_{dof, 0.975} s)``, positive and right-skewed like the
  estimator (a product of proportions), upper end capped at 1. With no failure at the last level
  ``pf = 0``, ``cov = inf`` and the interval is ``[0, P_prev · (1 - 0.025^(1/N))]``, ``P_prev``
  the product of the earlier levels' probabilities and the second factor the Clopper-Pearson
  upper bound of 0 failures in ``N``.
* **Adaptive crude Monte Carlo.** Batches of ``batch`` points until the estimated CoV
  ``sqrt((1 - pf_hat)/(n pf_hat)) = sqrt((1 - pf_hat)/k)`` (``k`` failures in ``n``) reaches
  ``target_cov``, or ``max_evaluations``; the stopping rule uses that CoV estimate, not the
  interval's width. The interval is Clopper & Pearson (1934), exact for a fixed ``n``; stopping
  on ``k`` makes ``n`` random, and its measured coverage is in the report.
* ``beta = -Φ⁻¹(pf)`` (``scipy.stats.norm.isf``); ``beta_ci95`` maps the interval's ends.
* **Exceedance curve** (:func:`exceedance_curve`): the standard subset-simulation estimate of
  ``P(g <= x)`` over every level (Au & Beck 2001, section 5): for ``x`` between level ``j``'s
  threshold ``b_j`` and the one before (``b_{-1} = +inf``; below ``b_{m-1} = 0``, the last
  level), ``P(g <= x) = P_j · #{level-j states with g <= x}/N``, ``P_j`` the product of the
  earlier levels' conditional probabilities. Its band is the same genealogy interval as
  ``pf``'s: the earlier levels' influences per root plus the level-``j`` share's, so at
  ``x = 0`` curve and band are ``pf`` and ``pf_ci95``. Monte Carlo: the empirical
  ``P(g <= x)``, Clopper-Pearson.
* **Noise band of the drivers** (:func:`failure_drivers`): a coordinate that does not matter
  keeps its ``N(0, 1)`` given failure, so its failure samples' mean is noise; the failure
  samples of subset simulation are chain states that share ancestors, so that noise is far
  above ``1/sqrt(n)`` (the 1/sqrt(number of chains) used before this band held 57-88 % of the
  inert coordinates of ``g = β - u_0`` in 20 runs each at d = 20-100, β = 2.5-4.5). Its
  variance is estimated from the same clusters as ``pf``'s (each failure sample's root; Monte
  Carlo: every sample its own), cluster-robust (Cameron & Miller 2015), per coordinate
  ``se_k² = Σ_r (Σ_{s ∈ r} u_sk)² / n²`` from its own values, not centred (the band is about a
  mean of 0). An inert coordinate's ``se_k²`` has one expectation ``V0`` for all of them (it
  depends on the genealogy and the sampler only), so with ``d >= 20`` coordinates, most of them
  inert as in a study with per-sleeper fields and profiles, the band is common:
  ``V0 = median_k se_k² / m_ν``, ``m_ν`` the median of ``χ²_ν/ν`` (each ``se_k²`` taken as
  ``V0 χ²_ν/ν``), robust to the few coordinates that matter (whose own ``se_k²`` their mean
  inflates), and the band ``± t_{ν, 0.975} sqrt(V0)`` with ``ν = G - 1`` for ``G`` clusters
  (Cameron & Miller's ``t_{G-1}``). With fewer coordinates each has its own,
  ``± t_{ν, 0.975} se_k`` (wide for a coordinate that matters). Measured while writing this
  (20 runs a case: d = 30-300, one to five coordinates that matter, N = 200-1000, β = 2.5-4.5):
  94-99 % of the inert coordinates inside on average (the worst run 86 %), coordinates that
  matter at 3-10 band widths; ``1.96`` instead of ``t`` gave 92-95 %, centring ``se_k²`` 88-94 %.
  ``n_eff = 1 / V0`` is the failure samples' effective number of independent ones.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, MutableMapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Literal, Protocol

import numpy as np
import pandas as pd
from scipy import stats

LimitState = Callable[[np.ndarray], Any]
"""``g(u)``: an ``(m, d)`` array of points in, ``m`` values out; failure is ``g <= 0``."""
Transform = Callable[[np.ndarray], np.ndarray]
"""A map of ``(m, d)`` arrays of points: ``g`` is evaluated at ``transform(u)``."""

NAN_POLICIES = ("failure", "safe", "raise")
CONFIDENCE = 0.95
META_KEY = "meta"

_Z = float(stats.norm.ppf(0.5 + CONFIDENCE / 2))


# ----------------------------------------------------------------------------- samplers


class Sampler(Protocol):
    """A conditional sampler of subset simulation: a proposal that leaves ``N(0, I)`` invariant.

    The chains of a level advance together; at each step :meth:`candidates` proposes one point
    per chain from the chains' states, a candidate is accepted if it moved and ``g <= b`` there,
    and :meth:`adapt` sees the step's acceptance rate. ``state`` is the sampler's own (aCS: its
    scale ``λ``), carried from step to step and level to level; ``name`` is its study-file name.
    """

    name: ClassVar[str]

    def start(self) -> Any:
        """The state before the first step."""

    def candidates(self, rng: np.random.Generator, u: np.ndarray, state: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(candidates, moved)``: one candidate per row of ``u`` and whether it differs from it."""

    def adapt(self, state: Any, acceptance: float, step: int) -> Any:
        """The state after a level's ``step``-th step (1, 2, ...) had the acceptance rate ``acceptance``."""

    def scale(self, state: Any) -> float:
        """The proposal scale a level reports (:attr:`Level.proposal_scale`; NaN if none)."""


@dataclass(frozen=True)
class AdaptiveConditionalSampling:
    """Papaioannou et al. (2015): ``ρ u + σ ε``, ``ρ² + σ² = 1``, ``σ = min(λ, 1)``, ``λ`` adapted
    to an acceptance rate of ``target`` (see the module docstring)."""

    name: ClassVar[str] = "acs"
    lambda0: float = 0.6
    """Their initial scaling."""
    target: float = 0.44
    """Their target acceptance rate."""

    def start(self) -> float:
        return self.lambda0

    def candidates(self, rng: np.random.Generator, u: np.ndarray, state: float) -> tuple[np.ndarray, np.ndarray]:
        sigma = min(state, 1.0)
        return math.sqrt(1.0 - sigma**2) * u + sigma * rng.standard_normal(u.shape), np.ones(len(u), bool)

    def adapt(self, state: float, acceptance: float, step: int) -> float:
        return math.exp(math.log(state) + (acceptance - self.target) / math.sqrt(step))

    def scale(self, state: float) -> float:
        return state


@dataclass(frozen=True)
class ModifiedMetropolisHastings:
    """Au & Beck (2001), component-wise: ``ξ_k ~ U(u_k - w, u_k + w)`` kept with probability
    ``min(1, φ(ξ_k)/φ(u_k))`` (see the module docstring)."""

    name: ClassVar[str] = "mmh"
    half_width: float = 1.0
    """Half the width of their uniform proposal (theirs: 2)."""

    def start(self) -> None:
        return None

    def candidates(self, rng: np.random.Generator, u: np.ndarray, state: None) -> tuple[np.ndarray, np.ndarray]:
        xi = u + rng.uniform(-self.half_width, self.half_width, size=u.shape)
        keep = rng.uniform(size=u.shape) < np.exp(-0.5 * (xi**2 - u**2))
        return np.where(keep, xi, u), keep.any(axis=1)

    def adapt(self, state: None, acceptance: float, step: int) -> None:
        return None

    def scale(self, state: None) -> float:
        return math.nan


SAMPLERS: dict[str, Sampler] = {s.name: s for s in (AdaptiveConditionalSampling(), ModifiedMetropolisHastings())}
"""The conditional samplers by name; :func:`subset_simulation` also takes a :class:`Sampler` object."""


# ----------------------------------------------------------------------------- result types


@dataclass(frozen=True)
class Level:
    """One level of subset simulation (Monte Carlo: its single level).

    ``threshold`` is the intermediate threshold ``b`` set from this level's values (0 at the
    last level); ``conditional_probability`` the share of the level's states with ``g <= b``;
    ``acceptance_rate`` the share of chain steps that moved (NaN at level 0); ``samples`` the
    level's states and ``evaluations`` its calls' points; ``cov`` and ``gamma`` Au & Beck's
    ``δ_j`` and ``γ_j``; ``proposal_scale`` the aCS ``λ`` the level started with (NaN otherwise);
    ``ancestors`` how many level-0 points the level's states descend from (``N`` at level 0;
    few at deep levels means the estimate rests on few independent families); ``failed`` how
    many of its evaluations were NaN (failed simulations).
    """

    threshold: float
    conditional_probability: float
    acceptance_rate: float
    samples: int
    evaluations: int
    cov: float
    gamma: float
    proposal_scale: float = math.nan
    ancestors: int = 0
    failed: int = 0


@dataclass(frozen=True)
class LevelStates:
    """The ``N`` states of one level: their margins (NaN as the policy maps it: ±inf), their
    roots (the level-0 point each descends from) and the index of each in
    :attr:`ReliabilityResult.points` (where it was evaluated)."""

    g: np.ndarray
    root: np.ndarray
    index: np.ndarray


@dataclass(frozen=True)
class EvaluatedPoints:
    """Every point passed to ``g``, in call order, with its raw value (NaN kept) and tags.

    ``level``; ``chain`` (at level 0, and in Monte Carlo, each point is its own chain of one
    state, numbered in draw order); ``step`` (0 at level 0, 1..Ns-1 later: step 0 of a chain is
    its seed, evaluated at the level before);
    ``accepted``: the candidate became the chain's next state (always true at level 0);
    ``batch``: the key of the batch it was evaluated in, and ``row`` its row there.
    """

    u: np.ndarray
    g: np.ndarray
    level: np.ndarray
    chain: np.ndarray
    step: np.ndarray
    accepted: np.ndarray
    batch: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=object))
    row: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))

    def to_frame(self, names: list[str] | None = None) -> pd.DataFrame:
        """One row per point: the tags, ``g`` and one column per input (``u0``... or ``names``)."""
        names = _input_names(self.u.shape[1], names)
        tags = pd.DataFrame({"level": self.level, "chain": self.chain, "step": self.step,
                             "accepted": self.accepted, "g": self.g})  # fmt: skip
        return pd.concat([tags, pd.DataFrame(self.u, columns=names)], axis=1)


@dataclass(frozen=True)
class ReliabilityResult:
    """An estimate of ``pf = P(g(u) <= 0)`` (see the module docstring for every method choice).

    Attributes
    ----------
    method : the method's name in :data:`vict_mc.numerics.methods.METHODS` (``"subset"``,
        ``"monte-carlo"``).
    pf, cov : the estimate and its coefficient of variation (subset simulation: from the
        genealogy, levels' correlation included; ``cov_au_beck`` Au & Beck's sum over levels).
    pf_ci95 : 95 % interval (subset simulation: lognormal with ``dof`` degrees of freedom;
        Monte Carlo: Clopper-Pearson, ``dof`` NaN).
    beta, beta_ci95 : ``-Φ⁻¹`` of ``pf`` and of the interval's ends (reversed).
    evaluations : points passed to ``g`` (replayed batches included, so a resumed run reports
        what a single run does). ``n_nan``: how many of them were NaN (per level:
        :attr:`Level.failed`).
    converged : subset simulation reached ``g <= 0`` within ``max_levels``; Monte Carlo reached
        ``target_cov`` within ``max_evaluations``.
    settings : the arguments (JSON-ready) and derived sizes.
    level_info : per level, :class:`Level`; :attr:`levels` gives them as a DataFrame.
    points : :class:`EvaluatedPoints`, every evaluated point.
    failure_u : the last level's states with ``g <= 0``, a sample of ``u`` given failure (subset
        simulation: correlated Markov-chain states, repeats included), for :func:`failure_drivers`.
    failure_index, failure_root : for each failure sample, its row in ``points`` and its root
        (the level-0 point it descends from: its cluster; Monte Carlo: itself).
    states : per level, :class:`LevelStates` (for :func:`exceedance_curve`).
    """

    method: str
    pf: float
    cov: float
    pf_ci95: tuple[float, float]
    beta: float
    beta_ci95: tuple[float, float]
    evaluations: int
    n_nan: int
    converged: bool
    settings: dict[str, Any]
    level_info: tuple[Level, ...]
    points: EvaluatedPoints = field(repr=False)
    failure_u: np.ndarray = field(repr=False)
    cov_au_beck: float = math.nan
    dof: float = math.nan
    failure_index: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64), repr=False)
    failure_root: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64), repr=False)
    states: tuple[LevelStates, ...] = field(default=(), repr=False)

    @property
    def levels(self) -> pd.DataFrame:
        """The levels, one row each (columns: the fields of :class:`Level`)."""
        return pd.DataFrame([vars(lv) for lv in self.level_info])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays); a non-finite float (inf, NaN) becomes ``None``."""
        keys = [f.name for f in fields(Level) if f.name != "proposal_scale"]
        out = {
            "method": self.method, "pf": self.pf, "pf_ci95": list(self.pf_ci95), "cov": self.cov,
            "cov_au_beck": self.cov_au_beck, "dof": self.dof, "beta": self.beta, "beta_ci95": list(self.beta_ci95),
            "evaluations": self.evaluations, "n_nan": self.n_nan, "converged": self.converged,
            "levels": [{k: getattr(lv, k) for k in keys} for lv in self.level_info],
            "settings": dict(self.settings),
        }  # fmt: skip
        return json_ready(out)


def json_ready(x: Any) -> Any:
    """``x`` with NumPy scalars as Python ones and non-finite numbers as None (for JSON)."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_ready(v) for v in x]
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, numbers.Integral):
        return int(x)
    if isinstance(x, numbers.Real):
        return float(x) if math.isfinite(x) else None
    return x


# ----------------------------------------------------------------------------- validation


def _int_arg(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def _choice_arg(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def _sampler_arg(sampler: Any) -> Sampler:
    if isinstance(sampler, str):
        return SAMPLERS[_choice_arg("sampler", sampler, tuple(SAMPLERS))]
    if all(hasattr(sampler, a) for a in ("name", "start", "candidates", "adapt", "scale")):
        return sampler
    raise ValueError(f"sampler must be one of {', '.join(map(repr, SAMPLERS))} or a Sampler, got {sampler!r}")


def _common_args(g: Any, d: Any, seed: Any, nan: Any, store: Any) -> int:
    if not callable(g):
        raise ValueError(f"g must be a callable (an (m, d) array of points -> m values), got {type(g).__name__}")
    _int_arg("seed", seed, 0)
    _choice_arg("nan", nan, NAN_POLICIES)
    if store is not None and not isinstance(store, MutableMapping):
        raise ValueError(f"store must be a mutable mapping (a dict works) or None, got {type(store).__name__}")
    return _int_arg("d", d, 1)


def _stream_identity(identity: dict, stream: tuple[int, ...], transform: Transform | None) -> dict:
    """The identity with the stream and the transform where given (so a plain run's is unchanged)."""
    if stream:
        identity["stream"] = [int(s) for s in stream]
    if transform is not None:
        identity["transform"] = getattr(transform, "identity", repr(transform))
    return identity


def _sus_sizes(n_per_level: Any, p0: Any) -> tuple[int, int, int]:
    """``(N, Nc, Ns)``: points per level, chains (seeds), states per chain."""
    n = _int_arg("n_per_level", n_per_level, 2)
    if isinstance(p0, bool) or not isinstance(p0, numbers.Real) or not 0.0 < p0 <= 0.5:
        raise ValueError(f"p0 must be in (0, 0.5], got {p0!r}")
    ns = round(1.0 / p0)
    if abs(ns * p0 - 1.0) > 1e-9:
        raise ValueError(f"p0 must be 1/k for an integer k >= 2 (each chain then has k states), got {p0!r}")
    if n % ns:
        raise ValueError(f"n_per_level * p0 must be an integer >= 1, got {n} * {p0!r} = {n * p0:g}")
    return n, n // ns, ns


# ----------------------------------------------------------------------------- the batch loop


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


class BatchLoop:
    """The batch loop every estimator runs its calls of ``g`` through: it calls ``g`` (or replays
    ``store``) one batch at a time, writes each batch's record (values, points, tags) to the
    store (see the module docstring), counts the NaNs, and keeps every point with its tags.

    ``identity``: the run's, checked against (or written to) the store's ``"meta"``; ``nan``:
    the NaN policy (only ``"raise"`` acts here); ``transform``: ``g`` is evaluated at
    ``transform(u)``. Call :meth:`evaluate` and then :meth:`record` for each batch."""

    def __init__(self, g: LimitState, store: MutableMapping | None, identity: dict, nan: str,
                 transform: Transform | None = None) -> None:  # fmt: skip
        self.g, self.store, self.nan, self.transform = g, store, nan, transform
        self.n_nan = 0
        self._rows: list[tuple[np.ndarray, ...]] = []
        if store is not None:
            known = store.get(META_KEY)
            if known is None:
                store[META_KEY] = dict(identity)
            elif dict(known) != identity:
                raise ValueError(f"store holds batches of another run: {dict(known)} (this run: {identity})")

    def stored_size(self, key: str) -> int | None:
        """How many values the store holds under ``key`` (None: none)."""
        if self.store is None or key not in self.store:
            return None
        entry = self.store[key]
        return np.asarray(entry["g"] if isinstance(entry, Mapping) else entry).size

    def evaluate(self, key: str, u: np.ndarray, level: int, step: int, chain: np.ndarray) -> np.ndarray:
        """Raw values of ``g`` at the batch's points (NaN kept): from the store if it holds
        ``key``, else from ``g``, then written to the store with the points and their tags."""
        x = np.array(self.transform(u), dtype=np.float64) if self.transform is not None else u
        m = x.shape[0]
        if self.store is not None and key in self.store:
            raw = _from_store(self.store[key], key, x)
        else:
            x.setflags(write=False)
            raw = np.array(self.g(x), dtype=np.float64).reshape(-1)
            if raw.size != m:
                raise ValueError(f"g must return one value per point: got {raw.size} values for {m} points")
            if self.store is not None:
                self.store[key] = {"g": raw.copy(), "u": x, "level": level, "step": step,
                                   "chain": np.asarray(chain, np.int64)}  # fmt: skip
        n_nan = int(np.isnan(raw).sum())
        if n_nan and self.nan == "raise":
            raise ValueError(f"g returned {n_nan} NaN value(s) in batch {key!r} (nan='raise')")
        self.n_nan += n_nan
        self._last = (key, x, raw, level, step, np.asarray(chain, np.int64))
        return raw

    def record(self, accepted: np.ndarray) -> np.ndarray:
        """Keep the batch just evaluated, with whether each candidate was accepted; returns the
        points' indices in :meth:`points`."""
        key, x, raw, level, step, chain = self._last
        first = self.evaluations
        m = x.shape[0]
        self._rows.append((x, raw, np.full(m, level), chain, np.full(m, step), accepted,
                           np.full(m, key, dtype=object), np.arange(m)))  # fmt: skip
        return first + np.arange(m)

    def points(self, d: int) -> EvaluatedPoints:
        if not self._rows:
            e = np.empty(0, dtype=np.int64)
            return EvaluatedPoints(np.empty((0, d)), np.empty(0), e, e, e, np.empty(0, dtype=bool))
        cols = [np.concatenate(c) for c in zip(*self._rows, strict=True)]
        ints = (c.astype(np.int64) for c in cols[2:5])
        return EvaluatedPoints(cols[0], cols[1], *ints, cols[5].astype(bool), cols[6], cols[7].astype(np.int64))

    @property
    def evaluations(self) -> int:
        return sum(r[0].shape[0] for r in self._rows)


def _from_store(entry: Any, key: str, u: np.ndarray) -> np.ndarray:
    values = entry["g"] if isinstance(entry, Mapping) else entry
    raw = np.array(values, dtype=np.float64).reshape(-1)
    if raw.size != u.shape[0]:
        raise ValueError(f"store[{key!r}] holds {raw.size} values, the batch has {u.shape[0]} points")
    if isinstance(entry, Mapping) and "u" in entry and not np.array_equal(np.asarray(entry["u"]), u):
        raise ValueError(f"store[{key!r}] holds other points than this run's batch {key!r}")
    return raw


def _as_margin(raw: np.ndarray, nan: str) -> np.ndarray:
    """``g`` with NaN replaced by -inf (``nan="failure"``) or +inf (``"safe"``)."""
    if not np.isnan(raw).any():
        return raw
    return np.where(np.isnan(raw), -np.inf if nan == "failure" else np.inf, raw)


# ----------------------------------------------------------------------------- statistics


def _beta_of(pf: float) -> float:
    return float(stats.norm.isf(pf))


def _cp_upper_zero(n: int) -> float:
    """Clopper-Pearson upper bound for 0 successes in n trials."""
    return 1.0 - ((1.0 - CONFIDENCE) / 2) ** (1.0 / n)


def clopper_pearson(k: int, n: int) -> tuple[float, float]:
    """Exact 95 % interval of a binomial proportion, ``k`` successes in ``n`` trials (Clopper & Pearson 1934)."""
    a = (1.0 - CONFIDENCE) / 2
    lo = float(stats.beta.ppf(a, k, n - k + 1)) if k > 0 else 0.0
    hi = float(stats.beta.ppf(1 - a, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def lognormal_interval(pf: float, cov: float, dof: float = math.inf) -> tuple[float, float]:
    """95 % interval of ``pf`` for an unbiased estimate ``pf`` with lognormal error of CoV ``cov``.

    ``dof``: degrees of freedom of the variance estimate (Student-t quantile; inf: normal).
    """
    s = math.sqrt(math.log1p(cov**2))
    centre = pf * math.sqrt(1.0 + cov**2)
    z = _Z if math.isinf(dof) else float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof))
    return centre * math.exp(-z * s), min(1.0, centre * math.exp(z * s))


def genealogy_variance(psi: np.ndarray) -> tuple[float, float]:
    """``(s², dof)``: variance of ``ln pf_hat`` from the roots' influences ``psi`` and its degrees of freedom.

    ``s² = Σ ψ²``; ``dof = max(1, 3 (Σψ²)²/Σψ⁴ - 1)`` (Satterthwaite with normal ``ψ``, less one
    for the estimated mean); inf when ``s² = 0``. See the module docstring.
    """
    s2 = float(np.sum(psi**2))
    if s2 == 0.0:
        return 0.0, math.inf
    return s2, max(1.0, 3.0 * s2**2 / float(np.sum(psi**4)) - 1.0)


def chain_gamma(indicator: np.ndarray) -> float:
    """Au & Beck (2001): ``γ`` of a level from its ``(chains, states)`` indicator array.

    ``γ = 2 Σ_{k=1}^{Ns-1} (1 - k/Ns) ρ(k)``, ``ρ(k)`` the indicator's lag-``k`` correlation
    coefficient along the chains, pooled over chains. 0 for chains of one state or a constant
    indicator.
    """
    nc, ns = indicator.shape
    x = indicator.astype(np.float64)
    p = float(x.mean())
    r0 = p * (1.0 - p)
    if ns < 2 or r0 <= 0.0:
        return 0.0
    n = nc * ns
    lags = np.arange(1, ns)
    rho = np.array([((x[:, : ns - k] * x[:, k:]).sum() / (n - k * nc) - p * p) / r0 for k in lags])
    return float(2.0 * np.sum((1.0 - lags / ns) * rho))


def _level_cov(p: float, n: int, gamma: float) -> float:
    if p <= 0.0:
        return math.inf
    return math.sqrt(max(0.0, (1.0 - p) / (n * p) * (1.0 + gamma)))


def _threshold(y: np.ndarray, nc: int) -> float:
    """Midpoint of the ``nc``-th and ``(nc+1)``-th smallest values (the smaller one if either is infinite)."""
    lo, hi = np.partition(y, (nc - 1, nc))[nc - 1 : nc + 1]
    return float((lo + hi) / 2) if np.isfinite(lo) and np.isfinite(hi) else float(lo)


def _influence(states: LevelStates, b: float, n_roots: int) -> np.ndarray:
    """One level's influence on ``ln pf_hat`` per root: ``Σ_{s of root r} (I_s - p)/(N p)``, ``I_s = [g_s <= b]``."""
    inside = states.g <= b
    p = float(inside.mean())
    if p <= 0.0:
        return np.zeros(n_roots)
    return np.bincount(states.root, weights=(inside - p) / (inside.size * p), minlength=n_roots)


# ----------------------------------------------------------------------------- estimators


def _run_chains(
    batches: BatchLoop, seeds: tuple[np.ndarray, np.ndarray, np.ndarray], b: float, ns: int, level: int, seed: int,
    stream: tuple[int, ...], sampler: Sampler, state: Any,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, Any]:  # fmt: skip
    """Advance ``Nc`` chains from their seeds (states, margins, point indices) ``Ns - 1`` steps
    together, conditional on ``g <= b``.

    Returns the states ``(Nc, Ns, d)``, their margins and point indices ``(Nc, Ns)``, the
    acceptance rate and the sampler's state after the level's adaptations.
    """
    seeds_u, seeds_y, seeds_i = seeds
    nc, d = seeds_u.shape
    us, ys, ix = np.empty((nc, ns, d)), np.empty((nc, ns)), np.empty((nc, ns), np.int64)
    us[:, 0], ys[:, 0], ix[:, 0] = seeds_u, seeds_y, seeds_i
    accepted = 0
    for step in range(1, ns):
        rng = _rng(seed, *stream, level, step)
        cand, moved = sampler.candidates(rng, us[:, step - 1], state)
        raw = batches.evaluate(f"L{level}-S{step}", cand, level, step, np.arange(nc))
        y = _as_margin(raw, batches.nan)
        ok = (y <= b) & moved
        where = batches.record(ok)
        us[:, step] = np.where(ok[:, None], cand, us[:, step - 1])
        ys[:, step] = np.where(ok, y, ys[:, step - 1])
        ix[:, step] = np.where(ok, where, ix[:, step - 1])
        accepted += int(ok.sum())
        state = sampler.adapt(state, float(ok.mean()), step)
    return us, ys, ix, accepted / (nc * (ns - 1)), state


def subset_simulation(
    g: LimitState,
    d: int,
    *,
    n_per_level: int = 1000,
    p0: float = 0.1,
    seed: int = 0,
    max_levels: int = 20,
    sampler: Literal["acs", "mmh"] | Sampler = "acs",
    nan: Literal["failure", "safe", "raise"] = "failure",
    store: MutableMapping | None = None,
    transform: Transform | None = None,
    stream: tuple[int, ...] = (),
) -> ReliabilityResult:
    """Estimate ``pf = P(g(u) <= 0)``, ``u ~ N(0, I_d)``, by subset simulation (Au & Beck 2001).

    Parameters
    ----------
    g : limit-state function, ``(m, d)`` float64 array -> ``m`` values; failure is ``g <= 0``.
        Called once per batch: ``n_per_level`` points at level 0, then one point per chain
        (``n_per_level * p0`` chains) for each of the ``1/p0 - 1`` steps of every later level.
    d : number of standard-normal inputs.
    n_per_level : states per level, ``N``.
    p0 : target conditional probability of a level, in (0, 0.5], with ``1/p0`` an integer and
        ``n_per_level * p0`` an integer >= 1.
    seed : non-negative integer; the result is a pure function of ``(g, d, settings, seed)``.
    max_levels : most levels, level 0 included; a run that stops there has ``converged=False``
        and estimates with the last level's share of ``g <= 0`` (possibly 0).
    sampler : ``"acs"`` (adaptive conditional sampling, Papaioannou et al. 2015), ``"mmh"``
        (modified Metropolis-Hastings, Au & Beck 2001), or a :class:`Sampler` object.
    nan : treatment of NaN values of ``g``: ``"failure"``, ``"safe"`` or ``"raise"``.
    store : mutable mapping to replay and record batches (see the module docstring).
    transform : ``g`` is evaluated at ``transform(u)`` (see the module docstring).
    stream : leading integers of every batch's random-number key (another stream of one seed).

    Returns
    -------
    ReliabilityResult
        ``method="subset"``; ``cov`` from the genealogy (``cov_au_beck`` Au & Beck's),
        ``pf_ci95`` lognormal with ``dof`` degrees of freedom.

    Raises
    ------
    ValueError
        An invalid argument (the message names it), a store of another run, a wrong number of
        values from ``g``, a NaN under ``nan="raise"``, or more than ``N - Nc`` values of a level
        at +inf (``nan="safe"``), which leaves no intermediate threshold.
    """
    d = _common_args(g, d, seed, nan, store)
    n, nc, ns = _sus_sizes(n_per_level, p0)
    _int_arg("max_levels", max_levels, 1)
    sampler = _sampler_arg(sampler)
    identity = {"method": "subset", "d": d, "n_per_level": n, "p0": float(p0), "seed": int(seed),
                "sampler": sampler.name, "nan": nan}  # fmt: skip
    identity = _stream_identity(identity, tuple(stream), transform)
    batches = BatchLoop(g, store, identity, nan, transform)
    u0 = _rng(seed, *stream, 0, 0).standard_normal((n, d))
    raw = batches.evaluate("L0-S0", u0, 0, 0, np.arange(n))
    index = batches.record(np.ones(n, bool))
    us, ys, ix = u0[:, None, :], _as_margin(raw, nan)[:, None], index[:, None]
    state, acc, b, levels, states = sampler.start(), math.nan, math.inf, [], []
    root, psi = np.arange(n), np.zeros(n)  # each chain's level-0 ancestor; ln pf_hat's influence per root
    for level in range(max_levels):
        scale = sampler.scale(state) if level > 0 else math.nan
        nan_before = batches.n_nan
        if level > 0:
            order = np.argsort(ys.reshape(-1), kind="stable")[:nc]
            root = root[order // ys.shape[1]]
            seeds = us.reshape(-1, d)[order], ys.reshape(-1)[order], ix.reshape(-1)[order]
            us, ys, ix, acc, state = _run_chains(batches, seeds, b, ns, level, seed, stream, sampler, state)
        b = _threshold(ys.reshape(-1), nc)
        converged = b <= 0.0
        last = converged or level == max_levels - 1
        if b == math.inf and not last:
            raise ValueError(f"level {level}: more than {n - nc} of {n} values are +inf or NaN (nan={nan!r})")
        b = 0.0 if last else b
        lv = LevelStates(ys.reshape(-1).copy(), np.repeat(root, ys.shape[1]), ix.reshape(-1).copy())
        inside = ys <= b
        p = float(inside.mean())
        gamma = chain_gamma(inside) if level > 0 else 0.0
        evaluations = n if level == 0 else nc * (ns - 1)
        failed = int(np.isnan(raw).sum()) if level == 0 else batches.n_nan - nan_before
        levels.append(Level(b, p, acc, n, evaluations, _level_cov(p, n, gamma), gamma, scale,
                            int(np.unique(root).size), failed))  # fmt: skip
        states.append(lv)
        psi += _influence(lv, b, n)
        if last:
            break
    fail = (ys <= 0.0).reshape(-1)
    settings = identity | {"max_levels": int(max_levels), "n_chains": nc, "chain_length": ns}
    settings.pop("method")
    last_states = states[-1]
    return _sus_result(levels, converged, batches, settings, us.reshape(-1, d)[fail], d, psi,
                       last_states.index[fail], last_states.root[fail], tuple(states))  # fmt: skip


def _sus_result(
    levels: list[Level], converged: bool, batches: BatchLoop, settings: dict, failure_u: np.ndarray, d: int,
    psi: np.ndarray, failure_index: np.ndarray, failure_root: np.ndarray, states: tuple[LevelStates, ...],
) -> ReliabilityResult:  # fmt: skip
    probs = [lv.conditional_probability for lv in levels]
    pf = float(np.prod(probs))
    covs = np.array([lv.cov for lv in levels])
    if pf > 0.0:
        s2, dof = genealogy_variance(psi)
        cov, cov_au_beck = math.sqrt(math.expm1(s2)), float(np.sqrt(np.sum(covs**2)))
        ci = lognormal_interval(pf, cov, dof)
    else:
        cov = cov_au_beck = dof = math.inf
        ci = (0.0, float(np.prod(probs[:-1])) * _cp_upper_zero(psi.size))
    return ReliabilityResult(
        method="subset", pf=pf, cov=cov, pf_ci95=ci, beta=_beta_of(pf),
        beta_ci95=(_beta_of(ci[1]), _beta_of(ci[0])), evaluations=batches.evaluations, n_nan=batches.n_nan,
        converged=bool(converged), settings=settings, level_info=tuple(levels), points=batches.points(d),
        failure_u=failure_u, cov_au_beck=cov_au_beck, dof=dof, failure_index=failure_index,
        failure_root=failure_root, states=states,
    )  # fmt: skip


def monte_carlo(
    g: LimitState,
    d: int,
    *,
    target_cov: float = 0.3,
    max_evaluations: int = 20000,
    batch: int = 1000,
    seed: int = 0,
    nan: Literal["failure", "safe", "raise"] = "failure",
    store: MutableMapping | None = None,
    transform: Transform | None = None,
    stream: tuple[int, ...] = (),
) -> ReliabilityResult:
    """Estimate ``pf = P(g(u) <= 0)``, ``u ~ N(0, I_d)``, by crude Monte Carlo in batches.

    Batch ``b`` is ``batch`` points from ``SeedSequence(seed, spawn_key=stream + (b,))`` (the
    last one truncated to ``max_evaluations``: a prefix of the same points). After each batch
    the run stops when the estimated CoV ``sqrt((1 - pf_hat)/k)`` (``k`` failures so far) is at
    most ``target_cov``, or when ``max_evaluations`` points are spent (then ``converged=False``).

    Parameters
    ----------
    g, d, seed, nan, store, transform, stream : as in :func:`subset_simulation` (store keys ``"B{b}"``).
    target_cov : stopping CoV, > 0.
    max_evaluations : most points, an integer >= 1.
    batch : points per call of ``g``, an integer >= 1.

    Returns
    -------
    ReliabilityResult
        ``method="monte-carlo"``; ``pf = k/n``, ``cov = sqrt((1 - pf)/k)`` (inf if ``k = 0``),
        ``pf_ci95`` Clopper-Pearson, one level with threshold 0.
    """
    d = _common_args(g, d, seed, nan, store)
    if isinstance(target_cov, bool) or not isinstance(target_cov, numbers.Real) or not target_cov > 0:
        raise ValueError(f"target_cov must be a number > 0, got {target_cov!r}")
    max_evaluations = _int_arg("max_evaluations", max_evaluations, 1)
    batch = _int_arg("batch", batch, 1)
    identity = {"method": "monte-carlo", "d": d, "batch": batch, "seed": int(seed), "nan": nan}
    identity = _stream_identity(identity, tuple(stream), transform)
    batches = BatchLoop(g, store, identity, nan, transform)
    n = k = 0
    drawn, margins, index = [], [], []
    cov = math.inf
    for b in range(-(-max_evaluations // batch)):
        u = _rng(seed, *stream, b).standard_normal((batch, d))[: max_evaluations - n]
        y, where = _mc_batch(batches, f"B{b}", u, n)
        fail = y <= 0.0
        drawn.append(u)
        margins.append(y)
        index.append(where)
        n, k = n + u.shape[0], k + int(fail.sum())
        cov = math.sqrt((1.0 - k / n) / k) if k else math.inf
        if cov <= target_cov:
            break
    settings = identity | {"target_cov": float(target_cov), "max_evaluations": max_evaluations}
    settings.pop("method")
    u_all, y, where = np.concatenate(drawn), np.concatenate(margins), np.concatenate(index)
    return from_sample("monte-carlo", batches, u_all, y, where, settings, converged=cov <= target_cov)


def from_sample(
    method: str, loop: BatchLoop, u: np.ndarray, margins: np.ndarray, index: np.ndarray, settings: dict[str, Any],
    converged: bool,
) -> ReliabilityResult:  # fmt: skip
    """The result of an estimate from a random sample of ``u ~ N(0, I)``: ``pf = k/n`` with
    ``cov = sqrt((1 - pf)/k)`` and the Clopper-Pearson interval, one level with threshold 0,
    every sample its own cluster. ``u``, ``margins`` (NaN as the policy maps it) and ``index``
    (each point's row in ``loop.points``): one row per sample, in draw order; ``loop``: the
    batch loop that evaluated them. For Monte Carlo, and for a method added to
    :mod:`vict_mc.numerics.methods` that samples at random."""
    n = len(margins)
    fail = margins <= 0.0
    k = int(fail.sum())
    pf = k / n
    cov = math.sqrt((1.0 - pf) / k) if k else math.inf
    ci = clopper_pearson(k, n)
    level = Level(0.0, pf, math.nan, n, n, cov, 0.0, ancestors=n, failed=loop.n_nan)
    return ReliabilityResult(
        method=method, pf=pf, cov=cov, pf_ci95=ci, beta=_beta_of(pf), beta_ci95=(_beta_of(ci[1]), _beta_of(ci[0])),
        evaluations=n, n_nan=loop.n_nan, converged=bool(converged), settings=settings, level_info=(level,),
        points=loop.points(u.shape[1]), failure_u=u[fail], cov_au_beck=cov, failure_index=index[fail],
        failure_root=np.flatnonzero(fail), states=(LevelStates(margins, np.arange(n), index),),
    )  # fmt: skip


def _mc_batch(batches: BatchLoop, key: str, u: np.ndarray, first: int) -> tuple[np.ndarray, np.ndarray]:
    """One Monte Carlo batch's margins and point indices; a batch the store holds cut short (a
    run with a smaller budget) is completed under ``key+m``."""
    held = batches.stored_size(key)
    parts = (
        [(key, 0, u.shape[0])]
        if held is None or held >= u.shape[0]
        else [(key, 0, held), (f"{key}+{held}", held, u.shape[0])]
    )
    ys, where = [], []
    for name, a, z in parts:
        raw = batches.evaluate(name, u[a:z], 0, 0, first + np.arange(a, z))
        ys.append(_as_margin(raw, batches.nan))
        where.append(batches.record(np.ones(z - a, bool)))
    return np.concatenate(ys), np.concatenate(where)


# ----------------------------------------------------------------------------- failed instances


def failed_probability(result: ReliabilityResult) -> dict[str, Any]:
    """The probability of a failed evaluation (NaN), from the run's random sample of the inputs:
    level 0 of subset simulation, every batch of Monte Carlo. Returns ``k`` and ``n`` (NaNs and
    points of that sample), ``p = k/n``, ``p_ci95`` (Clopper-Pearson) and ``met_by_chains``
    (NaNs at subset simulation's later levels: where the chains went)."""
    first = result.level_info[0]
    k, n = first.failed, first.evaluations
    later = sum(lv.failed for lv in result.level_info[1:])
    return {"k": k, "n": n, "p": k / n, "p_ci95": list(clopper_pearson(k, n)), "met_by_chains": later}


# ----------------------------------------------------------------------------- exceedance


def exceedance_curve(result: ReliabilityResult, per_level: int = 40) -> pd.DataFrame:
    """``P(g <= x)`` over the range of ``x`` that the run's samples cover, with its 95 % band.

    Subset simulation: level ``j``'s states for ``x`` between its threshold and the one before
    (the last level's also below 0), ``P(g <= x) = P_j · share``, the band from the genealogy;
    Monte Carlo: the empirical share, Clopper-Pearson (see the module docstring). About
    ``per_level`` values of ``x`` a level (the states' quantiles), ``x`` decreasing.

    Returns
    -------
    pandas.DataFrame
        Columns ``x``, ``p``, ``lo``, ``hi`` and ``level`` (the level whose states give it).
    """
    if len(result.states) == 1:  # one level: independent points
        return _mc_curve(result.states[0].g, per_level)
    rows = []
    n_roots = result.states[0].g.size
    psi_before, prob_before = np.zeros(n_roots), 1.0
    upper = math.inf
    for j, (lv, states) in enumerate(zip(result.level_info, result.states, strict=True)):
        last = j == len(result.level_info) - 1
        finite = states.g[np.isfinite(states.g)]
        low = float(finite.min()) if last and finite.size else lv.threshold
        grid = np.unique(np.r_[_grid(finite, lv.threshold if not last else low, upper, per_level), lv.threshold])[::-1]
        for x in grid:
            rows.append((*_curve_point(x, states, prob_before, psi_before, n_roots), j))
        psi_before = psi_before + _influence(states, lv.threshold, n_roots)
        prob_before *= lv.conditional_probability
        upper = lv.threshold
    return pd.DataFrame(rows, columns=["x", "p", "lo", "hi", "level"])


def _grid(values: np.ndarray, low: float, high: float, per_level: int) -> np.ndarray:
    """About ``per_level`` values of x from ``high`` down to ``low``: the states' quantiles in
    between, and the ends where finite."""
    inside = values[(values >= low) & (values <= high)]
    q = np.quantile(inside, np.linspace(0, 1, per_level)) if inside.size else np.empty(0)
    ends = [e for e in (high, low) if math.isfinite(e)]
    return np.unique(np.r_[q, ends])[::-1]


def _curve_point(x: float, states: LevelStates, prob_before: float, psi_before: np.ndarray,
                 n_roots: int) -> tuple[float, float, float, float]:  # fmt: skip
    share = float((states.g <= x).mean())
    p = prob_before * share
    if p <= 0.0:
        return x, 0.0, 0.0, prob_before * _cp_upper_zero(states.g.size)
    s2, dof = genealogy_variance(psi_before + _influence(states, x, n_roots))
    lo, hi = lognormal_interval(p, math.sqrt(math.expm1(s2)), dof)
    return x, p, lo, hi


def _mc_curve(g: np.ndarray, per_level: int) -> pd.DataFrame:
    finite = g[np.isfinite(g)]
    grid = _grid(finite, float(finite.min()), float(finite.max()), per_level) if finite.size else np.empty(0)
    n = g.size
    rows = []
    for x in grid:
        k = int((g <= x).sum())
        rows.append((x, k / n, *clopper_pearson(k, n), 0))
    return pd.DataFrame(rows, columns=["x", "p", "lo", "hi", "level"])


# ----------------------------------------------------------------------------- failure drivers


def _input_names(d: int, names: list[str] | None) -> list[str]:
    if names is None:
        return [f"u{i}" for i in range(d)]
    names = list(names)
    if len(names) != d:
        raise ValueError(f"names must have one name per input ({d}), got {len(names)}")
    return names


POOLED_BAND_MIN_D = 20
"""From this many coordinates on, the drivers' noise band is common to all (see the module docstring)."""


def noise_band(u_fail: np.ndarray, clusters: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """``(half_width, dof)``: the 95 % band ``± half_width`` (one per coordinate; common to all
    from :data:`POOLED_BAND_MIN_D` coordinates on) in which the failure samples' mean of a
    coordinate that does not matter lies, and its degrees of freedom.

    ``clusters``: each sample's cluster (subset simulation: its root,
    :attr:`ReliabilityResult.failure_root`; None: every sample its own). See the module
    docstring (*Noise band of the drivers*).
    """
    u = np.asarray(u_fail, dtype=np.float64)
    n, d = u.shape
    labels = np.arange(n) if clusters is None else np.unique(np.asarray(clusters), return_inverse=True)[1]
    sums = np.zeros((labels.max() + 1, d))
    np.add.at(sums, labels, u)
    se2 = np.sum(sums**2, axis=0) / n**2
    dof = max(1.0, float(labels.max()))  # G - 1 for G clusters
    t = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof))
    if d >= POOLED_BAND_MIN_D:
        v0 = float(np.median(se2)) / (float(stats.chi2.median(dof)) / dof)
        return np.full(d, t * math.sqrt(v0)), dof
    return t * np.sqrt(se2), dof


def failure_drivers(u_fail: np.ndarray, names: list[str] | None = None,
                    clusters: np.ndarray | None = None) -> pd.DataFrame:  # fmt: skip
    """Rank the inputs by the shift of their mean in ``u`` among failure samples (0 without failure).

    Parameters
    ----------
    u_fail : ``(n, d)`` points ``u`` given failure, e.g. :attr:`ReliabilityResult.failure_u`.
    names : one name per input (default ``u0``, ``u1``, ...).
    clusters : each sample's cluster for the noise band (:func:`noise_band`; subset simulation:
        :attr:`ReliabilityResult.failure_root`; None: independent samples).

    Returns
    -------
    pandas.DataFrame
        One row per input, sorted by ``|shift|`` (largest first), index ``input``: ``shift`` (mean
        of ``u`` given failure; positive: failure comes with large values), ``std`` (its spread
        given failure, 1 unconditionally), ``importance`` (``shift²/Σ shift²``, the share of the
        squared mean shift; for a linear ``g`` the FORM importance factors ``α²``), ``noise``
        (the half-width of the 95 % band of a coordinate that does not matter; ``|shift|``
        within it is no evidence that the input matters), ``se`` (the standard error that band
        is built from) and ``rank`` (1 = strongest).
        Attributes ``attrs["n"]``: the number of samples; ``attrs["dof"]``: the band's degrees
        of freedom.
    """
    u = np.asarray(u_fail, dtype=np.float64)
    if u.ndim != 2 or u.shape[0] < 1:
        raise ValueError(f"u_fail must be an (n, d) array with n >= 1, got shape {u.shape}")
    if clusters is not None and len(clusters) != u.shape[0]:
        raise ValueError(f"clusters must have one label per sample ({u.shape[0]}), got {len(clusters)}")
    shift = u.mean(axis=0)
    total = float(np.sum(shift**2))
    band, dof = noise_band(u, clusters)
    out = pd.DataFrame({"input": _input_names(u.shape[1], names), "shift": shift,
                        "std": u.std(axis=0, ddof=1) if u.shape[0] > 1 else np.full(u.shape[1], math.nan),
                        "importance": shift**2 / total if total > 0 else np.zeros_like(shift),
                        "noise": band, "se": band / float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof))})  # fmt: skip
    out = out.iloc[np.argsort(-np.abs(shift), kind="stable")].reset_index(drop=True)
    out["rank"] = np.arange(1, len(out) + 1)
    out.attrs["n"] = u.shape[0]
    out.attrs["dof"] = dof
    return out.set_index("input")

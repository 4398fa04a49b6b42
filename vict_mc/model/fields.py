"""Per-sleeper random fields of a track: what makes one instance's track its own.

From the nominal :class:`~vict_mc.model.params.Track` and a :class:`TrackFields` description, and
the instance's standard normals (one block per field or selection, :func:`track_blocks`),
:func:`realise_supports` builds the :class:`~vict_mc.model.track.Supports` of one instance:

* sleeper spacing jittered around the nominal (any distribution, optionally correlated along
  the track), never below ``min_spacing_m`` (a distribution that could go below it is refused
  when the study is read, not clipped);
* scatter of any support property per sleeper (Gaussian copula, exponential correlation);
* ballast density per sleeper or per instance, setting the ballast mass and stiffness through
  the ballast pyramid model (:class:`BallastPyramid`);
* damaged fastenings: pad stiffness and damping multiplied by a factor at a number of sleepers
  (or with a probability per sleeper), independently or as a cluster near a position;
* voided (hanging) sleepers: a gap under chosen sleepers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from scipy import stats

from ..numerics.sampling import Distribution, correlated_normals
from .params import PLAUSIBLE, ParameterError, Track, require
from .track import Supports

SLOT_MARGIN = 1.5
"""Sleeper slots per block: enough for SLOT_MARGIN times the rail a grid point's median case
needs, at the smallest spacing allowed (an instance that needs more is invalid)."""

SCATTER_KEYS = tuple(f.name for f in fields(Track) if f.metadata.get("per_sleeper") and f.name != "spacing_m")
"""Support properties that may vary sleeper by sleeper (the spacing moves the sleepers instead)."""


@dataclass(frozen=True)
class SleeperField:
    """A per-sleeper random value: a marginal and an optional correlation length [m]."""

    dist: Distribution
    correlation_m: float | None = None

    def sample(self, z: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Values at positions x [m] from standard normals z (one per position, at least)."""
        return self.values(correlated_normals(z, x, self.correlation_m))

    def values(self, z: np.ndarray) -> np.ndarray:
        """The marginal's values at (already correlated) standard normals z, of any shape:
        element by element, so a batch's rows are each row's :meth:`sample` bit for bit."""
        u = stats.norm.cdf(z)
        return self.dist.ppf(np.clip(u, 1e-12, 1 - 1e-12)).astype(float)


@dataclass(frozen=True)
class BallastPyramid:
    """Ballast mass and stiffness per rail seat from the pyramid model of Zhai, Wang & Lin
    (2004, J. Sound Vib. 270, 673-683): the load spreads from the sleeper's bearing area
    (``support_length_m`` x ``sleeper_width_m`` under one rail) down through the ballast depth
    h at the stress angle α; the vibrating mass is the density times the pyramid's volume,
    the stiffness that of the elastic frustum:

        Mb = ρ [le lb h + (le + lb) h² tanα + (4/3) h³ tan²α]
        Kb = 2 (le - lb) tanα E / ln[le (lb + 2 h tanα) / (lb (le + 2 h tanα))]

    Where neighbouring pyramids overlap (below h0 = (ls - lb) / (2 tanα), ls the sleeper
    spacing) the along-track width stays ls: the volume adds ls [le (h - h0) + tanα (h² - h0²)]
    and the compliance ∫ dz / (ls (le + 2 z tanα)) from h0 to h (derived here the same way).

    Density changes the mass in proportion. The stiffness follows the ballast modulus E;
    denser (better compacted) ballast is stiffer, but we found no sourced law E(ρ), so the
    modulus is E = E_ref (ρ / ρ_ref)^n with n = ``modulus_density_exponent``, default 0 (density
    changes the mass only). Defaults are the geometry of Zhai, Wang & Lin (2004); with them,
    1800 kg/m³ and 0.6 m spacing give 542 kg and 142 MN/m (the paper lists 531 kg and 138 MN/m).
    """

    depth_m: float = 0.45
    """Ballast depth under the sleeper, h [m]."""
    stress_angle_deg: float = 35.0
    """Stress distribution angle α of the pyramid [deg]."""
    support_length_m: float = 0.95
    """Effective supporting length of half a sleeper, le [m]."""
    sleeper_width_m: float = 0.273
    """Width of the sleeper's bottom, lb [m]."""
    modulus_Pa: float = 1.1e8
    """Ballast elastic modulus at the reference density, E_ref [Pa]."""
    reference_density_kg_m3: float = 1800.0
    """The density at which the modulus is ``modulus_Pa``, ρ_ref [kg/m^3]."""
    modulus_density_exponent: float = 0.0
    """n in E = E_ref (ρ / ρ_ref)^n; 0 (the default): density changes the mass only."""

    def __post_init__(self) -> None:
        for name in (
            "depth_m",
            "support_length_m",
            "sleeper_width_m",
            "modulus_Pa",
            "reference_density_kg_m3",
        ):
            v = getattr(self, name)
            require(
                isinstance(v, int | float) and v > 0,
                f"track.ballast.{name}",
                f"expected > 0, got {v!r}",
            )
        require(
            0 < self.stress_angle_deg < 90,
            "track.ballast.stress_angle_deg",
            "expected an angle in (0, 90)",
        )
        require(
            self.support_length_m > self.sleeper_width_m,
            "track.ballast.support_length_m",
            "expected le > lb (support length above the sleeper width)",
        )

    def mass_stiffness(self, density: np.ndarray, spacing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Mb [kg], Kb [N/m]) per sleeper for densities [kg/m³] and local spacings [m]."""
        t = math.tan(math.radians(self.stress_angle_deg))
        le, lb, h = self.support_length_m, self.sleeper_width_m, self.depth_m
        ls = np.asarray(spacing, float)
        h0 = np.clip((ls - lb) / (2 * t), 0.0, None)
        hh = np.minimum(h, h0)
        volume = le * lb * hh + (le + lb) * hh**2 * t + 4 / 3 * hh**3 * t**2
        compliance = np.log(le * (lb + 2 * hh * t) / (lb * (le + 2 * hh * t))) / (2 * t * (le - lb))
        over = h > h0
        volume = volume + np.where(over, ls * (le * (h - h0) + t * (h**2 - h0**2)), 0.0)
        compliance = compliance + np.where(
            over,
            np.log((le + 2 * h * t) / (le + 2 * h0 * t)) / (2 * t * np.maximum(ls, 1e-12)),
            0.0,
        )
        density = np.asarray(density, float)
        modulus = self.modulus_Pa * (density / self.reference_density_kg_m3) ** self.modulus_density_exponent
        return density * volume, modulus / compliance


@dataclass(frozen=True)
class SleeperSelection:
    """Which sleepers a defect affects: ``count`` of them or each with ``probability``;
    ``placement`` "cluster" (consecutive, nearest to ``near_m``) or "independent" (uniformly
    among the sleepers under the run). ``near_m`` is measured like irregularity positions."""

    count: int | None = None
    """How many sleepers are affected (give this or ``probability``)."""
    probability: float | None = None
    """The probability that each sleeper is affected (give this or ``count``)."""
    near_m: float | None = None
    """Where the affected sleepers lie, measured like irregularity positions [m]: a cluster is
    the ``count`` sleepers nearest it; independent ones are drawn within 2 m of it."""
    placement: str | None = None
    """"cluster" (consecutive sleepers nearest ``near_m``) or "independent" (drawn among the
    sleepers under the run); default: a cluster when ``near_m`` and ``count`` are given."""

    def validate(self, key: str) -> None:
        require(
            (self.count is None) != (self.probability is None),
            key,
            "give exactly one of count and probability",
        )
        if self.count is not None:
            require(
                isinstance(self.count, int) and self.count >= 0,
                f"{key}.count",
                "expected an integer >= 0",
            )
        if self.probability is not None:
            require(0 <= self.probability <= 1, f"{key}.probability", "expected 0 <= p <= 1")
        require(
            self.placement in (None, "cluster", "independent"),
            f"{key}.placement",
            f"expected 'cluster' or 'independent', got {self.placement!r}",
        )
        require(
            not (self.resolved_placement == "cluster" and self.near_m is None),
            f"{key}.near_m",
            "a cluster needs near_m",
        )

    @property
    def resolved_placement(self) -> str:
        return self.placement or ("cluster" if self.near_m is not None and self.count is not None else "independent")

    def choose(self, z: np.ndarray, x: np.ndarray, x_ref: float, zone: tuple[float, float]) -> np.ndarray:
        """Boolean mask of the chosen sleepers, from standard normals z (one per sleeper): with a
        probability p, the candidates with Φ(z) < p; with a count n, the n candidates with the
        smallest z (a uniformly random subset, as z are independent). A cluster uses no z."""
        mask = np.zeros(len(x), dtype=bool)
        if self.resolved_placement == "cluster":
            centre = x_ref + self.near_m
            order = np.argsort(np.abs(x - centre), kind="stable")
            mask[order[: self.count]] = True
            return mask
        lo, hi = zone
        if self.near_m is not None:  # independent, near a position: within ±2 m of it
            lo, hi = x_ref + self.near_m - 2.0, x_ref + self.near_m + 2.0
        candidates = np.flatnonzero((x >= lo) & (x <= hi))
        if self.probability is not None:
            mask[candidates[stats.norm.cdf(z[candidates]) < self.probability]] = True
        else:
            n = min(self.count, len(candidates))
            mask[candidates[np.argsort(z[candidates], kind="stable")[:n]]] = True
        return mask


@dataclass(frozen=True)
class DamagedFastenings(SleeperSelection):
    """Pads whose stiffness and damping are multiplied by factors (the paper's Fig. 11)."""

    stiffness_factor: float = 0.05
    """Factor on the affected pads' stiffness Kp."""
    damping_factor: float | None = None
    """Factor on the affected pads' damping Cp; default: the stiffness factor."""


@dataclass(frozen=True)
class VoidedSleepers(SleeperSelection):
    """Hanging sleepers: a gap [m] before the sleeper meets the ballast."""

    gap_m: float = 1e-3
    """How far the sleeper moves down before it meets the ballast [m]."""


@dataclass(frozen=True)
class TrackFields:
    """The random or non-uniform parts of one instance's track (all resolved to numbers except
    the per-sleeper fields, which are sampled here)."""

    spacing: SleeperField | None = None
    """The per-sleeper spacing field of ``track.spacing_m`` (None: uniform spacing)."""
    min_spacing_m: float = field(default=0.3, metadata={"key": "min_spacing_m"})
    """The smallest spacing a spacing field may give [m] (``track.min_spacing_m``)."""
    scatter: dict[str, SleeperField] = field(default_factory=dict)
    """Per-sleeper fields of support properties (:data:`SCATTER_KEYS`) by name."""
    density: float | SleeperField | None = field(
        default=None, metadata={"key": "ballast_density_kg_m3", "per_sleeper": True}
    )
    """Ballast density [kg/m^3] (``track.ballast_density_kg_m3``): Mb and Kb then follow from the
    pyramid model, per instance or per sleeper."""
    ballast: BallastPyramid = field(
        default_factory=BallastPyramid, metadata={"key": "ballast", "table": BallastPyramid}
    )
    """The pyramid's geometry (``[track.ballast]``)."""
    damaged: DamagedFastenings | None = field(
        default=None, metadata={"key": "damaged_fastenings", "table": DamagedFastenings}
    )
    """Damaged fastenings (``[track.damaged_fastenings]``)."""
    voided: VoidedSleepers | None = field(default=None, metadata={"key": "voided_sleepers", "table": VoidedSleepers})
    """Hanging sleepers (``[track.voided_sleepers]``)."""

    @property
    def active(self) -> bool:
        return any((self.spacing, self.scatter, self.density is not None, self.damaged, self.voided))

    def validate(self) -> None:
        self._validate_density()
        if self.spacing is not None:
            low = self.spacing.dist.lower()
            require(
                low >= self.min_spacing_m,
                "track.spacing_m",
                f"the distribution gives spacings below min_spacing_m = {self.min_spacing_m} m "
                f"(its 1e-9 quantile is {low:.4g} m); narrow it or lower min_spacing_m",
            )
        if self.damaged is not None:
            self.damaged.validate("track.damaged_fastenings")
            require(
                self.damaged.stiffness_factor > 0,
                "track.damaged_fastenings.stiffness_factor",
                "expected > 0",
            )
            if self.damaged.damping_factor is not None:
                require(
                    self.damaged.damping_factor >= 0,
                    "track.damaged_fastenings.damping_factor",
                    "expected >= 0",
                )
        if self.voided is not None:
            self.voided.validate("track.voided_sleepers")
            require(self.voided.gap_m > 0, "track.voided_sleepers.gap_m", "expected > 0")

    def _validate_density(self) -> None:
        """A per-instance density must be a plausible number (PLAUSIBLE["track.ballast_density_kg_m3"]);
        a per-sleeper field must have a plausible median (its samples are not checked one by one)."""
        key = "track.ballast_density_kg_m3"
        value = self.density.dist.median if isinstance(self.density, SleeperField) else self.density
        if value is None:
            return
        require(
            isinstance(value, int | float | np.floating) and not isinstance(value, bool) and math.isfinite(value),
            key,
            f"expected a finite number, got {value!r}",
        )
        PLAUSIBLE[key].check(key, float(value))


def sleeper_slots(track: Track, spec: TrackFields, length_min: float) -> int:
    """Standard normals per sleeper block for a rail of ``length_min`` [m] (see SLOT_MARGIN)."""
    s_min = spec.min_spacing_m if spec.spacing is not None else track.spacing_m
    return math.ceil(SLOT_MARGIN * length_min / s_min) + 8


def track_blocks(track: Track, spec: TrackFields, length_min: float) -> tuple[tuple[str, int], ...]:
    """The standard-normal blocks :func:`realise_supports` reads, ``(name, size)`` in order: one
    of :func:`sleeper_slots` for the spacing, each scattered property, a per-sleeper density and
    each non-cluster selection (damaged fastenings, voided sleepers)."""
    m = sleeper_slots(track, spec, length_min)
    names = ["track.spacing_m"] if spec.spacing is not None else []
    names += [f"track.{k}" for k in spec.scatter]
    if isinstance(spec.density, SleeperField):
        names.append("track.ballast_density_kg_m3")
    for key, sel in (("track.damaged_fastenings", spec.damaged), ("track.voided_sleepers", spec.voided)):
        if sel is not None and sel.resolved_placement != "cluster":
            names.append(key)
    return tuple((name, m) for name in names)


def _block(draws: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    z = draws[name]
    if len(z) < n:
        raise ParameterError("track", f"this instance needs {n} sleepers, more than the {len(z)} slots of its "
                             f"random layout ({name}): a rail much longer than its grid point's median")  # fmt: skip
    return z


def _positions(track: Track, spec: TrackFields, draws: dict[str, np.ndarray], length_min: float,
               sampled: dict[str, np.ndarray]):  # fmt: skip
    """Sleeper positions and rail length; the first sleeper half a bay from the rail's start."""
    s0 = track.spacing_m
    if spec.spacing is None:
        n = math.ceil(length_min / s0)
        return (np.arange(n) + 0.5) * s0, n * s0
    z = draws["track.spacing_m"]
    gaps = sampled.get("track.spacing_m")
    if gaps is None:
        gaps = spec.spacing.sample(z, np.arange(len(z)) * s0)  # every slot a bay; trimmed below
    if np.any(gaps < spec.min_spacing_m):  # the study check makes this (1e-9 per bay) unreachable
        raise ParameterError("track.spacing_m", f"a sampled spacing fell below min_spacing_m = {spec.min_spacing_m}")
    x = gaps[0] / 2 + np.concatenate([[0.0], np.cumsum(gaps[1:])])
    ends = x + gaps / 2
    last = int(np.searchsorted(ends, length_min))
    _block(draws, "track.spacing_m", last + 1)  # raises where the slots do not cover the rail
    return x[: last + 1], float(ends[last])


def realise_supports(
    track: Track,
    spec: TrackFields,
    draws: dict[str, np.ndarray] | np.random.Generator,
    length_min: float,
    x_ref: float,
    zone: tuple,
    sampled: dict[str, np.ndarray] | None = None,
) -> tuple[Supports, dict[str, int]]:
    """The supports of one instance, and how many sleepers got each defect. ``draws`` are the
    standard-normal blocks of :func:`track_blocks` by name (or a Generator to draw them from);
    ``x_ref`` is wheelset 1's start on the rail, ``zone`` the rail interval the wheels run
    over (for independent placements). ``sampled`` may hold, by block name, the values of
    uncorrelated fields at every slot already (:func:`presample`, for a whole batch at once)."""
    if isinstance(draws, np.random.Generator):
        draws = {name: draws.standard_normal(size) for name, size in track_blocks(track, spec, length_min)}
    sampled = sampled or {}
    x, length = _positions(track, spec, draws, length_min, sampled)
    nominal = Supports.nominal(track, len(x))  # the Supports is made once, at the end (it checks every array)
    arrays = {}
    counts = {"track.n_damaged": 0, "track.n_voided": 0}
    n = len(x)
    for name, fld in spec.scatter.items():
        arrays[name] = _field(fld, draws, sampled, f"track.{name}", x)
    if spec.density is not None:
        key = "track.ballast_density_kg_m3"
        dens = (_field(spec.density, draws, sampled, key, x) if isinstance(spec.density, SleeperField)
                else np.full(n, spec.density))  # fmt: skip
        local = np.gradient(x) if len(x) > 1 else np.full(1, track.spacing_m)
        arrays["Mb"], arrays["Kb"] = spec.ballast.mass_stiffness(dens, local)
    if spec.damaged is not None:
        hit = spec.damaged.choose(_selection_normals(draws, "track.damaged_fastenings", n), x, x_ref, zone)
        kp = arrays.get("Kp", nominal["Kp"]).copy()
        cp = arrays.get("Cp", nominal["Cp"]).copy()
        f_c = spec.damaged.stiffness_factor if spec.damaged.damping_factor is None else spec.damaged.damping_factor
        kp[hit] *= spec.damaged.stiffness_factor
        cp[hit] *= f_c
        arrays["Kp"], arrays["Cp"], arrays["damaged"] = kp, cp, hit
        counts["track.n_damaged"] = int(hit.sum())
    if spec.voided is not None:
        hit = spec.voided.choose(_selection_normals(draws, "track.voided_sleepers", n), x, x_ref, zone)
        arrays["gap"] = np.where(hit, spec.voided.gap_m, 0.0)
        counts["track.n_voided"] = int(hit.sum())
    return Supports.of_arrays(track, x, length, arrays), counts


def _field(fld: SleeperField, draws: dict[str, np.ndarray], sampled: dict[str, np.ndarray], key: str,
           x: np.ndarray) -> np.ndarray:  # fmt: skip
    """A field's values at the sleepers x: presampled for the batch, or sampled here."""
    z = _block(draws, key, len(x))
    return sampled[key][: len(x)] if key in sampled else fld.sample(z, x)


def presample(spec: TrackFields, draws: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The values of the uncorrelated spacing, scattered fields and per-sleeper density at every slot,
    for a batch: ``draws`` are the blocks by name with one row per instance; row k of each
    value array is what :func:`realise_supports` samples for instance k (the marginal's map
    is element by element). Correlated fields, whose normals depend on the sleepers'
    positions, are left to each instance."""
    fields_ = {f"track.{name}": fld for name, fld in spec.scatter.items()}
    if spec.spacing is not None:
        fields_["track.spacing_m"] = spec.spacing
    if isinstance(spec.density, SleeperField):
        fields_["track.ballast_density_kg_m3"] = spec.density
    return {key: fld.values(draws[key]) for key, fld in fields_.items() if not fld.correlation_m and key in draws}


def _selection_normals(draws: dict[str, np.ndarray], key: str, n: int) -> np.ndarray:
    return _block(draws, key, n) if key in draws else np.zeros(n)  # a cluster draws none


SUMMARY_PROPERTY = {
    "track.spacing_mean_m": "spacing_m", "track.spacing_std_m": "spacing_m", "track.Kp_mean_N_m": "Kp",
    "track.Kb_mean_N_m": "Kb", "track.Mb_mean_kg": "Mb", "track.sleepers": None,
}  # fmt: skip
"""The per-sleeper property each summary of :func:`summarise` describes (None: the model's size)."""

PYRAMID_PROPERTIES = ("Mb", "Kb")
"""The properties the ballast pyramid sets from ``ballast_density_kg_m3`` and the spacing."""


def summarise(sup: Supports) -> dict[str, float | int]:
    """Per-instance summaries of the per-sleeper inputs (columns of instances.parquet)."""
    gaps = np.diff(sup.x)
    return {
        "track.sleepers": sup.n,
        "track.spacing_mean_m": float(gaps.mean()),
        "track.spacing_std_m": float(gaps.std()),
        "track.Kp_mean_N_m": float(sup.Kp.mean()),
        "track.Kb_mean_N_m": float(sup.Kb.mean()),
        "track.Mb_mean_kg": float(sup.Mb.mean()),
    }

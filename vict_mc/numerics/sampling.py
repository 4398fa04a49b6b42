"""Random inputs: distributions from study tables, sampling designs, per-instance streams,
and the standard-normal space every random input is a function of.

A study value written as a table ``{ dist = "normal", mean = 0.545, std = 0.02 }`` is a
:class:`Distribution`. Every random number of an instance is a deterministic function of one
vector u ~ N(0, I_d), laid out in named blocks (:class:`ULayout`, fixed for a grid point):

* one coordinate per scalar random input, x = F⁻¹(Φ(u)) (``choice``: the value whose
  cumulative probability first exceeds Φ(u));
* per-sleeper fields, damaged/voided selections and random profiles: one block each (see
  :func:`vict_mc.model.fields.track_blocks` and :meth:`vict_mc.model.spectra.RandomProfile.n_normals`).

The design's coordinates are Φ⁻¹ of a design in [0, 1)^d (``latin-hypercube``, scrambled
``sobol``, ``saltelli``) or, for ``monte-carlo``, the instance's own standard normals; the
other blocks are the instance's own normals (:func:`instance_rng`). So no number depends on
the chunk size, thread count, worker count or run order, and a reliability method can move an
instance anywhere in u.
"""

from __future__ import annotations

import difflib
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import special, stats
from scipy.stats import qmc

from ..errors import ParameterError

DESIGNS = ("monte-carlo", "latin-hypercube", "sobol", "saltelli")

# stream ids: separate random inputs never share numbers (1 and 2 were the track's and the
# profiles' streams before all of them became blocks of one standard-normal vector)
STREAM_DESIGN, STREAM_NOISE = 0, 3
U_CLIP = 2.0**-53
"""Design points are clipped to [U_CLIP, 1 - U_CLIP] before Φ⁻¹ (a point at 0 would be -inf)."""

_PARAMS = {
    "uniform": ({"low", "high"}, set()),
    "normal": ({"mean", "std"}, set()),
    "truncnorm": ({"mean", "std", "low", "high"}, set()),
    "lognormal": (set(), {"mean", "cov", "mu", "sigma"}),
    "choice": ({"values"}, {"p"}),
    "integers": ({"low", "high"}, set()),
}
FIELD_KEYS = {"per", "correlation_m"}
"""Keys of a distribution table that describe a per-sleeper field, not the marginal."""
SCOPE_KEY = "scope"
"""Key of a distribution table that says whether its input belongs to the site or to the pass."""
SCOPES = ("site", "pass")
"""``site``: fixed over a site's life, met alike by every pass over it (a joint's dip, its pads);
``pass``: drawn anew at every pass (a vehicle's speed). See :mod:`vict_mc.numerics.risk`."""


def instance_rng(seed: int, stream: int, instance: int, *sub: int) -> np.random.Generator:
    """The generator of one instance and stream: PCG64(SeedSequence(seed, (stream, i, ...)))."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(stream, instance, *sub))))


def is_distribution(value: Any) -> bool:
    return isinstance(value, dict) and "dist" in value


@dataclass(frozen=True)
class Distribution:
    """A marginal distribution, sampled by its inverse CDF (``ppf``)."""

    kind: str
    params: dict = field(default_factory=dict)

    @classmethod
    def from_table(cls, table: dict, key: str) -> Distribution:
        """Validate a study table; errors name ``key`` (``vehicle.speed_kmh.std``)."""
        kind = table.get("dist")
        if not isinstance(kind, str) or kind not in _PARAMS:
            close = difflib.get_close_matches(str(kind), list(_PARAMS), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ParameterError(f"{key}.dist", f"unknown distribution {kind!r}{hint}; known: {sorted(_PARAMS)}")
        need, optional = _PARAMS[kind]
        scope = table.get(SCOPE_KEY, SCOPES[0])
        if scope not in SCOPES:
            raise ParameterError(f"{key}.{SCOPE_KEY}", f"expected one of {list(SCOPES)}, got {scope!r}")
        params = {k: v for k, v in table.items() if k not in ("dist", SCOPE_KEY, *FIELD_KEYS)}
        for k in params:
            if k not in need | optional:
                raise ParameterError(f"{key}.{k}", f"not a parameter of {kind!r} (expects {sorted(need | optional)})")
        for k in need:
            if k not in params:
                raise ParameterError(f"{key}.{k}", f"{kind!r} needs {sorted(need)}")
        dist = cls(kind, params)
        dist._validate(key)
        return dist

    def _validate(self, key: str) -> None:
        p = self.params
        for k, v in p.items():
            if k in ("values", "p"):
                continue
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)):
                raise ParameterError(f"{key}.{k}", f"expected a finite number, got {v!r}")
        if self.kind in ("uniform", "integers", "truncnorm") and not p["low"] < p["high"] + (self.kind == "integers"):
            raise ParameterError(f"{key}.high", f"expected high > low, got low={p['low']}, high={p['high']}")
        if self.kind == "integers" and not all(float(p[k]).is_integer() for k in ("low", "high")):
            raise ParameterError(f"{key}.low", "integers needs integer low and high (both included)")
        for k in ("std", "sigma", "cov"):
            if k in p and p[k] <= 0:
                raise ParameterError(f"{key}.{k}", f"expected > 0, got {p[k]}")
        if self.kind == "lognormal":
            if set(p) not in ({"mean", "cov"}, {"mu", "sigma"}):
                raise ParameterError(f"{key}.dist", "lognormal takes either mean and cov or mu and sigma")
            if "mean" in p and p["mean"] <= 0:
                raise ParameterError(f"{key}.mean", f"expected > 0, got {p['mean']}")
        if self.kind == "choice":
            values = p["values"]
            if not isinstance(values, list) or not values:
                raise ParameterError(f"{key}.values", "expected a non-empty list")
            prob = p.get("p")
            if prob is not None:
                arr = np.asarray(prob, float)
                if arr.shape != (len(values),) or np.any(arr < 0) or not math.isclose(arr.sum(), 1.0, rel_tol=1e-9):
                    raise ParameterError(f"{key}.p", "expected one probability >= 0 per value, summing to 1")

    @functools.cached_property
    def _frozen(self):
        """The SciPy distribution (frozen once: freezing builds its docstring, ~0.7 ms)."""
        p = self.params
        if self.kind == "uniform":
            return stats.uniform(loc=p["low"], scale=p["high"] - p["low"])
        if self.kind == "normal":
            return stats.norm(loc=p["mean"], scale=p["std"])
        if self.kind == "truncnorm":
            a, b = (p["low"] - p["mean"]) / p["std"], (p["high"] - p["mean"]) / p["std"]
            return stats.truncnorm(a, b, loc=p["mean"], scale=p["std"])
        if self.kind == "lognormal":
            if "mean" in p:  # by mean and coefficient of variation
                sigma = math.sqrt(math.log1p(p["cov"] ** 2))
                mu = math.log(p["mean"]) - sigma**2 / 2
            else:
                mu, sigma = p["mu"], p["sigma"]
            return stats.lognorm(s=sigma, scale=math.exp(mu))
        if self.kind == "integers":
            return stats.randint(int(p["low"]), int(p["high"]) + 1)
        raise AssertionError(self.kind)

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Values at probabilities u in [0, 1)."""
        u = np.asarray(u, float)
        if self.kind == "choice":
            values = self.params["values"]
            prob = np.asarray(self.params.get("p") or [1.0 / len(values)] * len(values))
            idx = np.minimum(np.searchsorted(np.cumsum(prob), u, side="right"), len(values) - 1)
            return np.asarray(values, dtype=object)[idx]
        out = self._frozen.ppf(u)
        return out.astype(int) if self.kind == "integers" else out

    def at_normal(self, z: np.ndarray) -> np.ndarray:
        """Values at standard normals z: F⁻¹(Φ(z)), the map from u-space."""
        return self.ppf(special.ndtr(np.asarray(z, float)))

    @functools.cached_property
    def median(self):
        """The value at probability 1/2 (kept: a study asks it of every instance)."""
        value = self.ppf(np.array([0.5]))[0]
        return value.item() if isinstance(value, np.generic) else value

    def lower(self, prob: float = 1e-9) -> float:
        """The value below which the distribution puts probability ``prob`` (kept, as ``median``)."""
        if self.kind == "choice":
            return float(min(self.params["values"]))
        memo = self.__dict__.setdefault("_lower", {})  # (frozen: the instance dict, as cached_property)
        if prob not in memo:
            memo[prob] = float(self._frozen.ppf(prob))
        return memo[prob]


def design_unit(kind: str, n: int, d: int, seed: int) -> np.ndarray:
    """An (n, d) design in [0, 1)^d. ``monte-carlo`` rows come from each instance's own stream
    (row i is the same whatever n is); the others are built whole, once, from the seed."""
    if d == 0:
        return np.zeros((n, 0))
    if kind == "monte-carlo":
        return np.stack([instance_rng(seed, STREAM_DESIGN, i).random(d) for i in range(n)])
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(STREAM_DESIGN,))))
    if kind == "latin-hypercube":
        return qmc.LatinHypercube(d, seed=rng).random(n)
    if kind == "sobol":
        # n need not be a power of two; balance properties hold best when it is
        return qmc.Sobol(d, scramble=True, seed=rng).random(n)
    if kind == "saltelli":  # rows: A, B, then AB_i (A with column i from B); n = N (d + 2)
        from .stats import saltelli_design

        return saltelli_design(d, n // (d + 2), seed=int(rng.integers(2**31)))
    raise ParameterError("study.design", f"unknown design {kind!r}; expected one of {list(DESIGNS)}")


@dataclass(frozen=True)
class ULayout:
    """The named blocks of an instance's standard-normal vector u, in order: ``(name, size)``.

    Names are dotted study paths: a scalar random input's own (size 1), ``track.<field>`` for
    a per-sleeper field or selection, ``irregularity.<j>`` for a random profile. ``scopes``:
    each block's scope (:data:`SCOPES`; empty: every block a site's)."""

    blocks: tuple[tuple[str, int], ...]
    scopes: tuple[str, ...] = ()

    def scope(self, name: str) -> str:
        """The scope of block ``name``."""
        names = [n for n, _ in self.blocks]
        return self.scopes[names.index(name)] if self.scopes else SCOPES[0]

    def coordinates(self, scope: str) -> np.ndarray:
        """The indices into u of the coordinates of the blocks of ``scope``."""
        scopes = self.scopes or (SCOPES[0],) * len(self.blocks)
        pairs = zip(self.slices().values(), scopes, strict=True)
        parts = [np.arange(s.start, s.stop) for s, sc in pairs if sc == scope]
        return np.concatenate(parts) if parts else np.empty(0, np.int64)

    def names(self) -> list[str]:
        """A name per coordinate: the block's (``track.Kp[3]`` for a block's fourth)."""
        out = []
        for name, size in self.blocks:
            out += [name] if size == 1 else [f"{name}[{j}]" for j in range(size)]
        return out

    @property
    def d(self) -> int:
        """The dimension of u."""
        return sum(size for _, size in self.blocks)

    def slices(self) -> dict[str, slice]:
        """Each block's slice of u."""
        out, start = {}, 0
        for name, size in self.blocks:
            out[name] = slice(start, start + size)
            start += size
        return out

    def split(self, u: np.ndarray) -> dict[str, np.ndarray]:
        """u's blocks by name (views)."""
        if u.shape != (self.d,):
            raise ValueError(f"u: expected shape ({self.d},), got {u.shape}")
        return {name: u[s] for name, s in self.slices().items()}

    def split_rows(self, u: np.ndarray) -> dict[str, np.ndarray]:
        """The blocks by name of each row of ``u`` (shape (n, d)): (n, size) views."""
        if u.ndim != 2 or u.shape[1] != self.d:
            raise ValueError(f"u: expected shape (n, {self.d}), got {u.shape}")
        return {name: u[:, s] for name, s in self.slices().items()}


def design_normals(kind: str, n: int, d: int, seed: int) -> np.ndarray:
    """The design's coordinates in u-space, (n, d): ``monte-carlo`` rows are each instance's
    own normals (row i is the same whatever n is); the others Φ⁻¹ of :func:`design_unit`."""
    if kind == "monte-carlo":
        if d == 0:
            return np.zeros((n, 0))
        return np.stack([instance_rng(seed, STREAM_DESIGN, i).standard_normal(d) for i in range(n)])
    return special.ndtri(np.clip(design_unit(kind, n, d, seed), U_CLIP, 1 - U_CLIP))


def noise_normals(seed: int, row: int, size: int) -> np.ndarray:
    """The standard normals of an instance's blocks other than the design's (keyed on ``row``,
    see :meth:`vict_mc.design.study.Study.noise_row`)."""
    return instance_rng(seed, STREAM_NOISE, row).standard_normal(size)


def correlated_normals(z: np.ndarray, x: np.ndarray, correlation_m: float | None) -> np.ndarray:
    """The standard normals ``z`` (one per position x) correlated as exp(-|Δx| / correlation_m)
    (AR(1)); unchanged without a correlation length."""
    z = np.asarray(z, float)[: len(x)]
    if not correlation_m:
        return z
    rho = np.exp(-np.diff(x) / correlation_m)
    out = np.empty_like(z)
    out[0] = z[0]
    for i in range(1, len(z)):
        out[i] = rho[i - 1] * out[i - 1] + math.sqrt(1 - rho[i - 1] ** 2) * z[i]
    return out

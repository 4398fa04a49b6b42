"""Discrete supports of the rail and the modal description of the rail beam.

A :class:`Supports` holds one value per sleeper for every support property, so random sleeper
spacing, damaged fastenings and weak ballast are just different arrays. The rail is a simply
supported Euler-Bernoulli beam of length ``l`` described by K mass-normalised sine modes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import ParameterError, Track, require

SUPPORT_FIELDS = ("Kp", "Cp", "Ms", "Kb", "Cb", "Mb", "Kf", "Cf", "gap")


@dataclass(frozen=True, eq=False)
class Supports:
    """Per-sleeper properties of one track (arrays of length N, sleepers ordered along x).

    Attributes are the paper's symbols per rail seat: Kp, Cp pad [N/m, N s/m]; Ms sleeper mass
    [kg]; Kb, Cb ballast; Mb ballast mass [kg]; Kf, Cf subgrade; gap a void under the sleeper
    [m]. ``x`` are the sleeper
    positions along the rail [m], ``length`` the rail length l [m]; Kw, Cw the ballast shear
    coupling between neighbours [N/m, N s/m] (the missing neighbour at each end is fixed).
    """

    x: np.ndarray
    Kp: np.ndarray
    Cp: np.ndarray
    Ms: np.ndarray
    Kb: np.ndarray
    Cb: np.ndarray
    Mb: np.ndarray
    Kf: np.ndarray
    Cf: np.ndarray
    gap: np.ndarray
    """Void under each sleeper [m]: 0 for a supported sleeper; > 0 for a hanging one, whose
    ballast spring and damper act only once the sleeper has moved down by the gap."""
    Kw: float
    Cw: float
    length: float
    damaged: np.ndarray | None = None
    """Which sleepers' fastenings a ``[track.damaged_fastenings]`` selection damaged (bool, (N,));
    a label for the results (their Kp, Cp already say what it did), all False if None."""

    def __post_init__(self) -> None:
        n = len(self.x)
        require(n >= 2, "track.supports", "expected at least 2 sleepers")
        damaged = np.zeros(n, bool) if self.damaged is None else np.asarray(self.damaged, bool)
        require(damaged.shape == (n,), "track.damaged", f"expected {n} flags, got shape {damaged.shape}")
        object.__setattr__(self, "damaged", damaged)
        for name in ("x", *SUPPORT_FIELDS):
            a = np.asarray(getattr(self, name), dtype=float)
            object.__setattr__(self, name, a)
            require(a.shape == (n,), f"track.{name}", f"expected {n} values, got shape {a.shape}")
            require(bool(np.all(np.isfinite(a))), f"track.{name}", "non-finite value")
        for name in ("Kp", "Ms", "Kb", "Mb", "Kf"):
            bad = np.flatnonzero(getattr(self, name) <= 0)
            if bad.size:
                raise ParameterError(f"track.{name}", f"expected > 0 at every sleeper, not at {bad[:5].tolist()}")
        for name in ("Cp", "Cb", "Cf", "gap"):
            require(bool(np.all(getattr(self, name) >= 0)), f"track.{name}", "expected >= 0")
        require(bool(np.all(np.diff(self.x) > 0)), "track.x", "sleepers must be strictly ordered")
        require(
            self.x[0] > 0 and self.x[-1] < self.length,
            "track.x",
            f"sleepers must lie inside the rail (0, {self.length})",
        )

    @property
    def n(self) -> int:
        return len(self.x)

    @classmethod
    def uniform(cls, track: Track, length_min: float) -> Supports:
        """Sleepers at spacing ``track.spacing_m``, half a bay from each end, l >= length_min."""
        n = math.ceil(length_min / track.spacing_m)
        x = (np.arange(n) + 0.5) * track.spacing_m
        return cls.from_positions(track, x, n * track.spacing_m)

    @classmethod
    def from_positions(cls, track: Track, x: np.ndarray, length: float) -> Supports:
        """Nominal properties of ``track`` at given sleeper positions."""
        return cls.of_arrays(track, x, length, {})

    @classmethod
    def of_arrays(cls, track: Track, x: np.ndarray, length: float, arrays: dict[str, np.ndarray]) -> Supports:
        """The supports at positions x with some properties per sleeper (``arrays``, by field
        name, and ``damaged``), the others ``track``'s nominal ones (:meth:`nominal`)."""
        values = cls.nominal(track, len(x)) | arrays
        return cls(x=np.asarray(x, float), Kw=track.Kw, Cw=track.Cw, length=length, **values)

    @staticmethod
    def nominal(track: Track, n: int) -> dict[str, np.ndarray]:
        """``track``'s nominal per-sleeper properties at n sleepers (no gaps)."""
        ones = np.ones(n)
        values = {name: getattr(track, name) * ones for name in SUPPORT_FIELDS if name != "gap"}
        values["gap"] = np.zeros(n)
        return values

    def replace(self, **arrays) -> Supports:
        """A copy with some arrays replaced."""
        values = {name: getattr(self, name) for name in ("x", *SUPPORT_FIELDS, "Kw", "Cw", "length", "damaged")}
        return Supports(**(values | arrays))


def mode_shapes(x: np.ndarray, K: int, m: float, length: float) -> np.ndarray:
    """Y[i, k] = sqrt(2/(m l)) sin((k+1) π x_i / l): mass-normalised modes at positions x."""
    k = np.arange(1, K + 1)
    return math.sqrt(2.0 / (m * length)) * np.sin(np.outer(np.asarray(x, float), k) * math.pi / length)


def modal_stiffness(K: int, EI: float, m: float, length: float) -> np.ndarray:
    """ω_k² = (EI/m)(kπ/l)^4 for k = 1..K [1/s²]."""
    k = np.arange(1, K + 1)
    return EI / m * (k * math.pi / length) ** 4


def pinned_pinned_frequency(EI: float, m: float, spacing: float) -> float:
    """Pinned-pinned frequency of a rail over supports of spacing L: (π/(2L²)) sqrt(EI/m) [Hz]."""
    return math.pi / (2 * spacing**2) * math.sqrt(EI / m)


def beam_on_elastic_foundation(track: Track, P: float) -> tuple[float, float]:
    """Static deflection w0 = Pβ/(2k) [m] and track stiffness 2k/β [N/m] of the smeared track.

    Supports in series per sleeper, k = Ks/spacing, β = (k/(4EI))^(1/4) (docs/validation.md, *Analytic checks*).
    """
    Ks = 1.0 / (1.0 / track.Kp + 1.0 / track.Kb + 1.0 / track.Kf)
    k = Ks / track.spacing_m
    beta = (k / (4 * track.EI)) ** 0.25
    return P * beta / (2 * k), 2 * k / beta

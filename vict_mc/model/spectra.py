"""Random vertical track irregularity z0 from a PSD, one instance per ``numpy.random.Generator``.

Convention (one for the whole module)
-------------------------------------
Every spectrum here is a ONE-SIDED PSD G(Ω) of the vertical profile in m²/(rad/m), with Ω the
angular spatial frequency [rad/m] (wavelength λ = 2π/Ω) and

    var z0 = ∫ G(Ω) dΩ   over the sampled band 2π/λ_max .. 2π/λ_min.

Sources give their S in cm² or mm², per rad/m or per (1/m); each class below converts
explicitly. Where a source is two-sided (S defined on -∞..∞) the one-sided G is 2 S; none of the
sources as retrieved states its sidedness, so each is *taken* as one-sided (G = S after the unit
conversion). Should one turn out to be two-sided, its std here is too small by √2.

Provenance (read before using the numbers)
------------------------------------------
The stored copies searched for this module (documentation, web pages, public code) held the
abstracts and reference lists of the primary sources but not their parameter tables, except for
the Chinese trunk-line coefficients. Each constant below says where it comes from; the FRA and
German tables are flagged UNVERIFIED: they are the values quoted throughout the (mainly Chinese)
vehicle-track dynamics literature that builds on these spectra, written down from recollection
of that literature: no retrieved document showed them. Check them against a primary copy before relying on them.

Sampling (spectral representation, docs/model.md, *Irregularities*)
-----------------------------------------------
z(s) = scale · Σ_n sqrt(2 G(Ω_n) ΔΩ_n) cos(Ω_n s + φ_n), φ_n ~ U[0, 2π). The band is cut into
``n_waves`` bins of equal width in log Ω (bin edges ``geomspace``; default 200 bins per decade of
λ_max/λ_min, i.e. neighbouring bins 1.2 % apart, so the spectrum's shape is followed over any band
at a cost that grows with log(λ_max/λ_min), not with the ratio itself). Ω_n is drawn uniformly inside its
bin (jitter): this breaks the periodicity of a regular grid, and since E[G(Ω_n)] ΔΩ_n = ∫_bin G,
the ensemble variance Σ G(Ω_n) ΔΩ_n equals ∫ G over the band *in expectation for any n_waves* (no
midpoint-rule bias from the steep Ω⁻⁴ tail).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from scipy import integrate, special

from .irregularity import PLAUSIBLE, Irregularity, Profile, StudyDefaults
from .params import ParameterError, preset_values, require

_KEY = "irregularity.random_profile"
WAVES_PER_DECADE = 200
"""Default frequency bins per decade of the band (log-spaced)."""
GRID_PER_SHORTEST_WAVE = 40
"""Default grid points per shortest wavelength in :meth:`RandomProfile.realise`."""
D1_BAND_M = (3.0, 25.0)
"""The D1 wavelength band of longitudinal level [m], 3-25 m, in which engineers state a track's
quality as the standard deviation of its vertical profile (the band EN 13848-1 names D1, as the
track-geometry literature quotes it; the standard's own text was not retrievable). Taken here as
3 m < λ <= 25 m."""


class Spectrum(Protocol):
    source: str

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        """One-sided G(Ω) [m²/(rad/m)] at Ω [rad/m] (> 0)."""
        ...


# --------------------------------------------------------------------------------------------
# US FRA track classes 1-6, vertical profile.
#   S(Ω) = k A_v Ω_c² / (Ω² (Ω² + Ω_c²))   [cm²/(rad/m)], A_v [cm²·rad/m], Ω, Ω_c [rad/m]
# Primary: A. Hamid, K. Rasmussen, M. Baluja, T.-L. Yang, "Analytical Descriptions of Track
#   Geometry Variations", Federal Railroad Administration technical report (FRA eLib L16793;
#   only its abstract was retrievable: PSDs "with a normalized frequency characteristic and a
#   roughness amplitude ... as a function of current FRA track classes").
# Secondary (form with k and cm² units; the table): the Chinese vehicle-track dynamics
#   literature, e.g. W. Zhai, "Vehicle-Track Coupled Dynamics" (the book of the VICT model's
#   authors). UNVERIFIED table: no retrieved copy showed it. One partial cross-check was found: a
#   public code ("calculate_rail_irregularity", after Zhang et al. 2001 / Podworna 2015, seen
#   through the code search) defaults to A_v = 2.095e-5 m²·rad/m = 0.2095 cm²·rad/m (class 5
#   below) with Ω_c = 0.8242 rad/m (this table: 0.8245; the two digits disagree in the wild);
#   a variant of it defaults to A_v = 3.365e-6 m²·rad/m, near class 6 below (0.0339 cm²·rad/m
#   = 3.39e-6 m²·rad/m), so the last digits of class 6 are uncertain too (a code search found no better copy).
#   k = 0.25 as in that secondary form; its origin is not explained in anything retrieved.
#   Sidedness: not stated; taken as one-sided.
# --------------------------------------------------------------------------------------------
FRA_A_V_CM2 = {1: 1.2107, 2: 1.0181, 3: 0.6816, 4: 0.5376, 5: 0.2095, 6: 0.0339}
"""A_v [cm²·rad/m] of FRA classes 1-6 (vertical profile; UNVERIFIED, see above)."""
FRA_OMEGA_C = 0.8245
"""Ω_c [rad/m], the same for all classes (UNVERIFIED)."""
FRA_K = 0.25


@dataclass(frozen=True)
class FRAProfileSpectrum:
    track_class: int
    A_v: float
    """Roughness [cm²·rad/m]."""
    omega_c: float = FRA_OMEGA_C
    k: float = FRA_K
    source: str = "FRA (Hamid et al.), table via secondary literature, UNVERIFIED"

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        w2 = np.asarray(omega, float) ** 2
        s_cm2 = self.k * self.A_v * self.omega_c**2 / (w2 * (w2 + self.omega_c**2))
        return 1e-4 * s_cm2  # cm² -> m²; per rad/m already


# --------------------------------------------------------------------------------------------
# German high-speed track spectra, "low interference" and "high interference", vertical profile.
#   S(Ω) = A_v Ω_c² / ((Ω² + Ω_r²)(Ω² + Ω_c²))   [m²/(rad/m)], A_v [m·rad], Ω, Ω_c, Ω_r [rad/m]
# Source as quoted in the Chinese high-speed literature, e.g. X. Lei, "High Speed Railway Track
#   Dynamics", Springer 2017, ch. 5 "Track Irregularity Power Spectrum and Numerical Simulation",
#   whose reference list (the only part retrieved) gives as the German-spectrum source
#   "Southwest Jiaotong University (1993) Deutsche Bundesbahn IC-Express Assignment for technical
#   design, Ministry of Railways". UNVERIFIED table. Sidedness: not stated; taken as one-sided.
# Cross-check (a code search): the same A_v (4.032e-7 low, 1.08e-6 high),
#   Ω_c = 0.8246 and Ω_r = 0.0206 in the same formula appear in several independent public
#   codes, one quoting a Computers & Structures paper of 2012 (doi:10.1016/j.compstruc.2012.09.001)
#   for them. Still secondary: no primary table was retrieved.
# --------------------------------------------------------------------------------------------
GERMAN = {
    "low": {"A_v": 4.032e-7, "omega_c": 0.8246, "omega_r": 0.0206},
    "high": {"A_v": 1.080e-6, "omega_c": 0.8246, "omega_r": 0.0206},
}
"""A_v [m·rad], Ω_c, Ω_r [rad/m] (vertical profile; UNVERIFIED, see above)."""


@dataclass(frozen=True)
class GermanProfileSpectrum:
    level: str
    A_v: float
    """[m·rad]."""
    omega_c: float
    omega_r: float
    source: str = "German low/high interference, via Lei 2017 et al., UNVERIFIED"

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        w2 = np.asarray(omega, float) ** 2
        return self.A_v * self.omega_c**2 / ((w2 + self.omega_r**2) * (w2 + self.omega_c**2))


# --------------------------------------------------------------------------------------------
# Chinese trunk-line spectrum (China Academy of Railway Sciences), vertical profile, left rail,
# 60 kg/m continuous welded rail.
#   S(f) = A (f² + B f + C) / (f⁴ + D f³ + E f² + F f + G)   [mm²/(1/m)], f [1/m] = Ω / 2π
#   G(Ω) = S(Ω/2π) · 1e-6 / (2π)   (S(f) df = G(Ω) dΩ, dΩ = 2π df; mm² -> m²)
# Coefficients: Table 1, row 左高低 (left vertical profile), of "Method of equivalency transform for
#   power spectrum density of track irregularity on central line from on left/right rail",
#   Journal of Traffic and Transportation Engineering (交通运输工程学报) 2002, no. 3
#   (transport.chd.edu.cn/article/id/200203006) - a secondary source; the primary is the CARS
#   report by Luo L., Wei S. (1999), "Study on our country's trunk track irregularity power
#   spectrum" (as cited by Lei 2017). The right-rail row is not used: its G < 0 makes the
#   denominator negative as f -> 0.
# Units mm²/(1/m) and f in 1/m are as the secondary literature gives them (not in the retrieved
#   excerpt); a magnitude check supports them: at λ = 10 m this G is 1.55 mm²/(rad/m), close to
#   FRA class 6 (1.36), whereas cm² would put it 3x above FRA class 1. Sidedness: not stated;
#   taken as one-sided.
# --------------------------------------------------------------------------------------------
CHINA_TRUNK_COEFFS = (0.1270, -2.1531, 1.5503, 4.9835, 1.3891, -0.0327, 0.0018)
"""A..G of the CARS trunk-line vertical-profile fit (left rail)."""


@dataclass(frozen=True)
class ChinaTrunkSpectrum:
    coeffs: tuple[float, ...] = CHINA_TRUNK_COEFFS
    source: str = "CARS trunk line (Luo & Wei 1999), coefficients via JTTE 2002 Table 1"

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        A, B, C, D, E, F, G = self.coeffs
        f = np.asarray(omega, float) / (2 * math.pi)
        s_mm2 = A * (f**2 + B * f + C) / (f**4 + D * f**3 + E * f**2 + F * f + G)
        return s_mm2 * 1e-6 / (2 * math.pi)


SPECTRA: dict[str, Spectrum] = {
    **{f"fra-{c}": FRAProfileSpectrum(c, a) for c, a in FRA_A_V_CM2.items()},
    **{f"german-{lv}": GermanProfileSpectrum(lv, **p) for lv, p in GERMAN.items()},
    "china-trunk": ChinaTrunkSpectrum(),
}
"""Known spectra by name. No short-wave rail-roughness spectrum: none with a sourced table was
found."""


# --------------------------------------------------------------------------------------------
# EN 13848-6 track quality classes of the D1 standard deviation (vict_mc/presets/track_quality.toml,
# which holds the limits with their sources and the rules for the open ends and missing limits).
# --------------------------------------------------------------------------------------------
QUALITY_CLASSES = ("A", "B", "C", "D", "E")
"""EN 13848-6's track quality classes, best to worst."""
QUALITY_TABLE = "EN13848-6"
"""The table of vict_mc/presets/track_quality.toml the classes come from."""


def quality_class_limits(speed_kmh: float) -> dict[str, tuple[float, float]]:
    """Each class's D1 SD interval (lower, upper] [mm] at line speed ``speed_kmh`` [km/h].

    The limits of the speed band holding ``speed_kmh`` (bands up to and including their
    ``up_to_kmh``); class A from ``a_floor`` x A/B, class E up to ``e_ceiling`` x D/E; a band
    without a B/C limit gets it at the mean, over the bands that have one, of its fraction of
    the way from A/B to C/D (the preset file states these rules and its sources).
    """
    key = f"{_KEY}.quality_speed_kmh"
    v = _number(speed_kmh, key)
    table = preset_values("track_quality", QUALITY_TABLE)
    bands = sorted(table["band"], key=lambda b: b["up_to_kmh"])
    require(v > 0, key, f"expected a speed > 0 km/h, got {v:g}")
    top = bands[-1]["up_to_kmh"]
    require(v <= top, key, f"no class limits above {top:g} km/h (the sources' bands end there), got {v:g}")
    band = next(b for b in bands if v <= b["up_to_kmh"])
    given = [(b["BC"] - b["AB"]) / (b["CD"] - b["AB"]) for b in bands if "BC" in b]
    bc = band.get("BC", band["AB"] + float(np.mean(given)) * (band["CD"] - band["AB"]))
    edges = (table["a_floor"] * band["AB"], band["AB"], bc, band["CD"], band["DE"], table["e_ceiling"] * band["DE"])
    return {c: (edges[k], edges[k + 1]) for k, c in enumerate(QUALITY_CLASSES)}


def quality_class_sd(quality_class: object, speed_kmh: float, fraction: float) -> float:
    """The D1 SD [mm] of a track of ``quality_class`` at line speed ``speed_kmh`` [km/h], at
    ``fraction`` (0 < fraction <= 1) of the way through its interval: lower + fraction x (upper -
    lower), so that the class's upper limit is in it and its lower limit is not."""
    key = f"{_KEY}.quality_class"
    if quality_class not in QUALITY_CLASSES:
        close = difflib.get_close_matches(str(quality_class).upper(), QUALITY_CLASSES, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        require(False, key, f"expected one of {', '.join(QUALITY_CLASSES)}, got {quality_class!r}{hint}")
    q = _number(fraction, f"{_KEY}.quality_fraction")
    require(0 < q <= 1, f"{_KEY}.quality_fraction", f"expected 0 < fraction <= 1, got {q:g}")
    lo, hi = quality_class_limits(speed_kmh)[quality_class]  # type: ignore[index]
    return lo + q * (hi - lo)


# --------------------------------------------------------------------------------------------
# Validation shared by the functions and RandomProfile.
# --------------------------------------------------------------------------------------------
def _number(value: object, key: str) -> float:
    require(
        isinstance(value, int | float | np.floating | np.integer)
        and not isinstance(value, bool)
        and math.isfinite(float(value)),
        key,
        f"expected a finite number, got {value!r}",
    )
    return float(value)  # type: ignore[arg-type]


def _spectrum(name: object) -> Spectrum:
    require(
        isinstance(name, str) and name in SPECTRA,
        f"{_KEY}.spectrum",
        f"unknown spectrum {name!r}; known: {', '.join(SPECTRA)}",
    )
    return SPECTRA[name]  # type: ignore[index]


def _band(wavelength_m: object) -> tuple[float, float]:
    key = f"{_KEY}.wavelength_m"
    require(
        isinstance(wavelength_m, Sequence | np.ndarray) and len(wavelength_m) == 2,
        key,
        f"expected (shortest, longest) wavelength in m, got {wavelength_m!r}",
    )
    lo, hi = (_number(v, key) for v in wavelength_m)  # type: ignore[union-attr]
    require(lo > 0, key, f"expected wavelengths > 0, got {lo}")
    require(hi > lo, key, f"expected shortest < longest, got ({lo}, {hi})")
    return lo, hi


def _scale(scale: object) -> float:
    value = _number(scale, f"{_KEY}.scale")
    require(value > 0, f"{_KEY}.scale", f"expected > 0, got {value}")
    return value


def _n_waves(n_waves: int | None, lo: float, hi: float) -> int:
    if n_waves is None:
        return max(64, math.ceil(WAVES_PER_DECADE * math.log10(hi / lo)))
    require(
        isinstance(n_waves, int | np.integer) and not isinstance(n_waves, bool) and n_waves >= 1,
        f"{_KEY}.n_waves",
        f"expected an integer >= 1, got {n_waves!r}",
    )
    return int(n_waves)


# --------------------------------------------------------------------------------------------
# Public functions.
# --------------------------------------------------------------------------------------------
def psd(name: str, omega: np.ndarray | float) -> np.ndarray:
    """One-sided PSD G(Ω) [m²/(rad/m)] of spectrum ``name`` at Ω [rad/m] (Ω > 0)."""
    spec = _spectrum(name)
    with np.errstate(divide="ignore"):
        return spec(np.asarray(omega, float))


def band_variance(name: str, wavelength_m: tuple[float, float] = (1.0, 30.0), scale: float = 1.0) -> float:
    """Variance [m²] of the band-limited profile: scale² ∫ G dΩ over 2π/hi..2π/lo."""
    spec = _spectrum(name)
    lo, hi = _band(wavelength_m)
    value, _ = integrate.quad(
        lambda w: float(spec(np.array(w))),
        2 * math.pi / hi,
        2 * math.pi / lo,
        limit=200,
        epsrel=1e-10,
    )
    return _scale(scale) ** 2 * value


def _sum_cosines(s: np.ndarray, omega: np.ndarray, amp: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Σ_n amp_n cos(Ω_n s + φ_n) at every s, with bounded memory.

    On a uniform grid s_k = s_0 + k h, k = b m + j, the angle-addition formula splits the phase
    into a block part Ω s_b + φ and an in-block part Ω j h, so the sum is two real matrix products
    of (blocks x waves) and (waves x m) with m ≈ sqrt(len s): O(waves · sqrt(len s)) cosines
    instead of O(waves · len s). Any other grid is evaluated directly in chunks.

    The waves go in chunks that keep each product at <= 2^18 multiply-adds: below that OpenBLAS
    runs a GEMM on one thread, which matters when many Monte-Carlo workers share the cores
    (threaded small GEMMs under contention are many times slower: reports/performance_log.md).
    Larger grids still thread.
    """
    n, n_w = s.size, omega.size
    h = (s[-1] - s[0]) / (n - 1) if n > 1 else 0.0
    if n >= 64 and h > 0 and np.max(np.abs(s - (s[0] + h * np.arange(n)))) <= 1e-9 * h:
        m = math.isqrt(n - 1) + 1
        n_b = -(-n // m)
        chunk_w = max(8, (1 << 18) // (n_b * m))
        s_b = s[0] + h * m * np.arange(n_b)
        t = h * np.arange(m)
        z = np.zeros((n_b, m))
        for i in range(0, n_w, chunk_w):
            w, a, p = omega[i : i + chunk_w], amp[i : i + chunk_w], phi[i : i + chunk_w]
            ph = np.outer(s_b, w) + p
            wt = np.outer(w, t)
            z += (a * np.cos(ph)) @ np.cos(wt) - (a * np.sin(ph)) @ np.sin(wt)
        return z.ravel()[:n]
    out = np.empty(n)
    chunk_s = max(1, (1 << 21) // max(1, n_w))
    for i in range(0, n, chunk_s):
        out[i : i + chunk_s] = np.cos(np.outer(s[i : i + chunk_s], omega) + phi) @ amp
    return out


class _Terms:
    """The cosines and sines of :func:`_sum_cosines`' block scheme for a set of waves on one
    uniform grid, computed once for several sums over them (a profile's band SD and its whole
    sum): each sum is then the one :func:`_sum_cosines` gives, bit for bit, as its factors are
    the same numbers in the same chunks of waves."""

    MAX_TERMS = 1 << 22
    """Kept only up to this many (blocks + block length) x waves values; beyond, each sum is
    :func:`_sum_cosines`' own."""

    def __init__(self, s: np.ndarray, omega: np.ndarray, phi: np.ndarray):
        self.s, self.omega, self.phi = s, omega, phi
        n = s.size
        h = (s[-1] - s[0]) / (n - 1) if n > 1 else 0.0
        self.block = None
        if n >= 64 and h > 0 and np.max(np.abs(s - (s[0] + h * np.arange(n)))) <= 1e-9 * h:
            m = math.isqrt(n - 1) + 1
            n_b = -(-n // m)
            if (n_b + m) * omega.size <= self.MAX_TERMS:
                ph = np.outer(s[0] + h * m * np.arange(n_b), omega) + phi
                wt = np.outer(omega, h * np.arange(m))
                self.block = (n, n_b, m, np.cos(ph), np.sin(ph), np.cos(wt), np.sin(wt))

    def sum(self, amp: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
        """Σ amp_n cos(Ω_n s + φ_n) over the waves ``keep`` (a mask; all by default)."""
        if self.block is None:
            if keep is None:
                return _sum_cosines(self.s, self.omega, amp, self.phi)
            return _sum_cosines(self.s, self.omega[keep], amp[keep], self.phi[keep])
        n, n_b, m, cos_ph, sin_ph, cos_wt, sin_wt = self.block
        idx = np.arange(self.omega.size) if keep is None else np.flatnonzero(keep)
        chunk_w = max(8, (1 << 18) // (n_b * m))
        z = np.zeros((n_b, m))
        for i in range(0, idx.size, chunk_w):
            cols = slice(i, i + chunk_w) if keep is None else idx[i : i + chunk_w]
            a = amp[cols]
            z += (a * cos_ph[:, cols]) @ cos_wt[cols] - (a * sin_ph[:, cols]) @ sin_wt[cols]
        return z.ravel()[:n]

    def band_sd(self, amp: np.ndarray, band_m: tuple[float, float]) -> float:
        """:func:`band_sd` of these waves with amplitudes ``amp``."""
        lam = 2 * math.pi / self.omega
        keep = (lam > band_m[0]) & (lam <= band_m[1])
        return float(np.std(self.sum(amp, keep))) if keep.any() else 0.0


def sample_profile(
    name: str,
    normals: np.ndarray | np.random.Generator,
    s_grid: np.ndarray,
    wavelength_m: tuple[float, float] = (1.0, 30.0),
    scale: float = 1.0,
    n_waves: int | None = None,
) -> np.ndarray:
    """One random profile z0 [m] at track coordinates ``s_grid`` [m] (shape ``(len(s_grid),)``).

    ``wavelength_m`` = (λ_min, λ_max) [m] bounds the band Ω = 2π/λ_max .. 2π/λ_min [rad/m];
    ``scale`` multiplies the amplitude (so the std); ``n_waves`` is the number of log-spaced,
    jittered frequency bins (default 200 per decade of λ_max/λ_min, at least 64). ``normals``
    are 2 n_waves standard normals z (or a Generator to draw them from): bin k's frequency is
    at Φ(z_k) of its width, its phase 2π Φ(z_(n_waves + k)); nothing else is random.
    """
    omega, amp, phi = profile_waves(name, normals, wavelength_m, scale, n_waves)
    s = _grid(s_grid)
    return s.copy() if s.size == 0 else _sum_cosines(s, omega, amp, phi)


def profile_waves(
    name: str,
    normals: np.ndarray | np.random.Generator,
    wavelength_m: tuple[float, float] = (1.0, 30.0),
    scale: float = 1.0,
    n_waves: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cosine waves of :func:`sample_profile` (same arguments): their Ω [rad/m], amplitudes
    [m] and phases [rad], so that z0(s) = Σ amp cos(Ω s + φ)."""
    spec = _spectrum(name)
    lo, hi = _band(wavelength_m)
    amp_scale = _scale(scale)
    n = _n_waves(n_waves, lo, hi)
    if isinstance(normals, np.random.Generator):
        normals = normals.standard_normal(2 * n)
    z = np.asarray(normals, float)
    if z.shape != (2 * n,):
        raise TypeError(f"normals: expected a Generator or {2 * n} standard normals, got shape {z.shape}")
    edges = np.geomspace(2 * math.pi / hi, 2 * math.pi / lo, n + 1)
    width = np.diff(edges)
    omega = edges[:-1] + special.ndtr(z[:n]) * width
    phi = 2 * math.pi * special.ndtr(z[n:])
    return omega, amp_scale * np.sqrt(2.0 * spec(omega) * width), phi


def _grid(s_grid: np.ndarray) -> np.ndarray:
    s = np.asarray(s_grid, float)
    if s.ndim != 1 or not np.all(np.isfinite(s)):
        raise ParameterError(f"{_KEY}.s_grid", "expected a 1-D array of finite positions [m]")
    return s


def band_sd(s: np.ndarray, omega: np.ndarray, amp: np.ndarray, phi: np.ndarray, band_m: tuple[float, float]) -> float:
    """Standard deviation [m] over the grid ``s`` of the waves whose wavelength 2π/Ω lies in
    ``band_m`` = (shortest, longest] [m]: the profile's SD in that band over that stretch."""
    lam = 2 * math.pi / omega
    keep = (lam > band_m[0]) & (lam <= band_m[1])
    return float(np.std(_sum_cosines(s, omega[keep], amp[keep], phi[keep]))) if keep.any() else 0.0


@dataclass(frozen=True)
class RandomProfile(Irregularity):
    """A random vertical track irregularity from a named PSD, realised once per instance.

    Track coordinate s as in :mod:`vict_mc.model.irregularity` (distance ahead of wheelset 1's start);
    z0 positive = rail surface lower. The sign is immaterial: the process is zero-mean Gaussian
    in the limit and symmetric.
    """

    spectrum: str
    """A key of :data:`SPECTRA`."""
    wavelength_m: tuple[float, float] = (1.0, 30.0)
    """(shortest, longest) wavelength sampled [m]."""
    scale: float = 1.0
    """Amplitude factor (1 = the spectrum as published)."""
    sd_mm: float | None = None
    """Standard deviation [mm] of every realisation in ``sd_band_m`` over the modelled rail: the
    spectrum's shape is kept and each realisation scaled so that its SD there is exactly this
    (the engineers' measure of track quality). None: the spectrum's own amplitude (``scale``)."""
    sd_band_m: tuple[float, float] = D1_BAND_M
    """Wavelength band (shortest, longest] [m] of ``sd_mm`` (default D1, 3-25 m); inside the
    sampled ``wavelength_m``."""
    quality_class: str | None = None
    """EN 13848-6 track quality class, "A" (best) to "E": sets the D1 SD (as ``sd_mm`` would) inside
    that class's limits for the speed band of ``quality_speed_kmh``, at ``quality_fraction`` of
    the way through them (limits, sources and the rules for class A's and E's open ends and
    for bands without a B/C limit: vict_mc/presets/track_quality.toml). Give it or ``sd_mm``,
    not both."""
    quality_speed_kmh: float | None = None
    """Line speed [km/h] whose band sets the class limits (bands: up to 80, 120, 160, 200,
    250 km/h); default the vehicle's speed (a train's: its first car's), per instance."""
    quality_fraction: float = 0.5
    """Where in its class the track lies, 0 < q <= 1: the SD = lower + q (upper - lower)
    (the class's upper limit is in it, its lower limit is not). Default 0.5, mid-class; in a
    Monte-Carlo or reliability study that does not give it, uniform on (0, 1) through the
    design (a random input, ``irregularity.<j>.quality_fraction``), so the SD is uniform over
    the class."""
    dx_m: float | None = None
    """Grid step of the realised polyline [m]; None: λ_min / 40. Linear interpolation of a
    sinusoid of wavelength λ at step h errs by at most (π h/λ)²/2 of its amplitude: 0.31 % for
    the shortest wave at h = λ_min/40 (its chord slopes err by up to π h/λ ≈ 8 % of its slope
    amplitude, and each vertex adds a slope kink of about Ω² a h; the steep fall of G towards
    short waves keeps these small in absolute terms). Must be <= λ_min/2 (Nyquist)."""

    kind: ClassVar[str] = "random_profile"
    discrete: ClassVar[bool] = False
    random: ClassVar[bool] = True  # realised per instance (rule 6 of Irregularity)
    key_text: ClassVar[dict[str, str]] = {"spectrum": f"The spectrum: one of {', '.join(f'`{n}`' for n in SPECTRA)}."}

    @classmethod
    def from_study(cls, values: dict, folder, defaults: StudyDefaults) -> RandomProfile:
        """As every kind (rule 3 of Irregularity), and with a ``quality_class`` its line speed
        ``quality_speed_kmh`` defaults to the vehicle's speed."""
        if values.get("quality_class") is not None:
            values = {"quality_speed_kmh": defaults.speed_kmh} | values
        return super().from_study(values, folder, defaults)

    def __post_init__(self) -> None:
        _spectrum(self.spectrum)
        lo, hi = _band(self.wavelength_m)
        for value in (lo, hi):
            PLAUSIBLE[f"{_KEY}.wavelength_m"].check(f"{_KEY}.wavelength_m", value)
        object.__setattr__(self, "wavelength_m", (lo, hi))
        object.__setattr__(self, "scale", _scale(self.scale))
        PLAUSIBLE[f"{_KEY}.scale"].check(f"{_KEY}.scale", self.scale)
        if self.quality_class is not None:
            self._check_class()
        if self.target_sd_mm is not None:
            self._check_sd(lo, hi)
        if self.dx_m is not None:
            key = f"{_KEY}.dx_m"
            dx = _number(self.dx_m, key)
            require(0 < dx <= lo / 2, key, f"expected 0 < dx_m <= λ_min/2 = {lo / 2}, got {dx}")
            object.__setattr__(self, "dx_m", dx)

    @property
    def target_sd_mm(self) -> float | None:
        """The SD [mm] in :attr:`sd_band_m` every realisation is scaled to: :attr:`sd_mm`, or
        the one :attr:`quality_class` sets (:func:`quality_class_sd`); None: the spectrum's own
        amplitude (:attr:`scale`)."""
        if self.quality_class is None:
            return self.sd_mm
        return quality_class_sd(self.quality_class, self.quality_speed_kmh, self.quality_fraction)

    def _check_class(self) -> None:
        key = f"{_KEY}.quality_class"
        require(self.sd_mm is None, key, "give quality_class or sd_mm, not both (the class sets the SD)")
        band = tuple(float(b) for b in _band(self.sd_band_m))
        require(band == D1_BAND_M, key, f"the classes are of the D1 band {D1_BAND_M}; got sd_band_m = {band}")
        speed_key = f"{_KEY}.quality_speed_kmh"
        require(self.quality_speed_kmh is not None, speed_key, "expected the line speed [km/h] of the class's band")
        object.__setattr__(self, "quality_speed_kmh", _number(self.quality_speed_kmh, speed_key))
        object.__setattr__(self, "quality_fraction", _number(self.quality_fraction, f"{_KEY}.quality_fraction"))

    def _check_sd(self, lo: float, hi: float) -> None:
        key = f"{_KEY}.sd_mm"
        sd = _number(self.target_sd_mm, key)
        require(sd > 0, key, f"expected > 0, got {sd}")
        PLAUSIBLE[key].check(key, sd)
        given = key if self.sd_mm is not None else f"{_KEY}.quality_class"
        require(self.scale == 1.0, given, f"give {given.rsplit('.', 1)[1]} or scale, not both (it sets the amplitude)")
        band_key = f"{_KEY}.sd_band_m"
        b_lo, b_hi = _band(self.sd_band_m)
        inside = f"expected a band inside the sampled wavelength_m ({lo:g}, {hi:g}), got ({b_lo:g}, {b_hi:g})"
        require(lo <= b_lo and b_hi <= hi, band_key, inside)
        if self.sd_mm is not None:
            object.__setattr__(self, "sd_mm", sd)
        object.__setattr__(self, "sd_band_m", (b_lo, b_hi))

    @property
    def step_m(self) -> float:
        """Grid step used by :meth:`realise` [m]."""
        return self.dx_m if self.dx_m is not None else self.wavelength_m[0] / GRID_PER_SHORTEST_WAVE

    def variance(self) -> float:
        """Expected variance of z0 [m²] (scale² ∫ G over the band)."""
        return band_variance(self.spectrum, self.wavelength_m, self.scale)

    @property
    def n_normals(self) -> int:
        """The standard normals one realisation takes (:func:`sample_profile`)."""
        return 2 * _n_waves(None, *self.wavelength_m)

    def realise(self, normals: np.ndarray | np.random.Generator, s_start: float, s_end: float) -> Profile:
        """Sample one instance from :attr:`n_normals` standard normals (or a Generator) on a
        uniform grid of step :attr:`step_m` from ``s_start`` to at least ``s_end`` [m]; a
        :class:`~vict_mc.model.irregularity.Profile` (constant beyond it)."""
        return self.realise_with_sd(normals, s_start, s_end)[0]

    def realise_with_sd(
        self, normals: np.ndarray | np.random.Generator, s_start: float, s_end: float
    ) -> tuple[Profile, float]:
        """:meth:`realise`, and the realisation's SD [m] in the D1 band (:data:`D1_BAND_M`) over
        its grid; NaN where the sampled band does not hold all of D1. With :attr:`target_sd_mm` the
        realisation is first scaled so that its SD in :attr:`sd_band_m` over the grid is that."""
        a = _number(s_start, f"{_KEY}.s_start")
        b = _number(s_end, f"{_KEY}.s_end")
        require(b > a, f"{_KEY}.s_end", f"expected s_end > s_start ({a}), got {b}")
        h = self.step_m
        s = a + h * np.arange(math.ceil((b - a) / h - 1e-9) + 1)
        omega, amp, phi = profile_waves(self.spectrum, normals, self.wavelength_m, self.scale)
        terms = _Terms(s, omega, phi)  # the waves' cosines, once for the band SDs and the sum
        lo, hi = self.wavelength_m
        d1, target = math.nan, self.target_sd_mm
        if target is not None:
            amp = amp * (target * 1e-3 / terms.band_sd(amp, self.sd_band_m))
            if self.sd_band_m == D1_BAND_M:  # scaled to it: no second sum over the band's waves
                d1 = target * 1e-3
        if math.isnan(d1) and lo <= D1_BAND_M[0] and D1_BAND_M[1] <= hi:
            d1 = terms.band_sd(amp, D1_BAND_M)
        z = terms.sum(amp)
        return Profile(tuple(s.tolist()), tuple(z.tolist()), source=f"random {self.spectrum}"), d1

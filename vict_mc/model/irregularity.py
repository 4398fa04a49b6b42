"""Wheel/rail irregularities z0 (positive: the rail surface lies lower, or the wheel is smaller).

Every irregularity answers one question: what is z0 under wheelset ``wheel`` after it has
travelled ``travel`` metres? Track defects are placed by ``position_m``, a track coordinate: the
distance from the track origin, a sleeper of the nominal grid where wheelset 1 starts
(:func:`vict_mc.model.assembly.geometry`; docs/model.md, *Track coordinates*), so wheelset j
(starting ``offset`` behind it) is over track coordinate ``s = travel - offset``. Wheel flats
belong to one wheelset and repeat every 2πR.

Discrete defects (dipped joint, step joint, wheel flat) also say where each wheel meets them
(``reference_m``, on the defect's own coordinate): that is time zero of the P1/P2 windows
(vict_mc.engine.metrics).

Inputs outside the range such defects have in track (a dip angle in milliradians, a step in
millimetres) are refused with the range and the likely unit slip: :data:`PLAUSIBLE`.

What every kind must provide is written in :class:`Irregularity` (the protocol, with its
rules numbered); the kinds a study file may name are registered in one place,
:data:`vict_mc.model.kinds.KINDS`.
"""

from __future__ import annotations

import abc
import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, NoReturn

import numpy as np

from .params import Bound, ParameterError, require

_MM = ((1e-3, "mm"),)
_POSITION = Bound(0.0, 100.0, "m ahead of wheelset 1's start", 3.0, "on a rail the model can afford")
"""Track defect positions: from the track origin, where wheelset 1 starts (a defect behind it
lies under the car or off the modelled rail, which starts at least ``solver.margin_m``
behind the train's last wheelset), and within 100 m: the model settles from its static state within a few
metres (the studies place defects 1.5-6 m ahead), while the rail, and so the model, grows
with the run (two modes a sleeper bay: a joint 6 m ahead gives about 50 sleepers and 100
modes, one 100 m ahead about 220 sleepers and 440 modes)."""

PLAUSIBLE: dict[str, Bound] = {
    # Dip angle: Zhai & Cai's case is 2α = 0.02 rad and the studies sample 0.002-0.035; at
    # 0.1 rad the default 1 m long dip is 25 mm deep, beyond any joint left in track. Likely
    # slips: milliradians or degrees.
    "irregularity.dipped_joint.angle_rad": Bound(
        0.0,
        0.1,
        "rad",
        0.02,
        "dipped joints in track",
        lo_open=True,
        symbol="2α",
        hints=((1e-3, "mrad"), (math.pi / 180, "deg")),
    ),
    # Dip half-length: dips run some decimetres to a metre either side of the joint.
    "irregularity.dipped_joint.half_length_m": Bound(0.05, 5.0, "m", 0.5, "dip half-lengths", hints=_MM),
    "irregularity.dipped_joint.position_m": _POSITION,
    # Step height: the paper's jagged joint is 1 mm; joints with steps of a few millimetres are
    # repaired; 10 mm is far past that. Likely slip: millimetres. Of |h| (a step down is < 0).
    "irregularity.step_joint.height_m": Bound(
        0.0, 0.01, "m", 1e-3, "steps at joints", lo_open=True, magnitude=True, symbol="|h|", hints=_MM
    ),
    "irregularity.step_joint.position_m": _POSITION,
    # Corrugation: short-pitch corrugation has wavelengths of some centimetres, long-pitch up
    # to about a metre (the paper's Fig. 6 sweeps 0.04-0.5 m), and is tenths of a millimetre
    # deep (peak to trough up to about 1 mm). Likely slip: millimetres.
    "irregularity.corrugation.wavelength_m": Bound(0.01, 2.0, "m", 0.1, "corrugation wavelengths", hints=_MM),
    "irregularity.corrugation.depth_m": Bound(0.0, 5e-3, "m", 3e-4, "corrugation depths", lo_open=True, hints=_MM),
    # Wheel flat length: flats in service are some tens of millimetres long (wheels are taken
    # out of service at about 60 mm); 150 mm is far past that. Likely slip: millimetres.
    "irregularity.wheel_flat.length_m": Bound(0.0, 0.15, "m", 0.05, "wheel flats", lo_open=True, hints=_MM),
    # Profile files: a rail profile deviates by millimetres; 50 mm covers a severe dip.
    "irregularity.profile.z_m": Bound(
        0.0, 0.05, "m", 1e-3, "rail profile deviations", magnitude=True, symbol="max |z|", hints=_MM
    ),
    # Random profiles (vict_mc.model.spectra): the spectra are fits to track geometry measured at
    # wavelengths of about 1 to some hundreds of metres; 0.1-1000 m bounds any band taken from
    # them (and the realised grid, λ_min / 40). Likely slip: millimetres. The scale multiplies the
    # published amplitude; FRA classes 1 and 6 differ by a factor 6 in amplitude, so 10 is
    # already rougher than any class.
    "irregularity.random_profile.wavelength_m": Bound(0.1, 1000.0, "m", 10.0, "spectra's fitted band", hints=_MM),
    "irregularity.random_profile.scale": Bound(0.0, 10.0, "", 1.0, "published amplitudes", lo_open=True),
    # EN 13848-6's classes for the D1 SD of longitudinal level run from a few tenths of a mm to a
    # few mm; 20 mm is far rougher than any track in service
    "irregularity.random_profile.sd_mm": Bound(0.0, 20.0, "mm", 1.0, "track-quality SDs", lo_open=True),
}
"""Plausibility bounds of the irregularity inputs, by the key their errors name (the study
layer turns ``irregularity.dipped_joint.angle_rad`` into ``irregularity.<index>.angle_rad``).
See :class:`vict_mc.model.params.Bound`; the parameters' own bounds are
:data:`vict_mc.model.params.PLAUSIBLE`."""


class StudyDefaults(NamedTuple):
    """What the rest of a study gives an irregularity kind beside its own table (rule 3 of
    :class:`Irregularity`)."""

    R: float
    """The wheel radius of ``[contact]`` [m]."""
    speed_kmh: float
    """The vehicle's speed (a train's: its first car's) [km/h]."""


class Irregularity(abc.ABC):
    """What an irregularity kind is and must provide (the protocol every kind follows).

    A kind is a frozen dataclass that subclasses :class:`TrackIrregularity` (z0 fixed to the
    track), :class:`WheelIrregularity` (z0 carried round by one wheel) or, for a random kind,
    this class itself, and is registered once in :data:`vict_mc.model.kinds.KINDS`
    (:func:`vict_mc.model.kinds.register_kind`, which checks these rules):

    1. ``kind`` (a class attribute) is its name in the study file (``kind = "dipped_joint"``),
       one a kind.
    2. Its study-file keys are its dataclass fields (:meth:`study_keys`), each with a docstring
       under it (the key's text in the study-file reference; :attr:`key_text` adds or replaces
       texts), and the first paragraph of the class docstring says what it is. It checks its
       values in ``__post_init__``, raising ``ParameterError("irregularity.<kind>.<key>", ...)``
       (the study layer names the entry: ``irregularity.<index>.<key>``), its plausibility
       bounds entries of :data:`PLAUSIBLE` by that key.
    3. What the rest of the study gives a kind comes to :meth:`from_study` as its
       :class:`StudyDefaults`: a field ``R`` (a wheel radius) is set from ``[contact] R`` unless
       the study file gives it; a kind that takes another default (a track quality class's line
       speed, from the vehicle's speed) overrides :meth:`from_study` and says so.
    4. Under the wheels it is either a track irregularity (:class:`TrackIrregularity`:
       :meth:`~TrackIrregularity.track_z0` and :meth:`~TrackIrregularity.track_breakpoints` on
       the track coordinate, met by every wheelset in turn) or a wheel irregularity
       (:class:`WheelIrregularity`: its ``wheel``, ``wheel_z0``, ``wheel_breakpoints`` and
       ``passages_m`` on that wheel's travel). z0 is positive where the rail lies lower or the
       wheel is smaller [m], vectorised over NumPy arrays, continuous, and smooth but at its
       breakpoints (the reference integrator restarts at each).
    5. ``discrete`` (a class attribute) says whether it is a discrete defect, at which P1 and
       P2 are measured: then it gives ``position_m``, where wheelset 1 (or its own wheel) first
       meets it [m], and ``reference_m``, the point of it that is time zero of the P1 and P2
       windows (the kink of a dipped joint, the edge of a step) [m].
    6. A random kind (``random = True``) is not itself under the wheels: each instance realises
       it before assembly from its own block of the instance's standard normals
       (``irregularity.<index>``, :attr:`n_normals` of them) by ``realise_with_sd(normals,
       s_start, s_end)``, which returns a kind that is not random over [s_start, s_end] of track
       and the realisation's standard deviation in the D1 band [m] (NaN where the realisation
       does not hold that band), a function of the normals alone.
    7. A file-based kind reads its points from a file named by a key: it overrides
       :meth:`study_keys` (``("file",)``) and :meth:`from_study`, resolving a relative path
       against the study file's folder, and says what is wrong with the file in a
       ``ParameterError("irregularity.<kind>.file", "<path>: ...")``.
    """

    kind: ClassVar[str]
    """Its name in the study file (rule 1)."""
    discrete: ClassVar[bool] = False
    """A discrete defect, at which P1 and P2 are measured (rule 5)."""
    random: ClassVar[bool] = False
    """A random kind, realised per instance from standard normals (rule 6)."""
    key_text: ClassVar[dict[str, str]] = {}
    """Study-file reference texts that replace a field's docstring or describe a key that is not
    a field (rules 2 and 7)."""

    @classmethod
    def study_keys(cls) -> tuple[str, ...]:
        """The keys a study file's ``[[irregularity]]`` table of this kind may hold, ``kind``
        aside: its dataclass fields (a file-based kind's: ``("file",)``)."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_study(cls, values: dict[str, Any], folder: Path, defaults: StudyDefaults) -> Irregularity:
        """The irregularity of a study file's table (``values``, its keys but ``kind``, lists
        of numbers as tuples), ``folder`` the study file's, ``defaults`` what the rest of the
        study gives it (rule 3). Raises ParameterError for a bad value."""
        if "R" in cls.study_keys():
            values = {"R": defaults.R} | values
        return cls(**values)


class TrackIrregularity(Irregularity):
    """An irregularity fixed to the track: every wheelset meets it in turn (rule 4)."""

    @abc.abstractmethod
    def track_z0(self, s: np.ndarray) -> np.ndarray:
        """z0 [m] at track coordinates ``s`` [m] (ahead of wheelset 1's start), the shape of
        ``s``: positive where the rail surface lies lower; zero, or constant, away from it."""

    @abc.abstractmethod
    def track_breakpoints(self) -> list[float]:
        """The track coordinates [m] where z0 has a kink or a jump in slope, in increasing
        order: the integrators step exactly there (:mod:`vict_mc.model.reference`)."""


class WheelIrregularity(Irregularity):
    """An irregularity of one wheel (``wheel``, 1..4), met as that wheel turns (rule 4)."""

    wheel: int

    @abc.abstractmethod
    def wheel_z0(self, travel: np.ndarray) -> np.ndarray:
        """z0 [m] under its wheel after ``travel`` [m] of that wheel, the shape of ``travel``."""

    @abc.abstractmethod
    def wheel_breakpoints(self, travel_end: float) -> list[float]:
        """The wheel's travels [m] up to ``travel_end`` where z0 has a kink, in increasing order."""

    @abc.abstractmethod
    def passages_m(self, travel_end: float | None) -> list[float]:
        """The wheel's travel at each meeting of the defect's reference point with the rail
        that P1 and P2 count, up to ``travel_end`` [m] (None: every counted meeting, however
        long the run)."""


def _finite(value: float, key: str) -> None:
    require(
        isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value),
        key,
        f"expected a finite number, got {value!r}",
    )


def _plausible(obj: object, prefix: str, names: tuple[str, ...]) -> None:
    """Check ``obj``'s attributes ``names`` against PLAUSIBLE[f"{prefix}.{name}"]."""
    for name in names:
        key = f"{prefix}.{name}"
        PLAUSIBLE[key].check(key, getattr(obj, name))


@dataclass(frozen=True)
class DippedJoint(TrackIrregularity):
    """A dipped rail joint: a V of total angle 2α, half-length a, its kink at ``position_m``.

    z0 = α (a - |s - s_j|) for |s - s_j| <= a ("sharp"). The "rounded" shape eases the slope
    in and out with a raised cosine of length 2 ``rounding_m`` centred on each outer corner,
    keeping the depth α a and the central kink (the impact) unchanged.
    """

    angle_rad: float
    """Total dip angle 2α [rad] (the paper's case: 0.02)."""
    position_m: float
    """Joint (kink) position ahead of wheelset 1's start [m]."""
    half_length_m: float = 0.5
    """Half-length a of the dip [m]. Not in the paper; 0.5 m (a 1 m long dip, 5 mm deep at
    2α = 0.02) is this package's documented default."""
    shape: str = "sharp"
    """"sharp" (a V) or "rounded" (outer corners eased)."""
    rounding_m: float = 0.1
    """Half-length of the easing at each outer corner for the rounded shape [m]."""

    kind: ClassVar[str] = "dipped_joint"
    discrete: ClassVar[bool] = True

    def __post_init__(self) -> None:
        p = "irregularity.dipped_joint"
        for name in ("angle_rad", "position_m", "half_length_m", "rounding_m"):
            _finite(getattr(self, name), f"{p}.{name}")
        _plausible(self, p, ("angle_rad", "half_length_m", "position_m"))
        require(self.angle_rad > 0, f"{p}.angle_rad", f"expected > 0, got {self.angle_rad}")
        require(self.half_length_m > 0, f"{p}.half_length_m", "expected > 0")
        require(self.shape in ("sharp", "rounded"), f"{p}.shape", "expected 'sharp' or 'rounded'")
        require(
            0 < self.rounding_m < self.half_length_m,
            f"{p}.rounding_m",
            f"expected 0 < rounding_m < half_length_m ({self.half_length_m}), got {self.rounding_m}",
        )

    def track_z0(self, s: np.ndarray) -> np.ndarray:
        """The dip's depth [m] at ``s`` [m]: α (a - |s - s_j|) inside the V, eased if rounded."""
        alpha, a = self.angle_rad / 2, self.half_length_m
        u = np.abs(np.asarray(s, dtype=float) - self.position_m)
        if self.shape == "sharp":
            return alpha * np.clip(a - u, 0.0, None)
        # depth(u) = α ∫_u^∞ w(ξ) dξ with w = 1 inside, raised-cosine step from 1 to 0 over
        # [a - b, a + b]; symmetric about a, so the depth at u = 0 is still α a.
        b = self.rounding_m
        xi = np.clip((u - (a - b)) / (2 * b), 0.0, 1.0)  # 0 .. 1 across the easing
        inner = np.where(u < a - b, (a - b) - u, 0.0)
        # ∫_{max(u, a-b)}^{a+b} (1 + cos(π (ξ-(a-b))/(2b)))/2 dξ
        ease = np.where(xi < 1.0, b * (1 - xi) - (b / math.pi) * np.sin(math.pi * xi), 0.0)
        return alpha * (inner + np.maximum(ease, 0.0))  # rounding near the corner end

    @property
    def reference_m(self) -> float:
        """Where the impact starts: the kink [m]."""
        return self.position_m

    def track_breakpoints(self) -> list[float]:
        """The V's ends and kink; rounded, the ends of each easing and the kink [m]."""
        p, a = self.position_m, self.half_length_m
        if self.shape == "sharp":
            return [p - a, p, p + a]
        b = self.rounding_m
        return [p - a - b, p - a + b, p, p + a - b, p + a + b]


@dataclass(frozen=True)
class StepJoint(TrackIrregularity):
    """A step ("jagged") joint of height h at ``position_m``.

    ``height_m`` > 0: the rail ahead is higher (a step up, the impact case); < 0: a step down.
    The wheel centre follows the envelope of the wheel circle over the step's corner, not the
    raw step; on a step down the wheel may leave the rail (the dynamics decides).
    """

    height_m: float
    """Step height [m] (paper: 1 mm); > 0 up, < 0 down."""
    position_m: float
    """Step position ahead of wheelset 1's start [m]."""
    R: float = 0.42
    """Wheel radius used for the envelope [m] (set from [contact] R by the study layer)."""

    kind: ClassVar[str] = "step_joint"
    discrete: ClassVar[bool] = True

    def __post_init__(self) -> None:
        p = "irregularity.step_joint"
        for name in ("height_m", "position_m", "R"):
            _finite(getattr(self, name), f"{p}.{name}")
        _plausible(self, p, ("height_m", "position_m"))
        require(self.height_m != 0, f"{p}.height_m", "expected a non-zero height")
        require(abs(self.height_m) < self.R, f"{p}.height_m", "expected |h| < R")

    def track_z0(self, s: np.ndarray) -> np.ndarray:
        """Minus the rise [m] of the wheel centre's path over the step at ``s`` [m]."""
        h, R = abs(self.height_m), self.R
        d = np.asarray(s, dtype=float) - self.position_m
        # corner circle: wheel centre height above the lower level when pivoting on the corner
        corner = h - R + np.sqrt(np.clip(R**2 - d**2, 0.0, None))
        if self.height_m > 0:  # lower level before the step, upper after: centre rises early
            height = np.where(d < 0, np.maximum(0.0, corner), h)
        else:  # upper level before, lower after: centre rolls down round the corner
            height = np.where(d < 0, h, np.maximum(0.0, corner))
            height = height - h
        return -height  # z0 = - (rise of the running surface)

    @property
    def reference_m(self) -> float:
        """Where the impact starts [m]: for a step up, where the wheel first touches the corner,
        ``sqrt(2 R h - h²)`` before the edge (its centre's path kinks there); for a step down, the
        edge, where the wheel starts to roll round it."""
        return self.track_breakpoints()[0]

    def track_breakpoints(self) -> list[float]:
        """Where the wheel meets the corner and the edge (a step up), or the edge and where it
        leaves the corner (a step down) [m]."""
        h, R = abs(self.height_m), self.R
        reach = math.sqrt(2 * R * h - h * h)
        p = self.position_m
        return [p - reach, p] if self.height_m > 0 else [p, p + reach]


@dataclass(frozen=True)
class Corrugation(TrackIrregularity):
    """Rail corrugation z0 = (depth/2)(1 - cos 2π (s - start)/L) over [start, start + length]."""

    wavelength_m: float
    """Corrugation wavelength L [m]."""
    depth_m: float
    """Peak-to-trough depth [m]."""
    start_m: float = 0.0
    """Start of the corrugated rail ahead of wheelset 1's start [m]."""
    length_m: float = 1.0
    """Corrugated length [m] (rounded down to whole wavelengths so z0 stays continuous)."""

    kind: ClassVar[str] = "corrugation"
    discrete: ClassVar[bool] = False

    def __post_init__(self) -> None:
        p = "irregularity.corrugation"
        for name in ("wavelength_m", "depth_m", "start_m", "length_m"):
            _finite(getattr(self, name), f"{p}.{name}")
        _plausible(self, p, ("wavelength_m", "depth_m"))
        for name in ("wavelength_m", "depth_m", "length_m"):
            require(getattr(self, name) > 0, f"{p}.{name}", "expected > 0")
        require(self.length_m >= self.wavelength_m, f"{p}.length_m", "expected >= one wavelength")

    @property
    def _end(self) -> float:
        return self.start_m + math.floor(self.length_m / self.wavelength_m) * self.wavelength_m

    def track_z0(self, s: np.ndarray) -> np.ndarray:
        """The corrugation's depth [m] at ``s`` [m], zero outside the corrugated length."""
        s = np.asarray(s, dtype=float)
        inside = (s >= self.start_m) & (s <= self._end)
        wave = 0.5 * self.depth_m * (1 - np.cos(2 * math.pi * (s - self.start_m) / self.wavelength_m))
        return np.where(inside, wave, 0.0)

    def track_breakpoints(self) -> list[float]:
        """The corrugated length's start and end [m] (the slope is zero there, not the curvature)."""
        return [self.start_m, self._end]


@dataclass(frozen=True)
class Profile(TrackIrregularity):
    """A user-given rail profile z0(s), linear between points; before the first point and after
    the last it holds their values (so z0 never jumps)."""

    s_m: tuple[float, ...]
    """Positions ahead of wheelset 1's start [m], strictly increasing."""
    z_m: tuple[float, ...]
    """z0 at those positions [m] (positive: rail lower)."""
    source: str = ""

    kind: ClassVar[str] = "profile"
    discrete: ClassVar[bool] = False

    def __post_init__(self) -> None:
        where = f"{self.source}: " if self.source else ""
        s, z = np.asarray(self.s_m, float), np.asarray(self.z_m, float)
        key = "irregularity.profile.s_m"
        require(s.ndim == 1 and s.size >= 2 and s.shape == z.shape, key, f"{where}expected >= 2 (x, z) rows")
        require(bool(np.all(np.isfinite(s)) and np.all(np.isfinite(z))), key, f"{where}non-finite value")
        require(bool(np.all(np.diff(s) > 0)), key, f"{where}x must be strictly increasing")
        self.__dict__["_points"] = (s, z)  # as arrays, for track_z0 (not converted at every call)

    key_text: ClassVar[dict[str, str]] = {
        "file": "A CSV of x [m] and z [m] (one header line allowed; z positive where the rail lies lower), "
        "linear between its points, its end values held beyond them; relative to the study file."
    }

    @classmethod
    def study_keys(cls) -> tuple[str, ...]:
        """A profile is read from a file (rule 7): ``file``, the path of a CSV."""
        return ("file",)

    @classmethod
    def from_study(cls, values: dict[str, Any], folder: Path, defaults: StudyDefaults) -> Profile:
        """The profile of the CSV file ``values["file"]``, a relative path read from ``folder``."""
        if "file" not in values:
            raise ParameterError("file", "expected the path of a CSV of x [m], z [m]")
        if not isinstance(values["file"], str):
            raise ParameterError("file", f"expected the path of a CSV file, got {values['file']!r}")
        csv = Path(values["file"])
        return cls.from_csv(csv if csv.is_absolute() else folder / csv)

    @classmethod
    def from_csv(cls, path: str | Path) -> Profile:
        """Read a CSV of two numeric columns, x [m] and z [m], x strictly increasing.

        One header line (the first) is allowed; blank lines and lines starting with ``#`` are
        skipped. Whatever is wrong with the file (missing, a directory, binary, not two numbers
        a line, |z| implausible) is one ``ParameterError("irregularity.profile.file", ...)``
        whose one-line message starts with the path (and the line number where there is one).
        """
        path = Path(path)
        rows = _csv_rows(path, _read_text(path))
        if len(rows) < 2:
            _file_error(path, f"expected >= 2 rows of x [m], z [m], found {len(rows)}")
        for (_, x0, _), (line, x1, _) in itertools.pairwise(rows):
            if not x1 > x0:
                _file_error(path, f"line {line}: x must be strictly increasing, got {x1:.6g} after {x0:.6g}")
        line, _, z = max(rows, key=lambda r: abs(r[2]))
        bound = PLAUSIBLE["irregularity.profile.z_m"]
        if not bound.contains(z):
            _file_error(path, f"line {line}: {bound.message('irregularity.profile.z_m', z)}")
        return cls(tuple(r[1] for r in rows), tuple(r[2] for r in rows), source=str(path))

    def track_z0(self, s: np.ndarray) -> np.ndarray:
        """The polyline at ``s`` [m], its end values held beyond its ends."""
        return np.interp(np.asarray(s, float), *self._points)

    def track_breakpoints(self) -> list[float]:
        """Every point of the polyline (each is a kink) [m]."""
        return list(self.s_m)


MAX_PROFILE_BYTES = 64 * 2**20
"""Largest profile file read [bytes]: 64 MiB is over a million rows (1 mm apart over a
kilometre), more than any run needs; a larger file is more likely the wrong one."""


def _file_error(path: Path, message: str) -> NoReturn:
    raise ParameterError("irregularity.profile.file", f"{path}: {message}")


def _read_text(path: Path) -> str:
    """The text of a profile file; a ParameterError for anything that is not a readable,
    not too large UTF-8 text file."""
    expect = "expected a CSV file of x [m], z [m]"
    if path.is_dir():
        _file_error(path, f"is a directory; {expect}")
    if not path.exists():
        _file_error(path, f"no such file; {expect}")
    if not path.is_file():
        _file_error(path, f"not a regular file; {expect}")
    try:
        size = path.stat().st_size
        if size > MAX_PROFILE_BYTES:
            _file_error(path, f"{size / 2**20:.0f} MiB, larger than {MAX_PROFILE_BYTES // 2**20} MiB; {expect}")
        data = path.read_bytes()
    except OSError as exc:
        _file_error(path, f"cannot read: {exc.strerror or exc}")
    if b"\0" in data:
        _file_error(path, f"a binary file; {expect}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        _file_error(path, f"not UTF-8 text (byte {exc.start}); {expect}")


def _csv_rows(path: Path, text: str) -> list[tuple[int, float, float]]:
    """(line number, x, z) of each data line; the first non-blank line may be a header. A line
    that is not two numbers is quoted in the error only where others are (a profile with a
    typo): a file with none at all is not a profile, and none of its content is shown (a study
    run in CI must not print lines of whatever file it names into the log)."""
    rows: list[tuple[int, float, float]] = []
    bad: tuple[int, str] | None = None
    first = True
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        values = _two_numbers(line)
        if values is None:
            if not first and bad is None:
                bad = (number, line)
            first = False  # the first such line is a header
            continue
        first = False
        rows.append((number, *values))
    if bad is not None:
        number, line = bad
        if not rows:
            fields = len(line.split(","))
            _file_error(path, f"not a profile file: no line holds two numbers 'x, z' (line {number} has {fields} "
                        "comma-separated field(s)); expected a CSV file of x [m], z [m]")  # fmt: skip
        shown = line if len(line) <= 40 else line[:37] + "..."
        _file_error(path, f"line {number}: expected 'x, z': two finite numbers [m], got {shown!r}")
    return rows


def _two_numbers(line: str) -> tuple[float, float] | None:
    """The two finite numbers of a line "x, z", or None."""
    parts = line.split(",")
    if len(parts) != 2:
        return None
    try:
        x, z = float(parts[0]), float(parts[1])
    except ValueError:
        return None
    return (x, z) if math.isfinite(x) and math.isfinite(z) else None


@dataclass(frozen=True)
class WheelFlat(WheelIrregularity):
    """A flat on one wheel, met every 2πR of that wheel's travel.

    "chordal" (a fresh flat): the wheel pivots on the flat's edges, so the centre drops by
    R(1 - cos(φ0 - |u|/R)), φ0 = asin(L / 2R), depth d = R(1 - cos φ0) ≈ L²/(8R).
    "rounded" (a worn flat): z0 = (d/2)(1 + cos 2π u / L) for |u| <= L/2.
    u is the travel measured from the flat's centre.
    """

    length_m: float
    """Flat length L [m]."""
    wheel: int = 1
    """Wheelset carrying the flat (1..4)."""
    position_m: float = 1.0
    """Travel of that wheel until the flat's centre first meets the rail [m]."""
    shape: str = "chordal"
    """"chordal" (a fresh flat) or "rounded" (a worn one)."""
    R: float = 0.42
    """Wheel radius [m] (set from [contact] R by the study layer)."""
    passages: int = 1
    """Meetings of the flat with the rail that P1 and P2 are taken over, the first at
    ``position_m`` and one every turn after it: a wheel's P1 and P2 are the largest over these
    (each meeting's own values are :func:`vict_mc.engine.metrics.passage_impacts`), and the
    default run covers them (1, the default: the first meeting alone). Meetings later in a
    longer run are not counted, so the reported numbers do not grow with the run."""

    kind: ClassVar[str] = "wheel_flat"
    discrete: ClassVar[bool] = True

    def __post_init__(self) -> None:
        p = "irregularity.wheel_flat"
        for name in ("length_m", "position_m", "R"):
            _finite(getattr(self, name), f"{p}.{name}")
        _plausible(self, p, ("length_m",))
        require(0 < self.length_m < self.R, f"{p}.length_m", "expected 0 < L < R")
        require(self.wheel in (1, 2, 3, 4), f"{p}.wheel", f"expected 1..4, got {self.wheel!r}")
        circ = 2 * math.pi * self.R
        require(
            0 <= self.position_m < circ,
            f"{p}.position_m",
            f"expected 0 <= position_m < 2πR = {circ:.4f} m (the first meeting), got {self.position_m}",
        )
        require(self.shape in ("chordal", "rounded"), f"{p}.shape", "expected chordal|rounded")
        require(
            isinstance(self.passages, int) and not isinstance(self.passages, bool) and 1 <= self.passages <= 50,
            f"{p}.passages",
            f"expected a whole number of meetings 1..50, got {self.passages!r}",
        )

    @property
    def reference_m(self) -> float:
        """The flat's centre, in its wheel's travel at the first meeting [m]."""
        return self.position_m

    def passages_m(self, travel_end: float | None) -> list[float]:
        """Its wheel's travel at each of the first ``passages`` meetings of the flat's centre
        with the rail, up to ``travel_end`` [m] (None: all ``passages`` of them)."""
        circ = 2 * math.pi * self.R
        turns = self.passages if travel_end is None else max(0, math.floor((travel_end - self.position_m) / circ)) + 1
        return [self.position_m + k * circ for k in range(min(turns, self.passages))]

    @property
    def depth_m(self) -> float:
        return self.R * (1 - math.cos(math.asin(self.length_m / (2 * self.R))))

    def wheel_z0(self, travel: np.ndarray) -> np.ndarray:
        """The drop of the wheel's centre [m] after ``travel`` [m] of its wheel, at every turn."""
        circ = 2 * math.pi * self.R
        t = np.asarray(travel, float) - self.position_m
        u = t - circ * np.round(t / circ)  # travel from the nearest passage of the flat's centre
        half = self.length_m / 2
        if self.shape == "rounded":
            return np.where(np.abs(u) <= half, 0.5 * self.depth_m * (1 + np.cos(math.pi * u / half)), 0.0)
        phi0 = math.asin(half / self.R)
        ang = np.clip(phi0 - np.abs(u) / self.R, 0.0, None)
        return self.R * (1 - np.cos(ang))

    def wheel_breakpoints(self, travel_end: float) -> list[float]:
        """Each meeting's edges and centre, up to ``travel_end`` [m] of the wheel's travel."""
        circ, half = 2 * math.pi * self.R, self.length_m / 2
        reach = self.R * math.asin(half / self.R) if self.shape == "chordal" else half
        out, c = [], self.position_m
        while c - reach <= travel_end:
            out += [c - reach, c, c + reach]
            c += circ
        return out


def is_track(irr: Irregularity) -> bool:
    """Whether ``irr`` is fixed to the track (rule 4 of :class:`Irregularity`); a random kind
    not yet realised is neither on the track nor on a wheel, and refused."""
    if irr.random:
        raise TypeError(f"a {irr.kind} is realised per instance before it is under a wheel (realise_with_sd)")
    return isinstance(irr, TrackIrregularity)


def z0_of_wheel(irregularities, travel: np.ndarray, wheel: int, offset: float) -> np.ndarray:
    """z0 under wheelset ``wheel`` (1..4), ``offset`` behind wheelset 1, after ``travel`` [m]."""
    travel = np.asarray(travel, float)
    z = np.zeros_like(travel)
    for irr in irregularities:
        if is_track(irr):
            z = z + irr.track_z0(travel - offset)
        elif irr.wheel == wheel:
            z = z + irr.wheel_z0(travel)
    return z


def breakpoints_of_wheel(irregularities, wheel: int, offset: float, travel_end: float) -> list[float]:
    """Travel distances of wheelset ``wheel`` where its z0 has a kink."""
    out: list[float] = []
    for irr in irregularities:
        if is_track(irr):
            out += [p + offset for p in irr.track_breakpoints()]
        elif irr.wheel == wheel:
            out += irr.wheel_breakpoints(travel_end)
    return sorted(b for b in out if 0 < b < travel_end)


@dataclass(frozen=True)
class DefectPassage:
    """Wheelset ``wheel`` (1..4) reaches a discrete defect after travelling ``travel_m``."""

    wheel: int
    travel_m: float
    kind: str = field(default="")


def first_defect_passages(irregularities, offsets, travel_end: float | None = None) -> list[DefectPassage]:
    """Passages of every wheel over the first discrete defect met (by any wheel).

    The first defect is the one whose first passage happens earliest; a track defect is met by
    every wheelset in turn (once each), a wheel flat by its own wheel only: once, or with
    ``travel_end`` [m] at every turn of the wheel up to that travel.
    """
    candidates = []
    for irr in irregularities:
        if not irr.discrete:
            continue
        if is_track(irr):
            passages = [DefectPassage(j + 1, irr.reference_m + off, irr.kind) for j, off in enumerate(offsets)]
        else:
            turns = irr.passages_m(travel_end) if travel_end is not None else [irr.reference_m]
            passages = [DefectPassage(irr.wheel, t, irr.kind) for t in turns or [irr.reference_m]]
        candidates.append(passages)
    if not candidates:
        return []
    return min(candidates, key=lambda ps: min(p.travel_m for p in ps))


def last_defect_travel(irregularities) -> float | None:
    """Travel of wheelset 1 (or of the flat's wheel) to the last discrete defect's first passage
    (a wheel flat's: the last of its counted ``passages``)."""
    ends = [irr.position_m if is_track(irr) else irr.passages_m(None)[-1] for irr in irregularities if irr.discrete]
    return max(ends) if ends else None

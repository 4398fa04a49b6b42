"""Parameter objects of the VICT model (Zhai & Cai 1997), with validation and presets.

SI units throughout (m, kg, s, N); vertical displacements are positive downward. Names follow
the paper's symbols. Presets are data (``vict_mc/presets/*.toml``), not code. Values outside
the range the model is used for (a speed of 2000 km/h, a stiffness in kN/m) are refused:
:data:`PLAUSIBLE`.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field, fields
from functools import cache
from importlib import resources
from types import MappingProxyType
from typing import Any

from ..errors import ParameterError

G_ACC = 9.81
"""Gravitational acceleration [m/s^2]: the package's one value of g (the model, the kernel, the
reference, the benchmarks' steps and the accelerations reported in g all use it)."""


def require(cond: bool, key: str, message: str) -> None:
    """Raise :class:`ParameterError` naming ``key`` (a dotted study path) with ``message``
    unless ``cond``: the one validation step every parameter class uses."""
    if not cond:
        raise ParameterError(key, message)


def _check_positive(obj: Any, section: str, names: tuple[str, ...], allow_zero=()) -> None:
    """Every named attribute must be a finite number > 0 (>= 0 for those in ``allow_zero``)."""
    for name in names:
        value = getattr(obj, name)
        key = f"{section}.{name}"
        require(
            isinstance(value, int | float) and not isinstance(value, bool),
            key,
            f"expected a number, got {value!r}",
        )
        require(math.isfinite(value), key, f"expected a finite number, got {value!r}")
        if name in allow_zero:
            require(value >= 0, key, f"expected a value >= 0, got {value!r}")
        else:
            require(value > 0, key, f"expected a value > 0, got {value!r}")


@dataclass(frozen=True)
class Bound:
    """The plausible range of one input: ``lo <= x <= hi`` (``lo < x`` if ``lo_open``), in ``unit``.

    A value outside is refused as a likely mistake (a unit slip, a typo), not because the model
    could not compute it: these are the inputs the model is used for. ``typical`` is a
    reference value (the preset's or the paper's); ``hints`` are (factor, unit) pairs of the
    likely unit slips: a refused value x with ``x * factor`` in range gets "did you mean
    x * factor <unit> = x <hint unit>?". ``zero_ok``: 0 is accepted too (a term switched off,
    ``track.Kw = 0``); ``magnitude``: the range is of |x| (a step's height has a sign).
    """

    lo: float
    hi: float
    unit: str
    typical: float
    why: str
    lo_open: bool = False
    zero_ok: bool = False
    magnitude: bool = False
    symbol: str = ""
    """How the message names the value ("2α"); default: the key's last part."""
    hints: tuple[tuple[float, str], ...] = ()

    @classmethod
    def around(cls, typical: float, unit: str, why: str, factor: float = 100.0, **kw: Any) -> Bound:
        """The range ``typical / factor .. typical * factor``."""
        return cls(typical / factor, typical * factor, unit, typical, why, **kw)

    def contains(self, value: float) -> bool:
        """Whether ``value`` (a finite number, in ``unit``) lies in the range."""
        x = abs(value) if self.magnitude else value
        if self.zero_ok and x == 0:
            return True
        above = x > self.lo if self.lo_open else x >= self.lo
        return above and x <= self.hi

    def check(self, key: str, value: float) -> None:
        """Raise ParameterError(key, ...) unless ``value`` (a finite number) is in range."""
        if not self.contains(value):
            raise ParameterError(key, self.message(key, value))

    def message(self, key: str, value: float) -> str:
        """ "<name> = <value>: expected <range> <unit>", with the unit slips that fit (if any)."""
        name = key.rsplit(".", 1)[-1]
        label = self.symbol or (f"|{name}|" if self.magnitude else name)
        lower = f"{self.lo:.4g} {'<' if self.lo_open else '<='} "
        zero = " (or 0)" if self.zero_ok else ""
        unit = f" {self.unit}" if self.unit else ""
        return f"{name} = {value:.6g}: expected {lower}{label} <= {self.hi:.4g}{unit}{zero}{self._hint(value)}"

    def _hint(self, value: float) -> str:
        """The suffix " (did you mean ...?)" for the unit slips that would put ``value`` in range."""
        fits = [(f, u) for f, u in self.hints if self.contains(value * f)]
        fits.sort(key=lambda h: abs(math.log(abs(value * h[0]) / self.typical)))
        guesses = [f"{value * f:.4g} {self.unit} = {value:.6g} {u}" for f, u in fits]
        return f" (did you mean {' or '.join(guesses)}?)" if guesses else ""


_MM = ((1e-3, "mm"),)
_TONNES = ((1e3, "t"),)
_INERTIA = ((1e3, "t m^2"),)
_STIFF = ((1e3, "kN/m"), (1e6, "MN/m"))
_DAMP = ((1e3, "kN s/m"),)
_SCALE = "within a factor 100 of the Table 2 value"

PLAUSIBLE: dict[str, Bound] = {
    # Speed: service speeds reach about 350 km/h, and models of this kind are used up to
    # high-speed rail (studies/zhai1997/fig07 runs to 250 km/h). A speed in m/s lies inside
    # the range and cannot be told apart; 2000 or 1e300 cannot be meant.
    "vehicle.speed_kmh": Bound(0.0, 400.0, "km/h", 80.0, "highest service speeds", lo_open=True),
    # Masses, inertias, suspension: a factor 100 either side of the C62A's (Table 2) spans
    # trams to heavy-haul wagons and locomotives (the studies sweep Mw 500-9500 kg); the
    # likely slip is tonnes for kilograms, kN/m or MN/m for N/m.
    "vehicle.Mc": Bound.around(7.7e4, "kg", f"car body mass, {_SCALE}", hints=_TONNES),
    "vehicle.Jc": Bound.around(1.2e6, "kg m^2", f"car body pitch inertia, {_SCALE}", hints=_INERTIA),
    "vehicle.Mt": Bound.around(1.1e3, "kg", f"bogie mass, {_SCALE}", hints=_TONNES),
    "vehicle.Jt": Bound.around(760.0, "kg m^2", f"bogie pitch inertia, {_SCALE}", hints=_INERTIA),
    "vehicle.Mw": Bound.around(1.2e3, "kg", f"wheelset mass, {_SCALE}", hints=_TONNES),
    "vehicle.Ks1": Bound.around(2.14e6, "N/m", f"primary stiffness, {_SCALE}", hints=_STIFF),
    "vehicle.Cs1": Bound.around(4.9e4, "N s/m", f"primary damping, {_SCALE}", hints=_DAMP),
    "vehicle.Ks2": Bound.around(5.32e6, "N/m", f"secondary stiffness, {_SCALE}", hints=_STIFF),
    "vehicle.Cs2": Bound.around(7.0e4, "N s/m", f"secondary damping, {_SCALE}", hints=_DAMP),
    # Vehicle geometry: a factor 10 either side of the C62A's (bogie wheelbases are 1.8-3 m,
    # bogie centres 6-20 m apart); the likely slip is millimetres.
    "vehicle.lc": Bound.around(4.35, "m", "half bogie-centre distance, factor 10", factor=10.0, hints=_MM),
    "vehicle.lt": Bound.around(0.875, "m", "half wheelbase, factor 10", factor=10.0, hints=_MM),
    # Track: stiffnesses, dampings and masses a factor 100 either side of Table 2 (the pad
    # stiffness study sweeps 1e7-1e9 N/m, damaged pads are 0.05 Kp); rail mass and spacing
    # closer, from what rails and sleepers are.
    "track.m": Bound.around(51.5, "kg/m", "rail mass per metre, factor 10 (rails are 30-75 kg/m)", factor=10.0),
    "track.EI": Bound.around(4.2e6, "N m^2", f"rail bending stiffness, {_SCALE}", hints=((1e3, "kN m^2"),)),
    "track.spacing_m": Bound(
        0.2, 2.0, "m", 0.545, "sleepers lie 0.5-0.75 m apart in service", hints=((1e-2, "cm"), *_MM)
    ),
    "track.Ms": Bound.around(237.0, "kg", f"sleeper mass per rail seat, {_SCALE}", hints=_TONNES),
    "track.Mb": Bound.around(683.0, "kg", f"ballast mass per rail seat, {_SCALE}", hints=_TONNES),
    "track.Kp": Bound.around(1.2e8, "N/m", f"pad stiffness, {_SCALE}", hints=_STIFF),
    "track.Cp": Bound.around(1.24e5, "N s/m", f"pad damping, {_SCALE}", hints=_DAMP),
    "track.Kb": Bound.around(2.4e8, "N/m", f"ballast stiffness, {_SCALE}", hints=_STIFF),
    "track.Cb": Bound.around(5.88e4, "N s/m", f"ballast damping, {_SCALE}", hints=_DAMP),
    "track.Kf": Bound.around(6.5e7, "N/m", f"subgrade stiffness, {_SCALE}", hints=_STIFF),
    "track.Cf": Bound.around(3.12e4, "N s/m", f"subgrade damping, {_SCALE}", hints=_DAMP),
    "track.Kw": Bound.around(7.84e7, "N/m", f"ballast shear stiffness, {_SCALE}; 0: none", zero_ok=True, hints=_STIFF),
    "track.Cw": Bound.around(8.0e4, "N s/m", f"ballast shear damping, {_SCALE}; 0: none", zero_ok=True, hints=_DAMP),
    # Ballast density (vict_mc.model.fields): ballast in track is 1500-2200 kg/m^3 (the studies sweep
    # 1500-2100 and sample 1800 +- 120); the likely slip is t/m^3.
    "track.ballast_density_kg_m3": Bound(1000.0, 3000.0, "kg/m^3", 1800.0, "ballast in track", hints=((1e3, "t/m^3"),)),
    # Wheel radius: railway wheels are 0.6-1.25 m in diameter; 0.1-1 m also admits small
    # test-rig wheels. The likely slip is millimetres (or the diameter, which stays in range).
    "contact.R": Bound(0.1, 1.0, "m", 0.42, "railway wheel radii 0.3-0.63 m", hints=_MM),
}
"""Plausibility bounds of the parameter inputs, by dotted key (irregularities:
:data:`vict_mc.model.irregularity.PLAUSIBLE`). Checked by the dataclasses after their basic checks
(a finite number, > 0), so every construction refuses a value out of range with a
:class:`ParameterError` naming the key, the range and, where obvious, the unit slip."""


def _check_plausible(obj: Any, section: str) -> None:
    """Check every attribute of ``obj`` that has a bound ``section.<name>`` in PLAUSIBLE."""
    for f in fields(obj):
        bound = PLAUSIBLE.get(f"{section}.{f.name}")
        if bound is not None:
            bound.check(f"{section}.{f.name}", getattr(obj, f.name))


@cache
def _presets(kind: str) -> dict[str, dict[str, Any]]:
    text = resources.files("vict_mc.presets").joinpath(f"{kind}.toml").read_text()
    return tomllib.loads(text)


def preset_names(kind: str) -> list[str]:
    """Names of the presets of ``kind`` ("vehicles" or "tracks")."""
    return sorted(_presets(kind))


def preset_values(kind: str, name: str) -> dict[str, Any]:
    """The parameter values of one preset (without its description)."""
    table = _presets(kind)
    if name not in table:
        raise ParameterError("preset", f"unknown {kind[:-1]} preset {name!r}; known: {sorted(table)}")
    return {k: v for k, v in table[name].items() if k != "description"}


@dataclass(frozen=True)
class Vehicle:
    """The 10-DOF vehicle (car body, two bogies, four wheelsets), whole-car values.

    The model carries one rail, so it uses half of each mass and inertia (``half()``) while the
    suspension constants are per side as given.
    """

    Mc: float
    """Car body mass, whole car [kg]."""
    Jc: float
    """Car body pitch inertia, whole car [kg m^2]."""
    Mt: float
    """Bogie frame mass, one bogie [kg]."""
    Jt: float
    """Bogie pitch inertia, one bogie [kg m^2]."""
    Mw: float
    """Wheelset (unsprung) mass per axle [kg]."""
    Ks1: float
    """Primary suspension stiffness per wheelset side [N/m]."""
    Cs1: float
    """Primary suspension damping per wheelset side [N s/m]."""
    Ks2: float
    """Secondary suspension stiffness per bogie side [N/m]."""
    Cs2: float
    """Secondary suspension damping per bogie side [N s/m]."""
    lc: float
    """Half distance between bogie centres [m]."""
    lt: float
    """Half bogie wheelbase [m]."""
    speed_kmh: float = 80.0
    """Running speed [km/h]."""
    length_m: float | None = None
    """Length over couplers [m], for the spacing of the cars of a train (:func:`consist_offsets`);
    None: not known (a train then needs it, or the gap to the next car, from the study)."""

    def __post_init__(self) -> None:
        names = tuple(f.name for f in fields(self) if f.name != "length_m" or self.length_m is not None)
        _check_positive(self, "vehicle", names)
        _check_plausible(self, "vehicle")
        require(self.lc > self.lt, "vehicle.lc", f"expected lc > lt ({self.lt}), got {self.lc}")

    @property
    def v(self) -> float:
        """Speed [m/s]."""
        return self.speed_kmh / 3.6

    @property
    def P0(self) -> float:
        """Static wheel load [N]: (Mc/8 + Mt/4 + Mw/2) g."""
        return (self.Mc / 8 + self.Mt / 4 + self.Mw / 2) * G_ACC

    @property
    def wheel_offsets(self) -> tuple[float, float, float, float]:
        """Distance of wheelsets 1..4 behind wheelset 1 [m]."""
        a, c = 2 * self.lt, 2 * self.lc
        return (0.0, a, c, c + a)

    @property
    def length(self) -> float:
        """Distance from the first to the last wheelset [m]."""
        return 2 * self.lc + 2 * self.lt


BY_SLEEPER = MappingProxyType({"per_sleeper": True})
"""Field metadata: a [track] value that a study may make a per-sleeper field (vict_mc.model.fields)."""


@dataclass(frozen=True)
class Track:
    """Ballasted track per rail seat (Table 2 of the paper); nominal, uniform values.

    Per-sleeper scatter lives in :class:`vict_mc.model.track.Supports`.
    """

    m: float
    """Rail mass per unit length [kg/m]."""
    EI: float
    """Rail bending stiffness [N m^2]."""
    spacing_m: float = field(metadata=BY_SLEEPER)
    """Nominal sleeper spacing [m]."""
    Ms: float = field(metadata=BY_SLEEPER)
    """Sleeper mass per rail seat [kg]."""
    Mb: float = field(metadata=BY_SLEEPER)
    """Vibrating ballast mass per rail seat [kg]."""
    Kp: float = field(metadata=BY_SLEEPER)
    """Rail pad stiffness [N/m]."""
    Cp: float = field(metadata=BY_SLEEPER)
    """Rail pad damping [N s/m]."""
    Kb: float = field(metadata=BY_SLEEPER)
    """Ballast stiffness [N/m]."""
    Cb: float = field(metadata=BY_SLEEPER)
    """Ballast damping [N s/m]."""
    Kf: float = field(metadata=BY_SLEEPER)
    """Subgrade stiffness [N/m]."""
    Cf: float = field(metadata=BY_SLEEPER)
    """Subgrade damping [N s/m]."""
    Kw: float
    """Ballast shear stiffness between neighbouring ballast masses [N/m]."""
    Cw: float
    """Ballast shear damping between neighbouring ballast masses [N s/m]."""

    def __post_init__(self) -> None:
        _check_positive(self, "track", tuple(f.name for f in fields(self)), allow_zero=("Kw", "Cw"))
        _check_plausible(self, "track")


@dataclass(frozen=True)
class Contact:
    """Nonlinear Hertz wheel/rail contact, P = (dZ/G)^(3/2)."""

    R: float = 0.42
    """Wheel radius [m]."""
    tread: str = "conical"
    """Tread profile: "conical" or "worn" (selects the Hertz constant G)."""

    def __post_init__(self) -> None:
        _check_positive(self, "contact", ("R",))
        _check_plausible(self, "contact")
        require(
            self.tread in _G_COEFFS,
            "contact.tread",
            f"expected one of {sorted(_G_COEFFS)}, got {self.tread!r}",
        )

    @property
    def G(self) -> float:
        """Hertz contact constant [m/N^(2/3)]: 4.57 R^-0.149 e-8 (conical), 3.86 R^-0.115 e-8."""
        a, b = _G_COEFFS[self.tread]
        return a * self.R**b * 1e-8


_G_COEFFS = {"conical": (4.57, -0.149), "worn": (3.86, -0.115)}


KERNELS = ("auto", "portable", "vector")
"""``solver.kernel``: "vector" (vecops.bc's fused 512-bit loops, x86-64 only), "portable" (plain
Taichi loops, any CPU Taichi runs on) or "auto" (vector where it links, else portable)."""


KERNEL_ENV = "VICT_MC_KERNEL"
"""Environment variable: what ``solver.kernel = "auto"`` means in this process ("portable" or
"vector"; unset or "auto": the vector kernel where its bitcode links, else the portable one)."""


def kernel_from_env() -> str:
    """The validated value of :data:`KERNEL_ENV` ("auto" where unset or empty)."""
    import os

    value = os.environ.get(KERNEL_ENV, "").strip() or "auto"
    check_choice(KERNEL_ENV, value, KERNELS)
    return value


def check_choice(key: str, value: Any, allowed: tuple[str, ...]) -> None:
    """Raise ParameterError(key, ...) unless ``value`` is one of ``allowed``: "expected one of
    'a', 'b', got 'x'", with "; did you mean 'a'?" for a near miss."""
    if value in allowed:
        return
    close = difflib.get_close_matches(str(value), allowed, n=1, cutoff=0.5) if isinstance(value, str) else []
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ParameterError(key, f"expected one of {', '.join(map(repr, allowed))}, got {value!r}{hint}")


@dataclass(frozen=True)
class Solver:
    """Time integration (Zhai's explicit scheme) and model size."""

    dt: float | None = None
    """Time step [s]; None: the smaller of ``dt_safety`` times the computed stable limit and
    ``dt_max``."""
    dt_safety: float = 0.8
    """Fraction of the computed stable step used when ``dt`` is None."""
    dt_max: float = 3.5e-5
    """Largest automatic step [s], for accuracy rather than stability: the P1 contact
    oscillation (about 1 kHz) gets >= 25 steps per period, which keeps P1 within 0.5 % of the
    converged value at a dipped joint and a wheel flat (tests/test_engine_vs_reference.py,
    reports/convergence.md)."""
    allow_unstable_dt: bool = False
    """Run a user ``dt`` above the computed stable limit instead of refusing it. Such a run
    diverges, and its instances get the status ``diverged at t = ...``: for studies of the
    scheme itself and for testing that detection, never for results."""
    hertz_load_factor: float = 4.0
    """The contact is linearised at this multiple of P0 for the stability limit (the Hertz
    spring stiffens with load; impacts of 2-3 P0 are common)."""
    modes: int | None = None
    """Number of rail modes K; None: ``modes_per_bay`` times the number of sleeper bays."""
    modes_per_bay: float = 2.0
    """Modes per sleeper bay when ``modes`` is None (P1 converges around 1.5-2: docs/model.md,
    *Choices where the paper is silent*)."""
    margin_m: float = 5.0
    """Rail modelled beyond the outer wheelsets at start and end [m] (see reports/convergence)."""
    run_distance_m: float | None = None
    """Distance travelled [m]; None: past the last discrete defect by ``after_defect_m`` or
    ``metrics.record_post_ms`` of travel, the longer (without one: 30 m, enough track for the
    force quantiles and per-sleeper statistics; 2 m on a smooth rail)."""
    after_defect_m: float = 1.0
    """Run on at least this far past the last discrete defect when ``run_distance_m`` is None
    [m]; the run goes further where ``metrics.record_post_ms`` at the speed is longer, so
    that the P1 and P2 windows are recorded (vict_mc.model.assembly.geometry)."""
    output_every: int = 10
    """Record histories every this many steps."""
    psi: float = 0.5
    """Zhai scheme parameter ψ."""
    phi: float = 0.5
    """Zhai scheme parameter φ."""
    kernel: str = "auto"
    """Which batch kernel steps the model: "auto", "portable" or "vector" (:data:`KERNELS`).
    The two agree to ~1e-12 relative on every metric, not bit for bit (FMA fusion and summation
    order: vict_mc/engine/kernels.py). "auto" takes the environment variable ``VICT_MC_KERNEL``
    where set, else the vector kernel where its bitcode links (x86-64) and the portable one
    elsewhere (arm64)."""

    def __post_init__(self) -> None:
        if self.dt is not None:
            _check_positive(self, "solver", ("dt",))
        if self.modes is not None:
            require(
                isinstance(self.modes, int) and self.modes >= 1,
                "solver.modes",
                f"expected an integer >= 1, got {self.modes!r}",
            )
        if self.run_distance_m is not None:
            _check_positive(self, "solver", ("run_distance_m",))
        _check_positive(
            self,
            "solver",
            (
                "dt_safety",
                "dt_max",
                "hertz_load_factor",
                "modes_per_bay",
                "margin_m",
                "after_defect_m",
            ),
        )
        require(
            isinstance(self.allow_unstable_dt, bool),
            "solver.allow_unstable_dt",
            f"expected true or false, got {self.allow_unstable_dt!r}",
        )
        require(self.dt_safety <= 1.0, "solver.dt_safety", f"expected <= 1, got {self.dt_safety}")
        require(
            isinstance(self.output_every, int) and self.output_every >= 1,
            "solver.output_every",
            f"expected an integer >= 1, got {self.output_every!r}",
        )
        _check_positive(self, "solver", ("psi", "phi"), allow_zero=("psi", "phi"))
        check_choice("solver.kernel", self.kernel, KERNELS)


@dataclass(frozen=True)
class MetricOptions:
    """How the summary metrics are taken (see vict_mc.engine.metrics); study section ``[metrics]``.

    Times are relative to the moment the wheel reaches the defect's reference point (the
    kink of a dipped joint, the wheel's first touch of a step's corner, the edge of a step down,
    the centre of a wheel flat).
    """

    p1_window_ms: tuple[float, float] = (0.0, 2.0)
    """P1 = the first contact peak of the raw force in this window [ms] (vict_mc.engine.metrics)."""
    p1_peak_prominence: float = 0.05
    """P1 is the first local maximum above P0 in ``p1_window_ms`` whose prominence is at least
    this fraction of the largest prominence among those maxima (vict_mc.engine.metrics); 1 takes the
    most prominent one."""
    p2_window_ms: tuple[float, float] = (0.0, 20.0)
    """P2 = max of the low-pass filtered force in this window [ms]."""
    p2_cutoff_hz: float = 100.0
    """Cut-off of the zero-phase Butterworth low-pass filter used for P2 [Hz]."""
    p2_filter_order: int = 4
    """Order of the Butterworth filter (applied forward and backward)."""
    record_pre_ms: float = 30.0
    """Force recorded at full rate from this long before the reference time [ms]."""
    record_post_ms: float = 40.0
    """... until this long after it [ms] (must cover both windows)."""
    monitor_half_width_m: float = 1.0
    """Track responses (rail, sleeper, ballast accelerations, deflection, support forces) are
    monitored at the sleepers within this distance of the first discrete defect; without one,
    at the sleepers wheelset 1 runs over [m]."""

    def __post_init__(self) -> None:
        for name in ("p1_window_ms", "p2_window_ms"):
            window = getattr(self, name)
            require(len(window) == 2, f"metrics.{name}", f"expected [start, end], got {list(window)}")
            lo, hi = window
            require(
                lo < hi,
                f"metrics.{name}",
                f"expected [start, end] with start < end, got {[lo, hi]}",
            )
        _check_positive(
            self,
            "metrics",
            ("p2_cutoff_hz", "record_pre_ms", "record_post_ms", "monitor_half_width_m", "p1_peak_prominence"),
        )
        require(
            0.0 < self.p1_peak_prominence <= 1.0,
            "metrics.p1_peak_prominence",
            f"expected a fraction in (0, 1], got {self.p1_peak_prominence!r}",
        )
        require(
            isinstance(self.p2_filter_order, int) and self.p2_filter_order >= 1,
            "metrics.p2_filter_order",
            f"expected an integer >= 1, got {self.p2_filter_order!r}",
        )
        end = max(self.p1_window_ms[1], self.p2_window_ms[1])
        require(
            end <= self.record_post_ms,
            "metrics.record_post_ms",
            f"must cover the windows' end ({end} ms), got {self.record_post_ms}",
        )
        start = min(self.p1_window_ms[0], self.p2_window_ms[0])
        require(
            -start <= self.record_pre_ms,
            "metrics.record_pre_ms",
            f"must cover the windows' start ({start} ms), got {self.record_pre_ms}",
        )


@dataclass(frozen=True)
class Histories:
    """Which decimated histories to keep (wheel/rail forces are always kept)."""

    enabled: bool = False
    """Also record vehicle accelerations and track responses at ``probes_m``."""
    probes_m: tuple[float, ...] = ()
    """Probe positions, as distance ahead of wheelset 1's start [m]; rail displacement and
    acceleration there, and sleeper/ballast accelerations at the nearest sleeper. Empty: at
    the first discrete defect (or half-way along the run)."""


def vehicle_preset(name: str, **overrides: Any) -> Vehicle:
    """A :class:`Vehicle` from a preset (``"C62A"``), with keyword overrides."""
    return Vehicle(**(preset_values("vehicles", name) | overrides))


def track_preset(name: str, **overrides: Any) -> Track:
    """A :class:`Track` from a preset (``"zhai1997"``), with keyword overrides."""
    return Track(**(preset_values("tracks", name) | overrides))


@dataclass(frozen=True)
class Case:
    """Everything one instance needs: the deterministic definition of a simulation.

    ``supports`` (a :class:`vict_mc.model.track.Supports`) overrides the uniform sleeper layout built
    from ``track``; ``irregularities`` are objects of :mod:`vict_mc.model.irregularity`.
    """

    vehicle: Vehicle
    track: Track
    contact: Contact = field(default_factory=Contact)
    solver: Solver = field(default_factory=Solver)
    irregularities: tuple = ()
    supports: Any = None
    metrics: MetricOptions = field(default_factory=MetricOptions)
    histories: Histories = field(default_factory=Histories)
    trailing: tuple[Vehicle, ...] = ()
    """The cars coupled behind ``vehicle``, front to back (a train; empty: one car)."""
    gaps_m: tuple[float | None, ...] = ()
    """Per car behind the first: distance from the previous car's last wheelset to its first
    [m]; None (or missing) takes it from both cars' ``length_m`` (:func:`consist_offsets`)."""

    def __post_init__(self) -> None:
        consist_offsets(self.cars, self.gaps_m)  # refuses a train whose spacing is not known

    @property
    def cars(self) -> tuple[Vehicle, ...]:
        """Every car of the train, front to back: ``vehicle`` then ``trailing``."""
        return (self.vehicle, *self.trailing)

    @property
    def wheel_offsets(self) -> tuple[float, ...]:
        """Distance of every wheelset of the train behind the first [m], 4 a car, front to back."""
        return consist_offsets(self.cars, self.gaps_m)


def car_gap(front: Vehicle, back: Vehicle, gap_m: float | None, car: int) -> float:
    """Distance from ``front``'s last wheelset to ``back``'s first [m]: ``gap_m`` if given, else
    each car's overhang beyond its end wheelsets, (length_m - length) / 2, added (cars
    symmetric about their middle). ``car`` (1-based, the back car) names the key of an error."""
    if gap_m is not None:
        require(math.isfinite(gap_m) and gap_m > 0, f"vehicle.{car}.gap_m", f"expected a gap > 0 m, got {gap_m}")
        return float(gap_m)
    for c, v in ((car - 1, front), (car, back)):
        require(v.length_m is not None, f"vehicle.{c}.length_m",
                "a train needs each car's length over couplers (length_m) or the gap_m between cars")  # fmt: skip
        require(v.length_m > v.length, f"vehicle.{c}.length_m",
                f"length over couplers {v.length_m} m must exceed the wheelsets' span {v.length:g} m")  # fmt: skip
    return (front.length_m - front.length) / 2 + (back.length_m - back.length) / 2


def consist_offsets(cars: tuple[Vehicle, ...], gaps_m: tuple[float | None, ...] = ()) -> tuple[float, ...]:
    """Distance of each wheelset of a train of ``cars`` behind its first [m], 4 a car; ``gaps_m``
    as :attr:`Case.gaps_m`. One car: its own :attr:`Vehicle.wheel_offsets`. Raises
    ParameterError for a gap that is not positive, or not known, or for cars of different speeds."""
    require(len(gaps_m) <= max(len(cars) - 1, 0), "vehicle.gap_m", f"{len(gaps_m)} gaps for {len(cars)} cars")
    out = list(cars[0].wheel_offsets)
    for c in range(1, len(cars)):
        require(cars[c].speed_kmh == cars[0].speed_kmh, f"vehicle.{c}.speed_kmh",
                f"every car runs at the train's speed {cars[0].speed_kmh} km/h, got {cars[c].speed_kmh}")  # fmt: skip
        gap = gaps_m[c - 1] if c - 1 < len(gaps_m) else None
        first = out[-1] + car_gap(cars[c - 1], cars[c], gap, c)
        out += [first + o for o in cars[c].wheel_offsets]
    return tuple(out)

"""Model assembly: from a :class:`~vict_mc.model.params.Case` to the arrays one instance needs.

Degrees of freedom, in this order (displacements positive downward):
``[Zc, βc, Zt1, βt1, Zt2, βt2, Zw1..Zw4 | q1..qK | Zs1..ZsN | Zb1..ZbN]``; a train of C cars
has its cars' ten each, front to back, before the modes (``10 C + K + 2 N``). The cars are
coupled through the track only (no coupler forces: docs/model.md states a single car's model,
and each car of a train carries its own weight on its own wheels).

This module builds the geometry (rail length, sleepers, wheel positions), the mode-shape
tables, the irregularity under each wheel at every time step, the static initial state and
the stable time step. The engine packs many :class:`Model` objects into batch arrays.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import blas, lapack
from threadpoolctl import ThreadpoolController

from . import irregularity as irr
from .params import G_ACC, Case, ParameterError
from .track import Supports, modal_stiffness, mode_shapes

N_VEH = 10
"""Vehicle DOFs a car."""
NO_DEFECT_RUN_M = 30.0
"""The default run [m] of a case whose irregularities hold no discrete defect (a random or
measured profile, corrugation): enough track for the statistics such a study reports instead
of P1 and P2 (the wheel-rail force's quantiles over some 1.3 s at 80 km/h, 0.4 s at 250 km/h,
the rail-seat peaks of 55 sleepers at 0.545 m), and more than one of the 25 m waves at the top
of the D1 band (EN 13848-6, 3-25 m) that a random profile's standard deviation is set in."""
SMOOTH_RUN_M = 2.0
"""The default run [m] of a case with no irregularity at all (a smooth rail: nothing to wait for)."""
FRONT = (1.0, -1.0, 1.0, -1.0)
"""Sign of lt in the primary spring of wheelsets 1..4 (+ front wheelset of its bogie)."""


@dataclass(frozen=True)
class HalfCar:
    """The vehicle as the one-rail model carries it: half masses, per-side suspension."""

    Mc: float
    Jc: float
    Mt: float
    Jt: float
    Mw: float
    Ks1: float
    Cs1: float
    Ks2: float
    Cs2: float
    lc: float
    lt: float

    @classmethod
    def of(cls, case: Case) -> HalfCar:
        """The case's (first) car."""
        return cls.of_vehicle(case.vehicle)

    @classmethod
    def of_vehicle(cls, v) -> HalfCar:
        """One :class:`~vict_mc.model.params.Vehicle` as the one-rail model carries it."""
        return cls(v.Mc / 2, v.Jc / 2, v.Mt / 2, v.Jt / 2, v.Mw / 2, v.Ks1, v.Cs1, v.Ks2, v.Cs2, v.lc, v.lt)

    @property
    def masses(self) -> np.ndarray:
        return np.array([self.Mc, self.Jc, self.Mt, self.Jt, self.Mt, self.Jt, *[self.Mw] * 4])


@dataclass(frozen=True, eq=False)
class Model:
    """One instance, assembled. Arrays are NumPy, SI units."""

    case: Case
    car: HalfCar
    """The first car."""
    supports: Supports
    K: int
    """Number of rail modes."""
    Y: np.ndarray
    """Mode shapes at the sleepers, (N, K)."""
    omega2: np.ndarray
    """Squared modal frequencies (EI/m)(kπ/l)^4, (K,)."""
    x_w0: np.ndarray
    """Wheelset positions on the rail at t = 0, (4 C,) for C cars [m]."""
    v: float
    G: float
    P0: float
    """The first car's static wheel load [N] (every car's: :attr:`P0_wheels`)."""
    dt: float
    n_steps: int
    z0: np.ndarray
    """Irregularity under each wheel at t_n = n dt, (4 C, n_steps + 1) [m]."""
    X0: np.ndarray
    """Static initial state (ndof,)."""
    passages: tuple
    """Passages of each wheel over the first discrete defect (irregularity.DefectPassage)."""
    window_start: np.ndarray
    """First step of each wheel's full-rate force window, (4 C,); -1: no window."""
    window_len: int
    monitor: tuple[int, int]
    """Sleeper index range [i0, i1) whose responses enter the metrics."""
    probes_x: np.ndarray
    """History probe positions on the rail [m], (P,)."""
    cars: tuple[HalfCar, ...] = ()
    """Every car of the train, front to back (``car`` first); empty: ``(car,)``."""

    def __post_init__(self) -> None:
        if not self.cars:
            object.__setattr__(self, "cars", (self.car,))

    @property
    def n_cars(self) -> int:
        """Cars of the train (C)."""
        return len(self.cars)

    @property
    def P0_wheels(self) -> np.ndarray:
        """Static load of every wheel, its own car's P0, (4 C,) [N]."""
        return np.repeat([v.P0 for v in self.case.cars], 4)

    def wheel_P0(self, wheel: int) -> float:
        """Static load of wheel ``wheel`` (1..4 C): its own car's P0 [N]."""
        return self.P0 if self.n_cars == 1 else float(self.P0_wheels[wheel - 1])

    @property
    def N(self) -> int:
        return self.supports.n

    @property
    def ndof(self) -> int:
        return N_VEH * self.n_cars + self.K + 2 * self.N

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.n_steps + 1) * self.dt

    def wheel_x(self, t: np.ndarray | float) -> np.ndarray:
        """Wheel positions on the rail at time(s) t, shape (4 C, ...) [m]."""
        return self.x_w0.reshape((len(self.x_w0),) + (1,) * np.ndim(t)) + self.v * np.asarray(t)

    def rail_mode_shapes(self, x: np.ndarray) -> np.ndarray:
        return mode_shapes(x, self.K, self.case.track.m, self.supports.length)

    @functools.cached_property
    def dt_stable(self) -> float:
        """The stable limit of the time step [s] (:func:`stable_step`, Hertz springs linearised at
        ``solver.hertz_load_factor`` P0). Computed on first use: the automatic dt needs only a
        check that ``dt_max / dt_safety`` is stable, unless the limit is below that."""
        sol = self.case.solver
        kH = hertz_stiffness(self.G, sol.hertz_load_factor * self.P0)
        return stable_step(*linearised_system(self, kH), sol.psi, sol.phi)


def geometry(case: Case) -> tuple[np.ndarray, float, float]:
    """Wheel start positions on the rail, run distance and the rail length needed [m].

    Track coordinates (docs/model.md, *Track coordinates*): a defect's ``position_m`` and a
    profile's abscissa are the distance ``s`` along the rail from the track origin, a fixed
    point of the track: a sleeper of the nominal grid, whose sleepers lie at
    ``s = k spacing_m`` (k an integer). Wheelset 1 starts at the origin, the train behind it.
    The origin lies the fewest whole bays plus half a bay from the rail's start (where the
    grid's first sleeper is half a bay in) that put the train's last wheelset at least
    ``margin_m`` from the rail's start, so where a defect lies in its sleeper bay depends on
    neither the train's length nor ``margin_m``.

    Without ``run_distance_m`` the run ends when the last car's first wheelset (a single
    car's wheelset 1) is past the last discrete defect by ``after_defect_m`` or by the
    distance run in ``metrics.record_post_ms``, whichever is longer: the full-rate record,
    which holds the P1 and P2 windows, ends inside the run at any speed. Without a discrete
    defect it is :data:`NO_DEFECT_RUN_M` (:data:`SMOOTH_RUN_M` without any irregularity). The rail ends
    ``margin_m`` beyond wheelset 1's final position (rounded up to whole bays). Returns
    ``(x_w0, run, need)``: wheelset start positions on the rail (4 C,), the run [m], the rail
    length needed [m].
    """
    solver, offsets = case.solver, case.wheel_offsets
    run = solver.run_distance_m
    if run is None:
        last = irr.last_defect_travel(case.irregularities)
        if last is not None:
            run = max(last + _past_defect(case) + offsets[-4], 0.5)
        else:
            run = NO_DEFECT_RUN_M if case.irregularities else SMOOTH_RUN_M
    spacing = case.track.spacing_m
    x1 = (math.ceil((solver.margin_m + offsets[-1]) / spacing - 0.5 - 1e-9) + 0.5) * spacing  # the origin
    x_w0 = x1 - np.array(offsets)
    return x_w0, run, x1 + run + solver.margin_m


def _past_defect(case: Case) -> float:
    """How far a wheelset runs past a defect for its P1 and P2 windows to be recorded [m]: the
    longer of ``after_defect_m`` and ``metrics.record_post_ms`` of travel."""
    return max(case.solver.after_defect_m, case.vehicle.v * case.metrics.record_post_ms * 1e-3)


def defect_coverage(case: Case) -> tuple[int, int, float] | None:
    """How many wheelsets meet the last discrete track defect and run past it far enough to
    record their P1 and P2 windows (``after_defect_m`` or ``metrics.record_post_ms`` of
    travel, as :func:`geometry`), out of how many, and the ``run_distance_m`` that covers
    them all [m]. None without a discrete defect, or with a wheel irregularity (a wheel
    flat meets the rail on its own wheel's turns)."""
    if any(item.discrete and not irr.is_track(item) for item in case.irregularities):
        return None
    last = irr.last_defect_travel(case.irregularities)
    if last is None:
        return None
    _, run, _ = geometry(case)
    needed = last + np.asarray(case.wheel_offsets) + _past_defect(case)  # wheelset j's travel to have passed
    return int((needed <= run + 1e-9).sum()), len(needed), float(needed.max())


def layout(case: Case) -> tuple[Supports, np.ndarray, float]:
    """Sleepers, wheel start positions and run distance of a case (see :func:`geometry`)."""
    x_w0, run, need = geometry(case)
    supports = case.supports if case.supports is not None else Supports.uniform(case.track, need)
    if supports.length < need - 1e-9:
        raise ParameterError(
            "solver.run_distance_m",
            f"the wheels would leave the modelled rail: need {need:.3f} m of rail "
            f"(margin + train + run + margin), the supports give {supports.length:.3f} m",
        )
    return supports, x_w0, run


def n_modes(case: Case, supports: Supports) -> int:
    if case.solver.modes is not None:
        return case.solver.modes
    return max(1, round(case.solver.modes_per_bay * supports.n))


def track_matrices(sup: Supports, Y: np.ndarray, omega2: np.ndarray, Kb: np.ndarray | None = None):
    """Mass (diagonal), damping and stiffness of the track alone, DOFs [q | Zs | Zb].

    ``Kb`` overrides the ballast stiffness (a voided sleeper off the ballast has none)."""
    N, K = Y.shape
    n = K + 2 * N
    iq, i_s, ib = np.arange(K), K + np.arange(N), K + N + np.arange(N)
    Mdiag = np.concatenate([np.ones(K), sup.Ms, sup.Mb])
    Kt, Ct = np.zeros((n, n)), np.zeros((n, n))
    Kt[iq, iq] = omega2
    kb = sup.Kb if Kb is None else Kb
    for mat, pad, bal, sub, shear in (
        (Kt, sup.Kp, kb, sup.Kf, sup.Kw),
        (Ct, sup.Cp, sup.Cb, sup.Cf, sup.Cw),
    ):
        # pad: e = Y_i·q - Zs_i (blocks by slices, not np.ix_: reports/performance_log.md)
        q, zs = slice(0, K), slice(K, K + N)
        mat[q, q] += Y.T @ (pad[:, None] * Y)
        mat[q, zs] -= Y.T * pad
        mat[zs, q] -= (Y.T * pad).T
        mat[i_s, i_s] += pad
        # ballast: e = Zs_i - Zb_i
        mat[i_s, i_s] += bal
        mat[ib, ib] += bal
        mat[i_s, ib] -= bal
        mat[ib, i_s] -= bal
        # subgrade, and shear to both neighbours (a missing neighbour is fixed)
        mat[ib, ib] += sub + 2 * shear
        mat[ib[:-1], ib[1:]] -= shear
        mat[ib[1:], ib[:-1]] -= shear
    return Mdiag, Ct, Kt


def vehicle_matrices(car: HalfCar):
    """Damping and stiffness of one car's suspensions, its DOFs only (10 x 10)."""
    Kv, Cv = np.zeros((N_VEH, N_VEH)), np.zeros((N_VEH, N_VEH))
    springs = []
    for i, s in enumerate((1.0, -1.0)):  # secondary: e = Zc ± lc βc - Zti
        g = np.zeros(N_VEH)
        g[0], g[1], g[2 + 2 * i] = 1.0, s * car.lc, -1.0
        springs.append((g, car.Ks2, car.Cs2))
    for j in range(4):  # primary: e = Zti ± lt βti - Zwj
        g = np.zeros(N_VEH)
        b = j // 2
        g[2 + 2 * b], g[3 + 2 * b], g[6 + j] = 1.0, FRONT[j] * car.lt, -1.0
        springs.append((g, car.Ks1, car.Cs1))
    for g, k, c in springs:
        Kv += k * np.outer(g, g)
        Cv += c * np.outer(g, g)
    return Cv, Kv


def linearised_system(model: Model, hertz_stiffness: float):
    """(M diagonal, C, K) of the whole system with Hertz springs of ``hertz_stiffness`` at t=0."""
    Yw = model.rail_mode_shapes(model.x_w0)
    return _linear_system(model.cars, model.supports, model.Y, model.omega2, Yw, hertz_stiffness)


def _linear_system(cars, sup: Supports, Y: np.ndarray, omega2: np.ndarray, Yw: np.ndarray, kH, track=None):
    """``cars``: the train's HalfCars (one HalfCar: a single car); ``Yw`` (4 C, K); ``kH`` the
    Hertz stiffness of every wheel, a number or one a car [N/m]; ``track``:
    :func:`track_matrices` of (sup, Y, omega2), if computed already."""
    cars = (cars,) if isinstance(cars, HalfCar) else tuple(cars)
    kH = np.broadcast_to(np.asarray(kH, float), (len(cars),))
    K, N, nv = Y.shape[1], sup.n, N_VEH * len(cars)
    n = nv + K + 2 * N
    Mt, Ct, Kt = track_matrices(sup, Y, omega2) if track is None else track
    M = np.concatenate([*(car.masses for car in cars), Mt])
    C, Kmat = np.zeros((n, n)), np.zeros((n, n))
    for c, car in enumerate(cars):
        Cv, Kv = vehicle_matrices(car)
        v = slice(N_VEH * c, N_VEH * (c + 1))
        C[v, v], Kmat[v, v] = Cv, Kv
    C[nv:, nv:], Kmat[nv:, nv:] = Ct, Kt
    for c in range(len(cars)):
        # the wheels' and the modes' DOFs, the only ones a Hertz spring couples (the last car's: one slice)
        last = c == len(cars) - 1
        wq = slice(nv - 4, nv + K) if last else np.r_[N_VEH * c + 6 : N_VEH * c + 10, nv : nv + K]
        for j in range(4):  # e = Zwj - Yw_j·q
            g = np.zeros(4 + K)
            g[j] = 1.0
            g[4:] = -Yw[4 * c + j]
            Kmat[(wq, wq) if last else np.ix_(wq, wq)] += kH[c] * np.outer(g, g)
    return M, C, Kmat


def hertz_stiffness(G: float, P: float) -> float:
    """dP/dδ of P = (δ/G)^(3/2) at load P: 1.5 P^(1/3) / G [N/m]."""
    return 1.5 * P ** (1.0 / 3.0) / G


def stable_step(M: np.ndarray, C: np.ndarray, K: np.ndarray, psi: float = 0.5, phi: float = 0.5) -> float:
    """Largest stable step of Zhai's scheme for M Ẍ + C Ẋ + K X = 0 [s].

    The scheme's amplification matrix has the eigenvalue -1 exactly when
    M - (ψ - φ/2) dt² K - (1/2 + φ) dt C is singular (substitute X, V, A_{n-1} each changing
    sign per step into the update formulas). That matrix is positive definite at dt = 0 and
    decreases with dt, so the limit is the first dt at which its Cholesky factorisation fails:
    found by bisection. With damping this lies well below 2/ω_max (docs/model.md, *Time integration*); tests check
    it against the spectral radius of the amplification matrix.
    """
    return _limit(*_stability_pencil(M, C, K, psi, phi))


def _limit(a: float, b: float, Ks: np.ndarray, Cs: np.ndarray, shortcuts: bool = True) -> float:
    """stable_step's bisection on the pencil of :func:`_stability_pencil`.

    ``shortcuts=False`` factorises at every midpoint; the default answers most midpoints from
    earlier factorisations (:class:`_Definiteness`) and returns the same limit, bit for bit.
    """
    definite = _Definiteness(a, b, Ks, Cs, shortcuts)
    # an upper bracket: the largest diagonal entry is a lower bound of the largest eigenvalue
    hi = 1.0 / math.sqrt(max(a * np.max(np.diag(Ks)), b * b * np.max(np.diag(Cs)) ** 2, 1e-300))
    while definite(hi):
        hi *= 2.0

    lo = 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if definite(mid) else (lo, mid)
        if hi - lo < 1e-5 * hi:  # 1e-5 of the limit: far finer than any safety factor
            break
    return lo


class _Definiteness:
    """Whether A(dt) = I - a dt² Ks - b dt Cs is positive definite, factorising as seldom as the
    bisection allows (``shortcuts=False``: at every call).

    With a, b >= 0 and Ks, Cs semi-definite (a passive system's are), A decreases with dt, so a
    factorisation at dt answers for every dt below it (definite) or above it (not). And a vector
    v with vᵀ A(dt) v <= 0 shows A(dt) not definite, for every dt past the root of that
    quadratic in dt: with unit vectors before the first factorisation, then with v from a few
    inverse iterations with each successful factorisation (close to the eigenvector of the
    smallest eigenvalue, so the root is an upper bound of the limit, the closer the closer dt).
    A factorisation just below that bound then usually brackets the limit within PROBE, and the
    bisection's later midpoints need none: 8 factorisations instead of 18, on average over the
    studies' models. Midpoints between the bounds still factorise, so the answers, and the
    limit, are those of a factorisation at every call (tests/test_engine_physics.py).
    """

    PROBE = 2e-6  # relative distance below the Rayleigh bound of the extra factorisation
    ITERATIONS = 3  # inverse iterations a factorisation (more save factorisations, not time:
    # benchmarks/stable_step.py)

    def __init__(self, a: float, b: float, Ks: np.ndarray, Cs: np.ndarray, shortcuts: bool = True):
        self.a, self.b, self.Ks, self.Cs = a, b, Ks, Cs
        self.work = np.empty(Ks.shape, order="F")
        self.shortcuts = shortcuts and a >= 0 and b >= 0
        self.yes, self.no = 0.0, math.inf  # definite at and below yes, not at and above no
        if self.shortcuts:  # the unit vectors' quadratics: 1 - a dt² Ks_ii - b dt Cs_ii
            self.no = float(np.min(self._root(np.diag(Ks), np.diag(Cs))))
        self.v = np.ones(len(Ks))
        self.factorisations = 0

    def __call__(self, dt: float, probe: bool = True) -> bool:
        if self.shortcuts and dt <= self.yes:
            return True
        if self.shortcuts and dt >= self.no:
            return False
        self.factorisations += 1
        ok = _definite(self.a, self.b, self.Ks, self.Cs, dt, self.work)
        if self.shortcuts and not ok:
            self.no = dt
        elif self.shortcuts:
            self.yes = dt
            self.no = min(self.no, self._rayleigh_bound())
            near = self.no * (1.0 - self.PROBE)
            if probe and near > self.yes:
                self(near, probe=False)  # (it overwrites the factor: nothing needs it any more)
        return ok

    def _rayleigh_bound(self) -> float:
        """Root of vᵀ A(dt) v for v from inverse iterations with the factor in ``work``."""
        v, L = self.v, self.work
        for _ in range(self.ITERATIONS):  # v <- A⁻¹ v with A = L Lᵀ (dtrsv: half of dpotrs' time)
            v = blas.dtrsv(L, blas.dtrsv(L, v, lower=1), lower=1, trans=1)
            v /= np.linalg.norm(v)
        self.v = v
        return float(self._root(v @ (self.Ks @ v), v @ (self.Cs @ v)))

    def _root(self, kv, cv):
        """Where 1 - a dt² kv - b dt cv turns negative (inf where it never does), a hair above,
        clear of the rounding in kv and cv."""
        den = self.b * cv + np.sqrt((self.b * cv) ** 2 + 4.0 * self.a * kv)
        with np.errstate(divide="ignore"):
            return np.where(den > 0, 2.0 / den, np.inf) * (1.0 + 1e-9)


def _stability_pencil(M, C, K, psi: float, phi: float):
    """a, b and the mass-scaled Ks, Cs of the matrix I - a dt² Ks - b dt Cs (see stable_step),
    Ks and Cs in Fortran order (see :func:`_definite`)."""
    Mh = 1.0 / np.sqrt(M)
    return psi - phi / 2, 0.5 + phi, np.asfortranarray(Mh[:, None] * K * Mh), np.asfortranarray(Mh[:, None] * C * Mh)


def _definite(a: float, b: float, Ks: np.ndarray, Cs: np.ndarray, dt: float, work: np.ndarray | None = None) -> bool:
    """Whether I - a dt² Ks - b dt Cs is positive definite: its Cholesky factorisation succeeds.

    LAPACK's dpotrf in place in ``work`` (Fortran order, reused by the bisection): half the time
    of ``np.linalg.cholesky``, which copies and raises. Ks and Cs in Fortran order too (as
    :func:`_stability_pencil` gives them), so that filling ``work`` is a straight copy.
    """
    n = len(Ks)
    A = np.empty((n, n), order="F") if work is None else work
    np.multiply(Ks, -(a * dt * dt), out=A)
    A -= (b * dt) * Cs
    A.ravel(order="K")[:: n + 1] += 1.0  # the diagonal (a view: A is contiguous)
    _, info = lapack.dpotrf(A, lower=1, clean=0, overwrite_a=1)
    return info == 0


def amplification_matrix(M, C, K, dt: float, psi: float = 0.5, phi: float = 0.5) -> np.ndarray:
    """The matrix T of (X, V, A_{n-1})_{n+1} = T (X, V, A_{n-1})_n for the linear system."""
    n = len(M)
    D, E = -K / M[:, None], -C / M[:, None]
    eye = np.eye(n)
    c1, c2 = (0.5 + psi) * dt * dt, (1 + phi) * dt
    return np.block(
        [
            [eye + c1 * D, dt * eye + c1 * E, -psi * dt * dt * eye],
            [c2 * D, eye + c2 * E, -phi * dt * eye],
            [D, E, np.zeros((n, n))],
        ]
    )


def static_track(sup: Supports, Y: np.ndarray, omega2: np.ndarray, f: np.ndarray, track=None) -> np.ndarray:
    """Static track displacements [q | Zs | Zb] under modal loads f.

    A voided sleeper (gap > 0) takes ballast force Kb (Zs - Zb - gap) only while
    Zs - Zb > gap: the contact set is found by iterating linear solves until it repeats.
    ``track``: :func:`track_matrices` of (sup, Y, omega2), if computed already (the stiffness
    while every sleeper bears on the ballast).
    """
    K, N = Y.shape[1], sup.n
    voided = sup.gap > 0
    active = np.zeros(N, dtype=bool)
    for _ in range(N + 2):
        off = voided & ~active
        if track is not None and not off.any():
            Kt = track[2]
        else:
            _, _, Kt = track_matrices(sup, Y, omega2, Kb=np.where(off, 0.0, sup.Kb))
        rhs = f.copy()
        pre = np.where(voided & active, sup.Kb * sup.gap, 0.0)  # the spring's preload
        rhs[K : K + N] += pre
        rhs[K + N :] -= pre
        x = np.linalg.solve(Kt, rhs)
        closed = x[K : K + N] - x[K + N :] > sup.gap
        if np.array_equal(closed & voided, active):
            return x
        active = closed & voided
    raise RuntimeError("static contact set of the voided sleepers did not settle")


def static_state(car, sup: Supports, Y, omega2, Yw, P0, G: float, z0_start, track=None) -> np.ndarray:
    """Static equilibrium under gravity with every wheel load at its car's P0 (track self-weight
    left out).

    ``car`` a HalfCar, or a train's, front to back; ``P0`` [N] a number, or one a car; ``Yw``
    the mode shapes at the wheels (4 C, K), ``z0_start`` the irregularity under them (4 C,),
    ``track`` as in :func:`static_track`. Returns [car 1's 10 DOF, ..., car C's | q | Zs | Zb]."""
    cars = (car,) if isinstance(car, HalfCar) else tuple(car)
    P0s = [float(p) for p in np.broadcast_to(np.asarray(P0, float), (len(cars),))]
    K, N = Y.shape[1], sup.n
    f = np.zeros(K + 2 * N)
    f[:K] = P0s[0] * Yw[:4].sum(axis=0)
    for c in range(1, len(cars)):
        f[:K] += P0s[c] * Yw[4 * c : 4 * c + 4].sum(axis=0)
    xt = static_track(sup, Y, omega2, f, track)
    zr_w = Yw @ xt[:K]
    vehs = [
        _static_car(cars[c], P0s[c], zr_w[4 * c : 4 * c + 4] + z0_start[4 * c : 4 * c + 4], G) for c in range(len(cars))
    ]
    return np.concatenate([*vehs, xt])


def _static_car(car: HalfCar, P0: float, rail_w: np.ndarray, G: float) -> np.ndarray:
    """One car's 10 static displacements on the rail heights ``rail_w`` under its wheels (the
    rail plus the irregularity, (4,) [m]), every wheel at load P0 [N]."""
    Zw = rail_w + G * P0 ** (2.0 / 3.0)
    F1 = P0 - car.Mw * G_ACC  # primary spring force (compression)
    F2 = car.Mc * G_ACC / 2  # secondary spring force per bogie
    Zt = np.array([(Zw[0] + Zw[1]) / 2, (Zw[2] + Zw[3]) / 2]) + F1 / car.Ks1
    bt = np.array([(Zw[0] - Zw[1]) / (2 * car.lt), (Zw[2] - Zw[3]) / (2 * car.lt)])
    Zc = (Zt[0] + Zt[1]) / 2 + F2 / car.Ks2
    bc = (Zt[0] - Zt[1]) / (2 * car.lc)
    return np.array([Zc, bc, Zt[0], bt[0], Zt[1], bt[1], *Zw])


def assemble(case: Case) -> Model:
    """Assemble one instance. Raises ParameterError for an unstable user dt.

    BLAS runs on one thread: OpenBLAS results change in the last bits with its thread count
    (which would break run-to-run determinism of the static state), the matrices are small,
    and threaded OpenBLAS slows down many-fold when the cores are busy elsewhere.
    """
    with single_threaded_blas():
        return _assemble(case)


@functools.cache
def _blas() -> ThreadpoolController:
    return ThreadpoolController()  # finds the BLAS libraries once (reading /proc is not free)


def single_threaded_blas():
    """Context manager: BLAS on one thread (see :func:`assemble` for why)."""
    return _blas().limit(limits=1, user_api="blas")


def _assemble(case: Case) -> Model:
    supports, x_w0, run = layout(case)
    K = n_modes(case, supports)
    m, l = case.track.m, supports.length
    Y = mode_shapes(supports.x, K, m, l)
    omega2 = modal_stiffness(K, case.track.EI, m, l)
    Yw0 = mode_shapes(x_w0, K, m, l)
    cars = tuple(HalfCar.of_vehicle(c) for c in case.cars)
    v, G, P0 = case.vehicle.v, case.contact.G, case.vehicle.P0
    P0s = [c.P0 for c in case.cars]
    offsets = np.array(case.wheel_offsets)
    wheels = range(len(offsets))
    z0_start = np.array([irr.z0_of_wheel(case.irregularities, np.zeros(1), j + 1, offsets[j])[0] for j in wheels])
    track = track_matrices(supports, Y, omega2)  # once, for the statics and the stable step
    X0 = static_state(cars, supports, Y, omega2, Yw0, P0s, G, z0_start, track)
    kH = [hertz_stiffness(G, case.solver.hertz_load_factor * p) for p in P0s]
    dt, dt_stable = _time_step(case, _linear_system(cars, supports, Y, omega2, Yw0, kH, track))
    n_steps = math.ceil(run / v / dt - 1e-9)
    travel = v * np.arange(n_steps + 1) * dt
    z0 = np.stack([irr.z0_of_wheel(case.irregularities, travel, j + 1, offsets[j]) for j in wheels])
    passages = tuple(p for p in irr.first_defect_passages(case.irregularities, offsets, run) if p.travel_m <= run)
    window_start, window_len = _windows(case.metrics, passages, v, dt, len(offsets))
    model = Model(
        case=case, car=cars[0], cars=cars, supports=supports, K=K, Y=Y, omega2=omega2, x_w0=x_w0, v=v, G=G, P0=P0,
        dt=dt, n_steps=n_steps, z0=z0, X0=X0, passages=passages,
        window_start=window_start, window_len=window_len,
        monitor=_monitor_range(supports, x_w0, passages, run, case.metrics.monitor_half_width_m),
        probes_x=_probes(case, passages, x_w0, run, l),
    )  # fmt: skip
    if dt_stable is not None:  # computed already: seed Model.dt_stable (a cached property)
        model.__dict__["dt_stable"] = dt_stable
    return model


def _time_step(case: Case, system) -> tuple[float, float | None]:
    """The time step, and the stable limit if it had to be computed (else None).

    One Cholesky factorisation of the stability pencil shows that a step is stable; the bisection
    of :func:`stable_step` runs only when the limit itself sets dt or a user dt is refused.
    """
    sol = case.solver
    pencil = _stability_pencil(*system, sol.psi, sol.phi)  # one pencil for the check and the limit
    if sol.dt is None:
        if _definite(*pencil, sol.dt_max / sol.dt_safety):
            return sol.dt_max, None
        dt_stable = _limit(*pencil)
        return min(sol.dt_safety * dt_stable, sol.dt_max), dt_stable
    if not sol.allow_unstable_dt and not _definite(*pencil, sol.dt):
        dt_stable = _limit(*pencil)
        raise ParameterError(
            "solver.dt",
            f"dt = {sol.dt:.4g} s is above the stable limit {dt_stable:.4g} s of this model "
            f"(Hertz spring linearised at {sol.hertz_load_factor:g} P0); use dt <= {dt_stable:.4g}",
        )
    return sol.dt, None


def _windows(mo, passages, v: float, dt: float, wheels: int = 4) -> tuple[np.ndarray, int]:
    """First step of each wheel's full-rate force record and the records' length: from
    ``record_pre_ms`` before a wheel's first passage of the defect to ``record_post_ms`` after
    its last (a wheel flat passes once per turn of its wheel); ``wheels`` of the train."""
    pre, post = mo.record_pre_ms * 1e-3, mo.record_post_ms * 1e-3
    start = np.full(wheels, -1, dtype=np.int64)
    span = 0.0
    for j in range(1, wheels + 1):
        times = [p.travel_m / v for p in passages if p.wheel == j]
        if times:
            start[j - 1] = max(0, math.floor((min(times) - pre) / dt))
            span = max(span, max(times) - min(times))
    return start, math.ceil((pre + post + span) / dt) + 1


def _probes(case: Case, passages, x_w0, run: float, length: float) -> np.ndarray:
    probes = case.histories.probes_m
    if not probes:
        first = passages[0] if passages else None
        probes = (first.travel_m - case.wheel_offsets[first.wheel - 1],) if first else (run / 2,)
    x = x_w0[0] + np.asarray(probes, float)
    if np.any((x <= 0) | (x >= length)):
        raise ParameterError("histories.probes_m", f"probes must lie on the modelled rail (0, {length:.3f}) m")
    return x


def _monitor_range(sup: Supports, x_w0, passages, run: float, half_width: float) -> tuple[int, int]:
    if passages:
        p = passages[0]
        x_def = x_w0[p.wheel - 1] + p.travel_m  # where that wheel meets it on the rail
        lo, hi = x_def - half_width, x_def + half_width
    else:
        lo, hi = x_w0[0], x_w0[0] + run
    idx = np.flatnonzero((sup.x >= lo) & (sup.x <= hi))
    if idx.size == 0:
        i = int(np.argmin(np.abs(sup.x - 0.5 * (lo + hi))))
        return i, i + 1
    return int(idx[0]), int(idx[-1]) + 1

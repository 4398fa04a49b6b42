"""An independent NumPy/SciPy reference solution of ONE VICT instance (docs/model.md: the
vehicle, track, contact and initial state).

This module is the yardstick the batched engine is tested against, so none of its arithmetic
is shared with :mod:`vict_mc.model.assembly`: the matrices are assembled here element by element (every
spring-damper is one connector ``e = g · X`` contributing ``k g gᵀ`` and ``c g gᵀ``, summed by
``scipy.sparse``), the static equilibrium is a solve of the assembled track and vehicle blocks,
and time integration uses SciPy's adaptive ``solve_ivp``. Only the inputs are shared: the
parameter objects, the given supports (``Case.supports``: a study's realised sleepers),
:func:`vict_mc.model.assembly.n_modes`, :class:`vict_mc.model.assembly.HalfCar` (the half-car values) and the
irregularity geometry of :mod:`vict_mc.model.irregularity`. The track datum (where the
wheels start on the rail, the run, the rail's length) is worked out here on its own
(:func:`_track_layout`), from docs/model.md's statement, not from the engine's ``geometry``.

Degrees of freedom, displacements positive downward (SI units; pitch angles in rad, modal
coordinates in kg^(1/2) m)::

    [Zc, βc, Zt1, βt1, Zt2, βt2, Zw1..Zw4 | q1..qK | Zs1..ZsN | Zb1..ZbN]

A train (``Case.trailing``) has those ten vehicle DOFs for each car, front to back, before the
modes; its cars meet only through the rail (each is a separate set of connectors and masses,
and each wheel carries its own car's weight). The wheels are numbered 1..4C along the train.

Equations: ``M Ẍ + C Ẋ + K X = F_g + F_H(X, t)`` with M diagonal (half-car masses, unit modal
masses, sleeper and ballast masses), F_g gravity on the vehicle masses only, and the Hertz
forces P_j = (δ_j/G)^(3/2) (zero without contact), δ_j = Zw_j − Zr(x_wj(t)) − z0_j(t), acting
as −P_j on Zw_j and +P_j Y_k(x_wj) on q_k.

Voided (hanging) sleepers, ``Supports.gap[i] > 0``: their ballast spring-damper is one-sided and
is left out of K and C. It pushes Fsb_i = max(0, Kb_i (e_i − gap_i) + Cb_i ė_i), e_i = Zs_i − Zb_i,
only while e_i > gap_i (zero otherwise; never a pull), as −Fsb_i on Zs_i and +Fsb_i on Zb_i. The static state finds
which voids are closed by an active-set iteration; the time integration follows the contact set
as a hybrid system: with the set fixed, ``solve_ivp`` integrates smooth equations and its events
stop it where a void closes or opens, the set changes and the integration restarts there.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse
from scipy.integrate import solve_ivp

from .assembly import HalfCar, n_modes
from .irregularity import Profile, breakpoints_of_wheel, is_track, z0_of_wheel
from .params import G_ACC, Case, ParameterError
from .track import Supports

N_VEHICLE = 10
"""Vehicle DOFs of one car [Zc, βc, Zt1, βt1, Zt2, βt2, Zw1..Zw4]."""
_ZW = 6
"""Index of Zw1 within a car's DOFs."""
_IMPLICIT = ("Radau", "BDF", "LSODA")
"""solve_ivp methods that use the Jacobian (provided analytically here)."""


@dataclass(frozen=True)
class ReferenceResult:
    """The response of one instance at the output times."""

    t: np.ndarray
    """Output times, (nt,) [s]."""
    force: np.ndarray
    """Wheel/rail contact forces P1..P4 (P1..P4C of a train of C cars), (4 C, nt) [N]."""
    X: np.ndarray
    """Displacements, (ndof, nt) [m, rad, kg^(1/2) m for modal coordinates]."""
    V: np.ndarray
    """Velocities, (ndof, nt) [m/s, rad/s, kg^(1/2) m/s]."""
    nfev: int
    """Right-hand-side evaluations, summed over all integration segments."""


@dataclass(frozen=True, eq=False)
class _Instance:
    """Inputs of one instance, in the reference's own bookkeeping."""

    case: Case
    cars: tuple[HalfCar, ...]
    sup: Supports
    K: int
    x_w0: np.ndarray
    offsets: np.ndarray
    run: float
    v: float
    G: float
    P0: np.ndarray
    """Static load of each wheel: its own car's (4 C,) [N]."""

    @property
    def car(self) -> HalfCar:
        return self.cars[0]

    @property
    def N(self) -> int:
        return self.sup.n

    @property
    def nv(self) -> int:
        """Vehicle DOFs of the whole train."""
        return N_VEHICLE * len(self.cars)

    @property
    def ndof(self) -> int:
        return self.nv + self.K + 2 * self.N

    @property
    def wheels(self) -> np.ndarray:
        """DOF index of each wheelset, front to back, (4 C,)."""
        return np.array([N_VEHICLE * c + _ZW + j for c in range(len(self.cars)) for j in range(4)])

    def iq(self, k: int) -> int:
        """DOF index of modal coordinate q_(k+1), k = 0..K-1."""
        return self.nv + k

    def i_s(self, i: int) -> int:
        """DOF index of sleeper i (0-based)."""
        return self.nv + self.K + i

    def ib(self, i: int) -> int:
        """DOF index of ballast mass i (0-based)."""
        return self.nv + self.K + self.N + i

    def shapes(self, x: np.ndarray) -> np.ndarray:
        """Mass-normalised rail modes Y_k(x) = sqrt(2/(m l)) sin(kπx/l), (len(x), K) [kg^-1/2]."""
        m, length = self.case.track.m, self.sup.length
        wavenumber = math.pi / length * np.arange(1, self.K + 1)
        phase = np.multiply.outer(np.asarray(x, float), wavenumber)
        return math.sqrt(2.0 / (m * length)) * np.sin(phase)


def _track_layout(case: Case) -> tuple[Supports, np.ndarray, float]:
    """Sleepers, wheel start positions on the rail and the run [m], from docs/model.md's
    *Track coordinates*: wheelset 1 starts at the track origin, a sleeper of the grid that
    starts half a bay into the rail, the first such sleeper with the last wheelset at least
    ``margin_m`` from the rail's start;
    the run ends when the last car's first wheelset is the longer of ``after_defect_m`` and
    ``record_post_ms`` of travel past the last discrete defect; the rail goes ``margin_m``
    past wheelset 1's end."""
    sol, spacing = case.solver, case.track.spacing_m
    behind = np.asarray(case.wheel_offsets, float)
    sleeper = 0  # the grid's sleepers, counted from the rail's start, until the train fits behind one
    while (sleeper + 0.5) * spacing - behind[-1] < sol.margin_m * (1 - 1e-12):
        sleeper += 1
    origin = (sleeper + 0.5) * spacing
    run = sol.run_distance_m
    if run is None:
        ends = [irr.position_m for irr in case.irregularities if irr.discrete]
        if ends:
            past = max(sol.after_defect_m, case.metrics.record_post_ms / 1e3 * case.vehicle.v)
            run = max(max(ends) + behind[-4] + past, 0.5)
        else:
            run = 30.0 if case.irregularities else 2.0  # docs/model.md: without a discrete defect
    need = origin + run + sol.margin_m
    if case.supports is not None:
        sup = case.supports
        if sup.length < need - 1e-9:
            raise ParameterError("solver.run_distance_m", f"the supports give {sup.length:.3f} m, need {need:.3f} m")
    else:
        n = math.ceil(need / spacing)
        sup = Supports.from_positions(case.track, spacing * (0.5 + np.arange(n)), spacing * n)
    return sup, origin - behind, float(run)


def _instance(case: Case) -> _Instance:
    sup, x_w0, run = _track_layout(case)
    veh = case.vehicle
    return _Instance(
        case=case,
        cars=tuple(HalfCar.of_vehicle(c) for c in case.cars),
        sup=sup,
        K=n_modes(case, sup),
        x_w0=np.asarray(x_w0, float),
        offsets=np.asarray(case.wheel_offsets, float),
        run=float(run),
        v=veh.v,
        G=case.contact.G,
        P0=np.array([c.P0 for c in case.cars for _ in range(4)]),
    )


@dataclass(frozen=True, eq=False)
class _Voids:
    """The one-sided ballast connectors of the voided sleepers (gap > 0), in DOF indices."""

    sleeper: np.ndarray
    """DOF index of Zs_i for each voided sleeper."""
    ballast: np.ndarray
    """DOF index of Zb_i."""
    k: np.ndarray
    c: np.ndarray
    gap: np.ndarray

    @classmethod
    def of(cls, ins: _Instance) -> _Voids:
        i = np.flatnonzero(ins.sup.gap > 0.0)
        return cls(
            sleeper=np.array([ins.i_s(j) for j in i], dtype=int),
            ballast=np.array([ins.ib(j) for j in i], dtype=int),
            k=ins.sup.Kb[i],
            c=ins.sup.Cb[i],
            gap=ins.sup.gap[i],
        )

    @property
    def n(self) -> int:
        return len(self.gap)

    def overlap(self, X: np.ndarray) -> np.ndarray:
        """e - gap = Zs - Zb - gap: positive where the void is closed, (n_voids, ...) [m]."""
        return X[self.sleeper] - X[self.ballast] - self.gap.reshape((-1,) + (1,) * (X.ndim - 1))

    def force(self, X: np.ndarray, V: np.ndarray, closed: np.ndarray) -> np.ndarray:
        """Fsb = max(0, k (e - gap) + c ė) where ``closed``, else 0, (n_voids, ...) [N]: the
        contact pushes only (no damper tension as the sleeper lifts off)."""
        shape = (-1,) + (1,) * (X.ndim - 1)
        f = self.k.reshape(shape) * self.overlap(X) + self.c.reshape(shape) * (V[self.sleeper] - V[self.ballast])
        return np.where(closed, np.maximum(f, 0.0), 0.0)


def _connectors(ins: _Instance) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Every linear spring-damper as (dofs, g, k, c): elongation e = Σ g·X[dofs], positive in
    compression (docs/model.md sign convention); it adds k g gᵀ to K and c g gᵀ to C. The ballast
    of a voided sleeper (gap > 0) is one-sided, not linear: it is in :class:`_Voids` instead."""
    sup, track = ins.sup, ins.case.track
    out: list[tuple[np.ndarray, np.ndarray, float, float]] = []
    for c, car in enumerate(ins.cars):
        o = N_VEHICLE * c  # this car's first DOF
        # secondary suspension, bogie b: e = Zc + s_b lc βc - Zt_b, s = +1 front, -1 rear
        for b, s in enumerate((1.0, -1.0)):
            dofs = o + np.array([0, 1, 2 + 2 * b])
            out.append((dofs, np.array([1.0, s * car.lc, -1.0]), car.Ks2, car.Cs2))
        # primary suspension, wheelset j on bogie j // 2: e = Zt_b + s lt βt_b - Zw_j,
        # s = +1 for the leading wheelset of its bogie (1, 3), -1 for the trailing one (2, 4)
        for j in range(4):
            b, s = j // 2, (1.0 if j % 2 == 0 else -1.0)
            dofs = o + np.array([2 + 2 * b, 3 + 2 * b, _ZW + j])
            out.append((dofs, np.array([1.0, s * car.lt, -1.0]), car.Ks1, car.Cs1))
    # rail bending: a modal spring to ground per mode, EI ∫ Y_k''² dx = (EI/m)(kπ/l)^4
    for k in range(ins.K):
        stiff = track.EI / track.m * ((k + 1) * math.pi / sup.length) ** 4
        out.append((np.array([ins.iq(k)]), np.array([1.0]), stiff, 0.0))
    Ys = ins.shapes(sup.x)  # (N, K)
    q_dofs = np.array([ins.iq(k) for k in range(ins.K)])
    for i in range(sup.n):
        # rail pad: e = Zr(x_i) - Zs_i = Σ_k Y_k(x_i) q_k - Zs_i
        out.append((np.append(q_dofs, ins.i_s(i)), np.append(Ys[i], -1.0), sup.Kp[i], sup.Cp[i]))
        # ballast: e = Zs_i - Zb_i (bilateral where there is no void)
        if sup.gap[i] == 0.0:
            dofs = np.array([ins.i_s(i), ins.ib(i)])
            out.append((dofs, np.array([1.0, -1.0]), sup.Kb[i], sup.Cb[i]))
        # subgrade: e = Zb_i (ground fixed)
        out.append((np.array([ins.ib(i)]), np.array([1.0]), sup.Kf[i], sup.Cf[i]))
    # ballast shear: a link between every pair of neighbours, e = Zb_i - Zb_(i+1) ...
    for i in range(sup.n - 1):
        out.append((np.array([ins.ib(i), ins.ib(i + 1)]), np.array([1.0, -1.0]), sup.Kw, sup.Cw))
    # ... and at each end a link to the missing neighbour, taken as fixed
    for i in (0, sup.n - 1):
        out.append((np.array([ins.ib(i)]), np.array([1.0]), sup.Kw, sup.Cw))
    return out


def _mass_vector(ins: _Instance) -> np.ndarray:
    sup = ins.sup
    veh = [[car.Mc, car.Jc, car.Mt, car.Jt, car.Mt, car.Jt, car.Mw, car.Mw, car.Mw, car.Mw] for car in ins.cars]
    return np.concatenate([*veh, np.ones(ins.K), sup.Ms, sup.Mb])


def _gravity(ins: _Instance) -> np.ndarray:
    """Gravity loads [N]: on the vehicles' translational DOFs only (no track self-weight)."""
    f = np.zeros(ins.ndof)
    for c, car in enumerate(ins.cars):
        o = N_VEHICLE * c
        f[o + np.array([0, 2, 4])] = G_ACC * np.array([car.Mc, car.Mt, car.Mt])
        f[o + _ZW : o + _ZW + 4] = G_ACC * car.Mw
    return f


def _assemble(ins: _Instance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows, cols, kv, cv = [], [], [], []
    for dofs, g, k, c in _connectors(ins):
        gg = np.outer(g, g)
        rows.append(np.repeat(dofs, len(dofs)))
        cols.append(np.tile(dofs, len(dofs)))
        kv.append(k * gg.ravel())
        cv.append(c * gg.ravel())
    r, c_ = np.concatenate(rows), np.concatenate(cols)
    shape = (ins.ndof, ins.ndof)
    Kmat = scipy.sparse.coo_matrix((np.concatenate(kv), (r, c_)), shape=shape).toarray()
    Cmat = scipy.sparse.coo_matrix((np.concatenate(cv), (r, c_)), shape=shape).toarray()
    return _mass_vector(ins), Cmat, Kmat


def system_matrices(case: Case) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear part of the model, without the wheel/rail contact.

    The one-sided ballast under voided sleepers (``Supports.gap > 0``) is not linear and is
    not included: with no voids, C and K hold every spring-damper of the track.

    Returns ``(M, C, K)``: M the diagonal of the mass matrix, (ndof,) [kg, kg m², 1 for the
    mass-normalised modes]; C the damping matrix and K the stiffness matrix, (ndof, ndof)
    [N s/m, N/m and the corresponding rotational and modal units]. DOF order as in the module
    docstring.
    """
    return _assemble(_instance(case))


def ballast_forces(case: Case, X: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Ballast forces Fsb_i (compression positive) from states X, V (ndof, ...), (N, ...) [N].

    Fsb_i = Kb_i e_i + Cb_i ė_i, e_i = Zs_i − Zb_i, under a supported sleeper; under a voided
    one (gap_i > 0), max(0, Kb_i (e_i − gap_i) + Cb_i ė_i) while e_i > gap_i and zero otherwise.
    """
    ins = _instance(case)
    sup = ins.sup
    i_s = np.array([ins.i_s(i) for i in range(ins.N)])
    i_b = np.array([ins.ib(i) for i in range(ins.N)])
    shape = (-1,) + (1,) * (np.ndim(X) - 1)
    e = X[i_s] - X[i_b] - sup.gap.reshape(shape)
    f = sup.Kb.reshape(shape) * e + sup.Cb.reshape(shape) * (V[i_s] - V[i_b])
    voided = sup.gap.reshape(shape) > 0.0
    return np.where(~voided, f, np.where(e > 0.0, np.maximum(f, 0.0), 0.0))


def sleeper_histories(case: Case, res: ReferenceResult) -> dict[str, np.ndarray]:
    """Every sleeper's responses at the output times of ``res`` (a :func:`simulate_reference` of
    ``case``), each (N, nt), SI: ``rail_seat_force`` (the pad's spring and damper between the
    rail, Σ_k Y_k(x_i) q_k, and the sleeper) [N], ``sleeper_disp`` [m], ``sleeper_acc`` [m/s²],
    ``ballast_force`` (:func:`ballast_forces`) and ``subgrade_force`` (Kf Zb + Cf Żb) [N];
    forces compression positive, displacements downward.

    The sleeper's acceleration is its row of the assembled equations (M⁻¹ of the connector
    forces, :func:`system_matrices`), with a voided sleeper's one-sided ballast force where its
    void is closed in the state (e > gap) and pushes."""
    ins = _instance(case)
    sup, X, V = ins.sup, res.X, res.V
    i_s = np.array([ins.i_s(i) for i in range(ins.N)])
    i_b = np.array([ins.ib(i) for i in range(ins.N)])
    q = slice(ins.nv, ins.nv + ins.K)
    Ys = ins.shapes(sup.x)  # (N, K)
    pad = sup.Kp[:, None] * (Ys @ X[q] - X[i_s]) + sup.Cp[:, None] * (Ys @ V[q] - V[i_s])
    M, C, K = _assemble(ins)
    acc = -(K[i_s] @ X + C[i_s] @ V) / M[i_s, None]  # no gravity or Hertz force acts on a sleeper
    voids = _Voids.of(ins)
    if voids.n:
        closed = voids.overlap(X) > 0.0
        fsb = voids.force(X, V, closed)
        rows = np.searchsorted(i_s, voids.sleeper)
        acc[rows] -= fsb / M[voids.sleeper, None]
    subgrade = sup.Kf[:, None] * X[i_b] + sup.Cf[:, None] * V[i_b]
    return {"rail_seat_force": pad, "sleeper_disp": X[i_s], "sleeper_acc": acc,
            "ballast_force": ballast_forces(case, X, V), "subgrade_force": subgrade}  # fmt: skip


def sleeper_peaks(case: Case, res: ReferenceResult) -> dict[str, np.ndarray]:
    """Every sleeper's maxima over the output times after the first (t > 0), each (N,): of
    :func:`sleeper_histories`, the acceleration's as a magnitude, the others signed. With the
    outputs at every time step of the engine, these are the engine's per-sleeper maxima."""
    h = sleeper_histories(case, res)
    return {name: (np.abs(v) if name == "sleeper_acc" else v)[:, 1:].max(axis=1) for name, v in h.items()}


class _Irregularity:
    """z0 under the wheels (4 a car) at time t, from :mod:`vict_mc.model.irregularity` (an input)."""

    def __init__(self, ins: _Instance):
        irrs = tuple(ins.case.irregularities)
        self.track = tuple(i for i in irrs if is_track(i))
        self.wheel = tuple(i for i in irrs if not is_track(i))
        self.v, self.offsets = ins.v, ins.offsets

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        """z0_j at time(s) t, shape (wheels,) + shape(t) [m]."""
        travel = self.v * np.asarray(t, float)
        n = len(self.offsets)
        out = np.zeros((n, *travel.shape))
        if self.track:  # one call for all wheels: track defects depend on s = travel - offset
            s = travel[np.newaxis] - self.offsets.reshape((n,) + (1,) * travel.ndim)
            out += z0_of_wheel(self.track, s, 1, 0.0)
        for j in range(n) if self.wheel else ():
            out[j] += z0_of_wheel(self.wheel, travel, j + 1, float(self.offsets[j]))
        return out


def _static_track(ins: _Instance, Ktt: np.ndarray, f_track: np.ndarray) -> np.ndarray:
    """Track displacements [q | Zs | Zb] under the static loads f_track, with voided sleepers.

    Active set: guess every void open; solve with the closed voids' ballast springs added
    (each carrying Kb (e - gap), i.e. Kb e in the matrix and a preload Kb gap in the loads);
    take as closed the voids with e > gap in that solution; repeat until the set repeats.
    """
    voids, nv = _Voids.of(ins), ins.nv
    s, b = voids.sleeper - nv, voids.ballast - nv
    closed = np.zeros(voids.n, dtype=bool)
    seen: set[bytes] = set()
    while True:
        A, f = Ktt.copy(), f_track.copy()
        for m in np.flatnonzero(closed):  # connector e = Zs - Zb, g = (1, -1)
            A[s[m], s[m]] += voids.k[m]
            A[b[m], b[m]] += voids.k[m]
            A[s[m], b[m]] -= voids.k[m]
            A[b[m], s[m]] -= voids.k[m]
            f[s[m]] += voids.k[m] * voids.gap[m]
            f[b[m]] -= voids.k[m] * voids.gap[m]
        x = np.linalg.solve(A, f)
        now = x[s] - x[b] > voids.gap
        if np.array_equal(now, closed):
            return x
        seen.add(closed.tobytes())
        if now.tobytes() in seen:
            raise RuntimeError("the static contact set of the voided sleepers cycles")
        closed = now


def static_state_reference(case: Case) -> np.ndarray:
    """Static equilibrium under gravity at t = 0 with every wheel load at its car's P0, (ndof,).

    The track deflects under the wheel loads P0 (a linear solve of the assembled track block;
    with voided sleepers, an active-set iteration over which voids are closed); each wheel
    sits G P0^(2/3) (the Hertz compression) plus z0_j(0) below the rail under it; the car body
    and bogies follow from a solve of the suspension block with the wheels held there.
    Velocities are zero. [m, rad, kg^(1/2) m]
    """
    ins = _instance(case)
    _, _, Kmat = _assemble(ins)
    n, nv = ins.ndof, ins.nv
    X = np.zeros(n)
    Yw = ins.shapes(ins.x_w0)  # (4 C, K)
    f_track = np.zeros(n - nv)
    f_track[: ins.K] = ins.P0 @ Yw  # the loads on the rail, in modal coordinates
    X[nv:] = _static_track(ins, Kmat[nv:, nv:], f_track)
    z0 = _Irregularity(ins)(0.0)
    wheels = ins.wheels
    X[wheels] = Yw @ X[nv : nv + ins.K] + z0 + ins.G * ins.P0 ** (2.0 / 3.0)
    free = np.setdiff1d(np.arange(nv), wheels)
    rhs = _gravity(ins)[free] - Kmat[np.ix_(free, wheels)] @ X[wheels]
    X[free] = np.linalg.solve(Kmat[np.ix_(free, free)], rhs)
    return X


class _System:
    """First-order right-hand side y' = f(t, y), y = (X, V), and its Jacobian.

    ``closed`` is the contact set of the voided sleepers (one flag per void): the right-hand
    side applies a void's ballast force wherever its flag is set, whatever e - gap is, so it
    is smooth while the set is held fixed; :meth:`switches` gives the events where it changes.
    """

    def __init__(self, ins: _Instance):
        M, C, K = _assemble(ins)
        self.voids = _Voids.of(ins)
        self.closed = np.zeros(self.voids.n, dtype=bool)
        self.n, self.K = ins.ndof, ins.K
        self.M = M
        self.A = -np.hstack([K, C]) / M[:, None]  # acceleration from (X, V), (n, 2n)
        self.a_g = _gravity(ins) / M
        self.zw = ins.wheels  # the wheelsets' DOFs
        self.inv_mw = 1.0 / M[self.zw]
        self.x_w0, self.v, self.G = ins.x_w0, ins.v, ins.G
        self.wavenumber = math.pi / ins.sup.length * np.arange(1, ins.K + 1)
        self.amp = math.sqrt(2.0 / (ins.case.track.m * ins.sup.length))
        self.z0 = _Irregularity(ins)
        self.nq = slice(ins.nv, ins.nv + ins.K)
        self.nfev = 0

    def contact(self, t: float, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P, δ, Yw): Hertz forces (4 C,) [N], compressions (4 C,) [m], mode shapes (4 C, K)."""
        Yw = self.amp * np.sin(np.multiply.outer(self.x_w0 + self.v * t, self.wavenumber))
        delta = X[self.zw] - Yw @ X[self.nq] - self.z0(t)
        P = np.where(delta > 0.0, np.abs(delta / self.G) ** 1.5, 0.0)
        return P, delta, Yw

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        self.nfev += 1
        n = self.n
        acc = self.A @ y + self.a_g
        P, _, Yw = self.contact(t, y[:n])
        acc[self.zw] -= P * self.inv_mw
        acc[self.nq] += P @ Yw  # unit modal masses
        if self.voids.n:  # Fsb: -Fsb on the sleeper, +Fsb on the ballast mass
            Fsb = self.voids.force(y[:n], y[n:], self.closed)
            acc[self.voids.sleeper] -= Fsb / self.M[self.voids.sleeper]
            acc[self.voids.ballast] += Fsb / self.M[self.voids.ballast]
        return np.concatenate([y[n:], acc])

    def switches(self) -> list:
        """solve_ivp events, one per void: e - gap crossing zero, upward for an open void
        (it closes), downward for a closed one (it opens). Terminal: the set must change."""
        events = []
        for m in range(self.voids.n):
            s, b, gap = self.voids.sleeper[m], self.voids.ballast[m], self.voids.gap[m]

            def event(t, y, s=s, b=b, gap=gap):
                return y[s] - y[b] - gap

            event.terminal = True
            event.direction = -1.0 if self.closed[m] else 1.0
            events.append(event)
        return events

    def jac(self, t: float, y: np.ndarray) -> scipy.sparse.csc_matrix:
        """df/dy, sparse: the implicit solvers then factorise it with SuperLU (one thread)."""
        n = self.n
        J = np.zeros((2 * n, 2 * n))
        J[:n, n:] = np.eye(n)
        J[n:] = self.A
        _, delta, Yw = self.contact(t, y[:n])
        for j in range(len(self.zw)):
            if delta[j] <= 0.0:
                continue
            kH = 1.5 * math.sqrt(delta[j]) / self.G**1.5  # dP/dδ [N/m]
            g = np.zeros(n)  # dδ_j/dX
            g[self.zw[j]] = 1.0
            g[self.nq] = -Yw[j]
            J[n:, :n] -= kH * np.outer(g / self.M, g)
        pushing = self.voids.force(y[:n], y[n:], self.closed) > 0.0
        for m in np.flatnonzero(self.closed & pushing):  # a closed void: connector g = (1, -1) on (s, b)
            sb = np.array([self.voids.sleeper[m], self.voids.ballast[m]])
            gg = np.array([[1.0, -1.0], [-1.0, 1.0]]) / self.M[sb, None]
            J[np.ix_(n + sb, sb)] -= self.voids.k[m] * gg
            J[np.ix_(n + sb, n + sb)] -= self.voids.c[m] * gg
        return scipy.sparse.csc_matrix(J)

    def forces(self, t: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Hertz forces at output times t (nt,) from displacements X (n, nt), (4 C, nt) [N]."""
        z0 = self.z0(t)
        out = np.empty((len(self.zw), len(t)))
        for j in range(len(self.zw)):  # wheel by wheel: (nt, K) tables only
            Yw = self.amp * np.sin(np.multiply.outer(self.x_w0[j] + self.v * t, self.wavenumber))
            delta = X[self.zw[j]] - np.einsum("tk,kt->t", Yw, X[self.nq]) - z0[j]
            out[j] = np.where(delta > 0.0, np.abs(delta / self.G) ** 1.5, 0.0)
        return out


def _kink_times(ins: _Instance, t_end: float) -> np.ndarray:
    """Times in (0, t_end) at which some wheel meets a slope discontinuity of its z0 [s]."""
    travel_end = ins.v * t_end
    kinks: list[float] = []
    for j, off in enumerate(ins.offsets):
        kinks += breakpoints_of_wheel(ins.case.irregularities, j + 1, float(off), travel_end)
    # a user polyline has a kink at every vertex (and may jump at its ends): split there too
    for irr in ins.case.irregularities:
        if isinstance(irr, Profile):
            s = np.asarray(irr.s_m, float)
            kinks += [float(b) for off in ins.offsets for b in s + off if 0 < b < travel_end]
    tol = 1e-12 * t_end  # closer kinks are one kink; none at the ends of the span
    times: list[float] = []
    for tk in np.sort(np.asarray(kinks, float)) / ins.v:
        if tol < tk < t_end - tol and (not times or tk - times[-1] > tol):
            times.append(float(tk))
    return np.asarray(times)


def simulate_reference(
    case: Case,
    t_eval: np.ndarray | None = None,
    *,
    t_end: float | None = None,
    rtol: float = 1e-9,
    atol: float | np.ndarray = 1e-12,
    method: str = "DOP853",
    max_step: float | None = None,
) -> ReferenceResult:
    """Integrate one instance from its static state with ``scipy.integrate.solve_ivp``.

    The time span is cut into segments at every time a wheel reaches a kink of its z0
    (``breakpoints_of_wheel`` / v, and every vertex of a :class:`~vict_mc.model.irregularity.Profile`),
    so the adaptive solver never steps across a slope discontinuity; each segment restarts
    from the previous one's end state. Within a segment, terminal events stop it wherever a
    voided sleeper's contact closes or opens (its ballast force jumps there by Cb ė), and it
    restarts from that state with the new contact set.

    Args:
        case: the instance.
        t_eval: output times [s], within [0, t_end]; None: every step the solver took.
        t_end: end time [s]; default ``run_distance / v`` (wheelset 1 must stay on the rail).
        rtol, atol: solve_ivp tolerances (atol in the state's units: m, m/s, rad, ...).
        method: a solve_ivp method; the implicit ones get the analytic Jacobian.
        max_step: largest step [s]; None: unlimited.
    """
    ins = _instance(case)
    if t_end is None:
        t_end = ins.run / ins.v
    if not (t_end > 0 and math.isfinite(t_end)):
        raise ValueError(f"t_end must be a positive finite time, got {t_end!r}")
    if ins.x_w0[0] + ins.v * t_end >= ins.sup.length:
        raise ValueError(f"wheelset 1 leaves the modelled rail before t_end = {t_end} s")
    if t_eval is not None:
        t_eval = np.asarray(t_eval, float)
        if t_eval.ndim != 1 or np.any(np.diff(t_eval) < 0):
            raise ValueError("t_eval must be a 1-D increasing array")
        if t_eval.size and (t_eval[0] < 0 or t_eval[-1] > t_end * (1 + 1e-12)):
            raise ValueError(f"t_eval must lie in [0, t_end = {t_end}]")
    system = _System(ins)
    n = ins.ndof
    edges = np.concatenate([[0.0], _kink_times(ins, t_end), [t_end]])
    y = np.concatenate([static_state_reference(case), np.zeros(n)])
    system.closed = system.voids.overlap(y[:n]) > 0.0  # the static contact set
    step = np.inf if max_step is None else max_step
    options = dict(method=method, rtol=rtol, atol=atol, max_step=step)
    if method in _IMPLICIT:
        options["jac"] = system.jac
    ts, ys = [], []
    for a, b in itertools.pairwise(edges):
        last = b == edges[-1]
        if t_eval is None:
            t_seg, y_seg, y = _integrate(system, a, b, y, None, options)
            keep = slice(1, None) if ts else slice(None)  # the start repeats the previous end
            t_seg, y_seg = t_seg[keep], y_seg[:, keep]
        else:
            inside = t_eval[(t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))]
            t_seg, y_seg, y = _integrate(system, a, b, y, inside, options)
        ts.append(t_seg)
        ys.append(y_seg)
    t = np.concatenate(ts)
    Y = np.concatenate(ys, axis=1)
    X, V = Y[:n], Y[n:]
    return ReferenceResult(t=t, force=system.forces(t, X), X=X, V=V, nfev=system.nfev)


MAX_SWITCHES = 100_000
"""Most contact changes of the voided sleepers within one segment (guards against chatter)."""


def _integrate(
    system: _System, a: float, b: float, y: np.ndarray, inside: np.ndarray | None, options: dict
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate [a, b] from y, restarting wherever a void closes or opens.

    ``inside``: the output times in [a, b] (None: every solver step, the ends included).
    Returns (output times, states (2n, nt), state at b); ``system.closed`` is left as the
    contact set at b.
    """
    ts, ys = [], []
    t0 = a
    for _ in range(MAX_SWITCHES):
        events = system.switches() or None
        if inside is None:
            sol = solve_ivp(system.rhs, (t0, b), y, events=events, **options)
            keep = slice(1, None) if ts else slice(None)  # the start repeats the previous end
            t_out, y_out = sol.t[keep], sol.y[:, keep]
        else:
            rest = inside[inside >= t0]
            ask = rest if rest.size and rest[-1] == b else np.append(rest, b)
            sol = solve_ivp(system.rhs, (t0, b), y, t_eval=ask, events=events, **options)
            got = min(len(sol.t), rest.size)  # all of ``rest``, or those before the event
            t_out, y_out = rest[:got], sol.y[:, :got]
        if sol.status == -1:
            raise RuntimeError(f"solve_ivp failed on [{t0:.6g}, {b:.6g}] s: {sol.message}")
        if sol.status == 0:
            ts.append(t_out)
            ys.append(y_out)
            return np.concatenate(ts), np.concatenate(ys, axis=1), sol.y[:, -1]
        # a void closed or opened at t_e: change the contact set and restart from there
        fired = [m for m, te in enumerate(sol.t_events) if te.size]
        t_e = float(sol.t_events[fired[0]][-1])
        y = sol.y_events[fired[0]][-1]
        if inside is not None:  # keep the outputs before t_e only; t_e itself comes next
            keep_n = int(np.searchsorted(t_out, t_e, side="left"))
            t_out, y_out = t_out[:keep_n], y_out[:, :keep_n]
        ts.append(t_out)
        ys.append(y_out)
        system.closed = system.closed.copy()
        system.closed[fired] = ~system.closed[fired]
        t0 = t_e
    raise RuntimeError(f"more than {MAX_SWITCHES} contact changes of the voided sleepers")

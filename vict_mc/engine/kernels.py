"""The Taichi kernel: one launch steps a whole batch of instances through all time steps.

The outer loop over instances runs in parallel; each instance's time loop runs serially
inside it, so its arrays stay in that core's cache and no result depends on the batch or the
thread count. Each instance's state lives in a block of the flat array ``st`` and its mode
shapes (Yᵀ) in a block of the flat ``Y`` (layouts in :mod:`vict_mc.engine.layout`).

Per step (Zhai's explicit scheme, docs/model.md, *Time integration*): advance X, V of every DOF from A_(n-1) and
A_(n-2); then evaluate the forces at the new state: Hertz contact at the wheels (mode shapes by
the sine recurrence), support forces, the modal force, the vehicle's suspension forces; then
the accelerations A_n; then record. Every sleeper's running maxima (layout.SLEEPER_PEAKS) are
updated at every step n >= 1, in one vectorised pass over the support rows after the support
loop (primitives.peaks); at the end the support metrics over the monitored sleepers are taken
from them.

The rail's displacement, velocity and acceleration under the sleepers are advanced by the same
scheme as the modal coordinates they derive from (Y q is linear in q, so
Y q_{n+1} = Y q_n + dt Y q̇_n + ...): exact to rounding. That leaves two N x K products per
step, Yᵀ Frs (the modal force) and Y q̈ (the rail's acceleration), and both take one pass over
Yᵀ: once q̈_k of a block of modes is known, their rows of Yᵀ, still in L1, add into Y q̈.

Why the code looks the way it does (Taichi 1.7.4 on the CPU, see reports/performance.md):
Taichi cannot rule out that a store into an ndarray changes another ndarray's pointer or shape,
so after every store it reloads them, and it vectorises no loop that stores; its JIT never
fuses a multiply-add and prefers 256-bit vectors. The loops that carry the arithmetic (the two
products, the advance of the rail, sleepers, ballast and modes, the sines at the wheels, the
per-sleeper maxima) are calls of a primitive set (vict_mc/engine/primitives.py), so the body is
written once and built twice (:func:`make_run_batch`): over vecops.bc's 512-bit, fused loops,
linked as LLVM bitcode (the "vector" kernel, x86-64 only), or over plain Taichi loops (the
"portable" kernel, any CPU Taichi runs on). ``solver.kernel`` and ``VICT_MC_KERNEL`` choose (:func:`resolve`). The two
agree to rounding (within 1e-12 relative on every metric, tests/test_kernels.py), not bit for
bit: the vector products fuse their multiply-adds and sum in a different order. The scalar loops left
(supports, contact, recording) are arranged for few stores and read-backs.

One template argument, the launch's :class:`~vict_mc.engine.layout.StaticLayout`, carries what
is fixed at compile time: the padded sizes Np and Kp, the number of cars C, whether any
instance has a voided sleeper, the indices of ip, vp, met and hist, and the offsets of the
parts of an instance's block of st. Every function takes it and the instance's base offset
``ov`` into st and adds the offsets it needs: constants, which fold into every index and into
the primitives' trip counts once Taichi inlines them. One kernel is compiled per layout.

A train of C cars (``Case.trailing``) has 10 C vehicle DOF (each car's in the order of
``layout.VEH_DOF``) and 4 C wheels; the cars' equations and their wheels' sines, contact and
modal forces are unrolled car by car, so one car compiles to the single car's kernel (bit for
bit its results). Without voided sleepers the support loop's contact test is compiled out. All
arithmetic, and the mode-shape table, are float64 (reports/performance.md).
"""

import logging
from pathlib import Path

import taichi as ti

from ..model.params import G_ACC, KERNELS, check_choice, kernel_from_env
from . import layout as L
from . import primitives

BITCODE = Path(__file__).with_name("vecops.bc")  # built from vecops.ll
_LOG = logging.getLogger(__name__)

f64 = ti.f64
nd1 = ti.types.ndarray(dtype=f64, ndim=1)
nd2 = ti.types.ndarray(dtype=f64, ndim=2)
nd3 = ti.types.ndarray(dtype=f64, ndim=3)
ni2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
T = ti.template()  # an ndarray passed on to a ti.func
NV = L.ST_VEH  # DOF a car


def load_bitcode():
    """vecops.bc as a Taichi ``SourceBuilder`` (call after ti.init). Raises where Taichi cannot
    link bitcode: Taichi 1.7.4 refuses it on every arch but x64 and CUDA."""
    return ti.lang.source_builder.SourceBuilder.from_file(str(BITCODE))


_KERNELS: dict[str, object] = {}  # the built kernels, by primitive set
_NO_VECTOR: list[str] = []  # why vecops.bc does not link here (once tried)
_AUTO: dict[str, str] = {}  # what "auto" resolved to in this process


def resolve(requested: str) -> str:
    """The kernel a ``solver.kernel`` value means here: "portable" or "vector".

    "auto" is the environment's ``VICT_MC_KERNEL`` (params.KERNEL_ENV) if set, else "vector"
    where vecops.bc links
    and "portable" elsewhere (one log line, once a process, says so). "vector" where vecops.bc
    does not link raises RuntimeError. Call after ti.init (runtime.init).
    """
    check_choice("solver.kernel", requested, KERNELS)
    if requested == "auto":
        requested = _auto()
    if requested == "vector" and "vector" not in _KERNELS:
        _build_vector()
        if "vector" not in _KERNELS:
            raise RuntimeError(f"solver.kernel = 'vector': vecops.bc does not link here ({_NO_VECTOR[0]}); "
                               "use 'auto' or 'portable'")  # fmt: skip
    return requested


def _auto() -> str:
    """What "auto" means in this process (decided once): ``VICT_MC_KERNEL``, else "vector"
    where vecops.bc links, else "portable" with one log line."""
    if "kernel" not in _AUTO:
        env = kernel_from_env()
        if env == "auto":
            _build_vector()
            env = "vector" if "vector" in _KERNELS else "portable"
            if env == "portable":
                _LOG.warning("vict_mc: the vector kernel (LLVM bitcode) does not link on this platform (%s); "
                             "running the portable kernel", _NO_VECTOR[0])  # fmt: skip
        _AUTO["kernel"] = env
    return _AUTO["kernel"]


def _build_vector() -> None:
    """Build the vector kernel if vecops.bc links here (once a process); else record why not."""
    if "vector" in _KERNELS or _NO_VECTOR:
        return
    try:
        bc = load_bitcode()
    except Exception as exc:  # TaichiSyntaxError on arm64; whatever fails, the bitcode is unusable here
        _NO_VECTOR.append(f"{type(exc).__name__}: {exc}")
        return
    _KERNELS["vector"] = make_run_batch(primitives.vector(bc))


def run_batch(kernel: str):
    """The batch kernel built over the primitive set ``kernel`` ("portable" or "vector", as
    :func:`resolve` returns); arguments as in :func:`make_run_batch`."""
    if kernel == "vector":
        resolve("vector")
    elif kernel not in _KERNELS:
        _KERNELS[kernel] = make_run_batch(primitives.portable())
    return _KERNELS[kernel]


def make_run_batch(ops: primitives.Primitives):
    """The batch kernel (one body) over the primitive set ``ops``."""

    @ti.kernel
    def run_batch(
        ip: ni2,  # (B, IP_LEN) integers per instance
        vp: nd2,  # (B, VP_LEN) scalars per instance
        st: nd1,  # state, forces, ω², supports of all instances (layout.st_offsets)
        Y: nd1,  # per instance: Yᵀ (Kp x Np, row-major)
        z0: nd3,  # (B, 4 C, T+1) irregularity under each wheel per step
        Yp: nd3,  # (B, P, Kp) mode shapes at the probes
        hist: nd3,  # (B, R, C) decimated histories
        win: nd3,  # (B, 4 C, W) full-rate force windows
        met: nd2,  # (B, met_index(C)[-1]) running metrics
        st_addr: ti.u64,  # addresses of st and Y, for the vector primitives (batch.py)
        y_addr: ti.u64,
        lay: ti.template(),  # the launch's layout.StaticLayout: sizes, cars, voided sleepers, indices, offsets
    ):
        # one instance per task: a thread takes the next instance when it is free, so instances of
        # different sizes, or a core shared with other work (the runner's build process), do not
        # leave a thread idle at the end of the launch
        ti.loop_config(block_dim=1)
        for b in range(ip.shape[0]):
            _instance(ops, lay, ip, vp, st, Y, z0, Yp, hist, win, met, st_addr, y_addr, b)

    return run_batch


@ti.func
def _instance(ops: T, lay: T, ip: T, vp: T, st: T, Y: T, z0: T, Yp: T, hist: T, win: T, met: T, sa, ya, b):
    """All time steps of instance b (a train of lay.C cars; lay the launch's layout.StaticLayout)."""
    lo, o, Np, Kp, C = ti.static(lay.lo, lay.o, lay.Np, lay.Kp, lay.C)
    NVC = ti.static(NV * C)
    N, K, nT = ip[b, L.IP_N], ip[b, L.IP_K], ip[b, L.IP_T]
    dt, psi, phi = vp[b, lo.vp.dt], vp[b, lo.vp.psi], vp[b, lo.vp.phi]
    ov = ip[b, lo.ip_st]  # the instance's block of st starts here; its parts at ov + o.<part>
    fr, fw = ip[b, lo.ip_fence_read], ip[b, lo.ip_fence]  # indices Taichi cannot analyse (primitives.py)
    f = (fr, fw)
    oy = ip[b, lo.ip_y]
    alive = 1
    for n in range(nT + 1):
        if alive == 1:
            ca = 2 + n % 2  # row of A_n; A_(n-1) is in the other one (no copy A -> A_prev)
            # Zhai's scheme; first step with ψ = φ = 0 (no A_{-1}); at n = 0 no advance
            ps, ph, h = psi, phi, dt
            if n <= 1:
                ps, ph = 0.0, 0.0
            if n == 0:
                h = 0.0
            cx1, cx2 = (0.5 + ps) * h * h, ps * h * h
            cv1, cv2 = (1.0 + ph) * h, ph * h
            if n > 0:
                for d in range(NVC):
                    primitives.advance_one(st, ov + d, NVC, ca, dt, cx1, cx2, cv1, cv2)
                for part, m in ti.static(((o.q, Kp), (o.r, Np), (o.s, Np), (o.b, Np))):
                    ops.advance_rows(st, sa, f, ov + part, m, ca, h, cx1, cx2, cv1, cv2)
            _contact(ops, lay, vp, z0, st, win, ip, met, b, n, ov, sa, f)
            zl, vl = 0.0, 0.0  # ballast of sleeper i - 1; a missing neighbour is fixed
            obl = ov + o.b
            for i in range(N):
                zn, vn = 0.0, 0.0
                if i + 1 < N:
                    zn, vn = st[obl + i + 1], st[obl + Np + i + 1]
                zl, vl = _support(lay, vp, st, b, i, ov, ca, zl, vl, zn, vn)
            if n > 0:  # every sleeper's running maxima, over the steps the other running metrics cover
                osp, osl = ov + o.sp, ov + o.s
                sub = ti.Vector([osp + L.SP_KF * Np, obl, osp + L.SP_CF * Np, obl + Np])  # Kf Zb + Cf Vb
                src = ti.Vector([ov + o.fp, osl, osl + ca * Np, ov + o.fb])  # rows of layout.SLEEPER_PEAKS
                ops.peaks(st, sa, f, ov + o.mx, src, sub, Np)
            _modal_pass(ops, lay, Y, st, met, b, K, ca, ov, oy, sa, ya, f)
            st[fw] = n  # the last step done (batch.py checks it)
            for c in ti.static(range(C)):
                _vehicle(lo, vp, st, met, b, ca, ov, c)
            _record(lay, ip, Yp, st, hist, met, b, n, K, ca, ov)
            sane = 1
            for c in ti.static(range(C)):  # each car's first and last wheelset
                w = ov + NV * c + L.DOF_ZW
                if not (ti.abs(st[w]) < 1.0 and ti.abs(st[w + 3]) < 1.0):
                    sane = 0
            if sane == 0:
                alive = 0  # diverged (or NaN): stop this instance, flag the step
                met[b, lo.met.failed_step] = n
    _monitored_peaks(lay, ip, st, met, b, ov)


@ti.func
def _wheel_sines(lo: T, vp: T, b, n, c):
    """amp sin θ_j, 2 cos θ_j and 2 cos 8θ_j, θ_j = π x_wj / L, for vecops' sines at car c's 4 wheels."""
    t = n * vp[b, lo.vp.dt]
    amp, pil, v = vp[b, lo.vp.amp], vp[b, lo.vp.pi_l], vp[b, lo.vp.v]
    th = ti.Vector([pil * (vp[b, lo.vp.xw0 + 4 * c + j] + v * t) for j in range(4)])
    return amp * ti.sin(th), 2.0 * ti.cos(th), 2.0 * ti.cos(8.0 * th)


@ti.func
def _contact(ops: T, lay: T, vp: T, z0: T, st: T, win: T, ip: T, met: T, b, n, ov, sa, f):
    """Hertz contact at the 4 C wheels: P_j into met's ``force`` slots.

    The modes' shapes at the wheels, rows Yw_j of st at ``o.yw`` (used again by _modal_pass),
    by the sine recurrence car by car (sines4: the four chains overlap); the rail's displacement
    there, Yw_j · q.
    """
    lo, o, Kp = ti.static(lay.lo, lay.o, lay.Kp)
    for c in ti.static(range(lo.C)):
        s, co, c8 = _wheel_sines(lo, vp, b, n, c)
        ow = ov + o.yw + 4 * c * Kp
        ops.sines4(st, sa, f, ow, Kp, s, co, c8)
        zrw = ops.dot4_st(st, sa, f, ow, ov + o.q, Kp)  # the rail under the car's wheels 1-4
        for j in ti.static(range(4)):
            _hertz(lo, vp, z0, st, win, ip, met, b, n, 4 * c + j, zrw[j], ov + NV * c - 4 * c)


@ti.func
def _hertz(lo: T, vp: T, z0: T, st: T, win: T, ip: T, met: T, b, n, j, zrw, ov):
    """P_j = ((Zw_j - Zr(x_wj) - z0_j) / G)^(3/2), zero without contact; running extremes.
    ``ov + DOF_ZW + j`` is wheel j's displacement."""
    delta = st[ov + L.DOF_ZW + j] - zrw - z0[b, j, n]
    P = 0.0
    if delta > 0.0:
        P = ti.pow(delta / vp[b, lo.vp.G], 1.5)
    else:
        met[b, lo.met.loss_steps + j] += 1.0
    met[b, lo.met.force + j] = P
    met[b, lo.met.force_max] = ti.max(met[b, lo.met.force_max], P)
    met[b, lo.met.force_min] = ti.min(met[b, lo.met.force_min], P)
    w0 = ip[b, L.IP_WIN + j]
    if w0 >= 0 and n >= w0 and n - w0 < win.shape[2]:
        win[b, j, n - w0] = P


@ti.func
def _support(lay: T, vp: T, st: T, b, i, ov, ca, zl, vl, zn, vn):
    """Pad, ballast, subgrade and shear forces at sleeper i; sleeper and ballast accelerations.

    zl, vl and zn, vn: ballast of its neighbours. Returns this sleeper's ballast Zb, Vb (the next
    sleeper's left neighbour). All loads before the stores (Taichi reloads after a store).
    Without voided sleepers in the launch (``lay.voided`` False) the contact test is compiled out:
    with gap = 0 it changes nothing. The running maxima are not kept here but in one vectorised
    pass after this loop (primitives.peaks, from the rows stored here): a store here, even only
    where a maximum grew, makes Taichi reload every pointer.
    """
    o, Np, kw = ti.static(lay.o, lay.Np, lay.lo.vp.Kw)
    orl, osl, obl = ov + o.r, ov + o.s, ov + o.b
    Kw, Cw = vp[b, kw], vp[b, kw + 1]  # kw: the column of Kw (layout.vp_slots), Cw next
    zr, vr = st[orl + i], st[orl + Np + i]
    zs, vs, zb, vb = st[osl + i], st[osl + Np + i], st[obl + i], st[obl + Np + i]
    p = ov + o.sp + i  # support property f of sleeper i is st[p + f * Np]
    kp, cp, kb, cb = st[p + L.SP_KP * Np], st[p + L.SP_CP * Np], st[p + L.SP_KB * Np], st[p + L.SP_CB * Np]
    kf, cf, gap = st[p + L.SP_KF * Np], st[p + L.SP_CF * Np], st[p + L.SP_GAP * Np]
    ims, imb = st[p + L.SP_INV_MS * Np], st[p + L.SP_INV_MB * Np]
    frs = kp * (zr - zs) + cp * (vr - vs)
    # ballast: a voided (hanging) sleeper, gap > 0, touches the ballast only once it closes,
    # and the contact only pushes (no damper tension as the sleeper lifts off again)
    fsb = kb * (zs - zb - gap) + cb * (vs - vb)
    if ti.static(lay.voided):  # noqa: SIM102 - a compile-time test: Taichi drops the block without voided sleepers
        if gap > 0.0 and (zs - zb <= gap or fsb < 0.0):
            fsb = 0.0
    fbf = kf * zb + cf * vb
    fw = Kw * (2.0 * zb - zl - zn) + Cw * (2.0 * vb - vl - vn)
    st[osl + ca * Np + i] = (frs - fsb) * ims
    st[obl + ca * Np + i] = (fsb - fbf - fw) * imb
    st[ov + o.fp + i] = frs
    st[ov + o.fb + i] = fsb
    return zb, vb


@ti.func
def _modal_pass(ops: T, lay: T, Y: T, st: T, met: T, b, K, ca, ov, oy, sa, ya, f):
    """One pass over Yᵀ, four modes (rows) at a time: the modal accelerations
    q̈_k = -ω_k² q_k - Σ_i Frs_i Y_k(x_i) + Σ_j P_j Y_k(x_wj), and, while those rows are still in
    L1, the rail's acceleration under the sleepers Σ_k Y_k(x_i) q̈_k (its row A_n).

    dot4 of rows k..k+3 with Frs gives their q̈, then axpy4 adds those rows times q̈ into the
    rail's row; dot_axpy4 does a block's axpy4 and the next block's dot4 in one loop (bit for bit
    the same), so in the vector set neither waits on the other. The modal contact force
    Σ_j P_j Yw_j is one axpy4 of each car's wheels' rows. ``oy``: the instance's Yᵀ in Y.
    """
    lo, o, Np, Kp = ti.static(lay.lo, lay.o, lay.Np, lay.Kp)
    oq, ofp, oom, og = ov + o.q, ov + o.fp, ov + o.om2, ov + o.g
    for c in ti.static(range(lo.C)):
        P = ti.Vector([met[b, lo.met.force + 4 * c + j] for j in ti.static(range(4))])
        ops.axpy4_st(st, sa, f, og, ov + o.yw + 4 * c * Kp, Kp, 1 if c == 0 else 0, P)
    rail = ov + o.r + ca * Np
    a = ops.dot4_table(Y, ya, st, sa, f, oy, ofp, Np)  # rows k..k+3 of Yᵀ (zero past K)
    first = 1
    k = 0
    while k < K:
        qa = a  # -> q̈ of modes k..k+3 (zero past K)
        for r in ti.static(range(4)):
            kr = k + r
            if kr < K:
                qa[r] = -st[oom + kr] * st[oq + kr] - qa[r] + st[og + kr]
                st[oq + ca * Kp + kr] = qa[r]
            else:
                qa[r] = 0.0
        rows = oy + k * Np
        if k + 4 < K:  # this block's axpy with the next block's dot products
            a = ops.dot_axpy4_table(Y, ya, st, sa, f, rail, rows, Np, first, qa, rows + 4 * Np, ofp)
        else:
            ops.axpy4_table(Y, ya, st, sa, f, rail, rows, Np, first, qa)
        first = 0
        k += 4


@ti.func
def _vehicle(lo: T, vp: T, st: T, met: T, b, ca, ov, c: ti.template()):
    """Suspension forces and the accelerations of car c (half car, per rail), its DOF in the
    order of layout.VEH_DOF."""
    g = G_ACC
    e = ti.static(L.VP_PER_CAR * c)  # car c's columns of vp
    Mc, Jc, Mt, Jt, Mw = (
        vp[b, e + L.VP_MC],
        vp[b, e + L.VP_JC],
        vp[b, e + L.VP_MT],
        vp[b, e + L.VP_JT],
        vp[b, e + L.VP_MW],
    )
    Ks1, Cs1, Ks2, Cs2 = vp[b, e + L.VP_KS1], vp[b, e + L.VP_CS1], vp[b, e + L.VP_KS2], vp[b, e + L.VP_CS2]
    lc, lt = vp[b, e + L.VP_LC], vp[b, e + L.VP_LT]
    NVC = ti.static(NV * lo.C)
    X, V, A = ov + NV * c, ov + NVC + NV * c, ov + ca * NVC + NV * c  # rows of car c's state
    mp = ti.static(lo.met.force + 4 * c)  # its wheels' contact forces
    ZC, BC, ZT, BT, ZW = ti.static(L.DOF_ZC, L.DOF_BC, L.DOF_ZT, L.DOF_BT, L.DOF_ZW)
    Zc, bc, vZc, vbc = st[X + ZC], st[X + BC], st[V + ZC], st[V + BC]
    F2sum, F2mom = 0.0, 0.0
    for i in ti.static(range(2)):
        s = 1.0 - 2.0 * i  # +1 front bogie, -1 rear
        zt, btd, w1, w2 = ZT + 2 * i, BT + 2 * i, ZW + 2 * i, ZW + 2 * i + 1  # bogie i, its wheelsets
        Zt, bt, vZt, vbt = st[X + zt], st[X + btd], st[V + zt], st[V + btd]
        F2 = Ks2 * (Zc + s * lc * bc - Zt) + Cs2 * (vZc + s * lc * vbc - vZt)
        F2sum += F2
        F2mom += s * F2
        Fa = Ks1 * (Zt + lt * bt - st[X + w1]) + Cs1 * (vZt + lt * vbt - st[V + w1])
        Fb = Ks1 * (Zt - lt * bt - st[X + w2]) + Cs1 * (vZt - lt * vbt - st[V + w2])
        st[A + zt] = (Mt * g + F2 - Fa - Fb) / Mt
        st[A + btd] = -lt * (Fa - Fb) / Jt
        st[A + w1] = (Mw * g + Fa - met[b, mp + 2 * i]) / Mw
        st[A + w2] = (Mw * g + Fb - met[b, mp + 2 * i + 1]) / Mw
    st[A + ZC] = (Mc * g - F2sum) / Mc
    st[A + BC] = -lc * F2mom / Jc


@ti.func
def _record(lay: T, ip: T, Yp: T, st: T, hist: T, met: T, b, n, K, ca, ov):
    """Running maxima: the vehicles', and the rail's over the monitored sleepers (the supports'
    come from the per-sleeper maxima at the end, :func:`_monitored_peaks`); the decimated
    histories, car by car (layout.hist_slots).

    The maxima are kept in registers over the loop and stored once (a store into met inside the
    loop would reload every pointer at every sleeper).
    """
    lo, o, Np, Kp = ti.static(lay.lo, lay.o, lay.Np, lay.Kp)
    C, mi, hi = ti.static(lo.C, lo.met, lo.hist)
    ZC, ZT, ZW = ti.static(L.DOF_ZC, L.DOF_ZT, L.DOF_ZW)
    oq, orl, osl, obl = ov + o.q, ov + o.r, ov + o.s, ov + o.b
    A = ov + ca * NV * C  # the vehicles' accelerations, car c's from A + NV c
    if n > 0:
        aw = met[b, mi.wheelset_acc_max]
        for c in ti.static(range(C)):
            for j in ti.static(range(4)):
                aw = ti.max(aw, ti.abs(st[A + NV * c + ZW + j]))
        ac = met[b, mi.carbody_acc_max]
        for c in ti.static(range(C)):
            ac = ti.max(ac, ti.abs(st[A + NV * c + ZC]))
        ar, dr, ab = met[b, mi.rail_acc_max], met[b, mi.rail_deflection_max], met[b, mi.ballast_acc_max]
        for i in range(ip[b, L.IP_MON0], ip[b, L.IP_MON1]):
            ar = ti.max(ar, ti.abs(st[orl + ca * Np + i]))
            dr = ti.max(dr, st[orl + i])
            ab = ti.max(ab, ti.abs(st[obl + ca * Np + i]))
        met[b, mi.wheelset_acc_max], met[b, mi.carbody_acc_max] = aw, ac
        met[b, mi.rail_acc_max], met[b, mi.rail_deflection_max], met[b, mi.ballast_acc_max] = ar, dr, ab
    every = ip[b, L.IP_EVERY]
    if n % every == 0:
        r = n // every
        for j in range(4 * C):
            hist[b, r, hi.force + j] = met[b, mi.force + j]
        if ip[b, L.IP_HIST] == 1:
            for c in ti.static(range(C)):
                for j in range(4):
                    hist[b, r, hi.wheelset_acc + 4 * c + j] = st[A + NV * c + ZW + j]
                hist[b, r, hi.bogie_acc + 2 * c] = st[A + NV * c + ZT]
                hist[b, r, hi.bogie_acc + 2 * c + 1] = st[A + NV * c + ZT + 2]
                hist[b, r, hi.carbody_acc + c] = st[A + NV * c + ZC]
            for p in range(ip[b, L.IP_NPROBE]):
                d, a = 0.0, 0.0
                for k in range(K):
                    d += Yp[b, p, k] * st[oq + k]
                    a += Yp[b, p, k] * st[oq + ca * Kp + k]
                i = ip[b, lo.ip_probe + p]
                c = hi.probes + L.HIST_PER_PROBE * p
                hist[b, r, c + L.PROBE_DISP] = d
                hist[b, r, c + L.PROBE_RAIL_ACC] = a
                hist[b, r, c + L.PROBE_SLEEPER_ACC] = st[osl + ca * Np + i]
                hist[b, r, c + L.PROBE_BALLAST_ACC] = st[obl + ca * Np + i]
                hist[b, r, c + L.PROBE_RAIL_SEAT] = st[ov + o.fp + i]
                hist[b, r, c + L.PROBE_SLEEPER_DISP] = st[osl + i]
                hist[b, r, c + L.PROBE_BALLAST_FORCE] = st[ov + o.fb + i]


@ti.func
def _monitored_peaks(lay: T, ip: T, st: T, met: T, b, ov):
    """The support metrics over the monitored sleepers, from the per-sleeper maxima (the same
    values as maxima taken at every step over those sleepers: a maximum of maxima)."""
    mi, Np = ti.static(lay.lo.met, lay.Np)
    fp, as_ = met[b, mi.pad_force_max], met[b, mi.sleeper_acc_max]
    fb, fs = met[b, mi.ballast_force_max], met[b, mi.subgrade_force_max]
    for i in range(ip[b, L.IP_MON0], ip[b, L.IP_MON1]):
        m = ov + lay.o.mx + i
        fp = ti.max(fp, st[m + L.SX_FP * Np])
        as_ = ti.max(as_, st[m + L.SX_AS * Np])
        fb = ti.max(fb, st[m + L.SX_FB * Np])
        fs = ti.max(fs, st[m + L.SX_FS * Np])
    met[b, mi.pad_force_max], met[b, mi.sleeper_acc_max] = fp, as_
    met[b, mi.ballast_force_max], met[b, mi.subgrade_force_max] = fb, fs

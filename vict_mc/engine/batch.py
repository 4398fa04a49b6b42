"""Packing a batch of assembled models into the kernel's arrays, and the results back out."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..model.assembly import N_VEH, Model
from . import layout as L
from . import runtime
from .metric_table import MET_METRIC_SLOTS


def _unpack(cls, met: np.ndarray, C: int = 1):
    """From one instance's row of the kernel's ``met`` (layout.met_slots of C cars)."""
    values = {}
    for (name, size), o in zip(L.met_slots(C), L.met_index(C), strict=False):
        values[name] = met[o : o + size].copy() if size > 1 else float(met[o])
    values["failed_step"] = int(values["failed_step"])
    return cls(**values)


def _peaks_class() -> type:
    """:class:`Peaks`, a field per slot of layout.met_slots: the table of metrics' slots
    (metric_table.MET_METRIC_SLOTS) between the kernel's own."""
    docs = {"force": "the last step's contact force of each wheel, (4 C,) for C cars [N]",
            "failed_step": "the step at which the instance diverged, -1 if it did not"}  # fmt: skip
    docs |= {slot.name: slot.doc for slot in MET_METRIC_SLOTS}
    types = {name: np.ndarray if size > 1 else float for name, size in L.MET_SLOTS} | {"failed_step": int}
    lines = "\n".join(f"* ``{name}``: {docs[name]}" for name, _ in L.MET_SLOTS)
    cls = dataclasses.make_dataclass("Peaks", [(name, types[name]) for name, _ in L.MET_SLOTS], frozen=True,
                                     namespace={"unpack": classmethod(_unpack)})  # fmt: skip
    cls.__module__ = __name__
    cls.__doc__ = (
        "The kernel's running values of one instance, by the names of layout.met_slots (SI; a "
        f"per-wheel slot (4 C,) for C cars; ``unpack(met, C)`` reads them from met):\n\n{lines}"
    )
    return cls


Peaks = _peaks_class()


@dataclass(frozen=True, eq=False)
class RawResult:
    """What the kernel produced for one instance (SI units)."""

    model: Model
    t_hist: np.ndarray
    """Times of the decimated histories [s], (R,)."""
    hist: np.ndarray
    """Decimated histories (R, C), channels as layout.HIST_SLOTS then PROBE_SLOTS per probe
    (read them by name: :attr:`forces`, :attr:`vehicle_acc`, :meth:`probe`)."""
    windows: np.ndarray
    """Full-rate force of each wheel around the first discrete defect, (4 C, W) for C cars [N]."""
    met: np.ndarray
    """The kernel's running metrics as it left them (read them by name: :attr:`peaks`)."""
    kernel: str = ""
    """The kernel that ran it: "vector" or "portable" (kernels.resolve)."""
    sleeper_max: np.ndarray | None = None
    """The kernel's per-sleeper running maxima, (len(layout.SLEEPER_PEAKS), N) (read them by
    name: :attr:`sleeper_peaks`)."""

    @property
    def sleeper_peaks(self) -> dict[str, np.ndarray]:
        """Every sleeper's maxima over the steps n >= 1 (up to the failed step of a diverged
        instance), by the names of layout.SLEEPER_PEAKS, each (N,): rail-seat (pad) force [N],
        sleeper displacement [m, downward], sleeper |acceleration| [m/s²], ballast and subgrade
        forces [N]; forces compression positive, signed maxima."""
        return {name: self.sleeper_max[k] for k, name in enumerate(L.SLEEPER_PEAKS)}

    @property
    def n_cars(self) -> int:
        """Cars of the train (1: a single car)."""
        return self.model.n_cars

    @property
    def peaks(self) -> Peaks:
        """The kernel's running values (:class:`Peaks`)."""
        return Peaks.unpack(self.met, self.n_cars)

    @property
    def failed_step(self) -> int:
        return self.peaks.failed_step

    @property
    def forces(self) -> np.ndarray:
        """Contact force of wheels 1-4 C, (R, 4 C) [N], C cars."""
        force, wheelset, _, _, _ = L.hist_index(self.n_cars)
        return self.hist[:, force:wheelset]

    @property
    def vehicle_acc(self) -> np.ndarray:
        """Accelerations of wheelsets 1-4 C, bogies 1-2 C and car bodies 1-C, (R, 7 C) [m/s²]
        (histories enabled only)."""
        _, wheelset, _, _, veh = L.hist_index(self.n_cars)
        return self.hist[:, wheelset:veh]

    def probe(self, p: int) -> dict[str, np.ndarray]:
        """Probe p's histories (histories enabled only), by the names of layout.PROBE_SLOTS:
        rail displacement [m], rail, sleeper and ballast accelerations [m/s²], and at the
        probe's nearest sleeper the rail-seat (pad) force [N, compression positive], the
        sleeper's displacement [m, downward] and the ballast force [N], each (R,)."""
        return {name: self.hist[:, L.probe_channel(p, name, self.n_cars)] for name in L.PROBE_SLOTS}


def memory_per_instance(model: Model, histories: bool) -> int:
    """Bytes the kernel arrays take for one instance (the chunk's memory is B times this)."""
    N, K, T, n = L.padded_n(model.N), L.padded_k(model.K), model.n_steps, model.n_cars
    R = T // model.case.solver.output_every + 1
    C = L.hist_channels(histories, len(model.probes_x), n)
    floats = (
        L.vp_slots(n)[-1] + L.st_offsets(N, K, n)["end"] + 4 * n * (T + 1) + len(model.probes_x) * K
        + R * C + 4 * n * model.window_len + L.met_index(n)[-1]
    )  # fmt: skip
    return 8 * (floats + N * K)


def run_models(models: list[Model], threads: int | None = None) -> list[RawResult]:
    """Run a batch of models (instances are independent): one kernel launch per kernel
    (``solver.kernel``, resolved), padded size, number of cars and whether there are voided
    sleepers (the kernel is compiled for each, see kernels.py)."""
    runtime.init(threads)
    from . import kernels  # after ti.init

    groups: dict[tuple, list[int]] = {}
    for b, m in enumerate(models):
        kernel = kernels.resolve(m.case.solver.kernel)
        key = (kernel, L.padded_n(m.N), L.padded_k(m.K), bool(np.any(m.supports.gap > 0)), m.n_cars)
        groups.setdefault(key, []).append(b)
    out: list[RawResult | None] = [None] * len(models)
    for (kernel, _, _, voided, _), idx in groups.items():
        for b, res in zip(idx, _run_launch([models[b] for b in idx], kernel, voided), strict=True):
            out[b] = res
    return out


def _run_launch(models: list[Model], kernel: str, voided: bool) -> list[RawResult]:
    """One launch of ``kernel`` over models that share the padded sizes and the number of cars;
    ``voided``: whether any has a voided sleeper."""
    from .kernels import run_batch

    B = len(models)
    (n,) = {m.n_cars for m in models}
    lo = L.kernel_layout(n)
    Km = max(L.padded_k(m.K) for m in models)
    Tm = max(m.n_steps for m in models)
    Pm = max(len(m.probes_x) for m in models)
    hist_on = any(m.case.histories.enabled for m in models)
    Rm = max(m.n_steps // m.case.solver.output_every + 1 for m in models)
    Wm = max(m.window_len for m in models)
    C = L.hist_channels(hist_on, Pm, n)

    # each instance's blocks of the flat arrays, at offsets that depend on the batch only
    # through their start: the kernel's arithmetic per instance is the same in any batch
    sizes = [(L.padded_n(m.N), L.padded_k(m.K)) for m in models]
    st_len = np.array([L.st_offsets(Np, Kp, n)["end"] for Np, Kp in sizes])
    y_len = np.array([Np * Kp for Np, Kp in sizes])
    st_off = np.concatenate([[0], np.cumsum(st_len)])
    y_off = np.concatenate([[0], np.cumsum(y_len)])
    if max(st_off[-1], y_off[-1]) >= 2**31:
        raise ValueError("batch too large for the kernel's 32-bit indices: use smaller chunks")

    ip = np.zeros((B, lo.ip_probe + max(Pm, 1)), dtype=np.int32)
    vp = np.zeros((B, lo.vp.end))
    st = aligned_zeros(st_off[-1], np.float64)
    Y = aligned_zeros(y_off[-1], np.float64)
    z0 = np.zeros((B, 4 * n, Tm + 1))
    Yp = np.zeros((B, max(Pm, 1), Km))
    met = np.zeros((B, lo.met.end))
    for b, m in enumerate(models):
        ip[b, lo.ip_st], ip[b, lo.ip_y] = st_off[b], y_off[b]
        o = L.st_offsets(*sizes[b], n)
        ip[b, lo.ip_fence], ip[b, lo.ip_fence_read] = st_off[b] + o["fence"], st_off[b] + o["fence_read"]
        _pack(m, b, ip, vp, st[st_off[b] : st_off[b + 1]], Y[y_off[b] : y_off[b + 1]], z0, Yp, met, hist_on)
    hist = np.zeros((B, Rm, C))
    win = np.full((B, 4 * n, Wm), np.nan)
    # the vector kernel's vecops.bc calls take st and Y by address: Taichi passes these contiguous
    # NumPy arrays to the kernel as they are (no copy), so the addresses are the kernel's too
    assert st.flags.c_contiguous and Y.flags.c_contiguous
    assert st.ctypes.data % L.ALIGN == 0 and Y.ctypes.data % L.ALIGN == 0
    ((Np, Kp),) = set(sizes)
    run_batch(kernel)(
        ip, vp, st, Y, z0, Yp, hist, win, met, st.ctypes.data, Y.ctypes.data, L.static_layout(Np, Kp, n, voided)
    )
    done = st[ip[:, lo.ip_fence]]
    steps = np.array([m.n_steps for m in models])
    failed = met[:, lo.met.failed_step]
    if np.any((failed < 0) & (done != steps)):  # pragma: no cover - a kernel bug, not bad input
        raise RuntimeError("the kernel stopped before the last step of an instance that did not fail")
    out = []
    for b, m in enumerate(models):
        R = m.n_steps // m.case.solver.output_every + 1
        t_hist = np.arange(R) * m.case.solver.output_every * m.dt
        c = L.hist_channels(m.case.histories.enabled, len(m.probes_x), n)
        windows = win[b, :, : m.window_len].copy()
        o = L.st_offsets(*sizes[b], n)
        mx = st[st_off[b] + o["mx"] : st_off[b] + o["fence"]].reshape(L.SLEEPER_LEN, -1)[:, : m.N].copy()
        out.append(RawResult(m, t_hist, hist[b, :R, :c].copy(), windows, met[b].copy(), kernel, mx))
    return out


def aligned_zeros(n: int, dtype) -> np.ndarray:
    """Zeros, n of them, starting at a multiple of layout.ALIGN bytes (NumPy's large arrays
    start 16 bytes past one, which splits every 512-bit load in vecops.bc across two lines)."""
    dtype = np.dtype(dtype)
    buf = np.zeros(n + L.ALIGN // dtype.itemsize, dtype)
    skip = (-buf.ctypes.data % L.ALIGN) // dtype.itemsize
    return buf[skip : skip + n]


def _pack(m: Model, b, ip, vp, st, Y, z0, Yp, met, hist_on) -> None:
    """Instance b into its rows of ip, vp, z0, Yp, met and its blocks st, Y of the flat arrays."""
    N, K, T, C = m.N, m.K, m.n_steps, m.n_cars
    Np, Kp = L.padded_n(N), L.padded_k(K)
    lo = L.kernel_layout(C)
    sup, sol = m.supports, m.case.solver
    P = len(m.probes_x)
    ip[b, L.IP_N], ip[b, L.IP_K], ip[b, L.IP_T] = N, K, T
    ip[b, L.IP_EVERY] = sol.output_every
    ip[b, L.IP_HIST] = int(m.case.histories.enabled and hist_on)
    ip[b, L.IP_MON0], ip[b, L.IP_MON1] = m.monitor
    ip[b, L.IP_NPROBE] = P
    ip[b, L.IP_WIN : L.IP_WIN + 4 * C] = m.window_start
    nearest = np.abs(sup.x[None, :] - m.probes_x[:, None]).argmin(axis=1)
    ip[b, lo.ip_probe : lo.ip_probe + P] = nearest
    for c, car in enumerate(m.cars):
        vp[b, L.VP_PER_CAR * c : L.VP_PER_CAR * (c + 1)] = [getattr(car, name) for name in L.VP_CAR_FIELDS]
    vp[b, lo.vp.v : lo.vp.xw0] = [
        m.v, m.G, m.dt, sol.psi, sol.phi, sup.Kw, sup.Cw,
        math.sqrt(2.0 / (m.case.track.m * sup.length)), math.pi / sup.length,
    ]  # fmt: skip
    vp[b, lo.vp.xw0 : lo.vp.end] = m.x_w0
    o = L.st_offsets(Np, Kp, C)
    sp = st[o["sp"] : o["yw"]].reshape(L.SP_LEN, Np)
    for f, name in enumerate(L.SP_FIELDS):
        sp[f, :N] = getattr(sup, name)
    sp[L.SP_INV_MS, :N] = 1.0 / sup.Ms
    sp[L.SP_INV_MB, :N] = 1.0 / sup.Mb
    st[o["om2"] : o["om2"] + K] = m.omega2
    Y.reshape(Kp, Np)[:K, :N] = m.Y.T  # zero padding: the products run over Kp, Np
    z0[b, :, : T + 1] = m.z0
    Yp[b, :P, :K] = m.rail_mode_shapes(m.probes_x)
    X0 = m.X0  # initial displacements (row 0 of each part; V and A start at zero)
    nv = N_VEH * C
    st[o["veh"] : o["veh"] + nv] = X0[:nv]
    st[o["q"] : o["q"] + K] = X0[nv : nv + K]
    st[o["r"] : o["r"] + N] = m.Y @ X0[nv : nv + K]  # rail under the sleepers
    st[o["s"] : o["s"] + N] = X0[nv + K : nv + K + N]
    st[o["b"] : o["b"] + N] = X0[nv + K + N :]
    for (name, size), k in zip(L.met_slots(C), L.met_index(C), strict=False):
        met[b, k : k + size] = L.MET_START[name]
    mx = st[o["mx"] : o["fence"]].reshape(L.SLEEPER_LEN, Np)
    mx[:] = np.array(L.SLEEPER_START)[:, None]

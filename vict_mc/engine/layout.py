"""Layouts of the kernel's arrays, shared by the kernel (kernels.py) and the packing (batch.py).

Each instance's state and per-sleeper data live in one flat float array ``st`` from offset
``ip[b, IP_ST]``, its mode shapes in one flat array ``Y`` from ``ip[b, IP_Y]``: Taichi reloads an
ndarray's pointer and shape after every store (it cannot rule out aliasing), so a flat array
indexed by offset + i costs one reload per access instead of a pointer, two strides and a
multiply. N and K are rounded up to multiples of PAD_N and PAD_K (zero-padded): the vectorised
loops then need no scalar tail.
"""

from typing import NamedTuple

from .metric_table import MET_METRIC_SLOTS, SLEEPER_ROWS

PAD_N = 8  # sleepers: a 512-bit vector of doubles. The rows of Yᵀ are Np long; vecops.bc's dot
# products take 16 a trip, then the last 8 (bit for bit a trip over 8 more zeros)
PAD_K = 16  # modes: vecops.bc's passes take rows of Yᵀ four at a time (the padding measured
# fastest: reports/performance_log.md, also for PAD_N)
ALIGN = 64  # bytes: st and Y start on a cache line, and so does every row vecops.bc reads or
# writes (a 512-bit load that straddles two lines costs two)


def padded_n(n: int) -> int:
    """Sleepers n rounded up to a multiple of PAD_N (the kernel's Np)."""
    return -(-n // PAD_N) * PAD_N


def padded_k(k: int) -> int:
    """Modes k rounded up to a multiple of PAD_K (the kernel's Kp)."""
    return -(-k // PAD_K) * PAD_K


def _slots(parts: tuple[tuple[str, int], ...]) -> dict[str, int]:
    """The first index of each named part laid end to end, and the length ("end")."""
    out, o = {}, 0
    for name, size in parts:
        out[name] = o
        o += size
    return out | {"end": o}


# integer parameters ip[b, :]; a train of C cars has 4 C wheels (ip_slots etc. take C; the
# module's constants are those of one car)
IP_N, IP_K, IP_T, IP_EVERY, IP_HIST, IP_MON0, IP_MON1, IP_NPROBE = range(8)
IP_WIN = 8  # 4 C values: first step of each wheel's full-rate force window (-1: none)


def ip_slots(C: int = 1) -> tuple[int, int, int, int, int]:
    """IP_ST, IP_Y (offsets into st and Y; the padded N and K are the kernel's template
    arguments), IP_FENCE (index into st of the instance's write fence, which holds the last
    step done), IP_FENCE_READ (its read fence, primitives.fence_read) and IP_PROBE (P values:
    nearest sleeper of each probe), for C cars: after the 4 C window starts."""
    o = IP_WIN + 4 * C
    return o, o + 1, o + 2, o + 3, o + 4


IP_ST, IP_Y, IP_FENCE, IP_FENCE_READ, IP_PROBE = ip_slots(1)
IP_BASE = IP_PROBE

# float parameters vp[b, :] (SI): per car its half-car masses and per-side suspension, then the
# shared ones, then the 4 C wheel positions at t = 0
VP_CAR_FIELDS = ("Mc", "Jc", "Mt", "Jt", "Mw", "Ks1", "Cs1", "Ks2", "Cs2", "lc", "lt")
(VP_MC, VP_JC, VP_MT, VP_JT, VP_MW, VP_KS1, VP_CS1, VP_KS2, VP_CS2, VP_LC, VP_LT) = range(11)  # car 0's
VP_PER_CAR = len(VP_CAR_FIELDS)
VP_SHARED = ("v", "G", "dt", "psi", "phi", "Kw", "Cw", "amp", "pi_l")


def vp_slots(C: int = 1) -> tuple[int, ...]:
    """(VP_V, VP_G, VP_DT, VP_PSI, VP_PHI, VP_KW, VP_CW, VP_AMP, VP_PI_L, VP_XW0, VP_LEN) for C
    cars: car c's fields at c VP_PER_CAR + VP_MC ..."""
    o = VP_PER_CAR * C
    return (*range(o, o + len(VP_SHARED)), o + len(VP_SHARED), o + len(VP_SHARED) + 4 * C)


(VP_V, VP_G, VP_DT, VP_PSI, VP_PHI, VP_KW, VP_CW, VP_AMP, VP_PI_L, VP_XW0, VP_LEN) = vp_slots(1)

# support properties, SP_LEN rows of Np values in st
SP_FIELDS = ("Kp", "Cp", "Kb", "Cb", "Kf", "Cf", "gap")
SP_KP, SP_CP, SP_KB, SP_CB, SP_KF, SP_CF, SP_GAP = range(7)
SP_INV_MS, SP_INV_MB = 7, 8  # 1/Ms, 1/Mb
SP_LEN = 9

# State rows [X, V, A_even, A_odd]: A_n is in row 2 + n % 2, so A_(n-1) needs no copy.
# Instance block of st, in order: vehicle 4 x 10 C (C cars), modes 4 x Kp, rail under the
# sleepers 4 x Np, sleepers 4 x Np, ballast 4 x Np, pad force Np, ballast force Np, ω² Kp,
# supports SP_LEN x Np, the modes' shapes at the 4 C wheels 4 C x Kp, their modal
# contact force Kp, the per-sleeper running maxima SLEEPER_LEN x Np, the write fence (the last
# step done) and the read fence (primitives.py). Every part is a multiple of ALIGN bytes long
# but the fences, so the block's length is rounded up to one: every row of every instance
# starts on a line.
VEH_DOF = ("Zc", "beta_c", "Zt1", "beta_t1", "Zt2", "beta_t2", "Zw1", "Zw2", "Zw3", "Zw4")
"""A car's vehicle DOF in the kernel, in the order of the assembled model (vict_mc.model.assembly):
the car body's bounce and pitch, the front then the rear bogie's bounce and pitch, wheelsets 1-4."""
ST_VEH = len(VEH_DOF)  # vehicle DOF a car (assembly.N_VEH); a train of C cars has 10 C, car by car
DOF_ZC, DOF_BC, DOF_ZT, DOF_BT, DOF_ZW = (VEH_DOF.index(n) for n in ("Zc", "beta_c", "Zt1", "beta_t1", "Zw1"))
"""A car's DOF: the car body's bounce and pitch; bogie i's (0 front, 1 rear) bounce DOF_ZT + 2 i and
pitch DOF_BT + 2 i; wheelset j's (0-3) bounce DOF_ZW + j."""

# per-sleeper running maxima, rows of Np in st at "mx", from the table of metrics
# (metric_table.SLEEPER_ROWS): the kernel updates them at every step n >= 1 (the steps the other
# running metrics cover) from the rows of pad force, sleeper displacement and acceleration,
# ballast force, and the subgrade force from the ballast's state (primitives.peaks: one
# vectorised pass, which computes the last row and keeps the acceleration's as a magnitude);
# batch.RawResult.sleeper_peaks unpacks them (SI). Pad (rail-seat), ballast and subgrade forces
# are compression positive and their maxima signed (the largest compression; negative if the
# support was in tension throughout); the sleeper's displacement is positive downward (signed
# maximum); its acceleration a magnitude.
SLEEPER_PEAKS = tuple(row.name for row in SLEEPER_ROWS)
SX_FP, SX_ZS, SX_AS, SX_FB, SX_FS = (SLEEPER_PEAKS.index(name) for name in (
    "rail_seat_force", "sleeper_disp", "sleeper_acc", "ballast_force", "subgrade_force"))  # fmt: skip
SLEEPER_LEN = len(SLEEPER_PEAKS)
SLEEPER_START = tuple(row.start for row in SLEEPER_ROWS)  # signed maxima start at -BIG, a magnitude's at 0


def _st_parts(Np: int, Kp: int, C: int = 1) -> tuple[tuple[str, int], ...]:
    return (("veh", 4 * ST_VEH * C), ("q", 4 * Kp), ("r", 4 * Np), ("s", 4 * Np), ("b", 4 * Np),
            ("fp", Np), ("fb", Np), ("om2", Kp), ("sp", SP_LEN * Np), ("yw", 4 * C * Kp), ("g", Kp),
            ("mx", SLEEPER_LEN * Np), ("fence", 1), ("fence_read", 1))  # fmt: skip


def st_offsets(Np: int, Kp: int, C: int = 1) -> dict[str, int]:
    """Offsets of the parts of one instance's block of st (a train of C cars), and its length ("end")."""
    out = _slots(_st_parts(Np, Kp, C))
    line = ALIGN // 8
    return out | {"end": -(-out["end"] // line) * line}


StOffsets = NamedTuple("StOffsets", [(name, int) for name in st_offsets(0, 0)])
"""st_offsets as a named tuple: what the kernel takes at compile time (``ti.static`` takes
tuples, not dicts)."""


def st_offsets_static(Np: int, Kp: int, C: int = 1) -> StOffsets:
    """:func:`st_offsets` as a :data:`StOffsets` (the kernel's ``o.q``, ``o.r``, ...)."""
    return StOffsets(**st_offsets(Np, Kp, C))


# running metrics met[b, :]: the kernel's own slots (the wheels' current forces, the failed step)
# around the metrics' slots of the table of metrics (metric_table.MET_METRIC_SLOTS); the kernel
# writes them at kernel_layout(C).met.<name>, and batch.Peaks unpacks them into fields of these names (SI)


def met_slots(C: int = 1) -> tuple[tuple[str, int], ...]:
    """The slots of met for a train of C cars (4 C wheels): (name, size)."""
    return (
        ("force", 4 * C),  # the current contact force of each wheel (the kernel's P_j, not a metric)
        *((slot.name, 4 * C if slot.per_wheel else 1) for slot in MET_METRIC_SLOTS),
        ("failed_step", 1),  # the step at which the instance diverged, -1 if it did not
    )


MET_START = {"force": 0.0, "failed_step": -1.0} | {slot.name: slot.start for slot in MET_METRIC_SLOTS}
"""The start value of each slot of met, by name."""


def met_index(C: int = 1) -> tuple[int, ...]:
    """The first index of each slot of met_slots(C), in order, then met's length."""
    out = _slots(met_slots(C))
    return (*(out[name] for name, _ in met_slots(C)), out["end"])


MET_SLOTS = met_slots(1)
MET = _slots(MET_SLOTS)
MET_LEN = MET["end"]

# history channels hist[b, r, :], named once here: the forces, then (if histories are enabled)
# the vehicle's accelerations, then PROBE_SLOTS for each probe (batch.RawResult unpacks them)


def hist_slots(C: int = 1) -> tuple[tuple[str, int], ...]:
    """The vehicle's channels of hist for C cars, car by car within each."""
    return (("force", 4 * C), ("wheelset_acc", 4 * C), ("bogie_acc", 2 * C), ("carbody_acc", C))


def hist_index(C: int = 1) -> tuple[int, ...]:
    """(HIST_FORCE, HIST_WHEELSET, HIST_BOGIE, HIST_CARBODY, HIST_VEH) for C cars: HIST_VEH the
    first probe's first channel; without histories the forces alone, HIST_WHEELSET of them."""
    h = _slots(hist_slots(C))
    return (*(h[n] for n, _ in hist_slots(C)), h["end"])


HIST_SLOTS = hist_slots(1)
# m, m/s², m/s², m/s², then N, m, N: the rail's two at the probe, the rest at its nearest sleeper
PROBE_SLOTS = ("rail_disp", "rail_acc", "sleeper_acc", "ballast_acc", "rail_seat_force", "sleeper_disp",
               "ballast_force")  # fmt: skip
HIST = _slots(HIST_SLOTS)
HIST_FORCE, HIST_WHEELSET, HIST_BOGIE, HIST_CARBODY, HIST_VEH = hist_index(1)
HIST_FORCES = HIST_WHEELSET  # channels without histories: the forces alone
HIST_PER_PROBE = len(PROBE_SLOTS)
(PROBE_DISP, PROBE_RAIL_ACC, PROBE_SLEEPER_ACC, PROBE_BALLAST_ACC, PROBE_RAIL_SEAT, PROBE_SLEEPER_DISP,
 PROBE_BALLAST_FORCE) = range(HIST_PER_PROBE)  # fmt: skip


def hist_channels(histories: bool, n_probes: int, C: int = 1) -> int:
    """Channels of an instance's histories (C cars): the forces alone, or with histories
    enabled the vehicle's accelerations and n_probes probes' too."""
    _, wheelset, _, _, veh = hist_index(C)
    return veh + HIST_PER_PROBE * n_probes if histories else wheelset


def probe_channel(p: int, name: str, C: int = 1) -> int:
    """The channel of probe p's ``name`` (one of PROBE_SLOTS), C cars."""
    return hist_index(C)[-1] + HIST_PER_PROBE * p + PROBE_SLOTS.index(name)


VpIndex = NamedTuple("VpIndex", [(name, int) for name in VP_SHARED] + [("xw0", int), ("end", int)])
"""vp_slots by name."""

MetIndex = NamedTuple("MetIndex", [(name, int) for name, _ in MET_SLOTS] + [("end", int)])
"""met_index by the names of met_slots."""

HistIndex = NamedTuple("HistIndex", [(name, int) for name, _ in HIST_SLOTS] + [("probes", int)])
"""hist_index by the names of hist_slots; ``probes`` the first probe's first channel."""


class KernelLayout(NamedTuple):
    """The indices the kernel takes at compile time for a train of C cars (``ti.static``)."""

    C: int
    ip_st: int
    ip_y: int
    ip_fence: int
    ip_fence_read: int
    ip_probe: int
    vp: VpIndex
    met: MetIndex
    hist: HistIndex


def kernel_layout(C: int) -> KernelLayout:
    """The :class:`KernelLayout` of C cars."""
    return KernelLayout(C, *ip_slots(C), VpIndex(*vp_slots(C)), MetIndex(*met_index(C)), HistIndex(*hist_index(C)))


class StaticLayout(NamedTuple):
    """Everything the kernel of one launch takes at compile time (``ti.template()``): the padded
    sizes, the number of cars, whether any instance has a voided sleeper, the indices of ip,
    vp, met and hist (:class:`KernelLayout`) and the offsets of the parts of an instance's block
    of st from its start (:class:`StOffsets`). With the instance's base offset into st, that is
    every index the kernel uses."""

    Np: int
    Kp: int
    C: int
    voided: bool
    lo: KernelLayout
    o: StOffsets


def static_layout(Np: int, Kp: int, C: int, voided: bool) -> StaticLayout:
    """The :class:`StaticLayout` of a launch of padded sizes Np, Kp and C cars."""
    return StaticLayout(Np, Kp, C, bool(voided), kernel_layout(C), st_offsets_static(Np, Kp, C))

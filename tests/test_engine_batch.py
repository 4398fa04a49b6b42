"""Batch independence and Taichi configuration traps (see shared/TAICHI_NOTES.md)."""

import dataclasses
import os

import numpy as np
import pytest
from helpers import make_case

from vict_mc.engine import runtime
from vict_mc.engine.batch import run_models
from vict_mc.engine.layout import padded_k, padded_n
from vict_mc.model.assembly import assemble
from vict_mc.model.irregularity import Corrugation, DippedJoint, StepJoint, WheelFlat
from vict_mc.model.params import Solver


def _mixed_models():
    cases = [
        make_case(80.0, [DippedJoint(0.02, 1.5)]),
        make_case(40.0, [StepJoint(1e-3, 1.0)]),
        make_case(120.0, [WheelFlat(0.05, wheel=1, position_m=0.5)]),
        make_case(60.0, [Corrugation(0.1, 1e-4, 0.5, 1.0)], solver=Solver(margin_m=4.0, modes=60, run_distance_m=2.0)),
        make_case(100.0, [DippedJoint(0.01, 2.5, shape="rounded")], solver=Solver(margin_m=2.0)),
        make_case(70.0, solver=Solver(margin_m=3.0, run_distance_m=1.0)),
        make_case(90.0, [StepJoint(-1e-3, 1.0)]),
    ]
    models = [assemble(c) for c in cases]
    sup = models[0].supports  # and one with two voided sleepers (a launch of its own)
    gap = np.zeros(sup.n)
    gap[[8, 9]] = (0.5e-3, 1e-3)
    return [*models, assemble(dataclasses.replace(cases[0], supports=sup.replace(gap=gap)))]


def _same(a, b):
    assert np.array_equal(a.hist, b.hist) and np.array_equal(a.met, b.met)
    assert np.array_equal(a.sleeper_max, b.sleeper_max)  # the per-sleeper maxima too
    assert np.array_equal(a.windows, b.windows, equal_nan=True)


@pytest.mark.slow
def test_results_do_not_depend_on_batch_or_threads():
    models = _mixed_models()
    assert len({(m.N, m.K, m.n_steps) for m in models[:-1]}) == len(models) - 1  # really mixed
    assert len({(padded_n(m.N), padded_k(m.K)) for m in models}) > 1  # more than one launch (and kernel)
    assert models[-1].supports.n == models[0].supports.n and np.any(models[-1].supports.gap > 0)
    runtime.init(2)
    together = run_models(models, threads=2)
    for i in (0, -1):  # the same padded size, without and with voided sleepers
        _same(run_models([models[i]], threads=2)[0], together[i])
    assert not np.array_equal(together[0].hist, together[-1].hist)
    reordered = run_models(models[::-1], threads=2)[::-1]
    for a, b in zip(together, reordered, strict=True):
        _same(a, b)
    one_thread = run_models(models, threads=1)
    for a, b in zip(together, one_thread, strict=True):
        _same(a, b)
    runtime.init(None)


def test_the_kernel_that_runs_is_the_one_the_environment_asks_for():
    """CI runs this file again with VICT_MC_KERNEL=portable: that run must be the portable kernel's."""
    asked = os.environ.get("VICT_MC_KERNEL", "auto")
    ran = run_models([assemble(make_case(80.0, solver=Solver(margin_m=3.0, run_distance_m=0.2)))])[0].kernel
    assert ran == asked if asked != "auto" else ran in ("vector", "portable")


def test_kernel_reads_back_what_it_wrote():
    """The silent miscompile of cache_loop_invariant_global_vars=True would break the running
    maxima; compare the kernel's metrics with the same maxima taken from its histories."""
    m = assemble(make_case(80.0, [DippedJoint(0.02, 1.5)], solver=Solver(margin_m=3.0, output_every=1)))
    raw = run_models([m])[0]

    assert raw.peaks.force_max == pytest.approx(raw.forces[1:].max(), rel=0, abs=0)
    assert raw.peaks.force_min == pytest.approx(min(raw.forces[1:].min(), raw.forces[0].min()))
    assert runtime.config()["cache_loop_invariant_global_vars"] is False


def test_per_sleeper_maxima_are_taken_every_step_not_from_histories():
    """Every sleeper's maxima equal the maxima of its full-rate probe histories exactly (the
    same values, step by step), and a history decimated by 10 reads the rail-seat force's
    maximum no higher; over the monitored sleepers they are the instance's support metrics."""
    case = make_case(80.0, [DippedJoint(0.02, 1.5)], solver=Solver(margin_m=3.0, output_every=1))
    m0 = assemble(case)
    lo, hi = m0.monitor
    probes = tuple(m0.supports.x[lo:hi] - m0.x_w0[0])
    full = dataclasses.replace(case, histories=dataclasses.replace(case.histories, enabled=True, probes_m=probes))
    raw = run_models([assemble(full)])[0]
    pk, mx = raw.peaks, raw.sleeper_peaks
    for p, i in enumerate(range(lo, hi)):
        probe = raw.probe(p)
        assert mx["rail_seat_force"][i] == probe["rail_seat_force"][1:].max()
        assert mx["sleeper_disp"][i] == probe["sleeper_disp"][1:].max()
        assert mx["ballast_force"][i] == probe["ballast_force"][1:].max()
        assert mx["sleeper_acc"][i] == np.abs(probe["sleeper_acc"][1:]).max()
    assert pk.pad_force_max == mx["rail_seat_force"][lo:hi].max()
    assert pk.ballast_force_max == mx["ballast_force"][lo:hi].max()
    assert pk.subgrade_force_max == mx["subgrade_force"][lo:hi].max()
    assert pk.sleeper_acc_max == mx["sleeper_acc"][lo:hi].max()
    decimated = raw.probe(int(np.argmax(mx["rail_seat_force"][lo:hi])))["rail_seat_force"][::10]
    assert decimated.max() <= mx["rail_seat_force"][lo:hi].max()


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_kernel_rows_start_on_a_cache_line(dtype):
    """st and Y start on a line, and so does every part of every instance's block of st (a
    512-bit load across two lines costs two: reports/performance.md)."""
    from vict_mc.engine import layout as L
    from vict_mc.engine.batch import aligned_zeros

    for n in (1, 7, 1000, 100_003):
        a = aligned_zeros(n, dtype)
        assert a.ctypes.data % L.ALIGN == 0 and a.shape == (n,) and a.dtype == dtype and not a.any()
    line = L.ALIGN // 8
    for Np, Kp in ((L.PAD_N, L.PAD_K), (128, 256), (L.padded_n(45), L.padded_k(90))):
        offsets = L.st_offsets(Np, Kp)
        assert all(o % line == 0 for name, o in offsets.items() if not name.startswith("fence")), offsets
        assert offsets["end"] > max(offsets["fence"], offsets["fence_read"])


def test_offline_cache_folder_depends_on_every_flag_and_the_bitcode():
    """Taichi's offline cache ignores some init flags and the linked bitcode (TAICHI_NOTES):
    a change in either must lead to another folder, so no stale kernel is reused."""
    from vict_mc.engine.vecops import BC

    flags = dict(cpu_max_num_threads=2, make_cpu_multithreading_loop=False, cache_loop_invariant_global_vars=False)
    bitcode = BC.read_bytes()
    here = runtime._cache_dir(flags, bitcode)
    assert here == runtime._cache_dir(dict(reversed(flags.items())), bitcode)  # order does not matter
    assert here == runtime._cache_dir(flags)  # the shipped bitcode is the default
    for key in flags:
        other = {**flags, key: not flags[key] if isinstance(flags[key], bool) else flags[key] + 1}
        assert runtime._cache_dir(other, bitcode) != here, key
    assert runtime._cache_dir(flags, bitcode + b"\0") != here


def test_results_are_unpacked_by_the_layouts_names():
    """The metric slots, history channels and st offsets are named once (engine/layout.py):
    batch.Peaks has exactly the metric slots' fields, and a run's channels are the named ones."""
    from vict_mc.engine import layout as L
    from vict_mc.engine.batch import Peaks

    assert [f.name for f in dataclasses.fields(Peaks)] == [name for name, _ in L.MET_SLOTS]
    assert sum(size for _, size in L.MET_SLOTS) == L.MET_LEN
    assert tuple(L.st_offsets_static(8, 16)) == tuple(L.st_offsets(8, 16).values())
    case = make_case(80.0, [DippedJoint(0.02, 1.0)], solver=Solver(margin_m=3.0, run_distance_m=1.5))
    case = dataclasses.replace(case, histories=dataclasses.replace(case.histories, enabled=True, probes_m=(1.0, 1.2)))
    raw = run_models([assemble(case)])[0]
    assert raw.hist.shape[1] == L.hist_channels(True, 2) == 11 + 7 * 2
    assert raw.forces.shape == (len(raw.t_hist), 4) and raw.vehicle_acc.shape == (len(raw.t_hist), 7)
    assert list(raw.probe(1)) == list(L.PROBE_SLOTS)
    assert raw.peaks.force_max >= raw.forces.max() > 1.3 * 103e3 and raw.peaks.failed_step == -1
    assert raw.peaks.rail_deflection_max > 0 and np.all(raw.peaks.loss_steps == 0)
    assert list(raw.sleeper_peaks) == list(L.SLEEPER_PEAKS)
    assert all(v.shape == (raw.model.N,) for v in raw.sleeper_peaks.values())

"""The two builds of the kernel's one body (vict_mc/engine/kernels.py): the portable kernel
agrees with the vector one to rounding, is deterministic, is chosen where the bitcode cannot
link, and is chosen on request (``solver.kernel``, ``VICT_MC_KERNEL``)."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import make_case

from vict_mc.design.study import StudyError, load_study
from vict_mc.engine import runtime
from vict_mc.engine.batch import run_models
from vict_mc.engine.metrics import instance_metrics
from vict_mc.model.assembly import assemble
from vict_mc.model.irregularity import DippedJoint, StepJoint, WheelFlat
from vict_mc.model.params import KERNEL_ENV, ParameterError, Solver

ROOT = Path(__file__).resolve().parents[1]


def _kernel(model, kernel: str):
    """The model with ``solver.kernel = kernel`` (nothing else changes)."""
    solver = dataclasses.replace(model.case.solver, kernel=kernel)
    return dataclasses.replace(model, case=dataclasses.replace(model.case, solver=solver))


def _models():
    """Impacts (a dip, a wheel flat, a step down with loss of contact) and voided sleepers: every
    branch of the kernel."""
    models = [
        assemble(make_case(80.0, [DippedJoint(0.02, 1.5)])),
        assemble(make_case(120.0, [WheelFlat(0.05, wheel=1, position_m=0.5)])),
        assemble(make_case(90.0, [StepJoint(-1e-3, 1.0)])),
    ]
    sup = models[0].supports
    gap = np.zeros(sup.n)
    gap[[8, 9]] = (0.5e-3, 1e-3)
    voided = dataclasses.replace(models[0].case, supports=sup.replace(gap=gap))
    return [*models, assemble(voided)]


@pytest.fixture(scope="module")
def both():
    runtime.init(None)
    from vict_mc.engine import kernels

    if kernels.resolve("auto") != "vector" and os.environ.get(KERNEL_ENV, "auto") == "auto":
        pytest.skip("the vector kernel does not link here")
    models = _models()
    vector = run_models([_kernel(m, "vector") for m in models])
    portable = run_models([_kernel(m, "portable") for m in models])
    return models, vector, portable


@pytest.mark.slow
def test_each_result_says_which_kernel_ran_it(both):
    _, vector, portable = both
    assert {r.kernel for r in vector} == {"vector"} and {r.kernel for r in portable} == {"portable"}


def test_portable_agrees_with_vector_to_1e_12_on_every_metric(both):
    """Not bit for bit: the vector products fuse each multiply-add and sum in 16 partial sums."""
    _, vector, portable = both
    differ = False
    for v, p in zip(vector, portable, strict=True):
        mv, mp = instance_metrics(v), instance_metrics(p)
        assert mv.keys() == mp.keys()
        for name in mv:
            np.testing.assert_allclose(mp[name], mv[name], rtol=1e-12, atol=0, err_msg=name)
        differ |= not np.array_equal(v.met, p.met)
    assert differ  # they are two kernels, not one run twice


def test_portable_agrees_with_vector_to_1e_12_on_every_sleepers_maxima(both):
    """The per-sleeper maxima (supports.parquet's peaks), relative to each quantity's largest
    value over the track (a sleeper far from the wheels has maxima near zero)."""
    _, vector, portable = both
    for v, p in zip(vector, portable, strict=True):
        for name, value in v.sleeper_peaks.items():
            scale = np.max(np.abs(value))
            assert np.all(np.abs(p.sleeper_peaks[name] - value) <= 1e-12 * scale), name


def test_portable_histories_and_force_windows_agree_with_vector(both):
    """Every recorded channel to 1e-12 of its largest value (channels cross zero)."""
    _, vector, portable = both
    for v, p in zip(vector, portable, strict=True):
        scale = np.max(np.abs(v.hist), axis=0)
        assert np.all(np.abs(p.hist - v.hist) <= 1e-12 * scale)
        np.testing.assert_allclose(p.windows, v.windows, rtol=1e-12, atol=1e-12 * np.nanmax(v.windows))


@pytest.mark.slow
def test_portable_is_bit_for_bit_across_batch_order_and_threads():
    """(CI also runs tests/test_engine_batch.py's fuller check on the portable kernel.)"""
    models = [_kernel(m, "portable") for m in _models()]
    together = run_models(models, threads=2)
    apart = run_models(models[:1], threads=1) + run_models(models[1:][::-1], threads=1)[::-1]
    for a, b in zip(together, apart, strict=True):
        assert np.array_equal(a.hist, b.hist) and np.array_equal(a.met, b.met)
        assert np.array_equal(a.windows, b.windows, equal_nan=True)
        assert np.array_equal(a.sleeper_max, b.sleeper_max)
    runtime.init(None)


def test_an_unknown_kernel_is_refused_with_a_suggestion():
    with pytest.raises(ParameterError, match=r"solver\.kernel: expected one of 'auto', 'portable', 'vector', "
                                             r"got 'portabel'; did you mean 'portable'\?"):  # fmt: skip
        Solver(kernel="portabel")


def test_an_unknown_kernel_in_a_study_file_names_the_file_and_key(tmp_path):
    text = (ROOT / "studies" / "quickstart.toml").read_text() + '\n[solver]\nkernel = "vectr"\n'
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(StudyError, match=r"bad\.toml: solver\.kernel: expected one of .*got 'vectr'; "
                                         r"did you mean 'vector'\?"):  # fmt: skip
        load_study(path)


@pytest.mark.slow
def test_the_environment_variable_decides_auto(monkeypatch):
    runtime.init(None)
    model = assemble(make_case(80.0, [DippedJoint(0.02, 1.5)], solver=Solver(margin_m=3.0, run_distance_m=0.3)))
    script = ("import sys; from vict_mc.engine import runtime; runtime.init(1); from vict_mc.engine import kernels; "
              "print(kernels.resolve(sys.argv[1]))")  # fmt: skip
    env = dict(os.environ, VICT_MC_KERNEL="portable")
    out = subprocess.run([sys.executable, "-c", script, "auto"], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == "portable"
    assert run_models([_kernel(model, "portable")])[0].kernel == "portable"  # explicit wins over the variable
    assert KERNEL_ENV == "VICT_MC_KERNEL"


def test_a_bad_environment_variable_is_one_line_before_anything_runs(monkeypatch, capsys):
    from vict_mc.cli import main

    monkeypatch.setenv(KERNEL_ENV, "portible")
    assert main(["validate", str(ROOT / "studies" / "quickstart.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "VICT_MC_KERNEL: expected one of 'auto', 'portable', 'vector'" in err
    assert "did you mean 'portable'?" in err


NO_BITCODE = """
import sys
import taichi as ti
from taichi.lang.exception import TaichiSyntaxError

def refuse(*args, **kwargs):  # what Taichi 1.7.4 does on arm64
    raise TaichiSyntaxError("Unsupported arch for external function call")

ti.lang.source_builder.SourceBuilder.from_file = refuse
from vict_mc.cli import main
code = main(["run", sys.argv[1], "--out", sys.argv[2], "--quiet", "--build-workers", "0"])
from vict_mc.engine import kernels
try:
    kernels.resolve("vector")
except RuntimeError as exc:
    print("vector refused:", exc)
sys.exit(code)
"""


@pytest.mark.slow
def test_without_the_bitcode_auto_falls_back_to_portable_with_one_log_line_and_runs_the_quickstart(tmp_path):
    """As on arm64, where Taichi refuses to link bitcode: the quickstart runs end to end."""
    from vict_mc.running import results

    env = {k: v for k, v in os.environ.items() if k != "VICT_MC_KERNEL"}
    out = subprocess.run([sys.executable, "-c", NO_BITCODE, str(ROOT / "studies" / "quickstart.toml"),
                          str(tmp_path / "run")], env=env, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    said = [line for line in out.stderr.splitlines() if "portable kernel" in line]
    assert len(said) == 1 and "does not link" in said[0], out.stderr
    assert "vector refused: solver.kernel = 'vector'" in out.stdout
    rows = results.read_dataset(tmp_path / "run" / "instances.parquet")
    assert len(rows) == 2 and set(rows["status"]) == {"ok"} and set(rows["kernel"]) == {"portable"}
    assert np.all(rows["p1_kN"] > 1.3 * 103.0)


@pytest.mark.slow
def test_bench_json_says_which_kernel_ran(capsys, monkeypatch):
    from vict_mc.bench import throughput as bench
    from vict_mc.cli import main

    for yardstick in ("dgemm_gflops", "copy_gbytes"):  # the machine's yardsticks are not under test here
        monkeypatch.setattr(bench, yardstick, lambda: 1.0)
    monkeypatch.setattr(bench, "dgemv_gflops", lambda N, K: 1.0)
    monkeypatch.setattr(bench, "reference_steps_per_s", lambda model: 1.0)
    assert main(["bench", "--json", "--batch", "2", "--steps", "50", "--kernel", "portable"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["kernel"] == "portable" and res["instance_steps_per_s"] > 0

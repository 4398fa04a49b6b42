"""Runs that never break: invalid instances in any chunk on every executor, a kill at every
stage of a run, locked and recognisable run folders, full and read-only disks, corrupt parts,
hostile study files, a size guard, and an instance that really diverges."""

import errno
import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

import vict_mc
from vict_mc import faults
from vict_mc.cli import main
from vict_mc.design import budget
from vict_mc.design.study import Study, StudyError, load_study
from vict_mc.errors import RunError
from vict_mc.model.params import ParameterError
from vict_mc.running import chunks, provenance, results, rundir, runner

ROOT = Path(__file__).resolve().parents[1]

SMALL = """
[study]
name = "faults"
seed = 3
instances = {n}

[vehicle]
preset = "C62A"
speed_kmh = {speed}

[track]
preset = "zhai1997"
spacing_m = {{ dist = "normal", mean = 0.545, std = 0.01, per = "sleeper" }}

[solver]
margin_m = 3.0

[[irregularity]]
kind = "dipped_joint"
angle_rad = {{ dist = "uniform", low = 0.01, high = 0.03 }}
position_m = 1.0

[histories]
enabled = true
"""
UNIFORM = '{ dist = "uniform", low = 60.0, high = 100.0 }'
SOME_NEGATIVE = '{ dist = "normal", mean = 20.0, std = 30.0 }'


def small_study(tmp_path: Path, n: int = 12, speed: str = UNIFORM, name: str = "faults.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(SMALL.format(n=n, speed=speed)))
    return p


def tables(out: Path) -> dict[str, pd.DataFrame]:
    """Every table of a run, in a fixed order."""
    keys = {"instances.parquet": ["instance"], "supports.parquet": ["instance", "sleeper"],
            "histories.parquet": ["instance", "t_s"]}  # fmt: skip
    return {
        name: pd.read_parquet(out / name).sort_values(by).reset_index(drop=True)
        for name, by in keys.items()
        if (out / name).exists()
    }


def assert_same_tables(a: Path, b: Path) -> None:
    ta, tb = tables(a), tables(b)
    assert list(ta) == list(tb)
    for name in ta:
        pd.testing.assert_frame_equal(ta[name], tb[name], check_exact=True, obj=name)
    assert ta["instances.parquet"]["instance"].is_unique


def cli(*args: str, env: dict | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vict_mc", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, **(env or {})}, timeout=timeout, preexec_fn=as_in_a_terminal)  # fmt: skip


def as_in_a_terminal() -> None:
    """In the child: Ctrl-C interrupts, as in a terminal. A test run started in the background
    (``cmd &``, nohup) passes SIGINT on ignored, and Python then never raises KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# ---- exceptions cross process boundaries ------------------------------------------------------


def package_exceptions() -> set[type]:
    import importlib
    import pkgutil

    from vict_mc.engine import runtime

    runtime.init()  # the kernels' module loads its bitcode into a started Taichi
    for mod in pkgutil.walk_packages(vict_mc.__path__, "vict_mc."):
        if not mod.name.endswith("__main__"):
            try:
                importlib.import_module(mod.name)
            except ImportError as exc:  # an optional extra (numba, dask) not installed
                assert exc.name in ("numba", "distributed", "dask"), exc
    found, todo = set(), [BaseException]
    while todo:
        for sub in todo.pop().__subclasses__():
            todo.append(sub)
            if sub.__module__.startswith("vict_mc"):
                found.add(sub)
    return found


SAMPLES = {
    ParameterError: ParameterError("track.Kp", "expected a value > 0, got -1"),
    StudyError: StudyError("a/study.toml", "vehicle.speed_kmh", "expected a value > 0"),
    RunError: RunError("runs/x: another vict-mc process is writing into this folder"),
}


def test_every_exception_the_package_defines_has_a_pickling_check():
    assert package_exceptions() <= set(SAMPLES)


@pytest.mark.parametrize("exc", SAMPLES.values(), ids=lambda e: type(e).__name__)
def test_every_exception_survives_pickling_with_its_fields(exc):
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is type(exc) and str(back) == str(exc) and vars(back) == vars(exc)


@pytest.mark.parametrize("workers", [0, 1], ids=["built-in-process", "build-workers"])
def test_an_invalid_instance_in_a_later_chunk_gets_its_status_and_the_run_goes_on(tmp_path, workers):
    study = load_study(small_study(tmp_path, n=12, speed=SOME_NEGATIVE))
    df = runner.run(study, tmp_path / "out", chunk_size=4, quiet=True, build_workers=workers)
    bad = df["vehicle.speed_kmh"] <= 0
    assert len(df) == 12 and bad[4:].any()  # an invalid instance beyond the first chunk
    assert df.loc[bad, "status"].str.startswith("invalid: vehicle.speed_kmh: ").all()
    assert (df.loc[~bad, "status"] == "ok").all()


def test_an_invalid_instance_in_a_later_chunk_on_dask_gets_its_status(tmp_path):
    pytest.importorskip("distributed")
    path = small_study(tmp_path, n=8, speed=SOME_NEGATIVE)
    local = runner.run(load_study(path), tmp_path / "local", chunk_size=4, quiet=True, build_workers=0)
    assert main(["run", str(path), "--out", str(tmp_path / "dask"), "--chunk-size", "4", "--dask", "local:1",
                 "--quiet"]) == 0  # fmt: skip
    assert local["status"].str.startswith("invalid").any()
    assert_same_tables(tmp_path / "local", tmp_path / "dask")


def test_build_processes_are_sent_the_study_source_never_the_study(tmp_path, monkeypatch):
    """Pickling a Study while the run's thread fills its cached tables raced ("dictionary changed
    size during iteration"): a Study must not cross to the build processes at all."""

    def refuse(self, protocol):
        raise TypeError("a Study was pickled")

    monkeypatch.setattr(Study, "__reduce_ex__", refuse)
    study = load_study(small_study(tmp_path, n=6))
    df = runner.run(study, tmp_path / "out", chunk_size=2, quiet=True, build_workers=2)
    assert list(df["status"]) == ["ok"] * 6


# ---- a kill at any instant ---------------------------------------------------------------------

STAGES = ["start", "folder", "study", "design", "manifest", "chunk:0", "tmp:supports.parquet/part-00001.parquet",
          "tmp:instances.parquet/part-00001.parquet", "parts:2", "tmp:histories.parquet/part-00002.parquet",
          "end"]  # fmt: skip


@pytest.mark.slow
def test_a_run_killed_at_every_stage_resumes_to_the_tables_of_a_clean_run(tmp_path):
    """One folder, killed at each stage in turn (each run resumes what the one before left), then
    a last run: every instance once, every column of every table bit for bit a clean run's."""
    path = small_study(tmp_path, n=12)
    runner.run(load_study(path), tmp_path / "clean", chunk_size=4, quiet=True)
    out = tmp_path / "killed"
    for stage in STAGES:
        proc = cli("run", str(path), "--out", str(out), "--chunk-size", "4", "--quiet",
                   env={faults.KILL_ENV: stage})  # fmt: skip
        assert proc.returncode == -signal.SIGKILL, (stage, proc.returncode, proc.stderr[-2000:])
    assert (out / rundir.MARKER).exists()
    proc = cli("run", str(path), "--out", str(out), "--chunk-size", "4", "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert_same_tables(tmp_path / "clean", out)
    assert not [p for p in out.rglob(".*") if p.name != rundir.MARKER]  # no temporary file left


def test_a_layout_interrupted_before_its_manifest_is_laid_out_again(tmp_path):
    path = small_study(tmp_path, n=2)
    out = tmp_path / "out"
    out.mkdir()
    (out / rundir.MARKER).touch()
    (out / "study.toml").write_text("half a")
    df = runner.run(load_study(path), out, quiet=True)
    assert len(df) == 2 and (out / "study.toml").read_text() == path.read_text()


def test_a_folder_of_other_files_is_refused_even_with_restart(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "instances.parquet").mkdir()
    (out / "notes.txt").write_text("keep")
    study = load_study(small_study(tmp_path, n=2))
    for restart in (False, True):
        with pytest.raises(RunError, match="is not a vict-mc run"):
            runner.run(study, out, quiet=True, restart=restart)
    assert (out / "notes.txt").exists() and (out / "instances.parquet").is_dir()


def test_a_second_run_into_a_folder_being_written_is_refused(tmp_path):
    study = load_study(small_study(tmp_path, n=2))
    out = tmp_path / "out"
    if rundir.fcntl is None:
        pytest.skip("no flock here")
    probe = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from pathlib import Path
        from vict_mc.running import rundir
        with rundir.writing(Path({str(out)!r})):
            print("locked", flush=True)
            time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert probe.stdout.readline().strip() == "locked"
        with pytest.raises(RunError, match="another vict-mc process is writing into this folder"):
            runner.run(study, out, quiet=True)
    finally:
        probe.kill()
        probe.wait()
    assert len(runner.run(study, out, quiet=True)) == 2  # the lock went with its process


def test_temporary_files_of_a_killed_write_are_removed_when_the_run_resumes(tmp_path):
    study = load_study(small_study(tmp_path, n=4))
    out = tmp_path / "out"
    runner.run(study, out, chunk_size=2, quiet=True)
    litter = [out / "instances.parquet" / ".part-00001.parquet.tmp-99999", out / ".run.json.tmp"]
    for p in litter:
        p.write_bytes(b"half")
    runner.run(study, out, chunk_size=2, quiet=True)
    assert not any(p.exists() for p in litter)


@pytest.mark.parametrize("damage", ["truncated", "garbage", "too-few-rows"])
def test_a_damaged_part_is_named_by_report_and_its_chunk_redone_on_resume(tmp_path, damage):
    study = load_study(small_study(tmp_path, n=6))
    clean, out = tmp_path / "clean", tmp_path / "out"
    runner.run(study, clean, chunk_size=2, quiet=True)
    runner.run(study, out, chunk_size=2, quiet=True)
    part = results.part_path(out / "instances.parquet", 1)
    if damage == "truncated":
        part.write_bytes(part.read_bytes()[:-100])
    elif damage == "garbage":
        part.write_bytes(b"not parquet at all")
    else:
        df = pd.read_parquet(part)
        results.write_table_atomic(df.iloc[:1], part, {})
    if damage != "too-few-rows":
        with pytest.raises(RunError, match=r"part-00001\.parquet: truncated or not a Parquet file"):
            results.read_dataset(out / "instances.parquet")
        assert main(["report", str(out)]) == 2
    runner.run(study, out, chunk_size=2, quiet=True)
    assert_same_tables(clean, out)


# ---- parts of other code ---------------------------------------------------------------------------


def test_a_folder_started_by_other_code_is_refused_on_resume_and_restart_runs_it_with_this_code(tmp_path, capsys):
    path, out = small_study(tmp_path, n=2), tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    manifest = json.loads((out / rundir.MANIFEST).read_text())
    assert manifest["code"] == provenance.fingerprint() and manifest["code_sha256"] == provenance.code_sha256()
    assert manifest["resolved_study_sha256"] == load_study(path).resolved_sha256
    other = manifest["code"] | {"numpy": "1.0.0"}  # as if started with another NumPy
    manifest |= {"code": other, "code_sha256": provenance.sha256_of(other)}
    (out / rundir.MANIFEST).write_text(json.dumps(manifest))
    parts = {p: p.stat().st_mtime_ns for p in out.rglob("part-*.parquet")}
    capsys.readouterr()
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    numpy = provenance.fingerprint()["numpy"]
    assert err == (f"vict-mc: error: {out}: was started by other vict-mc code (numpy 1.0.0 vs {numpy} here); resume "
                   "it with that code, or use --restart to run it again with this one")  # fmt: skip
    assert {p: p.stat().st_mtime_ns for p in out.rglob("part-*.parquet")} == parts
    assert main(["run", str(path), "--out", str(out), "--quiet", "--restart"]) == 0
    assert json.loads((out / rundir.MANIFEST).read_text())["code_sha256"] == provenance.code_sha256()


def test_a_part_made_by_other_code_is_refused_by_report_and_by_a_resumed_run_alike(tmp_path, capsys):
    path, out = small_study(tmp_path, n=4), tmp_path / "out"
    runner.run(load_study(path), out, chunk_size=2, quiet=True)
    before = tables(out)
    part = results.part_path(out / "supports.parquet", 1)
    results.write_table_atomic(pd.read_parquet(part), part, results.metadata(part) | {"code_sha256": "0" * 64})
    expected = (f"vict-mc: error: {part}: made by other vict-mc code than its run's (code 000000000000, run.json: "
                f"{provenance.code_sha256()[:12]}); delete every part-00001.parquet in {out} and run the study into "
                "it again to redo that chunk, or use --restart")  # fmt: skip
    for command in (["report", str(out)], ["run", str(path), "--out", str(out), "--chunk-size", "2", "--quiet"]):
        capsys.readouterr()
        assert main(command) == 2
        assert capsys.readouterr().err.strip() == expected
    for stale in out.glob("*/part-00001.parquet"):  # as the message says: that chunk is run again
        stale.unlink()
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "2", "--quiet"]) == 0
    after = tables(out)
    for name in before:
        pd.testing.assert_frame_equal(before[name], after[name], check_exact=True, obj=name)


def test_restart_clears_what_a_reliability_run_wrote_too_and_nothing_else(tmp_path):
    """Else parts of the old code (u of batches the new run does not make) would stay beside the new."""
    out = tmp_path / "out"
    stale = [out / "u.parquet" / "part-P000-L3-S2.parquet", out / "reliability" / "point-000.meta.json",
             out / "reliability.json", out / "instances.parquet" / "part-00000.parquet"]  # fmt: skip
    for path in [*stale, out / "report" / "report.md"]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("old")
    rundir.clear(out)
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == ["report", "report/report.md"]


# ---- a SIGKILL leaves no process behind -----------------------------------------------------------


def tagged(tag: str) -> set[int]:
    """The live processes whose environment holds VICT_MC_TEST_TAG=tag (zombies excluded)."""
    found = set()
    for proc in Path("/proc").iterdir():
        try:
            alive = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
            if alive and f"VICT_MC_TEST_TAG={tag}".encode() in (proc / "environ").read_bytes().split(b"\0"):
                found.add(int(proc.name))
        except (OSError, ValueError, IndexError):  # not a process, gone, or not ours to read
            continue
    return found


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs Linux's /proc")
def test_a_sigkilled_run_leaves_no_process_behind_and_no_word_on_its_terminal(tmp_path):
    """The run stops itself after chunk 0 (SIGSTOP, its build process busy with the next chunks),
    then is SIGKILLed: every process it started exits within seconds, and none of them prints
    anything (multiprocessing's resource tracker printed "There appear to be 5 leaked semaphore
    objects" as it unlinked the build pool's queues' semaphores: vict_mc.running.processes)."""
    tag = f"{os.getpid()}-{time.time_ns()}"
    env = {faults.KILL_ENV: "chunk:0", faults.SIGNAL_ENV: "SIGSTOP", "VICT_MC_TEST_TAG": tag}
    args = ["run", str(small_study(tmp_path, n=8)), "--out", str(tmp_path / "out"), "--chunk-size", "2",
            "--build-workers", "1", "--quiet"]  # fmt: skip
    run = subprocess.Popen([sys.executable, "-m", "vict_mc", *args], cwd=ROOT, env={**os.environ, **env},
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        deadline = time.time() + 120
        while Path(f"/proc/{run.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "T":  # stopped
            assert run.poll() is None and time.time() < deadline
            time.sleep(0.05)
        children = tagged(tag) - {run.pid}
        assert children  # its build process (and multiprocessing's resource tracker)
    finally:
        run.kill()
    _, err = run.communicate(timeout=60)  # to the end: every process holding its stderr has exited
    assert "leaked" not in err and "Traceback" not in err, err
    deadline = time.time() + 30
    while tagged(tag) & children and time.time() < deadline:
        time.sleep(0.1)
    assert not tagged(tag) & children


@pytest.mark.skipif(not Path("/dev/shm").is_dir(), reason="POSIX semaphores under /dev/shm (Linux)")
def test_the_semaphores_of_a_sigkilled_process_are_unlinked_without_a_word():
    """What the run's processes share by name is still removed when it is SIGKILLed (by the
    resource tracker that vict_mc.running.processes starts quiet), and nothing is printed."""
    probe = textwrap.dedent("""
        import os, signal
        from vict_mc.running.processes import spawn_context
        ctx = spawn_context()
        locks = [ctx.Lock(), ctx.BoundedSemaphore(2), ctx.Lock()]
        print(" ".join(lock._semlock.name for lock in locks), flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
        """)  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    names = proc.stdout.split()
    assert proc.returncode == -signal.SIGKILL and len(names) == 3 and proc.stderr == "", proc.stderr
    assert not [n for n in names if Path(f"/dev/shm/sem.{n.lstrip('/')}").exists()]


# ---- disks that refuse ---------------------------------------------------------------------------


@pytest.fixture
def tmpfs(tmp_path):
    """A small tmpfs of our own (root on Linux only), unmounted afterwards."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if sys.platform != "linux" or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root on Linux")
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def remount(mnt: Path, options: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{options}", str(mnt)], check=True)


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


@pytest.mark.slow
def test_a_full_disk_stops_the_run_cleanly_and_a_resume_completes_it(tmp_path, tmpfs, capsys):
    path = small_study(tmp_path, n=12)
    clean = tmp_path / "clean"
    runner.run(load_study(path), clean, chunk_size=2, quiet=True)
    layout = sum(folder_bytes(clean / n) if (clean / n).is_dir() else (clean / n).stat().st_size
                 for n in ("design.parquet", "study.toml", "study.resolved.toml", "run.json"))  # fmt: skip
    per_chunk = (folder_bytes(clean) - layout) / 6
    remount(tmpfs, f"size={int(layout + 2.5 * per_chunk) + 64 * 1024}")  # room for about two chunks
    out = tmpfs / "run"
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "2", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "No space left on device" in err and "of 6 chunks are finished and kept" in err
    kept = results.part_files(out / "instances.parquet")
    assert 0 < len(kept) < 6
    assert all(results.part_rows(p) == 2 for p in kept.values())
    assert not [p for p in out.rglob(".*") if p.name != rundir.MARKER]  # no half-written part
    remount(tmpfs, "size=64m")
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "2", "--quiet"]) == 0
    assert_same_tables(clean, out)


def test_a_read_only_output_folder_is_a_one_line_error(tmp_path, tmpfs, capsys):
    remount(tmpfs, "ro")
    path = small_study(tmp_path, n=2)
    assert main(["run", str(path), "--out", str(tmpfs / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "cannot create the run folder: Read-only file system" in err


def test_a_write_that_fails_mid_run_leaves_no_partial_part(tmp_path, monkeypatch, capsys):
    """The same as a full disk, without a tmpfs: the third part's write fails half-way."""
    path = small_study(tmp_path, n=8)
    out = tmp_path / "out"
    real, calls = results.pq.write_table, []

    def failing(table, where, **kw):
        calls.append(where)
        if len(calls) == 10:  # the design, then histories, supports, instances a chunk: chunk 2's instances
            Path(where).write_bytes(b"half")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(where))
        return real(table, where, **kw)

    monkeypatch.setattr(results.pq, "write_table", failing)
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "2", "--quiet", "--build-workers", "0"]) == 2
    assert "2 of 4 chunks are finished and kept" in capsys.readouterr().err
    assert set(results.part_files(out / "instances.parquet")) == {0, 1}
    assert not list((out / "instances.parquet").glob(".*"))
    monkeypatch.setattr(results.pq, "write_table", real)
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "2", "--quiet"]) == 0
    runner.run(load_study(path), tmp_path / "clean", chunk_size=2, quiet=True)
    assert_same_tables(tmp_path / "clean", out)


# ---- hostile study files ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["/some/dir", "../x", "a b", "", "x/../../y", ".hidden"])
def test_a_study_name_that_is_not_one_safe_path_part_is_refused(tmp_path, name):
    text = small_study(tmp_path, n=1).read_text().replace('name = "faults"', f"name = {name!r}")
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(StudyError) as info:
        load_study(tmp_path / "s.toml")
    assert info.value.key == "study.name" and "\n" not in str(info.value)


def test_a_default_name_from_an_unsafe_file_name_is_made_safe(tmp_path):
    text = small_study(tmp_path, n=1).read_text().replace('name = "faults"\n', "")
    (tmp_path / "my study (v2).toml").write_text(text)
    assert load_study(tmp_path / "my study (v2).toml").name == "my-study-v2"


def test_without_out_the_run_goes_to_runs_slash_its_name_and_nowhere_else(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = small_study(tmp_path, n=1)
    assert main(["run", str(path), "--quiet"]) == 0
    assert (tmp_path / "runs" / "faults" / "run.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["faults.toml", "runs"]


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"\xff\xfe[\x00s\x00t\x00u\x00d\x00y\x00]\x00", "not UTF-8 text"),  # UTF-16
        (bytes(range(256)), "not UTF-8 text"),
        (b"[study]\x00\x00name = 'x'", "holds NUL characters"),
    ],
    ids=["utf-16", "binary", "nul"],
)
def test_a_study_file_that_is_not_utf8_text_is_a_one_line_error(tmp_path, capsys, content, expected):
    (tmp_path / "s.toml").write_bytes(content)
    assert main(["validate", str(tmp_path / "s.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"s.toml: file: {expected}" in err


def test_a_study_path_that_is_a_folder_is_a_one_line_error(tmp_path, capsys):
    assert main(["validate", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "file: is a folder" in err


# ---- Ctrl-C ------------------------------------------------------------------------------------


def test_ctrl_c_mid_run_prints_one_line_and_no_traceback_of_the_build_processes(tmp_path):
    path = small_study(tmp_path, n=40)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "vict_mc", "run", str(path), "--out", str(out), "--chunk-size",
                             "2", "--build-workers", "1", "--quiet"], cwd=ROOT, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=as_in_a_terminal)  # fmt: skip
    deadline = time.time() + 120
    while not results.part_files(out / "instances.parquet") and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: to the whole process group
    _, err = proc.communicate(timeout=600)  # a guard against a hang
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert err.strip().splitlines()[-1].startswith("vict-mc: interrupted")


@pytest.mark.parametrize("stage", ["start", "folder"])
def test_ctrl_c_during_start_up_prints_one_line(tmp_path, stage):
    """Ctrl-C right after the command line is read (nothing imported yet) or as the folder is laid out."""
    env = {faults.KILL_ENV: stage, faults.SIGNAL_ENV: "SIGINT"}
    proc = cli("run", str(small_study(tmp_path, n=1)), "--out", str(tmp_path / "out"), "--quiet", env=env)
    assert proc.returncode == 130 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("vict-mc: interrupted")


# ---- the size guard --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("edit", "key", "words"),
    [
        (("instances = 1\n", "instances = 1000000000\n"), "study.instances", ("for their tables alone", " GB")),
        (("margin_m = 3.0\n", "margin_m = 3.0\nmodes = 100000000\n"), "solver.modes", ("one instance needs", " GB")),
        (("margin_m = 3.0\n", "margin_m = 3.0\ndt = 1e-9\n"), "solver.dt", ("90,000,000 time steps", "dt 1e-09 s")),
        (("margin_m = 3.0\n", "margin_m = 3.0\ndt = 1e-7\n"), "study.max_hours", ("raise [study] max_hours", " h on ")),
    ],
    ids=["1e9-instances", "1e8-modes", "dt-1e-9", "hours"],
)
def test_a_study_too_large_for_this_machine_is_refused_at_once_with_its_estimate(tmp_path, edit, key, words):
    text = small_study(tmp_path, n=1).read_text().replace(*edit)
    if key == "study.max_hours":
        text = text.replace("instances = 1\n", "instances = 1000000\n")
    (tmp_path / "big.toml").write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(StudyError) as info:
        load_study(tmp_path / "big.toml")
    assert time.perf_counter() - t0 < 10  # not a hang (typically milliseconds)
    assert info.value.key == key and all(w in info.value.message for w in words), info.value.message


def test_max_hours_lets_a_long_study_through_on_purpose(tmp_path):
    text = small_study(tmp_path, n=1).read_text().replace("margin_m = 3.0\n", "margin_m = 3.0\ndt = 1e-7\n")
    (tmp_path / "long.toml").write_text(text.replace("instances = 1\n", "instances = 1000000\n"))
    with pytest.raises(StudyError, match="max_hours"):
        load_study(tmp_path / "long.toml")
    (tmp_path / "long.toml").write_text(text.replace("instances = 1\n", "instances = 1000000\nmax_hours = 1e4\n"))
    assert load_study(tmp_path / "long.toml").n_instances == 1_000_000


def test_a_sweep_of_1e8_points_is_refused_without_expanding_it(tmp_path):
    sweep = "\n[sweep]\n"
    for key, nominal in (("vehicle.speed_kmh", 60.0), ("track.Kp", 6.5e7), ("track.Kb", 1.8e8), ("track.Cp", 7.5e4)):
        sweep += f'"{key}" = [{", ".join(repr(nominal * (1 + i / 200)) for i in range(100))}]\n'
    (tmp_path / "sweep.toml").write_text(small_study(tmp_path, n=1).read_text() + sweep)
    t0 = time.perf_counter()
    with pytest.raises(StudyError) as info:
        load_study(tmp_path / "sweep.toml")
    assert time.perf_counter() - t0 < 10
    assert info.value.key == "sweep" and "100,000,000 grid points, over the 10,000" in info.value.message


def test_a_run_whose_chunks_do_not_fit_names_the_chunk_size_to_use(tmp_path):
    study = load_study(small_study(tmp_path, n=64))
    case = study.case()
    one = budget.sizes(case)
    memory = (2 * budget.PROCESS_BYTES + 2 * one.assembly_bytes + 2 * 2 * 10 * one.kernel_bytes) / budget.MEMORY_SHARE
    problem = budget.check(case, 64, 1, 64, 1, 24.0, memory=memory, n_cores=2)
    assert problem.key == "study.chunk_size" and "use chunk_size <= " in problem.message
    fit = int(problem.message.rsplit("<= ", 1)[1])
    assert 5 <= fit <= 10 and budget.check(case, 64, 1, fit, 1, 24.0, memory=memory, n_cores=2) is None


def test_the_size_estimate_is_within_a_factor_of_three_of_a_real_assembly(tmp_path):
    import tracemalloc

    from vict_mc.model.assembly import assemble

    text = small_study(tmp_path, n=1).read_text().replace("margin_m = 3.0\n", "margin_m = 3.0\nrun_distance_m = 60.0\n")
    (tmp_path / "long.toml").write_text(text)
    case = load_study(tmp_path / "long.toml").instance(0).case
    tracemalloc.start()
    model = assemble(case)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    s = budget.sizes(case)
    assert abs(s.N - model.N) <= 2 and abs(s.K - model.K) <= 4 and s.T <= model.n_steps < 1.5 * s.T  # dt <= dt_max
    assert peak / 3 < s.assembly_bytes < 3 * peak


# ---- divergence ------------------------------------------------------------------------------------


def test_an_instance_with_dt_above_its_stable_limit_diverges_and_the_rest_of_its_chunk_completes(tmp_path):
    from vict_mc.model.assembly import assemble

    stable = assemble(load_study(small_study(tmp_path, n=1)).case()).dt_stable
    text = (
        small_study(tmp_path, n=1).read_text().replace("margin_m = 3.0\n", "margin_m = 3.0\nallow_unstable_dt = true\n")
    )
    text += f'\n[sweep]\n"solver.dt" = [{0.5 * stable!r}, {1.5 * stable!r}, {0.6 * stable!r}]\n'
    (tmp_path / "dt.toml").write_text(text)
    df = runner.run(load_study(tmp_path / "dt.toml"), tmp_path / "out", chunk_size=3, quiet=True)
    assert list(df["status"].str.split(" ").str[0]) == ["ok", "diverged", "ok"]
    assert df["status"][1].startswith("diverged at t = ") and df["p2_kN"][[0, 2]].notna().all()
    assert df["p2_kN"][1] != df["p2_kN"][1]  # NaN: no metric from a diverged run
    assert df["governing.sleeper"][1] == -1 and df["governing.sleeper"][[0, 2]].ge(0).all()
    sup = pd.read_parquet(tmp_path / "out" / "supports.parquet")
    peaks = sup.groupby("instance")["rail_seat_force_max_kN"]
    assert peaks.count().tolist() == [sup["instance"].eq(0).sum(), 0, sup["instance"].eq(2).sum()]  # NaN if diverged


def test_without_the_override_a_dt_above_the_stable_limit_is_refused(tmp_path):
    text = small_study(tmp_path, n=1).read_text().replace("margin_m = 3.0\n", "margin_m = 3.0\ndt = 1e-4\n")
    (tmp_path / "dt.toml").write_text(text)
    study = load_study(tmp_path / "dt.toml")
    with pytest.raises(StudyError, match=r"solver\.dt: dt = 0\.0001 s is above the stable limit"):
        chunks.check(study)

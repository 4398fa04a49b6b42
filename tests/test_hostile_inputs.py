"""Hostile and careless input, third round (issue 31): a run folder holding a symbolic link,
study files that would hang, shapes of TOML that raised tracebacks, a profile that points at
another file, and messages that named the wrong key. Each case is one line naming the file and
the key (exit status 2), and nothing outside the run folder is touched."""

import shutil
from pathlib import Path

import pytest
from test_faults import small_study

from vict_mc.cli import main
from vict_mc.design.study import load_study
from vict_mc.errors import RunError
from vict_mc.running import rundir, runner


def snapshot(folder: Path) -> dict[str, bytes | str]:
    """Every entry under ``folder``, by relative path: a file's bytes, a folder's marker."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() if p.is_file() else "folder"
            for p in sorted(folder.rglob("*"))}  # fmt: skip


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("vict-mc: error: "), err
    return err


# ---- a run folder holding a symbolic link ----------------------------------------------------------


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished run of two chunks (its study file beside it)."""
    tmp = tmp_path_factory.mktemp("finished")
    path = small_study(tmp, n=4)
    runner.run(load_study(path), tmp / "run", chunk_size=2, quiet=True)
    return path, tmp / "run"


@pytest.fixture
def linked_run(finished_run, tmp_path):
    """A copy of the finished run whose ``instances.parquet`` is a link to a folder elsewhere,
    holding what a resume would delete there (a temporary file, a part of no chunk) and a copy
    of the run's own parts (what it would leave or overwrite)."""
    path, run = finished_run
    out = tmp_path / "run"
    shutil.copytree(run, out)
    target = tmp_path / "elsewhere"
    shutil.move(out / "instances.parquet", target)
    (target / ".part-00001.parquet.tmp-4242").write_bytes(b"someone else's")
    (target / "part-00099.parquet").write_bytes(b"someone else's too")
    (target / "notes.txt").write_text("keep")
    (target / "part-00001.parquet").unlink()  # a resume would write chunk 1 here
    (out / "instances.parquet").symlink_to(target, target_is_directory=True)
    return path, out, target


@pytest.mark.parametrize("restart", [False, True], ids=["resume", "restart"])
def test_a_symlinked_table_folder_is_refused_and_its_target_untouched(linked_run, capsys, restart):
    path, out, target = linked_run
    before = snapshot(target)
    capsys.readouterr()
    code = main(["run", str(path), "--out", str(out), "--chunk-size", "2", "--quiet", *["--restart"] * restart])
    err = one_error_line(capsys)
    assert code == 2
    assert f"{out / 'instances.parquet'}: is a symbolic link" in err
    assert snapshot(target) == before
    assert (out / "instances.parquet").is_symlink()


def test_report_rerun_and_open_run_refuse_a_run_folder_holding_a_link(linked_run, capsys):
    import vict_mc

    _, out, target = linked_run
    before = snapshot(target)
    for command in (["report", str(out)], ["rerun", str(out), "--instance", "0"]):
        capsys.readouterr()
        assert main(command) == 2
        assert "instances.parquet: is a symbolic link" in one_error_line(capsys)
    with pytest.raises(vict_mc.RunError, match="is a symbolic link"):
        vict_mc.open_run(out)
    assert snapshot(target) == before and not (target.parent / "run" / "report").exists()


def test_a_link_deep_in_a_run_folder_or_as_its_marker_is_refused(finished_run, tmp_path):
    """A part file that is a link, and a marker that is one (the lock would open its target)."""
    path, run = finished_run
    study = load_study(path)
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    for where in ("supports.parquet/part-00001.parquet", rundir.MARKER):
        out = tmp_path / where.replace("/", "_")
        shutil.copytree(run, out)
        (out / where).unlink()
        (out / where).symlink_to(victim)
        with pytest.raises(RunError, match="is a symbolic link"):
            runner.run(study, out, chunk_size=2, quiet=True)
        assert victim.read_text() == "keep"


def test_a_reliability_run_refuses_a_run_folder_holding_a_link(tmp_path):
    from test_reliability_study import study_file

    from vict_mc.running import reliability_run

    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "part-P000-L0-S0.parquet").write_bytes(b"someone else's")
    out = tmp_path / "run"
    out.mkdir()
    (out / rundir.MARKER).touch()
    (out / "u.parquet").symlink_to(target, target_is_directory=True)
    with pytest.raises(RunError, match=r"u\.parquet: is a symbolic link"):
        reliability_run.run(load_study(study_file(tmp_path)), out, quiet=True, restart=True, build_workers=0)
    assert snapshot(target) == {"part-P000-L0-S0.parquet": b"someone else's"}


def test_a_run_folder_named_through_a_link_is_still_a_run_folder(finished_run, tmp_path):
    """Only links inside the folder are refused: --out may itself be one (the user named it)."""
    path, run = finished_run
    real = tmp_path / "real"
    shutil.copytree(run, real)
    (tmp_path / "named").symlink_to(real, target_is_directory=True)
    assert len(runner.run(load_study(path), tmp_path / "named", chunk_size=2, quiet=True)) == 4

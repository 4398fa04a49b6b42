"""Hostile and careless input, third round (issue 31): a run folder holding a symbolic link,
study files that would hang, shapes of TOML that raised tracebacks, a profile that points at
another file, and messages that named the wrong key. Each case is one line naming the file and
the key (exit status 2), and nothing outside the run folder is touched."""

import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from helpers import MINIMAL_STUDY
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


# ---- study files that would hang ---------------------------------------------------------------------

GOOD = MINIMAL_STUDY
HANG_GUARD_S = 30
"""Only a guard against a hang: each of these is refused in milliseconds once imported (the
issue's claim of under 5 s is measured, not asserted, on a shared and loaded machine)."""


def refused(tmp_path, capsys, text: str | None = None, *args: str, study: Path | None = None) -> str:
    """Run ``vict-mc run`` on the study ``text`` (or the file ``study``): exit status 2, one
    line, nothing written; returns the line."""
    if study is None:
        study = tmp_path / "s.toml"
        study.write_text(text)
    out = tmp_path / "out"
    capsys.readouterr()
    t0 = time.perf_counter()
    code = main(["run", str(study), "--out", str(out), "--quiet", *args])
    assert time.perf_counter() - t0 < HANG_GUARD_S
    err = one_error_line(capsys)
    assert code == 2 and f"{study}: " in err and not out.exists(), err
    return err


def test_a_sweep_of_a_million_values_is_refused_before_it_is_parsed(tmp_path, capsys):
    values = ", ".join(f"{60 + i * 1e-4:.4f}" for i in range(1_000_000))
    err = refused(tmp_path, capsys, GOOD + f'[sweep]\n"vehicle.speed_kmh" = [{values}]\n')
    assert ": file: " in err and "larger than 1 MiB" in err


def test_a_sweep_longer_than_a_grid_may_be_is_refused_naming_its_key(tmp_path, capsys):
    values = ", ".join(str(40 + i % 100) for i in range(20_000))  # 100 kB: parsed, never expanded
    err = refused(tmp_path, capsys, GOOD + f'[sweep]\n"vehicle.speed_kmh" = [{values}]\n')
    assert "sweep.vehicle.speed_kmh: 20,000 grid points, over the 10,000" in err


def test_a_grid_of_too_many_points_is_refused_from_its_lists_lengths(tmp_path, capsys):
    sweep = "".join(f'"{key}" = [{", ".join(str(v * (1 + i / 100)) for i in range(30))}]\n'
                    for key, v in (("vehicle.speed_kmh", 60.0), ("track.Kp", 6.5e7), ("track.Kb", 1.8e8)))  # fmt: skip
    assert "sweep: 27,000 grid points" in refused(tmp_path, capsys, GOOD + "[sweep]\n" + sweep)


@pytest.mark.parametrize("speed", ["0.01", "1e-300"])
def test_a_crawl_is_refused_naming_the_speed_in_few_words(tmp_path, capsys, speed):
    err = refused(tmp_path, capsys, GOOD.replace('preset = "C62A"', f'preset = "C62A"\nspeed_kmh = {speed}'))
    message = err.split(": vehicle.speed_kmh: ", 1)[1]  # the count is compact: no 640-digit number
    assert message.startswith("one instance would take ") and " time steps (" in message and len(message) < 220


def test_a_median_crawl_of_a_wide_distribution_is_blamed_on_the_speed(tmp_path, capsys):
    dist = '{ dist = "lognormal", mean = 80.0, cov = 1e6 }'  # its median is 8e-5 km/h
    text = GOOD.replace('preset = "C62A"', f'preset = "C62A"\nspeed_kmh = {dist}').replace(
        "[study]\n", "[study]\ninstances = 4\n"
    )
    assert "vehicle.speed_kmh: one instance would take " in refused(tmp_path, capsys, text)


def test_a_study_path_that_is_a_device_or_a_pipe_is_refused_without_reading_it(tmp_path):
    """In a process of its own, limited in memory and time: a regression would read /dev/zero
    until memory runs out, or wait on the pipe for ever."""
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    probe = textwrap.dedent(f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
        from vict_mc.design.study import StudyError, load_study
        for path in ("/dev/zero", "/dev/urandom", {str(fifo)!r}):
            try:
                load_study(path)
            except StudyError as exc:
                print(exc)
        """)  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    expected = [f"{p}: file: not a regular file (a device or a pipe?); expected a TOML study file"
                for p in ("/dev/zero", "/dev/urandom", fifo)]  # fmt: skip
    assert proc.stdout.splitlines() == expected


# ---- shapes of TOML that raised tracebacks -------------------------------------------------------


@pytest.mark.parametrize(
    ("edit", "key", "words"),
    [
        (
            ("[vehicle]\n", "[vehicle]\nspeed_kmh = " + "{a = " * 400 + "1" + "}" * 400 + "\n"),
            "vehicle.speed_kmh",
            "nested more than 10 levels deep",
        ),
        (("[vehicle]\n", "[vehicle]\nMc = " + "[" * 400 + "1" + "]" * 400 + "\n"), "vehicle.Mc", "nested more than"),
        (("[vehicle]\n", "[vehicle]\nMc = " + "[" * 20 + "1" + "]" * 20 + "\n"), "vehicle.Mc", "nested more than"),
        (('[study]\nname = "t"\n', "study = [1, 2]\n"), "study", "expected a [study] table, got [1, 2]"),
        (("[study]\n", 'report = "x"\n[study]\n'), "report", "expected a [report] table"),
        (("[study]\n", "sweep = 1\n[study]\n"), "sweep", "expected a [sweep] table"),
        (("[study]\n", '[sweep]\n"vehicle" = [1, 2]\n[study]\n'), "sweep.vehicle", "vehicle is a table; a sweep sets"),
        (("[study]\n", "[report]\nlimits = 1\n[study]\n"), "report.limits", "expected a table of metric"),
        (("[solver]\n", "[histories]\nprobes_m = 1\n[solver]\n"), "histories.probes_m", "expected a list of numbers"),
        (
            ("[solver]\n", '[metrics]\np1_window_ms = "x"\n[solver]\n'),
            "metrics.p1_window_ms",
            "expected a list of numbers",
        ),
        (
            ("[solver]\n", "[metrics]\np1_window_ms = [0, 1, 2]\n[solver]\n"),
            "metrics.p1_window_ms",
            "expected [start, end]",
        ),
        (('kind = "dipped_joint"', "kind = [1, 2]"), "irregularity.0.kind", "unknown kind [1, 2]; expected one of"),
        (
            ("[vehicle]\n", "[vehicle]\nspeed_kmh = { dist = [1, 2], low = 1.0, high = 2.0 }\n"),
            "vehicle.speed_kmh.dist",
            "unknown distribution",
        ),
    ],
    ids=[
        "400-tables",
        "400-lists",
        "20-lists",
        "study-list",
        "report-str",
        "sweep-int",
        "sweep-section",
        "limits-int",
        "probes-int",
        "window-str",
        "window-3",
        "kind-list",
        "dist-list",
    ],
)
def test_a_shape_of_toml_that_raised_a_traceback_is_one_line_naming_the_key(tmp_path, capsys, edit, key, words):
    assert f": {key}: {words}" in refused(tmp_path, capsys, GOOD.replace(*edit, 1))


def test_a_set_key_of_a_thousand_parts_is_one_short_line(tmp_path, capsys):
    err = refused(tmp_path, capsys, GOOD, "--set", ".".join(["a"] * 1000) + "=1")
    assert "--set a.a.a" in err and "a key of 1000 parts; a study's keys have at most 10" in err
    assert len(err.split(".toml: ", 1)[1]) < 200


def test_a_set_value_followed_by_more_toml_is_refused_not_dropped(tmp_path, capsys):
    err = refused(tmp_path, capsys, GOOD, "--set", "vehicle.speed_kmh=100\n[track]\nKp = 1e8")
    assert "--set vehicle.speed_kmh=100\\n[track]\\nKp = 1e8: expected one line" in err


def test_a_reliability_study_without_a_random_input_says_it_needs_one(tmp_path, capsys):
    text = GOOD + '[reliability]\n[[reliability.limit]]\nmetric = "p2_kN"\nthreshold = 300.0\n'
    err = refused(tmp_path, capsys, text)
    assert ": reliability: a reliability analysis needs at least one random input" in err


def test_a_study_file_with_a_byte_order_mark_reads_as_without(tmp_path):
    plain, marked = tmp_path / "plain.toml", tmp_path / "marked.toml"
    plain.write_text(GOOD)
    marked.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    a, b = load_study(plain), load_study(marked)
    assert b.text == a.text == GOOD and b.resolved_toml() == a.resolved_toml()


# ---- a profile that names another file -------------------------------------------------------------

SHADOW = "rootqz:$y$j9T$secretsaltqz$hashqz:19000:0:99999:7:::\ndaemonqz:*:20228:0:99999:7:::\n"
SECRETS = ("rootqz", "secretsaltqz", "hashqz", "daemonqz", "20228", "99999")


@pytest.mark.parametrize("through_a_link", [False, True])
def test_a_profile_naming_a_file_that_is_no_profile_quotes_none_of_it(tmp_path, capsys, through_a_link):
    secret = tmp_path / "shadow"
    secret.write_text(SHADOW)
    named = secret
    if through_a_link:
        named = tmp_path / "profile.csv"
        named.symlink_to(secret)
    text = GOOD.replace(
        'kind = "dipped_joint"\nangle_rad = 0.02\nposition_m = 1.5', f'kind = "profile"\nfile = "{named}"'
    )
    err = refused(tmp_path, capsys, text)
    assert "irregularity.0.file: " in err and "not a profile file" in err
    assert not [word for word in SECRETS if word in err]


# ---- messages that named the wrong key -----------------------------------------------------------------

RANDOM = GOOD.replace('preset = "C62A"', 'preset = "C62A"\nspeed_kmh = { dist = "uniform", low = 60.0, high = 100.0 }')


HUNDRED_MARGINS = ", ".join(f"{3 + i / 100:.2f}" for i in range(100))
"""A sweep of 100 grid points: 10^9 instances at max_instances = 10^7, too many for any machine."""


@pytest.mark.parametrize(
    ("reliability", "key", "words"),
    [
        ("samples_per_level = 50000", "reliability.samples_per_level", "more than max_instances = 20,000"),
        ("samples_per_level = 1000000000000", "reliability.samples_per_level", "<= 100000, got 1000000000000"),
        (
            f'max_instances = 10000000\n[sweep]\n"solver.margin_m" = [{HUNDRED_MARGINS}]',
            "reliability.max_instances",
            "for their tables alone",
        ),
        (
            "samples_per_level = 100000\nmax_instances = 10000000",
            "reliability.samples_per_level",
            "use samples_per_level <= ",
        ),
    ],
    ids=["samples-over-max", "samples-1e12", "max-1e7", "levels-too-large"],
)
def test_a_reliability_section_too_large_is_blamed_on_its_own_key(tmp_path, capsys, reliability, key, words):
    text = RANDOM + f'[reliability]\n{reliability}\n[[reliability.limit]]\nmetric = "p2_kN"\nthreshold = 300.0\n'
    assert f": {key}: " in (err := refused(tmp_path, capsys, text)) and words in err

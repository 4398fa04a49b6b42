"""Chunks on a Dask cluster (``--dask``): the same tables as an in-process run, a worker killed
mid-chunk, a client killed mid-run, and a separately started scheduler and worker (loopback);
a worker of changed code left out, a lost scheduler, an unreachable one, and what a local
cluster listens on."""

import contextlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("distributed")

from helpers import Terminal, assert_timing
from test_faults import tagged
from test_montecarlo import study_file, table

import vict_mc
from vict_mc.cli import main
from vict_mc.design.study import load_study
from vict_mc.running import distributed, provenance, results, runner
from vict_mc.running.distributed import STALL_ENV

N = 12


def supports(out):
    return pd.read_parquet(out / "supports.parquet").sort_values(["instance", "sleeper"]).reset_index(drop=True)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The study and its in-process run (chunks of 3)."""
    tmp = tmp_path_factory.mktemp("reference")
    path = study_file(tmp, n=N)
    runner.run(load_study(path), tmp / "local", chunk_size=3, quiet=True)
    return path, tmp / "local"


GUARD_S = 300.0
"""How long a test waits for a process, a worker or a file before it fails: guards against a
hang, long enough for a loaded machine (60 s was not, with the suite on two processes)."""


def wait_for(predicate, timeout=GUARD_S):
    deadline = time.time() + timeout
    while not predicate():
        assert time.time() < deadline, "timed out"
        time.sleep(0.02)


def marker_pid(marker: Path) -> int | None:
    try:
        return int(marker.read_text())
    except (FileNotFoundError, ValueError):  # not there, or not written yet
        return None


@pytest.mark.slow
def test_local_cluster_gives_the_in_process_tables(reference, tmp_path, capsys):
    path, local = reference
    out = tmp_path / "dask"
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "3", "--dask", "local:2"]) == 0
    assert "dask: scheduler tcp://127.0.0.1:" in capsys.readouterr().err
    pd.testing.assert_frame_equal(table(local), table(out))
    pd.testing.assert_frame_equal(supports(local), supports(out))
    names = sorted(p.name for p in (out / "instances.parquet").iterdir())
    assert names == sorted(p.name for p in (local / "instances.parquet").iterdir())
    a = results.metadata(local / "instances.parquet" / "part-00000.parquet")
    b = results.metadata(out / "instances.parquet" / "part-00000.parquet")
    assert a.keys() == b.keys() and b["threads"] == "1"  # one Taichi thread per worker by default
    same = ("study_sha256", "resolved_study_sha256", "code_sha256", "study_name", "seed", "vict_mc_version", "units")
    assert {k: a[k] for k in same} == {k: b[k] for k in same}
    assert b["code_sha256"] == provenance.code_sha256()
    assert b["resolved_study_sha256"] == load_study(path).resolved_sha256
    assert_timing(json.loads((out / "run.json").read_text())["timing"])  # the workers' seconds, added up


def test_bad_local_address_is_refused(reference, tmp_path, capsys):
    path, _ = reference
    with pytest.raises(SystemExit):
        main(["run", str(path), "--out", str(tmp_path / "o"), "--dask", "local:0"])
    assert "expected local:N with N >= 1" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_worker_killed_mid_chunk(reference, tmp_path, monkeypatch):
    """Chunk 1's first task stalls; its worker is SIGKILLed; the chunk runs again elsewhere."""
    path, local = reference
    marker = tmp_path / "stalled.pid"
    monkeypatch.setenv(STALL_ENV, f"1:{marker}:120")  # inherited by the spawned workers
    killed = []

    def kill_the_stalled_worker():
        wait_for(lambda: marker_pid(marker) is not None)
        pid = marker_pid(marker)
        assert pid != os.getpid()
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    killer = threading.Thread(target=kill_the_stalled_worker, daemon=True)
    killer.start()
    out = tmp_path / "dask"
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "3", "--quiet", "--dask", "local:2"]) == 0
    killer.join(5)
    assert killed, "the stalled chunk never started"
    with pytest.raises(ProcessLookupError):
        os.kill(killed[0], 0)
    b = table(out)
    assert list(b["instance"]) == list(range(N))  # each instance exactly once
    pd.testing.assert_frame_equal(table(local), b)


# ---- a local cluster's run in a terminal: Ctrl-C, and a worker killed ------------------------------

ROOT = Path(__file__).resolve().parents[1]
needs_a_terminal = pytest.mark.skipif(sys.platform != "linux", reason="a pseudo-terminal as controlling terminal")


def in_a_terminal(path: Path, out: Path, tag: str, env: dict) -> Terminal:
    """``vict-mc run`` of ``path`` on a local cluster of two workers, typed into a terminal."""
    args = [sys.executable, "-m", "vict_mc", "run", str(path), "--out", str(out), "--chunk-size", "3", "--quiet",
            "--dask", "local:2", "--no-dashboard"]  # fmt: skip
    return Terminal(args, cwd=ROOT, env=os.environ | env | {"VICT_MC_TEST_TAG": tag})


def said_nothing_else(text: str) -> None:
    """No traceback, warning or leaked-semaphore notice of any process of the run's session."""
    assert not [word for word in ("Traceback", "Warning", "leaked", "Error") if word in text], text


@pytest.mark.slow
@needs_a_terminal
def test_ctrl_c_typed_into_a_local_cluster_run_stops_it_and_its_workers_in_one_line(reference, tmp_path):
    """Ctrl-C reaches the run and every process of its cluster at once, as in a shell: one line
    and status 130, no word of the workers', no process left; the run then resumes to the
    in-process tables."""
    path, local = reference
    out, marker, tag = tmp_path / "dask", tmp_path / "stalled.pid", f"{os.getpid()}-{time.time_ns()}"
    term = in_a_terminal(path, out, tag, {STALL_ENV: f"3:{marker}:120"})  # the run cannot end before Ctrl-C
    wait_for(lambda: marker_pid(marker) is not None and results.part_files(out / "instances.parquet"), timeout=300)
    term.ctrl_c()
    code, text = term.wait(120)
    lines = [line.removeprefix("^C") for line in text.splitlines() if line.strip()]  # the terminal echoes ^C
    assert code == 130 and lines and lines[-1].startswith("vict-mc: interrupted"), text
    said_nothing_else(text)
    wait_for(lambda: not tagged(tag), timeout=30)
    runner.run(load_study(path), out, chunk_size=3, quiet=True)
    pd.testing.assert_frame_equal(table(local), table(out))


@pytest.mark.slow
@needs_a_terminal
def test_a_worker_killed_mid_chunk_of_a_run_in_a_terminal_is_replaced_without_a_word(reference, tmp_path):
    path, local = reference
    out, marker, tag = tmp_path / "dask", tmp_path / "stalled.pid", f"{os.getpid()}-{time.time_ns()}"
    term = in_a_terminal(path, out, tag, {STALL_ENV: f"1:{marker}:120"})
    wait_for(lambda: marker_pid(marker) is not None, timeout=300)
    os.kill(marker_pid(marker), signal.SIGKILL)
    code, text = term.wait(300)
    assert code == 0, text
    said_nothing_else(text)
    wait_for(lambda: not tagged(tag), timeout=30)
    pd.testing.assert_frame_equal(table(local), table(out))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


LOOPBACK_HTTP = ("--no-dashboard", "--dashboard-address", "127.0.0.1:0")
"""Without a dashboard, Dask's processes still serve HTTP (health, metrics), on every interface
unless told otherwise."""


class LoopbackCluster:
    """A ``dask scheduler`` on 127.0.0.1 and the ``dask worker`` processes a test starts on it
    (one process, one thread each), started like a user would, in a folder outside the
    repository (so that a worker imports vict_mc from its PYTHONPATH or the installed package)."""

    def __init__(self, cwd: Path):
        self.dask, self.cwd = str(Path(sys.executable).parent / "dask"), cwd
        self.address = f"tcp://127.0.0.1:{free_port()}"
        port = self.address.rsplit(":", 1)[1]
        self.scheduler = self._start("scheduler", "--host", "127.0.0.1", "--port", port, *LOOPBACK_HTTP)
        self.workers: list[subprocess.Popen] = []

    def _start(self, *args: str, env: dict | None = None) -> subprocess.Popen:
        return subprocess.Popen([self.dask, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True, cwd=self.cwd, env=os.environ | (env or {}))  # fmt: skip

    def add_worker(self, env: dict | None = None) -> None:
        """Start a worker (with ``env`` added to its environment) and wait until it has joined."""
        args = ("--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1", *LOOPBACK_HTTP, "--death-timeout", "60")
        self.workers.append(self._start("worker", self.address, *args, env=env))
        with self.client() as client:
            client.wait_for_workers(len(self.workers), timeout=GUARD_S)

    def client(self):
        from distributed import Client

        return Client(self.address, timeout=GUARD_S)

    def stop(self) -> None:
        for proc in [*reversed(self.workers), self.scheduler]:
            stop(proc)


@contextlib.contextmanager
def loopback_cluster(cwd: Path):
    cluster = LoopbackCluster(cwd)
    try:
        yield cluster
    finally:
        cluster.stop()


@pytest.fixture(scope="module")
def external_cluster(tmp_path_factory):
    """A loopback scheduler and one worker; the worker stalls chunk 3 of its first such task
    (see the resume test)."""
    tmp = tmp_path_factory.mktemp("external")
    marker = tmp / "stalled.pid"
    with loopback_cluster(tmp) as cluster:
        cluster.add_worker({STALL_ENV: f"3:{marker}:30"})  # long enough to kill the client in, loaded or not
        yield cluster.address, marker


def test_external_scheduler_and_worker(reference, external_cluster, tmp_path):
    path, local = reference
    address, _ = external_cluster
    out = tmp_path / "tcp"
    assert main(["run", str(path), "--out", str(out), "--chunk-size", "4", "--quiet", "--dask", address]) == 0
    pd.testing.assert_frame_equal(table(local), table(out))  # chunks of 4 here, of 3 in-process


@pytest.mark.slow
def test_client_killed_mid_run_resumes(reference, external_cluster, tmp_path):
    """The client dies while chunk 3 runs; running again skips the finished chunks."""
    path, local = reference
    address, marker = external_cluster
    out = tmp_path / "resumed"
    args = ["run", str(path), "--out", str(out), "--chunk-size", "3", "--quiet", "--dask", address]
    client = subprocess.Popen([sys.executable, "-m", "vict_mc", *args], start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        wait_for(lambda: marker_pid(marker) is not None)
        os.killpg(client.pid, signal.SIGKILL)
        client.wait()
    finally:
        stop(client)
    parts = out / "instances.parquet"
    before = {p.name: p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")}
    assert "part-00003.parquet" not in before
    assert main(args) == 0
    after = {p.name: p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")}
    assert {k: after[k] for k in before} == before  # finished chunks were not run again
    assert len(after) == 4
    leftovers = [p.name for p in out.rglob(".*.tmp*")]  # only a write the kill cut short (readers skip it)
    assert all(name.endswith(f".tmp-{client.pid}") for name in leftovers), leftovers
    pd.testing.assert_frame_equal(table(local), table(out))


# ---- workers of other code, a lost scheduler, an unreachable one, the local cluster ------------


def copy_with_changed_preset(tmp: Path) -> Path:
    """A folder holding a copy of the package, the same version, whose C62A wheelset mass is
    1250 kg instead of 1200 (for PYTHONPATH)."""
    root = tmp / "changed"
    shutil.copytree(Path(vict_mc.__file__).parent, root / "vict_mc", ignore=shutil.ignore_patterns("__pycache__"))
    presets = root / "vict_mc" / "presets" / "vehicles.toml"
    text = presets.read_text()
    assert text.count("\nMw = 1200.0 ") >= 1
    presets.write_text(text.replace("\nMw = 1200.0 ", "\nMw = 1250.0 ", 1))
    return root


@pytest.mark.slow
def test_a_worker_of_changed_code_gets_no_chunk_and_the_run_completes_on_the_others(reference, tmp_path, capsys):
    """Alone, the worker of changed code fails the run before anything is written; beside a
    worker of this code, it is named on one line and the run has the in-process numbers."""
    path, local = reference
    out = tmp_path / "out"
    args = ["run", str(path), "--out", str(out), "--chunk-size", "3", "--quiet"]
    with loopback_cluster(tmp_path) as cluster:
        cluster.add_worker({"PYTHONPATH": str(copy_with_changed_preset(tmp_path))})
        with cluster.client() as client:
            (foreign,) = client.run(lambda: __import__("vict_mc").__file__)
        assert main([*args, "--dask", cluster.address]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        left_out = (f"vict-mc: Dask worker {foreign} left out, no chunk goes to it: it runs other code (package "
                    "files ")  # fmt: skip
        assert len(err) == 2 and err[0].startswith(left_out) and err[0].endswith("here: a changed source or preset)")
        assert err[1].startswith(f"vict-mc: error: --dask {cluster.address}: no worker there runs this vict-mc's code")
        assert not out.exists()

        cluster.add_worker()  # this code
        assert main([*args, "--dask", cluster.address]) == 0
        assert capsys.readouterr().err.strip().splitlines() == err[:1]
        with cluster.client() as client:
            transitions = client.run(lambda dask_worker: dask_worker.state.transition_counter, workers=[foreign])
    assert transitions == {foreign: 0}  # not one task reached it
    pd.testing.assert_frame_equal(table(local), table(out))
    pd.testing.assert_frame_equal(supports(local), supports(out))
    for part in (out / "instances.parquet").glob("part-*.parquet"):
        assert results.metadata(part)["code_sha256"] == provenance.code_sha256()


@pytest.mark.slow
def test_a_lost_scheduler_is_one_line_and_the_run_resumes_in_process(reference, tmp_path):
    """The scheduler is SIGKILLed while a chunk runs: one line (no Dask traceback) says so, how
    many chunks are kept and how to resume; resuming without --dask gives the in-process tables."""
    path, local = reference
    out, marker = tmp_path / "out", tmp_path / "stalled.pid"
    args = ["run", str(path), "--out", str(out), "--chunk-size", "3", "--quiet"]
    with loopback_cluster(tmp_path) as cluster:
        cluster.add_worker({STALL_ENV: f"2:{marker}:60"})
        client = subprocess.Popen([sys.executable, "-m", "vict_mc", *args, "--dask", cluster.address],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                  start_new_session=True)  # fmt: skip
        try:
            wait_for(lambda: marker_pid(marker) is not None)
            os.killpg(cluster.scheduler.pid, signal.SIGKILL)
            _, err = client.communicate(timeout=GUARD_S)
        finally:
            stop(client)
    kept = len(results.part_files(out / "instances.parquet"))
    assert client.returncode == 2 and 0 < kept < 4, err
    assert err.strip().splitlines() == [
        f"vict-mc: error: lost the connection to the Dask scheduler {cluster.address}; {kept} of 4 chunks are "
        "finished and kept; run the same command again to resume (or without --dask, to finish here)"
    ]
    assert main(args) == 0
    pd.testing.assert_frame_equal(table(local), table(out))


def test_an_unreachable_scheduler_fails_fast_naming_it_and_writes_nothing(reference, tmp_path, capsys, monkeypatch):
    """Fast: within CONNECT_TIMEOUT_S (1 s here), not Dask's own connect timeout (set to 10 minutes
    here, so that a run that waited for it would outlast the 5-minute guard whatever the load)."""
    import dask

    path, _ = reference
    monkeypatch.setattr(distributed, "CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "out"
    nobody = f"tcp://127.0.0.1:{free_port()}"
    status = []
    with dask.config.set({"distributed.comm.timeouts.connect": "600s"}):
        attempt = threading.Thread(target=lambda: status.append(main(["run", str(path), "--out", str(out), "--quiet",
                                                                      "--dask", nobody])), daemon=True)  # fmt: skip
        attempt.start()
        attempt.join(300)
    assert status == [2], "still connecting after 5 minutes: the connect timeout is Dask's, not CONNECT_TIMEOUT_S"
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"vict-mc: error: --dask {nobody}: cannot reach the Dask scheduler")
    missing = tmp_path / "scheduler.json"  # Dask would wait for it forever
    assert main(["run", str(path), "--out", str(out), "--quiet", "--dask", str(missing)]) == 2
    assert capsys.readouterr().err.strip() == (f"vict-mc: error: --dask {missing}: no such scheduler file "
                                               "(`dask scheduler --scheduler-file` writes it)")  # fmt: skip
    assert not out.exists()


def page(url: str) -> tuple[int, str]:
    """The HTTP status and text of a page (no proxy)."""
    try:
        with urllib.request.build_opener(urllib.request.ProxyHandler({})).open(url, timeout=30) as answer:
            return answer.status, answer.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, ""


def listening(pids: list[int]) -> list[str]:
    """The addresses the processes ``pids`` listen on."""
    import psutil

    found = []
    for pid in pids:
        proc = psutil.Process(pid)
        conns = proc.net_connections("inet") if hasattr(proc, "net_connections") else proc.connections("inet")
        found += [c.laddr.ip for c in conns if c.status == psutil.CONN_LISTEN]
    return found


def test_a_local_cluster_listens_on_loopback_only_and_its_dashboard_serves(capsys):
    with distributed.connect("local:1") as cluster:
        err = capsys.readouterr().err
        assert ", dashboard http://127.0.0.1:" in err, err  # the dask extra brings bokeh
        status, body = page(re.search(r", dashboard (\S+)$", err.strip()).group(1))
        assert status == 200 and "bokeh" in body.lower() and "Dask needs bokeh" not in body
        ips = listening([os.getpid(), *cluster.client.run(os.getpid).values()])  # the nanny runs here
        assert cluster.client.scheduler_info()["address"].startswith("tcp://127.0.0.1:")
    assert len(ips) >= 4 and set(ips) == {"127.0.0.1"}  # scheduler, dashboard, nanny, worker


def test_no_dashboard_serves_none_and_a_scheduler_without_one_gets_no_dashboard_line(external_cluster, capsys):
    with distributed.connect(distributed.Options("local:1", dashboard=False)) as cluster:
        status = page(cluster.client.dashboard_link)[0]  # Dask's HTTP server, with no page there
    assert status == 404
    with distributed.connect(external_cluster[0]):  # started with --no-dashboard: an HTTP server, no page
        pass
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("dask: scheduler tcp://127.0.0.1:") for line in err)
    assert not any("dashboard" in line for line in err)

"""Shared test helpers (imported by the tests as ``from helpers import ...``; pytest puts
``tests/`` on the path, as for ``conftest.py``, which keeps only fixtures)."""

from vict_mc.model.params import Case, Solver, track_preset, vehicle_preset

MINIMAL_STUDY = """\
[study]
name = "t"
[vehicle]
preset = "C62A"
[track]
preset = "zhai1997"
[solver]
margin_m = 3.0
[[irregularity]]
kind = "dipped_joint"
angle_rad = 0.02
position_m = 1.5
"""
"""The smallest valid study file: the C62A over a 0.02 rad dipped joint on the Table 2 track."""


def make_case(speed_kmh=80.0, irregularities=(), solver=None, **kw) -> Case:
    """A Table 2 / C62A case; small by default (short run, 3 m margins)."""
    solver = solver or Solver(margin_m=3.0)
    return Case(
        vehicle_preset("C62A", speed_kmh=speed_kmh),
        track_preset("zhai1997"),
        solver=solver,
        irregularities=tuple(irregularities),
        **kw,
    )


def check_against_reference(case, model, raw, ref) -> None:
    """Wheel 1's force: relative L2 < 1 % over [t_ref - 5 ms, t_ref + 30 ms] (< 2 % of its
    dynamic part), and P1/P2 within 1 %, engine vs SciPy reference."""
    import numpy as np

    from vict_mc.engine.metrics import impact_forces

    P0 = case.vehicle.P0
    t_ref = model.passages[0].travel_m / model.v
    w = (raw.t_hist >= t_ref - 5e-3) & (raw.t_hist <= t_ref + 30e-3)
    fe, fr = raw.hist[w, 0], ref.force[0, w]
    err = np.linalg.norm(fe - fr)
    assert err / np.linalg.norm(fr) < 0.01
    assert err / np.linalg.norm(fr - P0) < 0.02  # the stricter measure
    pe = impact_forces(raw.hist[:, 0], model.dt, t_ref, case.metrics, P0)
    pr = impact_forces(ref.force[0], model.dt, t_ref, case.metrics, P0)
    np.testing.assert_allclose(pe, pr, rtol=0.01)
    assert pe[0] > 1.3 * P0  # a real impact, not a trivial agreement


class Terminal:
    """A command run as a user runs it from a terminal: in a session of its own whose
    controlling terminal is a pseudo-terminal, so that Ctrl-C typed into it (:meth:`ctrl_c`)
    reaches its whole foreground process group, as a shell's does, every process the command
    started included; SIGINT at its default, since a test run in the background (``cmd &``)
    passes it on ignored. Everything the session's processes print, also after the command has
    exited (a process it left behind), is collected until the last of them has closed the
    terminal (:meth:`wait`)."""

    def __init__(self, args: list[str], cwd, env: dict | None = None):
        import os
        import subprocess
        import threading

        master, slave = os.openpty()
        self.proc = subprocess.Popen(args, stdin=slave, stdout=slave, stderr=slave, cwd=cwd, env=env,
                                     start_new_session=True, preexec_fn=_terminal_child)  # fmt: skip
        os.close(slave)
        self.master, self.chunks = master, []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        import os

        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:  # EIO: every process has closed the terminal
                return
            if not data:
                return
            self.chunks.append(data)

    def ctrl_c(self) -> None:
        """Type Ctrl-C: the terminal sends SIGINT to its foreground process group."""
        import os

        os.write(self.master, b"\x03")

    def wait(self, timeout: float) -> tuple[int, str]:
        """The command's exit status and everything printed on the terminal (lines without
        carriage returns), once the command and every process holding the terminal are gone."""
        import os

        code = self.proc.wait(timeout)
        self.reader.join(timeout)
        os.close(self.master)
        text = b"".join(self.chunks).decode(errors="replace").replace("\r\n", "\n")
        return code, "\n".join(line.rsplit("\r", 1)[-1] for line in text.split("\n"))


def _terminal_child() -> None:
    """In the child, after setsid: take the pseudo-terminal (its stdin) as the session's
    controlling terminal, and Ctrl-C at its default."""
    import fcntl
    import signal
    import termios

    signal.signal(signal.SIGINT, signal.SIG_DFL)
    fcntl.ioctl(0, termios.TIOCSCTTY, 0)


def assert_timing(timing):
    """A run's ``timing``: every part present and >= 0, the kernel's time > 0, and the parts'
    seconds within the wall time on the cores the run used (+ 1 s)."""
    parts = ("kernel_s", "build_s", "metrics_s", "write_s")
    assert set(timing) == {"wall_s", "threads", *parts} and all(timing[k] >= 0 for k in timing)
    assert timing["kernel_s"] > 0 and timing["build_s"] > 0 and timing["threads"] >= 1
    assert sum(timing[k] for k in parts) <= timing["wall_s"] * timing["threads"] + 1

"""The ``vict-mc`` command line."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import time
import warnings
from pathlib import Path

from . import __version__
from .faults import kill_point


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return value


def _count(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text}")
    return value


def _dask_address(text: str) -> str:
    name, _, n = text.partition(":")
    if name == "local" and n and not (n.isdigit() and int(n) >= 1):
        raise argparse.ArgumentTypeError(f"expected local:N with N >= 1 workers, got {text}")
    return text


def _parser() -> argparse.ArgumentParser:
    from .model.params import KERNELS  # here, not at import: a Ctrl-C during NumPy's import is caught

    p = argparse.ArgumentParser(prog="vict-mc", description="VICT vehicle-track dynamics studies")
    p.add_argument("--version", action="version", version=f"vict-mc {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run (or resume) a study into an output directory")
    set_help = "override one value of the study, e.g. --set vehicle.speed_kmh=120 (repeatable)"
    r.add_argument("study", type=Path)
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=set_help)
    r.add_argument("--out", type=Path, help="output directory (default: runs/<study name>)")
    r.add_argument("--chunk-size", type=_positive_int, help="instances per kernel launch")
    r.add_argument("--threads", type=_positive_int, help="Taichi threads (default: usable cores)")
    r.add_argument("--build-workers", type=_count,
                   help="processes building the next chunks while the kernel runs (default: a quarter of the "
                        "usable cores, at least 1; 0: build each chunk in the run's process)")  # fmt: skip
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--restart", action="store_true", help="discard what --out holds and start over")
    dask_help = ("run the chunks on a Dask cluster: a scheduler address (tcp://host:8786), a scheduler file "
                 "(.json) or local:N (N local worker processes); --threads is then Taichi threads per chunk "
                 "(default 1); see docs/cluster.md")  # fmt: skip
    r.add_argument("--dask", metavar="ADDRESS", type=_dask_address, help=dask_help)
    r.add_argument("--no-dashboard", action="store_true",
                   help="with --dask local:N, start no Dask dashboard; with an address, print none")  # fmt: skip
    r.add_argument("--verbose", action="store_true",
                   help="with --dask, show Dask's own log messages and tracebacks (otherwise kept off the "
                        "terminal)")  # fmt: skip

    rr = sub.add_parser("rerun", help="re-run one instance of a finished run, with histories")
    rr.add_argument("run_dir", type=Path)
    rr.add_argument("--instance", type=int, required=True)
    rr.add_argument("--histories", action="store_true", help="write its histories (every solver.output_every-th step)")
    rr.add_argument("--output-every", type=_positive_int, metavar="N",
                    help="write its histories at every N-th time step (1: full rate; implies --histories); a "
                         "decimated history under-reads a sub-millisecond peak such as P1")  # fmt: skip

    v = sub.add_parser("validate", help="check a study without running it")
    v.add_argument("study", type=Path)
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=set_help)
    v.add_argument("--chunk-size", type=_positive_int)

    rp = sub.add_parser("report", help="statistics and figures of a finished run")
    rp.add_argument("run_dir", type=Path)
    rp.add_argument("--out", type=Path, help="report folder (default: RUN_DIR/report)")
    rp.add_argument("--quiet", action="store_true", help="no progress lines")

    f = sub.add_parser("figures", help="run every study of a folder and draw its figures")
    f.add_argument("folder", type=Path)
    f.add_argument("--out", type=Path, required=True)
    f.add_argument("--restart", action="store_true", help="run the studies again instead of resuming OUT/runs")

    ex = sub.add_parser("examples", help="copy the example studies (quickstart, Monte-Carlo, reliability, the "
                                         "paper's figures) into a folder")  # fmt: skip
    ex.add_argument("folder", type=Path, help="where to copy them (created if missing; nothing is overwritten)")

    b = sub.add_parser("bench", help="throughput benchmark of the batch kernel")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--batch", type=_positive_int, default=64)
    b.add_argument("--threads", type=_positive_int)
    b.add_argument("--steps", type=_positive_int, default=2000)
    b.add_argument("--kernel", choices=KERNELS, default="auto", help="solver.kernel of the model")
    b.add_argument("--compare", action="store_true",
                   help="also NumPy, Numba (the bench extra) and the SciPy reference, side by side")  # fmt: skip
    return p


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit status (2: bad input, one line on stderr; 130: Ctrl-C)."""
    try:
        args = _parser().parse_args(argv)
        kill_point("start")
        from .design.study import StudyError
        from .errors import RunError
        from .model.params import ParameterError, kernel_from_env

        try:
            kernel_from_env()  # a bad VICT_MC_KERNEL is refused before anything runs
        except ParameterError as exc:
            print(f"vict-mc: error: {exc}", file=sys.stderr)
            return 2
        try:
            return _COMMANDS[args.command](args)
        except (StudyError, RunError) as exc:
            print(f"vict-mc: error: {exc}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        print("vict-mc: interrupted; finished chunks are kept, run again to resume", file=sys.stderr)
        return 130


def _run(args) -> int:
    from . import api
    from .design.study import load_study

    study = load_study(args.study, args.overrides)
    out = args.out or Path("runs") / study.name
    t0 = time.perf_counter()
    if (same := study.identical_instances_warning()) is not None:
        print(f"vict-mc: warning: {same}", file=sys.stderr)
    if (note := study.no_defect_note()) is not None:
        print(f"{study.name}: {note}")
    with warnings.catch_warnings():
        if same is not None:  # said above, in the command line's words; api.run would warn again
            warnings.filterwarnings("ignore", message=re.escape(same))
        df = api.run(study, out, chunk_size=args.chunk_size, threads=args.threads, quiet=args.quiet,
                     restart=args.restart, dask=_dask_options(args), build_workers=args.build_workers)  # fmt: skip
    took = time.perf_counter() - t0
    if study.reliability is not None:
        from .running.reliability_run import RESULT, instances

        estimates = api.open_run(out).reliability
        n = sum(instances(e) for e in estimates)
        print(
            f"{study.name}: {len(estimates)} reliability analysis(es), {n} instances in {took:.1f} s -> {out}/{RESULT}"
        )
        print(f"next: vict-mc report {out}")
        return 0
    ok = int((df["status"] == "ok").sum())
    warned = int(df["status"].str.startswith("warning: ").sum())
    failed = len(df) - ok - warned
    notes = ", ".join([f"{ok} ok"] + [f"{warned} with warnings"] * bool(warned) + [f"{failed} failed"] * bool(failed))
    print(f"{study.name}: {len(df)} instances ({notes}) in {took:.1f} s -> {out}")
    _headline(study, df, out)
    return 0


def _headline(study, df, out: Path) -> None:
    """The run's P1 and P2 and the next command (:mod:`vict_mc.reporting.headline`)."""
    from .reporting import headline

    print(*headline.lines(df, list(study.sweep), study.is_random, out), sep="\n")


def _dask_options(args):
    """The ``--dask`` options of ``vict-mc run`` (None: the run stays in this process)."""
    if not args.dask:
        return None
    from .running.distributed import Options

    return Options(args.dask, dashboard=not args.no_dashboard, verbose=args.verbose)


def _validate(args) -> int:
    from . import api
    from .design.study import load_study

    study = load_study(args.study, args.overrides)
    lines = api.describe(study, args.chunk_size)
    print(f"study {study.name!r} ({args.study}): valid")
    if (same := study.identical_instances_warning()) is not None:
        print(f"vict-mc: warning: {same}", file=sys.stderr)
    for line in lines:
        print(f"  {line}")
    return 0


def _rerun(args) -> int:
    from .running import rerun

    return rerun.main(args.run_dir, args.instance, args.histories or args.output_every is not None, args.output_every)


def _figures(args) -> int:
    from .reporting.figures import figure_set

    readme = figure_set(args.folder, args.out, restart=args.restart)
    print(f"figures -> {readme}")
    _figure_warnings(args.out)
    return 0


def _figure_warnings(folder: Path) -> None:
    """What the figure check finds in the figures just written (vict_mc.reporting.figcheck)."""
    from .reporting import figcheck

    for png in sorted(Path(folder).glob("*.png")):
        for problem in figcheck.check_file(png):
            print(f"vict-mc: warning: figure {problem}", file=sys.stderr)


def _report(args) -> int:
    from .reporting.report import make_report, unfinished

    t0 = time.perf_counter()

    def done(section: str) -> None:
        print(f"  {time.perf_counter() - t0:5.1f} s  {section}", file=sys.stderr, flush=True)

    path = make_report(args.run_dir, args.out, progress=None if args.quiet else done)
    print(f"report -> {path}")
    _figure_warnings(path.parent)
    for note in unfinished(args.run_dir):  # the report says it too, in its first lines
        print(f"vict-mc: warning: {note}", file=sys.stderr)
    return 0


def _examples(args) -> int:
    from .design import examples

    written = examples.copy_to(args.folder)
    print(f"{len(written)} example files -> {args.folder}")
    quickstart = args.folder / "quickstart.toml"
    print(f"next: vict-mc run {quickstart}")
    return 0


def _bench(args) -> int:
    if not args.json:
        from .bench.command import main as bench_main

        return bench_main(args)
    # stdout carries one JSON object: no Taichi banner on import, and ti.init's line to stderr.
    # TI_ENABLE_PYBUF=0: Taichi would otherwise see the replaced stdout and wrap every launch.
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
    os.environ.setdefault("TI_ENABLE_PYBUF", "0")
    from .bench.command import measure_all

    with contextlib.redirect_stdout(sys.stderr):
        res = measure_all(args)
    print(json.dumps(res))
    return 0


_COMMANDS = {
    "run": _run,
    "validate": _validate,
    "bench": _bench,
    "rerun": _rerun,
    "figures": _figures,
    "report": _report,
    "examples": _examples,
}


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

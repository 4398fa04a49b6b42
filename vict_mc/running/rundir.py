"""The run folder: how it is laid out, who may write into it, and which of its chunks are done.

A run folder holds (:data:`OUTPUTS`) the study as given and resolved, the design table, the
manifest ``run.json`` and one Parquet dataset per table. It is laid out in this order:

1. the marker :data:`MARKER` (first: from then on the folder is recognisably a run's);
2. ``study.toml``, ``study.resolved.toml``, ``design.parquet``;
3. ``run.json`` (last: the layout is complete).

A folder with the marker but no manifest is a layout that was interrupted: it holds no results
yet and is laid out again. The marker also carries the writer's lock (``flock``), so two runs
never write into one folder at once, and the temporary files a killed writer left
(``.NAME.tmp-PID``) are removed by the next one.

Nothing in a run folder may make a run write, list or delete anything outside it: a folder is
often copied or shared, and a symbolic link in it (``instances.parquet`` pointing at another
folder) would send parts there and have that folder's temporary and extra part files deleted.
So every command that writes, clears, lists or reads a run folder first checks it
(:func:`check_contained`) and refuses, in one line, a folder holding a symbolic link anywhere.

``run.json`` records the hash of the code that started the run (:mod:`vict_mc.running.provenance`) and
so does every part file: a run resumes only with that code (:func:`vict_mc.running.runner.prepare`),
and a part file made by other code is refused, by a resumed run and by ``vict-mc report``
alike (:func:`check_part`), instead of being mixed into the tables.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

from ..errors import RunError
from . import results

MARKER = ".vict-mc-run"
MANIFEST = "run.json"
TABLES = ("instances.parquet", "supports.parquet", "passages.parquet", "histories.parquet")
U_TABLE, RELIABILITY_STATE, RELIABILITY_RESULT = "u.parquet", "reliability", "reliability.json"
"""What a reliability run adds (:mod:`vict_mc.running.reliability_run`): its instances' u, the
estimator's state per grid point and the estimates."""
RELIABILITY_TIMING = "reliability.timing.json"
"""Where a reliability run's seconds go, per grid point (:mod:`vict_mc.running.timing`): beside
``reliability.json``, not in it, so that a resumed run's estimates are the same file byte for byte."""
OUTPUTS = (*TABLES, U_TABLE, RELIABILITY_STATE, RELIABILITY_RESULT, RELIABILITY_TIMING, "design.parquet", "study.toml",
           "study.resolved.toml", MANIFEST)  # fmt: skip

try:  # POSIX; elsewhere runs are not locked
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None


@contextlib.contextmanager
def writing(out: Path) -> Iterator[None]:
    """Hold the folder's write lock (creating the folder and its marker), or raise RunError
    if another process holds it."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunError(f"{out}: cannot create the run folder: {exc.strerror}") from None
    check_contained(out)
    try:  # O_NOFOLLOW: a marker made a link after the check is not followed either
        fd = os.open(out / MARKER, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
    except OSError as exc:
        raise RunError(f"{out}: cannot create the run folder: {exc.strerror}") from None
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                raise RunError(f"{out}: another vict-mc process is writing into this folder") from None
        remove_temporary(out)
        yield
    finally:
        os.close(fd)


def check_contained(out: Path) -> None:
    """Refuse (:class:`RunError`, one line) a run folder that holds a symbolic link anywhere
    inside it: nothing in a folder that was copied or shared may make vict-mc write, list or
    delete files elsewhere. ``out`` itself may be a link (the folder the user named); the walk
    follows no link, so it stays inside the folder."""
    if not out.is_dir():
        return
    todo = [out]
    while todo:
        folder = todo.pop()
        try:
            entries = list(os.scandir(folder))
        except OSError as exc:
            raise RunError(f"{folder}: cannot list the run folder: {exc.strerror}") from None
        for entry in entries:
            if entry.is_symlink():
                raise RunError(f"{entry.path}: is a symbolic link; a run folder may hold none (nothing in it may "
                               "make vict-mc write or delete elsewhere): replace it by what it points to, or "
                               "use another --out")  # fmt: skip
            if entry.is_dir(follow_symlinks=False):
                todo.append(Path(entry.path))


def is_run(out: Path) -> bool:
    """Whether ``out`` is a run folder (complete, or with its layout interrupted)."""
    return (out / MANIFEST).exists() or (out / MARKER).exists()


def check_writable(out: Path) -> None:
    """Refuse a folder that holds anything but a run, or a run with a symbolic link in it
    (:func:`check_contained`); call before :func:`writing`."""
    if out.exists() and not out.is_dir():
        raise RunError(f"{out}: exists and is not a folder; choose another --out")
    if out.is_dir() and not is_run(out) and any(out.iterdir()):
        raise RunError(f"{out}: exists and is not a vict-mc run; choose another --out")
    check_contained(out)


def clear(out: Path) -> None:
    """Remove this module's outputs from a run folder (nothing else in it)."""
    for name in OUTPUTS:
        p = out / name
        shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)


def remove_temporary(out: Path) -> int:
    """Remove the temporary files of interrupted writes; returns how many there were."""
    found = [*out.glob(".*.tmp*"), *(p for t in TABLES for p in (out / t).glob(".*.tmp-*"))]
    for p in found:
        p.unlink(missing_ok=True)
    return len(found)


def manifest(out: Path) -> dict | None:
    """The manifest of a complete layout, or None."""
    path = out / MANIFEST
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        raise RunError(f"{path}: unreadable manifest; use another --out or --restart") from None


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically (a temporary file, then a rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def finished(out: Path, ranges: list[range]) -> set[int]:
    """The chunks whose parts are all complete and whole (each instances part has its chunk's
    row count). The parts of a chunk that is not are removed, so that it is run again; a
    complete part made by other code than the run's is a :class:`RunError` (:func:`check_part`)."""
    done = set()
    code = run_code(out)
    parts = {t: results.part_files(out / t) for t in TABLES}
    for c in parts["instances.parquet"]:
        own = {parts[t][c]: results.part_footer(parts[t][c]) for t in TABLES if c in parts[t]}
        footer = own[parts["instances.parquet"][c]]
        whole = c < len(ranges) and footer is not None and footer.rows == len(ranges[c])
        if whole and all(f is not None for f in own.values()):
            for p, f in own.items():
                check_part(p, f.meta, code)
            done.add(c)
        else:
            for p in own:
                p.unlink(missing_ok=True)
    return done


def run_code(out: Path) -> str | None:
    """The code hash the run in ``out`` was started with (``run.json``; None if it records none)."""
    info = manifest(out)
    return None if info is None else info.get("code_sha256")


def check_part(path: Path, meta: dict[str, str], code: str | None) -> None:
    """Refuse a part file (metadata ``meta``) that other code made than the run's (``code``,
    :func:`run_code`): a run does not resume over it and a report does not read it. Such a part
    comes only from an older vict-mc or from files copied in; deleting that chunk's parts (the
    files of its name in every dataset) has the chunk run again."""
    theirs = meta.get("code_sha256")
    if theirs != code:
        made = f"code {theirs[:12]}" if theirs else "no code hash"
        raise RunError(f"{path}: made by other vict-mc code than its run's ({made}, run.json: "
                       f"{code[:12] if code else 'no code hash'}); delete every {path.name} in {path.parent.parent} "
                       "and run the study into it again to redo that chunk, or use --restart")  # fmt: skip


def check_parts(out: Path) -> None:
    """Refuse a run folder holding a complete part file made by other code than its run's
    (:func:`check_part`), in any of its datasets."""
    code = run_code(out)
    for dataset in sorted(p for p in out.glob("*.parquet") if p.is_dir()):
        for path in sorted(dataset.glob("part-*.parquet")):  # a study's and a reliability run's parts
            footer = results.part_footer(path)
            if footer is not None:  # an unreadable part is the reader's error, with its own message
                check_part(path, footer.meta, code)

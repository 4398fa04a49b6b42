"""Which code made a result: one hash of the package's code and data and of the libraries that
compute the numbers.

:func:`fingerprint` is the vict-mc version, a SHA-256 over the package's own files (every
``*.py`` source, the presets ``presets/*.toml`` and the kernels' bitcode ``engine/vecops.*``,
by relative path and content, in sorted order) and the versions of Taichi, NumPy and SciPy;
:func:`code_sha256` is the hash of that fingerprint. The three libraries are part of it because
an instance's numbers come from them as much as from the package: Taichi compiles the kernels,
NumPy draws the random streams and does the assembly's linear algebra, SciPy maps u-space to
the distributions and solves the static and modal problems, and a release of any of them may
change the last bits. Pandas and PyArrow only carry the tables and are left out, as is the
Python version (its float arithmetic is IEEE's).

Every part file records :func:`code_sha256` (``vict_mc.code_sha256`` in its metadata, beside the
study's hashes) and so does ``run.json`` (with the fingerprint): a run resumes only with the
code that started it, ``vict-mc report`` refuses a part made by other code than its run's
(:mod:`vict_mc.running.rundir`), and a Dask worker whose fingerprint is not the client's gets no chunk
(:mod:`vict_mc.running.distributed`).

The files' hash is computed once per process, from the files as they are at the first call (the
modules were imported from the same files unless someone edits them meanwhile).
"""

from __future__ import annotations

import functools
import hashlib
import json
from importlib import metadata
from pathlib import Path

from .. import __version__
from ..engine.metric_table import registered

PACKAGE = Path(__file__).resolve().parents[1]  # the vict_mc package
FILES = ("*.py", "presets/*.toml", "engine/vecops.ll", "engine/vecops.bc")
"""The package's files that make its numbers (patterns relative to the package folder; ``*.py``
in every subfolder)."""
LIBRARIES = ("taichi", "numpy", "scipy")
"""The libraries whose versions are part of the fingerprint (see the module's docstring)."""


def package_files(root: Path = PACKAGE) -> list[Path]:
    """The files of :data:`FILES` under ``root``, sorted by relative path (no byte code)."""
    found = {p for pattern in FILES for p in root.glob(pattern if "/" in pattern else f"**/{pattern}")}
    return sorted((p for p in found if p.is_file() and "__pycache__" not in p.parts), key=lambda p: p.relative_to(root))


def files_sha256(root: Path = PACKAGE) -> str:
    """SHA-256 over the relative path and content of each of :func:`package_files`."""
    h = hashlib.sha256()
    for p in package_files(root):
        data = p.read_bytes()
        h.update(f"{p.relative_to(root).as_posix()}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def fingerprint() -> dict[str, str]:
    """This process's code: ``vict_mc`` (the version), ``files_sha256`` and one version per
    library of :data:`LIBRARIES` (computed once per process), and ``metrics``, the metrics
    registered at run time with their functions, where there are any
    (:func:`vict_mc.engine.metric_table.register_metric`: code outside the package)."""
    extra = ", ".join(f"{s.column}={s.compute.__module__}.{s.compute.__qualname__}" for s in registered())
    return _package_fingerprint() | ({"metrics": extra} if extra else {})


@functools.cache
def _package_fingerprint() -> dict[str, str]:
    libraries = {name: _version(name) for name in LIBRARIES}
    return {"vict_mc": __version__, "files_sha256": files_sha256()} | libraries


def code_sha256() -> str:
    """SHA-256 of :func:`fingerprint` (what part files and ``run.json`` record)."""
    return sha256_of(fingerprint())


def sha256_of(fp: dict[str, str]) -> str:
    """The code hash of a fingerprint (this process's or another's)."""
    return hashlib.sha256(json.dumps(fp, sort_keys=True).encode()).hexdigest()


def difference(theirs: dict[str, str] | None, ours: dict[str, str] | None = None) -> str:
    """What differs between fingerprint ``theirs`` and ``ours`` (default: this process's), in a
    few words, "theirs vs ours here" ("" where nothing does); None stands for code that recorded
    no fingerprint."""
    ours = fingerprint() if ours is None else ours
    if theirs is None:
        return "it recorded no code fingerprint: made before vict-mc recorded one"
    parts = []
    if theirs.get("vict_mc") != ours.get("vict_mc"):
        parts.append(f"vict-mc {theirs.get('vict_mc')} vs {ours.get('vict_mc')} here")
    if theirs.get("files_sha256") != ours.get("files_sha256"):
        parts.append(f"package files {str(theirs.get('files_sha256'))[:12]} vs {str(ours.get('files_sha256'))[:12]} "
                     "here: a changed source or preset")  # fmt: skip
    parts += [f"{name} {theirs.get(name)} vs {ours.get(name)} here" for name in sorted(set(theirs) | set(ours))
              if name not in ("vict_mc", "files_sha256") and theirs.get(name) != ours.get(name)]  # fmt: skip
    return "; ".join(parts)


def refusal(expected: dict[str, str]) -> str | None:
    """Why this process may not compute for a client whose fingerprint is ``expected`` (None:
    it may); what a Dask worker answers (:mod:`vict_mc.running.distributed`)."""
    if sha256_of(expected) == code_sha256():
        return None
    return difference(fingerprint(), expected)


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:  # pragma: no cover - a dependency that is always installed
        return "absent"

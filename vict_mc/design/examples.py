"""The example studies that ship with the package (the repository's ``studies/``): where they
are, and copying them into a folder of the user's (``vict-mc examples DIR``).

An installed wheel carries them as the package data ``vict_mc.examples`` (setup.py maps
``studies/`` there); a source checkout, installed editable or not, reads ``studies/`` beside the
package (an editable install cannot map a subpackage to another folder).
"""

from __future__ import annotations

import os
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from ..errors import RunError


def root() -> Traversable:
    """The folder of the example studies (a :class:`~importlib.resources.abc.Traversable`)."""
    try:
        return resources.files("vict_mc.examples")
    except ModuleNotFoundError:  # a source checkout
        return Path(__file__).resolve().parents[2] / "studies"


def files(folder: Traversable | None = None, prefix: str = "") -> list[str]:
    """The relative paths (``/``-separated, sorted) of the example files under ``folder``
    (default :func:`root`); hidden files and ``__pycache__`` left out."""
    folder = root() if folder is None else folder
    found = []
    for entry in folder.iterdir():
        if entry.name.startswith((".", "__")):
            continue
        if entry.is_dir():
            found += files(entry, f"{prefix}{entry.name}/")
        else:
            found.append(f"{prefix}{entry.name}")
    return sorted(found)


def copy_to(dest: str | Path) -> list[Path]:
    """Copy every example file into ``dest`` (created if missing), keeping the subfolders.

    Nothing is overwritten: if any of the files is already there, nothing is copied and
    :class:`~vict_mc.errors.RunError` names it. Each file is written under a temporary name and
    renamed when complete. Returns the written paths.
    """
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise RunError(f"{dest}: not a folder; give a folder to copy the example studies into")
    source, names = root(), files()
    taken = [name for name in names if (dest / name).exists() or (dest / name).is_symlink()]
    if taken:
        more = f" and {len(taken) - 1} more of the example files" if len(taken) > 1 else ""
        raise RunError(f"{dest}: already holds {taken[0]}{more}; nothing was copied (choose another folder, or "
                       "move those files away)")  # fmt: skip
    written = []
    for name in names:
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}")
        node = source
        for part in name.split("/"):  # one part a call: a namespace package's path takes one
            node = node.joinpath(part)
        tmp.write_bytes(node.read_bytes())
        os.replace(tmp, target)
        written.append(target)
    return written

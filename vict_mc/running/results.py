"""Parquet output of a run: atomic part files and provenance metadata.

``DIR/instances.parquet`` is a directory of part files (one per chunk, ``part-00000.parquet``),
each written to a temporary name and renamed when complete, so a reader never sees half a part
(``pandas.read_parquet(DIR / "instances.parquet")`` reads them all). Key-value metadata in each
file records the study's hashes (as given and resolved), the code's hash
(:mod:`vict_mc.running.provenance`), seed, versions and units.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..engine.metric_table import metric_spec
from ..errors import RunError
from ..faults import kill_point

OTHER_UNITS = {"dt_s": "s"}
"""Units of the instance table's columns that are no metric (the metrics' come from the table of
metrics, :func:`vict_mc.engine.metric_table.metric_spec`)."""


def write_table_atomic(df: pd.DataFrame | pa.Table, path: Path, metadata: dict[str, str]) -> None:
    """Write ``df`` (a frame or an Arrow table) to ``path`` via a temporary file and an atomic
    rename."""
    table = df if isinstance(df, pa.Table) else pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta.update({f"vict_mc.{k}".encode(): str(v).encode() for k, v in metadata.items()})
    table = table.replace_schema_metadata(meta)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        pq.write_table(table, tmp)
        kill_point(f"tmp:{path.parent.name}/{path.name}")
        os.replace(tmp, path)
    except BaseException:  # a full disk, or interrupted: leave no half-written file
        tmp.unlink(missing_ok=True)
        raise


def part_path(dataset: Path, chunk: int) -> Path:
    return dataset / f"part-{chunk:05d}.parquet"


def part_files(dataset: Path) -> dict[int, Path]:
    """The part files of a dataset by chunk index (temporary files are ignored)."""
    if not dataset.is_dir():
        return {}
    found = {}
    for p in dataset.glob("part-*.parquet"):
        tail = p.stem.split("-", 1)[1]
        if tail.isdigit():
            found[int(tail)] = p
    return found


@dataclass(frozen=True)
class Footer:
    """What a part file's footer records: its row count and its vict_mc metadata."""

    rows: int
    meta: dict[str, str]


def part_footer(path: Path) -> Footer | None:
    """The footer of a part file, or None where the file is truncated or not Parquet (a
    readable footer is written last, so it proves the file complete)."""
    try:
        footer = pq.read_metadata(path)
    except (OSError, pa.ArrowException):
        return None
    return Footer(footer.num_rows, _vict_mc_keys(footer.metadata))


def part_rows(path: Path) -> int | None:
    """The number of rows a part file's footer records, or None (see :func:`part_footer`)."""
    footer = part_footer(path)
    return None if footer is None else footer.rows


def read_dataset(dataset: Path) -> pd.DataFrame:
    """All complete parts of a dataset, sorted by instance; a part that cannot be read is a
    :class:`RunError` naming it."""
    parts = sorted(dataset.glob("part-*.parquet")) if dataset.is_dir() else []
    if not parts:
        return pd.DataFrame()
    df = pd.concat([_read_part(p) for p in parts], ignore_index=True)
    return df.sort_values("instance", kind="stable").reset_index(drop=True)


def _read_part(path: Path) -> pd.DataFrame:
    try:
        return pd.read_parquet(path)
    except (OSError, pa.ArrowException) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RunError(f"{path}: truncated or not a Parquet file ({first}); run the study again into its "
                       "folder to redo that chunk") from None  # fmt: skip


def metadata(path: Path) -> dict[str, str]:
    """The vict_mc key-value metadata of a Parquet file."""
    return _vict_mc_keys(pq.read_schema(path).metadata)


def _vict_mc_keys(raw: dict[bytes, bytes] | None) -> dict[str, str]:
    return {k.decode()[8:]: v.decode() for k, v in (raw or {}).items() if k.startswith(b"vict_mc.")}


def has_metrics(status: pd.Series) -> pd.Series:
    """Rows whose metrics were measured: status ``ok``, or ``warning: ...`` (measured, with a
    caveat; see :func:`vict_mc.engine.metrics.instance_warnings`). ``invalid``, ``error`` and
    ``diverged`` rows have none."""
    return status.eq("ok") | status.str.startswith("warning: ")


def units_json(columns, kind: str | None = None) -> str:
    """The ``units`` metadata of a part file: the unit of each of ``columns`` that has one, as
    JSON; ``kind`` "sleeper" for the columns of ``supports.parquet``."""
    units = {}
    for c in columns:
        spec = metric_spec(c, kind)
        unit = spec.unit if spec is not None else OTHER_UNITS.get(c, "")
        if unit:
            units[c] = unit
    return json.dumps(units)

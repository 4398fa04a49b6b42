"""A run's tables as the report reads them: which instances count, what is missing, and the
numbers every section needs (:class:`Context`).

Failed, warned and missing values
---------------------------------
An instance's ``status`` is ``ok``, ``warning: ...`` (it ran, but its result is not to be
trusted) or anything else (``invalid: key: why``, ``diverged at t = ...``: it *failed*). Only
``ok`` instances enter an estimate: a warned instance is left out exactly like a failed one, but
counted separately, so every table shows ``n`` (values used), ``n_failed``, ``n_warned`` and
``n_nonfinite`` (ok instances whose metric is NaN or infinite, also left out; the missing-value
rule of :mod:`vict_mc.numerics.stats`). Leaving them out is unbiased only if failing does not
depend on the response, which a diverged instance makes doubtful; so the exceedance table also
gives ``p_worst = (k + n_failed + n_warned + n_nonfinite)/N`` (N = all instances) and its upper
bound ``hi_95_worst``, which count every one of them as an exceedance: where they differ from
``p_hat``/``hi_95``, the failures could change the answer.

Instances that never ran
------------------------
A run stopped before its end (killed, interrupted) holds the chunks that finished. The report
still reads them, and :class:`Completeness` says how many of the study's instances that is and
which chunks are missing; a stratified design (:data:`STRATIFIED`) cut short is no longer
stratified, and the report says so too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..design.study import Study
from ..engine.metric_table import LABELS, metric_spec
from ..running import results, rundir
from ..running.chunks import chunk_ranges

STRATIFIED = ("latin-hypercube", "sobol", "saltelli")
"""Designs whose instances are stratified as a whole: a subset of them is not."""


def status_class(status: pd.Series) -> pd.Series:
    """``ok``, ``warned`` (status starting with "warning") or ``failed`` (anything else)."""
    text = status.astype(str)
    return pd.Series(np.where(text == "ok", "ok", np.where(text.str.startswith("warning"), "warned", "failed")),
                     index=status.index)  # fmt: skip


def trusted(df: pd.DataFrame) -> pd.DataFrame:
    """The run's table with every metric of a warned or failed instance set to NaN (missing)."""
    out = df.copy()
    cols = [c for c in out if metric_spec(c) is not None and c not in LABELS]  # a train's wheels too
    out[cols] = out[cols].apply(pd.to_numeric, errors="coerce").astype(float)
    out.loc[status_class(df["status"]) != "ok", cols] = np.nan
    return out


def finite(col: pd.Series) -> pd.Series:
    """Whether each value is a finite number."""
    return pd.Series(np.isfinite(pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)), index=col.index)


@dataclass
class Counts:
    """Instances left out of the estimates: failed, warned, and per metric non-finite ok ones."""

    total: int
    failed: int
    warned: int
    nonfinite: dict[str, int]

    @classmethod
    def of(cls, df: pd.DataFrame, metrics: list[str]) -> Counts:
        cls_ = status_class(df["status"])
        ok = df[cls_ == "ok"]
        nonfinite = {m: int((~finite(ok[m])).sum()) for m in metrics}
        return cls(len(df), int((cls_ == "failed").sum()), int((cls_ == "warned").sum()), nonfinite)

    def columns(self, metric: str) -> dict[str, int]:
        """The counts shown beside every estimate of ``metric``."""
        return {"n_failed": self.failed, "n_warned": self.warned, "n_nonfinite": self.nonfinite.get(metric, 0)}

    @property
    def ok(self) -> int:
        return self.total - self.failed - self.warned


def _spans(indices: list[int]) -> str:
    """``[9, 10, 11, 15]`` -> ``9-11, 15``."""
    out, start = [], None
    for i, v in enumerate(indices):
        if start is None:
            start = v
        if i + 1 == len(indices) or indices[i + 1] != v + 1:
            out.append(f"{start}" if start == v else f"{start}-{v}")
            start = None
    return ", ".join(out)


@dataclass
class Completeness:
    """How much of the study a run holds: ``done`` of ``total`` instances, and the chunks of
    ``chunk_size`` that are ``missing`` (numbered from 0, as the part files)."""

    done: int
    total: int
    chunk_size: int
    missing: list[int] = field(default_factory=list)
    design: str = "monte-carlo"

    @property
    def complete(self) -> bool:
        return self.done >= self.total and not self.missing

    @property
    def chunks(self) -> int:
        return -(-self.total // self.chunk_size)

    def notes(self) -> list[str]:
        """What a reader must know first, in sentences (empty for a complete run)."""
        if self.complete:
            return []
        first = self.missing[0] * self.chunk_size if self.missing else self.done
        text = (f"Unfinished run: {self.done} of {self.total} instances. Chunks {_spans(self.missing)} of "
                f"{self.chunks} (chunks 0-{self.chunks - 1}, {self.chunk_size} instances each; the first missing "
                f"instance is {first}) are missing: every number below is of the {self.done} instances that "
                "finished. Run the study again into the same folder to finish it, then report again.")  # fmt: skip
        notes = [text]
        if self.design in STRATIFIED:
            notes.append(f"The {self.design} design stratifies all {self.total} instances together; the "
                         f"{self.done} that finished are not a {self.design} design of {self.done}. Each is still "
                         "a draw from the inputs' distributions, so the estimates are not biased by it, but the "
                         "design's balance over the inputs is lost (and a saltelli design's Sobol indices use only "
                         "its complete groups).")  # fmt: skip
        return notes


def completeness(run_dir: Path, study: Study, instances: pd.Series | None = None) -> Completeness:
    """How many of ``study``'s instances the run in ``run_dir`` holds: the study's size and chunk
    size from the run's manifest, and which chunks' instances are all present in ``instances``
    (default: the ``instance`` column of its ``instances.parquet``; nothing is changed)."""
    manifest = rundir.manifest(Path(run_dir)) or {}
    total = int(manifest.get("instances", study.n_instances))
    size = int(manifest.get("chunk_size") or study.chunk_size or total or 1)
    if instances is None:
        path = Path(run_dir) / "instances.parquet"
        instances = results.read_dataset(path)["instance"] if path.exists() else pd.Series([], dtype=int)
    have = set(int(i) for i in instances)
    missing = [c for c, r in enumerate(chunk_ranges(total, size)) if not set(r) <= have]
    return Completeness(len(have & set(range(total))), total, size, missing, study.design)


@dataclass
class Context:
    """What every section of a Monte-Carlo report reads: the study, the instances table
    (``df`` as stored, ``data`` with warned and failed metrics set missing), the metrics shown,
    the counts left out, the supports table (None when the run has none) and the output folder."""

    out: Path
    study: Study
    df: pd.DataFrame
    data: pd.DataFrame
    metrics: list[str]
    counts: Counts
    supports: pd.DataFrame | None
    done: Completeness

    @property
    def chosen(self) -> list[str] | None:
        """``[report] metrics``: the metrics that get every analysis (None: the defaults)."""
        return self.study.report.get("metrics")

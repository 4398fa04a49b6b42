"""The reliability analysis of a study (its ``[reliability]`` section, :mod:`vict_mc.design.limits`):
one failure probability per grid point, by subset simulation or adaptive Monte Carlo
(:mod:`vict_mc.numerics.reliability`), each batch of points one kernel launch.

A point of the analysis is the grid point's standard-normal vector u (:meth:`Study.layout`)
with one more coordinate per random threshold. Every batch the estimator asks for is built
(:func:`vict_mc.running.chunks.build_at`), run and written like a chunk of a study, with its points
and tags, under the batch's key:

* ``instances.parquet/part-PNNN-KEY.parquet``: a row per instance, with ``reliability.point``,
  ``reliability.batch``, ``reliability.level``, ``reliability.step``, ``reliability.chain``
  and the margin ``reliability.g`` (<= 0: failure);
* ``u.parquet/part-PNNN-KEY.parquet``: the instances' u (one list column, float64), so any
  instance reruns alone bit for bit (:meth:`Study.instance_from_u`);
* ``supports.parquet/part-PNNN-KEY.parquet`` as in a study;
* ``reliability.json``: the estimates, written when every grid point is done.

A batch whose instances part exists is complete, so a run killed at any moment resumes: the
estimator replays the stored batches (their margins) and computes only the missing ones, to
the same estimate bit for bit. Instance numbers are ``point * 10**9 + level * 10**7 + step *
10**5 + chain`` (subset simulation) or ``point * 10**9 + batch * 10**5 + row`` (Monte Carlo).
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import sys
from collections.abc import Iterator, MutableMapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..design.limits import ReliabilitySpec
from ..design.study import Study, StudyError
from ..engine import runtime
from ..errors import RunError
from ..faults import kill_point
from ..numerics import reliability
from . import chunks, results, rundir, runner

if TYPE_CHECKING:
    from . import distributed

POINT_STRIDE, LEVEL_STRIDE, STEP_STRIDE = 10**9, 10**7, 10**5
RESULT = rundir.RELIABILITY_RESULT
_KEY = re.compile(r"L(\d+)-S(\d+)|B(\d+)")


def run(study: Study, out: Path, *, threads: int | None = None, quiet: bool = False, restart: bool = False,
        dask: str | distributed.Options | None = None,
        build_workers: int | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """Run (or resume) the reliability analysis of every grid point into ``out``; returns the
    estimates (also in ``out/reliability.json``). With ``dask`` (an address or ``local:N``)
    each batch is shared out over the cluster's workers (:class:`vict_mc.running.distributed.PointBatches`);
    without, its instances are built here and in ``build_workers`` processes (default
    :func:`vict_mc.running.runner.default_build_workers`; :class:`vict_mc.running.runner.BuildPool`) before its
    launch. The estimate is the same bit for bit either way."""
    spec = study.reliability
    if spec is None:
        raise StudyError(study.path, "reliability", "the study has no [reliability] section")
    workers = runner.default_build_workers() if build_workers is None else build_workers
    problem = study.budget_problem(None, 0 if dask else workers)
    if problem:
        raise StudyError(study.path, problem.key, problem.message)
    chunks.check(study)
    out = Path(out)
    rundir.check_writable(out)
    with _evaluator(dask, study, threads, workers, quiet) as evaluate, rundir.writing(out):  # connected first
        chunks.prepare(out, study, spec.samples_per_level, restart)
        threads = runtime.init(threads) if isinstance(evaluate, runner.BuildPool) else threads or 1
        meta = chunks.metadata(study, threads)
        estimates = []
        for p, point in enumerate(study.points()):
            limit_state = _LimitState(study, spec, p, out, threads, meta, evaluate)
            est = _estimate(limit_state, spec, study.seed + p)
            estimates.append(_summary(est, limit_state, spec, point))
            if not quiet:
                print(_line(study, point, est), file=sys.stderr)
        kill_point("end")
        rundir.write_text(out / RESULT, json.dumps(reliability.json_ready(estimates), indent=1))
    return estimates


@contextlib.contextmanager
def _evaluator(dask: str | distributed.Options | None, study: Study, threads: int | None, workers: int,
               quiet: bool):  # fmt: skip
    """The build pool of batches run here, or a Dask cluster's batch evaluator (connected, and
    its workers checked, before the run folder is touched)."""
    if not dask:
        with runner.BuildPool(study, workers) as pool:
            yield pool
        return
    from . import distributed

    with distributed.connect(dask, quiet) as cluster:
        yield distributed.PointBatches(cluster, study, threads)


def _estimate(g: _LimitState, spec: ReliabilitySpec, seed: int) -> reliability.ReliabilityResult:
    if spec.method == "monte-carlo":
        batch = min(spec.samples_per_level, spec.max_instances)
        return reliability.monte_carlo(g, g.d, target_cov=spec.target_cov, max_evaluations=spec.max_instances,
                                       batch=batch, seed=seed, store=g.store)  # fmt: skip
    n = spec.samples_per_level
    levels = max(1, 1 + int((spec.max_instances - n) // (n * (1 - spec.p0))))
    return reliability.subset_simulation(g, g.d, n_per_level=n, p0=spec.p0, seed=seed, max_levels=levels,
                                         sampler=spec.sampler, store=g.store)  # fmt: skip


class _LimitState:
    """g(u) of one grid point: each call builds, runs and measures a batch of instances; the
    batch is written when the estimator stores its margins under its key (:class:`_PartStore`)."""

    def __init__(self, study: Study, spec: ReliabilitySpec, point: int, out: Path, threads: int, meta: dict,
                 evaluate=None):  # fmt: skip
        self.study, self.spec, self.point, self.threads, self.evaluate = study, spec, point, threads, evaluate
        self.d_model = study.layout(point).d
        self.d = self.d_model + len(spec.random_limits)
        self.store = _PartStore(out, point, meta, self)
        self.pending: tuple[np.ndarray, chunks.ChunkTables] | None = None
        self.statuses: dict[str, int] = {}

    def __call__(self, u: np.ndarray) -> np.ndarray:
        points = np.ascontiguousarray(u[:, : self.d_model])
        if isinstance(self.evaluate, runner.BuildPool):
            built = self.evaluate.build(points, self.point)
            tables = chunks.compute_chunk(self.study, range(len(u)), self.threads, built)
        else:
            tables = self.evaluate(self.point, points)
        self.pending = (np.array(u), tables)
        return self.margins(tables.instances, u)

    def margins(self, rows: pd.DataFrame, u: np.ndarray) -> np.ndarray:
        """The margins of a batch's rows (NaN for instances without metrics)."""
        measured = results.has_metrics(rows["status"]).to_numpy()
        metrics = {lim.metric: np.where(measured, rows[lim.metric].to_numpy(float), np.nan) for lim in self.spec.limits}
        return self.spec.margin(metrics, np.asarray(u)[:, self.d_model :])

    def names(self) -> list[str]:
        """A name per coordinate of u: the layout's blocks (``track.Kp[3]`` for a block's
        fourth), then ``reliability.limit.K.threshold`` per random threshold."""
        out = []
        for name, size in self.study.layout(self.point).blocks:
            out += [name] if size == 1 else [f"{name}[{j}]" for j in range(size)]
        return out + [f"reliability.limit.{k}.threshold" for k in self.spec.random_limits]


class _PartStore(MutableMapping):
    """The estimator's store of batch margins, kept in the run folder's part files."""

    def __init__(self, out: Path, point: int, meta: dict, g: _LimitState):
        self.out, self.point, self.meta, self.g = out, point, meta, g
        self.meta_path = out / rundir.RELIABILITY_STATE / f"point-{point:03d}.meta.json"

    def _part(self, table: str, key: str) -> Path:
        return self.out / table / f"part-P{self.point:03d}-{key}.parquet"

    def __contains__(self, key: object) -> bool:
        if key == reliability.META_KEY:
            return self.meta_path.exists()
        path = self._part("instances.parquet", str(key))
        footer = results.part_footer(path) if path.exists() else None
        if footer is not None:  # a complete batch: made by this run's code, or refused
            rundir.check_part(path, footer.meta, self.meta["code_sha256"])
        return footer is not None

    def __getitem__(self, key: str):
        if key == reliability.META_KEY:
            if not self.meta_path.exists():
                raise KeyError(key)
            return json.loads(self.meta_path.read_text())
        if key not in self:
            raise KeyError(key)
        rows = pd.read_parquet(self._part("instances.parquet", key))
        u = self._part(rundir.U_TABLE, key)
        rundir.check_part(u, results.metadata(u), self.meta["code_sha256"])
        return {"g": rows["reliability.g"].to_numpy(float), "u": read_u(u)}

    def __setitem__(self, key: str, value) -> None:
        if key == reliability.META_KEY:
            self.meta_path.parent.mkdir(exist_ok=True)
            rundir.write_text(self.meta_path, json.dumps(reliability.json_ready(value)))
            return
        u, tables = self.g.pending
        rows = tables.instances.copy()
        level, step, batch = _parse_key(key)
        first = self.point * POINT_STRIDE + (level * LEVEL_STRIDE + step * STEP_STRIDE if batch is None
                                             else batch * STEP_STRIDE)  # fmt: skip
        ids = first + np.arange(len(rows))
        rows["instance"] = ids
        rows.insert(1, "reliability.point", self.point)
        rows.insert(2, "reliability.batch", key)
        rows.insert(3, "reliability.level", level if batch is None else 0)
        rows.insert(4, "reliability.step", step if batch is None else batch)
        rows.insert(5, "reliability.chain", np.arange(len(rows)))
        rows.insert(6, "reliability.g", np.asarray(value, float))
        _write_u(self._part(rundir.U_TABLE, key), ids, u, self.meta)
        if tables.supports is not None:
            sup = tables.supports.copy()
            sup["instance"] = ids[sup["instance"].to_numpy()]
            results.write_table_atomic(sup, self._part("supports.parquet", key), self.meta)
        kill_point(f"batch:{self.point}:{key}")
        units = {"units": results.units_json(rows)}
        results.write_table_atomic(rows, self._part("instances.parquet", key), self.meta | units)  # last: complete
        self.g.pending = None

    def __delitem__(self, key: str) -> None:  # pragma: no cover - the estimator never deletes
        raise NotImplementedError

    def __iter__(self) -> Iterator[str]:
        for p in sorted((self.out / "instances.parquet").glob(f"part-P{self.point:03d}-*.parquet")):
            yield p.stem.split("-", 2)[2]

    def __len__(self) -> int:
        return sum(1 for _ in self)


def _parse_key(key: str) -> tuple[int, int, int | None]:
    m = _KEY.fullmatch(key)
    if not m:
        raise RunError(f"unexpected batch key {key!r}")
    if m.group(3) is not None:
        return 0, 0, int(m.group(3))
    return int(m.group(1)), int(m.group(2)), None


def _write_u(path: Path, ids: np.ndarray, u: np.ndarray, meta: dict) -> None:
    flat = pa.array(np.ascontiguousarray(u, float).reshape(-1))
    table = pa.table({"instance": ids, "u": pa.FixedSizeListArray.from_arrays(flat, u.shape[1])})
    results.write_table_atomic(table, path, meta)


def read_u(path: Path) -> np.ndarray:
    """The u of a part file, one row per instance."""
    col = pq.read_table(path, columns=["u"]).column("u").combine_chunks()
    return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)


# ---- the estimates -----------------------------------------------------------------------------


def _summary(est: reliability.ReliabilityResult, g: _LimitState, spec: ReliabilitySpec, point: dict) -> dict:
    out = {"point": point} | est.to_dict()
    out["failed_instances"] = int(est.n_nan)
    lim = spec.limits[0]
    if len(spec.limits) == 1 and not spec.random_limits:
        for level in out.get("levels", []):
            level[f"threshold_{lim.metric}"] = lim.capacity(None) * (1.0 - level["threshold"])
    if spec.passes_per_year:
        out["per_year"] = per_year(est.pf, est.pf_ci95, spec.passes_per_year)
    chains = spec.samples_per_level * spec.p0 if spec.method == "subset" else len(est.failure_u)
    out["drivers"] = drivers(est.failure_u, g, max(1, round(chains)))
    return out


def per_year(pf: float, ci: tuple[float, float], passes: float) -> dict[str, Any]:
    """The probability of at least one exceedance in a year of ``passes`` independent passes,
    1 - (1 - pf)^n, and the return period 1 / (n pf) [years], each with the interval that
    ``ci`` (pf's) maps to (both are monotone in pf)."""

    def year(p: float) -> float:
        return float(-math.expm1(passes * math.log1p(-p))) if p < 1 else 1.0

    def period(p: float) -> float:
        return 1.0 / (passes * p) if p > 0 else math.inf

    return {"passes_per_year": passes, "p_exceed_year": year(pf), "p_exceed_year_ci95": [year(ci[0]), year(ci[1])],
            "return_period_years": period(pf), "return_period_years_ci95": [period(ci[1]), period(ci[0])]}  # fmt: skip


def drivers(u_fail: np.ndarray, g: _LimitState, n_eff: int) -> dict[str, list[dict[str, Any]]]:
    """What drives failure, from the failure samples' mean shift in u away from the prior's 0
    (:func:`vict_mc.numerics.reliability.failure_drivers`):

    * ``inputs``: each scalar input (and random threshold) ranked by |shift|, with its mean
      value given failure in its own unit beside its prior median (the value at u = 0);
    * ``blocks``: each per-sleeper field, selection and random profile, by the RMS shift of its
      coordinates beside ``noise_rms`` = 1/sqrt(n_eff), what a block that does not matter
      shows (its coordinates keep their N(0, 1) given failure). ``n_eff`` is taken as the
      number of independent chains (subset simulation) or failures (Monte Carlo); chain
      states are correlated, so an RMS shift within a few noise_rms is no evidence."""
    if len(u_fail) == 0:
        return {"inputs": [], "blocks": []}
    table = reliability.failure_drivers(u_fail, g.names())
    sizes = dict(g.study.layout(g.point).blocks)
    inputs, blocks = [], []
    group = table.index.str.replace(r"\[\d+\]$", "", regex=True)
    for name, part in table.groupby(group, sort=False):
        if sizes.get(name, 1) == 1:
            item = {"input": str(name), "shift_u": float(part["shift"].iloc[0])}
            dist = g.study.random.get(str(name))
            if dist is not None:
                j = list(g.study.random).index(str(name))
                item |= {"failure_mean": float(np.mean(dist.at_normal(u_fail[:, j]))),
                         "prior_median": float(dist.median)}  # fmt: skip
            inputs.append(item)
        else:
            rms = float(np.sqrt(np.mean(part["shift"] ** 2)))
            blocks.append({"block": str(name), "coordinates": len(part), "rms_shift_u": rms,
                           "noise_rms_u": 1.0 / math.sqrt(min(len(u_fail), n_eff))})  # fmt: skip
    return {"inputs": sorted(inputs, key=lambda r: -abs(r["shift_u"])),
            "blocks": sorted(blocks, key=lambda r: -r["rms_shift_u"])}  # fmt: skip


def _line(study: Study, point: dict, est: reliability.ReliabilityResult) -> str:
    where = f" at {point}" if point else ""
    lo, hi = est.pf_ci95
    return (f"{study.name}{where}: pf = {est.pf:.3g} [{lo:.3g}, {hi:.3g}], CoV {est.cov:.2f}, "
            f"beta = {est.beta:.2f}, {est.evaluations} instances")  # fmt: skip


def load(run_dir: Path) -> list[dict[str, Any]] | None:
    """The estimates of a finished reliability run, or None."""
    path = Path(run_dir) / RESULT
    return json.loads(path.read_text()) if path.exists() else None

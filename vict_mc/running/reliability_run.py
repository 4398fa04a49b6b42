"""The reliability analysis of a study (its ``[reliability]`` section, :mod:`vict_mc.design.limits`):
per grid point, the probability that a vehicle pass exceeds the limit, by the method the study
names (:mod:`vict_mc.numerics.methods`), and with ``passes_per_year`` the probability that a
site sees an exceedance in a year (:mod:`vict_mc.numerics.risk`); each batch of points one
kernel launch.

A point of the analysis is the grid point's standard-normal vector u (:meth:`Study.layout`)
with one more coordinate per random threshold (:meth:`ReliabilitySpec.layout`). A grid point
runs up to three *estimates*, each with its own batches: ``pass`` (the per-pass probability),
``year`` (the site-year probability, where it needs a run of its own: the conditional
quantile of the one pass input) and ``check`` (that run's monotonicity check). Every batch an
estimator asks for is built (:func:`vict_mc.running.chunks.build_batch_at`), run and written like a
chunk of a study, with its points and the tags the estimator's batch loop gives it:

* ``instances.parquet/part-PNNN-EST-KEY.parquet``: a row per instance, with
  ``reliability.point``, ``reliability.estimate``, ``reliability.batch``, ``reliability.level``,
  ``reliability.step``, ``reliability.chain`` and the margin ``reliability.g`` (<= 0: failure;
  NaN: a failed instance);
* ``u.parquet/part-PNNN-EST-KEY.parquet``: the instances' u (one list column, float64), the
  points the model ran at, so any instance reruns alone bit for bit (:meth:`Study.instance_from_u`);
* ``supports.parquet/part-PNNN-EST-KEY.parquet`` as in a study;
* ``reliability.json``: the estimates, written when every grid point is done.

A batch whose instances part exists is complete, so a run killed at any moment resumes: the
estimator replays the stored batches (their margins) and computes only the missing ones, to
the same estimate bit for bit. A run resumed with other stopping rules (``max_instances``, a
method's ``target_cov``) continues (:attr:`Study.resume_sha256`). Instance numbers are
``point * 10**10 + estimate * 10**9 + level * 10**7 + step * 10**5 + chain``, from the batch's
tags (estimate 0, 1, 2 for ``pass``, ``year``, ``check``).
"""

from __future__ import annotations

import contextlib
import json
import math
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
from ..engine.metrics import WARNING_REASONS
from ..errors import RunError
from ..faults import kill_point
from ..numerics import reliability, risk
from . import chunks, results, rundir, runner
from .timing import Timing

if TYPE_CHECKING:
    from . import distributed

POINT_STRIDE, ESTIMATE_STRIDE, LEVEL_STRIDE, STEP_STRIDE = 10**10, 10**9, 10**7, 10**5
ESTIMATES = ("pass", "year", "check")
"""The estimates of a grid point, in the order of their instance numbers (see the module docstring)."""
RESULT = rundir.RELIABILITY_RESULT
TIMING = rundir.RELIABILITY_TIMING
WARNED_SHARE = 0.1
"""A warning kind carried by more than this share of the failure samples is pointed out."""
FAILED_SHARE = 0.1
"""Failed instances met at the last level beyond this share of the failure samples are pointed out."""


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
        chunks.prepare(out, study, spec.estimator.batch(spec.options), restart)
        threads = runtime.init(threads) if isinstance(evaluate, runner.BuildPool) else threads or 1
        meta = chunks.metadata(study, threads)
        estimates, timings = [], []
        for p, point in enumerate(study.points()):
            g = _LimitState(study, spec, p, out, threads, meta, evaluate)
            try:
                est = {"point": point} | analyse(g, spec, study.seed + p)
            except ValueError as exc:  # an estimate that cannot go on (its finished batches are kept)
                raise RunError(f"{study.name}{f' at {point}' if point else ''}: {exc}{g.failed_status()}") from None
            estimates.append(est)
            timings.append({"point": point, "timing": g.timing.record()})
            if not quiet:
                print(_line(study, est), file=sys.stderr)
                print(g.timing.line(), file=sys.stderr)
        kill_point("end")
        rundir.write_text(out / RESULT, json.dumps(reliability.json_ready(estimates), indent=1))
        rundir.write_text(out / TIMING, json.dumps(reliability.json_ready(timings), indent=1))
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


def limit_state(study: Study, out: Path, point: int = 0, threads: int | None = None,
                evaluate: runner.BuildPool | None = None) -> _LimitState:  # fmt: skip
    """The margin g(u) of grid point ``point`` as a function of points u (an ``(m, d)`` array,
    :meth:`ReliabilitySpec.layout`): each call builds and runs a batch of instances here, one
    launch (built by ``evaluate``, an entered :class:`vict_mc.running.runner.BuildPool`; default:
    in this process), and returns their margins (NaN: a failed instance). Nothing is written to
    ``out`` (only an estimate's store writes batches); for checks such as a brute-force Monte
    Carlo of a site's year (``benchmarks/site_year_vict.py``)."""
    threads = runtime.init(threads)
    return _LimitState(study, study.reliability, point, Path(out), threads, chunks.metadata(study, threads),
                       evaluate or runner.BuildPool(study, 0))  # fmt: skip


def analyse(g: _LimitState, spec: ReliabilitySpec, seed: int) -> dict[str, Any]:
    """The estimates of one grid point (the per-pass one, and the site-year and network ones
    where the study asks for them), as ``reliability.json`` holds them."""
    per_pass = spec.estimator.estimate(g, g.d, spec.options, budget=spec.max_instances, seed=seed,
                                       store=g.store("pass"), nan="safe")  # fmt: skip
    out = {"of": "a vehicle pass over a site drawn from the population"} | summary(per_pass, g, "pass")
    if spec.passes_per_year is not None:
        out["site_year"] = site_year(per_pass, g, spec, seed)
        if spec.sites is not None:
            year = out["site_year"]
            out["network"] = risk.network(year["p_exceed"], tuple(year["p_exceed_ci95"]), spec.sites)
    return out


def site_year(per_pass: reliability.ReliabilityResult, g: _LimitState, spec: ReliabilitySpec,
              seed: int) -> dict[str, Any]:  # fmt: skip
    """The probability that a site drawn from the population sees at least one exceedance in a
    year of ``passes_per_year`` vehicle passes (:mod:`vict_mc.numerics.risk`): exactly pf
    without pass inputs, exactly ``1 - (1 - pf)^n`` without site inputs, else by the
    conditional quantile of the one pass input (its own run and a monotonicity check)."""
    n = spec.passes_per_year
    site, passes = g.layout.coordinates("site"), g.layout.coordinates("pass")
    names = g.layout.names()
    out: dict[str, Any] = {"of": f"a site drawn from the population, over a year of {n:g} vehicle passes",
                           "passes_per_year": n, "pass_inputs": [names[k] for k in passes]}  # fmt: skip
    if not passes.size or not site.size:
        how = ("site inputs only: the per-pass probability itself" if not passes.size
               else "pass inputs only: 1 - (1 - pf)^n")  # fmt: skip
        p, ci = risk.site_only(per_pass.pf, per_pass.pf_ci95) if not passes.size else risk.pass_only(
            per_pass.pf, per_pass.pf_ci95, n)  # fmt: skip
        return out | {"method": how} | _probability(p, ci, per_pass.converged)
    k = int(passes[0])
    transform = risk.YearMaximum(k, n, risk.direction(per_pass, k))
    year = spec.estimator.estimate(g, g.d, spec.options, budget=spec.max_instances, seed=seed,
                                   store=g.store("year"), nan="safe", transform=transform, stream=(1,))  # fmt: skip
    check = risk.monotone_check(g, year, transform, store=g.store("check"))
    out |= {"method": f"conditional quantile of {names[k]}, the year's "
            f"{'largest' if transform.direction > 0 else 'smallest'} value of it",
            "direction": transform.direction, "monotone_check": check}  # fmt: skip
    return out | _probability(year.pf, year.pf_ci95, year.converged) | {"estimate": summary(year, g, "year", transform)}


def _probability(p: float, ci: tuple[float, float], converged: bool) -> dict[str, Any]:
    def period(q: float) -> float:
        return 1.0 / q if q > 0 else math.inf

    return {"p_exceed": p, "p_exceed_ci95": list(ci), "return_period_years": period(p),
            "return_period_years_ci95": [period(ci[1]), period(ci[0])], "converged": converged}  # fmt: skip


class _LimitState:
    """g(u) of one grid point: each call builds, runs and measures a batch of instances; the
    batch is written when an estimate's store files its record (:class:`_PartStore`)."""

    def __init__(self, study: Study, spec: ReliabilitySpec, point: int, out: Path, threads: int, meta: dict,
                 evaluate=None):  # fmt: skip
        self.study, self.spec, self.point, self.threads, self.evaluate = study, spec, point, threads, evaluate
        self.out, self.meta = out, meta
        self.d_model = study.layout(point).d
        self.layout = spec.layout(study.layout(point))
        self.d = self.layout.d
        self.pending: tuple[np.ndarray, chunks.ChunkTables] | None = None
        self.statuses: dict[tuple[str, str], np.ndarray] = {}
        """Each batch's instance statuses by (estimate, key), as evaluated or replayed."""
        self.timing = Timing(threads=_cores(evaluate, threads))
        """The seconds of this point's batches evaluated and written by this session."""

    def store(self, estimate: str) -> _PartStore:
        """The store of one estimate's batches (:data:`ESTIMATES`)."""
        return _PartStore(self.out, self.point, self.meta, self, estimate)

    def __call__(self, u: np.ndarray) -> np.ndarray:
        points = np.ascontiguousarray(u[:, : self.d_model])
        if isinstance(self.evaluate, runner.BuildPool):
            with self.timing.timed("build_s"):
                built = self.evaluate.build(points, self.point)
            tables = chunks.compute_chunk(self.study, range(len(u)), self.threads, built)
        else:
            tables = self.evaluate(self.point, points)
        for part, seconds in tables.seconds.items():
            self.timing.add(part, seconds)
        self.pending = (np.array(u), tables)
        return self.margins(tables.instances, u)

    def margins(self, rows: pd.DataFrame, u: np.ndarray) -> np.ndarray:
        """The margins of a batch's rows (NaN for instances without metrics)."""
        measured = results.has_metrics(rows["status"]).to_numpy()
        metrics = {lim.metric: np.where(measured, rows[lim.metric].to_numpy(float), np.nan) for lim in self.spec.limits}
        return self.spec.margin(metrics, np.asarray(u)[:, self.d_model :])

    def failed_status(self) -> str:
        """``"; the most common status of its instances: ..."`` of the batches run (not ``ok``), or ""."""
        found = [str(v) for values in self.statuses.values() for v in values if str(v) != "ok"]
        if not found:
            return ""
        common = pd.Series([v.split(" (")[0] for v in found]).value_counts()
        return f"; the most common status of its instances: {common.index[0]!r} ({common.iloc[0]} of them)"

    def failure_statuses(self, result: reliability.ReliabilityResult, estimate: str) -> list[str]:
        """The instance status of each failure sample of ``result`` (an estimate of ``estimate``)."""
        return failure_statuses(result, {key: v for (e, key), v in self.statuses.items() if e == estimate})


def _cores(evaluate, threads: int) -> int:
    """The cores a batch's evaluation may keep busy: the kernel's threads and the build
    processes beside it, or every Dask worker's threads."""
    if isinstance(evaluate, runner.BuildPool):
        return threads + evaluate.workers
    cluster = getattr(evaluate, "cluster", None)
    return threads * max(1, len(cluster.workers())) if cluster is not None else threads


def failure_statuses(result: reliability.ReliabilityResult, statuses: dict[str, np.ndarray]) -> list[str]:
    """The status of each failure sample of ``result``, from each batch's statuses by key (row
    order): the sample's point is ``result.points``' row ``failure_index``, which names its batch
    and row there."""
    p = result.points
    return [str(statuses[p.batch[i]][p.row[i]]) for i in result.failure_index]


class _PartStore(MutableMapping):
    """One estimate's store of batch records, kept in the run folder's part files."""

    def __init__(self, out: Path, point: int, meta: dict, g: _LimitState, estimate: str):
        self.out, self.point, self.meta, self.g, self.estimate = out, point, meta, g, estimate
        self.number = ESTIMATES.index(estimate)
        self.meta_path = out / rundir.RELIABILITY_STATE / f"point-{point:03d}-{estimate}.meta.json"

    def _part(self, table: str, key: str) -> Path:
        return self.out / table / f"part-P{self.point:03d}-{self.estimate}-{key}.parquet"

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
        rows = pd.read_parquet(self._part("instances.parquet", key), columns=["status", "reliability.g"])
        u = self._part(rundir.U_TABLE, key)
        rundir.check_part(u, results.metadata(u), self.meta["code_sha256"])
        self.g.statuses[(self.estimate, key)] = rows["status"].to_numpy()
        return {"g": rows["reliability.g"].to_numpy(float), "u": read_u(u)}

    def __setitem__(self, key: str, record) -> None:
        if key == reliability.META_KEY:
            self.meta_path.parent.mkdir(exist_ok=True)
            rundir.write_text(self.meta_path, json.dumps(reliability.json_ready(record)))
            return
        with self.g.timing.timed("write_s"):
            self._write(key, record)

    def _write(self, key: str, record) -> None:
        u, tables = self.g.pending
        rows = tables.instances.copy()
        level, step = int(record["level"]), int(record["step"])
        chain = np.asarray(record["chain"], np.int64)
        first = self.point * POINT_STRIDE + self.number * ESTIMATE_STRIDE + level * LEVEL_STRIDE + step * STEP_STRIDE
        ids = first + chain
        rows["instance"] = ids
        tags = {"reliability.point": self.point, "reliability.estimate": self.estimate, "reliability.batch": key,
                "reliability.level": level, "reliability.step": step, "reliability.chain": chain,
                "reliability.g": np.asarray(record["g"], float)}  # fmt: skip
        for j, (name, values) in enumerate(tags.items()):
            rows.insert(1 + j, name, values)
        _write_u(self._part(rundir.U_TABLE, key), ids, u, self.meta)
        if tables.supports is not None:
            sup = tables.supports.copy()
            sup["instance"] = ids[sup["instance"].to_numpy()]
            results.write_table_atomic(sup, self._part("supports.parquet", key), self.meta)
        kill_point(f"batch:{self.point}:{self.estimate}:{key}")
        units = {"units": results.units_json(rows)}
        results.write_table_atomic(rows, self._part("instances.parquet", key), self.meta | units)  # last: complete
        self.g.statuses[(self.estimate, key)] = rows["status"].to_numpy()
        self.g.pending = None

    def __delitem__(self, key: str) -> None:
        """Remove a batch (the instances part first: the batch is then incomplete)."""
        if key not in self:
            raise KeyError(key)
        for table in ("instances.parquet", rundir.U_TABLE, "supports.parquet"):
            self._part(table, key).unlink(missing_ok=True)

    def __iter__(self) -> Iterator[str]:
        prefix = f"part-P{self.point:03d}-{self.estimate}-"
        for p in sorted((self.out / "instances.parquet").glob(f"{prefix}*.parquet")):
            yield p.stem.removeprefix(prefix)

    def __len__(self) -> int:
        return sum(1 for _ in self)


def _write_u(path: Path, ids: np.ndarray, u: np.ndarray, meta: dict) -> None:
    flat = pa.array(np.ascontiguousarray(u, float).reshape(-1))
    table = pa.table({"instance": ids, "u": pa.FixedSizeListArray.from_arrays(flat, u.shape[1])})
    results.write_table_atomic(table, path, meta)


def read_u(path: Path) -> np.ndarray:
    """The u of a part file, one row per instance."""
    col = pq.read_table(path, columns=["u"]).column("u").combine_chunks()
    return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)


# ---- the estimates -----------------------------------------------------------------------------


def summary(est: reliability.ReliabilityResult, g: _LimitState, estimate: str,
            transform: risk.YearMaximum | None = None) -> dict[str, Any]:  # fmt: skip
    """One estimate as ``reliability.json`` holds it: the estimator's summary, whether it
    converged, its failed instances, the warnings at its failure samples, the levels'
    thresholds in the metric's unit, its exceedance curve and what drives failure."""
    spec = g.spec
    out = est.to_dict() | {"failed_instances": failed_instances(est)}
    statuses = g.failure_statuses(est, estimate)
    out["failure_samples"] = {"n": len(statuses), "distinct": int(np.unique(est.failure_index).size)}
    out["failure_warnings"] = failure_warnings(statuses)
    lim = spec.limits[0]
    single = len(spec.limits) == 1 and not spec.random_limits
    if single:
        for level in out.get("levels", []):
            level[f"threshold_{lim.metric}"] = lim.capacity(None) * (1.0 - level["threshold"])
    curve = reliability.exceedance_curve(est)
    out["exceedance"] = {"g": curve["x"].tolist(), "p": curve["p"].tolist(), "lo": curve["lo"].tolist(),
                         "hi": curve["hi"].tolist()}  # fmt: skip
    if single:
        out["exceedance"] |= {"metric": lim.metric, "value": (lim.capacity(None) * (1.0 - curve["x"])).tolist()}
    out["drivers"] = drivers(est.failure_u, g, spec.estimator.failure_clusters(est), transform)
    return out


def failed_instances(est: reliability.ReliabilityResult) -> dict[str, Any]:
    """The failed instances of an estimate as an event of their own: their probability from the
    random sample of level 0 (:func:`vict_mc.numerics.reliability.failed_probability`), how many
    the chains met and the last level met, and two flags: ``near_failure`` (the last level met
    more than :data:`FAILED_SHARE` of its failure samples in failed instances: the failure
    domain borders a region where the model fails) and ``away_from_failure`` (level 0 met some,
    the chains none: they lie where the limit is not approached, and the estimate leaves them
    out). The estimate's pf counts them as safe (left out)."""
    out = reliability.failed_probability(est)
    last = est.level_info[-1]
    out["at_last_level"] = last.failed
    out["near_failure"] = last.failed > FAILED_SHARE * len(est.failure_u)
    out["away_from_failure"] = len(est.level_info) > 1 and out["k"] > 0 and out["met_by_chains"] == 0
    return out


def failure_warnings(statuses: list[str]) -> dict[str, float]:
    """Each warning kind (:data:`vict_mc.engine.metrics.WARNING_REASONS`) to the share of the
    failure samples whose instance carries it (status ``warning: <reason>; ...``)."""
    counts = dict.fromkeys(WARNING_REASONS, 0)
    for status in statuses:
        if not status.startswith("warning: "):
            continue
        reasons = status.removeprefix("warning: ").split("; ")
        for kind in WARNING_REASONS:
            counts[kind] += any(r.startswith(kind) for r in reasons)
    n = len(statuses)
    return {kind: (c / n if n else 0.0) for kind, c in counts.items()}


def drivers(u_fail: np.ndarray, g: _LimitState, clusters: np.ndarray,
            transform: risk.YearMaximum | None = None) -> dict[str, list[dict[str, Any]]]:  # fmt: skip
    """What drives failure, from the failure samples' mean shift in u away from the prior's 0
    (:func:`vict_mc.numerics.reliability.failure_drivers`), beside the noise band of a
    coordinate that does not matter (from the samples' clusters, ``clusters``):

    * ``inputs``: each scalar input (and random threshold) ranked by |shift|, with ``noise_u``
      (the band's half-width: a shift within it is no evidence), its mean value given failure
      in its own unit and its prior median (the value at u = 0; with ``transform``, the pass
      input at the year's extreme pass);
    * ``blocks``: each per-sleeper field, selection and random profile, by the RMS shift of its
      coordinates beside ``noise_rms_u`` (what a block that does not matter shows),
      ``outside_band`` (the share of its coordinates outside their band: about 5 % for such a
      block) and ``n_eff`` (the failure samples' effective number, 1 / mean se²)."""
    if len(u_fail) == 0:
        return {"inputs": [], "blocks": []}
    table = reliability.failure_drivers(u_fail, g.layout.names(), clusters)
    sizes = dict(g.layout.blocks)
    columns = {name: j for j, name in enumerate(g.layout.names())}
    inputs, blocks = [], []
    group = table.index.str.replace(r"\[\d+\]$", "", regex=True)
    for name, part in table.groupby(group, sort=False):
        if sizes.get(name, 1) == 1:
            item = {"input": str(name), "scope": g.layout.scope(str(name)), "shift_u": float(part["shift"].iloc[0]),
                    "noise_u": float(part["noise"].iloc[0])}  # fmt: skip
            item |= _values(str(name), u_fail[:, columns[str(name)]], g, columns[str(name)], transform)
            inputs.append(item)
        else:
            se2 = part["se"] ** 2
            blocks.append({"block": str(name), "scope": g.layout.scope(str(name)), "coordinates": len(part),
                           "rms_shift_u": float(np.sqrt(np.mean(part["shift"] ** 2))),
                           "noise_rms_u": float(np.sqrt(se2.mean())),
                           "outside_band": float((part["shift"].abs() > part["noise"]).mean()),
                           "n_eff": float(1.0 / se2.mean())})  # fmt: skip
    return {"inputs": sorted(inputs, key=lambda r: -abs(r["shift_u"])),
            "blocks": sorted(blocks, key=lambda r: -r["rms_shift_u"])}  # fmt: skip


def _values(name: str, z: np.ndarray, g: _LimitState, column: int, transform: risk.YearMaximum | None) -> dict:
    """An input's mean value given failure and its prior median, in its own unit."""
    dist = g.study.random.get(name)
    if dist is None and name.startswith("reliability.limit."):
        dist = g.spec.limits[int(name.split(".")[2])].threshold
    if dist is None:
        return {}
    if transform is not None and column == transform.coordinate:  # the year's extreme pass
        return {"failure_mean": float(np.mean(dist.at_normal(transform.quantile(z)))),
                "prior_median": float(dist.at_normal(transform.quantile(np.zeros(1)))[0])}  # fmt: skip
    return {"failure_mean": float(np.mean(dist.at_normal(z))), "prior_median": float(dist.median)}


def _line(study: Study, est: dict) -> str:
    """The progress line of a grid point: each probability with what it is of."""
    spec = study.reliability
    where = f" at {est['point']}" if est["point"] else ""
    lo, hi = est["pf_ci95"]
    text = (f"{study.name}{where}: P({spec.failure_text()} in a pass) = {est['pf']:.3g} [{lo:.3g}, {hi:.3g}], "
            f"CoV {_num(est['cov'])}, {est['evaluations']} instances{_caveats(est)}")  # fmt: skip
    year = est.get("site_year")
    if year is not None:
        lo, hi = year["p_exceed_ci95"]
        text += (f"; P(a site sees one in a year of {year['passes_per_year']:g} passes) = {year['p_exceed']:.3g} "
                 f"[{lo:.3g}, {hi:.3g}]{_caveats(year.get('estimate', {}))}")  # fmt: skip
    return text


def _caveats(est: dict) -> str:
    out = []
    if est and not est.get("converged", True):
        out.append("NOT CONVERGED: the budget ran out first")
    warned = {k: v for k, v in est.get("failure_warnings", {}).items() if v > WARNED_SHARE}
    out += [f"{v:.0%} of failure samples warned '{k}'" for k, v in warned.items()]
    failed = est.get("failed_instances", {})
    if failed.get("k"):
        out.append(f"P(failed instance) = {failed['p']:.2g}")
    return "".join(f" ({c})" for c in out)


def _num(x: float | None) -> str:
    return "inf" if x is None else f"{x:.2f}"


def instances(e: dict) -> int:
    """The instances a grid point's estimates ran (an entry of ``reliability.json``): per pass,
    per site-year and its check."""
    year = e.get("site_year", {})
    return e["evaluations"] + year.get("estimate", {}).get("evaluations", 0) + year.get("monotone_check", {}).get(
        "points", 0)  # fmt: skip


def load(run_dir: Path) -> list[dict[str, Any]] | None:
    """The estimates of a finished reliability run, or None."""
    path = Path(run_dir) / RESULT
    return json.loads(path.read_text()) if path.exists() else None

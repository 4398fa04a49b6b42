"""The Python interface: the CLI's steps as functions, for notebooks and scripts.

    import vict_mc as vm
    study = vm.load_study("studies/quickstart.toml")
    study = study.with_values({"vehicle.speed_kmh": 120.0, "study.instances": 4})
    sim = vm.simulate(study, instance=0)   # one instance in memory: metrics, histories, supports
    table = vm.run(study, out="runs/q")    # what `vict-mc run` does; the instances as a DataFrame
    run = vm.open_run("runs/q")            # a finished run's tables, study and reliability
    vm.report(run, out="reports/q")        # what `vict-mc report` does

Errors are the CLI's: :class:`~vict_mc.design.study.StudyError` and
:class:`~vict_mc.model.params.ParameterError` for bad input, :class:`~vict_mc.errors.RunError` for a
run that cannot go on, each with its one-line message.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from .design.study import Study, load_run_study
from .engine.batch import run_models
from .engine.metric_table import metric_spec
from .errors import RunError
from .model.assembly import Model
from .model.params import Histories
from .reporting.report import make_report
from .running import chunks, reliability_run, results, rundir, runner, tables

if TYPE_CHECKING:
    from .running.model_function import ModelFunction


@dataclass(frozen=True)
class Simulation:
    """One instance simulated in memory, as :func:`simulate` returns it.

    Attributes
    ----------
    instance : int
        The instance's index in the study's design.
    status : str
        As in ``instances.parquet``: ``"ok"``, ``"warning: ..."``, ``"invalid: ..."``, ...
    row : dict
        The instance's row of ``instances.parquet``: its inputs and its metrics.
    histories : pandas.DataFrame
        Its time histories (full rate unless asked otherwise); empty if it did not run.
    supports : pandas.DataFrame
        One row per sleeper: its position, inputs and peaks (its rows of ``supports.parquet``).
    model : vict_mc.model.assembly.Model or None
        The assembled model that ran (None if the instance could not be built).
    """

    instance: int
    status: str
    row: dict[str, Any] = field(repr=False)
    histories: pd.DataFrame = field(repr=False)
    supports: pd.DataFrame = field(repr=False)
    model: Model | None = field(default=None, repr=False, compare=False)

    @property
    def metrics(self) -> dict[str, Any]:
        """The metric columns of :attr:`row` (units in the names: kN, g, mm, ms)."""
        return {k: v for k, v in self.row.items() if metric_spec(k) is not None}

    def plot(self):
        """Every wheel's wheel/rail force against time, P1 and P2 of the instance marked and the
        impact wheel's force low-passed for P2 (dashed) beside it.

        Returns
        -------
        matplotlib.figure.Figure
            Drawn in the report's style (``vict_mc.reporting.style.save`` writes it).
        """
        from .reporting import plots

        if self.histories.empty or self.model is None:
            from .errors import RunError

            raise RunError(f"instance {self.instance} has no histories to plot (status {self.status})")
        impacts: dict[int, list[float]] = {}
        for p in self.model.passages:
            impacts.setdefault(p.wheel, []).append(p.travel_m / self.model.v)
        mo = self.model.case.metrics
        return plots.wheel_forces(self.histories, self.row, impacts, (mo.p2_cutoff_hz, mo.p2_filter_order))


def simulate(study: Study, instance: int = 0, *, full_rate: bool = True) -> Simulation:
    """Simulate one instance of a study alone, in memory, with its histories.

    The instance is the one ``vict-mc run`` would make (same inputs, fields and profiles), so
    its metrics equal its row of the run's ``instances.parquet`` bit for bit.

    Parameters
    ----------
    study : Study
        A validated study (:func:`vict_mc.load_study`, :meth:`Study.from_dict`).
    instance : int, optional
        Which instance of the study's design (0 to the number of instances - 1).
    full_rate : bool, optional
        Histories at every time step (the default: a decimated history under-reads a
        sub-millisecond P1); else at the study's ``solver.output_every``. The metrics do not
        depend on it.

    Returns
    -------
    Simulation
        The instance's status, row, metrics, histories and supports.
    """
    built = chunks.build(study, instance)
    if built.model is None:
        row = tables.instance_row(instance, built.instance.inputs, built.status, None, None)
        return Simulation(instance, row["status"], row, pd.DataFrame(), pd.DataFrame())
    case = built.model.case
    every = 1 if full_rate else case.solver.output_every
    case = dataclasses.replace(case, histories=Histories(True, case.histories.probes_m),
                               solver=dataclasses.replace(case.solver, output_every=every))  # fmt: skip
    model = dataclasses.replace(built.model, case=case)  # the assembly does not depend on them
    raw = run_models([model])[0]
    row = tables.instance_row(instance, built.instance.inputs, built.status, built.model, raw)
    supports = pd.DataFrame(tables.support_columns(instance, model.supports, raw))
    return Simulation(instance, row["status"], row, tables.history_frame(instance, raw), supports, model)


def run(study: Study, out: str | Path | None = None, **options: Any) -> pd.DataFrame:
    """Run a study into a run folder, as ``vict-mc run`` does.

    The run is resumable: running the same study into the same folder again does only the
    chunks that are missing. A study with a ``[reliability]`` section runs its analysis
    (subset simulation or adaptive Monte Carlo) instead of the design's instances.

    Parameters
    ----------
    study : Study
        A validated study.
    out : str or pathlib.Path, optional
        The run folder; default ``runs/<study name>``.
    **options
        The CLI's options of ``vict-mc run``: ``chunk_size`` (not for a reliability study,
        whose batches are one launch each), ``threads``, ``quiet`` (default True here),
        ``restart``, ``dask``, ``build_workers``.

    Returns
    -------
    pandas.DataFrame
        ``instances.parquet``: one row per instance (for a reliability study, the instances
        it evaluated).
    """
    out = Path(out) if out is not None else Path("runs") / study.name
    options.setdefault("quiet", True)
    if (same := study.identical_instances_warning()) is not None:
        warnings.warn(same, UserWarning, stacklevel=2)
    if study.reliability is not None:
        if options.pop("chunk_size", None):
            raise RunError(
                "chunk_size (--chunk-size) does not apply to a [reliability] study (each batch is one launch)"
            )
        reliability_run.run(study, out, **options)
        return results.read_dataset(out / "instances.parquet")
    return runner.run(study, out, **options)


def describe(study: Study, chunk_size: int | None = None) -> list[str]:
    """What a study would run, as ``vict-mc validate`` prints it: its instances and design, its
    random inputs, its chunks and their memory, its first instance's size, and the estimated
    time (or, for a reliability study, its analysis: :func:`describe_reliability`).

    It builds every grid point once (:func:`vict_mc.running.chunks.check`) and times a short
    batch of the first instance here (:func:`vict_mc.running.runner.estimate`).

    Parameters
    ----------
    study : Study
        A validated study.
    chunk_size : int, optional
        Instances per kernel launch; default the study's ``chunk_size``, else the runner's.

    Returns
    -------
    list of str
        One line of the description each.
    """
    first = chunks.check(study)
    est = runner.estimate(study, first)
    chunk = chunk_size or study.chunk_size or runner.DEFAULT_CHUNK
    n = study.n_instances
    lines = [
        f"instances {n} ({len(study.points())} grid points x {study.per_point}), design {study.design}",
        *_random_input_lines(study),
        f"chunks {-(-n // chunk)} of <= {chunk}, ~{est['memory_per_instance_MB'] * chunk:.0f} MB each",
        f"first instance: {first.ndof} DOF ({first.N} sleepers, {first.K} modes), dt {first.dt:.3e} s, "
        f"{first.n_steps} steps",
    ]
    if (note := study.no_defect_note()) is not None:
        lines.append(note)
    if study.reliability is not None:
        return [*lines, *describe_reliability(study)]
    workers = est["build_workers"]
    return [*lines, f"about {est['instance_steps']:,} instance-steps, estimated {est['estimated_s']:.0f} s on this "
            f"machine (kernel {est['kernel_s']:.0f} s; building {est['build_s']:.0f} s of core time in {workers} "
            f"process{'es' if workers > 1 else ''} beside it)"]  # fmt: skip


def _random_input_lines(study: Study) -> list[str]:
    """Every random input with its coordinates of u, its scope and its distribution."""
    from .design.random_inputs import random_inputs

    rows = random_inputs(study)
    if not rows:
        return ["random inputs: none"]
    width = max(len(r["input"]) for r in rows)
    return [f"random inputs ({len(rows)}; u of {study.layout(0).d} coordinates):"] + [
        f"  {r['input']:<{width}}  {r['u']:<14} {r['scope']:<5} {r['distribution']}" for r in rows
    ]


def describe_reliability(study: Study) -> list[str]:
    """A study's reliability analysis, one fact a line: its method and settings, its limit
    states and their scopes, its site and pass inputs, its u-space and its budget
    (:func:`vict_mc.design.limits.facts`)."""
    from .design import limits

    return limits.facts(study.reliability, study.layout(0), study.defect_coverage())


def model_function(
    study: Study,
    outputs: Sequence[str] = ("p2_kN",),
    *,
    space: str = "x",
    point: int = 0,
    realisation: int | None = None,
    threads: int | None = None,
    batch: int = 64,
) -> ModelFunction:
    """The study as a vectorised function of its scalar random inputs, for outside UQ tools.

    ``f = vm.model_function(study, ["p1_kN", "p2_kN"])`` maps an array ``X`` of shape ``(n, d)``
    (one column per input of ``f.inputs``, the study's ``[random]`` inputs in order) to an array
    of shape ``(n, len(outputs))``, running the rows through the engine in batches. A row equals,
    bit for bit, what :func:`run` gives for an instance with the same inputs; per-sleeper fields
    and random profiles are held at instance ``realisation``'s (see
    :class:`~vict_mc.running.model_function.ModelFunction`).

    Parameters
    ----------
    study : Study
        A validated study with a ``[random]`` section.
    outputs : sequence of str, optional
        Columns of ``instances.parquet`` (``p1_kN``, ``p2_kN``, ``wheelset_accel_max_g``, ...).
    space : {"x", "u"}, optional
        Inputs in their units (the default) or as standard normals.
    point : int, optional
        Which grid point of the sweep.
    realisation : int, optional
        The instance whose fields and profiles every row takes (default: the point's first).
    threads : int, optional
        Taichi threads.
    batch : int, optional
        At most this many instances per kernel launch.

    Returns
    -------
    ModelFunction
        Callable; ``.inputs`` names its columns, ``.last_status`` the rows' statuses.
    """
    from .running.model_function import ModelFunction

    return ModelFunction(study, outputs, space, point, realisation, threads, batch)


@dataclass(frozen=True)
class Run:
    """A finished run folder's contents, each read when first asked for (:func:`open_run`).

    Attributes
    ----------
    path : pathlib.Path
        The run folder.
    """

    path: Path

    @functools.cached_property
    def study(self) -> Study:
        """The study as the run folder recorded it."""
        return load_run_study(self.path)

    @functools.cached_property
    def instances(self) -> pd.DataFrame:
        """``instances.parquet``: one row per instance."""
        return results.read_dataset(self.path / "instances.parquet")

    @functools.cached_property
    def supports(self) -> pd.DataFrame:
        """``supports.parquet``: one row per sleeper of each instance."""
        return results.read_dataset(self.path / "supports.parquet")

    @functools.cached_property
    def passages(self) -> pd.DataFrame:
        """``passages.parquet``: P1 and P2 of each counted meeting of a wheel with the first
        discrete defect (a wheel flat's turns, each wheelset over a joint); empty without one."""
        where = self.path / "passages.parquet"
        return results.read_dataset(where) if where.exists() else pd.DataFrame()

    @functools.cached_property
    def histories(self) -> pd.DataFrame:
        """``histories.parquet`` (empty if the study kept none)."""
        where = self.path / "histories.parquet"
        return results.read_dataset(where) if where.exists() else pd.DataFrame()

    @functools.cached_property
    def reliability(self) -> list[dict] | None:
        """The estimates of ``reliability.json`` (one a grid point), or None for a plain run."""
        return reliability_run.load(self.path)

    def plot(self, metric: str = "p2_kN"):
        """A metric's distribution over the run's instances (histogram, kernel density) and its
        exceedance probability with a 95 % interval, from the instances whose status is ok.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .reporting import plots

        return plots.distribution(self.instances, metric)

    def plot_along_rail(self, columns: Sequence[str] = ("rail_seat_force_max_kN",),
                        quantiles: Sequence[float] = (0.5, 0.99)):  # fmt: skip
        """Per-sleeper statistics against position on the rail (``supports.parquet``): for each
        column, its median and upper quantile over the instances at each sleeper, and their range.

        Parameters
        ----------
        columns : sequence of str, optional
            Per-sleeper peaks: ``rail_seat_force_max_kN``, ``ballast_force_max_kN``,
            ``sleeper_displacement_max_mm``, ... (a panel each).
        quantiles : sequence of float, optional
            The quantiles drawn at each sleeper.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .reporting import plots

        return plots.along_rail(self.supports, columns, quantiles)


def open_run(path: str | Path) -> Run:
    """Open a finished run folder.

    Parameters
    ----------
    path : str or pathlib.Path
        The folder a run wrote (``vict-mc run --out``, :func:`run`).

    Returns
    -------
    Run
        Its tables, study and reliability results, each read when first asked for.

    Raises
    ------
    vict_mc.RunError
        If the folder holds no finished run, or holds a symbolic link
        (:func:`vict_mc.running.rundir.check_contained`).
    """
    path = Path(path)
    if not (path / "run.json").exists():
        raise RunError(f"{path}: not a finished run folder (no run.json); run the study into it first")
    rundir.check_contained(path)
    return Run(path)


def report(run: Run | str | Path, out: str | Path | None = None) -> Path:
    """Write the statistical report of a run, as ``vict-mc report`` does.

    Parameters
    ----------
    run : Run or str or pathlib.Path
        The run (:func:`open_run`) or its folder.
    out : str or pathlib.Path, optional
        The report folder; default ``RUN/report``.

    Returns
    -------
    pathlib.Path
        The path of ``report.html`` (``report.md``, the figures and the tables lie beside it).
    """
    path = run.path if isinstance(run, Run) else Path(run)
    return make_report(path, Path(out) if out is not None else None)

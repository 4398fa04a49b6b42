"""``vict-mc rerun DIR --instance N``: one instance of a finished run again, alone.

The instance is rebuilt from the run's own copy of the study (its seed and index give the same
inputs and the same per-sleeper fields), checked against ``supports.parquet``, run with
histories if asked (``--histories``; ``--output-every 1`` at every time step), and its metrics
compared with ``instances.parquet`` (they do not depend on the histories' rate: the kernel
takes its maxima at every step).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from ..design.study import load_run_study
from ..engine import metrics
from ..engine.batch import run_models
from ..errors import RunError
from ..model.assembly import assemble
from ..model.params import Histories
from . import provenance, results, rundir
from .tables import history_frame


def main(run_dir: Path, instance: int, histories: bool, output_every: int | None = None) -> int:
    """Re-run ``instance`` of the run in ``run_dir``; with ``histories``, write them to
    ``RUN/rerun/instance-NNNNNN/histories.parquet``, every ``output_every``-th step (default the
    study's ``solver.output_every``). Returns 0 if the metrics are the stored ones, else 1."""
    rundir.check_contained(run_dir)  # it reads the tables and writes under RUN/rerun
    study = load_run_study(run_dir)
    _note_other_code(run_dir)
    if not 0 <= instance < study.n_instances:
        raise RunError(f"{run_dir}: instance {instance} not in 0..{study.n_instances - 1}")
    case = study.instance(instance).case
    if histories:
        case = dataclasses.replace(case, histories=Histories(True, case.histories.probes_m))
    if output_every is not None:
        case = dataclasses.replace(case, solver=dataclasses.replace(case.solver, output_every=output_every))
    model = assemble(case)
    _check_supports(run_dir, instance, model)
    raw = run_models([model])[0]
    fresh = metrics.instance_metrics(raw)
    table = results.read_dataset(run_dir / "instances.parquet")
    stored = table[table["instance"] == instance]
    same = True
    print(f"instance {instance}: metric, stored, re-run")
    for key in fresh:  # every metric column, a train's wheels' too
        old = float(stored[key].iloc[0]) if len(stored) and key in stored else math.nan
        new = float(fresh[key])
        ok = (math.isnan(old) and math.isnan(new)) or old == new
        same &= ok
        print(f"  {key:24s} {old:14.6g} {new:14.6g}{'' if ok else '   DIFFERENT'}")
    if histories:
        out = run_dir / "rerun" / f"instance-{instance:06d}"
        results.write_table_atomic(history_frame(instance, raw), out / "histories.parquet", {})
        print(f"histories -> {out / 'histories.parquet'}")
    print("identical to the stored metrics" if same else "DIFFERENT from the stored metrics")
    return 0 if same else 1


def _check_supports(run_dir: Path, instance: int, model) -> None:
    path = run_dir / "supports.parquet"
    if not path.exists():
        return
    df = pd.concat(pd.read_parquet(p, filters=[("instance", "==", instance)]) for p in sorted(path.glob("part-*")))
    if len(df) and not np.array_equal(df["x_m"].to_numpy(), model.supports.x):
        raise RunError(f"{run_dir}: instance {instance}'s sleepers differ from supports.parquet")


def _note_other_code(run_dir: Path) -> None:
    """One line on stderr where the run was made by other code than this (its manifest's code
    hash, :mod:`vict_mc.running.provenance`): a difference from the stored metrics may come from that."""
    info = rundir.manifest(run_dir) or {}
    if info.get("code_sha256") != provenance.code_sha256():
        print(f"vict-mc: note: {run_dir} was made by other vict-mc code ({provenance.difference(info.get('code'))}); "
              "a difference from its stored metrics may come from that", file=sys.stderr)  # fmt: skip

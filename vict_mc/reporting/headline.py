"""The few lines ``vict-mc run`` ends with: the run's headline numbers (P1 and P2) and the next
command. A study without random inputs and a few instances gets each instance's P1 and P2 by
its swept values; any other, the median, the 95 % quantile and the maximum over its instances
that ran."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from . import labels

HEADLINE = ("p1_kN", "p2_kN")
"""The metrics a run's last lines show."""
MAX_LISTED = 8
"""A run of a study without random inputs and at most this many instances lists them one by one."""


def lines(table: pd.DataFrame, sweep: list[str], random: bool, out: Path) -> list[str]:
    """The closing lines of a run (without the count line ``vict-mc run`` prints first).

    Parameters
    ----------
    table : pandas.DataFrame
        ``instances.parquet``.
    sweep : list of str
        The study's swept columns (dotted keys), which name each instance of a listing.
    random : bool
        Whether the study has any random input (then quantiles, never a listing).
    out : pathlib.Path
        The run folder (for the next command).
    """
    ran = table[table["status"].str.startswith(("ok", "warning: "))]
    if ran.empty:
        body = ["  no instance ran: see the status column of instances.parquet"]
    elif not random and len(table) <= MAX_LISTED:
        body = [f"  {_name(row, sweep)}: {_forces(row)}" for _, row in ran.iterrows()]
    else:
        body = [_quantiles(ran, metric) for metric in HEADLINE]
    return [*body, f"next: vict-mc report {out}"]


def _name(row: pd.Series, sweep: list[str]) -> str:
    """An instance by its swept values, in the report's words: ``pad stiffness 60 MN/m``."""
    if not sweep:
        return f"instance {row['instance']}"
    return ", ".join(_value(key, row[key]) for key in sweep)


def _value(key: str, value) -> str:
    q = labels.quantity(key)
    if not isinstance(value, int | float) or isinstance(value, bool):
        return f"{q.name} {value}"
    return q.value_text(value) if q.unit in (labels.COUNT, labels.DIMENSIONLESS) else f"{q.name} {q.value_text(value)}"


def _forces(row: pd.Series) -> str:
    return ", ".join(f"{metric.split('_')[0].upper()} {row[metric]:.1f} kN" for metric in HEADLINE)


def _quantiles(ran: pd.DataFrame, metric: str) -> str:
    x = ran[metric].to_numpy(float)
    x = x[np.isfinite(x)]
    name = metric.split("_")[0].upper()
    if x.size == 0:
        return f"  {name}: no finite value"
    q50, q95 = np.quantile(x, [0.5, 0.95])
    return f"  {name} [kN] over {x.size} instances: median {q50:.1f}, 95 % quantile {q95:.1f}, max {x.max():.1f}"

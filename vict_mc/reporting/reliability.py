"""The report of a reliability run (``reliability.json``, :mod:`vict_mc.running.reliability_run`):
estimates per grid point with risk per year, the levels and their intermediate thresholds as
an exceedance curve, a fragility curve over a sweep, and what drives failure.

The instances of such a run are Markov-chain samples conditional on the levels, not a random
sample of the inputs: no statistic of :mod:`vict_mc.numerics.stats` is taken over them here.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import labels, style


def section(estimates: list[dict[str, Any]], study, table: Callable, save: Callable) -> tuple[str, list[Path]]:
    """The section's markdown and figure stems. ``table(df, name)`` writes a CSV and returns
    markdown; ``save(fig, name)`` writes a figure and returns its stem."""
    spec = study.reliability
    limits = "; ".join(f"`{lim.metric}` > {_threshold(lim)}" for lim in spec.limits)
    text = [
        f"Failure: {limits}{' (any of them: a series system)' if len(spec.limits) > 1 else ''}. Method: "
        f"{spec.method} ({_settings(spec)}). pf with its 95 % interval and coefficient of variation "
        "(subset simulation: from the chains' genealogy, the levels' correlation included, and the interval "
        "a Student t with `dof` degrees of freedom; `cov_au_beck`, Au & Beck's sum over levels, for comparison), "
        "β = −Φ⁻¹(pf); instances without metrics count as failures (`failed`).",
        "",
        table(_estimates(estimates, study), "reliability_estimates"),
    ]
    figures = []
    if any("per_year" in e for e in estimates):
        text += ["", "Risk per year (independent passes; intervals from pf's):", "",
                 table(_per_year(estimates, study), "reliability_per_year")]  # fmt: skip
    first = estimates[0]
    levels = pd.DataFrame(first["levels"]).rename(columns={"threshold": "g_threshold"})
    text += ["", f"Levels{_at(first, study)} (`g_threshold`: the level's margin, g = 1 - metric/limit):", "",
             table(levels, "reliability_levels")]  # fmt: skip
    metric_col = next((c for c in levels.columns if c.startswith("threshold_")), None)
    if metric_col is not None:
        figures.append(_exceedance_figure(estimates, study, metric_col, save))
    if study.sweep and len(estimates) > 1:
        figures.append(_fragility_figure(estimates, study, save))
    text += ["", f"What drives failure{_at(first, study)} (mean shift in u of the failure samples):", "",
             table(pd.DataFrame(first["drivers"]["inputs"]), "reliability_drivers")]  # fmt: skip
    if first["drivers"]["blocks"]:
        text += ["", "Sleeper fields and profiles (RMS shift of their coordinates against noise alone):", "",
                 table(pd.DataFrame(first["drivers"]["blocks"]), "reliability_drivers_blocks")]  # fmt: skip
    return "\n".join(text), figures


def _threshold(lim) -> str:
    t = lim.threshold
    return f"{t:g}" if isinstance(t, float) else f"a {t.kind} capacity {t.params}"


def _settings(spec) -> str:
    if spec.method == "subset":
        return f"N = {spec.samples_per_level} per level, p0 = {spec.p0}, sampler {spec.sampler}"
    return f"batches of {spec.samples_per_level}, target CoV {spec.target_cov}"


def _at(e: dict, study) -> str:
    return f" at {e['point']}" if study.sweep else ""


def _estimates(estimates: list[dict], study) -> pd.DataFrame:
    rows = []
    for e in estimates:
        lo, hi = e["pf_ci95"]
        row = dict(e["point"]) | {"pf": e["pf"], "pf_lo95": lo, "pf_hi95": hi, "cov": e["cov"]}
        row |= {"cov_au_beck": e.get("cov_au_beck"), "dof": e.get("dof"), "beta": e["beta"]}
        row |= {"evaluations": e["evaluations"], "failed": e["failed_instances"], "levels": len(e["levels"])}
        rows.append(row)
    return pd.DataFrame(rows)


def _per_year(estimates: list[dict], study) -> pd.DataFrame:
    rows = []
    for e in estimates:
        y = e["per_year"]
        rows.append(dict(e["point"]) | {
            "passes_per_year": y["passes_per_year"], "p_exceed_year": y["p_exceed_year"],
            "p_lo95": y["p_exceed_year_ci95"][0], "p_hi95": y["p_exceed_year_ci95"][1],
            "return_period_years": y["return_period_years"],
            "rp_lo95": y["return_period_years_ci95"][0], "rp_hi95": y["return_period_years_ci95"][1],
        })  # fmt: skip
    return pd.DataFrame(rows)


def _exceedance_figure(estimates: list[dict], study, metric_col: str, save: Callable) -> Path:
    """P(metric > b) against b from the levels: level k's threshold is exceeded with the
    product of the conditional probabilities up to it (the last point is the limit's pf)."""
    with style.figure() as (fig, ax):
        _exceedance(ax, estimates, study, metric_col)
        return save(fig, "reliability_exceedance")


def _exceedance(ax, estimates: list[dict], study, metric_col: str) -> None:
    metric = metric_col.removeprefix("threshold_")
    for e in estimates:
        lv = pd.DataFrame(e["levels"])
        p = np.cumprod(lv["conditional_probability"].to_numpy())
        ax.semilogy(lv[metric_col], p, "o-", label=_label(e, study))
        lo, hi = e["pf_ci95"]
        ax.errorbar([lv[metric_col].iloc[-1]], [e["pf"]], yerr=[[e["pf"] - lo], [hi - e["pf"]]], fmt="none",
                    ecolor=ax.lines[-1].get_color(), capsize=3, label="pf, 95 % interval")  # fmt: skip
    ax.set_xlabel(f"threshold: {style.label(metric)}")
    ax.set_ylabel("probability of exceedance per pass [–]")
    ax.set_title("Exceedance from the subset levels", fontsize="medium")
    ax.legend(fontsize="small")


def _fragility_figure(estimates: list[dict], study, save: Callable) -> Path:
    """pf (log axis) with its 95 % band against the first swept input."""
    key = next(iter(study.sweep))
    x = np.array([e["point"][key] for e in estimates], float)
    pf = np.array([e["pf"] for e in estimates])
    lo = np.array([e["pf_ci95"][0] for e in estimates])
    hi = np.array([e["pf_ci95"][1] for e in estimates])
    with style.figure() as (fig, ax):
        ax.fill_between(x, np.maximum(lo, 1e-300), hi, alpha=0.25, label="95 % interval")
        ax.semilogy(x, np.where(pf > 0, pf, np.nan), "o-", label="pf")
        ax.set_xlabel(style.label(key))
        ax.set_ylabel("failure probability pf per pass [–]")
        ax.set_title("Fragility", fontsize="medium")
        ax.legend(fontsize="small")
        return save(fig, "reliability_fragility")


def _label(e: dict, study) -> str:
    return ", ".join(labels.value_text(k, v, study) for k, v in e["point"].items()) if e["point"] else study.name


def headline(estimates: list[dict[str, Any]], study) -> str:
    """The report's opening answer (Markdown): per grid point pf with its interval, β, the
    coefficient of variation, the risk per year where the study gives passes per year, and
    whether the estimate converged where the run records it."""
    limits = "; ".join(f"{labels.metric_name(lim.metric)} (`{lim.metric}`) > {_threshold(lim)}"
                       for lim in study.reliability.limits)  # fmt: skip
    lines = [f"**The question.** The probability of failure, {limits}, of one pass over the defect "
             f"({study.reliability.method} method).", "", "**The answers:**", ""]  # fmt: skip
    for e in estimates:
        lo, hi = e["pf_ci95"]
        where = f"at {_label(e, study)}: " if e["point"] else ""
        text = (
            f"- {where}pf = {e['pf']:.3g} [95 %: {lo:.3g}, {hi:.3g}] per pass, β = {e['beta']:.3g}, CoV {e['cov']:.2g}"
        )
        if "per_year" in e:
            y = e["per_year"]
            ylo, yhi = y["p_exceed_year_ci95"]
            text += f"; per year ({y['passes_per_year']:g} passes): {y['p_exceed_year']:.3g} [{ylo:.3g}, {yhi:.3g}]"
        if "converged" in e:
            text += "; converged" if e["converged"] else "; **not converged**"
        lines.append(text + ".")
    return "\n".join(lines)


CAPTIONS = {
    "reliability_exceedance": "Probability that the metric exceeds a threshold, per pass, from the subset "
    "levels: each point is a level's threshold with the product of the conditional probabilities up to it; "
    "the last point is pf at the limit, with its 95 % interval (bar).",
    "reliability_fragility": "Failure probability pf per pass against the swept input (log axis), with its 95 % "
    "interval (band): where the band is wide, the estimate there is uncertain.",
}
"""What each figure of the section shows and how to read it."""


def caption(stem: str) -> str:
    """The caption of the section's figure ``stem``."""
    return CAPTIONS.get(stem, "")

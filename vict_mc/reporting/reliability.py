"""The report of a reliability run (``reliability.json``, :mod:`vict_mc.running.reliability_run`):
per grid point the probability of an exceedance in a vehicle pass, the failed instances and
the model's warnings where failure was decided, the risk of a site over a year and of a line,
the levels, the exceedance curve over every level's samples, a fragility curve over a sweep,
and what drives failure beside the noise band of an input that does not matter.

The instances of such a run are Markov-chain samples conditional on the levels, not a random
sample of the inputs: no statistic of :mod:`vict_mc.numerics.stats` is taken over them here.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..design import limits
from ..numerics import methods
from . import labels, style

WARNED_SHARE = 0.1
"""A warning kind carried by more than this share of the failure samples gets a sentence."""


def section(estimates: list[dict[str, Any]], study, table: Callable, save: Callable) -> tuple[str, list[Path]]:
    """The section's markdown and figure stems. ``table(df, name)`` writes a CSV and returns
    markdown; ``save(fig, name)`` writes a figure and returns its stem."""
    spec = study.reliability
    method = methods.get(spec.method)
    text = [
        f"Failure: `{spec.failure_text()}`{' (any of them: a series system)' if len(spec.limits) > 1 else ''}. "
        f"Method: {method.description} ({spec.describe()}).",
        "",
        "**Per pass.** `pf` is the probability that one vehicle pass over a site drawn from the population "
        "exceeds the limit, among the instances the model could compute: a failed instance (invalid input, "
        "diverged, no metrics) is an event of its own, left out of `pf`; `p_failed` is its probability per pass, "
        "from the random sample of level 0 (Clopper-Pearson). Beside `pf`: its 95 % interval and coefficient "
        "of variation (subset simulation: from the chains' genealogy, the levels' correlation included, the "
        "interval a Student t with `dof` degrees of freedom; `cov_au_beck`, Au & Beck's sum over levels, for "
        "comparison), β = −Φ⁻¹(pf), and `converged` (false: the budget ran out before the method's target, "
        "and the estimate is not to be used as it stands).",
        "",
        table(_estimates(estimates), "reliability_estimates"),
    ]
    text += _validity(estimates, study, table)
    figures = []
    if any("site_year" in e for e in estimates):
        text += _site_year(estimates, study, table)
    first = estimates[0]
    levels = pd.DataFrame(first["levels"]).rename(columns={"threshold": "g_threshold"})
    text += ["", f"Levels of the per-pass estimate{_at(first, study)} (`g_threshold`: the level's margin, "
             "g = 1 - metric/limit; `failed`: failed instances the level met):", "",
             table(levels, "reliability_levels")]  # fmt: skip
    if "exceedance" in first:
        figures.append(_exceedance_figure(estimates, study, save))
    if study.sweep and len(estimates) > 1:
        figures.append(_fragility_figure(estimates, study, save))
    text += _drivers(first, study, table)
    return "\n".join(text), figures


def _at(e: dict, study) -> str:
    return f" at {_label(e, study)}" if study.sweep else ""


def _label(e: dict, study) -> str:
    return ", ".join(labels.value_text(k, v, study) for k, v in e["point"].items()) if e["point"] else study.name


def _estimates(estimates: list[dict]) -> pd.DataFrame:
    rows = []
    for e in estimates:
        lo, hi = e["pf_ci95"]
        f = e["failed_instances"]
        row = dict(e["point"]) | {"pf": e["pf"], "pf_lo95": lo, "pf_hi95": hi, "cov": e["cov"]}
        row |= {"cov_au_beck": e.get("cov_au_beck"), "dof": e.get("dof"), "beta": e["beta"]}
        row |= {"evaluations": e["evaluations"], "levels": len(e["levels"]), "converged": e["converged"]}
        row |= {"p_failed": f["p"], "p_failed_hi95": f["p_ci95"][1], "failed_met_by_chains": f["met_by_chains"]}
        rows.append(row)
    return pd.DataFrame(rows)


def _validity(estimates: list[dict], study, table: Callable) -> list[str]:
    """Where failure was decided: the warning kinds at the failure samples, and sentences where
    the warnings or the failed instances make the estimate rest on strained ground."""
    rows, notes = [], []
    for e in estimates:
        for name, est in _all_estimates(e):
            warned = est["failure_warnings"]
            rows.append(dict(e["point"]) | {"estimate": name, "failure_samples": est["failure_samples"]["n"],
                                            "distinct": est["failure_samples"]["distinct"]} | warned)  # fmt: skip
            notes += _notes(e, name, est, study)
    out = [
        "",
        "**Model validity where failure was decided.** The share of the failure samples whose instance "
        "carries each of the model's warnings (their instances ran, but the numbers are not to be trusted as "
        "they stand; see the metrics' warnings):",
        "",
        table(pd.DataFrame(rows), "reliability_failure_warnings"),
    ]
    return out + (["", *notes] if notes else [])


def _all_estimates(e: dict) -> list[tuple[str, dict]]:
    out = [("per pass", e)]
    if "estimate" in e.get("site_year", {}):
        out.append(("site-year", e["site_year"]["estimate"]))
    return out


def _notes(e: dict, name: str, est: dict, study) -> list[str]:
    where = f"{_at(e, study)} ({name})"
    out = []
    for kind, share in est["failure_warnings"].items():
        if share > WARNED_SHARE:
            out.append(f"- {share:.0%} of the failure samples{where} carry the warning “{kind}”: the estimate rests "
                       "on states where the model's assumptions are strained.")  # fmt: skip
    f = est["failed_instances"]
    if f["near_failure"]:
        n = est["failure_samples"]["n"]
        if len(est["levels"]) > 1:
            out.append(f"- The last level met {f['at_last_level']} failed instances{where}, more than a tenth of its "
                       f"{n} failure samples: the failure domain borders a region where the model fails, which "
                       "`pf` leaves out; what those instances would have given is unknown.")  # fmt: skip
        else:
            out.append(f"- The sample met {f['at_last_level']} failed instances{where}, more than a tenth of its {n} "
                       f"exceedances: a failed instance (probability {f['p']:.2g} per pass) is not rare beside an "
                       "exceedance, and what those instances would have given is unknown.")  # fmt: skip
    if f["away_from_failure"]:
        lo, hi = f["p_ci95"]
        out.append(f"- Level 0 met {f['k']} failed instances in {f['n']}{where}, the chains none: the model fails "
                   f"in a region away from where the limit is approached, with a probability per pass of "
                   f"{f['p']:.2g} [{lo:.2g}, {hi:.2g}]; `pf` leaves it out, so if those instances were "
                   f"exceedances the probability of one could be up to pf + {hi:.2g}.")  # fmt: skip
    if not est.get("converged", True):
        out.append(f"- Not converged{where}: the budget ran out before the method's target.")
    return out


def _site_year(estimates: list[dict], study, table: Callable) -> list[str]:
    rows, network = [], []
    for e in estimates:
        y = e["site_year"]
        check = y.get("monotone_check")
        rows.append(dict(e["point"]) | {
            "passes_per_year": y["passes_per_year"], "p_exceed": y["p_exceed"], "p_lo95": y["p_exceed_ci95"][0],
            "p_hi95": y["p_exceed_ci95"][1], "return_period_years": y["return_period_years"],
            "rp_lo95": y["return_period_years_ci95"][0], "rp_hi95": y["return_period_years_ci95"][1],
            "converged": y["converged"], "method": y["method"],
            "monotone_kept": f"{check['kept']} of {check['points']}" if check else "",
        })  # fmt: skip
        if "network" in e:
            n = e["network"]
            network.append(dict(e["point"]) | {
                "sites": n["sites"], "expected_sites": n["expected_sites"], "lo95": n["expected_sites_ci95"][0],
                "hi95": n["expected_sites_ci95"][1], "p_any": n["p_any"], "p_any_lo95": n["p_any_ci95"][0],
                "p_any_hi95": n["p_any_ci95"][1],
            })  # fmt: skip
    first = estimates[0]["site_year"]
    inputs = ", ".join(first["pass_inputs"]) or "none"
    out = ["", f"**Per site and year.** `p_exceed` is the probability that a site drawn from the population sees "
           f"at least one exceedance in a year of `passes_per_year` vehicle passes, E_site[1 − (1 − p(site))^n] "
           f"with p(site) the per-pass probability at that site (pass inputs: {inputs}); "
           "`return_period_years` is 1/p_exceed. Without pass inputs it is `pf` itself (a site exceeds or does not, "
           "whatever the traffic); with one, the year's most extreme pass decides (the conditional quantile), which "
           "assumes the response does not fall further into that input's tail: `monotone_kept` says how many of the "
           "site-year failure samples, moved further into it, still failed (all, where the assumption holds).", "",
           table(pd.DataFrame(rows), "reliability_site_year")]  # fmt: skip
    wheel = study.reliability.one_wheel_limits()
    if wheel:
        out += ["", f"- The limit is on {', '.join(f'`{m}`' for m in wheel)}, one wheel's (the first to meet the "
                "defect), while `passes_per_year` counts vehicle passes: these probabilities cover that wheel's "
                "impacts only, not those of the vehicle's other wheels (see the reliability guide)."]  # fmt: skip
    note = limits.coverage_note(study.reliability, study.defect_coverage())
    if note:
        out += ["", f"- Here {note}; these probabilities cover those wheelsets' impacts only."]
    broken = [e for e in estimates if not e["site_year"].get("monotone_check", {"holds": True})["holds"]]
    if broken:
        out += ["", f"- The monotonicity check failed at {len(broken)} grid point(s): there the site-year "
                "probability may be too low (a pass that is not the year's most extreme can fail alone)."]  # fmt: skip
    if network:
        out += [
            "",
            "**Per line.** `expected_sites`: the expected number of the line's similar sites that see an "
            "exceedance in a year (sites × p_exceed); `p_any`: the probability that at least one does (the "
            "sites independent: they share no input).",
            "",
            table(pd.DataFrame(network), "reliability_network"),
        ]
    return out


def _drivers(first: dict, study, table: Callable) -> list[str]:
    out = ["", f"What drives failure in a pass{_at(first, study)}: each input's mean shift in u among the failure "
           "samples, beside `noise_u`, the half-width of the 95 % band in which an input that does not matter "
           "lies (from the samples' families: chain states that share an ancestor are not independent); a shift "
           "within it is no evidence. `failure_mean` is the input's mean value given failure, `prior_median` its "
           "median.", "", table(pd.DataFrame(first["drivers"]["inputs"]), "reliability_drivers")]  # fmt: skip
    if first["drivers"]["blocks"]:
        out += ["", "Per-sleeper fields and profiles: the RMS shift of their coordinates beside `noise_rms_u`, what "
                "a block that does not matter shows, and `outside_band`, the share of its coordinates outside their "
                "band (about 5 % for such a block; clearly more: the block matters). `n_eff`: the failure samples' "
                "effective number of independent ones.", "",
                table(pd.DataFrame(first["drivers"]["blocks"]), "reliability_drivers_blocks")]  # fmt: skip
    year = first.get("site_year", {}).get("estimate")
    if year and year["drivers"]["inputs"]:
        out += ["", "What drives an exceedance in a site's year (the pass input at the year's most extreme pass: "
                "`failure_mean` and `prior_median` are that pass's value):", "",
                table(pd.DataFrame(year["drivers"]["inputs"]), "reliability_drivers_site_year")]  # fmt: skip
    return out


def _exceedance_figure(estimates: list[dict], study, save: Callable) -> Path:
    """P(metric > x) against x from every level's samples, with its band: per pass and, where
    it had its own run, per site-year (the year's largest response)."""
    e = estimates[0]
    with style.figure() as (fig, ax):
        curves = [("in a vehicle pass", e)]
        if "estimate" in e.get("site_year", {}):
            year = e["site_year"]
            curves.append((f"in a site's year of {year['passes_per_year']:g} passes", year["estimate"]))
        metric = e["exceedance"].get("metric")
        for label, est in curves:
            c = est["exceedance"]
            x = np.array(c["value"] if metric else c["g"], float)
            p, lo, hi = (np.array(c[key], float) for key in ("p", "lo", "hi"))
            keep = p > 0
            line = ax.semilogy(x[keep], p[keep], "-", label=label)[0]
            ax.fill_between(x[keep], np.maximum(lo[keep], 1e-300), hi[keep], color=line.get_color(), alpha=0.2,
                            label=None)  # fmt: skip
            if metric:
                lv = pd.DataFrame(est["levels"])
                ax.plot(lv[f"threshold_{metric}"], np.cumprod(lv["conditional_probability"]), "o",
                        color=line.get_color(), ms=4)  # fmt: skip
        ax.fill_between([], [], color="0.6", alpha=0.3, label="95 % bands")  # legend entries in neutral grey
        if metric:
            ax.plot([], [], "o", color="0.4", ms=4, label="level thresholds")
            ax.axvline(study.reliability.limits[0].capacity(None), color="0.4", lw=0.8, ls="--", label="limit")
            ax.set_xlabel(f"threshold: {style.label(metric)}")
        else:
            ax.invert_xaxis()
            ax.set_xlabel("margin g = min over limits of 1 - metric/threshold [–]")
        ax.set_ylabel("probability of exceeding it [–]")
        ax.set_title(f"Exceedance{_at(e, study)}", fontsize="medium")
        ax.legend(fontsize="small", loc="lower left")
        return save(fig, "reliability_exceedance")


def _fragility_figure(estimates: list[dict], study, save: Callable) -> Path:
    """pf per pass (and p_exceed per site-year) with their 95 % bands against the first swept input."""
    key = next(iter(study.sweep))
    x = np.array([e["point"][key] for e in estimates], float)
    series = [("per vehicle pass", [e["pf"] for e in estimates], [e["pf_ci95"] for e in estimates])]
    if all("site_year" in e for e in estimates):
        y = [e["site_year"] for e in estimates]
        series.append((f"per site-year ({y[0]['passes_per_year']:g} passes)", [v["p_exceed"] for v in y],
                       [v["p_exceed_ci95"] for v in y]))  # fmt: skip
    with style.figure() as (fig, ax):
        for label, p, ci in series:
            p, (lo, hi) = np.array(p, float), np.array(ci, float).T
            line = ax.semilogy(x, np.where(p > 0, p, np.nan), "o-", label=label)[0]
            ax.fill_between(x, np.maximum(lo, 1e-300), hi, alpha=0.2, color=line.get_color())
        ax.fill_between([], [], color="0.6", alpha=0.3, label="95 % intervals")  # the legend entry in neutral grey
        ax.set_xlabel(style.label(key))
        ax.set_ylabel("probability of failure [–]")
        ax.set_title(f"Fragility against {labels.quantity(key, study).name}", fontsize="medium")
        ax.legend(fontsize="small")
        return save(fig, "reliability_fragility")


def headline(estimates: list[dict[str, Any]], study) -> str:
    """The report's opening answer (Markdown): per grid point pf per pass with its interval, β,
    the coefficient of variation and whether it converged; the risk per site-year where the study
    gives passes per year."""
    spec = study.reliability
    lines = [f"**The question.** The probability that one vehicle pass over a site drawn from the population "
             f"fails, `{spec.failure_text()}` ({methods.get(spec.method).description}).", "", "**The answers:**",
             ""]  # fmt: skip
    for e in estimates:
        lo, hi = e["pf_ci95"]
        where = f"at {_label(e, study)}: " if e["point"] else ""
        text = (
            f"- {where}pf = {e['pf']:.3g} [95 %: {lo:.3g}, {hi:.3g}] per pass, β = {e['beta']:.3g}, CoV {e['cov']:.2g}"
        )
        text += ", converged" if e.get("converged", True) else ", **not converged** (the budget ran out)"
        y = e.get("site_year", {})
        if "p_exceed" in y:
            ylo, yhi = y["p_exceed_ci95"]
            text += (f"; per site and year ({y['passes_per_year']:g} passes): {y['p_exceed']:.3g} "
                     f"[{ylo:.3g}, {yhi:.3g}]")  # fmt: skip
        lines.append(text + ".")
    return "\n".join(lines)


CAPTIONS = {
    "reliability_exceedance": "The probability that the metric exceeds a threshold, from every level's samples, "
    "with its 95 % band: per vehicle pass and, where the study gives traffic, per site-year; the points are the "
    "levels' thresholds and the dashed line the limit, where the curve gives pf. Read off the threshold for a "
    "probability you accept.",
    "reliability_fragility": "The failure probability against the swept input (log axis), with its 95 % band: "
    "where the band is wide, the estimate there is uncertain.",
}
"""What each figure of the section shows and how to read it."""


def caption(stem: str) -> str:
    """The caption of the section's figure ``stem``."""
    return CAPTIONS.get(stem, "")

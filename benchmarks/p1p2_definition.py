"""How P1 and P2 move with their definition; writes reports/p1p2_definition.md and
reports/p1p2_sensitivity.md.

Run: ``python benchmarks/p1p2_definition.py`` (``--part definition`` or ``--part monte-carlo``
for one of the two). The definition part: the C62A car over a 0.02 rad dipped joint at 40, 80
and 120 km/h on the Table 2 track; each wheel force record is taken once and P1/P2 are
re-extracted with other windows and filter cut-offs (vict_mc.engine.metrics.impact_forces).
The Monte-Carlo part: the instances of studies/mc_p1p2_risk.toml,
P1 re-extracted from each one's full-rate force window under other definitions, and P1 and its
time against where the joint lies in its sleeper bay.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.lines import Line2D
from scipy import signal

from vict_mc.design.study import load_study
from vict_mc.engine.batch import run_models
from vict_mc.engine.metrics import impact_forces, impact_peaks, instance_warnings, lowpass_zero_phase
from vict_mc.model.assembly import assemble
from vict_mc.model.irregularity import DippedJoint
from vict_mc.model.params import Case, MetricOptions, Solver, track_preset, vehicle_preset
from vict_mc.reporting import style
from vict_mc.running import chunks

SPEEDS = (40.0, 80.0, 120.0)
CUTOFFS = (30.0, 50.0, 75.0, 100.0, 150.0, 200.0, 300.0)
P1_ENDS = (0.5, 1.0, 2.0, 3.0, 5.0)

MC_STUDY = Path("studies/mc_p1p2_risk.toml")
MC_INSTANCES = 512
"""Instances of MC_STUDY in the Monte-Carlo part (the study's own number)."""
MC_BATCH = 64
PROMINENCES = (0.20, 0.50)
"""P1 prominence fractions tried beside the default (metrics.p1_peak_prominence)."""
BAND_HZ = (2000.0, 1000.0)
"""Cut-offs of the band-limited P1: the force low-pass filtered (4th-order Butterworth, zero
phase) as a measurement of that bandwidth would record it, maximum over the P1 window. The
values are this script's choice, not a source's."""
CHANGED = 1e-4
"""A P1 that moves by more than this fraction counts as changed."""
TIME_GAP_MS = 0.1
MID_BAY = (0.2, 0.8)
"""The joint's place in its bay counted as away from the sleepers (0 and 1: over one)."""
"""p1_time_ms values further apart than this [ms] (sorted) start a new cluster."""
BAY_SPEEDS = (40.0, 80.0, 120.0)
BAY_POINTS = 21
"""The joint moved across one sleeper bay in this many steps (both ends at a sleeper), on the
Table 2 track with the C62A at each of BAY_SPEEDS [km/h], 0.02 rad: nothing else random."""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("reports/p1p2_definition.md"))
    ap.add_argument("--part", choices=("all", "definition", "monte-carlo"), default="all")
    ap.add_argument("--instances", type=int, default=MC_INSTANCES,
                    help="instances of studies/mc_p1p2_risk.toml for the Monte-Carlo part")  # fmt: skip
    args = ap.parse_args()
    if args.part in ("all", "definition"):
        definition(args.out)
    if args.part in ("all", "monte-carlo"):
        monte_carlo(args.out.parent / "p1p2_sensitivity.md", args.instances)


def definition(out_md: Path) -> None:
    """The definition part: reports/p1p2_definition.md."""
    cases = [
        Case(vehicle_preset("C62A", speed_kmh=v), track_preset("zhai1997"), solver=Solver(),
             irregularities=(DippedJoint(0.02, 3.0),))
        for v in SPEEDS
    ]  # fmt: skip
    raws = run_models([assemble(c) for c in cases])
    base = MetricOptions()
    rows = []
    for v, raw in zip(SPEEDS, raws, strict=True):
        m = raw.model
        force, t0 = raw.windows[0], m.window_start[0] * m.dt
        force = force[~np.isnan(force)]  # the run may end before the record window does
        t_ref = m.passages[0].travel_m / m.v
        for fc in CUTOFFS:
            p1, p2 = impact_forces(force, m.dt, t_ref, dataclasses.replace(base, p2_cutoff_hz=fc), m.P0, t0=t0)
            rows.append({"speed_kmh": v, "setting": "p2_cutoff_hz", "value": fc, "p1_kN": p1 / 1e3, "p2_kN": p2 / 1e3})
        for end in P1_ENDS:
            p1, p2 = impact_forces(force, m.dt, t_ref, dataclasses.replace(base, p1_window_ms=(0.0, end)), m.P0, t0=t0)
            rows.append({"speed_kmh": v, "setting": "p1_window_end_ms", "value": end, "p1_kN": p1 / 1e3,
                         "p2_kN": p2 / 1e3})  # fmt: skip
    df = pd.DataFrame(rows)
    out = out_md.parent / "p1p2_definition"
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "p1p2_definition.csv", index=False)
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.32, ncols=2) as (fig, (a, b)):
        for i, v in enumerate(SPEEDS):
            d = df[(df["speed_kmh"] == v) & (df["setting"] == "p2_cutoff_hz")]
            a.plot(d["value"], d["p2_kN"], "o-", color=style.OKABE_ITO[i], label=f"{v:g} km/h")
            raw = raws[i]
            m = raw.model
            t = (m.window_start[0] + pd.RangeIndex(len(raw.windows[0]))) * m.dt - m.passages[0].travel_m / m.v
            keep = (t > -0.005) & (t < 0.02)
            b.plot(1e3 * t[keep], raw.windows[0][keep] / 1e3, color=style.OKABE_ITO[i], lw=0.8)
            rec = ~np.isnan(raw.windows[0])
            low = lowpass_zero_phase(raw.windows[0][rec], m.dt, base.p2_cutoff_hz, base.p2_filter_order)
            b.plot(1e3 * t[rec & keep], low[keep[rec]] / 1e3, "--", color=style.OKABE_ITO[i], lw=0.8)
        a.set_xscale("log")
        a.set_xlabel("P2 filter cut-off [Hz]")
        a.set_ylabel(style.label("p2_kN"))
        a.legend()
        b.set_xlabel("time since the wheel reached the joint [ms]")
        b.set_ylabel("wheel/rail force [kN]")
        styles = [Line2D([], [], color="k", lw=0.8), Line2D([], [], color="k", lw=0.8, ls="--")]
        b.legend(styles, ["as computed", "low-pass filtered, 100 Hz (P2)"])  # the colours: panel a's speeds
        style.save(fig, out / "p1p2_definition")
    table = df.pivot_table(index=["setting", "value"], columns="speed_kmh", values=["p1_kN", "p2_kN"]).round(1)
    text = f"""# P1 and P2: how the numbers move with their definition

Generated by `python benchmarks/p1p2_definition.py` (do not edit by hand). C62A, 0.02 rad dipped
joint, Table 2 track, wheelset 1. Defaults: P1 = the first contact peak of the raw force in
[0, 2] ms after the wheel reaches the joint's kink (the first local maximum above the static
load with at least 5 % of the largest prominence there); P2 = max in [0, 20] ms of the force low-pass
filtered by a 4th-order Butterworth at 100 Hz run forward and backward (vict_mc/engine/metrics.py).

![P2 vs cut-off, and the force records](p1p2_definition/p1p2_definition.png)

{_markdown(table)}

Data: [`p1p2_definition/p1p2_definition.csv`](p1p2_definition/p1p2_definition.csv).

Reading it: P1 (the first contact peak) does not depend on the window once the window contains
that peak; a window ending before the peak (0.5 ms at 40 km/h) reads the rising flank. P2
depends on the cut-off: with the Table 2 car the fast and slow peaks merge into one plateau,
so a higher cut-off lets more of the P1 spike into "P2". Quote P2 with its cut-off.
"""
    out_md.write_text(text)
    print(text)


def _markdown(table: pd.DataFrame) -> str:
    cols = [f"{a} at {b:g} km/h" for a, b in table.columns]
    lines = ["| setting | value | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for (setting, value), row in table.iterrows():
        lines.append(f"| {setting} | {value:g} | " + " | ".join(f"{x:.1f}" for x in row) + " |")
    return "\n".join(lines)


# --- The Monte-Carlo part: reports/p1p2_sensitivity.md ---------------------------------------


def monte_carlo(out_md: Path, n: int) -> None:
    """P1 under other definitions, and against the joint's place in its bay, over ``n``
    instances of MC_STUDY; writes ``out_md`` and its folder (CSV, figure)."""
    study = load_study(MC_STUDY, [f"study.instances={n}"])
    rows = []
    for start in range(0, n, MC_BATCH):
        built = [b for b in chunks.build_chunk(study, range(start, min(n, start + MC_BATCH))) if b.model]
        for b, raw in zip(built, run_models([b.model for b in built]), strict=True):
            rows.append(_alternatives(b.instance.index, b.model, raw))
    df = pd.DataFrame(rows)
    out = out_md.parent / "p1p2_sensitivity"
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "instances.csv", index=False)
    bay = _bay_sweep()
    bay.to_csv(out / "bay_sweep.csv", index=False)
    _bay_figure(bay, out / "bay_sweep")
    df["cluster"] = _clusters(df["p1_time_ms"].to_numpy())
    summary = _changes(df)
    summary.to_csv(out / "definitions.csv", index=False)
    clusters = _cluster_table(df)
    clusters.to_csv(out / "p1_time_clusters.csv", index=False)
    _mc_figure(df, out / "p1_bay")
    out_md.write_text(_mc_text(df, summary, clusters, n, bay))
    print(out_md.read_text())


def _bay_sweep() -> pd.DataFrame:
    """P1 under each definition with the joint at BAY_POINTS places across one bay."""
    base = Case(
        vehicle_preset("C62A"), track_preset("zhai1997"), solver=Solver(), irregularities=(DippedJoint(0.02, 6.0),)
    )
    m0 = assemble(base)
    sx, start = m0.supports.x, m0.x_w0[0]
    k = int(np.searchsorted(sx, start + 6.0))
    places = np.linspace(0.0, 1.0, BAY_POINTS)
    cases = [
        dataclasses.replace(base, vehicle=vehicle_preset("C62A", speed_kmh=v),
                            irregularities=(DippedJoint(0.02, sx[k - 1] + f * (sx[k] - sx[k - 1]) - start),))
        for v in BAY_SPEEDS for f in places
    ]  # fmt: skip
    models = [assemble(c) for c in cases]
    rows = [_alternatives(i, m, raw) for i, (m, raw) in enumerate(zip(models, run_models(models), strict=True))]
    df = pd.DataFrame(rows)
    df["bay_position"] = np.tile(places, len(BAY_SPEEDS))  # as set (at a sleeper: 0 and 1)
    return df


def _window(n: int, dt: float, t0: float, t_ref: float, ms: tuple[float, float]) -> slice:
    """Samples of a record (first at t0) from t_ref + ms[0] to t_ref + ms[1] (both in)."""
    lo = int(np.ceil((t_ref + ms[0] * 1e-3 - t0) / dt - 1e-6))
    hi = int(np.floor((t_ref + ms[1] * 1e-3 - t0) / dt + 1e-6))
    return slice(max(lo, 0), min(hi, n - 1) + 1)


def _alternatives(i: int, m, raw) -> dict:
    """One instance's P1 [kN] and its time [ms] under each definition, its inputs, and where
    the joint lies in its sleeper bay."""
    p = m.passages[0]
    j = p.wheel - 1
    x = raw.windows[j]
    x = x[~np.isnan(x)]
    t0, t_ref, P0, opt = m.window_start[j] * m.dt, p.travel_m / m.v, m.wheel_P0(p.wheel), m.case.metrics
    row = {"instance": i, "speed_kmh": round(m.v * 3.6, 9), "P0_kN": P0 / 1e3}
    row["angle_rad"] = next(it.angle_rad for it in m.case.irregularities if it.kind == "dipped_joint")
    imp = impact_peaks(x, m.dt, t_ref, opt, P0, t0)
    row["p1_kN"], row["p1_time_ms"] = imp.p1 / 1e3, imp.p1_time * 1e3
    for frac in PROMINENCES:
        alt = impact_peaks(x, m.dt, t_ref, dataclasses.replace(opt, p1_peak_prominence=frac), P0, t0)
        row[f"prominence_{frac:g}"] = alt.p1 / 1e3
    w = _window(x.size, m.dt, t0, t_ref, opt.p1_window_ms)
    peaks = signal.find_peaks(x)[0]
    peaks = peaks[(peaks >= w.start) & (peaks < w.stop) & (x[peaks] > P0)]
    row["first_maximum"] = x[peaks[0]] / 1e3 if peaks.size else float(np.max(x[w])) / 1e3
    row["max_0_1ms"] = float(np.max(x[_window(x.size, m.dt, t0, t_ref, (0.0, 1.0))])) / 1e3
    for fc in BAND_HZ:
        row[f"band_{fc:g}Hz"] = float(np.max(lowpass_zero_phase(x, m.dt, fc, 4)[w])) / 1e3
    sx = m.supports.x
    xj = m.x_w0[j] + p.travel_m  # the joint's place on the rail
    k = int(np.searchsorted(sx, xj))
    row["bay_m"] = sx[k] - sx[k - 1]
    row["bay_position"] = (xj - sx[k - 1]) / row["bay_m"]
    row["damaged_neighbour"] = bool(m.supports.damaged[k - 1] or m.supports.damaged[k])
    row["warned"] = bool(instance_warnings(raw))
    # P1's rise over P0 per unit of the impact's vertical speed 2α v (first order in both)
    row["p1_per_impact_speed"] = (row["p1_kN"] - row["P0_kN"]) / (row["angle_rad"] * m.v)
    return row


ALTERNATIVES = {
    **{f"prominence_{f:g}": f"first local maximum above P0 with prominence >= {f:.0%} of the largest"
       for f in PROMINENCES},
    "first_maximum": "first local maximum above P0 (no prominence test)",
    "max_0_1ms": "largest force in 0-1 ms",
    **{f"band_{fc:g}Hz": f"largest force in 0-2 ms, low-pass filtered at {fc:g} Hz" for fc in BAND_HZ},
}  # fmt: skip
"""The alternative P1 definitions, by column, in words."""


def _changes(df: pd.DataFrame) -> pd.DataFrame:
    """Per alternative: how many instances' P1 changed, and the range of the change [%]."""
    rows = []
    for col, words in ALTERNATIVES.items():
        rel = 100 * (df[col] / df["p1_kN"] - 1)
        rows.append({"definition": words, "column": col, "changed": int((rel.abs() > 100 * CHANGED).sum()),
                     "changed_over_1pct": int((rel.abs() > 1).sum()), "min_pct": rel.min(),
                     "median_pct": rel.median(), "max_pct": rel.max()})  # fmt: skip
    return pd.DataFrame(rows)


def _clusters(times: np.ndarray) -> np.ndarray:
    """Cluster number (0, 1, ...) of each time: sorted times split where they jump by more
    than TIME_GAP_MS."""
    order = np.argsort(times)
    jumps = np.concatenate([[0], np.cumsum(np.diff(times[order]) > TIME_GAP_MS)])
    out = np.empty(times.size, int)
    out[order] = jumps
    return out


def _cluster_table(df: pd.DataFrame) -> pd.DataFrame:
    g = df.groupby("cluster")
    return pd.DataFrame({
        "p1_time_from_ms": g["p1_time_ms"].min(), "p1_time_to_ms": g["p1_time_ms"].max(),
        "instances": g.size(), "share_pct": 100 * g.size() / len(df),
        "bay_position_q05": g["bay_position"].quantile(0.05), "bay_position_q95": g["bay_position"].quantile(0.95),
        "p1_per_impact_speed_median": g["p1_per_impact_speed"].median(),
    }).reset_index()  # fmt: skip


def _bay_figure(bay: pd.DataFrame, stem: Path) -> None:
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.3, ncols=2) as (fig, (a, b)):
        for k, (v, d) in enumerate(bay.groupby("speed_kmh")):
            a.plot(d["bay_position"], d["p1_kN"], "o-", color=style.OKABE_ITO[k], label=f"{v:g} km/h")
            a.plot(d["bay_position"], d["first_maximum"], "x", color=style.OKABE_ITO[k], ms=4)
            b.plot(d["bay_position"], d["p1_time_ms"], "o-", color=style.OKABE_ITO[k], label=f"{v:g} km/h")
        for ax in (a, b):
            ax.set_xlabel("joint's place in its bay [–] (0 and 1: over a sleeper)")
        a.set_ylabel("P1 [kN]")
        b.set_ylabel("P1's time after the kink [ms]")
        handles, names = a.get_legend_handles_labels()
        first = Line2D([], [], ls="None", marker="x", color="k", ms=4)
        a.legend([*handles, first], [*names, "first local maximum"])
        style.save(fig, stem)


def _mc_figure(df: pd.DataFrame, stem: Path) -> None:
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.4, ncols=2) as (fig, (a, b)):
        for k, d in df.groupby("cluster"):
            label = f"{d.p1_time_ms.min():.2f}-{d.p1_time_ms.max():.2f} ms ({len(d)})"
            a.scatter(d["bay_position"], d["p1_time_ms"], color=style.OKABE_ITO[k % 8], s=5, label=label)
        a.set_xlabel("joint's place in its bay [–] (0 and 1: over a sleeper)")
        a.set_ylabel("P1's time after the kink [ms]")
        a.set_ylim(0, 1.9 * df["p1_time_ms"].max())
        a.legend(loc="upper right", fontsize=6)
        cols = list(ALTERNATIVES)
        for k, col in enumerate(cols):
            rel = 100 * (df[col] / df["p1_kN"] - 1)
            jitter = np.random.default_rng(k).uniform(-0.25, 0.25, rel.size)
            b.scatter(k + jitter, rel, s=3, color=style.OKABE_ITO[k % 8])
        b.set_xticks(range(len(cols)), [SHORT[col] for col in cols], rotation=30, ha="right")
        b.set_ylabel("P1 under it / default P1 - 1 [%]")
        style.save(fig, stem)


SHORT = {
    **{f"prominence_{f:g}": f"prominence {f:.0%}" for f in PROMINENCES},
    "first_maximum": "first maximum",
    "max_0_1ms": "max in 0-1 ms",
    **{f"band_{fc:g}Hz": f"max, {fc / 1e3:g} kHz low-pass" for fc in BAND_HZ},
}
"""Tick labels of the alternatives."""


def _mc_text(df: pd.DataFrame, summary: pd.DataFrame, clusters: pd.DataFrame, n: int, bay: pd.DataFrame) -> str:
    lines = ["| definition | instances changed | changed by > 1 % | min [%] | median [%] | max [%] |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for r in summary.itertuples():
        lines.append(f"| {r.definition} | {r.changed} | {r.changed_over_1pct} | {r.min_pct:+.2f} | "
                     f"{r.median_pct:+.2f} | {r.max_pct:+.2f} |")  # fmt: skip
    ctab = ["| P1's time after the kink [ms] | instances | share | joint's place in the bay (5-95 %) |",
            "|---|---|---|---|"]  # fmt: skip
    for r in clusters.itertuples():
        ctab.append(
            f"| {r.p1_time_from_ms:.2f}-{r.p1_time_to_ms:.2f} | {r.instances} | {r.share_pct:.1f} % | "
            f"{r.bay_position_q05:.2f}-{r.bay_position_q95:.2f} |"
        )
    wide = bay.pivot_table(index="bay_position", columns="speed_kmh", values=["p1_kN", "p1_time_ms"])
    head = " | ".join(f"P1 at {v:g} km/h [kN] (time [ms])" for v in BAY_SPEEDS)
    btab = [f"| joint's place in the bay | {head} |", "|---|" + "---|" * len(BAY_SPEEDS)]
    for f, r in wide.iterrows():
        cells = " | ".join(f"{r[('p1_kN', v)]:.1f} ({r[('p1_time_ms', v)]:.2f})" for v in BAY_SPEEDS)
        btab.append(f"| {f:.2f} | {cells} |")
    spread = bay.groupby("speed_kmh")["p1_kN"].agg(lambda x: 100 * (x.max() / x.min() - 1))
    spread_text = ", ".join(f"{spread[v]:.1f} % at {v:g} km/h" for v in BAY_SPEEDS)
    mid = (df["bay_position"] >= MID_BAY[0]) & (df["bay_position"] <= MID_BAY[1])
    late = df["cluster"] > 0
    late_mid, late_out = 100 * late[mid].mean(), 100 * late[~mid].mean()
    return f"""# P1's definition on a Monte-Carlo study

Generated by `python benchmarks/p1p2_definition.py --part monte-carlo` (do not edit by hand).
The first {n} instances of `{MC_STUDY}` (C62A at 40-120 km/h over a random dipped joint, with
random sleeper spacing, pads, ballast density, damaged fastenings and an FRA class 4 profile).
Each instance ran once; P1 of wheelset 1 is re-extracted from its full-rate force record
under each definition below and compared with the default (`vict_mc/engine/metrics.py`: the
first local maximum above P0 in 0-2 ms whose prominence is at least 5 % of the largest
prominence among them). {int(df["warned"].sum())} of the {len(df)} instances carry a warning in their status.

## How P1 moves with its definition

{chr(10).join(lines)}

"Changed": moved by more than {100 * CHANGED:g} %. The band-limited values are the force
low-pass filtered (4th-order Butterworth, zero phase) as a measurement of that bandwidth
would record it; the cut-offs are this script's choice. Data:
[`p1p2_sensitivity/definitions.csv`](p1p2_sensitivity/definitions.csv), per instance
[`p1p2_sensitivity/instances.csv`](p1p2_sensitivity/instances.csv).

![P1's time against the joint's place in its bay; P1 under other definitions](p1p2_sensitivity/p1_bay.png)

Left: the time of the peak P1 picks against where the joint lies between its two sleepers,
in the Monte-Carlo instances. Right: P1 under each alternative definition relative to the
default, one dot an instance.

## What `p1_time_ms` is

{chr(10).join(ctab)}

`p1_time_ms` is the time from the kink to the peak P1 picks. Its values fall into the clusters
above (sorted times split where they jump by more than {TIME_GAP_MS:g} ms). In the first the
force rises to a sharp contact peak a fraction of a millisecond after the kink; in the later
ones it rises to a shoulder there (a local maximum of less than 5 % of the largest prominence)
and goes on rising to a broader peak, which P1 then takes. Where the joint lies in its bay
decides which: with the joint within {MID_BAY[0]:g} of a bay's length of a sleeper, P1 is the early
peak in {100 - late_out:.1f} % of the instances; between {MID_BAY[0]:g} and {MID_BAY[1]:g} of the bay, {late_mid:.1f} %
of the instances have a later P1 (the rest of the random track, spacing, pads and profile,
decides between the two there). Data:
[`p1p2_sensitivity/p1_time_clusters.csv`](p1p2_sensitivity/p1_time_clusters.csv).

## The joint's place in its sleeper bay, alone

The same car and joint (0.02 rad) on the Table 2 track with nothing random, the joint moved
across one bay in {BAY_POINTS} steps, at {", ".join(f"{v:g}" for v in BAY_SPEEDS)} km/h:

![P1 and its time against the joint's place in its bay](p1p2_sensitivity/bay_sweep.png)

{chr(10).join(btab)}

Across the bay P1 varies by {spread_text} (largest over smallest). Data:
[`p1p2_sensitivity/bay_sweep.csv`](p1p2_sensitivity/bay_sweep.csv).
"""


if __name__ == "__main__":
    main()

"""The validation page's numbers; writes reports/validation.md (and reports/validation/: CSV, figures).

Run: ``python benchmarks/validation.py`` (a few minutes on 2 cores). Three parts:

* **Jenkins' formulas over a grid.** The C62A car (Table 2, ``Mw`` replaced) over a 0.02 rad
  dipped joint on the Table 2 track at 40-200 km/h and 1-6 t per axle: P1, P2 and the P1/P2
  crossover mass from the model, and from the formulas of Jenkins et al. (1974) evaluated
  with this model's own track and contact, identified at the joint (:func:`equivalents`).
* **Fig. 11's damaged fastenings.** The paper's ratios (rail acceleration about +30 %,
  deflection +60-70 %) against the factor on the damaged pads' stiffness, with the pads'
  damping scaled alike (the study's choice) or left intact.
* **Vehicle data.** How much the choices of docs/model.md move the results: the C62A's half
  bogie-centre distance (4.35 m, the preset, or 4.25 m, VTCM_simulation's loaded freight car),
  the China Star power car's wheel radius (0.42 m, the default, or 0.525 m).

Nothing here changes a definition of the package; every number of docs/validation.md that
comes from a run is written by this script.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.lines import Line2D
from scipy import optimize

from vict_mc.api import simulate
from vict_mc.design.study import load_study
from vict_mc.engine.batch import run_models
from vict_mc.engine.metrics import CONTACT_LOSS_LIMIT_MS, flight_at_defect, instance_metrics
from vict_mc.model.assembly import Model, assemble, hertz_stiffness, track_matrices
from vict_mc.model.irregularity import DippedJoint
from vict_mc.model.params import Case, Contact, Solver, track_preset, vehicle_preset
from vict_mc.model.track import pinned_pinned_frequency
from vict_mc.reporting import style

SPEEDS_KMH = (40.0, 60.0, 80.0, 120.0, 160.0, 200.0)
MASSES_KG = (1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0)
"""The grid: speeds [km/h] and unsprung masses per axle (``vehicle.Mw``) [kg]."""
ANGLE_RAD = 0.02
"""Total dip angle 2α of the joint (the paper's Figs. 3, 5, 7-9)."""
JOINT_M = 3.0
HALF_LENGTH_M = DippedJoint(ANGLE_RAD, JOINT_M).half_length_m
"""The dip's half-length [m] (the package's default)."""
"""The joint's place ahead of wheelset 1's start [m] (as the paper's figure set)."""
AFTER_DEFECT_M = 2.0
"""Run on past the joint [m]: the 20 ms P2 window needs 1.1 m at 200 km/h (the default 1 m is
short of it above 180 km/h)."""
PINNED_PINNED_SHARE = 0.9
"""The contact resonance f1 of the formulas is sought below this share of the rail's
pinned-pinned frequency."""
PAPER_CROSSOVER_KG = 5000.0
"""Zhai & Cai (1997), Fig. 8 at 80 km/h: P2 "exceeds that of the P1 force when the unsprung
mass is greater than 5000 kg" (per axle)."""
FIG11 = Path("studies/zhai1997/fig11_damaged_fastenings.toml")
FIG11_FACTORS = (0.01, 0.05, 0.1, 0.2, 0.3, 0.5)
"""Factors on the damaged pads' stiffness tried (the study's: 0.05)."""
FIG11_PAPER = {"rail_acc_m_s2_p0": 30.0, "rail_disp_m_p0": 65.0}
"""What the paper states [%]: "nearly a 30% increase in the rail acceleration and 60-70%
increase in the rail displacement" (Zhai & Cai 1997, section 6.3); 65 the middle of 60-70."""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("reports/validation.md"))
    args = ap.parse_args()
    out = args.out.parent / "validation"
    out.mkdir(parents=True, exist_ok=True)
    grid, eq = jenkins_grid()
    grid.to_csv(out / "jenkins_grid.csv", index=False)
    eq.to_csv(out / "jenkins_equivalents.csv", index=False)
    cross = crossovers(grid)
    cross.to_csv(out / "crossover.csv", index=False)
    _grid_figure(grid, out / "jenkins_grid")
    _difference_figure(grid, cross, out / "jenkins_difference")
    f11 = fig11_factor()
    f11.to_csv(out / "fig11_factor.csv", index=False)
    veh = vehicle_data()
    veh.to_csv(out / "vehicle_data.csv", index=False)
    args.out.write_text(_text(grid, eq, cross, f11, veh))
    print(args.out.read_text())


# --- Jenkins' formulas ---------------------------------------------------------------------


def _case(speed_kmh: float, Mw: float) -> Case:
    return Case(
        vehicle_preset("C62A", speed_kmh=speed_kmh, Mw=Mw),
        track_preset("zhai1997"),
        solver=Solver(after_defect_m=AFTER_DEFECT_M),
        irregularities=(DippedJoint(ANGLE_RAD, JOINT_M),),
    )


def jenkins_grid() -> tuple[pd.DataFrame, pd.DataFrame]:
    """The model's P1, P2 and flight over the grid, beside the formulas'; and the formulas'
    equivalent track and contact constants per unsprung mass."""
    cases = [(v, Mw, _case(v, Mw)) for v in SPEEDS_KMH for Mw in MASSES_KG]
    models = [assemble(c) for *_, c in cases]
    track = TrackAtJoint(models[0])
    G = models[0].G
    eq = pd.DataFrame([equivalents(track, G, _P0(Mw), Mw / 2) | {"Mw_kg": Mw} for Mw in MASSES_KG])
    rows = []
    for (v, Mw, _), m, raw in zip(cases, models, run_models(models), strict=True):
        met = instance_metrics(raw)
        p = m.passages[0]
        x = raw.windows[p.wheel - 1]
        x = x[~np.isnan(x)]
        flight = flight_at_defect(x, m.dt, p.travel_m / m.v, m.case.metrics, m.window_start[p.wheel - 1] * m.dt)
        t0, t_ref = m.window_start[p.wheel - 1] * m.dt, p.travel_m / m.v
        at_kink = float(x[round((t_ref - t0) / m.dt)])
        e = eq[eq["Mw_kg"] == Mw].iloc[0]
        p1, p2 = jenkins(m.P0, ANGLE_RAD, m.v, Mw / 2, e)
        rows.append({
            "speed_kmh": v, "Mw_kg": Mw, "P0_kN": m.P0 / 1e3,
            "p1_kN": met["p1_kN"], "p2_kN": met["p2_kN"], "p1_time_ms": met["p1_time_ms"],
            "flight_ms": 0.0 if flight is None else flight[1] * 1e3,
            "flight_from_ms": math.nan if flight is None else flight[0] * 1e3, "force_at_kink_kN": at_kink / 1e3,
            "jenkins_p1_kN": p1 / 1e3, "jenkins_p2_kN": p2 / 1e3,
        })  # fmt: skip
    df = pd.DataFrame(rows)
    df["flies"] = df["flight_ms"] > CONTACT_LOSS_LIMIT_MS
    df["p1_diff_pct"] = 100 * (df["p1_kN"] / df["jenkins_p1_kN"] - 1)
    df["p2_diff_pct"] = 100 * (df["p2_kN"] / df["jenkins_p2_kN"] - 1)
    return df, eq


class TrackAtJoint:
    """The model's track seen from the rail at the joint: its dynamic stiffness D(ω) = F / w,
    force F on the rail and the rail's displacement w there, from the assembled track (rail
    modes, pads, sleepers, ballast, subgrade, shear: ``track_matrices``), no vehicle."""

    def __init__(self, m: Model):
        self.M, self.C, self.K = track_matrices(m.supports, m.Y, m.omega2)
        x = m.x_w0[m.passages[0].wheel - 1] + m.passages[0].travel_m
        self.y = m.rail_mode_shapes(np.array([x]))[0]
        self.f = np.zeros(len(self.M), complex)
        self.f[: m.K] = self.y
        self.k_static = 1.0 / (self.y @ np.linalg.solve(self.K, self.f.real)[: m.K])
        tr = m.case.track
        self.f_pinned_pinned = pinned_pinned_frequency(tr.EI, tr.m, tr.spacing_m)

    def D(self, omega: float) -> complex:
        """Dynamic stiffness [N/m] at ω [rad/s]."""
        A = self.K - omega**2 * np.diag(self.M) + 1j * omega * self.C
        return 1.0 / (self.y @ np.linalg.solve(A, self.f)[: len(self.y)])


def _P0(Mw: float) -> float:
    """The C62A's static wheel load [N] with unsprung mass Mw per axle."""
    return vehicle_preset("C62A", Mw=Mw).P0


def equivalents(track: TrackAtJoint, G: float, P0: float, m_u: float) -> dict:
    """The constants of Jenkins' formulas for this model, one rail: Hertz constant G
    [m/N^(2/3)], static wheel load P0 [N], unsprung mass m_u per wheel [kg].

    * ``k_H``: the Hertz spring linearised at the static load, dP/dδ at P0 [N/m];
    * ``m_e``: the rail's effective mass at the contact resonance, |D(ω1)|/ω1² with
      ω1² = k_H (1/m_u + 1/m_e) solved together (the mass whose impedance has the magnitude
      of the track's there), below the rail's pinned-pinned resonance;
    * ``k_t``: the track's static stiffness at the joint; ``m_t``, ``c_t``: its mass and
      damping at the P2 frequency, (k_t - Re D(ω2))/ω2² and Im D(ω2)/ω2 with
      ω2² = k_t / (m_u + m_t) solved together.

    Frequencies in Hz (``f1_hz``, ``f2_hz``). The identification is this script's; Jenkins et
    al. fitted their constants to British track.
    """
    k_H = hertz_stiffness(G, P0)

    def w1(m_e: float) -> float:
        return math.sqrt(k_H * (1 / m_u + 1 / m_e))

    def w2(m_t: float) -> float:
        return math.sqrt(track.k_static / (m_u + m_t))

    # below the pinned-pinned resonance, near which |D| dips and the equation has a spurious root
    w_top = PINNED_PINNED_SHARE * 2 * math.pi * track.f_pinned_pinned
    m_lo = 1 / (w_top**2 / k_H - 1 / m_u)
    m_e = optimize.brentq(lambda m: abs(track.D(w1(m))) / w1(m) ** 2 - m, m_lo, 1e4, xtol=1e-6)
    m_t = optimize.brentq(lambda m: (track.k_static - track.D(w2(m)).real) / w2(m) ** 2 - m, 200.0, 1e5, xtol=1e-4)
    d = track.D(w2(m_t))
    return {"k_H_N_m": k_H, "m_e_kg": m_e, "f1_hz": w1(m_e) / (2 * math.pi), "k_t_N_m": track.k_static,
            "m_t_kg": m_t, "c_t_N_s_m": d.imag / w2(m_t), "f2_hz": w2(m_t) / (2 * math.pi)}  # fmt: skip


def jenkins(P0: float, angle: float, v: float, m_u: float, e) -> tuple[float, float]:
    """(P1, P2) [N] of Jenkins et al. (1974) at a dip of total angle ``angle`` [rad], speed v
    [m/s], unsprung mass m_u per wheel [kg], static wheel load P0 [N], constants ``e``
    (:func:`equivalents`), in the form the track literature quotes them:

        P1 = P0 + 2α v sqrt(k_H m_e / (1 + m_e/m_u))
        P2 = P0 + 2α v sqrt(m_u/(m_u + m_t)) (1 - π c_t / (4 sqrt(k_t (m_u + m_t)))) sqrt(k_t m_u)

    P1: the wheel and the rail's effective mass bouncing on the linear contact spring; P2: the
    wheel and the track mass moving together on the track's spring, the damping taken off to
    first order over a quarter period."""
    dv = angle * v  # 2α v: the change of the wheel's vertical speed at the kink
    p1 = P0 + dv * math.sqrt(e["k_H_N_m"] * e["m_e_kg"] / (1 + e["m_e_kg"] / m_u))
    m = m_u + e["m_t_kg"]
    damping = 1 - math.pi * e["c_t_N_s_m"] / (4 * math.sqrt(e["k_t_N_m"] * m))
    p2 = P0 + dv * math.sqrt(m_u / m) * damping * math.sqrt(e["k_t_N_m"] * m_u)
    return p1, p2


def crossovers(grid: pd.DataFrame) -> pd.DataFrame:
    """The unsprung mass per axle [kg] at which P2 reaches P1: the model's per speed (linear
    interpolation between grid masses; NaN if it does not cross), and the formulas' (which
    does not depend on the speed: both rises are proportional to 2α v)."""
    rows = []
    for v, d in grid.groupby("speed_kmh"):
        d = d.sort_values("Mw_kg")
        gap = (d["p2_kN"] - d["p1_kN"]).to_numpy()
        k = np.flatnonzero((gap[:-1] < 0) & (gap[1:] >= 0))
        mw = d["Mw_kg"].to_numpy()
        cross = (
            math.nan if not k.size else mw[k[0]] + (mw[k[0] + 1] - mw[k[0]]) * -gap[k[0]] / (gap[k[0] + 1] - gap[k[0]])
        )
        rows.append({"speed_kmh": v, "model_crossover_kg": cross})
    out = pd.DataFrame(rows)
    out["jenkins_crossover_kg"] = _formula_crossover()
    return out


def _formula_crossover() -> float:
    """Where the formulas' P2 reaches their P1 (their constants identified at each mass)."""
    m = assemble(_case(80.0, MASSES_KG[0]))
    track = TrackAtJoint(m)

    def gap(Mw: float) -> float:
        e = equivalents(track, m.G, _P0(Mw), Mw / 2)
        p1, p2 = jenkins(_P0(Mw), ANGLE_RAD, m.v, Mw / 2, e)
        return p2 - p1

    lo, hi = MASSES_KG[0], 2 * MASSES_KG[-1]  # the grid's masses, and as far again
    return optimize.brentq(gap, lo, hi, xtol=1.0) if gap(lo) < 0 < gap(hi) else math.nan


def _grid_figure(df: pd.DataFrame, stem: Path) -> None:
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.36, ncols=2, sharey=True) as (fig, axes):
        for ax, col in zip(axes, ("p1", "p2"), strict=True):
            for k, (v, d) in enumerate(df.groupby("speed_kmh")):
                c = style.OKABE_ITO[k % 8]
                ax.plot(d["Mw_kg"] / 1e3, d[f"jenkins_{col}_kN"], "--", color=c, lw=0.8)
                ax.plot(d["Mw_kg"] / 1e3, d[f"{col}_kN"], "-", color=c, label=f"{v:g} km/h")
                fly, keep = d[d["flies"]], d[~d["flies"]]
                ax.plot(keep["Mw_kg"] / 1e3, keep[f"{col}_kN"], "o", color=c)
                ax.plot(fly["Mw_kg"] / 1e3, fly[f"{col}_kN"], "o", mfc="white", color=c)
            ax.set_xlabel("unsprung mass per axle [t]")
            ax.set_title(f"{col.upper()}: the model (solid), Jenkins' formulas (dashed)")
        axes[0].set_ylabel("force [kN]")
        handles, names = axes[0].get_legend_handles_labels()
        styles = [Line2D([], [], color="k", ls="--", lw=0.8), Line2D([], [], color="k", ls="None", marker="o")]
        axes[0].legend([*handles, *styles], [*names, "Jenkins' formulas", "the model's cases"], ncols=2)
        axes[1].text(0.97, 0.04, "hollow: the wheel flies over the dip", transform=axes[1].transAxes, fontsize=6,
                     ha="right")  # fmt: skip
        style.save(fig, stem)


def _difference_figure(df: pd.DataFrame, cross: pd.DataFrame, stem: Path) -> None:
    with style.figure(width=style.DOUBLE_COLUMN, aspect=0.33, ncols=3) as (fig, (a, b, c)):
        for ax, col in ((a, "p1"), (b, "p2")):
            for k, (v, d) in enumerate(df.groupby("speed_kmh")):
                col_ = style.OKABE_ITO[k % 8]
                ax.plot(d["Mw_kg"] / 1e3, d[f"{col}_diff_pct"], "-", color=col_, label=f"{v:g} km/h")
                ax.plot(d[~d["flies"]]["Mw_kg"] / 1e3, d[~d["flies"]][f"{col}_diff_pct"], "o", color=col_)
                ax.plot(d[d["flies"]]["Mw_kg"] / 1e3, d[d["flies"]][f"{col}_diff_pct"], "o", mfc="white", color=col_)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_xlabel("unsprung mass per axle [t]")
            ax.set_ylabel(f"{col.upper()}: model / formula - 1 [%]")
        handles, names = a.get_legend_handles_labels()
        case = Line2D([], [], color="k", ls="None", marker="o")
        a.legend([*handles, case], [*names, "the model's cases"], ncols=2, fontsize=6)
        c.plot(cross["speed_kmh"], cross["model_crossover_kg"] / 1e3, "o-", label="the model")
        c.axhline(cross["jenkins_crossover_kg"].iloc[0] / 1e3, ls="--", color="k", lw=0.8, label="Jenkins' formulas")
        c.plot([80.0], [PAPER_CROSSOVER_KG / 1e3], "*", color=style.OKABE_ITO[1], ms=7, label="the paper (Fig. 8)")
        c.set_xlabel("speed [km/h]")
        c.set_ylabel("P2 = P1 at unsprung mass [t]")
        c.set_ylim(0, 1.15 * PAPER_CROSSOVER_KG / 1e3)
        c.legend(loc="lower right")
        b.text(0.03, 0.04, "hollow: the wheel flies over the dip", transform=b.transAxes, fontsize=6)
        style.save(fig, stem)


# --- Fig. 11: the damaged pads -------------------------------------------------------------


def fig11_factor() -> pd.DataFrame:
    """Peak rail acceleration and deflection at the middle damaged fastening against the
    intact track, per stiffness factor, with the damping factor the same or 1."""
    base = load_study(FIG11)
    window = base.report["window_ms"]
    intact = _fig11_peaks(simulate(base, 0, full_rate=False).histories, window)
    rows = []
    for f in FIG11_FACTORS:
        for damping in ("scaled alike", "intact"):
            sets = [f"track.damaged_fastenings.stiffness_factor={f}"]
            sets += ["track.damaged_fastenings.damping_factor=1.0"] if damping == "intact" else []
            peaks = _fig11_peaks(simulate(load_study(FIG11, sets), 1, full_rate=False).histories, window)
            rows.append({"stiffness_factor": f, "pad_damping": damping}
                        | {f"{ch}_pct": 100 * (peaks[ch] / intact[ch] - 1) for ch in FIG11_PAPER})  # fmt: skip
    return pd.DataFrame(rows)


def _fig11_peaks(hist: pd.DataFrame, window_ms) -> dict[str, float]:
    """Each channel's largest value in the study's window (as the figure set's ``ratio``)."""
    t = hist["t_s"].to_numpy() * 1e3
    keep = (t >= window_ms[0]) & (t <= window_ms[1])
    return {ch: float(np.max(hist[ch].to_numpy()[keep])) for ch in FIG11_PAPER}


def _brackets(f11: pd.DataFrame) -> str:
    """Between which tried factors (pads' damping scaled alike) each of the paper's numbers lies."""
    d = f11[f11["pad_damping"] == "scaled alike"].sort_values("stiffness_factor")
    parts = []
    for ch, words in (("rail_acc_m_s2_p0", "rail acceleration"), ("rail_disp_m_p0", "rail deflection")):
        f, v = d["stiffness_factor"].to_numpy(), d[f"{ch}_pct"].to_numpy()
        k = np.flatnonzero((v[:-1] >= FIG11_PAPER[ch]) & (v[1:] < FIG11_PAPER[ch]))
        where = f"between the factors {f[k[0]]:g} and {f[k[0] + 1]:g}" if k.size else "outside the factors tried"
        parts.append(f"the paper's {words} (+{FIG11_PAPER[ch]:g} %) lies {where}")
    return "With the damping scaled alike, " + "; ".join(parts) + "."


# --- Vehicle data --------------------------------------------------------------------------


def vehicle_data() -> pd.DataFrame:
    """Each wheel's P1 and P2 and the car body's peak acceleration under the two values of a
    choice: the C62A's lc at 80 km/h (all four wheelsets over the joint), the China Star's
    wheel radius at 200 km/h over a 0.01 rad joint."""
    c62a = Case(vehicle_preset("C62A"), track_preset("zhai1997"),
                solver=Solver(run_distance_m=JOINT_M + 2 * (4.35 + 0.875) + AFTER_DEFECT_M),
                irregularities=(DippedJoint(ANGLE_RAD, JOINT_M),))  # fmt: skip
    star = Case(vehicle_preset("ChinaStar"), track_preset("zhai1997"), solver=Solver(after_defect_m=AFTER_DEFECT_M),
                irregularities=(DippedJoint(0.01, JOINT_M),))  # fmt: skip
    variants = [
        ("C62A", "lc = 4.35 m (preset)", c62a),
        ("C62A", "lc = 4.25 m (VTCM_simulation)", dataclasses.replace(c62a, vehicle=vehicle_preset("C62A", lc=4.25))),
        ("ChinaStar", "R = 0.42 m (contact default)", star),
        ("ChinaStar", "R = 0.525 m (VTCM_simulation)", dataclasses.replace(star, contact=Contact(R=0.525))),
    ]
    models = [assemble(c) for *_, c in variants]  # the joint in the same place of its bay whatever lc (track datum)
    rows = []
    for (car, choice, _), raw in zip(variants, run_models(models), strict=True):
        met = instance_metrics(raw)
        keep = [k for k in met if k.startswith(("p1_w", "p2_w")) and math.isfinite(met[k])]
        rows.append({"vehicle": car, "choice": choice, "carbody_accel_max_g": met["carbody_accel_max_g"]}
                    | {k: met[k] for k in keep})  # fmt: skip
    return pd.DataFrame(rows)


# --- The report ----------------------------------------------------------------------------


def _text(grid: pd.DataFrame, eq: pd.DataFrame, cross: pd.DataFrame, f11: pd.DataFrame, veh: pd.DataFrame) -> str:
    keep, fly = grid[~grid["flies"]], grid[grid["flies"]]

    def span(d: pd.DataFrame, col: str) -> str:
        return f"{d[col].min():+.0f} % to {d[col].max():+.0f} %" if len(d) else "none"

    eq_rows = ["| Mw [t] | k_H [GN/m] | m_e [kg] | f1 [Hz] | k_t [MN/m] | m_t [kg] | c_t [kN s/m] | f2 [Hz] |",
               "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in eq.itertuples():
        eq_rows.append(
            f"| {r.Mw_kg / 1e3:g} | {r.k_H_N_m / 1e9:.3f} | {r.m_e_kg:.1f} | {r.f1_hz:.0f} | "
            f"{r.k_t_N_m / 1e6:.1f} | {r.m_t_kg:.0f} | {r.c_t_N_s_m / 1e3:.1f} | {r.f2_hz:.1f} |"
        )
    g_rows = ["| speed [km/h] | Mw [t] | P0 | at the kink | P1 model | P1 formula | diff | P2 model | P2 formula "
              "| diff | flight [ms] |", "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in grid.itertuples():
        flight = f"**{r.flight_ms:.2f}** from {r.flight_from_ms:+.2f}" if r.flies else f"{r.flight_ms:.2f}"
        g_rows.append(f"| {r.speed_kmh:g} | {r.Mw_kg / 1e3:g} | {r.P0_kN:.1f} | {r.force_at_kink_kN:.1f} | "
                      f"{r.p1_kN:.1f} | {r.jenkins_p1_kN:.1f} | "
                      f"{r.p1_diff_pct:+.1f} % | {r.p2_kN:.1f} | {r.jenkins_p2_kN:.1f} | {r.p2_diff_pct:+.1f} % | "
                      f"{flight} |")  # fmt: skip
    c_rows = ["| speed [km/h] | the model's crossover [t] |", "|---|---|"]
    for r in cross.itertuples():
        c_rows.append(f"| {r.speed_kmh:g} | {r.model_crossover_kg / 1e3:.2f} |")
    f_rows = ["| stiffness factor | pads' damping | rail acceleration | rail deflection |", "|---|---|---|---|"]
    for r in f11.itertuples():
        f_rows.append(f"| {r.stiffness_factor:g} | {r.pad_damping} | {r.rail_acc_m_s2_p0_pct:+.0f} % | "
                      f"{r.rail_disp_m_p0_pct:+.0f} % |")  # fmt: skip
    wheels = [c for c in veh.columns if c.startswith(("p1_w", "p2_w"))]
    v_rows = ["| vehicle | choice | " + " | ".join(f"{c.removesuffix('_kN')} [kN]" for c in wheels)
              + " | car body [g] |", "|---|---|" + "---|" * (len(wheels) + 1)]  # fmt: skip
    for r in veh.to_dict("records"):
        cells = " | ".join("" if pd.isna(r.get(c)) else f"{r[c]:.1f}" for c in wheels)
        v_rows.append(f"| {r['vehicle']} | {r['choice']} | {cells} | {r['carbody_accel_max_g']:.4f} |")
    jc = cross["jenkins_crossover_kg"].iloc[0]
    at_kink = f"{keep['force_at_kink_kN'].min():.0f} to {keep['force_at_kink_kN'].max():.0f}"
    p0 = f"{grid['P0_kN'].min():.0f} to {grid['P0_kN'].max():.0f}"
    nl = chr(10)
    return f"""# Validation: Jenkins' formulas, Fig. 11's damaged pads, vehicle data

Generated by `python benchmarks/validation.py` (do not edit by hand).

## P1 and P2 against Jenkins' formulas

The C62A car (Table 2, its unsprung mass per axle `Mw` replaced) over a {ANGLE_RAD:g} rad dipped
joint (sharp, half-length {HALF_LENGTH_M:g} m) on the Table 2 track, the joint {JOINT_M:g} m ahead of wheelset 1,
run on {AFTER_DEFECT_M:g} m past it; P1 and P2 of wheelset 1 as `vict_mc/engine/metrics.py` defines
them. Beside them, the formulas of Jenkins et al. (1974) for one wheel (m_u = Mw/2, this
model's P0), in the form the track literature quotes:

    P1 = P0 + 2α v sqrt(k_H m_e / (1 + m_e/m_u))
    P2 = P0 + 2α v sqrt(m_u/(m_u + m_t)) (1 - π c_t / (4 sqrt(k_t (m_u + m_t)))) sqrt(k_t m_u)

with this model's own contact and track in place of Jenkins' British constants, identified at
the joint (`equivalents` in the script): k_H the Hertz spring linearised at P0; m_e the
rail's effective mass at the contact resonance f1 (the magnitude of the track's dynamic
stiffness over ω²); k_t the track's static stiffness; m_t and c_t its mass and damping at the
P2 frequency f2 (the real and imaginary parts of the dynamic stiffness there):

{nl.join(eq_rows)}

![P1 and P2 against the unsprung mass](validation/jenkins_grid.png)

P1 (left) and P2 (right) against the unsprung mass per axle, one colour a speed; solid: the
model, dashed: the formulas. Hollow markers: the wheel is off the rail for more than
{CONTACT_LOSS_LIMIT_MS:g} ms in a loss that overlaps the P1 window or spans the P2 window's start
(it flies over the dip, and what is measured follows its landing).

![Difference from the formulas, and the crossover mass](validation/jenkins_difference.png)

Left and middle: the model's P1 and P2 over the formulas', less one. Right: the unsprung
mass at which P2 reaches P1, the model's per speed against the formulas' (one value: both
rises are proportional to 2α v).

- P1 differs from the formulas by {span(keep, "p1_diff_pct")} where the wheel keeps contact
  ({len(keep)} cases), by {span(fly, "p1_diff_pct")} where it flies ({len(fly)} cases).
- P2 differs by {span(keep, "p2_diff_pct")} where it keeps contact, {span(fly, "p2_diff_pct")} where it flies.
- Where it keeps contact, the wheel reaches the kink carrying {at_kink} kN (P0: {p0} kN); the
  dip's entry, {HALF_LENGTH_M:g} m before the kink, has already set it bouncing; the formulas
  assume it arrives at P0.
- The formulas' crossover is {jc / 1e3:.2f} t; the model's runs from {cross["model_crossover_kg"].min() / 1e3:.2f} t to
  {cross["model_crossover_kg"].max() / 1e3:.2f} t over the speeds:

{nl.join(c_rows)}

{nl.join(g_rows)}

Forces in kN; "at the kink": wheelset 1's force when it reaches the kink. Flight: the
longest loss of contact of wheelset 1 that overlaps the P1 window or spans the P2
window's start, and when it began after the kink [ms] (negative: before it); bold where it is over
{CONTACT_LOSS_LIMIT_MS:g} ms. Data: [`validation/jenkins_grid.csv`](validation/jenkins_grid.csv),
[`validation/jenkins_equivalents.csv`](validation/jenkins_equivalents.csv),
[`validation/crossover.csv`](validation/crossover.csv).

## Fig. 11: the factor on the damaged pads

`{FIG11}` (three damaged fastenings, 80 km/h, smooth rail, histories at the middle one), the
peaks in its window against the intact track, with the factor on the damaged pads' stiffness
varied and their damping scaled alike (the study) or left intact. The paper states about
+{FIG11_PAPER["rail_acc_m_s2_p0"]:g} % and +60-70 %; it gives no factor ("assigning small stiffness
values to the corresponding spring elements").

{nl.join(f_rows)}

{_brackets(f11)} Data: [`validation/fig11_factor.csv`](validation/fig11_factor.csv).

## Vehicle data: how much the unsourced choices move the results

The C62A at 80 km/h over the {ANGLE_RAD:g} rad joint, run until all four wheelsets have passed it;
the China Star power car at 200 km/h over a 0.01 rad joint. Each variant's joint lies at the
same place in its sleeper bay (defects are placed in track coordinates from a sleeper of the
grid, docs/model.md), so what moves P1 is the choice alone, not where the joint falls
(reports/p1p2_sensitivity.md).

{nl.join(v_rows)}

Data: [`validation/vehicle_data.csv`](validation/vehicle_data.csv).
"""


if __name__ == "__main__":
    main()

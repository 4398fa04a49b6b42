"""The quick-look figures of the API (Simulation.plot, Run.plot, Run.plot_along_rail): what each
draws, read back from the Figure: its lines, labels and marked points."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from test_montecarlo import study_file

import vict_mc as vm
from vict_mc.errors import RunError
from vict_mc.reporting import style

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sim():
    return vm.simulate(vm.load_study(ROOT / "studies" / "quickstart.toml"), instance=1)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plots")
    vm.run(vm.load_study(study_file(tmp, n=8)), out=tmp / "run")
    return vm.open_run(tmp / "run")


def lines(ax) -> dict[str, object]:
    return {line.get_label(): line for line in ax.get_lines()}


def test_a_simulation_plot_draws_every_wheel_and_marks_p1_on_its_force_and_p2_on_the_filtered_force(sim):
    fig = sim.plot()
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    drawn = lines(ax)
    t = sim.histories["t_s"].to_numpy() * 1e3  # drawn in ms, as every history
    for k in (1, 2, 3, 4):
        np.testing.assert_array_equal(drawn[f"wheelset {k}"].get_ydata(), sim.histories[f"force_w{k}_kN"])
    m = sim.metrics
    (p1,) = [line for name, line in drawn.items() if name.startswith("P1 = ")]
    (p2,) = [line for name, line in drawn.items() if name.startswith("P2 = ")]
    assert p1.get_ydata()[0] == m["p1_kN"] and p2.get_ydata()[0] == m["p2_kN"]
    force = sim.histories[f"force_w{m['impact_wheel']}_kN"].to_numpy()
    # P1 is a sample of the force: at its marked time the curve passes through it
    assert np.interp(p1.get_xdata()[0], t, force) == pytest.approx(m["p1_kN"], rel=1e-3)
    (slow,) = [line for name, line in drawn.items() if "low-passed at 100 Hz" in name]
    assert np.interp(p2.get_xdata()[0], t, slow.get_ydata()) == pytest.approx(m["p2_kN"], rel=0.01)
    assert ax.get_xlabel() == "time [ms]" and ax.get_ylabel() == "wheel/rail force [kN]"
    assert p1.get_color() == style.color("p1_kN") and p2.get_color() == style.color("p2_kN")


def test_a_simulation_without_histories_is_refused_in_one_line(sim):
    empty = vm.Simulation(0, "invalid: track.Kp: expected > 0", {}, pd.DataFrame(), pd.DataFrame())
    with pytest.raises(RunError, match="instance 0 has no histories to plot"):
        empty.plot()


def test_a_run_plot_draws_the_ok_instances_distribution_and_their_exceedance(run):
    table = run.instances
    fig = run.plot("p2_kN")
    dens, exc = fig.axes
    assert dens.get_xlabel() == exc.get_xlabel() == style.label("p2_kN") == "P2 force [kN]"
    assert exc.get_yscale() == "log" and exc.get_ylabel() == "exceedance probability per instance [–]"
    ok = np.sort(table.loc[table["status"] == "ok", "p2_kN"].to_numpy(float))
    assert fig._suptitle.get_text().startswith(f"{len(ok)} of {len(table)} instances")
    curve = lines(exc)["P(P2 force > level)"]
    levels, p = curve.get_xdata(), curve.get_ydata()
    np.testing.assert_array_equal(levels, ok[:-1])  # every level below the largest, where P > 0
    np.testing.assert_allclose(p, (len(ok) - np.arange(1, len(ok))) / len(ok))
    assert sum(patch.get_height() * patch.get_width() for patch in dens.patches) == pytest.approx(1.0)


def test_a_run_plot_of_an_unknown_metric_names_it(run):
    with pytest.raises(KeyError, match=r"'p3_kN' is not a column of instances\.parquet"):
        run.plot("p3_kN")


def test_plot_along_rail_draws_each_sleepers_median_and_quantile_against_position(run):
    sup = run.supports
    fig = run.plot_along_rail(["rail_seat_force_max_kN", "ballast_force_max_kN"], quantiles=(0.5, 0.9))
    top, bottom = fig.axes
    assert top.get_ylabel() == "peak rail-seat force [kN]" and bottom.get_ylabel() == "peak ballast force [kN]"
    assert bottom.get_xlabel() == "position along the rail [m]"
    by = sup.groupby("sleeper")
    for ax, column in ((top, "rail_seat_force_max_kN"), (bottom, "ballast_force_max_kN")):
        drawn = lines(ax)
        assert set(drawn) == {"median", "q0.9"}
        np.testing.assert_array_equal(drawn["median"].get_xdata(), by["x_m"].median())
        np.testing.assert_allclose(drawn["median"].get_ydata(), by[column].median(), rtol=1e-12)
        np.testing.assert_array_equal(drawn["q0.9"].get_ydata(), by[column].quantile(0.9))
    assert sup["instance"].nunique() == 8 and "across 8 instances" in top.get_title()
    with pytest.raises(KeyError, match=r"'no_such_kN' is not a column of supports\.parquet"):
        run.plot_along_rail(["no_such_kN"])

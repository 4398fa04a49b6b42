"""The committed reports are what the commands make (spot check on one figure's data)."""

import shutil
from pathlib import Path

import pandas as pd
import pytest

from vict_mc.reporting.figures import figure_set

ROOT = Path(__file__).resolve().parents[1]


def test_committed_zhai1997_fig05_matches_a_fresh_run(tmp_path):
    committed = ROOT / "reports" / "zhai1997" / "fig05-p2-speed.csv"
    if not committed.exists():
        pytest.skip("reports/zhai1997 not generated in this checkout")
    folder = tmp_path / "studies"
    folder.mkdir()
    shutil.copy(ROOT / "studies" / "zhai1997" / "fig05_p2_speed.toml", folder)
    figure_set(folder, tmp_path / "out", progress=lambda s: None)
    fresh = pd.read_csv(tmp_path / "out" / "fig05-p2-speed.csv")
    # rtol: last-bit differences of fast-math vector code across CPU types, nothing more
    pd.testing.assert_frame_equal(fresh, pd.read_csv(committed), rtol=1e-9)


def _committed_figures() -> list[Path]:
    """Every figure of a committed report and figure set (not of the runs behind them)."""
    reports = ROOT / "reports"
    return sorted(p for p in reports.glob("*/*.png") if "runs" not in p.parts)


def test_every_committed_figure_passes_the_figure_check():
    """Each committed figure records what it shows (vict_mc.reporting.style.save), and that
    passes the figure check: axes labelled with units, no raw key, a legend where lines need
    one, P1 and P2 in their colours. Regenerate the reports (reports/make_all.sh) after a change."""
    from vict_mc.reporting import figcheck

    figures = _committed_figures()
    assert len(figures) > 20
    problems = [p for png in figures for p in figcheck.check_file(png)]
    assert not problems, "\n".join(problems[:40])

"""The table of metrics (vict_mc/engine/metric_table.py) is the one place a metric is named: the
kernel's slots, their start values, batch.Peaks, the columns, the units metadata and the axis
labels all follow from it."""

import dataclasses
import json

import numpy as np
import pytest

from vict_mc.engine import layout as L
from vict_mc.engine import metric_table as mt
from vict_mc.engine import metrics
from vict_mc.engine.batch import Peaks
from vict_mc.model.params import G_ACC
from vict_mc.reporting import style
from vict_mc.running import results


def test_every_column_is_named_once_a_table_and_ends_in_its_unit():
    for kind in (mt.INSTANCE, mt.WHEEL, mt.SLEEPER):
        columns = [s.column for s in mt.metric_specs(kind)]
        assert len(columns) == len(set(columns)), kind
    for spec in mt.METRICS:
        assert spec.unit in mt.UNITS and (not spec.unit or spec.column.endswith("_" + spec.unit)), spec.column
        assert spec.label and spec.doc, spec.column


def test_the_kernels_met_slots_their_start_values_and_peaks_come_from_the_table():
    kept = [s for s in mt.METRICS if s.where == "met" and s.start is not None]
    slots = dict(L.MET_SLOTS)
    for spec in kept:
        assert slots[spec.slot] == (4 if spec.over == "wheels" else 1), spec.column
        assert L.MET_START[spec.slot] == spec.start
    # the kernel's own slots around the metrics', per-wheel slots first: met's layout as before the table
    assert [name for name, _ in L.MET_SLOTS] == ["force", "loss_steps", "force_max", "force_min",
        "wheelset_acc_max", "rail_acc_max", "sleeper_acc_max", "ballast_acc_max", "rail_deflection_max",
        "pad_force_max", "ballast_force_max", "subgrade_force_max", "carbody_acc_max", "failed_step"]  # fmt: skip
    assert [f.name for f in dataclasses.fields(Peaks)] == [name for name, _ in L.MET_SLOTS]
    assert L.MET_START["force_min"] == mt.BIG and L.MET_START["rail_deflection_max"] == -mt.BIG


def test_the_sleeper_rows_and_their_start_values_are_the_sleeper_metrics_of_the_table():
    specs = mt.metric_specs(mt.SLEEPER)
    assert tuple(s.slot for s in specs) == L.SLEEPER_PEAKS and tuple(s.start for s in specs) == L.SLEEPER_START
    assert tuple(s.column for s in specs) == metrics.SLEEPER_COLUMNS
    assert L.SLEEPER_START[L.SX_AS] == 0.0  # the acceleration's is a magnitude's maximum


def test_the_columns_are_the_tables_with_each_wheels_wheel_by_wheel():
    cols = mt.metric_columns(8)
    assert cols[: cols.index("p1_w1_kN")] == ("p1_kN", "p2_kN", "p1_time_ms", "p2_time_ms", "impact_wheel",
                                               "impact_passages", "p1_landing", "p1_max_kN", "p2_max_kN")  # fmt: skip
    i = cols.index("p1_w1_kN")
    assert cols[i : i + 16] == mt.wheel_columns(8) and cols[i + 3] == "p2_w2_kN"
    assert mt.metric_columns(4) == metrics.METRIC_COLUMNS
    assert set(metrics.SUMMARY_METRICS) == {s.column for s in mt.metric_specs(mt.INSTANCE)} - set(mt.LABELS)


@pytest.mark.parametrize("column", ["p2_kN", "p2_w7_kN", "p1_time_ms", "rail_seat_force_max_kN", "contact_loss_ms"])
def test_a_metrics_axis_label_and_parquet_unit_are_its_entrys(column):
    spec = mt.metric_spec(column)
    assert style.label(column) == f"{spec.label_of(column)} [{spec.unit}]"
    assert json.loads(results.units_json([column, "dt_s", "vehicle.speed_kmh"])) == {column: spec.unit, "dt_s": "s"}
    assert style.label("p2_w7_kN") == "P2 force, wheelset 7 [kN]"


def test_a_column_of_both_tables_is_the_instances_unless_asked_for_the_sleepers():
    assert mt.metric_spec("rail_seat_force_max_kN").kind == mt.INSTANCE
    assert mt.metric_spec("rail_seat_force_max_kN", mt.SLEEPER).kind == mt.SLEEPER
    assert mt.metric_spec("vehicle.speed_kmh") is None and mt.metric_spec("p2_wx_kN") is None


def test_each_columns_conversion_is_its_units():
    x = np.array([1234.5, -0.25])
    assert np.array_equal(mt.metric_spec("p2_kN").to_column(x), x / 1e3)
    assert np.array_equal(mt.metric_spec("sleeper_accel_max_g", mt.SLEEPER).to_column(x), x / G_ACC)
    assert np.array_equal(mt.metric_spec("rail_deflection_max_mm").to_column(x), x * 1e3)


def test_only_a_post_processing_metric_can_be_added_at_run_time():
    def none(raw):
        return 0.0

    with pytest.raises(ValueError, match="a kernel metric is an entry of METRICS"):
        mt.register_metric(mt.MetricSpec("bogie_accel_max_g", "peak bogie acceleration", "g",
                                         kernel="met.bogie_acc_max", start=0.0))  # fmt: skip
    with pytest.raises(ValueError, match="ends in its unit"):
        mt.register_metric(mt.MetricSpec("force_range", "force range", "kN", compute=none))
    with pytest.raises(ValueError, match="already a metric column"):
        mt.register_metric(mt.MetricSpec("p2_kN", "P2 again", "kN", compute=none))
    assert mt.registered() == ()

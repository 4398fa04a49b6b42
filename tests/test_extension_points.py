"""The worked examples of docs/architecture.md, done from outside the package: a metric and an
irregularity kind added through their one home (the table of metrics, the registry of kinds)
and run through the study and the engine, with no file of the package touched."""

import json
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import vict_mc as vm
from vict_mc.design.study import StudyError
from vict_mc.engine import metric_table
from vict_mc.model import kinds
from vict_mc.model.irregularity import TrackIrregularity
from vict_mc.model.params import require
from vict_mc.reporting import style
from vict_mc.running import chunks, provenance
from vict_mc.running.results import metadata

# --- a metric: the swing of the wheel/rail force, computed after the run -----------------------


def force_range(raw) -> float:
    """The largest minus the smallest contact force of any wheel [N]."""
    return raw.peaks.force_max - raw.peaks.force_min


FORCE_RANGE = metric_table.MetricSpec(
    "force_range_kN", "wheel/rail force range", "kN", compute=force_range,
    doc="The largest minus the smallest wheel/rail force of any wheel over the run.",
)  # fmt: skip


@pytest.fixture
def force_range_metric():
    metric_table.register_metric(FORCE_RANGE)
    yield FORCE_RANGE
    metric_table.unregister_metric(FORCE_RANGE.column)


# --- an irregularity kind: a hollow in the rail head (a worn weld, a squat) --------------------


@dataclass(frozen=True)
class Hollow(TrackIrregularity):
    """A hollow in the rail head, a raised cosine of depth d and length L centred at position_m."""

    depth_m: float
    """Depth d at the centre [m] (positive: the rail lower)."""
    position_m: float
    """Centre, ahead of wheelset 1's start [m]."""
    length_m: float = 0.1
    """Length L [m]."""

    kind: ClassVar[str] = "hollow"
    discrete: ClassVar[bool] = True

    def __post_init__(self) -> None:
        require(0 < self.depth_m < 0.01, "irregularity.hollow.depth_m", f"expected 0 < d < 10 mm, got {self.depth_m}")
        require(self.length_m > 0, "irregularity.hollow.length_m", "expected > 0")

    @property
    def reference_m(self) -> float:
        """The hollow's lowest point, where the rail starts to rise under the wheel [m]."""
        return self.position_m

    def track_z0(self, s: np.ndarray) -> np.ndarray:
        u = np.asarray(s, float) - self.position_m
        inside = np.abs(u) < self.length_m / 2
        return np.where(inside, 0.5 * self.depth_m * (1 + np.cos(2 * math.pi * u / self.length_m)), 0.0)

    def track_breakpoints(self) -> list[float]:
        return [self.position_m - self.length_m / 2, self.position_m + self.length_m / 2]


@pytest.fixture
def hollow_kind(monkeypatch):
    monkeypatch.setattr(kinds, "KINDS", dict(kinds.KINDS))  # this test's registry
    return kinds.register_kind(Hollow)


def study(irregularity: dict, instances: int = 2) -> dict:
    return {
        "study": {"name": "toy", "seed": 3, "instances": instances},
        "vehicle": {"preset": "C62A", "speed_kmh": {"dist": "uniform", "low": 60.0, "high": 100.0}},
        "track": {"preset": "zhai1997"},
        "solver": {"margin_m": 3.0, "after_defect_m": 0.6},
        "irregularity": [irregularity],
    }


DIP = {"kind": "dipped_joint", "angle_rad": 0.02, "position_m": 1.0}


def test_a_registered_metric_is_a_column_with_its_unit_label_and_fingerprint(force_range_metric, tmp_path):
    table = vm.run(vm.Study.from_dict(study(DIP)), out=tmp_path / "run")
    expected = table["force_max_kN"] - table["force_min_kN"]
    np.testing.assert_allclose(table["force_range_kN"], expected, rtol=1e-12)
    assert (table["force_range_kN"] > 50).all()  # the dipped joint's impact swings the force
    units = json.loads(metadata(next((tmp_path / "run" / "instances.parquet").glob("part-*")))["units"])
    assert units["force_range_kN"] == "kN" and style.label("force_range_kN") == "wheel/rail force range [kN]"
    assert "force_range_kN=test_extension_points.force_range" in provenance.fingerprint()["metrics"]
    assert "force_range_kN" in metric_table.summary_metrics()


def test_without_the_registration_the_column_and_its_fingerprint_are_gone():
    assert metric_table.metric_spec("force_range_kN") is None and "metrics" not in provenance.fingerprint()


def test_a_registered_kind_is_validated_realised_and_run_through_the_engine(hollow_kind):
    """The hollow is under every wheel as its track_z0 says, and the engine measures P1 and P2
    from where the wheel reaches its lowest point (its reference point)."""
    toy = vm.Study.from_dict(study({"kind": "hollow", "depth_m": 5e-4, "position_m": 1.2}))
    model = chunks.build(toy, 0).model
    (hollow,) = model.case.irregularities
    travel = model.v * np.arange(model.n_steps + 1) * model.dt  # as the assembly takes it
    assert isinstance(hollow, Hollow) and np.array_equal(model.z0[0], hollow.track_z0(travel))
    assert [p.travel_m for p in model.passages] == [hollow.reference_m]  # wheelset 1 alone within the run
    sim = vm.simulate(toy, 0, full_rate=False)
    assert sim.status == "ok" and sim.row["impact_wheel"] == 1
    assert sim.metrics["p1_kN"] > sim.metrics["p2_kN"] > model.P0 / 1e3  # a short hollow: an impact
    assert sim.metrics["p2_max_kN"] == sim.metrics["p2_kN"]  # one wheel passed it


def test_a_registered_kinds_keys_are_checked_as_the_built_in_kinds_are(hollow_kind):
    with pytest.raises(StudyError, match=r"irregularity\.0\.depth_mm: unknown key; did you mean 'depth_m'\?"):
        vm.Study.from_dict(study({"kind": "hollow", "depth_mm": 1.0, "position_m": 1.2}))
    with pytest.raises(StudyError, match=r"irregularity\.0\.depth_m: expected 0 < d < 10 mm, got 1.0"):
        vm.Study.from_dict(study({"kind": "hollow", "depth_m": 1.0, "position_m": 1.2}))


def test_a_class_that_breaks_the_protocol_is_refused_with_the_rule(monkeypatch):
    monkeypatch.setattr(kinds, "KINDS", dict(kinds.KINDS))

    @dataclass(frozen=True)
    class NoPosition(TrackIrregularity):
        """A discrete kind that does not say where it is."""

        depth_m: float
        kind: ClassVar[str] = "no_position"
        discrete: ClassVar[bool] = True

        def track_z0(self, s):
            return np.zeros_like(s)

        def track_breakpoints(self):
            return []

    with pytest.raises(TypeError, match="a discrete kind gives position_m and reference_m"):
        kinds.register_kind(NoPosition)
    kinds.register_kind(Hollow)
    other = dataclass(frozen=True)(type("Other", (Hollow,), {"__doc__": "Another hollow."}))
    with pytest.raises(TypeError, match="kind 'hollow' is already Hollow's"):
        kinds.register_kind(other)

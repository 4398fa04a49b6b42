"""EN 13848-6 track quality classes on a random profile (``quality_class``): the D1 standard
deviation of every instance lies in its class's interval for its speed band, drawn through
the design in a Monte-Carlo study, and bad values are refused naming the key."""

import dataclasses
import itertools

import pytest

from vict_mc.design.schema import StudyError
from vict_mc.design.study import Study
from vict_mc.model.params import ParameterError, preset_values
from vict_mc.model.spectra import QUALITY_CLASSES, QUALITY_TABLE, RandomProfile, quality_class_limits


def _study(profile: dict, instances: int = 1, speed=100.0) -> Study:
    return Study.from_dict({
        "study": {"instances": instances, "seed": 7},
        "vehicle": {"preset": "C62A", "speed_kmh": speed},
        "track": {"preset": "zhai1997"},
        "irregularity": [{"kind": "dipped_joint", "angle_rad": 0.01, "position_m": 3.0},
                         {"kind": "random_profile", "spectrum": "german-low"} | profile],
    })  # fmt: skip


def test_class_b_at_100_kmh_puts_every_instances_d1_sd_inside_0_75_to_1_1_mm():
    study = _study({"quality_class": "B"}, instances=40)
    sds = [study.instance(i).inputs["irregularity.1.d1_sd_mm"] for i in range(40)]
    assert all(0.75 < sd <= 1.1 + 1e-12 for sd in sds)
    assert max(sds) - min(sds) > 0.2  # spread over the class, not one point
    assert "irregularity.1.quality_fraction" in study.random  # a random input of the design


def test_a_single_instance_lies_mid_class():
    inputs = _study({"quality_class": "B"}).instance(0).inputs
    assert inputs["irregularity.1.d1_sd_mm"] == pytest.approx((0.75 + 1.1) / 2, rel=1e-12)


def test_the_band_follows_each_instances_own_speed():
    study = _study({"quality_class": "C"}, instances=24, speed={"dist": "uniform", "low": 60.0, "high": 180.0})
    bands = set()
    for i in range(24):
        inputs = study.instance(i).inputs
        lo, hi = quality_class_limits(inputs["vehicle.speed_kmh"])["C"]
        assert lo < inputs["irregularity.1.d1_sd_mm"] <= hi + 1e-12
        bands.add((lo, hi))
    assert len(bands) >= 3  # the random speed crosses bands


def test_a_given_line_speed_overrides_the_vehicles():
    inputs = _study({"quality_class": "A", "quality_speed_kmh": 60.0, "quality_fraction": 1.0}).instance(0).inputs
    assert inputs["irregularity.1.d1_sd_mm"] == pytest.approx(quality_class_limits(60.0)["A"][1], rel=1e-12)


@pytest.mark.parametrize(("profile", "key", "words"), [
    ({"quality_class": "b"}, "irregularity.1.quality_class", "did you mean 'B'"),
    ({"quality_class": "F"}, "irregularity.1.quality_class", "expected one of A, B, C, D, E"),
    ({"quality_class": "B", "sd_mm": 1.0}, "irregularity.1.quality_class", "not both"),
    ({"quality_class": "B", "quality_fraction": 0.0}, "irregularity.1.quality_fraction", "0 < fraction <= 1"),
    ({"quality_class": "B", "quality_speed_kmh": 300.0}, "irregularity.1.quality_speed_kmh", "above 250 km/h"),
    ({"quality_clas": "B"}, "irregularity.1.quality_clas", "did you mean 'quality_class'"),
])  # fmt: skip
def test_bad_quality_values_are_refused_in_one_line_naming_the_key(profile, key, words):
    with pytest.raises(StudyError) as err:
        _study(profile).instance(0)
    assert err.value.key == key and words in err.value.message and "\n" not in str(err.value)


def test_the_class_limits_rise_from_class_to_class_in_every_band_and_the_sources_agree_where_both_give_one():
    table = preset_values("track_quality", QUALITY_TABLE)
    for band in table["band"]:
        edges = [lo for lo, _ in quality_class_limits(band["up_to_kmh"]).values()] + [
            quality_class_limits(band["up_to_kmh"])["E"][1]
        ]
        assert all(a < b for a, b in itertools.pairwise(edges))
        assert edges[1:5] == pytest.approx([band["AB"], band.get("BC", edges[2]), band["CD"], band["DE"]])
    assert quality_class_limits(100.0)["B"] == (0.75, 1.1)
    assert quality_class_limits(120.0) == quality_class_limits(100.0)  # a band includes its upper speed
    assert quality_class_limits(120.1)["B"] == (0.65, 0.85)


def test_a_class_profile_survives_a_copy_with_changes_and_refuses_a_scale():
    rp = RandomProfile("fra-4", quality_class="B", quality_speed_kmh=100.0)
    assert rp.sd_mm is None and rp.target_sd_mm == pytest.approx(0.925)
    moved = dataclasses.replace(rp, quality_fraction=1.0)
    assert moved.target_sd_mm == pytest.approx(1.1)
    with pytest.raises(ParameterError) as err:
        RandomProfile("fra-4", quality_class="B", quality_speed_kmh=100.0, scale=2.0)
    assert err.value.key == "irregularity.random_profile.quality_class" and "not both" in err.value.message


def test_the_class_is_of_the_d1_band():
    with pytest.raises(Exception, match="D1 band"):
        RandomProfile("fra-4", quality_class="B", quality_speed_kmh=100.0, sd_band_m=(1.0, 25.0))
    assert set(QUALITY_CLASSES) == {"A", "B", "C", "D", "E"}

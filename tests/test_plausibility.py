"""Plausibility bounds: inputs outside the range the model is used for are refused with a
ParameterError naming the key, the range and, where obvious, the unit slip; the study layer
turns that into one line naming the file and the key."""

from __future__ import annotations

import dataclasses
import textwrap
from pathlib import Path

import numpy as np
import pytest
from helpers import MINIMAL_STUDY

from vict_mc.design.study import StudyError, load_study
from vict_mc.model import irregularity as irr
from vict_mc.model import params
from vict_mc.model.fields import TrackFields
from vict_mc.model.kinds import KINDS
from vict_mc.model.params import PLAUSIBLE, Bound, Contact, ParameterError, preset_names, preset_values
from vict_mc.model.spectra import RandomProfile

STUDIES = sorted(Path(__file__).parent.parent.glob("studies/**/*.toml"))
ALL_BOUNDS = {**PLAUSIBLE, **irr.PLAUSIBLE}
REQUIRED = {
    "dipped_joint": {"angle_rad": 0.02, "position_m": 1.0},
    "step_joint": {"height_m": 1e-3, "position_m": 1.0},
    "corrugation": {"wavelength_m": 0.1, "depth_m": 3e-4},
    "wheel_flat": {"length_m": 0.05},
}
"""Valid values of each irregularity's required inputs."""


def _build(key: str, value: float, tmp_path: Path) -> object:
    """Construct the object that owns ``key`` with that input set to ``value``."""
    section, name = key.rsplit(".", 1)
    if section == "vehicle":
        return params.vehicle_preset("C62A", **{name: value})
    if key == "track.ballast_density_kg_m3":
        return TrackFields(density=value).validate()
    if section == "track":
        return params.track_preset("zhai1997", **{name: value})
    if section == "contact":
        return Contact(**{name: value})
    kind = section.removeprefix("irregularity.")
    if kind == "profile":
        path = tmp_path / "profile.csv"
        path.write_text(f"x_m,z_m\n0.0,0.0\n1.0,{value!r}\n2.0,0.0\n")
        return irr.Profile.from_csv(path)
    if kind == "random_profile":
        band = (value, max(30.0, 2 * value)) if name == "wavelength_m" else (1.0, 30.0)
        return RandomProfile("fra-4", wavelength_m=band, **({name: value} if name in ("scale", "sd_mm") else {}))
    return KINDS[kind](**(REQUIRED[kind] | {name: value}))


def _outside(bound: Bound) -> list[float]:
    """Values just outside the bound: above its upper end, and below its lower end where a
    value can be (not for a magnitude whose range starts at 0 inclusive)."""
    values = [bound.hi * 1.01]
    if bound.lo > 0:
        values.append(bound.lo * 0.99)
    elif bound.lo_open:
        values.append(0.0)
    elif not bound.magnitude:
        values.append(-0.01 * bound.hi)
    return values


@pytest.mark.parametrize("key", sorted(ALL_BOUNDS))
def test_each_bound_accepts_its_typical_value(key, tmp_path):
    _build(key, ALL_BOUNDS[key].typical, tmp_path)


@pytest.mark.parametrize("key", sorted(ALL_BOUNDS))
def test_each_bound_refuses_values_outside_it_naming_its_key(key, tmp_path):
    bound = ALL_BOUNDS[key]
    for value in _outside(bound):
        with pytest.raises(ParameterError) as exc:
            _build(key, value, tmp_path)
        if key == "irregularity.profile.z_m":  # a file's error names the file
            assert exc.value.key == "irregularity.profile.file"
        else:
            assert exc.value.key == key, (value, exc.value)
        assert "\n" not in str(exc.value)


@pytest.mark.parametrize("key", sorted(ALL_BOUNDS))
def test_bounds_are_inclusive_unless_open(key):
    b = ALL_BOUNDS[key]
    assert b.contains(b.hi) and not b.contains(b.hi * (1 + 1e-9))
    assert b.contains(b.lo) == (not b.lo_open or (b.zero_ok and b.lo == 0))
    assert b.lo < b.typical < b.hi and b.contains(b.typical)


def test_a_zero_shear_coupling_is_still_accepted():
    """Kw = Cw = 0 switch the ballast shear coupling off (tests/test_track_statics.py does)."""
    params.track_preset("zhai1997", Kw=0.0, Cw=0.0)
    with pytest.raises(ParameterError) as exc:
        params.track_preset("zhai1997", Kw=10.0)
    assert exc.value.key == "track.Kw" and "(or 0)" in exc.value.message


def test_a_step_down_is_bounded_by_its_height_not_its_sign():
    irr.StepJoint(-5e-3, 1.0)
    with pytest.raises(ParameterError) as exc:
        irr.StepJoint(-0.02, 1.0)
    assert exc.value.key == "irregularity.step_joint.height_m" and "|h|" in exc.value.message


def test_every_bound_names_an_input_that_exists():
    """A mistyped key in a table would silently check nothing."""
    owners = {"vehicle": params.Vehicle, "track": params.Track, "contact": params.Contact}
    for key in PLAUSIBLE:
        section, name = key.split(".")
        assert name == "ballast_density_kg_m3" or name in {f.name for f in dataclasses.fields(owners[section])}, key
    for key in irr.PLAUSIBLE:
        _, kind, name = key.split(".")
        assert name in {f.name for f in dataclasses.fields(KINDS[kind])}, key


@pytest.mark.parametrize("kind", ["vehicles", "tracks"])
def test_every_preset_lies_within_the_bounds(kind):
    section = kind[:-1]
    for name in preset_names(kind):
        for field, value in preset_values(kind, name).items():
            bound = PLAUSIBLE.get(f"{section}.{field}")
            assert bound is None or bound.contains(value), (name, field, value)


def test_the_dip_angle_message_gives_the_range_and_the_likely_slip():
    with pytest.raises(ParameterError) as exc:
        irr.DippedJoint(15.0, 1.0)
    assert exc.value.key == "irregularity.dipped_joint.angle_rad"
    assert exc.value.message == "angle_rad = 15: expected 0 < 2α <= 0.1 rad (did you mean 0.015 rad = 15 mrad?)"


def test_an_ambiguous_slip_offers_each_reading_nearest_the_typical_value_first():
    msg = irr.PLAUSIBLE["irregularity.dipped_joint.angle_rad"].message("x.angle_rad", 2.0)
    assert msg.endswith("(did you mean 0.03491 rad = 2 deg or 0.002 rad = 2 mrad?)")
    msg = PLAUSIBLE["track.Kp"].message("track.Kp", 120.0)
    assert msg.endswith("(did you mean 1.2e+08 N/m = 120 MN/m?)")


@pytest.mark.parametrize("speed", [2000.0, 1e300])
def test_implausible_speeds_are_refused_without_a_guess(speed):
    with pytest.raises(ParameterError) as exc:
        params.vehicle_preset("C62A", speed_kmh=speed)
    assert exc.value.key == "vehicle.speed_kmh"
    assert "expected 0 < speed_kmh <= 400 km/h" in exc.value.message and "did you mean" not in exc.value.message


def test_quasi_static_speeds_stay_allowed():
    """tests/test_engine_physics.py and test_reference.py run at 1e-6 and 1e-9 km/h."""
    params.vehicle_preset("C62A", speed_kmh=1e-9)


def test_bound_errors_survive_pickling():
    import pickle

    with pytest.raises(ParameterError) as exc:
        params.vehicle_preset("C62A", Mw=1.2)
    again = pickle.loads(pickle.dumps(exc.value))
    assert (again.key, again.message) == (exc.value.key, exc.value.message)


# --- what the studies sample stays inside ------------------------------------------------------


def _bound_of(study, key: str) -> Bound | None:
    parts = key.split(".")
    if parts[0] == "irregularity":
        kind = study.base["irregularity"][int(parts[1])]["kind"]
        return irr.PLAUSIBLE.get(f"irregularity.{kind}.{parts[2]}")
    return PLAUSIBLE.get(key)


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.name)
def test_the_studies_load_and_their_distributions_tails_lie_within_the_bounds(path):
    """Every grid point of every study in studies/ is built (load_study does), and each scalar
    random input's 1e-6 and 1 - 1e-6 quantiles are inside its bound, so that no instance of
    these studies is refused as implausible."""
    study = load_study(path)
    for key, dist in study.random.items():
        bound = _bound_of(study, key)
        if bound is not None:
            for value in dist.ppf(np.array([1e-6, 0.5, 1 - 1e-6])):
                assert bound.contains(float(value)), (key, value)


# --- the study layer: one line naming the file and the key -------------------------------------

STUDY = "\n" + MINIMAL_STUDY


def _study_error(tmp_path: Path, old: str, new: str) -> StudyError:
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(STUDY).replace(old, new))
    with pytest.raises(StudyError) as exc:
        load_study(path)
    assert "\n" not in str(exc.value) and str(exc.value).startswith(f"{path}: {exc.value.key}: ")
    return exc.value


def test_a_dip_angle_in_milliradians_is_refused_when_the_study_is_read(tmp_path):
    exc = _study_error(tmp_path, "angle_rad = 0.02", "angle_rad = 15")
    assert exc.key == "irregularity.0.angle_rad" and "did you mean 0.015 rad = 15 mrad?" in exc.message


def test_an_implausible_speed_is_refused_when_the_study_is_read(tmp_path):
    exc = _study_error(tmp_path, 'preset = "C62A"', 'preset = "C62A"\nspeed_kmh = 2000.0')
    assert exc.key == "vehicle.speed_kmh"


def test_a_swept_value_out_of_bounds_fails_the_study(tmp_path):
    exc = _study_error(tmp_path, "[study]", '[sweep]\n"track.Kp" = [1.2e8, 1.2e5]\n[study]')
    assert exc.key == "track.Kp" and "kN/m" in exc.message


def test_a_ballast_density_in_tonnes_is_refused(tmp_path):
    exc = _study_error(tmp_path, 'preset = "zhai1997"', 'preset = "zhai1997"\nballast_density_kg_m3 = 1.8')
    assert exc.key == "track.ballast_density_kg_m3" and "1.8 t/m^3" in exc.message


def test_a_joint_behind_the_leading_wheelset_names_its_position_not_the_probes(tmp_path):
    """It used to pass the study check and fail the run's first assembly as histories.probes_m
    (the default probe is at the defect, off the modelled rail)."""
    exc = _study_error(tmp_path, "position_m = 1.5", "position_m = -50.0")
    assert exc.key == "irregularity.0.position_m" and "expected 0 <= position_m <= 100" in exc.message


def test_a_sampled_value_out_of_bounds_makes_only_its_instance_invalid(tmp_path):
    from vict_mc.running import chunks

    path = tmp_path / "s.toml"
    text = textwrap.dedent(STUDY).replace("[study]\n", "[study]\ninstances = 8\nseed = 3\n")
    path.write_text(text.replace("angle_rad = 0.02", 'angle_rad = { dist = "uniform", low = 0.01, high = 0.15 }'))
    study = load_study(path)  # the median, 0.08, is in range
    angles = study.design_table["irregularity.0.angle_rad"]
    assert (angles > 0.1).any() and (angles <= 0.1).any()
    for i, angle in enumerate(angles):
        built = chunks.build(study, i)
        if angle > 0.1:
            assert built.model is None and built.status.startswith("invalid: irregularity.0.angle_rad: ")
        else:
            assert built.error is None

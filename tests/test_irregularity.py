"""Geometry of the deterministic irregularities."""

import math

import numpy as np
import pytest

from vict_mc.model.irregularity import (
    Corrugation,
    DippedJoint,
    Profile,
    StepJoint,
    WheelFlat,
    first_defect_passages,
    z0_of_wheel,
)
from vict_mc.model.params import ParameterError


def test_dipped_joint_is_a_v_of_total_angle_2alpha():
    j = DippedJoint(0.02, position_m=5.0, half_length_m=0.4)
    s = np.linspace(4.0, 6.0, 20001)
    z = j.track_z0(s)
    assert z.max() == pytest.approx(0.01 * 0.4)
    slope = np.diff(z) / np.diff(s)
    assert slope.max() == pytest.approx(0.01) and slope.min() == pytest.approx(-0.01)
    assert z[0] == 0 and z[-1] == 0


def test_rounded_dipped_joint_keeps_depth_and_kink_but_eases_corners():
    sharp = DippedJoint(0.02, 5.0, 0.4)
    rnd = DippedJoint(0.02, 5.0, 0.4, shape="rounded", rounding_m=0.1)
    s = np.linspace(4.0, 6.0, 40001)
    z = rnd.track_z0(s)
    assert rnd.track_z0(np.array([5.0]))[0] == pytest.approx(sharp.track_z0(np.array([5.0]))[0])
    slope = np.diff(z) / np.diff(s)
    jumps = np.abs(np.diff(slope))
    kink = np.argmax(jumps)
    assert s[kink + 1] == pytest.approx(5.0, abs=1e-3) and jumps[kink] == pytest.approx(0.02, rel=1e-3)
    others = np.delete(jumps, [kink - 1, kink, kink + 1])
    assert others.max() < 1e-3 * 0.02 * 40  # no other slope jump: corners eased
    assert np.all(z >= 0) and z[0] == 0 and z[-1] == 0


def test_step_up_follows_the_wheel_circle_envelope():
    R, h = 0.42, 1e-3
    st = StepJoint(h, 3.0, R=R)
    reach = math.sqrt(2 * R * h - h * h)
    s = np.array([3.0 - reach - 1e-6, 3.0 - reach / 2, 3.0 - 1e-9, 3.5])
    z = st.track_z0(s)
    assert z[0] == pytest.approx(0.0, abs=1e-12)
    assert z[1] == pytest.approx(-(h - R + math.sqrt(R**2 - (reach / 2) ** 2)))
    assert z[2] == pytest.approx(-h, abs=1e-9) and z[3] == pytest.approx(-h)


def test_step_down_rolls_round_the_corner():
    R, h = 0.42, 1e-3
    st = StepJoint(-h, 3.0, R=R)
    z = st.track_z0(np.array([2.9, 3.0, 3.01, 3.5]))
    assert z[0] == 0 and z[1] == pytest.approx(0, abs=1e-12)
    assert z[2] == pytest.approx(R - math.sqrt(R**2 - 0.01**2))
    assert z[3] == pytest.approx(h)


def test_corrugation_wavelength_and_depth():
    c = Corrugation(wavelength_m=0.1, depth_m=2e-4, start_m=1.0, length_m=0.55)
    s = np.linspace(0.9, 1.7, 80001)
    z = c.track_z0(s)
    assert z.max() == pytest.approx(2e-4, rel=1e-6)
    inside = (s > 1.0) & (s < 1.5)
    assert np.all(z[~inside & (s > 1.5 + 1e-9)] == 0)
    zeros = np.sum(np.diff(np.sign(z[inside] - 1e-4)) != 0)
    assert zeros == 10  # five whole waves


@pytest.mark.parametrize("shape", ["chordal", "rounded"])
def test_wheel_flat_depth_and_repetition(shape):
    R, L = 0.42, 0.05
    f = WheelFlat(L, wheel=2, position_m=1.0, shape=shape, R=R)
    assert f.depth_m == pytest.approx(L**2 / (8 * R), rel=0.01)
    circ = 2 * math.pi * R
    travel = np.array([1.0, 1.0 + circ, 1.0 + 2 * circ, 1.0 + circ / 2])
    z = f.wheel_z0(travel)
    np.testing.assert_allclose(z[:3], f.depth_m, rtol=1e-12)
    assert z[3] == 0
    # only the flat's own wheel sees it
    assert z0_of_wheel([f], travel, wheel=1, offset=0.0).max() == 0
    assert z0_of_wheel([f], travel, wheel=2, offset=1.75)[0] == pytest.approx(f.depth_m)


def test_profile_csv_and_combination(tmp_path):
    p = tmp_path / "prof.csv"
    p.write_text("x_m,z_m\n0.0,0.0\n1.0,0.001\n2.0,0.0\n")
    prof = Profile.from_csv(p)
    j = DippedJoint(0.02, 1.0, 0.5)
    s = np.array([0.5, 1.0, 1.5])
    z = z0_of_wheel([prof, j], s, wheel=1, offset=0.0)
    np.testing.assert_allclose(z, prof.track_z0(s) + j.track_z0(s))
    assert prof.track_z0(np.array([1.0]))[0] == pytest.approx(0.001)
    # wheel 3, 8.7 m behind, meets the same rail later
    np.testing.assert_allclose(z0_of_wheel([j], s + 8.7, wheel=3, offset=8.7), j.track_z0(s))


def test_bad_profile_and_bad_values():
    with pytest.raises(ParameterError, match="strictly increasing"):
        Profile((0.0, 0.0), (0.0, 1.0))
    with pytest.raises(ParameterError, match="angle_rad"):
        DippedJoint(-0.01, 1.0)
    with pytest.raises(ParameterError, match="wheel"):
        WheelFlat(0.05, wheel=5)


def test_first_defect_is_the_one_met_first():
    offsets = (0.0, 1.75, 8.7, 10.45)
    far, near = DippedJoint(0.02, 6.0), StepJoint(1e-3, 2.0)
    passages = first_defect_passages([far, near], offsets)
    assert [p.wheel for p in passages] == [1, 2, 3, 4]
    corner = 2.0 - math.sqrt(2 * near.R * 1e-3 - 1e-6)  # a step up is met where the wheel touches its corner
    assert passages[0].travel_m == pytest.approx(corner, rel=1e-12)
    assert passages[2].travel_m == pytest.approx(corner + 8.7)
    flat = WheelFlat(0.05, wheel=3, position_m=0.5)
    assert first_defect_passages([far, flat], offsets)[0].wheel == 3


# --- profile files: every problem is one line naming the study, the key and the file ----------

PROFILE_STUDY = """
[study]
name = "t"
[vehicle]
preset = "C62A"
[track]
preset = "zhai1997"
[[irregularity]]
kind = "profile"
file = "{file}"
"""

PASSWD = "root:x:0:0:root:/root:/bin/bash\nuser:x:1000:1000:A User,,,:/home/user:/bin/bash\n"
"""Like /etc/passwd: lines with different numbers of commas (NumPy's reader made that a
two-line error)."""


def _profile_study_error(tmp_path, content: str | bytes | None, name: str = "p.csv"):
    """The StudyError of a study whose profile file ``name`` holds ``content`` (None: make it
    a directory); asserts the one-line form ``study: irregularity.0.file: <path>: ...``."""
    from vict_mc.design.study import StudyError, load_study

    target = tmp_path / name
    if content is None:
        target.mkdir()
    elif isinstance(content, bytes):
        target.write_bytes(content)
    else:
        target.write_text(content)
    study = tmp_path / "s.toml"
    study.write_text(PROFILE_STUDY.format(file=name))
    with pytest.raises(StudyError) as exc:
        load_study(study)
    text = str(exc.value)
    assert exc.value.key == "irregularity.0.file"
    assert "\n" not in text and text.startswith(f"{study}: irregularity.0.file: {target}: "), text
    return exc.value.message


@pytest.mark.parametrize(
    "content, words",
    [
        (PASSWD, "not a profile file: no line holds two numbers 'x, z' (line 2 has 4 comma-separated field(s))"),
        (None, "is a directory"),
        (b"0.0,0.0\n1.0,\x00\x01\x02\n", "a binary file"),
        (b"0.0,0.0\n1.0,\xff\xfe\n", "not UTF-8 text"),
        ("x,z,w\n0.0,0.0,1.0\n1.0,0.0,1.0\n", "not a profile file: no line holds two numbers 'x, z' (line 2 has 3"),
        ("x,z\n0.0,0.0\nabc,def\n2.0,0.0\n", "line 3: expected 'x, z'"),
        ("x,z\n0.0,0.0\n1.0,nan\n", "line 3: expected 'x, z': two finite numbers"),
        ("x,z\n0.0,0.0\n", "expected >= 2 rows of x [m], z [m], found 1"),
        ("", "found 0"),
        ("x,z\n0.0,0.0\n2.0,0.001\n1.0,0.0\n", "line 4: x must be strictly increasing, got 1 after 2"),
        ("x,z\n0.0,0.0\n1.0,1.5\n2.0,0.0\n", "line 3: z_m = 1.5: expected 0 <= max |z| <= 0.05 m (did you mean"),
    ],
    ids=["passwd", "dir", "binary", "latin-1", "3-columns", "text-row", "nan", "1-row", "empty", "decreasing", "mm"],
)
def test_a_bad_profile_file_is_one_line_naming_the_file(tmp_path, content, words):
    assert words in _profile_study_error(tmp_path, content)


def test_a_missing_profile_file_is_one_line_naming_the_file(tmp_path):
    from vict_mc.design.study import StudyError, load_study

    study = tmp_path / "s.toml"
    study.write_text(PROFILE_STUDY.format(file="nowhere.csv"))
    with pytest.raises(StudyError) as exc:
        load_study(study)
    assert exc.value.key == "irregularity.0.file" and "nowhere.csv: no such file" in exc.value.message


def test_a_profile_file_may_have_a_header_comments_and_blank_lines(tmp_path):
    p = tmp_path / "prof.csv"
    p.write_text("# measured 2024\n\nx_m, z_m\n0.0, 0.0\n\n1.0, 0.001\r\n2.0, 0.0\n")
    prof = Profile.from_csv(p)
    assert prof.s_m == (0.0, 1.0, 2.0) and prof.z_m == (0.0, 0.001, 0.0)


def test_a_profile_built_in_code_names_its_points_not_a_path():
    """The key used to carry the source path after a space ("irregularity.profile /a/b.csv"),
    which the study layer then cut at the path's last dot."""
    with pytest.raises(ParameterError) as exc:
        Profile((0.0, 0.0), (0.0, 1.0), source="/a/b.csv")
    assert exc.value.key == "irregularity.profile.s_m" and exc.value.message.startswith("/a/b.csv: ")

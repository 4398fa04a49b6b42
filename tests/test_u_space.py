"""Every random input of an instance is a function of one standard-normal vector u with a fixed
layout per grid point: rebuilt from u, an instance is the same bit for bit; each block moves only
its own input; the design's coordinates are Φ⁻¹ of the unit design."""

import textwrap

import numpy as np
import pytest
from scipy import special, stats

from vict_mc.design.study import load_study
from vict_mc.model.fields import DamagedFastenings, TrackFields, realise_supports
from vict_mc.model.params import ParameterError, track_preset
from vict_mc.numerics.sampling import design_unit

STUDY = """
[study]
name = "u-space"
seed = 9
instances = 6
design = "{design}"

[vehicle]
preset = "C62A"
speed_kmh = {{ dist = "uniform", low = 60.0, high = 120.0 }}

[track]
preset = "zhai1997"
spacing_m = {{ dist = "normal", mean = 0.545, std = 0.02, per = "sleeper", correlation_m = 3.0 }}
Kp = {{ dist = "lognormal", mean = 1.2e8, cov = 0.3, per = "sleeper" }}

[track.damaged_fastenings]
count = {{ dist = "integers", low = 0, high = 3 }}
stiffness_factor = 0.1

[track.voided_sleepers]
probability = 0.1
gap_m = 1e-3

[solver]
margin_m = 3.0

[[irregularity]]
kind = "dipped_joint"
angle_rad = {{ dist = "uniform", low = 0.005, high = 0.03 }}
position_m = 1.5

[[irregularity]]
kind = "random_profile"
spectrum = "fra-5"
wavelength_m = [1.0, 30.0]

[sweep]
"track.Kb" = [1.2e8, 2.4e8]
"""


@pytest.fixture(params=["monte-carlo", "latin-hypercube"])
def study(tmp_path, request):
    path = tmp_path / "u.toml"
    path.write_text(textwrap.dedent(STUDY.format(design=request.param)))
    return load_study(path)


def supports_arrays(inst):
    s = inst.case.supports
    return {name: getattr(s, name) for name in ("x", "Kp", "Cp", "Kb", "Mb", "gap")}


def profile(inst):
    return np.asarray(inst.case.irregularities[1].z_m)


def test_an_instance_rebuilt_from_its_u_is_the_same_instance_bit_for_bit(study):
    for i in range(study.n_instances):
        a = study.instance(i)
        b = study.instance_from_u(i, study.u(i), point=i // study.per_point)
        assert a.inputs == b.inputs
        for name, value in supports_arrays(a).items():
            np.testing.assert_array_equal(value, supports_arrays(b)[name], err_msg=name)
        np.testing.assert_array_equal(profile(a), profile(b))


def test_u_has_its_layouts_fixed_dimension_and_is_standard_normal(study):
    layout = study.layout(0)
    names = [name for name, _ in layout.blocks]
    assert names[:3] == ["vehicle.speed_kmh", "track.damaged_fastenings.count", "irregularity.0.angle_rad"]
    assert names[3:] == ["track.spacing_m", "track.Kp", "track.damaged_fastenings", "track.voided_sleepers",
                         "irregularity.1"]  # fmt: skip
    assert study.layout(1) == layout  # the same rail at both grid points here
    us = np.stack([study.u(i) for i in range(study.n_instances)])
    assert us.shape == (study.n_instances, layout.d) and layout.d > 500
    assert stats.kstest(us[:, 3:].ravel(), "norm").pvalue > 1e-3


def test_the_design_coordinates_are_the_normal_quantiles_of_the_unit_design(tmp_path):
    path = tmp_path / "u.toml"
    path.write_text(textwrap.dedent(STUDY.format(design="latin-hypercube")))
    study = load_study(path)
    unit = design_unit("latin-hypercube", study.per_point, 3, study.seed)
    for i in range(study.n_instances):
        np.testing.assert_array_equal(study.u(i)[:3], special.ndtri(unit[i % study.per_point]))
    speed = study.design_table["vehicle.speed_kmh"].to_numpy()
    np.testing.assert_allclose(speed[:6], 60.0 + 60.0 * unit[:, 0], rtol=1e-12)


def test_each_block_of_u_moves_only_its_own_input(study):
    u0 = study.u(0)
    base = study.instance_from_u(0, u0)
    sl = study.layout(0).slices()

    def moved(block: str) -> set[str]:
        u = u0.copy()
        u[sl[block]] += 0.7
        inst = study.instance_from_u(0, u)
        arrays = {"profile": (profile(inst), profile(base))}
        arrays |= {k: (v, supports_arrays(base)[k]) for k, v in supports_arrays(inst).items()}
        # the rail's length follows the speed (the run ends a time after the defect): what lies on
        # the stretch both rails share must not move
        out = {k for k, (a, b) in arrays.items() if not np.array_equal(a[: min(len(a), len(b))], b[: len(a)])}
        return out | {k for k in study.random if inst.inputs[k] != base.inputs[k]}

    assert moved("vehicle.speed_kmh") == {"vehicle.speed_kmh"}
    assert moved("irregularity.1") == {"profile"}
    assert moved("track.Kp") == {"Kp"}
    assert moved("track.spacing_m") >= {"x"} and "profile" not in moved("track.spacing_m")


def test_a_counted_selection_takes_the_candidates_with_the_smallest_normals():
    sel = DamagedFastenings(count=2, stiffness_factor=0.1)
    z = np.array([0.3, -1.0, 2.0, -0.5, -3.0, 0.0])
    x = np.arange(6) * 0.6
    mask = sel.choose(z, x, 0.0, (0.5, 10.0))  # sleepers 1..5 are candidates
    assert list(np.flatnonzero(mask)) == [1, 4]  # z = -1.0 and -3.0


def test_an_instance_needing_more_sleepers_than_its_blocks_hold_is_refused():
    track = track_preset("zhai1997")
    spec = TrackFields(damaged=DamagedFastenings(count=1, stiffness_factor=0.1))
    with pytest.raises(ParameterError, match="more than the 5 slots"):
        realise_supports(track, spec, {"track.damaged_fastenings": np.zeros(5)}, 20.0, 1.0, (1.0, 10.0))

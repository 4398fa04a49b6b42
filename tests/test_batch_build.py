"""A batch of instances realised at once (:meth:`Study.instances_from_u`,
:func:`vict_mc.running.chunks.build_batch_at`) is, row by row, the instance of
:meth:`Study.instance_from_u` bit for bit, whatever kind of random input the study has: scalar
distributions, per-sleeper fields (correlated or not), damaged and voided selections, the
ballast pyramid's density field, random profiles (by spectrum, ``sd_mm`` or ``quality_class``)
and trains; and a row whose values are refused gets the same status."""

import dataclasses
import textwrap

import numpy as np
import pytest

from vict_mc.design.study import StudyError, load_study
from vict_mc.running import chunks

SCALARS_FIELDS_SELECTIONS = """
[study]
name = "batch-a"
seed = 9
instances = 4

[vehicle]
preset = "C62A"
speed_kmh = { dist = "truncnorm", mean = 80.0, std = 15.0, low = 30.0, high = 160.0 }

[track]
preset = "zhai1997"
spacing_m = { dist = "normal", mean = 0.545, std = 0.02, per = "sleeper", correlation_m = 3.0 }
Kp = { dist = "lognormal", mean = 1.2e8, cov = 0.3, per = "sleeper" }
Cp = { dist = "lognormal", mean = 7.5e4, cov = 0.2, per = "sleeper", correlation_m = 2.0 }

[track.damaged_fastenings]
count = { dist = "integers", low = 0, high = 3 }
stiffness_factor = 0.1

[track.voided_sleepers]
probability = 0.1
gap_m = 1e-3

[solver]
margin_m = 3.0

[[irregularity]]
kind = "dipped_joint"
angle_rad = { dist = "lognormal", mean = 0.015, cov = 0.4 }
position_m = 1.5

[[irregularity]]
kind = "random_profile"
spectrum = "fra-4"
wavelength_m = [1.0, 30.0]

[sweep]
"track.Kb" = [1.2e8, 2.4e8]
"""

PYRAMID_CLUSTER_SD = """
[study]
name = "batch-b"
seed = 11
instances = 4

[vehicle]
preset = "C62A"
speed_kmh = { dist = "uniform", low = 60.0, high = 120.0 }

[track]
preset = "zhai1997"
spacing_m = { dist = "normal", mean = 0.545, std = 0.02, per = "sleeper" }
ballast_density_kg_m3 = { dist = "normal", mean = 1800.0, std = 100.0, per = "sleeper" }

[track.damaged_fastenings]
count = 2
near_m = 3.0

[[irregularity]]
kind = "dipped_joint"
angle_rad = 0.01
position_m = 3.0

[[irregularity]]
kind = "random_profile"
spectrum = "german-low"
wavelength_m = [1.0, 30.0]
sd_mm = { dist = "uniform", low = 0.5, high = 2.0 }
"""

QUALITY_CLASS_TRAIN = """
[study]
name = "batch-c"
seed = 13

[[vehicle]]
preset = "C62A"
speed_kmh = { dist = "uniform", low = 60.0, high = 100.0 }
length_m = 13.438

[[vehicle]]
preset = "C62A"
length_m = 13.438

[track]
preset = "zhai1997"
Kb = { dist = "lognormal", mean = 1.8e8, cov = 0.3, per = "sleeper", correlation_m = 1.5 }

[solver]
after_defect_m = 11.5

[[irregularity]]
kind = "dipped_joint"
angle_rad = 0.02
position_m = 3.0

[[irregularity]]
kind = "random_profile"
spectrum = "german-low"
wavelength_m = [1.0, 30.0]
quality_class = "B"
"""


def _study(tmp_path, text):
    path = tmp_path / "batch.toml"
    path.write_text(textwrap.dedent(text))
    return load_study(path)


def _same(a: chunks.Built, b: chunks.Built) -> None:
    assert (a.instance.index, a.status, a.instance.inputs) == (b.instance.index, b.status, b.instance.inputs)
    if a.model is None:
        assert b.model is None
        return
    ma, mb = a.model, b.model
    for name in ("x", "Kp", "Cp", "Kb", "Mb", "Cb", "gap", "damaged"):
        np.testing.assert_array_equal(getattr(ma.supports, name), getattr(mb.supports, name), err_msg=name)
    for name in ("z0", "X0", "Y", "omega2"):
        np.testing.assert_array_equal(getattr(ma, name), getattr(mb, name), err_msg=name)
    assert (ma.dt, ma.n_steps, _rest(ma.case)) == (mb.dt, mb.n_steps, _rest(mb.case))


def _rest(case):
    """The case but its supports (their arrays are compared one by one)."""
    return dataclasses.replace(case, supports=None)


@pytest.mark.parametrize("text", [SCALARS_FIELDS_SELECTIONS, PYRAMID_CLUSTER_SD, QUALITY_CLASS_TRAIN],
                         ids=["scalars-fields-selections", "pyramid-cluster-sd_mm", "quality_class-train"])  # fmt: skip
def test_a_batch_built_at_once_is_each_row_built_alone_bit_for_bit(tmp_path, text):
    study = _study(tmp_path, text)
    for point in range(study.n_points):
        u = np.random.default_rng(point).standard_normal((5, study.layout(point).d))
        u[0] *= 2.5  # a row far in the tails
        alone = [chunks.build_at(study, 7 + k, u[k], point) for k in range(len(u))]
        for a, b in zip(alone, chunks.build_batch_at(study, 7, u, point), strict=True):
            _same(a, b)


def test_a_batch_of_the_designs_own_vectors_gives_the_designs_instances(tmp_path):
    study = _study(tmp_path, SCALARS_FIELDS_SELECTIONS)
    per = study.per_point
    u = np.stack([study.u(i) for i in range(per, 2 * per)])  # grid point 1's instances
    for inst, made in zip([study.instance(i) for i in range(per, 2 * per)], study.instances_from_u(per, u, 1),
                          strict=True):  # fmt: skip
        assert inst.inputs == made.inputs and _rest(inst.case) == _rest(made.case)
        np.testing.assert_array_equal(inst.case.supports.Kp, made.case.supports.Kp)


def test_a_row_whose_value_is_refused_gets_the_status_it_gets_alone(tmp_path):
    study = _study(tmp_path, SCALARS_FIELDS_SELECTIONS)
    u = np.random.default_rng(3).standard_normal((3, study.layout(0).d))
    u[1, list(study.random).index("irregularity.0.angle_rad")] = 30.0  # a dip angle far beyond any plausible one
    alone = [chunks.build_at(study, k, u[k]) for k in range(3)]
    batch = chunks.build_batch_at(study, 0, u)
    assert alone[1].status != "ok"
    for a, b in zip(alone, batch, strict=True):
        _same(a, b)
    assert isinstance(study.instances_from_u(0, u)[1], StudyError)


@pytest.mark.parametrize("design", ["monte-carlo", "saltelli"])
def test_a_chunk_built_as_batches_is_its_instances_built_one_by_one_across_grid_points(tmp_path, design):
    text = SCALARS_FIELDS_SELECTIONS.replace("instances = 4\n", f'instances = 2\ndesign = "{design}"\n')
    study = _study(tmp_path, text)
    per = study.per_point
    idx = range(max(0, per - 3), min(study.n_instances, per + 3))  # the end of grid point 0, the start of 1
    for a, b in zip([chunks.build(study, i) for i in idx], chunks.build_chunk(study, idx), strict=True):
        _same(a, b)

"""The registry of reliability methods (vict_mc.numerics.methods): every method carries its
settings, description and adapters, the study, run and report layers take a new one from it
alone, and a toy method registered from here (the worked example of docs/architecture.md,
"Adding a reliability method") runs a study end to end without a file of the package touched."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest
from scipy import stats

from vict_mc.design import limits, study_reference
from vict_mc.design.study import StudyError, load_study
from vict_mc.errors import ParameterError
from vict_mc.numerics import methods
from vict_mc.numerics import reliability as rel


class FixedMonteCarlo:
    """Crude Monte Carlo with a fixed sample, evaluated in one batch (the docs' worked example)."""

    name = "fixed-mc"
    description = "crude Monte Carlo with a fixed sample in one batch (a worked example of adding a method)"
    settings = (methods.Setting("points", 1000, "Points to evaluate, in one batch.", methods.integer(1, 10**5)),)

    def estimate(self, g, d, options, *, budget, seed, store=None, nan="safe", transform=None, stream=()):
        n = min(options["points"], budget)
        loop = rel.BatchLoop(g, store, {"method": self.name, "d": d, "points": n, "seed": seed, "nan": nan}, nan,
                             transform)  # fmt: skip
        u = np.random.default_rng([seed, *stream]).standard_normal((n, d))
        raw = loop.evaluate("B0", u, 0, 0, np.arange(n))
        index = loop.record(np.ones(n, bool))
        margins = np.where(np.isnan(raw), np.inf if nan == "safe" else -np.inf, raw)
        return rel.from_sample(self.name, loop, u, margins, index, {"points": n, "seed": seed}, converged=True)

    def check(self, options):
        return None

    def summary(self, options):
        return f"{options['points']} points"

    def batch(self, options):
        return options["points"]

    def failure_clusters(self, result):
        return result.failure_root


@pytest.fixture
def toy():
    method = methods.register(FixedMonteCarlo())
    yield method
    del methods.METHODS[method.name]


STUDY = """
[study]
name = "toy"
seed = 3

[vehicle]
preset = "C62A"
speed_kmh = { dist = "truncnorm", mean = 80.0, std = 15.0, low = 30.0, high = 160.0 }

[track]
preset = "zhai1997"

[solver]
margin_m = 3.0

[[irregularity]]
kind = "dipped_joint"
angle_rad = { dist = "lognormal", mean = 0.015, cov = 0.4 }
position_m = 1.5

[reliability]
method = "fixed-mc"
points = 48
passes_per_year = 10.0

[[reliability.limit]]
metric = "p2_kN"
threshold = 200.0
"""


def test_every_registered_method_has_a_one_line_description_checked_defaults_and_its_adapters():
    assert list(methods.METHODS) == ["subset", "monte-carlo"]
    for name, method in methods.METHODS.items():
        assert method.name == name and "\n" not in method.description and method.description
        options = methods.options(method, {})
        assert set(options) == {s.key for s in method.settings} and all(s.text for s in method.settings)
        assert method.batch(options) >= 1 and "\n" not in method.summary(options)


def test_an_unknown_method_gets_a_guess_and_an_incomplete_one_is_not_registered():
    with pytest.raises(ParameterError, match=r"unknown method 'subsets'; did you mean 'subset'\?"):
        methods.get("subsets")
    with pytest.raises(TypeError, match="a reliability method needs 'estimate'"):
        methods.register(type("Half", (), {"name": "half", "description": "x", "settings": ()})())


def test_a_setting_is_validated_with_the_key_and_what_was_expected():
    with pytest.raises(ParameterError) as info:
        methods.options(methods.get("subset"), {"samples_per_level": 5})
    assert info.value.key == "reliability.samples_per_level"
    assert info.value.message == "expected an integer >= 10 and <= 100000, got 5"
    with pytest.raises(ParameterError, match=r"1/p0 must be a whole number"):
        methods.options(methods.get("subset"), {"samples_per_level": 600, "p0": 0.3})


def test_the_samplers_are_objects_and_a_new_one_can_be_injected():
    class Independent:
        """Candidates drawn afresh from N(0, I): a sampler that does not move locally."""

        name = "independent"

        def start(self):
            return None

        def candidates(self, rng, u, state):
            return rng.standard_normal(u.shape), np.ones(len(u), bool)

        def adapt(self, state, acceptance, step):
            return state

        def scale(self, state):
            return float("nan")

    g = lambda u: 2.0 - u[:, 0]  # noqa: E731
    r = rel.subset_simulation(g, 2, n_per_level=2000, sampler=Independent(), seed=1)
    assert r.settings["sampler"] == "independent" and r.pf_ci95[0] <= stats.norm.sf(2.0) <= r.pf_ci95[1]
    assert set(rel.SAMPLERS) == {"acs", "mmh"}


def test_a_toy_method_registered_from_outside_is_parsed_described_documented_and_estimates(toy, tmp_path):
    path = tmp_path / "toy.toml"
    path.write_text(textwrap.dedent(STUDY))
    spec = load_study(path).reliability
    assert spec.method == "fixed-mc" and spec.options == {"points": 48}
    assert spec.describe() == "fixed-mc (48 points)"
    assert study_reference.undocumented() == [] and "points" in study_reference.as_dict()["reliability"]
    assert "points" in limits.section_keys() and any("fixed-mc (48 points)" in line for line in
                                             limits.facts(spec, load_study(path).layout(0)))  # fmt: skip
    path.write_text(textwrap.dedent(STUDY).replace("points = 48", "points = 0"))
    with pytest.raises(StudyError, match=r"reliability\.points: expected an integer >= 1"):
        load_study(path)
    beta = 2.0
    r = toy.estimate(lambda u: beta - u[:, 0], 3, {"points": 20000}, budget=10**6, seed=0)
    assert r.method == "fixed-mc" and r.pf_ci95[0] <= stats.norm.sf(beta) <= r.pf_ci95[1]


@pytest.mark.slow
def test_a_toy_method_runs_a_study_end_to_end_into_reliability_json_and_the_report(toy, tmp_path):
    from vict_mc.reporting.report import make_report
    from vict_mc.running import reliability_run

    path = tmp_path / "toy.toml"
    path.write_text(textwrap.dedent(STUDY))
    # built in this process: a method registered at run time is known here only (docs/architecture.md)
    est = reliability_run.run(load_study(path), tmp_path / "out", quiet=True, build_workers=0)[0]
    saved = json.loads((tmp_path / "out" / reliability_run.RESULT).read_text())[0]
    assert saved["method"] == est["method"] == "fixed-mc" and saved["evaluations"] == 48
    assert saved["site_year"]["estimate"]["method"] == "fixed-mc"  # the site-year estimate by the same method
    md = (make_report(tmp_path / "out").parent / "report.md").read_text()
    assert toy.description in md and "fixed-mc (48 points)" in md

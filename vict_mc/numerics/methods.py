"""The registry of reliability methods: what a study's ``[reliability] method`` names.

As :func:`scipy.integrate.solve_ivp` keeps ``METHODS``, a map from a method's name to the
class that solves, :data:`METHODS` maps a study-file name to a :class:`ReliabilityMethod`
object that carries everything the other layers ask of a method:

* ``name`` and ``description`` (one line: ``vict-mc validate``, the run's progress and the
  report print it);
* ``settings``: its study-file keys, each a :class:`Setting` with its default, its validation
  and its text (the study-file reference is generated from them), and whether it is a stopping
  rule (a run resumed with another value continues);
* :meth:`ReliabilityMethod.check`: the settings' checks against each other;
* :meth:`ReliabilityMethod.estimate`: the estimate of ``P(g(u) <= 0)`` from the validated
  settings and the study's budget of evaluations, as a
  :class:`vict_mc.numerics.reliability.ReliabilityResult`;
* :meth:`ReliabilityMethod.summary` (its settings in one phrase), :meth:`ReliabilityMethod.batch`
  (the most points of one call of ``g``, for the size guard) and
  :meth:`ReliabilityMethod.failure_clusters` (which failure samples share a cluster, for the
  effective sample size of the drivers, :func:`vict_mc.numerics.reliability.noise_band`).

The conditional samplers of subset simulation are objects too
(:data:`vict_mc.numerics.reliability.SAMPLERS`), chosen here by their name.

Adding a method
---------------
A class with these members, an instance passed to :func:`register`; nothing else in the
package changes (``docs/architecture.md`` works one through). A method registered at run time
is known to that process only; build processes and Dask workers read the study again, so a
method they must know is registered where this module is imported: in this file, or by another
package through the entry-point group ``vict_mc.reliability_methods`` (each entry point an
object with these members, registered when this module is first imported). The rules it keeps:

1. ``estimate`` calls ``g`` only with ``(m, d)`` arrays and returns a ``ReliabilityResult``
   whose ``points`` are every point it evaluated; its random numbers are a function of
   ``(seed, stream)`` alone.
2. With ``store``, every call of ``g`` goes through a store lookup first, and each batch is
   written to it as the batch loop of :mod:`vict_mc.numerics.reliability` writes one (values,
   points, ``level``/``step``/``chain`` tags), under a key unique within the run; the key
   ``"meta"`` holds the run's identity without its stopping rules.
3. ``nan`` and ``transform`` mean what they mean in
   :func:`vict_mc.numerics.reliability.subset_simulation`.
"""

from __future__ import annotations

import difflib
import numbers
from collections.abc import Callable, Mapping, MutableMapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from ..errors import ParameterError
from . import reliability as rel


@dataclass(frozen=True)
class Setting:
    """One study-file key of a method: ``[reliability] <key> = <value>``."""

    key: str
    default: Any
    text: str
    """What it is, for the study-file reference (its default is added there)."""
    check: Callable[[Any], Any]
    """The validated value of a given one; raises ValueError with what was expected."""
    stopping: bool = False
    """A stopping rule: not part of the run's identity (a resumed run may change it)."""


class ReliabilityMethod(Protocol):
    """What the study, run and report layers ask of a reliability method (see the module docstring)."""

    name: ClassVar[str]
    description: ClassVar[str]
    settings: ClassVar[tuple[Setting, ...]]

    def estimate(self, g: rel.LimitState, d: int, options: Mapping[str, Any], *, budget: int, seed: int,
                 store: MutableMapping | None = None, nan: str = "safe", transform: rel.Transform | None = None,
                 stream: tuple[int, ...] = ()) -> rel.ReliabilityResult:  # fmt: skip
        """``P(g(u) <= 0)`` with the validated ``options``, at most ``budget`` evaluations of ``g``."""

    def check(self, options: Mapping[str, Any]) -> None:
        """ParameterError (naming the key) where the validated settings do not fit together."""

    def summary(self, options: Mapping[str, Any]) -> str:
        """Its settings in one phrase (``N = 500 per level, p0 = 0.1, sampler acs``)."""

    def batch(self, options: Mapping[str, Any]) -> int:
        """The most points of one call of ``g``."""

    def failure_clusters(self, result: rel.ReliabilityResult) -> np.ndarray:
        """One cluster label per failure sample: samples of one label are dependent, of two are not."""


METHODS: dict[str, ReliabilityMethod] = {}
"""The reliability methods by their study-file name."""


def register(method: ReliabilityMethod) -> ReliabilityMethod:
    """Add ``method`` to :data:`METHODS` under its ``name`` (returned, so it can decorate an instance)."""
    for attr in ("name", "description", "settings", "estimate", "check", "summary", "batch", "failure_clusters"):
        if not hasattr(method, attr):
            raise TypeError(f"a reliability method needs {attr!r}; {type(method).__name__} has none")
    if "\n" in method.description:
        raise ValueError(f"{method.name}: the description must be one line")
    METHODS[method.name] = method
    return method


def get(name: Any, key: str = "reliability.method") -> ReliabilityMethod:
    """The method called ``name``; ParameterError naming ``key`` (with a guess) if none is."""
    if name in METHODS:
        return METHODS[name]
    close = difflib.get_close_matches(str(name), list(METHODS), n=1, cutoff=0.5)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise ParameterError(key, f"unknown method {name!r}; {hint}expected one of {list(METHODS)}")


def all_settings() -> dict[str, Setting]:
    """Every registered method's settings by key (a key two methods share: the first's)."""
    out: dict[str, Setting] = {}
    for method in METHODS.values():
        for s in method.settings:
            out.setdefault(s.key, s)
    return out


def owners(key: str) -> list[str]:
    """The names of the methods that take the setting ``key``."""
    return [m.name for m in METHODS.values() if any(s.key == key for s in m.settings)]


def options(method: ReliabilityMethod, table: Mapping[str, Any], prefix: str = "reliability") -> dict[str, Any]:
    """The method's settings from a study table: each given value validated, the rest their
    defaults. ParameterError names the key (``reliability.p0``)."""
    out = {}
    for s in method.settings:
        value = table.get(s.key, s.default)
        try:
            out[s.key] = s.check(value)
        except ValueError as exc:
            raise ParameterError(f"{prefix}.{s.key}", f"{exc}, got {value!r}") from None
    method.check(out)
    return out


# ----------------------------------------------------------------------------- checks


def integer(low: int, high: int | None = None) -> Callable[[Any], int]:
    """A check: an integer in ``[low, high]``."""

    def check(value: Any) -> int:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= low
        if not ok or (high is not None and value > high):
            raise ValueError(f"expected an integer >= {low}" + (f" and <= {high}" if high is not None else ""))
        return int(value)

    return check


def number(lo: float, hi: float) -> Callable[[Any], float]:
    """A check: a number in ``(lo, hi]``."""

    def check(value: Any) -> float:
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and lo < value <= hi
        if not ok:
            raise ValueError(f"expected a number in ({lo:g}, {hi:g}]")
        return float(value)

    return check


def choice(values: tuple[str, ...]) -> Callable[[Any], str]:
    """A check: one of ``values``."""

    def check(value: Any) -> str:
        if value not in values:
            raise ValueError(f"expected one of {list(values)}")
        return value

    return check


MAX_BATCH = 10**5
"""The most points of one batch (the run layer numbers a batch's instances below it)."""


# ----------------------------------------------------------------------------- the methods


class SubsetSimulation:
    """Subset simulation (:func:`vict_mc.numerics.reliability.subset_simulation`)."""

    name: ClassVar[str] = "subset"
    description: ClassVar[str] = (
        "subset simulation (Au & Beck 2001): levels of Markov chains towards failure, for small probabilities"
    )
    settings: ClassVar[tuple[Setting, ...]] = (
        Setting("samples_per_level", 1000, "Samples per level, N (N p0 must be a whole number).",
                integer(10, MAX_BATCH)),
        Setting("p0", 0.1, "Conditional probability per level (1/p0 a whole number).", number(0.0, 0.5)),
        Setting("sampler", "acs", "The Markov chains' proposal: `acs` (adaptive conditional sampling, "
                "Papaioannou et al. 2015) or `mmh` (modified Metropolis-Hastings, Au & Beck 2001).",
                choice(tuple(rel.SAMPLERS))),
    )  # fmt: skip

    def estimate(self, g, d, options, *, budget, seed, store=None, nan="safe", transform=None, stream=()):
        n, p0 = options["samples_per_level"], options["p0"]
        return rel.subset_simulation(g, d, n_per_level=n, p0=p0, seed=seed, max_levels=self.levels(options, budget),
                                     sampler=options["sampler"], nan=nan, store=store, transform=transform,
                                     stream=stream)  # fmt: skip

    @staticmethod
    def levels(options: Mapping[str, Any], budget: int) -> int:
        """The most levels ``budget`` evaluations allow: N at level 0, N (1 - p0) at each later one."""
        n, p0 = options["samples_per_level"], options["p0"]
        return max(1, 1 + int((budget - n) // (n * (1 - p0))))

    def check(self, options):
        n, p0 = options["samples_per_level"], options["p0"]
        nc = n * p0
        if abs(nc - round(nc)) > 1e-9 or round(nc) < 1:
            raise ParameterError("reliability.p0", f"samples_per_level * p0 must be a whole number >= 1, got {nc:g}")
        if abs(round(1 / p0) * p0 - 1) > 1e-9:
            raise ParameterError("reliability.p0", f"1/p0 must be a whole number (a chain has 1/p0 states), got {p0:g}")

    def summary(self, options):
        return f"N = {options['samples_per_level']} per level, p0 = {options['p0']:g}, sampler {options['sampler']}"

    def batch(self, options):
        return options["samples_per_level"]

    def failure_clusters(self, result):
        return result.failure_root


class MonteCarlo:
    """Adaptive crude Monte Carlo (:func:`vict_mc.numerics.reliability.monte_carlo`)."""

    name: ClassVar[str] = "monte-carlo"
    description: ClassVar[str] = (
        "crude Monte Carlo in batches until a target coefficient of variation: unbiased, for moderate probabilities"
    )
    settings: ClassVar[tuple[Setting, ...]] = (
        Setting("samples_per_level", 1000, "Points per batch (one kernel launch).", integer(10, MAX_BATCH)),
        Setting("target_cov", 0.3, "Stop once the estimate's coefficient of variation is at most this.",
                number(0.0, 1.0), stopping=True),
    )  # fmt: skip

    def estimate(self, g, d, options, *, budget, seed, store=None, nan="safe", transform=None, stream=()):
        return rel.monte_carlo(g, d, target_cov=options["target_cov"], max_evaluations=budget,
                               batch=options["samples_per_level"], seed=seed, nan=nan, store=store,
                               transform=transform, stream=stream)  # fmt: skip

    def check(self, options):
        return None

    def summary(self, options):
        return f"batches of {options['samples_per_level']}, target CoV {options['target_cov']:g}"

    def batch(self, options):
        return options["samples_per_level"]

    def failure_clusters(self, result):
        return result.failure_root


register(SubsetSimulation())
register(MonteCarlo())


def _register_entry_points() -> None:
    """Register the methods other packages declare (entry-point group ``vict_mc.reliability_methods``)."""
    from importlib.metadata import entry_points

    for point in entry_points(group="vict_mc.reliability_methods"):
        loaded = point.load()
        register(loaded() if isinstance(loaded, type) else loaded)


_register_entry_points()

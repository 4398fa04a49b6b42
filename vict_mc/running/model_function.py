"""A study as a plain vectorised function, for outside uncertainty-quantification tools
(OpenTURNS, SALib, UQpy, ...): rows of the study's scalar random inputs in, rows of metrics out.

``f = ModelFunction(study, ["p1_kN", "p2_kN"])``; ``f(X)`` with ``X`` of shape ``(n, d)``, one
column per scalar random input in the order of :attr:`ModelFunction.inputs` (the study's
``[random]`` order), in their units (``space="x"``) or as standard normals (``space="u"``, the
coordinates :meth:`Study.u` starts with). Each batch of rows is built and run in kernel
launches of at most ``batch`` instances, as a chunk of ``vict-mc run`` is
(:func:`vict_mc.running.chunks.compute_chunk`), so a row gives the numbers the run gives for an
instance with the same inputs, bit for bit.

The study's other random blocks, its per-sleeper fields and random profiles, are held at one
realisation: that of instance ``realisation`` of the study (default: the grid point's first),
so that f is a deterministic function of its inputs, conditional on that realisation. The swept
values are those of grid point ``point``. A row whose instance cannot run (a sampled value the
parameters refuse, an unstable time step) gives NaN outputs; its status is in :attr:`last_status`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..design.study import Study
from ..engine.metrics import METRIC_COLUMNS
from ..errors import RunError
from . import chunks, results

SPACES = ("x", "u")


class ModelFunction:
    """The study's metrics as a function of its scalar random inputs (see the module's doc).

    Parameters
    ----------
    study : Study
        A validated study with at least one scalar random input (its ``[random]`` section).
    outputs : sequence of str
        Columns of ``instances.parquet`` to return (metrics such as ``p2_kN``, or the per-sleeper
        summaries an instance records), one output column each, in this order.
    space : {"x", "u"}
        Inputs in their units, or as standard normals.
    point : int
        The sweep's grid point whose values the instances take.
    realisation : int, optional
        The instance whose per-sleeper fields and random profiles every row takes (default:
        the grid point's first instance).
    threads : int, optional
        Taichi threads (default: the usable cores).
    batch : int
        At most this many instances per kernel launch.
    """

    def __init__(self, study: Study, outputs: Sequence[str] = ("p2_kN",), space: str = "x", point: int = 0,
                 realisation: int | None = None, threads: int | None = None, batch: int = 64):  # fmt: skip
        if space not in SPACES:
            raise RunError(f"space: expected one of {SPACES}, got {space!r}")
        if not study.random:
            raise RunError(f"{study.path}: the study has no scalar random input ([random] section) to be the "
                           "function's inputs")  # fmt: skip
        if study.reliability is not None:
            raise RunError(f"{study.path}: a [reliability] study; use the study without that section")
        if not 0 <= point < study.n_points:
            raise RunError(f"point: expected 0 to {study.n_points - 1} (the sweep's grid points), got {point}")
        self.study, self.space, self.point, self.threads, self.batch = study, space, point, threads, int(batch)
        self.outputs = list(outputs)
        self.realisation = point * study.per_point if realisation is None else int(realisation)
        if not 0 <= self.realisation < study.n_instances:
            raise RunError(f"realisation: expected an instance 0 to {study.n_instances - 1}, got {realisation}")
        self.inputs = list(study.random)
        """The input columns, in order: the study's scalar random inputs (dotted paths)."""
        self.last_status: list[str] = []
        """The status of each row of the last call (``ok``, ``warning: ...``, ``invalid: ...``)."""
        self._noise = study.u(self.realisation)[len(self.inputs) :]
        self._kinds = {key: _kind(dist) for key, dist in study.random.items()}

    def __call__(self, X) -> np.ndarray:
        """Outputs of shape ``(n, len(outputs))`` for inputs ``X`` of shape ``(n, d)``."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != len(self.inputs):
            raise RunError(f"expected an array of shape (n, {len(self.inputs)}) (columns {', '.join(self.inputs)}), "
                           f"got shape {np.shape(X)}")  # fmt: skip
        out = np.full((len(X), len(self.outputs)), np.nan)
        self.last_status = []
        for start in range(0, len(X), self.batch):
            rows = range(start, min(start + self.batch, len(X)))
            built = [self._build(i, X[i]) for i in rows]
            table = chunks.compute_chunk(self.study, rows, self.threads, built).instances
            missing = [c for c in self.outputs if c not in table.columns]
            if missing:
                raise RunError(f"outputs: {missing[0]!r} is not a column of instances.parquet (metrics: "
                               f"{', '.join(METRIC_COLUMNS[:6])}, ...)")  # fmt: skip
            measured = results.has_metrics(table["status"]).to_numpy()
            out[start : rows.stop] = np.where(measured[:, None], table[self.outputs].to_numpy(float), np.nan)
            self.last_status += list(table["status"])
        return out

    def _build(self, i: int, x: np.ndarray) -> chunks.Built:
        if self.space == "u":
            return chunks.build_at(self.study, i, np.concatenate([x, self._noise]), self.point)
        inputs = {key: _typed(key, value, self._kinds[key]) for key, value in zip(self.inputs, x, strict=True)}
        return chunks.build_with(self.study, i, inputs, self.point, self.realisation)


def _kind(dist) -> type:
    """The Python type of a distribution's values (int for ``integers``, str for a choice of names)."""
    return type(np.asarray(dist.ppf(np.array([0.5]))).tolist()[0])


def _typed(key: str, value: float, kind: type):
    """An input value as the study holds it: integers as int, refusing what they cannot be."""
    if kind is float:
        return float(value)
    if kind is int and float(value).is_integer():
        return int(value)
    what = "an integer" if kind is int else "a number (use space='u' for an input of names)"
    raise RunError(f"{key}: expected {what}, got {value!r}")

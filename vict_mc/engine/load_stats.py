"""What answers where P1 and P2 cannot: statistics of the wheel-rail force along the run.

A study without a discrete defect (a random or measured rail profile alone, corrugation) has no
impact for P1 and P2 to measure (docs/p1-p2.md, *Without a discrete defect*); these metrics of
the table (:mod:`vict_mc.engine.metric_table`: ``dynamic_load_factor``, ``force_q99_kN``,
``force_q999_kN``) are taken from what the kernel already records, in every study.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

QUANTILE_SKIP_S = 0.1
"""Time [s] left out at the start of the run before the wheel-rail force's quantiles are
taken: the start from the static state (at rest on the irregularity, the wheels' velocities
zero) rings the wheelsets on the track at their 50-100 Hz P2 frequency; 0.1 s is five to ten
of its periods. The car body's bounce (about 1 Hz) is slower, but moves the wheel load by
little (it is carried through the soft secondary suspension)."""


QUANTILE_EVERY_STEPS = 10
"""The quantiles take the history samples at the time steps that are multiples of this (all of
them at the default ``output_every`` of 10): so that a rerun with full-rate histories
(``--output-every 1``, or 2 or 5) reproduces its stored quantiles exactly."""


def force_quantiles(raw, levels: Sequence[float] = (0.99, 0.999)) -> np.ndarray:
    """Quantiles [N] of the wheel-rail force along the run: every wheel's force at every
    sample of the decimated histories (one every ``solver.output_every`` steps) at a step that
    is a multiple of :data:`QUANTILE_EVERY_STEPS`, from :data:`QUANTILE_SKIP_S` on, pooled over
    the wheels. NaN if no sample is left.

    Decimated samples are sound for quantiles: each is a sample of the same force at a time
    fixed by the step count, not by the force, so the decimated set has the same distribution
    along the run as the full-rate one, only fewer samples (and neighbouring full-rate samples,
    10 steps apart by default, are nearly the same value anyway). The peak, where decimation
    would under-read, is taken at full rate by the kernel (``force_max_kN``)."""
    every = raw.model.case.solver.output_every
    steps = np.arange(len(raw.t_hist)) * every
    keep = (raw.t_hist >= QUANTILE_SKIP_S) & (steps % QUANTILE_EVERY_STEPS == 0)
    x = raw.forces[keep].ravel()
    if x.size == 0 or not np.all(np.isfinite(x)):
        return np.full(len(levels), np.nan)
    return np.quantile(x, levels)


def dynamic_load_factor(raw) -> float:
    """The largest wheel-rail force of any wheel at any step after the static start (the
    kernel's full-rate ``force_max_kN``) over the static wheel load P0 (a train of different
    cars: its largest P0), dimensionless."""
    return float(raw.peaks.force_max / np.max(raw.model.P0_wheels))

"""The registry of irregularity kinds: every kind a study file may name, by its ``kind``.

Random kinds (:class:`~vict_mc.model.spectra.RandomProfile`), file-based kinds
(:class:`~vict_mc.model.irregularity.Profile`) and the rest come through the same door,
:func:`register_kind`, which checks the protocol of :class:`~vict_mc.model.irregularity.Irregularity`;
the study layer (its keys, its reference page, realising an instance) reads only :data:`KINDS`
and the protocol. A kind added from outside the package is registered the same way
(docs/architecture.md, *Adding an irregularity kind*).
"""

from __future__ import annotations

import dataclasses

from .irregularity import (
    Corrugation,
    DippedJoint,
    Irregularity,
    Profile,
    StepJoint,
    TrackIrregularity,
    WheelFlat,
    WheelIrregularity,
)
from .spectra import RandomProfile

KINDS: dict[str, type[Irregularity]] = {}
"""The registered kinds by name (``kind`` in a study file)."""


def register_kind(cls: type[Irregularity]) -> type[Irregularity]:
    """Register an irregularity kind (usable as a class decorator); returns ``cls``. A class that
    breaks a rule of :class:`~vict_mc.model.irregularity.Irregularity` that can be checked here
    (a frozen dataclass subclassing it, a new ``kind``, on the track, on a wheel or random, a
    discrete kind's position and reference point, a random kind's normals) raises TypeError
    saying which."""
    name = getattr(cls, "__name__", repr(cls))
    if not (isinstance(cls, type) and issubclass(cls, Irregularity)):
        raise TypeError(f"{name}: an irregularity kind subclasses vict_mc.model.irregularity.Irregularity")
    if not (dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen):
        raise TypeError(f"{name}: an irregularity kind is a frozen dataclass")
    kind = getattr(cls, "kind", None)
    if not (isinstance(kind, str) and kind.isidentifier()):
        raise TypeError(f"{name}: expected a class attribute kind, a name such as 'dipped_joint', got {kind!r}")
    if KINDS.get(kind, cls) is not cls:
        raise TypeError(f"{name}: kind {kind!r} is already {KINDS[kind].__name__}'s")
    where = [issubclass(cls, TrackIrregularity), issubclass(cls, WheelIrregularity), bool(cls.random)]
    if sum(where) != 1:
        raise TypeError(f"{name}: a kind is one of a TrackIrregularity, a WheelIrregularity or random (random = True)")
    has = {f.name for f in dataclasses.fields(cls)} | set(dir(cls))
    if cls.discrete and not {"position_m", "reference_m"} <= has:
        raise TypeError(f"{name}: a discrete kind gives position_m and reference_m (rule 5)")
    if cls.random and not ({"n_normals", "realise_with_sd"} <= has and callable(cls.realise_with_sd)):
        raise TypeError(f"{name}: a random kind gives n_normals and realise_with_sd (rule 6)")
    KINDS[kind] = cls
    return cls


for _cls in (DippedJoint, StepJoint, Corrugation, Profile, WheelFlat, RandomProfile):
    register_kind(_cls)

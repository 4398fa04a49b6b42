"""Every random input of a study, as ``vict-mc validate`` lists it and the report tabulates it."""

from __future__ import annotations

from .study import Study


def random_inputs(study: Study, point: int = 0) -> list[dict]:
    """Every random input of grid point ``point`` in the order of u's blocks
    (:meth:`Study.layout`): scalar distributions, per-sleeper fields, damaged and voided
    selections and random profiles. Each row: ``input`` (its dotted study key), ``scope``
    (``site`` or ``pass``, :meth:`vict_mc.numerics.sampling.ULayout.scope`), ``u`` (its slice of
    u, ``u[4]`` or ``u[4:150]``), ``u_coordinates`` (how many) and ``distribution`` (as the study
    states it, in the study file's units)."""
    rows, start = [], 0
    layout = study.layout(point)
    for name, size in layout.blocks:
        where = f"u[{start}]" if size == 1 else f"u[{start}:{start + size}]"
        rows.append({"input": name, "scope": layout.scope(name), "u": where, "u_coordinates": size,
                     "distribution": distribution_text(study, name)})  # fmt: skip
        start += size
    return rows


def distribution_text(study: Study, name: str) -> str:
    """The distribution of the random input ``name`` (a dotted study path) as the study states it."""
    if name in study.random:
        d = study.random[name]
        return f"{d.kind} " + ", ".join(f"{k} = {v:g}" for k, v in d.params.items())
    node: object = study.base
    for part in name.split("."):
        node = node[int(part)] if isinstance(node, list) else node.get(part) if isinstance(node, dict) else None
    if isinstance(node, dict):
        return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in node.items())
    return str(node)

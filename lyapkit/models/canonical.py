"""The canonical text of a model: everything the analysis, the bounds and the numeric model see of it.

What the on-disk caches are keyed by (:mod:`lyapkit.diskcache`) and what a certificate's model hash is the hash
of (:func:`lyapkit.certify.subject.model_hash`, DESIGN.md decision 10). Two models with one canonical text are
the same model: the exact polynomials of D, C, g, the rotor inertia J and friction B, the joint kinds and
limits, and the parameters, with which symbol each of the ring's parameter variables (``_p0``, ``_p1``, ...)
stands for and its value.
"""

from __future__ import annotations

import weakref

__all__ = ["canonical_model"]

_CANONICAL = weakref.WeakKeyDictionary()


def canonical_model(robot) -> str:
    """Text of everything the analysis and the bounds see of a model (not its name or layout).

    Computed once per model: what it reads is set once (a model's forms, chain and parameters cannot be
    reassigned, and the chain's bodies are frozen).
    """
    got = _CANONICAL.get(robot)
    if got is None:
        got = _CANONICAL[robot] = _canonical_text(robot)
    return got


def _canonical_text(robot):
    def rows(polys):
        return repr([[str(p) for p in row] for row in polys])

    joints = [(b.kind, None if b.limits is None else [str(v) for v in b.limits]) for b in robot.chain.bodies]
    params = sorted((str(k), str(v)) for k, v in robot.params.items())
    # the polynomials name a parameter by its position (_p0, _p1, ...): which symbol each position is belongs to
    # the model (two files listing fa, fb in another order had one text for two models)
    order = [str(s) for s in (*robot.ring.params, *robot.ring.extra)]
    return "\n".join([
        "ring " + repr(robot.ring.ctx.names()), "parameter variables " + repr(order), "joints " + repr(joints),
        "params " + repr(params), "symbolic " + repr(bool(robot.symbolic)), "D " + rows(robot.D_poly),
        "C " + rows(robot.C_poly), "g " + repr([str(p) for p in robot.g_poly]),
        "J " + repr([str(p) for p in robot.J_poly]), "B " + repr([str(p) for p in robot.B_poly])]
        + ([] if robot.chain.platform is None else ["platform " + repr(robot.chain.platform.to_dict())]))

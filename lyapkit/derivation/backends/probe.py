"""The probe backend: random exact rationals with the cited structure, d/dt as first-order jets (any n)."""

from __future__ import annotations

import random

from .symbolic import SymbolicBackend

__all__ = ["ProbeBackend", "Jet"]

#: polynomials of at most this many terms are valued term by term (:meth:`ProbeBackend._val`), longer ones by compose
_FEW_TERMS = 4

class Jet:
    """A value and its time derivative (first order)."""

    __slots__ = ("v", "d")

    def __init__(self, v, d=None):
        self.v, self.d = v, d

    def _lift(self, o):
        return o if isinstance(o, Jet) else Jet(o, 0)

    def __add__(self, o):
        o = self._lift(o)
        return Jet(self.v + o.v, None if self.d is None or o.d is None else self.d + o.d)

    __radd__ = __add__

    def __sub__(self, o):
        return self + (-1) * self._lift(o)

    def __neg__(self):
        return (-1) * self

    def __mul__(self, o):
        o = self._lift(o)
        d = None if self.d is None or o.d is None else self.v * o.d + self.d * o.v
        return Jet(self.v * o.v, d)

    __rmul__ = __mul__


class ProbeBackend(SymbolicBackend):
    """Random exact rationals with the cited structure; d/dt carried as jets.

    qddot stays a variable (the closed loop eliminates it); everything else
    is a random rational, so the check scales to any n.
    """

    def __init__(self, n, uses, structures, setpoint=False, seed=0, m=None, task=()):
        super().__init__(n, uses, structures, setpoint, m=m, task=task)
        import flint

        rng = random.Random(seed * 7919 + n)
        keep = set(self.qddot_names)
        self.small = flint.fmpq_mpoly_ctx.get(tuple(self.qddot_names), "lex")
        self._small_gens = dict(zip(self.qddot_names, self.small.gens()))
        self._values = [flint.fmpq(0) if nm in keep else flint.fmpq(rng.randint(-9, 9), rng.randint(1, 5))
                        for nm in self.ring.ctx.names()]
        self._small_of = [self._small_gens[nm] if nm in keep else self.small.constant(v)
                          for nm, v in zip(self.ring.ctx.names(), self._values)]
        self._jets = {}
        self.ring_small_zero = self.small.constant(0)

    def _val(self, p):
        """p at the random point, as a polynomial in qddot (p is affine in qddot)."""
        if p.is_constant():
            return self.small.constant(p.leading_coefficient()) if not p.is_zero() else self.ring_small_zero
        if len(p) > _FEW_TERMS:
            try:  # every variable at once, in compiled code
                return p.compose(*self._small_of, ctx=self.small)
            except (TypeError, ValueError, AttributeError):
                pass
        # term by term: for the few terms most entries have, about 4 times faster than compose, which takes every
        # one of the ring's hundreds of variables on each call
        out = self.ring_small_zero
        for monom, coeff in zip(p.monoms(), p.coeffs()):
            term = self.small.constant(coeff)
            for idx, ex in enumerate(monom):
                if ex:
                    v = self._small_of[idx]
                    term = term * (v if ex == 1 else v**ex)
            out += term
        return out

    def base(self, name):
        if name not in self._jets:
            m = super().base(name)
            self._jets[name] = [[Jet(self._val(x), self._val(SymbolicBackend.dt(self, x))) for x in row] for row in m]
        return self._jets[name]

    def const(self, x):
        from ...exact import to_fmpq

        return Jet(self.small.constant(to_fmpq(x)), self.ring_small_zero)

    def is_zero(self, x):
        return x.v.is_zero()

    def dt(self, x):
        if x.d is None:
            raise TypeError("second time derivative is not available in a probe")
        return Jet(x.d, None)

    def qddot_coeffs(self, x):
        return [Jet(x.v.derivative(nm), None) for nm in self.qddot_names]

    def describe(self):
        return (f"exact rational probe (n, m) = ({self.n}, {self.m})" if self.task_instance
                else f"exact rational probe n = {self.n}")

    def witness(self, x):
        return {"instance": self.describe(), "value": str(x.v)}

"""The matrix-level vocabulary derivations are written in.

Every derivation step is a sympy matrix expression in these symbols, the
notation of the lecture: D, C, B, g, the gains, and the signals q, q', q'',
the desired trajectory and the error coordinates. Base symbols are given
values by a backend (:mod:`lyapkit.derivation.backends`); the error
coordinates are *defined* here in terms of the base symbols, once.
"""

from __future__ import annotations

import sympy as sp

__all__ = ["n", "M", "V", "S", "DEFINITIONS", "BASE_VECTORS", "BASE_MATRICES", "GAIN_NAMES", "z", "gain"]

n = sp.Symbol("n", integer=True, positive=True)


def M(name):
    """An n x n matrix symbol."""
    return sp.MatrixSymbol(name, n, n)


def V(name, rows=None):
    """An n x 1 vector symbol (or rows x 1)."""
    return sp.MatrixSymbol(name, rows if rows is not None else n, 1)


def S(name):
    """A 1 x 1 (scalar) matrix symbol."""
    return sp.MatrixSymbol(name, 1, 1)


# model
D, Ddot, C, B = M("D"), M("Ddot"), M("C"), M("B")
g = V("g")
P = S("P")  # potential energy, dP/dt = g^T qdot
# signals
q, qdot, qddot = V("q"), V("qdot"), V("qddot")
q_d, qdot_d, qddot_d = V("q_d"), V("qdot_d"), V("qddot_d")
u = V("u")
# gains
GAIN_NAMES = ("K_p", "K_d", "K_v", "Lambda")


def gain(name):
    """The matrix symbol of a gain (K_p, K_d, K_v, Lambda)."""
    return M(name)


Kp, Kd, Kv, Lam = (gain(nm) for nm in GAIN_NAMES)
# error coordinates (defined)
e, edot, eddot = V("e"), V("edot"), V("eddot")
r, rdot = V("r"), V("rdot")
z = sp.MatrixSymbol("z", 2 * n, 1)

DEFINITIONS = {
    "e": q - q_d,
    "edot": qdot - qdot_d,
    "eddot": qddot - qddot_d,
    "r": edot + Lam * e,
    "rdot": eddot + Lam * edot,
    "z": sp.BlockMatrix([[e], [edot]]),
}

BASE_VECTORS = ("q", "qdot", "qddot", "q_d", "qdot_d", "qddot_d", "g")
BASE_MATRICES = ("D", "Ddot", "C", "B") + GAIN_NAMES

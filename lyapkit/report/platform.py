"""The platform part of the dynamics report: pose coordinates, legs, Jacobian and leg forces at home."""

from __future__ import annotations

import numpy as np

from .document import List, Paragraph, Section, Table

__all__ = ["platform_section", "platform_dict"]


def _home_values(robot):
    from ..parallel import platform_kinematics

    pk = platform_kinematics(robot)
    x = pk.home
    J = pk.jacobian(x)
    G = robot.evaluate(list(x))["g"]
    return pk, x, pk.lengths(x), J, float(np.linalg.det(J)), pk.leg_forces(x, G)


def platform_section(robot) -> Section:
    """Coordinates, the angle convention's singularity, the legs and the forces holding the home pose."""
    from ..models.platform import POSE_NAMES

    geo = robot.chain.platform
    pk, x, l, J, det, f = _home_values(robot)
    rows = []
    for i in range(geo.legs):
        b = ", ".join(f"{float(v):g}" for v in geo.base[i])
        p = ", ".join(f"{float(v):g}" for v in geo.top[i])
        lo, hi = geo.leg_limits[i]
        rows.append((str(i + 1), f"({b})", f"({p})", f"{l[i]:.6g}", f"[{float(lo):g}, {float(hi):g}]", f"{f[i]:.5g}"))
    box = ", ".join(f"{nm} in [{float(lo):.4g}, {float(hi):.4g}]" for nm, (lo, hi) in zip(POSE_NAMES, geo.workspace))
    tool = ", ".join(f"{float(v):g}" for v in geo.tool)
    home = ", ".join(f"{v:g}" for v in x)
    return Section("Parallel platform", (
        Paragraph("Pose coordinates x = (x, y, z, psi, theta, phi) = (q1, ..., q6): the platform's position and "
                  "its z-y-x Euler angles, R = Rz(psi) Ry(theta) Rx(phi). The dynamics above are "
                  "M(x) xdd + V_m(x, xd) xd + G(x) = F with M = D, V_m = C (Christoffel), G = g, and F = J(x)^T f "
                  "the generalized force of the leg forces f. The legs are massless (the model's assumption)."),
        List((
            "angle singularity: cos(theta) = 0 (theta = +-pi/2, gimbal lock: psi and phi turn about the same axis); "
            "there M(x) is singular, so the workspace box keeps |theta| < pi/2",
            f"workspace box (the chain's joint limits): {box}",
            f"tool point (platform frame): ({tool})",
            "inverse kinematics l_i = |p + R p_i - b_i|; ldot = J(x) xdot with J = diag(1/l_i) A(x), "
            "A_ij = 1/2 d(l_i^2)/dx_j",
        )),
        Paragraph(f"At the home pose x = ({home}): det J = {det:.6g}; the leg forces that hold the platform "
                  "against gravity are f = J^-T G(x)."),
        Table(("leg", "base anchor b_i", "platform anchor p_i", "length at home", "limits", "force at home (N)"),
              tuple(rows)),
    ))


def platform_dict(robot) -> dict:
    """The JSON form of :func:`platform_section`."""
    pk, x, l, J, det, f = _home_values(robot)
    out = robot.chain.platform.to_dict()
    out.update({"home_lengths": l.tolist(), "home_det_J": det, "home_J": J.tolist(), "home_leg_forces": f.tolist()})
    return out

"""What a certificate is about, completely: the closed loop it certifies (DESIGN.md decision 10).

A closed-loop certificate names the controller, the Lyapunov candidate, the
trajectory kind, the gains as exact rational matrices, and the robot: its
source text (a built-in's shipped file, a ``.toml`` or a ``.urdf``), the
parameter values pinned with ``--param``, and a hash of the canonical model
(the exact polynomials of D, C, g, the rotor inertia J and friction B, the
joint kinds and limits, the parameter values). :func:`rebuild_loop` turns a
subject back into the closed loop, so a recheck recomputes every matrix from
it instead of trusting what is stored.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from ..errors import InputError
from ..models.canonical import canonical_model

__all__ = ["model_hash", "loop_subject", "rebuild_loop", "rebuild_robot", "robot_record", "canonical_model"]

SUBJECT_KIND = "closed-loop"


def model_hash(robot) -> str:
    """sha256 of :func:`canonical_model`."""
    return hashlib.sha256(canonical_model(robot).encode()).hexdigest()


def robot_record(robot) -> dict:
    """The subject record of a robot: its name, canonical hash and (when loaded from one) source text."""
    origin = getattr(robot, "origin", None)
    rec = {"name": robot.name, "model_sha256": model_hash(robot)}
    if origin is not None:
        rec.update(origin)
        rec["text_sha256"] = hashlib.sha256(origin["text"].encode()).hexdigest()
    return rec


def loop_subject(loop, candidate: str) -> dict:
    """The subject record of a closed loop with numeric gains."""
    from .. import __version__
    from ..control.gains import gain_symbol_name

    out = {"kind": SUBJECT_KIND, "controller": loop.controller.name, "candidate": candidate,
           "trajectory": "setpoint" if loop.setpoint else "tracking",
           "gains": {gain_symbol_name(k): [[str(x) for x in row] for row in G.matrix.tolist()]
                     for k, G in loop.gains.items()},
           "robot": robot_record(loop.robot), "lyapkit": __version__}
    if loop.task is not None:  # an interaction loop: its task space, environment and set point
        T = loop.task
        out["interaction"] = {"coords": list(T.coords), "frame": T.frame, "tool": [str(v) for v in T.tool],
                              "environment": None if loop.environment is None else loop.environment.text,
                              "target": None if loop.target is None else [str(v) for v in loop.target]}
        if loop.force is not None:
            out["interaction"]["force"] = [str(v) for v in loop.force]
    elif loop.target is not None:
        out["interaction"] = {"target": [str(v) for v in loop.target]}
    if loop.options:  # verify's exact options (rate, approach speed): they change the claims
        out["options"] = {k: str(v) for k, v in sorted(loop.options.items())}
    return out


def rebuild_robot(rob):
    """The robot a certificate's ``subject.robot`` record names, rebuilt from its source text.

    Raises
    ------
    InputError
        When the record is incomplete, or the rebuilt robot is not the model that was certified (its
        canonical hash differs).
    """
    from ..dynamics import load_robot

    if not isinstance(rob, dict) or not isinstance(rob.get("text"), str):
        raise InputError("certificate: subject.robot: the robot's source text is missing (a model built in Python "
                         "without load_robot cannot be rebuilt)")
    if hashlib.sha256(rob["text"].encode()).hexdigest() != rob.get("text_sha256"):
        raise InputError("certificate: subject.robot.text does not match its text_sha256")
    fmt = rob.get("format")
    if fmt not in ("builtin", "toml", "urdf"):
        raise InputError(f"certificate: subject.robot.format: expected builtin, toml or urdf, got {fmt!r}")
    params = rob.get("params") or {}
    if not isinstance(params, dict):
        raise InputError("certificate: subject.robot.params: expected a table of exact numbers")
    from ..parse import parse_number

    pinned = {str(k): parse_number(str(v), what=f"certificate: subject.robot.params.{k}") for k, v in params.items()}
    kw = {"symbolic": rob.get("symbolic"), "rotor_inertia": bool(rob.get("rotor_inertia", True))}
    if fmt == "builtin":
        from ..models.library import builtin_path

        name = str(rob.get("source", ""))
        if builtin_path(name).read_text(encoding="utf-8") != rob["text"]:
            raise InputError(f"certificate: subject.robot: the built-in {name} shipped with this lyapkit differs "
                             "from the one certified")
        robot = load_robot(name, pinned, **kw)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            base = Path(str(rob.get("source") or f"robot.{fmt}")).name
            if not base.endswith("." + fmt):
                base = f"robot.{fmt}"
            path = os.path.join(tmp, base)
            Path(path).write_text(rob["text"], encoding="utf-8")
            robot = load_robot(path, pinned, **kw)
    extra = set(rob) - {"name", "model_sha256", "format", "source", "text", "symbolic", "rotor_inertia", "params",
                        "text_sha256"}
    if extra:
        raise InputError(f"certificate: subject.robot: unknown field(s) {', '.join(sorted(extra))}")
    if rob.get("name") != robot.name:
        raise InputError(f"certificate: subject.robot.name {rob.get('name')!r} is not the name of the robot its text "
                         f"defines ({robot.name!r})")
    if model_hash(robot) != rob.get("model_sha256"):
        raise InputError("certificate: subject.robot: the model rebuilt from the certificate's robot text differs "
                         "from the model certified (canonical hash mismatch)")
    return robot


def rebuild_loop(subject: dict):
    """The closed loop a subject names, rebuilt from its robot text and exact gains.

    Raises
    ------
    InputError
        When the subject is incomplete, or the rebuilt robot is not the model
        that was certified (its canonical hash differs).
    """
    from ..control import close_loop, get_controller

    if not isinstance(subject, dict) or subject.get("kind") != SUBJECT_KIND:
        raise InputError("certificate: subject: expected a closed-loop subject")
    extra = set(subject) - {"kind", "controller", "candidate", "trajectory", "gains", "robot", "lyapkit",
                            "interaction", "options"}
    if extra:
        raise InputError(f"certificate: subject: unknown field(s) {', '.join(sorted(extra))}")
    robot = rebuild_robot(subject.get("robot"))
    gains = subject.get("gains")
    if not isinstance(gains, dict):
        raise InputError("certificate: subject.gains: expected a table of exact matrices")
    text = {}
    for k, rows in gains.items():
        if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
            raise InputError(f"certificate: subject.gains.{k}: expected rows of exact numbers")
        if len(rows) == 1 and len(rows[0]) == 1:  # a 1x1 gain (a 1-DOF task gain) as the scalar it is
            text[str(k)] = str(rows[0][0])
        else:
            text[str(k)] = "[" + ", ".join("[" + ", ".join(str(x) for x in r) + "]" for r in rows) + "]"
    traj = subject.get("trajectory")
    if traj not in ("setpoint", "tracking"):
        raise InputError(f"certificate: subject.trajectory: expected setpoint or tracking, got {traj!r}")
    ctrl = get_controller(str(subject.get("controller")))
    inter = subject.get("interaction")
    kw = {}
    if inter is not None:
        if not isinstance(inter, dict) or set(inter) - {"coords", "frame", "tool", "environment", "target", "force"}:
            raise InputError("certificate: subject.interaction: expected coords, frame, tool, environment, target, "
                             "force")
        if ctrl.task_space:
            from ..kinematics import task_space

            kw["task"] = task_space(robot, inter.get("coords"), frame=inter.get("frame"),
                                    tool=",".join(inter.get("tool") or ["0", "0", "0"]))
            kw["environment"] = inter.get("environment")
        if inter.get("target") is not None:
            kw["target"] = ",".join(str(v) for v in inter["target"])
        if inter.get("force") is not None:
            kw["force"] = ",".join(str(v) for v in inter["force"])
    elif ctrl.task_space:
        raise InputError("certificate: subject.interaction: missing for the task-space controller "
                         f"{ctrl.name}")
    opts = subject.get("options")
    if opts is not None:
        if not isinstance(opts, dict) or not all(isinstance(v, str) for v in opts.values()):
            raise InputError("certificate: subject.options: expected a table of exact numbers")
        try:
            kw["options"] = opts
            return close_loop(robot, ctrl, text, trajectory=traj, **kw)
        except InputError as exc:
            raise InputError(f"certificate: subject.options: {exc.detail or exc}") from None
    return close_loop(robot, ctrl, text, trajectory=traj, **kw)

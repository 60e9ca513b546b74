"""A plant and a controller closed around it, with gains and a trajectory."""

from __future__ import annotations

import sympy as sp

from ..errors import InputError
from .controllers import Controller, get_controller
from .gains import STRUCTURES, Gain, commute, gain_from_value, gain_symbol_name, parse_gain, symbolic_gain

__all__ = ["ClosedLoop", "close_loop"]


class ClosedLoop:
    """A robot model, a controller, its gains and the desired trajectory.

    Parameters
    ----------
    robot : Manipulator
        The plant.
    controller : Controller
        The law and its analysis.
    gains : dict
        Gain name -> :class:`Gain` (every gain of the controller).
    setpoint : bool
        Constant q_d (regulation) or a twice-differentiable q_d(t) (tracking).
    C : sympy.Matrix, optional
        A hand-derived Coriolis matrix to use instead of the Christoffel one.
    """

    def __init__(self, robot, controller: Controller, gains: dict, setpoint: bool, C=None, *, task=None,
                 environment=None, target=None, options=None, force=None):
        self.robot = robot
        self.controller = controller
        self.gains = dict(gains)
        self.setpoint = setpoint
        self.task = task  # TaskSpace of a task-space controller
        self.environment = environment  # Environment or None (derive: symbolic K_e, x_e; free space in numbers)
        self.target = target  # exact set point: x_d (m x 1) or q_d (n x 1) sympy Matrix, or None (symbols)
        self.force = force  # exact force reference f_d (m x 1 sympy Matrix) of a force controller, or None
        self.options = dict(options or {})  # verify's exact options: rate (Hz), approach_speed (m/s)
        self.C_user = C
        self.C_poly = None
        if C is not None:
            from ..properties import as_polys as _as_polys

            self.C_poly = _as_polys(robot, C, "C")
        self._backends = {}
        self._backend_shared = {}  # the ring and the robot's embedded forms, the same for every backend

    @property
    def n(self):
        return self.robot.n

    def __repr__(self):
        return f"ClosedLoop({self.controller.name!r}, {self.robot.name!r}, setpoint={self.setpoint})"

    def task_values(self) -> dict:
        """x_d, K_e, B_e, x_e as exact sympy matrices: numbers where given, symbols otherwise.

        Without an environment the robot moves in free space when the loop
        is numeric (K_e = B_e = 0) and touches a symbolic spring otherwise
        (K_e, B_e symmetric symbols, x_e symbols), so that derive shows the
        argument in contact. Interval stiffnesses stay symbols (k_e).
        """
        m = self.task.m
        if self.target is not None and self.controller.target == "x":
            x_d = sp.Matrix(self.target)
        else:
            x_d = sp.Matrix(m, 1, lambda i, _: sp.Symbol(f"x_d{i + 1}", real=True))
        env = self.environment
        if env is not None:
            return {"x_d": x_d, "K_e": sp.Matrix(env.K), "B_e": sp.Matrix(env.B), "x_e": sp.Matrix(env.x_e)}
        if self.symbolic_gains():
            def sym(nm):
                return sp.Matrix(m, m, lambda i, j: sp.Symbol(f"{nm}{min(i, j) + 1}{max(i, j) + 1}", real=True))

            return {"x_d": x_d, "K_e": sym("ke"), "B_e": sym("be"),
                    "x_e": sp.Matrix(m, 1, lambda i, _: sp.Symbol(f"x_e{i + 1}", real=True))}
        return {"x_d": x_d, "K_e": sp.zeros(m), "B_e": sp.zeros(m), "x_e": sp.zeros(m, 1)}

    def symbolic_gains(self) -> bool:
        return any(not G.numeric for G in self.gains.values())

    def require_numeric(self, purpose, hint=""):
        """Raise ``InputError(field=("gain", name))`` unless every gain is a number (``purpose``: what needs them)."""
        missing = [g for g, G in self.gains.items() if not G.numeric]
        if missing:
            raise InputError(field=("gain", gain_symbol_name(missing[0])),
                             detail=f"{purpose} needs numeric gains: give a value for every gain of "
                                    f"{self.controller.name}{hint}")

    def commute_symbols(self, a, b):
        """Coefficients of B = sum_k a_k A^k used when A B = B A is assumed of symbolic gains."""
        return [sp.Symbol(f"{gain_symbol_name(b).lower()}_c{k}", real=True) for k in range(self.n)]

    def _commute_pairs(self):
        from ..derivation.backends import commuting_pairs as _commuting_pairs

        return [pair for cand in self.controller.candidates.values() for st in cand.steps
                for pair in _commuting_pairs(st.uses)]

    def gain_symbols(self, uses=()):
        """Every symbol the gains (and commuting instantiations) may use: those of the commutations the
        controller's steps cite, and of those cited in ``uses`` (a step written by hand may cite another)."""
        from ..derivation.backends import commuting_pairs as _commuting_pairs

        syms = set()
        for G in self.gains.values():
            syms |= G.symbols
        for a, b in self._commute_pairs() + _commuting_pairs(uses):
            Ga, Gb = self.gains.get(a), self.gains.get(b)
            if Ga is not None and Gb is not None and commute(Ga, Gb) is None:  # as in gain_matrices
                syms |= set(self.commute_symbols(a, b))
        return syms

    def gain_entries(self, values, uses=()):
        """The symbolic gains' entries at a point, named as the user writes them.

        ``values`` maps the gain symbols (entries, and the coefficients of a
        cited commutation, see :meth:`commute_symbols`) to numbers; the
        result maps ``"Kd[1,2]"`` (``"Kd"`` for a scalar gain, the upper
        triangle of a symmetric one) to the exact value. Numeric gains are
        left out: the user gave them.

        Examples
        --------
        >>> import lyapkit as lk
        >>> loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Lambda": "diag(20, 5)"})
        >>> k1, k2 = sorted(loop.gains["K_d"].symbols, key=str)
        >>> loop.gain_entries({k1: 3, k2: sp.Rational(1, 2)})
        {'Kd[1,1]': '3', 'Kd[2,2]': '1/2'}
        """
        out = {}
        for name, M in self.gain_matrices(uses).items():
            if not M.free_symbols or not M.free_symbols <= set(values):
                continue
            M = M.xreplace({s: sp.sympify(v) for s, v in values.items()})  # safe: numbers from lyapkit
            short = gain_symbol_name(name)
            if M.is_diagonal() and len(set(M.diagonal())) == 1 and self.gains[name].structure == "scalar":
                out[short] = str(M[0, 0])
                continue
            sym = M == M.T
            for i in range(M.rows):  # n x n, or m x m for a task-space gain
                for j in range(M.cols):
                    if (j < i and sym) or (i != j and M[i, j] == 0 and M.is_diagonal()):
                        continue
                    out[f"{short}[{i + 1},{j + 1}]"] = str(M[i, j])
        return out

    def gain_matrices(self, uses=()):
        """Gain name -> matrix, honouring a cited commutation of symbolic gains."""
        from ..derivation.backends import commuting_pairs as _commuting_pairs

        mats = {name: G.matrix for name, G in self.gains.items()}
        for a, b in _commuting_pairs(uses):
            Ga, Gb = self.gains.get(a), self.gains.get(b)
            if Ga is None or Gb is None or commute(Ga, Gb) is not None:
                continue  # decided by structure or numbers: use the gains as they are
            A = Ga.matrix
            coef = self.commute_symbols(a, b)
            M, Pk = sp.zeros(self.n), sp.eye(self.n)
            for k in range(self.n):
                M += coef[k] * Pk
                Pk = Pk * A
            mats[b] = M
        return mats

    def backend(self, uses=()):
        """The robot backend for the given cited assumptions (cached)."""
        from ..derivation.backends import RobotBackend

        key = tuple(sorted(u for u in uses if u.startswith("commute:") or u == "setpoint"))
        if key not in self._backends:
            self._backends[key] = RobotBackend(self, key, shared=self._backend_shared)
        return self._backends[key]

    def structures(self):
        return {name: G.structure for name, G in self.gains.items()}


def close_loop(robot, controller, gains=None, *, structures=None, trajectory=None, C=None, task=None,
               environment=None, target=None, options=None, force=None) -> ClosedLoop:
    """Close a controller around a robot.

    Parameters
    ----------
    robot : Manipulator
    controller : str or Controller
        ``"pd"``, ``"pd-gravity"``, ``"computed-torque"`` or ``"li-slotine"``.
    gains : dict, optional
        Gain values by name (``"Kd"`` or ``"K_d"``): text for the safe parser,
        sympy numbers/matrices, or :class:`Gain`. Missing gains are symbolic.
    structures : dict, optional
        Structure of symbolic gains (scalar, diagonal, symmetric, full).
    trajectory : {"setpoint", "tracking"}, optional
        Default: setpoint for pd/pd-gravity, tracking otherwise.
    C : sympy.Matrix, optional
        A hand-derived Coriolis matrix to audit.
    task : TaskSpace or str, optional
        The task space of a task-space controller (default: the tool point's
        non-constant coordinates, :func:`lyapkit.kinematics.task_space`); a
        string such as ``"x,y"`` names the coordinates.
    environment : Environment or str, optional
        The contact (``"wall:normal=0,1,offset=0.4,k=1e4"``, see
        :func:`lyapkit.control.environment.parse_environment`).
    target : sequence or str, optional
        The set point x_d (task space) or q_d (joint space) of a controller
        whose analysis depends on it; exact numbers.
    force : sequence or str, optional
        The force reference f_d (task space, exact numbers) of a force
        controller (``hybrid``): the force the tool should apply ON the
        environment.
    options : dict, optional
        Exact options of the analysis: ``rate`` (control rate in Hz, sampled
        with zero-order hold), ``approach_speed`` (m/s, the speed at first
        contact for the peak contact force); text for the safe parser or
        exact numbers, positive.

    Examples
    --------
    >>> import lyapkit as lk
    >>> loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": "diag(100, 50)"})
    >>> loop.gains["K_d"].structure, loop.gains["Lambda"].structure
    ('diagonal', 'diagonal')
    """
    ctrl = controller if isinstance(controller, Controller) else get_controller(controller)
    n = robot.n
    if ctrl.dof is not None and n != ctrl.dof:
        raise InputError(field=("robot", None), detail=f"{ctrl.name} is a controller for a {ctrl.dof}-joint robot "
                         f"(e.g. one-dof); {robot.name} has {n}")
    task, environment, target = _task_inputs(robot, ctrl, task, environment, target)
    sizes = {g: (task.m if g in ctrl.task_gains else n) for g in ctrl.gains}
    by_short = {gain_symbol_name(g): g for g in ctrl.gains}
    given = {}
    for key, val in (gains or {}).items():
        name = key if key in ctrl.gains else by_short.get(key)
        if name is None:
            raise InputError(field=("gain", key), detail=f"{ctrl.name} has no gain '{key}' "
                             f"(its gains: {', '.join(gain_symbol_name(g) for g in ctrl.gains)})")
        if name in given:
            raise InputError(field=("gain", key), detail=f"given twice (as {gain_symbol_name(name)})")
        if isinstance(val, Gain):
            if val.matrix.shape != (sizes[name], sizes[name]):
                raise InputError(field=("gain", key), detail=f"expected {sizes[name]}x{sizes[name]}, got "
                                 f"{val.matrix.shape[0]}x{val.matrix.shape[1]}")
            given[name] = val
        elif isinstance(val, str):
            given[name] = parse_gain(name, val, sizes[name])
        else:
            given[name] = gain_from_value(name, val, sizes[name])
    structs = dict(ctrl.default_structures)
    for key, s in (structures or {}).items():
        name = key if key in ctrl.gains else by_short.get(key)
        if name is None:
            raise InputError(field=("structure", key), detail=f"{ctrl.name} has no gain '{key}'")
        if s not in STRUCTURES:
            raise InputError(field=("structure", key), detail=f"unknown structure '{s}' (use {', '.join(STRUCTURES)})")
        if name in given:
            raise InputError(field=("structure", key), detail="the gain is given numerically; its structure is "
                             "read off the numbers")
        structs[name] = s
    all_gains = {g: given.get(g) or symbolic_gain(g, sizes[g], structs[g]) for g in ctrl.gains}
    if trajectory is None:
        setpoint = ctrl.setpoint_only
    elif trajectory in ("setpoint", "tracking"):
        setpoint = trajectory == "setpoint"
        if ctrl.setpoint_only and not setpoint:
            raise InputError(field=("trajectory", None), detail=f"{ctrl.name} is a set-point controller; its "
                             "analysis needs a constant q_d (trajectory='setpoint')")
    else:
        raise InputError(field=("trajectory", None), detail=f"expected 'setpoint' or 'tracking', got '{trajectory}'")
    if force is not None:
        if not ctrl.force_reference:
            raise InputError(field=("force", None), detail=f"{ctrl.name} takes no force reference")
        force = _exact_vector(force, task.m, "f", field="force")
    return ClosedLoop(robot, ctrl, all_gains, setpoint, C=C, task=task, environment=environment, target=target,
                      options=_options(options), force=force)


#: the exact options of an analysis: name -> (CLI option, unit)
OPTIONS = {"rate": ("--rate", "Hz"), "approach_speed": ("--approach-speed", "m/s")}


def _options(options):
    """Exact positive rationals for the analysis options (text for the safe parser or numbers)."""
    from ..parse import exact_value, parse_number

    out = {}
    for key, val in (options or {}).items():
        if val is None:
            continue
        if key not in OPTIONS:
            raise InputError(field=("option", key), detail=f"unknown analysis option (choose from {', '.join(OPTIONS)})")
        flag = OPTIONS[key][0]
        v = parse_number(val, what=flag) if isinstance(val, str) else exact_value(val, (flag.lstrip("-"), None))
        if not getattr(v, "is_Rational", False) or not v > 0:
            raise InputError(field=(flag.lstrip("-"), None), detail=f"expected a positive exact number, got {val}")
        out[key] = sp.Rational(v)
    return out


def _task_inputs(robot, ctrl, task, environment, target):
    """The task space, environment and set point of a loop, checked against the controller."""
    if not ctrl.task_space:
        if task is not None or environment is not None:
            what = "task" if task is not None else "environment"
            raise InputError(field=(what, None), detail=f"{ctrl.name} is a joint-space controller without "
                             "contact; a task space and an environment belong to the interaction controllers")
    else:
        from ..kinematics import TaskSpace, task_space
        from .environment import Environment, parse_environment

        if not isinstance(task, TaskSpace):
            task = task_space(robot, task)
        if environment is not None and not isinstance(environment, Environment):
            environment = parse_environment(environment, task.m, task.coords)
        if ctrl.square and task.m != robot.n:
            raise InputError(field=("task", None), detail=f"{ctrl.name} needs a square task Jacobian (as many task "
                             f"coordinates as joints): {robot.name} has {robot.n} joints, the task {task.m} "
                             f"({', '.join(task.coords)})")
        if environment is not None and environment.K.shape[0] != task.m:
            raise InputError(field=("environment", None), detail=f"has {environment.K.shape[0]} coordinates, the "
                             f"task {task.m} ({', '.join(task.coords)})")
    if target is not None:
        if ctrl.target is None:
            raise InputError(field=("target", None), detail=f"{ctrl.name} takes no set point (its analysis does "
                             "not depend on it)")
        k = task.m if ctrl.target == "x" else robot.n
        target = _exact_vector(target, k, ctrl.target)
    return task, environment, target


def _exact_vector(value, k, name, field="target"):
    """k exact rationals (text for the safe parser, or Python/numpy/sympy numbers) as a k x 1 sympy Matrix."""
    from ..parse import exact_value, parse_vector

    try:
        if isinstance(value, str):
            vals = parse_vector(value, k, what=f"{name}_d")
        else:
            vals = [v[0] if isinstance(v, (list, tuple)) else v
                    for v in (value.tolist() if hasattr(value, "tolist") else list(value))]
            vals = [exact_value(v, (field, None)) for v in vals]
    except InputError as exc:
        raise InputError(field=(field, None), detail=exc.detail or str(exc)) from None
    if len(vals) != k or not all(getattr(v, "is_Rational", False) for v in vals):
        raise InputError(field=(field, None), detail=f"expected {k} exact numbers for {name}_d, got "
                         f"{', '.join(map(str, vals))}")
    return sp.Matrix(vals)

"""A simulated run and the checks on it: V non-increasing, the certified envelope, divergence, saturation.

The checks are decisions about sampled data, and they say what they cover:
they look at the output samples only (not between them), within the stated
tolerances. They *enforce* (verdict HOLDS or FAILS) only when the run is the
situation the certificate is about: the certified controller, the exact
model (no mismatch), continuous control, no saturation. Otherwise the
observation is reported and the verdict is "not applicable".
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field

import numpy as np

from ..verdict import FAILS, HOLDS, INCONCLUSIVE

__all__ = ["Trajectory", "check_monotone", "check_envelope", "V_RTOL", "V_ATOL"]

V_RTOL = 1e-12  # allowed relative increase of V over its running minimum: round-off; integration error is
V_ATOL = 1e-16  # ... the per-sample slack |dV/dx| NOISE (reltol |x| + abstol); absolute: V(0) times this
NOISE = 1e3  # the state's error is taken as NOISE x (reltol |x| + abstol): CVODES' global error, with margin


def _slack(V, slack, rtol, atol):
    V = np.asarray(V, float)
    extra = np.zeros_like(V) if slack is None else np.asarray(slack, float)
    return rtol * np.abs(V) + atol * abs(V[0]) + extra


def check_monotone(V, slack=None, rtol=V_RTOL, atol=V_ATOL):
    """V non-increasing on the samples: V[k] <= min(V[:k]) (1 + rtol) + atol V[0] + slack[k].

    ``slack`` is a per-sample allowance for integration error (e.g. |dV/dx| times
    the state's error). Against the running minimum, so small increases cannot
    add up to a large one. Returns a dict with the verdict and the worst excess.
    """
    V = np.asarray(V, float)
    if V.size < 2:
        return {"verdict": HOLDS, "worst_increase": 0.0, "at_index": None}
    runmin = np.minimum.accumulate(V)[:-1]
    allowed = _slack(runmin, None, rtol, 0.0) + _slack(V, slack, 0.0, atol)[1:]
    rise = V[1:] - runmin
    k = int(np.argmax(rise - allowed))
    ok = bool(rise[k] <= allowed[k])
    return {"verdict": HOLDS if ok else FAILS, "worst_increase": float(max(rise.max(), 0.0)),
            "at_index": None if ok else k}


def check_envelope(t, V, rate, slack=None, rtol=V_RTOL, atol=V_ATOL):
    """V(t) <= V(0) exp(-rate t) (1 + rtol) + atol V(0) + slack on the samples. Returns a dict."""
    t, V = np.asarray(t, float), np.asarray(V, float)
    env = V[0] * np.exp(-rate * t)
    allow = _slack(V, slack, 0.0, atol)
    bound = env * (1 + rtol) + allow
    excess = V - bound
    k = int(np.argmax(excess))
    ok = bool(excess[k] <= 0)
    above = env > allow  # the ratio means something only above the noise level
    above[0] = False
    ratio = float(np.max(V[above] / env[above])) if above.any() else None
    return {"verdict": HOLDS if ok else FAILS, "max_ratio": ratio, "at_t": None if ok else float(t[k])}


def _finite(v):
    """JSON-safe: NaN and infinities become None, recursively."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, list):
        return [_finite(x) for x in v]
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    return v


@dataclass
class Trajectory:
    """One simulated run of a closed loop.

    Arrays are indexed by sample: ``t`` (N,), ``q``, ``qd``, ``q_d``, ``qd_d``,
    ``u`` (the applied torque), ``u_raw`` (the law before saturation), each
    (N, n); ``V``, ``Vdot`` (N,) for the controller's Lyapunov candidate
    (evaluated with the plant's true D; Vdot along the simulated closed loop).

    A task-space loop (e.g. ``stiffness``) has no joint reference (``q_d``,
    ``qd_d`` are None) and carries instead ``x`` and ``x_d`` (N, m), the task
    position and its set point, ``F_e`` (N, m), the contact force of the
    robot on the environment, and ``contact`` (N,) bool; its error ``e`` is
    x - x_d. ``environment`` describes the contact simulated (None in free
    space).
    """

    controller: str
    robot: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray
    u: np.ndarray
    u_raw: np.ndarray
    V: np.ndarray
    Vdot: np.ndarray
    integrator: str = ""
    compiled: bool = False
    note: str = ""
    reference: object = None
    candidate: str = ""
    stopped: dict | None = None
    torque_limit: tuple | None = None
    certificate: dict | None = None
    applicable: str | None = None
    gains: dict = field(default_factory=dict)
    V_slack: np.ndarray | None = None
    joint_kinds: tuple = ()  # "revolute" / "prismatic" per joint: the units of e and u in the figure
    x: np.ndarray | None = None
    x_d: np.ndarray | None = None
    F_e: np.ndarray | None = None
    contact: np.ndarray | None = None
    task_coords: tuple = ()
    environment: dict | None = None
    states: dict | None = None  # the law's own states by name, each (N, k): e.g. xi, the force-error integral
    force_reference: dict | None = None  # f_d of a force controller and how it was chosen
    V_partial: str | None = None  # why V does not measure the whole state (then a bounded V bounds nothing else)
    legs: dict | None = None  # a parallel platform: leg lengths and forces per sample, their limits
    steady_force: list | None = None  # the derived steady contact force at the final set point (spring laws)

    @property
    def task(self):
        """Whether this is a task-space loop (``x``, ``x_d``, ``F_e``, ``contact`` are set)."""
        return self.x is not None

    @property
    def diverged(self):
        """Where the run diverged (a dict with t and the reason), or None.

        The integration stops when the state is not finite, leaves |q|, |qd| <=
        DIVERGENCE_BOUND or CVODES fails. Not finite is divergence. Leaving the
        bound is divergence, except on a loop certified by ``verify`` (V positive
        definite) while V did not grow: a fast but decaying transient, so the run
        is only cut short (inconclusive). A CVODES failure is inconclusive.
        """
        st = self.stopped
        if st is None or st.get("kind") == "integrator":
            return None
        if st.get("kind") == "nonfinite" or not (self.certificate or {}).get("certified") or self.V_partial:
            return st
        ok = self._ok()
        V = self.V[ok]
        slack = None if self.V_slack is None else self.V_slack[ok]
        grew = V.size and (V[-1] > V[0] * (1 + 1e-6) or check_monotone(V, slack)["verdict"] == FAILS)
        return st if grew else None

    @property
    def e(self):
        """Tracking error q - q_d (joint loops) or x - x_d (task-space loops)."""
        return self.x - self.x_d if self.task else self.q - self.q_d

    @property
    def edot(self):
        """qd - qd_d (joint loops; None for a task-space loop)."""
        return None if self.task else self.qd - self.qd_d

    @property
    def n(self):
        return self.q.shape[1]

    @property
    def duration(self):
        return float(self.t[-1])

    @property
    def saturated(self):
        """Fraction of the output samples at which some torque was clipped (between samples is not seen)."""
        if self.torque_limit is None:
            return 0.0
        lim = np.asarray(self.torque_limit)[None, :]
        return float(np.mean(np.any(np.abs(self.u_raw) > lim * (1 + 1e-12), axis=1)))

    # -- summaries -------------------------------------------------------------
    def _ok(self):
        """Samples before divergence."""
        return np.all(np.isfinite(self.q), axis=1) & np.all(np.isfinite(self.qd), axis=1)

    def _repr_markdown_(self):
        """Jupyter: the run's summary (the same document as ``lyapkit simulate --format markdown``)."""
        from ..report import render
        from ..report.simulate import simulate_document

        return render(simulate_document([self.summary()]), "markdown")

    def summary(self):
        """The figures and checks of the run (JSON-ready)."""
        ok = self._ok()
        e = self.e[ok]
        en = np.linalg.norm(e, axis=1)
        u = self.u[ok]
        V, Vdot, t = self.V[ok], self.Vdot[ok], self.t[ok]
        slack = None if self.V_slack is None else self.V_slack[ok]
        mono = check_monotone(V, slack)
        cert = self.certificate or {}
        rate = cert.get("rate")
        env = check_envelope(t, V, rate, slack) if rate is not None and V[0] > 0 else None
        enforced = self.applicable is None and bool(cert.get("certified"))
        diverged = self.diverged
        out = {
            "controller": self.controller, "robot": self.robot, "duration": self.duration,
            "reference": self.reference.describe() if self.reference is not None else "",
            "candidate": self.candidate,
            "rms_error": float(np.sqrt(np.mean(en ** 2))), "max_error": float(en.max()),
            "final_error": float(en[-1]),
            "rms_error_per_joint": [float(v) for v in np.sqrt(np.mean(e ** 2, axis=0))],
            "max_torque": float(np.abs(u).max()),
            "max_torque_per_joint": [float(v) for v in np.abs(u).max(axis=0)],
            "saturated_fraction": self.saturated,
            "V0": float(V[0]), "V_final": float(V[-1]), "max_Vdot": float(Vdot.max()),
            "V_monotone": mono["verdict"] == HOLDS, "V_worst_increase": mono["worst_increase"],
            "envelope_held": None if env is None else env["verdict"] == HOLDS,
            "envelope_max_ratio": None if env is None else env["max_ratio"],
            "certified": None if self.certificate is None else bool(cert.get("certified")), "rate": rate,
            "checks_enforced": bool(enforced),
            "not_applicable": self.applicable,
            "V_partial": self.V_partial,
            "diverged": diverged is not None,
            "diverged_at": None if diverged is None else diverged["t"],
            "stopped_at": None if self.stopped is None else self.stopped["t"],
            "stop_reason": None if self.stopped is None else self.stopped["reason"],
            "integrator": self.integrator, "compiled": self.compiled, "compilation": self.note,
            "samples": int(ok.sum()),
        }
        verdict = HOLDS
        if diverged is not None or (enforced and (mono["verdict"] == FAILS
                                                  or (env is not None and env["verdict"] == FAILS))):
            verdict = FAILS
        elif self.stopped is not None:
            verdict = INCONCLUSIVE  # cut short: a CVODES failure, or a certified loop leaving the range
        out["verdict"] = verdict
        if self.task:
            out.update(self._task_summary(ok))
        if self.force_reference is not None:
            out["force_reference"] = self.force_reference
        if self.legs is not None:
            L, F, lim = self.legs["lengths"][ok], self.legs["forces"][ok], self.legs["limits"]
            inside = bool(np.all(L >= lim[:, 0]) and np.all(L <= lim[:, 1]))
            # a leg's force is not determined where J(x) is singular (NaN there): its peak is then unknown (None)
            out["platform"] = {"length_min": L.min(axis=0).tolist(), "length_max": L.max(axis=0).tolist(),
                               "limits": lim.tolist(), "within_limits": inside,
                               "force_peak": np.abs(F).max(axis=0).tolist(), "force_final": F[-1].tolist(),
                               "force_undetermined": int(np.sum(~np.all(np.isfinite(F), axis=1)))}
            if not inside and verdict == HOLDS:
                out["verdict"] = FAILS
        if self.steady_force is not None and self.task:
            out["steady_force"] = {"derived": list(self.steady_force),
                                   "final": [float(v) for v in self.F_e[ok][-1]],
                                   "x_d": [float(v) for v in self.x_d[ok][-1]]}
        return _finite(out)

    def _task_summary(self, ok):
        """The task-space keys of :meth:`summary`: the set point, the final x, the contact events."""
        from .contact import contact_events

        x = self.x[ok]
        out = {"task": {"coords": list(self.task_coords), "x_d": [float(v) for v in self.x_d[ok][-1]],
                        "x_final": [float(v) for v in x[-1]],
                        "target": self.reference.describe() if self.reference is not None else ""},
               "environment": self.environment, "contact": None}
        if self.environment is not None:
            out["contact"] = contact_events(self.t[ok], self.contact[ok], self.F_e[ok])
        return out

    # -- output ---------------------------------------------------------------
    def columns(self):
        """(name, array) pairs of the per-sample data."""
        cols = [("t", self.t)]
        if self.task:  # joints, then the task: x, x_d, e = x - x_d (m each), u (n), F_e (m), contact (0/1)
            groups = (("q", self.q), ("qd", self.qd), ("x", self.x), ("x_d", self.x_d), ("e", self.e),
                      ("u", self.u), ("F_e", self.F_e))
        else:
            groups = (("q", self.q), ("qd", self.qd), ("q_d", self.q_d), ("qd_d", self.qd_d), ("e", self.e),
                      ("u", self.u))
        for name, arr in groups:
            cols += [(f"{name}{i + 1}", arr[:, i]) for i in range(arr.shape[1])]
        if self.task:
            cols.append(("contact", self.contact.astype(float)))
        for name, arr in (self.states or {}).items():
            cols += [(f"{name}{i + 1}", arr[:, i]) for i in range(arr.shape[1])]
        cols += [("V", self.V), ("Vdot", self.Vdot)]
        return cols

    def to_csv(self, path=None):
        """The samples as CSV text (written atomically to ``path`` when given)."""
        cols = self.columns()
        buf = io.StringIO()
        buf.write(",".join(c for c, _ in cols) + "\n")
        np.savetxt(buf, np.column_stack([a for _, a in cols]), fmt="%.17g", delimiter=",")
        text = buf.getvalue()
        if path is not None:
            from .plot import write_atomic

            write_atomic(path, text.encode())
        return text

    def to_dict(self, samples=True):
        """Summary and (optionally) the samples as lists."""
        d = self.summary()
        if samples:
            d["samples_data"] = {c: _finite([float(v) for v in a]) for c, a in self.columns()}
        return d

    def plot(self, path, compare=None):
        """Tracking error, V(t) (log) with the certified envelope, torques; overlay of ``compare``."""
        from .plot import plot_trajectories

        plot_trajectories(path, [self] + ([compare] if compare is not None else []))

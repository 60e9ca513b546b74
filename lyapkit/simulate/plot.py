"""Figures of simulated runs (matplotlib, non-interactive Agg backend), written atomically."""

from __future__ import annotations

import io
import os
import tempfile

import numpy as np

from ..errors import InputError

__all__ = ["PLOT_FORMATS", "figure_bytes", "make_figure", "noise_floor", "plot_trajectories", "v_limits",
           "write_atomic", "write_together"]

MAX_POINTS = 2000
PLOT_FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}


def plot_format(path):
    """The figure format from the file extension (png, pdf, svg), or a clear error."""
    ext = os.path.splitext(str(path))[1].lower()
    if ext not in PLOT_FORMATS:
        raise InputError(f"--plot {path}: expected a .png, .pdf or .svg file name")
    return PLOT_FORMATS[ext]


def write_atomic(path, data: bytes):
    """Write a file through a temporary in the same directory, renamed into place (never half-written)."""
    write_together([("", path, data)])


def write_together(items):
    """Write several outputs [(option, path, bytes)]: every temporary first, then all renamed into place.

    If any temporary cannot be written, none of the files is touched (earlier
    temporaries are removed) and the error names the option.
    """
    temps = []
    try:
        for opt, path, data in items:
            path = os.fspath(path)
            d = os.path.dirname(os.path.abspath(path))
            try:
                fd, tmp = tempfile.mkstemp(prefix=".lyapkit-", dir=d)
                temps.append((tmp, path))
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
                umask = os.umask(0)
                os.umask(umask)
                os.chmod(tmp, 0o666 & ~umask)
            except OSError as exc:
                raise InputError(f"{opt} {path}: cannot write ({exc.strerror or exc})".strip()) from None
        for tmp, path in temps:
            os.replace(tmp, path)
        temps = []
    finally:
        for tmp, _ in temps:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def plot_trajectories(path, runs):
    """One figure: q against q_d, tracking error, V(t) (log) with the certified envelope and noise floor, u."""
    write_atomic(path, figure_bytes(path, runs))


def figure_bytes(path, runs):
    """The figure of :func:`plot_trajectories` as bytes in the format of ``path``'s extension."""
    fmt = plot_format(path)
    fig = make_figure(runs)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt)
    return buf.getvalue()


#: The V axis reaches this many decades below the smallest V above the numerical noise floor.
V_DECADES_BELOW = 3

_UNITS = {"revolute": ("rad", "N m"), "prismatic": ("m", "N")}
# one colour family per controller with --compare: joints are shades (and line styles) of it
_FAMILIES = ("Blues", "Oranges", "Greens", "Purples")
_RUN_COLOURS = ("C0", "C1", "C2", "C4")
_JOINT_STYLES = ("-", "--", "-.", ":")


def _units(kinds, n, which):
    """Per-joint units of e (which=0) or u (which=1), and the axis label's unit text."""
    per = [_UNITS.get(k, ("", ""))[which] for k in (tuple(kinds) or ("revolute",) * n)]
    distinct = sorted(set(per) - {""})
    if len(distinct) == 1:
        return per, distinct[0]
    return per, " or ".join(dict.fromkeys(x for x in per if x))  # mixed joints: per joint in the legend


def _joint_colour(r, i, n, compare):
    """Colour of joint i of run r: tab10 per joint for one run; a family per controller with --compare."""
    if not compare:
        return f"C{i % 10}"
    from matplotlib import colormaps

    shade = 0.85 if n == 1 else 0.95 - 0.5 * i / (n - 1)
    return colormaps[_FAMILIES[r % len(_FAMILIES)]](shade)


def noise_floor(run, idx=None):
    """The checks' integration-noise allowance on V at the samples (V(0) V_ATOL plus the per-sample slack)."""
    from .trajectory import V_ATOL

    idx = slice(None) if idx is None else idx
    V0 = abs(float(run.V[0])) if len(run.V) else 0.0
    slack = 0.0 if run.V_slack is None else np.asarray(run.V_slack, float)[idx]
    return V_ATOL * V0 + slack * np.ones_like(np.asarray(run.t, float)[idx])


def v_limits(runs):
    """The y-limits of the V axis: V's own range over the runs, floored a few decades below V's smallest
    value above the noise floor (the certified envelope and V inside the noise do not stretch the axis).

    None when no run has a positive V.
    """
    hi, lo_all, lo_clean = 0.0, np.inf, np.inf
    for run in runs:
        V = np.asarray(run.V, float)
        ok = np.isfinite(V) & (V > 0)
        if not ok.any():
            continue
        hi = max(hi, float(V[ok].max()))
        lo_all = min(lo_all, float(V[ok].min()))
        clean = ok & (V > noise_floor(run))
        if clean.any():
            lo_clean = min(lo_clean, float(V[clean].min()))
    if hi <= 0:
        return None
    if np.isfinite(lo_clean):
        lo = max(lo_all, lo_clean * 10.0 ** -V_DECADES_BELOW)
    else:
        lo = lo_all
    lo = min(lo, hi / 10)  # at least a decade shown
    return lo / 2, hi * 2


def make_figure(runs):
    """The matplotlib Figure of one run or two (--compare): q against q_d, e, V(t) with the certified
    envelope and the noise floor, and u. Axes in that order (``fig.axes``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # no pyplot: no GUI backend, no global state, faster import

    if runs[0].task:
        return _task_figure(runs)
    fig = Figure(figsize=(8, 11.5))
    FigureCanvasAgg(fig)
    ax_q, ax_e, ax_V, ax_u = fig.subplots(4, 1, sharex=True)
    compare = len(runs) > 1
    n = runs[0].n
    e_units, e_label = _units(runs[0].joint_kinds, n, 0)
    u_units, u_label = _units(runs[0].joint_kinds, n, 1)
    lims = v_limits(runs)
    floor = lims[0] if lims else None
    for r, run in enumerate(runs):
        label = run.controller
        step = max(1, len(run.t) // MAX_POINTS)  # a figure shows ~1000 pixels; keep the first and last sample
        idx = np.unique(np.r_[np.arange(0, len(run.t), step), len(run.t) - 1])
        t = run.t[idx]
        for i in range(run.n):
            colour = _joint_colour(r, i, run.n, compare)
            ls = _JOINT_STYLES[i % len(_JOINT_STYLES)] if compare else "-"
            if r == 0:  # the reference is the same for both runs
                ax_q.plot(t, run.q_d[idx, i], color="0.15", lw=0.9, ls=(0, (4, 2)),
                          label="q_d (reference)" if i == 0 else None)
            ax_q.plot(t, run.q[idx, i], ls, color=colour, label=f"{label}: q{i + 1} [{e_units[i]}]")
            ax_e.plot(t, run.e[idx, i], ls, color=colour, label=f"{label}: e{i + 1} [{e_units[i]}]")
            ax_u.plot(t, run.u[idx, i], ls, color=colour, label=f"{label}: u{i + 1} [{u_units[i]}]")
        colour = _RUN_COLOURS[r % len(_RUN_COLOURS)] if compare else "C3"
        V = np.where(run.V[idx] > 0, run.V[idx], np.nan)
        ax_V.semilogy(t, V, "-", color=colour, lw=1.4, label=f"{label}: V ({run.candidate})")
        noise = noise_floor(run, idx)
        if floor is not None and run.V[0] > 0:  # V below this is what the checks allow as integration noise
            ax_V.fill_between(t, floor, np.maximum(noise, floor), color="0.87", lw=0, zorder=0,
                              label="within numerical noise (the checks' allowance)" if r == 0 else None)
        cert = run.certificate or {}
        if cert.get("rate") is not None and run.V[0] > 0:
            env = run.V[0] * np.exp(-cert["rate"] * t)
            env = np.where(env > noise, env, np.nan)  # below the noise floor the envelope says nothing
            note = "" if run.applicable is None else " (not applicable to this run)"
            ax_V.semilogy(t, env, "--", color=colour, alpha=1.0 if run.applicable is None else 0.45, lw=1,
                          label=f"{label}: certified V(0) exp(-{cert['rate']:.3g} t){note}")
    if lims is not None:
        ax_V.set_ylim(*lims)
    ax_q.set_ylabel(f"joint position q, q_d [{e_label}]")
    ax_e.set_ylabel(f"tracking error e = q - q_d [{e_label}]")
    ax_V.set_ylabel("V(t)")
    what = {"N m": "torque", "N": "force"}.get(u_label, "torque / force")
    ax_u.set_ylabel(f"joint {what} u [{u_label}]")
    ax_u.set_xlabel("t [s]")
    for ax in (ax_q, ax_e, ax_V, ax_u):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best", framealpha=0.8, ncol=2 if compare or n > 3 else 1)
    title = " vs ".join(f"{run.controller}" for run in runs)
    fig.suptitle(f"{title} on {runs[0].robot}: {runs[0].reference.describe()}", fontsize=10)
    fig.subplots_adjust(left=0.11, right=0.97, top=0.96, bottom=0.05, hspace=0.12)
    return fig


def _task_figure(runs):
    """A task-space run: joint q, task position x against x_d (and the wall), e = x - x_d, V(t), u and,
    with an environment, the contact force F_e with the contact intervals shaded. Axes in that order."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    run = runs[0]
    env = run.environment
    rows = (6 if env is not None else 5) + (run.legs is not None)
    fig = Figure(figsize=(8, 2.4 * rows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True)
    ax_q, ax_x, ax_e, ax_V, ax_u = axes[:5]
    step = max(1, len(run.t) // MAX_POINTS)
    idx = np.unique(np.r_[np.arange(0, len(run.t), step), len(run.t) - 1])
    t = run.t[idx]
    e_units, e_label = _units(run.joint_kinds, run.n, 0)
    u_units, u_label = _units(run.joint_kinds, run.n, 1)
    for i in range(run.n):
        ax_q.plot(t, run.q[idx, i], color=f"C{i % 10}", label=f"q{i + 1} [{e_units[i]}]")
        ax_u.plot(t, run.u[idx, i], color=f"C{i % 10}", label=f"u{i + 1} [{u_units[i]}]")
    coords = run.task_coords or tuple(f"x{i + 1}" for i in range(run.x.shape[1]))
    for i, c in enumerate(coords):
        ax_x.plot(t, run.x[idx, i], color=f"C{i % 10}", label=f"{c} [m]")
        ax_x.plot(t, run.x_d[idx, i], color=f"C{i % 10}", lw=0.9, ls=(0, (4, 2)), label=f"{c}_d (set point)")
        ax_e.plot(t, run.e[idx, i], color=f"C{i % 10}", label=f"{c} - {c}_d [m]")
    V = np.where(run.V[idx] > 0, run.V[idx], np.nan)
    ax_V.semilogy(t, V, "-", color="C3", lw=1.4, label=f"V ({run.candidate}"
                  + (", unilateral contact potential)" if env is not None and env.get("unilateral") else ")"))
    lims = v_limits([run])
    if lims is not None:
        ax_V.set_ylim(*lims)
    ax_q.set_ylabel(f"joint position q [{e_label}]")
    ax_x.set_ylabel("task position x, x_d [m]")
    ax_e.set_ylabel("task error x - x_d [m]")
    ax_V.set_ylabel("V(t)")
    ax_u.set_ylabel(f"joint {dict({'N m': 'torque', 'N': 'force'}).get(u_label, 'torque / force')} u [{u_label}]")
    shown = list(axes)
    if env is not None:
        ax_F = axes[5]
        for i, c in enumerate(coords):
            ax_F.plot(t, run.F_e[idx, i], color=f"C{i % 10}", label=f"F_e,{c} [N]")
        touching = run.contact[idx].astype(float)
        if touching.any():
            for ax in (ax_x, ax_F):
                ax.fill_between(t, 0, 1, where=touching > 0, transform=ax.get_xaxis_transform(), color="0.9",
                                lw=0, zorder=0, label="in contact" if ax is ax_F else None)
        ax_F.set_ylabel("contact force F_e [N]\n(robot on environment)")
    if run.legs is not None:  # a parallel platform: the actuators' forces f = J^-T u
        ax_f = axes[-1]
        for i in range(run.legs["forces"].shape[1]):
            ax_f.plot(t, run.legs["forces"][idx, i], color=f"C{i % 10}", label=f"f{i + 1} [N]")
        ax_f.set_ylabel("leg force f = J^-T u [N]")
    axes[-1].set_xlabel("t [s]")
    for ax in shown:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best", framealpha=0.8, ncol=2 if run.n > 3 else 1)
    where = "" if env is None else f", {env.get('text')}"
    fig.suptitle(f"{run.controller} on {run.robot}: {run.reference.describe()}{where}", fontsize=9)
    fig.subplots_adjust(left=0.12, right=0.97, top=0.96, bottom=0.05, hspace=0.12)
    return fig

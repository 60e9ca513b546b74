"""Figures of simulated runs (matplotlib, non-interactive Agg backend), written atomically."""

from __future__ import annotations

import io
import os
import tempfile

import numpy as np

from ..errors import InputError

__all__ = ["PLOT_FORMATS", "figure_bytes", "plot_trajectories", "write_atomic", "write_together"]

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
    """One figure: tracking error per joint, V(t) on a log scale with the certified envelope, torques."""
    write_atomic(path, figure_bytes(path, runs))


def figure_bytes(path, runs):
    """The figure of :func:`plot_trajectories` as bytes in the format of ``path``'s extension."""
    fmt = plot_format(path)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # no pyplot: no GUI backend, no global state, faster import

    from .trajectory import V_ATOL

    fig = Figure(figsize=(8, 9))
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    styles = ["-", "--", ":"]
    for r, run in enumerate(runs):
        ls = styles[r % len(styles)]
        label = run.controller
        step = max(1, len(run.t) // MAX_POINTS)  # a figure shows ~1000 pixels; keep the first and last sample
        idx = np.unique(np.r_[np.arange(0, len(run.t), step), len(run.t) - 1])
        t = run.t[idx]
        for i in range(run.n):
            axes[0].plot(t, run.e[idx, i], ls, color=f"C{i}", label=f"{label}: e{i + 1}")
            axes[2].plot(t, run.u[idx, i], ls, color=f"C{i}", label=f"{label}: u{i + 1}")
        V = np.where(run.V[idx] > 0, run.V[idx], np.nan)
        axes[1].semilogy(t, V, ls, color=f"C{run.n + r}", label=f"{label}: V ({run.candidate})")
        if r == 0 and run.V[0] > 0:
            noise = V_ATOL * run.V[0] + (0 if run.V_slack is None else run.V_slack[idx])
            axes[1].semilogy(t, noise * np.ones_like(t), ":", color="0.6", lw=0.8,
                             label="integration-noise allowance of the checks")
        cert = run.certificate or {}
        if cert.get("rate") is not None and run.V[0] > 0:
            env = run.V[0] * np.exp(-cert["rate"] * t)
            note = "" if run.applicable is None else " (not applicable to this run)"
            axes[1].semilogy(t, env, ls, color="0.4" if run.applicable is None else "0.75", lw=1,
                             label=f"{label}: certified V(0) exp(-{cert['rate']:.3g} t){note}")
    axes[0].set_ylabel("tracking error e = q - q_d")
    axes[1].set_ylabel("V(t)")
    axes[2].set_ylabel("joint torque u")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best", framealpha=0.8)
    title = " vs ".join(f"{run.controller}" for run in runs)
    fig.suptitle(f"{title} on {runs[0].robot}: {runs[0].reference.describe()}", fontsize=10)
    fig.subplots_adjust(left=0.11, right=0.97, top=0.95, bottom=0.06, hspace=0.12)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt)
    return buf.getvalue()

"""The teaching handout of ``lyapkit report``: one document from the objects the other commands report.

:func:`handout` assembles, for a controller closed around a robot with numeric gains:

* the title and the summary verdict (first, so a refuted loop says so on its first page);
* the robot: a figure of the arm drawn from its kinematics at a few configurations, and its parameters;
* its dynamics with the structural checks (:func:`lyapkit.report.dynamics.dynamics_document`);
* the controller, the closed loop and the Lyapunov derivation step by step, the theorem and its
  hypotheses (:func:`lyapkit.report.derive.derive_document` of :func:`lyapkit.lyapunov.analyze`);
* the certificate (:func:`lyapkit.report.verify.verify_document` of :func:`lyapkit.certify.verify`);
* the simulation figure (tracking error, V(t) with the certified envelope, torques, and the contact
  force where there is contact: :func:`lyapkit.simulate.plot.plot_trajectories`);
* the pitfalls computed for this robot and the exercises with computed answers
  (:mod:`lyapkit.report.teaching`).

Every equation comes from the same objects as the terminal reports (DESIGN.md decision 6); the
figures are files written next to the output, referenced by relative path.
"""

from __future__ import annotations

import math
from pathlib import Path

from .document import Document, List, Paragraph, Section, Table

__all__ = ["handout", "arm_figure", "derivation_handout", "GALLERY", "build_gallery"]

#: the gallery's handouts: name -> (controller, robot, gains, options of close_loop, teaching section)
GALLERY = {
    "li-slotine-planar2": ("li-slotine", "planar2", {"Kd": "100", "Lambda": "20"}, {}, True),
    "li-slotine-puma560": ("li-slotine", "puma560", {"Kd": "100", "Lambda": "20"}, {}, False),
    "pd-gravity-planar2": ("pd-gravity", "planar2", {"Kp": "100", "Kd": "20"}, {}, False),
    "computed-torque-planar2": ("computed-torque", "planar2", {"Kp": "100", "Kv": "20"}, {}, False),
    "stiffness-1dof": ("stiffness-1dof", "one-dof", {"Kp": "400", "Kv": "40"},
                       {"environment": "wall:normal=-1,offset=-0.3,k=1e4", "target": "0.305"}, False),
    "stiffness-planar2": ("stiffness", "planar2", {"Kp": "diag(500,500)", "Kv": "diag(50,50)"},
                          {"environment": "wall:normal=0,1,offset=0.4,k=5e3..2e4", "target": "1.2,0.38"}, False),
    "impedance-planar2": ("impedance", "planar2", {"Md": "diag(1,1)", "Bd": "diag(40,40)", "Kd": "diag(400,400)"},
                          {"environment": "wall:normal=0,1,offset=0.4,k=5e3..2e4", "target": "0.5,0.395",
                           "options": {"approach_speed": "0.1"}}, False),
    "stiffness-jd-stewart": ("stiffness-jd", "stewart", {"Kp": "2000", "Kv": "400"},
                             {"environment": "spring:K=diag(0,0,20000),x=0,0,0.72,B=diag(200,200,0)",
                              "target": "0,0,0.73"}, False),
}


def _arm_points(robot, q):
    """World positions of the base and every body frame origin at joint values q (floats)."""
    from ..dynamics import Frames

    R, chain = robot.ring, robot.chain
    frames = Frames(R, chain, robot.substituted or None)
    pts = [(math.cos(v), math.sin(v)) if k == "revolute" else v for v, k in zip(q, robot.kinds)]
    zero = [0.0] * robot.n
    out = [(0.0, 0.0, 0.0)]
    for idx in range(len(chain.bodies)):
        _, pw = frames.world[idx]
        out.append(tuple(float(R.evaluate(p, pts, zero, zero, robot.params)) for p in pw))
    return out


def _platform_figure(robot, path):
    """A parallel platform from the side (x-z) and from above (x-y): base, legs and platform at the home pose
    and at two corners of its workspace box, the tool point marked."""
    import matplotlib.pyplot as plt
    import numpy as np

    from ..parallel import platform_kinematics

    pk = platform_kinematics(robot)
    home = pk.home
    lo = np.array([float(a) for a, _ in robot.chain.platform.workspace])
    hi = np.array([float(b) for _, b in robot.chain.platform.workspace])
    poses = [("home", home), ("box corner (upper)", hi), ("box corner (lower)", lo)]
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.6))
    for (label, x), colour in zip(poses, ("C0", "C1", "C2")):
        top = pk.legs(x) + pk.base  # the platform anchors in the base frame
        tool = pk.tool_point(x)
        for ax, (a, b) in zip(axes, ((0, 2), (0, 1))):
            for i in range(6):
                ax.plot([pk.base[i, a], top[i, a]], [pk.base[i, b], top[i, b]], "-", color=colour, lw=1)
            ring = np.vstack([top, top[:1]])
            ax.plot(ring[:, a], ring[:, b], "-", color=colour, lw=2, label=f"{label}: x = (" +
                    ", ".join(f"{v:.2g}" for v in x) + ")" if a == 0 and b == 2 else None)
            ax.plot([tool[a]], [tool[b]], "x", color=colour, ms=7)
    for ax, (a, b) in zip(axes, ((0, 2), (0, 1))):
        ring = np.vstack([pk.base, pk.base[:1]])
        ax.plot(ring[:, a], ring[:, b], "-k", lw=2)
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=6, loc="lower center")
    fig.suptitle(f"{robot.name}: base (black), legs and platform at three poses, tool point x (side and top views)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None} if str(path).endswith(".png") else None)
    plt.close(fig)
    return path


def arm_figure(robot, path, configurations=None):
    """Draw the arm at a few configurations (its frame origins joined) and save the figure to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if robot.chain.platform is not None and configurations is None:
        return _platform_figure(robot, path)
    n = robot.n
    if configurations is None:
        configurations = [[0.0] * n, [0.5] * n, [0.9 * (-1) ** i for i in range(n)]]
    chains = [_arm_points(robot, q) for q in configurations]
    spread = [max(p[k] for c in chains for p in c) - min(p[k] for c in chains for p in c) for k in range(3)]
    axes = sorted(range(3), key=lambda k: -spread[k])[:2]
    axes.sort()
    names = "xyz"
    fig, ax = plt.subplots(figsize=(5, 4))
    for q, pts in zip(configurations, chains):
        xs, ys = [p[axes[0]] for p in pts], [p[axes[1]] for p in pts]
        ax.plot(xs, ys, "-o", lw=2, ms=4, label="q = (" + ", ".join(f"{v:.2g}" for v in q) + ")")
    ax.set_xlabel(f"{names[axes[0]]} [m]")
    ax.set_ylabel(f"{names[axes[1]]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{robot.name}: the arm at three configurations ({names[axes[0]]}-{names[axes[1]]} plane)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None} if str(path).endswith(".png") else None)
    plt.close(fig)
    return path


def _param_table(robot):
    rows = tuple((str(k), str(v)) for k, v in robot.params.items())
    kinds = ", ".join(robot.kinds)
    return (Paragraph(f"{robot.name}: {robot.n} joints ({kinds})."),
            Table(("parameter", "value"), rows) if rows else Paragraph("No symbolic parameters."))


def handout(loop, out_dir, *, stem="handout", simulate=True, duration=5.0, teaching=True):  # noqa: C901
    """The handout document of a closed loop with numeric gains; figures are written to ``out_dir``.

    Returns (Document, list of figure paths written).
    """
    from ..certify.verify import verify
    from ..lyapunov import analyze
    from ..properties import run_checks
    from .derive import derive_document
    from .document import Figure
    from .dynamics import dynamics_document
    from .verify import verify_document

    out_dir = Path(out_dir)
    robot, ctrl = loop.robot, loop.controller
    figures = []
    pending = _start_teaching(loop) if teaching else None  # on the other core, while the rest is computed
    a = analyze(loop)
    res = verify(loop).to_dict()
    verdict = res["verdict"]
    mark = {"holds": "✓ certified", "fails": "✗ refuted", "inconclusive": "? inconclusive"}[verdict]
    summary = [Paragraph(f"Verdict: {mark}: {ctrl.title} on {robot.name} ({res['theorem']['name']})."
                         + (f" Guaranteed exponential rate alpha = {res['rate']:.6g}." if res.get("rate") else ""))]
    if verdict != "holds":
        first = next((c for c in res["claims"] if c["verdict"] != "holds"), None)
        if first is not None:
            summary.append(Paragraph(f"The first claim that is not established: {first['name']}: "
                                     f"{first['verdict']} ({first['detail']})."))
    gains = ", ".join(f"{k} = {v}" for k, v in _gain_text(loop).items())
    summary.append(Paragraph(f"Gains: {gains}."))
    arm = out_dir / f"{stem}-arm.png"
    arm_figure(robot, arm)
    figures.append(arm)
    robot_sec = Section("The robot", (Figure(arm.name, f"{robot.name} drawn from its kinematics"),
                                      *_param_table(robot)))
    dyn = dynamics_document(robot, run_checks(robot))
    der = derive_document(a)
    ver = verify_document(res)
    sections = [Section("Summary", tuple(summary)), robot_sec,
                Section("Dynamics and their structural properties", dyn.children),
                Section("Controller, closed loop and Lyapunov analysis", der.children),
                Section("Certificate", ver.children)]
    if simulate:
        cert = {"certified": verdict == "holds", "verdict": verdict, "rate": res["rate"],
                "rate_exact": res["rate_exact"], "envelope": res["envelope"]}
        sim = _simulation(loop, out_dir, stem, duration, cert)
        if sim is not None:
            sec, paths = sim
            sections.append(sec)
            figures += paths
    if teaching:
        sections += _finish_teaching(pending, loop)
    title = f"{ctrl.title} on {robot.name}"
    return Document(title, tuple(sections), meta={"verdict": verdict}), figures


def _gain_text(loop):
    from ..control.gains import gain_symbol_name

    out = {}
    for name, G in loop.gains.items():
        M = G.matrix
        if M.is_diagonal() and len(set(M.diagonal())) == 1:
            out[gain_symbol_name(name)] = str(M[0, 0])
        elif M.is_diagonal():
            out[gain_symbol_name(name)] = "diag(" + ", ".join(map(str, M.diagonal())) + ")"
        else:
            out[gain_symbol_name(name)] = str(M.tolist())
    return out


def _simulation(loop, out_dir, stem, duration, certificate=None):
    """The simulation figure and a short table (None when the loop cannot be simulated here)."""
    from ..errors import InputError
    from ..simulate.api import simulate
    from ..simulate.plot import plot_trajectories
    from .document import Figure

    try:
        run = simulate(loop, duration=duration, certify=True, certificate=certificate)
    except InputError as exc:
        return Section("Simulation", (Paragraph(f"Not simulated: {exc}"),)), []
    path = out_dir / f"{stem}-simulation.png"
    plot_trajectories(str(path), [run])
    s = run.summary()
    rows = tuple((k, f"{s[k]:.4g}" if isinstance(s.get(k), float) else str(s.get(k)))
                 for k in ("rms_error", "max_error", "final_error", "max_torque", "V0", "V_final", "V_monotone")
                 if k in s)
    return Section("Simulation", (
        Paragraph(f"{duration:g} s of the compiled closed loop from its default start: tracking error, V(t) with "
                  "the certified envelope (where there is one), torques, and the contact force where there is "
                  "contact."),
        Figure(path.name, "simulation of the closed loop"),
        Table(("quantity", "value"), rows))), [path]


_TEACHING_LOOP = None  # the loop a forked worker computes the teaching sections of

#: the teaching work split between the forked worker and the main process (after its own work, when the
#: generic instances of the Li-Slotine steps are already built): about equal shares on two cores
_WORKER_PITFALLS, _MAIN_PITFALLS = "cd", "ab"


def _teaching_job():
    return _teaching_parts(_TEACHING_LOOP, _WORKER_PITFALLS, exercises=True)


def _start_teaching(loop):
    """The worker's share of the teaching sections computed in a forked worker process (pitfalls and
    exercises are independent of the rest of the handout), or None where forking is not available (then
    everything is computed in order)."""
    import multiprocessing
    import os

    global _TEACHING_LOOP
    if (os.cpu_count() or 1) < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return None
    _TEACHING_LOOP = loop
    try:
        pool = multiprocessing.get_context("fork").Pool(1)
        return pool, pool.apply_async(_teaching_job)
    except (OSError, ValueError):
        return None


def _finish_teaching(pending, loop):
    if pending is None:
        return _teaching(loop)
    mine = _teaching_parts(loop, _MAIN_PITFALLS, exercises=False)
    pool, job = pending
    theirs = None
    try:
        theirs = job.get(timeout=300)  # bounded: a worker that hangs is abandoned, its share computed here
    except Exception:  # noqa: BLE001 - a worker that could not return its result: compute here instead
        pool.terminate()
    else:
        pool.close()
    pool.join()
    if theirs is None:
        theirs = _teaching_parts(loop, _WORKER_PITFALLS, exercises=True)
    return _teaching_sections(mine[0] + theirs[0], theirs[1])


def _teaching(loop):
    """Pitfalls and exercises, computed for this robot (:mod:`lyapkit.report.teaching`)."""
    pits, ex = _teaching_parts(loop, "abcd", exercises=True)
    return _teaching_sections(pits, ex)


def _teaching_parts(loop, which, exercises):
    """(pitfall sections for the letters ``which`` in order, exercises or None)."""
    from . import teaching
    from ..derivation.written import sources_folder

    robot = loop.robot
    nodes = [Section(p.title, (Paragraph(f"{p.statement} Verdict: {p.verdict}."), *p.nodes))
             for p in teaching.pitfalls(robot, which=which)]
    if not exercises:
        return nodes, None
    folder = sources_folder()
    wrong = folder / "stiffness-ndof.as-written.toml" if folder is not None else None
    ex = teaching.exercises(robot, derivation=str(wrong) if wrong is not None and wrong.exists() else None)
    return nodes, ex


def _teaching_sections(pitfall_nodes, ex):
    qa = [Section(f"Exercise {k}", (Paragraph(e.question), *e.nodes)) for k, e in enumerate(ex, start=1)]
    answers = Section("Answers", tuple(List((f"{k}. {e.answer}",)) for k, e in enumerate(ex, start=1)))
    return [Section("Pitfalls, computed for this robot", tuple(pitfall_nodes)),
            Section("Appendix: exercises", tuple(qa) + (answers,))]


def derivation_handout(path, display=None):
    """The document of a checked derivation file; an as-written file is shown beside its corrected version.

    ``display``: the folder name shown for the files (the gallery shows ``derivations/NAME``, not a path of
    the machine that built it).
    """
    from ..derivation.written import check_written, load_derivation
    from .check import check_document

    from dataclasses import replace

    p = Path(path)

    def load(q):
        wd = load_derivation(q)
        if display is not None:
            wd.path = f"{display}/{q.name}"
        return wd

    first = check_written(load(p))
    docs, verdict = [check_document(first)], first.verdict
    twin = None
    if p.name.endswith(".as-written.toml"):
        twin = p.with_name(p.name.replace(".as-written.toml", ".corrected.toml"))
    if twin is not None and twin.exists():
        docs.append(check_document(check_written(load(twin))))
    if len(docs) == 1:
        return replace(docs[0], meta={"verdict": verdict})
    a, b = docs
    return Document(a.title.replace("(as written)", "").strip() + ": as written and corrected", (
        Section("As written", a.children), Section("Corrected", b.children)), meta={"verdict": verdict})


def build_gallery(folder, *, pdf=True, only=None, derivations=None):
    """Write the gallery: a handout per :data:`GALLERY` entry and per derivation file, Markdown (and PDF),
    figures beside them, and ``README.md`` indexing them. Reproducible: a fresh certificate cache, no
    timestamps. Returns the paths written.
    """
    import os
    import tempfile

    from ..control import close_loop
    from ..dynamics import load_robot

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written, index = [], []
    old = os.environ.get("LYAPKIT_CACHE_DIR")
    with tempfile.TemporaryDirectory() as cache:
        os.environ["LYAPKIT_CACHE_DIR"] = cache  # every certificate computed now: the text never says "cached"
        try:
            for name, (ctrl, robot, gains, opts, teach) in GALLERY.items():
                if only and name not in only:
                    continue
                loop = close_loop(load_robot(robot), ctrl, gains, **opts)
                doc, figs = handout(loop, folder, stem=name, teaching=teach)
                written += _write_both(doc, folder / f"{name}.md", pdf) + figs
                index.append((name, doc.title, doc.meta.get("verdict")))
            from ..derivation.written import sources_folder

            root = Path(derivations) if derivations is not None else sources_folder()
            for p in sorted(root.glob("*.as-written.toml")) if root is not None else ():
                name = "derivation-" + p.name.replace(".toml", "").replace(".as-written", "")
                if only and name not in only:
                    continue
                doc = derivation_handout(p, display="derivations")
                written += _write_both(doc, folder / f"{name}.md", pdf)
                index.append((name, doc.title, doc.meta.get("verdict")))
        finally:
            if old is None:
                os.environ.pop("LYAPKIT_CACHE_DIR", None)
            else:
                os.environ["LYAPKIT_CACHE_DIR"] = old
    if not only or "wiping" in (only or ()):
        page = _wiping_page(folder, root)
        if page is not None:
            doc, figs = page
            written += _write_both(doc, folder / "wiping.md", pdf) + figs
            index.append(("wiping", doc.title, doc.meta.get("verdict")))
    lines = ["# The lyapkit gallery", "",
             "Teaching handouts built by `lyapkit report --gallery reports/` (Markdown and PDF; the figures beside "
             "them). A test rebuilds the Markdown and fails when a committed file differs.", "",
             "| handout | subject | verdict |", "|---|---|---|"]
    lines += [f"| [{n}]({n}.md) ([pdf]({n}.pdf)) | {t} | {v or 'comparison'} |" for n, t, v in index]
    readme = folder / "README.md"
    readme.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return written + [readme]


def _write_both(doc, md_path, pdf):
    from . import render

    md_path.write_text(render(doc, "markdown"), encoding="utf-8")
    out = [md_path]
    if pdf:
        from .typst import write_pdf

        pdf_path = md_path.with_suffix(".pdf")
        write_pdf(doc, str(pdf_path), root=str(md_path.parent))
        out.append(pdf_path)
    return out


def _wiping_page(folder, derivations_root):
    """The window-wiping comparison (examples/wiping.py, next to derivations/) as a gallery page, or None."""
    import importlib.util

    if derivations_root is None:
        return None
    script = Path(derivations_root).parent / "examples" / "wiping.py"
    if not script.exists():
        return None
    from .document import Figure

    spec = importlib.util.spec_from_file_location("lyapkit_gallery_wiping", script)
    w = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(w)
    runs = w.run_all(w.prepare("planar2", w.GAINS))
    rows = [("planar2", label, off, w.metrics(tr)) for label, off, tr in runs]
    runs3 = w.run_all(w.prepare("planar3", ("position", "stiffness")))
    rows += [("planar3", label, off, w.metrics(tr)) for label, off, tr in runs3]
    fig = Path(folder) / "wiping.png"
    w.figure(str(fig), runs)
    table = Table(("robot", "controller", "surface", "peak F (N)", "RMS F (N)", "RMS F error (N)", "in contact",
                   "contact losses", "peak torque (N m)"),
                  tuple((r, lab, f"{off * 100:+.0f} cm", f"{m['peak_force']:.2f}", f"{m['rms_force']:.2f}",
                         f"{m['rms_force_error']:.2f}", f"{m['contact_fraction']:.1%}", str(m["contact_losses"]),
                         f"{m['peak_torque']:.1f}") for r, lab, off, m in rows))
    doc = Document("The window-wiping comparison", (Section("Scenario", (
        Paragraph(f"planar2 (and planar3) wipes along the modelled surface y = {w.SURFACE} m (k_e = {w.K_E} N/m): "
                  f"the path x_d(t) lies {w.DEPTH * 1000:g} mm inside the model surface; the real surface is at the "
                  "model, 1 cm higher or 1 cm lower (--plant-environment). Every controller is designed for "
                  f"{w.INTENDED:g} N. Figures over t in [{w.WIPE_START:g}, {w.DURATION:g}] s (examples/wiping.py)."),
        table,
        Figure(fig.name, "normal force per controller, and the tool path against the surface"),
        Paragraph("planar3 is redundant in (x, y): impedance and hybrid control need a square J and are refused "
                  "there. Position control applies a force set by its gains and the offset (or loses contact); "
                  "hybrid control holds the force at every offset; stiffness and impedance control hold it only "
                  "where the surface is where the model says (their force is K times the depth)."))),),
        meta={"kind": "a simulated comparison (no verdict)"})
    return doc, [fig]

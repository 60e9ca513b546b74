"""The simulation report: the summary table of one run (or two, side by side) and its checks."""

from __future__ import annotations

from .document import Check, ChecksTable, Document, Paragraph, Section, Table

__all__ = ["simulate_document"]


def _f(x, fmt=".4g"):
    return "-" if x is None else format(x, fmt)


def _yes(b):
    return "-" if b is None else ("yes" if b else "no")


def _checks(s):
    """Enforced checks as Check nodes, and observations that are not checks (with the reason) as text."""
    checks, observed = [], []
    if s["diverged"]:
        checks.append(Check("run stays bounded", "fails",
                            f"diverged at t = {s['diverged_at']:.6g} s ({s['stop_reason']})"))
    elif s["stopped_at"] is not None:
        checks.append(Check("run stays bounded", "inconclusive",
                            f"stopped at t = {s['stopped_at']:.6g} s ({s['stop_reason']}); not divergence: the loop is "
                            "certified and V did not grow, or the integrator failed"))
    else:
        checks.append(Check("run stays bounded", "holds",
                            f"|q|, |qd| finite and within the bound up to t = {s['duration']:g} s"))
    mono = (f"V(t) non-increasing on the {s['samples']} samples", s["V_monotone"],
            f"worst increase over the running minimum {s['V_worst_increase']:.3g}, "
            f"{'within' if s['V_monotone'] else 'beyond'} the integration-noise allowance")
    env = None
    if s["rate"] is not None and s["envelope_held"] is not None:
        env = (f"V(t) <= V(0) exp(-{s['rate']:.4g} t), the certified envelope, on the {s['samples']} samples",
               s["envelope_held"],
               f"max V(t) / (V(0) exp(-rate t)) = {_f(s['envelope_max_ratio'])} above the noise floor")
    plat = s.get("platform")
    if plat is not None:
        lo, hi = plat["length_min"], plat["length_max"]
        worst = max(range(len(lo)), key=lambda i: max(plat["limits"][i][0] - lo[i], hi[i] - plat["limits"][i][1]))
        checks.append(Check(f"leg lengths within their limits on the {s['samples']} samples",
                            "holds" if plat["within_limits"] else "fails",
                            f"leg {worst + 1} ranges over [{lo[worst]:.6g}, {hi[worst]:.6g}] m, limits "
                            f"[{plat['limits'][worst][0]:g}, {plat['limits'][worst][1]:g}] m (the closest to a limit)"))
    for item in (mono, env):
        if item is None:
            continue
        name, ok, detail = item
        if s["checks_enforced"]:
            checks.append(Check(name, "holds" if ok else "fails", detail))
        else:
            observed.append(f"{name}: {'yes' if ok else 'no'} ({detail})")
    return checks, observed


def _vec(v):
    return "(" + ", ".join(_f(x, ".6g") for x in v) + ")"


def _task_section(s):
    """A task-space run: the set point, the final x, the environment and the contact events."""
    task, env, c = s["task"], s.get("environment"), s.get("contact")
    coords = ", ".join(task["coords"])
    rows = [("task coordinates", coords), ("set point x_d", _vec(task["x_d"])), ("final x", _vec(task["x_final"]))]
    if env is None:
        rows.append(("environment", "none (free space)"))
    else:
        rows.append(("environment", env["simulated"]))
        if env.get("nominal"):
            rows.append(("interval stiffness", env["nominal"]))
        if env.get("contact_omega"):
            rows.append(("contact frequency at the start", f"omega = sqrt(k / m_eff) = {env['contact_omega']:.4g} rad/s"))
    if c is not None:
        rows += [("first contact", "at the start" if c["in_contact_at_start"] else
                  ("never" if c["first_contact"] is None else f"t = {c['first_contact']:.6g} s")),
                 ("contact lost", ", ".join(f"t = {t:.6g} s" for t in c["contact_losses"]) or "never"),
                 ("in contact at the end", _yes(c["in_contact_at_end"])),
                 ("final force F_e (robot on environment)", f"{_vec(c['final_force'])} N, |F_e| = "
                                                            f"{_f(c['final_force_norm'], '.6g')} N")]
    sf = s.get("steady_force")
    if sf is not None:
        gap = max(abs(a - b) for a, b in zip(sf["final"], sf["derived"]))
        rows.append(("steady force F̄_e derived at the final x_d", f"{_vec(sf['derived'])} N (final F_e differs by "
                     f"{_f(gap, '.3g')} N)"))
    plat = s.get("platform")
    if plat is not None:
        rows += [(f"leg {i + 1}: length range; peak |force|; final force",
                  f"[{_f(plat['length_min'][i], '.6g')}, {_f(plat['length_max'][i], '.6g')}] m of "
                  f"[{plat['limits'][i][0]:g}, {plat['limits'][i][1]:g}]; {_f(plat['force_peak'][i], '.5g')} N; "
                  f"{_f(plat['force_final'][i], '.5g')} N")
                 for i in range(len(plat["length_min"]))]
        if plat.get("force_undetermined"):
            rows.append(("leg forces not determined", f"at {plat['force_undetermined']} samples (J(x) singular or a "
                         "leg of zero length: f = J^-T u does not exist there)"))
    return Section(f"Task space and contact: {s['controller']}", (Table(("", s["controller"]), tuple(rows)),))


def simulate_document(summaries, outputs=None) -> Document:
    """Build the terminal report from one or two :meth:`Trajectory.summary` dicts.

    ``outputs`` maps what was written ("plot", "csv") to its path; the report
    ends with a line naming them.
    """
    first = summaries[0]
    names = tuple(s["controller"] for s in summaries)
    rows = [
        ("RMS tracking error |e|", *(_f(s["rms_error"]) for s in summaries)),
        ("max tracking error |e|", *(_f(s["max_error"]) for s in summaries)),
        ("final |e|", *(_f(s["final_error"]) for s in summaries)),
        ("max |torque|", *(_f(s["max_torque"]) for s in summaries)),
        ("saturated (fraction of samples)", *(_f(s["saturated_fraction"], ".3g") for s in summaries)),
        ("V(0) -> V(T)", *(f"{_f(s['V0'])} -> {_f(s['V_final'])}" for s in summaries)),
        ("V decreased monotonically", *(_yes(s["V_monotone"]) for s in summaries)),
        ("certified (lyapkit verify)", *("not run" if s["certified"] is None else _yes(s["certified"])
                                         for s in summaries)),
        ("certified rate", *(_f(s["rate"]) for s in summaries)),
        ("envelope held", *(_yes(s["envelope_held"]) for s in summaries)),
        ("diverged", *(("at t = " + _f(s["diverged_at"], ".6g") + " s") if s["diverged"] else
                       ("stopped at t = " + _f(s["stopped_at"], ".6g") + " s") if s["stopped_at"] is not None
                       else "no" for s in summaries)),
        ("integrator", *(s["integrator"] for s in summaries)),
        ("compiled", *(("C" if s["compiled"] else "interpreted") for s in summaries)),
    ]
    nodes = [Section("Run", (
        Paragraph(f"{' vs '.join(names)} on {first['robot']}, {first['duration']:g} s, {first['reference']}; "
                  f"V is the '{first['candidate']}' candidate."),
        Table(("", *names), tuple(rows)),
    ))]
    for s in summaries:
        if s.get("task") is not None:
            nodes.append(_task_section(s))
    for s in summaries:
        checks, observed = _checks(s)
        body = [ChecksTable(tuple(checks))]
        if observed:
            why = s["not_applicable"] or ("not verified (--no-certify)" if s["certified"] is None
                                          else "the loop is not certified by lyapkit verify")
            body.append(Paragraph(f"Observed, not checked ({why}): " + "; ".join(observed) + "."))
        nodes.append(Section(f"Checks: {s['controller']}", tuple(body)))
    notes = sorted({s["compilation"] for s in summaries})
    nodes.append(Section("Numerics", tuple(Paragraph(n) for n in notes)))
    if outputs:
        what = {"plot": "figure", "csv": "samples"}
        nodes.append(Paragraph("Wrote " + ", ".join(f"{path} ({what.get(k, k)})" for k, path in outputs.items())
                               + "."))
    return Document(f"Simulation: {' vs '.join(names)} on {first['robot']}", tuple(nodes))

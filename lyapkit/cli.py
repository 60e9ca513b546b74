"""The ``lyapkit`` command: a thin layer over the library.

Each command parses its options, calls library functions and renders the
result through the document model (or as JSON). Exit codes are the same for
every command: 0 success / holds, 1 a check fails, 2 bad input or usage,
3 inconclusive. A :class:`~lyapkit.errors.LyapkitError` becomes one line on
stderr and exit code 2; a traceback is a bug.
"""

from __future__ import annotations

import json
import os
import sys

import click

from .errors import InputError, LyapkitError

FORMATS = ("text", "markdown", "latex", "json")
#: the library's error fields (InputError.field kinds) -> this command line's option names
OPTIONS = {"gain": "--gain", "gain2": "--gain2", "structure": "--structure", "trajectory": "--trajectory",
           "candidate": "--candidate", "param": "--param", "plant_param": "--plant-param",
           "controller": "CONTROLLER", "environment": "--environment", "task": "--task", "target": "--target",
           "frame": "--frame", "tool": "--tool", "robot": "--robot", "rate": "--rate",
           "approach-speed": "--approach-speed", "option": "option", "force": "--force"}


class _Group(click.Group):
    """Turns library and usage errors into one-line messages with exit code 2."""

    def main(self, args=None, prog_name=None, **kwargs):
        try:
            return super().main(args=args, prog_name=prog_name, standalone_mode=False, **kwargs)
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            msg = " ".join(exc.format_message().split())
            hint = f" (see {exc.ctx.command_path} --help)" if getattr(exc, "ctx", None) else ""
            click.echo(f"lyapkit: error: {msg}{hint}", err=True)
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("lyapkit: aborted", err=True)
            sys.exit(1)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except LyapkitError as exc:
            text = exc.for_options(OPTIONS) if isinstance(exc, InputError) else str(exc)
            msg = " ".join(text.split())
            click.echo(f"lyapkit: error: {msg}", err=True)
            sys.exit(2)
        except RecursionError:
            click.echo("lyapkit: error: input too deeply nested", err=True)
            sys.exit(2)


def _format_option(f):
    return click.option("--format", "fmt", type=click.Choice(FORMATS), default="text", show_default=True,
                        help="Output format.")(f)


def _param_option(f):
    return click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
                        help="Override a robot parameter (exact: 0.1 is 1/10). Repeatable.")(f)


def _numeric_loop_options(f):
    """CONTROLLER, --robot, --gain and --gains: a controller with numeric gains on a robot."""
    f = click.option("--gains", "gains_file", type=click.Path(dir_okay=False), default=None,
                     help="A TOML file of gains: Kd = 100, Lambda = \"diag(20, 10)\", ...")(f)
    f = click.option("--gain", "gains", multiple=True, metavar="NAME=VALUE",
                     help="A numeric gain (all are required).")(f)
    f = click.option("--robot", "robot", required=True, help="Built-in name, .toml or .urdf file.")(f)
    return click.argument("controller")(f)


def _interaction_options(f):
    """--environment, --task, --target: the contact and the task space of an interaction controller."""
    f = click.option("--force", "force", default=None, metavar="VALUES",
                     help="Force reference f_d of a force controller (hybrid), on the environment; exact numbers.")(f)
    f = click.option("--target", "target", default=None, metavar="VALUES",
                     help="Set point x_d of a task-space controller (e.g. 1.2,0.38); exact numbers.")(f)
    f = click.option("--task", "task", default=None, metavar="COORDS",
                     help="Task coordinates of the tool point (x, y, z; default: those that move).")(f)
    f = click.option("--environment", "environment", default=None, metavar="SPEC",
                     help="wall:normal=0,1,offset=0.4,k=1e4[,b=50] (k may be an interval 5e3..2e4) or "
                          "spring:K=diag(1e4,2e4),x=0.5,0.4.")(f)
    return f


def _parse_params(items):
    from .parse import parse_number

    return {name: parse_number(value, what=f"--param {name}")
            for name, value in _assignments(items, "--param").items()}


def _emit(text):
    click.echo(text.rstrip("\n"))


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="lyapkit")
def main():
    """Symbolic derivation and Lyapunov verification of robot controllers."""


@main.command()
@_format_option
def robots(fmt):
    """List the built-in robots."""
    from .models.library import robots_table

    rows = robots_table()
    if fmt == "json":
        _emit(json.dumps({"robots": rows}, indent=2))
        return
    from .report import Document, Table, render

    doc = Document("Built-in robots", (Table(("name", "n", "joints", "description"),
                                             tuple((r["name"], r["n"], r["joints"], r["description"]) for r in rows)),))
    _emit(render(doc, fmt))


@main.command()
@click.argument("robot")
@_param_option
@click.option("--at", "at", multiple=True, metavar="q=...|qd=...",
              help="Evaluate numerically at a state, e.g. --at q=0.3,0.7 --at qd=0.5,-0.4.")
@click.option("--symbolic/--numeric", default=None,
              help="Keep parameters as symbols (default for n <= 3) or substitute their values.")
@click.option("--rotor-inertia/--no-rotor-inertia", default=True, show_default=True,
              help="Include the reflected rotor inertia J = Jm G^2 in D.")
@click.option("--checks/--no-checks", default=True, show_default=True, help="Run the structural checks.")
@click.option("--digits", "digits", default="auto", metavar="N|exact",
              help="Show the numbers of the printed matrices as floats of N significant digits, or exact "
                   "rationals. Default: exact when every rational has at most 6 digits above and below the "
                   "line (built-in robots, hand-written robot files), else 4 (a URDF's decimal inertias become "
                   "80-digit rationals); 4 with --at. JSON is always exact.")
@click.option("--coriolis", "coriolis", metavar="MATRIX",
              help="Audit a hand-derived C instead of the Christoffel one, e.g. "
                   "\"[[2*h*qd2, h*qd2], [-h*qd1, 0]]\" in q1.., qd1.., the parameters, sin, cos.")
@click.option("--bounds", "bounds", is_flag=True,
              help="Also certify d_min <= eig D(q) <= d_max, ||C(q, qd)|| <= k_c ||qd|| and ||dg/dq|| <= k_g over all "
                   "q (or the joint-limit box), at the parameter values, beside the extremes seen on samples "
                   "(seconds for a 6-joint arm).")
@_format_option
def dynamics(robot, params, at, symbolic, rotor_inertia, checks, digits, coriolis, bounds, fmt):
    """Derive D(q), C(q, qd), g(q) of ROBOT and check their structure.

    ROBOT is a built-in name (see `lyapkit robots`), a .toml robot file or a
    .urdf file. With --bounds, the certified bounds of D(q), C and dg/dq
    over q follow (they are not a verdict: the exit code is that of the
    structural checks).
    """
    from .dynamics import load_robot

    digits = _parse_digits(digits)
    model = load_robot(robot, _parse_params(params), symbolic=symbolic, rotor_inertia=rotor_inertia)
    state = _parse_state(at, model.n)
    values = model.evaluate(state["q"], state["qd"]) if state else None
    C_user = _parse_coriolis(coriolis, model) if coriolis else None
    results = []
    if checks or C_user is not None:
        from .progress import progress
        from .properties import run_checks

        with progress(None, f"structural checks of {model.name}"):
            results = run_checks(model, C=C_user)
    found = None
    if bounds:  # at the parameters' values, symbolic or not (the model carries them)
        from .certify.norms import robot_bounds
        from .progress import progress

        with progress(None, f"certifying the bounds of {model.name} (D(q), k_c, k_g)") as advance:
            found = robot_bounds(model, progress=advance)
    from .report.dynamics import dynamics_dict, dynamics_document
    from .verdict import EXIT_CODES, worst

    if fmt == "json":
        _emit(json.dumps(dynamics_dict(model, results, values, state, bounds=found), indent=2))
    else:
        from .report import render

        _emit(render(dynamics_document(model, results, values, state, digits=digits, bounds=found), fmt))
    sys.exit(EXIT_CODES[worst(c.verdict for c in results)] if results else 0)


@main.command()
@click.argument("controller")
@click.option("--robot", "robot", required=True, help="Built-in name, .toml or .urdf file.")
@click.option("--gain", "gains", multiple=True, metavar="NAME=VALUE",
              help="A numeric gain: 20, diag(100, 50) or [[20, 1], [1, 10]]. Repeatable; others stay symbolic.")
@click.option("--structure", "structures", multiple=True, metavar="NAME=STRUCTURE",
              help="Structure of a symbolic gain: scalar, diagonal (default), symmetric or full.")
@click.option("--trajectory", type=click.Choice(["setpoint", "tracking"]), default=None,
              help="Constant q_d or q_d(t) (default: setpoint for pd, pd-gravity; tracking otherwise).")
@click.option("--candidate", default=None, help="Lyapunov candidate (li-slotine: lecture or r-only).")
@_param_option
@click.option("--coriolis", "coriolis", metavar="MATRIX", help="Use a hand-derived C (see `dynamics --help`).")
@_interaction_options
@_format_option
def derive(controller, robot, gains, structures, trajectory, candidate, params, coriolis, environment, task, target,
           force, fmt):
    """The step-by-step closed-loop and Lyapunov derivation of CONTROLLER.

    CONTROLLER names a registered controller (see the README's table), e.g. li-slotine.
    """
    from .control import close_loop, get_controller
    from .lyapunov import analyze
    from .dynamics import load_robot
    from .verdict import EXIT_CODES

    ctrl = get_controller(controller)
    model = load_robot(robot, _parse_params(params))
    gain_values = _assignments(gains, "--gain")
    structs = _assignments(structures, "--structure")
    C_user = _parse_coriolis(coriolis, model) if coriolis else None
    loop = close_loop(model, ctrl, gain_values, structures=structs, trajectory=trajectory, C=C_user, task=task,
                      environment=environment, target=target, force=force)
    analysis = analyze(loop, candidate)
    from .report.derive import derive_dict, derive_document

    if fmt == "json":
        _emit(json.dumps(derive_dict(analysis), indent=2, default=str))
    else:
        from .report import render

        _emit(render(derive_document(analysis), fmt))
    sys.exit(EXIT_CODES[analysis.verdict])


@main.command()
@_numeric_loop_options
@click.option("--trajectory", type=click.Choice(["setpoint", "tracking"]), default=None,
              help="Constant q_d or q_d(t) (default: setpoint for pd, pd-gravity; tracking otherwise).")
@click.option("--candidate", default=None, help="Lyapunov candidate (li-slotine: lecture or r-only).")
@click.option("--solver", type=click.Choice(["numpy", "CLARABEL", "SCS"]), default="numpy", show_default=True,
              help="Float guess for margins and rates (always verified exactly).")
@_param_option
@click.option("--certificate", "cert_path", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              help="Write the certificate (JSON) for `lyapkit recheck`.")
@_interaction_options
@click.option("--rate", "rate", default=None, metavar="HZ",
              help="Sampled control at this rate (zero-order hold): certify the loop's Schur stability in contact "
                   "and its largest stable sample period (exact number).")
@click.option("--approach-speed", "approach_speed", default=None, metavar="M/S",
              help="Speed at first contact: certify the worst-case peak contact force (exact number).")
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True)
def verify(controller, robot, gains, gains_file, trajectory, candidate, solver, params, cert_path, environment, task,
           target, force, rate, approach_speed, fmt):
    """Certify CONTROLLER with numeric gains on ROBOT: claims, margins, rate.

    Exit code 0 certified, 1 refuted (with a counterexample), 2 bad input,
    3 inconclusive.
    """
    from .certify.verify import verify as run_verify
    from .control import close_loop, get_controller
    from .dynamics import load_robot
    from .verdict import EXIT_CODES

    ctrl = get_controller(controller)
    model = load_robot(robot, _parse_params(params))
    values = _gain_values(gains, gains_file)
    loop = close_loop(model, ctrl, values, trajectory=trajectory, task=task, environment=environment, target=target,
                      force=force, options={"rate": rate, "approach_speed": approach_speed})
    if cert_path:
        from .simulate.options import check_writable

        check_writable("--certificate", cert_path)
    result = run_verify(loop, candidate, solver=solver)
    if cert_path:
        from .simulate.plot import write_together

        write_together([("--certificate", cert_path, (json.dumps(result["certificate"], indent=1) + "\n").encode())])
    result = result.to_dict()
    if fmt == "json":
        _emit(json.dumps(result, indent=2, default=str))
    else:
        from .report import render
        from .report.verify import verify_document

        _emit(render(verify_document(result), "text"))
    sys.exit(EXIT_CODES[result["verdict"]])


@main.command()
@click.argument("subject", required=False)
@click.option("--gallery", "gallery", default=None, type=click.Path(file_okay=False),
              help="Build the gallery of handouts into this folder (e.g. reports/): Markdown, PDF, README index.")
@click.option("--robot", "robot", default=None, help="Built-in name, .toml or .urdf file (for a controller).")
@click.option("--gain", "gains", multiple=True, metavar="NAME=VALUE", help="A numeric gain (all are required).")
@click.option("--gains", "gains_file", type=click.Path(dir_okay=False), default=None, help="A TOML file of gains.")
@click.option("--trajectory", type=click.Choice(["setpoint", "tracking"]), default=None)
@_param_option
@_interaction_options
@click.option("-o", "--output", "output", default=None, type=click.Path(dir_okay=False),
              help="FILE.pdf, FILE.typ, FILE.tex or FILE.md (figures are written next to it).")
@click.option("--no-simulate", "no_simulate", is_flag=True, help="Leave out the simulation figure.")
@click.option("--duration", type=float, default=5.0, show_default=True, help="Seconds of simulation.")
def report(subject, gallery, robot, gains, gains_file, trajectory, params, environment, task, target, force, output,
           no_simulate, duration):
    """A teaching handout: SUBJECT is a controller (with --robot and numeric gains) or a derivation file.

    For a controller: the robot and its dynamics, the closed loop and the Lyapunov derivation step by
    step, the certificate, the simulation, the pitfalls computed for this robot and exercises with
    computed answers. For a derivation file (derivations/*.toml): the checked derivation, an as-written
    file beside its corrected version. The format follows the extension of -o: .pdf (Typst, embedded
    compiler), .typ, .tex (LaTeX, amsmath) or .md (Markdown). Exit code 0 when the subject holds, 1 when
    it fails, 2 bad input, 3 inconclusive.
    """
    from pathlib import Path

    from .verdict import EXIT_CODES

    if gallery is not None:
        from .report.handout import build_gallery

        written = build_gallery(gallery)
        _emit(f"wrote {len(written)} files to {gallery}")
        sys.exit(0)
    if subject is None or output is None:
        raise InputError("report: give SUBJECT (a controller or a derivation file) and -o FILE, or --gallery DIR")
    out = Path(output)
    ext = out.suffix.lower()
    if ext not in (".pdf", ".typ", ".tex", ".md"):
        raise InputError(f"-o {output}: expected a .pdf, .typ, .tex or .md file")
    if not out.parent.exists():
        raise InputError(f"-o {output}: the folder {out.parent} does not exist")
    from .report.handout import derivation_handout, handout

    if subject.endswith(".toml") and Path(subject).exists():
        doc, figures = derivation_handout(subject), []
    else:
        if robot is None:
            raise InputError("--robot: required for a controller's handout")
        from .control import close_loop, get_controller
        from .dynamics import load_robot

        ctrl = get_controller(subject)
        model = load_robot(robot, _parse_params(params))
        where = {"task": task, "environment": environment, "target": target} if ctrl.task_space else {}
        if force is not None:
            where["force"] = force
        loop = close_loop(model, ctrl, _gain_values(gains, gains_file), trajectory=trajectory, **where)
        loop.require_numeric("report", " (a handout certifies the loop: give every gain)")
        doc, figures = handout(loop, out.parent, stem=out.stem, simulate=not no_simulate, duration=duration)
    _write_report(doc, out, ext)
    _emit(f"wrote {out}" + (f" (figures: {', '.join(str(f) for f in figures)})" if figures else ""))
    sys.exit(EXIT_CODES[doc.meta.get("verdict", "inconclusive")])


def _write_report(doc, out, ext):
    """Render a document to the output's format; a PDF through the embedded Typst compiler."""
    from .report import render
    from .simulate.plot import write_atomic

    if ext == ".md":
        write_atomic(str(out), render(doc, "markdown").encode())
    elif ext == ".tex":
        write_atomic(str(out), render(doc, "latex", standalone=True).encode())
    elif ext == ".typ":
        write_atomic(str(out), render(doc, "typst").encode())
    else:
        from .report.typst import write_pdf

        write_pdf(doc, str(out), root=str(out.parent))


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path())
@click.option("--expect", "expect", is_flag=True,
              help="Compare each outcome with the file's [expect] (exit 0 when every expectation is met).")
@click.option("--no-repair", "no_repair", is_flag=True, help="Skip the repair search of failing steps.")
@_format_option
def check(files, expect, no_repair, fmt):
    """Check derivations written by hand, step by step (derivation files: derivations/FORMAT.md).

    FILES are derivation files (TOML) or folders of them. Each step is compared
    with the previous one under the file's context with derive's engine; a
    failing step gets a diagnosis: the residual, a counterexample, a missing
    assumption and a repair found by a bounded search over single edits.
    Exit code 0 when every step and claim holds (with --expect: every
    expectation is met), 1 when one fails, 2 for a file that does not parse,
    3 when something cannot be decided.
    """
    from pathlib import Path

    from .derivation.written import load_derivation
    from .verdict import EXIT_CODES, worst

    paths = []
    for f in files:
        p = Path(f)
        if p.is_dir():
            found = sorted(p.glob("*.toml"))
            if not found:
                raise InputError(f"{f}: no derivation files (*.toml) in this folder")
            paths += found
        elif p.exists():
            paths.append(p)
        else:
            raise InputError(f"{f}: no such file or folder")
    loaded = [load_derivation(p) for p in paths]  # every file parses before any is checked
    if expect:
        missing = [wd.path for wd in loaded if not wd.expect]
        if missing:
            raise InputError(f"{missing[0]}: --expect: the file has no [expect]")
    jobs = [(str(p), fmt, not no_repair) for p in paths]
    if len(jobs) > 1 and (os.cpu_count() or 1) > 1:  # files are independent: one process per core, same results
        from concurrent.futures import ProcessPoolExecutor

        order = sorted(range(len(jobs)), key=lambda i: -os.path.getsize(jobs[i][0]))  # the longest first
        with ProcessPoolExecutor(max_workers=min(len(jobs), os.cpu_count() or 1)) as pool:
            done = dict(zip(order, pool.map(_check_one, [jobs[i] for i in order])))
        results = [done[i] for i in range(len(jobs))]
    else:
        results = [_check_one(j) for j in jobs]
    if fmt == "json":
        out = [r["dict"] for r in results]
        _emit(json.dumps(out[0] if len(out) == 1 else out, indent=2, default=str))
    else:
        _emit("\n\n".join(r["text"] for r in results))
        if len(results) > 1:
            rows = []
            for r in results:
                e = r["expectation"]
                note = "" if not (expect and e) else (" (expectation met)" if e["met"] else
                                                       f" (expectation NOT met: {e['detail']})")
                rows.append(f"{r['path']}: {r['verdict']}{note}")
            _emit("\n".join(rows))
    if expect:
        sys.exit(0 if all(r["expectation"]["met"] for r in results) else 1)
    sys.exit(EXIT_CODES[worst([r["verdict"] for r in results])])


def _check_one(job):
    """Check one derivation file (a worker of `lyapkit check`): its rendered report and outcome."""
    from .derivation.written import check_written, load_derivation
    from .report import render
    from .report.check import check_dict, check_document

    path, fmt, repair = job
    res = check_written(load_derivation(path), repair=repair)
    return {"path": path, "verdict": res.verdict, "expectation": res.expectation,
            "text": "" if fmt == "json" else render(check_document(res), fmt),
            "dict": check_dict(res) if fmt == "json" else None}


@main.command()
@click.argument("certificate", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True)
def recheck(certificate, fmt):
    """Re-verify a saved certificate against its subject, with no solver and no search.

    CERTIFICATE is a file written by `lyapkit verify --certificate FILE` (or the
    JSON output of `verify --format json`). The robot, the gains and every
    matrix are rebuilt from the certificate's subject and each claim is
    re-decided exactly; the D(q) bounds are re-verified on their stored boxes.
    Exit code 0 holds, 1 the certificate does not verify or its claims fail,
    2 bad input, 3 inconclusive.
    """
    from .certify import recheck as run_recheck
    from .verdict import EXIT_CODES

    text = _read_text(certificate, "cannot read")
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise InputError(f"{certificate}: not valid JSON ({str(exc).splitlines()[0]})") from None
    if isinstance(data, dict) and isinstance(data.get("certificate"), dict) and "claims" not in data:
        data = data["certificate"]  # the JSON output of verify
    try:
        result = run_recheck(data)
    except InputError as exc:
        raise InputError(f"{certificate}: {exc}") from None
    if fmt == "json":
        _emit(json.dumps(result.to_dict(), indent=2))
    else:
        from .report import render
        from .report.verify import recheck_document

        _emit(render(recheck_document(result, certificate), "text"))
    sys.exit(EXIT_CODES[result.verdict])


@main.command()
@_numeric_loop_options
@click.option("--trajectory", "trajectory", default=None, metavar="SPEC",
              help="setpoint:q=0.5,0.3 or sine:amp=0.5,freq=0.25[,offset=...] (per joint or one for all), or ik: "
                   "the inverse-kinematics joint path of --target line:... (from the --x0 configuration's branch). "
                   "Default: sine (tracking controllers) or a 0.5 rad step (setpoint controllers).")
@click.option("--environment", "environment", default=None, metavar="SPEC",
              help="Contact of a task-space controller: wall:normal=0,1,offset=0.4,k=1e4[,b=...] (unilateral) or "
                   "spring:K=diag(...),x=...[,B=...] (bilateral); k may be an interval lo..hi (simulated at hi).")
@click.option("--task", "task", default=None, metavar="COORDS",
              help="Task coordinates of a task-space controller, e.g. x,y (default: those the tool point moves in).")
@click.option("--target", "target", default=None, metavar="VALUES|line:...",
              help="The task-space set point x_d, e.g. 1.2,0.38 (default: the tool point at the joint set point, "
                   "1 cm inside a wall when one is given), or a straight line x_d(t) "
                   "line:from=0.8,0.39,to=1.2,0.39,T=8[,start=0] (quintic time profile over T s, then held).")
@click.option("--plant-environment", "plant_environment", default=None, metavar="SPEC",
              help="The surface the plant really touches, as --environment (default: --environment, the "
                   "controller's assumption); puts a joint-space controller in contact too.")
@click.option("--force", "force", default=None, metavar="VALUES",
              help="Force reference f_d of a force controller (hybrid), on the environment; exact numbers "
                   "(default: 10 N into a wall along its normal, zero without one).")
@click.option("--duration", type=float, default=10.0, show_default=True, help="Seconds.")
@click.option("--rate", type=float, default=None, metavar="HZ",
              help="Sampled control at this rate with zero-order hold (integrated by RK4).")
@click.option("--integrator", type=click.Choice(["cvodes", "rk4"]), default=None,
              help="Default: cvodes (continuous control), rk4 with --rate.")
@click.option("--step", type=float, default=None, help="RK4 step in seconds without --rate (default 0.001).")
@click.option("--output-step", type=float, default=None,
              help="Output sampling in seconds (default: the control period, RK4 step, or 0.001).")
@_param_option
@click.option("--plant-param", "plant_params", multiple=True, metavar="NAME=VALUE",
              help="The true robot's parameter where it differs from the controller's (model mismatch).")
@click.option("--torque-limit", default=None, metavar="VALUES", help="Saturate |u_i| at these (one or per joint).")
@click.option("--x0", "x0", default=None, metavar="q=...,qd=...", help="Initial state (default: q = 0, qd = 0).")
@click.option("--candidate", default=None, help="Lyapunov candidate V(t) is reported for.")
@click.option("--compare", "compare", default=None, metavar="CONTROLLER2", help="Run a second controller too.")
@click.option("--gain2", "gains2", multiple=True, metavar="NAME=VALUE", help="A gain of the --compare controller.")
@click.option("--plot", "plot", type=click.Path(dir_okay=False), default=None,
              help="Write a figure (.png, .pdf or .svg).")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None, help="Write the samples as CSV.")
@click.option("--compile/--no-compile", "compile_", default=True, show_default=True,
              help="Generate and compile C (cached); otherwise the interpreted CasADi function.")
@click.option("--certify/--no-certify", default=True, show_default=True,
              help="Run lyapkit verify and check V(t) and the certified envelope on the run.")
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True)
def simulate(controller, robot, gains, gains_file, trajectory, environment, task, target, plant_environment, force,
             duration, rate, integrator,
             step, output_step, params, plant_params, torque_limit, x0, candidate, compare, gains2, plot, csv_path,
             compile_, certify, fmt):
    """Simulate CONTROLLER with numeric gains on ROBOT (compiled CasADi closed loop).

    Exit code 0 when the run is bounded and every enforced check holds, 1 when
    it diverges or V(t) / the certified envelope is violated on a certified loop,
    2 bad input (nothing is written), 3 inconclusive (the run was cut short
    without diverging: an integrator failure, or a certified loop leaving the
    state bound while V fell).

    The paths of the files written are printed under the summary (in the
    JSON output as "outputs").
    """
    from .control import get_controller
    from .dynamics import load_robot
    from .simulate import simulate as run_simulation
    from .simulate.options import check_writable, float_vector, parse_trajectory, parse_x0
    from .simulate.plot import plot_format

    for opt, path in (("--plot", plot), ("--csv", csv_path)):
        if path is not None and not path.strip():
            raise InputError(f"{opt}: expected a file name, got an empty one")
    ctrl = get_controller(controller)
    if plot:
        plot_format(plot)
    if gains2 and not compare:
        raise InputError("--gain2: give --compare CONTROLLER2 as well")
    pinned = _parse_params(params)
    model = load_robot(robot, pinned)
    plant = None
    if plant_params:
        from .parse import parse_number

        over = {name: parse_number(v, what=f"--plant-param {name}")
                for name, v in _assignments(plant_params, "--plant-param").items()}
        known = {str(s) for s in model.params} | set(map(str, pinned))
        for name in over:
            if name not in known:
                raise InputError(f"--plant-param {name}: {model.name} has no parameter '{name}' "
                                 f"(it has {', '.join(sorted(known))})")
        try:
            plant = load_robot(robot, {**pinned, **over})
        except LyapkitError as exc:
            if isinstance(exc, InputError) and exc.field is not None:
                raise exc.renamed({"param": "plant_param"}) from None
            raise InputError(str(exc).replace("with --param", "with --plant-param")) from None  # model checks
    n = model.n
    if ctrl.task_space and trajectory:
        raise InputError(f"--trajectory: {ctrl.name} is a task-space controller; its set point is x_d, "
                         "given with --target (e.g. --target 1.2,0.38)")
    ik = not ctrl.task_space and trajectory is not None and trajectory.strip() == "ik"
    if not ctrl.task_space:
        for opt, val in (("--environment", environment), ("--task", task), ("--target", target)):
            if val is not None and not (ik and opt != "--environment") and not (opt == "--task" and plant_environment):
                raise InputError(f"{opt}: {ctrl.name} is a joint-space controller; {opt} belongs to the "
                                 "task-space (interaction) controllers such as stiffness (a joint-space controller "
                                 "takes --trajectory ik --target line:... and --plant-environment)")
    if compare and (ctrl.task_space or ik or plant_environment):
        raise InputError("--compare: runs joint-space controllers on a common joint reference in free space")
    line = None
    if ik:
        from .kinematics import task_space
        from .simulate.reference import parse_task_target

        if target is None:
            raise InputError("--trajectory ik: give the task path with --target line:from=...,to=...,T=...")
        the_task = task_space(model, task)
        kind, line = parse_task_target(target, the_task)
        if kind != "line":
            raise InputError("--target: --trajectory ik follows a line: give line:from=...,to=...,T=...")
        ref, mode = None, "tracking"
    else:
        ref = parse_trajectory(trajectory, model) if trajectory else None
        mode = None if ref is None else ("setpoint" if ref.kind == "setpoint" else "tracking")
    where = {"task": task, "environment": environment, "target": target} if ctrl.task_space else {}
    if ctrl.task_space and target is not None and target.partition(":")[1]:
        from .kinematics import task_space
        from .simulate.reference import parse_task_target

        where["target"] = None  # a moving target: the analysis stays with a symbolic (constant) set point
        _, ref = parse_task_target(target, task_space(model, task))
    if force is not None:
        where["force"] = force
    loop = _numeric_loop(model, ctrl, _gain_values(gains, gains_file), mode, "--gain", **where)
    loop2 = None
    if compare:
        ctrl2 = get_controller(compare)
        if ctrl2.setpoint_only and not loop.setpoint:
            raise InputError(f"--compare {compare}: a setpoint controller cannot track {controller}'s reference; "
                             "give --trajectory setpoint:q=... to compare them on a setpoint")
        loop2 = _numeric_loop(model, ctrl2, _assignments(gains2, "--gain2"),
                              "setpoint" if loop.setpoint else "tracking", "--gain2")
    limit = None
    if torque_limit is not None:
        limit = float_vector(torque_limit, n, "--torque-limit")
    state = parse_x0(x0, n)
    if ik:
        from .simulate.reference import ik_path

        q_start = state[:n] if state is not None else [0.5 if k == "revolute" else 0.0 for k in model.kinds]
        ref = ik_path(model, the_task, line, q_start)
    outputs = [(opt, path) for opt, path in (("--csv", csv_path), ("--plot", plot)) if path]
    for opt, path in outputs:
        check_writable(opt, path)
    opts = {"plant": plant, "reference": ref, "duration": duration, "x0": state, "rate": rate,
            "integrator": integrator, "step": step, "output_step": output_step, "torque_limit": limit,
            "compile": compile_, "certify": certify, "environment": plant_environment,
            "task": task if (plant_environment and not ctrl.task_space) else None}
    runs = [run_simulation(loop, candidate=candidate, **opts)]
    if loop2 is not None:
        opts["reference"] = runs[0].reference
        runs.append(run_simulation(loop2, **opts))
    summaries = [r.summary() for r in runs]
    bad = [s for s in summaries if s["verdict"] != "holds"]
    stopped = [s for s in summaries if s["stopped_at"] is not None]
    written = {}
    if not stopped:  # the files first: the summary then says where they are (a failed write prints no summary)
        from .simulate.plot import figure_bytes, write_together

        data = []
        if csv_path:
            data.append(("--csv", csv_path, runs[0].to_csv().encode()))
        if plot:
            data.append(("--plot", plot, figure_bytes(plot, runs)))
        write_together(data)
        written = {k: path for k, path in (("plot", plot), ("csv", csv_path)) if path}
    if fmt == "json":
        out = dict(summaries[0])
        if compare:
            out["compare"] = summaries[1]
        out["outputs"] = written
        _emit(json.dumps(out, indent=2, allow_nan=False))
    else:
        from .report import render
        from .report.simulate import simulate_document

        _emit(render(simulate_document(summaries, written), "text"))
    if stopped:
        s = stopped[0]
        what = "diverged" if s["diverged"] else "stopped (inconclusive)"
        unwritten = "; no --plot or --csv written" if (plot or csv_path) else ""
        click.echo(f"lyapkit: {s['controller']} {what} at t = {s['stopped_at']:.6g} s: {s['stop_reason']}{unwritten}",
                   err=True)
        sys.exit(1 if any(x["verdict"] == "fails" for x in summaries) else 3)
    sys.exit(1 if bad else 0)


def _numeric_loop(model, ctrl, values, trajectory, option, **where):
    """close_loop with every gain given as a number; errors name ``option`` (--gain or --gain2).

    ``where``: task, environment and target of a task-space controller (their errors name their options).
    """
    from .control import close_loop

    try:
        loop = close_loop(model, ctrl, values, trajectory=trajectory, **where)
    except InputError as exc:
        raise exc.renamed({"gain": option.lstrip("-")}) from None
    try:
        loop.require_numeric(ctrl.name)
    except InputError as exc:
        raise InputError(f"{option}: give {option} {exc.field[1]}=... for {ctrl.name}") from None
    return loop


def _assignments(items, option, values=None):
    """NAME=VALUE items of a repeatable option as a dict (a name given twice is an error)."""
    from .parse import parse_assignment

    values = {} if values is None else values
    for item in items:
        name, value = parse_assignment(item, what=option)
        if name in values:
            raise InputError(f"{option} {name}: given twice")
        values[name] = value
    return values


def _read_text(path, cannot):
    """A UTF-8 file's text; a missing or unreadable file is an InputError naming it."""
    try:
        return open(path, encoding="utf-8").read()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: {cannot} ({str(exc).splitlines()[0]})") from None


def _gain_values(gains, gains_file):
    """--gain NAME=VALUE items and an optional --gains TOML file, as text for the safe parser."""
    values = {}
    if gains_file:
        from .parse import parse_matrix, parse_toml

        text = _read_text(gains_file, "cannot read gains")
        data = parse_toml(text, source=gains_file, malformed="cannot read gains: malformed TOML")
        for k, v in data.items():  # floats are kept as text, read exactly
            if isinstance(v, bool) or not isinstance(v, (int, str)):
                raise InputError(f"{gains_file}: gain {k}: expected a number or an expression string")
            parse_matrix(v, what=f"{gains_file}: gain {k}")  # syntax and range errors name the file
            values[k] = str(v)
    return _assignments(gains, "--gain", values)


def _parse_coriolis(text, model):
    """--coriolis: a matrix expression in the joint variables and parameters."""
    import sympy as sp

    from .parse import parse_expr

    names = {str(s): s for s in (*model.q, *model.qd, *model.params)}
    C = parse_expr(text, names, what="--coriolis")
    if not isinstance(C, sp.MatrixBase) or C.shape != (model.n, model.n):
        shape = "a scalar" if not isinstance(C, sp.MatrixBase) else f"{C.shape[0]}x{C.shape[1]}"
        raise InputError(f"--coriolis: expected a {model.n}x{model.n} matrix for {model.name}, got {shape}")
    return sp.Matrix(C)


def _parse_digits(text):
    """--digits N|exact (auto when not given)."""
    from .report.dynamics import MAX_DIGITS

    text = text.strip()
    if text in ("auto", "exact"):
        return text
    if text.isdigit() and 1 <= int(text) <= MAX_DIGITS:
        return int(text)
    raise InputError(f"--digits: expected a number of significant digits from 1 to {MAX_DIGITS} or 'exact', "
                     f"got '{text[:40]}'")


def _parse_state(items, n):
    """--at q=... / --at qd=... into float lists (qd defaults to zero)."""
    from .parse import parse_assignment, parse_reals

    if not items:
        return None
    state = {}
    for item in items:
        name, value = parse_assignment(item, what="--at")
        if name not in ("q", "qd"):
            raise InputError(f"--at {name}: expected q=... or qd=...")
        if name in state:
            raise InputError(f"--at {name}: given twice")
        state[name] = parse_reals(value, n, what=f"--at {name}")
    if "q" not in state:
        raise InputError("--at: q=... is required when evaluating at a state")
    state.setdefault("qd", [0.0] * n)
    return state


@main.command()
@click.argument("robot")
@click.option("--box", "boxes", multiple=True, metavar="NAME=LO..HI,...",
              help="Ranges of pose coordinates (x, y, z, psi, theta, phi), e.g. --box x=-0.05..0.05,theta=-pi/18..0.1; "
                   "the others keep the robot file's workspace box.")
@click.option("--format", "fmt", type=click.Choice(["text", "markdown", "json"]), default="text", show_default=True)
@click.option("--cert", "cert_path", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              help="Write the workspace certificate to FILE (re-verify it with `lyapkit recheck FILE`).")
def workspace(robot, boxes, fmt, cert_path):
    """Certify the workspace of a parallel platform ROBOT on a box of poses.

    Over the box (default: the robot file's workspace box) it proves that every
    leg stays within its limits, that J(x) is non-singular with |det J| bounded
    away from 0, and bounds m_min I <= M(x) <= m_max I, by branch and bound with
    certified tests; refutations are exact poses of the box. Exit code 0 holds,
    1 fails (with the poses), 2 bad input, 3 inconclusive.
    """
    from .certify.workspace import certify_workspace
    from .dynamics import load_robot
    from .progress import progress
    from .verdict import EXIT_CODES

    model = load_robot(robot)
    box = _parse_box(boxes)
    if cert_path:
        from .simulate.options import check_writable

        check_writable("--cert", cert_path)  # before the search, not after it
    try:
        with progress(None, f"certifying the workspace of {model.name}") as advance:
            result = certify_workspace(model, box, progress=advance)
    except InputError as exc:
        raise InputError(exc.for_options({"box": "--box"})) from None
    if cert_path:
        from .simulate.plot import write_together

        write_together([("--cert", cert_path, (result.certificate.to_json() + "\n").encode())])
    if fmt == "json":
        _emit(json.dumps(result.to_dict(), indent=2))
    else:
        from .report import render
        from .report.workspace import workspace_document

        _emit(render(workspace_document(result), fmt))
    sys.exit(EXIT_CODES[result.verdict])


def _parse_box(items):
    """--box NAME=LO..HI,... items into {name: (lo, hi)} exact numbers (a name given twice is an error)."""
    from .parse import parse_assignment, parse_number, split_top

    out = {}
    for item in items:
        for part in split_top(item):
            name, value = parse_assignment(part, what="--box")
            ends = value.split("..")
            if len(ends) != 2 or not all(e.strip() for e in ends):
                raise InputError(f"--box {name}: expected LO..HI, got '{value[:40]}'")
            if name in out:
                raise InputError(f"--box {name}: given twice")
            out[name] = tuple(parse_number(e.strip(), what=f"--box {name}") for e in ends)
    return out


if __name__ == "__main__":  # pragma: no cover
    main()

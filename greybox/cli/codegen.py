"""``greybox codegen CONTROLLER``: the RS controller as dependency-free C (double, float, Q15, Q31), a MATLAB .mat or a
python-control module, with a quantisation report."""

from __future__ import annotations

import argparse
import textwrap

from .choices import add_law_option
from .common import create_dir, flag_errors, folder_outputs, guard, renamed, say

__all__ = ["register"]

FLAGS = {"numeric": "--numeric", "form": "--form", "name": "--name", "full_scale": "--full-scale",
         "saturation range": "--saturate"}
TARGETS = ("double", "float", "q15", "q31", "mat", "python")


def register(sub) -> None:
    """Add the ``codegen`` subcommand."""
    p = sub.add_parser("codegen", help="write an RS controller as C (double, float, Q15, Q31), .mat or python-control",
                       description="Generate <name>_controller.h/.c (C99, static state, no dynamic memory, no libm in "
                       "fixed point) computing u from S u = R e, or export R, S, Ts to MATLAB (.mat) or a "
                       "python-control module; --json analyses what the coefficient quantisation does.")
    p.add_argument("controller", metavar="CONTROLLER", help="controller file: TOML [controller] R, S (Ts), or the JSON "
                   "of greybox design")
    p.add_argument("--numeric", choices=TARGETS, required=True, help="arithmetic of the C code, or an export format")
    p.add_argument("--form", choices=("df2t", "sos"), default="df2t",
                   help="df2t: one transposed direct-form-II section, or sos: scaled second-order sections (default df2t)")
    p.add_argument("--name", help="prefix of the files and symbols (a C identifier; default rs, or paa with --paa)")
    p.add_argument("--out-dir", required=True, metavar="DIR", help="folder for the generated files, created if missing")
    p.add_argument("--json", metavar="FILE", help="write the quantisation analysis as JSON (its text on stdout)")
    renamed(p, "--output", "--out-dir")
    renamed(p, "--report", "--json")
    p.add_argument("--saturate", metavar="LO,HI", help="saturate u to [LO, HI], the history holding the applied u "
                   "(a negative LO needs the = form: --saturate=-1,1)")
    p.add_argument("--full-scale", metavar="E,U", default="1,1",
                   help="the e and u a full-scale fixed-point word stands for (default 1,1); also the normalisation")
    p.add_argument("--plant", metavar="SPEC.toml", help="design spec whose [plant] and [[plant.check]] --json "
                   "checks the margins on (default: the plant and checks in a greybox design JSON)")
    p.add_argument("--paa", metavar="MODEL.toml", help="instead of the controller: the on-line identification step "
                   "of MODEL in closed loop with CONTROLLER as C (paa_reset, paa_step, paa_theta; --numeric double)")
    add_law_option(p, help="adaptation law of --paa, at its default gains: one of %(choices)s (default rls2)")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.set_defaults(func=run)


def _pair(text: str | None, option: str):
    from greybox.errors import InputError

    if text is None:
        return None
    parts = text.split(",")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise InputError(f"{option} {text!r}: expected two numbers, LO,HI") from None
    if len(values) != 2:
        raise InputError(f"{option} {text!r}: expected two numbers separated by a comma")
    return values


def run(args: argparse.Namespace) -> int:
    """Generate, export and report."""
    with flag_errors(FLAGS):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from greybox.control_design.codegen import check_full_scale
    from greybox.errors import InputError
    from greybox.outputs import commit_together
    from greybox.rs import load_controller
    from greybox.validate import c_identifier

    folder = Path(args.out_dir)
    name = c_identifier(args.name if args.name is not None else ("paa" if args.paa else "rs"), "--name")
    numeric = args.numeric
    if args.paa:
        return _paa(args, folder, name)
    files = {"mat": [f"{name}_controller.mat"], "python": [f"{name}_controller.py"]}.get(
        numeric, [f"{name}_controller.h", f"{name}_controller.c"])
    outputs = {**folder_outputs(folder, files), "--json": args.json}
    guard([args.controller, args.plant], outputs, folders={"--out-dir": folder})
    controller = load_controller(args.controller)
    full_scale = _pair(args.full_scale, "--full-scale")
    check_full_scale(full_scale)  # before any output folder is made
    saturate = _pair(args.saturate, "--saturate")
    if numeric in ("mat", "python") and (saturate is not None or args.form != "df2t"):
        raise InputError(f"--numeric {numeric} exports R, S and Ts; --saturate and --form are for the C code")
    plants = _plants(args, controller.Ts) if args.json else None  # every input read and checked before anything is written
    with commit_together():  # the generated files and the JSON together, or none of them
        create_dir(folder)
        return _generate(args, folder, files, name, controller, full_scale, saturate, plants)


def _plants(args: argparse.Namespace, Ts: float) -> list:
    """The plants --json checks the margins on: --plant's spec, else those in a greybox design JSON."""
    from pathlib import Path

    from greybox.control_design.quantisation import Plant, plants_from_design
    from greybox.errors import InputError
    from greybox.inputs import read_document

    if args.plant:
        from greybox.control_design.spec import load_spec

        spec = load_spec(args.plant)
        if abs(spec.plant.Ts - Ts) > 1e-9 * Ts:
            raise InputError(f"--plant {args.plant}: Ts = {spec.plant.Ts:g} s, the controller's is {Ts:g} s")
        return [Plant(p.name, p.A, p.B, p.delay) for p in [spec.plant, *spec.checks]]
    document = read_document(Path(args.controller), what="controller file")
    return plants_from_design(document if isinstance(document, dict) else {})


def _generate(args, folder, files, name, controller, full_scale, saturate, plants) -> int:
    import json

    import numpy as np

    from greybox.control_design.codegen import c_source, realise
    from greybox.control_design.quantisation import analyse
    from greybox.outputs import write_bytes, write_json, write_text

    numeric = args.numeric
    R, S, Ts = controller.R, controller.S, controller.Ts
    if numeric == "mat":
        import io

        from scipy.io import savemat

        buffer = io.BytesIO()
        savemat(buffer, {"R": np.atleast_2d(R), "S": np.atleast_2d(S), "Ts": float(Ts)})
        write_bytes(folder / files[0], buffer.getvalue())
    elif numeric == "python":
        write_text(folder / files[0], _python_module(controller, args.controller))
    real = realise(R, S, Ts, form=args.form, numeric=numeric if numeric in ("double", "float", "q15", "q31")
                   else "double", full_scale=full_scale, saturate=saturate)
    if numeric not in ("mat", "python"):
        header, source = c_source(real, name)
        write_text(folder / files[0], header)
        write_text(folder / files[1], source)
    say(f"wrote {', '.join(str(folder / f) for f in files)}")
    say(f"  {controller.name}: nR = {R.size - 1}, nS = {S.size - 1}, Ts = {Ts:g} s; {args.form}, "
        f"{len(real.sections)} section(s), {real.numeric}"
        + ("" if real.word_bits is None else ", Q formats " + ", ".join(
            f"Q{real.word_bits - 1 - s.shift}.{s.shift}" for s in real.sections)))
    if args.json:
        numeric_report = numeric if numeric in ("double", "float", "q15", "q31") else "double"
        if plants:
            report = analyse(R, S, Ts, plants, numeric=numeric_report, form=args.form, full_scale=full_scale,
                             saturate=saturate)
        else:
            report = {"numeric": real.numeric, "form": args.form, "margins": None,
                      "note": "no plant: give --plant SPEC.toml (or a greybox design JSON) for margins"}
            rq, sq = real.polynomials()
            report.update(R_quantised=rq.tolist(), S_quantised=sq.tolist())
        report["controller"] = {"name": controller.name, "R": R.tolist(), "S": S.tolist(), "Ts": Ts}
        write_json(args.json, json.loads(json.dumps(report, default=float)))
        say(_report_text(report))
    return 0


def _paa(args: argparse.Namespace, folder, name: str) -> int:
    from greybox.errors import InputError
    from greybox.fitting.export import paa_c_source
    from greybox.fitting.paa import ClosedLoopIdentifier, PAASettings
    from greybox.modelfile import load_model
    from greybox.outputs import commit_together, write_text
    from greybox.rs import load_controller

    if args.numeric != "double" or args.json or args.saturate or args.form != "df2t":
        raise InputError("--paa writes the identification step in double: use --numeric double, without --json, "
                         "--saturate or --form")
    names = [f"{name}.h", f"{name}.c", f"{name}_step.h", f"{name}_step.c"]
    guard([args.controller, args.paa], folder_outputs(folder, names), folders={"--out-dir": folder})
    model = load_model(args.paa)
    controller = load_controller(args.controller, Ts=model.Ts)  # a controller at another Ts is refused
    ident = ClosedLoopIdentifier(model, controller.R, controller.S, settings=PAASettings(algorithm=args.algorithm))
    files = paa_c_source(ident, name)
    with commit_together():  # the four files together, or none of them
        create_dir(folder)
        for file_name, text in files.items():
            write_text(folder / file_name, text)
    say(f"wrote {', '.join(str(folder / f) for f in files)}")
    say(f"  {ident.algorithm} step of {args.paa} (d0 = {ident.d0}: {', '.join(model.parameters.free_names)}) in closed "
        f"loop with {args.controller}; compile {name}.c and {name}_step.c with -lm")
    return 0


def _report_text(report: dict) -> str:
    lines = [f"  quantisation ({report['numeric']}, {report['form']}):"]
    if report.get("margins") is None:
        lines.append(f"    {report['note']}")
        return "\n".join(lines)
    lines.append(f"    largest pole move {report['poles']['largest']:.3g}, zero move {report['zeros']['largest']:.3g}")
    for name, v in report["margins"].items():
        f, q = v["float"], v["quantised"]
        def fmt(x, digits=2):
            return "inf" if x is None else f"{x:.{digits}f}"

        def sec(x):
            return "inf" if x is None else f"{x:.4g}"

        lines.append(f"    {name}: modulus {fmt(f['modulus'], 4)} → {fmt(q['modulus'], 4)}, delay "
                     f"{sec(f['delay_s'])} → {sec(q['delay_s'])} s, phase {fmt(f['phase_deg'])} → "
                     f"{fmt(q['phase_deg'])}°, gain {fmt(f['gain_db'])} → {fmt(q['gain_db'])} dB; "
                     f"{'stable' if q['stable'] else 'UNSTABLE'}"
                     f"{', within 5 %' if v['within_5_percent'] else ', outside 5 %'}")
    ro = report["roundoff"]
    if "closed_loop_noise_gain" in ro:
        lines.append(f"    round-off at u (closed loop, {ro['plant']}): noise gain {ro['closed_loop_noise_gain']:.4g}, "
                     f"rms {ro['u_noise_rms']:.3g}, worst case {ro['u_worst_case']:.3g}")
        if ro.get("covers"):
            lines.extend(textwrap.wrap(f"covers: {ro['covers']}", 118, initial_indent=" " * 6,
                                       subsequent_indent=" " * 8))
    words = ", ".join(f"{k} {'none ≤ 32' if v is None else f'{v} bits'}" for k, v in report["word_length"].items())
    lines.append(f"    shortest word with every margin within 5 %: {words}")
    return "\n".join(lines)


def _python_module(controller, source) -> str:
    R, S = controller.R, controller.S
    return (f'"""{controller.name}: an RS controller S u = R e exported by greybox codegen from {source}."""\n\n'
            f"R = {[float(v) for v in R]!r}\n"
            f"S = {[float(v) for v in S]!r}\n"
            f"Ts = {float(controller.Ts)!r}\n\n\n"
            "def transfer_function():\n"
            '    """u/e = R(q⁻¹)/S(q⁻¹) as a python-control discrete-time TransferFunction in z."""\n'
            "    import control\n\n"
            "    n = max(len(R), len(S))\n"
            "    return control.TransferFunction(list(R) + [0.0] * (n - len(R)), list(S) + [0.0] * (n - len(S)), Ts)\n")

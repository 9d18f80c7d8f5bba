"""``greybox simulate {startup,jump,psd,track-capture,track-jump,radial-psd} CONFIG.toml``, ``greybox design-dvd
CONFIG.toml [--loop radial]`` and ``greybox case-study dvd CONFIG.toml``: the DVD focus and radial loops."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from .common import DelayedProgress, LazyProgress, add_outputs, create_dir, folder_outputs, guard, renamed, say, warn

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``simulate`` and ``case-study`` subcommands."""
    sim = sub.add_parser("simulate", help="DVD focus loop (startup, jump, psd) or radial loop (track-capture, "
                         "track-jump, radial-psd): a procedure, or the error PSD of K_RS3 against K_act",
                         description="Simulate the DVD focus loop (actuator sampled exactly, nonlinear S-curve, RS "
                         "controller, DAC, computation delay) or the radial loop (tracking actuator, push-pull TE "
                         "sin(2π δ/p), eccentric disc) from a configuration file such as data/dvd_pickup.toml.")
    sim.add_argument("procedure", choices=("startup", "jump", "psd", "track-capture", "track-jump", "radial-psd"))
    sim.add_argument("config", metavar="CONFIG.toml", help="pick-up configuration (data/dvd_pickup.toml)")
    sim.add_argument("--controller", metavar="CTRL", help="use this RS controller (R, S) instead of designing K_RS3: a "
                     "file of greybox design-dvd --out-dir, TOML [controller], or the JSON of greybox design")
    add_outputs(sim, plot_help="FE trace (startup, jump) or |S_yp| and PSD plots (psd)")
    sim.set_defaults(func=simulate)

    dd = sub.add_parser("design-dvd", help="design the DVD focus controllers once and save them for simulate",
                        description="Design K_act (the standard lead-lag) and K_RS3 (Youla shaping, reduction, margins "
                        "over the uncertainty box) for a pick-up configuration, and save each as a controller file "
                        "that simulate --controller and case-study --controller read, so later runs skip the design.")
    dd.add_argument("config", metavar="CONFIG.toml", help="pick-up configuration (data/dvd_pickup.toml)")
    dd.add_argument("--loop", choices=("focus", "radial"), default="focus",
                    help="which loop's controllers (default focus: the [focus.*] sections; radial: [radial.*])")
    dd.add_argument("--out-dir", metavar="DIR", help="write K_act.toml, K_capture.toml and K_RS3.toml here, created if "
                    "missing (default: not written)")
    renamed(dd, "--save-controllers", "--out-dir")
    add_outputs(dd, json_help="write the designs (controllers, margins, K_RS3's iterations) as JSON")
    dd.set_defaults(func=design_dvd)

    case = sub.add_parser("case-study", help="the DVD focus-loop case study: figures, JSON and a Markdown report",
                          description="Run the whole DVD focus case study (start-up, failure modes, focus jump, PSD "
                          "comparison, robustness) and write the analogues of the seed's Figs. 3.4, 4.2, 4.3 and 4.4.")
    case.add_argument("study", choices=("dvd",))
    case.add_argument("config", metavar="CONFIG.toml", help="pick-up configuration (data/dvd_pickup.toml)")
    case.add_argument("--out-dir", default="dvd_case_study", metavar="DIR", help="folder for the figures (and the "
                      "JSON and report unless given), created if missing")
    case.add_argument("--json", metavar="FILE", help="write the results as JSON (default DIR/case_study.json)")
    case.add_argument("--report", metavar="FILE", help="write the Markdown report (default DIR/dvd_case_study.md)")
    case.add_argument("--controller", metavar="CTRL.json", help="use this RS controller instead of the designed K_RS3")
    case.add_argument("--debug", action="store_true", help="show tracebacks")
    case.set_defaults(func=case_study)


def simulate(args: argparse.Namespace) -> int:
    """Run one procedure and print, write JSON and the plot."""
    from greybox.dvd.case_study import LOOPS, setup
    from greybox.outputs import commit_together, save_figure, write_json

    loop = "radial" if args.procedure in LOOPS["radial"].procedures else "focus"
    guard(_inputs(args, radial=loop == "radial"), {"--json": args.json, "--plot": args.plot}, ["--plot"])
    progress = DelayedProgress(f"designing the {loop} K_RS3 (margin iterations)")
    configured = setup(args.config, loop, args.controller, procedure=args.procedure, progress=progress)
    warn(configured.warnings)
    say(configured.describe())
    if args.procedure in ("psd", "radial-psd"):
        result = configured.psd(progress=LazyProgress("simulating"))
    else:
        method = {"startup": "startup", "jump": "jump", "track-capture": "capture", "track-jump": "jump"}
        result = getattr(configured, method[args.procedure])()
    say(result.text())
    with commit_together():  # both outputs or neither
        if args.json:
            write_json(args.json, {"procedure": args.procedure, "config": str(args.config), **result.to_dict()})
        if args.plot:
            save_figure(result.plot(), args.plot)
    return 0


CONTROLLER_FILES = ("K_act", "K_capture", "K_RS3")


def design_dvd(args: argparse.Namespace) -> int:
    """Design K_act and K_RS3, print their margins, save the controller files and the JSON."""
    from greybox.dvd.case_study import setup
    from greybox.outputs import commit_together, write_json, write_text

    radial = args.loop == "radial"
    folder = Path(args.out_dir) if args.out_dir else None
    files = folder_outputs(folder, [f"{name}.toml" for name in CONTROLLER_FILES]) if folder else {}
    guard(_inputs(args, radial=radial), {**files, "--json": args.json}, folders={"--out-dir": folder})
    t0 = time.perf_counter()
    progress = DelayedProgress(f"designing the {args.loop} K_RS3 (margin iterations)")
    configured = setup(args.config, args.loop, progress=progress)  # the loop's PSD study: K_RS3 designed
    elapsed = time.perf_counter() - t0
    warn(configured.warnings)
    say(configured.describe())
    std, des = configured.standard, configured.designed
    m = std.margins
    say(f"{std.controller.name}: {std.controller.description}; modulus margin {m.modulus:.4f}, phase "
        f"{m.phase_deg:.1f}°, gain {m.gain_db:.2f} dB")
    say(des.text())
    say(f"designed in {elapsed:.1f} s" + ("" if radial else " (S-curve fit included)"))
    controllers = {"K_act": std.controller, "K_capture": std.capture, "K_RS3": des.controller}
    with commit_together():  # the controller files and the JSON together, or none of them
        if folder is not None:
            create_dir(folder)
            for name, controller in controllers.items():
                write_text(folder / f"{name}.toml", controller.to_toml())
        if args.json:
            write_json(args.json, {"config": str(args.config), "loop": args.loop,
                                   "controllers": {n: c.to_dict() for n, c in controllers.items()},
                                   "standard": {"margins": m.to_dict(), "continuous": std.continuous},
                                   "designed": des.to_dict(), "time_s": elapsed, "warnings": list(configured.warnings)})
    if folder is not None:
        say(f"controllers written to {folder}: " + ", ".join(f"{n}.toml" for n in controllers)
            + f" (simulate --controller {folder / 'K_RS3.toml'} uses K_RS3 without designing it)")
    return 0


def case_study(args: argparse.Namespace) -> int:
    """Run the case study and write its figures, case_study.json and the report."""
    from greybox.dvd.case_study import case_study_outputs, run_case_study
    from greybox.outputs import commit_together, save_figure, write_json, write_text

    t0 = time.perf_counter()
    out = Path(args.out_dir)
    report = Path(args.report) if args.report else out / "dvd_case_study.md"
    document = Path(args.json) if args.json else out / "case_study.json"
    outputs = folder_outputs(out, [name for name in case_study_outputs(args.config) if name != "case_study.json"])
    guard(_inputs(args), {**outputs, "--json": document, "--report": report}, folders={"--out-dir": out})
    study = run_case_study(args.config, args.controller, progress=LazyProgress("simulating"))
    warn(study.setup.warnings)
    with commit_together():  # every figure, the JSON and the report together, or none of them
        create_dir(out)
        for name, fig in study.figures().items():
            save_figure(fig, out / name)
        study.elapsed_s = time.perf_counter() - t0  # the whole run, figures included
        write_json(document, study.to_dict())
        write_text(report, study.markdown(figure_dir=os.path.relpath(out, report.parent)))
    say(study.text())
    say(f"case study written to {out} and {report} in {study.elapsed_s:.1f} s")
    return 0


def _inputs(args: argparse.Namespace, *, radial: bool = False) -> list:
    """The configuration, the files it names (actuator models, S-curve CSV) and the controller file."""
    from greybox.dvd.config import load_pickup_config

    cfg = load_pickup_config(args.config)
    named = [cfg.radial_actuator_path] if radial or cfg["radial"]["actuator"] is not None else []
    return [args.config, getattr(args, "controller", None), cfg.actuator_path, cfg.scurve_csv, *named]

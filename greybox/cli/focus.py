"""``greybox simulate {startup,jump,psd} CONFIG.toml`` and ``greybox case-study dvd CONFIG.toml``: the DVD focus
loop."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from .common import LazyProgress, add_outputs, create_dir, guard, say, warn

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``simulate`` and ``case-study`` subcommands."""
    sim = sub.add_parser("simulate", help="DVD focus loop: start-up, focus jump, or e_F PSD of K_RS3 against K_act",
                         description="Simulate the DVD focus loop (actuator sampled exactly, nonlinear S-curve, RS "
                         "controller, DAC, computation delay) from a configuration file such as data/dvd_focus.toml.")
    sim.add_argument("procedure", choices=("startup", "jump", "psd"))
    sim.add_argument("config", metavar="CONFIG.toml", help="focus-loop configuration")
    sim.add_argument("--controller", metavar="CTRL.json", help="use this RS controller (R, S) instead of the designed "
                     "K_RS3 (TOML [controller] or the JSON of greybox design)")
    add_outputs(sim, plot_help="FE trace (startup, jump) or |S_yp| and PSD plots (psd)")
    sim.set_defaults(func=simulate)

    case = sub.add_parser("case-study", help="the DVD focus-loop case study: figures, JSON and a Markdown report",
                          description="Run the whole DVD focus case study (start-up, failure modes, focus jump, PSD "
                          "comparison, robustness) and write the analogues of the seed's Figs. 3.4, 4.2, 4.3 and 4.4.")
    case.add_argument("study", choices=("dvd",))
    case.add_argument("config", metavar="CONFIG.toml", help="focus-loop configuration (data/dvd_focus.toml)")
    case.add_argument("--out-dir", default="dvd_case_study", metavar="DIR", help="folder for figures and JSON")
    case.add_argument("--report", metavar="REPORT.md",
                      help="where to write the Markdown report (default DIR/dvd_case_study.md)")
    case.add_argument("--controller", metavar="CTRL.json", help="use this RS controller instead of the designed K_RS3")
    case.add_argument("--debug", action="store_true", help="show tracebacks")
    case.set_defaults(func=case_study)


def simulate(args: argparse.Namespace) -> int:
    """Run one procedure and print, write JSON and the plot."""
    from greybox.dvd.case_study import setup_focus
    from greybox.outputs import save_figure, write_json

    guard(_inputs(args), {"--json": args.json, "--plot": args.plot}, ["--plot"])
    setup = setup_focus(args.config, args.controller, procedure=args.procedure)
    warn(setup.warnings)
    say(setup.describe())
    if args.procedure == "psd":
        result = setup.psd(progress=LazyProgress("simulating"))
    else:
        result = setup.startup() if args.procedure == "startup" else setup.jump()
    say(result.text())
    if args.json:
        write_json(args.json, {"procedure": args.procedure, "config": str(args.config), **result.to_dict()})
    if args.plot:
        save_figure(result.plot(), args.plot)
    return 0


def case_study(args: argparse.Namespace) -> int:
    """Run the case study and write its figures, case_study.json and the report."""
    from greybox.dvd.case_study import case_study_outputs, run_case_study
    from greybox.outputs import save_figure, write_json, write_text

    t0 = time.perf_counter()
    out = Path(args.out_dir)
    report = Path(args.report) if args.report else out / "dvd_case_study.md"
    outputs = {f"--out-dir {out}": out / name for name in case_study_outputs(args.config)}
    guard(_inputs(args), {**outputs, "--report": report})
    for folder, label in ((out, "--out-dir"), (report.parent, "--report")):
        create_dir(folder, label)
    study = run_case_study(args.config, args.controller, progress=LazyProgress("simulating"))
    warn(study.setup.warnings)
    for name, fig in study.figures().items():
        save_figure(fig, out / name)
    study.elapsed_s = time.perf_counter() - t0  # the whole run, figures included
    write_json(out / "case_study.json", study.to_dict())
    write_text(report, study.markdown(figure_dir=os.path.relpath(out, report.parent)))
    say(study.text())
    say(f"case study written to {out} and {report} in {study.elapsed_s:.1f} s")
    return 0


def _inputs(args: argparse.Namespace) -> list:
    """The configuration, the files it names (actuator model, S-curve CSV) and the controller file."""
    from greybox.dvd.config import load_focus_config

    cfg = load_focus_config(args.config)
    return [args.config, args.controller, cfg.actuator_path, cfg.scurve_csv]

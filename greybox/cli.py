"""The console script ``greybox``: parse arguments, call the library, print, write files. No numerics here.

This is the composition root: the only module that may import greybox, fitting and control_design together
(subcommands import what they need when they run, so ``import greybox`` stays free of the other packages).

Exit codes: 0 success; 2 bad input (one line on stderr, no traceback); 1 the computation failed. ``--debug`` adds the
traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
import traceback

from .errors import ComputationError, InputError

__all__ = ["main"]


def _say(*parts) -> None:
    """print() to stdout that survives a closed pipe (``greybox ... | head``): the rest of the output is dropped, and
    the command still writes its files and returns its exit code."""
    try:
        print(*parts)
    except BrokenPipeError:
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every other bad input
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _theta_assignments(items: list[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(f"--theta {item!r}: expected name=value")
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"--theta {item!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise InputError(f"--theta {item!r}: value must be finite")
        out[name] = value
    return out


def _cmd_model(args: argparse.Namespace) -> int:
    from .modelfile import load_model
    from .outputs import save_figure, write_json
    from .report import describe_model, plot_bode

    model = load_model(args.file)
    theta = _theta_assignments(args.theta)
    for name in theta:
        if name not in model.parameters:
            raise InputError(f"--theta {name}: {args.file} has no parameter {name!r} "
                             f"(parameters: {', '.join(model.parameters.names) or 'none'})")
    # Validate bounds through the parameter set, so that an out-of-range value is an input error naming it.
    model.parameters.with_values(theta)
    report = describe_model(model, theta or None)
    _say(report.text())
    if args.json:
        write_json(args.json, report.to_dict())
    if args.plot:
        save_figure(plot_bode(report), args.plot)
    return 0


def _named_values(items: list[str] | None, option: str) -> dict[str, float]:
    try:
        return _theta_assignments(items)
    except InputError as exc:
        raise InputError(str(exc).replace("--theta", option, 1)) from None


def _warn(messages) -> None:
    for message in messages:
        print(f"greybox: warning: {message}", file=sys.stderr)


def _is_batch(inputs: list[str]) -> bool:
    from pathlib import Path

    return len(inputs) > 1 or any(any(ch in item for ch in "*?[") or Path(item).is_dir() for item in inputs)


class _ProgressBar:
    """A one-line progress bar on stderr (redrawn in place on a terminal, a line every 10% otherwise)."""

    def __init__(self, total: int, label: str):
        self.total, self.label, self.tty = total, label, sys.stderr.isatty()
        self.last_decile = -1

    def __call__(self, done: int, total: int, row: dict) -> None:
        width = 30
        filled = int(width * done / max(total, 1))
        text = f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}"
        if self.tty:
            print("\r" + text, end="\n" if done == total else "", file=sys.stderr, flush=True)
        elif done * 10 // max(total, 1) != self.last_decile or done == total:
            self.last_decile = done * 10 // max(total, 1)
            print(text, file=sys.stderr, flush=True)


def _cmd_fit_scurve(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fitting.batch import collect_inputs, fit_files, summary_csv
    from fitting.curvefit import fit_scurve
    from fitting.io import read_scurve_csv

    from .outputs import save_figure, write_json

    free = [n.strip() for n in args.free.split(",") if n.strip()] if args.free else None
    fix = _named_values(args.fix, "--fix")
    options = dict(model=args.model, free=free, fix=fix or None, starts=args.starts, hessian=args.hessian)
    if not _is_batch(args.inputs):
        if args.plots or args.out_dir:
            raise InputError("--plots and --out-dir are for batch mode (several files, a folder or a pattern)")
        data = read_scurve_csv(args.inputs[0], dz_unit=args.dz_unit)
        fit = fit_scurve(data, **options)
        _warn(fit.warnings)
        _say(fit.text())
        if args.json:
            write_json(args.json, fit.to_dict())
        if args.plot:
            save_figure(fit.plot(), args.plot)
        if args.sensitivity_plot:
            from .scurve_features import plot_sensitivities

            save_figure(plot_sensitivities(fit.relative_sensitivities), args.sensitivity_plot)
        return 0

    if args.json or args.plot or args.sensitivity_plot:
        raise InputError("in batch mode use --out-dir (one JSON per file and summary.csv) and --plots, not --json/--plot")
    if args.jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {args.jobs}")
    paths = collect_inputs(args.inputs)
    out_dir = Path(args.out_dir or "scurve_fits")
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = fit_files(paths, out_dir=out_dir, jobs=args.jobs, dz_unit=args.dz_unit, plots=args.plots,
                     progress=_ProgressBar(len(paths), "fitting"), **options)
    summary_csv(rows, out_dir / "summary.csv")
    failed = [r for r in rows if r["status"] != "ok"]
    for row in failed:
        print(f"greybox: error: {row['message']}", file=sys.stderr)
    _say(f"{len(rows) - len(failed)} of {len(rows)} files fitted; summary in {out_dir / 'summary.csv'}")
    if any(r["status"] == "failed" for r in failed):
        return 1
    return 2 if failed else 0


def _cmd_design(args: argparse.Namespace) -> int:
    from control_design.design import design
    from control_design.spec import load_spec

    from .outputs import save_figure, write_json

    spec = load_spec(args.spec)
    progress = _RobustnessProgress() if spec.robustness is not None else None
    result = design(spec, progress=progress)
    _warn(result.warnings)
    _say(result.text())
    if args.json:
        write_json(args.json, result.to_dict())
    if args.plot:
        save_figure(result.plot(), args.plot)
    return 0


class _RobustnessProgress:
    """A progress bar whose total is known at the first call."""

    def __init__(self, label: str = "robustness"):
        self.bar, self.label = None, label

    def __call__(self, done: int, total: int, row=None) -> None:
        if self.bar is None:
            self.bar = _ProgressBar(total, self.label)
        self.bar(done, total, row or {})


def _cmd_reduce(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from control_design.reduction import balanced_truncation, hinf_error, reduce_controller

    from .outputs import write_json

    path = Path(args.input)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    suffix = path.suffix.lower()
    if suffix == ".json":
        from .inputs import read_json

        doc = read_json(path, what="controller JSON")
        if not isinstance(doc, dict):
            raise InputError(f"{path}: expected a JSON object with R and S")
        for key in ("R", "S"):
            if key not in doc:
                raise InputError(f"{path}: missing key {key!r} (a controller JSON holds R and S)")
        Ts = doc.get("Ts", 1.0)
        plant = doc.get("plant")
        if plant is not None:  # as `greybox design` writes it: weight the truncation for closed-loop stability
            try:
                plant = (plant["A"], plant["B"], int(plant.get("delay", 0)))
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{path}: 'plant' must hold A, B and delay") from None
        red = reduce_controller(doc["R"], doc["S"], float(Ts), args.order, HS=doc.get("HS", [1.0]),
                                HR=doc.get("HR", [1.0]), plant=plant)
        _warn(red.warnings)
        out = {"input": str(path), "kind": "controller", **red.to_dict(), "Ts": Ts}
        _say(f"{path}: controller reduced from nS = {red.from_order} to nS = {red.S.size - 1}, nR = {red.R.size - 1}; "
              f"2Σ bound {red.error_bound:.4g}, measured H∞ error {red.hinf_error:.4g}")
        if red.stability_measure is not None:
            verdict = "stable by the small-gain theorem" if red.stability_measure < 1 else "check the loop"
            _say(f"  closed-loop weighted error max|W (K' − K'_r)| = {red.stability_measure:.4g} ({verdict})")
        _say("  R = [" + ", ".join(f"{v:.8g}" for v in red.R) + "]")
        _say("  S = [" + ", ".join(f"{v:.8g}" for v in red.S) + "]")
        if args.output:
            raise InputError("--output .npz is for state-space inputs; a controller is written with --json")
    elif suffix in (".mat", ".npz"):
        A, B, C, D, dt = _load_state_space(path)
        red = balanced_truncation(A, B, C, D, args.order, dt=dt)
        error = hinf_error((A, B, C, red.D, dt), red)
        out = {"input": str(path), "kind": "state space", **red.to_dict(), "hinf_error": error,
               "from_order": int(A.shape[0])}
        kind = "continuous" if dt is None else f"discrete (dt = {dt:g} s)"
        _say(f"{path}: {kind}, {A.shape[0]} states reduced to {red.order} ({red.n_unstable} unstable or marginal kept)")
        _say("  Hankel singular values: " + ", ".join(f"{v:.5g}" for v in red.hsv[: min(12, red.hsv.size)])
              + (" ..." if red.hsv.size > 12 else ""))
        _say(f"  2Σ error bound {red.error_bound:.4g}, measured H∞ error {error:.4g}")
        if args.output:
            from .outputs import _atomic, _target

            target = _target(args.output)
            arrays = {"A": red.A, "B": red.B, "C": red.C, "D": red.D}
            if dt is not None:
                arrays["dt"] = np.array(dt)
            _atomic(target, lambda fh: np.savez(fh, **arrays))
    else:
        raise InputError(f"{path}: expected a controller .json or a state-space .mat or .npz file")
    if args.json:
        write_json(args.json, out)
    return 0


def _load_state_space(path):
    import numpy as np

    try:
        if path.suffix.lower() == ".mat":
            from scipy.io import loadmat

            raw = loadmat(path)
        else:
            raw = dict(np.load(path, allow_pickle=False))
    except Exception as exc:  # noqa: BLE001 - any reader failure is bad input
        raise InputError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    mats = {}
    for key in ("A", "B", "C", "D"):
        if key not in raw:
            if key == "D":
                continue
            raise InputError(f"{path}: missing matrix {key}")
        value = raw[key]
        value = value.toarray() if hasattr(value, "toarray") else np.asarray(value)
        if not np.issubdtype(value.dtype, np.number):
            raise InputError(f"{path}: {key} is not numeric")
        mats[key] = np.atleast_2d(value.astype(float))
    dt = None
    for key in ("dt", "Ts"):
        if key in raw:
            value = float(np.asarray(raw[key]).ravel()[0])
            dt = value if value > 0 else None
    return mats["A"], mats["B"], mats["C"], mats.get("D"), dt


def _cmd_identify(args: argparse.Namespace) -> int:
    from fitting.analysis import convexity, spr_check, validate
    from fitting.io import read_closed_loop_csv, read_controller
    from fitting.paa import ClosedLoopIdentifier, PAASettings

    from .modelfile import load_model
    from .outputs import save_figure, write_json

    if args.passes < 1:
        raise InputError(f"--passes must be at least 1, got {args.passes}")
    model = load_model(args.model)
    theta0 = _named_values(args.theta0, "--theta0")
    for name in theta0:
        if name not in model.parameters:
            raise InputError(f"--theta0 {name}: {args.model} has no parameter {name!r}")
    start = model.parameters.with_values(theta0).theta() if theta0 else None
    if args.algorithm == "mimo":
        return _identify_mimo(args, model, start)
    R, S = read_controller(args.controller)
    data = read_closed_loop_csv(args.data, min_samples=10 * model.d0)
    settings = PAASettings(algorithm=args.algorithm, schedule=args.schedule, f0=args.f0, lambda1=args.lambda1,
                           lambda0=args.lambda0, alpha=args.alpha)
    ident = ClosedLoopIdentifier(model, R, S, excitation=args.excitation, settings=settings)
    long = data.y.size * args.passes > 200_000
    bar = _ProgressBar(data.y.size * args.passes, "identifying") if long else None
    result = ident.run(data.r, data.y, theta0=start, passes=args.passes, history=bool(args.plot),
                       progress=(lambda done, total: bar(done, total, {})) if bar else None)
    lam2 = 1.0
    check = validate(model, result.theta, R, S, data.r, data.y, excitation=args.excitation)
    names = model.parameters.free_names
    theta = dict(zip(names, map(float, result.theta)))
    n = model.n_states
    report = {
        "model": str(args.model),
        "data": str(args.data),
        "algorithm": result.algorithm,
        "schedule": settings.schedule if settings.algorithm == "rls2" else None,
        "samples": result.samples,
        "passes": result.passes,
        "theta": theta,
        "gamma": {"a": result.gamma[:n].tolist(), "b": result.gamma[n:].tolist()},
        "final_eps_rms": result.final_eps_rms,
        "validation": {**check, "spr": spr_check(S, _closed_loop(model, result.theta, R, S), lam2),
                       "convexity": convexity(model, result.theta, R, S, data.r, data.y, excitation=args.excitation)},
        "status": "converged" if check["in_Ds"] else "outside D_s",
    }
    _say(f"{args.data}: {result.algorithm} on {result.samples} samples × {result.passes} pass(es); "
          f"final ε° rms {result.final_eps_rms:.4g}; status {report['status']}")
    for name, value in theta.items():
        _say(f"  {name:<16} = {value: .8g}")
    _say("  Γ(θ̂): a = [" + ", ".join(f"{v:.6g}" for v in result.gamma[:n]) + "], b = ["
          + ", ".join(f"{v:.6g}" for v in result.gamma[n:]) + "]")
    unc = check["uncorrelation"]
    _say(f"  validation: max |RN(i)| = {max(abs(v) for v in unc['rn']):.4f} (threshold {unc['threshold']:.4f}: "
          f"{'passed' if unc['passed'] else 'FAILED'})")
    if args.json:
        write_json(args.json, report)
    if args.plot:
        save_figure(_plot_identification(result, names), args.plot)
    return 0


def _identify_mimo(args, model, start) -> int:
    import numpy as np

    from fitting.io import read_closed_loop_csv, read_state_space_controller
    from fitting.mimo import MultivariableIdentifier
    from fitting.paa import PAASettings

    from .outputs import write_json

    controller = read_state_space_controller(args.controller, model.n_outputs, model.n_inputs)
    data = read_closed_loop_csv(args.data, min_samples=10 * model.d0)
    r, y = np.atleast_2d(data.r), np.atleast_2d(data.y)
    settings = PAASettings(algorithm="rls2", schedule=args.schedule, f0=args.f0, lambda1=args.lambda1,
                           lambda0=args.lambda0)
    result = MultivariableIdentifier(model, controller, excitation=args.excitation, settings=settings).run(
        r, y, theta0=start, passes=args.passes)
    A, B = model.polynomials(result.theta)
    m = model.discrete_matrices(result.theta)
    Ac, Bc, Cc, Dc = (np.atleast_2d(v) for v in controller)
    n, nc, d = model.n_states, Ac.shape[0], model.delay
    # estimated closed loop in state space, the delay as a chain of input registers: D_s check
    nu = model.n_inputs
    size = n + d * nu + nc
    Acl = np.zeros((size, size))
    Acl[:n, :n] = m.A
    if d:
        Acl[:n, n + (d - 1) * nu : n + d * nu] = m.B
        for k in range(1, d):
            Acl[n + k * nu : n + (k + 1) * nu, n + (k - 1) * nu : n + k * nu] = np.eye(nu)
        rows = slice(n, n + nu)
    u_of_x = -Dc @ m.C
    if d:
        Acl[rows, :n] = u_of_x
        Acl[rows, n + d * nu :] = Cc
    else:
        Acl[:n, :n] += m.B @ u_of_x
        Acl[:n, n:] = m.B @ Cc
    Acl[n + d * nu :, :n] = -Bc @ m.C
    Acl[n + d * nu :, n + d * nu :] = Ac
    stable = bool(np.max(np.abs(np.linalg.eigvals(Acl))) < 1) if size else True
    names = model.parameters.free_names
    report = {"model": str(args.model), "data": str(args.data), "algorithm": "mimo", "samples": result.samples,
              "passes": result.passes, "theta": dict(zip(names, map(float, result.theta))),
              "gamma": {"a": A[1:].tolist(), "b": B[:, :, 1:].tolist()}, "final_eps_rms": result.final_eps_rms,
              "validation": {"in_Ds": stable}, "status": "converged" if stable else "outside D_s"}
    _say(f"{args.data}: mimo on {result.samples} samples × {result.passes} pass(es), {model.n_outputs} outputs; "
          f"final ε° rms {result.final_eps_rms:.4g}; status {report['status']}")
    for name, value in report["theta"].items():
        _say(f"  {name:<16} = {value: .8g}")
    if args.json:
        write_json(args.json, report)
    return 0


def _closed_loop(model, theta, R, S):
    from fitting.analysis import closed_loop_polynomial

    return closed_loop_polynomial(model, theta, R, S)


def _plot_identification(result, names):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for j, name in enumerate(names):
        top.plot(result.theta_history[:, j], label=name)
    top.set_ylabel("θ̂(k)")
    top.legend(fontsize="small")
    top.grid(alpha=0.3)
    bottom.plot(result.eps_prior, lw=0.6)
    bottom.set_ylabel("ε°(k)")
    bottom.set_xlabel("sample k (all passes)")
    bottom.grid(alpha=0.3)
    top.set_title(f"{result.algorithm}: parameter and error evolution")
    fig.tight_layout()
    return fig


def _focus_setup(config_path, controller_path=None, *, procedure: str = "psd"):
    """Config → (config, loop, S-curve source text, standard design, designed RSDesign or None, designed controller).
    K_RS3 is designed unless a controller file replaces it or the procedure runs the standard controller."""
    from pathlib import Path

    from control_design.focus import designed_controller, standard_controller
    from fitting.io import read_controller

    from .actuator import load_actuator
    from .focus_config import load_focus_config
    from .focus_loop import FocusLoop, RSController
    from .optics import SCurveModel, default_parameters

    cfg = load_focus_config(config_path)
    lp, sc = cfg["loop"], cfg["scurve"]
    actuator = load_actuator(cfg.actuator_path, Ts=cfg.Ts, delay=lp["computation_delay"],
                             theta=lp["actuator_theta"] or None)
    if cfg.scurve_csv is not None:
        from fitting.curvefit import fit_scurve
        from fitting.io import read_scurve_csv

        fit = fit_scurve(read_scurve_csv(cfg.scurve_csv, dz_unit=sc["dz_unit"]), model=sc["model"])
        _warn(fit.warnings)
        scurve = SCurveModel(fit.kind, fit.parameters)
        source = f"fitted to {cfg.scurve_csv} ({fit.kind}, rms residual {fit.rms_residual:.3g} V, IPOPT {fit.status})"
    else:
        names = set(default_parameters(sc["model"]).names)
        for key in sc["parameters"]:
            if key not in names:
                raise InputError(f"{cfg.source}: [scurve] parameters: unknown S-curve parameter {key!r}")
        scurve = SCurveModel(sc["model"], default_parameters(sc["model"]).with_values(sc["parameters"]))
        source = f"given parameters ({sc['model']})"
    loop = FocusLoop(actuator, scurve, lp["dac_limit_V"])
    A, B, d = loop.design_plant()
    standard = standard_controller(A, B, d, loop.Ts, **cfg["standard"])
    rs_design, chosen = None, None
    if controller_path is not None:
        R, S = read_controller(controller_path)
        if Path(controller_path).suffix.lower() == ".json":
            from .inputs import read_json

            Ts = read_json(controller_path, what="controller file").get("Ts")
            if isinstance(Ts, (int, float)) and not isinstance(Ts, bool) and abs(Ts - loop.Ts) > 1e-9 * loop.Ts:
                raise InputError(f"{controller_path}: Ts = {Ts:g} s, but the focus loop samples at {loop.Ts:g} s "
                                 f"(fs = {1 / loop.Ts:g} Hz)")
        chosen = RSController(Path(controller_path).stem, R, S, loop.Ts, f"from {controller_path}")
    elif procedure not in ("startup", "jump") or cfg[procedure]["controller"] == "designed":
        from .actuator import uncertainty_set

        thetas = uncertainty_set(actuator, cfg.uncertainty_box, points=cfg["robustness"]["points"])
        rs_design = designed_controller(A, B, d, loop.Ts, standard.controller,
                                        check_plants=[loop.design_plant(t) for t in thetas[1:]], **cfg["designed"])
        _warn(rs_design.warnings)
        chosen = rs_design.controller
    return cfg, loop, source, standard, rs_design, chosen


def _focus_main(cfg, section, standard, chosen, from_file: bool):
    return chosen if from_file or cfg[section]["controller"] == "designed" else standard.controller


def _run_startup(cfg, loop, standard, main, *, present=None, ramp_rate_V_per_s=None):
    from dataclasses import replace

    from .focus_procedures import run_startup

    s = cfg["startup"]
    disc = cfg.disc(f_rot_hz=s["f_rot_hz"], deviation_um=s["deviation_um"],
                    present=s["disc_present"] if present is None else present)
    sequence = cfg.sequence()
    if ramp_rate_V_per_s is not None:
        sequence = replace(sequence, ramp_rate_V_per_s=ramp_rate_V_per_s)
    return run_startup(loop, main=main, capture=standard.capture, disc=disc, sequence=sequence,
                       duration_s=s["duration_s"], focus_offset_um=s["focus_offset_um"],
                       lock_tolerance_um=s["lock_tolerance_um"], seed=cfg["disc"]["seed"])


def _run_jump(cfg, loop, standard, main):
    from .focus_procedures import run_jump

    j = cfg["jump"]
    disc = cfg.disc(f_rot_hz=j["f_rot_hz"], deviation_um=j["deviation_um"], layers=2)
    return run_jump(loop, main=main, capture=standard.capture, disc=disc, sequence=cfg.sequence(),
                    distance_um=j["distance_um"], kick_V=j["kick_V"], jump_at_s=j["jump_at_s"],
                    duration_s=j["duration_s"], fade_s=j["fade_s"], lock_tolerance_um=j["lock_tolerance_um"],
                    seed=cfg["disc"]["seed"])


def _run_psd(cfg, loop, standard, chosen, progress=None):
    from control_design.focus_study import compare_psd, robustness_over_actuator

    p = cfg["psd"]
    controllers = [standard.controller, chosen]
    comparison = compare_psd(loop, controllers, [cfg.disc(f_rot_hz=f) for f in p["f_rot_hz"]],
                             duration_s=p["duration_s"], settle_s=p["settle_s"], fade_s=p["fade_s"],
                             segment_target=p["segment_samples"], seed=cfg["disc"]["seed"],
                             depth_of_focus_um=cfg["accuracy"]["depth_of_focus_um"], progress=progress)
    robustness = robustness_over_actuator(loop, controllers, cfg.uncertainty_box, points=cfg["robustness"]["points"])
    return comparison, robustness


def _psd_text(comparison, robustness) -> str:
    lines = []
    data = comparison.to_dict()
    for c in data["controllers"]:
        m = c["margins"]
        lines.append(f"{c['name']} (order {c['order']}): modulus margin {m['modulus']:.3f}, phase margin "
                     f"{m['phase_deg']:.1f}°, gain margin {m['gain_db']:.1f} dB, crossover "
                     f"{', '.join(f'{f:.0f}' for f in m['gain_crossovers_hz'])} Hz")
        for case in c["cases"]:
            cells = "  ".join(f"{h['f_hz']:g} Hz {h['psd_db']:.1f} dB" for h in case["harmonics"])
            lines.append(f"  f_rot {case['f_rot_hz']:g} Hz: rms {case['rms_error_um']:.4f} µm, max "
                         f"{case['max_abs_error_um']:.4f} µm; PSD {cells}")
    for r in robustness["controllers"]:
        lines.append(f"{r['name']} over {robustness['n_plants']} actuator plants: "
                     f"{'all stable' if r['all_stable'] else 'UNSTABLE at ' + str(len(r['unstable_points'])) + ' points'}, "
                     f"min modulus margin {r['min_modulus']:.3f}, min phase margin {r['min_phase_deg']:.1f}°")
    return "\n".join(lines)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .outputs import save_figure, write_json

    cfg, loop, source, standard, rs_design, chosen = _focus_setup(args.config, args.controller,
                                                                   procedure=args.procedure)
    _say(f"S-curve {source}; slope {loop.slope_V_per_um:.4g} V/µm at {loop.zero_crossing_um:+.3f} µm; "
         f"fs = {1 / loop.Ts:g} Hz, computation delay {loop.delay} sample(s)")
    if args.procedure in ("startup", "jump"):
        main = _focus_main(cfg, args.procedure, standard, chosen, args.controller is not None)
        result = (_run_startup if args.procedure == "startup" else _run_jump)(cfg, loop, standard, main)
        _say(result.text())
        report = {"procedure": args.procedure, "config": str(args.config), **result.to_dict()}
        if args.json:
            write_json(args.json, report)
        if args.plot:
            save_figure(result.plot(), args.plot)
        return 0
    comparison, robustness = _run_psd(cfg, loop, standard, chosen, progress=_RobustnessProgress("simulating"))
    _say(_psd_text(comparison, robustness))
    report = {"procedure": "psd", "config": str(args.config), **comparison.to_dict(), "robustness": robustness,
              "standard": standard.to_dict(), "designed": rs_design.to_dict() if rs_design else None}
    if args.json:
        write_json(args.json, report)
    if args.plot:
        save_figure(_psd_figure(loop, comparison, cfg["psd"]["f_rot_hz"]), args.plot)
    return 0


def _psd_figure(loop, comparison, f_rots):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from control_design.focus_study import plot_psd, plot_syp

    fig, axes = plt.subplots(1 + len(f_rots), 1, figsize=(8, 4 * (1 + len(f_rots))))
    plot_syp(loop, comparison.controllers, f_rot=f_rots, ax=axes[0])
    for ax, f in zip(axes[1:], f_rots):
        plot_psd(comparison, f, ax=ax)
    fig.tight_layout()
    return fig


def _cmd_case_study(args: argparse.Namespace) -> int:
    import json
    import time
    from pathlib import Path

    from control_design.focus_study import case_study_markdown, plot_psd, plot_sup, plot_syp

    from .outputs import save_figure, write_json, write_text

    t0 = time.perf_counter()
    out = Path(args.out_dir)
    report = Path(args.report) if args.report else out / "dvd_case_study.md"
    for folder in (out, report.parent):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"{folder}: cannot create the output folder ({exc.strerror})") from None
    cfg, loop, source, standard, rs_design, chosen = _focus_setup(args.config, args.controller)
    main = _focus_main(cfg, "startup", standard, chosen, args.controller is not None)
    startup = _run_startup(cfg, loop, standard, main)
    no_disc = _run_startup(cfg, loop, standard, main, present=False)
    fast_rate = 6 * cfg["startup"]["ramp_rate_V_per_s"]
    fast = _run_startup(cfg, loop, standard, main, ramp_rate_V_per_s=fast_rate)
    fast_linear = _run_startup(cfg, loop.linearised(), standard, main, ramp_rate_V_per_s=fast_rate)
    jump = _run_jump(cfg, loop, standard, _focus_main(cfg, "jump", standard, chosen, args.controller is not None))
    comparison, robustness = _run_psd(cfg, loop, standard, chosen, progress=_RobustnessProgress("simulating"))
    f_rots = cfg["psd"]["f_rot_hz"]
    figures = {"fig_3_4_startup.png": startup.plot(), "fig_3_4_startup_fast_ramp.png": fast.plot(),
               "fig_4_2_syp.png": plot_syp(loop, comparison.controllers, f_rot=f_rots),
               "fig_sup.png": plot_sup(loop, comparison.controllers,
                                       bound_db=None if args.controller else cfg["designed"]["sup_max_db"]),
               "fig_jump.png": jump.plot()}
    for k, f in enumerate(f_rots):
        figures[f"fig_4_{3 + k}_psd_{f:g}hz.png"] = plot_psd(comparison, f)
    for name, fig in figures.items():
        save_figure(fig, out / name)
    elapsed = time.perf_counter() - t0
    data = {"config": str(args.config), "scurve": source, "slope_V_per_um": loop.slope_V_per_um,
            "zero_crossing_um": loop.zero_crossing_um, "fs_hz": 1 / loop.Ts, "computation_delay": loop.delay,
            "actuator": loop.actuator.parameters.as_dict(), "standard": standard.to_dict(),
            "designed": rs_design.to_dict() if rs_design else None, "startup": startup.to_dict(),
            "startup_no_disc": no_disc.to_dict(), "startup_fast_ramp": fast.to_dict(),
            "startup_fast_ramp_linear_scurve": fast_linear.to_dict(), "jump": jump.to_dict(),
            "psd": comparison.to_dict(), "robustness": robustness, "figures": sorted(figures),
            "elapsed_s": elapsed}
    write_json(out / "case_study.json", data)
    write_text(report, case_study_markdown(json.loads(json.dumps(data)), figure_dir=_relative(out, report.parent)))
    _say(_psd_text(comparison, robustness))
    _say(startup.text())
    _say(jump.text())
    _say(f"case study written to {out} and {report} in {elapsed:.1f} s")
    return 0


def _relative(target, start) -> str:
    import os

    return os.path.relpath(target, start)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="greybox", description="Grey-box models, closed-loop identification and digital RS control design.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    model = sub.add_parser("model", help="evaluate a model file: sampled matrices, Γ(θ), Γ'θ, poles, zeros, DC gain",
                           description="Evaluate a TOML model file at θ and print its summary.")
    model.add_argument("file", metavar="FILE.toml", help="model file")
    model.add_argument("--theta", nargs="+", metavar="NAME=VALUE", action="extend",
                       help="override parameter values (any parameter, free or fixed)")
    model.add_argument("--json", metavar="OUT", help="write the summary as JSON")
    model.add_argument("--plot", metavar="OUT.png", help="write a Bode magnitude and phase plot")
    model.add_argument("--debug", action="store_true", help="show tracebacks")
    model.set_defaults(func=_cmd_model)

    fit = sub.add_parser(
        "fit-scurve",
        help="fit the astigmatic pick-up model to measured S-curves (IPOPT with exact derivatives)",
        description="Fit the focus-error S-curve model to a CSV file (or, in batch mode, to many files in parallel). "
        "Start values come from the curve; no initial values are needed.",
    )
    fit.add_argument("inputs", nargs="+", metavar="DATA.csv", help="CSV file(s), folder(s) or glob pattern(s)")
    fit.add_argument("--model", choices=("gaussian", "analytical"), default="gaussian",
                     help="Gaussian beam (numerical) or uniform ellipse (closed form); default gaussian")
    fit.add_argument("--free", metavar="P1,P2", help="comma-separated parameters to fit (replaces the default set)")
    fit.add_argument("--fix", nargs="+", action="extend", metavar="NAME=VALUE", help="fix parameters at values")
    fit.add_argument("--starts", type=int, default=4, help="multi-start candidates, 1 to 7 (default 4)")
    fit.add_argument("--hessian", choices=("gauss-newton", "exact"), default="gauss-newton",
                     help="IPOPT Hessian: Gauss–Newton JᵀJ (default) or the exact Hessian")
    fit.add_argument("--dz-unit", choices=("m", "mm", "um", "nm"), help="unit of a column named plain 'dz'")
    fit.add_argument("--json", metavar="OUT", help="write the fit report as JSON")
    fit.add_argument("--plot", metavar="OUT.png", help="plot data, fit, residuals, linear gain and lock-on range")
    fit.add_argument("--sensitivity-plot", metavar="OUT.png", help="plot the feature sensitivities")
    fit.add_argument("--jobs", type=int, default=1, help="parallel processes in batch mode (default 1)")
    fit.add_argument("--out-dir", metavar="DIR", help="batch mode: folder for <file>.json and summary.csv "
                     "(default scurve_fits)")
    fit.add_argument("--plots", action="store_true", help="batch mode: also write <file>.png")
    fit.add_argument("--debug", action="store_true", help="show tracebacks")
    fit.set_defaults(func=_cmd_fit_scurve)

    ide = sub.add_parser("identify", help="closed-loop output-error identification (RLS-2, IGM-1, IGM-2, GM-2)",
                         description="Estimate θ of a grey-box model from closed-loop data (r, y) with a known RS "
                         "controller; θ̂(0) is the model file's values.")
    ide.add_argument("model", metavar="MODEL.toml")
    ide.add_argument("data", metavar="DATA.csv", help="columns r and y (optional u, k, t)")
    ide.add_argument("--controller", required=True, metavar="CTRL", help="TOML [controller] R, S or design JSON")
    ide.add_argument("--algorithm", choices=("rls2", "igm1", "igm2", "gm2", "mimo"), default="rls2",
                     help="mimo: the multivariable RLS (2.30), with a state-space controller [controller] A, B, C, D")
    ide.add_argument("--excitation", choices=("reference", "input"), default="reference")
    ide.add_argument("--theta0", nargs="+", action="extend", metavar="NAME=VALUE", help="override θ̂(0)")
    ide.add_argument("--schedule", choices=("decreasing", "constant", "variable", "constant_trace"),
                     default="variable", help="RLS-2 gain schedule (default variable forgetting)")
    ide.add_argument("--lambda1", type=float, default=0.95, help="forgetting factor λ1 (initial, for variable)")
    ide.add_argument("--lambda0", type=float, default=0.99, help="variable-forgetting rate λ0")
    ide.add_argument("--f0", type=float, default=1000.0, help="F(0) = f0·I")
    ide.add_argument("--alpha", type=float, default=None, help="gradient gain α (IGM/GM)")
    ide.add_argument("--passes", type=int, default=1, help="passes over the data")
    ide.add_argument("--json", metavar="OUT")
    ide.add_argument("--plot", metavar="OUT.png", help="parameter and ε° evolution")
    ide.add_argument("--debug", action="store_true", help="show tracebacks")
    ide.set_defaults(func=_cmd_identify)

    des = sub.add_parser("design", help="design a digital RS controller from a spec file (pole placement, Youla shaping)",
                         description="Pole placement with fixed parts, sensitivity shaping by a convex Youla–Kučera "
                         "program (clarabel), optional reduction, and verification on a fine grid.")
    des.add_argument("spec", metavar="SPEC.toml", help="design spec")
    des.add_argument("--json", metavar="OUT", help="write R, S, P, margins, templates, checks and the Youla report")
    des.add_argument("--plot", metavar="OUT.png", help="plot |S_yp| and |S_up| with their templates")
    des.add_argument("--debug", action="store_true", help="show tracebacks")
    des.set_defaults(func=_cmd_design)

    red = sub.add_parser("reduce", help="balanced truncation of a controller JSON or a state-space .mat/.npz",
                         description="Balanced truncation (discrete or continuous), unstable and marginal parts kept.")
    red.add_argument("input", metavar="INPUT", help="controller .json (R, S, optional HS, HR, Ts) or .mat/.npz "
                     "(A, B, C, optional D and dt or Ts)")
    red.add_argument("--order", type=int, required=True, help="order of the reduced model (nS for a controller)")
    red.add_argument("--json", metavar="OUT", help="write hsv, order, error_bound and hinf_error")
    red.add_argument("--output", metavar="OUT.npz", help="write the reduced A, B, C, D (and dt)")
    red.add_argument("--debug", action="store_true", help="show tracebacks")
    red.set_defaults(func=_cmd_reduce)

    sim = sub.add_parser("simulate", help="DVD focus loop: start-up, focus jump, or e_F PSD of K_RS3 against K_act",
                         description="Simulate the DVD focus loop (actuator sampled exactly, nonlinear S-curve, RS "
                         "controller, DAC, computation delay) from a configuration file such as data/dvd_focus.toml.")
    sim.add_argument("procedure", choices=("startup", "jump", "psd"))
    sim.add_argument("config", metavar="CONFIG.toml", help="focus-loop configuration")
    sim.add_argument("--controller", metavar="CTRL.json", help="use this RS controller (R, S) instead of the designed "
                     "K_RS3 (TOML [controller] or the JSON of greybox design)")
    sim.add_argument("--json", metavar="OUT", help="write the results as JSON")
    sim.add_argument("--plot", metavar="OUT.png", help="FE trace (startup, jump) or |S_yp| and PSD plots (psd)")
    sim.add_argument("--debug", action="store_true", help="show tracebacks")
    sim.set_defaults(func=_cmd_simulate)

    case = sub.add_parser("case-study", help="the DVD focus-loop case study: figures, JSON and a Markdown report",
                          description="Run the whole DVD focus case study (start-up, failure modes, focus jump, PSD "
                          "comparison, robustness) and write the analogues of the seed's Figs. 3.4, 4.2, 4.3 and 4.4.")
    case.add_argument("study", choices=("dvd",))
    case.add_argument("config", metavar="CONFIG.toml", help="focus-loop configuration (data/dvd_focus.toml)")
    case.add_argument("--out-dir", default="dvd_case_study", metavar="DIR", help="folder for figures and JSON")
    case.add_argument("--report", metavar="REPORT.md", help="where to write the Markdown report (default DIR/dvd_case_study.md)")
    case.add_argument("--controller", metavar="CTRL.json", help="use this RS controller instead of the designed K_RS3")
    case.add_argument("--debug", action="store_true", help="show tracebacks")
    case.set_defaults(func=_cmd_case_study)
    return parser


def _version() -> str:
    from . import __version__

    return __version__


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    except InputError as exc:
        _report(exc, debug)
        return 2
    except ComputationError as exc:
        _report(exc, debug)
        return 1
    except KeyboardInterrupt:
        print("greybox: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # argparse's --help into a closed pipe
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # a bug: still one line unless --debug
        _report(exc, debug, prefix="internal error: ")
        return 1


def _report(exc: BaseException, debug: bool, prefix: str = "") -> None:
    if debug:
        traceback.print_exc()
    message = " ".join(str(exc).split()) or type(exc).__name__
    print(f"greybox: error: {prefix}{message}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

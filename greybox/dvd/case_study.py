"""The DVD pick-up from a configuration file: one set-up for either loop, the focus procedures, and the case study.

:func:`setup` reads a pick-up configuration (``data/dvd_pickup.toml``) and builds one loop with its controllers, by one
chain for both: K_act by the standard rule, then (unless a controller file replaces it or the procedure runs the
standard controller) K_RS3 designed against the actuator's uncertainty set. What differs between the loops is one row
of :data:`LOOPS`: how the loop is built (:func:`focus_loop_from_config`: the actuator and the S-curve fitted to a CSV
file or given by parameters; :func:`greybox.dvd.radial_study.radial_loop_from_config`: the tracking actuator and the
push-pull detector), its set-up class, its procedures and its configuration sections. A :class:`FocusSetup` runs the
start-up, the focus jump and the PSD comparison with the configured settings. :func:`run_case_study` runs all of them
plus the failure modes, and the radial part, and returns a :class:`CaseStudy` with its figures, JSON and Markdown
report.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from greybox.errors import InputError
from greybox.rs import RSController, load_controller

from .actuator import load_actuator, uncertainty_set
from .config import PickupConfig, load_pickup_config
from .controllers import RSDesign, StandardDesign, designed_controller, standard_controller
from .focus_loop import FocusLoop
from .optics import SCurveModel, default_parameters
from .procedures import JumpResult, StartupResult, run_jump, run_startup
from .radial_study import (
    RADIAL_FIGURES,
    RADIAL_PROCEDURES,
    RadialCaseStudy,
    RadialSetup,
    radial_loop_from_config,
    run_radial_study,
)
from .report import case_study_markdown
from .study import (
    ControllerComparison,
    compare_psd,
    fair_fight,
    fight_psd,
    fixed_point_study,
    measured_syp,
    plot_measured_syp,
    plot_psd,
    plot_sup,
    plot_syp,
    plot_syp_and_psd,
    robustness_lines,
    robustness_over_actuator,
    summarise_measured,
)

__all__ = ["FocusSetup", "PSDStudy", "CaseStudy", "LoopKind", "LOOPS", "setup", "focus_loop_from_config",
           "run_case_study", "case_study_outputs", "PROCEDURES"]

PROCEDURES = ("startup", "jump", "psd")
MEASURED_COHERENCE = 0.9  # the measured |S_yp| is compared with the model where the coherence exceeds this


@dataclass
class FocusSetup:
    """A configured focus loop with its controllers.

    Attributes
    ----------
    config : PickupConfig
        The parsed configuration.
    loop : FocusLoop
        Actuator, S-curve, DAC and computation delay.
    scurve_source : str
        Where the S-curve came from (the fit's file, residual and IPOPT status, or "given parameters").
    standard : StandardDesign
        K_act and its capture controller.
    designed : RSDesign or None
        K_RS3 when it was designed here.
    chosen : RSController or None
        The controller compared with K_act: K_RS3, or the one read from a controller file.
    from_file : bool
        ``chosen`` came from a controller file.
    warnings : list of str
        From the S-curve fit and the designs.
    """

    config: PickupConfig
    loop: FocusLoop
    scurve_source: str
    standard: StandardDesign
    designed: RSDesign | None
    chosen: RSController | None
    from_file: bool = False
    warnings: list[str] = field(default_factory=list)

    def main_controller(self, procedure: str) -> RSController:
        """The controller that runs ``procedure`` ("startup" or "jump"): the file's or K_RS3 when the configuration
        says ``controller = "designed"``, K_act otherwise."""
        if self.from_file or self.config[f"focus.{procedure}"]["controller"] == "designed":
            return self.chosen
        return self.standard.controller

    def check_stable(self, procedure: str) -> None:
        """Refuse to simulate with a main controller that does not stabilise the linearised loop (the nonlinear run
        would only show it as a failed lock, blamed on the ramp).

        Parameters
        ----------
        procedure : {"startup", "jump"}
            Whose main controller is checked.

        Raises
        ------
        InputError
            When a controller file's controller does not stabilise the loop.
        ComputationError
            When a designed controller does not.
        """
        self.loop.refuse_unstable(self.main_controller(procedure), from_file=self.from_file, what="focus loop")

    def describe(self) -> str:
        """One line: the S-curve, its slope and zero crossing, fs and the computation delay."""
        loop = self.loop
        return (f"S-curve {self.scurve_source}; slope {loop.slope_V_per_um:.4g} V/µm at {loop.zero_crossing_um:+.3f} "
                f"µm; fs = {1 / loop.Ts:g} Hz, computation delay {loop.delay} sample(s)")

    def startup(self, *, loop: FocusLoop | None = None, present: bool | None = None,
                ramp_rate_V_per_s: float | None = None) -> StartupResult:
        """The configured start-up; ``present``, ``ramp_rate_V_per_s`` and ``loop`` override the configuration (the
        failure modes of the case study)."""
        self.check_stable("startup")
        cfg, s = self.config, self.config["focus.startup"]
        disc = cfg.disc(f_rot_hz=s["f_rot_hz"], deviation_um=s["deviation_um"],
                        present=s["disc_present"] if present is None else present)
        sequence = cfg.sequence()
        if ramp_rate_V_per_s is not None:
            sequence = replace(sequence, ramp_rate_V_per_s=ramp_rate_V_per_s)
        return run_startup(self.loop if loop is None else loop, main=self.main_controller("startup"),
                           capture=self.standard.capture, disc=disc, sequence=sequence, duration_s=s["duration_s"],
                           focus_offset_um=s["focus_offset_um"], lock_tolerance_um=s["lock_tolerance_um"],
                           seed=cfg["disc"]["seed"])

    def jump(self) -> JumpResult:
        """The configured focus jump on a dual-layer disc."""
        self.check_stable("jump")
        cfg, j = self.config, self.config["focus.jump"]
        disc = cfg.disc(f_rot_hz=j["f_rot_hz"], deviation_um=j["deviation_um"], layers=2)
        return run_jump(self.loop, main=self.main_controller("jump"), capture=self.standard.capture, disc=disc,
                        sequence=cfg.sequence(), distance_um=j["distance_um"], kick_V=j["kick_V"],
                        jump_at_s=j["jump_at_s"], duration_s=j["duration_s"], fade_s=j["fade_s"],
                        lock_tolerance_um=j["lock_tolerance_um"], seed=cfg["disc"]["seed"])

    def psd(self, progress=None) -> PSDStudy:
        """K_act against the chosen controller: e_F PSD with the worst-case disc at every f_rot, and robustness over
        the actuator's uncertainty box."""
        cfg, p = self.config, self.config["psd"]
        controllers = [self.standard.controller, self.chosen]
        comparison = compare_psd(self.loop, controllers, [cfg.disc(f_rot_hz=f) for f in p["f_rot_hz"]],
                                 duration_s=p["duration_s"], settle_s=p["settle_s"], fade_s=p["fade_s"],
                                 segment_target=p["segment_samples"], seed=cfg["disc"]["seed"],
                                 depth_of_focus_um=cfg["focus"]["depth_of_focus_um"], progress=progress)
        harmonics = [k * f for f in p["f_rot_hz"] for k in range(1, 5)]
        robustness = robustness_over_actuator(self.loop, controllers, cfg.uncertainty_box,
                                              points=cfg["robustness"]["points"], harmonics_hz=harmonics)
        full = [self.designed.full] if self.designed is not None else []
        fixed = fixed_point_study(self.loop, controllers + full, cfg.uncertainty_box,
                                  points=cfg["robustness"]["points"])
        measured = [measured_syp(self.loop, c, seed=cfg["disc"]["seed"]) for c in controllers]
        return PSDStudy(self, comparison, robustness, fixed, measured)


@dataclass
class PSDStudy:
    """The PSD comparison and the robustness table of one :class:`FocusSetup`.

    Attributes
    ----------
    setup : FocusSetup
        The loop and controllers compared.
    comparison : ControllerComparison
        Margins and e_F PSD cases.
    robustness : dict
        Stability and margins over the actuator's uncertainty box.
    fixed_point : list of dict
        Which controllers and forms a 16-bit DSP can run (:func:`greybox.dvd.study.fixed_point_study`).
    measured : list of dict
        |S_yp| measured on the nonlinear loop per controller (:func:`greybox.dvd.study.measured_syp`).
    """

    setup: FocusSetup
    comparison: ControllerComparison
    robustness: dict
    fixed_point: list = field(default_factory=list)
    measured: list = field(default_factory=list)

    def measured_summary(self, coherence_min: float = MEASURED_COHERENCE) -> list[dict]:
        """Per controller: the bins where the coherence exceeds ``coherence_min``, their band and the largest
        |measured − model| there (dB)."""
        return [summarise_measured(m, coherence_min) for m in self.measured]

    def to_dict(self) -> dict:
        """Controllers (margins, rms error, harmonics), robustness, the 16-bit study, the measured |S_yp|, and both
        designs."""
        designed = self.setup.designed
        return {**self.comparison.to_dict(), "robustness": self.robustness, "standard": self.setup.standard.to_dict(),
                "designed": designed.to_dict() if designed else None, "fixed_point": self.fixed_point,
                "measured_syp": self.measured_summary()}

    def text(self) -> str:
        """Margins, PSD at the harmonics and robustness, one line per controller and case."""
        lines = []
        for c in self.comparison.to_dict()["controllers"]:
            m = c["margins"]
            lines.append(f"{c['name']} (order {c['order']}): modulus margin {m['modulus']:.3f}, phase margin "
                         f"{m['phase_deg']:.1f}°, gain margin {m['gain_db']:.1f} dB, crossover "
                         f"{', '.join(f'{f:.0f}' for f in m['gain_crossovers_hz'])} Hz")
            for case in c["cases"]:
                cells = "  ".join(f"{h['f_hz']:g} Hz {h['psd_db']:.1f} dB" for h in case["harmonics"])
                lines.append(f"  f_rot {case['f_rot_hz']:g} Hz: rms {case['rms_error_um']:.4f} µm, max "
                             f"{case['max_abs_error_um']:.4f} µm; PSD {cells}")
        return "\n".join(lines + robustness_lines(self.robustness))

    def plot(self):
        """|S_yp| of both loops above the e_F PSD at each rotation frequency."""
        return plot_syp_and_psd(self.setup.loop, self.comparison, self.setup.config["psd"]["f_rot_hz"])


def focus_loop_from_config(cfg: PickupConfig) -> tuple[FocusLoop, dict, list[str]]:
    """The focus loop of a configuration (its row of :data:`LOOPS`): the actuator of ``[focus]`` sampled at fs with the
    computation delay, the S-curve fitted to ``[focus.scurve] csv`` or given by its parameters, and the DAC limit.

    Parameters
    ----------
    cfg : PickupConfig
        The configuration.

    Returns
    -------
    tuple
        (the loop, ``{"scurve_source": ...}`` for :class:`FocusSetup`, the S-curve fit's warnings).

    Raises
    ------
    InputError
        When the actuator model or the S-curve data is not valid.
    ComputationError
        When the S-curve fit fails.
    """
    lp, sc = cfg["focus"], cfg["focus.scurve"]
    actuator = load_actuator(cfg.actuator_path, Ts=cfg.Ts, delay=cfg["sampling"]["computation_delay"],
                             theta=lp["actuator_theta"] or None)
    warnings: list[str] = []
    if cfg.scurve_csv is not None:
        from .scurve_fit import fit_scurve
        from .scurve_io import read_scurve_csv

        fit = fit_scurve(read_scurve_csv(cfg.scurve_csv, dz_unit=sc["dz_unit"]), model=sc["model"])
        warnings += fit.warnings
        scurve = SCurveModel(fit.kind, fit.parameters)
        source = f"fitted to {cfg.scurve_csv} ({fit.kind}, rms residual {fit.rms_residual:.3g} V, IPOPT {fit.status})"
    else:
        names = set(default_parameters(sc["model"]).names)
        for key in sc["parameters"]:
            if key not in names:
                raise InputError(f"{cfg.source}: [focus.scurve] parameters: unknown S-curve parameter {key!r}")
        scurve = SCurveModel(sc["model"], default_parameters(sc["model"]).with_values(sc["parameters"]))
        source = f"given parameters ({sc['model']})"
    loop = FocusLoop(actuator, scurve, lp["dac_limit_V"], scurve_table=sc["evaluation"] == "table")
    return loop, {"scurve_source": source}, warnings


@dataclass(frozen=True)
class LoopKind:
    """One loop's row of the set-up table :data:`LOOPS`.

    Attributes
    ----------
    name : {"focus", "radial"}
        The loop.
    build : callable
        ``build(config) -> (loop, extra setup fields, warnings)``: the actuator and the detector of the loop.
    setup : type
        The set-up class (:class:`FocusSetup`, :class:`~greybox.dvd.radial_study.RadialSetup`).
    procedures : tuple of str
        What it runs; the last one, its PSD study, designs K_RS3 always.
    controller_sections : dict
        Procedure → the configuration section whose ``controller`` key chooses "designed" or "standard".
    standard, designed : str
        The configuration sections of K_act's rule and of K_RS3's design.
    """

    name: str
    build: Callable
    setup: type
    procedures: tuple
    controller_sections: dict
    standard: str
    designed: str

    def make(self, cfg: PickupConfig, controller_path: str | Path | None = None, *, procedure: str | None = None,
             progress: Callable | None = None) -> FocusSetup | RadialSetup:
        """The set-up of this loop from a configuration already read (:func:`setup` documents the arguments)."""
        procedure = self.procedures[-1] if procedure is None else procedure
        if procedure not in self.procedures:
            raise InputError(f"procedure must be one of {', '.join(self.procedures)}, got {procedure!r}")
        loop, extra, warnings = self.build(cfg)
        A, B, d = loop.design_plant()
        standard = standard_controller(A, B, d, loop.Ts, **cfg[self.standard])
        designed, chosen = None, None
        if controller_path is not None:
            chosen = load_controller(controller_path, Ts=loop.Ts)
        elif procedure == self.procedures[-1] or cfg[self.controller_sections[procedure]]["controller"] == "designed":
            thetas = uncertainty_set(loop.actuator, cfg.uncertainty_box, points=cfg["robustness"]["points"])
            designed = designed_controller(A, B, d, loop.Ts, standard.controller,
                                           check_plants=[loop.design_plant(t) for t in thetas[1:]],
                                           progress=progress, **cfg[self.designed])
            warnings = warnings + designed.warnings
            chosen = designed.controller
        return self.setup(config=cfg, loop=loop, standard=standard, designed=designed, chosen=chosen,
                          from_file=controller_path is not None, warnings=warnings, **extra)


#: The per-loop table of :func:`setup`: what differs between the focus and the radial loop's set-ups.
LOOPS = {
    "focus": LoopKind("focus", focus_loop_from_config, FocusSetup, PROCEDURES,
                      {"startup": "focus.startup", "jump": "focus.jump"}, "focus.standard", "focus.designed"),
    "radial": LoopKind("radial", radial_loop_from_config, RadialSetup, RADIAL_PROCEDURES,
                       {"track-capture": "radial.capture", "track-jump": "radial.jump"}, "radial.standard",
                       "radial.designed"),
}


def setup(config: str | Path | PickupConfig, loop: str = "focus", controller_path: str | Path | None = None, *,
          procedure: str | None = None, progress: Callable | None = None) -> FocusSetup | RadialSetup:
    """Read a pick-up configuration and build one loop and its controllers: K_act by the standard rule, then K_RS3
    designed against the actuator's uncertainty box, or the controller of a file instead.

    K_RS3 is designed unless a controller file replaces it or ``procedure`` runs the standard controller
    (its section's ``controller = "standard"``).

    Parameters
    ----------
    config : str, Path or PickupConfig
        The configuration (TOML; ``data/dvd_pickup.toml`` documents every key), or one already read.
    loop : {"focus", "radial"}
        Which loop (a row of :data:`LOOPS`).
    controller_path : str or Path, optional
        An RS controller file (TOML ``[controller] R, S`` or design JSON) to use instead of K_RS3; a file at another
        Ts is refused.
    procedure : str, optional
        What will be run (one of the loop's ``procedures``; default its PSD study).
    progress : callable, optional
        ``progress(iteration, max_iterations)`` of K_RS3's margin iterations.

    Returns
    -------
    FocusSetup or RadialSetup

    Raises
    ------
    InputError
        When the loop or procedure is unknown, or the configuration, an actuator model, the S-curve data or the
        controller file is not valid.
    ComputationError
        When the S-curve fit or a controller design fails.
    """
    if loop not in LOOPS:
        raise InputError(f"loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    cfg = config if isinstance(config, PickupConfig) else load_pickup_config(config)
    return LOOPS[loop].make(cfg, controller_path, procedure=procedure, progress=progress)


@dataclass
class CaseStudy:
    """Everything the case study computed, its figures and its report.

    Attributes
    ----------
    setup : FocusSetup
        The configured loop and controllers.
    startup, startup_no_disc, startup_fast_ramp, startup_fast_ramp_linear : StartupResult
        The nominal start-up and the three failure modes (no disc; a ramp six times faster; the same with the
        S-curve replaced by its slope).
    jump : JumpResult
        The focus jump.
    psd : PSDStudy
        The PSD comparison and robustness.
    elapsed_s : float
        Wall time of the whole study.
    fair_fight : dict or None
        K_act, K_act_best, K_RS3 and its refinements under the same constraints
        (:func:`greybox.dvd.study.fair_fight`; None when K_RS3 came from a file).
    radial : RadialCaseStudy or None
        The radial loop's part (:func:`greybox.dvd.radial_study.run_radial_study`), when ``[radial] actuator`` is
        configured.
    """

    setup: FocusSetup
    startup: StartupResult
    startup_no_disc: StartupResult
    startup_fast_ramp: StartupResult
    startup_fast_ramp_linear: StartupResult
    jump: JumpResult
    psd: PSDStudy
    elapsed_s: float
    fair_fight: dict | None = None
    radial: RadialCaseStudy | None = None

    def figures(self) -> dict:
        """File name → matplotlib figure: the analogues of seed Figs. 3.4, 4.2, 4.3 and 4.4, |S_up| and the jump."""
        loop, comparison = self.setup.loop, self.psd.comparison
        f_rots = self.setup.config["psd"]["f_rot_hz"]
        bound = None if self.setup.from_file else self.setup.config["focus.designed"]["sup_max_db"]
        figures = {"fig_3_4_startup.png": self.startup.plot(), "fig_3_4_startup_fast_ramp.png": self.startup_fast_ramp.plot(),
                   "fig_4_2_syp.png": plot_syp(loop, comparison.controllers, f_rot=f_rots),
                   "fig_4_2_measured_syp.png": plot_measured_syp(self.psd.measured, coherence_min=MEASURED_COHERENCE),
                   "fig_sup.png": plot_sup(loop, comparison.controllers, bound_db=bound),
                   "fig_jump.png": self.jump.plot()}
        band = None if self.setup.from_file else self.setup.config["focus.designed"]["band_hz"]
        for k, f in enumerate(f_rots):
            figures[f"fig_4_{3 + k}_psd_{f:g}hz.png"] = plot_psd(comparison, f, band_hz=band)
        if self.radial is not None:
            figures.update(self.radial.figures())
        return figures

    def figure_names(self) -> list[str]:
        """The file names of :meth:`figures`, without drawing them."""
        return _figure_names(self.setup.config)

    def to_dict(self) -> dict:
        """The data of ``case_study.json``."""
        s, loop = self.setup, self.setup.loop
        return {"config": s.config.source, "scurve": s.scurve_source, "slope_V_per_um": loop.slope_V_per_um,
                "zero_crossing_um": loop.zero_crossing_um, "fs_hz": 1 / loop.Ts, "computation_delay": loop.delay,
                "actuator": loop.actuator.parameters.as_dict(), "standard": s.standard.to_dict(),
                "designed": s.designed.to_dict() if s.designed else None, "startup": self.startup.to_dict(),
                "startup_no_disc": self.startup_no_disc.to_dict(), "startup_fast_ramp": self.startup_fast_ramp.to_dict(),
                "startup_fast_ramp_linear_scurve": self.startup_fast_ramp_linear.to_dict(), "jump": self.jump.to_dict(),
                "psd": self.psd.comparison.to_dict(), "robustness": self.psd.robustness,
                "fixed_point": self.psd.fixed_point, "measured_syp": self.psd.measured_summary(),
                "fair_fight": self.fair_fight, "radial": self.radial.to_dict() if self.radial else None,
                "figures": self.figure_names(), "elapsed_s": self.elapsed_s}

    def markdown(self, *, figure_dir: str = ".") -> str:
        """The Markdown report (``docs/dvd_case_study.md``), figures linked relative to ``figure_dir``."""
        return case_study_markdown(json.loads(json.dumps(self.to_dict())), figure_dir=figure_dir)

    def text(self) -> str:
        """PSD comparison, start-up and jump summaries."""
        return "\n".join([self.psd.text(), self.startup.text(), self.jump.text()]
                         + ([self.radial.text()] if self.radial is not None else []))


def _figure_names(cfg: PickupConfig) -> list[str]:
    names = ["fig_3_4_startup.png", "fig_3_4_startup_fast_ramp.png", "fig_4_2_syp.png", "fig_4_2_measured_syp.png",
             "fig_sup.png",
             "fig_jump.png"] + [f"fig_4_{3 + k}_psd_{f:g}hz.png" for k, f in enumerate(cfg["psd"]["f_rot_hz"])]
    if cfg["radial"]["actuator"] is not None:
        names += list(RADIAL_FIGURES)
    return sorted(names)


def case_study_outputs(config_path: str | Path) -> list[str]:
    """The file names the case study writes into its output folder: its figures and ``case_study.json``.

    Parameters
    ----------
    config_path : str or Path
        The focus configuration.

    Returns
    -------
    list of str

    Raises
    ------
    InputError
        When the configuration is not valid.
    """
    return [*_figure_names(load_pickup_config(config_path)), "case_study.json"]


def run_case_study(config_path: str | Path, controller_path: str | Path | None = None, *,
                   progress: Callable | None = None) -> CaseStudy:
    """The whole DVD case study: start-up, failure modes, focus jump, PSD comparison, robustness and the fair
    fight of the focus loop; with ``[radial] actuator`` configured, the radial loop's design, track capture, track
    jump, TE PSD and fair fight (:func:`greybox.dvd.radial_study.run_radial_study`; a controller file replaces the
    focus K_RS3 only).

    Parameters
    ----------
    config_path : str or Path
        The focus configuration.
    controller_path : str or Path, optional
        A controller file to use instead of the designed K_RS3.
    progress : callable, optional
        ``progress(done, total, row)`` while the PSD simulations run.

    Returns
    -------
    CaseStudy

    Raises
    ------
    InputError
        As :func:`setup`.
    ComputationError
        When a design or the S-curve fit fails.
    """
    t0 = time.perf_counter()
    config = load_pickup_config(config_path)
    setup = LOOPS["focus"].make(config, controller_path)
    fast_rate = 6 * setup.config["focus.startup"]["ramp_rate_V_per_s"]
    startup = setup.startup()
    no_disc = setup.startup(present=False)
    fast = setup.startup(ramp_rate_V_per_s=fast_rate)
    fast_linear = setup.startup(loop=setup.loop.linearised(), ramp_rate_V_per_s=fast_rate)
    jump = setup.jump()
    psd = setup.psd(progress=progress)
    fight = None
    if setup.designed is not None:
        cfg = setup.config
        fight = fair_fight(setup.loop, setup.standard, setup.designed, cfg.uncertainty_box,
                           points=cfg["robustness"]["points"], f_rot_hz=cfg["psd"]["f_rot_hz"],
                           modulus_min=cfg["focus.designed"]["modulus_margin"],
                           box_modulus_min=cfg["focus.designed"]["robust_modulus_margin"])
        p = cfg["psd"]
        fight_psd(setup.loop, fight, [cfg.disc(f_rot_hz=f) for f in p["f_rot_hz"]], duration_s=p["duration_s"],
                  settle_s=p["settle_s"], fade_s=p["fade_s"], segment_target=p["segment_samples"],
                  seed=cfg["disc"]["seed"])
    radial = run_radial_study(LOOPS["radial"].make(config)) if config["radial"]["actuator"] is not None else None
    return CaseStudy(setup, startup, no_disc, fast, fast_linear, jump, psd, elapsed_s=time.perf_counter() - t0,
                     fair_fight=fight, radial=radial)


"""The DVD radial (tracking) loop from a configuration file: its loop, set-up, track capture, track jump and PSD study.

:func:`radial_loop_from_config` builds the loop from the ``[radial]`` section of a pick-up configuration (the tracking
actuator sampled at fs, the push-pull detector, the DAC limit); :func:`greybox.dvd.case_study.setup` with
``loop="radial"`` designs its controllers with the focus loop's chain: K_act by the same rule (``[radial.standard]``)
and K_RS3 by Youla shaping and reduction against the actuator's uncertainty box (``[radial.designed]``,
``[robustness]``), unless a controller file replaces it. :class:`RadialSetup` runs the track capture, the multi-track
jump and the PSD comparison (TE PSD at f_rot and its harmonics with the worst-case eccentric disc, robustness over the
box), with the same JSON conventions as focus.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from greybox.rs import RSController

from .actuator import load_actuator
from .config import PickupConfig
from .controllers import RSDesign, StandardDesign
from .procedures import TrackCaptureResult, TrackJumpResult, run_track_capture, run_track_jump
from .radial_loop import LOCKED, PushPull, RadialLoop, RadialSequence
from .study import (
    ControllerComparison,
    compare_psd,
    fair_fight,
    fight_psd,
    plot_syp_and_psd,
    robustness_lines,
    robustness_over_actuator,
)

__all__ = ["RadialSetup", "RadialPSDStudy", "RadialCaseStudy", "radial_loop_from_config", "run_radial_study",
           "RADIAL_PROCEDURES", "RADIAL_FIGURES"]

RADIAL_PROCEDURES = ("track-capture", "track-jump", "radial-psd")
_SECTION = {"track-capture": "radial.capture", "track-jump": "radial.jump"}


@dataclass
class RadialSetup:
    """A configured radial loop with its controllers.

    Attributes
    ----------
    config : PickupConfig
        The parsed configuration.
    loop : RadialLoop
        Tracking actuator, push-pull detector and DAC.
    standard : StandardDesign
        K_act and its capture controller.
    designed : RSDesign or None
        K_RS3 when it was designed here.
    chosen : RSController or None
        The controller compared with K_act: K_RS3, or the one read from a controller file.
    from_file : bool
        ``chosen`` came from a controller file.
    warnings : list of str
        From the designs.
    """

    config: PickupConfig
    loop: RadialLoop
    standard: StandardDesign
    designed: RSDesign | None
    chosen: RSController | None
    from_file: bool = False
    warnings: list[str] = field(default_factory=list)

    def main_controller(self, procedure: str) -> RSController:
        """The controller that runs ``procedure`` ("track-capture" or "track-jump")."""
        if self.from_file or self.config[_SECTION[procedure]]["controller"] == "designed":
            return self.chosen
        return self.standard.controller

    def describe(self) -> str:
        """One line: the detector, its slope, fs and the computation delay."""
        det, loop = self.loop.detector, self.loop
        return (f"push-pull TE, track pitch {det.pitch_um:g} µm, slope {loop.slope_V_per_um:.4g} V/µm at a track "
                f"centre; fs = {1 / loop.Ts:g} Hz, computation delay {loop.delay} sample(s)")

    def _sequence(self, section: dict) -> RadialSequence:
        return RadialSequence(max_crossing_speed_um_per_s=section["max_crossing_speed_um_per_s"],
                              integrator_delay_s=self.config["radial.capture"]["integrator_delay_s"],
                              max_jump_speed_um_per_s=self.config["radial.jump"]["max_jump_speed_um_per_s"])

    def capture(self) -> TrackCaptureResult:
        """The configured track capture: loop open, lens at rest, the eccentric disc turning."""
        main = self.main_controller("track-capture")
        self.loop.refuse_unstable(main, from_file=self.from_file, what="radial loop")
        c = self.config["radial.capture"]
        return run_track_capture(self.loop, main=main, capture=self.standard.capture,
                                 disc=self.config.disc(f_rot_hz=c["f_rot_hz"]), sequence=self._sequence(c),
                                 duration_s=c["duration_s"], lock_tolerance_um=c["lock_tolerance_um"],
                                 seed=self.config["disc"]["seed"])

    def jump(self) -> TrackJumpResult:
        """The configured multi-track jump."""
        main = self.main_controller("track-jump")
        self.loop.refuse_unstable(main, from_file=self.from_file, what="radial loop")
        j = self.config["radial.jump"]
        return run_track_jump(self.loop, main=main, capture=self.standard.capture,
                              disc=self.config.disc(f_rot_hz=j["f_rot_hz"]), sequence=self._sequence(j),
                              tracks=int(j["tracks"]), kick_V=j["kick_V"], jump_at_s=j["jump_at_s"],
                              duration_s=j["duration_s"], fade_s=j["fade_s"],
                              lock_tolerance_um=j["lock_tolerance_um"],
                              feedforward=j["eccentricity_feedforward"], seed=self.config["disc"]["seed"])

    def psd(self, progress: Callable | None = None) -> RadialPSDStudy:
        """K_act against the chosen controller: TE PSD with the eccentric disc at every f_rot of ``[psd]``, and
        robustness (margins, |S_yp| at the harmonics) over the actuator's uncertainty box."""
        cfg, p = self.config, self.config["psd"]
        controllers = [self.standard.controller, self.chosen]
        comparison = compare_psd(self.loop, controllers, [cfg.disc(f_rot_hz=f) for f in p["f_rot_hz"]],
                                 duration_s=p["duration_s"], settle_s=p["settle_s"], fade_s=p["fade_s"],
                                 segment_target=p["segment_samples"], seed=cfg["disc"]["seed"],
                                 tracking_tolerance_um=cfg["radial"]["tracking_tolerance_um"], progress=progress)
        harmonics = [k * f for f in p["f_rot_hz"] for k in range(1, 5)]
        robustness = robustness_over_actuator(self.loop, controllers, cfg.uncertainty_box,
                                              points=cfg["robustness"]["points"], harmonics_hz=harmonics)
        return RadialPSDStudy(self, comparison, robustness)

    def fair_fight(self) -> dict | None:
        """K_act, K_act_best, K_RS3 and its refinements under the same constraints
        (:func:`greybox.dvd.study.fair_fight`), each also run in the nonlinear loop with the eccentric disc
        (:func:`greybox.dvd.study.fight_psd`); None when K_RS3 came from a file."""
        if self.designed is None:
            return None
        cfg, p = self.config, self.config["psd"]
        fight = fair_fight(self.loop, self.standard, self.designed, cfg.uncertainty_box,
                           points=cfg["robustness"]["points"], f_rot_hz=p["f_rot_hz"],
                           modulus_min=cfg["radial.designed"]["modulus_margin"],
                           box_modulus_min=cfg["radial.designed"]["robust_modulus_margin"])
        return fight_psd(self.loop, fight, [cfg.disc(f_rot_hz=f) for f in p["f_rot_hz"]], duration_s=p["duration_s"],
                         settle_s=p["settle_s"], fade_s=p["fade_s"], segment_target=p["segment_samples"],
                         seed=cfg["disc"]["seed"])


@dataclass
class RadialPSDStudy:
    """The radial PSD comparison and robustness of one :class:`RadialSetup`.

    Attributes
    ----------
    setup : RadialSetup
        The loop and controllers compared.
    comparison : ControllerComparison
        Margins and TE PSD cases, judged against the tracking tolerance.
    robustness : dict
        Stability, margins and |S_yp| at the harmonics over the actuator's uncertainty box.
    """

    setup: RadialSetup
    comparison: ControllerComparison
    robustness: dict

    def to_dict(self) -> dict:
        """Controllers (margins, rms and max tracking error, harmonics), robustness and both designs."""
        out = self.comparison.to_dict()
        designed = self.setup.designed
        return {**out, "robustness": self.robustness, "standard": self.setup.standard.to_dict(),
                "designed": designed.to_dict() if designed else None}

    def text(self) -> str:
        """Margins, tracking error, TE PSD at the harmonics and robustness, one line per controller and case."""
        lines = []
        tol = self.comparison.tolerance_um
        for c in self.to_dict()["controllers"]:
            m = c["margins"]
            lines.append(f"{c['name']} (order {c['order']}): modulus margin {m['modulus']:.3f}, phase margin "
                         f"{m['phase_deg']:.1f}°, gain margin {m['gain_db']:.1f} dB")
            for case in c["cases"]:
                cells = "  ".join(f"{h['f_hz']:g} Hz {h['psd_db']:.1f} dB" for h in case["harmonics"])
                verdict = "within" if case["max_abs_error_um"] <= tol else "OUTSIDE"
                lines.append(f"  f_rot {case['f_rot_hz']:g} Hz: tracking error rms {case['rms_error_um'] * 1e3:.2f} "
                             f"nm, max {case['max_abs_error_um'] * 1e3:.2f} nm ({verdict} ±{tol * 1e3:g} nm); "
                             f"TE PSD {cells}")
        return "\n".join(lines + robustness_lines(self.robustness))

    def plot(self):
        """|S_yp| of both radial loops above the TE PSD at each rotation frequency."""
        band = None if self.setup.from_file else self.setup.config["radial.designed"]["band_hz"]
        return plot_syp_and_psd(self.setup.loop, self.comparison, self.setup.config["psd"]["f_rot_hz"], band_hz=band,
                                signal="TE", title="Output sensitivity of the radial loop")


def radial_loop_from_config(cfg: PickupConfig) -> tuple[RadialLoop, dict, list[str]]:
    """The radial loop of a configuration (its row of :data:`greybox.dvd.case_study.LOOPS`): the tracking actuator
    of ``[radial] actuator`` sampled at fs with the computation delay, the push-pull detector and the DAC limit.

    Parameters
    ----------
    cfg : PickupConfig
        The configuration.

    Returns
    -------
    tuple
        (the loop, no extra fields of :class:`RadialSetup`, no warnings).

    Raises
    ------
    InputError
        When the actuator model is missing or not valid.
    """
    rad = cfg["radial"]
    actuator = load_actuator(cfg.radial_actuator_path, Ts=cfg.Ts, delay=cfg["sampling"]["computation_delay"],
                             theta=rad["actuator_theta"] or None)
    detector = PushPull(pitch_um=rad["track_pitch_um"], amplitude_V=rad["te_amplitude_V"],
                        on_track_modulation=rad["on_track_modulation"], noise_rms_V=rad["te_noise_rms_V"])
    return RadialLoop(actuator, detector, rad["dac_limit_V"]), {}, []


RADIAL_FIGURES = ("fig_radial_capture.png", "fig_radial_jump.png", "fig_radial_psd.png")


@dataclass
class RadialCaseStudy:
    """The radial part of the case study: capture, jump, PSD study and the fair fight.

    Attributes
    ----------
    setup : RadialSetup
        The loop and controllers.
    capture : TrackCaptureResult
        The configured track capture.
    jump : TrackJumpResult
        The configured multi-track jump.
    psd : RadialPSDStudy
        K_act against K_RS3: TE PSD and robustness.
    fair_fight : dict or None
        K_act, K_act_best, K_RS3 and its refinements under the same constraints.
    """

    setup: RadialSetup
    capture: TrackCaptureResult
    jump: TrackJumpResult
    psd: RadialPSDStudy
    fair_fight: dict | None

    def figures(self) -> dict:
        """File name → figure: the capture and jump traces (the jump's re-lock marked, :func:`mark_relock`), |S_yp|
        over the TE PSD."""
        j = self.setup.config["radial.jump"]
        jump = mark_relock(self.jump.plot(), self.jump, command_s=j["jump_at_s"], tolerance_um=j["lock_tolerance_um"])
        return dict(zip(RADIAL_FIGURES, (self.capture.plot(), jump, self.psd.plot())))

    def to_dict(self) -> dict:
        """The radial part of ``case_study.json``."""
        s, loop = self.setup, self.setup.loop
        det = loop.detector
        return {"actuator": loop.actuator.parameters.as_dict(), "slope_V_per_um": loop.slope_V_per_um,
                "track_pitch_um": det.pitch_um, "te_amplitude_V": det.amplitude_V,
                "te_noise_rms_V": det.noise_rms_V, "tracking_tolerance_um": s.config["radial"]["tracking_tolerance_um"],
                "eccentricity_um": s.config["disc"]["eccentricity_um"],
                "eccentricity_harmonics": s.config["disc"]["eccentricity_harmonics"],
                "capture": self.capture.to_dict(), "jump": self.jump.to_dict(), "psd": self.psd.to_dict(),
                "fair_fight": self.fair_fight}

    def text(self) -> str:
        """The PSD comparison, the capture and the jump."""
        return "\n".join(["radial loop:", self.psd.text(), self.capture.text(), self.jump.text()])


def mark_relock(fig, jump: TrackJumpResult, *, command_s: float, tolerance_um: float):
    """Mark on a track jump's trace (:meth:`TrackJumpResult.plot`) the moments the text reports, with one definition:
    the command, the re-lock (``jump_time_s`` after it: the loop closed, on the target track and within
    ± ``tolerance_um`` of its centre to the end) and the later switch of the sequencer's mode to ``locked`` (the main
    controller on, after the capture controller's ``integrator_delay``).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The trace: TE/OT, tracking error, u and mode panels.
    jump : TrackJumpResult
        The jump.
    command_s : float
        When the jump was commanded (seconds from the start of the run).
    tolerance_um : float
        The re-lock tolerance.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``, marked.
    """
    import numpy as np

    axes = fig.axes[:1] + [a for a in fig.axes[1:] if a.get_ylabel() in ("tracking error (nm)", "u (V)")]
    mode_axes = [a for a in fig.axes if a.get_yticklabels() and a.get_yticklabels()[-1].get_text() == "reclose"]
    axes += mode_axes
    r = jump.signals
    on = r.mode == LOCKED
    on[r.t < command_s] = False
    off = np.nonzero(~on)[0]
    main_s = float(r.t[off[-1] + 1]) if on[-1] and off.size and off[-1] + 1 < r.t.size else None
    marks = [(command_s, "k", ":", "jump command")]
    if jump.relocked:
        marks.append((command_s + jump.jump_time_s, "C3", "--",
                      f"re-lock time, {jump.jump_time_s * 1e3:.2f} ms after the command:\nloop closed on track "
                      f"{jump.landed:+d} within ±{tolerance_um * 1e3:g} nm"))
    if main_s is not None:
        marks.append((main_s, "C2", "-.", f"mode 'locked', {(main_s - command_s) * 1e3:.2f} ms after the "
                                          "command:\nmain controller on"))
    handles = []
    for when, colour, ls, label in marks:
        for ax in axes:
            line = ax.axvline(when * 1e3, color=colour, ls=ls, lw=1.0, label=label)
        handles.append(line)
    if mode_axes:
        mode_axes[0].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7,
                            borderaxespad=0.0)
        fig.set_size_inches(11, fig.get_size_inches()[1])
        fig.tight_layout()
    return fig


def run_radial_study(setup: RadialSetup) -> RadialCaseStudy:
    """The radial loop's part of the case study: track capture, jump, PSD study and fair fight.

    Parameters
    ----------
    setup : RadialSetup
        The radial loop and its controllers (:func:`greybox.dvd.case_study.setup` with ``loop="radial"``).

    Returns
    -------
    RadialCaseStudy

    Raises
    ------
    ComputationError
        When a design of the fair fight fails.
    """
    return RadialCaseStudy(setup, setup.capture(), setup.jump(), setup.psd(), setup.fair_fight())

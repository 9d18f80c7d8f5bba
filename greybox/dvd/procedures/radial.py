r"""Track capture and multi-track jumps of the DVD radial loop, and how their outcome is judged.

Track capture: the loop is open and the lens at rest while the eccentric disc turns; the sequencer of
:mod:`greybox.dvd.radial_loop` closes at the first slow on-track crossing (a TE zero crossing with OT > 1, the
tracks passing at most at ``max_crossing_speed``). Track jump: from lock, a kick to half-way (counted on the TE zero
crossings) or to the jump speed, a speed-held coast, a brake, and a re-close at the next on-track crossing; the
eccentricity table (:func:`eccentricity_table`) drives the actuator while the loop is open.

The verdicts are read off the signals with the focus loop's definitions
(:meth:`~greybox.dvd.loop_engine.LoopSignals.settled_from`, :meth:`~greybox.dvd.loop_engine.LoopSignals.residual`):
which track the spot ends on, how many tracks it slipped after closing, the settling time within a tolerance of the
track centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from greybox.errors import InputError
from greybox.rs import RSController

from ..disc import Disc
from ..loop_engine import run_samples, smooth_start
from ..radial_loop import BRAKE, CAPTURE, COAST, KICK, MAX_TRACKS, RADIAL_MODES, RadialLoop, RadialResult, RadialSequence

__all__ = ["TrackCaptureResult", "TrackJumpResult", "run_track_capture", "run_track_jump", "eccentricity_table",
           "plot_radial_trace"]


@dataclass
class TrackCaptureResult:
    """A track capture judged from its signals.

    Attributes
    ----------
    locked : bool
        Ends locked on one track, within the tolerance of its centre from ``lock_time_s`` on.
    close_time_s : float or None
        When the loop closed.
    crossing_speed_um_per_s : float or None
        The true track crossing speed |dδ/dt| at closing.
    slipped_tracks : int or None
        Tracks slipped between closing and the end (0: captured the track it closed on).
    lock_time_s : float or None
        When the tracking error settled.
    residual_rms_um, max_abs_error_um : float or None
        The tracking error over the last ``residual_window_s``.
    failure : str or None
        Why it did not lock.
    signals : RadialResult
        The run.
    controller : str
        The main controller's name.
    settings : dict
        What was run.
    """

    locked: bool
    close_time_s: float | None
    crossing_speed_um_per_s: float | None
    slipped_tracks: int | None
    lock_time_s: float | None
    residual_rms_um: float | None
    max_abs_error_um: float | None
    failure: str | None
    signals: RadialResult
    controller: str
    settings: dict

    def to_dict(self) -> dict:
        """The verdict and its figures, JSON-ready (no signals).

        """
        return {"locked": self.locked, "close_time_s": self.close_time_s,
                "crossing_speed_um_per_s": self.crossing_speed_um_per_s, "slipped_tracks": self.slipped_tracks,
                "lock_time_s": self.lock_time_s, "residual_rms_um": self.residual_rms_um,
                "max_abs_error_um": self.max_abs_error_um, "failure": self.failure, "controller": self.controller,
                "settings": self.settings}

    def text(self) -> str:
        """One or two lines: the verdict, or why it failed.

        """
        if self.close_time_s is None:
            return f"track capture ({self.controller}): FAILED — {self.failure}"
        head = (f"closed at {self.close_time_s * 1e3:.2f} ms, crossing the tracks at "
                f"{self.crossing_speed_um_per_s / 1e3:.2f} mm/s; slipped {self.slipped_tracks} track(s)")
        if not self.locked:
            return f"track capture ({self.controller}): FAILED — {self.failure}\n  {head}"
        return (f"track capture ({self.controller}): locked at {self.lock_time_s * 1e3:.2f} ms; {head}\n"
                f"  tracking error rms {self.residual_rms_um * 1e3:.2f} nm, max {self.max_abs_error_um * 1e3:.2f} nm")

    def plot(self):
        """TE, OT, the tracking error and the mode (:func:`plot_radial_trace`).

        """
        return _plot_around(self.signals, CAPTURE, 3e-3, f"track capture, {self.controller}", "the closing")


def _speed_at(result: RadialResult, k: int) -> float:
    d = result.offset_um
    lo, hi = max(k - 2, 0), min(k + 2, d.size - 1)
    return float(abs(d[hi] - d[lo]) / ((hi - lo) * result.Ts)) if hi > lo else 0.0


def run_track_capture(loop: RadialLoop, *, main: RSController, capture: RSController, disc: Disc,
                      sequence: RadialSequence, duration_s: float = 0.1, lock_tolerance_um: float = 0.05,
                      residual_window_s: float = 0.02, seed: int = 0) -> TrackCaptureResult:
    """Start with the loop open and the lens at rest while the eccentric disc turns; close at the first slow
    on-track crossing and judge the capture.

    Parameters
    ----------
    loop : RadialLoop
        The loop.
    main, capture : RSController
        The main controller and the capture controller.
    disc : Disc
        The disc (its eccentricity moves the tracks).
    sequence : RadialSequence
        The crossing-speed threshold and the integrator delay.
    duration_s : float
        Simulated time.
    lock_tolerance_um : float
        How close to the track centre counts as locked.
    residual_window_s : float
        The window at the end for the residual tracking error.
    seed : int
        The noise seed.

    Returns
    -------
    TrackCaptureResult

    Raises
    ------
    InputError
        When the run is shorter than 10 samples.
    """
    n, t = run_samples(duration_s, loop.Ts, "track capture")
    result = loop.simulate(disc.radial_deviation(t), main=main, capture=capture, sequence=sequence, start="open",
                           noise=loop.detector.noise(n, seed=seed))
    k_close = result.first(CAPTURE)
    settings = {"max_crossing_speed_um_per_s": sequence.max_crossing_speed_um_per_s,
                "integrator_delay_s": sequence.integrator_delay_s, "duration_s": duration_s,
                "lock_tolerance_um": lock_tolerance_um, "f_rot_hz": disc.f_rot_hz,
                "eccentricity_um": disc.eccentricity_um}
    if k_close is None:
        peak = float(np.max(np.abs(np.diff(result.offset_um)))) / loop.Ts
        return TrackCaptureResult(False, None, None, None, None, None, None,
                                  f"the loop never closed: no on-track crossing slower than "
                                  f"{sequence.max_crossing_speed_um_per_s / 1e3:g} mm/s in {duration_s:g} s (the "
                                  f"tracks passed at up to {peak / 1e3:.2f} mm/s)", result, main.name, settings)
    slipped = int(np.max(np.abs(result.track[k_close:] - result.track[k_close])))
    k = result.settled_from(lock_tolerance_um, after=k_close)
    locked, rms, worst = result.verdict(k, residual_window_s)
    failure = None
    if not locked:
        failure = (f"closed but did not settle within ±{lock_tolerance_um * 1e3:g} nm of a track centre by the end "
                   f"(final mode {RADIAL_MODES[int(result.mode[-1])]}, {slipped} track(s) slipped)")
    return TrackCaptureResult(locked, float(t[k_close]), _speed_at(result, k_close), slipped,
                              float(t[k]) if locked else None, rms, worst, failure, result, main.name, settings)


@dataclass
class TrackJumpResult:
    """A multi-track jump judged from its signals.

    Attributes
    ----------
    relocked : bool
        Ends locked on the target track, within the tolerance of its centre.
    tracks, landed : int
        The tracks asked for and the track reached (signed, relative to the start track).
    jump_time_s : float or None
        From the command to settled on the target.
    kick_samples, coast_samples, brake_samples : int or None
        The phases' lengths (the kick ends at half the crossings or at the speed limit; the brake lasts as long).
    kick_V : float
        The kick, signed.
    residual_rms_um, max_abs_error_um : float or None
        The tracking error after re-lock.
    failure : str or None
        Why it did not land.
    signals : RadialResult
        The run.
    controller : str
        The main controller's name.
    """

    relocked: bool
    tracks: int
    landed: int
    jump_time_s: float | None
    kick_samples: int | None
    coast_samples: int | None
    brake_samples: int | None
    kick_V: float
    residual_rms_um: float | None
    max_abs_error_um: float | None
    failure: str | None
    signals: RadialResult
    controller: str

    def to_dict(self) -> dict:
        """The verdict and its figures, JSON-ready (no signals).

        """
        return {"relocked": self.relocked, "tracks": self.tracks, "landed": self.landed,
                "jump_time_s": self.jump_time_s, "kick_samples": self.kick_samples,
                "coast_samples": self.coast_samples, "brake_samples": self.brake_samples, "kick_V": self.kick_V,
                "residual_rms_um": self.residual_rms_um, "max_abs_error_um": self.max_abs_error_um,
                "failure": self.failure, "controller": self.controller}

    def text(self) -> str:
        """One or two lines: the verdict, or why it failed.

        """
        pulses = (f"kick {self.kick_samples} / coast {self.coast_samples} / brake {self.brake_samples} samples at "
                  f"{abs(self.kick_V):g} V" if self.brake_samples is not None else "the jump did not reach its brake")
        if not self.relocked:
            return f"{self.tracks}-track jump ({self.controller}): FAILED — {self.failure}; {pulses}"
        return (f"{self.tracks}-track jump ({self.controller}): re-locked on track {self.landed:+d} in "
                f"{self.jump_time_s * 1e3:.2f} ms; {pulses}\n  tracking error after re-lock rms "
                f"{self.residual_rms_um * 1e3:.2f} nm, max {self.max_abs_error_um * 1e3:.2f} nm")

    def plot(self):
        """TE, OT, the tracking error and the mode (:func:`plot_radial_trace`).

        """
        return _plot_around(self.signals, KICK, 1e-3, f"{self.tracks}-track jump, {self.controller}", "the jump")


def eccentricity_table(loop: RadialLoop, xt_um: np.ndarray, k_learn_end: int, f_rot_hz: float, *,
                       main: RSController, capture: RSController, sequence: RadialSequence,
                       noise: np.ndarray | None = None) -> np.ndarray:
    """The drive's eccentricity table: the locked loop's output over the revolution before sample ``k_learn_end``
    (the same run up to there: ``xt_um``, ``noise``), replayed by the disc's angle over the whole of ``xt_um``.

    Parameters
    ----------
    loop : RadialLoop
        The loop.
    xt_um : numpy.ndarray
        The track position of the whole run.
    k_learn_end : int
        The table is learned over [k_learn_end − one revolution, k_learn_end).
    f_rot_hz : float
        The rotation frequency.
    main, capture : RSController
        The controllers of the run.
    sequence : RadialSequence
        The sequencer settings of the run.
    noise : numpy.ndarray, optional
        The run's TE noise.

    Returns
    -------
    numpy.ndarray
        u_ff per sample (V), for :meth:`RadialLoop.simulate`'s ``feedforward``.

    Raises
    ------
    InputError
        When less than one revolution precedes ``k_learn_end``.
    """
    per_rev = int(math.ceil(1.0 / (f_rot_hz * loop.Ts)))
    if not per_rev <= k_learn_end <= np.size(xt_um):
        raise InputError(f"the eccentricity table needs one revolution ({per_rev} samples) before sample "
                         f"{k_learn_end} of the run")
    noise = None if noise is None else np.asarray(noise, float)[:k_learn_end]
    before = loop.simulate(np.asarray(xt_um, float)[:k_learn_end], main=main, capture=capture, sequence=sequence,
                           start="locked", noise=noise)
    t = np.arange(np.size(xt_um)) * loop.Ts
    angle = np.mod(t * f_rot_hz, 1.0)
    learned = slice(k_learn_end - per_rev, k_learn_end)
    order = np.argsort(angle[learned])
    return np.interp(angle, angle[learned][order], before.u[learned][order], period=1.0)


def run_track_jump(loop: RadialLoop, *, main: RSController, capture: RSController, disc: Disc,
                   sequence: RadialSequence, tracks: int = 10, kick_V: float = 0.5, jump_at_s: float = 0.08,
                   duration_s: float = 0.11, fade_s: float = 0.01, lock_tolerance_um: float = 0.05,
                   residual_window_s: float = 0.01, feedforward: bool = True, seed: int = 0) -> TrackJumpResult:
    """Jump ``tracks`` tracks outwards (``tracks`` < 0: inwards) from lock, with a kick to half-way (counted on the
    TE zero crossings) and a brake as long, then re-close at the next on-track crossing.

    While the loop is open the tracks keep moving with the eccentricity (at 33 Hz and 50 µm they accelerate at up to
    2 m/s², a sixth of a 0.5 V kick's), so with ``feedforward`` the actuator is driven, from the command on, by the
    drive's eccentricity table: the locked loop's output over the revolution before the jump, replayed by angle
    (learned from the same run up to the command). The jump then happens in the tracks' frame.

    Parameters
    ----------
    loop : RadialLoop
        The loop.
    main, capture : RSController
        The main controller and the capture controller.
    disc : Disc
        The disc (its eccentricity, eased in over ``fade_s``).
    sequence : RadialSequence
        The crossing-speed threshold and the integrator delay (kick and tracks are set here).
    tracks : int
        Tracks to jump, signed, 1 ≤ |tracks| ≤ MAX_TRACKS.
    kick_V : float
        The pulses' magnitude.
    jump_at_s, duration_s, fade_s : float
        When the jump starts (at least one revolution after the fade-in with ``feedforward``), the simulated time,
        the eccentricity's fade-in.
    lock_tolerance_um : float
        How close to the target's centre counts as re-locked.
    residual_window_s : float
        The window at the end for the residual tracking error.
    feedforward : bool
        Drive the eccentricity table from the command on.
    seed : int
        The noise seed.

    Returns
    -------
    TrackJumpResult

    Raises
    ------
    InputError
        When ``tracks`` is 0 or too large, ``kick_V`` is not positive, or the command lies outside the run.
    """
    if tracks == 0 or abs(tracks) > MAX_TRACKS or tracks != int(tracks):
        raise InputError(f"tracks must be a non-zero whole number of at most {MAX_TRACKS} in size, got {tracks!r}")
    if not kick_V > 0:
        raise InputError(f"kick_V must be positive (its sign follows the direction), got {kick_V!r}")
    n = int(round(duration_s / loop.Ts))
    k_jump = int(round(jump_at_s / loop.Ts))
    if not 0 < k_jump < n:
        raise InputError(f"jump_at_s = {jump_at_s!r} must lie inside the run (duration_s = {duration_s!r})")
    signed_kick = abs(kick_V) * np.sign(tracks) * np.sign(loop.dc_gain_um_per_V())
    seq = RadialSequence(sequence.max_crossing_speed_um_per_s, sequence.integrator_delay_s, float(signed_kick),
                         abs(int(tracks)), sequence.max_jump_speed_um_per_s)
    t = np.arange(n) * loop.Ts
    commands = np.zeros(n)
    commands[k_jump] = 1.0
    xt = disc.radial_deviation(t) * smooth_start(t, fade_s)
    noise = loop.detector.noise(n, seed=seed)
    ff = None
    if feedforward and disc.f_rot_hz > 0 and disc.eccentricity_um > 0:
        if k_jump - int(math.ceil(1.0 / (disc.f_rot_hz * loop.Ts))) < int(round(fade_s / loop.Ts)):
            raise InputError(f"jump_at_s = {jump_at_s:g} s leaves less than one revolution ({1e3 / disc.f_rot_hz:.1f} "
                             f"ms) after the eccentricity's fade-in ({fade_s:g} s) to learn the feedforward: jump "
                             f"later or set eccentricity_feedforward = false")
        ff = eccentricity_table(loop, xt, k_jump, disc.f_rot_hz, main=main, capture=capture, sequence=seq,
                                noise=noise)
    result = loop.simulate(xt, main=main, capture=capture, sequence=seq, start="locked", noise=noise,
                           commands=commands, feedforward=ff)
    k_brake = result.first(BRAKE, k_jump)
    k_close = result.first(CAPTURE, k_brake) if k_brake is not None else None
    k_coast = result.first(COAST, k_jump)
    k_coast = k_coast if k_coast is not None and (k_brake is None or k_coast < k_brake) else k_brake
    nk = k_coast - k_jump - 1 if k_coast is not None else None
    nc = k_brake - k_coast if k_brake is not None else None
    nb = k_close - k_brake if k_close is not None else None
    k = result.settled_from(lock_tolerance_um, after=k_jump + 1)
    landed = int(result.track[-1] - result.track[k_jump])
    relocked, rms, worst = result.verdict(k if landed == tracks else None, residual_window_s)
    failure = None
    if not relocked:
        failure = (f"ended on track {landed:+d}, not {tracks:+d}" if k is not None else
                   f"did not re-lock (final mode {RADIAL_MODES[int(result.mode[-1])]}, on track {landed:+d})")
    return TrackJumpResult(relocked, int(tracks), landed, float(t[k] - t[k_jump]) if relocked else None, nk, nc, nb,
                           float(signed_kick), rms, worst, failure, result, main.name)


def _plot_around(result: RadialResult, mode: int, before_s: float, title: str, event: str):
    """The trace from ``before_s`` before the first sample in ``mode`` to 6 ms after it (the whole run without one)."""
    k = result.first(mode)
    if k is None:
        return plot_radial_trace(result, title=title)
    return plot_radial_trace(result, title=f"{title} (around {event})",
                             window_s=(result.t[k] - before_s, result.t[k] + 6e-3))


def plot_radial_trace(result: RadialResult, axes: object = None, *, title: str = "",
                      window_s: tuple | None = None) -> object:
    """TE and OT, the tracking error and the track index, u, and the sequencer's mode of a radial run, over
    ``window_s`` = (start, end) in seconds (the whole run when None).

    Parameters
    ----------
    result : RadialResult
        The run.
    axes : sequence of matplotlib Axes, optional
        Four axes to draw into (a new figure when None).
    title : str
        The title of the first panel.
    window_s : tuple of float, optional
        (start, end) of the time shown.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    if axes is None:
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    else:
        fig = axes[0].figure
    sel = slice(None) if window_s is None else (result.t >= window_s[0]) & (result.t <= window_s[1])
    t = result.t[sel] * 1e3
    axes[0].plot(t, result.e[sel], lw=0.6, label="TE (V)")
    axes[0].plot(t, result.on_track[sel], lw=0.6, label="OT")
    axes[0].set_ylabel("TE, OT")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[1].plot(t, result.error_um[sel] * 1e3, lw=0.6, color="C2")
    axes[1].set_ylabel("tracking error (nm)")
    twin = axes[1].twinx()
    twin.step(t, result.track[sel], where="post", lw=0.8, color="C3")
    twin.set_ylabel("track", color="C3")
    axes[2].plot(t, result.u[sel], lw=0.6, color="C4")
    axes[2].set_ylabel("u (V)")
    axes[3].step(t, result.mode[sel], where="post", lw=0.8)
    axes[3].set_yticks(range(len(RADIAL_MODES)), RADIAL_MODES)
    axes[3].set_xlabel("time (ms)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig

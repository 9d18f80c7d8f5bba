r"""The DVD radial (tracking) loop in discrete time: push-pull tracking error, track capture and multi-track jumps.

One sample k (sampling period Ts = 1/fs), lengths in µm::

    y(k)    = C0 x(k)                                   radial spot position, actuator sampled exactly (ZOH)
    δ(k)    = x_t(k) − y(k)                             the spot's offset from a track centre (x_t: the disc's
                                                        eccentricity, :meth:`greybox.dvd.disc.Disc.radial_deviation`)
    TE(k)   = A_TE sin(2π δ(k)/p) + n(k)                push-pull tracking error, track pitch p (0.74 µm for DVD)
    OT(k)   = 1 + m cos(2π δ(k)/p)                      on-track signal (the RF ripple: high on a track centre)
    S(q⁻¹) u_c(k) = R(q⁻¹) TE(k)                        the RS controller (q⁰ term first)
    u(k)    = sat(u_base + u_c(k)),   x(k+1) = A0 x(k) + B0 u(k − d)

TE is periodic in δ: linear (slope k_TE = 2π A_TE/p) only within about ±p/8 and with a stable zero every p and an
unstable one half-way between tracks; beyond ±p/2 the loop slips to the next track. The loop's plant for design, from
u to −TE, is q⁻ᵈ k_TE B/A, the same form as the focus loop's, so the focus controllers' design chain applies as is.

The sequencer (in the same compiled step, like the focus loop's):

=========  ==========================================================================================
mode       what happens, and when it moves on
=========  ==========================================================================================
open       loop open at u_base; every TE zero crossing (a comparator with hysteresis ±h A_TE) restarts a
           counter. → capture at a zero crossing on a track (OT > 1) when the last half-track took at least
           n_min samples, i.e. when the tracks pass at most at ``max_crossing_speed`` = (p/2)/(n_min Ts)
capture    capture controller (the standard lead-lag without its integrator); → locked after the delay
locked     the main controller, integrator on; a jump command → kick
kick       u_base + u_ff + kick (u_base takes the loop's output less u_ff, low-passed; u_ff, the
           eccentricity feedforward, is applied from then on) until N zero crossings (half-way for an N-track jump) → brake, or
           for the samples that bring the actuator to ``max_jump_speed`` (its step response) → coast
coast      u_base + u_ff + a speed hold (P-control of the crossing speed to ``max_jump_speed``, full kick
           at a quarter below it) until the distance counted, the delay's travel and the calibrated braking
           distance make N tracks → brake
brake      u_base + u_ff − g·kick for T_b samples: after a short kick, g and T_b stop the spot on the target
           from the half-way crossing's instant (delay and comparator offset removed); after a coast the
           calibrated brake (g = 1) → capture when the count says the spot is within half a track of the
           target (2N − 1 or more crossings) and on the near half of a track (OT > 1); → reclose otherwise
reclose    u_base + u_ff; → capture as soon as the spot is on the near half of a track (OT > 1)
=========  ==========================================================================================

From the command on, u also holds the actuator's spring at the distance counted so far (c crossings: c·(p/2)/K_dc,
K_dc the actuator's DC gain, which the drive knows from its calibration): without it a 50-track coast (37 µm) would
be braked by the spring's 2 m/s².

:func:`greybox.dvd.procedures.run_track_capture` and :func:`~greybox.dvd.procedures.run_track_jump` judge the
runs from the signals: which track the spot ends on, how many tracks it slipped after closing, the settling time
within a tolerance of the track centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache

import casadi as ca
import numpy as np

from greybox.compiled import compiled
from greybox.errors import ComputationError, InputError
from greybox.rs import RSController
from greybox.statespace import ParametricStateSpace
from greybox.validate import real

from .disc import Disc
from .loop_engine import ActuatorLoop, Layout, LoopSignals, chunk_function, run_chunks, run_inputs, run_python_loop

__all__ = ["RADIAL_MODES", "PushPull", "RadialSequence", "RadialLoop", "RadialResult", "MAX_TRACKS"]

RADIAL_MODES = ("open", "capture", "locked", "kick", "coast", "brake", "reclose")
OPEN, CAPTURE, LOCKED, KICK, COAST, BRAKE, RECLOSE = range(len(RADIAL_MODES))
MAX_TRACKS = 500  # a longer seek moves the sled; 500 tracks = 370 µm, about the actuator's reach at the DAC limit


@dataclass(frozen=True)
class PushPull:
    """The push-pull tracking-error detector: TE = A_TE sin(2π δ/p), OT = 1 + m cos(2π δ/p).

    Parameters
    ----------
    pitch_um : float
        Track pitch p (0.74 µm for DVD, 1.6 µm for CD).
    amplitude_V : float
        A_TE, the peak TE (after the normalising gain of the drive's front end).
    on_track_modulation : float
        m in (0, 1): the RF ripple's depth (the on-track signal tells stable zero crossings from unstable ones).
    noise_rms_V : float
        White TE noise at the sampling rate.
    hysteresis : float
        The zero-crossing comparator's hysteresis, a fraction of A_TE: TE must pass ±hysteresis·A_TE for a crossing
        to count, so that noise around a track centre is not counted as tracks.

    Raises
    ------
    InputError
        When a value is out of range.
    """

    pitch_um: float = 0.74
    amplitude_V: float = 0.5
    on_track_modulation: float = 0.3
    noise_rms_V: float = 0.005
    hysteresis: float = 0.2

    def __post_init__(self):
        if not 0 < self.hysteresis < 1:
            raise InputError(f"the TE comparator's hysteresis must be between 0 and 1 (of A_TE), got {self.hysteresis!r}")
        real(self.pitch_um, "track_pitch_um", positive=True)
        real(self.amplitude_V, "te_amplitude_V", positive=True)
        real(self.noise_rms_V, "te_noise_rms_V", nonnegative=True)
        if not 0 < self.on_track_modulation < 1:
            raise InputError(f"on_track_modulation must be between 0 and 1, got {self.on_track_modulation!r}")

    @property
    def slope_V_per_um(self) -> float:
        """k_TE = 2π A_TE / p, the slope at a track centre."""
        return 2 * math.pi * self.amplitude_V / self.pitch_um

    def evaluate(self, delta_um) -> tuple[np.ndarray, np.ndarray]:
        """(TE, OT) at the offsets δ (µm), without noise.

        """
        phase = 2 * math.pi * np.asarray(delta_um, float) / self.pitch_um
        return self.amplitude_V * np.sin(phase), 1 + self.on_track_modulation * np.cos(phase)

    def noise(self, n: int, *, seed: int = 0) -> np.ndarray:
        """n samples of TE noise (V), reproducible for a seed (a different stream from the focus noise's)."""
        if self.noise_rms_V <= 0:
            return np.zeros(int(n))
        return np.random.default_rng([seed, 1]).normal(0.0, self.noise_rms_V, size=int(n))


@dataclass(frozen=True)
class RadialSequence:
    """Thresholds and timings of the radial sequencer.

    Attributes
    ----------
    max_crossing_speed_um_per_s : float
        Close the loop only when the tracks pass the spot at most this fast (measured from the TE zero crossings).
    integrator_delay_s : float
        Time in capture before the main controller (integrator on) takes over.
    kick_V : float
        The jump's kick, signed (> 0 moves the spot outwards, to larger y); 0 for no jump.
    tracks : int
        Tracks to jump.
    max_jump_speed_um_per_s : float
        The kick gives way to a coast at this speed (8 mm/s: a half-track lasts 4 samples at 88.2 kHz; counting
        needs at least 3, checked by :meth:`RadialLoop.simulate`).
    """

    max_crossing_speed_um_per_s: float = 1000.0
    integrator_delay_s: float = 2e-3
    kick_V: float = 0.0
    tracks: int = 0
    max_jump_speed_um_per_s: float = 8000.0

    def __post_init__(self):
        real(self.max_crossing_speed_um_per_s, "max_crossing_speed_um_per_s", positive=True)
        real(self.integrator_delay_s, "integrator_delay_s", nonnegative=True)
        real(self.max_jump_speed_um_per_s, "max_jump_speed_um_per_s", positive=True)
        if not 0 <= self.tracks <= MAX_TRACKS or self.tracks != int(self.tracks):
            raise InputError(f"tracks must be a whole number from 0 to {MAX_TRACKS} (longer seeks move the sled), "
                             f"got {self.tracks!r}")


def _layouts(nx: int, nd: int, nc: int):
    h = nc - 1
    state = Layout([("x", nx), ("ubuf", nd), ("eh", h), ("uh", h), ("mode", 1), ("timer", 1), ("side", 1),
                     ("te_prev", 1), ("frac", 1), ("since", 1), ("interval", 1), ("count", 1), ("kick_len", 1),
                     ("brake_gain", 1), ("ubase", 1), ("ulp", 1)])
    const = Layout([("A0", nx * nx), ("B0", nx), ("C0", nx), ("amp", 1), ("wavenumber", 1), ("m", 1), ("Rc", nc),
                     ("Sc", nc), ("Rm", nc), ("Sm", nc), ("n_min", 1), ("n_accel", 1), ("n_brake", 1), ("n_int", 1),
                     ("u_limit", 1), ("kick", 1), ("half", 1), ("hysteresis", 1), ("te_dir", 1), ("hold", 1),
                     ("half_pitch_per_Ts", 1), ("speed_ref", 1), ("speed_gain", 1), ("half_pitch", 1), ("h_off", 1),
                     ("Ts", 1), ("delay", 1), ("d_brake", 1), ("alpha", 1)])
    return state, const


@cache
def _step(linear: bool, nx: int, nd: int, nc: int) -> ca.Function:
    state, const = _layouts(nx, nd, nc)
    xs, w, ps = ca.SX.sym("x", state.size), ca.SX.sym("w", 5), ca.SX.sym("p", const.size)
    X, P = state.views(xs), const.views(ps)
    xt, noise, command, ff, ff_table = w[0], w[1], w[2], w[3], w[4]  # ff: applied from the first jump; the table
    y = ca.dot(P["C0"], X["x"])
    phase = P["wavenumber"] * (xt - y)
    if linear:  # the tangent at a track centre, always on track
        te, ot = P["amp"] * phase, 1 + P["m"]
    else:
        te, ot = P["amp"] * ca.sin(phase), 1 + P["m"] * ca.cos(phase)
    te_meas = te + noise
    # a comparator with hysteresis: noise around a zero is not a crossing. A jump's command sets it to the sign TE
    # takes as the spot leaves its track, so that the track it starts on is not counted
    side_before = ca.if_else(ca.logic_and(X["mode"] == LOCKED, command > 0.5), P["te_dir"], X["side"])
    side = ca.if_else(te_meas > P["hysteresis"], 1, ca.if_else(te_meas < -P["hysteresis"], -1, side_before))
    crossing = side != side_before
    # the crossing's instant within the sample, by linear interpolation of TE to the comparator's level: the
    # intervals (and the speed read from them) are then not quantised to whole samples
    level = side * P["hysteresis"]
    frac = ca.if_else(crossing, ca.fmin(ca.fmax((level - X["te_prev"]) / (te_meas - X["te_prev"] + 1e-300), 0), 1),
                      X["frac"])
    interval = ca.if_else(crossing, X["since"] + 1 + frac - X["frac"], X["interval"])
    since = ca.if_else(crossing, 0, X["since"] + 1)
    slow_close = ca.logic_and(ca.logic_and(crossing, ot > 1), interval >= P["n_min"])
    mode, timer = X["mode"], X["timer"]
    is_ = lambda m: mode == m  # noqa: E731
    jumping = ca.logic_or(ca.logic_or(is_(KICK), is_(COAST)), ca.logic_or(is_(BRAKE), is_(RECLOSE)))
    count = ca.if_else(jumping, X["count"] + crossing, 0)
    # coast → brake when the distance travelled (the counted crossings, each p/2 on from the comparator's offset
    # h_off, plus the speed times the time since the last one), the delay's travel and the calibrated braking
    # distance reach the N tracks
    speed = P["half_pitch_per_Ts"] / ca.fmax(interval, 1)  # µm per second from the last two crossings
    travelled = count * P["half_pitch"] + P["h_off"] + speed * (since + 1 - frac) * P["Ts"]
    coast_done = travelled + speed * P["delay"] * P["Ts"] + P["d_brake"] >= 2 * P["half"] * P["half_pitch"]
    new_mode = ca.if_else(is_(OPEN), ca.if_else(slow_close, CAPTURE, OPEN),
               ca.if_else(is_(CAPTURE), ca.if_else(timer >= P["n_int"] - 1, LOCKED, CAPTURE),
               ca.if_else(is_(LOCKED), ca.if_else(command > 0.5, KICK, LOCKED),
               ca.if_else(is_(KICK), ca.if_else(count >= P["half"], BRAKE,
                                                 ca.if_else(timer >= P["n_accel"] - 1, COAST, KICK)),
               ca.if_else(is_(COAST), ca.if_else(coast_done, BRAKE, COAST),
               ca.if_else(is_(BRAKE), ca.if_else(timer >= X["kick_len"] - 1,
                                                 ca.if_else(ca.logic_and(count >= 2 * P["half"] - 1, ot > 1),
                                                            CAPTURE, RECLOSE), BRAKE),
               ca.if_else(ot > 1, CAPTURE, RECLOSE)))))))
    # a short jump brakes at half-way: the kick's force has acted for T_k samples, but only for T_half when the spot
    # passed half-way (the crossing's instant, less the delay, less the comparator's offset h_off), so a brake of
    # T_b = 2 T_half²/T_k − T_k samples at T_k/T_b times the kick stops the spot on the target. After a coast the
    # brake is the calibrated one (n_brake samples at the kick).
    t_k = timer + 1
    t_half = (t_k - (1 - frac) - P["delay"]) * ca.sqrt(P["half"] * P["half_pitch"]
                                                       / (P["half"] * P["half_pitch"] + P["h_off"]))
    t_b = ca.fmax(ca.floor((2 * t_half**2 / t_k - t_k) + 0.5), 1)
    short_brake = ca.logic_and(is_(KICK), new_mode == BRAKE)
    kick_len = ca.if_else(short_brake, t_b, ca.if_else(ca.logic_and(is_(COAST), new_mode == BRAKE), P["n_brake"],
                                                       X["kick_len"]))
    brake_gain = ca.if_else(short_brake, t_k / t_b, ca.if_else(ca.logic_and(is_(COAST), new_mode == BRAKE), 1,
                                                               X["brake_gain"]))
    closed = ca.logic_or(new_mode == CAPTURE, new_mode == LOCKED)
    # at the kick, u_base takes what the loop held beyond the eccentricity table — its output less the table,
    # low-passed over 2 ms (the output's noise would be a force offset for the whole jump) — while the table goes
    # on adding to u; without a table that is the loop's output low-passed. The spring's pull at the distance
    # counted so far is compensated (half a track per crossing), kept in u_base when the loop closes
    spring = P["hold"] * count
    ubase = ca.if_else(ca.logic_and(is_(LOCKED), new_mode == KICK), X["ulp"],
                       ca.if_else(ca.logic_and(jumping, new_mode == CAPTURE), X["ubase"] + spring, X["ubase"])) + ff
    ubase_open = ubase + spring
    e_all = ca.vertcat(te_meas, X["eh"])
    R = ca.if_else(new_mode == CAPTURE, P["Rc"], P["Rm"])
    S = ca.if_else(new_mode == CAPTURE, P["Sc"], P["Sm"])
    uc = (ca.dot(R, e_all) - ca.dot(S[1:], X["uh"])) / S[0]
    # coast: hold the speed the kick reached, measured from the crossing interval (P-control, at most ±kick)
    hold_speed = ca.fmin(ca.fmax(P["speed_gain"] * (P["speed_ref"] - speed), -1), 1) * P["kick"]
    u_open = ca.if_else(new_mode == KICK, ubase_open + P["kick"],
                        ca.if_else(new_mode == BRAKE, ubase_open - brake_gain * P["kick"],
                                   ca.if_else(new_mode == COAST, ubase_open + hold_speed, ubase_open)))
    u = ca.fmin(ca.fmax(ca.if_else(closed, ubase + uc, u_open), -P["u_limit"]), P["u_limit"])
    uc_applied = ca.if_else(closed, u - ubase, 0)
    ubase = ubase - ff  # the state keeps u_base without the feedforward
    ulp = X["ulp"] + P["alpha"] * (u - ff_table - X["ulp"])
    if nd > 0:
        applied = X["ubuf"][0]
        ubuf = ca.vertcat(X["ubuf"][1:nd], u) if nd > 1 else u
    else:
        applied, ubuf = u, ca.SX(0, 1)
    x_next = ca.mtimes(ca.reshape(P["A0"], nx, nx), X["x"]) + P["B0"] * applied
    nxt = ca.vertcat(x_next, ubuf, e_all[:-1], ca.vertcat(uc_applied, X["uh"])[:-1], new_mode,
                     ca.if_else(new_mode == mode, timer + 1, 0), side, te_meas, frac, since, interval, count,
                     kick_len, brake_gain, ubase, ulp)
    out = ca.vertcat(te_meas, ot, y, u, new_mode)
    name = f"{'linear' if linear else 'pushpull'}_{nx}_{nd}_{nc}"
    return ca.Function(f"radial_step_{name}", [xs, w, ps], [nxt, out], ["x", "w", "p"], ["x_next", "y"])


@cache
def _runner(linear: bool, nx: int, nd: int, nc: int) -> ca.Function:
    name = f"radial_run_{'linear' if linear else 'pushpull'}_{nx}_{nd}_{nc}"
    return compiled(chunk_function(_step(linear, nx, nd, nc), name), optimize="-O3")


@dataclass(frozen=True)
class RadialResult(LoopSignals):
    """Signals of one radial run, per sample.

    Attributes
    ----------
    t : numpy.ndarray
        Time in seconds.
    e, on_track : numpy.ndarray
        TE (V, with noise) and the on-track signal OT.
    y, xt : numpy.ndarray
        Spot and track (eccentricity) positions in µm.
    u : numpy.ndarray
        The DAC output in volts.
    mode : numpy.ndarray
        The sequencer's mode index (see ``RADIAL_MODES``).
    Ts, pitch_um : float
        Sampling period and track pitch.
    controller : str
        The main controller's name.
    """

    t: np.ndarray
    e: np.ndarray
    on_track: np.ndarray
    y: np.ndarray
    xt: np.ndarray
    u: np.ndarray
    mode: np.ndarray
    Ts: float
    pitch_um: float
    controller: str = ""

    CAPTURE_MODE = CAPTURE
    LOCKED_MODE = LOCKED

    @property
    def offset_um(self) -> np.ndarray:
        """δ = x_t − y: the spot's offset from the track the run started on (µm)."""
        return self.xt - self.y

    @property
    def track(self) -> np.ndarray:
        """The index of the nearest track centre, relative to the start track (δ ≈ −track·p)."""
        return -np.round(self.offset_um / self.pitch_um).astype(int)

    @property
    def error_um(self) -> np.ndarray:
        """The tracking error: the spot's distance from the nearest track centre (µm, in [−p/2, p/2])."""
        return self.offset_um + self.track * self.pitch_um

    @property
    def held(self) -> bool:
        """The main controller ran throughout and the spot stayed on the track it started on (no slip).

        """
        return bool(np.all(self.mode == LOCKED) and np.all(self.track == self.track[0]))

    @property
    def on_target(self) -> np.ndarray:
        """On the track the run ends on (what "settled" asks of a radial run besides the tolerance)."""
        return self.track == self.track[-1]


@dataclass
class RadialLoop(ActuatorLoop):
    """Radial actuator (sampled at the loop's Ts, with its computation delay), push-pull detector and DAC limit.

    Parameters
    ----------
    actuator : ParametricStateSpace
        Continuous-time tracking actuator sampled by exact ZOH, voltage in, radial position (µm) out; its ``delay`` is
        the computation delay in samples.
    detector : PushPull
        The tracking-error detector.
    u_limit_V : float
        DAC saturation.
    linear : bool
        Replace TE by its tangent at the track centre (and OT by its on-track value).

    Raises
    ------
    InputError
        When the actuator is not SISO or the limit is not positive.
    """

    actuator: ParametricStateSpace
    detector: PushPull = field(default_factory=PushPull)
    u_limit_V: float = 2.0
    linear: bool = False

    def __post_init__(self):
        if not self.actuator.is_siso:
            raise InputError("the radial actuator must be SISO")
        if not self.u_limit_V > 0:
            raise InputError(f"u_limit_V must be positive, got {self.u_limit_V!r}")

    @property
    def slope_V_per_um(self) -> float:
        """k_TE, the TE slope at a track centre.

        """
        return self.detector.slope_V_per_um

    def linearised(self) -> RadialLoop:
        """The same loop with TE replaced by its tangent at the track centre."""
        return RadialLoop(self.actuator, self.detector, self.u_limit_V, True)

    def kick_brake_calibration(self, speed_um_per_s: float, kick_V: float) -> tuple[int, int, float]:
        """(n_accel, n_brake, d_brake): the samples of a constant ``kick_V`` that bring the actuator from rest to
        ``speed_um_per_s``, the samples of − ``kick_V`` that stop it again from there, and the distance (µm) it
        travels meanwhile, counted from the first braked sample; from its exact sampled response (the drive's
        calibration of its actuator). (10⁶, 10⁶, 0) when the kick never reaches the speed."""
        if kick_V == 0:
            return 10**6, 10**6, 0.0
        A0, B0, C0 = self.matrices()
        x, prev, n_accel, y0, k = np.zeros_like(B0), 0.0, None, 0.0, 0
        u = abs(kick_V)
        while k < 40000:
            k += 1
            x = A0 @ x + B0 * (u if n_accel is None else -u)
            y = float(C0 @ x)
            v = (y - prev) / self.Ts
            if n_accel is None and v >= speed_um_per_s:
                n_accel, y0, k = k, y, 0
            elif n_accel is not None and v <= 0:
                return n_accel, k, float(prev - y0)
            prev = y
        return 10**6, 10**6, 0.0

    # the interface the PSD comparison of greybox.dvd.study uses for either loop
    def disturbance_um(self, disc: Disc, t: np.ndarray) -> np.ndarray:
        """The disc's eccentricity at times t (what this loop rejects).

        """
        return disc.radial_deviation(t)

    def disturbance_amplitudes_um(self, disc: Disc) -> np.ndarray:
        """The eccentricity's harmonic amplitudes.

        """
        return disc.eccentricity_amplitudes_um()

    def measurement_noise(self, disc: Disc, n: int, *, seed: int = 0) -> np.ndarray:
        """TE noise (the detector's; the disc's FE noise is the focus loop's).

        """
        return self.detector.noise(n, seed=seed)

    def simulate(self, xt_um: np.ndarray, *, main: RSController, capture: RSController | None = None,
                 sequence: RadialSequence | None = None, disc: Disc | None = None, start: str = "locked",
                 noise: np.ndarray | None = None, commands: np.ndarray | None = None,
                 feedforward: np.ndarray | None = None, python_loop: bool = False) -> RadialResult:
        """Run the loop over the track position ``xt_um`` (one value per sample; the disc's eccentricity).

        ``start = "locked"`` starts closed with the main controller, the spot at rest on the track under it;
        ``"open"`` starts with the loop open and the lens at rest at 0 V, waiting for a slow track crossing.
        ``commands`` holds 1 at the samples where a jump starts; ``feedforward`` (V per sample, the eccentricity table
        of :func:`eccentricity_table`) is added to u from the first jump on, and before it tells the jump's base
        what the loop holds beyond the table; ``disc`` is accepted for the focus
        loop's signature (the track position is all the radial loop needs). ``python_loop`` runs the same step once
        per sample.
        """
        seq = sequence or RadialSequence()
        capture = capture or main
        xt, noise, commands, ff = run_inputs(self.Ts, (main, capture), xt_um, "the track position", noise=noise,
                                             commands=commands, feedforward=feedforward)
        n = xt.size
        if start not in ("locked", "open"):
            raise InputError(f"start must be 'locked' or 'open', got {start!r}")
        nc = max(main.R.size, main.S.size, capture.R.size, capture.S.size, 2)
        A0, B0, C0 = self.matrices()
        nx = A0.shape[0]
        state, const = _layouts(nx, self.delay, nc)
        pad = lambda v: np.pad(np.asarray(v, float), (0, nc - np.size(v)))  # noqa: E731
        det = self.detector
        n_min = (det.pitch_um / 2) / seq.max_crossing_speed_um_per_s / self.Ts
        if (det.pitch_um / 2) / seq.max_jump_speed_um_per_s / self.Ts < 3:
            raise InputError(f"max_jump_speed_um_per_s = {seq.max_jump_speed_um_per_s:g}: a half-track would pass in "
                             f"fewer than 3 samples, too fast to count the tracks (at most "
                             f"{det.pitch_um / 6 / self.Ts:.0f} µm/s at this fs and pitch)")
        n_accel, n_brake, d_brake = self.kick_brake_calibration(seq.max_jump_speed_um_per_s, seq.kick_V)
        p = const.pack(A0=A0.ravel(order="F"), B0=B0, C0=C0, amp=det.amplitude_V, n_accel=n_accel, n_brake=n_brake,
                       wavenumber=2 * math.pi / det.pitch_um, m=det.on_track_modulation, Rc=pad(capture.R),
                       Sc=pad(capture.S), Rm=pad(main.R), Sm=pad(main.S), n_min=n_min,
                       n_int=max(1, int(round(seq.integrator_delay_s / self.Ts))), u_limit=self.u_limit_V,
                       kick=seq.kick_V, half=max(1, int(seq.tracks)), hysteresis=det.hysteresis * det.amplitude_V,
                       te_dir=-np.sign(seq.kick_V * self.dc_gain_um_per_V()) or 1.0,
                       hold=np.sign(seq.kick_V) * (det.pitch_um / 2) / abs(self.dc_gain_um_per_V()),
                       half_pitch_per_Ts=det.pitch_um / 2 / self.Ts, speed_ref=seq.max_jump_speed_um_per_s,
                       speed_gain=4.0 / seq.max_jump_speed_um_per_s, half_pitch=det.pitch_um / 2,
                       h_off=det.pitch_um * math.asin(det.hysteresis) / (2 * math.pi), Ts=self.Ts,
                       delay=self.delay, d_brake=d_brake, alpha=1 - math.exp(-self.Ts / 2e-3))
        u0 = float(xt[0]) / self.dc_gain_um_per_V() if start == "locked" else 0.0
        ulp0 = u0 - ff[0]
        x0 = np.linalg.solve(np.eye(nx) - A0, B0 * u0)
        te0 = float(det.evaluate(xt[0] - C0 @ x0)[0])
        side0 = 1.0 if te0 >= 0 else -1.0
        s0 = state.pack(x=x0, ubuf=np.full(self.delay, u0), eh=np.zeros(nc - 1), uh=np.zeros(nc - 1),
                        mode=LOCKED if start == "locked" else OPEN, timer=0, side=side0, te_prev=te0, frac=0,
                        since=0, interval=0, count=0, kick_len=0, brake_gain=1, ubase=u0, ulp=ulp0)
        first = np.flatnonzero(commands > 0.5)
        applied = np.where(np.arange(n) >= (first[0] if first.size else n), ff, 0.0)
        W = np.vstack([xt, noise, commands, applied, ff])
        args = (bool(self.linear), nx, self.delay, nc)
        Y = run_python_loop(_step(*args), s0, W, p) if python_loop else run_chunks(_runner(*args), s0, W, p)
        if not np.all(np.isfinite(Y)):
            raise ComputationError("the radial-loop simulation diverged (non-finite signals)")
        return RadialResult(t=np.arange(n) * self.Ts, e=Y[0], on_track=Y[1], y=Y[2], xt=xt, u=Y[3],
                            mode=Y[4].astype(int), Ts=self.Ts, pitch_um=det.pitch_um, controller=main.name)

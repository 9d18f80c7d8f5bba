r"""The DVD focus loop in discrete time, with the nonlinear S-curve between the disc and the controller.

One sample k (sampling period Ts = 1/fs):

    z(k)   = C0 x(k)                                  lens position (µm), actuator sampled exactly (ZOH)
    e_F(k) = Σ_l ρ_l E(z_d(k) + Δ_l − z(k)) + e_0 + n(k)   the S-curve E of each layer l (spacing Δ_l, reflectivity ρ_l),
    Σ(k)   = Σ_l ρ_l Σ_E(z_d(k) + Δ_l − z(k))             offset e_0 and noise n(k); the sum signal
    S(q⁻¹) u_c(k) = R(q⁻¹) e_F(k)                      the RS controller (q⁰ term first), closed modes only
    u(k)   = sat(u_base + u_c(k))                     DAC output, held over one period (ZOH)
    x(k+1) = A0 x(k) + B0 u(k − d)                    d samples of computation delay

The loop's plant for design, from u to −e_F, is q⁻ᵈ k_s B/A with k_s the S-curve slope at its zero crossing.
The controller's past outputs are the *applied* ones (u − u_base after saturation): the RS form of anti-windup.

A small sequencer runs inside the same step, so start-up and focus jumps are simulated sample by sample:

=========  ==========================================================================================
mode       what happens, and when it moves on
=========  ==========================================================================================
search     the lens is ramped (triangle between two voltages); → armed when Σ ≥ threshold
armed      ramping; → peak when e_F passes the peak level (a fraction of the S-curve's first peak)
peak       ramping; → capture at the zero crossing of e_F (e_F ≤ 0): the loop is closed, u_base = ramp
capture    capture controller (the standard lead-lag without its integrator); → locked after the delay
locked     the main controller, integrator on; a jump command → kick
kick       u_base + kick for n_kick samples (u_base takes the last closed-loop output) → coast → brake
brake      u_base − kick for n_brake samples → reclose
reclose    open loop at u_base; → capture as soon as Σ ≥ threshold (the target layer's S-curve)
=========  ==========================================================================================

In capture and locked, Σ < threshold means focus is lost and the sequencer returns to search. The procedures that
run the sequencer and judge its runs (start-up, focus jump) are in :mod:`greybox.dvd.procedures`.

The step is one CasADi SX Function (state, input_k, constants) ↦ (state_next, outputs_k); the loop engine
(:mod:`greybox.dvd.loop_engine`) runs it over chunks of 4096 samples, natively compiled (:mod:`greybox.compiled`) and
cached. The constants (plant matrices,
controller coefficients, thresholds, timings) are inputs of the compiled Function, so one library serves every
controller and configuration of the same sizes. :func:`~greybox.dvd.loop_engine.run_python_loop` calls the same step once per
sample: the baseline of ``benchmarks/bench_focus.py`` and a check in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property

import casadi as ca
import numpy as np

from greybox.compiled import compiled
from greybox.errors import ComputationError, InputError
from greybox.rs import RSController
from greybox.statespace import ParametricStateSpace

from .disc import Disc
from .loop_engine import ActuatorLoop, Layout, LoopSignals, chunk_function, run_chunks, run_inputs, run_python_loop
from .optics import N_PARAMETERS, SCurveModel
from .scurve_features import scurve_features
from .scurve_table import build_table, table_by_key, table_function

__all__ = ["MODES", "FocusLoop", "Sequence", "SimulationResult"]

MODES = ("search", "armed", "peak", "capture", "locked", "kick", "coast", "brake", "reclose")
SEARCH, ARMED, PEAK, CAPTURE, LOCKED, KICK, COAST, BRAKE, RECLOSE = range(len(MODES))


@dataclass(frozen=True)
class Sequence:
    """Thresholds and timings of the sequencer (volts, seconds; fractions refer to the S-curve).

    Attributes
    ----------
    sigma_fraction : float
        Σ threshold, a fraction of Σ at the zero crossing ("focus OK").
    peak_fraction : float
        Peak detection level, a fraction of the first S-curve peak above the baseline.
    ramp_low_V, ramp_high_V : float
        The search ramp's ends.
    ramp_rate_V_per_s : float
        The search ramp's rate.
    integrator_delay_s : float
        Time in capture before the main controller (integrator on) takes over.
    kick_V : float
        The jump's kick, signed; 0 for no jump.
    kick_samples, coast_samples, brake_samples : int
        Lengths of the jump's phases.
    """

    sigma_fraction: float = 0.3        # Σ threshold, fraction of Σ at the zero crossing ("focus OK")
    peak_fraction: float = 0.5         # peak detection level, fraction of the first S-curve peak above the baseline
    ramp_low_V: float = 0.0
    ramp_high_V: float = 0.6
    ramp_rate_V_per_s: float = 10.0
    integrator_delay_s: float = 2e-3
    kick_V: float = 0.0                # signed; 0 = no jump
    kick_samples: int = 0
    coast_samples: int = 0
    brake_samples: int = 0

    def __post_init__(self):
        for key in ("sigma_fraction", "peak_fraction"):
            v = getattr(self, key)
            if not 0 < v < 1:
                raise InputError(f"{key} must be between 0 and 1, got {v!r}")
        if not self.ramp_high_V > self.ramp_low_V:
            raise InputError(f"ramp_high_V ({self.ramp_high_V}) must exceed ramp_low_V ({self.ramp_low_V})")
        if not self.ramp_rate_V_per_s > 0:
            raise InputError(f"ramp_rate_V_per_s must be positive, got {self.ramp_rate_V_per_s!r}")
        if self.integrator_delay_s < 0:
            raise InputError(f"integrator_delay_s must be non-negative, got {self.integrator_delay_s!r}")


def _layouts(nx: int, nd: int, nc: int):
    h = nc - 1
    state = Layout([("x", nx), ("ubuf", nd), ("eh", h), ("uh", h), ("mode", 1), ("timer", 1), ("ramp", 1),
                     ("dir", 1), ("ubase", 1)])
    const = Layout([("A0", nx * nx), ("B0", nx), ("C0", nx), ("scurve", N_PARAMETERS), ("offset", 1), ("polarity", 1),
                     ("layer_dz", 2), ("rho", 2), ("Rc", nc), ("Sc", nc), ("Rm", nc), ("Sm", nc), ("ramp", 3),
                     ("sigma_thr", 1), ("peak_level", 1), ("n_int", 1), ("u_limit", 1), ("kick", 1),
                     ("n_kick", 1), ("n_coast", 1), ("n_brake", 1)])
    return state, const


@cache
def _step(kind: str, nx: int, nd: int, nc: int, layers: int = 2) -> ca.Function:
    state, const = _layouts(nx, nd, nc)
    xs, w, ps = ca.SX.sym("x", state.size), ca.SX.sym("w", 3), ca.SX.sym("p", const.size)
    X, P = state.views(xs), const.views(ps)
    zd, noise, command = w[0], w[1], w[2]
    A0 = ca.reshape(P["A0"], nx, nx)
    z = ca.dot(P["C0"], X["x"])
    if kind == "linear":  # the linear-gain stand-in: e = k_s (dz − dz_zc), Σ constant (p[0] = k_s V/m, p[1] = Σ, p[2] = dz_zc)
        dz_, p_ = ca.SX.sym("dz"), ca.SX.sym("p", N_PARAMETERS)
        scurve = ca.Function("linear_scurve", [dz_, p_], [p_[0] * (dz_ - p_[2]), p_[1]])
    elif kind.startswith("table:"):  # the fitted curve's cubic Hermite table (greybox.dvd.scurve_table)
        table = table_function(table_by_key(kind[6:]))
        dz_, p_ = ca.SX.sym("dz"), ca.SX.sym("p", N_PARAMETERS)
        scurve = ca.Function("tabled_scurve", [dz_, p_], table(dz_))
    else:
        scurve = SCurveModel(kind).function
    e, sigma = P["offset"], 0
    for layer in range(layers):  # a single-layer disc skips the second S-curve (half the work per sample)
        el, sl = scurve((zd + P["layer_dz"][layer] - z) * 1e-6, P["scurve"])
        e, sigma = e + P["rho"][layer] * el, sigma + P["rho"][layer] * sl
    e_meas = e + noise
    e_loop = P["polarity"] * e_meas
    mode, timer = X["mode"], X["timer"]
    thr, done = P["sigma_thr"], lambda n: timer >= n - 1  # noqa: E731
    is_ = lambda m: mode == m  # noqa: E731
    lost = sigma < thr
    coast_or_brake = ca.if_else(P["n_coast"] > 0, COAST, BRAKE)
    new_mode = ca.if_else(is_(SEARCH), ca.if_else(sigma >= thr, ARMED, SEARCH),
               ca.if_else(is_(ARMED), ca.if_else(lost, SEARCH, ca.if_else(e_loop >= P["peak_level"], PEAK, ARMED)),
               ca.if_else(is_(PEAK), ca.if_else(lost, SEARCH, ca.if_else(e_loop <= 0, CAPTURE, PEAK)),
               ca.if_else(is_(CAPTURE), ca.if_else(lost, SEARCH, ca.if_else(done(P["n_int"]), LOCKED, CAPTURE)),
               ca.if_else(is_(LOCKED), ca.if_else(lost, SEARCH, ca.if_else(command > 0.5, KICK, LOCKED)),
               ca.if_else(is_(KICK), ca.if_else(done(P["n_kick"]), coast_or_brake, KICK),
               ca.if_else(is_(COAST), ca.if_else(done(P["n_coast"]), BRAKE, COAST),
               ca.if_else(is_(BRAKE), ca.if_else(done(P["n_brake"]), RECLOSE, BRAKE),
               ca.if_else(sigma >= thr, CAPTURE, RECLOSE)))))))))
    searching = new_mode <= PEAK
    closed = ca.logic_or(new_mode == CAPTURE, new_mode == LOCKED)
    ubase = ca.if_else(ca.logic_and(mode == PEAK, new_mode == CAPTURE), X["ramp"],
            ca.if_else(ca.logic_and(mode == LOCKED, new_mode == KICK), X["ubase"] + X["uh"][0], X["ubase"]))
    e_all = ca.vertcat(e_loop, X["eh"])
    R = ca.if_else(new_mode == CAPTURE, P["Rc"], P["Rm"])
    S = ca.if_else(new_mode == CAPTURE, P["Sc"], P["Sm"])
    uc = (ca.dot(R, e_all) - ca.dot(S[1:], X["uh"])) / S[0]
    u_open = ca.if_else(searching, X["ramp"],
             ca.if_else(new_mode == KICK, ubase + P["kick"],
             ca.if_else(new_mode == BRAKE, ubase - P["kick"], ubase)))
    u_limit = P["u_limit"]
    u = ca.fmin(ca.fmax(ca.if_else(closed, ubase + uc, u_open), -u_limit), u_limit)
    uc_applied = ca.if_else(closed, u - ubase, 0)
    lo, hi, rate = P["ramp"][0], P["ramp"][1], P["ramp"][2]
    ramp_next = X["ramp"] + X["dir"] * rate
    direction = ca.if_else(ramp_next >= hi, -1, ca.if_else(ramp_next <= lo, 1, X["dir"]))
    ramp_next = ca.if_else(searching, ca.fmin(ca.fmax(ramp_next, lo), hi), X["ramp"])
    direction = ca.if_else(searching, direction, X["dir"])
    if nd > 0:
        applied = X["ubuf"][0]
        ubuf = ca.vertcat(X["ubuf"][1:nd], u) if nd > 1 else u
    else:
        applied, ubuf = u, ca.SX(0, 1)
    x_next = ca.mtimes(A0, X["x"]) + P["B0"] * applied
    nxt = ca.vertcat(x_next, ubuf, e_all[:-1], ca.vertcat(uc_applied, X["uh"])[:-1], new_mode,
                     ca.if_else(new_mode == mode, timer + 1, 0), ramp_next, direction, ubase)
    y = ca.vertcat(e_meas, sigma, z, u, new_mode)
    name = f"{kind.replace(':', '_')[:20]}_{nx}_{nd}_{nc}_{layers}"
    return ca.Function(f"focus_step_{name}", [xs, w, ps], [nxt, y], ["x", "w", "p"], ["x_next", "y"])


@cache
def _chunk_runner(kind: str, nx: int, nd: int, nc: int, layers: int = 2) -> ca.Function:
    """The focus step's :func:`chunk_function`, natively compiled."""
    name = f"focus_run_{kind.replace(':', '_')[:20]}_{nx}_{nd}_{nc}_{layers}"
    return compiled(chunk_function(_step(kind, nx, nd, nc, layers), name), optimize="-O3")


@dataclass(frozen=True)
class SimulationResult(LoopSignals):
    """Signals of one run, per sample.

    Attributes
    ----------
    t : numpy.ndarray
        Time in seconds.
    e, sigma : numpy.ndarray
        e_F (V) and the sum signal Σ.
    z, zd : numpy.ndarray
        Lens and disc (layer 0) positions in µm.
    u : numpy.ndarray
        The DAC output in volts.
    mode : numpy.ndarray
        The sequencer's mode index (see ``MODES``).
    Ts : float
        Sampling period in seconds.
    zero_crossing_um : float
        The defocus at which the loop locks (e_F = 0).
    sigma_threshold : float
        The Σ threshold.
    controller : str
        The main controller's name.
    """

    t: np.ndarray
    e: np.ndarray
    sigma: np.ndarray
    z: np.ndarray
    zd: np.ndarray
    u: np.ndarray
    mode: np.ndarray
    Ts: float
    zero_crossing_um: float   # defocus at which the loop locks (e_F = 0)
    sigma_threshold: float
    controller: str = ""

    CAPTURE_MODE = CAPTURE
    LOCKED_MODE = LOCKED

    @property
    def defocus_um(self) -> np.ndarray:
        """z_d − z relative to the lock point (the zero crossing of layer 0), in µm."""
        return self.zd - self.z - self.zero_crossing_um

    @property
    def error_um(self) -> np.ndarray:
        """The loop's error in µm: the defocus (the name the radial loop's result shares).

        """
        return self.defocus_um

    @property
    def held(self) -> bool:
        """The main controller ran throughout (focus never lost).

        """
        return bool(np.all(self.mode == LOCKED))


@dataclass
class FocusLoop(ActuatorLoop):
    """Actuator (sampled at the loop's Ts, with its computation delay), S-curve and limits of one focus loop.

    Parameters
    ----------
    actuator : ParametricStateSpace
        Continuous-time actuator sampled by exact ZOH at Ts = 1/fs, voltage in, lens position (µm) out; its
        ``delay`` is the computation delay in samples.
    scurve : SCurveModel
        The fitted S-curve model (its parameter values are used).
    u_limit_V : float
        DAC saturation.
    linear : bool
        Replace the S-curve by its tangent at the zero crossing (and Σ by its in-focus value).
    scurve_table : bool
        Evaluate the S-curve from its cubic Hermite table (:mod:`greybox.dvd.scurve_table`: error below 1e-6 of the
        curve's peak-to-peak, several times faster); False runs the exact model (the Gaussian model's quadrature)
        in every step. A curve the table cannot follow to 1e-6 (the analytical model's kinks) runs exactly.

    Raises
    ------
    InputError
        When the actuator is not SISO, the limit not positive, or the S-curve has no zero crossing between its peaks.
    """

    actuator: ParametricStateSpace
    scurve: SCurveModel
    u_limit_V: float = 2.0
    linear: bool = False  # replace the S-curve by its tangent at the zero crossing (and Σ by its in-focus value)
    scurve_table: bool = True  # evaluate the S-curve from its cubic Hermite table (False: the exact model)

    def __post_init__(self):
        if not self.actuator.is_siso:
            raise InputError("the actuator must be SISO")
        if not self.u_limit_V > 0:
            raise InputError(f"u_limit_V must be positive, got {self.u_limit_V!r}")
        p = self.scurve.full_parameters()
        feats = scurve_features(self.scurve, p)
        if feats.zero_crossing is None or not feats.slope_at_zero:
            raise InputError("the S-curve has no zero crossing between its peaks: the loop cannot lock")
        self._features = feats
        self.polarity = 1.0 if feats.slope_at_zero > 0 else -1.0
        names = self.scurve.parameters.names
        self._offset = float(p[names.index("offset")])
        self._p_no_offset = p.copy()
        self._p_no_offset[names.index("offset")] = 0.0
        _, self._sigma_focus = (float(v[0]) for v in self.scurve.fast_function(feats.zero_crossing, p))

    @property
    def slope_V_per_um(self) -> float:
        """|k_s|: the S-curve slope at its zero crossing in V/µm (the loop's polarity makes it positive)."""
        return abs(self._features.slope_at_zero) * 1e-6

    @property
    def zero_crossing_um(self) -> float:
        """The S-curve's zero crossing (the lock point) in µm.

        """
        return self._features.zero_crossing * 1e6

    @property
    def sigma_in_focus(self) -> float:
        """Σ at the zero crossing.

        """
        return self._sigma_focus

    def linearised(self) -> FocusLoop:
        """The same loop with the S-curve replaced by a linear gain (its slope at the zero crossing)."""
        return FocusLoop(self.actuator, self.scurve, self.u_limit_V, True, self.scurve_table)

    def exact(self) -> FocusLoop:
        """The same loop evaluating the exact S-curve model in every step (no table)."""
        return FocusLoop(self.actuator, self.scurve, self.u_limit_V, self.linear, False)

    @property
    def step_kind(self) -> str:
        """How the step evaluates the S-curve: "linear", "table:<digest>", or the model's kind (exact)."""
        if self.linear:
            return "linear"
        return f"table:{self.table.key}" if self.scurve_table and self.table is not None else self.scurve.kind

    @cached_property
    def table(self):
        """The S-curve's Hermite table (built once per curve; :mod:`greybox.dvd.scurve_table`), or None when the
        curve is not smooth enough for it (the uniform-ellipse model's kinks): the loop then runs the exact model."""
        try:
            return build_table(self.scurve, self._p_no_offset)
        except ComputationError:
            return None

    # the interface the PSD comparison of greybox.dvd.study uses for either loop
    def disturbance_um(self, disc: Disc, t: np.ndarray) -> np.ndarray:
        """The disc's vertical deviation at times t (what this loop rejects).

        """
        return disc.vertical_deviation(t)

    def disturbance_amplitudes_um(self, disc: Disc) -> np.ndarray:
        """The vertical deviation's harmonic amplitudes.

        """
        return disc.harmonic_amplitudes_um()

    def measurement_noise(self, disc: Disc, n: int, *, seed: int = 0) -> np.ndarray:
        """The disc's FE noise.

        """
        return disc.noise(n, seed=seed)

    def peak_level(self, fraction: float) -> float:
        """The e_F level (loop polarity) that marks the first peak of the up-sweep."""
        f = self._features
        first = f.e_max if self.polarity > 0 else -f.e_min
        base = self.polarity * self._offset
        return base + fraction * (first - base)

    # ---- running -------------------------------------------------------------------------------------------------
    def _constants(self, capture: RSController, main: RSController, seq: Sequence, disc: Disc, nc: int) -> np.ndarray:
        A0, B0, C0 = self.matrices()
        nx = A0.shape[0]
        _, const = _layouts(nx, self.delay, nc)
        pad = lambda v: np.pad(np.asarray(v, float), (0, nc - np.size(v)))  # noqa: E731
        n_int = max(1, int(round(seq.integrator_delay_s / self.Ts)))
        if self.linear:
            f = self._features
            scurve, offset = np.r_[f.slope_at_zero, self._sigma_focus, f.zero_crossing, np.zeros(N_PARAMETERS - 3)], 0.0
        else:  # the table, when used, is inside the compiled step; the parameters are passed either way
            scurve, offset = self._p_no_offset, self._offset
        return const.pack(
            A0=A0.ravel(order="F"), B0=B0, C0=C0, scurve=scurve, offset=offset, polarity=self.polarity,
            layer_dz=disc.layer_offsets_um(), rho=disc.layer_reflectivities(),
            Rc=pad(capture.R), Sc=pad(capture.S), Rm=pad(main.R), Sm=pad(main.S),
            ramp=[seq.ramp_low_V, seq.ramp_high_V, seq.ramp_rate_V_per_s * self.Ts],
            sigma_thr=seq.sigma_fraction * self._sigma_focus, peak_level=self.peak_level(seq.peak_fraction),
            n_int=n_int, u_limit=self.u_limit_V, kick=seq.kick_V, n_kick=seq.kick_samples,
            n_coast=seq.coast_samples, n_brake=seq.brake_samples)

    def _initial_state(self, nc: int, *, mode: int, u0: float, ramp: float) -> np.ndarray:
        A0, B0, C0 = self.matrices()
        nx = A0.shape[0]
        state, _ = _layouts(nx, self.delay, nc)
        x0 = np.linalg.solve(np.eye(nx) - A0, B0 * u0)  # at rest under the constant input u0
        return state.pack(x=x0, ubuf=np.full(self.delay, u0), eh=np.zeros(nc - 1), uh=np.zeros(nc - 1), mode=mode,
                          timer=0, ramp=ramp, dir=1.0, ubase=u0)

    def simulate(self, zd_um: np.ndarray, *, main: RSController, capture: RSController | None = None,
                 sequence: Sequence | None = None, disc: Disc | None = None, start: str = "locked",
                 noise: np.ndarray | None = None, commands: np.ndarray | None = None, focus_offset_um: float = 0.0,
                 lock_layer: int = 0, python_loop: bool = False) -> SimulationResult:
        """Run the loop over the disc deviation ``zd_um`` (one value per sample).

        ``start = "locked"`` starts closed with the main controller, lens at rest in focus; ``"search"`` starts the
        start-up sequence at the ramp's low end (lens at rest there). ``focus_offset_um`` is the disc surface's
        position relative to the focus of the lens at rest at 0 V (a start-up sets it to where the ramp finds it).
        ``commands`` holds 1 at the samples where a focus jump starts; ``lock_layer`` is the layer a locked start is
        locked on (0, or 1 on a dual-layer disc). ``python_loop`` runs the reference loop.
        """
        seq = sequence or Sequence()
        disc = disc or Disc(deviation_um=0.0)
        capture = capture or main
        zd, noise, commands = run_inputs(self.Ts, (main, capture), zd_um, "the disc deviation", noise=noise,
                                         commands=commands)
        n = zd.size
        nc = max(main.R.size, main.S.size, capture.R.size, capture.S.size, 2)
        p = self._constants(capture, main, seq, disc, nc)
        if lock_layer not in (0, 1) or (lock_layer == 1 and disc.layer_reflectivities()[1] == 0):
            raise InputError(f"lock_layer must be 0, or 1 on a dual-layer disc; got {lock_layer!r}")
        if start == "locked":
            layer_dz = disc.layer_offsets_um()[lock_layer]
            u0 = (focus_offset_um + layer_dz + float(zd[0]) - self.zero_crossing_um) / self.dc_gain_um_per_V()
            x0 = self._initial_state(nc, mode=LOCKED, u0=u0, ramp=u0)
        elif start == "search":
            x0 = self._initial_state(nc, mode=SEARCH, u0=seq.ramp_low_V, ramp=seq.ramp_low_V)
        else:
            raise InputError(f"start must be 'locked' or 'search', got {start!r}")
        W = np.vstack([zd + focus_offset_um, noise, commands])
        A0 = self.matrices()[0]
        layers = 2 if disc.layer_reflectivities()[1] != 0 else 1
        args = (self.step_kind, A0.shape[0], self.delay, nc, layers)
        Y = run_python_loop(_step(*args), x0, W, p) if python_loop else run_chunks(_chunk_runner(*args), x0, W, p)
        if not np.all(np.isfinite(Y)):
            raise ComputationError("the focus-loop simulation diverged (non-finite signals)")
        t = np.arange(n) * self.Ts
        return SimulationResult(t=t, e=Y[0], sigma=Y[1], z=Y[2], zd=zd + focus_offset_um, u=Y[3],
                                mode=Y[4].astype(int), Ts=self.Ts, zero_crossing_um=self.zero_crossing_um,
                                sigma_threshold=seq.sigma_fraction * self._sigma_focus, controller=main.name)

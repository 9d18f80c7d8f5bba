"""Start-up (focus search and capture) and focus jumps of the DVD focus loop, and how their outcome is judged.

Start-up (seed Fig. 3.4, and how drives do it): the laser is on and the lens is ramped (a triangle) through focus.
The sequencer of :mod:`greybox.dvd.focus_loop` waits for the sum signal Σ to cross its threshold, then for the first FE
peak, then closes the loop at the FE zero crossing with the capture controller, and enables the main controller (with
its integrator) after a delay. A lost focus (Σ below threshold after closing) sends it back to searching.

The verdict is read off the simulated signals, not assumed:

- ``locked``: the run ends locked (integrator on) and the defocus stays within ``lock_tolerance_um`` of the lock point
  from ``lock_time_s`` to the end;
- each closing of the loop is an attempt; an attempt that loses focus is an **overshoot** and is reported with the
  lens speed relative to the disc at closing and how far past the zero crossing it went;
- no Σ above threshold during the whole run: **no S-curve** (no disc, or no reflection);
- residual_rms_um and max_abs_error_um are taken over the last ``residual_window_s`` of the run when locked.

Focus jump (dual-layer disc, layers about 55 µm apart): from lock on layer 0 the controller output is held, a kick
pulse and a brake pulse (lengths from the actuator's exact step response, :func:`kick_brake_samples`) move the lens to
layer 1, and the loop re-closes as soon as Σ sees that layer. ``relocked`` and ``jump_time_s`` (command to settled
within tolerance of layer 1) are judged like a start-up.

One definition of "locked" for the numbers and the figures: the lock (re-lock) time is the first sample from which the
loop is closed — by the capture controller or the main one — and the defocus stays within ``lock_tolerance_um`` of the
lock point to the end of the run (:meth:`~greybox.dvd.loop_engine.LoopSignals.settled_from`, the one definition
of both loops). The sequencer's mode ``locked`` in the trace is a different
moment: the main controller (with its integrator) taking over, ``integrator_delay_s`` after the loop closed; the
results report it too (``main_on_s``) and :func:`plot_trace` marks both.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from greybox.errors import InputError
from greybox.rs import RSController

from ..disc import Disc
from ..focus_loop import CAPTURE, LOCKED, MODES, SEARCH, FocusLoop, Sequence, SimulationResult
from ..loop_engine import run_samples, smooth_start

__all__ = ["StartupResult", "JumpResult", "run_startup", "run_jump", "kick_brake_samples", "closings", "plot_trace"]


def closings(mode: np.ndarray) -> np.ndarray:
    """Samples at which the loop closes (the sequencer enters capture from an open-loop mode).

    Parameters
    ----------
    mode : numpy.ndarray
        The focus sequencer's mode per sample.

    Returns
    -------
    numpy.ndarray
        The sample indices.
    """
    return np.nonzero((mode[1:] == CAPTURE) & (mode[:-1] != CAPTURE) & (mode[:-1] != LOCKED))[0] + 1


def _attempts(result: SimulationResult) -> list[dict]:
    """Every closing of the loop, with the relative lens speed at closing and what became of it."""
    mode = result.mode
    closes = closings(mode)
    out = []
    defocus = result.defocus_um
    for i, k in enumerate(closes):
        end = closes[i + 1] if i + 1 < len(closes) else mode.size
        lost = np.nonzero(mode[k:end] == SEARCH)[0]
        stop = k + int(lost[0]) if lost.size else end
        speed = (defocus[k] - defocus[max(k - 1, 0)]) / result.Ts * 1e-3  # µm/s → mm/s
        entry = {"closed_at_s": float(result.t[k]), "speed_mm_per_s": float(speed),
                 "max_excursion_um": float(np.max(np.abs(defocus[k:stop]))) if stop > k else 0.0,
                 "outcome": "lost focus (overshoot)" if lost.size else "held"}
        if lost.size:
            entry["lost_at_s"] = float(result.t[stop])
        out.append(entry)
    return out


@dataclass
class StartupResult:
    """The outcome of a start-up.

    Attributes
    ----------
    locked : bool
        The loop locked and held within the tolerance.
    lock_time_s : float or None
        From the ramp's start to lock.
    residual_rms_um, max_abs_error_um : float or None
        Defocus after lock.
    attempts : list of dict
        Every closing (speed, excursion, outcome).
    failure : str or None
        Why it did not lock.
    sigma_max : float
        The largest Σ seen.
    signals : SimulationResult
        The traces.
    controller : str
        The main controller's name.
    settings : dict
        The start-up settings used.
    note : str or None
        For example: locked, but only after overshoots.
    main_on_s : float or None
        From the ramp's start to the main controller (integrator) taking over for good: the sequencer's mode
        ``locked`` in the trace, after ``lock_time_s`` when the capture controller already holds focus.
    """
    locked: bool
    lock_time_s: float | None
    residual_rms_um: float | None
    max_abs_error_um: float | None
    attempts: list
    failure: str | None
    sigma_max: float
    signals: SimulationResult
    controller: str
    settings: dict = field(default_factory=dict)
    note: str | None = None  # e.g. locked, but only after overshoots
    main_on_s: float | None = None  # from the ramp's start to the main controller's take-over (mode "locked")

    def to_dict(self) -> dict:
        """The verdict, times, errors, attempts and settings, JSON-ready.

        """
        return {"locked": self.locked, "lock_time_s": self.lock_time_s, "main_on_s": self.main_on_s,
                "residual_rms_um": self.residual_rms_um,
                "max_abs_error_um": self.max_abs_error_um, "failure": self.failure, "note": self.note,
                "attempts": self.attempts,
                "sigma_max": self.sigma_max, "sigma_threshold": self.signals.sigma_threshold,
                "controller": self.controller, "settings": self.settings}

    def text(self) -> str:
        """A short summary.

        """
        lines = [f"start-up with {self.controller}: " + ("LOCKED" if self.locked else "NOT LOCKED")]
        if self.locked:
            tol = self.settings.get("lock_tolerance_um", 1.0)
            main = "" if self.main_on_s is None else f"; main controller on at {self.main_on_s * 1e3:.2f} ms"
            lines.append(f"  lock time (settled within ±{tol:g} µm, loop closed) {self.lock_time_s * 1e3:.2f} ms{main}; "
                         f"residual rms {self.residual_rms_um:.4f} µm, max |error| {self.max_abs_error_um:.4f} µm")
        for text in (self.failure, self.note):
            if text:
                lines.append(f"  {text}")
        for a in self.attempts:
            lines.append(f"  closed at {a['closed_at_s'] * 1e3:.2f} ms at {a['speed_mm_per_s']:+.1f} mm/s: "
                         f"{a['outcome']} (max excursion {a['max_excursion_um']:.2f} µm)")
        return "\n".join(lines)

    def plot(self, axes=None):
        """The FE trace (e_F, Σ, defocus, u and the sequencer mode).

        """
        return plot_trace(self.signals, axes=axes, title=f"Focus start-up, {self.controller}",
                          settled_s=self.lock_time_s, main_on_s=self.main_on_s,
                          tolerance_um=self.settings.get("lock_tolerance_um"))


@dataclass
class JumpResult:
    """The outcome of a focus jump.

    Attributes
    ----------
    relocked : bool
        The loop re-locked on the target layer.
    jump_time_s : float or None
        From the jump command to settling within the tolerance.
    kick_samples, brake_samples : int
        Pulse lengths.
    kick_V : float
        The kick, signed.
    distance_um : float
        The jump (> 0: layer 0 → 1).
    predicted_miss_um : float
        The open-loop miss predicted from the actuator's step response.
    residual_rms_um, max_abs_error_um : float or None
        Defocus after re-lock.
    failure : str or None
        Why it did not re-lock.
    signals : SimulationResult
        The traces.
    controller : str
        The main controller's name.
    from_layer, to_layer : int
        The layers.
    main_on_s : float or None
        From the jump command to the main controller (integrator) taking over for good: the sequencer's mode
        ``locked`` in the trace, after ``jump_time_s`` when the capture controller already holds the new layer.
    command_s : float
        When the jump was commanded (seconds from the start of the run).
    tolerance_um : float
        The settling tolerance of ``jump_time_s``.
    """
    relocked: bool
    jump_time_s: float | None
    kick_samples: int
    brake_samples: int
    kick_V: float
    distance_um: float
    predicted_miss_um: float
    residual_rms_um: float | None
    max_abs_error_um: float | None
    failure: str | None
    signals: SimulationResult
    controller: str
    from_layer: int = 0
    to_layer: int = 1
    main_on_s: float | None = None  # from the command to the main controller's take-over (mode "locked")
    command_s: float = 0.0  # when the jump was commanded, from the start of the run
    tolerance_um: float = 1.0

    def to_dict(self) -> dict:
        """The verdict, times, pulses and errors, JSON-ready.

        """
        Ts = self.signals.Ts
        return {"relocked": self.relocked, "jump_time_s": self.jump_time_s, "main_on_s": self.main_on_s,
                "tolerance_um": self.tolerance_um, "distance_um": self.distance_um,
                "from_layer": self.from_layer, "to_layer": self.to_layer,
                "kick_V": self.kick_V, "kick_s": self.kick_samples * Ts, "brake_s": self.brake_samples * Ts,
                "predicted_miss_um": self.predicted_miss_um, "residual_rms_um": self.residual_rms_um,
                "max_abs_error_um": self.max_abs_error_um, "failure": self.failure, "controller": self.controller}

    def text(self) -> str:
        """A short summary.

        """
        head = (f"focus jump of {self.distance_um:+g} µm (layer {self.from_layer} → {self.to_layer}) with "
                f"{self.controller}: " + ("RELOCKED" if self.relocked else "NOT RELOCKED"))
        lines = [head, f"  kick {self.kick_V:+g} V for {self.kick_samples * self.signals.Ts * 1e3:.3f} ms, brake for "
                       f"{self.brake_samples * self.signals.Ts * 1e3:.3f} ms"]
        if self.relocked:
            main = "" if self.main_on_s is None else f"; main controller on at {self.main_on_s * 1e3:.3f} ms"
            lines.append(f"  jump time (command to settled within ±{self.tolerance_um:g} µm of layer {self.to_layer}, "
                         f"loop closed) {self.jump_time_s * 1e3:.3f} ms{main}; residual rms {self.residual_rms_um:.4f} µm")
        if self.failure:
            lines.append(f"  {self.failure}")
        return "\n".join(lines)

    def plot(self, axes=None):
        """The FE trace around the jump.

        """
        at = lambda v: None if v is None else self.command_s + v  # noqa: E731
        return plot_trace(self.signals, axes=axes, title=f"Focus jump, {self.controller}",
                          reference_um=-abs(self.distance_um),  # layer 1's lock point; layer 0's is 0
                          settled_s=at(self.jump_time_s), main_on_s=at(self.main_on_s), command_s=self.command_s,
                          tolerance_um=self.tolerance_um)


def kick_brake_samples(loop: FocusLoop, distance_um: float, kick_V: float) -> tuple[int, int, float]:
    """Kick and brake lengths (samples) that move the lens by ``distance_um`` and leave it nearly at rest.

    The actuator's own step response s(k) (exact, with its spring) gives the position after a kick of n_k samples and a
    brake of n_b samples: kick·(s(n_k + n_b) − 2 s(n_b)); velocity likewise. The pair minimising the miss distance plus
    the residual velocity times one millisecond is chosen on a grid up to four times the double-integrator estimate
    √(D/a) (vectorised).

    Parameters
    ----------
    loop : FocusLoop
        The loop (its sampled actuator).
    distance_um : float
        The jump, signed.
    kick_V : float
        The pulse, signed like the lens travel it causes.

    Returns
    -------
    tuple of (int, int, float)
        (n_k, n_b, the predicted miss in µm).

    Raises
    ------
    InputError
        When the distance or the kick is zero, or the kick pushes away from the target.
    """
    if kick_V == 0 or distance_um == 0:
        raise InputError("a focus jump needs a non-zero distance and kick voltage")
    if np.sign(kick_V) * np.sign(distance_um) * np.sign(loop.dc_gain_um_per_V()) < 0:
        raise InputError("kick_V must push the lens towards the target layer (same sign as the distance)")
    A0, B0, C0 = loop.matrices()
    # acceleration per volt above the resonance: from two steps of the step response (s(2) ≈ a Ts² for a ZOH input)
    x, s = np.zeros_like(B0), []
    estimate = None
    while estimate is None or len(s) < 4 * estimate + 20:
        s.append(float(C0 @ x))
        x = A0 @ x + B0
        if estimate is None and len(s) > 8:
            a = abs(s[-1]) * 2 / ((len(s) - 1 - loop.delay) * loop.Ts) ** 2 * abs(kick_V)
            estimate = int(np.ceil(np.sqrt(abs(distance_um) / a) / loop.Ts)) if a > 0 else 1000
            estimate = min(estimate, 1500)
    s = np.asarray(s)
    k = np.arange(1, (s.size - 2) // 2 + 1)
    nk, nb = np.meshgrid(k, k, indexing="ij")
    pos = kick_V * (s[nk + nb] - 2 * s[nb])
    vel = kick_V * ((s[nk + nb] - s[nk + nb - 1]) - 2 * (s[nb] - s[nb - 1])) / loop.Ts  # µm/s
    cost = np.abs(pos - distance_um) + np.abs(vel) * 1e-3
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return int(nk[i, j]), int(nb[i, j]), float(pos[i, j] - distance_um)


def run_startup(loop: FocusLoop, *, main: RSController, capture: RSController, disc: Disc, sequence: Sequence,
                duration_s: float = 0.08, focus_offset_um: float = 300.0, lock_tolerance_um: float = 1.0,
                residual_window_s: float = 0.02, seed: int = 0) -> StartupResult:
    """Simulate a start-up (search from the ramp's low end) and judge it.

    Parameters
    ----------
    loop : FocusLoop
        The loop.
    main, capture : RSController
        The main controller and the capture controller.
    disc : Disc
        The disc (``present=False`` for none).
    sequence : Sequence
        The sequencer settings.
    duration_s : float
        Simulated time.
    focus_offset_um : float
        The lens's distance from focus at the ramp's low end.
    lock_tolerance_um : float
        How close to the lock point counts as locked.
    residual_window_s : float
        The window after lock for the residual error.
    seed : int
        The noise seed.

    Returns
    -------
    StartupResult

    Raises
    ------
    InputError
        When the duration is shorter than 10 samples.
    """
    n, t = run_samples(duration_s, loop.Ts, "startup")
    result = loop.simulate(disc.vertical_deviation(t), main=main, capture=capture, sequence=sequence, disc=disc,
                           start="search", noise=disc.noise(n, seed=seed), focus_offset_um=focus_offset_um)
    attempts = _attempts(result)
    sigma_max = float(np.max(result.sigma))
    k = result.settled_from(lock_tolerance_um)
    locked, rms, worst = result.verdict(k, residual_window_s)
    if locked:
        failure = None
    elif sigma_max < result.sigma_threshold:
        gain = loop.dc_gain_um_per_V()
        reach = sorted((sequence.ramp_low_V * gain, sequence.ramp_high_V * gain))
        where = focus_offset_um - loop.zero_crossing_um
        outside = not reach[0] - 20 <= where <= reach[1] + 20  # 20 µm: about where Σ falls off
        failure = (f"no S-curve: the sum signal never reached the threshold {result.sigma_threshold:.3g} "
                   f"(max Σ = {sigma_max:.3g}); " + (
                       f"the focus ({where:.0f} µm) lies outside the ramp's reach ({reach[0]:.0f} to {reach[1]:.0f} "
                       "µm of lens travel)" if outside and disc.present else "no disc in the drive, or no reflection"))
    elif not attempts:
        failure = "the S-curve was seen but the loop never closed (no FE peak followed by a zero crossing)"
    elif all(a["outcome"] != "held" for a in attempts):
        a = attempts[0]
        failure = (f"overshoot: every attempt lost focus ({len(attempts)} attempts; the first closed at "
                   f"{a['speed_mm_per_s']:+.1f} mm/s and went {a['max_excursion_um']:.1f} µm past the zero "
                   "crossing): the ramp is too fast for the capture range")
    else:
        failure = f"the loop closed but did not settle within ±{lock_tolerance_um:g} µm by the end of the run"
    overshoots = sum(a["outcome"] != "held" for a in attempts)
    note = (f"locked after {overshoots} overshoot(s): the ramp is too fast for a first-sweep lock"
            if locked and overshoots else None)
    settings = {"ramp_rate_V_per_s": sequence.ramp_rate_V_per_s, "ramp_V": [sequence.ramp_low_V, sequence.ramp_high_V],
                "integrator_delay_s": sequence.integrator_delay_s, "focus_offset_um": focus_offset_um,
                "lock_tolerance_um": lock_tolerance_um, "duration_s": duration_s, "disc_present": disc.present}
    k_main = result.main_on_from() if locked else None
    return StartupResult(locked=locked, lock_time_s=float(t[k]) if locked else None, residual_rms_um=rms,
                         max_abs_error_um=worst, attempts=attempts, failure=failure, sigma_max=sigma_max,
                         signals=result, controller=main.name, settings=settings, note=note,
                         main_on_s=None if k_main is None else float(t[k_main]))


def run_jump(loop: FocusLoop, *, main: RSController, capture: RSController, disc: Disc, sequence: Sequence,
             distance_um: float = 55.0, kick_V: float = 1.0, jump_at_s: float = 0.03, duration_s: float = 0.05,
             fade_s: float = 0.02, lock_tolerance_um: float = 1.0, residual_window_s: float = 0.01,
             seed: int = 0) -> JumpResult:
    """Jump between the layers of a dual-layer disc and judge the re-lock: ``distance_um`` > 0 from layer 0 to layer 1
    (away from the lens rest position), < 0 from layer 1 back to layer 0. ``kick_V`` is the pulse's magnitude; its
    sign follows the direction.

    The run starts locked with the disc's deviation eased in over ``fade_s`` (so the loop is in its steady tracking
    state when the jump command comes at ``jump_at_s``).

    Parameters
    ----------
    loop : FocusLoop
        The loop.
    main, capture : RSController
        The main controller and the capture controller.
    disc : Disc
        A dual-layer disc.
    sequence : Sequence
        The sequencer settings.
    distance_um : float
        The jump, signed.
    kick_V : float
        The pulse's magnitude.
    jump_at_s, duration_s, fade_s : float
        When the jump command comes, the simulated time, the deviation's fade-in.
    lock_tolerance_um : float
        How close to the target counts as re-locked.
    residual_window_s : float
        The window after re-lock for the residual error.
    seed : int
        The noise seed.

    Returns
    -------
    JumpResult

    Raises
    ------
    InputError
        When the disc has no second layer at about that distance, or the jump command lies outside the run.
    """
    if disc.layers != 2 or abs(disc.layer_spacing_um - abs(distance_um)) > 0.5 * disc.layer_spacing_um:
        raise InputError(f"a focus jump of {distance_um:g} µm needs a dual-layer disc with about that layer spacing "
                         f"(disc has {disc.layers} layer(s), spacing {disc.layer_spacing_um:g} µm)")
    n = int(round(duration_s / loop.Ts))
    k_jump = int(round(jump_at_s / loop.Ts))
    if not 0 < k_jump < n:
        raise InputError(f"jump_at_s = {jump_at_s!r} must lie inside the run (duration_s = {duration_s!r})")
    kick_V = abs(kick_V) * np.sign(distance_um) * np.sign(loop.dc_gain_um_per_V())
    nk, nb, miss = kick_brake_samples(loop, distance_um, kick_V)
    from_layer, to_layer = (0, 1) if distance_um > 0 else (1, 0)
    seq = replace(sequence, kick_V=kick_V, kick_samples=nk, coast_samples=0, brake_samples=nb)
    t = np.arange(n) * loop.Ts
    commands = np.zeros(n)
    commands[k_jump] = 1.0
    zd = disc.vertical_deviation(t) * smooth_start(t, fade_s)
    result = loop.simulate(zd, main=main, capture=capture, sequence=seq, disc=disc, start="locked",
                           noise=disc.noise(n, seed=seed), commands=commands, lock_layer=from_layer)
    # locked on layer l, z_d + Δ_l − z = zero crossing: the defocus relative to layer 0's lock point is −Δ_l
    target = -disc.layer_offsets_um()[to_layer]
    k = result.settled_from(lock_tolerance_um, reference_um=target, after=k_jump + nk + nb)
    relocked, rms, worst = result.verdict(k, residual_window_s, target)
    failure = None
    if not relocked:
        final = MODES[int(result.mode[-1])]
        failure = (f"did not re-lock on layer {to_layer} (final mode {final}, final defocus from layer {to_layer} "
                   f"{result.defocus_um[-1] - target:+.2f} µm)")
    k_main = result.main_on_from(after=k_jump) if relocked else None
    return JumpResult(relocked=relocked, jump_time_s=float(t[k] - t[k_jump]) if relocked else None, kick_samples=nk,
                      brake_samples=nb, kick_V=kick_V, distance_um=distance_um, predicted_miss_um=miss,
                      residual_rms_um=rms, max_abs_error_um=worst, failure=failure, signals=result,
                      controller=main.name, from_layer=from_layer, to_layer=to_layer,
                      main_on_s=None if k_main is None else float(t[k_main] - t[k_jump]), command_s=float(t[k_jump]),
                      tolerance_um=float(lock_tolerance_um))


def plot_trace(result: SimulationResult, axes: object = None, *, title: str = "", reference_um: float = 0.0,
               settled_s: float | None = None, main_on_s: float | None = None, command_s: float | None = None,
               tolerance_um: float | None = None) -> object:
    """The FE trace of a run (the analogue of seed Fig. 3.4): e_F and Σ, the defocus with u, the sequencer's mode,
    and a zoom of e_F and Σ over ±1.5 ms around the first closing of the loop (the S-curve as the lens passes focus).
    ``axes``: four axes to draw into, or None for a new figure.

    ``settled_s`` (the lock time of the verdict: closed and within ± ``tolerance_um`` to the end), ``main_on_s`` (the
    sequencer's mode ``locked``: the main controller on) and ``command_s`` (a jump command), in seconds from the start
    of the run, are marked on the defocus and mode panels and named in the legend with the times the text reports.

    Parameters
    ----------
    result : SimulationResult
        The run.
    axes : sequence of matplotlib Axes, optional
        Four axes to draw into (a new figure when None).
    title : str
        The title of the first panel.
    reference_um : float
        The target's lock point (a jump's layer) on the defocus panel.
    settled_s, main_on_s, command_s : float, optional
        The moments marked (see above).
    tolerance_um : float, optional
        The lock tolerance, drawn as a band around ``reference_um``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    if axes is None:
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(4, 1, figsize=(8, 10.5), gridspec_kw={"height_ratios": [1.2, 1, 1.1, 1.2]})
    else:
        fig = axes[0].figure
    t_ms = result.t * 1e3
    axes[0].plot(t_ms, result.e, lw=0.8, label="e_F (V)")
    axes[0].plot(t_ms, result.sigma, lw=0.8, label="Σ (V)")
    axes[0].axhline(result.sigma_threshold, color="grey", ls=":", lw=0.8, label="Σ threshold")
    axes[0].set_ylabel("e_F, Σ (V)")
    axes[0].set_xlabel("t (ms)")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title(title)
    defocus = result.defocus_um
    traces = axes[1].plot(t_ms, np.clip(defocus, -40 + min(reference_um, 0), 40 + max(reference_um, 0)), lw=0.8,
                          label="defocus z_d − z (µm)")
    if reference_um:
        axes[1].axhline(reference_um, color="grey", ls=":", lw=0.8)
    axes[1].set_ylabel("z_d − z (µm, clipped)")
    axes[1].set_xlabel("t (ms)")
    twin = axes[1].twinx()
    traces += twin.plot(t_ms, result.u, lw=0.6, color="tab:green", alpha=0.7, label="actuator voltage u (V)")
    twin.set_ylabel("u (V)", color="tab:green")
    axes[2].step(t_ms, result.mode, where="post", lw=0.8)
    axes[2].set_yticks(range(len(MODES)), MODES, fontsize=7)
    axes[2].set_ylim(-0.5, len(MODES) + 4.0)  # room above the modes for the legend
    axes[2].set_ylabel("sequencer mode")
    axes[2].set_xlabel("t (ms)")
    origin = 0.0 if command_s is None else command_s * 1e3
    since = "after the command" if command_s is not None else "after the start"
    if tolerance_um is not None and settled_s is not None:
        traces.append(axes[1].axhspan(reference_um - tolerance_um, reference_um + tolerance_um, color="C1", alpha=0.25,
                                      lw=0, label=f"lock tolerance ±{tolerance_um:g} µm"))
    twin.legend(handles=traces, loc="lower left", bbox_to_anchor=(0.01, 0.07), fontsize=7, framealpha=0.9)
    marks = [(command_s, "k", ":", "jump command"),
             (settled_s, "C3", "--", f"{'re-lock' if command_s is not None else 'lock'} time: settled within "
                                     f"±{tolerance_um or 0:g} µm, loop closed ({(settled_s or 0) * 1e3 - origin:.2f} ms "
                                     f"{since})"),
             (main_on_s, "C2", "-.", f"mode 'locked': main controller on ({(main_on_s or 0) * 1e3 - origin:.2f} ms "
                                     f"{since})")]
    handles = []
    for when, colour, ls, label in marks:
        if when is None:
            continue
        for ax in axes[1:3]:
            line = ax.axvline(when * 1e3, color=colour, ls=ls, lw=1.0, label=label)
        handles.append(line)
    if handles:
        axes[2].legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.9)  # the modes above the trace's
    for ax in axes[1:3]:
        ax.sharex(axes[0])
    closes = closings(result.mode)
    zoom = axes[3]
    if closes.size:
        k = int(closes[0])
        half = int(round(1.5e-3 / result.Ts))
        sl = slice(max(k - half, 0), min(k + half, t_ms.size))
        zoom.plot(t_ms[sl], result.e[sl], lw=0.9, label="e_F (V)")
        zoom.plot(t_ms[sl], result.sigma[sl], lw=0.9, label="Σ (V)")
        zoom.axvline(t_ms[k], color="red", lw=0.8, ls="--", label="loop closed")
        zoom.set_title("zoom on the first closing", fontsize=9)
        zoom.legend(loc="upper left", fontsize=8)
    else:
        zoom.text(0.5, 0.5, "the loop never closed", ha="center", va="center", transform=zoom.transAxes)
    zoom.set_xlabel("t (ms)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig

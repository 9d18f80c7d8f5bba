"""The DVD focus-loop case study: K_RS3 against K_act on |S_yp|, margins, e_F PSD and actuator uncertainty.

- |S_yp| of both loops (seed Fig. 4.2), and the margins of :func:`greybox.control_design.sensitivity.margins`.
- The e_F PSD (Welch, Hann, 50 % overlap) of the nonlinear simulated loop with the worst-case disc at each rotation
  frequency (Figs. 4.3, 4.4), read at f_rot and its harmonics 2–4. Segments hold a whole number of revolutions, so the
  harmonics fall on bins. The linear prediction k_s·a_h·|S_yp(f_h)| of each harmonic's amplitude is reported beside it
  (a cross-check: the two agree while the loop stays in the S-curve's linear range).
- Robustness: both controllers on a grid over the actuator's uncertainty box (f0 ±20 %, ζ ±50 %, sensitivity ±30 % by
  default, three points per parameter): stability and margins at every point.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from greybox.control_design.sensitivity import Loop
from greybox.errors import InputError
from greybox.rs import RSController

from .actuator import uncertainty_set
from .controllers import RSDesign, StandardDesign, loop_margins
from .disc import Disc
from .loop_engine import ActuatorLoop, psd_at, segment_length, smooth_start, welch_psd

__all__ = ["PSDCase", "ControllerComparison", "compare_psd", "robustness_over_actuator", "robustness_lines",
           "plot_syp_and_psd", "fight_psd", "fixed_point_study",
           "measured_syp", "summarise_measured", "plot_measured_syp", "fair_fight",
           "plot_syp", "plot_sup", "plot_psd", "syp_db"]

HARMONICS = 4  # f_rot and its first three harmonics


def syp_db(loop: ActuatorLoop, controller: RSController, f_hz) -> np.ndarray:
    A, B, d = loop.design_plant()
    w = 2 * math.pi * np.asarray(f_hz, float) * loop.Ts
    return 20 * np.log10(np.abs(Loop(A, B, d, controller.R, controller.S, loop.Ts).response("Syp", w)))


@dataclass
class PSDCase:
    f_rot_hz: float
    controller: str
    rms_error_um: float
    max_abs_error_um: float
    harmonics: list
    stayed_locked: bool
    f: np.ndarray = field(repr=False, default=None)
    psd: np.ndarray = field(repr=False, default=None)

    def to_dict(self) -> dict:
        return {"f_rot_hz": self.f_rot_hz, "rms_error_um": self.rms_error_um, "max_abs_error_um": self.max_abs_error_um,
                "stayed_locked": self.stayed_locked, "harmonics": self.harmonics}


@dataclass
class ControllerComparison:
    """Controllers side by side: margins and e_F PSD cases.

    Attributes
    ----------
    controllers : list of RSController
        In the order compared.
    margins : dict
        Name → Margins on the nominal loop.
    cases : dict
        Name → list of PSDCase, one per disc.
    tolerance_um : float
        The accuracy requirement: the focus loop's depth of focus or the radial loop's tracking tolerance.
    segment_samples : dict
        f_rot → samples per Welch segment.
    tolerance : {"depth_of_focus", "tracking_tolerance"}
        Which requirement ``tolerance_um`` is: the JSON names it ``<tolerance>_um`` and ``within_<tolerance>``.
    """
    controllers: list          # RSController
    margins: dict              # name → Margins
    cases: dict                # name → [PSDCase]
    tolerance_um: float
    segment_samples: dict      # f_rot → samples per Welch segment
    tolerance: str = "depth_of_focus"

    def to_dict(self) -> dict:
        """Per controller: order, R, S, margins, worst rms and max error, harmonics and cases.

        """
        out = []
        for c in self.controllers:
            cases = self.cases[c.name]
            harmonics = [dict(h, f_rot_hz=case.f_rot_hz) for case in cases for h in case.harmonics]
            out.append({"name": c.name, "order": c.order, "R": c.R.tolist(), "S": c.S.tolist(),
                        "description": c.description, "margins": self.margins[c.name].to_dict(),
                        "rms_error_um": max(case.rms_error_um for case in cases),
                        "max_abs_error_um": max(case.max_abs_error_um for case in cases),
                        f"within_{self.tolerance}": all(case.max_abs_error_um <= self.tolerance_um for case in cases),
                        "harmonics": harmonics, "cases": [case.to_dict() for case in cases]})
        return {"controllers": out, f"{self.tolerance}_um": self.tolerance_um,
                "welch_segment_samples": {str(k): v for k, v in self.segment_samples.items()}}


def _one_case(loop: ActuatorLoop, controller: RSController, disc: Disc, *, duration_s, settle_s, fade_s, segment, seed):
    n = int(round(duration_s / loop.Ts))
    t = np.arange(n) * loop.Ts
    zd = loop.disturbance_um(disc, t) * smooth_start(t, fade_s)
    noise = loop.measurement_noise(disc, n, seed=seed)
    run = loop.simulate(zd, main=controller, disc=disc, start="locked", noise=noise)
    k0 = int(round(settle_s / loop.Ts))
    if n - k0 < segment:
        raise InputError(f"[psd] duration_s − settle_s holds {n - k0} samples, fewer than one Welch segment "
                               f"({segment}); lengthen duration_s")
    e = run.e[k0:]
    f, psd = welch_psd(e, loop.Ts, segment)
    defocus = run.error_um[k0:]
    amplitudes = loop.disturbance_amplitudes_um(disc)
    enbw = 1.5 * (f[1] - f[0])  # Hann
    frequencies = disc.f_rot_hz * np.arange(1, HARMONICS + 1)
    gains = 10 ** (syp_db(loop, controller, frequencies) / 20)
    harmonics = []
    for h, (fh, g) in enumerate(zip(frequencies, gains), start=1):
        a = amplitudes[h - 1] if h <= amplitudes.size else 0.0
        predicted = loop.slope_V_per_um * a * g
        entry = {"harmonic": h, "f_hz": float(fh), "psd_db": 10 * math.log10(max(psd_at(f, psd, fh), 1e-300)),
                 "disc_amplitude_um": float(a)}
        entry["linear_prediction_db"] = 10 * math.log10(predicted**2 / 2 / enbw) if predicted > 0 else None
        harmonics.append(entry)
    return PSDCase(disc.f_rot_hz, controller.name, float(np.sqrt(np.mean(defocus**2))), float(np.max(np.abs(defocus))),
                   harmonics, run.held, f, psd)


def compare_psd(loop: ActuatorLoop, controllers: list[RSController], discs: list[Disc], *, duration_s: float = 1.0,
                settle_s: float = 0.1, fade_s: float = 0.05, segment_target: int = 32768, seed: int = 0,
                depth_of_focus_um: float | None = None, tracking_tolerance_um: float | None = None,
                progress: Callable | None = None) -> ControllerComparison:
    """Simulate every controller with every disc (same noise for all controllers) and read the e_F PSD.

    Parameters
    ----------
    loop : ActuatorLoop
        The nonlinear loop.
    controllers : list of RSController
        The controllers compared.
    discs : list of Disc
        One simulation per disc and controller (same noise for all controllers).
    duration_s, settle_s, fade_s : float
        Simulated time, the transient left out of the PSD, the deviation's fade-in.
    segment_target : int
        About this many samples per Welch segment (a whole number of revolutions).
    seed : int
        The noise seed.
    depth_of_focus_um, tracking_tolerance_um : float, optional
        The accuracy requirement reported beside the errors, under its own name: the focus loop's depth of focus
        (0.2 µm when neither is given) or the radial loop's tracking tolerance; not both.
    progress : callable, optional
        ``progress(done, total, None)`` after each simulation.

    Returns
    -------
    ControllerComparison

    Raises
    ------
    InputError
        When both tolerances are given, or a run is shorter than one Welch segment.
    """
    if depth_of_focus_um is not None and tracking_tolerance_um is not None:
        raise InputError("give depth_of_focus_um (focus) or tracking_tolerance_um (radial), not both")
    tolerance = ("tracking_tolerance", tracking_tolerance_um) if tracking_tolerance_um is not None else (
        "depth_of_focus", 0.2 if depth_of_focus_um is None else depth_of_focus_um)
    A, B, d = loop.design_plant()
    cases, segs = {c.name: [] for c in controllers}, {}
    mg = {c.name: loop_margins(A, B, d, c.R, c.S, loop.Ts) for c in controllers}
    done, total = 0, len(discs) * len(controllers)
    for disc in discs:
        segs[disc.f_rot_hz] = segment = segment_length(1.0 / loop.Ts, disc.f_rot_hz, segment_target)
        for c in controllers:
            cases[c.name].append(_one_case(loop, c, disc, duration_s=duration_s, settle_s=settle_s, fade_s=fade_s,
                                           segment=segment, seed=seed))
            done += 1
            if progress:
                progress(done, total, None)
    return ControllerComparison(list(controllers), mg, cases, tolerance[1], segs, tolerance[0])


def robustness_over_actuator(loop: ActuatorLoop, controllers: list[RSController], relative: dict, *,
                             points: int = 3, harmonics_hz: Sequence[float] = ()) -> dict:
    """Stability, margins and robust performance of each controller at every point of the actuator's uncertainty
    grid: with ``harmonics_hz``, |S_yp| of the linearised loop at those frequencies on every plant (the e_F PSD at a
    harmonic of the disc's deviation is |S_yp|² times the deviation's line, so this is the PSD's robust version).

    Parameters
    ----------
    loop : ActuatorLoop
        The nominal loop (its actuator model is varied).
    controllers : list of RSController
        The controllers.
    relative : dict
        Parameter → relative half-range of the uncertainty box.
    points : int
        Grid points per parameter.
    harmonics_hz : sequence of float
        Frequencies for the robust performance (the disc's harmonics).

    Returns
    -------
    dict
        The ranges, the number of plants and per controller: all_stable, unstable points, the worst margins and,
        with ``harmonics_hz``, ``performance`` = {f_hz, nominal_db, worst_db, worst_theta} (|S_yp| in dB; the first
        grid point is the nominal plant).
    """
    thetas = uncertainty_set(loop.actuator, relative, points=points)
    per = {c.name: [] for c in controllers}
    harmonics = np.asarray(harmonics_hz, dtype=float)
    w = 2 * math.pi * harmonics * loop.Ts
    for theta in thetas:
        A, B, d = loop.design_plant(theta)
        for c in controllers:
            m = loop_margins(A, B, d, c.R, c.S, loop.Ts)
            syp = 20 * np.log10(np.abs(Loop(A, B, d, c.R, c.S, loop.Ts).response("Syp", w))) if w.size else []
            per[c.name].append({"theta": theta, "stable": m.stable, "modulus": m.modulus, "phase_deg": m.phase_deg,
                                "gain_db": m.gain_db, "delay_s": m.delay_s, "syp_db": [float(v) for v in syp]})
    out = {"ranges": {k: [-v, v] for k, v in relative.items()}, "points_per_parameter": points,
           "n_plants": len(thetas), "controllers": []}
    for c in controllers:
        rows = per[c.name]
        worst = min(rows, key=lambda r: r["modulus"])
        fin = lambda v: v if math.isfinite(v) else None  # noqa: E731
        out["controllers"].append({
            "name": c.name, "all_stable": all(r["stable"] for r in rows),
            "unstable_points": [r["theta"] for r in rows if not r["stable"]],
            "min_modulus": worst["modulus"], "worst_modulus_theta": worst["theta"],
            "min_phase_deg": fin(min(r["phase_deg"] for r in rows)),
            "min_gain_db": fin(min(r["gain_db"] for r in rows)),
            "min_delay_s": fin(min(r["delay_s"] for r in rows)),
            "performance": [{"f_hz": float(f), "nominal_db": rows[0]["syp_db"][k],
                             "worst_db": max(r["syp_db"][k] for r in rows),
                             "worst_theta": max(rows, key=lambda r: r["syp_db"][k])["theta"]}
                            for k, f in enumerate(harmonics)],
            "points": [{**r, "phase_deg": fin(r["phase_deg"]), "gain_db": fin(r["gain_db"]), "delay_s": fin(r["delay_s"])}
                       for r in rows]})
    return out


def measured_syp(loop: ActuatorLoop, controller: RSController, *, duration_s: float = 3.0, rms_um: float = 0.08,
                 low_rms_um: float = 3.0, low_corner_hz: float = 300.0, segment: int = 8192,
                 noise_rms_V: float = 0.002, seed: int = 0) -> dict:
    """|S_yp| as a drive engineer measures it on the running (nonlinear) loop: a broadband disturbance p is added to
    the disc's vertical position (the loop's output disturbance), the loop runs locked with the FE noise of a real
    detector, and H = P_pe / P_pp from Welch cross-spectra of p and the measured e_F, divided by the S-curve's slope
    at its zero crossing (e_F ≈ slope·Δz in the linear range), is compared with the model's S_yp. p is white noise of
    ``rms_um`` plus white noise low-passed at ``low_corner_hz`` (third order) of ``low_rms_um``: the loop rejects
    the low band by 40–60 dB, so it needs the larger drive to stand above the FE noise, while the residual defocus
    stays well inside the S-curve's linear range.

    Parameters
    ----------
    loop : ActuatorLoop
        The loop.
    controller : RSController
        The controller in the loop.
    duration_s : float
        Length of the measurement.
    rms_um, low_rms_um : float
        RMS of the white and of the low-passed part of the disturbance.
    low_corner_hz : float
        Corner of the low-passed part.
    segment : int
        Welch segment length (Hann, 50 % overlap).
    noise_rms_V : float
        White FE noise.
    seed : int
        Seed of the disturbance and the noise.

    Returns
    -------
    dict
        ``f_hz``, ``measured_db``, ``model_db``, ``coherence`` (arrays on the Welch bins, 0 < f < fs/2), the model on
        a fine log grid for plots (``model_curve_hz``, ``model_curve_db``), the controller's name and the settings.
    """
    from scipy.signal import coherence, csd, welch

    n = int(round(duration_s / loop.Ts))
    if n < 2 * segment:
        raise InputError(f"measured S_yp: {n} samples hold fewer than two Welch segments of {segment}")
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    a = math.exp(-2 * math.pi * low_corner_hz * loop.Ts)
    low = lfilter([(1 - a) ** 3], np.poly([a, a, a]), rng.standard_normal(n))  # third order: little above the corner
    p = rms_um * rng.standard_normal(n) + low_rms_um * low / max(float(np.std(low)), 1e-300)
    run = loop.simulate(-p, main=controller, disc=Disc(deviation_um=0.0, eccentricity_um=0.0, noise_rms_V=noise_rms_V),
                        start="locked", noise=noise_rms_V * rng.standard_normal(n))
    y = run.e / loop.slope_V_per_um  # the defocus the FE signal reads, in µm
    fs = 1.0 / loop.Ts
    kw = {"fs": fs, "window": "hann", "nperseg": segment, "noverlap": segment // 2, "detrend": "constant"}
    f, Ppy = csd(p, y, **kw)
    _, Ppp = welch(p, **kw)
    _, coh = coherence(p, y, **kw)
    keep = (f > 0) & (f < fs / 2)
    f = f[keep]
    measured = 20 * np.log10(np.abs(Ppy[keep] / Ppp[keep]))
    return {"controller": controller.name, "f_hz": f, "measured_db": measured,
            "model_db": syp_db(loop, controller, f), "coherence": coh[keep], "rms_um": rms_um,
            "low_rms_um": low_rms_um, "low_corner_hz": low_corner_hz, "duration_s": duration_s, "segment": segment,
            "noise_rms_V": noise_rms_V, "max_abs_defocus_um": float(np.max(np.abs(run.defocus_um))),
            "model_curve_hz": (fine := np.logspace(1, math.log10(0.999 * fs / 2), 800)),
            "model_curve_db": syp_db(loop, controller, fine)}


def summarise_measured(m: dict, coherence_min: float = 0.9) -> dict:
    """A :func:`measured_syp` result in a few numbers: the bins where the coherence exceeds ``coherence_min``, their
    band and the largest and median |measured − model| there (dB), with the measurement's settings."""
    good = m["coherence"] > coherence_min
    err = np.abs(m["measured_db"] - m["model_db"])[good]
    return {"controller": m["controller"], "coherence_min": coherence_min, "bins": int(good.sum()),
            "of_bins": int(good.size),
            "band_hz": [float(m["f_hz"][good].min()), float(m["f_hz"][good].max())] if good.any() else None,
            "max_abs_error_db": float(err.max()) if err.size else None,
            "median_abs_error_db": float(np.median(err)) if err.size else None,
            "max_abs_defocus_um": m["max_abs_defocus_um"], "duration_s": m["duration_s"], "rms_um": m["rms_um"],
            "low_rms_um": m["low_rms_um"], "low_corner_hz": m["low_corner_hz"]}


def plot_measured_syp(measurements: list[dict], *, ax: object = None, coherence_min: float = 0.9):
    """The measured |S_yp| (dots where the coherence exceeds ``coherence_min``) over the model's (lines) for each
    controller: the analogue of seed Fig. 4.2 as measured on a drive."""
    fig, ax = _figure(ax, size=(10, 4.5))
    for k, m in enumerate(measurements):
        colour = f"C{k}"
        ax.semilogx(m["model_curve_hz"], m["model_curve_db"], color=colour, label=f"{m['controller']}: model")
        good = m["coherence"] > coherence_min
        ax.semilogx(m["f_hz"][good], m["measured_db"][good], ".", color=colour, markersize=3,
                    label=f"{m['controller']}: measured (coherence > {coherence_min:g})")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|S_yp| (dB)")
    ax.set_title("|S_yp| measured on the nonlinear loop (broadband disturbance, Welch) over the model")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return fig


def _rs3_family(x):
    """R = (1 + q⁻¹)(r0 + r1 q⁻¹ + r2 q⁻²), S = (1 − q⁻¹)(1 + s1 q⁻¹ + s2 q⁻²): the class of K_RS3 and of a Tustin
    lead-lag with an integrator and a roll-off, x = (r0, r1, r2, s1, s2)."""
    import casadi as ca

    r, s = x[0:3], ca.vertcat(1, x[3:5])
    return (ca.vertcat(r[0], r[0] + r[1], r[1] + r[2], r[2]), ca.vertcat(s[0], s[1] - s[0], s[2] - s[1], -s[2]))


def _lead_lag_grid(plants, family, x_center, step, *, Ts, objective_hz, reference, modulus_min, sup_max, grid_hz):
    """(τ dB, x) of the lead-lag's 3⁵ grid points x_center + step·{−1, 0, 1}⁵ that are stable on every plant and meet
    the modulus margins and the |S_up| bound on ``grid_hz``, best first."""
    import itertools

    import casadi as ca

    from greybox.polynomials import freq_response
    from greybox.rs import closed_loop_polynomial, delayed

    xs = ca.SX.sym("x", 5)
    R_sym, S_sym = family(xs)
    f = ca.Function("lead_lag", [xs], [R_sym, S_sym])
    w = 2 * math.pi * np.asarray(grid_hz, float) * Ts
    w_h = 2 * math.pi * np.asarray(objective_hz, float) * Ts
    a0, qb0 = freq_response(plants[0][0], w_h), freq_response(delayed(plants[0][1], plants[0][2]), w_h)
    responses = [(freq_response(A, w), freq_response(delayed(B, d), w)) for A, B, d in plants]
    out = []
    for offsets in itertools.product((-1.0, 0.0, 1.0), repeat=5):
        x = np.asarray(x_center, float) + step * np.asarray(offsets)
        R, S = (np.array(v).ravel() for v in f(x))
        if not all(np.all(np.abs(np.roots(closed_loop_polynomial(A, B, d, R, S))) < 1) for A, B, d in plants):
            continue
        r, s_ = freq_response(R, w), freq_response(S, w)
        ok = all(np.min(np.abs(a * s_ + qb * r) / np.abs(a * s_)) >= dm for (a, qb), dm in zip(responses, modulus_min))
        a, qb = responses[0]
        if not ok or np.max(np.abs(a * r / (a * s_ + qb * r))) > sup_max:
            continue
        rh, sh = freq_response(R, w_h), freq_response(S, w_h)
        syp = np.abs(a0 * sh / (a0 * sh + qb0 * rh))
        out.append((float(20 * np.log10(np.max(syp / reference))), x))
    return sorted(out, key=lambda item: item[0])


def fair_fight(loop: ActuatorLoop, standard: StandardDesign, designed: RSDesign, relative: dict, *, points: int = 3,
               f_rot_hz: Sequence[float] = (15.0, 33.0),
               modulus_min: float = 0.5, box_modulus_min: float = 0.29, starts: int = 4,
               grid_step: float = 0.7, max_order: int = 6) -> dict:
    """K_act as the rule tunes it, K_act_best, K_RS3 and K_RS3 refined, under the same constraints.

    The objective is the worst |S_yp| ratio to K_act's over the disc's harmonics f_rot·1..4 (dB; the e_F PSD at a
    harmonic moves by the same amount in the linear regime). The constraints are K_RS3's own: nominal modulus
    margin ≥ ``modulus_min``, max |S_up| ≤ K_RS3's, modulus margin ≥ ``box_modulus_min`` and stability on every
    plant of the uncertainty grid. K_act_best is the lead-lag K(s + ω_i)/s·(1 + s/ω_z)/(1 + s/ω_p)·1/(1 + s/ω_f)
    (Tustin, prewarped at the rule's crossover) optimised by IPOPT from the rule's tuning and from the ``starts`` − 1
    best points of a global grid search: every parameter × e^{−g, 0, +g} (g = ``grid_step``, 3⁵ = 243 points), each
    point kept only when stable with the margins and the |S_up| bound on every plant, ranked by the objective; the
    starts run in that order until two of them end within 0.01 dB of the best so far. K_RS3 refined is the same
    program over R', S' of K_RS3's class (:func:`greybox.control_design.fixed_order.fixed_order_design`), started at the
    Youla-and-reduction K_RS3 and never worse than it; K_RS3 refined matched is that refinement held, in addition,
    to K_act_best's own margins: its nominal modulus, gain, phase and delay margins on the nominal plant and its
    worst ones over the grid on every other plant (gain, phase and delay margins exactly, at their crossings),
    started from K_RS3 and from K_act_best itself, the better kept; the same matched program at orders 3 to
    ``max_order`` (:func:`greybox.dvd.order_fight.matched_order_curve`, each order from the previous optimum padded)
    is the order curve. Margins (nominal and worst over the grid, delay margin included) are recomputed for each
    result. ``loop`` is a
    :class:`~greybox.dvd.focus_loop.FocusLoop` or a :class:`~greybox.dvd.radial_loop.RadialLoop`.

    Returns
    -------
    dict
        ``controllers``: per controller name, R, S, ``relative_db`` per harmonic, ``worst_db``, nominal margins and
        the worst margins over the grid; ``order_curve``: one row per order (its margins, τ against K_act and
        ``vs_best_db`` against K_act_best); the settings; the time of each optimisation.
    """
    import math
    import time

    from greybox.control_design.fixed_order import fixed_order_design, tustin_lead_lag

    from .order_fight import margins_entry, matched_bound, matched_order_curve

    A, B, d = loop.design_plant()
    Ts = loop.Ts
    thetas = uncertainty_set(loop.actuator, relative, points=points)
    plants = [(A, B, d)] + [loop.design_plant(t) for t in thetas[1:]]
    harmonics = np.array([k * f for f in f_rot_hz for k in range(1, 5)])
    w_h = 2 * math.pi * harmonics * Ts
    K_act, K_rs3 = standard.controller, designed.controller
    ref = np.abs(Loop(A, B, d, K_act.R, K_act.S, Ts).response("Syp", w_h))
    grid = np.logspace(2, math.log10(0.499 / Ts), 150)
    check = np.logspace(0, math.log10(0.4999 / Ts), 20000)
    sup = float(np.max(np.abs(Loop(A, B, d, K_rs3.R, K_rs3.S, Ts).response("Sup", 2 * math.pi * check * Ts))))
    mods = [modulus_min] + [box_modulus_min] * (len(plants) - 1)
    common = dict(Ts=Ts, objective_hz=harmonics, reference_syp=ref, modulus_min=mods, sup_max=sup, grid_hz=grid,
                  check_hz=check)
    info = standard.continuous
    x_act = np.log([info["K"], *(2 * math.pi * info[k] for k in ("f_i_hz", "f_z_hz", "f_p_hz", "f_f_hz"))])
    family = lambda x: tustin_lead_lag(x, Ts=Ts, prewarp_hz=standard.crossover_hz)  # noqa: E731
    grid_points = _lead_lag_grid(plants, family, x_act, grid_step, Ts=Ts, objective_hz=harmonics, reference=ref,
                                 modulus_min=mods, sup_max=sup, grid_hz=grid)
    runs = []
    bounds = dict(lbx=x_act - 3.0, ubx=x_act + 3.0)  # each parameter within e^±3 of the rule's (keeps exp finite)
    for x0 in [x_act] + [x for _, x in grid_points[:max(0, starts - 1)]]:
        runs.append(fixed_order_design(plants, family, x0, **common, **bounds))
        done = [r.tau_db for r in runs if r.feasible]
        if sum(abs(t - min(done)) < 0.01 for t in done) >= 2:  # two starts agree on the best: stop there
            break
    feasible = [r for r in runs if r.feasible] or runs
    best = min(feasible, key=lambda r: r.tau_db)
    Rp = np.polydiv(K_rs3.R[::-1], [1.0, 1.0])[0][::-1]
    Sp = np.polydiv(K_rs3.S[::-1], [-1.0, 1.0])[0][::-1]
    x_rs3 = np.concatenate([Rp, Sp[1:] / Sp[0]])
    refined = fixed_order_design(plants, _rs3_family, x_rs3, **common)
    # the same refinement held to K_act_best's own margins: its nominal modulus, gain, phase and delay margins on
    # the nominal plant, its worst ones over the grid on every other plant (all read by loop_margins)
    best_rows = [loop_margins(Ap, Bp, dp, best.R, best.S, Ts) for Ap, Bp, dp in plants]
    best_worst = min(m.modulus for m in best_rows)
    def nominal_and_worst(key):  # an infinite margin (no crossing at all) cannot be imposed: 0, unconstrained
        values = [getattr(best_rows[0], key)] + [min(getattr(m, key) for m in best_rows)] * (len(plants) - 1)
        return [v if math.isfinite(v) else 0.0 for v in values]

    matched_kw = {**common, "modulus_min": [max(modulus_min, best_rows[0].modulus)]
                  + [max(box_modulus_min, best_worst)] * (len(plants) - 1),
                  "gain_margin_min_db": nominal_and_worst("gain_db"),
                  "phase_margin_min_deg": nominal_and_worst("phase_deg"),
                  "delay_margin_min_s": nominal_and_worst("delay_s")}
    # from K_RS3 and from K_act_best itself (in the class, on its own margins): the better feasible result
    Rb = np.polydiv(best.R[::-1], [1.0, 1.0])[0][::-1]
    Sb = np.polydiv(best.S[::-1], [-1.0, 1.0])[0][::-1]
    x_best = np.concatenate([Rb / Sb[0], Sb[1:] / Sb[0]])
    tries = [fixed_order_design(plants, _rs3_family, x_start, **matched_kw) for x_start in (x_rs3, x_best)]
    matched = min(tries, key=lambda r: (not r.feasible, r.tau_db))
    rel_best = 20 * np.log10(np.abs(Loop(A, B, d, best.R, best.S, Ts).response("Syp", w_h)) / ref)
    curve = matched_order_curve(plants, matched_kw, matched, orders=range(3, max_order + 1), harmonics_hz=harmonics,
                                reference_syp=ref, best_relative_db=rel_best,
                                start_time_s=sum(r.time_s for r in tries))
    t_bound = time.perf_counter()
    bound = matched_bound(plants, matched_kw, matched.R, matched.S)
    t_bound = time.perf_counter() - t_bound
    entries = [("K_act", K_act.R, K_act.S, "the rule (f_c, phase margin, PI zero at f_c/10)"),
               ("K_act_best", best.R, best.S, f"lead-lag optimised from the rule's tuning and the {len(runs) - 1} best "
                f"feasible points of a 3⁵ grid ({best.status})"),
               ("K_RS3", K_rs3.R, K_rs3.S, "Youla shaping and balanced reduction"),
               ("K_RS3_refined", refined.R, refined.S, f"fixed-order refinement of K_RS3 ({refined.status})"),
               ("K_RS3_refined_matched", matched.R, matched.S,
                f"the refinement held to K_act_best's nominal and worst-case modulus, gain and phase margins "
                f"({matched.status})")]
    controllers = []
    for name, R, S, how in entries:
        rel = 20 * np.log10(np.abs(Loop(A, B, d, R, S, Ts).response("Syp", w_h)) / ref)
        rows = best_rows if name == "K_act_best" else [loop_margins(Ap, Bp, dp, R, S, Ts) for Ap, Bp, dp in plants]
        controllers.append({"name": name, "how": how, "R": R.tolist(), "S": S.tolist(),
                            "relative_db": [float(v) for v in rel], "worst_db": float(np.max(rel)),
                            **margins_entry(rows)})
    return {"harmonics_hz": harmonics.tolist(), "constraints": {
                "modulus_min": modulus_min, "box_modulus_min": box_modulus_min, "sup_max_db": 20 * math.log10(sup),
                "plants": len(plants), "grid_points": int(grid.size), "check_points": int(check.size)},
            "starts": [{"tau_db": r.tau_db, "feasible": r.feasible, "status": r.status} for r in runs],
            "grid_search": {"points": 3**5, "step": grid_step, "feasible": len(grid_points),
                            "best_tau_db": grid_points[0][0] if grid_points else None},
            "refinement_db": refined.start_tau_db - refined.tau_db,
            "matched_to": {"modulus": matched_kw["modulus_min"][:2], "gain_db": matched_kw["gain_margin_min_db"][:2],
                           "phase_deg": matched_kw["phase_margin_min_deg"][:2],
                           "delay_s": matched_kw["delay_margin_min_s"][:2],
                           "status": matched.status, "feasible": matched.feasible,
                           "starts": [{"from": name, "tau_db": r.tau_db, "feasible": r.feasible, "status": r.status}
                                      for name, r in zip(("K_RS3", "K_act_best"), tries)]},
            "time_s": {"K_act_best": sum(r.time_s for r in runs), "K_RS3_refined": refined.time_s,
                       "K_RS3_refined_matched": sum(r.time_s for r in tries),
                       "order_curve": sum(r["time_s"] for r in curve[1:]), "lti_bound": t_bound},
            "controllers": controllers, "order_curve": curve, "lti_bound": bound}


def fight_psd(loop: ActuatorLoop, fight: dict, discs: list[Disc], **psd) -> dict:
    """The fair fight's controllers in the nonlinear loop: :func:`compare_psd` of each (same discs and noise), its
    error PSD at every harmonic written into its entry of ``fight`` (``psd_db``, ``rms_error_um``,
    ``max_abs_error_um``, ``held``).

    Parameters
    ----------
    loop : ActuatorLoop
        The loop of the fight.
    fight : dict
        The result of :func:`fair_fight` (updated in place and returned).
    discs : list of Disc
        One disc per rotation frequency.
    **psd
        :func:`compare_psd`'s settings (duration_s, settle_s, fade_s, segment_target, seed).

    Returns
    -------
    dict
        ``fight``.
    """
    controllers = [RSController(c["name"], np.asarray(c["R"]), np.asarray(c["S"]), loop.Ts) for c in fight["controllers"]]
    comparison = compare_psd(loop, controllers, discs, **psd)
    for entry in fight["controllers"]:
        cases = comparison.cases[entry["name"]]
        entry["psd_db"] = [h["psd_db"] for case in cases for h in case.harmonics]
        entry["rms_error_um"] = max(case.rms_error_um for case in cases)
        entry["max_abs_error_um"] = max(case.max_abs_error_um for case in cases)
        entry["held"] = all(case.stayed_locked for case in cases)
    return fight


def _figure(ax, size=(8, 4.5)):
    import matplotlib

    if ax is None:
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=size)
        return fig, ax
    return ax.figure, ax


def plot_syp(loop: ActuatorLoop, controllers: list[RSController], *, f_rot=(15.0, 33.0), ax=None,
             title: str = "Output sensitivity of the focus loop"):
    """|S_yp| of each loop against frequency (the analogue of seed Fig. 4.2), the rotation harmonics marked."""
    fig, ax = _figure(ax, size=(10, 4.5))
    f = np.logspace(0, math.log10(0.5 / loop.Ts), 3000)
    for c in controllers:
        ax.semilogx(f, syp_db(loop, c, f), label=f"{c.name} (order {c.order})")
    for fr in f_rot:
        for h in range(1, HARMONICS + 1):
            ax.axvline(h * fr, color="grey", lw=0.5, ls=":")
    ax.axhline(6.02, color="red", lw=0.7, ls="--", label="modulus margin 0.5 (+6 dB)")
    ax.set_xlabel("f (Hz)")
    ax.set_ylabel("|S_yp| (dB)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_xlim(f[0], f[-1])
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside the axes, off the curves
    fig.tight_layout()
    return fig


def plot_syp_and_psd(loop: ActuatorLoop, comparison: ControllerComparison, f_rots: Sequence[float], *,
                     band_hz: Sequence[float] | None = None, signal: str = "e_F",
                     title: str = "Output sensitivity of the focus loop"):
    """|S_yp| of the compared loops above the error PSD at each rotation frequency (one figure).

    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1 + len(f_rots), 1, figsize=(10.5, 4 * (1 + len(f_rots))))
    plot_syp(loop, comparison.controllers, f_rot=f_rots, ax=axes[0], title=title)
    for ax, f in zip(axes[1:], f_rots):
        plot_psd(comparison, f, ax=ax, band_hz=band_hz, signal=signal)
    low = min(line.get_xdata()[0] for ax in axes[1:] for line in ax.get_lines() if len(line.get_xdata()) > 2)
    for ax in axes:  # one frequency axis: the |S_yp| peak above the PSD it shapes
        ax.set_xlim(min(low, 1.0), 0.5 / loop.Ts)
    fig.tight_layout()
    return fig


def robustness_lines(rob: dict) -> list[str]:
    """Text lines of :func:`robustness_over_actuator`'s result: per controller, stability and the least margins,
    and |S_yp| nominal / worst at the harmonics."""
    lines = []
    for r in rob["controllers"]:
        verdict = "all stable" if r["all_stable"] else f"UNSTABLE at {len(r['unstable_points'])} points"
        lines.append(f"{r['name']} over {rob['n_plants']} actuator plants: {verdict}, min modulus margin "
                     f"{r['min_modulus']:.3f}, min phase margin {_deg(r['min_phase_deg'])}")
        if r.get("performance"):
            lines.append("  |S_yp| nominal / worst over the plants: " + ", ".join(
                f"{h['f_hz']:g} Hz {h['nominal_db']:.1f}/{h['worst_db']:.1f} dB" for h in r["performance"]))
    return lines


def _deg(v) -> str:
    return "—" if v is None else f"{v:.1f}°"


def plot_sup(loop: ActuatorLoop, controllers: list[RSController], *, bound_db: float | None = None, ax=None):
    """|S_up| (noise to the actuator voltage) of each loop, with the design bound."""
    fig, ax = _figure(ax, size=(10, 4.5))
    A, B, d = loop.design_plant()
    f = np.logspace(0, math.log10(0.5 / loop.Ts), 3000)
    w = 2 * math.pi * f * loop.Ts
    for c in controllers:
        ax.semilogx(f, 20 * np.log10(np.abs(Loop(A, B, d, c.R, c.S, loop.Ts).response("Sup", w))), label=c.name)
    if bound_db is not None:
        ax.axhline(bound_db, color="red", lw=0.7, ls="--", label=f"design bound {bound_db:g} dB")
    ax.set_xlabel("f (Hz)")
    ax.set_ylabel("|S_up| (dB)")
    ax.set_ylim(bottom=-80)  # both have a zero at Nyquist (H_R = 1 + q⁻¹; Tustin), which would squash the axis
    ax.set_title("Input sensitivity: e_F noise to the DAC voltage")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_xlim(f[0], f[-1])
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return fig


def plot_psd(comparison: ControllerComparison, f_rot: float, *, ax: object = None, f_max: float | None = None,
             band_hz: Sequence[float] | None = None, signal: str = "e_F"):
    """The error PSD of each controller at one rotation frequency (the analogue of seed Figs. 4.3 and 4.4): the
    harmonics marked and labelled (h × f_rot), the design band of K_RS3 (``band_hz``) shaded. ``signal`` is "e_F"
    (the focus loop) or "TE" (the radial loop). The axis runs to ``f_max`` (Nyquist by default, so that the noise
    the loop amplifies near the |S_yp| peak is in view); the legend sits beside the axes."""
    fig, ax = _figure(ax, size=(10, 4.5))
    top = math.inf if f_max is None else f_max
    if band_hz is not None:
        ax.axvspan(band_hz[0], band_hz[1], color="0.9", zorder=0,
                   label=f"K_RS3 design band {band_hz[0]:g}–{band_hz[1]:g} Hz")
    for k, c in enumerate(comparison.controllers):
        case = next(x for x in comparison.cases[c.name] if x.f_rot_hz == f_rot)
        sel = (case.f > 0) & (case.f <= top)
        line, = ax.semilogx(case.f[sel], 10 * np.log10(case.psd[sel]), lw=0.8,
                            label=f"{c.name}: rms {case.rms_error_um * 1e3:.1f} nm")
        for h in case.harmonics:
            ax.plot(h["f_hz"], h["psd_db"], "o", ms=3.5, color=line.get_color(),
                    label=f"{c.name} at the harmonics" if h["harmonic"] == 1 else None)
            if k == 0:  # one label per harmonic, above the first controller's marker
                ax.annotate(f"{h['harmonic']}×", (h["f_hz"], h["psd_db"]), textcoords="offset points",
                            xytext=(0, 6), ha="center", fontsize=7)
    ax.set_xlabel("f (Hz)")
    ax.set_ylabel(f"PSD of {signal} (dB re V²/Hz)")
    what = "Focus error with the worst-case disc" if signal == "e_F" else "Tracking error with the eccentric disc"
    ax.set_title(f"{what} at f_rot = {f_rot:g} Hz (harmonics h × f_rot marked)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return fig


def fixed_point_study(loop: ActuatorLoop, controllers: list[RSController], relative: dict, *, points: int = 3,
                      bits: int = 16, e_full_scale_V: float = 1.0) -> list[dict]:
    """Which controllers and forms a ``bits``-bit fixed-point DSP can run (the seed's point about the 4th-order
    controller), by :mod:`greybox.control_design.quantisation`.

    For every controller and form (``df2t``, ``sos``): the ``bits``-bit realisation (e_F full scale
    ``e_full_scale_V``, u full scale the DAC limit) — stable on the nominal plant and on every plant of the actuator's
    uncertainty grid, with every nominal margin within 5 % of the float design — and the shortest word with every
    nominal margin within 5 %. Coefficients that fit no Q format of the word are reported as such.

    Returns
    -------
    list of dict
        ``{name, order, form, bits, e_full_scale_V, u_full_scale_V, fits, stable_on_box, nominal_within_5_percent,
        word_length, margins, poles_moved}``.
    """
    from greybox.control_design.codegen import realise
    from greybox.control_design.quantisation import Plant, analyse, quantised_polynomials, smallest_word

    A, B, d = loop.design_plant()
    nominal = Plant("nominal", A, B, d)
    box = [Plant(f"box {k}", *loop.design_plant(theta)) for k, theta in
           enumerate(uncertainty_set(loop.actuator, relative, points=points))]
    scale = (e_full_scale_V, loop.u_limit_V)
    out = []
    for c in controllers:
        for form in ("df2t", "sos"):
            row = {"name": c.name, "order": int(max(c.R.size, c.S.size) - 1), "form": form, "bits": bits,
                   "e_full_scale_V": scale[0], "u_full_scale_V": scale[1]}
            try:
                rep = analyse(c.R, c.S, c.Ts, [nominal], numeric="q15", form=form, full_scale=scale, forms=())
                real = realise(c.R, c.S, c.Ts, form=form, numeric="q15", full_scale=scale)
            except InputError as exc:
                out.append({**row, "fits": False, "reason": str(exc), "stable_on_box": False,
                            "nominal_within_5_percent": False, "word_length": None})
                continue
            R, S = quantised_polynomials(real)
            stable = all(Loop(p.A, p.B, p.d, R, S, c.Ts).is_stable() for p in [nominal, *box])
            word = smallest_word(c.R, c.S, c.Ts, [nominal], form=form, full_scale=scale)
            out.append({**row, "fits": True, "stable_on_box": bool(stable),
                        "nominal_within_5_percent": rep["all_within_5_percent"], "word_length": word,
                        "margins": rep["margins"]["nominal"], "poles_moved": rep["poles"]["largest"]})
    return out

r"""Controllers for the DVD focus loop: the industry-standard lead-lag K_act and the designed, reduced K_RS3.

Both act on the focus error, S(q⁻¹) u = R(q⁻¹) e_F, for the loop plant q⁻ᵈ k_s B/A of
:meth:`greybox.dvd.focus_loop.FocusLoop.design_plant` (k_s the S-curve slope at its zero crossing).

K_act (standard)
    The third-order PID-type controller of optical drives, a PI term, a lead and a roll-off pole:

        C(s) = K · (s + ω_i)/s · (1 + s/ω_z)/(1 + s/ω_p) · 1/(1 + s/ω_f),
        ω_z = ω_c/√α,  ω_p = ω_c √α,  ω_i = ω_c / r_i,  ω_f = r_f ω_c,

    discretised by Tustin with prewarping at the crossover ω_c (so nR = nS = 3). α (lead ratio) is found by bisection
    so that the *sampled* loop (ZOH, computation delay, coil) has the requested phase margin at ω_c, and K so that
    |L(e^{jω_c Ts})| = 1. The capture controller of the start-up is the same without its PI term (nR = nS = 2).

K_RS3 (designed)
    1. Fixed parts H_S = 1 − q⁻¹ (integrator) and H_R = 1 + q⁻¹ (opening at Nyquist, S_up = 0 there).
    2. Pole placement: P = P_act·(1 − p_f q⁻¹), the standard loop's closed-loop poles and one fast pole p_f for the
       extra degree H_R brings. The central controller thus has the standard loop's robustness.
    3. Youla–Kučera shaping (:func:`greybox.control_design.youla.youla_shape`, clarabel): minimise max |S_yp| over the
       rotation band (f_rot to its 4th harmonic, both disc speeds) subject to the modulus margin and |S_up| ≤ bound.
    4. Balanced reduction to nR = nS = 3, weighted for closed-loop stability
       (:func:`greybox.control_design.reduction.reduce_controller`). When the reduced loop's modulus margin falls below the
       requirement, or the reduced controller is unstable (or below ``robust_modulus_margin``) on one of the check
       plants (the actuator's uncertainty set), the Youla margin is raised by 0.03 and steps 3–4 repeat (at most 10
       times).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.signal as sig
from numpy.typing import ArrayLike

from greybox.control_design.reduction import reduce_controller
from greybox.control_design.sensitivity import Loop, Margins, margins, modulus_margins
from greybox.control_design.templates import Template, modulus_template
from greybox.control_design.verification import verification_grid
from greybox.control_design.youla import CentralSolution, youla_shape
from greybox.errors import ComputationError, InputError
from greybox.limits import MAX_ITERATIONS
from greybox.polynomials import poly_mul
from greybox.rs import RSController, frequency_grid
from greybox.validate import whole

__all__ = ["StandardDesign", "RSDesign", "standard_controller", "designed_controller", "design_grid_hz", "loop_margins"]


def loop_margins(A, B, d: int, R, S, Ts: float) -> Margins:
    """Margins on the 20 000-point verification grid of :func:`greybox.control_design.design.verification_grid`."""
    return margins(Loop(A, B, d, R, S, Ts), verification_grid())


@dataclass(frozen=True)
class StandardDesign:
    """K_act and its capture controller.

    Attributes
    ----------
    controller : RSController
        K_act (nR = nS = 3).
    capture : RSController
        K_act without its PI term.
    crossover_hz, phase_margin_deg : float
        The requested crossover and phase margin.
    lead_ratio : float
        α of the lead.
    gain : float
        K.
    continuous : dict
        The continuous design's corner frequencies.
    margins : Margins
        On the nominal loop.
    """
    controller: RSController
    capture: RSController
    crossover_hz: float
    phase_margin_deg: float
    lead_ratio: float
    gain: float
    continuous: dict
    margins: Margins

    def to_dict(self) -> dict:
        """The controllers, the design values and the margins, JSON-ready.

        """
        return {"controller": self.controller.to_dict(), "crossover_hz": self.crossover_hz,
                "phase_margin_deg": self.phase_margin_deg, "lead_ratio": self.lead_ratio, "gain": self.gain,
                "continuous": self.continuous, "margins": self.margins.to_dict()}


@dataclass(frozen=True)
class RSDesign:
    """K_RS3 and how it was found.

    Attributes
    ----------
    controller : RSController
        The reduced controller.
    full : RSController
        The Youla controller before reduction.
    margins, full_margins : Margins
        Their margins on the nominal loop.
    youla_order : int
        Order of Q.
    youla_modulus : float
        The modulus margin the final Youla program was asked for.
    solve_time_s : float
        The Youla solver's time over all margin iterations.
    stability_measure : float or None
        The weighted-reduction stability measure (< 1: stable).
    hsv : list of float
        Hankel singular values of the reduction.
    iterations : int
        Youla iterations on the margin.
    checked_plants : int
        Plants of the uncertainty set checked.
    warnings : list of str
        From the design steps.
    """
    controller: RSController
    full: RSController
    margins: Margins
    full_margins: Margins
    youla_order: int
    youla_modulus: float
    solve_time_s: float
    stability_measure: float | None
    hsv: list
    iterations: int
    checked_plants: int = 0
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """The controller, orders, margins, solve time and reduction figures, JSON-ready.

        """
        return {"controller": self.controller.to_dict(), "full_order": self.full.order,
                "margins": self.margins.to_dict(), "full_margins": self.full_margins.to_dict(),
                "youla_order": self.youla_order, "youla_modulus_margin": self.youla_modulus,
                "solve_time_s": self.solve_time_s, "stability_measure": self.stability_measure,
                "hankel_singular_values": [float(v) for v in self.hsv], "iterations": self.iterations,
                "checked_plants": self.checked_plants,
                "warnings": list(self.warnings)}

    def text(self) -> str:
        """Two lines: the reduced controller's margins and how the design got there."""
        m, c = self.margins, self.controller
        return (f"{c.name}: nR = {c.R.size - 1}, nS = {c.S.size - 1}, modulus margin {m.modulus:.4f}, delay "
                f"{m.delay_s * 1e6:.1f} µs, phase {m.phase_deg:.1f}°, gain {m.gain_db:.2f} dB\n"
                f"  {self.iterations} margin iteration(s) (Youla order {self.youla_order}, modulus ≥ "
                f"{self.youla_modulus:.2f}, solver {self.solve_time_s:.2f} s), reduced from order {self.full.order}"
                + (f"; stable with its robust margin on {self.checked_plants} check plants" if self.checked_plants
                   else ""))


def _tustin(num, den, wc: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous num/den (descending powers of s) → R, S in q⁻¹ (q⁰ first), prewarped at wc."""
    b, a = sig.bilinear(num, den, fs=wc / math.tan(wc * Ts / 2) / 2)
    return np.asarray(b, float) / a[0], np.asarray(a, float) / a[0]


def _continuous(K, wc, alpha, ri, rf, integrator=True):
    wz, wp, wi, wf = wc / math.sqrt(alpha), wc * math.sqrt(alpha), wc / ri, wc * rf
    num = K * np.polymul([1.0 / wz, 1.0], [1.0, wi] if integrator else [1.0])
    den = np.polymul(np.polymul([1.0 / wp, 1.0], [1.0 / wf, 1.0]), [1.0, 0.0] if integrator else [1.0])
    return num, den, {"K": K, "f_i_hz": wi / (2 * math.pi), "f_z_hz": wz / (2 * math.pi),
                      "f_p_hz": wp / (2 * math.pi), "f_f_hz": wf / (2 * math.pi)}


def standard_controller(A: ArrayLike, B: ArrayLike, d: int, Ts: float, *, crossover_hz: float = 2000.0,
                        phase_margin_deg: float = 40.0, integrator_ratio: float = 10.0,
                        rolloff_ratio: float = 10.0) -> StandardDesign:
    """K_act for the loop q⁻ᵈB/A: crossover ``crossover_hz`` with phase margin ``phase_margin_deg`` (both exact on
    the sampled loop), PI zero at f_c/``integrator_ratio``, roll-off pole at ``rolloff_ratio``·f_c.

    Parameters
    ----------
    A, B : array_like
        The loop plant q⁻ᵈ B/A.
    d : int
        Delay in samples.
    Ts : float
        Sampling period in seconds.
    crossover_hz : float
        f_c, below fs/4.
    phase_margin_deg : float
        Between 0 and 80°.
    integrator_ratio, rolloff_ratio : float
        f_c over the PI zero, the roll-off pole over f_c.

    Returns
    -------
    StandardDesign

    Raises
    ------
    InputError
        When the crossover or the phase margin is out of range.
    ComputationError
        When the margin is out of the lead-lag's reach or the loop is unstable.
    """
    if not 0 < crossover_hz < 0.25 / Ts:
        raise InputError(f"crossover_hz must be between 0 and a quarter of fs ({0.25 / Ts:g} Hz), got {crossover_hz!r}")
    if not 0 < phase_margin_deg < 80:
        raise InputError(f"phase_margin_deg must be between 0 and 80, got {phase_margin_deg!r}")
    wc = 2 * math.pi * crossover_hz
    w = np.array([wc * Ts])

    def at_crossover(alpha):
        num, den, _ = _continuous(1.0, wc, alpha, integrator_ratio, rolloff_ratio)
        R, S = _tustin(num, den, wc, Ts)
        L = Loop(A, B, d, R, S, Ts).open_loop(w)[0]
        return 1.0 / abs(L), (360.0 + math.degrees(np.angle(L))) % 360.0 - 180.0  # 180° + ∠L in [−180°, 180°)

    lo, hi = 1.0001, 1000.0
    pm_lo, pm_hi = at_crossover(lo)[1], at_crossover(hi)[1]
    if not pm_lo <= phase_margin_deg <= pm_hi:
        raise ComputationError(f"a phase margin of {phase_margin_deg:g}° at {crossover_hz:g} Hz is out of reach of the "
                               f"lead-lag (reachable {pm_lo:.1f}° to {pm_hi:.1f}°): lower the crossover or the margin")
    for _ in range(80):  # the lead's phase grows with α: bisection on log α
        mid = math.sqrt(lo * hi)
        if at_crossover(mid)[1] < phase_margin_deg:
            lo = mid
        else:
            hi = mid
    alpha = math.sqrt(lo * hi)
    K = at_crossover(alpha)[0]
    num, den, info = _continuous(K, wc, alpha, integrator_ratio, rolloff_ratio)
    R, S = _tustin(num, den, wc, Ts)
    cnum, cden, _ = _continuous(K, wc, alpha, integrator_ratio, rolloff_ratio, integrator=False)
    Rc, Sc = _tustin(cnum, cden, wc, Ts)
    m = loop_margins(A, B, d, R, S, Ts)
    if not m.stable:
        raise ComputationError("the standard controller does not stabilise the loop")
    text = (f"3rd-order PID-type lead-lag: f_c = {crossover_hz:g} Hz, phase margin {phase_margin_deg:g}°, lead ratio "
            f"{alpha:.3g}, PI zero {info['f_i_hz']:.0f} Hz, roll-off {info['f_f_hz']:.0f} Hz")
    return StandardDesign(RSController("K_act", R, S, Ts, text), RSController("K_capture", Rc, Sc, Ts,
                          "K_act without its PI term (start-up capture)"), crossover_hz, phase_margin_deg, alpha, K,
                          info, m)


def design_grid_hz(Ts: float, band_hz, n: int = 700) -> np.ndarray:
    """Design frequencies of K_RS3 in rad/sample: n log-spaced from 1 Hz to Nyquist, n/2 linear from Nyquist/50 (dense
    at high frequency, where |S_up| binds), plus the band edges.

    Parameters
    ----------
    Ts : float
        Sampling period in seconds.
    band_hz : (float, float)
        The rejection band, whose edges are added.
    n : int
        Size of the logarithmic part.

    Returns
    -------
    numpy.ndarray
        ω in rad/sample, sorted and unique.
    """
    edges = [2 * math.pi * f * Ts for f in band_hz]
    return frequency_grid(n, lowest=2 * Ts, spacing="log",
                          extra=np.concatenate([frequency_grid(n // 2, lowest=0.02, spacing="linear"), edges]))


def designed_controller(A: ArrayLike, B: ArrayLike, d: int, Ts: float, standard: RSController, *,
                        band_hz: tuple[float, float] = (12.0, 140.0), modulus_margin: float = 0.5,
                        sup_max_db: float = 36.0, youla_order: int = 60, order: int = 3, fast_pole: float = 0.3,
                        max_iterations: int = 10, check_plants: Sequence[tuple] = (),
                        robust_modulus_margin: float = 0.0, margin_step: float = 0.03,
                        youla_method: str = "cutting", progress: Callable[[int, int], None] | None = None) -> RSDesign:
    """K_RS3: Youla shaping around the standard loop's poles, then weighted balanced reduction to ``order``.
    ``check_plants`` are further (A, B, d) — the actuator's uncertainty set — on which the reduced controller must be
    stable with a modulus margin of at least ``robust_modulus_margin`` (0: stability only); if not, the Youla margin is
    raised like for the nominal requirement (by ``margin_step`` per iteration).

    Parameters
    ----------
    A, B : array_like
        The loop plant q⁻ᵈ B/A.
    d : int
        Delay in samples.
    Ts : float
        Sampling period in seconds.
    standard : RSController
        K_act, whose closed-loop poles are kept.
    band_hz : (float, float)
        The band over which max |S_yp| is minimised.
    modulus_margin : float
        The required modulus margin of the reduced loop.
    sup_max_db : float
        The bound on |S_up|.
    youla_order : int
        Order of Q.
    order : int
        nR = nS of the reduced controller.
    fast_pole : float
        The extra closed-loop pole for the degree H_R adds.
    max_iterations : int
        Youla iterations on the margin at most.
    check_plants : sequence of (A, B, d)
        Further plants (the uncertainty set).
    robust_modulus_margin : float
        The modulus margin required on every check plant (0: stability only).
    margin_step : float
        The Youla margin's increase per iteration.
    youla_method : {"cutting", "dense"}
        How the Youla program holds the design grid (:func:`~control_design.youla.youla_shape`): cutting planes,
        each margin step seeded with the previous step's binding frequencies, or one cone per grid point.
    progress : callable, optional
        ``progress(iteration, max_iterations)`` before each margin iteration.

    Returns
    -------
    RSDesign

    Raises
    ------
    InputError
        When ``max_iterations`` is not a whole number from 1 to :data:`greybox.limits.MAX_ITERATIONS`.
    ComputationError
        When no iteration meets the margins.
    """
    max_iterations = whole(max_iterations, "max_iterations", minimum=1, maximum=MAX_ITERATIONS)
    HS, HR = np.array([1.0, -1.0]), np.array([1.0, 1.0])
    P_act = Loop(A, B, d, standard.R, standard.S, Ts).P
    P = poly_mul(P_act, [1.0, -fast_pole])
    central, bez = CentralSolution.solve(A, B, d, P, HS=HS, HR=HR, Ts=Ts)
    omega = design_grid_hz(Ts, band_hz)
    target = modulus_margin + 0.06
    warnings = list(bez.warnings)
    working, solve_time = None, 0.0
    for iteration in range(1, max_iterations + 1):  # noqa: B007 (reported after the loop)
        if progress is not None:
            progress(iteration, max_iterations)
        templates = [modulus_template(target), Template("Sup", sup_max_db, name=f"|S_up| ≤ {sup_max_db:g} dB")]
        # with cutting planes, each margin step starts from the last step's binding frequencies
        youla = youla_shape(central, templates, order=youla_order, objective="min_syp", band_hz=tuple(band_hz),
                            omega=omega, method=youla_method, working=working)
        working, solve_time = youla.working, solve_time + youla.solve_time_s
        red = reduce_controller(youla.R, youla.S, Ts, order, HS=HS, HR=HR, plant=(A, B, d))
        m = loop_margins(A, B, d, red.R, red.S, Ts)
        if m.stable and m.modulus >= modulus_margin:
            stable, modulus = modulus_margins(check_plants, red.R, red.S, verification_grid())
            if stable.all() and (modulus.size == 0 or modulus.min() >= robust_modulus_margin):
                break
        target += margin_step
    else:
        if progress is not None:
            progress(max_iterations, max_iterations)
        raise ComputationError(f"the reduced controller misses the modulus margin {modulus_margin:g} (nominal "
                               f"{m.modulus:.3f}, stable = {m.stable}) or stability/robust margin "
                               f"{robust_modulus_margin:g} on the {len(check_plants)} check plants after "
                               f"{max_iterations} Youla iterations")
    if progress is not None:
        progress(iteration, iteration)  # done: the bar closes at the iteration that met the margins
    full_margins = loop_margins(A, B, d, youla.R, youla.S, Ts)
    return RSDesign(
        controller=RSController(f"K_RS{order}", red.R, red.S, Ts,
                                f"Youla (order {youla_order}, {youla_method} on {omega.size} frequencies, modulus ≥ "
                                f"{target:.2f}, |S_up| ≤ {sup_max_db:g} dB, "
                                f"min max|S_yp| on {band_hz[0]:g}–{band_hz[1]:g} Hz), balanced reduction to "
                                f"nR = nS = {order}" + (f"; stable with modulus margin ≥ {robust_modulus_margin:g} on "
                                                        f"{len(check_plants)} check plants" if check_plants else "")),
        full=RSController("K_RS_full", youla.R, youla.S, Ts), margins=m, full_margins=full_margins,
        youla_order=youla_order, youla_modulus=target, solve_time_s=solve_time,
        stability_measure=red.stability_measure, hsv=list(red.hsv), iterations=iteration,
        checked_plants=len(check_plants),
        warnings=warnings + list(red.warnings))

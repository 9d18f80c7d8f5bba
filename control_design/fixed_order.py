"""Fixed-order controller optimisation on frequency grids (CasADi + IPOPT, exact derivatives).

A controller family x ↦ (R(x), S(x)) (polynomials in q⁻¹ as CasADi SX coefficient vectors, q⁰ term first) is tuned
for a set of plants q⁻ᵈⁱBᵢ/Aᵢ (the first one nominal). On the unit circle every sensitivity is a ratio of
polynomials affine in the coefficients, so with Pᵢ = Aᵢ S + q⁻ᵈⁱ Bᵢ R the constraints are smooth in x:

- modulus margin ≥ ΔMᵢ on plant i:   |Aᵢ S|² ≤ |Pᵢ|² / ΔMᵢ²          (ΔM = 1/max|S_yp|)
- |S_up| ≤ b on the nominal plant:   |A₀ R|² ≤ b² |P₀|²
- gain margin ≥ gᵢ and phase margin ≥ φᵢ (optional), exactly, at the crossings that decide them: each tracked
  crossing has its own frequency ω among the variables, with L = N/D (N = q⁻ᵈBR, D = AS) there
  phase crossover: Im N D̄ = 0 and Re N D̄ ≥ −|D|²/gᵢ (|L| < 1 there) or ≤ −gᵢ|D|² (|L| > 1),
  gain crossover:  |N|² = |D|² and Re N D̄ ≥ −cos φᵢ |D|²  (180° + ∠L ≥ φᵢ),
  and for a delay margin τᵢ, Re N D̄ ≥ −cos(ω τᵢ/Ts) |D|²  (180° + ∠L ≥ ω τᵢ),
  starting from the start controller's crossings that lie within 6 dB / 15° of the requirement. A crossing that
  the final check finds deciding a violated margin is added and the program solved again (three rounds at most)
- the objective, at the frequencies ω_h:  |S_yp(ω_h)| ≤ τ·ref_h, minimise τ

each side divided by |P|² of the start controller at that frequency, so every row is O(1). ref_h is a reference
|S_yp| (another controller's), so τ in dB is the worst improvement over it across the ω_h. The grids make the
margins approximate between points and say nothing about stability: :func:`fixed_order_design` checks the result on
a fine grid and by the closed-loop roots of every plant, and reports what holds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.control_design.sensitivity import Loop, margins
from greybox.control_design.verification import verification_grid
from greybox.errors import ComputationError, InputError
from greybox.ipopt import IpoptSolver
from greybox.polynomials import freq_response
from greybox.results import Result, figure_axes
from greybox.rs import closed_loop_polynomial, delayed

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["FixedOrderResult", "fixed_order_check", "fixed_order_design", "tustin_lead_lag"]


@dataclass(frozen=True, repr=False)
class FixedOrderResult(Result):
    """The optimised controller and what holds for it.

    Attributes
    ----------
    x : numpy.ndarray
        The family's parameters.
    R, S : numpy.ndarray
        The controller.
    tau_db : float
        20 log10 τ: the worst |S_yp(ω_h)|/ref_h over the objective frequencies (negative: better than the reference
        everywhere), evaluated from R and S.
    start_tau_db : float
        The same for the start controller.
    feasible : bool
        Every margin and bound holds on the check grid and every plant's closed loop is stable.
    status : str
        IPOPT's return status.
    iterations : int
        IPOPT iterations.
    time_s : float
        Wall time.
    """

    x: np.ndarray
    R: np.ndarray
    S: np.ndarray
    tau_db: float
    start_tau_db: float
    feasible: bool
    status: str
    iterations: int
    time_s: float
    Ts: float | None = None
    nominal: tuple | None = None  # (A, B, d) of the nominal plant
    objective_hz: np.ndarray | None = None

    def summary(self) -> str:
        """τ against the start's, feasibility, IPOPT's status and time.

        Returns
        -------
        str
        """
        return (f"nR = {self.R.size - 1}, nS = {self.S.size - 1}, τ {self.tau_db:+.3f} dB (start {self.start_tau_db:+.3f} "
                f"dB), {'feasible' if self.feasible else 'INFEASIBLE'}, {self.status}, {self.iterations} iterations, "
                f"{self.time_s:.2f} s")

    def text(self) -> str:
        """The summary, the parameters and the controller.

        Returns
        -------
        str
        """
        fmt = lambda p: "[" + ", ".join(f"{v:.8g}" for v in p) + "]"  # noqa: E731
        return "\n".join([f"fixed-order design: {self.summary()}", f"  x = {fmt(self.x)}", f"  R = {fmt(self.R)}",
                          f"  S = {fmt(self.S)}"])

    def to_dict(self) -> dict:
        """x, R, S, τ, the start's τ, feasibility, status, iterations and time, JSON-ready.

        Returns
        -------
        dict
        """
        fin = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731
        return {"x": np.asarray(self.x, float).tolist(), "R": self.R.tolist(), "S": self.S.tolist(),
                "tau_db": fin(self.tau_db), "start_tau_db": fin(self.start_tau_db), "feasible": self.feasible,
                "status": self.status, "iterations": self.iterations, "time_s": self.time_s, "Ts": self.Ts}

    def plot(self, ax: object = None) -> Figure:
        """|S_yp| of the optimised controller on the nominal plant, the objective frequencies marked.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new figure when None.

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        InputError
            When the result does not carry its plant and Ts (built by hand).
        """
        from .loop_plots import plot_frequencies

        if self.nominal is None or self.Ts is None:
            raise InputError("this FixedOrderResult carries no nominal plant and Ts to plot |S_yp| with")
        fig, ax = figure_axes(ax, size=(8, 4))
        loop = Loop(*self.nominal, self.R, self.S, self.Ts, "nominal")
        w = plot_frequencies([loop])
        f = w / (2 * math.pi * self.Ts)
        with np.errstate(divide="ignore"):
            ax.semilogx(f, 20 * np.log10(np.abs(loop.response("Syp", w))), label="|S_yp|, nominal plant")
        for i, fh in enumerate(np.atleast_1d(self.objective_hz if self.objective_hz is not None else [])):
            ax.axvline(fh, color="grey", ls=":", lw=0.8, label="objective frequencies" if i == 0 else None)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("|S_yp| (dB)")
        ax.set_title(f"fixed-order design: τ = {self.tau_db:+.2f} dB", fontsize=10)
        ax.set_xlim(f[0], f[-1])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        fig.tight_layout()
        return fig


def _on_circle(coeffs: ca.SX, omega: np.ndarray) -> tuple[ca.SX, ca.SX]:
    """Re and Im of p(e^{−jω}) = Σ p_k e^{−jωk} for symbolic coefficients p, at every ω (column vectors)."""
    k = np.arange(coeffs.numel())
    C, S = np.cos(np.outer(omega, k)), -np.sin(np.outer(omega, k))
    return ca.mtimes(ca.DM(C), coeffs), ca.mtimes(ca.DM(S), coeffs)


def _cmul(a: np.ndarray, re: ca.SX, im: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(a.re + j a.im)·(re + j im) for numeric complex a (vector) and symbolic re, im."""
    return a.real * re - a.imag * im, a.real * im + a.imag * re


def _sym_response(p: np.ndarray, coeffs: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Re and Im of (p·c)(e^{−jω}) for numeric p, symbolic coefficients c and a symbolic frequency ω."""
    prod = [0] * (np.size(p) + coeffs.numel() - 1)
    for i, pi in enumerate(np.ravel(p)):
        for j in range(coeffs.numel()):
            prod[i + j] = prod[i + j] + float(pi) * coeffs[j]
    return (sum(c * ca.cos(k * w) for k, c in enumerate(prod)),
            -sum(c * ca.sin(k * w) for k, c in enumerate(prod)))


def _levels(plants, R, S, omega):
    """|A S|, |A R| and |P| of every plant at ω for numeric R, S."""
    r, s = freq_response(R, omega), freq_response(S, omega)
    out = []
    for A, B, d in plants:
        a, qb = freq_response(A, omega), freq_response(delayed(B, d), omega)
        out.append((np.abs(a * s), np.abs(a * r), np.abs(a * s + qb * r)))
    return out


def _tau_db(plant, R, S, omega_h, reference):
    a_s, _, p = _levels([plant], R, S, omega_h)[0]
    return float(20 * np.log10(np.max(a_s / p / reference)))


def _margin_arrays(n, gain_margin_min_db, phase_margin_min_deg, delay_margin_min_s):
    """The required gain, phase and delay margins as one array each (zeros when not given), checked."""
    gm = np.zeros(n) if gain_margin_min_db is None else np.asarray(gain_margin_min_db, float).ravel()
    pm = np.zeros(n) if phase_margin_min_deg is None else np.asarray(phase_margin_min_deg, float).ravel()
    dl = np.zeros(n) if delay_margin_min_s is None else np.asarray(delay_margin_min_s, float).ravel()
    if (gm.size != n or pm.size != n or dl.size != n or np.any(gm < 0) or np.any((pm < 0) | (pm >= 90))
            or np.any(dl < 0) or not all(np.all(np.isfinite(v)) for v in (gm, pm, dl))):
        raise InputError(f"gain_margin_min_db, phase_margin_min_deg and delay_margin_min_s need one finite value per "
                         f"plant ({n}), non-negative, phase margins below 90°")
    return gm, pm, dl


def _check_omega(check_hz, Ts):
    """The final check's grid in rad/sample (20 000 log-spaced points from 1 Hz to Nyquist by default)."""
    check = np.asarray(check_hz, float) if check_hz is not None else np.logspace(0, math.log10(0.4999 / Ts), 20000)
    return 2 * math.pi * check * Ts


def fixed_order_check(plants: Sequence[tuple], R: ArrayLike, S: ArrayLike, *, Ts: float,
                      modulus_min: Sequence[float], sup_max: float, check_hz: ArrayLike | None = None,
                      gain_margin_min_db: Sequence[float] | None = None,
                      phase_margin_min_deg: Sequence[float] | None = None,
                      delay_margin_min_s: Sequence[float] | None = None) -> str | None:
    """The final check of :func:`fixed_order_design` for a given controller: closed-loop roots of every plant, the
    modulus margins and the |S_up| bound on the check grid, the gain, phase and delay margins.

    Parameters
    ----------
    plants : sequence of (A, B, d)
        The nominal plant first.
    R, S : array_like
        The controller.
    Ts, modulus_min, sup_max, check_hz, gain_margin_min_db, phase_margin_min_deg, delay_margin_min_s
        As :func:`fixed_order_design`.

    Returns
    -------
    str or None
        Why the controller fails (the first failing check), None when it meets every one: the design's ``feasible``.
    """
    gm, pm, dl = _margin_arrays(len(plants), gain_margin_min_db, phase_margin_min_deg, delay_margin_min_s)
    return _violation(plants, np.asarray(R, float), np.asarray(S, float), Ts, modulus_min, sup_max,
                      _check_omega(check_hz, Ts), gm, pm, dl)


def _violation(plants, R, S, Ts, modulus_min, sup_max, w_check, gm, pm, dl) -> str | None:
    """Why (R, S) fails the final check of :func:`fixed_order_design`, or None."""
    for i, (A, B, d) in enumerate(plants):
        if not np.all(np.abs(np.roots(closed_loop_polynomial(A, B, d, R, S))) < 1):
            return f"unstable on plant {i}"
    levels = _levels(plants, R, S, w_check)
    for i, ((a_s, _, p), dm) in enumerate(zip(levels, modulus_min)):
        m = float(np.min(p / np.maximum(a_s, 1e-300)))
        if m < dm * (1 - 1e-9):  # rounding: the bound may be the start's own value, computed another way
            return f"modulus margin {m:.4f} < {dm:g} on plant {i} between grid points"
    sup = float(np.max(levels[0][1] / levels[0][2]))
    if sup > sup_max * (1 + 1e-9):
        return f"|S_up| {20 * math.log10(sup):.2f} dB above its bound"
    for i, (A, B, d) in enumerate(plants):
        if gm[i] > 0 or pm[i] > 0 or dl[i] > 0:
            m = margins(Loop(A, B, d, R, S, Ts), verification_grid())
            if m.delay_s < dl[i] * (1 - 1e-9):
                return f"delay margin {m.delay_s * 1e6:.3f} µs < {dl[i] * 1e6:g} µs on plant {i}"
            if m.gain_db < gm[i] - 1e-9:
                return f"gain margin {m.gain_db:.3f} dB < {gm[i]:g} dB on plant {i}"
            if m.phase_deg < pm[i] - 1e-9:
                return f"phase margin {m.phase_deg:.3f}° < {pm[i]:g}° on plant {i}"
    return None


def fixed_order_design(plants: Sequence[tuple], family: Callable[[ca.SX], tuple[ca.SX, ca.SX]], x0: ArrayLike, *,
                       Ts: float, objective_hz: ArrayLike, reference_syp: ArrayLike, modulus_min: Sequence[float],
                       sup_max: float, grid_hz: ArrayLike,
                       lbx: ArrayLike | None = None, ubx: ArrayLike | None = None,
                       check_hz: ArrayLike | None = None, max_iter: int = 300,
                       slack: float = 0.01, gain_margin_min_db: Sequence[float] | None = None,
                       phase_margin_min_deg: Sequence[float] | None = None,
                       delay_margin_min_s: Sequence[float] | None = None) -> FixedOrderResult:
    """Minimise the worst |S_yp(ω_h)|/ref_h over ``objective_hz`` under the margins of the module docstring.

    Parameters
    ----------
    plants : sequence of (A, B, d)
        The nominal plant first, then the others (an uncertainty set).
    family : callable
        x (SX, n×1) ↦ (R, S) as SX coefficient column vectors in q⁻¹.
    x0 : array_like
        The start (a controller that meets the constraints, ideally).
    Ts : float
        Sampling period in seconds.
    objective_hz : array_like
        The objective's frequencies (the disc's harmonics).
    reference_syp : array_like
        |S_yp| of the reference controller at ``objective_hz``.
    modulus_min : sequence of float
        ΔM required on each plant (same length as ``plants``).
    sup_max : float
        The bound on |S_up| of the nominal plant (linear, not dB).
    grid_hz : array_like
        Where the margins and the |S_up| bound are imposed.
    lbx, ubx : array_like, optional
        Bounds on x.
    check_hz : array_like, optional
        The fine grid of the final check (20 000 log-spaced points to Nyquist by default).
    max_iter : int
        IPOPT iterations at most.
    slack : float
        The grid constraints are tightened by this fraction (ΔM(1 + slack), b(1 − slack)) so that the margins still
        hold between grid points, where the check takes them as given.
    gain_margin_min_db : sequence of float, optional
        The gain margin required on each plant in dB (0: none), upward and downward as
        :func:`~control_design.sensitivity.margins` reads it.
    phase_margin_min_deg : sequence of float, optional
        The phase margin required on each plant in degrees (0: none).
    delay_margin_min_s : sequence of float, optional
        The delay margin required on each plant in seconds (0: none): at every tracked gain crossover ω,
        180° + ∠L ≥ ω·τ as well (Re N D̄ ≥ −cos(ω τ/Ts)|D|², ω in rad/sample).

    Returns
    -------
    FixedOrderResult
        The optimum; the start when IPOPT's point violates the checks, or is worse than a start that meets them
        (``status`` says so, ``feasible`` says whether the returned controller meets them).

    Raises
    ------
    ComputationError
        When the family does not give R and S.
    """
    t0 = time.perf_counter()
    gm, pm, dl = _margin_arrays(len(plants), gain_margin_min_db, phase_margin_min_deg, delay_margin_min_s)
    x0 = np.asarray(x0, dtype=float).ravel()
    n = x0.size
    x = ca.SX.sym("x", n)
    R_sym, S_sym = family(x)
    if R_sym.numel() < 1 or S_sym.numel() < 1:
        raise ComputationError("fixed-order design: the family returned empty polynomials")
    fR, fS = ca.Function("R", [x], [R_sym]), ca.Function("S", [x], [S_sym])
    R0, S0 = np.array(fR(x0)).ravel(), np.array(fS(x0)).ravel()
    w_grid = 2 * math.pi * np.asarray(grid_hz, float) * Ts
    w_obj = 2 * math.pi * np.asarray(objective_hz, float) * Ts
    ref = np.asarray(reference_syp, float).ravel()
    tau = ca.SX.sym("tau")
    rows = []
    Rr, Ri = _on_circle(R_sym, w_grid)
    Sr, Si = _on_circle(S_sym, w_grid)
    levels0 = _levels(plants, R0, S0, w_grid)
    for i, ((A, B, d), dm) in enumerate(zip(plants, modulus_min)):
        a, qb = freq_response(A, w_grid), freq_response(delayed(B, d), w_grid)
        asr, asi = _cmul(a, Sr, Si)
        qbr, qbi = _cmul(qb, Rr, Ri)
        pr, pi = asr + qbr, asi + qbi
        scale = levels0[i][2] ** 2
        P2 = (pr**2 + pi**2) / scale
        rows.append((asr**2 + asi**2) / scale - P2 / (dm * (1 + slack)) ** 2)  # |A S|² ≤ |P|²/ΔM²
        if i == 0:
            arr, ari = _cmul(a, Rr, Ri)
            rows.append((arr**2 + ari**2) / scale - (sup_max * (1 - slack)) ** 2 * P2)  # |A R|² ≤ b²|P|²
    a0, qb0 = (freq_response(v, w_obj) for v in (plants[0][0], delayed(plants[0][1], plants[0][2])))
    Ror, Roi = _on_circle(R_sym, w_obj)
    Sor, Soi = _on_circle(S_sym, w_obj)
    asr, asi = _cmul(a0, Sor, Soi)
    qbr, qbi = _cmul(qb0, Ror, Roi)
    syp2 = (asr**2 + asi**2) / ((asr + qbr) ** 2 + (asi + qbi) ** 2)
    rows.append(syp2 / ref**2 - tau)  # τ bounds the squared ratio
    start_tau_db = _tau_db(plants[0], R0, S0, w_obj, ref)
    lb = -np.inf * np.ones(n) if lbx is None else np.asarray(lbx, float)
    ub = np.inf * np.ones(n) if ubx is None else np.asarray(ubx, float)

    def solve(crossings):
        """IPOPT on the rows above plus the tracked crossings: (i, kind, ω₀, sign) ↦ a frequency variable each."""
        w = ca.SX.sym("w", len(crossings))
        extra, kinds = [], []
        for k, (i, kind, w0, sign) in enumerate(crossings):
            A, B, d = plants[i]
            N = _sym_response(delayed(B, d), R_sym, w[k])
            D = _sym_response(A, S_sym, w[k])
            re_nd, im_nd = N[0] * D[0] + N[1] * D[1], N[1] * D[0] - N[0] * D[1]
            d2 = D[0] ** 2 + D[1] ** 2
            scale = float(np.abs(freq_response(A, np.array([w0])) * freq_response(S0, np.array([w0])))[0]) ** 2
            if kind == "gain":  # a phase crossover: L real there, and out of (−g, −1/g)
                g_lin = 10 ** ((gm[i] + 0.01) / 20)  # 0.01 dB inside, for the check's own crossing search
                extra += [im_nd / scale, (-re_nd - d2 / g_lin if sign < 0 else re_nd + g_lin * d2) / scale]
            else:  # a gain crossover: |L| = 1 there, and 180° + ∠L ≥ φ (and ≥ ω τ for a delay margin τ)
                extra += [(N[0] ** 2 + N[1] ** 2 - d2) / scale,
                          (-re_nd - math.cos(math.radians(pm[i] + 0.01)) * d2) / scale]
                kinds += ["eq", "le"]
                if dl[i] > 0:
                    extra.append((-re_nd - ca.cos(w[k] * dl[i] * 1.0001 / Ts) * d2) / scale)
                    kinds.append("le")
                continue
            kinds += ["eq", "le"]
        g = ca.vertcat(*rows, *extra)
        m = g.numel()
        lbg = np.concatenate([-np.inf * np.ones(m - len(kinds)), [0.0 if k == "eq" else -np.inf for k in kinds]])
        w0s = np.array([c[2] for c in crossings])
        solver = IpoptSolver("fixed_order", {"x": ca.vertcat(x, tau, w), "f": tau, "g": g},
                             {"ipopt.max_iter": max_iter, "ipopt.tol": 1e-9})
        # each crossing's frequency stays within a factor 1.5 of where it started
        sol, run = solver.solve(x0=np.concatenate([x0, [10 ** (start_tau_db / 10)], w0s]),
                                lbx=np.concatenate([lb, [0.0], w0s / 1.5]),
                                ubx=np.concatenate([ub, [np.inf], np.minimum(w0s * 1.5, math.pi)]), lbg=lbg, ubg=0.0)
        return np.array(sol["x"]).ravel()[:n], run.status, run.iterations

    w_check = _check_omega(check_hz, Ts)

    def violation(R, S) -> str | None:
        """Why (R, S) fails the final check, or None."""
        return _violation(plants, R, S, Ts, modulus_min, sup_max, w_check, gm, pm, dl)

    def critical(R, S, only=None):
        """The crossings within 6 dB / 15° of each plant's required gain / phase margin, for (R, S)."""
        out = []
        for i, (A, B, d) in enumerate(plants):
            if (only is not None and i != only) or (gm[i] <= 0 and pm[i] <= 0 and dl[i] <= 0):
                continue
            loop = Loop(A, B, d, R, S, Ts)
            m = margins(loop, verification_grid())
            to_w = 2 * math.pi * Ts
            if gm[i] > 0:
                for f in m.phase_crossovers_hz:
                    L = loop.open_loop(np.array([f * to_w]))[0]
                    if abs(20 * math.log10(abs(L))) < gm[i] + 6:
                        out.append((i, "gain", f * to_w, -1.0 if abs(L) < 1 else 1.0))
            if pm[i] > 0 or dl[i] > 0:
                for f in m.gain_crossovers_hz:
                    L = loop.open_loop(np.array([f * to_w]))[0]
                    phase = (math.degrees(math.pi + np.angle(L)) + 180.0) % 360.0 - 180.0
                    delay = math.radians(phase) / (2 * math.pi * f)
                    if abs(phase) < pm[i] + 15 or (dl[i] > 0 and delay < 1.5 * dl[i]):
                        out.append((i, "phase", f * to_w, 0.0))
        return out

    where = {"Ts": float(Ts), "nominal": tuple(plants[0]), "objective_hz": np.asarray(objective_hz, dtype=float)}
    crossings = critical(R0, S0)
    for _ in range(3):
        xs, status, iterations = solve(crossings)
        finite = bool(np.all(np.isfinite(xs)))
        R1, S1 = (np.array(fR(xs)).ravel(), np.array(fS(xs)).ravel()) if finite else (R0, S0)
        why = violation(R1, S1) if finite else "non-finite parameters"
        if why is None or not why.startswith(("gain margin", "phase margin", "delay margin")):
            break
        plant = int(why.rsplit(" ", 1)[1])
        new = [c for c in critical(R1, S1, only=plant)
               if not any(c[0] == o[0] and c[1] == o[1] and abs(c[2] - o[2]) < 0.01 * o[2] for o in crossings)]
        if not new:
            break
        crossings = crossings + new
    tau1 = _tau_db(plants[0], R1, S1, w_obj, ref) if finite else math.inf
    start_ok = violation(R0, S0) is None
    if why is None and (tau1 < start_tau_db or not start_ok):  # a start that misses the constraints is no bar
        return FixedOrderResult(xs, R1, S1, tau1, start_tau_db, True, status, iterations, time.perf_counter() - t0,
                                **where)
    reason = why or f"its τ {tau1:.3f} dB is not below the start's {start_tau_db:.3f} dB"
    return FixedOrderResult(x0, R0, S0, start_tau_db, start_tau_db, start_ok,
                            f"{status}; the start kept: IPOPT's point {reason}", iterations, time.perf_counter() - t0,
                            **where)


def tustin_lead_lag(x: ca.SX, *, Ts: float, prewarp_hz: float) -> tuple[ca.SX, ca.SX]:
    """K (s + ω_i)/s · (1 + s/ω_z)/(1 + s/ω_p) · 1/(1 + s/ω_f) by Tustin (s = c(1 − q⁻¹)/(1 + q⁻¹), prewarped at
    ``prewarp_hz``) for x = (ln K, ln ω_i, ln ω_z, ln ω_p, ln ω_f): R and S of degree 3, H_S = 1 − q⁻¹ and H_R = 1 + q⁻¹
    included, normalised so that s0 = 1 (a numeric x gives the same R, S as scipy.signal.bilinear)."""
    wc = 2 * math.pi * prewarp_hz
    c = wc / math.tan(wc * Ts / 2)
    K, wi, wz, wp, wf = (ca.exp(x[k]) for k in range(5))

    def lin(a, b):  # a s + b → (a c + b) + (b − a c) q⁻¹
        return [a * c + b, b - a * c]

    def mul(p, q):
        out = [0] * (len(p) + len(q) - 1)
        for i, pi in enumerate(p):
            for j, qj in enumerate(q):
                out[i + j] = out[i + j] + pi * qj
        return out

    R = mul(mul([K * v for v in lin(1, wi)], lin(1 / wz, 1)), [1, 1])  # the numerator's (1 + q⁻¹): degree 3
    S = mul(mul([c, -c], lin(1 / wp, 1)), lin(1 / wf, 1))
    s0 = S[0]
    return ca.vertcat(*[r / s0 for r in R]), ca.vertcat(*[s / s0 for s in S])

"""Analysis of closed-loop output-error identification (seed §2.4): convexity, SPR condition, D_s, validation.

- :func:`convexity`: a parametrization Γ(θ) = Mθ is linear (Γ'θ constant, checked symbolically by CasADi), so the
  criterion J is convex in θ; otherwise the eigenvalues of the Hessian of the output-error criterion
  J(θ) = mean ε(θ)² at θ̂ (central differences of closed-loop simulations) tell whether it is locally convex.
- :func:`spr_check`: H'r(z⁻¹) = S/P − λ2/2 must be strictly positive real (2.32, 2.36); the minimum of its real part
  on a dense grid, the verdict and the worst frequency.
- :func:`in_Ds`: the estimated model in closed loop with the controller is stable.
- :func:`validate`: Landau's closed-loop validation — the normalised cross-correlations between the output error
  ε(k) = y(k) − ŷ(k) (the predictor with θ̂ fixed) and the predicted outputs ŷ(k − i), i = 1 … n + d, each to stay
  below 2.17/√N; the estimated closed-loop poles; and the estimated closed-loop frequency response S_yr.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from greybox.polynomials import freq_response, is_stable, poly_add, poly_mul, poly_roots
from greybox.simulation import simulate_closed_loop

__all__ = ["convexity", "spr_check", "in_Ds", "validate", "closed_loop_polynomial", "bias_integrand"]


def closed_loop_polynomial(model, theta, R, S) -> np.ndarray:
    A, B = model.siso_polynomials(theta)
    return poly_add(poly_mul(A, S), poly_mul(np.concatenate([np.zeros(model.delay), B]), R))


def in_Ds(model, theta, R, S) -> bool:
    return is_stable(closed_loop_polynomial(model, theta, R, S))


def _criterion(model, theta, R, S, r, y, excitation):
    sim = simulate_closed_loop(model, R, S, r, theta=np.asarray(theta, float), excitation=excitation)
    return float(np.mean((y - sim.y) ** 2))


def convexity(model, theta, R, S, r, y, *, excitation="reference") -> dict:
    f = model.gamma_function(jacobian=True)
    t = ca.MX.sym("t", model.d0)
    J = f(t)[1]
    hessian_of_gamma = ca.jacobian(ca.vec(J), t)
    linear = hessian_of_gamma.nnz() == 0 or bool(np.all(np.array(ca.Function("h", [t], [hessian_of_gamma])(theta)) == 0))
    if linear:
        # confirm at two random points: a linear Γ has the same Jacobian everywhere
        rng = np.random.default_rng(0)
        J1 = np.array(f(np.asarray(theta) + rng.standard_normal(model.d0))[1])
        J2 = np.array(f(np.asarray(theta) - rng.standard_normal(model.d0))[1])
        linear = bool(np.allclose(J1, J2, atol=1e-12))
    if linear:
        return {"linear": True, "convex": True, "message": "Γ(θ) = Mθ is linear in θ: the criterion J is convex"}
    theta = np.asarray(theta, dtype=float)
    h = 1e-4 * np.maximum(np.abs(theta), 1e-3)
    d0 = theta.size
    H = np.zeros((d0, d0))
    base = _criterion(model, theta, R, S, r, y, excitation)
    for i in range(d0):
        for j in range(i, d0):
            ei, ej = np.eye(d0)[i] * h[i], np.eye(d0)[j] * h[j]
            fpp = _criterion(model, theta + ei + ej, R, S, r, y, excitation)
            fpm = _criterion(model, theta + ei - ej, R, S, r, y, excitation)
            fmp = _criterion(model, theta - ei + ej, R, S, r, y, excitation)
            fmm = _criterion(model, theta - ei - ej, R, S, r, y, excitation)
            H[i, j] = H[j, i] = (fpp - fpm - fmp + fmm) / (4 * h[i] * h[j])
    eig = np.linalg.eigvalsh(H)
    return {"linear": False, "convex": bool(np.all(eig > 0)), "hessian_eigenvalues": eig.tolist(), "criterion": base,
            "message": "nonlinear Γ(θ): J is " + ("locally convex at θ̂" if np.all(eig > 0) else "not convex at θ̂")}


def spr_check(S, P, lambda2: float = 1.0, *, n_freq: int = 4096) -> dict:
    """Strict positive realness of S/P − λ2/2 (SISO RS loop)."""
    w = np.linspace(0, math.pi, n_freq)
    H = freq_response(S, w) / freq_response(P, w) - lambda2 / 2
    k = int(np.argmin(H.real))
    return {"spr": bool(H.real[k] > 0 and is_stable(P)), "min_real": float(H.real[k]),
            "worst_omega_rad_per_sample": float(w[k]), "lambda2": lambda2}


def validate(model, theta, R, S, r, y, *, excitation="reference") -> dict:
    sim = simulate_closed_loop(model, R, S, r, theta=np.asarray(theta, float), excitation=excitation)
    eps = y - sim.y
    N = y.size
    lags = model.n_states + model.delay
    threshold = 2.17 / math.sqrt(N)
    norm = math.sqrt(np.sum(eps**2) * np.sum(sim.y**2)) or 1.0
    rn = [float(np.sum(eps[i:] * sim.y[:-i]) / norm) for i in range(1, lags + 1)]
    P = closed_loop_polynomial(model, theta, R, S)
    A, B = model.siso_polynomials(theta)
    w = np.logspace(-3, 0, 200) * math.pi
    Syr = freq_response(poly_mul(np.concatenate([np.zeros(model.delay), B]), R), w) / freq_response(P, w)
    return {"uncorrelation": {"rn": rn, "threshold": threshold, "passed": bool(np.all(np.abs(rn) <= threshold))},
            "closed_loop_poles": [[float(z.real), float(z.imag)] for z in poly_roots(P)],
            "in_Ds": bool(is_stable(P)), "eps_rms": float(np.sqrt(np.mean(eps**2))),
            "closed_loop_response": {"omega": w.tolist(), "magnitude_db": (20 * np.log10(np.abs(Syr))).tolist()}}


def bias_integrand(A, B, d, A_hat, B_hat, R, S, omega, *, excitation: str = "reference", phi_r=1.0):
    """The asymptotic bias distribution of CLOE (§2.4.4): |S_yp|² |S_yu − Ŝ_yu|² |Ŝ_yp|² φ_w at ω (rad/sample).

    S_yu = q⁻ᵈB/A is the plant from u to y (Ŝ_yu the model's) and w the excitation seen at the plant input:
    w = (R/S) r for excitation at the reference, w = r for excitation at the input, so φ_w = |R/S|² φ_r or φ_r.
    This is exact, not only asymptotic: with the noise left out, the closed-loop output error is
    ε = y − ŷ = S_yp Ŝ_yp (S_yu − Ŝ_yu) w (tested), so θ̂ minimises the integral of this integrand plus a noise term that
    does not depend on θ̂. Returns the integrand, the weight |S_yp Ŝ_yp|² φ_w and the model error |S_yu − Ŝ_yu|.
    """
    w = np.asarray(omega, dtype=float)
    qB, qB_hat = np.concatenate([np.zeros(d), B]), np.concatenate([np.zeros(d), B_hat])
    P = poly_add(poly_mul(A, S), poly_mul(qB, R))
    P_hat = poly_add(poly_mul(A_hat, S), poly_mul(qB_hat, R))
    fr = lambda p: freq_response(p, w)  # noqa: E731
    Syp, Syp_hat = fr(poly_mul(A, S)) / fr(P), fr(poly_mul(A_hat, S)) / fr(P_hat)
    G, G_hat = fr(qB) / fr(A), fr(qB_hat) / fr(A_hat)
    phi_w = np.abs(fr(R) / fr(S)) ** 2 * phi_r if excitation == "reference" else np.full(w.shape, float(phi_r))
    weight = np.abs(Syp * Syp_hat) ** 2 * phi_w
    error = np.abs(G - G_hat)
    return {"omega": w, "integrand": weight * error**2, "weight": weight, "model_error": error}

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
from numpy.typing import ArrayLike

from greybox.polynomials import freq_response, is_stable, poly_mul, poly_roots
from greybox.rs import closed_loop_polynomial, delayed
from greybox.simulation import simulate_closed_loop
from greybox.statespace import ParametricStateSpace

CLOSENESS_SAMPLES = 50_000  # the direct closed-loop fit of the closeness check uses at most the last this many
EXACT_FIT = 1e-6  # rms ε / rms y below which the fit is exact (120 dB down: below any measurement's quantisation)

__all__ = ["EXACT_FIT", "uncorrelation_test", "whiteness_test", "positive_correlation_test",
           "convexity", "spr_check", "spr_check_mimo", "in_Ds", "validate",
           "estimated_closed_loop", "bias_integrand", "closed_loop_comparison"]


def estimated_closed_loop(model: ParametricStateSpace, theta: ArrayLike, R: ArrayLike, S: ArrayLike) -> np.ndarray:
    """P̂ = Â S + q⁻ᵈ B̂ R of the model at θ̂ in closed loop with R/S (:func:`greybox.rs.closed_loop_polynomial`).

    Parameters
    ----------
    model : ParametricStateSpace
        A SISO model.
    theta : array_like or dict
        The estimate θ̂.
    R, S : array_like
        The controller, q⁰ term first.

    Returns
    -------
    numpy.ndarray
        P̂, q⁰ term first.
    """
    A, B = model.siso_polynomials(theta)
    return closed_loop_polynomial(A, B, model.delay, R, S)


def in_Ds(model: ParametricStateSpace, theta: ArrayLike, R: ArrayLike, S: ArrayLike) -> bool:
    """θ̂ ∈ D_s: the estimated model in closed loop with R/S is stable.

    Parameters
    ----------
    model : ParametricStateSpace
        A SISO model.
    theta : array_like or dict
        The estimate θ̂.
    R, S : array_like
        The controller, q⁰ term first.

    Returns
    -------
    bool
    """
    return is_stable(estimated_closed_loop(model, theta, R, S))


def _criterion(model, theta, R, S, r, y, excitation):
    sim = simulate_closed_loop(model, R, S, r, theta=np.asarray(theta, float), excitation=excitation)
    return float(np.mean((y - sim.y) ** 2))


def convexity(model: ParametricStateSpace, theta: ArrayLike, R: ArrayLike, S: ArrayLike, r: ArrayLike, y: ArrayLike, *,
              excitation: str = "reference") -> dict:
    """Convexity of the output-error criterion J(θ) = mean ε(θ)² at θ̂ (seed §2.4).

    A linear parametrization Γ(θ) = Mθ (Γ'θ constant, checked symbolically by CasADi and at two random points) makes J
    convex; otherwise the eigenvalues of J's Hessian at θ̂ (central differences of closed-loop simulations) say whether
    it is locally convex.

    Parameters
    ----------
    model : ParametricStateSpace
        A SISO model.
    theta : array_like
        θ̂.
    R, S : array_like
        The controller.
    r, y : array_like
        The record.
    excitation : {"reference", "input"}
        Where r enters.

    Returns
    -------
    dict
        ``linear``, ``convex``, ``message`` and, for a nonlinear Γ, ``hessian_eigenvalues`` and ``criterion``.
    """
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


def spr_check(S: ArrayLike, P: ArrayLike, lambda2: float = 1.0, *, n_freq: int = 4096) -> dict:
    """Strict positive realness of S/P − λ2/2 (SISO RS loop).

    Parameters
    ----------
    S, P : array_like
        The controller's S and the (estimated) closed-loop polynomial P, q⁰ term first.
    lambda2 : float
        max λ2(k) of the adaptation law.
    n_freq : int
        Grid size on [0, π].

    Returns
    -------
    dict
        ``spr`` (min Re > 0 and P stable), ``min_real``, ``worst_omega_rad_per_sample``, ``lambda2``.
    """
    w = np.linspace(0, math.pi, n_freq)
    H = freq_response(S, w) / freq_response(P, w) - lambda2 / 2
    k = int(np.argmin(H.real))
    return {"spr": bool(H.real[k] > 0 and is_stable(P)), "min_real": float(H.real[k]),
            "worst_omega_rad_per_sample": float(w[k]), "lambda2": lambda2}


def uncorrelation_test(y: ArrayLike, y_hat: ArrayLike, lags: int) -> dict:
    """Landau's uncorrelation test, per output: RN_i(j) = Σ ε_i(k) ŷ_i(k−j) / √(Σ ε_i² Σ ŷ_i²), j = 1 … lags, with
    ε = y − ŷ (the predictor at θ̂ fixed), each |RN| ≤ 2.17/√N. A residual below :data:`EXACT_FIT` times the output's
    rms (noise-free data, exact model) makes RN a ratio of round-off errors: it is an exact fit and passes.

    Parameters
    ----------
    y, y_hat : array_like
        Measured and predicted outputs, p × N (or N).
    lags : int
        n + d.

    Returns
    -------
    dict
        ``rn`` (one list per output), ``threshold``, ``exact_fit`` and ``passed``.
    """
    y, y_hat = np.atleast_2d(np.asarray(y, float)), np.atleast_2d(np.asarray(y_hat, float))
    eps = y - y_hat
    rn = []
    for e, p in zip(eps, y_hat):
        norm = math.sqrt(np.sum(e**2) * np.sum(p**2)) or 1.0
        rn.append([float(np.sum(e[j:] * p[:-j]) / norm) for j in range(1, lags + 1)])
    threshold = 2.17 / math.sqrt(y.shape[1])
    exact = bool(np.all(np.sqrt(np.mean(eps**2, axis=1)) <= EXACT_FIT * np.sqrt(np.mean(y**2, axis=1))))
    return {"rn": rn, "threshold": threshold, "exact_fit": exact,
            "passed": bool(exact or np.all(np.abs(np.array(rn)) <= threshold))}


def whiteness_test(residual: ArrayLike, lags: int | None = None, alpha: float = 0.01) -> dict:
    """Ljung–Box portmanteau test that a residual sequence is white.

    Q = N(N + 2) Σ_{k=1}^{K} ρ̂(k)² / (N − k), with ρ̂(k) the sample autocorrelation of the mean-removed residual, is
    χ²(K) for white residuals; the test passes when P(χ²(K) > Q) ≥ alpha. Residuals of a model that misses a smooth
    part of the data are positively correlated over many lags and fail. A zero residual (an exact fit) passes.

    Parameters
    ----------
    residual : array_like
        In the order of the independent variable (time, or Δz).
    lags : int, optional
        K; min(10, N // 5) when None.
    alpha : float
        Level of the test (0.01: one white sequence in 100 fails).

    Returns
    -------
    dict
        ``name``, ``lags``, ``statistic`` (Q), ``p_value``, ``alpha``, ``autocorrelation`` (ρ̂(1…K)) and ``passed``.
    """
    from scipy.special import chdtrc

    n, K, rho = _autocorrelation(residual, lags)
    if rho is None:
        return _exact_fit_result("Ljung-Box", K, alpha)
    Q = float(n * (n + 2) * np.sum(rho**2 / (n - np.arange(1, K + 1))))
    p = float(chdtrc(K, Q))
    return {"name": "Ljung-Box", "lags": K, "statistic": Q, "p_value": p, "alpha": alpha,
            "autocorrelation": rho.tolist(), "passed": bool(p >= alpha)}


def _autocorrelation(residual: ArrayLike, lags: int | None) -> tuple[int, int, np.ndarray | None]:
    """(N, K, ρ̂(1…K)) of the mean-removed sequence, ρ̂(k) = Σ r(t)r(t−k)/Σ r(t)²; ρ̂ None for a zero sequence."""
    r = np.asarray(residual, dtype=float).ravel()
    n = r.size
    K = min(10, n // 5) if lags is None else int(lags)
    if K < 1 or n < K + 2:
        raise ValueError(f"autocorrelation test needs more samples than lags + 1 (N = {n}, K = {K})")
    r = r - r.mean()
    c0 = float(r @ r)
    if c0 == 0.0:
        return n, K, None
    return n, K, np.array([float(r[k:] @ r[:-k]) / c0 for k in range(1, K + 1)])


def _exact_fit_result(name: str, K: int, alpha: float) -> dict:
    return {"name": name, "lags": K, "statistic": 0.0, "p_value": 1.0, "alpha": alpha, "autocorrelation": [0.0] * K,
            "passed": True}


def positive_correlation_test(residual: ArrayLike, lags: int | None = None, alpha: float = 0.01) -> dict:
    """One-sided test for the positive autocorrelation that a missing smooth term leaves in a residual.

    S = Σ_{k=1}^{K} ρ̂(k); for white residuals E S ≈ −K/N and var S ≈ Σ_k (N − k)/(N(N + 2)) (Bartlett), so
    z = (S + K/N)/√var is N(0, 1) and the test fails when P(Z > z) < alpha. A model that misses a smooth part of
    the data makes every ρ̂(k) at small lags positive, and the sum is the most powerful direction for that; negative
    autocorrelation (which a smooth misfit cannot cause, and a chance noise draw can) passes. A zero residual (an exact
    fit) passes. The sum of sample autocorrelations is slightly skewed: at alpha = 0.01 the measured level on white
    noise is 1.7 % at N = 100 and 1.35 % at N = 400 to 2000 (4000 draws each).

    Parameters
    ----------
    residual : array_like
        In the order of the independent variable (time, or Δz).
    lags : int, optional
        K; min(10, N // 5) when None.
    alpha : float
        Level of the test.

    Returns
    -------
    dict
        ``name``, ``lags``, ``statistic`` (z), ``p_value``, ``alpha``, ``autocorrelation`` (ρ̂(1…K)) and ``passed``.
    """
    from scipy.special import ndtr

    name = "summed autocorrelation (one-sided)"
    n, K, rho = _autocorrelation(residual, lags)
    if rho is None:
        return _exact_fit_result(name, K, alpha)
    k = np.arange(1, K + 1)
    z = float((rho.sum() + K / n) / np.sqrt(np.sum((n - k) / (n * (n + 2.0)))))
    p = float(1.0 - ndtr(z))
    return {"name": name, "lags": K, "statistic": z, "p_value": p, "alpha": alpha, "autocorrelation": rho.tolist(),
            "passed": bool(p >= alpha)}


def validate(model: ParametricStateSpace, theta: ArrayLike, R: ArrayLike, S: ArrayLike, r: ArrayLike, y: ArrayLike, *,
             excitation: str = "reference") -> dict:
    """Landau's closed-loop validation of θ̂.

    The normalised cross-correlations RN(i) between the output error ε(k) = y(k) − ŷ(k) (predictor with θ̂ fixed) and
    ŷ(k − i), i = 1 … n + d, must stay below 2.17/√N (a residual below :data:`EXACT_FIT` times the output's rms is
    an exact fit and passes); also the estimated closed-loop poles, D_s, the closeness to a direct fit of the closed
    loop and its frequency response S_yr.

    Parameters
    ----------
    model : ParametricStateSpace
        A SISO model.
    theta : array_like
        θ̂.
    R, S : array_like
        The controller.
    r, y : array_like
        The record.
    excitation : {"reference", "input"}
        Where r enters.

    Returns
    -------
    dict
        ``uncorrelation`` (rn, threshold, passed), ``closed_loop_poles``, ``closeness``, ``in_Ds``, ``eps_rms`` and
        ``closed_loop_response``.
    """
    sim = simulate_closed_loop(model, R, S, r, theta=np.asarray(theta, float), excitation=excitation)
    eps = y - sim.y
    test = uncorrelation_test(y, sim.y, model.n_states + model.delay)
    P = estimated_closed_loop(model, theta, R, S)
    A, B = model.siso_polynomials(theta)
    w = np.logspace(-3, 0, 200) * math.pi
    Syr = freq_response(poly_mul(delayed(B, model.delay), R), w) / freq_response(P, w)
    return {"uncorrelation": {**test, "rn": test["rn"][0]},
            "closed_loop_poles": [[float(z.real), float(z.imag)] for z in poly_roots(P)],
            "closeness": closed_loop_comparison(model, theta, R, S, np.asarray(r, float), np.asarray(y, float)),
            "in_Ds": bool(is_stable(P)), "eps_rms": float(np.sqrt(np.mean(eps**2))),
            "closed_loop_response": {"omega": w.tolist(), "magnitude_db": (20 * np.log10(np.abs(Syr))).tolist()}}


def bias_integrand(A: ArrayLike, B: ArrayLike, d: int, A_hat: ArrayLike, B_hat: ArrayLike, R: ArrayLike, S: ArrayLike,
                   omega: ArrayLike, *, excitation: str = "reference", phi_r: ArrayLike = 1.0) -> dict:
    """The asymptotic bias distribution of CLOE (§2.4.4): |S_yp|² |S_yu − Ŝ_yu|² |Ŝ_yp|² φ_w at ω (rad/sample).
    S_yu = q⁻ᵈB/A is the plant from u to y (Ŝ_yu the model's) and w the excitation seen at the plant input:
    w = (R/S) r for excitation at the reference, w = r for excitation at the input, so φ_w = |R/S|² φ_r or φ_r.
    This is exact, not only asymptotic: with the noise left out, the closed-loop output error is
    ε = y − ŷ = S_yp Ŝ_yp (S_yu − Ŝ_yu) w (tested), so θ̂ minimises the integral of this integrand plus a noise term that
    does not depend on θ̂. Returns the integrand, the weight |S_yp Ŝ_yp|² φ_w and the model error |S_yu − Ŝ_yu|.

    Parameters
    ----------
    A, B : array_like
        The true plant (B with its q⁰ term).
    d : int
        Delay in samples.
    A_hat, B_hat : array_like
        The model.
    R, S : array_like
        The controller.
    omega : array_like
        Frequencies in rad/sample.
    excitation : {"reference", "input"}
        Where the excitation enters.
    phi_r : float or array_like
        The excitation's spectrum φ_r(ω).

    Returns
    -------
    dict
        ``omega``, ``integrand``, ``weight`` and ``model_error``.
    """
    w = np.asarray(omega, dtype=float)
    qB, qB_hat = delayed(B, d), delayed(B_hat, d)
    P, P_hat = closed_loop_polynomial(A, B, d, R, S), closed_loop_polynomial(A_hat, B_hat, d, R, S)
    fr = lambda p: freq_response(p, w)  # noqa: E731
    Syp, Syp_hat = fr(poly_mul(A, S)) / fr(P), fr(poly_mul(A_hat, S)) / fr(P_hat)
    G, G_hat = fr(qB) / fr(A), fr(qB_hat) / fr(A_hat)
    phi_w = np.abs(fr(R) / fr(S)) ** 2 * phi_r if excitation == "reference" else np.full(w.shape, float(phi_r))
    weight = np.abs(Syp * Syp_hat) ** 2 * phi_w
    error = np.abs(G - G_hat)
    return {"omega": w, "integrand": weight * error**2, "weight": weight, "model_error": error}


def spr_check_mimo(model: ParametricStateSpace, theta: ArrayLike, controller: tuple, lambda2: float = 1.0, *,
                   n_freq: int = 2048) -> dict:
    """SPR of H'r(z⁻¹) = [I + z⁻¹(A* + B*K)]⁻¹ − (λ2/2)I (2.32, 2.36) for the MIMO predictor: with the common
    denominator A = 1 + z⁻¹A* and the numerators q⁻ᵈB = z⁻¹B*, I + z⁻¹(A* I + B*K) = A I + q⁻ᵈ B K, so
    H'r = (A I + q⁻ᵈ B K)⁻¹ − (λ2/2)I (for SISO with K = R/S this is S/P − λ2/2). The minimum eigenvalue of the
    Hermitian part over a dense grid, the verdict and the worst frequency. ``controller`` = (A_c, B_c, C_c, D_c), e ↦ u.

    Parameters
    ----------
    model : ParametricStateSpace
        The model (p outputs, m inputs).
    theta : array_like
        θ̂.
    controller : tuple of array_like
        (A_c, B_c, C_c, D_c).
    lambda2 : float
        max λ2(k).
    n_freq : int
        Grid size on [0, π].

    Returns
    -------
    dict
        ``spr``, ``min_eigenvalue``, ``worst_omega_rad_per_sample``, ``lambda2``.
    """
    A, B = model.polynomials(theta)  # A: (n+1,), B: (p, m, n+1)
    Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(v, dtype=float)) for v in controller)
    p, m = model.n_outputs, model.n_inputs
    w = np.linspace(0, math.pi, n_freq)
    worst, worst_w = math.inf, 0.0
    for wk in w:
        z = np.exp(1j * wk)
        a = np.polyval(A[::-1], 1 / z)
        Bz = np.array([[np.polyval(B[i, j][::-1], 1 / z) for j in range(m)] for i in range(p)]) * z ** (-model.delay)
        K = Dc + (Cc @ np.linalg.solve(z * np.eye(Ac.shape[0]) - Ac, Bc) if Ac.size else 0)
        H = np.linalg.inv(a * np.eye(p) + Bz @ K) - lambda2 / 2 * np.eye(p)
        lam_min = float(np.min(np.linalg.eigvalsh(0.5 * (H + H.conj().T))))
        if lam_min < worst:
            worst, worst_w = lam_min, float(wk)
    return {"spr": bool(worst > 0), "min_eigenvalue": worst, "worst_omega_rad_per_sample": worst_w, "lambda2": lambda2}


def closed_loop_comparison(model: ParametricStateSpace, theta: ArrayLike, R: ArrayLike, S: ArrayLike, r: ArrayLike,
                           y: ArrayLike) -> dict:
    """Landau's closeness check: the closed loop r → y identified directly from the data (an output-error fit of the
    orders of q⁻ᵈBR/P, started from least squares) against the closed loop computed from the estimated model — the
    matched pole distances and the largest gap between the two frequency responses (dB). Poles that the data barely
    excite (near z = 0, or nearly cancelled by zeros) are poorly determined by any direct fit: read the response gap
    first. On long records the direct fit uses the last :data:`CLOSENESS_SAMPLES` samples, with the exact Jacobian
    (filtered regressors).

    Parameters
    ----------
    model : ParametricStateSpace
        A SISO model.
    theta : array_like
        θ̂.
    R, S : array_like
        The controller.
    r, y : numpy.ndarray
        The record.

    Returns
    -------
    dict
        ``pole_distances``, ``max_pole_distance``, ``max_response_gap_db`` and ``direct_poles``.
    """
    P_hat = estimated_closed_loop(model, theta, R, S)
    A_hat, B_hat = model.siso_polynomials(theta)
    num_hat = poly_mul(delayed(B_hat, model.delay), R)
    na, nb = P_hat.size - 1, num_hat.size
    if y.size > CLOSENESS_SAMPLES:  # the last samples: the direct fit's statistics need no more
        r, y = r[-CLOSENESS_SAMPLES:], y[-CLOSENESS_SAMPLES:]
    N = y.size
    k0 = max(na, nb)
    cols = [-y[k0 - i : N - i] for i in range(1, na + 1)] + [r[k0 - i : N - i] for i in range(nb)]
    coeffs = np.linalg.lstsq(np.column_stack(cols), y[k0:], rcond=None)[0]
    from scipy.optimize import least_squares
    from scipy.signal import lfilter

    def residual(c):
        den = np.concatenate([[1.0], c[:na]])
        if np.max(np.abs(np.roots(den))) >= 1:
            return np.full(N, 1e3)
        return y - lfilter(c[na:], den, r)

    def jacobian(c):
        # ŷ = (num/den) r: ∂ŷ/∂b_j = q⁻ʲ r / den, ∂ŷ/∂a_i = −q⁻ⁱ ŷ / den (residual = y − ŷ, so the signs flip)
        den = np.concatenate([[1.0], c[:na]])
        if np.max(np.abs(np.roots(den))) >= 1:
            return np.zeros((N, c.size))
        y_hat = lfilter(c[na:], den, r)
        fy, fr = lfilter([1.0], den, y_hat), lfilter([1.0], den, r)
        shift = lambda v, i: np.concatenate([np.zeros(i), v[: N - i]])  # noqa: E731
        return np.column_stack([shift(fy, i) for i in range(1, na + 1)] + [-shift(fr, j) for j in range(nb)])

    start = coeffs if np.max(np.abs(np.roots(np.concatenate([[1.0], coeffs[:na]])))) < 1 else \
        np.concatenate([P_hat[1:], num_hat])
    coeffs = least_squares(residual, start, jac=jacobian, method="lm").x
    P_direct = np.concatenate([[1.0], coeffs[:na]])
    num_direct = coeffs[na:]
    poles_hat, poles_direct = poly_roots(P_hat), poly_roots(P_direct)
    remaining = list(poles_direct)
    distances = []
    for z in poles_hat:
        if not remaining:
            break
        k = int(np.argmin([abs(z - q) for q in remaining]))
        distances.append(float(abs(z - remaining.pop(k))))
    w = np.logspace(-3, 0, 300) * math.pi
    resp_hat = freq_response(num_hat, w) / freq_response(P_hat, w)
    resp_direct = freq_response(num_direct, w) / freq_response(P_direct, w)
    gap_db = np.abs(20 * np.log10(np.abs(resp_hat) / np.abs(resp_direct)))
    return {"pole_distances": distances, "max_pole_distance": max(distances) if distances else 0.0,
            "max_response_gap_db": float(np.max(gap_db)),
            "direct_poles": [[float(z.real), float(z.imag)] for z in poles_direct]}

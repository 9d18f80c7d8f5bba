"""Recursive closed-loop output-error (CLOE) identification of grey-box models: RLS-2, IGM-1, IGM-2 and GM-2.

Model set (2.7): x(k+1) = A0(θ)x(k) + B0(θ)u(k−d), y(k) = C0(θ)x(k) + p(k), in closed loop with a known RS
controller. The predictor runs Γ(θ̂) in the same loop, driven by the same excitation (2.19–2.25):

    φ(k) = [−ŷ(k) … −ŷ(k−n+1), û(k−d) … û(k−n+1−d)]ᵀ,   S û = T r − R ŷ  (T = R at the reference, T = S at the input)
    ŷ°(k+1) = Γᵀ(θ̂(k)) φ(k),  ε°(k+1) = y(k+1) − ŷ°(k+1),  ŷ(k+1) = Γᵀ(θ̂(k+1)) φ(k),  ε(k+1) = y(k+1) − ŷ(k+1).

Algorithms (J = Γ'θ(θ̂(k)), 2n × d0):

- RLS-2 (2.29): F(k+1)⁻¹ = λ1(k) F(k)⁻¹ + λ2(k) φφᵀ and θ̂(k+1) = θ̂(k) + J⁺ F(k+1) φ(k) ε°(k+1), with J⁺ the
  pseudoinverse (a left inverse when d0 < 2n, the least-norm step when J is rank-deficient).
- IGM-1: θ̂(k+1) = θ̂(k) + α1 Jᵀφ(k) ε°(k+1), the gradient of ε°² that ignores how φ depends on θ̂.
- IGM-2: θ̂(k+1) = θ̂(k) + α2 Jᵀφ(k) ε°(k+1) / (1 + α2 ‖Jᵀφ(k)‖²), its a posteriori (normalised) form.
- GM-2 (2.26): θ̂(k+1) = θ̂(k) + α (Jᵀφ(k) + (∂φ(k)ᵀ/∂θ̂) Γ) ε°(k+1), with ∂φ/∂θ̂ the sensitivity of the predictor's
  regressor, propagated through the predictor's own closed-loop recursion by CasADi forward AD, and the same
  normalisation as IGM-2.

The IGM forms are the standard (normalised) integral-gradient adaptation laws; the issue names the seed's (2.27) and
(2.28) without their text here, so treat them as this module's definitions.

Gain schedules for RLS-2 (F(0) = f0·I, λ2 = 1): ``decreasing`` (λ1 = 1), ``constant`` forgetting (λ1 < 1),
``variable`` forgetting λ1(k) = λ0 λ1(k−1) + 1 − λ0, and ``constant_trace`` (λ1 chosen so that tr F stays tr F(0)).
The guard F(k)⁻¹ > α_F F(0)⁻¹ is kept by falling back to λ1 = 1 when λmax(F) would exceed f0/α_F.

Divergence: a non-finite or exploding θ̂ (the first bad sample is named), or an estimated closed loop outside D_s at
three consecutive chunk ends or at the end of a pass.

Implementation: one step is a CasADi Function (state, [r, y]) → (state, [ε°, ε, θ̂]); a record runs in chunks through
``step.fold`` (the state carried, only the last one returned, the per-sample outputs stacked); for models whose graph expands to SX the step is compiled to native code (greybox.compiled).
:func:`run_numpy` is the plain per-sample reference, for tests and as the benchmark baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from greybox.compiled import compiled
from greybox.errors import ComputationError, InputError
from greybox.polynomials import as_poly, is_stable

__all__ = ["PAASettings", "PAAResult", "ClosedLoopIdentifier", "ALGORITHMS", "SCHEDULES", "run_numpy"]

ALGORITHMS = ("rls2", "igm1", "igm2", "gm2")
OUTSIDE_DS_CHUNKS = 3  # D_s is checked at every chunk end (8192 samples); three in a row outside is divergence
SCHEDULES = ("decreasing", "constant", "variable", "constant_trace")


@dataclass(frozen=True)
class PAASettings:
    """Documented, stable defaults: RLS-2 with variable forgetting (λ1(0) = 0.95, λ0 = 0.99), f0 = 1000, α_F = 1e-6;
    IGM-2 and GM-2 with α = 0.5 (normalised, so stable for any α > 0); IGM-1 with α = 0.01 (not normalised: it needs
    α‖Jᵀφ‖² < 2, which 0.01 keeps for signals of order one)."""

    algorithm: str = "rls2"
    schedule: str = "variable"
    f0: float = 1000.0
    lambda1: float = 0.95
    lambda0: float = 0.99
    alpha: float | None = None  # None: 0.01 for igm1, 0.5 for igm2 and gm2
    guard: float = 1e-6
    rcond: float = 1e-8

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise InputError(f"--algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        if self.schedule not in SCHEDULES:
            raise InputError(f"gain schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        if not (self.f0 > 0 and math.isfinite(self.f0)):
            raise InputError(f"--f0 must be positive, got {self.f0!r}")
        if not 0 < self.lambda1 <= 1:
            raise InputError(f"--lambda1 must be in (0, 1], got {self.lambda1!r}")
        if not 0 < self.lambda0 <= 1:
            raise InputError(f"--lambda0 must be in (0, 1], got {self.lambda0!r}")
        if self.alpha is None:
            object.__setattr__(self, "alpha", 0.01 if self.algorithm == "igm1" else 0.5)
        if not (self.alpha > 0 and math.isfinite(self.alpha)):
            raise InputError(f"--alpha must be positive, got {self.alpha!r}")


@dataclass
class PAAResult:
    algorithm: str
    theta: np.ndarray
    gamma: np.ndarray
    samples: int
    passes: int
    eps_prior: np.ndarray | None
    theta_history: np.ndarray | None
    distance: np.ndarray | None
    final_eps_rms: float
    status: str = "converged"
    warnings: list[str] = field(default_factory=list)


def pinv_step(J, step_gamma, rcond: float):
    """J⁺ · step_gamma in CasADi, with J's columns scaled to unit norm first so that the tiny regularisation δ
    (rank deficiency → least-norm step) does not depend on the parameters' units: J⁺ ≈ D⁻¹ (JsᵀJs + δI)⁻¹ Jsᵀ,
    Js = J D⁻¹."""
    col = ca.sqrt(ca.sum1(J * J)).T + 1e-300
    Js = J / ca.repmat(col.T, J.shape[0], 1)
    return ca.solve(ca.mtimes(Js.T, Js) + rcond * ca.DM.eye(J.shape[1]), ca.mtimes(Js.T, step_gamma)) / col


class ClosedLoopIdentifier:
    """CLOE identification of a SISO :class:`~greybox.statespace.ParametricStateSpace` in closed loop with R/S.

    Parameters
    ----------
    model : ParametricStateSpace
        Strictly proper SISO model; its parameter values are θ̂(0).
    R, S : array_like
        The controller, q⁰ term first, fixed parts included.
    excitation : {"reference", "input"}
    settings : PAASettings
    """

    def __init__(self, model, R, S, *, excitation: str = "reference", settings: PAASettings | None = None):
        settings = PAASettings() if settings is None else settings
        if not model.is_siso:
            raise InputError("closed-loop identification handles SISO models here (MIMO is not implemented yet)")
        if not model.strictly_proper:
            raise InputError("the model must be strictly proper (D = 0) for the CLOE predictor")
        if excitation not in ("reference", "input"):
            raise InputError(f"--excitation must be 'reference' or 'input', got {excitation!r}")
        self.model, self.settings, self.excitation = model, settings, excitation
        self.R, self.S = as_poly(R, name="R"), as_poly(S, name="S")
        if abs(self.S[0]) < 1e-12:
            raise InputError("S(0) must not be 0")
        self.T = self.R if excitation == "reference" else self.S
        self.n, self.d, self.d0 = model.n_states, model.delay, model.d0
        if self.d0 == 0:
            raise InputError("the model has no free parameters to identify")
        self.ny = max(self.n, self.R.size)  # ŷ(k) … ŷ(k−ny+1)
        self.nu = max(self.n + self.d, self.S.size)  # û(k) … û(k−nu+1)
        self.nr = max(self.T.size - 1, 1)  # r(k) … r(k−nr+1)
        self._build()

    # -- the symbolic step ------------------------------------------------------------------------------------------
    def _layout(self):
        n2 = 2 * self.n
        sizes = {"theta": self.d0, "F": n2 * n2 if self.settings.algorithm == "rls2" else 0,
                 "lam": 1, "yh": self.ny, "uh": self.nu, "rh": self.nr,
                 "dy": self.ny * self.d0 if self.settings.algorithm == "gm2" else 0,
                 "du": self.nu * self.d0 if self.settings.algorithm == "gm2" else 0}
        offsets, pos = {}, 0
        for key, size in sizes.items():
            offsets[key] = (pos, pos + size)
            pos += size
        return offsets, pos

    def _build(self):
        s, n, d, d0 = self.settings, self.n, self.d, self.d0
        offsets, size = self._layout()
        self._offsets, self._size = offsets, size
        x = ca.SX.sym("x", size) if self._expandable() else ca.MX.sym("x", size)
        z = (ca.SX if self._expandable() else ca.MX).sym("z", 2)
        part = lambda key: x[offsets[key][0] : offsets[key][1]]  # noqa: E731
        theta, lam, yh, uh, rh = part("theta"), part("lam"), part("yh"), part("uh"), part("rh")
        r_next, y_next = z[0], z[1]
        gamma_fn = self._gamma_fn
        gamma, J = gamma_fn(theta)
        phi = ca.vertcat(-yh[:n], uh[d : d + n])
        y_prior = ca.dot(gamma, phi)
        eps_prior = y_next - y_prior
        outs = {}
        if s.algorithm == "rls2":
            F = ca.reshape(part("F"), 2 * n, 2 * n)
            Fphi = ca.mtimes(F, phi)
            denom_unit = 1 + ca.dot(phi, Fphi)
            if s.schedule == "constant_trace":
                trace_target = s.f0 * 2 * n
                # tr F(k+1) = (1/λ1)(tr F − ‖Fφ‖²/(1 + φᵀFφ)) = tr F(0) for λ2 = λ1 (α = 1)
                lam1 = (ca.trace(F) - ca.sumsqr(Fphi) / denom_unit) / trace_target
                lam2 = lam1
            else:
                lam1 = {"decreasing": ca.DM(1.0), "constant": ca.DM(s.lambda1)}.get(s.schedule, lam[0])
                lam2 = ca.DM(1.0)
            F_new = (F - ca.mtimes(Fphi, Fphi.T) / (lam1 / lam2 + ca.dot(phi, Fphi))) / lam1
            # guard F(k)⁻¹ > α_F F(0)⁻¹: where λmax would pass f0/α_F, stop forgetting (λ1 = 1)
            F_plain = F - ca.mtimes(Fphi, Fphi.T) / (1 + ca.dot(phi, Fphi))
            too_big = ca.trace(F_new) > s.f0 / s.guard
            F_new = ca.if_else(too_big, F_plain, F_new)
            step_gamma = ca.mtimes(F_new, phi) * eps_prior
            theta_new = theta + pinv_step(J, step_gamma, s.rcond)
            outs["F"] = ca.vec(F_new)
            lam_next = s.lambda0 * lam[0] + 1 - s.lambda0 if s.schedule == "variable" else lam[0]
        else:
            g = ca.mtimes(J.T, phi)
            if s.algorithm == "gm2":
                dy = ca.reshape(part("dy"), self.ny, d0)
                du = ca.reshape(part("du"), self.nu, d0)
                dphi = ca.vertcat(-dy[:n, :], du[d : d + n, :])  # ∂φ/∂θ̂, 2n × d0
                g = g + ca.mtimes(dphi.T, gamma)
            gain = s.alpha if s.algorithm == "igm1" else s.alpha / (1 + s.alpha * ca.sumsqr(g))
            theta_new = theta + gain * g * eps_prior
            lam_next = lam[0]
        gamma_new = gamma_fn(theta_new)[0]
        y_post = ca.dot(gamma_new, phi)
        eps_post = y_next - y_post
        # predictor's controller: S û = T r − R ŷ
        yh_new = ca.vertcat(y_post, yh[:-1])
        rh_new = ca.vertcat(r_next, rh[:-1]) if self.nr > 1 else ca.vertcat(r_next)
        T = self.T
        u_new = (sum(T[i] * (r_next if i == 0 else rh[i - 1]) for i in range(T.size))
                 - sum(self.R[i] * yh_new[i] for i in range(self.R.size))
                 - sum(self.S[i] * uh[i - 1] for i in range(1, self.S.size))) / self.S[0]
        uh_new = ca.vertcat(u_new, uh[:-1])
        pieces = [theta_new]
        if s.algorithm == "rls2":
            pieces.append(outs["F"])
        pieces += [lam_next, yh_new, uh_new, rh_new]
        if s.algorithm == "gm2":
            # forward AD of the predictor's own recursion at fixed θ: ŷ(k+1) = Γ(θ)ᵀφ(k), û from the controller
            dy = ca.reshape(part("dy"), self.ny, d0)
            du = ca.reshape(part("du"), self.nu, d0)
            dphi = ca.vertcat(-dy[:n, :], du[d : d + n, :])
            dy_post = ca.jacobian(ca.dot(gamma, phi), theta) + ca.mtimes(gamma.T, dphi)  # 1 × d0
            dyh = ca.vertcat(dy_post, dy[:-1, :])
            du_new = -(sum(self.R[i] * dyh[i, :] for i in range(self.R.size))
                       + sum(self.S[i] * du[i - 1, :] for i in range(1, self.S.size))) / self.S[0]
            duh = ca.vertcat(du_new, du[:-1, :])
            pieces += [ca.vec(dyh), ca.vec(duh)]
        x_next = ca.vertcat(*pieces)
        step = ca.Function("cloe_step", [x, z], [x_next, ca.vertcat(eps_prior, eps_post, theta_new)], ["x", "z"],
                           ["x_next", "out"])
        if self._expandable():
            step = compiled(step, optimize="-O3")
        self.step = step

    def _expandable(self) -> bool:
        return self.model.time == "discrete" or self.model.discretization == "euler"

    @property
    def _gamma_fn(self):
        f = self.model.gamma_function(jacobian=True)
        return f.expand() if self._expandable() else f

    # -- running ----------------------------------------------------------------------------------------------------
    @cached_property
    def _gamma_only(self) -> ca.Function:
        f = self.model.gamma_function()
        return f.expand() if self._expandable() else f

    def _in_Ds(self, theta) -> bool:
        gamma = np.array(self._gamma_only(theta)).ravel()
        if not np.all(np.isfinite(gamma)):
            return False
        A_hat = np.concatenate([[1.0], gamma[: self.n]])
        B_hat = np.concatenate([np.zeros(1 + self.d), gamma[self.n :]])
        P = np.convolve(A_hat, self.S)
        PB = np.convolve(B_hat, self.R)
        size = max(P.size, PB.size)
        return is_stable(np.pad(P, (0, size - P.size)) + np.pad(PB, (0, size - PB.size)))

    def initial_state(self, theta0=None) -> np.ndarray:
        s = self.settings
        x = np.zeros(self._size)
        lo, hi = self._offsets["theta"]
        x[lo:hi] = self.model.parameters.theta() if theta0 is None else np.asarray(theta0, dtype=float)
        if s.algorithm == "rls2":
            lo, hi = self._offsets["F"]
            x[lo:hi] = (s.f0 * np.eye(2 * self.n)).ravel(order="F")
        x[self._offsets["lam"][0]] = s.lambda1
        return x

    def run(self, r, y, *, theta0=None, passes: int = 1, history: bool = True, theta_true=None,
            chunk: int = 8192, progress=None) -> PAAResult:
        r = np.asarray(r, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        if r.shape != y.shape:
            raise InputError(f"r has {r.size} samples, y has {y.size}")
        if r.size < 10 * self.d0:
            raise InputError(f"{r.size} samples; at least 10·d0 = {10 * self.d0} are needed")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(y))):
            raise InputError("r and y must be finite")
        x = self.initial_state(theta0)
        lo, hi = self._offsets["theta"]
        start_norm = 1 + np.linalg.norm(x[lo:hi])
        Z = np.vstack([r, y])
        N = r.size
        eps_hist, theta_hist = [], []
        runners: dict[int, ca.Function] = {}
        total = passes * N
        done = 0
        outside = 0  # consecutive chunk ends with the estimated closed loop outside D_s
        for p in range(passes):
            x[self._offsets["yh"][0] : self._offsets["rh"][1]] = 0.0  # each pass restarts the predictor loop
            for begin in range(0, N, chunk):
                end = min(begin + chunk, N)
                m = end - begin
                if m not in runners:
                    # fold: the state is carried through the chunk and only the last one is returned; the per-sample
                    # outputs (ε°, ε, θ̂) are stacked
                    runners[m] = self.step.fold(m)
                x_last, O = runners[m](x, Z[:, begin:end])
                x_last = np.array(x_last).ravel()
                theta_last = x_last[lo:hi]
                with np.errstate(over="ignore", invalid="ignore"):
                    diverged = not np.all(np.isfinite(theta_last)) or np.linalg.norm(theta_last) > 1e6 * start_norm
                if history or diverged:
                    O = np.array(O)
                    thetas = O[2:, :]
                    with np.errstate(over="ignore", invalid="ignore"):
                        bad = ~np.all(np.isfinite(thetas), axis=0) | (np.linalg.norm(thetas, axis=0) > 1e6 * start_norm)
                    if bad.any():
                        k = begin + int(np.argmax(bad)) + p * N
                        raise ComputationError(f"{self.settings.algorithm}: θ̂ diverged at sample {k} (non-finite or "
                                               "exploding); try a smaller gain (--alpha, --f0) or more forgetting control")
                    eps_hist.append(O[0])
                    theta_hist.append(thetas.T)
                last_chunk = O
                x = x_last.copy()
                if not self._in_Ds(theta_last):
                    outside += 1
                    if outside >= OUTSIDE_DS_CHUNKS:
                        raise ComputationError(
                            f"{self.settings.algorithm}: the estimated closed loop has stayed outside D_s (unstable) "
                            f"for {outside} checks up to sample {p * N + end}; try a smaller gain")
                else:
                    outside = 0
                done += m
                if progress is not None:
                    progress(done, total)
            if not self._in_Ds(x[lo:hi]):
                raise ComputationError(f"{self.settings.algorithm}: the estimated closed loop left D_s (unstable) by "
                                       f"the end of pass {p + 1} (sample {done}); try a smaller gain")
        theta = x[lo:hi]
        eps = np.concatenate(eps_hist) if history else None
        thist = np.vstack(theta_hist) if history else None
        distance = None
        if theta_true is not None and thist is not None:
            distance = np.linalg.norm(thist - np.asarray(theta_true, float)[None, :], axis=1)
        # final ε° rms: over the last 10 % of the record with histories, over the last chunk without
        last = np.concatenate(eps_hist)[-max(N // 10, 1):] if history else np.array(last_chunk[0, :]).ravel()
        return PAAResult(algorithm=self.settings.algorithm, theta=theta, gamma=self.model.gamma(theta), samples=N,
                         passes=passes, eps_prior=eps, theta_history=thist, distance=distance,
                         final_eps_rms=float(np.sqrt(np.mean(last**2))))


def run_numpy(identifier: ClosedLoopIdentifier, r, y, *, theta0=None) -> tuple[np.ndarray, np.ndarray]:
    """Plain per-sample numpy loop of RLS-2, IGM-1 and IGM-2 (Γ and Γ'θ from the model's CasADi Function, called
    per sample): the reference for tests and the benchmark baseline. Returns the θ̂ history and ε°."""
    ident = identifier
    s = ident.settings
    if s.algorithm == "gm2":
        raise InputError("run_numpy covers rls2, igm1 and igm2")
    f = ident.model.gamma_function(jacobian=True)
    n, d, d0 = ident.n, ident.d, ident.d0
    theta = ident.model.parameters.theta() if theta0 is None else np.asarray(theta0, dtype=float).copy()
    F = s.f0 * np.eye(2 * n)
    lam = s.lambda1
    yh, uh, rh = np.zeros(ident.ny), np.zeros(ident.nu), np.zeros(ident.nr)
    thetas, eps = np.empty((len(r), d0)), np.empty(len(r))
    for k in range(len(r)):
        g, J = (np.array(v) for v in f(theta))
        g = g.ravel()
        phi = np.concatenate([-yh[:n], uh[d : d + n]])
        e0 = y[k] - g @ phi
        if s.algorithm == "rls2":
            Fphi = F @ phi
            if s.schedule == "constant_trace":
                lam1 = (np.trace(F) - Fphi @ Fphi / (1 + phi @ Fphi)) / (s.f0 * 2 * n)
                lam2 = lam1
            else:
                lam1 = {"decreasing": 1.0, "constant": s.lambda1}.get(s.schedule, lam)
                lam2 = 1.0
            F_new = (F - np.outer(Fphi, Fphi) / (lam1 / lam2 + phi @ Fphi)) / lam1
            if np.trace(F_new) > s.f0 / s.guard:
                F_new = F - np.outer(Fphi, Fphi) / (1 + phi @ Fphi)
            F = F_new
            col = np.sqrt(np.sum(J * J, axis=0)) + 1e-300
            Js = J / col
            theta = theta + np.linalg.solve(Js.T @ Js + s.rcond * np.eye(d0), Js.T @ (F @ phi * e0)) / col
            if s.schedule == "variable":
                lam = s.lambda0 * lam + 1 - s.lambda0
        else:
            grad = J.T @ phi
            gain = s.alpha if s.algorithm == "igm1" else s.alpha / (1 + s.alpha * grad @ grad)
            theta = theta + gain * grad * e0
        g_new = np.array(f(theta)[0]).ravel()
        y_post = g_new @ phi
        yh = np.concatenate([[y_post], yh[:-1]])
        T = ident.T
        u = (sum(T[i] * (r[k] if i == 0 else rh[i - 1]) for i in range(T.size))
             - sum(ident.R[i] * yh[i] for i in range(ident.R.size))
             - sum(ident.S[i] * uh[i - 1] for i in range(1, ident.S.size))) / ident.S[0]
        rh = np.concatenate([[r[k]], rh[:-1]]) if ident.nr > 1 else np.array([r[k]])
        uh = np.concatenate([[u], uh[:-1]])
        thetas[k], eps[k] = theta, e0
    return thetas, eps

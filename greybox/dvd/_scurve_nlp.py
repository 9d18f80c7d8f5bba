"""The NLP of one S-curve fit: IPOPT (through :class:`greybox.ipopt.IpoptSolver`) with the objective, its gradient
and the Gauss–Newton Hessian as CasADi callbacks on the shared residual of :mod:`._scurve_residuals`, or the exact
Hessian as a CasADi graph; and the solution of a fitted free set.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from greybox.ipopt import IpoptOutcome, IpoptSolver, OracleCallback
from greybox.parameters import ParameterSet

from ._scurve_residuals import _KnotResiduals, _Residuals
from .optics import SCurveModel

MARQUARDT = 1e-4  # the Gauss–Newton Hessian's diagonal damping, relative


class _ObjF(ca.Callback):
    """½w‖r‖² alone (IPOPT's line search asks for it at trial points): the residual object's ``cost``, from the
    values only (no Jacobian)."""

    def __init__(self, residuals, n_free: int, n_all: int):
        ca.Callback.__init__(self)
        self.n_free, self.n_all = n_free, n_all
        self.residuals = residuals
        self.construct("nlp_f", {"enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.n_free, self.n_all)[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, args):
        return [self.residuals.cost(np.array(args[0]).ravel(), np.array(args[1]).ravel())]

    # nlpsol builds the objective's gradient graph at construction (for the multipliers of p, which are off:
    # calc_lam_p = False); the gradient in x is the shared w Jᵀr, the one in p is NaN so that nothing can use it
    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jacobian = _ObjJac(name, self.residuals, self.n_free, self.n_all, opts)
        return self._jacobian


class _ObjJac(ca.Callback):
    def __init__(self, name, residuals: _Residuals, n_free: int, n_all: int, opts):
        ca.Callback.__init__(self)
        self.residuals, self.n_free, self.n_all = residuals, n_free, n_all
        self.construct(name, {"enable_fd": False})

    def get_n_in(self):
        return 3

    def get_n_out(self):
        return 2

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.n_free, self.n_all, 1)[i], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, (self.n_free, self.n_all)[i])

    def eval(self, args):
        _, g = self.residuals.value_gradient(np.array(args[0]).ravel(), np.array(args[1]).ravel())
        return [g[None, :], np.full((1, self.n_all), np.nan)]


class _GradF(OracleCallback):
    def __init__(self, residuals: _Residuals, n_free: int, n_all: int):
        self.residuals, self.n_free, self.n_all = residuals, n_free, n_all
        super().__init__("grad_f", (n_free, n_all))

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(self.n_free, 1)

    def eval(self, args):
        f, g = self.residuals.value_gradient(np.array(args[0]).ravel(), np.array(args[1]).ravel())
        return [f, g]


class _HessGN(OracleCallback):
    """Gauss–Newton Hessian of the Lagrangian, lam_f · w (JᵀJ + μ diag(JᵀJ)), upper triangle."""

    def __init__(self, residuals: _Residuals, n_free: int, n_all: int):
        self.residuals, self.n_free, self.n_all = residuals, n_free, n_all
        super().__init__("hess_lag", (n_free, n_all, 1, 0), "nlp_hess_l")

    def get_sparsity_out(self, i):
        return ca.Sparsity.upper(self.n_free)

    def eval(self, args):
        H = self.residuals.gauss_newton(np.array(args[0]).ravel(), np.array(args[1]).ravel())
        H = (H + MARQUARDT * np.diag(np.diag(H))) * float(args[2])
        return [ca.triu(ca.DM(H))]


class _Problem:
    """The NLP for one data set and free set, built once and solved from several starts.

    e_F, Σ and their gradients ∂/∂p at one point are natively compiled (:mod:`greybox.compiled`, with the VM as the
    fallback) and mapped over the data. IPOPT gets the objective ½w‖r‖² of the stacked weighted residual, its gradient
    w Jᵀr and the Hessian of the Lagrangian directly — Gauss–Newton w JᵀJ (with Marquardt's diagonal damping; J is
    computed once per iterate and shared), or the exact w (JᵀJ + Σ r_i ∇²r_i) — so no AD runs through the map at
    solve time. With ``knots`` (Gauss–Newton only) the model is evaluated on that many Hermite knots instead of at
    every point (:class:`_KnotResiduals`).
    """

    def __init__(self, model: SCurveModel, dz: np.ndarray, e: np.ndarray, s: np.ndarray | None, weights,
                 scale: np.ndarray, hessian: str, max_iter: int = 100, knots: int | None = None):
        if knots is not None and hessian != "gauss-newton":
            raise ValueError("Hermite knots serve the Gauss–Newton Hessian only")
        params = model.parameters
        free = [int(i) for i in params.free_index]
        n_free, n_all, N = len(free), len(params), dz.size
        self.hessian = hessian
        X, P = ca.MX.sym("x", n_free), ca.MX.sym("p", n_all)
        entries = [P[i] for i in range(n_all)]
        for k, i in enumerate(free):
            entries[i] = X[k] * float(scale[k])
        DZ = ca.DM(dz).T
        self.knots = knots
        self.residuals = (_Residuals(model, dz, e, s, weights, scale) if knots is None else
                          _KnotResiduals(model, dz, e, s, weights, scale, knots))
        weight, (w_e, w_s) = self.residuals.weight, (float(weights[0]), float(weights[1]))
        self._objective = _ObjF(self.residuals, n_free, n_all)
        f = self._objective(X, P)
        self._callbacks = [_GradF(self.residuals, n_free, n_all)]
        if hessian == "gauss-newton":
            self._callbacks.append(_HessGN(self.residuals, n_free, n_all))
        else:
            full = ca.repmat(ca.vertcat(*entries), 1, N)
            gradients = model.fast_gradients.map(N, "serial")(DZ, full)
            J = ca.mtimes(w_e * gradients[2][free, :].T, ca.diag(ca.DM(scale)))
            if s is not None:
                J = ca.vertcat(J, ca.mtimes(w_s * gradients[3][free, :].T, ca.diag(ca.DM(scale))))
            xs, ps, d, y = ca.SX.sym("x", n_free), ca.SX.sym("p", n_all), ca.SX.sym("dz"), ca.SX.sym("y", 2)
            sx_entries = [ps[i] for i in range(n_all)]
            for k, i in enumerate(free):
                sx_entries[i] = xs[k] * float(scale[k])
            e_sx, s_sx = model.signals(d, ca.vertcat(*sx_entries))
            r_e = w_e * (e_sx - y[0])
            point = r_e * ca.hessian(r_e, xs)[0]
            if s is not None:
                r_s = w_s * (s_sx - y[1])
                point += r_s * ca.hessian(r_s, xs)[0]
            point_h = ca.Function("h", [xs, ps, d, y], [point]).map(N, "serial")
            Y = ca.DM(np.vstack([e, e if s is None else s]))
            lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
            H = ca.mtimes(J.T, J) + _sum_blocks(point_h(ca.repmat(X, 1, N), ca.repmat(P, 1, N), DZ, Y), n_free, N)
            self._callbacks.append(ca.Function("nlp_hess_l", [X, P, lam_f, lam_g], [ca.triu(lam_f * weight * H)],
                                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]))
        opts = {
            "calc_lam_p": False,  # not needed; saves the parameter-gradient evaluations
            # the bounds are physical and far from the optimum: start the barrier small and close to x0
            "ipopt.tol": 1e-8,
            # stop at an acceptable point when the cost has stopped moving: along a nearly flat valley of
            # collinear parameters (beam quality against detector size) the iterates otherwise wander for long
            "ipopt.acceptable_tol": 1e-5,
            "ipopt.acceptable_iter": 5,
            "ipopt.acceptable_obj_change_tol": 1e-9,
            "ipopt.mu_init": 1e-5,
            "ipopt.bound_push": 1e-8,
            "ipopt.bound_frac": 1e-8,
            "ipopt.max_iter": max_iter,
            "grad_f": self._callbacks[0],
            "hess_lag": self._callbacks[1],
        }
        self.solver = IpoptSolver("scurve_fit", {"x": X, "p": P, "f": f}, opts)

    def residual(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r (N, or 2N with Σ) and J = ∂r/∂x (× d0) at x."""
        r, J = self.residuals.at(np.asarray(x, dtype=float).ravel(), np.asarray(p, dtype=float).ravel())
        return r.copy(), J.copy()

    def solve(self, x0, lbx, ubx, full) -> tuple[np.ndarray, float, IpoptOutcome]:
        """x, the cost and IPOPT's outcome from x0 (Ctrl-C stops IPOPT and raises KeyboardInterrupt here)."""
        sol, run = self.solver.solve(x0=x0, lbx=lbx, ubx=ubx, p=full)
        return np.array(sol["x"]).ravel(), float(sol["f"]), run


def _sum_blocks(blocks: ca.MX, n: int, N: int) -> ca.MX:
    """Σ_i of N horizontally stacked n×n blocks."""
    return ca.mtimes(blocks, ca.repmat(ca.DM.eye(n), N, 1))


@dataclass
class _Solution:
    params: ParameterSet  # the fitted values, the free set of this fit
    x: np.ndarray  # scaled free variables
    scale: np.ndarray
    run: IpoptOutcome  # of the last solve
    iterations: int  # over every solve of the fit
    problem: _Problem
    hessian: str
    ssr: float = 0.0  # ‖r‖² of the stacked weighted residual
    records: list = field(default_factory=list)
    tabulation: dict | None = None  # {knots, max_relative_error} of a fit on Hermite knots

    @property
    def converged(self) -> bool:
        return self.run.success


def _finish(sol: _Solution, full: np.ndarray) -> _Solution:
    r, _ = sol.problem.residual(sol.x, full)
    sol.ssr = float(r @ r)
    lb, ub = sol.params.bounds()
    sol.params = sol.params.with_theta(np.clip(sol.x * sol.scale, lb, ub))
    return sol

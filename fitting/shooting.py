"""Output-error NLPs over any one-step model (x, w, θ) ↦ (x_next, y): single and multiple shooting with IPOPT.

The fit minimises ½ Σ_i (w_i/N) Σ_k (y_i(k) − ŷ_i(k, θ))², ŷ from a CasADi step Function over the record:

- **single shooting**: ŷ is the step run over the whole record from x0 (``mapaccum``); the decision variables are θ
  (and the free entries of x0);
- **multiple shooting**: the record is split into K segments of L = ⌈N/K⌉ samples; each segment's initial state
  s_i is a decision variable, the segments are simulated independently (``mapaccum`` over L, ``map`` over K) and the
  continuity x_end(segment i) = s_{i+1} is K − 1 blocks of equality constraints. IPOPT solves the sparse problem (its
  Jacobians are block-structured); s_i start from a simulation at θ(0). At a solution the constraints hold, so the
  trajectory and the optimum are single shooting's; the segments make the path there better conditioned (an unstable or
  lightly damped model cannot amplify an error over more than L samples) — Bock's method.

Both use the Gauss–Newton Hessian JᵀJ (J = ∂E/∂z of the weighted residuals E; constraint curvature left out, the
generalised Gauss–Newton method), exact first derivatives by AD, θ scaled by |θ(0)| and the states by their range
over the simulation at θ(0). Standard errors come from the single-shooting Jacobian at the solution (the total
derivative dŷ/dθ), whichever method found it: σ̂² (JᵀJ)⁻¹, σ̂² = Σ e² / (N p − n).

The step is any Function (x, w, θ) ↦ (x_next, y) of column vectors: a nonlinear grey-box model's loop
(:mod:`.nonlinear_fit`) or, for the linear fit, :class:`~greybox.fitting.oe_simulator.LoopSimulator`'s step with the
sampled matrices A(θ), B(θ), C(θ), D(θ) substituted (the step of a ``ParametricStateSpace`` written as a function of θ).
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.compiled import ChunkRunners, compiled
from greybox.errors import ComputationError, InputError
from greybox.ipopt import IpoptSolver, OracleCallback
from greybox.limits import MAX_OE_SAMPLES, MAX_SOLVER_ITERATIONS, check_cap
from greybox.validate import whole

SIMULATION_CHUNK = 8192  # samples per compiled call

__all__ = ["SHOOTING", "ShootingFit", "ShootingSolution", "parameter_statistics", "value_step", "sensitivity_step"]

SHOOTING = ("single", "multiple")


@dataclass
class ShootingSolution:
    """One solve of a :class:`ShootingFit`.

    Attributes
    ----------
    theta : numpy.ndarray
        θ̂.
    x0 : numpy.ndarray
        The initial state (its free entries estimated).
    cost : float
        ½ Σ (w_i/N) e² at θ̂.
    status : str
        IPOPT's return status.
    success : bool
        IPOPT converged.
    iterations : int
        IPOPT's iterations.
    seconds : float
        Wall time of the solve.
    defect : float
        The largest continuity violation |x_end(i) − s_{i+1}| relative to the state's scale (0 in single shooting).
    """

    theta: np.ndarray
    x0: np.ndarray
    cost: float
    status: str
    success: bool
    iterations: int
    seconds: float
    defect: float = 0.0


def parameter_statistics(E: np.ndarray, J: np.ndarray, n_theta: int, *, cond_limit: float = 1e14):
    """Standard errors and correlation of θ̂ from the residuals and their Jacobian in the parameters' own units.

    Parameters
    ----------
    E : numpy.ndarray
        The weighted residuals at θ̂.
    J : numpy.ndarray
        ∂E/∂(θ, x0) (columns: the n_theta parameters first).
    n_theta : int
        How many leading columns are θ.
    cond_limit : float
        JᵀJ more ill-conditioned than this is singular.

    Returns
    -------
    std : numpy.ndarray
        √diag(σ̂²(JᵀJ)⁻¹)[:n_theta] (NaN when JᵀJ is singular).
    correlation : numpy.ndarray
        The correlation matrix of θ̂ (NaN when singular).
    determined : bool
        Whether JᵀJ is regular.
    """
    E, J = np.asarray(E, float).ravel(), np.asarray(J, float)
    sigma2 = float(E @ E) / max(E.size - J.shape[1], 1)
    H = J.T @ J
    cov = None
    try:
        cond = np.linalg.cond(H)
        if np.isfinite(cond) and cond < cond_limit:
            cov = np.linalg.inv(H) * sigma2
    except np.linalg.LinAlgError:
        cov = None
    if cov is None:
        return np.full(n_theta, np.nan), np.full((n_theta, n_theta), np.nan), False
    std = np.sqrt(np.clip(np.diag(cov)[:n_theta], 0, None))
    corr = cov[:n_theta, :n_theta] / np.outer(std, std) if np.all(std > 0) else np.full((n_theta, n_theta), np.nan)
    return std, corr, True


def _named(name: str, inputs: list, outputs: list) -> ca.Function:
    """A Function whose name carries a hash of its graph: compiled libraries of different steps never share a
    symbol name (the loader would resolve a later one's symbols to the first one loaded)."""
    draft = ca.Function(name, inputs, outputs)
    digest = hashlib.sha256(draft.serialize().encode()).hexdigest()[:12]
    return ca.Function(f"{name}_{digest}", inputs, outputs)


def _symbols(step: ca.Function):
    kind = ca.SX if step.is_a("SXFunction") else ca.MX
    return kind, (kind.sym("x", step.size1_in(0)), kind.sym("w", step.size1_in(1)), kind.sym("theta", step.size1_in(2)))


def value_step(step: ca.Function) -> ca.Function:
    """(a, w) ↦ (a_next, [y; x_next]) with a = [x; θ]: the step as a recursion of two column vectors (θ carried)."""
    _, (x, w, theta) = _symbols(step)
    x_next, y = step(x, w, theta)
    return _named("shoot_value", [ca.vertcat(x, theta), w], [ca.vertcat(x_next, theta), ca.vertcat(y, x_next)])


def sensitivity_step(step: ca.Function, seeds: int) -> ca.Function:
    """(a, w) ↦ (a_next, [y; vec(∂y/∂(θ, s))]) with a = [x; vec(S); θ] and S = ∂x/∂(θ, s), nx × (nθ + seeds):
    forward sensitivities with respect to θ and ``seeds`` initial-state directions, one sample."""
    kind, (x, w, theta) = _symbols(step)
    nx, nt, ny = x.numel(), theta.numel(), step.size1_out(1)
    S = kind.sym("S", nx, nt + seeds)
    x_next, y = step(x, w, theta)
    zeros = kind(nx, seeds)
    S_next = ca.mtimes(ca.jacobian(x_next, x), S) + ca.horzcat(ca.jacobian(x_next, theta), zeros)
    dy = ca.mtimes(ca.jacobian(y, x), S) + ca.horzcat(ca.jacobian(y, theta), kind(ny, seeds))
    return _named("shoot_sensitivity", [ca.vertcat(x, ca.vec(S), theta), w],
                  [ca.vertcat(x_next, ca.vec(S_next), theta), ca.vertcat(y, ca.vec(dy))])


class _Recursion:
    """A recursion (a, w) ↦ (a_next, o) run natively: over a record in compiled chunks, or over K equal segments at
    once (the compiled segment loop ``map``-ped over the segments)."""

    def __init__(self, fn: ca.Function, chunk: int):
        self.fn = fn
        sx = fn if fn.is_a("SXFunction") else None
        self.runners = ChunkRunners(compiled(fn, optimize="-O3"), sx, chunk)
        self.chunk = chunk
        self._mapped: dict[int, ca.Function] = {}

    def record(self, a: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = W.shape[1]
        out = np.empty((self.fn.size1_out(1), N))
        for begin in range(0, N, self.chunk):
            end = min(begin + self.chunk, N)
            a, out[:, begin:end] = self.runners.run(end - begin, a, W[:, begin:end])
        return a, out

    def segments(self, A: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        K = A.shape[1]
        if K not in self._mapped:
            self._mapped[K] = self.runners(self.chunk).map(K)
        A_end, O = self._mapped[K](A, W)
        return np.array(A_end, float), np.array(O, float)


class _Residuals(ca.Callback):
    """z ↦ (E, g): the weighted residuals and the continuity defects, evaluated natively; its Jacobian is
    :class:`_ResidualJacobian` (forward sensitivities, exact)."""

    def __init__(self, fit: ShootingFit):
        ca.Callback.__init__(self)
        self.fit = fit
        self.construct(f"{fit.shooting}_residuals", {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 2

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.fit.nz, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.fit.nE if i == 0 else self.fit.ng, 1)

    def eval(self, arg):
        E, g = self.fit._values(np.array(arg[0], float).ravel())
        return [ca.DM(E), ca.DM(g)]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jacobian = _ResidualJacobian(self.fit, name, opts)
        return self._jacobian


class _ResidualJacobian(ca.Callback):
    def __init__(self, fit: ShootingFit, name: str, opts: dict):
        ca.Callback.__init__(self)
        self.fit = fit
        self.construct(name, opts)

    def get_n_in(self):
        return 3

    def get_n_out(self):
        return 2

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense((self.fit.nz, self.fit.nE, self.fit.ng)[i], 1)

    def get_sparsity_out(self, i):
        return self.fit._pattern[i][0]

    def eval(self, arg):
        JE, Jg = self.fit._jacobians(np.array(arg[0], float).ravel())
        return [ca.DM(self.fit._pattern[0][0], JE), ca.DM(self.fit._pattern[1][0], Jg)]


class _GaussNewton(OracleCallback):
    """(z, p, λ_f, λ_g) ↦ triu(λ_f JᵀJ), the Gauss–Newton Hessian of the Lagrangian, by sparse products of the
    Jacobian's nonzeros (CasADi's own sparse MX product is two orders of magnitude slower on these shapes)."""

    def __init__(self, fit: ShootingFit):
        import scipy.sparse as sp

        self.fit = fit
        pattern = fit._pattern[0][0]
        self._csc = lambda data: sp.csc_matrix((data, pattern.row(), pattern.colind()), shape=pattern.shape)
        ones = self._csc(np.ones(pattern.nnz()))
        H = sp.triu(ones.T @ ones).tocoo()
        order = np.lexsort((H.row, H.col))
        self._rows, self._cols = H.row[order], H.col[order]
        self._sparsity = ca.Sparsity.triplet(fit.nz, fit.nz, self._rows.tolist(), self._cols.tolist())
        super().__init__("hess_lag", (fit.nz, 0, 1, fit.ng), "nlp_hess_l")

    def get_sparsity_out(self, i):
        return self._sparsity

    def eval(self, arg):
        J = self._csc(self.fit._jacobians(np.array(arg[0], float).ravel())[0])
        H = (J.T @ J).tocsr()
        values = np.asarray(H[self._rows, self._cols]).ravel() * float(arg[2])
        return [ca.DM(self._sparsity, values)]


class _Derivative(OracleCallback):
    """(z, p) ↦ (f, ∇f) or (g, ∂g/∂z) from the native sensitivity runs (IPOPT's grad_f and jac_g)."""

    def __init__(self, fit: ShootingFit, which: str):
        self.fit, self.which = fit, which
        super().__init__(which, (fit.nz, 0))

    def get_sparsity_out(self, i):
        if self.which == "grad_f":
            return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(self.fit.nz, 1)
        return ca.Sparsity.dense(self.fit.ng, 1) if i == 0 else self.fit._pattern[1][0]

    def eval(self, arg):
        fit = self.fit
        z = np.array(arg[0], float).ravel()
        E, g = fit._values(z)
        JE, Jg = fit._jacobians(z)
        if self.which == "grad_f":
            return [ca.DM(0.5 * float(E @ E)), ca.DM(fit._hessian._csc(JE).T @ E)]
        return [ca.DM(g), ca.DM(fit._pattern[1][0], Jg)]


class ShootingFit:
    """The output-error NLP of one step Function and record, single or multiple shooting, built once.

    The residuals, the continuity defects and their Jacobians are evaluated natively (the step and its forward
    sensitivities compiled to C by :mod:`greybox.compiled`, run chunk by chunk over the record, or segment by
    segment, ``map``-ped, in multiple shooting) and given to IPOPT through a CasADi Callback with its exact,
    sparse Jacobian; the Hessian is Gauss–Newton, JᵀJ, with J's block structure (θ columns dense, each segment's
    state columns only on its own rows).

    Parameters
    ----------
    step : casadi.Function
        (x, w, θ) ↦ (x_next, y), column vectors (nx, nw, nθ) ↦ (nx, ny).
    w, y : array_like
        The excitation (nw × N) and the measured outputs (ny × N).
    x0 : array_like
        The initial state (nx); its ``free_x0`` entries are estimated, starting from these values.
    lower, upper : array_like
        θ's bounds (±inf allowed).
    scale : array_like, optional
        θ's scale (|θ(0)| where non-zero, else 1, by default).
    weights : array_like, optional
        w_i per output (1 by default).
    free_x0 : sequence of int
        The entries of x0 to estimate.
    shooting : {"single", "multiple"}
    segments : int, optional
        K for multiple shooting (default: one segment per 500 samples, at least 2).
    max_iter : int
        IPOPT's iteration limit.
    tol : float
        IPOPT's tolerance.
    name : str
        For messages.

    Raises
    ------
    InputError
        On shapes that do not fit, a non-finite record, an unknown method or a bad segment count.
    """

    def __init__(self, step: ca.Function, w: ArrayLike, y: ArrayLike, *, x0: ArrayLike, lower: ArrayLike,
                 upper: ArrayLike, scale: ArrayLike | None = None, weights: ArrayLike | None = None,
                 free_x0=(), shooting: str = "single", segments: int | None = None, max_iter: int = 200,
                 tol: float = 1e-10, name: str = "shooting"):
        if shooting not in SHOOTING:
            raise InputError(f"shooting must be one of {', '.join(SHOOTING)}, got {shooting!r}")
        self.nx, self.nw, self.nt = (step.size1_in(i) for i in range(3))
        self.ny = step.size1_out(1)
        w, y = np.atleast_2d(np.asarray(w, float)), np.atleast_2d(np.asarray(y, float))
        if w.shape[0] != self.nw or y.shape[0] != self.ny or w.shape[1] != y.shape[1]:
            raise InputError(f"{name}: the record is {w.shape[0]} excitation × {w.shape[1]} and {y.shape[0]} outputs × "
                             f"{y.shape[1]} samples; the model takes {self.nw} and gives {self.ny} per sample")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(y))):
            raise InputError(f"{name}: the record must be finite")
        self.N = N = y.shape[1]
        check_cap(N * self.ny, MAX_OE_SAMPLES, "samples × outputs of an output-error fit",
                  cost="its Jacobian holds that many rows per parameter")
        self.max_iter = whole(max_iter, "max_iter", minimum=1)
        check_cap(self.max_iter, MAX_SOLVER_ITERATIONS, "max_iter")
        self.step, self.w, self.y, self.name = step, w, y, name
        self.x0 = np.asarray(x0, float).ravel().copy()
        if self.x0.size != self.nx or not np.all(np.isfinite(self.x0)):
            raise InputError(f"{name}: x0 must be {self.nx} finite numbers")
        self.free_x0 = np.asarray(free_x0, int).ravel()
        self.nf = self.free_x0.size
        self.lower, self.upper = np.asarray(lower, float).ravel(), np.asarray(upper, float).ravel()
        self.scale = None if scale is None else np.asarray(scale, float).ravel()
        weights = np.ones(self.ny) if weights is None else np.asarray(weights, float).ravel()
        self.sw = np.sqrt(weights / N)
        self.shooting = shooting
        if shooting == "multiple":
            K = max(2, N // 500) if segments is None else whole(segments, "segments", minimum=2)
            if K > N // 2:
                raise InputError(f"{name}: {K} segments of a {N}-sample record leave fewer than 2 samples each")
            self.K, self.L = K, -(-N // K)
        else:
            if segments is not None:
                raise InputError(f"{name}: segments are for multiple shooting (--shooting multiple)")
            self.K, self.L = 1, N
        self.tol = float(tol)
        self.on_iteration: Callable[[], None] | None = None
        self._solver = None
        self._value = _Recursion(value_step(step), min(N, SIMULATION_CHUNK))
        self._cache: dict[str, tuple] = {}

    # -- numeric single-shooting simulation -------------------------------------------------------------------------
    def simulate(self, theta: ArrayLike, x0: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """ŷ (ny × N) and the states x(0) … x(N) (nx × (N + 1)) at θ, from x0 (the problem's by default)."""
        start = self.x0 if x0 is None else np.asarray(x0, float).ravel()
        with np.errstate(all="ignore"):
            _, O = self._value.record(np.concatenate([start, np.asarray(theta, float)]), self.w)
        return O[: self.ny], np.hstack([start[:, None], O[self.ny :]])

    def check_finite(self, theta: ArrayLike, x0: ArrayLike | None = None) -> None:
        """Raise a ComputationError naming the first sample where the simulation at θ leaves the finite numbers."""
        Y, X = self.simulate(theta, x0)
        bad = np.flatnonzero(~(np.all(np.isfinite(X[:, 1:]), axis=0) & np.all(np.isfinite(Y), axis=0)))
        if bad.size:
            values = ", ".join(f"{v:.6g}" for v in np.asarray(theta, float))
            raise ComputationError(f"{self.name}: the simulated state is not finite from sample {int(bad[0])} on at "
                                   f"θ = [{values}] (the model blows up there)")

    def cost(self, theta: ArrayLike, x0: ArrayLike | None = None) -> float:
        """½ Σ (w_i/N) e² of the single-shooting simulation at θ (inf when it overflows)."""
        Y, _ = self.simulate(theta, x0)
        with np.errstate(all="ignore"):
            E = (self.sw[:, None] * (Y - self.y)).ravel()
            value = 0.5 * float(E @ E)
        return value if math.isfinite(value) else math.inf

    def jacobian(self, theta: ArrayLike, x0: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The single-shooting weighted residuals E and ∂E/∂(θ, free x0) in the parameters' own units (whichever
        method solved: at a solution the multiple-shooting trajectory is this one)."""
        if "total" not in self._cache:
            self._cache["total"] = (_Recursion(sensitivity_step(self.step, self.nf), min(self.N, SIMULATION_CHUNK)),)
        runner = self._cache["total"][0]
        start = self.x0 if x0 is None else np.asarray(x0, float).ravel()
        seed = np.zeros((self.nx, self.nt + self.nf))
        seed[self.free_x0, self.nt + np.arange(self.nf)] = 1.0
        _, O = runner.record(np.concatenate([start, seed.ravel(order="F"), np.asarray(theta, float)]), self.w)
        ny, nc = self.ny, self.nt + self.nf
        E = np.concatenate([self.sw[i] * (O[i] - self.y[i]) for i in range(ny)])
        J = np.vstack([self.sw[i] * O[ny + i :: ny][:nc].T for i in range(ny)])
        return E, J

    # -- the NLP ----------------------------------------------------------------------------------------------------
    @property
    def nE(self) -> int:
        return self.ny * self.N

    def _unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        theta = z[: self.nt] * self.scale
        x0 = self.x0.copy()
        x0[self.free_x0] = z[self.nt : self.nt + self.nf] * self.state_scale[self.free_x0]
        S = None
        if self.shooting == "multiple":
            S = z[self.nt + self.nf :].reshape(self.K - 1, self.nx).T * self.state_scale[:, None]
        return theta, x0, S

    def _padded(self) -> np.ndarray:
        pad = self.K * self.L - self.N
        return np.hstack([self.w, np.repeat(self.w[:, -1:], pad, axis=1)]) if pad else self.w

    def _values(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = z.tobytes()
        if self._cache.get("values", (None,))[0] == key:
            return self._cache["values"][1]
        theta, x0, S = self._unpack(z)
        with np.errstate(all="ignore"):
            if S is None:
                Y, _ = self.simulate(theta, x0)
                g = np.zeros(0)
            else:
                A = np.vstack([np.hstack([x0[:, None], S]), np.repeat(theta[:, None], self.K, axis=1)])
                A_end, O = self._segment_value.segments(A, self._wp)
                Y = O[: self.ny, : self.N]
                g = ((S - A_end[: self.nx, : self.K - 1]) / self.state_scale[:, None]).ravel(order="F")
            E = np.concatenate([self.sw[i] * (Y[i] - self.y[i]) for i in range(self.ny)])
        self._cache["values"] = (key, (E, g))
        return E, g

    def _jacobians(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = z.tobytes()
        if self._cache.get("jacobians", (None,))[0] == key:
            return self._cache["jacobians"][1]
        theta, x0, S = self._unpack(z)
        with np.errstate(all="ignore"):
            if S is None:
                seed = np.zeros((self.nx, self.nt + self.nf))
                seed[self.free_x0, self.nt + np.arange(self.nf)] = 1.0
                runner = self._cache["total"][0]
                _, O = runner.record(np.concatenate([x0, seed.ravel(order="F"), theta]), self.w)
                A_end = np.zeros((1, 1))
            else:
                seed = np.hstack([np.zeros((self.nx, self.nt)), np.eye(self.nx)]).ravel(order="F")
                A = np.vstack([np.hstack([x0[:, None], S]), np.repeat(seed[:, None], self.K, axis=1),
                               np.repeat(theta[:, None], self.K, axis=1)])
                A_end, O = self._segment_sensitivity.segments(A, self._wp)
        (_, src_E, mult_E), (_, src_g, mult_g) = self._pattern
        JE = O.ravel()[src_E] * mult_E
        Jg = np.where(src_g >= 0, A_end.ravel()[np.maximum(src_g, 0)], 1.0) * mult_g
        self._cache["jacobians"] = (key, (JE, Jg))
        return JE, Jg

    def _patterns(self) -> None:
        """The sparsity of ∂E/∂z and ∂g/∂z, and where each nonzero is read from the sensitivity runs (CCS order)."""
        nt, nx, nf, ny, N, K, L = self.nt, self.nx, self.nf, self.ny, self.N, self.K, self.L
        width = N if self.shooting == "single" else K * L
        xs, free = self.state_scale, self.free_x0
        rows, cols, src, mult = [], [], [], []

        def add(r, c, s, m):
            rows.append(np.asarray(r, int).ravel())
            cols.append(np.broadcast_to(np.asarray(c, int), np.shape(r)).ravel())
            src.append(np.broadcast_to(np.asarray(s, int), np.shape(r)).ravel())
            mult.append(np.broadcast_to(np.asarray(m, float), np.shape(r)).ravel())

        for i in range(ny):
            ks = np.arange(N)
            for c in range(nt):
                add(i * N + ks, c, (ny + c * ny + i) * width + ks, self.sw[i] * self.scale[c])
            first = np.arange(min(L, N))
            for jj, j in enumerate(free):
                seed_col = nt + (jj if self.shooting == "single" else j)
                add(i * N + first, nt + jj, (ny + seed_col * ny + i) * width + first, self.sw[i] * xs[j])
            for s in range(1, K):
                ks = np.arange(s * L, min((s + 1) * L, N))
                for j in range(nx):
                    add(i * N + ks, nt + nf + (s - 1) * nx + j, (ny + (nt + j) * ny + i) * width + ks, self.sw[i] * xs[j])
        E_pattern = self._sparsity(self.nE, rows, cols, src, mult)
        rows, cols, src, mult = [], [], [], []
        for s in range(K - 1):
            for j in range(nx):
                r = np.array([s * nx + j])
                for c in range(nt):
                    add(r, c, (nx + c * nx + j) * K + s, -self.scale[c] / xs[j])
                block = [(jj, jc) for jj, jc in enumerate(free)] if s == 0 else [(m, m) for m in range(nx)]
                for zc, m in block:
                    col = nt + zc if s == 0 else nt + nf + (s - 1) * nx + zc
                    add(r, col, (nx + (nt + m) * nx + j) * K + s, -xs[m] / xs[j])
                add(r, nt + nf + s * nx + j, -1, 1.0)
        self._pattern = (E_pattern, self._sparsity(self.ng, rows, cols, src, mult))

    def _sparsity(self, n_rows: int, rows, cols, src, mult):
        if not rows:
            return ca.Sparsity(n_rows, self.nz), np.zeros(0, int), np.zeros(0)
        rows, cols, src, mult = (np.concatenate(v) for v in (rows, cols, src, mult))
        order = np.lexsort((rows, cols))
        return (ca.Sparsity.triplet(n_rows, self.nz, rows[order].tolist(), cols[order].tolist()), src[order],
                mult[order])

    def _build(self, theta0: np.ndarray) -> None:
        nt, nx, nf = self.nt, self.nx, self.nf
        if self.scale is None:
            self.scale = np.where(np.abs(theta0) > 0, np.abs(theta0), 1.0)
        _, X = self.simulate(theta0)
        span = np.max(np.abs(X), axis=1) if np.all(np.isfinite(X)) else np.ones(nx)
        self.state_scale = np.where(span > 1e-12, span, 1.0)
        self.nz = nt + nf + ((self.K - 1) * nx if self.shooting == "multiple" else 0)
        self.ng = (self.K - 1) * nx if self.shooting == "multiple" else 0
        if self.shooting == "multiple":
            self._wp = self._padded()
            self._segment_value = _Recursion(value_step(self.step), self.L)
            self._segment_sensitivity = _Recursion(sensitivity_step(self.step, nx), self.L)
        else:
            self._cache["total"] = (_Recursion(sensitivity_step(self.step, nf), min(self.N, SIMULATION_CHUNK)),)
        self._patterns()
        self._callback = _Residuals(self)
        z = ca.MX.sym("z", self.nz)
        E, g = self._callback(z)
        self._hessian = hess = _GaussNewton(self)
        # the bounds are physical and usually inactive: start the barrier small and keep the start where it is
        # IPOPT's tolerances are absolute: scale the cost to 1 at θ(0), whatever the units of y, but never by more
        # than 10⁴/(the cost of the outputs' means, a 0 % fit): from a θ(0) already at the optimum the cost is at the
        # noise floor, its gradient at the rounding level of the cost, and 1/cost would blow that up past the tolerance
        # (IPOPT then ran its iteration limit at the optimum)
        spread = 0.5 * float(np.sum(self.sw[:, None] ** 2 * (self.y - self.y.mean(axis=1, keepdims=True)) ** 2))
        first = max(self.cost(theta0), 1e-4 * spread)
        self._derivatives = (_Derivative(self, "grad_f"), _Derivative(self, "jac_g"))
        opts = {"grad_f": self._derivatives[0], "jac_g": self._derivatives[1], "ipopt.tol": self.tol,
                "ipopt.acceptable_tol": 1e-6, "ipopt.max_iter": self.max_iter,
                "ipopt.obj_scaling_factor": 1.0 / first if math.isfinite(first) and first > 1e-300 else 1.0,
                "ipopt.nlp_scaling_method": "none", "hess_lag": hess, "calc_lam_p": False, "ipopt.mu_init": 1e-5,
                "ipopt.bound_push": 1e-8,
                "ipopt.bound_frac": 1e-8, "show_eval_warnings": False}
        self._solver = IpoptSolver(f"{self.shooting}_shooting", {"x": z, "f": 0.5 * ca.sumsqr(E), "g": g}, opts,
                                   on_iteration=self._iteration)
        inf = np.full(self.nz - nt, np.inf)
        self.lbz = np.concatenate([self.lower / self.scale, -inf])
        self.ubz = np.concatenate([self.upper / self.scale, inf])

    def _iteration(self) -> None:
        if self.on_iteration is not None:
            self.on_iteration()

    def start_point(self, theta0: np.ndarray) -> np.ndarray:
        """The decision vector at θ(0): θ(0)/scale, x0's free entries, and (multiple shooting) the states at the
        segment starts of the simulation at θ(0)."""
        parts = [np.clip(theta0 / self.scale, self.lbz[: self.nt], self.ubz[: self.nt]),
                 self.x0[self.free_x0] / self.state_scale[self.free_x0]]
        if self.shooting == "multiple":
            _, X = self.simulate(theta0)
            starts = X[:, [i * self.L for i in range(1, self.K)]]
            parts.append((starts / self.state_scale[:, None]).ravel(order="F"))
        return np.concatenate(parts)

    def solve(self, theta0: ArrayLike) -> ShootingSolution:
        """One IPOPT solve from θ(0) (the x0 given to the problem is the start of its free entries).

        Parameters
        ----------
        theta0 : array_like
            The start.

        Returns
        -------
        ShootingSolution

        Raises
        ------
        ComputationError
            When the simulation at θ(0) is not finite (naming the sample and θ), or IPOPT ends where it is not.
        """
        theta0 = np.asarray(theta0, float).ravel()
        if theta0.size != self.nt:
            raise InputError(f"{self.name}: θ(0) has {theta0.size} values, the step {self.nt} parameters")
        self.check_finite(theta0)
        t0 = time.perf_counter()
        if self._solver is None:
            self._build(theta0)
        start = self.start_point(theta0)
        sol, run = self._solver.solve(x0=start, lbx=self.lbz, ubx=self.ubz, lbg=0, ubg=0)
        z = np.array(sol["x"], float).ravel()
        theta, x0, _ = self._unpack(z)
        self.check_finite(theta, x0)
        defect = float(np.max(np.abs(np.array(sol["g"], float)))) if self.ng else 0.0
        return ShootingSolution(theta, x0, self.cost(theta, x0), run.status, run.success, run.iterations,
                                time.perf_counter() - t0, defect)

"""The stacked weighted residual of an S-curve fit and its derivatives, at every point (:class:`_Residuals`) or
on Hermite knots for long curves (:class:`_KnotResiduals`): what the IPOPT callbacks of :mod:`._scurve_nlp` evaluate.
"""

from __future__ import annotations

import numpy as np

from greybox.compiled import bind

from .optics import SCurveModel


class _Residuals:
    """The stacked weighted residual r = [w_e(e_F(Δz; θ(x)) − e); w_Σ(Σ(Δz; θ(x)) − Σ)] and J = ∂r/∂x at the last x
    asked for, shared by the gradient and the Hessian callbacks (IPOPT asks for both at the same point, and J is the
    expensive part). Without a Σ signal only the e_F block is present."""

    def __init__(self, model: SCurveModel, dz: np.ndarray, e: np.ndarray, s: np.ndarray | None, weights, scale):
        self.free = [int(i) for i in model.parameters.free_index]
        self.scale, self.N = scale, dz.size
        self.w_e, self.w_s = float(weights[0]), float(weights[1])
        self.target = np.concatenate([self.w_e * e] + ([] if s is None else [self.w_s * s]))
        self.joint = s is not None
        self.weight = 1.0 / max(_spread(self.w_e * e) + (0.0 if s is None else _spread(self.w_s * s)), 1e-300)
        self._gradient = (model.fast_gradients if self.joint else model.fast_gradient).map(dz.size, "serial")
        self._dz = np.ascontiguousarray(dz, dtype=float)
        self._key: bytes | None = None
        self._value: tuple[np.ndarray, np.ndarray] | None = None
        # numpy memory bound to the mapped function (CasADi's buffer interface): no DM conversion per evaluation.
        # Row-major N × n arrays are CasADi's column-major n × N matrices.
        n_all, N = len(model.parameters), dz.size
        self._P = np.empty((N, n_all))
        self._out = [np.empty(N), np.empty(N), np.empty((N, n_all)), np.empty((N, n_all))] if self.joint else [
            np.empty(N), np.empty((N, n_all))]
        self._bound = bind(self._gradient, [self._dz, self._P], self._out)
        # the values alone, for IPOPT's line-search trial points
        self.e, self.s = np.asarray(e, float), None if s is None else np.asarray(s, float)
        self._values = model.fast_signals.map(N, "serial")
        self._values_out = [np.empty(N), np.empty(N)]
        self._values_bound = bind(self._values, [self._dz, self._P], self._values_out)

    def full(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The full parameter vector: p with the free entries x · scale."""
        full = np.array(p, dtype=float).ravel().copy()
        full[self.free] = np.asarray(x, dtype=float).ravel() * self.scale
        return full

    def cost(self, x: np.ndarray, p: np.ndarray) -> float:
        """½w‖r‖², from the values alone."""
        full = self.full(x, p)
        if self._values_bound is not None:
            self._P[:] = full[None, :]
            self._values_bound()
            values, sums = self._values_out
        else:
            out = self._values(self._dz[None, :], np.repeat(full[:, None], self.N, axis=1))
            values, sums = np.array(out[0]).ravel(), np.array(out[1]).ravel()
        r = self.w_e * (values - self.e)
        total = float(r @ r)
        if self.s is not None:
            q = self.w_s * (sums - self.s)
            total += float(q @ q)
        return 0.5 * self.weight * total

    def value_gradient(self, x: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        """½w‖r‖² and its gradient w Jᵀr in x."""
        r, J = self.at(x, p)
        return 0.5 * self.weight * float(r @ r), self.weight * (J.T @ r)

    def gauss_newton(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """w JᵀJ in x."""
        _, J = self.at(x, p)
        return self.weight * (J.T @ J)

    def _evaluate_all(self, full: np.ndarray) -> list[np.ndarray]:
        if self._bound is not None:
            self._P[:] = full[None, :]
            self._bound()
            return self._out
        out = self._gradient(self._dz[None, :], np.repeat(full[:, None], self.N, axis=1))
        return [np.array(v).ravel() if v.shape[0] == 1 else np.array(v).T for v in out]

    def at(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes() + p.tobytes()
        if key != self._key:
            full = p.copy()
            full[self.free] = x * self.scale
            out = self._evaluate_all(full)
            e, e_p = (out[0], out[2]) if self.joint else out
            blocks = [self.w_e * e]
            jac = [self.w_e * e_p[:, self.free]]
            if self.joint:
                blocks.append(self.w_s * out[1])
                jac.append(self.w_s * out[3][:, self.free])
            r = np.concatenate(blocks) - self.target
            J = np.vstack(jac) * self.scale[None, :]
            self._key, self._value = key, (r, J)
        return self._value


class _KnotResiduals:
    """The same residual, its gradient and Gauss–Newton matrix for long curves, in time nearly independent of the rows.

    e_F(Δz; θ) and Σ(Δz; θ) depend on Δz alone, so on K knots Δz_k spread evenly over the data's range the model's
    values and Δz-slopes v = (e_k, e'_k, Σ_k, Σ'_k) and their Jacobian ∂v/∂p (AD, natively compiled) define cubic
    Hermite interpolants; at the data points the prediction is W v with a fixed sparse N × 2K matrix W (four
    entries per row: the Hermite basis at the point). Then

        r = w (W v − y),   Jᵀr = w (∂v/∂x)ᵀ (Wᵀ r),   JᵀJ = w² (∂v/∂x)ᵀ (WᵀW) (∂v/∂x),

    with WᵀW (banded) formed once: a model evaluation costs K points instead of N and each iteration O(N) sparse
    work. :meth:`table_error` measures the interpolants against the exact model on a grid eight times finer than the
    knots; the fit refines the knots until it is below :data:`~greybox.dvd.scurve_fit.KNOT_TOLERANCE` of each
    signal's peak-to-peak.
    """

    def __init__(self, model: SCurveModel, dz: np.ndarray, e: np.ndarray, s: np.ndarray | None, weights, scale,
                 knots: int):
        self.model = model
        self.free = [int(i) for i in model.parameters.free_index]
        self.scale, self.N, self.K = scale, dz.size, int(knots)
        self.w_e, self.w_s = float(weights[0]), float(weights[1])
        self.e, self.s = np.asarray(e, float), None if s is None else np.asarray(s, float)
        self.joint = s is not None
        self.target = np.concatenate([self.w_e * self.e] + ([] if s is None else [self.w_s * self.s]))
        self.weight = 1.0 / max(_spread(self.w_e * e) + (0.0 if s is None else _spread(self.w_s * s)), 1e-300)
        self.nodes = np.linspace(float(np.min(dz)), float(np.max(dz)), self.K)
        self.W = self._hermite_map(dz)
        self.WT = self.W.T.tocsr()
        self.G = (self.WT @ self.W).tocsr()  # banded: seven diagonals
        n_all = len(model.parameters)
        self._nodes_in = np.ascontiguousarray(self.nodes)
        self._P = np.empty((self.K, n_all))
        self._v = np.empty((self.K, 4))
        self._v_p = np.empty((self.K, n_all, 4))
        self._map = model.fast_knots.map(self.K, "serial")
        self._bound = bind(self._map, [self._nodes_in, self._P], [self._v, self._v_p])
        self._values_map = model.fast_knot_values.map(self.K, "serial")
        self._values_bound = bind(self._values_map, [self._nodes_in, self._P], [self._v])
        self._key: bytes | None = None
        self._state = None

    full = _Residuals.full

    def _hermite_map(self, points: np.ndarray):
        """The sparse len(points) × 2K matrix that maps an interleaved knot vector (v_0, v'_0, v_1, v'_1, …) to the
        cubic Hermite interpolant at ``points``."""
        from scipy import sparse

        from .scurve_table import hermite_basis

        h = self.nodes[1] - self.nodes[0]
        u = (np.asarray(points, float) - self.nodes[0]) / h
        i = np.clip(np.floor(u).astype(np.int64), 0, self.K - 2)
        h00, h10, h01, h11 = hermite_basis(u - i)
        basis = np.column_stack([h00, h10 * h, h01, h11 * h])
        cols = (2 * i)[:, None] + np.arange(4)[None, :]  # [v_i, v'_i, v_{i+1}, v'_{i+1}] in the interleaved vector
        return sparse.csr_matrix((basis.ravel(), cols.ravel(), np.arange(0, 4 * i.size + 1, 4)),
                                 shape=(i.size, 2 * self.K))

    def _knots(self, full: np.ndarray, with_jacobian: bool):
        self._P[:] = full[None, :]
        if with_jacobian:
            if self._bound is not None:
                self._bound()
            else:
                out = self._map(self._nodes_in[None, :], self._P.T)
                self._v[:] = np.array(out[0]).T
                self._v_p[:] = np.array(out[1]).T.reshape(self.K, -1, 4)
        elif self._values_bound is not None:
            self._values_bound()
        else:
            self._v[:] = np.array(self._values_map(self._nodes_in[None, :], self._P.T)).T
        return self._v

    def _residual(self, v: np.ndarray) -> np.ndarray:
        blocks = [self.w_e * (self.W @ v[:, :2].ravel())]
        if self.joint:
            blocks.append(self.w_s * (self.W @ v[:, 2:].ravel()))
        return np.concatenate(blocks) - self.target

    def _jacobians(self) -> list[np.ndarray]:
        """∂v/∂x of the e_F (and Σ) knot vectors, 2K × n_free each, weighted."""
        vp = self._v_p[:, self.free, :] * self.scale[None, :, None]  # K × n_free × 4
        out = [self.w_e * vp[:, :, :2].transpose(0, 2, 1).reshape(2 * self.K, -1)]
        if self.joint:
            out.append(self.w_s * vp[:, :, 2:].transpose(0, 2, 1).reshape(2 * self.K, -1))
        return out

    def _at_point(self, x, p):
        key = np.asarray(x, float).tobytes() + np.asarray(p, float).tobytes()
        if key != self._key:
            v = self._knots(self.full(x, p), True)
            self._key, self._state = key, (self._residual(v), self._jacobians())
        return self._state

    def cost(self, x: np.ndarray, p: np.ndarray) -> float:
        r = self._residual(self._knots(self.full(x, p), False))  # the cached state holds copies, not _v
        return 0.5 * self.weight * float(r @ r)

    def value_gradient(self, x: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        r, jac = self._at_point(x, p)
        g = jac[0].T @ (self.WT @ r[: self.N])
        if self.joint:
            g = g + jac[1].T @ (self.WT @ r[self.N:])
        return 0.5 * self.weight * float(r @ r), self.weight * g

    def gauss_newton(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        _, jac = self._at_point(x, p)
        return self.weight * sum(D.T @ (self.G @ D) for D in jac)

    def at(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r and J = ∂r/∂x at all N points (J formed as W ∂v/∂x: for the covariance and the report)."""
        r, jac = self._at_point(x, p)
        return r, np.vstack([self.W @ D for D in jac])

    def table_error(self, full: np.ndarray) -> float:
        """max |interpolant − exact| over a grid eight times finer than the knots, relative to each signal's
        peak-to-peak (the larger of e_F and Σ)."""
        fine = np.linspace(self.nodes[0], self.nodes[-1], 8 * (self.K - 1) + 1)[1::2]  # between the knots
        v = self._knots(full, False)
        between = self._hermite_map(fine)
        worst = 0.0
        for col, exact in zip((0, 2), self.model.evaluate_signals(fine, full)):
            approx = between @ v[:, col : col + 2].ravel()
            worst = max(worst, float(np.max(np.abs(approx - exact)) / max(float(np.ptp(exact)), 1e-300)))
        return worst


def _spread(y: np.ndarray) -> float:
    """N·var(y): the objective's normalisation, so that ½w‖r‖² is O(1) whatever the signal's units."""
    return y.size * float(np.var(y))

"""The output-error residual and its Jacobian by forward sensitivities, natively compiled: the fast evaluation behind
the multi-start strategy (:mod:`.oe_strategy`).

The loop's one-sample step s⁺ = f(s, w, M), y = g(s, w, M) (M: the sampled matrices A, B, C, D, vectorised) is
differentiated once, symbolically: with S = ∂s/∂X (X = the scaled θ and the initial state),
S⁺ = f_s S + f_M M_X and ∂y/∂X = g_s S + g_M M_X, where M_X = ∂M/∂X is formed once per iterate outside the recursion.
The augmented step runs over the record in one compiled C loop (:func:`greybox.compiled.compiled_loop`); without
a compiler it runs in CasADi's virtual machine (``mapaccum``). The numbers are those of
:class:`~greybox.fitting.oe.OutputErrorFit`'s own AD graph (tested to 1e-9), in about an eighth of its time (the
CD arm's 3000 × 30 Jacobian: 30 ms against 250 ms).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from greybox.compiled import compiled_loop

__all__ = ["SensitivityResidual"]


class SensitivityResidual:
    """E(X) and ∂E/∂X of an :class:`~greybox.fitting.oe.OutputErrorFit` problem (the same weighting and scaling).

    Parameters
    ----------
    problem : OutputErrorFit
        The built problem: its simulator, record, weights and parameter scale.
    w, y : numpy.ndarray, optional
        Another record for the same model and loop (the black-box start fits Markov parameters this way); the
        problem's own by default. Its weights are the problem's.
    """

    def __init__(self, problem, w: np.ndarray | None = None, y: np.ndarray | None = None):
        sim, model = problem.sim, problem.model
        self.w = problem.w if w is None else np.atleast_2d(np.asarray(w, float))
        self.y = problem.y if y is None else np.atleast_2d(np.asarray(y, float))
        N = self.y.shape[1]
        self.d0, self.n, self.nx, self.size = model.d0, model.n_states, problem.nx, sim.size
        self.scale = problem.scale
        self.sw = np.sqrt(problem.weight / N)
        X = ca.MX.sym("X", self.d0)
        M = ca.vertcat(*sim.matrices(X * ca.DM(self.scale)))
        self.n_m = int(M.numel())
        self.matrices = ca.Function("oe_matrices", [X], [M, ca.jacobian(M, X)])
        s, S = ca.SX.sym("s", self.size), ca.SX.sym("S", self.size, self.nx)
        w_k, m = ca.SX.sym("w", sim.w_rows), ca.SX.sym("m", self.n_m)
        m_x = ca.SX.sym("m_x", self.n_m, self.nx)
        sizes = np.cumsum([0] + [int(v.numel()) for v in sim.matrices(np.zeros(self.d0) + 0.0)])
        parts = [m[int(a):int(b)] for a, b in zip(sizes[:-1], sizes[1:])]
        s_next, y_k = sim.step(s, w_k, *parts)
        S_next = ca.mtimes(ca.jacobian(s_next, s), S) + ca.mtimes(ca.jacobian(s_next, m), m_x)
        Y_x = ca.mtimes(ca.jacobian(y_k, s), S) + ca.mtimes(ca.jacobian(y_k, m), m_x)
        # the matrices ride along in the state (unchanged), so that the step is (state, w) -> (state⁺, output)
        state = ca.vertcat(s, ca.vec(S), m, ca.vec(m_x))
        step = ca.Function("oe_sens_step", [state, w_k], [ca.densify(ca.vertcat(s_next, ca.vec(S_next), m, ca.vec(m_x))),
                                                          ca.densify(ca.vertcat(y_k, ca.vec(Y_x)))])
        self.p = int(y_k.numel())
        loop = compiled_loop(step, N, optimize="-O1")
        self.run = loop if loop is not None else step.mapaccum(f"oe_sens_{N}", N)
        self.N = N
        start = np.zeros((self.size, self.nx))
        if self.nx > self.d0:
            start[: self.n, self.d0 :] = np.eye(self.nx - self.d0)  # ∂x(0)/∂x0 = I
        self._start = start
        self._cache: tuple | None = None

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(E, J) at X = (θ/scale, x0): E the weighted residuals column by column (p·N), J = ∂E/∂X.

        Parameters
        ----------
        x : numpy.ndarray
            The decision variables of :class:`~greybox.fitting.oe.OutputErrorFit`.

        Returns
        -------
        (numpy.ndarray, numpy.ndarray)
        """
        x = np.asarray(x, float)
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1], self._cache[2]
        m, m_x = (np.array(v) for v in self.matrices(x[: self.d0]))
        m_x = np.hstack([m_x, np.zeros((self.n_m, self.nx - self.d0))])
        s0 = np.zeros(self.size)
        if self.nx > self.d0:
            s0[: self.n] = x[self.d0 :]
        state0 = np.concatenate([s0, self._start.ravel(order="F"), m.ravel(), m_x.ravel(order="F")])
        _, out = self.run(state0, self.w)
        out = np.array(out)  # (p + p·nx) × N
        p = self.p
        with np.errstate(all="ignore"):
            E = (self.sw[:, None] * (out[:p] - self.y)).ravel(order="F")
            J = out[p:].reshape(p, self.nx, self.N, order="F") * self.sw[:, None, None]
            J = J.transpose(2, 0, 1).reshape(p * self.N, self.nx)
        self._cache = (x.copy(), E, J)
        return E, J

    def cost(self, x: np.ndarray) -> float:
        """½ ‖E‖² (inf when the simulation overflows)."""
        E, _ = self.evaluate(x)
        value = 0.5 * float(E @ E)
        return value if np.isfinite(value) else np.inf

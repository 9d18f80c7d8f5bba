"""The CLOE identifier of a SISO grey-box model in closed loop: one predictor step as a CasADi Function, run over a
record in chunks (see :mod:`greybox.fitting.paa` for the predictor and the laws), and a stable-gain estimate.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.compiled import ChunkRunners, compiled
from greybox.errors import InputError
from greybox.polynomials import as_poly, is_stable
from greybox.rs import closed_loop_polynomial
from greybox.statespace import ParametricStateSpace

from .laws import RLS2, AdaptationLaw, PAASettings, StepContext
from .monitor import PAAResult, RunMonitor, accumulators, bound_hits, check_record, fold_record, predictor_memory
from .symbolic_steps import project

__all__ = ["ClosedLoopIdentifier", "gain_bound", "GAIN_SAFETY", "MX_COMPILE_SAMPLES"]

# a gain above 1/GAIN_SAFETY of gain_bound's one-sample estimate is warned about: GM-2 has diverged at 0.39 × the
# estimate and IGM-1 at 0.93 × it on records of the §2.5 test plant (docs/identification.md, tests/fitting/test_laws.py)
GAIN_SAFETY = 3.0
# an MX step (exact ZOH) is compiled for runs of at least this many samples (passes × N): its compile takes 10–30 s
# once per machine, the virtual machine runs ~25 k samples/s against ~100–200 k compiled
MX_COMPILE_SAMPLES = 1_000_000


class ClosedLoopIdentifier:
    """CLOE identification of a SISO :class:`~greybox.statespace.ParametricStateSpace` in closed loop with R/S.

    Parameters
    ----------
    model : ParametricStateSpace
        Strictly proper SISO model; its parameter values are θ̂(0).
    R, S : array_like
        The controller, q⁰ term first, fixed parts included.
    excitation : {"reference", "input"}
        Where the excitation r enters.
    settings : PAASettings or AdaptationLaw, optional
        The adaptation law (RLS-2 with variable forgetting by default).

    Raises
    ------
    InputError
        When the model is not SISO or not strictly proper, has no free parameter, s0 = 0, or the excitation is
        unknown.
    """

    def __init__(self, model: ParametricStateSpace, R: ArrayLike, S: ArrayLike, *, excitation: str = "reference",
                 settings: PAASettings | AdaptationLaw | None = None):
        law = settings.law() if isinstance(settings, PAASettings) else (settings or RLS2())
        if not isinstance(law, AdaptationLaw):
            raise InputError(f"settings must be PAASettings or an AdaptationLaw, got {type(settings).__name__}")
        if not model.is_siso:
            raise InputError("ClosedLoopIdentifier handles SISO models; use fitting.mimo.MultivariableIdentifier "
                             "for several outputs")
        if not model.strictly_proper:
            raise InputError("the model must be strictly proper (D = 0) for the CLOE predictor")
        if excitation not in ("reference", "input"):
            raise InputError(f"excitation must be 'reference' or 'input', got {excitation!r}")
        self.model, self.law, self.excitation = model, law, excitation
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
        self.order = min(self.d0, 2 * self.n)  # the persistence of excitation θ needs
        self._build()

    @property
    def algorithm(self) -> str:
        """The adaptation law's name."""
        return self.law.name

    # -- the symbolic step ------------------------------------------------------------------------------------------
    def _layout(self) -> tuple[dict[str, tuple[int, int]], int]:
        sizes = {"theta": self.d0, "lam": 1, "yh": self.ny, "uh": self.nu, "rh": self.nr, "hits": self.d0, "acc": 3,
                 **self.law.blocks(self.n, self.d0, self.ny, self.nu)}
        offsets, pos = {}, 0
        for key, size in sizes.items():
            offsets[key] = (pos, pos + size)
            pos += size
        return offsets, pos

    def _build(self) -> None:
        n, d = self.n, self.d
        offsets, size = self._layout()
        self._offsets, self._size = offsets, size
        X = ca.SX if self._expandable() else ca.MX
        x, z = X.sym("x", size), X.sym("z", 2)
        part = lambda key: x[offsets[key][0] : offsets[key][1]]  # noqa: E731
        theta, lam, yh, uh, rh = part("theta"), part("lam"), part("yh"), part("uh"), part("rh")
        r_next, y_next = z[0], z[1]
        gamma, J = self._gamma_fn(theta)
        phi = ca.vertcat(-yh[:n], uh[d : d + n])
        eps_prior = y_next - ca.dot(gamma, phi)
        own = {key: part(key) for key in self.law.blocks(self.n, self.d0, self.ny, self.nu)}
        context = StepContext(theta=theta, gamma=gamma, J=J, phi=phi, eps_prior=eps_prior, lam=lam[0], blocks=own,
                              n=n, d=d, d0=self.d0, ny=self.ny, nu=self.nu, R=self.R, S=self.S)
        theta_new, lam_next, own_next = self.law.update(context)
        theta_new, hit = project(theta_new, *self.model.parameters.bounds())
        y_post = ca.dot(self._gamma_fn(theta_new)[0], phi)
        eps_post = y_next - y_post
        # predictor's controller: S û = T r − R ŷ
        yh_new = ca.vertcat(y_post, yh[:-1])
        rh_new = ca.vertcat(r_next, rh[:-1]) if self.nr > 1 else ca.vertcat(r_next)
        T = self.T
        u_new = (sum(T[i] * (r_next if i == 0 else rh[i - 1]) for i in range(T.size))
                 - sum(self.R[i] * yh_new[i] for i in range(self.R.size))
                 - sum(self.S[i] * uh[i - 1] for i in range(1, self.S.size))) / self.S[0]
        uh_new = ca.vertcat(u_new, uh[:-1])
        x_next = ca.vertcat(theta_new, lam_next, yh_new, uh_new, rh_new, part("hits") + hit,
                            accumulators(eps_prior, eps_post, theta_new, part("acc")), *(own_next[key] for key in own))
        step = ca.Function("cloe_step", [x, z], [x_next, ca.vertcat(eps_prior, eps_post, theta_new)], ["x", "z"],
                           ["x_next", "out"])
        self.step = compiled(step, optimize="-O3") if self._expandable() else step
        self._runners: dict[int, ChunkRunners] = {}
        self._sx_step = step if self._expandable() else None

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
        B_hat = np.concatenate([[0.0], gamma[self.n :]])
        return is_stable(closed_loop_polynomial(A_hat, B_hat, self.d, self.R, self.S))

    def _chunk_runners(self, chunk: int, samples: int = 0) -> ChunkRunners:
        """The folded step for chunks of ``chunk`` samples, built once per identifier (an MX step is compiled when a
        run of ``samples`` reaches :data:`MX_COMPILE_SAMPLES`)."""
        runners = self._runners.get(chunk)
        if runners is None or (samples >= MX_COMPILE_SAMPLES and not runners.compile_mx and self._sx_step is None):
            runners = self._runners[chunk] = ChunkRunners(self.step, self._sx_step, chunk,
                                                          compile_mx=samples >= MX_COMPILE_SAMPLES)
        return runners

    def initial_state(self, theta0=None, blocks: dict | None = None) -> np.ndarray:
        """The step's state at k = 0: θ̂(0) (the model's values by default), λ1(0), empty histories, the law's own
        initial blocks (``blocks`` replaces some of them, e.g. RLS-2's F(0) from a prior)."""
        x = np.zeros(self._size)
        lo, hi = self._offsets["theta"]
        x[lo:hi] = self.model.parameters.theta() if theta0 is None else np.asarray(theta0, dtype=float)
        initial = {**self.law.initial_blocks(self.n, self.d0, self.ny, self.nu), **(blocks or {})}
        for key, value in initial.items():
            lo, hi = self._offsets[key]
            x[lo:hi] = value
        x[self._offsets["lam"][0]] = self.law.initial_lambda()
        return x

    def run(self, r, y, *, theta0=None, passes: int = 1, history: bool = True, theta_true=None,
            chunk: int = 8192, progress=None, blocks: dict | None = None) -> PAAResult:
        """Run the adaptation over the record (r, y), ``passes`` times.

        Parameters
        ----------
        r, y : array_like
            Excitation and measured output, equal lengths, at least 10·d0 samples.
        theta0 : array_like, optional
            θ̂(0); the model's parameter values by default.
        passes : int
            Passes over the record (θ̂ and the law's state carry over; the predictor loop restarts).
        history : bool
            Keep ε°(k) and θ̂(k) for every sample.
        theta_true : array_like, optional
            The true θ, for the parametric distance ‖θ̂(k) − θ‖.
        chunk : int
            Samples per call of the compiled fold.
        progress : callable, optional
            ``progress(done, total)`` after every chunk.
        blocks : dict, optional
            Initial values of the law's own state blocks (RLS-2: ``F``, column-major), replacing the law's.

        Returns
        -------
        PAAResult

        Raises
        ------
        InputError
            When r and y differ in length, are too short or not finite, r has no excitation, or passes × N
            exceeds :data:`greybox.limits.MAX_PASS_SAMPLES`.
        ComputationError
            When θ̂ diverges (the sample is named) or the estimated loop stays outside D_s.
        """
        r = np.asarray(r, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        if r.shape != y.shape:
            raise InputError(f"r has {r.size} samples, y has {y.size}")
        if r.size < 10 * self.d0:
            raise InputError(f"{r.size} samples; at least 10·d0 = {10 * self.d0} are needed")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(y))):
            raise InputError("r and y must be finite")
        check_record(r, self.d0, predictor_memory(self.n, self.d, self.R, self.S), passes, order=self.order)
        x = self.initial_state(theta0, blocks)
        lo, hi = self._offsets["theta"]
        monitor = RunMonitor(self.algorithm, r.size, passes, self.d0, 1 + np.linalg.norm(x[lo:hi]), self._in_Ds,
                             history)
        reset = slice(self._offsets["yh"][0], self._offsets["rh"][1])  # each pass restarts the predictor loop
        x = fold_record(monitor, self._chunk_runners(chunk, passes * r.size), x, np.vstack([r, y]),
                        offsets=self._offsets, reset=reset, outputs=1,
                        progress=progress)
        N = r.size
        theta = x[lo:hi]
        eps = np.concatenate([e.ravel() for e in monitor.eps_hist]) if history else None
        thist = np.vstack(monitor.theta_hist) if history else None
        distance = None
        if theta_true is not None and thist is not None:
            distance = np.linalg.norm(thist - np.asarray(theta_true, float)[None, :], axis=1)
        rms_prior, rms_post = monitor.rms()
        return PAAResult(algorithm=self.algorithm, theta=theta, gamma=self.model.gamma(theta), samples=N,
                         passes=passes, eps_prior=eps, theta_history=thist, distance=distance,
                         final_eps_rms=rms_prior, final_eps_post_rms=rms_post, drift=monitor.drift(theta),
                         bound_hits=bound_hits(self.model, x[slice(*self._offsets["hits"])]),
                         law_state={key: x[slice(*self._offsets[key])].copy()
                                    for key in self.law.blocks(self.n, self.d0, self.ny, self.nu)})


def gain_bound(identifier: ClosedLoopIdentifier, r: ArrayLike, y: ArrayLike, theta0: ArrayLike | None = None
               ) -> dict | None:
    """A one-sample estimate of the largest stable gain, for the laws that are not normalised by their gradient
    (GM-2's α, IGM-1's α1: each law's :meth:`~greybox.fitting.laws.AdaptationLaw.stable_gain`); None for the
    others. It is an estimate, not a divergence threshold: measured on records of the §2.5 test plant, GM-2 diverged
    at gains down to 0.39 × the estimate and IGM-1 at 0.93 × it, so the gain is flagged (``caution``) above
    1/:data:`GAIN_SAFETY` of it.

    With Γ linear, one step changes the error by ε(k+1) = ε°(k+1)(1 − γ(k)‖Γ'θᵀφ(k)‖²) for a step
    γ(k) Γ'θᵀφ ε°, so |ε| < |ε°| needs γ(k)‖Γ'θᵀφ(k)‖² < 2: α < 2 / max_k ‖Γ'θᵀφ‖² for GM-2 (its sensitivity term
    left out) and α1 < 2 min_k (1 + α2‖φ‖²) / ‖Γ'θᵀφ‖² for IGM-1. It is evaluated at θ̂(0) with the measured
    regressor φ(k) (2.18: y and the controller's u from the record), which the predictor's φ approaches as θ̂
    converges, so it is an estimate for nonlinear Γ(θ). It is a condition on one step with the measured regressor; the
    recursion runs on the predictor's regressor, whose dynamics (and GM-2's sensitivity term) it leaves out, which is
    why a gain below it can still diverge.

    Parameters
    ----------
    identifier : ClosedLoopIdentifier
        The model, controller and law.
    r, y : array_like
        The record.
    theta0 : array_like, optional
        θ̂(0).

    Returns
    -------
    dict or None
        ``{"gain": name, "value": the law's gain, "bound": the estimate, "exceeded": value > bound,
        "caution_above": bound / GAIN_SAFETY, "caution": value > caution_above}``.
    """
    law = identifier.law
    if type(law).stable_gain is AdaptationLaw.stable_gain:  # normalised by its gradient: no estimate
        return None
    from scipy.signal import lfilter

    r = np.asarray(r, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    u = lfilter(identifier.T, identifier.S, r) - lfilter(identifier.R, identifier.S, y)
    n, d = identifier.n, identifier.d
    N = y.size
    lag = lambda v, i: np.concatenate([np.zeros(min(i, N)), v[: max(N - i, 0)]])  # noqa: E731
    Phi = np.column_stack([-lag(y, i) for i in range(n)] + [lag(u, d + i) for i in range(n)])
    theta = identifier.model.parameters.theta() if theta0 is None else np.asarray(theta0, dtype=float)
    J = identifier.model.jacobian(theta)
    name, value, bound = law.stable_gain(Phi, np.sum((Phi @ J) ** 2, axis=1))
    return {"gain": name, "value": float(value), "bound": float(bound), "exceeded": bool(value > bound),
            "caution_above": float(bound / GAIN_SAFETY), "caution": bool(value > bound / GAIN_SAFETY)}


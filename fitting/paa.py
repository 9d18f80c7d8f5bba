"""Recursive closed-loop output-error (CLOE) identification of grey-box models: RLS-2, IGM-1, IGM-2 and GM-2.

Model set (2.7): x(k+1) = A0(θ)x(k) + B0(θ)u(k−d), y(k) = C0(θ)x(k) + p(k), in closed loop with a known RS
controller. The predictor runs Γ(θ̂) in the same loop, driven by the same excitation (2.19–2.25):

    φ(k) = [−ŷ(k) … −ŷ(k−n+1), û(k−d) … û(k−n+1−d)]ᵀ,   S û = T r − R ŷ  (T = R at the reference, T = S at the input)
    ŷ°(k+1) = Γᵀ(θ̂(k)) φ(k),  ε°(k+1) = y(k+1) − ŷ°(k+1),  ŷ(k+1) = Γᵀ(θ̂(k+1)) φ(k),  ε(k+1) = y(k+1) − ŷ(k+1).

Adaptation laws (J = Γ'θ(θ̂(k)), 2n × d0), each a strategy object behind one interface (:class:`AdaptationLaw`):

- :class:`RLS2` (2.29): F(k+1)⁻¹ = λ1(k) F(k)⁻¹ + λ2(k) φφᵀ and θ̂(k+1) = θ̂(k) + J⁺ F(k+1) φ(k) ε°(k+1), with J⁺ the
  pseudoinverse (a left inverse when d0 < 2n, the least-norm step when J is rank-deficient).
- :class:`IGM1`: θ̂(k+1) = θ̂(k) + α Jᵀφ(k) ε°(k+1), the gradient of ε°² that ignores how φ depends on θ̂.
- :class:`IGM2`: θ̂(k+1) = θ̂(k) + α Jᵀφ(k) ε°(k+1) / (1 + α ‖Jᵀφ(k)‖²), its a posteriori (normalised) form.
- :class:`GM2` (2.26): θ̂(k+1) = θ̂(k) + α (Jᵀφ(k) + (∂φ(k)ᵀ/∂θ̂) Γ) ε°(k+1), with ∂φ/∂θ̂ the sensitivity of the predictor's
  regressor, propagated through the predictor's own closed-loop recursion by CasADi forward AD, and the same
  normalisation as IGM-2.

The IGM and GM forms are the normalised integral-gradient laws this module has always used; the seed's (2.26)–(2.28)
differ in their normalisation and gains (see the identification issue), which is a change of these classes alone.

Gain schedules for RLS-2 (F(0) = f0·I, λ2 = 1): ``decreasing`` (λ1 = 1), ``constant`` forgetting (λ1 < 1),
``variable`` forgetting λ1(k) = λ0 λ1(k−1) + 1 − λ0, and ``constant_trace`` (λ1 chosen so that tr F stays tr F(0)).
The guard F(k)⁻¹ > α_F F(0)⁻¹ is kept by falling back to λ1 = 1 when λmax(F) would exceed f0/α_F.

Divergence: a non-finite or exploding θ̂ (the first bad sample is named), or an estimated closed loop outside D_s at
three consecutive chunk ends or at the end of a pass.

Implementation: one step is a CasADi Function (state, [r, y]) → (state, [ε°, ε, θ̂]); a record runs in chunks through
``step.fold`` (the state carried, only the last one returned, the per-sample outputs stacked); for models whose graph
expands to SX the step is compiled to native code (greybox.compiled). :func:`run_numpy` is the plain per-sample
reference, written independently of the strategy objects, for tests and as the benchmark baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from greybox.compiled import compiled
from greybox.errors import ComputationError, InputError
from greybox.limits import MAX_PASS_SAMPLES, check_cap
from greybox.polynomials import as_poly, is_stable
from greybox.rs import closed_loop_polynomial
from greybox.statespace import ParametricStateSpace
from greybox.validate import shorten

__all__ = ["AdaptationLaw", "RLS2", "IGM1", "IGM2", "GM2", "PAASettings", "PAAResult", "ClosedLoopIdentifier",
           "ALGORITHMS", "SCHEDULES", "run_numpy", "pinv_step", "check_record",
           "predictor_memory"]

OUTSIDE_DS_CHUNKS = 3  # D_s is checked at every chunk end (8192 samples); three in a row outside is divergence
SCHEDULES = ("decreasing", "constant", "variable", "constant_trace")


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value > 0 and math.isfinite(value)):
        raise InputError(f"{name} must be a positive number, got {value!r}")
    return float(value)


def _unit_interval(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 1:
        raise InputError(f"{name} must be in (0, 1], got {value!r}")
    return float(value)


def predictor_memory(n: int, d: int, R: ArrayLike, S: ArrayLike) -> int:
    """Samples the SISO predictor keeps: the delay, ŷ(k) … ŷ(k−ny+1) and û(k) … û(k−nu+1) (the ``memory`` of
    :func:`check_record`).

    Parameters
    ----------
    n, d : int
        Model order and delay.
    R, S : array_like
        The controller.

    Returns
    -------
    int
    """
    return d + max(n, np.size(R)) + max(n + d, np.size(S))


def check_record(r: np.ndarray, d0: int, memory: int, passes: int) -> None:
    """Refuse a record that cannot identify θ: no excitation, shorter than the predictor's memory, or too long to run.

    Parameters
    ----------
    r : numpy.ndarray
        The excitation, 1-D or one row per channel.
    d0 : int
        The number of free parameters.
    memory : int
        Samples the predictor needs before its regressor is full (delay, histories).
    passes : int
        Passes over the record.

    Raises
    ------
    InputError
        When every channel of r is constant (persistently exciting of order 1 only, fewer than d0 > 1), the record
        is not longer than
        ``memory``, passes < 1, or passes × N exceeds :data:`greybox.limits.MAX_PASS_SAMPLES`.
    """
    r = np.atleast_2d(r)
    N = r.shape[1]
    if isinstance(passes, bool) or int(passes) != passes or passes < 1:
        raise InputError(f"passes must be a whole number of at least 1, got {passes!r}")
    check_cap(N * int(passes), MAX_PASS_SAMPLES, "passes × record length")
    if N <= memory:
        raise InputError(f"the record has {N} samples, not more than the predictor's memory of {memory} (delay and "
                         "histories): nothing would be identified")
    if d0 > 1 and np.all(np.ptp(r, axis=1) == 0):
        names = "r" if r.shape[0] == 1 else ", ".join(f"r{i + 1}" for i in range(r.shape[0]))
        raise InputError(f"column {names} is constant ({shorten(r[:, 0].tolist())}) over all {N} samples: no "
                         f"excitation (persistently exciting of order 1, and d0 = {d0} parameters need more)")


def pinv_step(J, step_gamma, rcond: float):
    """J⁺ · step_gamma in CasADi, J's columns scaled to unit norm first.

    The tiny regularisation δ (rank deficiency → least-norm step) then does not depend on the parameters' units:
    J⁺ ≈ D⁻¹ (JsᵀJs + δI)⁻¹ Jsᵀ, Js = J D⁻¹.

    Parameters
    ----------
    J : casadi.SX or casadi.MX
        Γ'θ, dim Γ × d0.
    step_gamma : casadi.SX or casadi.MX
        The step in Γ, dim Γ × 1.
    rcond : float
        The regularisation δ.

    Returns
    -------
    casadi.SX or casadi.MX
        The step in θ̂, d0 × 1.
    """
    col = ca.sqrt(ca.sum1(J * J)).T + 1e-300
    Js = J / ca.repmat(col.T, J.shape[0], 1)
    return ca.solve(ca.mtimes(Js.T, Js) + rcond * ca.DM.eye(J.shape[1]), ca.mtimes(Js.T, step_gamma)) / col


@dataclass(frozen=True)
class StepContext:
    """The symbolic quantities of one predictor step that an adaptation law reads (see the module docstring)."""

    theta: object  # θ̂(k)
    gamma: object  # Γ(θ̂(k))
    J: object  # Γ'θ(θ̂(k))
    phi: object  # φ(k)
    eps_prior: object  # ε°(k+1)
    lam: object  # the schedule's scalar state λ1(k)
    blocks: dict  # the law's own state blocks, by name
    n: int
    d: int
    d0: int
    ny: int
    nu: int
    R: np.ndarray
    S: np.ndarray


class AdaptationLaw:
    """One parameter-adaptation law of the CLOE predictor: its state blocks, its update and its initial state.

    Subclasses set ``name`` and override :meth:`blocks`, :meth:`update` and, when they carry state,
    :meth:`initial_blocks`.
    """

    name = ""

    def blocks(self, n: int, d0: int, ny: int, nu: int) -> dict[str, int]:
        """Sizes of the law's own state blocks (none by default)."""
        return {}

    def initial_blocks(self, n: int, d0: int, ny: int, nu: int) -> dict[str, np.ndarray]:
        """Initial values of the law's state blocks (zeros by default)."""
        return {}

    def initial_lambda(self) -> float:
        """λ1(0), the schedule's scalar state (unused by the gradient laws)."""
        return 1.0

    @property
    def lambda2_max(self) -> float:
        """max_k λ2(k), the level of the SPR condition S/P − λ2/2 (2.32): λ2 = 1 in every schedule here (λ2 = λ1 ≤ 1
        for constant trace); the gradient laws are checked at the same level."""
        return 1.0

    def update(self, c: StepContext) -> tuple[object, object, dict]:
        """θ̂(k+1), λ1(k+1) and the law's next state blocks, symbolically."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        """The law's name and gains, for reports."""
        return {"algorithm": self.name}


@dataclass(frozen=True)
class RLS2(AdaptationLaw):
    """RLS-2 (2.29) with gain schedule ``schedule`` (one of :data:`SCHEDULES`), F(0) = f0·I.

    Parameters
    ----------
    schedule : str
        ``decreasing``, ``constant``, ``variable`` or ``constant_trace``.
    f0 : float
        F(0) = f0·I.
    lambda1 : float
        λ1 (constant forgetting) or λ1(0) (variable forgetting), in (0, 1].
    lambda0 : float
        The variable-forgetting rate λ0, in (0, 1].
    guard : float
        α_F of the guard F(k)⁻¹ > α_F F(0)⁻¹.
    rcond : float
        Regularisation of J⁺.

    Raises
    ------
    InputError
        When a gain is out of range or the schedule is unknown.
    """

    schedule: str = "variable"
    f0: float = 1000.0
    lambda1: float = 0.95
    lambda0: float = 0.99
    guard: float = 1e-6
    rcond: float = 1e-8
    name = "rls2"

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise InputError(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        _positive("f0", self.f0)
        _unit_interval("lambda1", self.lambda1)
        _unit_interval("lambda0", self.lambda0)

    def blocks(self, n: int, d0: int, ny: int, nu: int) -> dict[str, int]:
        return {"F": (2 * n) ** 2}

    def initial_blocks(self, n: int, d0: int, ny: int, nu: int) -> dict[str, np.ndarray]:
        return {"F": (self.f0 * np.eye(2 * n)).ravel(order="F")}

    def initial_lambda(self) -> float:
        return self.lambda1

    def update(self, c: StepContext) -> tuple[object, object, dict]:
        n, phi = c.n, c.phi
        F = ca.reshape(c.blocks["F"], 2 * n, 2 * n)
        Fphi = ca.mtimes(F, phi)
        denom_unit = 1 + ca.dot(phi, Fphi)
        if self.schedule == "constant_trace":
            # tr F(k+1) = (1/λ1)(tr F − ‖Fφ‖²/(1 + φᵀFφ)) = tr F(0) for λ2 = λ1 (α = 1)
            lam1 = (ca.trace(F) - ca.sumsqr(Fphi) / denom_unit) / (self.f0 * 2 * n)
            lam2 = lam1
        else:
            lam1 = {"decreasing": ca.DM(1.0), "constant": ca.DM(self.lambda1)}.get(self.schedule, c.lam)
            lam2 = ca.DM(1.0)
        F_new = (F - ca.mtimes(Fphi, Fphi.T) / (lam1 / lam2 + ca.dot(phi, Fphi))) / lam1
        # guard F(k)⁻¹ > α_F F(0)⁻¹: where λmax would pass f0/α_F, stop forgetting (λ1 = 1)
        F_plain = F - ca.mtimes(Fphi, Fphi.T) / denom_unit
        F_new = ca.if_else(ca.trace(F_new) > self.f0 / self.guard, F_plain, F_new)
        theta_new = c.theta + pinv_step(c.J, ca.mtimes(F_new, phi) * c.eps_prior, self.rcond)
        lam_next = self.lambda0 * c.lam + 1 - self.lambda0 if self.schedule == "variable" else c.lam
        return theta_new, lam_next, {"F": ca.vec(F_new)}

    def to_dict(self) -> dict:
        return {"algorithm": self.name, "schedule": self.schedule, "f0": self.f0, "lambda1": self.lambda1,
                "lambda0": self.lambda0}


@dataclass(frozen=True)
class IGM1(AdaptationLaw):
    """IGM-1: θ̂(k+1) = θ̂(k) + α Jᵀφ(k) ε°(k+1) (not normalised: it needs α‖Jᵀφ‖² < 2).

    Parameters
    ----------
    alpha : float
        The gain α > 0.

    Raises
    ------
    InputError
        When α is not positive.
    """

    alpha: float = 0.01
    name = "igm1"

    def __post_init__(self) -> None:
        _positive("alpha", self.alpha)

    def _gain(self, g) -> object:
        return self.alpha

    def _direction(self, c: StepContext) -> object:
        return ca.mtimes(c.J.T, c.phi)

    def update(self, c: StepContext) -> tuple[object, object, dict]:
        g = self._direction(c)
        return c.theta + self._gain(g) * g * c.eps_prior, c.lam, self._next_blocks(c)

    def _next_blocks(self, c: StepContext) -> dict:
        return {}

    def to_dict(self) -> dict:
        return {"algorithm": self.name, "alpha": self.alpha}


@dataclass(frozen=True)
class IGM2(IGM1):
    """IGM-2: θ̂(k+1) = θ̂(k) + α Jᵀφ(k) ε°(k+1) / (1 + α ‖Jᵀφ(k)‖²), the normalised form of IGM-1.

    Parameters
    ----------
    alpha : float
        The gain α > 0.

    Raises
    ------
    InputError
        When α is not positive.
    """

    alpha: float = 0.5
    name = "igm2"

    def _gain(self, g) -> object:
        return self.alpha / (1 + self.alpha * ca.sumsqr(g))


@dataclass(frozen=True)
class GM2(IGM2):
    """GM-2 (2.26): the full gradient Jᵀφ + (∂φᵀ/∂θ̂) Γ, with the predictor's sensitivities ∂ŷ/∂θ̂ and ∂û/∂θ̂
    propagated through its closed loop; normalised as IGM-2.

    Parameters
    ----------
    alpha : float
        The gain α > 0.

    Raises
    ------
    InputError
        When α is not positive.
    """

    alpha: float = 0.5
    name = "gm2"

    def blocks(self, n: int, d0: int, ny: int, nu: int) -> dict[str, int]:
        return {"dy": ny * d0, "du": nu * d0}

    def _sensitivities(self, c: StepContext):
        dy = ca.reshape(c.blocks["dy"], c.ny, c.d0)
        du = ca.reshape(c.blocks["du"], c.nu, c.d0)
        return dy, du, ca.vertcat(-dy[:c.n, :], du[c.d:c.d + c.n, :])  # ∂φ/∂θ̂, 2n × d0

    def _direction(self, c: StepContext) -> object:
        return ca.mtimes(c.J.T, c.phi) + ca.mtimes(self._sensitivities(c)[2].T, c.gamma)

    def _next_blocks(self, c: StepContext) -> dict:
        # forward AD of the predictor's own recursion at fixed θ: ŷ(k+1) = Γ(θ)ᵀφ(k), û from the controller
        dy, du, dphi = self._sensitivities(c)
        dy_post = ca.jacobian(ca.dot(c.gamma, c.phi), c.theta) + ca.mtimes(c.gamma.T, dphi)  # 1 × d0
        dyh = ca.vertcat(dy_post, dy[:-1, :])
        du_new = -(sum(c.R[i] * dyh[i, :] for i in range(c.R.size))
                   + sum(c.S[i] * du[i - 1, :] for i in range(1, c.S.size))) / c.S[0]
        duh = ca.vertcat(du_new, du[:-1, :])
        return {"dy": ca.vec(dyh), "du": ca.vec(duh)}


ALGORITHMS = {"rls2": RLS2, "igm1": IGM1, "igm2": IGM2, "gm2": GM2}


@dataclass(frozen=True)
class PAASettings:
    """Algorithm name and gains in one value, as a command line or a config file gives them; :meth:`law` builds the
    strategy object.

    Documented, stable defaults: RLS-2 with variable forgetting (λ1(0) = 0.95, λ0 = 0.99), f0 = 1000, α_F = 1e-6;
    IGM-2 and GM-2 with α = 0.5 (normalised); IGM-1 with α = 0.01 (not normalised: it needs α‖Jᵀφ‖² < 2, which 0.01
    keeps for signals of order one).

    Parameters
    ----------
    algorithm : str
        One of :data:`ALGORITHMS`.
    schedule, f0, lambda1, lambda0, guard, rcond : see :class:`RLS2`.
    alpha : float, optional
        The gradient gain; None for the algorithm's default.

    Raises
    ------
    InputError
        When the algorithm is unknown or a gain is out of range; the message names the setting.
    """

    algorithm: str = "rls2"
    schedule: str = "variable"
    f0: float = 1000.0
    lambda1: float = 0.95
    lambda0: float = 0.99
    alpha: float | None = None
    guard: float = 1e-6
    rcond: float = 1e-8

    def __post_init__(self) -> None:
        if not isinstance(self.algorithm, str) or self.algorithm not in ALGORITHMS:
            raise InputError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        RLS2(schedule=self.schedule, f0=self.f0, lambda1=self.lambda1, lambda0=self.lambda0)  # validates the gains
        if self.alpha is not None:
            _positive("alpha", self.alpha)
        self.law()

    def law(self) -> AdaptationLaw:
        """The adaptation law these settings describe."""
        if self.algorithm == "rls2":
            return RLS2(schedule=self.schedule, f0=self.f0, lambda1=self.lambda1, lambda0=self.lambda0,
                        guard=self.guard, rcond=self.rcond)
        cls = ALGORITHMS[self.algorithm]
        return cls() if self.alpha is None else cls(alpha=self.alpha)


@dataclass
class PAAResult:
    """The outcome of a recursive identification run.

    Attributes
    ----------
    algorithm : str
        The adaptation law's name.
    theta : numpy.ndarray
        The final θ̂.
    gamma : numpy.ndarray
        Γ(θ̂).
    samples, passes : int
        Record length and passes over it.
    eps_prior : numpy.ndarray or None
        ε°(k) over all passes (with ``history=True``).
    theta_history : numpy.ndarray or None
        θ̂(k), one row per sample (with ``history=True``).
    distance : numpy.ndarray or None
        ‖θ̂(k) − θ‖ when the true θ was given.
    final_eps_rms : float
        rms of ε° over the last 10 % of the record (the last chunk without histories).
    status : str
        "converged" (a divergence raises instead).
    warnings : list of str
        Notes of the run.
    """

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
        self._build()

    @property
    def algorithm(self) -> str:
        """The adaptation law's name."""
        return self.law.name

    # -- the symbolic step ------------------------------------------------------------------------------------------
    def _layout(self) -> tuple[dict[str, tuple[int, int]], int]:
        sizes = {"theta": self.d0, "lam": 1, "yh": self.ny, "uh": self.nu, "rh": self.nr,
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
        x_next = ca.vertcat(theta_new, lam_next, yh_new, uh_new, rh_new, *(own_next[key] for key in own))
        step = ca.Function("cloe_step", [x, z], [x_next, ca.vertcat(eps_prior, eps_post, theta_new)], ["x", "z"],
                           ["x_next", "out"])
        self.step = compiled(step, optimize="-O3") if self._expandable() else step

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

    def initial_state(self, theta0=None) -> np.ndarray:
        """The step's state at k = 0: θ̂(0) (the model's values by default), λ1(0), empty histories, the law's own
        initial blocks."""
        x = np.zeros(self._size)
        lo, hi = self._offsets["theta"]
        x[lo:hi] = self.model.parameters.theta() if theta0 is None else np.asarray(theta0, dtype=float)
        for key, value in self.law.initial_blocks(self.n, self.d0, self.ny, self.nu).items():
            lo, hi = self._offsets[key]
            x[lo:hi] = value
        x[self._offsets["lam"][0]] = self.law.initial_lambda()
        return x

    def run(self, r, y, *, theta0=None, passes: int = 1, history: bool = True, theta_true=None,
            chunk: int = 8192, progress=None) -> PAAResult:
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
        check_record(r, self.d0, predictor_memory(self.n, self.d, self.R, self.S), passes)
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
                        raise ComputationError(f"{self.algorithm}: θ̂ diverged at sample {k} (non-finite or "
                                               "exploding); try a smaller gain (alpha, f0) or more forgetting control")
                    eps_hist.append(O[0])
                    theta_hist.append(thetas.T)
                last_chunk = O
                x = x_last.copy()
                if not self._in_Ds(theta_last):
                    outside += 1
                    if outside >= OUTSIDE_DS_CHUNKS:
                        raise ComputationError(
                            f"{self.algorithm}: the estimated closed loop has stayed outside D_s (unstable) "
                            f"for {outside} checks up to sample {p * N + end}; try a smaller gain")
                else:
                    outside = 0
                done += m
                if progress is not None:
                    progress(done, total)
            if not self._in_Ds(x[lo:hi]):
                raise ComputationError(f"{self.algorithm}: the estimated closed loop left D_s (unstable) by "
                                       f"the end of pass {p + 1} (sample {done}); try a smaller gain")
        theta = x[lo:hi]
        eps = np.concatenate(eps_hist) if history else None
        thist = np.vstack(theta_hist) if history else None
        distance = None
        if theta_true is not None and thist is not None:
            distance = np.linalg.norm(thist - np.asarray(theta_true, float)[None, :], axis=1)
        # final ε° rms: over the last 10 % of the record with histories, over the last chunk without
        last = np.concatenate(eps_hist)[-max(N // 10, 1):] if history else np.array(last_chunk[0, :]).ravel()
        return PAAResult(algorithm=self.algorithm, theta=theta, gamma=self.model.gamma(theta), samples=N,
                         passes=passes, eps_prior=eps, theta_history=thist, distance=distance,
                         final_eps_rms=float(np.sqrt(np.mean(last**2))))


def run_numpy(identifier: ClosedLoopIdentifier, r: ArrayLike, y: ArrayLike, *,
              theta0: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Plain per-sample numpy loop of RLS-2, IGM-1 and IGM-2 (Γ and Γ'θ from the model's CasADi Function, called
    per sample): the reference for tests and the benchmark baseline.

    Parameters
    ----------
    identifier : ClosedLoopIdentifier
        The model, controller and law to reproduce.
    r, y : array_like
        The record.
    theta0 : array_like, optional
        θ̂(0).

    Returns
    -------
    thetas : numpy.ndarray
        θ̂(k), one row per sample.
    eps : numpy.ndarray
        ε°(k).

    Raises
    ------
    InputError
        For GM-2, which it does not cover.
    """
    ident = identifier
    s = ident.law
    if s.name not in ("rls2", "igm1", "igm2"):
        raise InputError("run_numpy covers rls2, igm1 and igm2")
    f = ident.model.gamma_function(jacobian=True)
    n, d, d0 = ident.n, ident.d, ident.d0
    theta = ident.model.parameters.theta() if theta0 is None else np.asarray(theta0, dtype=float).copy()
    F = s.f0 * np.eye(2 * n) if s.name == "rls2" else None
    lam = s.initial_lambda()
    yh, uh, rh = np.zeros(ident.ny), np.zeros(ident.nu), np.zeros(ident.nr)
    thetas, eps = np.empty((len(r), d0)), np.empty(len(r))
    for k in range(len(r)):
        g, J = (np.array(v) for v in f(theta))
        g = g.ravel()
        phi = np.concatenate([-yh[:n], uh[d : d + n]])
        e0 = y[k] - g @ phi
        if s.name == "rls2":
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
            gain = s.alpha if s.name == "igm1" else s.alpha / (1 + s.alpha * grad @ grad)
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

"""The adaptation laws of the CLOE predictor (2.26)–(2.29), their registry and the settings that name one.

Each law is one frozen dataclass whose fields are its settings (gains, schedule) with their defaults, registered under
its ``name`` in :data:`LAWS` (the :func:`register_law` decorator, or one entry ``LAWS[name] = cls``). Everything that
lists the laws reads the registry: :class:`PAASettings` (which settings a law takes, their defaults and their
validation), the command line's ``--algorithm`` choices and the help of its gain flags, :func:`~.identifier.gain_bound`
(:meth:`AdaptationLaw.stable_gain`) and the numpy reference :func:`~.reference.run_numpy`
(:meth:`AdaptationLaw.reference_update`). A new law is one class and one registry entry.

The symbolic pieces the laws' steps share with the MIMO law are in :mod:`greybox.fitting.symbolic_steps`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from greybox.errors import InputError

from .symbolic_steps import exceeds_guard, pinv_step

__all__ = ["AdaptationLaw", "StepContext", "RLS2", "IGM1", "IGM2", "GM2", "GM2N", "LAWS", "ALGORITHMS", "DEFAULT_LAW",
           "register_law", "PAASettings", "SCHEDULES"]

SCHEDULES = ("decreasing", "constant", "variable", "constant_trace")
DEFAULT_LAW = "rls2"  # its settings also configure the MIMO law (2.30), the RLS form


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value > 0 and math.isfinite(value)):
        raise InputError(f"{name} must be a positive number, got {value!r}")
    return float(value)


def _non_negative(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value >= 0 and math.isfinite(value)):
        raise InputError(f"{name} must be a non-negative number, got {value!r}")
    return float(value)


def _lambda2(value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 2:
        raise InputError(f"lambda2 must be in [0, 2), got {value!r}")
    return float(value)


def _unit_interval(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 1:
        raise InputError(f"{name} must be in (0, 1], got {value!r}")
    return float(value)


@dataclass(frozen=True)
class StepContext:
    """The quantities of one predictor step that an adaptation law reads (see :mod:`greybox.fitting.paa`): symbolic
    in :meth:`AdaptationLaw.update`, numpy arrays in :meth:`AdaptationLaw.reference_update`."""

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
    """One parameter-adaptation law of the CLOE predictor: its settings, state blocks, update and initial state, and
    the same update in numpy for the reference :func:`~greybox.fitting.reference.run_numpy`.

    A law is a frozen dataclass: its fields are its settings with their defaults (checked in ``__post_init__``; a
    field with ``metadata={"report": False}`` is left out of :meth:`to_dict`). Subclasses set ``name``, override
    :meth:`update` and :meth:`reference_update` and, when they carry state, :meth:`blocks` and :meth:`initial_blocks`,
    and are registered in :data:`LAWS` (:func:`register_law`).
    """

    name = ""

    @classmethod
    def settings(cls) -> dict[str, object]:
        """The law's settings and their defaults, in declaration order."""
        return {f.name: f.default for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else {}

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

    def reference_update(self, c: StepContext) -> tuple[np.ndarray, float, dict]:
        """The same as :meth:`update` in numpy (``c`` holds arrays; the blocks are flat, column-major), written from
        the equations independently of :meth:`update`: the reference of the tests."""
        raise NotImplementedError(f"{self.name} has no numpy reference")

    def stable_gain(self, Phi: np.ndarray, grad2: np.ndarray) -> tuple[str, float, float] | None:
        """For a law not normalised by its gradient: its gain's name and value and the one-sample stable-gain
        estimate from the measured regressors Phi (N × 2n) and ‖Γ'θᵀφ(k)‖² (grad2, N) (see
        :func:`~greybox.fitting.identifier.gain_bound`); None for the others."""
        return None

    def to_dict(self) -> dict:
        """The law's name and settings, for reports."""
        shown = [f.name for f in dataclasses.fields(self) if f.metadata.get("report", True)] \
            if dataclasses.is_dataclass(self) else []
        return {"algorithm": self.name, **{key: getattr(self, key) for key in shown}}


LAWS: dict[str, type[AdaptationLaw]] = {}
ALGORITHMS = LAWS  # the name this registry had before: the same dict


def register_law(law: type[AdaptationLaw]) -> type[AdaptationLaw]:
    """Register an adaptation law under its ``name`` (a class decorator; ``LAWS[name] = law`` does the same).

    Parameters
    ----------
    law : type
        A frozen dataclass subclassing :class:`AdaptationLaw`, whose ``name`` is a lower-case identifier not yet taken.

    Returns
    -------
    type
        ``law``, unchanged.

    Raises
    ------
    TypeError
        When ``law`` is not a dataclass subclassing :class:`AdaptationLaw`.
    ValueError
        When its name is not a lower-case identifier or another law has it.
    """
    if not (isinstance(law, type) and issubclass(law, AdaptationLaw) and dataclasses.is_dataclass(law)):
        raise TypeError(f"register_law takes a dataclass subclassing AdaptationLaw, got {law!r}")
    if not (isinstance(law.name, str) and law.name.isidentifier() and law.name == law.name.lower()):
        raise ValueError(f"an adaptation law's name must be a lower-case identifier, got {law.name!r}")
    if LAWS.get(law.name, law) is not law:
        raise ValueError(f"an adaptation law named {law.name!r} is registered already ({LAWS[law.name].__name__})")
    LAWS[law.name] = law
    return law


@register_law
@dataclass(frozen=True)
class RLS2(AdaptationLaw):
    """RLS-2 (2.29) with gain schedule ``schedule`` (one of :data:`SCHEDULES`), F(0) = f0·I.

    F(k+1) = (1/λ1(k)) [F(k) − F(k)φφᵀF(k) / (λ1(k)/λ2(k) + φᵀF(k)φ)], written as
    F(k+1) = (1/λ1)[F − λ2 FφφᵀF / (λ1 + λ2 φᵀFφ)] so that λ2 = 0 (a fixed F up to forgetting) is allowed.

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
    lambda2 : float
        λ2, in [0, 2) (the seed's range); ignored by ``constant_trace``, where λ2(k) = λ1(k).
    guard : float
        α of the guard F(k)⁻¹ > αF(0)⁻¹ of (2.30): λmax(F(k)) stays below f0/α (:func:`exceeds_guard`); where the
        update with forgetting would reach it, that sample's update is made with λ1 = 1.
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
    lambda2: float = 1.0
    guard: float = dataclasses.field(default=1e-6, metadata={"report": False})
    rcond: float = dataclasses.field(default=1e-8, metadata={"report": False})
    name = "rls2"

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise InputError(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        _positive("f0", self.f0)
        _unit_interval("lambda1", self.lambda1)
        _unit_interval("lambda0", self.lambda0)
        _lambda2(self.lambda2)
        _positive("guard", self.guard)

    @property
    def lambda2_max(self) -> float:
        """max_k λ2(k): λ2, or 1 for constant trace (λ2(k) = λ1(k) ≤ 1)."""
        return 1.0 if self.schedule == "constant_trace" else self.lambda2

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
        pFp = ca.dot(phi, Fphi)
        if self.schedule == "constant_trace":
            # tr F(k+1) = (1/λ1)(tr F − ‖Fφ‖²/(1 + φᵀFφ)) = tr F(0) for λ2 = λ1
            lam1 = (ca.trace(F) - ca.sumsqr(Fphi) / (1 + pFp)) / (self.f0 * 2 * n)
            lam2 = lam1
        else:
            lam1 = {"decreasing": ca.DM(1.0), "constant": ca.DM(self.lambda1)}.get(self.schedule, c.lam)
            lam2 = ca.DM(self.lambda2)
        # F(k+1) = [F − λ2 FφφᵀF/(λ1 + λ2 φᵀFφ)]/λ1, and the guard's F − λ2 FφφᵀF/(1 + λ2 φᵀFφ): F stays symmetric,
        # so each is built from its upper triangle (mirrored), with one division per matrix instead of one per entry
        m = 2 * n
        # (CasADi rewrites x·(1/y) as x/y, one division per entry again; a numerator other than 1 keeps the
        # reciprocals computed once, and 2/(2y) = 1/y exactly in floating point)
        gain_new, inv_lam1 = 2 * lam2 / (2 * (lam1 + lam2 * pFp)), 2 / (2 * lam1)
        gain_plain = 2 * lam2 / (2 * (1 + lam2 * pFp))
        upper = [(i, j) for j in range(m) for i in range(j + 1)]
        new = {(i, j): (F[i, j] - gain_new * Fphi[i] * Fphi[j]) * inv_lam1 for i, j in upper}
        plain = {(i, j): F[i, j] - gain_plain * Fphi[i] * Fphi[j] for i, j in upper}
        # guard F(k)⁻¹ > αF(0)⁻¹, i.e. λmax(F(k+1)) < f0/α: where the new F would break it, stop forgetting (λ1 = 1)
        guarded = exceeds_guard(lambda i, j: new[i, j], m, self.f0 / self.guard)
        chosen = {key: ca.if_else(guarded, plain[key], new[key]) for key in upper}
        F_new = ca.vertcat(*[ca.horzcat(*[chosen[min(i, j), max(i, j)] for j in range(m)]) for i in range(m)])
        theta_new = c.theta + pinv_step(c.J, ca.mtimes(F_new, phi) * c.eps_prior, self.rcond)
        lam_next = self.lambda0 * c.lam + 1 - self.lambda0 if self.schedule == "variable" else c.lam
        return theta_new, lam_next, {"F": ca.vec(F_new)}

    def reference_update(self, c: StepContext) -> tuple[np.ndarray, float, dict]:
        m = 2 * c.n
        F, phi = c.blocks["F"].reshape(m, m, order="F"), c.phi
        Fphi = F @ phi
        if self.schedule == "constant_trace":
            lam1 = (np.trace(F) - Fphi @ Fphi / (1 + phi @ Fphi)) / (self.f0 * m)
            lam2 = lam1
        else:
            lam1 = {"decreasing": 1.0, "constant": self.lambda1}.get(self.schedule, c.lam)
            lam2 = self.lambda2
        # (2.29): F(k+1) = [F − FφφᵀF / (λ1/λ2 + φᵀFφ)] / λ1
        F_new = (F - np.outer(Fphi, Fphi) / (lam1 / lam2 + phi @ Fphi)) / lam1 if lam2 > 0 else F / lam1
        if np.linalg.eigvalsh(F_new)[-1] >= self.f0 / self.guard:  # the guard F(k+1)⁻¹ > αF(0)⁻¹
            F_new = F - lam2 * np.outer(Fphi, Fphi) / (1 + lam2 * phi @ Fphi)
        col = np.sqrt(np.sum(c.J * c.J, axis=0)) + 1e-300
        Js = c.J / col
        step = np.linalg.solve(Js.T @ Js + self.rcond * np.eye(c.d0), Js.T @ (F_new @ phi * c.eps_prior)) / col
        lam_next = self.lambda0 * c.lam + 1 - self.lambda0 if self.schedule == "variable" else c.lam
        return c.theta + step, lam_next, {"F": F_new.ravel(order="F")}


class _Gradient(AdaptationLaw):
    """The gradient laws: θ̂(k+1) = θ̂(k) + gain(k) · g(k) · ε°(k+1), with a direction g and a scalar gain."""

    def direction(self, c: StepContext) -> object:
        """g(k) = Γ'θᵀ φ(k) (the integral-gradient direction)."""
        return ca.mtimes(c.J.T, c.phi)

    def gain(self, c: StepContext, g) -> object:
        """The scalar step size of this sample."""
        raise NotImplementedError

    def update(self, c: StepContext) -> tuple[object, object, dict]:
        g = self.direction(c)
        return c.theta + self.gain(c, g) * g * c.eps_prior, c.lam, self.next_blocks(c)

    def next_blocks(self, c: StepContext) -> dict:
        """The law's next state blocks (none)."""
        return {}

    # the same in numpy, for the reference
    def reference_direction(self, c: StepContext) -> np.ndarray:
        """g(k) = Γ'θᵀ φ(k), in numpy."""
        return c.J.T @ c.phi

    def reference_gain(self, c: StepContext, g: np.ndarray) -> float:
        """The scalar step size, in numpy."""
        raise NotImplementedError(f"{self.name} has no numpy reference")

    def reference_next_blocks(self, c: StepContext) -> dict:
        """The next state blocks (none), in numpy."""
        return {}

    def reference_update(self, c: StepContext) -> tuple[np.ndarray, float, dict]:
        g = self.reference_direction(c)
        return c.theta + self.reference_gain(c, g) * g * c.eps_prior, c.lam, self.reference_next_blocks(c)


@register_law
@dataclass(frozen=True)
class IGM1(_Gradient):
    """IGM-1 (2.27): θ̂(k+1) = θ̂(k) + α1 Γ'θᵀφ(k) ε°(k+1) / (1 + α2 φᵀ(k)φ(k)).

    The step is normalised by the regressor, not by the gradient: it is stable (a posteriori error smaller than the a
    priori one, linear Γ) when α1 ‖Γ'θᵀφ‖² / (1 + α2 ‖φ‖²) < 2 at every sample, which holds for any φ when
    α1 σ²max(Γ'θ) < 2 α2 (:func:`gain_bound` computes both from the data).

    Parameters
    ----------
    alpha1, alpha2 : float
        The gains α1 > 0 and α2 ≥ 0.

    Raises
    ------
    InputError
        When a gain is out of range.
    """

    alpha1: float = 0.05
    alpha2: float = 1.0
    name = "igm1"

    def __post_init__(self) -> None:
        _positive("alpha1", self.alpha1)
        _non_negative("alpha2", self.alpha2)

    def gain(self, c: StepContext, g) -> object:
        return self.alpha1 / (1 + self.alpha2 * ca.sumsqr(c.phi))

    def reference_gain(self, c: StepContext, g: np.ndarray) -> float:
        return self.alpha1 / (1 + self.alpha2 * c.phi @ c.phi)  # (2.27)

    def stable_gain(self, Phi: np.ndarray, grad2: np.ndarray) -> tuple[str, float, float]:
        """α1 < 2 min_k (1 + α2‖φ‖²) / ‖Γ'θᵀφ‖²."""
        ratio = (1 + self.alpha2 * np.sum(Phi**2, axis=1)) / np.maximum(grad2, 1e-300)
        return "alpha1", self.alpha1, float(2 * np.min(ratio))


@register_law
@dataclass(frozen=True)
class IGM2(_Gradient):
    """IGM-2 (2.28): θ̂(k+1) = θ̂(k) + α1 Γ'θᵀφ ε°(k+1) / (1 + α1 φᵀΓ'θΓ'θᵀφ), IGM-1 normalised by its own gradient
    (stable for any α1 > 0 in the linear case: ε(k+1) = ε°(k+1) / (1 + α1‖Γ'θᵀφ‖²)).

    Parameters
    ----------
    alpha1 : float
        The gain α1 > 0.

    Raises
    ------
    InputError
        When α1 is not positive.
    """

    alpha1: float = 0.01
    name = "igm2"

    def __post_init__(self) -> None:
        _positive("alpha1", self.alpha1)

    def gain(self, c: StepContext, g) -> object:
        return self.alpha1 / (1 + self.alpha1 * ca.sumsqr(g))

    def reference_gain(self, c: StepContext, g: np.ndarray) -> float:
        return self.alpha1 / (1 + self.alpha1 * g @ g)  # (2.28)


class _FullGradient(_Gradient):
    """GM-2's direction g = Γ'θᵀφ(k) + (∂φ(k)ᵀ/∂θ̂) Γ, with ∂φ/∂θ̂ (the sensitivities ∂ŷ/∂θ̂ and ∂û/∂θ̂) propagated
    through the predictor's own closed loop by forward AD."""

    def blocks(self, n: int, d0: int, ny: int, nu: int) -> dict[str, int]:
        return {"dy": ny * d0, "du": nu * d0}

    def _sensitivities(self, c: StepContext):
        dy = ca.reshape(c.blocks["dy"], c.ny, c.d0)
        du = ca.reshape(c.blocks["du"], c.nu, c.d0)
        return dy, du, ca.vertcat(-dy[:c.n, :], du[c.d:c.d + c.n, :])  # ∂φ/∂θ̂, 2n × d0

    def direction(self, c: StepContext) -> object:
        return ca.mtimes(c.J.T, c.phi) + ca.mtimes(self._sensitivities(c)[2].T, c.gamma)

    def next_blocks(self, c: StepContext) -> dict:
        # forward AD of the predictor's own recursion at fixed θ: ŷ(k+1) = Γ(θ)ᵀφ(k), û from the controller
        dy, du, dphi = self._sensitivities(c)
        dy_post = ca.mtimes(c.phi.T, c.J) + ca.mtimes(c.gamma.T, dphi)  # 1 × d0
        dyh = ca.vertcat(dy_post, dy[:-1, :])
        du_new = -(sum(c.R[i] * dyh[i, :] for i in range(c.R.size))
                   + sum(c.S[i] * du[i - 1, :] for i in range(1, c.S.size))) / c.S[0]
        duh = ca.vertcat(du_new, du[:-1, :])
        return {"dy": ca.vec(dyh), "du": ca.vec(duh)}

    def _reference_sensitivities(self, c: StepContext):
        dyh = c.blocks["dy"].reshape(c.ny, c.d0, order="F")
        duh = c.blocks["du"].reshape(c.nu, c.d0, order="F")
        return dyh, duh, np.vstack([-dyh[:c.n], duh[c.d : c.d + c.n]])

    def reference_direction(self, c: StepContext) -> np.ndarray:
        return c.J.T @ c.phi + self._reference_sensitivities(c)[2].T @ c.gamma  # Γ'θᵀφ + ∂φᵀ/∂θ̂ Γ

    def reference_next_blocks(self, c: StepContext) -> dict:
        # the sensitivity of the a posteriori prediction at fixed θ, then of the predictor's û
        dyh, duh, dphi = self._reference_sensitivities(c)
        dyh = np.vstack([c.phi @ c.J + c.gamma @ dphi, dyh[:-1]])
        du_new = -(sum(c.R[i] * dyh[i] for i in range(c.R.size))
                   + sum(c.S[i] * duh[i - 1] for i in range(1, c.S.size))) / c.S[0]
        duh = np.vstack([du_new, duh[:-1]])
        return {"dy": dyh.ravel(order="F"), "du": duh.ravel(order="F")}


@register_law
@dataclass(frozen=True)
class GM2(_FullGradient):
    """GM-2 (2.26), as the thesis summary writes it: θ̂(k+1) = θ̂(k) + α (Γ'θᵀφ(k) + ∂φ(k)ᵀ/∂θ̂ Γ) ε°(k+1), not
    normalised.

    ∂φ/∂θ̂ (the sensitivities ∂ŷ/∂θ̂ and ∂û/∂θ̂) is propagated through the predictor's own closed loop by forward AD.
    Not normalised, it is stable only for small α. :func:`gain_bound` gives a one-sample estimate, 2/max_k ‖Γ'θᵀφ‖²
    at θ̂(0), which is not a divergence threshold: on this project's §2.5 record (data/seed_record.csv, from
    θ̂(0) = [0.3, 1, 0, −0.5]) the estimate is 0.093; GM-2 does not diverge at α = 0.01–0.045 and diverges at 0.05
    (sample 62), 0.07 (33) and 0.09 (31); a gain above 1/:data:`GAIN_SAFETY` of the estimate is warned about. The thesis
    summary gives no value of α; the default 0.01 is ours. :class:`GM2N` is the normalised variant.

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
    name = "gm2"

    def __post_init__(self) -> None:
        _positive("alpha", self.alpha)

    def gain(self, c: StepContext, g) -> object:
        return self.alpha

    def reference_gain(self, c: StepContext, g: np.ndarray) -> float:
        return self.alpha  # (2.26)

    def stable_gain(self, Phi: np.ndarray, grad2: np.ndarray) -> tuple[str, float, float]:
        """α < 2 / max_k ‖Γ'θᵀφ‖² (the sensitivity term left out)."""
        top = float(np.max(grad2))
        return "alpha", self.alpha, 2 / top if top > 0 else math.inf


@register_law
@dataclass(frozen=True)
class GM2N(_FullGradient):
    """GM-2 normalised (not in the thesis summary; this project's variant): the full gradient g of :class:`GM2` with
    IGM-2's normalisation, θ̂(k+1) = θ̂(k) + α1 g ε°(k+1) / (1 + α1 ‖g‖²). Named ``gm2n``; ``gm2`` is (2.26).

    Parameters
    ----------
    alpha1 : float
        The gain α1 > 0.

    Raises
    ------
    InputError
        When α1 is not positive.
    """

    alpha1: float = 0.01
    name = "gm2n"
    __post_init__ = IGM2.__post_init__  # IGM-2's gain check and normalisation, on GM-2's direction
    gain = IGM2.gain
    reference_gain = IGM2.reference_gain


@dataclass(frozen=True, init=False)
class PAASettings:
    """Algorithm name and settings in one value, as a command line or a config file gives them; :meth:`law` builds the
    strategy object. Which settings a law takes and their defaults are the fields of its class in :data:`LAWS`; a
    setting that the chosen law does not take is refused (so a typo cannot pass silently), except the settings of
    RLS-2 (:data:`DEFAULT_LAW`), which also configure the MIMO law and are checked whatever the law. A setting given
    as None is the law's default. ``settings.f0`` and the like read a setting (given or default; None for another
    law's gain).

    Defaults (this project's choices; the thesis summary gives no gains): RLS-2 with variable forgetting
    (λ1(0) = 0.95, λ0 = 0.99, λ2 = 1), f0 = 1000, guard α = 1e-6; IGM-1 with α1 = 0.05, α2 = 1; IGM-2 and GM-2N with
    α1 = 0.01; GM-2 (not normalised) with α = 0.01. On this project's §2.5 record (data/seed_record.csv) from
    θ̂(0) = [0.3, 1, 0, −0.5], one pass, every default ends within ‖θ̂ − θ‖ < 0.011 of the θ that generated it, but
    only RLS-2 is "converged" by the verdict (:func:`greybox.fitting.identify.verdict`): the constant-gain laws keep
    θ̂ moving by 1.06–1.37 % over the last quarter (tolerance 1 %), and GM-2 also fails the uncorrelation test
    (docs/identification.md has the table, tests/fitting/test_laws.py checks it). The gradient laws' constant gains
    trade speed for noise: larger gains converge sooner but leave θ̂ jittering.

    Parameters
    ----------
    algorithm : str
        One of :data:`LAWS`.
    **settings
        The law's settings by name: for RLS-2 schedule, f0, lambda1, lambda0, lambda2, guard, rcond (see
        :class:`RLS2`); GM-2's alpha; alpha1, alpha2 of IGM-1, alpha1 of IGM-2 and GM-2N.

    Raises
    ------
    InputError
        When the algorithm is unknown, a gain is out of range or given to a law that has no such gain; the message
        names the setting.
    """

    algorithm: str = DEFAULT_LAW
    given: tuple = ()  # (name, value) of every setting given, in the order given

    def __init__(self, algorithm: str = DEFAULT_LAW, **settings: object) -> None:
        if not isinstance(algorithm, str) or algorithm not in LAWS:
            raise InputError(f"algorithm must be one of {', '.join(LAWS)}, got {algorithm!r}")
        given = {key: value for key, value in settings.items() if value is not None}  # None: the law's default
        own, shared = LAWS[algorithm].settings(), LAWS[DEFAULT_LAW].settings()
        for key in given:
            if key not in own and key not in shared:
                takes = ", ".join(own) or "no setting"
                raise InputError(f"{key} does not apply to {algorithm} (it takes {takes})")
        object.__setattr__(self, "algorithm", algorithm)
        object.__setattr__(self, "given", tuple(given.items()))
        if algorithm != DEFAULT_LAW:  # the shared settings are checked even where the law does not read them
            LAWS[DEFAULT_LAW](**{key: value for key, value in given.items() if key in shared and key not in own})
        self.law()

    def law(self) -> AdaptationLaw:
        """The adaptation law these settings describe."""
        law = LAWS[self.algorithm]
        return law(**{key: value for key, value in self.given if key in law.settings()})

    def __getattr__(self, key: str) -> object:
        # settings.f0 and the like: the value given, else the default of the law (or of the default law) that has it
        state = self.__dict__
        if key.startswith("_") or "algorithm" not in state:
            raise AttributeError(key)
        given = dict(state["given"])
        for law in (LAWS[state["algorithm"]], LAWS[DEFAULT_LAW]):
            if key in law.settings():
                return given.get(key, law.settings()[key])
        if any(key in law.settings() for law in LAWS.values()):
            return None  # another law's gain: not set here
        raise AttributeError(f"PAASettings has no setting {key!r}")

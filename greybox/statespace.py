"""ParametricStateSpace: grey-box state-space models parametrized by physical parameters θ.

Continuous time: ẋ = F(θ)x + G(θ)u, y = C(θ)x + D(θ)u, sampled with period Ts by exact zero-order hold (2.4) or the
first-order approximation (2.5). Discrete time: x(k+1) = A0(θ)x(k) + B0(θ)u(k−d), y(k) = C0(θ)x(k) + D0(θ)u(k−d), the
seed's (2.7), with the input delay d in whole samples.

Transfer-function coefficients Γ(θ) (2.13–2.16) come from the Faddeev–LeVerrier recursion on the sampled matrices and
their Jacobian Γ'θ from CasADi automatic differentiation.

Layout of Γ
-----------
With n states, ny outputs and nu inputs, the plant is q⁻ᵈ B_ij(q⁻¹)/A(q⁻¹) with the common denominator
A(q⁻¹) = det(I − q⁻¹A0) = 1 + a1 q⁻¹ + ... + an q⁻ⁿ and one numerator per output/input pair,
B_ij(q⁻¹) = b_ij,0 + b_ij,1 q⁻¹ + ... + b_ij,n q⁻ⁿ (b_ij,0 = D0_ij, the others from q⁻¹ C0 adj(I − q⁻¹A0) B0 + D0 A).

Γ = [a1..an, B_11, B_12, ..., B_1nu, B_21, ..., B_ny,nu] (pairs in row-major order), where each B_ij block is
[b_ij,1..b_ij,n] when the model is strictly proper (D0 ≡ 0, the seed's case: Γ = [a1..an, b1..bn] for SISO) and
[b_ij,0, b_ij,1..b_ij,n] otherwise. :attr:`ParametricStateSpace.gamma_labels` names every entry.
Γ'θ has one row per entry of Γ and one column per free parameter, in parameter order.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .errors import ComputationError, InputError
from .limits import MAX_DELAY, check_cap
from .parameters import ParameterSet
from .polynomials import faddeev_leverrier, poly_roots
from .sampling import euler, zoh
from .validate import is_real

__all__ = ["ParametricStateSpace", "DiscreteMatrices", "ThetaLike"]

ThetaLike = np.ndarray | Mapping[str, float] | None


@dataclass(frozen=True)
class DiscreteMatrices:
    """Sampled (or discrete) matrices A0, B0, C0, D0 at one θ, as numpy arrays.

    Attributes
    ----------
    A, B, C, D : numpy.ndarray
        A0 (n×n), B0 (n×nu), C0 (ny×n) and D0 (ny×nu).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


class ParametricStateSpace:
    """A grey-box state-space model, SISO or MIMO, continuous or discrete time.

    Parameters
    ----------
    parameters : ParameterSet
        The physical parameters; their values are the default operating point.
    symbols : casadi.SX
        Column of one SX symbol per parameter, in the order of ``parameters``.
    matrices : mapping
        ``{"A", "B", "C", "D"}`` for discrete time or ``{"F", "G", "C", "D"}`` for continuous time: casadi SX
        expressions of ``symbols`` (or numbers). D may be omitted (zero).
    time : {"discrete", "continuous"}
    Ts : float
        Sampling period in seconds (always carried, 1.0 by default for discrete models).
    discretization : {"zoh", "euler"}
        Continuous models only: exact zero-order hold (2.4) or first order (2.5).
    delay : int
        Input delay d in whole samples.
    name : str
        The model's name.
    source : str
        Where the model came from (a file name), for messages.

    Raises
    ------
    InputError
        When the time base, discretization, Ts, delay or the matrices' shapes are not valid.

    Examples
    --------
    >>> import casadi as ca
    >>> from greybox.parameters import Parameter, ParameterSet
    >>> k = ca.SX.sym("k")
    >>> m = ParametricStateSpace(parameters=ParameterSet([Parameter("k", 2.0)]), symbols=k,
    ...                          matrices={"F": -k, "G": 1.0, "C": 1.0}, time="continuous", Ts=0.1)
    >>> m.gamma().round(6)
    array([-0.818731,  0.090635])
    """

    def __init__(
        self,
        *,
        parameters: ParameterSet,
        symbols: ca.SX,
        matrices: Mapping[str, object],
        time: str = "discrete",
        Ts: float = 1.0,
        discretization: str = "zoh",
        delay: int = 0,
        name: str = "",
        source: str = "",
    ):
        if time not in ("discrete", "continuous"):
            raise InputError(f"time must be 'discrete' or 'continuous', got {time!r}")
        if discretization not in ("zoh", "euler"):
            raise InputError(f"discretization must be 'zoh' or 'euler', got {discretization!r}")
        if not is_real(Ts) or Ts <= 0:
            raise InputError(f"Ts must be a positive number of seconds, got {Ts!r}")
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
            raise InputError(f"delay must be a non-negative whole number of samples, got {delay!r}")
        check_cap(int(delay), MAX_DELAY, "delay", cost="delay registers in every compiled step")
        self.parameters = parameters
        self.symbols = ca.SX(symbols)
        if self.symbols.numel() != len(parameters):
            raise InputError(f"{self.symbols.numel()} symbols for {len(parameters)} parameters")
        self.time, self.Ts, self.discretization = time, float(Ts), discretization
        self.delay, self.name, self.source = int(delay), name, source
        keys = ("A", "B", "C", "D") if time == "discrete" else ("F", "G", "C", "D")
        unknown = set(matrices) - set(keys)
        if unknown:
            raise InputError(f"unknown matrices {sorted(unknown)} for a {time} model; expected {', '.join(keys)}")
        missing = [k for k in keys[:3] if k not in matrices]
        if missing:
            raise InputError(f"missing matrices {', '.join(missing)} for a {time} model")
        mats = {k: ca.SX(matrices[k]) for k in keys[:3]}
        n = mats[keys[0]].shape[0]
        nu, ny = mats[keys[1]].shape[1], mats["C"].shape[0]
        mats["D"] = ca.SX(matrices["D"]) if matrices.get("D") is not None else ca.SX.zeros(ny, nu)
        expected = {keys[0]: (n, n), keys[1]: (n, nu), "C": (ny, n), "D": (ny, nu)}
        for key, shape in expected.items():
            if mats[key].shape != shape:
                raise InputError(f"matrix {key} is {mats[key].shape[0]}×{mats[key].shape[1]}, expected {shape[0]}×{shape[1]}")
        if n == 0 or nu == 0 or ny == 0:
            raise InputError("a model needs at least one state, one input and one output")
        self._sx = mats
        self.n_states, self.n_inputs, self.n_outputs = n, nu, ny

    def __reduce__(self):
        """Pickled as its parameters, its matrices (CasADi's serialisation of one SX Function of the symbols) and its
        time base, so that a model can go to worker processes (:mod:`greybox.parallel`); caches are rebuilt there."""
        keys = tuple(self._sx)
        matrices = ca.Function("model_matrices", [self.symbols], [self._sx[k] for k in keys])
        return (_rebuild_model, (self.parameters, matrices.serialize(), keys, self.time, self.Ts, self.discretization,
                                 self.delay, self.name, self.source))

    # -- structure --------------------------------------------------------------------------------------------------
    @property
    def is_siso(self) -> bool:
        """One input and one output.

        """
        return self.n_inputs == 1 and self.n_outputs == 1

    @cached_property
    def strictly_proper(self) -> bool:
        """True when D is structurally zero (every entry the number 0), so that b_ij,0 = 0 is not part of Γ."""
        D = self._sx["D"]
        return all(D[i, j].is_zero() for i in range(D.shape[0]) for j in range(D.shape[1]))

    @property
    def d0(self) -> int:
        """d0, the number of free parameters (the length of θ).

        """
        return self.parameters.d0

    @cached_property
    def gamma_labels(self) -> tuple[str, ...]:
        """The name of every entry of Γ: a1..an, then b1..bn (SISO) or b[i,j]k (MIMO, 1-based i, j)."""
        n = self.n_states
        first = 1 if self.strictly_proper else 0
        labels = [f"a{k}" for k in range(1, n + 1)]
        for i in range(self.n_outputs):
            for j in range(self.n_inputs):
                pair = "" if self.is_siso else f"[{i + 1},{j + 1}]"
                labels += [f"b{pair}{k}" for k in range(first, n + 1)]
        return tuple(labels)

    def symbolic_matrices(self) -> dict[str, ca.SX]:
        """The matrices as given (F, G, C, D or A, B, C, D), as SX expressions of :attr:`symbols`."""
        return dict(self._sx)

    # -- symbolic core ----------------------------------------------------------------------------------------------
    @cached_property
    def _p(self) -> ca.MX:
        return ca.MX.sym("p", len(self.parameters))

    @cached_property
    def _discrete_mx(self) -> tuple[ca.MX, ca.MX, ca.MX, ca.MX]:
        keys = ("A", "B", "C", "D") if self.time == "discrete" else ("F", "G", "C", "D")
        given = ca.Function("matrices", [self.symbols], [self._sx[k] for k in keys], ["p"], list(keys))
        X, Y, C, D = given(self._p)
        if self.time == "discrete":
            return X, Y, C, D
        A0, B0 = (zoh if self.discretization == "zoh" else euler)(X, Y, self.Ts)
        return A0, B0, C, D

    @cached_property
    def _gamma_mx(self) -> ca.MX:
        A0, B0, C0, D0 = self._discrete_mx
        a, b = faddeev_leverrier(A0, B0, C0)
        entries = list(a)
        for i in range(self.n_outputs):
            for j in range(self.n_inputs):
                if not self.strictly_proper:
                    entries.append(D0[i, j])
                # numerator of C0 (qI−A0)⁻¹B0 + D0 in q⁻¹: b_k = (C0 M_k B0)_ij + D0_ij a_k
                entries += [b[k][i, j] + D0[i, j] * a[k] for k in range(self.n_states)]
        return ca.vertcat(*entries)

    @cached_property
    def _f_matrices(self) -> ca.Function:
        return ca.Function("discrete_matrices", [self._p], list(self._discrete_mx), ["p"], ["A0", "B0", "C0", "D0"])

    @cached_property
    def _f_gamma(self) -> ca.Function:
        return ca.Function("gamma", [self._p], [self._gamma_mx], ["p"], ["gamma"])

    @cached_property
    def _f_gamma_jacobian(self) -> ca.Function:
        gamma = self._gamma_mx
        return ca.Function("gamma_jacobian", [self._p], [gamma, ca.jacobian(gamma, self._p)], ["p"], ["gamma", "dgamma_dp"])

    def with_parameters(self, parameters: ParameterSet) -> ParametricStateSpace:
        """The same model with other parameter values, bounds or free set (the symbols and matrices are shared)."""
        if parameters.names != self.parameters.names:
            raise InputError(f"parameters {list(parameters.names)} do not match the model's {list(self.parameters.names)}")
        return ParametricStateSpace(parameters=parameters, symbols=self.symbols, matrices=self._sx, time=self.time,
                                    Ts=self.Ts, discretization=self.discretization, delay=self.delay, name=self.name,
                                    source=self.source)

    def gamma_function(self, *, jacobian: bool = False) -> ca.Function:
        """CasADi Function θ ↦ Γ(θ) (and Γ'θ when ``jacobian``), the fixed parameters held at their current values.

        It accepts symbolic MX arguments too, so Γ(θ) can be embedded in larger graphs (PAA steps, NLPs).
        """
        theta = ca.MX.sym("theta", self.d0)
        p = ca.MX(self.parameters.values())
        idx = self.parameters.free_index
        for k, i in enumerate(idx):
            p[int(i)] = theta[k]
        gamma = self._f_gamma(p)
        outs = [gamma, ca.jacobian(gamma, theta)] if jacobian else [gamma]
        names = ["gamma", "jacobian"] if jacobian else ["gamma"]
        return ca.Function("gamma_theta", [theta], outs, ["theta"], names)

    # -- numeric evaluation -----------------------------------------------------------------------------------------
    def full_parameters(self, theta: ThetaLike = None) -> np.ndarray:
        """The full parameter vector p for θ (a free vector of length d0, a dict by name, or None for the nominal)."""
        return self.parameters.full_vector(theta)

    def discrete_matrices(self, theta: ThetaLike = None) -> DiscreteMatrices:
        """Sampled A0, B0, C0, D0 at θ."""
        out = self._f_matrices(self.full_parameters(theta))
        mats = [np.array(m, dtype=float).reshape(m.shape) for m in out]
        for name, m in zip(("A0", "B0", "C0", "D0"), mats):
            self._check_finite(name, m, theta)
        return DiscreteMatrices(*mats)

    def gamma(self, theta: ThetaLike = None) -> np.ndarray:
        """Γ(θ) as a 1-D array in the layout of :attr:`gamma_labels`."""
        gamma = np.array(self._f_gamma(self.full_parameters(theta)), dtype=float).reshape(-1)
        self._check_finite("Γ(θ)", gamma, theta)
        return gamma

    def gamma_and_jacobian(self, theta: ThetaLike = None) -> tuple[np.ndarray, np.ndarray]:
        """Γ(θ) and Γ'θ = ∂Γ/∂θ (len(Γ) × d0, columns in the order of the free parameters), by CasADi AD."""
        gamma, jac = self._f_gamma_jacobian(self.full_parameters(theta))
        gamma = np.array(gamma, dtype=float).reshape(-1)
        jac = np.array(jac, dtype=float)[:, self.parameters.free_index]
        self._check_finite("Γ(θ)", gamma, theta)
        self._check_finite("Γ'θ", jac, theta)
        return gamma, jac

    def jacobian(self, theta: ThetaLike = None) -> np.ndarray:
        """Γ'θ at θ (len(Γ) × d0)."""
        return self.gamma_and_jacobian(theta)[1]

    def polynomials(self, theta: ThetaLike = None) -> tuple[np.ndarray, np.ndarray]:
        """A = [1, a1..an] and B with shape (ny, nu, n+1), q⁰ term first (B[..., 0] = D0); the delay d is apart."""
        gamma = self.gamma(theta)
        n, ny, nu = self.n_states, self.n_outputs, self.n_inputs
        A = np.concatenate([[1.0], gamma[:n]])
        width = n if self.strictly_proper else n + 1
        blocks = gamma[n:].reshape(ny, nu, width)
        B = blocks if not self.strictly_proper else np.concatenate([np.zeros((ny, nu, 1)), blocks], axis=2)
        return A, B

    def siso_polynomials(self, theta: ThetaLike = None) -> tuple[np.ndarray, np.ndarray]:
        """A and B (1-D, q⁰ term first) of a SISO model."""
        if not self.is_siso:
            raise InputError(f"{self._label} has {self.n_outputs} outputs and {self.n_inputs} inputs; expected SISO")
        A, B = self.polynomials(theta)
        return A, B[0, 0]

    def poles(self, theta: ThetaLike = None) -> np.ndarray:
        """Eigenvalues of A0 (the roots of A(z⁻¹)), sorted by decreasing modulus."""
        poles = np.linalg.eigvals(self.discrete_matrices(theta).A)
        return poles[np.argsort(-np.abs(poles), kind="stable")]

    def zeros(self, theta: ThetaLike = None) -> np.ndarray:
        """Finite zeros in z: roots of B(z⁻¹) for SISO, invariant zeros of the Rosenbrock pencil for square MIMO."""
        if self.is_siso:
            return poly_roots(self.siso_polynomials(theta)[1])
        if self.n_inputs != self.n_outputs:
            raise InputError("zeros are defined here for square systems only")
        from scipy.linalg import eigvals

        m = self.discrete_matrices(theta)
        n, nu = self.n_states, self.n_inputs
        pencil = np.block([[m.A, m.B], [m.C, m.D]])
        mass = np.block([[np.eye(n), np.zeros((n, nu))], [np.zeros((nu, n + nu))]])
        z = eigvals(pencil, mass)
        return z[np.isfinite(z)]

    def dc_gain(self, theta: ThetaLike = None) -> np.ndarray:
        """G(1) = C0 (I − A0)⁻¹ B0 + D0 (ny × nu); inf where A0 has an eigenvalue at 1."""
        m = self.discrete_matrices(theta)
        ImA = np.eye(self.n_states) - m.A
        if np.linalg.cond(ImA) > 1e14:
            return np.full((self.n_outputs, self.n_inputs), np.inf)
        return m.C @ np.linalg.solve(ImA, m.B) + m.D

    def frequency_response(self, freqs_hz, theta: ThetaLike = None) -> np.ndarray:
        """G(e^{jωTs}) including the delay, shape (len(freqs), ny, nu), at frequencies in Hz."""
        m = self.discrete_matrices(theta)
        z = np.exp(2j * np.pi * np.asarray(freqs_hz, dtype=float) * self.Ts)
        eye = np.eye(self.n_states)
        out = np.empty((z.size, self.n_outputs, self.n_inputs), dtype=complex)
        for k, zk in enumerate(z):
            out[k] = (m.C @ np.linalg.solve(zk * eye - m.A, m.B) + m.D) * zk ** (-self.delay)
        return out

    # -- helpers ----------------------------------------------------------------------------------------------------
    @property
    def _label(self) -> str:
        return self.source or (f"model {self.name!r}" if self.name else "model")

    @cached_property
    def _f_given(self) -> ca.Function:
        keys = ("A", "B", "C", "D") if self.time == "discrete" else ("F", "G", "C", "D")
        return ca.Function("given", [self.symbols], [self._sx[k] for k in keys], ["p"], list(keys))

    def _theta_text(self, theta: ThetaLike) -> str:
        p = self.full_parameters(theta)
        return "{" + ", ".join(f"{k}={v:g}" for k, v in zip(self.parameters.names, p)) + "}"

    def _check_finite(self, what: str, value: np.ndarray, theta: ThetaLike) -> None:
        """Raise when ``value`` has a non-finite entry.

        Only on that failure path are the given matrices evaluated: a non-finite given entry (log of a negative
        parameter, say) means θ lies outside the model's domain, an input error naming the entry; finite given
        matrices with a non-finite result mean the computation failed (an exponential that overflows).
        """
        if np.all(np.isfinite(value)):
            return
        at = self._theta_text(theta)
        for key, matrix in zip(self._f_given.name_out(), self._f_given(self.full_parameters(theta))):
            numeric = np.array(matrix, dtype=float).reshape(matrix.shape)
            bad = np.argwhere(~np.isfinite(numeric))
            if bad.size:
                i, j = (int(v) for v in bad[0])
                raise InputError(f"{self._label}: [matrices] {key}[{i}][{j}] is not finite ({numeric[i, j]}) at θ = {at}")
        raise ComputationError(f"{self._label}: {what} is not finite at θ = {at}")

    def __repr__(self) -> str:
        return (
            f"ParametricStateSpace(name={self.name!r}, time={self.time!r}, n={self.n_states}, "
            f"inputs={self.n_inputs}, outputs={self.n_outputs}, Ts={self.Ts:g}, delay={self.delay}, "
            f"parameters={list(self.parameters.names)!r})"
        )


def _rebuild_model(parameters, matrices: str, keys: tuple, time: str, Ts: float, discretization: str, delay: int,
                   name: str, source: str) -> ParametricStateSpace:
    """A model from :meth:`ParametricStateSpace.__reduce__`."""
    f = ca.Function.deserialize(matrices)
    symbols = f.sx_in(0)
    return ParametricStateSpace(parameters=parameters, symbols=symbols, matrices=dict(zip(keys, f.call([symbols]))),
                                time=time, Ts=Ts, discretization=discretization, delay=delay, name=name, source=source)

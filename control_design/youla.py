"""Sensitivity shaping by the Youla–Kučera parametrization, as a convex program solved with clarabel through cvxpy.

With a central solution R'0, S'0 of the Bezout equation and an FIR Q(q⁻¹) = q0 + q1 q⁻¹ + ... + q_nQ q⁻ⁿQ:

    R = H_R (R'0 + A H_S Q),        S = H_S (S'0 − q⁻ᵈ B H_R Q),

so A S + q⁻ᵈ B R = P for every Q: the closed-loop poles stay those of P, and every sensitivity function is affine in
the coefficients q, X(ω) = c0(ω) + c1(ω) Σ_k q_k e^{−jωk}. A template |X| ≤ b on a frequency grid is then a second-order
cone per grid point, written as one vectorised constraint on the 2×N stack of real and imaginary parts.

Two ways to hold the grid (``method``): ``dense`` puts one cone on every grid point; ``cutting`` (cutting planes) solves
on a coarse subset, checks the solution on the whole grid, adds the local maxima of every violated constraint and
solves again, until no grid point exceeds its level by more than ``tol`` (relative). Only the few frequencies where
a bound binds end up in the program, so a 20 000-point grid costs about what a coarse one does, and the answer holds
on every point of it. A previous result's working set (``YoulaResult.working``) can seed the next solve.

Objectives: ``slack`` (default) minimises t with every template scaled by t — t ≤ 1 means every template is met and
the report names the binding one; ``min_sup`` / ``min_syp`` minimise max |S_up| / |S_yp| over a band with the templates
as hard constraints; ``min_q`` minimises ‖q‖₂ subject to the templates. ``youla_order = 0`` is pole placement alone.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from greybox.errors import ComputationError, InputError
from greybox.polynomials import as_poly, freq_response, poly_add, poly_mul, poly_sub
from greybox.results import Result
from greybox.rs import delayed

from .bezout import BezoutSolution, solve_bezout
from .templates import Template

__all__ = ["CentralSolution", "YoulaResult", "youla_shape", "OBJECTIVES", "METHODS", "BACKENDS"]

OBJECTIVES = ("slack", "min_sup", "min_syp", "min_q")


@dataclass(frozen=True, repr=False)
class YoulaResult(Result):
    """The solution of a Youla program: Q, the controller R, S, the objective, its value and the solver's report.

    Attributes
    ----------
    Q : numpy.ndarray
        FIR coefficients q0 … q_nQ.
    R, S : numpy.ndarray
        The controller, fixed parts included.
    objective : str
        The objective that was minimised.
    t : float or None
        The template scale of ``slack`` (t ≤ 1: all met).
    value : float
        The objective's optimal value.
    status : str
        cvxpy's status.
    solve_time_s : float
        The solver's time.
    binding : str or None
        The template(s) at the worst level.
    method : str
        ``dense`` or ``cutting``.
    cones : int
        Second-order cones in the (last) program.
    rounds : int
        Programs solved (1 for ``dense``).
    grid_points : int
        Frequencies the result was checked on.
    working : dict or None
        ``cutting``: per constraint family (the sensitivity function's name, or ``"objective"`` for the band of
        ``min_sup``/``min_syp``), the frequencies (rad/sample) of the last program's cones where the solution is
        within 1 % of its level, to seed a related solve.
    """
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    objective: str
    t: float | None
    value: float
    status: str
    solve_time_s: float
    binding: str | None
    method: str = "dense"
    cones: int = 0
    rounds: int = 1
    grid_points: int = 0
    working: dict | None = None

    def summary(self) -> str:
        """Order of Q, the objective and its value, the solver's status and time.

        Returns
        -------
        str
        """
        t = "" if self.t is None else f", t = {self.t:.4f}"
        return (f"order {max(self.Q.size - 1, 0)}, {self.objective} = {self.value:.4g}{t}, {self.status} in "
                f"{self.solve_time_s:.3f} s ({self.method}, {self.cones} cones)")

    def text(self) -> str:
        """The summary, the binding template and Q.

        Returns
        -------
        str
        """
        return "\n".join([f"Youla program: {self.summary()}", f"  binding: {self.binding}",
                          "  Q = [" + ", ".join(f"{v:.6g}" for v in self.Q) + "]"])

    def to_dict(self) -> dict:
        """order, Q, objective, t, value, status, solve time, the binding template and the program's size.

        Returns
        -------
        dict
        """
        return {"order": int(self.Q.size - 1) if self.Q.size else 0, "Q": self.Q.tolist(), "objective": self.objective,
                "t": self.t, "value": self.value, "status": self.status, "solve_time_s": self.solve_time_s,
                "binding": self.binding, "method": self.method, "cones": self.cones, "rounds": self.rounds,
                "grid_points": self.grid_points}


@dataclass(frozen=True)
class CentralSolution:
    """The central controller R'0, S'0 of the Bezout equation with everything the Youla–Kučera parametrization needs.

    R = H_R (R'0 + A H_S Q) and S = H_S (S'0 − q⁻ᵈ B H_R Q) give A S + q⁻ᵈ B R = P for every Q.

    Parameters
    ----------
    A, B : numpy.ndarray
        Plant polynomials in q⁻¹, q⁰ term first (A monic, B with its b0).
    d : int
        Plant delay in samples.
    R0p, S0p : numpy.ndarray
        R'0 and S'0, the minimal-degree Bezout solution without the fixed parts.
    HR, HS : numpy.ndarray
        Fixed parts H_R and H_S.
    P : numpy.ndarray
        The closed-loop polynomial, which does not change with Q.
    Ts : float
        Sampling period in seconds.
    """

    A: np.ndarray
    B: np.ndarray
    d: int
    R0p: np.ndarray
    S0p: np.ndarray
    HR: np.ndarray
    HS: np.ndarray
    P: np.ndarray
    Ts: float

    @classmethod
    def solve(cls, A, B, d: int, P, *, HS=(1.0,), HR=(1.0,), Ts: float = 1.0) -> tuple[CentralSolution, BezoutSolution]:
        """Solve A S' H_S + q⁻ᵈ B R' H_R = P (:func:`~control_design.bezout.solve_bezout`) and wrap the result.

        Parameters
        ----------
        A, B : array_like
            Plant polynomials, q⁰ term first.
        d : int
            Plant delay in samples.
        P : array_like
            Desired closed-loop polynomial, P[0] = 1.
        HS, HR : array_like
            Fixed parts of S and R.
        Ts : float
            Sampling period in seconds.

        Returns
        -------
        central : CentralSolution
        bezout : BezoutSolution
            The Bezout solution itself (condition number and warnings).

        Raises
        ------
        InputError
            As :func:`~control_design.bezout.solve_bezout`.
        """
        bez = solve_bezout(A, B, d, P, HS=HS, HR=HR)
        central = cls(as_poly(A, name="A"), as_poly(B, name="B"), int(d), bez.R_prime, bez.S_prime,
                      as_poly(HR, name="HR"), as_poly(HS, name="HS"), bez.P, float(Ts))
        return central, bez

    def controller(self, Q) -> tuple[np.ndarray, np.ndarray]:
        """R and S for the Youla parameter Q (all q⁰ term first, fixed parts included)."""
        Q = np.atleast_1d(np.asarray(Q, dtype=float))
        R = poly_mul(self.HR, poly_add(self.R0p, poly_mul(self.A, self.HS, Q)))
        S = poly_mul(self.HS, poly_sub(self.S0p, poly_mul(delayed(self.B, self.d), self.HR, Q)))
        return R, S

    def responses(self, omega: np.ndarray) -> tuple[np.ndarray, ...]:
        """A, q⁻ᵈB, H_R, H_S, P, R'0 and S'0 at e^{−jω}, for :meth:`affine_terms` on the same ω."""
        return tuple(freq_response(x, omega) for x in
                     (self.A, delayed(self.B, self.d), self.HR, self.HS, self.P, self.R0p, self.S0p))

    def affine_terms(self, function: str, omega: np.ndarray,
                     responses: tuple[np.ndarray, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """c0(ω), c1(ω) with X(ω) = c0 + c1·Q(e^{−jω}) for one sensitivity function X at ω (rad/sample); pass
        :meth:`responses` of the same ω to skip evaluating the polynomials again."""
        a, b, hr, hs, p, r0, s0 = responses if responses is not None else self.responses(omega)
        if function == "Syp":
            return a * hs * s0 / p, -a * hs * b * hr / p
        if function == "Sup":
            return -a * hr * r0 / p, -a * hr * a * hs / p
        if function == "Syv":
            return b * hs * s0 / p, -b * hs * b * hr / p
        if function == "Syr":
            return b * hr * r0 / p, b * hr * a * hs / p
        raise InputError(f"unknown sensitivity function {function!r}")


METHODS = ("dense", "cutting")
BACKENDS = ("cvxpy", "clarabel")
COARSE_POINTS = 24  # cutting: the first program's points per constraint family, evenly spaced along the grid
MAX_ROUNDS = 60  # cutting: programs at most; each round adds every violated local maximum, so 4-8 are usual


@dataclass
class _Family:
    """|c0 + c1 Q| ≤ level·b on the points ``index`` of the grid of one constraint family: a merged template
    (``owner`` the template index per point) or the objective's band (owner −1). ``scaled``: the level is the
    program's scalar variable (t or s); otherwise it is 1."""
    key: str
    index: np.ndarray
    c0: np.ndarray
    c1: np.ndarray
    b: np.ndarray
    owner: np.ndarray
    scaled: bool


def _families(central: CentralSolution, templates: list[Template], w: np.ndarray, objective: str,
              band_hz) -> list[_Family]:
    families = []
    responses = central.responses(w)
    # templates on the same function merge into one cone per grid point with the tighter bound: for every objective
    # |X| ≤ t·b1 and |X| ≤ t·b2 is |X| ≤ t·min(b1, b2), so the program is the same with fewer cones
    for function in dict.fromkeys(tpl.function for tpl in templates):
        members = [k for k, tpl in enumerate(templates) if tpl.function == function]
        stacked = np.vstack([templates[k].bound(w, central.Ts) for k in members])
        mask = np.any(np.isfinite(stacked), axis=0)
        if not mask.any():
            continue
        filled = np.where(np.isfinite(stacked[:, mask]), stacked[:, mask], np.inf)
        c0, c1 = central.affine_terms(function, w, responses=responses)
        families.append(_Family(function, np.flatnonzero(mask), c0[mask], c1[mask], filled.min(axis=0),
                                np.array(members)[filled.argmin(axis=0)], scaled=objective == "slack"))
    if objective in ("min_sup", "min_syp"):
        lo, hi = band_hz
        f = w / (2 * math.pi * central.Ts)
        sel = (f >= lo) & (f <= hi)
        if not sel.any():
            raise InputError(f"[design] objective_band_hz {band_hz} holds no grid frequency")
        c0, c1 = central.affine_terms("Sup" if objective == "min_sup" else "Syp", w, responses=responses)
        n = int(sel.sum())
        families.append(_Family("objective", np.flatnonzero(sel), c0[sel], c1[sel], np.ones(n), np.full(n, -1), scaled=True))
    return families


def basis_matrix(omega: np.ndarray, nq: int, pole: float = 0.0) -> np.ndarray:
    """Q(e^{−jω}) = E q for the Youla parameter's basis: 1, then nq − 1 discrete Laguerre functions
    √(1 − a²) q⁻¹ (q⁻¹ − a)^k / (1 − a q⁻¹)^{k+1} with pole a (``pole``, |a| < 1); a = 0 is the FIR basis
    1, q⁻¹, …, q⁻⁽ⁿᑫ⁻¹⁾. A pole near the band where Q must act reaches with a few terms what an FIR needs hundreds for
    (the frequencies far below Nyquist of a fast-sampled loop).

    Parameters
    ----------
    omega : numpy.ndarray
        ω in rad/sample.
    nq : int
        Number of coefficients.
    pole : float
        The Laguerre pole a.

    Returns
    -------
    numpy.ndarray
        Complex (len(omega), nq).
    """
    if pole == 0.0:
        return np.exp(-1j * np.outer(omega, np.arange(nq)))
    x = np.exp(-1j * np.asarray(omega, float))
    E = np.empty((x.size, nq), complex)
    E[:, 0] = 1.0
    if nq > 1:
        E[:, 1] = math.sqrt(1 - pole**2) * x / (1 - pole * x)
        allpass = (x - pole) / (1 - pole * x)
        for k in range(2, nq):
            E[:, k] = E[:, k - 1] * allpass
    return E


def _cone_rows(fam: _Family, idx: np.ndarray, w: np.ndarray, nq: int,
               pole: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The points ``idx`` of a family as (M, c) scaled by the bound: X/b = M q + c, M complex (len(idx), nq)."""
    E = basis_matrix(w[fam.index[idx]], nq, pole)  # Q(e^{−jω}) = E q
    return fam.c1[idx, None] * E / fam.b[idx, None], fam.c0[idx] / fam.b[idx]


def _solve_cvxpy(families, subsets, w, nq, objective, solver, pole=0.0):
    import cvxpy as cp

    q = cp.Variable(nq)
    v = cp.Variable(nonneg=True) if objective != "min_q" else None  # t (slack) or s (the band's max)
    constraints = []
    for fam, idx in zip(families, subsets):
        M, c = _cone_rows(fam, idx, w, nq, pole)
        # scaled by the bound: ‖X/b‖ ≤ t (or ≤ 1), better conditioned than b spanning decades
        X = cp.vstack([M.real @ q + c.real, M.imag @ q + c.imag])
        level = v * np.ones(idx.size) if fam.scaled else np.ones(idx.size)
        # cp.SOC(level, X, axis=0): one 3-dimensional cone per grid point, with no auxiliary variables
        constraints.append(cp.SOC(level, X, axis=0))
    problem = cp.Problem(cp.Minimize(v if v is not None else cp.norm(q, 2)), constraints)
    t0 = time.perf_counter()
    try:
        problem.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise ComputationError(f"Youla program: solver {solver} failed ({exc})") from None
    stats_time = getattr(problem.solver_stats, "solve_time", None)
    elapsed = float(stats_time) if stats_time is not None else time.perf_counter() - t0
    return None if q.value is None else np.asarray(q.value, dtype=float), str(problem.status), elapsed


_CLARABEL_STATUS = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate", "PrimalInfeasible": "infeasible",
                    "AlmostPrimalInfeasible": "infeasible_inaccurate", "DualInfeasible": "unbounded",
                    "AlmostDualInfeasible": "unbounded_inaccurate"}


def _solve_clarabel(families, subsets, w, nq, objective, pole=0.0):
    """The same program handed to clarabel's own interface: x = (q, v), minimise v, A x + s = h with s in a product of
    3-dimensional second-order cones (v or 1, Re X/b, Im X/b) — and for ``min_q`` one more cone (v, q)."""
    import clarabel
    from scipy import sparse

    blocks, rhs, cones = [], [], []
    for fam, idx in zip(families, subsets):
        M, c = _cone_rows(fam, idx, w, nq, pole)
        A = np.zeros((idx.size, 3, nq + 1))
        h = np.zeros((idx.size, 3))
        if fam.scaled:
            A[:, 0, nq] = -1.0
        else:
            h[:, 0] = 1.0
        A[:, 1, :nq], A[:, 2, :nq] = -M.real, -M.imag
        h[:, 1], h[:, 2] = c.real, c.imag
        blocks.append(A.reshape(-1, nq + 1)), rhs.append(h.ravel())
        cones += [clarabel.SecondOrderConeT(3)] * idx.size
    if objective == "min_q":
        A = np.zeros((nq + 1, nq + 1))
        A[0, nq] = -1.0
        A[1:, :nq] = -np.eye(nq)
        blocks.append(A), rhs.append(np.zeros(nq + 1))
        cones.append(clarabel.SecondOrderConeT(nq + 1))
    else:  # v ≥ 0, as in the cvxpy program
        A = np.zeros((1, nq + 1))
        A[0, nq] = -1.0
        blocks.append(A), rhs.append(np.zeros(1))
        cones.append(clarabel.NonnegativeConeT(1))
    cost = np.zeros(nq + 1)
    cost[nq] = 1.0
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    try:
        solution = clarabel.DefaultSolver(sparse.csc_matrix((nq + 1, nq + 1)), cost,
                                          sparse.csc_matrix(np.vstack(blocks)), np.concatenate(rhs), cones,
                                          settings).solve()
    except Exception as exc:  # noqa: BLE001 (clarabel raises plain exceptions from Rust)
        raise ComputationError(f"Youla program: clarabel failed ({exc})") from None
    status = _CLARABEL_STATUS.get(str(solution.status), str(solution.status))
    x = np.asarray(solution.x, dtype=float)
    return (x[:nq] if status.startswith("optimal") else None), status, float(solution.solve_time)


def _ratios(families: list[_Family], Q: np.ndarray, w: np.ndarray, pole: float = 0.0) -> list[np.ndarray]:
    """|X(ω)|/b(ω) of every family on all its points for the Youla parameter Q."""
    Qw = freq_response(Q, w) if pole == 0.0 else basis_matrix(w, Q.size, pole) @ Q
    return [np.abs(f.c0 + f.c1 * Qw[f.index]) / f.b for f in families]


def _local_maxima(r: np.ndarray, violated: np.ndarray) -> np.ndarray:
    """Indices of the violated points that are local maxima of r along the grid (plateaus keep their first point)."""
    left = np.concatenate(([-np.inf], r[:-1]))
    right = np.concatenate((r[1:], [-np.inf]))
    return np.flatnonzero(violated & (r > left) & (r >= right))


@dataclass
class _Solved:
    """What :func:`_solve_families` returns: Q (None on failure), the solver's status, |X|/b per family on the whole
    grid, a solver failure's message, the solver time, the programs solved, the cones of the last one and the points
    each family held."""
    Q: np.ndarray | None
    status: str
    ratios: list | None
    failure: str | None
    time_s: float
    rounds: int
    cones: int
    subsets: list


def _solve_families(families: list[_Family], w: np.ndarray, nq: int, objective: str, *, method: str, backend: str,
                    solver: str, tol: float, working: dict | None = None, pole: float = 0.0) -> _Solved:
    """The program over the families on the grid w: one cone per point (``dense``) or cutting planes (module
    docstring), Q in the basis of :func:`basis_matrix`."""
    if method == "dense":
        subsets = [np.arange(f.index.size) for f in families]
    else:
        seeds = working or {}
        # a previous solve's binding points on the same grid, for the same family
        subsets = [np.union1d(np.linspace(0, f.index.size - 1, min(f.index.size, COARSE_POINTS)).round().astype(int),
                              np.flatnonzero(np.isin(w[f.index], np.asarray(seeds.get(f.key, ()), dtype=float))))
                   for f in families]
    total_time, rounds, ratios, failure = 0.0, 0, None, None
    while True:
        rounds += 1
        try:
            if backend == "clarabel":
                Q, status, elapsed = _solve_clarabel(families, subsets, w, nq, objective, pole)
            else:
                Q, status, elapsed = _solve_cvxpy(families, subsets, w, nq, objective, solver, pole)
        except ComputationError as exc:  # a solver that gives up: named by the caller with the template at fault
            failure, Q, status, elapsed = str(exc), None, "failed", 0.0
        total_time += elapsed
        cones = sum(int(i.size) for i in subsets)
        if status not in ("optimal", "optimal_inaccurate") or Q is None:
            ratios = None
            break
        ratios = _ratios(families, Q, w, pole)
        if method == "dense" or rounds >= MAX_ROUNDS:
            break
        # the program's own level: t or s from the points it held, 1 for a hard bound
        level = max((float(np.max(r[i])) for f, r, i in zip(families, ratios, subsets) if f.scaled), default=1.0)
        added = 0
        for k, (f, r) in enumerate(zip(families, ratios)):
            new = np.setdiff1d(_local_maxima(r, r > (level if f.scaled else 1.0) * (1 + tol)), subsets[k])
            subsets[k] = np.union1d(subsets[k], new)
            added += new.size
        if added == 0:
            break
    return _Solved(Q, status, ratios, failure, total_time, rounds, cones, subsets)


def _without_each(central: CentralSolution, templates: list[Template], **options) -> str:
    """Which template makes the program fail: re-solve with each one left out in turn (templates are few); those
    without which it solves are named. "" when there is no template, or when no single one is the cause."""
    if not templates:
        return ""
    culprits = []
    for k, template in enumerate(templates):
        try:
            youla_shape(central, templates[:k] + templates[k + 1:], diagnose=False, **options)
        except (ComputationError, InputError):
            continue
        culprits.append(template.label)
    if not culprits:
        return (f"; no single template is the cause (it fails without any one of the {len(templates)}): relax "
                "several, or raise youla_order")
    return (f"; the binding template is {' or '.join(culprits)} (the program solves without it): relax it or raise "
            "youla_order")


def youla_shape(
    central: CentralSolution, templates: list[Template], *, order: int, omega: np.ndarray, objective: str = "slack",
    band_hz: tuple[float, float] | None = None, solver: str = "CLARABEL", method: str = "dense", tol: float = 1e-4,
    working: dict | None = None, backend: str | None = None, diagnose: bool = True,
) -> YoulaResult:
    """Solve the shaping program for an FIR Q of order ``order`` (order + 1 coefficients).

    Parameters
    ----------
    central : CentralSolution
        The plant, fixed parts, P and the central controller.
    templates : list of Template
        Bounds on the sensitivity functions, enforced on ``omega``.
    order : int
        Order nQ of Q.
    omega : numpy.ndarray
        Design frequencies in rad/sample (``cutting``: the grid every bound must hold on, e.g. 20 000 points).
    objective : {"slack", "min_sup", "min_syp", "min_q"}
        See the module docstring.
    band_hz : (float, float), optional
        The band of ``min_sup`` and ``min_syp``, in Hz.
    solver : str
        A cvxpy conic solver (clarabel by default; SCS in the benchmark).
    method : {"dense", "cutting"}
        One cone per grid point, or cutting planes (module docstring).
    tol : float
        ``cutting``: the relative excess over a level that counts as a violation.
    working : dict, optional
        ``cutting``: grid frequencies (rad/sample) per constraint family to start from besides the coarse subset:
        ``YoulaResult.working`` of a solve on the same grid with slightly different bounds.
    backend : {"cvxpy", "clarabel"}, optional
        How the program reaches the solver: through cvxpy (any ``solver``), or handed to clarabel's own interface
        (``solver = "CLARABEL"`` only; the same cones without cvxpy's ~8 ms of compilation per program). Default:
        cvxpy for ``dense``, clarabel for ``cutting``, whose rounds are small programs.
    diagnose : bool
        On failure, find the template that causes it by re-solving without each template in turn (one level deep:
        those re-solves do not diagnose).

    Returns
    -------
    YoulaResult
        Q, R, S, the objective's value, the solver's status and time, the binding template and the program's size.
        ``t`` and ``value`` are the levels reached on the whole of ``omega`` (with ``cutting``, within ``tol`` of
        the last program's).

    Raises
    ------
    InputError
        When the objective, method or backend is unknown or the objective's band is missing or empty.
    ComputationError
        When the program is infeasible or the solver fails; the message names the binding template.
    """
    if objective not in OBJECTIVES:
        raise InputError(f"[design] objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if method not in METHODS:
        raise InputError(f"Youla method must be one of {', '.join(METHODS)}, got {method!r}")
    if backend is None:
        backend = "clarabel" if method == "cutting" and solver.upper() == "CLARABEL" else "cvxpy"
    if backend not in BACKENDS or (backend == "clarabel" and solver.upper() != "CLARABEL"):
        raise InputError(f"Youla backend must be one of {', '.join(BACKENDS)} (clarabel only with solver CLARABEL), "
                         f"got {backend!r} with {solver!r}")
    if objective in ("min_sup", "min_syp") and band_hz is None:
        raise InputError(f"[design] objective = {objective!r} needs objective_band_hz = [f_min, f_max]")
    w = np.asarray(omega, dtype=float)
    nq = order + 1
    families = _families(central, templates, w, objective, band_hz)
    solved = _solve_families(families, w, nq, objective, method=method, backend=backend, solver=solver, tol=tol,
                             working=working)
    Q, status, ratios, failure = solved.Q, solved.status, solved.ratios, solved.failure
    total_time, rounds, cones, subsets = solved.time_s, solved.rounds, solved.cones, solved.subsets
    binding = None
    if ratios is not None:
        # every template that reaches the worst level (to 1e-4 relative) binds; the tightest first
        per_template: dict[int, float] = {}
        for f, r in zip(families, ratios):
            for k in np.unique(f.owner[f.owner >= 0]):
                per_template[int(k)] = max(per_template.get(int(k), 0.0), float(np.max(r[f.owner == k])))
        if per_template:
            top = max(per_template.values())
            tied = sorted((k for k, v in per_template.items() if v >= top * (1 - 1e-4)), key=lambda k: -per_template[k])
            binding = "; ".join(templates[k].label for k in tied)
    if ratios is None:
        hint = ""
        if objective != "slack" and failure is None:
            try:  # which template stops it: the slack problem always has a solution
                probe = youla_shape(central, templates, order=order, objective="slack", omega=w, solver=solver,
                                    method=method, backend=backend)
                hint = f"; the binding template is {probe.binding} (slack t = {probe.t:.3g})"
            except ComputationError:
                pass
        if not hint and diagnose:
            hint = _without_each(central, templates, order=order, omega=w, objective=objective, band_hz=band_hz,
                                 solver=solver, method=method, backend=backend)
        head = f"Youla program is {status}" if failure is None else failure if not hint else failure.split(" (")[0]
        raise ComputationError(f"{head}{hint}")
    if objective == "slack":
        t = value = max((float(np.max(r)) for r in ratios), default=0.0)
    elif objective == "min_q":
        t, value = None, float(np.linalg.norm(Q))
    else:
        t, value = None, float(np.max(ratios[-1]))
    if method == "cutting" and rounds >= MAX_ROUNDS:
        status = f"{status} (cutting planes stopped after {MAX_ROUNDS} rounds)"
    R, S = central.controller(Q)
    work = None
    if method == "cutting":  # the points where the solution is within 1 % of its level: where a related solve binds
        level = max((float(np.max(r)) for f, r in zip(families, ratios) if f.scaled), default=1.0)
        work = {f.key: w[f.index[i[r[i] >= 0.99 * (level if f.scaled else 1.0)]]]
                for f, r, i in zip(families, ratios, subsets)}
    return YoulaResult(Q=Q, R=R, S=S, objective=objective, t=t, value=value, status=status,
                       solve_time_s=total_time, binding=binding, method=method, cones=cones, rounds=rounds,
                       grid_points=int(w.size), working=work)

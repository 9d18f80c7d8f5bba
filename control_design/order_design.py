"""Fixed-order RS design for a spec: the best controller of a given order, and the order-versus-performance curve.

The family at order N (N = nS, as ``reduce_to``): R = H_R R', S = H_S S' with deg R' = deg S' = N − deg H_S and S'
monic, x = (r'_0, …, r'_m, s'_1, …, s'_m). On the unit circle every sensitivity of every plant q⁻ᵈⁱBᵢ/Aᵢ is a ratio
N_F/P with N_F and P = Aᵢ S + q⁻ᵈⁱ Bᵢ R affine in x (N_F = A S for S_yp, A R for S_up, q⁻ᵈB S for S_yv, q⁻ᵈB R for
S_yr), so a template |F| ≤ b(ω) with a margin of t dB is the smooth row

    ln |N_F(ω)|² − ln |P(ω)|² − ln b(ω)² ≤ u,   u = −t·ln 10 / 10,

one per (plant, template, grid frequency) (the logarithms keep every row O(1) across the bands). The objective is
to **maximise t, the smallest margin in dB over every template of the spec (the band templates, the modulus-margin
template |S_yp| ≤ 1/ΔM and the delay-margin template on |S_yr|) on the nominal plant and on every check plant**:
minimise u (IPOPT, exact derivatives by CasADi, a small initial barrier: a large one pushes u up across thousands
of rows). Everything is met when t ≥ 0; the delay-margin template is a sufficient condition for the delay margin, so
the exact margin then holds as well (and is reported). Like the Youla ``slack`` objective, the optimum spreads the
margin evenly over the templates that bind.

The grid (:func:`program_grid`) is 100 log-spaced frequencies, the band edges and seven points across every lightly
damped plant pole; after each solve, the frequencies of the 20 000-point verification grid where a (plant, template)
pair comes closer than the grid optimum are added and the program solved again (four rounds at most). The grid says
nothing about stability, and IPOPT's iterates may leave the rows on the way: every iteration's point is checked by
the closed-loop roots of every plant, the best stable one that holds the rows is kept, and a solve that stays
unstable is stopped. Every candidate is then verified on the verification grid and by the closed-loop roots
(:func:`~.design.check_plant`), and only a controller that stabilises every plant is returned. Starts: the Youla
controller reduced to N (balanced truncation, plain and weighted for closed-loop stability with each plant) and the
pole-placement one, of which the two best on the verification grid are refined; in a curve also the order-(N−1)
optimum padded as R·(1 + c q⁻¹), S·(1 + c q⁻¹): the same controller, so the start is exactly as good as order N − 1,
with a small random perturbation of its coefficients kept only while every closed loop stays stable (a zero pad,
c = 0, puts a closed-loop pole at the origin, and was measured to fail); it is always refined, and the unperturbed
padding is a candidate as it is. The best verified result over the starts is kept, so a curve never gets worse with
the order. Each order is a local optimum, not a bound on what the order can do.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from greybox.errors import ComputationError, InputError
from greybox.interrupt import _StopCallback
from greybox.ipopt import IpoptSolver
from greybox.polynomials import freq_response, poly_mul
from greybox.results import Result
from greybox.rs import delayed

from .reduction import divide_exact
from .spec import DesignSpec
from .verification import PlantCheck, check_plant, verification_grid

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from .lti_bound import LTIBound

__all__ = ["OrderResult", "OrderCurve", "refine_order", "order_curve", "padded_controller", "smallest_margin"]

_NUMERATOR = {"Syp": ("A", "S"), "Sup": ("A", "R"), "Syv": ("qB", "S"), "Syr": ("qB", "R")}


def smallest_margin(checks: Sequence[PlantCheck]) -> tuple[float, str]:
    """The smallest template margin in dB (−worst_db) over every template of every plant, and where it is.

    Parameters
    ----------
    checks : sequence of PlantCheck
        Verified plants.

    Returns
    -------
    (float, str)
        The margin in dB (negative: a template is violated by that much) and "template label on plant name".
    """
    best, where = math.inf, "no template"
    for c in checks:
        for t in c.templates:
            if math.isfinite(t.worst_db) and -t.worst_db < best:
                best, where = -t.worst_db, f"{t.template.label} on {c.name}"
    return best, where


@dataclass(frozen=True, repr=False)
class OrderResult(Result):
    """The best controller found at one order, verified on the fine grid.

    Attributes
    ----------
    order : int
        nS (the fixed parts included).
    R, S : numpy.ndarray
        The controller, q⁰ term first, fixed parts included.
    objective_db : float
        The smallest template margin in dB over every template and plant, on the verification grid (≥ 0: met).
    binding : str
        The template and plant where it occurs.
    plants : list of PlantCheck
        The nominal plant, then the check plants.
    met : bool
        Every plant stable and every template held on the verification grid.
    start : str
        The start the kept controller came from.
    status : str
        IPOPT's status for it ("start kept" when no solve improved on it).
    starts : list of dict
        Per start: name, the start's and the refined objective (None when unstable), IPOPT's status.
    time_s : float
        Wall time.
    """
    order: int
    R: np.ndarray
    S: np.ndarray
    objective_db: float
    binding: str
    plants: list[PlantCheck]
    met: bool
    start: str
    status: str
    starts: list[dict] = field(default_factory=list)
    time_s: float = 0.0

    def margins_row(self) -> dict:
        """Per plant: stable, modulus margin and delay margin (s).

        Returns
        -------
        dict
        """
        return {c.name: {"stable": c.stable, "modulus": c.margins.modulus, "delay_s": c.margins.delay_s}
                for c in self.plants}

    def summary(self) -> str:
        """Order, objective, whether everything is met, binding template.

        Returns
        -------
        str
        """
        return (f"order {self.order}: smallest template margin {self.objective_db:+.3f} dB "
                f"({'everything met' if self.met else 'NOT met'}; binding: {self.binding}), from {self.start}, "
                f"{self.time_s:.2f} s")

    def text(self) -> str:
        """The summary and the margins of every plant.

        Returns
        -------
        str
        """
        lines = [f"fixed-order design: {self.summary()}"]
        for c in self.plants:
            lines.append(f"  {c.name}: {'stable' if c.stable else 'UNSTABLE'}, modulus {c.margins.modulus:.4f}, "
                         f"delay {c.margins.delay_s:.4g} s")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """order, R, S, objective, binding, met, margins per plant, the starts, JSON-ready.

        Returns
        -------
        dict
        """
        fin = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731
        return {"order": self.order, "R": self.R.tolist(), "S": self.S.tolist(),
                "objective": "the smallest template margin in dB over every template and plant (maximised)",
                "objective_db": fin(self.objective_db), "binding": self.binding, "met": self.met,
                "start": self.start, "status": self.status, "time_s": self.time_s,
                "plants": {name: {k: (fin(v) if isinstance(v, float) else v) for k, v in row.items()}
                           for name, row in self.margins_row().items()},
                "starts": self.starts}


@dataclass(frozen=True, repr=False)
class OrderCurve(Result):
    """The order-versus-performance curve: one :class:`OrderResult` per order.

    Attributes
    ----------
    rows : list of OrderResult
        By increasing order.
    source : str
        The spec file.
    failed : dict
        Order → why no stabilising controller was found at it (no start stabilises every plant).
    bound : LTIBound or None
        The LTI bound on the objective (:func:`~.lti_bound.spec_bound`), when computed.
    """
    rows: list[OrderResult]
    source: str = ""
    failed: dict = field(default_factory=dict)  # order → why no controller was found
    bound: LTIBound | None = None

    @property
    def lowest_met(self) -> int | None:
        """The lowest order that meets everything, None when none does.

        Returns
        -------
        int or None
        """
        return next((r.order for r in self.rows if r.met), None)

    def summary(self) -> str:
        """Orders, the lowest that meets everything.

        Returns
        -------
        str
        """
        low = self.lowest_met
        return (f"orders {self.rows[0].order}..{self.rows[-1].order}: "
                + (f"lowest order meeting everything {low}" if low is not None else "no order meets everything"))

    def text(self) -> str:
        """The table: order, objective, modulus and delay margin per plant, met; the lowest order marked.

        Returns
        -------
        str
        """
        names = [c.name for c in self.rows[0].plants]
        head = f"{'order':>5}  {'objective dB':>12}  " + "  ".join(f"{'ΔM ' + n:>14}  {'Δτ ' + n:>14}" for n in names)
        lines = [f"{self.source}: order-versus-performance curve (objective: the smallest template margin in dB over "
                 "every template and plant)", head + "  met"]
        low = self.lowest_met
        for r in self.rows:
            cells = "  ".join(f"{c.margins.modulus:>14.4f}  {c.margins.delay_s:>13.4f}s" for c in r.plants)
            mark = "yes" + ("  ← lowest" if r.order == low else "") if r.met else f"no ({r.binding})"
            lines.append(f"{r.order:>5}  {r.objective_db:>+12.3f}  {cells}  {mark}")
        for order, why in sorted(self.failed.items()):
            lines.append(f"order {order}: {why}")
        lines.append(f"lowest order meeting everything: {low}" if low is not None
                     else "no order in the range meets everything")
        if self.bound is not None:
            lines.append(self.bound.text())
            best = max(self.rows, key=lambda r: r.objective_db)
            share = self.bound.fraction(best.objective_db)
            ceiling = self.bound.ceiling_db
            lines.append(f"order {best.order} reaches {best.objective_db:+.3f} dB: "
                         f"{self.bound.margin_db - best.objective_db:.3f} dB below what {self.bound.limiting.name} "
                         f"reaches alone ({self.bound.margin_db:+.3f} dB"
                         + (f", {100 * share:.0f} % of it" if share is not None else "") + ")"
                         + (f", {ceiling - best.objective_db:.3f} dB below the ceiling {ceiling:+.3f} dB"
                            if math.isfinite(ceiling) else ""))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The rows and the lowest order, JSON-ready.

        Returns
        -------
        dict
        """
        return {"source": self.source, "lowest_met": self.lowest_met, "rows": [r.to_dict() for r in self.rows],
                "failed": {str(k): v for k, v in self.failed.items()},
                "lti_bound": self.bound.to_dict() if self.bound is not None else None}

    def plot(self, ax: object = None) -> Figure:
        """The objective against the order (the LTI bound's two lines, the lowest order meeting everything, the
        orders with no stabilising start shaded) and, below it, the worst modulus margin over the plants.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw the objective (then the ΔM panel is left out); a new two-panel figure when None.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt
        from matplotlib.ticker import MaxNLocator

        if ax is None:
            fig, (ax, low) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
        else:
            fig, low = ax.figure, None
        orders = [r.order for r in self.rows]
        ax.plot(orders, [r.objective_db for r in self.rows], "o-", color="C0", lw=2, zorder=3,
                label="smallest template margin")
        ax.axhline(0.0, color="grey", lw=0.8)
        if self.bound is not None:
            ax.axhline(self.bound.margin_db, color="C0", ls="--", lw=1,
                       label=f"reached by {self.bound.limiting.name} alone, LTI ({self.bound.margin_db:+.2f} dB)")
            if math.isfinite(self.bound.ceiling_db):
                ax.axhline(self.bound.ceiling_db, color="C3", ls=":", lw=1.2,
                           label=f"ceiling: no controller exceeds ({self.bound.ceiling_db:+.2f} dB)")
        if self.lowest_met is not None:
            ax.axvline(self.lowest_met, color="C2", ls=":", label=f"lowest order meeting everything ({self.lowest_met})")
        for k, order in enumerate(sorted(self.failed)):  # no controller there: shaded, not drawn as a value
            for a_ in (ax, low) if low is not None else (ax,):
                a_.axvspan(order - 0.4, order + 0.4, color="C3", alpha=0.12,
                           label="no start stabilises every plant" if k == 0 and a_ is ax else None)
        every = sorted({*orders, *self.failed})
        ax.set_xlim(every[0] - 0.5, every[-1] + 0.5)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel("smallest template margin (dB)")
        ax.set_title(f"{self.source}: order versus performance" if self.source else "order versus performance",
                     fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", loc="lower right")
        if low is not None:
            low.plot(orders, [min(c.margins.modulus for c in r.plants) for r in self.rows], "s-", color="C1", ms=4)
            low.set_ylim(0.0, max(1.0, *(c.margins.modulus for r in self.rows for c in r.plants)) * 1.05)
            low.set_ylabel("worst ΔM over the plants")
            low.set_xlabel("controller order nS")
            low.grid(True, alpha=0.3)
        else:
            ax.set_xlabel("controller order nS")
        fig.tight_layout()
        return fig


class _Program:
    """The NLP of the module docstring for one spec and one order, with helpers to build and check controllers."""

    def __init__(self, spec: DesignSpec, order: int, grid_points: int = 100):
        self.spec, self.order = spec, order
        self.Ts = spec.plant.Ts
        self.plants = [spec.plant, *spec.checks]
        self.m = order - (spec.HS.size - 1)
        if self.m < 0:
            raise InputError(f"{spec.source}: order {order} is below the degree {spec.HS.size - 1} of H_S")
        self.n = 2 * self.m + 1
        self.fine = verification_grid()
        self.grid = program_grid(spec, grid_points)

    def controller(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """R, S of the family at x."""
        x = np.asarray(x, float)
        return poly_mul(self.spec.HR, x[: self.m + 1]), poly_mul(self.spec.HS, np.concatenate([[1.0], x[self.m + 1:]]))

    def parameters(self, R, S) -> np.ndarray:
        """x of a controller of this order (R', S' padded with zeros; S' normalised to s'_0 = 1)."""
        Rp = divide_exact(np.asarray(R, float), self.spec.HR, name="R", factor="H_R")
        Sp = divide_exact(np.asarray(S, float), self.spec.HS, name="S", factor="H_S")
        Rp, Sp = Rp / Sp[0], Sp / Sp[0]
        if Rp.size > self.m + 1 or Sp.size > self.m + 1:
            raise InputError(f"a controller of order {Sp.size - 1 + self.spec.HS.size - 1} is no start at order "
                             f"{self.order}")
        return np.concatenate([np.pad(Rp, (0, self.m + 1 - Rp.size)), np.pad(Sp, (0, self.m + 1 - Sp.size))[1:]])

    def verify(self, R, S) -> list[PlantCheck]:
        return [check_plant(p, R, S, self.spec.templates, self.fine) for p in self.plants]

    def _affine(self, plant, omega):
        """Complex matrices (M, m) with R(ω) = M_R x + m_R etc. for the plant at ω: a dict of the four products."""
        e = np.exp(-1j * np.outer(omega, np.arange(self.m + 1)))
        hr, hs = freq_response(self.spec.HR, omega), freq_response(self.spec.HS, omega)
        MR = np.hstack([hr[:, None] * e, np.zeros((omega.size, self.m))])
        mR = np.zeros(omega.size, complex)
        MS = np.hstack([np.zeros((omega.size, self.m + 1)), hs[:, None] * e[:, 1:]])
        mS = hs * e[:, 0]
        a, qb = freq_response(plant.A, omega), freq_response(delayed(plant.B, plant.delay), omega)
        parts = {"A": a, "qB": qb}
        out = {"P": (a[:, None] * MS + qb[:, None] * MR, a * mS + qb * mR)}
        for fn, (left, right) in _NUMERATOR.items():
            M, c = (MS, mS) if right == "S" else (MR, mR)
            out[fn] = (parts[left][:, None] * M, parts[left] * c)
        return out

    def matrices(self, grids, x0):
        """The rows of every (plant, template) pair on its grid, stacked: N_F = M_F x + c_F and P = M_P x + c_P
        (complex), each row divided by b|P| of the start, and b² per row."""
        MF, cF, MP, cP, b2 = [], [], [], [], []
        for (i, k), omega in grids.items():
            template = self.spec.templates[k]
            b = template.bound(omega, self.Ts)
            keep = np.isfinite(b)
            omega, b = omega[keep], b[keep]
            if omega.size == 0:
                continue
            aff = self._affine(self.plants[i], omega)
            M_P, c_P = aff["P"]
            M_F, c_F = aff[template.function]
            scale = b * np.maximum(np.abs(M_P @ x0 + c_P), 1e-150)
            MF.append(M_F / scale[:, None])
            cF.append(c_F / scale)
            MP.append(M_P / scale[:, None])
            cP.append(c_P / scale)
            b2.append(b**2)
        return tuple(np.concatenate(v) for v in (MF, cF, MP, cP, b2))

    def solve(self, x0: np.ndarray, grids: dict, max_iter: int) -> tuple[np.ndarray, str, int]:
        """IPOPT from x0; the returned point is IPOPT's when it stabilises every plant, else the best iterate that
        does and holds the grid rows (tracked at every iteration)."""
        MF, cF, MP, cP, b2 = self.matrices(grids, x0)
        x = ca.MX.sym("x", self.n)
        u = ca.MX.sym("u")

        def sq(M, c):
            return (ca.mtimes(ca.DM(M.real), x) + c.real) ** 2 + (ca.mtimes(ca.DM(M.imag), x) + c.imag) ** 2

        g = ca.log(sq(MF, cF)) - ca.log(sq(MP, cP)) - np.log(b2) - u  # u = −t ln 10 / 10: the margin in nepers²
        R0, S0 = self.controller(x0)
        u0 = -self.grid_margin(R0, S0, grids) * math.log(10) / 10 + 1e-3
        solver = IpoptSolver("order_design", {"x": ca.vertcat(x, u), "f": u, "g": g},
                             {"ipopt.max_iter": max_iter, "ipopt.tol": 1e-8,
                              "ipopt.mu_init": 1e-6},  # a larger barrier pushes t down across thousands of rows
                             callback=lambda nx, ng, _, flag: _Tracker(self, nx, ng, flag))
        sol, run = solver.solve(x0=np.concatenate([x0, [u0]]), lbx=-np.inf, ubx=np.inf, lbg=-np.inf, ubg=0.0)
        tracker, status, iterations = solver.callback, run.status, run.iterations
        x1 = np.array(sol["x"]).ravel()[: self.n]
        if np.all(np.isfinite(x1)) and self.stable(x1):
            return x1, status, iterations
        if tracker.best is not None:
            if status == "User_Requested_Stop" and tracker.unstable >= tracker.patience:
                status = f"stopped after {tracker.patience} iterates that destabilise a loop"
            return tracker.best[1], f"{status}; the best stable iterate kept", iterations
        return x1, status, iterations

    def stable(self, x) -> bool:
        from greybox.polynomials import is_stable
        from greybox.rs import closed_loop_polynomial

        R, S = self.controller(x)
        return all(is_stable(closed_loop_polynomial(p.A, p.B, p.delay, R, S)) for p in self.plants)

    def grid_margin(self, R, S, grids) -> float:
        """The smallest margin in dB over the program's grids (not the fine one)."""
        from .sensitivity import Loop

        worst = math.inf
        for (i, k), omega in grids.items():
            p, t = self.plants[i], self.spec.templates[k]
            b = t.bound(omega, self.Ts)
            keep = np.isfinite(b)
            if not keep.any():
                continue
            mag = np.abs(Loop(p.A, p.B, p.delay, R, S, self.Ts).response(t.function, omega[keep]))
            worst = min(worst, float(np.min(20 * np.log10(b[keep] / np.maximum(mag, 1e-300)))))
        return worst

    def add_points(self, grids, R, S, level_db) -> int:
        """Add the fine-grid frequencies where a pair's margin is below ``level_db`` − 0.01 dB (local minima, up to
        20 per pair); returns how many were added."""
        from .sensitivity import Loop

        added = 0
        for (i, k), omega in grids.items():
            p, t = self.plants[i], self.spec.templates[k]
            b = t.bound(self.fine, self.Ts)
            keep = np.isfinite(b)
            if not keep.any():
                continue
            w = self.fine[keep]
            margin = 20 * np.log10(b[keep] / np.maximum(np.abs(Loop(p.A, p.B, p.delay, R, S, self.Ts)
                                                                 .response(t.function, w)), 1e-300))
            low = np.flatnonzero((margin < level_db - 0.01)
                                 & (margin <= np.roll(margin, 1)) & (margin <= np.roll(margin, -1)))
            if low.size:
                new = w[low[np.argsort(margin[low])[:20]]]
                grids[(i, k)] = np.union1d(omega, new)
                added += new.size
        return added


class _Tracker(_StopCallback):
    """IPOPT's iteration callback: stops on Ctrl-C, and keeps the iterate with the smallest u among those that hold
    every grid row and stabilise every plant (IPOPT's iterates may leave both on the way)."""

    def __init__(self, program: _Program, nx: int, ng: int, flag, patience: int = 12):
        super().__init__(nx, ng, 0, flag)
        self.program, self.best, self.patience, self.unstable = program, None, patience, 0

    def eval(self, arg):
        z, g = np.array(arg[0]).ravel(), np.array(arg[2]).ravel()
        x = z[:-1]
        stable = self.program.stable(x)
        self.unstable = 0 if stable else self.unstable + 1
        if stable and g.size and np.max(g) <= 1e-9 and (self.best is None or z[-1] < self.best[0]):
            self.best = (float(z[-1]), x.copy())
        # an iterate that stays unstable rarely comes back: stop, and restart from the best stable one
        give_up = self.best is not None and self.unstable >= self.patience
        return [1 if self.flag.requested or give_up else 0]


def program_grid(spec: DesignSpec, points: int = 100) -> np.ndarray:
    """The program's grid: ``points`` log-spaced frequencies on [10⁻³·π, π] rad/sample, the template band edges, and
    seven points across each lightly damped plant pole (|z| > 0.9), where a closed-loop pole may cross the unit
    circle between coarser points.

    Parameters
    ----------
    spec : DesignSpec
        Plants and templates.
    points : int
        Log-spaced points.

    Returns
    -------
    numpy.ndarray
        ω in rad/sample.
    """
    from greybox.rs import frequency_grid

    Ts = spec.plant.Ts
    extra = [2 * math.pi * f * Ts for t in spec.templates for f in t.band(Ts)]
    for p in [spec.plant, *spec.checks]:
        for z in np.roots(p.A) if p.A.size > 1 else []:
            if abs(z) > 0.9 and z.imag > 0:
                w0, width = float(np.angle(z)), max(1e-4, -math.log(abs(z)))
                extra += [w0 + k * width for k in (-3, -2, -1, 0, 1, 2, 3)]
    return frequency_grid(points, lowest=1e-3, spacing="log", extra=[w for w in extra if 0 < w <= math.pi])


def _objective(checks) -> float:
    return smallest_margin(checks)[0] if all(c.stable for c in checks) else -math.inf


def refine_order(spec: DesignSpec, order: int, starts: Sequence[tuple[str, np.ndarray, np.ndarray]], *,
                 keep: Sequence[tuple[str, np.ndarray, np.ndarray]] = (), max_iter: int = 150, rounds: int = 4,
                 refine_best: int = 2, grid_points: int = 100,
                 always: Sequence[tuple[str, np.ndarray, np.ndarray]] = (),
                 progress: Callable[[int, int], None] | None = None) -> OrderResult:
    """The best controller of ``order`` for the spec's templates on every plant, from each start (module docstring).

    Parameters
    ----------
    spec : DesignSpec
        The spec: fixed parts, templates (margins included), the nominal and the check plants.
    order : int
        nS of the controller, fixed parts included.
    starts : sequence of (name, R, S)
        Start controllers of order ≤ ``order`` (padded with zeros), fixed parts included.
    keep : sequence of (name, R, S)
        Controllers that are candidates as they are, verified but not refined (the previous order's optimum).
    max_iter : int
        IPOPT iterations per solve.
    rounds : int
        Solves per start (each from the previous one's point, the grid grown by the fine grid's worst points).
    refine_best : int
        How many starts are refined: the best ones on the verification grid (stable ones first).
    grid_points : int
        Log-spaced points of the program's grid (:func:`program_grid`).
    always : sequence of (name, R, S)
        Starts refined in addition to the ``refine_best`` best ones (the continuation of a curve).
    progress : callable, optional
        ``progress(done, total)`` after each start.

    Returns
    -------
    OrderResult
        The best verified controller over the starts (a start itself when no solve improves on it).

    Raises
    ------
    InputError
        When the order is below deg H_S or a start is of higher order.
    ComputationError
        When no start and no refinement stabilises every plant.
    """
    t0 = time.perf_counter()
    prog = _Program(spec, order, grid_points)
    best = None  # (objective, R, S, checks, start name, status)
    report = []
    candidates = []
    every = [*((n, r, s_, False) for n, r, s_ in keep), *((n, r, s_, True) for n, r, s_ in starts),
             *((n, r, s_, "always") for n, r, s_ in always)]
    forced = []
    for name, R0, S0, solve in every:
        x0 = prog.parameters(R0, S0)
        checks0 = prog.verify(*prog.controller(x0))
        obj0 = _objective(checks0)
        report.append({"start": name, "start_objective_db": obj0 if math.isfinite(obj0) else None,
                       "refined_objective_db": None, "status": "not refined" if solve else "kept as it is"})
        if best is None or obj0 > best[0]:
            best = (obj0, *prog.controller(x0), checks0, name, "kept as it is")
        if solve == "always":
            forced.append((obj0, len(report) - 1, x0))
        elif solve:
            candidates.append((obj0, len(report) - 1, x0))
    # the stable starts first, best first; an unstable start only when no start is stable
    candidates.sort(key=lambda c: -c[0])
    stable = [c for c in candidates if math.isfinite(c[0])]
    chosen = forced + (stable or candidates)[:refine_best]
    for done, (obj0, index, x0) in enumerate(chosen, 1):
        grids = {(i, k): prog.grid for i in range(len(prog.plants)) for k in range(len(spec.templates))}
        x, current, status = x0, obj0, "not solved"
        for _ in range(rounds):
            x1, status, _iters = prog.solve(x, grids, max_iter)
            if not (np.all(np.isfinite(x1)) and prog.stable(x1)):
                status += "; unstable closed loop"
                break
            R1, S1 = prog.controller(x1)
            checks1 = prog.verify(R1, S1)
            obj1 = _objective(checks1)
            if obj1 > best[0]:
                best = (obj1, R1, S1, checks1, report[index]["start"], status)
            level = prog.grid_margin(R1, S1, grids)
            added = prog.add_points(grids, R1, S1, level)
            gained = obj1 > current + 0.01
            if obj1 > current:
                x, current = x1, obj1
            if not (added or gained):
                break
        report[index].update(refined_objective_db=current if math.isfinite(current) else None, status=status)
        if progress is not None:
            progress(done, len(chosen))
    if best is None or not math.isfinite(best[0]):
        raise ComputationError(f"{spec.source}: no controller of order {order} found that stabilises every plant "
                               f"(starts: {', '.join(s[0] for s in starts) or 'none'})")
    obj, R, S, checks, name, status = best
    margin, where = smallest_margin(checks)
    met = all(c.stable for c in checks) and all(t.satisfied for c in checks for t in c.templates)
    return OrderResult(order, R, S, margin, where, checks, met, name, status, report, time.perf_counter() - t0)


def reduced_starts(spec: DesignSpec, R: np.ndarray, S: np.ndarray, order: int) -> list[tuple[str, np.ndarray,
                                                                                              np.ndarray]]:
    """The full controller reduced to ``order``: balanced truncation, then weighted with each plant; the full
    controller itself when it is of ``order`` or lower.

    Parameters
    ----------
    spec : DesignSpec
        Fixed parts and plants.
    R, S : numpy.ndarray
        The full (Youla) controller.
    order : int
        The target nS.

    Returns
    -------
    list of (name, R, S)
    """
    from .reduction import reduce_controller

    def trim(p):  # trailing round-off of the Bezout and Youla algebra
        p = np.asarray(p, float)
        keep = np.nonzero(np.abs(p) > 1e-12 * np.abs(p).max())[0]
        return p[: keep[-1] + 1] if keep.size else p[:1]

    R, S = trim(R), trim(S)
    full = S.size - 1
    if order >= full:
        return [(f"the full controller (nS = {full})", R, S)]
    out = []
    for plant in [None, *[spec.plant, *spec.checks]]:
        what = "balanced reduction" if plant is None else f"reduction weighted for {plant.name}"
        try:
            red = reduce_controller(R, S, spec.plant.Ts, order, HS=spec.HS, HR=spec.HR,
                                    plant=None if plant is None else (plant.A, plant.B, plant.delay))
        except (InputError, ComputationError, np.linalg.LinAlgError, ValueError):
            continue
        if np.all(np.isfinite(red.R)) and np.all(np.isfinite(red.S)):
            out.append((what, red.R, red.S))
    return out


def padded_controller(R: np.ndarray, S: np.ndarray, plants: Sequence[tuple], *, HR: np.ndarray, HS: np.ndarray,
                      rng: np.random.Generator, size: float = 1e-5, tries: int = 8
                      ) -> tuple[float, float | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A controller one order up that is the same controller: R, S times (1 + c q⁻¹) (a closed-loop pole at −c),
    c drawn in ±[0.2, 0.6], and that padding with every coefficient of R' = R/H_R and of S'/s'_0 = S/(H_S s'_0) beyond
    the first perturbed by ``size`` relative, halved until every plant's closed loop is stable.

    Parameters
    ----------
    R, S : numpy.ndarray
        The controller, fixed parts included, q⁰ term first.
    plants : sequence of (A, B, d)
        The plants whose closed loops must stay stable.
    HR, HS : numpy.ndarray
        The fixed parts (they divide R and S).
    rng : numpy.random.Generator
        The draws (c, then the perturbation's directions).
    size : float
        Relative perturbation.
    tries : int
        Halvings at most.

    Returns
    -------
    (c, size, R_padded, S_padded, R_perturbed, S_perturbed)
        ``size`` is the perturbation kept, None when none stabilised every plant (then the perturbed pair is the
        padded one itself).
    """
    from greybox.polynomials import is_stable
    from greybox.rs import closed_loop_polynomial

    c = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.6)
    Rc, Sc = poly_mul(R, [1.0, c]), poly_mul(S, [1.0, c])
    Rp = divide_exact(Rc, HR, name="R", factor="H_R")
    Sp = divide_exact(Sc, HS, name="S", factor="H_S")
    dR, dS = rng.standard_normal(Rp.size), rng.standard_normal(Sp.size - 1)
    for _ in range(tries):
        Rt = poly_mul(HR, Rp * (1 + size * dR))
        St = poly_mul(HS, np.concatenate([Sp[:1], Sp[1:] * (1 + size * dS)]))
        if all(is_stable(closed_loop_polynomial(A, B, d, Rt, St)) for A, B, d in plants):
            return c, size, Rc, Sc, Rt, St
        size /= 2
    return c, None, Rc, Sc, Rc, Sc


def padded_start(spec: DesignSpec, previous: OrderResult, *, seed: int = 0, size: float = 1e-5,
                 tries: int = 8) -> tuple[str, np.ndarray, np.ndarray]:
    """The order-N optimum as a start for N + 1 (:func:`padded_controller` on the spec's plants): R, S times
    (1 + c q⁻¹) (the same controller, a closed-loop pole at −c), c drawn in ±[0.2, 0.6], then every coefficient
    perturbed by ``size`` relative, halved until every plant's closed loop is stable.

    Parameters
    ----------
    spec : DesignSpec
        The plants.
    previous : OrderResult
        The order-N result.
    seed : int
        The draws' seed.
    size : float
        Relative perturbation.
    tries : int
        Halvings at most (the unperturbed padding is stable when the previous result is).

    Returns
    -------
    (name, R, S)
    """
    plants = [(p.A, p.B, p.delay) for p in [spec.plant, *spec.checks]]
    c, kept, _, _, R, S = padded_controller(previous.R, previous.S, plants, HR=spec.HR, HS=spec.HS,
                                            rng=np.random.default_rng(seed + previous.order), size=size, tries=tries)
    if kept is None:
        return (f"order {previous.order} optimum padded (c = {c:+.3f})", R, S)
    return (f"order {previous.order} optimum padded (c = {c:+.3f}, perturbed {kept:.1e})", R, S)


def pole_placement(spec: DesignSpec) -> tuple[np.ndarray, np.ndarray]:
    """The spec's pole-placement controller (Bezout, fixed parts included), another start for a curve.

    Parameters
    ----------
    spec : DesignSpec
        The spec.

    Returns
    -------
    (R, S)
    """
    from .poles import desired_polynomial
    from .youla import CentralSolution

    p = spec.plant
    P = desired_polynomial(spec.poles, p.Ts, p.A, where=f"{spec.source}: [design].poles")
    _, bez = CentralSolution.solve(p.A, p.B, p.delay, P, HS=spec.HS, HR=spec.HR, Ts=p.Ts)
    return bez.R, bez.S


def order_curve(spec: DesignSpec, orders: Sequence[int], R: np.ndarray, S: np.ndarray, *, max_iter: int = 150,
                others: Sequence[tuple[str, np.ndarray, np.ndarray]] = (), seed: int = 0,
                progress: Callable[[int, int], None] | None = None) -> OrderCurve:
    """:func:`refine_order` at every order, from the reductions of the full controller (R, S) and from the previous
    order's optimum padded (:func:`padded_start`): a curve that never gets worse with the order.

    Parameters
    ----------
    spec : DesignSpec
        The spec.
    orders : sequence of int
        Increasing orders.
    R, S : numpy.ndarray
        The full controller (the Youla design).
    max_iter : int
        IPOPT iterations per solve.
    others : sequence of (name, R, S)
        Further controllers reduced to every order as starts (the pole-placement one, :func:`pole_placement`).
    seed : int
        The seed of the continuation's perturbations (:func:`padded_start`).
    progress : callable, optional
        ``progress(done, total)`` after each order.

    Returns
    -------
    OrderCurve
    """
    rows: list[OrderResult] = []
    failed: dict[int, str] = {}
    orders = sorted(set(int(o) for o in orders))
    for done, order in enumerate(orders, 1):
        starts = reduced_starts(spec, R, S, order)
        for label, Ro, So in others:
            starts += [(f"{label}: {name}", r, s_) for name, r, s_ in reduced_starts(spec, Ro, So, order)]
        keep, always = [], []
        if rows and rows[-1].order == order - 1:
            always = [padded_start(spec, rows[-1], seed=seed)]
            keep.append((f"order {order - 1} optimum, R and S times (1 + 0.5 q⁻¹)", poly_mul(rows[-1].R, [1.0, 0.5]),
                         poly_mul(rows[-1].S, [1.0, 0.5])))
        try:
            rows.append(refine_order(spec, order, starts, keep=keep, always=always, max_iter=max_iter))
        except ComputationError:
            failed[order] = "no start stabilises every plant" if starts or keep or always else "no start"
        if progress is not None:
            progress(done, len(orders))
    if not rows:
        raise ComputationError(f"{spec.source}: no controller of order {orders[0]}..{orders[-1]} found that stabilises "
                               "every plant")
    return OrderCurve(rows, spec.source, failed)

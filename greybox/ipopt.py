"""IPOPT through CasADi's ``nlpsol``, set up one way for every fit of the package.

:class:`IpoptSolver` builds the solver once from an NLP dict and the fit's own tuned options (merged over the quiet
defaults :data:`QUIET`), installs the Ctrl-C hook of :mod:`greybox.interrupt` (an iteration callback that stops IPOPT
at its next iteration; leaving :meth:`IpoptSolver.solve` then raises KeyboardInterrupt), and reads IPOPT's statistics
into an :class:`IpoptOutcome`: the return status, a success flag, a one-line message, the iteration count, the wall
time and, when asked, IPOPT's per-iteration log.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import casadi as ca

from .interrupt import deferred_interrupt, stop_callback

__all__ = ["QUIET", "SUCCESS", "IpoptOutcome", "IpoptSolver", "OracleCallback", "ipopt_options", "status_message",
           "succeeded"]

QUIET = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
"""The options every fit starts from: no IPOPT banner, no output, no timing table."""

SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""The return statuses that count as converged (besides CasADi's own ``success`` flag)."""

_MESSAGES = {
    "Solve_Succeeded": "converged to the tolerance",
    "Solved_To_Acceptable_Level": "converged to the acceptable tolerance",
    "Feasible_Point_Found": "found a feasible point",
    "Infeasible_Problem_Detected": "the constraints are locally infeasible",
    "Search_Direction_Becomes_Too_Small": "stopped: the search direction became too small",
    "Diverging_Iterates": "the iterates diverged",
    "User_Requested_Stop": "stopped on request (Ctrl-C or the iteration callback)",
    "Maximum_Iterations_Exceeded": "stopped at the iteration limit",
    "Maximum_CpuTime_Exceeded": "stopped at the CPU-time limit",
    "Maximum_WallTime_Exceeded": "stopped at the wall-time limit",
    "Restoration_Failed": "the restoration phase failed to find a better point",
    "Error_In_Step_Computation": "the step could not be computed (singular or ill-conditioned system)",
    "Not_Enough_Degrees_Of_Freedom": "fewer free variables than equality constraints",
    "Invalid_Problem_Definition": "the problem is not well defined",
    "Invalid_Option": "an IPOPT option is not valid",
    "Invalid_Number_Detected": "a function returned NaN or infinity",
    "Unrecoverable_Exception": "IPOPT stopped on an unrecoverable exception",
    "NonIpopt_Exception_Thrown": "a function evaluation raised an exception",
    "Insufficient_Memory": "IPOPT ran out of memory",
    "Internal_Error": "IPOPT reported an internal error",
}


def ipopt_options(overrides: Mapping | None = None) -> dict:
    """:data:`QUIET` with ``overrides`` on top (a fit's tuned options: ``{"ipopt.tol": 1e-10, ...}``).

    Parameters
    ----------
    overrides : mapping, optional
        nlpsol options (``ipopt.*`` for IPOPT itself).

    Returns
    -------
    dict
        A new dict.
    """
    return {**QUIET, **dict(overrides or {})}


def succeeded(stats: Mapping) -> bool:
    """Whether an ``nlpsol`` statistics dict says converged: CasADi's ``success`` or a status in :data:`SUCCESS`.

    Parameters
    ----------
    stats : mapping
        ``solver.stats()``.

    Returns
    -------
    bool
    """
    return bool(stats.get("success")) or stats.get("return_status") in SUCCESS


def status_message(status: str, iterations: int | None = None) -> str:
    """One line for a person: what IPOPT's return status means.

    Parameters
    ----------
    status : str
        IPOPT's ``return_status``.
    iterations : int, optional
        Appended to the message.

    Returns
    -------
    str
        For example ``"converged to the tolerance (12 iterations)"``; an unknown status is quoted as it is.
    """
    text = _MESSAGES.get(status, f"IPOPT returned {status}")
    return text if iterations is None else f"{text} ({iterations} iteration{'' if iterations == 1 else 's'})"


@dataclass(frozen=True)
class IpoptOutcome:
    """What one IPOPT solve reports.

    Attributes
    ----------
    status : str
        IPOPT's ``return_status`` ("?" when absent).
    success : bool
        :func:`succeeded`.
    message : str
        :func:`status_message` of the status and the iterations.
    iterations : int
        IPOPT's ``iter_count``.
    time_s : float
        Wall time of the solve.
    log : dict of str to list of float, or None
        With ``log=True``: IPOPT's per-iteration record (``obj``, ``inf_pr``, ``inf_du``, ``mu``, ``d_norm``,
        ``alpha_pr``, ``alpha_du``, ...), one entry per iteration (iteration 0 first).
    stats : dict
        The whole ``solver.stats()``.
    """

    status: str
    success: bool
    message: str
    iterations: int
    time_s: float
    log: dict | None = None
    stats: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_stats(cls, stats: Mapping, time_s: float, log: bool = False) -> IpoptOutcome:
        """Read ``solver.stats()``.

        Parameters
        ----------
        stats : mapping
            ``solver.stats()``.
        time_s : float
            The solve's wall time.
        log : bool
            Keep IPOPT's per-iteration record.

        Returns
        -------
        IpoptOutcome
        """
        status = str(stats.get("return_status", "?"))
        iterations = int(stats.get("iter_count", 0))
        record = None
        if log:
            record = {k: [float(v) for v in values] for k, values in dict(stats.get("iterations") or {}).items()}
        return cls(status, succeeded(stats), status_message(status, iterations), iterations, float(time_s), record,
                   dict(stats))

    def to_dict(self) -> dict:
        """``{status, success, message, iterations, time_s}`` (and ``log`` when kept), for JSON.

        Returns
        -------
        dict
        """
        out = {"status": self.status, "success": self.success, "message": self.message, "iterations": self.iterations,
               "time_s": self.time_s}
        if self.log is not None:
            out["log"] = self.log
        return out


class IpoptSolver:
    """An IPOPT ``nlpsol`` built once, with the Ctrl-C hook, solved from as many starts as needed.

    Parameters
    ----------
    name : str
        The solver's name (CasADi's).
    nlp : dict
        ``{"x": ..., "f": ...}`` and optionally ``"g"`` and ``"p"`` (CasADi symbols).
    options : mapping, optional
        The fit's options over :data:`QUIET` (``ipopt.tol``, ``ipopt.max_iter``, ``hess_lag``, ...). The iteration
        callback is the helper's: do not pass ``iteration_callback``.
    on_iteration : callable, optional
        Called at every IPOPT iteration without arguments (progress reports).
    callback : callable, optional
        ``callback(nx, ng, np, flag)`` returns the iteration callback to use instead of
        :func:`greybox.interrupt.stop_callback` (a subclass of its class that also tracks iterates); it must stop
        when ``flag.requested`` is set. Not together with ``on_iteration``.
    log : bool
        Keep IPOPT's per-iteration record in each :class:`IpoptOutcome`.

    Attributes
    ----------
    solver : casadi.Function
        The nlpsol.
    callback : casadi.Callback
        The iteration callback (referenced here for the solver's lifetime: IPOPT calls it by reference).
    interrupt : greybox.interrupt.deferred_interrupt
        The Ctrl-C flag of the running solve.
    """

    def __init__(self, name: str, nlp: Mapping, options: Mapping | None = None, *,
                 on_iteration: Callable[[], None] | None = None,
                 callback: Callable[[int, int, int, deferred_interrupt], ca.Callback] | None = None, log: bool = False):
        if options is not None and "iteration_callback" in options:
            raise ValueError("IpoptSolver installs its own iteration_callback; pass callback= instead")
        if callback is not None and on_iteration is not None:
            raise ValueError("give on_iteration or callback, not both")
        sizes = [int(nlp[k].numel()) if k in nlp else 0 for k in ("x", "g", "p")]
        self.interrupt = deferred_interrupt()
        if callback is None:
            self.callback = stop_callback(*sizes, self.interrupt, on_iteration)
        else:
            self.callback = callback(*sizes, self.interrupt)
        self.log = bool(log)
        self.solver = ca.nlpsol(name, "ipopt", dict(nlp), {**ipopt_options(options), "iteration_callback": self.callback})

    def solve(self, **arguments) -> tuple[dict, IpoptOutcome]:
        """One solve; Ctrl-C stops IPOPT at its next iteration and raises KeyboardInterrupt here.

        Parameters
        ----------
        **arguments
            The nlpsol's inputs: ``x0``, ``lbx``, ``ubx``, ``lbg``, ``ubg``, ``p``, ...

        Returns
        -------
        dict
            The nlpsol's outputs (``x``, ``f``, ``g``, ... as CasADi DM).
        IpoptOutcome
            Status, success, message, iterations, time (and the log when kept).
        """
        t0 = time.perf_counter()
        self.interrupt.requested = False
        with self.interrupt:
            solution = self.solver(**arguments)
        return solution, IpoptOutcome.from_stats(self.solver.stats(), time.perf_counter() - t0, self.log)


_ROLES = {"grad_f": (("x", "p"), ("f", "grad_f_x")), "jac_g": (("x", "p"), ("g", "jac_g_x")),
          "hess_lag": (("x", "p", "lam_f", "lam_g"), ("triu_hess_gamma_x_x",))}


class OracleCallback(ca.Callback):
    """A CasADi Callback in the role of one of IPOPT's derivative functions (the nlpsol options ``grad_f``,
    ``jac_g`` and ``hess_lag``): the role's input and output names and dense inputs of the given sizes. A subclass
    sets its own attributes, calls this constructor, and defines ``get_sparsity_out`` and ``eval``.

    Parameters
    ----------
    role : {"grad_f", "jac_g", "hess_lag"}
        Inputs (x, p) or (x, p, lam_f, lam_g); outputs (f, grad_f_x), (g, jac_g_x) or (triu_hess_gamma_x_x,).
    sizes : sequence of int
        The sizes of the inputs, in order.
    name : str, optional
        The Function's name (``nlp_<role>`` by default).
    """

    def __init__(self, role: str, sizes, name: str | None = None):
        ca.Callback.__init__(self)
        self._names_in, self._names_out = _ROLES[role]
        self._sizes = tuple(int(s) for s in sizes)
        self.construct(name or f"nlp_{role}", {"enable_fd": False})

    def get_n_in(self):
        return len(self._names_in)

    def get_n_out(self):
        return len(self._names_out)

    def get_name_in(self, i):
        return self._names_in[i]

    def get_name_out(self, i):
        return self._names_out[i]

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._sizes[i], 1)

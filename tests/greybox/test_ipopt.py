"""The IPOPT helper (greybox.ipopt) on problems with closed-form optima.

References: Rosenbrock's minimum (1, 1); the projection max(p, 1) of min (x − p)² subject to x ≥ 1; IPOPT's own
iteration limit and stop request, read back from CasADi's statistics.
"""

import os
import signal

import casadi as ca
import numpy as np
import pytest

from greybox.interrupt import _StopCallback
from greybox.ipopt import QUIET, IpoptOutcome, IpoptSolver, ipopt_options, status_message, succeeded


def rosenbrock():
    x = ca.MX.sym("x", 2)
    return {"x": x, "f": (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2}


def test_rosenbrock_converges_quietly_with_its_log(capfd):
    solver = IpoptSolver("rosenbrock", rosenbrock(), {"ipopt.tol": 1e-12}, log=True)
    sol, run = solver.solve(x0=[-1.2, 1.0])
    np.testing.assert_allclose(np.array(sol["x"]).ravel(), [1.0, 1.0], atol=1e-8)
    assert (run.status, run.success) == ("Solve_Succeeded", True)
    assert run.message == f"converged to the tolerance ({run.iterations} iterations)"
    assert run.iterations > 5 and run.time_s > 0
    assert len(run.log["obj"]) == run.iterations + 1  # iteration 0 is the start
    assert run.log["obj"][0] == pytest.approx(24.2)  # f(−1.2, 1) = 2.2² + 100·0.44²
    assert run.log["obj"][-1] == pytest.approx(float(sol["f"]), abs=1e-15)
    assert run.to_dict()["log"] is run.log
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # QUIET: no banner, no iteration table, no timing


def test_the_iteration_limit_is_no_success():
    run = IpoptSolver("rosenbrock", rosenbrock(), {"ipopt.max_iter": 2}).solve(x0=[-1.2, 1.0])[1]
    assert (run.status, run.success, run.iterations, run.log) == ("Maximum_Iterations_Exceeded", False, 2, None)
    assert run.message == "stopped at the iteration limit (2 iterations)"
    assert set(run.to_dict()) == {"status", "success", "message", "iterations", "time_s"}


def test_constraints_and_parameters_size_the_stop_callback():
    x, p = ca.MX.sym("x"), ca.MX.sym("p")
    solver = IpoptSolver("projection", {"x": x, "p": p, "f": (x - p) ** 2, "g": x}, {"ipopt.tol": 1e-10})
    for value in (-3.0, 0.5, 2.5):
        sol, run = solver.solve(x0=0.0, p=value, lbg=1.0, ubg=np.inf)
        assert run.success
        assert float(sol["x"]) == pytest.approx(max(value, 1.0), abs=1e-7)


class _StopAtOne(_StopCallback):
    def __init__(self, nx, ng, np_, flag):
        super().__init__(nx, ng, np_, flag)
        self.seen = []

    def eval(self, arg):
        self.seen.append(float(arg[1]))
        return [1 if len(self.seen) > 1 else 0]


def test_a_callback_of_ones_own_stops_without_an_interrupt():
    solver = IpoptSolver("rosenbrock", rosenbrock(), callback=_StopAtOne)
    _, run = solver.solve(x0=[-1.2, 1.0])
    assert (run.status, run.success, run.iterations) == ("User_Requested_Stop", False, 1)
    assert solver.callback.seen[0] == pytest.approx(24.2)


def test_ctrl_c_stops_ipopt_at_the_next_iteration_and_raises_after():
    calls = []

    def send_sigint():
        calls.append(1)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal (CI ignores SIGINT)
    try:
        solver = IpoptSolver("rosenbrock", rosenbrock(), {"ipopt.tol": 1e-14}, on_iteration=send_sigint)
        with pytest.raises(KeyboardInterrupt):
            solver.solve(x0=[-1.2, 1.0])
        assert solver.solver.stats()["return_status"] == "User_Requested_Stop"
        assert len(calls) == 3  # on_iteration is not called once the stop is requested
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is restored
        calls.clear()
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the next solve starts with the flag cleared
        _, run = solver.solve(x0=[-1.2, 1.0])
        assert run.success and len(calls) == run.iterations + 1
    finally:
        signal.signal(signal.SIGINT, previous)


def test_options_and_statuses():
    merged = ipopt_options({"ipopt.tol": 1e-3, "ipopt.print_level": 5})
    assert merged == {"ipopt.print_level": 5, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-3}
    assert QUIET == {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}  # not changed by the merge
    assert succeeded({"return_status": "Solved_To_Acceptable_Level"}) and succeeded({"success": True})
    assert not succeeded({"return_status": "Restoration_Failed", "success": False})
    assert status_message("Some_New_Status") == "IPOPT returned Some_New_Status"
    assert status_message("Solve_Succeeded", 1) == "converged to the tolerance (1 iteration)"
    outcome = IpoptOutcome.from_stats({}, 0.5)
    assert (outcome.status, outcome.success, outcome.iterations) == ("?", False, 0)
    with pytest.raises(ValueError, match="iteration_callback"):
        IpoptSolver("r", rosenbrock(), {"iteration_callback": None})
    with pytest.raises(ValueError, match="not both"):
        IpoptSolver("r", rosenbrock(), on_iteration=print, callback=_StopAtOne)

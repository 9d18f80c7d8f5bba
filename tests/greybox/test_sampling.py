"""Exact ZOH (2.4) and first-order sampling (2.5) against scipy, and their derivatives against finite differences."""

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as ss
from hypothesis import given
from hypothesis import strategies as st

from greybox.sampling import expm, zoh, zoh_numeric


def random_stable(seed: int, n: int, m: int, norm: float):
    """A random stable F (eigenvalues shifted into Re < 0), with Ts chosen so that ‖F·Ts‖₂ = norm."""
    rng = np.random.default_rng(seed)
    F = rng.standard_normal((n, n))
    F -= (np.linalg.eigvals(F).real.max() + rng.uniform(0.05, 1.0)) * np.eye(n)
    G = rng.standard_normal((n, m))
    Ts = norm / np.linalg.norm(F, 2)
    return F, G, Ts


def rel(x, ref):
    return np.linalg.norm(x - ref) / np.linalg.norm(ref)


def exact_expm(M: np.ndarray) -> np.ndarray:
    """A 50-digit reference exponential (mpmath), the arbiter when ours and scipy's disagree."""
    mpmath = pytest.importorskip("mpmath")
    with mpmath.workdps(50):
        return np.array(mpmath.expm(mpmath.matrix(M.tolist())).tolist(), dtype=float)


def assert_matches_scipy(ours: np.ndarray, scipy_value: np.ndarray, exact, tol: float = 1e-12):
    """Ours within ``tol`` (normwise relative) of scipy; where scipy itself is off by more than that, as it is for some
    matrices whose exponential is small (Al-Mohy–Higham picks fewer squarings), ours must be within ``tol`` of the
    50-digit reference and no farther from it than scipy is."""
    if rel(ours, scipy_value) <= tol:
        return
    truth = exact()
    assert rel(ours, truth) <= tol, (rel(ours, truth), rel(scipy_value, truth))
    assert rel(ours, truth) <= rel(scipy_value, truth)


systems = st.tuples(
    st.integers(0, 2**32 - 1), st.integers(1, 8), st.integers(1, 3), st.floats(1e-3, 50.0)
)


@given(systems)
def test_zoh_matches_scipy_to_1e_12(system):
    seed, n, m, norm = system
    F, G, Ts = random_stable(seed, n, m, norm)
    A0, B0 = zoh_numeric(F, G, Ts)
    Ad, Bd, *_ = ss.cont2discrete((F, G, np.eye(n), np.zeros((n, m))), Ts, method="zoh")
    M = np.block([[F, G], [np.zeros((m, n + m))]]) * Ts
    assert_matches_scipy(A0, Ad, lambda: exact_expm(M)[:n, :n])
    assert_matches_scipy(B0, Bd, lambda: exact_expm(M)[:n, n:])
    # and the Van Loan block exponential itself, against scipy.linalg.expm
    assert_matches_scipy(np.array(expm(ca.DM(M))), sla.expm(M), lambda: exact_expm(M))


@given(st.integers(0, 2**32 - 1), st.integers(1, 10), st.sampled_from([1e-8, 0.1, 3.0, 40.0, 1e3, 1e5]))
def test_expm_of_general_matrices(seed, n, scale):
    """Non-stable, non-normal matrices over a wide range of norms (the branch of the switch follows ‖M‖₁)."""
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    M *= scale / np.linalg.norm(M, 1)
    if scale >= 1e3:  # keep e^M representable: shift the spectrum left
        M -= (np.linalg.eigvals(M).real.max() + 1.0) * np.eye(n)
    # normwise relative error bound scales with the conditioning of the exponential; 1e-12 holds up to ‖M‖ = 40
    tol = 1e-12 if scale <= 40 else 1e-9
    assert_matches_scipy(np.array(expm(ca.DM(M))), sla.expm(M), lambda: exact_expm(M), tol)


def test_expm_edge_cases():
    np.testing.assert_array_equal(np.array(expm(ca.DM.zeros(3, 3))), np.eye(3))
    assert float(expm(ca.DM([[-2.0]]))) == pytest.approx(np.exp(-2.0), rel=1e-15)
    rot = np.array([[0.0, -np.pi], [np.pi, 0.0]])
    np.testing.assert_allclose(np.array(expm(ca.DM(rot))), -np.eye(2), atol=1e-14)


@given(systems)
def test_euler_matches_scipy_forward_difference(system):
    seed, n, m, norm = system
    F, G, Ts = random_stable(seed, n, m, norm)
    from greybox.sampling import euler

    A0, B0 = euler(ca.DM(F), ca.DM(G), Ts)
    Ad, Bd, *_ = ss.cont2discrete((F, G, np.eye(n), np.zeros((n, m))), Ts, method="euler")
    np.testing.assert_allclose(np.array(A0), Ad, rtol=0, atol=1e-15 * (1 + np.abs(Ad).max()))
    np.testing.assert_allclose(np.array(B0), Bd, rtol=0, atol=1e-15 * (1 + np.abs(Bd).max()))


@given(st.integers(0, 2**32 - 1), st.integers(1, 5), st.floats(0.05, 30.0))
def test_zoh_jacobian_matches_finite_differences(seed, n, norm):
    """∂[A0 B0]/∂F and ∂/∂G by CasADi AD against central differences of scipy's cont2discrete."""
    F, G, Ts = random_stable(seed, n, 1, norm)
    Fs, Gs = ca.MX.sym("F", n, n), ca.MX.sym("G", n, 1)
    A0, B0 = zoh(Fs, Gs, Ts)
    x = ca.vertcat(ca.vec(Fs), ca.vec(Gs))
    out = ca.vertcat(ca.vec(A0), ca.vec(B0))
    jac = np.array(ca.Function("j", [Fs, Gs], [ca.jacobian(out, x)])(F, G))

    def reference(xvec):
        Fx = xvec[: n * n].reshape(n, n, order="F")
        Gx = xvec[n * n :].reshape(n, 1, order="F")
        Ad, Bd, *_ = ss.cont2discrete((Fx, Gx, np.eye(n), np.zeros((n, 1))), Ts, method="zoh")
        return np.concatenate([Ad.ravel(order="F"), Bd.ravel(order="F")])

    x0 = np.concatenate([F.ravel(order="F"), G.ravel(order="F")])
    h = 1e-6 * max(1.0, np.abs(x0).max())
    fd = np.column_stack([(reference(x0 + h * e) - reference(x0 - h * e)) / (2 * h) for e in np.eye(x0.size)])
    scale = np.abs(fd).max() + 1e-12
    assert np.abs(jac - fd).max() / scale <= 1e-6


def test_zoh_numeric_reports_overflow():
    from greybox import ComputationError

    with pytest.raises(ComputationError, match="non-finite"):
        zoh_numeric(np.array([[800.0]]), np.array([[1.0]]), 1.0)

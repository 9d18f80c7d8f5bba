"""greybox.compiled: the native sample loop against CasADi's own fold of the same step, and the buffer binding."""

import casadi as ca
import numpy as np
import pytest

from greybox.compiled import bind, compiled_loop, compiler


def nonlinear_step():
    """A small nonlinear recursion with an output per sample: x ← tanh(A x + B z) + x0·z1, o = (x·x, z0 − x1)."""
    x, z = ca.SX.sym("x", 3), ca.SX.sym("z", 2)
    rng = np.random.default_rng(4)
    A, B = ca.DM(0.5 * rng.standard_normal((3, 3))), ca.DM(rng.standard_normal((3, 2)))
    x_next = ca.tanh(ca.mtimes(A, x) + ca.mtimes(B, z)) + x[0] * z[1]
    return ca.Function("toy_step", [x, z], [x_next, ca.vertcat(ca.dot(x, x), z[0] - x[1])], ["x", "z"], ["x_next", "o"])


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
@pytest.mark.parametrize("m", [1, 7, 500])
def test_the_native_loop_is_the_fold_of_the_step(m):
    step = nonlinear_step()
    loop = compiled_loop(step, m)
    assert loop is not None and loop.name() == f"toy_step_loop{m}"
    x0 = np.array([0.1, -0.3, 0.2])
    Z = np.random.default_rng(m).standard_normal((2, m))
    x_ref, O_ref = step.fold(m)(x0, Z)
    x_out, O = loop(x0, Z)
    np.testing.assert_allclose(np.array(x_out), np.array(x_ref), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.array(O), np.array(O_ref), rtol=0, atol=1e-14)
    # through the buffer interface, as the identification chunks call it
    xin, zin, xo, oo = x0.copy(), np.ascontiguousarray(Z.T), np.empty(3), np.empty((m, 2))
    bound = bind(loop, [xin, zin], [xo, oo])
    bound()
    np.testing.assert_allclose(xo, np.array(x_ref).ravel(), atol=1e-14)
    np.testing.assert_allclose(oo.T, np.array(O_ref), atol=1e-14)


def test_the_native_loop_refuses_a_step_of_another_shape():
    x = ca.SX.sym("x", 2, 2)
    with pytest.raises(ValueError, match="dense column vectors"):
        compiled_loop(ca.Function("bad", [x, ca.SX.sym("z")], [x, x]), 4)

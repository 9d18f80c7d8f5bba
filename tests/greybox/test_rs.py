"""greybox.rs (the RS controller type, P, the grid, controller files) and greybox.validate."""

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from greybox import InputError
from greybox.polynomials import is_stable, poly_roots
from greybox.rs import RSController, closed_loop_polynomial, delayed, frequency_grid, load_controller, loop_is_stable
from greybox.validate import check_keys, finite_array, is_real, polynomial, real, whole

coefficients = st.lists(st.floats(-5, 5, allow_nan=False), min_size=1, max_size=6)


@given(coefficients, coefficients, st.integers(0, 4), coefficients, coefficients)
def test_closed_loop_polynomial_is_A_S_plus_delayed_B_R(A, B, d, R, S):
    """Against the definition evaluated pointwise: P(z⁻¹) = A(z⁻¹)S(z⁻¹) + z⁻ᵈ B(z⁻¹)R(z⁻¹) at random points."""
    P = closed_loop_polynomial(A, B, d, R, S)
    for z in (0.7 + 0.2j, -1.3, 2.0j):
        ev = lambda p, z=z: np.polyval(np.asarray(p, float)[::-1], 1 / z)  # noqa: E731
        expected = ev(A) * ev(S) + z ** (-d) * ev(B) * ev(R)
        assert abs(ev(P) - expected) <= 1e-9 * max(1.0, abs(expected))


def test_stability_and_delay():
    np.testing.assert_array_equal(delayed([1, 2], 2), [0, 0, 1, 2])
    with pytest.raises(InputError, match="delay"):
        delayed([1], -1)
    # the §2.5 test plant at this project's θ with this project's controller is a stable loop (poles inside the circle)
    A, B = [1, -1.5, 0.7], [0, 1, 0.5]
    R, S = [0.8659, -1.2763, 0.5204], [1, -0.6283, -0.3717]
    P = closed_loop_polynomial(A, B, 0, R, S)
    assert loop_is_stable(A, B, 0, R, S) == bool(np.max(np.abs(poly_roots(P))) < 1)
    assert not is_stable([1, -1])  # an integrator is not inside


def test_frequency_grid():
    w = frequency_grid(1000, lowest=1e-3)
    assert w[0] == pytest.approx(1e-3 * np.pi) and w[-1] == pytest.approx(np.pi)
    assert np.all(np.diff(w) > 0)
    log = frequency_grid(50, lowest=1e-2, spacing="log", extra=[0.5, 7.0, -1.0])
    assert 0.5 in log and log.size == 51
    np.testing.assert_allclose(frequency_grid(5, lowest=0.2, spacing="linear"), np.linspace(0.2 * np.pi, np.pi, 5))
    with pytest.raises(InputError, match="spacing"):
        frequency_grid(10, spacing="quadratic")


def test_controller_files(tmp_path):
    (tmp_path / "k.toml").write_text("[controller]\nR = [1.0, -0.5]\nS = [1, -1]\nTs = 0.01\n")
    k = load_controller(tmp_path / "k.toml")
    assert k.name == "k" and k.Ts == 0.01 and k.order == 1
    (tmp_path / "d.json").write_text(json.dumps({"R": [2.0], "S": [1.0], "Ts": 1e-3}))
    assert load_controller(tmp_path / "d.json", Ts=1e-3).R.tolist() == [2.0]
    with pytest.raises(InputError, match="but the loop samples at"):
        load_controller(tmp_path / "d.json", Ts=2e-3)
    for text, fragment in [("[controller]\nR = [1]\n", "missing S"), ("[controller]\nR = [1]\nS = [0, 1]\n", "s0"),
                           ("[controller]\nR = [true]\nS = [1]\n", "R must be"), ("x = 1\n", "[controller]")]:
        (tmp_path / "bad.toml").write_text(text)
        with pytest.raises(InputError, match=fragment.replace("[", r"\[")):
            load_controller(tmp_path / "bad.toml")
    with pytest.raises(InputError, match="s0"):
        RSController("x", [1], [0], 1.0)


def test_validate_names_the_value():
    assert is_real(1) and is_real(np.float64(2.5)) and not is_real(True) and not is_real(float("nan"))
    assert real(2, "a") == 2.0 and whole(3.0, "n") == 3
    for call, fragment in [(lambda: real(True, "x.y"), "x.y must be a finite number"),
                           (lambda: real(-1, "x", positive=True), "x must be positive"),
                           (lambda: whole(2.5, "n"), "n must be a whole number"),
                           (lambda: whole(1, "n", minimum=2), "n must be at least 2"),
                           (lambda: check_keys({"a": 1, "b": 2}, {"a"}, "[t]"), "[t] has unknown key 'b'; allowed: a"),
                           (lambda: check_keys([1], {"a"}, "[t]"), "[t] must be a table"),
                           (lambda: polynomial([2, 1], "A", monic=True), "A must start with 1"),
                           (lambda: finite_array([1, np.inf], "r", index="sample"), "r is not finite at sample 1")]:
        with pytest.raises(InputError) as info:
            call()
        assert fragment in str(info.value)


def test_repr_is_one_line_with_the_polynomials():
    from greybox.results import REPR_MAX

    K = RSController("K", np.array([0.8659, -1.2763, 0.5204]), np.array([1.0, -0.6283, -0.3717]), 1e-3)
    assert repr(K) == "<RSController 'K': order 2, R = [0.8659, -1.276, 0.5204], S = [1, -0.6283, -0.3717], Ts 0.001 s>"
    long = RSController("L", np.ones(40), np.r_[1.0, np.zeros(39)], 1.0)
    assert "\n" not in repr(long) and len(repr(long)) <= REPR_MAX and "…" in repr(long)

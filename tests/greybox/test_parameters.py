import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from greybox import InputError, Parameter, ParameterSet


def make_set():
    return ParameterSet(
        [Parameter("a", 1.0), Parameter("b", 2.0, min=0, max=5, fixed=True), Parameter("c", -3.0), Parameter("d", 4.0)]
    )


def test_free_vector_and_dict_round_trip():
    ps = make_set()
    assert ps.names == ("a", "b", "c", "d")
    assert ps.free_names == ("a", "c", "d")
    assert ps.d0 == 3
    np.testing.assert_array_equal(ps.theta(), [1.0, -3.0, 4.0])
    np.testing.assert_array_equal(ps.full_vector([10, 20, 30]), [10, 2, 20, 30])
    np.testing.assert_array_equal(ps.full_vector({"b": 4.5}), [1, 4.5, -3, 4])
    assert ps.with_theta([7, 8, 9]).as_dict() == {"a": 7, "b": 2, "c": 8, "d": 9}
    assert ps.with_fixed({"b": False, "a": True}).free_names == ("b", "c", "d")


@given(st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3))
def test_with_theta_then_theta_is_identity(values):
    ps = make_set()
    np.testing.assert_array_equal(ps.with_theta(values).theta(), values)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"name": "1x", "value": 1}, "not a valid identifier"),
        ({"name": "pi", "value": 1}, "reserved"),
        ({"name": "exp", "value": 1}, "reserved"),
        ({"name": "__class__", "value": 1}, "not a valid identifier"),
        ({"name": "k", "value": math.nan}, "finite"),
        ({"name": "k", "value": 1, "min": 2}, "outside"),
        ({"name": "k", "value": 1, "min": 2, "max": 1}, "below max"),
        ({"name": "k", "value": "1"}, "must be a number"),
        ({"name": "k", "value": True}, "must be a number"),
    ],
)
def test_invalid_parameters_are_input_errors(kwargs, message):
    with pytest.raises(InputError, match=message):
        Parameter(**kwargs)


def test_wrong_theta_length_and_unknown_names():
    ps = make_set()
    with pytest.raises(InputError, match="expected d0 = 3"):
        ps.full_vector([1, 2])
    with pytest.raises(InputError, match="unknown parameter 'zz'"):
        ps.full_vector({"zz": 1})
    with pytest.raises(InputError, match="outside"):
        ps.with_values({"b": 6})
    with pytest.raises(InputError, match="defined twice"):
        ParameterSet([Parameter("a", 1), Parameter("a", 2)])

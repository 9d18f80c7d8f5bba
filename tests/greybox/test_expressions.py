"""The expression parser: a reference evaluation built alongside each random expression, and malicious inputs."""

import math

import casadi as ca
import pytest
from hypothesis import given
from hypothesis import strategies as st

from greybox import InputError
from greybox.expressions import parse_expression

X, Y = ca.SX.sym("x"), ca.SX.sym("y")
SYMS = {"x": X, "y": Y}
VALUES = {"x": 0.7, "y": -1.3}


def evaluate(expr: ca.SX) -> float:
    return float(ca.Function("f", [X, Y], [expr])(VALUES["x"], VALUES["y"]))


# Each strategy yields (text, value); the value is computed by Python's math on the same tree, independently.
leaves = st.one_of(
    st.floats(-10, 10, allow_nan=False).map(lambda v: (repr(v), v)),
    st.sampled_from([("x", VALUES["x"]), ("y", VALUES["y"]), ("pi", math.pi)]),
)
SAFE_FUNCS = {
    "exp": lambda v: math.exp(max(min(v, 30), -30)),
    "sin": math.sin,
    "cos": math.cos,
    "atan": math.atan,
    "tanh": math.tanh,
    "abs": abs,
}


def extend(children):
    def func(pair):
        name, (text, value) = pair
        if name == "exp":  # keep the values finite: clamp inside the text too
            return (f"exp(tanh({text}) * 3)", math.exp(math.tanh(value) * 3))
        return (f"{name}({text})", SAFE_FUNCS[name](value))

    def binop(triple):
        (lt, lv), op, (rt, rv) = triple
        if op == "/" and abs(rv) < 1e-3:
            return (f"({lt}) * ({rt})", lv * rv)
        value = {"+": lv + rv, "-": lv - rv, "*": lv * rv, "/": lv / rv if rv else 0.0}[op]
        return (f"({lt}) {op} ({rt})", value)

    return st.one_of(
        st.tuples(st.sampled_from(sorted(SAFE_FUNCS)), children).map(func),
        st.tuples(children, st.sampled_from("+-*/"), children).map(binop),
        children.map(lambda c: (f"-({c[0]})", -c[1])),
        children.map(lambda c: (f"({c[0]}) ** 2", c[1] ** 2)),
    )


expressions = st.recursive(leaves, extend, max_leaves=12)


@given(expressions)
def test_random_expressions_match_python_math(pair):
    text, expected = pair
    got = evaluate(parse_expression(text, SYMS))
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("-x + y", -2.0),
        ("2*x**2", 0.98),
        ("sqrt(abs(y))", math.sqrt(1.3)),
        ("log(exp(x))", 0.7),
        ("tan(x) - sin(x)/cos(x)", 0.0),
        ("+x", 0.7),
        ("2 * pi * x", 2 * math.pi * 0.7),
        ("1e-3 * x", 7e-4),
    ],
)
def test_known_values(text, expected):
    assert evaluate(parse_expression(text, SYMS)) == pytest.approx(expected, abs=1e-15)


MALICIOUS = [
    ("__import__('os').system('echo pwned')", "call of '__import__('os').system'"),
    ("x.__class__", "attribute access 'x.__class__'"),
    ("open('/etc/passwd')", "call of 'open'"),
    ("eval('1+1')", "call of 'eval'"),
    ("lambda: 1", "lambda"),
    ("x[0]", "subscript 'x[0]'"),
    ("'abc'", "str literal"),
    ("x if y else 1", "conditional expression"),
    ("x < y", "comparison"),
    ("x and y", "boolean operator"),
    ("[x, y]", "list"),
    ("x // 2", "operator FloorDiv"),
    ("x % 2", "operator Mod"),
    ("x @ y", "operator MatMult"),
    ("not x", "unary operator Not"),
    ("~x", "unary operator Invert"),
    ("f'{x}'", "f-string"),
    ("(z := 3)", "assignment expression"),
    ("exp(x, y)", "exactly one positional argument"),
    ("exp(x=1)", "exactly one positional argument"),
    ("sin(*[x])", "exactly one positional argument"),
    ("z + 1", "undefined name 'z'"),
    ("True", "bool literal"),
    ("1j", "complex literal"),
    ("1e999", "non-finite number"),
    ("exp", "function used without a call"),
    ("x.real()", "call of 'x.real'"),
    ("().__class__.__bases__[0].__subclasses__()", "call of"),
    ("x +", "invalid expression"),
    ("", "empty expression"),
    ("import os", "invalid expression"),
    ("x; y", "invalid expression"),
    ("sin(" * 150 + "x" + ")" * 150, "nested more than 100 levels"),
    ("(" * 1000 + "x" + ")" * 1000, "invalid expression"),
    ("x" + "+x" * 3000, "characters long"),
]


@pytest.mark.parametrize("text, message", MALICIOUS)
def test_malicious_or_malformed_expressions_are_rejected(text, message):
    with pytest.raises(InputError) as info:
        parse_expression(text, SYMS, where="plant.toml: [matrices] A[0][1]")
    text_of_error = str(info.value)
    assert text_of_error.startswith("plant.toml: [matrices] A[0][1]: ")
    assert message in text_of_error
    assert "\n" not in text_of_error


def test_non_string_input():
    with pytest.raises(InputError, match="expected a number or an expression string"):
        parse_expression(["x"], SYMS)  # type: ignore[arg-type]


def test_derivative_of_parsed_expression_is_exact():
    expr = parse_expression("x**3 * sin(y)", SYMS)
    grad = ca.Function("g", [X, Y], [ca.gradient(expr, ca.vertcat(X, Y))])(0.7, -1.3)
    assert float(grad[0]) == pytest.approx(3 * 0.49 * math.sin(-1.3), rel=1e-14)
    assert float(grad[1]) == pytest.approx(0.343 * math.cos(-1.3), rel=1e-14)

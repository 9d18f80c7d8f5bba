"""Safe expressions: text such as ``"-w2*c + sqrt(k)"`` parsed into CasADi SX by an ``ast`` walk over a whitelist.

Allowed: numbers, parameter names, ``+ - * / **``, unary ``-`` and ``+``, parentheses, the functions
exp, log, sqrt, sin, cos, tan, atan, tanh and abs (one positional argument each) and the constant ``pi``.
Everything else is an :class:`~greybox.errors.InputError` that names where the expression came from and the offending
token. The text is never evaluated by Python.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping

import casadi as ca

from .errors import InputError

__all__ = ["parse_expression", "FUNCTIONS", "MAX_LENGTH", "MAX_DEPTH"]

FUNCTIONS = {
    "exp": ca.exp,
    "log": ca.log,
    "sqrt": ca.sqrt,
    "sin": ca.sin,
    "cos": ca.cos,
    "tan": ca.tan,
    "atan": ca.atan,
    "tanh": ca.tanh,
    "abs": ca.fabs,
}
CONSTANTS = {"pi": math.pi}
MAX_LENGTH = 4000  # characters; model entries are short, and this bounds parser work
MAX_DEPTH = 100  # nesting depth of the syntax tree

_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_DESCRIBE = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscript",
    ast.Lambda: "lambda",
    ast.Constant: "constant",
    ast.Compare: "comparison",
    ast.BoolOp: "boolean operator",
    ast.IfExp: "conditional expression",
    ast.List: "list",
    ast.Tuple: "tuple",
    ast.Dict: "dict",
    ast.Set: "set",
    ast.JoinedStr: "f-string",
    ast.NamedExpr: "assignment expression",
    ast.Starred: "starred argument",
    ast.ListComp: "comprehension",
    ast.GeneratorExp: "generator",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.Slice: "slice",
}


def parse_expression(text: str, symbols: Mapping[str, ca.SX], *, where: str = "expression",
                     names: str = "parameters") -> ca.SX:
    """Parse ``text`` into a scalar CasADi SX expression of ``symbols``.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"-theta1 + theta2"`` or ``"2*zeta*omega0"``.
    symbols : mapping of str to casadi.SX
        The names the expression may use (the parameters).
    where : str
        Where the text came from, for messages, e.g. ``"plant.toml: [matrices] A[0][1]"``.
    names : str
        What the symbols are, for the message of an undefined name ("parameters").

    Returns
    -------
    casadi.SX
        A 1×1 expression.

    Raises
    ------
    InputError
        For a syntax error or anything outside the whitelist; the message names ``where`` and the offending token.
    """
    if not isinstance(text, str):
        raise InputError(f"{where}: expected a number or an expression string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise InputError(f"{where}: expression is {len(text)} characters long; at most {MAX_LENGTH} are allowed")
    if not text.strip():
        raise InputError(f"{where}: empty expression")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        col = f" at column {exc.offset}" if exc.offset else ""
        raise InputError(f"{where}: invalid expression {_around(text.strip(), exc.offset)}: {exc.msg}{col}") from None
    except (RecursionError, MemoryError, ValueError):
        raise InputError(f"{where}: expression {text[:40]!r}... is too deeply nested or malformed") from None
    return _Walker(text.strip(), symbols, where, names).visit(tree.body, 0)


def _around(text: str, column: int | None, width: int = 80) -> str:
    """The expression, or about ``width`` characters of it around ``column`` (1-based) when it is longer."""
    if len(text) <= width:
        return repr(text)
    centre = (column or 1) - 1
    start = max(0, min(centre - width // 2, len(text) - width))
    piece = text[start:start + width]
    return ("…" if start else "") + repr(piece) + ("…" if start + width < len(text) else "")


class _Walker:
    def __init__(self, text: str, symbols: Mapping[str, ca.SX], where: str, names: str = "parameters"):
        self.text, self.symbols, self.where, self.names = text, symbols, where, names

    def fail(self, node: ast.AST, what: str) -> InputError:
        token = ast.get_source_segment(self.text, node) or type(node).__name__
        if len(token) > 40:
            token = token[:37] + "..."
        return InputError(f"{self.where}: {what} '{token}' is not allowed in an expression")

    def visit(self, node: ast.AST, depth: int) -> ca.SX:
        if depth > MAX_DEPTH:
            raise InputError(f"{self.where}: expression is nested more than {MAX_DEPTH} levels deep")
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self.fail(node, f"{type(value).__name__} literal")
            try:
                number = float(value)
            except OverflowError:
                raise self.fail(node, "number too large") from None
            if not math.isfinite(number):
                raise self.fail(node, "non-finite number")
            return ca.SX(number)
        if isinstance(node, ast.Name):
            if node.id in self.symbols:
                return self.symbols[node.id]
            if node.id in CONSTANTS:
                return ca.SX(CONSTANTS[node.id])
            if node.id in FUNCTIONS:
                raise self.fail(node, "function used without a call")
            known = ", ".join(sorted(self.symbols)) or "(none)"
            raise InputError(f"{self.where}: undefined name '{node.id}' ({self.names}: {known})")
        if isinstance(node, ast.BinOp):
            op = _BINARY.get(type(node.op))
            if op is None:
                raise self.fail(node, f"operator {type(node.op).__name__}")
            left, right = self.visit(node.left, depth + 1), self.visit(node.right, depth + 1)
            if op == "+":
                return left + right
            if op == "-":
                return left - right
            if op == "*":
                return left * right
            if op == "/":
                return left / right
            return left**right
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return -self.visit(node.operand, depth + 1)
            if isinstance(node.op, ast.UAdd):
                return self.visit(node.operand, depth + 1)
            raise self.fail(node, f"unary operator {type(node.op).__name__}")
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                raise self.fail(node.func, "call of")
            if node.keywords or len(node.args) != 1 or isinstance(node.args[0], ast.Starred):
                raise self.fail(node, f"{node.func.id}() takes exactly one positional argument; the call")
            return FUNCTIONS[node.func.id](self.visit(node.args[0], depth + 1))
        what = _DESCRIBE.get(type(node), type(node).__name__)
        raise self.fail(node, what)

"""Safe parsing of the expression strings in a hand spec.

A spec expression is parsed with Python's ``ast`` (which only builds a syntax tree, it runs
nothing) and translated node by node into SymPy.  Only a whitelist is accepted: numbers, ``pi``,
the names the caller allows (spec parameters, the curve parameter or ``t``), the operators
``+ - * / ^ **`` and the functions below.  Anything else -- attribute access, subscripts,
keywords, lambdas, strings, unknown names -- is rejected with a message naming the offending
piece.  ``sympify``/``eval`` of raw text is never used.

Example:
    >>> parse_expr("0.1*cos(t) + a^2", {"t": sympy.Symbol("t"), "a": sympy.Integer(2)})
    0.1*cos(t) + 4
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping

import sympy

from ..errors import SpecError

FUNCTIONS = {
    "sin": sympy.sin,
    "cos": sympy.cos,
    "tan": sympy.tan,
    "exp": sympy.exp,
    "log": sympy.log,
    "sqrt": sympy.sqrt,
    "abs": sympy.Abs,
}
CONSTANTS = {"pi": sympy.pi}
MAX_LENGTH = 2000
MAX_DEPTH = 60
MAX_EXPONENT = 64  # a spec cannot ask for 9^9^9^9

_BINOPS = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}


def number(value: float | int) -> sympy.Expr:
    """The exact SymPy number for a spec literal: integers stay integers, decimals become the
    rational of their shortest decimal text (0.1 -> 1/10), so derivations stay exact."""
    if isinstance(value, bool):
        raise TypeError("bool is not a number")
    if isinstance(value, int):
        return sympy.Integer(value)
    if not math.isfinite(value):
        raise ValueError("not finite")
    return sympy.Rational(repr(float(value)))


def parse_expr(text: str, names: Mapping[str, sympy.Expr], path: str = "") -> sympy.Expr:
    """Parse ``text`` into a SymPy expression over ``names`` (name -> value or symbol).

    Raises SpecError(path, ...) naming what is not allowed."""
    if not isinstance(text, str):
        raise SpecError(path, f"expected an expression string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise SpecError(path, f"expression longer than {MAX_LENGTH} characters")
    if not text.strip():
        raise SpecError(path, "empty expression")
    try:
        # '^' means power; Python's '^' binds looser than '+', so rewrite it before parsing
        tree = ast.parse(text.strip().replace("^", "**"), mode="eval")
    except SyntaxError as exc:
        raise SpecError(path, f"malformed expression {text!r}: {exc.msg}") from None

    def visit(node: ast.AST, depth: int) -> sympy.Expr:
        if depth > MAX_DEPTH:
            raise SpecError(path, f"expression nested deeper than {MAX_DEPTH} levels")
        if isinstance(node, ast.Expression):
            return visit(node.body, depth + 1)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise SpecError(path, f"only numbers are allowed as literals, not {node.value!r}")
            try:
                return number(node.value)
            except ValueError:
                raise SpecError(path, f"non-finite number in {text!r}") from None
        if isinstance(node, ast.Name):
            if node.id in names:
                return names[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            if node.id in FUNCTIONS:
                raise SpecError(path, f"function '{node.id}' used without arguments")
            allowed = ", ".join(sorted(set(names) | set(CONSTANTS)))
            raise SpecError(path, f"unknown name '{node.id}' in {text!r} (allowed: {allowed})")
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left, right = visit(node.left, depth + 1), visit(node.right, depth + 1)
            if type(node.op) is ast.Div and right == 0:
                raise SpecError(path, f"division by zero in {text!r}")
            if type(node.op) is ast.Pow and right.is_Number and abs(right) > MAX_EXPONENT:
                raise SpecError(path, f"exponent {right} too large in {text!r} (at most {MAX_EXPONENT})")
            return _BINOPS[type(node.op)](left, right)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            operand = visit(node.operand, depth + 1)
            return -operand if isinstance(node.op, ast.USub) else operand
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                what = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                raise SpecError(
                    path,
                    f"function '{what}' is not allowed (allowed: {', '.join(sorted(FUNCTIONS))})",
                )
            if node.keywords or len(node.args) != 1:
                raise SpecError(path, f"function '{node.func.id}' takes exactly one argument")
            return FUNCTIONS[node.func.id](visit(node.args[0], depth + 1))
        snippet = ast.unparse(node) if hasattr(ast, "unparse") else type(node).__name__
        raise SpecError(path, f"'{snippet}' is not allowed in an expression")

    result = visit(tree, 0)
    if result.has(sympy.zoo, sympy.nan, sympy.oo, -sympy.oo):
        raise SpecError(path, f"expression {text!r} is not finite")
    return result


def scalar(value, names: Mapping[str, sympy.Expr], path: str) -> sympy.Expr:
    """A spec scalar: a YAML number or an expression string."""
    if isinstance(value, bool):
        raise SpecError(path, "expected a number or an expression, got a boolean")
    if isinstance(value, (int, float)):
        try:
            return number(value)
        except ValueError:
            raise SpecError(path, "must be finite") from None
    if isinstance(value, str):
        return parse_expr(value, names, path)
    raise SpecError(path, f"expected a number or an expression, got {type(value).__name__}")

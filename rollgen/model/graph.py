"""A staged symbolic program: the container every model quantity is built into.

The memo's quantities are not derived as one big expression each.  They are built as a
straight-line program of named intermediate symbols (``c_left_2 = c_left_1*c_q2 - ...``,
``Jbar_left_0_1 = ...``), each defined by a small expression over inputs and earlier symbols.
That keeps expressions small (no swell, no simplify), makes each stage visible in the emitted
code, and lets emitters share work between outputs.

``Graph.d`` differentiates through the program (forward mode): the total derivative of an
expression with respect to an input follows the chain rule through every intermediate it uses,
and each derivative of an intermediate becomes a new intermediate, computed once.

``Graph.guard`` marks an intermediate that must be checked before use (a determinant, a
curvature sum): emitters place the check right after its definition and return the guard's
status code when it fails.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import sympy


@dataclass(frozen=True)
class Guard:
    """``abs(value) > tol * scale`` must hold after ``value`` is computed, else return ``code``."""

    value: sympy.Symbol
    scale: sympy.Expr
    code: str  # name of the status code, e.g. "SINGULAR_JBAR"
    what: str  # human description for comments and errors
    soft: bool = False  # soft: ``value != 0`` sets the status but the function still completes
    positive: bool = False  # ``value > tol * scale`` (a sign condition) instead of ``abs(value) > ...``
    finger: int | None = None  # the finger (= its contact) the check is about, in spec order; None: the hand


class Graph:
    """Ordered definitions ``symbol = expression``; later definitions use earlier symbols."""

    def __init__(self) -> None:
        self.defs: dict[sympy.Symbol, sympy.Expr] = {}
        self.guards: dict[sympy.Symbol, Guard] = {}
        self._known: dict[sympy.Expr, sympy.Symbol] = {}
        self._names: set[str] = set()
        self._dcache: dict[tuple[sympy.Symbol, sympy.Symbol], sympy.Expr] = {}
        self.notes: dict[sympy.Symbol, str] = {}  # the memo stage each definition belongs to
        self.companions: dict[sympy.Symbol, list[sympy.Symbol]] = {}  # computed whenever the key is
        self._note = ""
        self._finger: int | None = None

    def each_finger(self, items):
        """``enumerate(items)`` for a loop over the fingers (or their contacts, one each): a
        guard made in the loop's body is about finger i (``Guard.finger``), so that the emitted
        code can say which finger failed."""
        outer = self._finger
        try:
            for i, item in enumerate(items):
                self._finger = i
                yield i, item
        finally:
            self._finger = outer

    @contextmanager
    def stage(self, note: str):
        """Label the definitions made inside (e.g. "J-bar_i = U_fi J_i (CHS 3.8)"); emitters
        print the label as a comment where a stage begins."""
        outer, self._note = self._note, note
        try:
            yield
        finally:
            self._note = outer

    # -- building -------------------------------------------------------------------------
    def _fresh(self, name: str) -> sympy.Symbol:
        base, k = name, 1
        while name in self._names:
            k += 1
            name = f"{base}_{k}"
        self._names.add(name)
        return sympy.Symbol(name, real=True)

    def reserve(self, *names: str) -> None:
        """Keep input names from being used for intermediates."""
        self._names.update(names)

    def let(self, name: str, expr, own: bool = False) -> sympy.Expr:
        """Define an intermediate and return its symbol (atoms and known expressions are
        returned as they are: no definition for ``x`` or ``-x`` or ``2``).  ``own`` forces a
        definition of its own for a non-constant value (a guarded determinant)."""
        expr = sympy.sympify(expr)
        expr = expr.xreplace(self._known) if self._known else expr
        if own and not expr.is_Number:
            sym = self._fresh(name)
            self.defs[sym] = expr
            self.notes[sym] = self._note
            return sym
        if expr.is_Atom or (expr.is_Mul and len(expr.args) == 2 and expr.args[0] == -1 and expr.args[1].is_Atom):
            return expr
        if expr in self._known:
            return self._known[expr]
        sym = self._fresh(name)
        self.defs[sym] = expr
        self._known[expr] = sym
        self.notes[sym] = self._note
        return sym

    def let_matrix(self, name: str, m: sympy.Matrix) -> sympy.Matrix:
        if m.cols == 1:
            return sympy.Matrix([self.let(f"{name}_{i}", m[i]) for i in range(m.rows)])
        return sympy.Matrix(m.rows, m.cols, lambda i, j: self.let(f"{name}_{i}_{j}", m[i, j]))

    def sincos(self, name: str, angle) -> tuple[sympy.Expr, sympy.Expr]:
        """sin and cos of an independent angle, each computed once."""
        return self.let(f"s_{name}", sympy.sin(angle)), self.let(f"c_{name}", sympy.cos(angle))

    def guard(self, value: sympy.Expr, scale: sympy.Expr, code: str, what: str, positive: bool = False) -> None:
        """Check ``abs(value) > tol * scale`` (with ``positive``: ``value > tol * scale``)."""
        if value.is_Number and (value > 0 if positive else value != 0):
            return  # a constant that passes needs no check
        if not isinstance(value, sympy.Symbol) or value not in self.defs:
            raise ValueError(f"guard on {value!r}: only an intermediate can be guarded")
        self.guards[value] = Guard(value, sympy.sympify(scale), code, what, positive=positive, finger=self._finger)

    def flag(self, value: sympy.Symbol, code: str, what: str) -> None:
        """A soft check: when ``value`` is nonzero the function returns ``code`` -- with its
        outputs computed (e.g. the least-violating internal force of an infeasible QP)."""
        self.guards[value] = Guard(value, sympy.Integer(0), code, what, soft=True)

    # -- forward-mode differentiation --------------------------------------------------------
    def d(self, expr, var: sympy.Symbol) -> sympy.Expr:
        """Total derivative of ``expr`` with respect to the input ``var``."""
        expr = sympy.sympify(expr)
        total = expr.diff(var)
        for sym in sorted(expr.free_symbols & self.defs.keys(), key=lambda s: s.name):
            dsym = self._dsym(sym, var)
            if dsym != 0:
                total += expr.diff(sym) * dsym
        return total

    def _dsym(self, sym: sympy.Symbol, var: sympy.Symbol) -> sympy.Expr:
        key = (sym, var)
        if key not in self._dcache:
            self._dcache[key] = self.let(f"d{sym.name}_d{var.name}", self.d(self.defs[sym], var))
        return self._dcache[key]

    def d_matrix(self, m: sympy.Matrix, var: sympy.Symbol) -> sympy.Matrix:
        return m.applyfunc(lambda e: self.d(e, var))

    def rate(self, m: sympy.Matrix, rates: dict[sympy.Symbol, sympy.Expr]) -> sympy.Matrix:
        """Time derivative by the chain rule: sum of dm/dv * vdot over ``rates`` {v: vdot}."""
        out = sympy.zeros(m.rows, m.cols)
        for var, vdot in rates.items():
            out += self.d_matrix(m, var) * vdot
        return out

    # -- trigonometric reduction ---------------------------------------------------------------
    def _trig_pairs(self) -> dict[sympy.Symbol, sympy.Symbol]:
        """{sin placeholder: cos placeholder} for every angle given to ``sincos``."""
        sines = {e.args[0]: s for s, e in self.defs.items() if isinstance(e, sympy.sin)}
        return {sines[e.args[0]]: s for s, e in self.defs.items()
                if isinstance(e, sympy.cos) and e.args[0] in sines}

    def reduce_trig(self, expr, limit: int = 600) -> sympy.Expr:
        """``expr`` written over the sine/cosine placeholders and reduced modulo
        s^2 + c^2 = 1 for every angle (exact polynomial reduction; e.g. the c1 c12 + s1 s12 of
        a 2-link inertia becomes c2).  Unchanged if it is not polynomial there or too large."""
        pairs = self._trig_pairs()
        leaves = set(pairs) | set(pairs.values())
        full = sympy.sympify(expr)
        for _ in range(64):  # inline intermediates down to the placeholders
            inner = [s for s in full.free_symbols if s in self.defs and s not in leaves]
            if not inner:
                break
            full = full.xreplace({s: self.defs[s] for s in inner})
            if sympy.count_ops(full) > limit:
                return sympy.sympify(expr)
        used = [(s, c) for s, c in pairs.items() if full.has(s)]
        gens = sorted(full.free_symbols, key=sympy.default_sort_key)
        if not gens:
            return full
        try:
            poly = sympy.Poly(sympy.expand(full), *gens)
        except sympy.PolynomialError:
            return sympy.sympify(expr)
        ideal = [sympy.Poly(s**2 + c**2 - 1, *gens) for s, c in used]
        if ideal:
            _, poly = sympy.reduced(poly, ideal, *gens, order="lex")
            poly = sympy.Poly(poly, *gens) if not isinstance(poly, sympy.Poly) else poly
        return poly.as_expr()

    # -- reading ------------------------------------------------------------------------
    def closure(self, exprs) -> list[sympy.Symbol]:
        """The intermediates the expressions need, in definition order: with every guarded
        value, what its guard's scale uses too (the check needs it), and the companions."""
        need: set[sympy.Symbol] = set()
        stack = [s for e in exprs for s in sympy.sympify(e).free_symbols if s in self.defs]
        while stack:
            s = stack.pop()
            if s in need:
                continue
            need.add(s)
            stack.extend(t for t in self.defs[s].free_symbols if t in self.defs and t not in need)
            stack.extend(t for t in self.companions.get(s, ()) if t not in need)
            if s in self.guards:
                stack.extend(t for t in self.guards[s].scale.free_symbols if t in self.defs and t not in need)
        return [s for s in self.defs if s in need]

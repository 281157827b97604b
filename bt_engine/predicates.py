"""Propositional conditions as predicates on states: the reference (:func:`compile_condition`,
generated Python source) and the fast closures a compiled tree's conditions use
(:class:`Predicates`). Apart from the compiler so that anything that needs a predicate (the
δMonitor's automaton, the linter, the BT.CPP differential test) needs no compiler.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from .errors import CompileError
from .formula import And, Atom, Const, Formula, Not, Or
from .printer import to_prefix

__all__ = ["Predicates", "compile_condition", "condition_source"]


def condition_source(f: Formula) -> str:
    """Python expression over ``s`` (the state mapping) for a propositional formula."""
    if isinstance(f, Atom):
        return f"s.get({f.name!r}, False)"
    if isinstance(f, Const):
        return "True" if f.value else "False"
    if isinstance(f, Not):
        return f"(not {condition_source(f.arg)})"
    if isinstance(f, And):
        return f"({condition_source(f.left)} and {condition_source(f.right)})"
    if isinstance(f, Or):
        return f"({condition_source(f.left)} or {condition_source(f.right)})"
    raise CompileError(f"not a propositional condition: {to_prefix(f)}")


def compile_condition(f: Formula) -> Callable[[Mapping[str, bool]], bool]:
    """A fast predicate on states for a propositional formula (generated Python)."""
    return eval(f"lambda s: {condition_source(f)}", {"__builtins__": {}})  # noqa: S307 - source built from the AST


# ---------------------------------------------------------------- predicates as closures
#
# The tree's conditions are built from closures rather than generated source: compiling
# source costs ~50 µs per predicate, a 1000-task mission has thousands of them. Each
# combinator below returns a lambda whose body is exactly the expression
# condition_source() would generate for that node — ``s.get(name, False)``, ``not``,
# ``and``, ``or`` — with the names and constants in closure cells instead of literals, so
# it evaluates the same way at the same speed. An operand that is itself an ∧ or ∨ (or
# the ¬ of one) is a call of its own closure.

_PART = {"A": "s.get({}, False)", "N": "(not s.get({}, False))", "V": "{}", "C": "{}(s)"}


def _combinators() -> dict[str, Callable]:
    src = ["def A(a):\n    return lambda s: s.get(a, False)\n",
           "def N(a):\n    return lambda s: (not s.get(a, False))\n",
           "def V(a):\n    return lambda s: a\n",
           "def notC(a):\n    return lambda s: (not a(s))\n"]
    for op in ("and", "or"):
        for k1 in _PART:
            for k2 in _PART:
                src.append(f"def {op}{k1}{k2}(a, b):\n    return lambda s: ({_PART[k1].format('a')} {op} {_PART[k2].format('b')})\n")
    ns: dict[str, Callable] = {}
    exec("".join(src), {"__builtins__": {}}, ns)  # noqa: S102 - fixed source, no input in it
    return ns


_C = _combinators()
_ATOM, _NEG, _NOT_CALL = _C["A"], _C["N"], _C["notC"]
_TRUE_FN, _FALSE_FN = _C["V"](True), _C["V"](False)
_AND = {k1: {k2: _C[f"and{k1}{k2}"] for k2 in _PART} for k1 in _PART}
_OR = {k1: {k2: _C[f"or{k1}{k2}"] for k2 in _PART} for k1 in _PART}


class Predicates:
    """The predicates of one tree: ``self(f)`` is a function of the state that returns what
    :func:`compile_condition` ``(f)`` returns; atoms and repeated formulas share one."""

    def __init__(self) -> None:
        self.atoms: dict[str, Callable] = {}
        self.negs: dict[str, Callable] = {}
        # id(formula) → its function; the formulas outlive this object (the mission holds them).
        self.memo: dict[int, Callable] = {}
        self.depth = 0
        """The deepest nesting of closure calls so far (0: every predicate is one call)."""

    def __call__(self, f: Formula) -> Callable[[Mapping[str, bool]], bool]:
        t = type(f)
        if t is Atom:
            fn = self.atoms.get(f.name)  # type: ignore[attr-defined]
            if fn is None:
                fn = self.atoms[f.name] = _ATOM(f.name)  # type: ignore[attr-defined]
            return fn
        if t is Const:
            return _TRUE_FN if f.value else _FALSE_FN  # type: ignore[attr-defined]
        if t is Not and type(f.arg) is Atom:  # type: ignore[attr-defined]
            name = f.arg.name  # type: ignore[attr-defined]
            fn = self.negs.get(name)
            if fn is None:
                fn = self.negs[name] = _NEG(name)
            return fn
        fn = self.memo.get(id(f))
        if fn is None:
            kind, v, depth = self.part(f)
            fn = self.memo[id(f)] = v if kind == "C" else _C[kind](v)
            if depth > self.depth:
                self.depth = depth
        return fn

    def part(self, f: Formula) -> tuple[str, Any, int]:
        """How ``f`` appears as an operand — A atom name, N negated atom name, V constant,
        C function — and the nesting of closure calls below it."""
        t = type(f)
        if t is Atom:
            return "A", f.name, 0  # type: ignore[attr-defined]
        if t is Const:
            return "V", f.value, 0  # type: ignore[attr-defined]
        if t is Not:
            a = f.arg  # type: ignore[attr-defined]
            ta = type(a)
            if ta is Atom:
                return "N", a.name, 0
            if ta is Const:
                return "V", not a.value, 0
            k, v, d = self.part(a)
            return "C", _NOT_CALL(v if k == "C" else _C[k](v)), d + 1
        if t is And or t is Or:
            k1, v1, d1 = self.part(f.left)  # type: ignore[attr-defined]
            k2, v2, d2 = self.part(f.right)  # type: ignore[attr-defined]
            return "C", (_AND if t is And else _OR)[k1][k2](v1, v2), (d1 if d1 > d2 else d2) + 1
        return "C", compile_condition(f), 1  # anything else: the reference (or its error)

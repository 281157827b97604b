"""LTLf equivalences used by ``ltlfbt lint`` to show what a formula really requires.

Every rule is an equivalence under finite-trace semantics (the tests check each on random
formulas and traces). :func:`simplify` applies them bottom-up until nothing changes and
records each application, so lint can say which rule made a task drop out.
"""

from __future__ import annotations

from collections.abc import Callable, Container
from dataclasses import dataclass

from .formula import FALSE, TRUE, And, Binary, Const, Finally, Formula, Globally, Next, Not, Or, Unary, Until
from ._deep import deep

__all__ = ["RULES", "Rewrite", "simplify"]


@dataclass(frozen=True, slots=True)
class Rewrite:
    """One rule application: ``before`` became ``after``."""

    rule: str
    before: Formula
    after: Formula


def _until_finally(f: Formula) -> Formula | None:
    if isinstance(f, Until) and isinstance(f.right, Finally):
        return f.right
    return None


def _finally_until(f: Formula) -> Formula | None:
    if isinstance(f, Finally) and isinstance(f.arg, Until):
        return Finally(f.arg.right)
    return None


def _double(cls: type) -> Callable[[Formula], Formula | None]:
    def rule(f: Formula) -> Formula | None:
        if isinstance(f, cls) and isinstance(f.arg, cls):  # type: ignore[attr-defined]
            return f.arg  # type: ignore[attr-defined]
        return None

    return rule


def _double_negation(f: Formula) -> Formula | None:
    if isinstance(f, Not) and isinstance(f.arg, Not):
        return f.arg.arg
    return None


def _idempotence(f: Formula) -> Formula | None:
    if isinstance(f, (And, Or)) and f.left == f.right:
        return f.left
    return None


def _absorption(f: Formula) -> Formula | None:
    if isinstance(f, (And, Or)):
        dual = Or if isinstance(f, And) else And
        for keep, other in ((f.left, f.right), (f.right, f.left)):
            if isinstance(other, dual) and keep in (other.left, other.right):
                return keep
    return None


def _constants(f: Formula) -> Formula | None:
    if isinstance(f, Not) and isinstance(f.arg, Const):
        return Const(not f.arg.value)
    if isinstance(f, And):
        for a, b in ((f.left, f.right), (f.right, f.left)):
            if a == TRUE:
                return b
            if a == FALSE:
                return FALSE
    if isinstance(f, Or):
        for a, b in ((f.left, f.right), (f.right, f.left)):
            if a == FALSE:
                return b
            if a == TRUE:
                return TRUE
    if isinstance(f, (Finally, Globally)) and isinstance(f.arg, Const):
        return f.arg
    if isinstance(f, Next) and f.arg == FALSE:
        return FALSE
    if isinstance(f, Until):
        if f.left == TRUE:
            return Finally(f.right)
        if isinstance(f.right, Const):
            return f.right
    return None


RULES: dict[str, tuple[str, Callable[[Formula], Formula | None]]] = {
    "until-finally": ("φ U (F ψ) ≡ F ψ", _until_finally),
    "finally-until": ("F (φ U ψ) ≡ F ψ", _finally_until),
    "finally-finally": ("F F ψ ≡ F ψ", _double(Finally)),
    "globally-globally": ("G G ψ ≡ G ψ", _double(Globally)),
    "double-negation": ("¬¬φ ≡ φ", _double_negation),
    "idempotence": ("φ ∧ φ ≡ φ, φ ∨ φ ≡ φ", _idempotence),
    "absorption": ("φ ∧ (φ ∨ ψ) ≡ φ, φ ∨ (φ ∧ ψ) ≡ φ", _absorption),
    "constants": ("true/false simplification (φ ∧ true ≡ φ, true U ψ ≡ F ψ, …)", _constants),
}


@deep
def simplify(
    f: Formula, opaque: Container[Formula] = (), rules: Container[str] | None = None
) -> tuple[Formula, list[Rewrite]]:
    """``f`` rewritten to a fixpoint, and the rewrites applied (innermost first).

    Subformulas in ``opaque`` (a mission's tasks) are left alone; ``rules`` picks a subset.
    """
    log: list[Rewrite] = []
    active = [(name, fn) for name, (_, fn) in RULES.items() if rules is None or name in rules]

    def go(g: Formula) -> Formula:
        if g in opaque:
            return g
        if isinstance(g, Unary):
            arg = go(g.arg)
            g = g if arg is g.arg else type(g)(arg, span=g.span)
        elif isinstance(g, Binary):
            left, right = go(g.left), go(g.right)
            g = g if (left is g.left and right is g.right) else type(g)(left, right, span=g.span)
        for name, fn in active:
            out = fn(g)
            if out is not None and out != g:
                log.append(Rewrite(name, g, out))
                return go(out)
        return g

    return go(f), log

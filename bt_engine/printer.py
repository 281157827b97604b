"""Canonical text for formulas, in prefix (the paper's) or infix notation.

Both printers produce text that :func:`bt_engine.parse` reads back into an equal formula.
Prefix output parenthesises every binary operand, as the paper does; infix output uses the
fewest parentheses that the precedence (unary > U > ∧ > ∨; ∧ and ∨ left-associative) allows,
and always parenthesises a U inside a U, on either side: ltlfbt and flloat group an
unparenthesised U chain to the right, other tools to the left, and the text should mean
the same to all of them. ASCII infix output (``ascii_only``) is flloat syntax.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

from .formula import And, Atom, Binary, Const, Finally, Formula, Globally, Next, Not, Or, Unary, Until
from ._deep import deep

__all__ = ["to_infix", "to_prefix", "to_text"]

_UNICODE = {Not: "¬", Next: "X", Finally: "F", Globally: "G", And: "∧", Or: "∨", Until: "U"}
_ASCII = {Not: "!", Next: "X", Finally: "F", Globally: "G", And: "&", Or: "|", Until: "U"}
_PREC = {Or: 1, And: 2, Until: 3}


def _sym(f: Formula, ascii_only: bool) -> str:
    return (_ASCII if ascii_only else _UNICODE)[type(f)]


def _const(f: Const) -> str:
    return "true" if f.value else "false"


@deep
def to_prefix(f: Formula, ascii_only: bool = False, names: Mapping[Formula, str] | None = None) -> str:
    """``∨ (∧ ¬Fire Cheese) (U True (∧ Action_Cheese ¬Fire))`` style text; subformulas in
    ``names`` (a mission's tasks) are printed as their names."""

    def go(g: Formula) -> str:
        if names and g in names:
            return names[g]
        if isinstance(g, Atom):
            return g.name
        if isinstance(g, Const):
            return _const(g)
        if isinstance(g, Unary):
            inner = go(g.arg)
            if isinstance(g.arg, Binary) and not (names and g.arg in names):
                inner = f"({inner})"
            sep = "" if isinstance(g, Not) else " "
            return f"{_sym(g, ascii_only)}{sep}{inner}"
        assert isinstance(g, Binary)
        parts = [go(c) if not isinstance(c, Binary) or (names and c in names) else f"({go(c)})"
                 for c in (g.left, g.right)]
        return f"{_sym(g, ascii_only)} {parts[0]} {parts[1]}"

    return go(f)


@deep
def to_infix(f: Formula, ascii_only: bool = False, names: Mapping[Formula, str] | None = None) -> str:
    """``!a & b | X c`` style text with minimal parentheses; ``names`` as for to_prefix."""

    def prec(g: Formula) -> int:
        if names and g in names:
            return 5
        return _PREC.get(type(g), 4 if isinstance(g, Unary) else 5)

    def go(g: Formula) -> str:
        if names and g in names:
            return names[g]
        if isinstance(g, Atom):
            return g.name
        if isinstance(g, Const):
            return _const(g)
        if isinstance(g, Unary):
            inner = go(g.arg)
            if prec(g.arg) < 4:
                inner = f"({inner})"
            sep = "" if isinstance(g, Not) else " "
            return f"{_sym(g, ascii_only)}{sep}{inner}"
        assert isinstance(g, Binary)
        p = prec(g)
        left = go(g.left)
        right = go(g.right)
        if prec(g.left) < p or (type(g) is Until and prec(g.left) == p):
            left = f"({left})"
        if prec(g.right) <= p:
            right = f"({right})"
        return f"{left} {_sym(g, ascii_only)} {right}"

    return go(f)


def to_text(f: Formula, syntax: Literal["prefix", "infix"] = "prefix", ascii_only: bool = False) -> str:
    """Canonical text in the chosen syntax."""
    return to_prefix(f, ascii_only) if syntax == "prefix" else to_infix(f, ascii_only)

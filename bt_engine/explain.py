"""Why a trace satisfies or violates a formula, read off the DP table of :mod:`semantics`.

:func:`explain` walks from the root down the subformulas that decide the verdict: for a
violation, the path of counter-witnesses ends in the smallest subformula and step that
make the formula fail (the *culprit*); for a satisfied formula, each F and U on the path
names its witness step. Every reason names a subformula and a step, so a test can check
it by re-evaluating that subformula there.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until
from .printer import to_infix
from .printer import to_infix as _infix
from .semantics import TraceLike, evaluate
from ._deep import deep

__all__ = ["Reason", "explain", "render_text", "render_svg_dot"]


@dataclass(slots=True)
class Reason:
    """``formula`` is ``value`` at ``step`` because of ``children``; ``note`` says how."""

    formula: Formula
    step: int
    value: bool
    note: str
    children: list[Reason] = field(default_factory=list)
    witness: int | None = None

    def culprit(self) -> Reason:
        """The deepest first reason: where the verdict comes from."""
        r = self
        while r.children:
            r = r.children[0]
        return r

    def walk(self):
        """This reason and all below it."""
        yield self
        for c in self.children:
            yield from c.walk()


def _first(v: np.ndarray, start: int, want: bool = True) -> int | None:
    idx = np.flatnonzero(v[start:] == want)
    return int(idx[0]) + start if len(idx) else None


@deep
def explain(formula: Formula, trace: TraceLike, step: int = 0, names: Mapping[Formula, str] | None = None) -> Reason:
    """The reason tree for the verdict of ``formula`` at ``step``; ``names`` label tasks."""
    table = evaluate(formula, trace)
    n = len(next(iter(table.values())))

    def to_infix(f: Formula) -> str:  # noqa: F811 - shadows the printer to show task names
        return _infix(f, names=names)

    def why(f: Formula, i: int) -> Reason:
        v = bool(table[f][i])
        t = to_infix(f)
        if isinstance(f, Atom):
            return Reason(f, i, v, f"{f.name} is {'true' if v else 'false'} at step {i}")
        if isinstance(f, Const):
            return Reason(f, i, v, f"constant {t}")
        if isinstance(f, Not):
            return Reason(f, i, v, f"negation of {to_infix(f.arg)}", [why(f.arg, i)])
        if isinstance(f, And):
            if v:
                return Reason(f, i, v, "both sides hold", [why(f.left, i), why(f.right, i)])
            bad = f.left if not table[f.left][i] else f.right
            return Reason(f, i, v, f"{to_infix(bad)} fails", [why(bad, i)])
        if isinstance(f, Or):
            if v:
                good = f.left if table[f.left][i] else f.right
                return Reason(f, i, v, f"{to_infix(good)} holds", [why(good, i)])
            return Reason(f, i, v, "neither side holds", [why(f.left, i), why(f.right, i)])
        if isinstance(f, Next):
            if i == n - 1:
                return Reason(f, i, v, f"step {i} is the last: strong X has no next step")
            return Reason(f, i, v, f"at the next step {i + 1}", [why(f.arg, i + 1)])
        if isinstance(f, Finally):
            if v:
                k = _first(table[f.arg], i)
                assert k is not None
                return Reason(f, i, v, f"{to_infix(f.arg)} holds at step {k}", [why(f.arg, k)], witness=k)
            return Reason(f, i, v, f"{to_infix(f.arg)} holds at no step from {i} to {n - 1}", [why(f.arg, i)])
        if isinstance(f, Globally):
            if v:
                return Reason(f, i, v, f"{to_infix(f.arg)} holds at every step from {i} to {n - 1}")
            k = _first(table[f.arg], i, False)
            assert k is not None
            return Reason(f, i, v, f"{to_infix(f.arg)} fails at step {k}", [why(f.arg, k)], witness=k)
        if isinstance(f, Until):
            j = _first(table[f.right], i)
            if v:
                assert j is not None
                kids = [why(f.right, j)] + ([why(f.left, i)] if j > i else [])
                return Reason(f, i, v, f"{to_infix(f.right)} holds at step {j}"
                              + (f", {to_infix(f.left)} at steps {i}–{j - 1}" if j > i else ""), kids, witness=j)
            k = _first(table[f.left], i, False)
            if j is None or (k is not None and k < j):
                if j is None:
                    return Reason(f, i, v, f"{to_infix(f.right)} holds at no step from {i} to {n - 1}",
                                  [why(f.right, i)])
                return Reason(f, i, v, f"{to_infix(f.left)} fails at step {k}, before {to_infix(f.right)} holds",
                              [why(f.left, k)], witness=k)
            raise AssertionError("unreachable: U false with its right side reached and its left side never failing")
        raise TypeError(f"not a formula: {f!r}")

    return why(formula, step)


def render_text(r: Reason, names: Mapping[Formula, str] | None = None, depth: int = 0, max_depth: int = 12) -> str:
    """The reason tree as indented lines, ✓/✗ per subformula; known tasks shown by name."""
    names = names or {}
    mark = "✓" if r.value else "✗"
    label = to_infix(r.formula, names=names)
    if len(label) > 70:
        label = label[:67] + "…"
    lines = [f"{'  ' * depth}{mark} {label}  @ step {r.step}: {r.note}"]
    if depth < max_depth:
        for c in r.children:
            lines.append(render_text(c, names, depth + 1, max_depth))
    return "\n".join(lines)


def render_svg_dot(formula: Formula, trace: TraceLike, names: Mapping[Formula, str] | None = None) -> str:
    """DOT for the formula tree, each subformula with its verdict at every step as a row of cells."""
    from .formula import Binary, Unary

    table = evaluate(formula, trace)
    names = names or {}
    out = ["digraph explain {", '  node [shape=plaintext, fontname="DejaVu Sans", fontsize=10];', "  edge [arrowhead=none];"]
    ids: dict[int, str] = {}
    counter = [0]

    def esc(s: str) -> str:
        return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")

    def node(f: Formula) -> str:
        nid = f"f{counter[0]}"
        counter[0] += 1
        label = to_infix(f, names=names)
        if len(label) > 40:
            label = label[:37] + "…"
        cells = "".join(
            f'<TD BGCOLOR="{"#8fd18f" if x else "#f08c8c"}" WIDTH="12">{"✓" if x else "✗"}</TD>' for x in table[f]
        )
        out.append(
            f'  {nid} [label=<<TABLE BORDER="0" CELLBORDER="1" CELLSPACING="0"><TR><TD COLSPAN="{len(table[f])}">'
            f"{esc(label)}</TD></TR><TR>{cells}</TR></TABLE>>];"
        )
        ids[id(f)] = nid
        if f in names:
            return nid
        kids = [f.arg] if isinstance(f, Unary) else [f.left, f.right] if isinstance(f, Binary) else []
        for k in kids:
            out.append(f"  {nid} -> {node(k)};")
        return nid

    node(formula)
    out.append("}")
    return "\n".join(out) + "\n"

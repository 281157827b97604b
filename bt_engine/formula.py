"""LTLf formulas as immutable values: one frozen, slotted dataclass per operator.

Binary operators stay binary so that printing and re-parsing gives back the same tree.
Each node may carry the :class:`Span` it was parsed from; spans never take part in
equality or hashing, so ``parse(print(f)) == f`` compares structure only.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from .errors import Span

__all__ = [
    "And",
    "Atom",
    "Binary",
    "Const",
    "FALSE",
    "Finally",
    "Formula",
    "Globally",
    "Next",
    "Not",
    "Or",
    "TRUE",
    "Unary",
    "Until",
    "atoms",
    "is_propositional",
    "subformulas",
]


@dataclass(frozen=True, slots=True)
class Formula:
    """Base of every formula node.

    The structural hash is computed on first use and cached, from the children's cached
    hashes, so hashing a formula again (dict lookups of tasks, memo tables) is O(1).
    """

    span: Span | None = field(default=None, compare=False, hash=False, repr=False, kw_only=True)
    _hash: int | None = field(default=None, init=False, compare=False, hash=False, repr=False)

    def _cached_hash(self) -> int:
        h = self._hash
        if h is None:
            h = hash((type(self).__name__, *(getattr(self, f) for f in self._fields)))  # type: ignore[attr-defined]
            object.__setattr__(self, "_hash", h)
        return h


@dataclass(frozen=True, slots=True)
class Atom(Formula):
    """An atomic proposition, true at a step when the step maps its name to true."""

    name: str


@dataclass(frozen=True, slots=True)
class Const(Formula):
    """``true`` or ``false``."""

    value: bool


@dataclass(frozen=True, slots=True)
class Unary(Formula):
    """An operator of one operand."""

    arg: Formula


@dataclass(frozen=True, slots=True)
class Not(Unary):
    """¬φ."""


@dataclass(frozen=True, slots=True)
class Next(Unary):
    """X φ — strong next: false at the last step."""


@dataclass(frozen=True, slots=True)
class Finally(Unary):
    """F φ — φ at this or some later step."""


@dataclass(frozen=True, slots=True)
class Globally(Unary):
    """G φ — φ at this and every later step."""


@dataclass(frozen=True, slots=True)
class Binary(Formula):
    """An operator of two operands."""

    left: Formula
    right: Formula


@dataclass(frozen=True, slots=True)
class And(Binary):
    """φ ∧ ψ."""


@dataclass(frozen=True, slots=True)
class Or(Binary):
    """φ ∨ ψ."""


@dataclass(frozen=True, slots=True)
class Until(Binary):
    """φ U ψ — strong until: ψ at some step, φ at every step before it."""


for _cls in (Atom, Const, Not, Next, Finally, Globally, And, Or, Until):
    _cls._fields = tuple(  # type: ignore[attr-defined]
        f for f in _cls.__dataclass_fields__ if f not in ("span", "_hash")
    )
    _cls.__hash__ = Formula._cached_hash  # type: ignore[method-assign]
Formula._fields = ()  # type: ignore[attr-defined]
Unary._fields = ("arg",)  # type: ignore[attr-defined]
Binary._fields = ("left", "right")  # type: ignore[attr-defined]

TRUE = Const(True)
FALSE = Const(False)


def subformulas(f: Formula) -> Iterator[Formula]:
    """Every subformula, children before parents (post-order), repeats included.

    Iterative, so a 1000-deep mission costs O(size), not O(size × depth).
    """
    stack: list[tuple[Formula, bool]] = [(f, False)]
    while stack:
        g, expanded = stack.pop()
        if expanded:
            yield g
            continue
        stack.append((g, True))
        if isinstance(g, Binary):
            stack.append((g.right, False))
            stack.append((g.left, False))
        elif isinstance(g, Unary):
            stack.append((g.arg, False))


def atoms(f: Formula) -> set[str]:
    """Names of the atomic propositions in ``f``."""
    return {g.name for g in subformulas(f) if isinstance(g, Atom)}


def is_propositional(f: Formula) -> bool:
    """True when ``f`` has no temporal operator."""
    return not any(isinstance(g, (Next, Finally, Globally, Until)) for g in subformulas(f))

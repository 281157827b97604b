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
    "SpanSource",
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

    The structural hash — of the class name and the fields' hashes — is cached in
    ``_hash``: computed on first use (the parser computes it as it builds the node), from
    the children's cached hashes, so hashing a formula again (dict lookups of tasks, memo
    tables) is O(1).
    """

    span: Span | None = field(default=None, compare=False, hash=False, repr=False, kw_only=True)
    _hash: int | None = field(default=None, init=False, compare=False, hash=False, repr=False)
    # With a SpanSource in ``span``: where in it this node's span is (see SpanSource).
    _at: int = field(default=-1, init=False, compare=False, hash=False, repr=False)


class SpanSource:
    """What a parser may put in a node's ``span`` instead of a :class:`Span`: the node's
    ``span`` attribute is then ``source.span_at(node._at)``, worked out on first read.

    Parsing a large mission builds tens of thousands of nodes whose spans are only ever
    read to point an error message at a subformula; this way they cost nothing until then.
    """

    __slots__ = ()

    def span_at(self, at: int) -> Span:  # pragma: no cover - the parser's subclass overrides it
        raise NotImplementedError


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


_FORMULA_CLASSES = (Atom, Const, Not, Next, Finally, Globally, And, Or, Until)
for _cls in _FORMULA_CLASSES:
    _cls._fields = tuple(  # type: ignore[attr-defined]
        f for f in _cls.__dataclass_fields__ if f not in ("span", "_hash", "_at")
    )
Formula._fields = ()  # type: ignore[attr-defined]
Unary._fields = ("arg",)  # type: ignore[attr-defined]
Binary._fields = ("left", "right")  # type: ignore[attr-defined]


class _Slots:
    """The slot descriptors' setters and getters, for code that builds nodes in bulk (the
    parser): ``object.__new__(cls)`` plus these is what ``__init__`` does, minus a call."""

    span = Formula.__dict__["span"]
    set_span = span.__set__
    set_hash = Formula.__dict__["_hash"].__set__
    get_hash = Formula.__dict__["_hash"].__get__
    set_at = Formula.__dict__["_at"].__set__
    set_name = Atom.__dict__["name"].__set__
    set_value = Const.__dict__["value"].__set__
    set_arg = Unary.__dict__["arg"].__set__
    set_left = Binary.__dict__["left"].__set__
    set_right = Binary.__dict__["right"].__set__


def _span_get(self: Formula) -> Span | None:
    v = _Slots.span.__get__(self)
    if isinstance(v, SpanSource):
        v = v.span_at(self._at)
        _Slots.set_span(self, v)
    return v


def _span_set(self: Formula, value: Span | None) -> None:
    _Slots.set_span(self, value)


def _install_fast_methods() -> None:
    """Replace the generated ``__init__`` and the generic hash by per-arity versions, and
    the ``span`` slot by a property that resolves a :class:`SpanSource`.

    A frozen dataclass sets each field through ``object.__setattr__``; writing the slots
    through their descriptors does the same (same fields, same signature, still frozen
    afterwards) in about half the time, which matters when parsing builds 10⁴–10⁵ nodes.
    The hash of a node is the hash of its class name and its fields' hashes, cached.
    """
    S = _Slots
    set_span, set_hash, get_hash, set_at = S.set_span, S.set_hash, S.get_hash, S.set_at

    def atom_init(self, name, *, span=None):  # noqa: ANN001
        S.set_name(self, name)
        set_span(self, span)
        set_hash(self, None)
        set_at(self, -1)

    def const_init(self, value, *, span=None):  # noqa: ANN001
        S.set_value(self, value)
        set_span(self, span)
        set_hash(self, None)
        set_at(self, -1)

    def unary_init(self, arg, *, span=None):  # noqa: ANN001
        S.set_arg(self, arg)
        set_span(self, span)
        set_hash(self, None)
        set_at(self, -1)

    def binary_init(self, left, right, *, span=None):  # noqa: ANN001
        S.set_left(self, left)
        S.set_right(self, right)
        set_span(self, span)
        set_hash(self, None)
        set_at(self, -1)

    def one_field_hash(get, cls_name: str):  # noqa: ANN001, ANN202
        def __hash__(self):  # noqa: N807, ANN001, ANN202
            h = get_hash(self)
            if h is None:
                h = hash((cls_name, hash(get(self))))
                set_hash(self, h)
            return h

        return __hash__

    def two_field_hash(get_l, get_r, cls_name: str):  # noqa: ANN001, ANN202
        def __hash__(self):  # noqa: N807, ANN001, ANN202
            h = get_hash(self)
            if h is None:
                h = hash((cls_name, hash(get_l(self)), hash(get_r(self))))
                set_hash(self, h)
            return h

        return __hash__

    for c in _FORMULA_CLASSES:
        if c is Atom:
            init, h = atom_init, one_field_hash(Atom.__dict__["name"].__get__, "Atom")
        elif c is Const:
            init, h = const_init, one_field_hash(Const.__dict__["value"].__get__, "Const")
        elif issubclass(c, Unary):
            init, h = unary_init, one_field_hash(Unary.__dict__["arg"].__get__, c.__name__)
        else:
            init, h = binary_init, two_field_hash(Binary.__dict__["left"].__get__, Binary.__dict__["right"].__get__, c.__name__)
        c.__init__ = init  # type: ignore[misc]
        c.__hash__ = h  # type: ignore[method-assign]
    Formula.span = property(_span_get, _span_set, doc="Where the node was parsed from, or None.")  # type: ignore[assignment,misc]


_install_fast_methods()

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
    out: set[str] = set()
    stack = [f]
    pop, push = stack.pop, stack.append
    while stack:
        g = pop()
        t = type(g)
        if t is Atom:
            out.add(g.name)  # type: ignore[attr-defined]
        elif t is Const:
            continue
        elif isinstance(g, Binary):
            push(g.right)
            push(g.left)
        elif isinstance(g, Unary):
            push(g.arg)
        elif isinstance(g, Atom):  # a subclass
            out.add(g.name)
    return out


_TEMPORAL = (Next, Finally, Globally, Until)


def is_propositional(f: Formula) -> bool:
    """True when ``f`` has no temporal operator.

    Iterative, and checks the common node types by identity first: the grammar asks this
    of every condition of every task.
    """
    stack = [f]
    pop, push = stack.pop, stack.append
    while stack:
        g = pop()
        t = type(g)
        if t is Atom or t is Const:
            continue
        if t is And or t is Or:
            push(g.right)  # type: ignore[attr-defined]
            push(g.left)  # type: ignore[attr-defined]
        elif t is Not:
            push(g.arg)  # type: ignore[attr-defined]
        elif isinstance(g, _TEMPORAL):
            return False
        elif isinstance(g, Binary):
            push(g.right)
            push(g.left)
        elif isinstance(g, Unary):
            push(g.arg)
    return True

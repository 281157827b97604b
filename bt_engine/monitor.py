"""An incremental LTLf monitor: fed one state at a time, it says whether the trace seen so
far satisfies the formula, and whether that verdict is final (no continuation can change it).

It works by formula progression. The formula is put in negation normal form (with weak
next and release so that negation needs no lookahead); the monitor keeps a positive
boolean combination of obligations on the rest of the trace, each either *strong* (the
rest must be non-empty and satisfy it) or *weak* (the rest may be empty). If the trace
ends now, strong obligations fail and weak ones hold. The verdict is final when the
obligations simplify to true or to false: sound, though it may notice a final verdict
later than an exact automaton would.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until

__all__ = ["Monitor", "Verdict", "bounded_witness"]

# Internal terms are tuples, hashed and compared structurally.
_T = ("T",)
_F = ("F",)


def _nnf(f: Formula, neg: bool = False) -> tuple:
    if isinstance(f, Const):
        return _T if f.value != neg else _F
    if isinstance(f, Atom):
        return ("p", f.name, not neg)
    if isinstance(f, Not):
        return _nnf(f.arg, not neg)
    if isinstance(f, And):
        return ("or" if neg else "and", _nnf(f.left, neg), _nnf(f.right, neg))
    if isinstance(f, Or):
        return ("and" if neg else "or", _nnf(f.left, neg), _nnf(f.right, neg))
    if isinstance(f, Next):
        return ("WX" if neg else "X", _nnf(f.arg, neg))
    if isinstance(f, Finally):
        return ("G" if neg else "Fin", _nnf(f.arg, neg))
    if isinstance(f, Globally):
        return ("Fin" if neg else "G", _nnf(f.arg, neg))
    if isinstance(f, Until):
        return ("R" if neg else "U", _nnf(f.left, neg), _nnf(f.right, neg))
    raise TypeError(f"not a formula: {f!r}")


def _mk(op: str, items) -> tuple:
    unit, zero = (_T, _F) if op == "&" else (_F, _T)
    out: set[tuple] = set()
    for it in items:
        if it == zero:
            return zero
        if it == unit:
            continue
        if it[0] == op:
            out.update(it[1])
        else:
            out.add(it)
    if not out:
        return unit
    if len(out) == 1:
        return next(iter(out))
    return (op, frozenset(out))


def _prog(f: tuple, s: Mapping[str, bool]) -> tuple:
    """What the rest of the trace must satisfy once ``s`` is consumed."""
    tag = f[0]
    if tag == "T" or tag == "F":
        return f
    if tag == "p":
        return _T if bool(s.get(f[1], False)) == f[2] else _F
    if tag == "and":
        return _mk("&", (_prog(f[1], s), _prog(f[2], s)))
    if tag == "or":
        return _mk("|", (_prog(f[1], s), _prog(f[2], s)))
    if tag == "X":
        return ("S", f[1])
    if tag == "WX":
        return ("W", f[1])
    if tag == "Fin":
        return _mk("|", (_prog(f[1], s), ("S", f)))
    if tag == "G":
        return _mk("&", (_prog(f[1], s), ("W", f)))
    if tag == "U":
        return _mk("|", (_prog(f[2], s), _mk("&", (_prog(f[1], s), ("S", f)))))
    if tag == "R":
        return _mk("&", (_prog(f[2], s), _mk("|", (_prog(f[1], s), ("W", f)))))
    raise ValueError(tag)


def _advance(state: tuple, s: Mapping[str, bool]) -> tuple:
    tag = state[0]
    if tag == "S" or tag == "W":
        return _prog(state[1], s)
    if tag == "&" or tag == "|":
        return _mk(tag, (_advance(x, s) for x in state[1]))
    return state


def _at_end(state: tuple) -> bool:
    tag = state[0]
    if tag == "T" or tag == "W":
        return True
    if tag == "F" or tag == "S":
        return False
    if tag == "&":
        return all(_at_end(x) for x in state[1])
    return any(_at_end(x) for x in state[1])


@dataclass(frozen=True, slots=True)
class Verdict:
    """After ``steps`` states: would the trace satisfy the formula if it ended now, and
    can any continuation change that?"""

    satisfied: bool
    final: bool
    steps: int


class Monitor:
    """Feed states with :meth:`step`; read :attr:`verdict`.

    >>> from bt_engine import parse
    >>> m = Monitor(parse("F a"))
    >>> m.step({"a": False}), m.step({"a": True})
    (Verdict(satisfied=False, final=False, steps=1), Verdict(satisfied=True, final=True, steps=2))
    """

    __slots__ = ("formula", "_state", "_steps", "final_at", "_verdict")

    def __init__(self, formula: Formula) -> None:
        self.formula = formula
        self._state: tuple = ("S", _nnf(formula))
        self._steps = 0
        self.final_at: int | None = None
        self._verdict: Verdict | None = None

    def step(self, state: Mapping[str, bool]) -> Verdict:
        """Consume one state; the verdict for the trace so far."""
        if self._verdict is not None and self._verdict.final:
            self._steps += 1
            self._verdict = Verdict(self._verdict.satisfied, True, self._steps)
            return self._verdict
        self._state = _advance(self._state, state)
        self._steps += 1
        final = self._state == _T or self._state == _F
        if final and self.final_at is None:
            self.final_at = self._steps
        self._verdict = Verdict(_at_end(self._state), final, self._steps)
        return self._verdict

    @property
    def verdict(self) -> Verdict | None:
        """The latest verdict; None before the first state (LTLf has no empty traces)."""
        return self._verdict


def bounded_witness(
    formula: Formula,
    names: list[str],
    max_len: int,
    derive: Callable[[dict[str, bool]], dict[str, bool]] | None = None,
) -> list[dict[str, bool]] | None:
    """A shortest trace of at most ``max_len`` steps over ``names`` that satisfies
    ``formula``, or None: an exact bounded search, breadth first over progression states.

    ``derive`` adds propositions fixed by the others (a mission's ``Action_X`` ⇔ PoC).
    """
    import itertools

    steps = []
    for bits in itertools.product((False, True), repeat=len(names)):
        s = dict(zip(names, bits))
        if derive is not None:
            s.update(derive(s))
        steps.append(s)
    frontier: dict[tuple, list[dict[str, bool]]] = {("S", _nnf(formula)): []}
    seen = set(frontier)
    for _ in range(max_len):
        nxt: dict[tuple, list[dict[str, bool]]] = {}
        for state, path in frontier.items():
            for s in steps:
                st = _advance(state, s)
                if _at_end(st):
                    return path + [s]
                if st != _F and st not in seen:
                    seen.add(st)
                    nxt[st] = path + [s]
        if not nxt:
            return None
        frontier = nxt
    return None

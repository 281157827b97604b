"""An incremental LTLf monitor: fed one state at a time, it says whether the trace seen so
far satisfies the formula, and whether that verdict is final (no continuation can change it).

It works by formula progression. The formula is put in negation normal form (with weak
next and release so that negation needs no lookahead); the monitor keeps a positive
boolean combination of obligations on the rest of the trace, each either *strong* (the
rest must be non-empty and satisfy it) or *weak* (the rest may be empty), in disjunctive
normal form with absorption, so the states are finitely many; transitions are memoised
per formula, so a tick that reaches a state seen before (in this run or an earlier one)
costs one dictionary lookup. If the trace ends now, strong obligations fail and weak ones
hold. The verdict is final when the obligations simplify to true or to false: sound,
though it may notice a final verdict later than an exact automaton would.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until
from .formula import atoms as atoms_of
from .predicates import compile_condition

__all__ = ["Monitor", "MonitorDfa", "Verdict", "bounded_witness", "explicit_dfa"]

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


# ---------------------------------------------------------------- obligations in DNF
#
# A monitor state is a positive boolean combination of obligations in disjunctive normal
# form: a frozenset of clauses, each a frozenset of obligations. An obligation is an int,
# 2·term + strong, where term numbers a subformula of the NNF formula (interned) and strong
# says the rest of the trace must be non-empty and satisfy it (weak: it may be empty).
# TRUE is the one empty clause, FALSE no clause. Every obligation's term is a subformula,
# so the states are finitely many; a clause that contains another is dropped (absorption)
# and a strong obligation absorbs the weak one of the same term. Transitions are memoised
# per formula (:class:`_Automaton`): a state seen before costs one lookup per step.

_TRUE: frozenset = frozenset((frozenset(),))
_FALSE: frozenset = frozenset()


def _tidy(c: frozenset) -> frozenset:
    """A clause without the weak obligations whose term is also a strong one."""
    drop = [o for o in c if not o & 1 and o + 1 in c]
    return c.difference(drop) if drop else c


def _absorb(clauses: set[frozenset]) -> frozenset:
    """The clauses without those that contain another clause."""
    out: list[frozenset] = []
    for c in sorted({_tidy(c) for c in clauses}, key=len):
        if not any(o <= c for o in out):
            out.append(c)
    return frozenset(out)


def _or(a: frozenset, b: frozenset) -> frozenset:
    if a == _TRUE or b == _TRUE:
        return _TRUE
    if not a:
        return b
    if not b:
        return a
    return _absorb(set(a) | set(b))


MAX_CLAUSES = 256
"""A state of more clauses than this (a conjunction of many disjunctions: a 100-task ∧
chain of F) makes the monitor fall back to the DP semantics on the trace it has seen."""


class _TooBig(Exception):
    pass


def _and(a: frozenset, b: frozenset) -> frozenset:
    if not a or not b:
        return _FALSE
    if a == _TRUE:
        return b
    if b == _TRUE:
        return a
    if len(a) * len(b) > MAX_CLAUSES * 4:
        raise _TooBig
    r = _absorb({x | y for x in a for y in b})
    if len(r) > MAX_CLAUSES:
        raise _TooBig
    return r


_MEMO_MAX = 200_000
"""Memoised progressions kept per formula before the memo starts over."""


class _Automaton:
    """The memoised progression of one formula over letters (bit i: the formula's i-th atom)."""

    __slots__ = ("atoms", "nodes", "start", "_ids", "_prog", "_next", "_end")

    def __init__(self, formula: Formula) -> None:
        from .formula import atoms

        self.atoms: tuple[str, ...] = tuple(sorted(atoms(formula)))
        self.nodes: list[tuple] = []  # term → (tag, operand terms…) or ("p", atom bit, polarity)
        self._ids: dict[tuple, int] = {}
        self.start: frozenset = frozenset((frozenset((2 * self._intern(_nnf(formula)) + 1,)),))
        self._prog: dict[tuple[int, int], frozenset] = {}
        self._next: dict[tuple[frozenset, int], frozenset] = {}
        self._end: dict[frozenset, bool] = {}

    def _intern(self, t: tuple) -> int:
        got = self._ids.get(t)
        if got is not None:
            return got
        tag = t[0]
        if tag == "p":
            node: tuple = ("p", self.atoms.index(t[1]), t[2])
        elif tag in ("T", "F"):
            node = (tag,)
        else:
            node = (tag, *(self._intern(x) for x in t[1:]))
        self._ids[t] = len(self.nodes)
        self.nodes.append(node)
        return self._ids[t]

    def letter(self, s: Mapping[str, bool]) -> int:
        """The formula's atoms' truth values in ``s`` as bits (a missing name is false)."""
        get = s.get
        bits = 0
        for i, a in enumerate(self.atoms):
            if get(a, False):
                bits |= 1 << i
        return bits

    def _one(self, strong: bool, term: int) -> frozenset:
        return frozenset((frozenset((2 * term + strong,)),))

    def prog(self, term: int, letter: int) -> frozenset:
        """What the rest of the trace must satisfy once a step with ``letter`` is consumed."""
        key = (term, letter)
        got = self._prog.get(key)
        if got is not None:
            return got
        f = self.nodes[term]
        tag = f[0]
        if tag == "T":
            r = _TRUE
        elif tag == "F":
            r = _FALSE
        elif tag == "p":
            r = _TRUE if bool(letter >> f[1] & 1) == f[2] else _FALSE
        elif tag == "and":
            r = _and(self.prog(f[1], letter), self.prog(f[2], letter))
        elif tag == "or":
            r = _or(self.prog(f[1], letter), self.prog(f[2], letter))
        elif tag == "X":
            r = self._one(True, f[1])
        elif tag == "WX":
            r = self._one(False, f[1])
        elif tag == "Fin":
            r = _or(self.prog(f[1], letter), self._one(True, term))
        elif tag == "G":
            r = _and(self.prog(f[1], letter), self._one(False, term))
        elif tag == "U":
            r = _or(self.prog(f[2], letter), _and(self.prog(f[1], letter), self._one(True, term)))
        elif tag == "R":
            r = _and(self.prog(f[2], letter), _or(self.prog(f[1], letter), self._one(False, term)))
        else:  # pragma: no cover - _nnf produces only the tags above
            raise ValueError(tag)
        self._prog[key] = r
        return r

    def advance(self, state: frozenset, letter: int) -> frozenset:
        """The state after a step with ``letter``."""
        key = (state, letter)
        got = self._next.get(key)
        if got is None:
            if len(self._prog) > _MEMO_MAX or len(self._next) > _MEMO_MAX:  # bounded memory on long runs
                self._prog.clear()
                self._next.clear()
            got = _FALSE
            for clause in state:
                c = _TRUE
                for o in clause:
                    c = _and(c, self.prog(o >> 1, letter))
                    if not c:
                        break
                got = _or(got, c)
                if got == _TRUE:
                    break
            self._next[key] = got
        return got

    def at_end(self, state: frozenset) -> bool:
        """Whether the trace satisfies the formula if it ends now: some clause only weak."""
        got = self._end.get(state)
        if got is None:
            got = self._end[state] = any(all(not o & 1 for o in c) for c in state)
        return got


_AUTOMATA: dict[Formula, _Automaton] = {}


def _automaton(formula: Formula) -> _Automaton:
    """The formula's (shared) automaton; a small cache, cleared when it grows past 256."""
    a = _AUTOMATA.get(formula)
    if a is None:
        if len(_AUTOMATA) >= 256:
            _AUTOMATA.clear()
        a = _AUTOMATA[formula] = _Automaton(formula)
    return a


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

    __slots__ = ("formula", "_auto", "_state", "_steps", "final_at", "_verdict", "_letters", "_trace")

    def __init__(self, formula: Formula) -> None:
        self.formula = formula
        self._auto = _automaton(formula)
        self._state: frozenset = self._auto.start
        self._steps = 0
        self.final_at: int | None = None
        self._verdict: Verdict | None = None
        self._letters: list[int] = []
        self._trace = None  # the DP fallback's trace (bt_engine.semantics.Trace), once the state grew too big

    @property
    def exact(self) -> bool:
        """False once the monitor fell back to the DP semantics (then no verdict is final)."""
        return self._trace is None

    def step(self, state: Mapping[str, bool]) -> Verdict:
        """Consume one state; the verdict for the trace so far."""
        v = self._verdict
        self._steps += 1
        if v is not None and v.final:
            self._verdict = Verdict(v.satisfied, True, self._steps)
            return self._verdict
        auto = self._auto
        letter = auto.letter(state)
        if self._trace is not None:
            return self._dp_step(letter)
        self._letters.append(letter)
        try:
            st = self._state = auto.advance(self._state, letter)
        except _TooBig:
            return self._fall_back()
        final = st == _TRUE or not st
        if final and self.final_at is None:
            self.final_at = self._steps
        self._verdict = Verdict(auto.at_end(st), final, self._steps)
        return self._verdict

    def _fall_back(self) -> Verdict:
        """Switch to the DP semantics over the letters seen so far (bounded cost per tick)."""
        from .semantics import Trace

        atoms = self._auto.atoms
        self._trace = Trace({a: [bool(l >> i & 1) for l in self._letters] for i, a in enumerate(atoms)},
                            length=len(self._letters))
        self._letters = []
        return self._verdict_now()

    def _dp_step(self, letter: int) -> Verdict:
        atoms = self._auto.atoms
        self._trace.append({a: bool(letter >> i & 1) for i, a in enumerate(atoms)})  # type: ignore[union-attr]
        return self._verdict_now()

    def _verdict_now(self) -> Verdict:
        from .semantics import holds

        self._verdict = Verdict(holds(self.formula, self._trace), False, self._steps)  # type: ignore[arg-type]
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
    Raises ValueError when the search's states grow past :data:`MAX_CLAUSES` clauses.
    """
    steps = []
    for bits in itertools.product((False, True), repeat=len(names)):
        s = dict(zip(names, bits))
        if derive is not None:
            s.update(derive(s))
        steps.append(s)
    auto = _automaton(formula)
    letters = [auto.letter(s) for s in steps]
    frontier: dict[frozenset, list[dict[str, bool]]] = {auto.start: []}
    seen = set(frontier)
    for _ in range(max_len):
        nxt: dict[frozenset, list[dict[str, bool]]] = {}
        for state, path in frontier.items():
            for s, letter in zip(steps, letters):
                try:
                    st = auto.advance(state, letter)
                except _TooBig:
                    raise ValueError("the formula's monitor states are too large for an exact search") from None
                if auto.at_end(st):
                    return path + [s]
                if st and st not in seen:
                    seen.add(st)
                    nxt[st] = path + [s]
        if not nxt:
            return None
        frontier = nxt
    return None


@dataclass(frozen=True, slots=True)
class MonitorDfa:
    """The :class:`Monitor` of a formula as an explicit automaton: every state it can reach,
    numbered ``0`` (the start) … ``len(states) - 1``, the states whose verdict is *satisfied*
    last (``satisfied_from`` on), and per state its successor as a decision tree over the
    propositions it reads (:func:`explicit_dfa`)."""

    states: int
    satisfied_from: int
    """States ``>= satisfied_from`` satisfy the formula if the trace ends there."""
    false_state: int | None
    """The state whose verdict is final and false (no continuation can satisfy), if reachable."""
    true_state: int | None
    """The state whose verdict is final and true, if reachable."""
    step: tuple[object, ...]
    """Per state: its successor as an int, or ``(proposition, then, else)`` decision nodes."""
    propositions: tuple[str, ...]
    """Every proposition a transition reads (sorted)."""


def explicit_dfa(formula: Formula, derived: Mapping[str, Formula] | None = None, max_states: int = 256,
                 max_inputs: int = 14, max_explored: int = 4096, max_transitions: int = 100_000) -> MonitorDfa:
    """Every state :class:`Monitor` ``(formula)`` can reach, over every state of the world,
    with its transitions: the same verdicts, step for step, as the monitor (same
    progression, same states, so the same "final" as it notices it).

    ``derived`` gives atoms that are functions of others (a δMonitor reads ``Action_X`` as
    X's postcondition): such an atom is never an input, its formula's atoms are. The
    automaton is minimised (equivalent states, same verdicts, merged). Raises ValueError
    when more than ``max_explored`` monitor states are reachable or more than
    ``max_states`` remain after minimising, when enumerating them takes more than
    ``max_transitions`` progression steps (each costs up to a millisecond), when one state's
    transition reads more than ``max_inputs`` propositions, or when a state grows past
    :data:`MAX_CLAUSES` clauses (there the monitor falls back to the DP semantics, whose
    verdicts no automaton of its states gives; whether it does can depend on the order it
    folds a clause in, so a clause that could is refused in any order). The last
    64 automata are remembered: an export, a Groot2 server and a test of the same mission
    enumerate it once.
    """
    return _explicit_dfa(formula, tuple(sorted((derived or {}).items(), key=lambda kv: kv[0])), max_states, max_inputs,
                         max_explored, max_transitions)


@functools.lru_cache(maxsize=64)
def _explicit_dfa(formula: Formula, derived_items: tuple[tuple[str, Formula], ...], max_states: int,
                  max_inputs: int, max_explored: int, max_transitions: int) -> MonitorDfa:
    """:func:`explicit_dfa` with ``derived`` as sorted pairs (hashable, for the cache)."""
    en = _Enumeration(formula, dict(derived_items))
    order, ids, raw = en.explore(max_inputs, max_explored, max_transitions)
    return _minimise(en.auto, order, ids, raw, max_states)


class _Enumeration:
    """Every state the monitor of a formula reaches, over every valuation of what each
    state reads (:func:`explicit_dfa`'s first half)."""

    def __init__(self, formula: Formula, derived: dict[str, Formula]) -> None:
        self.derived = derived
        self.auto = _Automaton(formula)  # a private one: the enumeration must not evict the shared memo
        self.fns = {a: compile_condition(f) for a, f in derived.items()}
        self.term_atoms: dict[int, frozenset[str]] = {}
        self.ands: dict[tuple, frozenset] = {}
        self.ors: dict[tuple, frozenset] = {}

    def atoms_of_term(self, term: int) -> frozenset[str]:
        got = self.term_atoms.get(term)
        if got is None:
            node = self.auto.nodes[term]
            if node[0] == "p":
                got = frozenset((self.auto.atoms[node[1]],))
            else:
                got = frozenset().union(*(self.atoms_of_term(t) for t in node[1:]))
            self.term_atoms[term] = got
        return got

    def inputs(self, state: frozenset) -> tuple[str, ...]:
        """The propositions ``state``'s transition reads (a derived atom: its formula's)."""
        names: set[str] = set()
        derived = self.derived
        for clause in state:
            for o in clause:
                for a in self.atoms_of_term(o >> 1):
                    names |= atoms_of(derived[a]) if a in derived else {a}
        return tuple(sorted(names))

    def advance(self, clauses: list[list[int]], letter: int) -> frozenset:
        """_Automaton.advance, memoised on what the letter makes of each obligation (many
        valuations progress the obligations alike). The monitor folds a clause's
        obligations in its frozenset's order, so whether an intermediate product passes
        MAX_CLAUSES (its fallback to the DP semantics) could depend on that order: a clause
        whose progressed parts could multiply past it in *some* order is refused."""
        auto, ands = self.auto, self.ands
        parts = []
        for clause in clauses:
            key = tuple(auto.prog(o >> 1, letter) for o in clause)
            got = ands.get(key)
            if got is None:
                bound = 1
                for r in key:
                    bound *= len(r) or 1
                if bound > MAX_CLAUSES:
                    raise _TooBig
                got = _TRUE
                for r in key:
                    got = _and(got, r)
                    if not got:
                        break
                ands[key] = got
            parts.append(got)
        key2 = tuple(parts)
        out = self.ors.get(key2)
        if out is None:
            out = _FALSE
            for c in parts:
                out = _or(out, c)
                if out == _TRUE:
                    break
            self.ors[key2] = out
        return out

    def letter(self, s: dict[str, bool]) -> int:
        """The monitor's letter (a bit per atom) for the valuation ``s`` of the inputs."""
        fns = self.fns
        letter = 0
        for i, a in enumerate(self.auto.atoms):
            fn = fns.get(a)
            if (fn(s) if fn is not None else s.get(a, False)):
                letter |= 1 << i
        return letter

    def explore(self, max_inputs: int, max_explored: int,
                max_transitions: int) -> tuple[list[frozenset], dict[frozenset, int], list[tuple[tuple[str, ...], list[int]]]]:
        """The reachable states in order of discovery, their numbers, and per state the
        names it reads with its successor for each valuation of them."""
        auto = self.auto
        ids: dict[frozenset, int] = {auto.start: 0}
        order = [auto.start]
        raw: list[tuple[tuple[str, ...], list[int]]] = []
        k = spent = 0
        while k < len(order):
            state = order[k]
            k += 1
            names = self.inputs(state)
            clauses = [sorted(c) for c in state]
            if len(names) > max_inputs:
                raise ValueError(f"a monitor state reads {len(names)} propositions (more than {max_inputs})")
            spent += 1 << len(names)
            if spent > max_transitions:
                raise ValueError(f"enumerating the monitor's states takes more than {max_transitions} progression steps")
            succ: list[int] = []
            for bits in itertools.product((False, True), repeat=len(names)):
                try:
                    nxt = self.advance(clauses, self.letter(dict(zip(names, bits))))
                except _TooBig:
                    raise ValueError(f"a monitor state may grow past {MAX_CLAUSES} clauses") from None
                j = ids.get(nxt)
                if j is None:
                    if len(order) >= max_explored:
                        raise ValueError(f"the monitor reaches more than {max_explored} states")
                    j = ids[nxt] = len(order)
                    order.append(nxt)
                succ.append(j)
            raw.append((names, succ))
        return order, ids, raw


def _minimise(auto: _Automaton, order: list[frozenset], ids: dict[frozenset, int],
              raw: list[tuple[tuple[str, ...], list[int]]], max_states: int) -> MonitorDfa:
    """:func:`explicit_dfa`'s second half: the enumerated states minimised and numbered."""
    # Minimise (Moore): states with the same verdict whose transitions lead to the same
    # classes are one. The verdict is (satisfied, final-true, final-false); a reduced
    # decision tree over the sorted names is canonical, so equal functions compare equal.
    label = [(auto.at_end(st), st == _TRUE, not st) for st in order]
    cls = _classes(label)
    while True:
        sig = [(cls[i], _decide(names, [cls[j] for j in succ])) for i, (names, succ) in enumerate(raw)]
        new_cls = _classes(sig)
        if max(new_cls) == max(cls):
            break
        cls = new_cls
    # Number the classes: the start's is 0 (it never satisfies: its one obligation is
    # strong), then the other unsatisfied ones, then the satisfied ones.
    first = {}
    for i, c in enumerate(cls):
        first.setdefault(c, i)
    if len(first) > max_states:
        raise ValueError(f"the monitor has {len(first)} states after minimising (more than {max_states})")
    ranked = sorted(first, key=lambda c: (label[first[c]][0], c != cls[0], first[c]))
    num = {c: k for k, c in enumerate(ranked)}
    steps = tuple(_decide(raw[first[c]][0], [num[cls[j]] for j in raw[first[c]][1]]) for c in ranked)
    read = sorted({n for names, _ in raw for n in names})
    return MonitorDfa(
        states=len(ranked), satisfied_from=sum(1 for c in ranked if not label[first[c]][0]),
        false_state=num[cls[ids[_FALSE]]] if _FALSE in ids else None,
        true_state=num[cls[ids[_TRUE]]] if _TRUE in ids else None,
        step=steps, propositions=tuple(read))


def _classes(keys: list) -> list[int]:
    """Class number per item: equal keys, equal numbers (numbered by first occurrence)."""
    seen: dict = {}
    return [seen.setdefault(k, len(seen)) for k in keys]


def _decide(names: tuple[str, ...], succ: list[int]) -> object:
    """The successor table (index: the bits of ``names``, the first name most significant)
    as a decision tree: an int, or ``(name, then, else)``; equal halves merge."""
    if not names:
        return succ[0]
    half = len(succ) // 2
    low, high = _decide(names[1:], succ[:half]), _decide(names[1:], succ[half:])
    return low if low == high else (names[0], high, low)

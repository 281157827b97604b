"""Cross-check of prove's automaton of Ψ against ltlf2dfa + MONA (optional peers).

prove builds Ψ's automaton from our own progression (:func:`bt_engine.monitor.explicit_dfa`,
minimised); a wrong automaton would make every PROVED it gives worthless. This module
builds MONA's DFA of the same formula (through ltlf2dfa, which ships with the ``bench``
extra; MONA is the Debian package ``mona``), reads its DOT output, and decides *language
equivalence on non-empty traces* by a breadth-first search of the product of the two
automata over every valuation of the formula's propositions: :func:`cross_check` returns
the shortest trace on which they disagree, or None. :func:`verdicts_agree` also compares
both automata with the trace semantics (:func:`bt_engine.semantics.holds`) on random traces.

The derived atoms prove uses (``Action_X`` read as X's postcondition) are substituted into
the formula MONA gets, so the automaton compared is the one prove searches with.
Neither peer is imported until used; a clear :class:`~bt_engine.errors.LtlfbtError` says
which is missing (the empty trace is left out: LTLf is defined on non-empty traces here,
while ltlf2dfa also accepts or rejects the empty one).
"""

from __future__ import annotations

import functools
import itertools
import random
import re
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

from .errors import LtlfbtError
from .exact import available, to_ltlf2dfa
from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until, atoms
from .monitor import MonitorDfa, explicit_dfa
from .semantics import holds

__all__ = ["MonaDfa", "cross_check", "mona_dfa", "random_formula", "substitute", "verdicts_agree"]

MAX_ATOMS = 10
"""The product search enumerates every valuation of at most this many propositions."""


@dataclass(frozen=True)
class MonaDfa:
    """MONA's DFA as ltlf2dfa prints it: states, the initial one, the accepting ones, and per
    state its edges (a guard over the renamed atoms, the target)."""

    init: int
    accepting: frozenset[int]
    edges: dict[int, list[tuple[object, int]]]

    def step(self, q: int, letter: Mapping[str, bool]) -> int:
        """The successor of ``q`` on ``letter``; MONA's DFA is complete and deterministic."""
        hits = [t for g, t in self.edges.get(q, []) if _eval(g, letter)]
        if len(hits) != 1:
            raise LtlfbtError(f"MONA's automaton is not deterministic and complete at state {q} on {dict(letter)}")
        return hits[0]


# ---------------------------------------------------------------- ltlf2dfa's DOT


def _guard(text: str) -> object:
    """A label (``~a & b``, ``a | ~b``, ``true``) as a tree: ("or"|"and", l, r), ("not", x), str, bool."""
    toks = re.findall(r"[A-Za-z_][A-Za-z0-9_]*|[~&|()!]", text)
    pos = 0

    def peek() -> str | None:
        return toks[pos] if pos < len(toks) else None

    def take() -> str:
        nonlocal pos
        pos += 1
        return toks[pos - 1]

    def orx() -> object:
        left = andx()
        while peek() == "|":
            take()
            left = ("or", left, andx())
        return left

    def andx() -> object:
        left = notx()
        while peek() == "&":
            take()
            left = ("and", left, notx())
        return left

    def notx() -> object:
        t = take()
        if t in ("~", "!"):
            return ("not", notx())
        if t == "(":
            x = orx()
            take()
            return x
        if t in ("true", "false"):
            return t == "true"
        return t

    out = orx()
    if pos != len(toks):
        raise LtlfbtError(f"could not read MONA's edge label {text!r}")
    return out


def _eval(g: object, letter: Mapping[str, bool]) -> bool:
    if isinstance(g, bool):
        return g
    if isinstance(g, str):
        return bool(letter.get(g, False))
    op = g[0]  # type: ignore[index]
    if op == "not":
        return not _eval(g[1], letter)  # type: ignore[index]
    a = _eval(g[1], letter)  # type: ignore[index]
    return (a and _eval(g[2], letter)) if op == "and" else (a or _eval(g[2], letter))  # type: ignore[index]


@functools.lru_cache(maxsize=1)
def _parser() -> object:
    """ltlf2dfa's parser, built once (building its lark grammar costs ~0.3 s)."""
    from ltlf2dfa.parser.ltlf import LTLfParser

    return LTLfParser()


def mona_dfa(f: Formula, rename: dict[str, str]) -> MonaDfa:
    """MONA's DFA of ``f`` (atoms renamed by ``rename``) through ltlf2dfa (the last 256 remembered)."""
    return _mona_dfa(f, tuple(sorted(rename.items())))


@functools.lru_cache(maxsize=256)
def _mona_dfa(f: Formula, rename_items: tuple[tuple[str, str], ...]) -> MonaDfa:
    rename = dict(rename_items)
    missing = available()
    if missing:
        raise LtlfbtError(f"the MONA cross-check needs ltlf2dfa and mona: {missing}")
    dot = _parser()(to_ltlf2dfa(f, rename)).to_dfa()
    if not isinstance(dot, str):
        raise LtlfbtError("ltlf2dfa/mona gave no automaton (it gives up after 30 s)")
    acc = re.search(r"node \[shape = doublecircle\];([^\n]*)", dot)
    init = re.search(r"init -> (\d+);", dot)
    if acc is None or init is None:
        raise LtlfbtError("could not read MONA's automaton")
    edges: dict[int, list[tuple[object, int]]] = {}
    for a, b, label in re.findall(r"^\s*(\d+) -> (\d+) \[label=\"([^\"]*)\"\];", dot, re.M):
        edges.setdefault(int(a), []).append((_guard(label), int(b)))
    return MonaDfa(int(init.group(1)), frozenset(int(x) for x in re.findall(r"\d+", acc.group(1))), edges)


# ---------------------------------------------------------------- the comparison


def substitute(f: Formula, derived: Mapping[str, Formula]) -> Formula:
    """``f`` with every derived atom replaced by its formula."""
    if isinstance(f, Atom):
        return derived.get(f.name, f)
    if isinstance(f, Const):
        return f
    if isinstance(f, (Not, Next, Finally, Globally)):
        return type(f)(substitute(f.arg, derived))
    return type(f)(substitute(f.left, derived), substitute(f.right, derived))  # type: ignore[attr-defined,call-arg]


def _ours_step(d: MonitorDfa, q: int, letter: Mapping[str, bool]) -> int:
    node = d.step[q]
    while not isinstance(node, int):
        name, hi, lo = node  # type: ignore[misc]
        node = hi if letter.get(name, False) else lo
    return node


def cross_check(f: Formula, derived: Mapping[str, Formula] | None = None,
                ours: MonitorDfa | None = None) -> list[dict[str, bool]] | None:
    """The shortest non-empty trace on which our automaton of ``f`` (as prove builds it, with
    ``derived`` atoms) and MONA's disagree; None when their languages are equal."""
    derived = dict(derived or {})
    d = ours if ours is not None else explicit_dfa(f, derived, max_states=4096, max_inputs=14, max_explored=8192,
                                                   max_transitions=60_000)
    plain = substitute(f, derived)
    names = sorted(atoms(plain))
    if len(names) > MAX_ATOMS:
        raise LtlfbtError(f"cross_check enumerates every valuation: {len(names)} propositions, at most {MAX_ATOMS}")
    rename = {n: f"p{i}" for i, n in enumerate(names)}
    mona = mona_dfa(plain, rename)
    letters = [dict(zip(names, bits)) for bits in itertools.product((False, True), repeat=len(names))]
    renamed = [{rename[k]: v for k, v in le.items()} for le in letters]
    start = (0, mona.init)
    parent: dict[tuple[int, int], tuple[tuple[int, int], int] | None] = {start: None}
    queue = deque([start])
    while queue:
        pair = queue.popleft()
        for k, le in enumerate(letters):
            nxt = (_ours_step(d, pair[0], le), mona.step(pair[1], renamed[k]))
            seen = nxt in parent
            if not seen:
                parent[nxt] = (pair, k)
            if (nxt[0] >= d.satisfied_from) != (nxt[1] in mona.accepting):
                trace = [le]
                at = pair
                while parent[at] is not None:
                    at, j = parent[at]  # type: ignore[misc]
                    trace.append(letters[j])
                return trace[::-1]
            if not seen:
                queue.append(nxt)
    return None


def verdicts_agree(f: Formula, rng: random.Random, traces: int = 50, max_len: int = 8) -> int:
    """Random non-empty traces on which ``holds``, our automaton and MONA's all give the same
    verdict (raises LtlfbtError on the first that does not); the number checked."""
    d = explicit_dfa(f, {}, max_states=4096, max_inputs=14, max_explored=8192, max_transitions=60_000)
    names = sorted(atoms(f))
    rename = {n: f"p{i}" for i, n in enumerate(names)}
    mona = mona_dfa(f, rename)
    for _ in range(traces):
        trace = [{n: rng.random() < 0.5 for n in names} for _ in range(rng.randint(1, max_len))]
        q, m = 0, mona.init
        for le in trace:
            q, m = _ours_step(d, q, le), mona.step(m, {rename[k]: v for k, v in le.items()})
        want = holds(f, trace)
        if (q >= d.satisfied_from) != want or (m in mona.accepting) != want:
            raise LtlfbtError(f"verdicts differ on {trace}: holds {want}, ours {q >= d.satisfied_from}, "
                              f"MONA {m in mona.accepting}")
    return traces


def random_formula(rng: random.Random, depth: int = 4, names: tuple[str, ...] = ("a", "b", "c")) -> Formula:
    """A random LTLf formula over ``names`` with every operator (¬ ∧ ∨ X F G U)."""
    if depth == 0 or rng.random() < 0.25:
        return Const(rng.random() < 0.5) if rng.random() < 0.08 else Atom(rng.choice(names))
    k = rng.randrange(7)
    if k < 4:
        return (Not, Next, Finally, Globally)[k](random_formula(rng, depth - 1, names))
    return (And, Or, Until)[k - 4](random_formula(rng, depth - 1, names), random_formula(rng, depth - 1, names))


def mission_automata(mission: object, construction: str | None = None) -> list[tuple[Formula, bool | None]]:
    """Every explicit automaton prove builds for ``mission`` (one per operand of Ψ's top-level
    ∧/∨), each cross-checked against MONA: (operand, True when equal, None when it reads more
    than :data:`MAX_ATOMS` propositions and is not compared)."""
    from .compiler import compile_mission
    from .mission import Mission, load_mission
    from .prove_state import _Psi

    m = mission if isinstance(mission, Mission) else load_mission(mission)  # type: ignore[arg-type]
    psi = _Psi(m, compile_mission(m, construction))
    out: list[tuple[Formula, bool | None]] = []
    for f, d in psi.parts:
        if len(atoms(substitute(f, psi.derived))) > MAX_ATOMS:
            out.append((f, None))
            continue
        out.append((f, cross_check(f, psi.derived, ours=d) is None))
    return out

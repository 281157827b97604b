"""The state of a compiled tree between ticks, and the automaton of Ψ: what :mod:`bt_engine.prove`
searches over and :mod:`bt_engine.fuzz`'s memo remembers transitions by (a module of its own so
that the fuzzer does not import the prover, which imports the fuzzer for its documents)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .mission import Mission
from .nodes import Action, Node
from .status import Status
from .tree import BehaviorTree

__all__ = ["BIG", "STATE_SLOTS", "STATIC_SLOTS", "unclassified_slots"]

SUCCESS, FAILURE, RUNNING, IDLE = Status.SUCCESS, Status.FAILURE, Status.RUNNING, Status.IDLE

STATIC_SLOTS = frozenset({
    "id", "name", "children", "ctx", "fn", "_text", "formula", "role", "floating", "theta", "time_limit",
    "obligations", "task", "ppa", "poc", "t_max", "task_name", "_post_text", "post_formula", "planner", "tasks",
    "unkept", "_step", "fins", "links", "subtasks", "index", "log", "chooser",
})
"""Slots a tick never writes (structure, conditions, limits, links)."""

STATE_SLOTS = frozenset({
    "status", "start", "witnessed", "resets", "done", "latched", "active", "goal", "monitor", "verdict",
    "failed_at", "succeeded_at", "cause", "waiting", "chains", "reopens", "reopened_for", "frozen",
})
"""Slots a tick may write: saved and restored by value."""

_KEY_DROP = {"goal", "active", "failed_at", "cause", "reopened_for", "reopens"}
"""State slots that never decide a later tick (planner bookkeeping, a failure read on the
tick it happens, display notes): restored, but not part of a state's key."""

BIG = 1 << 60


def _slots(cls: type) -> list[str]:
    out: list[str] = []
    for k in cls.__mro__:
        for s in getattr(k, "__slots__", ()):
            if s not in out and s not in ("__weakref__", "__dict__"):
                out.append(s)
    return out


def unclassified_slots(cls: type) -> list[str]:
    """Slots of ``cls`` neither in :data:`STATIC_SLOTS` nor in :data:`STATE_SLOTS` (a test
    keeps this empty for every node class)."""
    return [s for s in _slots(cls) if s not in STATIC_SLOTS and s not in STATE_SLOTS]


# ---------------------------------------------------------------- the tree's state


class _TreeState:
    """Save, restore and key the memories of one compiled tree."""

    def __init__(self, tree: BehaviorTree, abstract: bool) -> None:
        self.tree = tree
        self.abstract = abstract
        self.nodes = list(tree.nodes)
        self.plan: list[tuple[Node, tuple[str, ...]]] = []
        for n in self.nodes:
            bad = unclassified_slots(type(n))
            if bad:
                raise TypeError(f"prove: node class {type(n).__name__} has unclassified slots {bad} "
                                "(classify them in bt_engine.prove.STATIC_SLOTS / STATE_SLOTS)")
            self.plan.append((n, tuple(s for s in _slots(type(n)) if s in STATE_SLOTS)))
        self.actions = [a for a in tree.actions]
        self.recover_tasks = [n for n in self.nodes if hasattr(n, "succeeded_at")]

    def save(self) -> tuple:
        out = []
        for n, slots in self.plan:
            vals = []
            for s in slots:
                v = getattr(n, s)
                if s == "monitor":
                    v = _copy_monitor(v)
                vals.append(v)
            out.append(tuple(vals))
        return tuple(out)

    def restore(self, snap: tuple) -> None:
        for (n, slots), vals in zip(self.plan, snap):
            for s, v in zip(slots, vals):
                if s == "monitor":
                    v = _copy_monitor(v)
                setattr(n, s, v)
        if self.abstract:
            for a in self.actions:
                a.t_max = BIG
        if self.tree.recovery is not None:
            self.tree.recovery.clear()

    def key(self, t_next: int) -> tuple:
        """What decides the tree's future from tick ``t_next`` on."""
        out: list[Any] = []
        for n, slots in self.plan:
            for s in slots:
                if s in _KEY_DROP:
                    continue
                v = getattr(n, s)
                if s == "start":
                    if isinstance(n, Action):
                        if self.abstract or n.status is IDLE or n.status is SUCCESS:
                            continue
                        v = min(t_next - v, n.t_max + 1)
                    else:  # a selector's or task's start equals the tick only on the tick it is set
                        continue
                elif s == "succeeded_at":
                    v = sum(1 for x in self.recover_tasks if x.succeeded_at < v) if v >= 0 else -1
                elif s == "monitor":  # past MAX_CLAUSES the monitor keeps the whole trace: never merged
                    v = v._state if v._trace is None else object()
                elif s == "verdict":
                    v = None if v is None else (v.satisfied, v.final)
                out.append(v)
        return tuple(out)


def _copy_monitor(m: Any) -> Any:
    c = object.__new__(type(m))
    for s in type(m).__slots__:
        v = getattr(m, s)
        if isinstance(v, list):
            v = list(v)
        elif s == "_trace" and v is not None:
            import copy

            v = copy.deepcopy(v)
        setattr(c, s, v)
    return c


# ---------------------------------------------------------------- Ψ's automaton


class _Psi:
    """Ψ's automaton over the trace the tree records (``Action_X`` read as X's
    postcondition). Ψ's top-level ∧ and ∨ become a product (state: a tuple); every other
    part is the minimised explicit DFA of the monitor (:func:`explicit_dfa`, the same
    progression and verdicts as the δMonitor), or, when that is too big, the monitor's own
    progression (then every atom is read at every step)."""

    def __init__(self, m: Mission, tree: BehaviorTree) -> None:
        self.derived = {a.name: a.post_formula for a in tree.actions if a.post_formula is not None}
        self.pocs = {a.name: a.poc for a in tree.actions}
        self.kinds: list[str] = []
        self.parts: list[tuple[Any, Any]] = []
        """(operand formula, its MonitorDfa) per explicit DFA (what bt_engine.prove_mona cross-checks)."""
        self.shape = self._build(m.formula)
        self.start = self._start(self.shape)
        n = len(self.kinds)
        dfas = [k for k in self.kinds if k.startswith("dfa")]
        sizes = "×".join(k.split(":")[1] for k in dfas)
        self.kind = (f"explicit DFA of Ψ ({sizes} states, minimised)" if n == 1 and dfas else
                     f"product of {n} automata of Ψ's ∧/∨ operands (DFA states {sizes or '-'}"
                     f"{', ' + str(n - len(dfas)) + ' by progression' if n > len(dfas) else ''})")

    def _build(self, f: Any) -> tuple:
        from .formula import And, Or
        from .monitor import _automaton, explicit_dfa

        if isinstance(f, (And, Or)):
            return ("and" if isinstance(f, And) else "or", self._build(f.left), self._build(f.right))
        try:
            d = explicit_dfa(f, {k: v for k, v in self.derived.items()}, max_states=4096, max_inputs=14,
                             max_explored=8192, max_transitions=60_000)
            self.kinds.append(f"dfa:{d.states}")
            self.parts.append((f, d))
            return ("dfa", d)
        except ValueError as exc:
            self.kinds.append(f"progression: {exc}")
            return ("prog", _automaton(f))

    def _start(self, sh: tuple) -> Any:
        if sh[0] == "dfa":
            return 0
        if sh[0] == "prog":
            return sh[1].start
        return (self._start(sh[1]), self._start(sh[2]))

    def step(self, q: Any, s: Mapping[str, bool], sh: tuple | None = None) -> Any:
        sh = sh or self.shape
        tag = sh[0]
        if tag == "dfa":
            node = sh[1].step[q]
            while not isinstance(node, int):
                name, hi, lo = node  # type: ignore[misc]
                node = hi if s.get(name, False) else lo
            return node
        if tag == "prog":
            auto = sh[1]
            bits = 0
            for i, a in enumerate(auto.atoms):
                fn = self.pocs.get(a)
                if (fn(s) if fn is not None else s.get(a, False)):
                    bits |= 1 << i
            return auto.advance(q, bits)
        return (self.step(q[0], s, sh[1]), self.step(q[1], s, sh[2]))

    def accepting(self, q: Any, sh: tuple | None = None) -> bool:
        sh = sh or self.shape
        tag = sh[0]
        if tag == "dfa":
            return q >= sh[1].satisfied_from
        if tag == "prog":
            return sh[1].at_end(q)
        a, b = self.accepting(q[0], sh[1]), self.accepting(q[1], sh[2])
        return a and b if tag == "and" else a or b

    def _final(self, q: Any, value: bool, sh: tuple) -> bool:
        """True when ``q``'s verdict is final and equals ``value`` (sound: may say False)."""
        tag = sh[0]
        if tag == "dfa":
            return q == (sh[1].true_state if value else sh[1].false_state)
        if tag == "prog":
            return (len(q) == 1 and not next(iter(q))) if value else not q
        a, b = self._final(q[0], value, sh[1]), self._final(q[1], value, sh[2])
        return a and b if (tag == "and") == value else a or b

    def true_forever(self, q: Any) -> bool:
        return self._final(q, True, self.shape)

    def false_forever(self, q: Any) -> bool:
        return self._final(q, False, self.shape)

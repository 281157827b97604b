"""BehaviorTree.CPP v4 XML that *is* ltlfbt's tree: stock BT.CPP (4.7 and later, and the
4.8.2 inside the PyPI package ``behaviortreepy``) loads it and, ticked on the same
propositions, returns the root status ltlfbt's tree returns, tick for tick.

Only the mission's actions are custom nodes; everything else is BT.CPP's built-in nodes
and its scripting language. ltlfbt's nodes keep memory across ticks (a δF's resets, a
precondition's latch, an action's start tick, a task's witness, sticky failures) and an
ltlfbt Parallel ticks every child every tick — BT.CPP's nodes forget their state when a
parent halts them and its ``Parallel`` does not re-tick a child that has succeeded. So
the export keeps every ltlfbt node's status and memory in blackboard variables and
re-computes the whole tick each tick with nodes that complete within the tick:

* ``_t`` is the tick number; ``_s<id>`` the ltlfbt status of node ``<id>`` (0 IDLE,
  1 RUNNING, 2 SUCCESS, 3 FAILURE; ``<id>`` is the ltlfbt node id with ``_`` for ``.``),
  ``_t<id>`` a start tick, ``_w<id>`` a task's witness, ``_l<id>`` a precondition's latch,
  ``_d<id>``/``_r<id>`` a δF's success memory and reset count; for ``recover``,
  ``_f<id>``/``_u<id>`` a task's first failure and last success (tick + 1) and
  ``_q<D>__<T>`` "δF D waits for re-opened T"; ``_m<id>`` a δMonitor's automaton state
  (all numbers, 0/1 for flags).
* recover's re-opening (RecoverFinally._recovered) is one script on the δF's child's
  ``_onFailure`` (:meth:`_Emitter.reopen`); the δMonitor's progression monitor is an
  explicit, minimised automaton (bt_engine.monitor.explicit_dfa) stepped by a script
  after its child, as ltlfbt steps it — refused beyond a stated size.
* The element of node ``n`` returns SUCCESS exactly when ``n`` returns SUCCESS, FAILURE
  otherwise (RUNNING included), and leaves ``n``'s status in ``_s<id>``; the parent's
  bookkeeping rides on the child's ``_onSuccess``/``_onFailure`` scripts.
* The mission's action nodes hang in a ``Parallel`` after the tree: each is ticked while
  its α is RUNNING and halted when α stops, so ``onStart``/``onHalted`` fall exactly
  where ltlfbt starts and cancels the action's planner. Their own return status is not
  read: α succeeds when its postcondition holds and fails at T_TaskMax, as in ltlfbt.

Docs: docs/btcpp.md (the node-by-node mapping, a C++ ``main``, Groot2).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Iterator
from collections.abc import Mapping as _AbcMapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import CompileError
from ..formula import And, Atom, Const, Formula, Not, Or, atoms
from ..guard import MonitorDecorator
from ..kinds import KindTable
from ..monitor import MonitorDfa, explicit_dfa
from ..nodes import (
    Action,
    Condition,
    FinallyDecorator,
    LateGuard,
    MissionDecorator,
    Node,
    Parallel,
    PreconditionMemory,
    Selector,
    Sequence,
    SoundFinally,
    SoundTask,
    StickyParallel,
    StickySelector,
    StickySequence,
    TaskDecorator,
)
from ..printer import to_infix
from ..recover import RecoverFinally, RecoverTask, conjuncts
from ..tree import BehaviorTree
from ._labels import label

__all__ = ["BASE_STATE", "MAPPINGS", "BtcppExport", "ExportError", "NodeMapping", "STATUS_CODES", "TICK", "status_var",
           "to_btcpp"]

TICK = "_t"
"""The blackboard entry that counts ticks (0 on the first)."""

STATUS_CODES = {"IDLE": 0, "RUNNING": 1, "SUCCESS": 2, "FAILURE": 3}
"""ltlfbt status → the number kept in ``_s<id>`` (BT.CPP's own NodeStatus numbering)."""

MONITOR_MAX_STATES = 64
"""The largest δMonitor automaton (after minimisation) the export writes; a larger one is refused."""
MONITOR_MAX_INPUTS = 12
"""The most propositions one monitor state's transition may read (its script is a decision
tree over them, up to 2^n leaves)."""
MONITOR_MAX_EXPLORED = 1024
"""The most progression states the export enumerates before minimising."""
MONITOR_MAX_TRANSITIONS = 20_000
"""The most progression steps (state × valuation of the propositions it reads) the
enumeration may take: each costs up to a millisecond, and the export should stay quick."""


def _slots(cls: type) -> frozenset[str]:
    return frozenset(s for k in cls.__mro__ for s in getattr(k, "__slots__", ()))

# Node IDs of BT.CPP 4.8's built-in nodes: an action may not take one of these names.
_BUILTIN_IDS = frozenset(
    "AlwaysFailure AlwaysSuccess Script ScriptCondition SetBlackboard Sleep UnsetBlackboard "
    "WasEntryUpdated SkipUnlessUpdated WaitValueUpdate Fallback AsyncFallback Sequence AsyncSequence "
    "SequenceWithMemory Parallel ParallelAll ReactiveSequence ReactiveFallback IfThenElse WhileDoElse "
    "Inverter RetryUntilSuccessful KeepRunningUntilFailure Repeat Timeout Delay ForceSuccess ForceFailure "
    "SubTree Precondition Switch2 Switch3 Switch4 Switch5 Switch6 LoopInt LoopBool LoopDouble LoopString "
    "RunOnce TryCatch EntryUpdated".split())


_UNMAPPED_WHY: dict[str, str] = {}
"""Why a node kind has no mapping, where there is more to say than that it has none."""

_OWN = re.compile(r"_[a-z][0-9_]*")
"""The form of the export's own blackboard variables (``_t``, ``_s0_1``, ``_q0__0_1``, …)."""


class ExportError(CompileError):
    """The tree holds something BT.CPP's built-in nodes cannot express exactly."""


@dataclass(slots=True)
class BtcppExport:
    """The XML and what a runtime or monitor needs beside it."""

    xml: str
    tree_id: str
    actions: list[str]
    """The custom action IDs to register (sorted, each once)."""
    propositions: list[str]
    """The bool blackboard entries to write before every tick (sorted)."""
    uids: dict[str, int]
    """ltlfbt node id → the BT.CPP UID of the element that stands for it."""
    drive_uids: dict[str, int] = field(default_factory=dict)
    """ltlfbt action-node id → the UID of its custom action node (in the actions Parallel)."""
    root_uid: int = 1
    """The UID of the top element, whose status is the tree's."""
    elements: int = 0
    """How many nodes BT.CPP builds from the file."""
    wrappers: dict[int, tuple[str, ...]] = field(default_factory=dict)
    """UID of a bookkeeping element on the way to ltlfbt nodes' elements → the ltlfbt node id
    whose status a monitor shows on it (``""``: the tree's), or ``α<id>`` action ids."""
    status_vars: dict[str, str] = field(default_factory=dict)
    """ltlfbt node id → the blackboard entry holding its status (:data:`STATUS_CODES`), for
    the nodes that keep one (not the conditions, which are never RUNNING and read by nobody)."""


def status_var(node: Node) -> str:
    """The blackboard entry holding ``node``'s status (when the export keeps it)."""
    return _var("_s", node)


def _var(prefix: str, node: Node) -> str:
    """The export's blackboard entry ``prefix`` of ``node``: ``_s0_1_0`` for status of ``0.1.0``."""
    return prefix + node.id.replace(".", "_")


def _pair(prefix: str, node: Node, other: Node | str) -> str:
    """A variable of ``node`` about ``other`` (a node, or a number): ``_q0_1__0_0``."""
    tail = other if isinstance(other, str) else other.id.replace(".", "_")
    return f"{_var(prefix, node)}__{tail}"


def _any(parts: Iterable[str]) -> str:
    ps = list(parts)
    return "(" + " || ".join(ps) + ")" if ps else "false"


def _all(parts: Iterable[str]) -> str:
    ps = list(parts)
    return "(" + " && ".join(ps) + ")" if ps else "true"


def _join(*parts: str) -> str:
    return "; ".join(p for p in parts if p)


def _expr(f: Formula) -> str:
    """``f`` in BT.CPP's script language, fully parenthesised (its ``&&`` and ``||`` share a
    precedence level and associate left)."""
    if isinstance(f, Atom):
        return f.name
    if isinstance(f, Const):
        return "true" if f.value else "false"
    if isinstance(f, Not):
        return f"!{_expr(f.arg)}" if isinstance(f.arg, (Atom, Const)) else f"!({_expr(f.arg)})"
    if isinstance(f, And):
        return f"({_expr(f.left)} && {_expr(f.right)})"
    if isinstance(f, Or):
        return f"({_expr(f.left)} || {_expr(f.right)})"
    raise ExportError(f"not a propositional condition: {to_infix(f)}; BT.CPP scripts check one state")


def _bare(code: str) -> str:
    """An expression without its outermost parentheses (readability only)."""
    if code.startswith("(") and code.endswith(")"):
        depth = 0
        for i, ch in enumerate(code):
            depth += ch == "("
            depth -= ch == ")"
            if depth == 0 and i < len(code) - 1:
                return code
        return code[1:-1]
    return code


def _identifier(name: str) -> str:
    """A tree ID BT.CPP accepts: letters, digits, ``_`` and ``-``, never ``root``."""
    tid = re.sub(r"[^A-Za-z0-9_-]", "_", name) or "Mission"
    return f"{tid}_mission" if tid.lower() == "root" else tid


@dataclass(slots=True)
class _Pair:
    """One way to meet a needed conjunct: re-open δF ``fins[index]`` above ``provider``."""

    provider: RecoverTask
    index: int
    fins: tuple[RecoverFinally, ...]
    """The provider's δF, innermost first, up to (not including) the branch point with D."""


class _Recovery:
    """What a recover δF ``D`` reads to decide a re-opening (RecoverFinally._recovered and
    _target), worked out once: the conjuncts its tasks may lack, for each the (provider,
    target) pairs in the order _target tries them, and every δF that may be a target."""

    def __init__(self, d: RecoverFinally) -> None:
        mine = d.id + "."
        self.d = d
        self.needs: dict[Formula, list[_Pair]] = {}
        for task in d.subtasks:
            for c in conjuncts(task.task.precondition) + conjuncts(task.task.task_constraint):
                if c in self.needs:
                    continue
                pairs: list[_Pair] = []
                for p in d.index.get(c, ()):
                    if p.id.startswith(mine):
                        continue
                    fins = p.fins
                    top = next((i for i, f in enumerate(fins) if d.id.startswith(f.id + ".")), len(fins))
                    pairs += [_Pair(p, i, fins[:top]) for i in range(top)]
                self.needs[c] = pairs
        self.chains: dict[int, tuple[RecoverFinally, ...]] = {}
        """id(target) → the δF from it out to (not including) the branch point with D: if
        one of them fails for good, the provider will not be redone (the same for every
        pair with that target)."""
        self.targets: list[RecoverFinally] = []
        for ps in self.needs.values():
            for q in ps:
                t = q.fins[q.index]
                if id(t) not in self.chains:
                    self.chains[id(t)] = q.fins[q.index:]
                    self.targets.append(t)


class _Emitter:
    """One export: walks the tree once, writes elements, collects variables."""

    def __init__(self, tree: BehaviorTree) -> None:
        self.tree = tree
        self.init: list[str] = []  # the variables set to 0 before the first tick
        self.props: set[str] = set()
        self.rep: dict[int, ET.Element] = {}  # id(node) → its element
        self.late_tasks: set[int] = set()  # tasks whose start tick a LateGuard reads
        self.nonfloating: set[int] = set()  # nodes whose IDLE-ness a selector reads
        self.recovery: dict[int, _Recovery] = {}  # id(RecoverFinally) → what its re-opening reads
        self.dfas: dict[int, MonitorDfa] = {}  # id(MonitorDecorator) → its automaton
        self._pure: dict[int, bool] = {}
        self._check()

    # ------------------------------------------------------------ what can be expressed

    def _check(self) -> None:
        for cls, known in _KNOWN.items():
            if _slots(cls) != known:
                raise ExportError(
                    f"{cls.__name__} has changed since its BehaviorTree.CPP mapping was written (state now "
                    f"{sorted(_slots(cls) ^ known)} differs): refusing to write a tree that may tick differently")
        for n in self.tree.nodes:
            if type(n) not in _KNOWN:
                raise ExportError(
                    f"node {n.id} ({n.kind!r}, {type(n).__name__}) has no BehaviorTree.CPP mapping yet: the "
                    "exporter writes only nodes whose every tick it can express exactly with BT.CPP's built-in "
                    "nodes and scripts; known kinds: " + ", ".join(sorted({k.kind for k in _KNOWN}))
                    + _UNMAPPED_WHY.get(n.kind, ""))
            MAPPINGS[type(n)].check(self, n)
        for p in sorted(self.props):
            # BT.CPP's script lexer reads a leading `true`/`false` as the literal (4.8: `false_alarm`
            # is `false` then an error), and `_`-names could meet the export's own variables.
            if re.match(r"(true|false)", p):
                raise ExportError(f"proposition {p!r} begins with {re.match(r'(true|false)', p).group(1)!r}: "
                                  "BehaviorTree.CPP's script parser reads that as the literal and rejects the name; "
                                  "rename the proposition")
            if _OWN.fullmatch(p):
                raise ExportError(f"proposition {p!r} has the form of one of the export's own blackboard "
                                  "variables (_t, _s<id>, …: `_`, a lowercase letter, digits and `_`); rename it")

    def monitor_dfa(self, n: MonitorDecorator) -> MonitorDfa:
        """The δMonitor's progression monitor as an explicit automaton, or the refusal."""
        acts = [a for a in n.walk() if isinstance(a, Action)]
        derived = {a.name: a.post_formula for a in acts}
        fns = n._step.acts
        if set(fns) != set(derived) or any(not any(fns[k] is a.poc for a in acts if a.name == k) for k in fns):
            raise ExportError(f"δMonitor {n.id} reads actions other than its subtree's postconditions")
        try:
            dfa = explicit_dfa(n.formula, derived, MONITOR_MAX_STATES, MONITOR_MAX_INPUTS, MONITOR_MAX_EXPLORED,
                               MONITOR_MAX_TRANSITIONS)
        except ValueError as exc:
            raise ExportError(
                f"δMonitor {n.id}: its LTLf monitor is too large to write as a BehaviorTree.CPP script ({exc}; the "
                f"export writes automata of up to {MONITOR_MAX_STATES} states, found within {MONITOR_MAX_EXPLORED} "
                f"progression states and {MONITOR_MAX_TRANSITIONS} progression steps, whose steps each read at most "
                f"{MONITOR_MAX_INPUTS} propositions): export a tree without it (--monitor never, or write U … F (…) "
                "where a bare task is right of U)") from None
        self.props |= set(dfa.propositions)
        return dfa

    def obligations(self, task: TaskDecorator) -> list[Formula]:
        """The G constraints a finished task guards, as formulas (the compiler keeps closures)."""
        t = task.task
        parts = ([t.global_post, t.global_action] if t is not None and t.g_global else []) + (
            [t.holding] if t is not None and t.g_holding else [])
        if t is None or len(parts) != len(task.obligations):
            raise ExportError(f"task {task.id} ({task.name}) guards obligations whose formulas are unknown")
        return parts

    def pure(self, n: Node) -> bool:
        """No memory in the subtree: ticking it has no effect but its status (conditions, and
        non-sticky σ/π over them)."""
        k = id(n)
        if k not in self._pure:
            if type(n) is Condition:
                v = True
            elif type(n) is Sequence or type(n) is Parallel:  # not the sticky kinds: they keep a failure
                v = all(self.pure(c) for c in n.children)
            else:
                v = False
            self._pure[k] = v
        return self._pure[k]

    def two_valued(self, n: Node) -> bool:
        """Never RUNNING, and its status is read by nobody: it needs no ``_s`` variable."""
        if id(n) in self.nonfloating:
            return False
        if self.pure(n):
            return True
        if type(n) in (PreconditionMemory, LateGuard):
            return self.two_valued(n.children[0])
        return False

    def st(self, n: Node) -> str:
        """``n``'s status as a script expression, read after its element returned FAILURE."""
        return "3" if self.two_valued(n) else status_var(n)

    # ------------------------------------------------------------ resets

    def reset(self, nodes: Iterable[Node]) -> str:
        """Script that forgets everything in the subtrees of ``nodes`` (ltlfbt's reset())."""
        return "; ".join(f"{v} := 0" for v in self.variables(nodes))

    def memory(self, n: Node) -> list[str]:
        """The variables of ``n`` that a reset sets back to 0."""
        out = [] if self.two_valued(n) else [status_var(n)]
        return out + MAPPINGS[type(n)].memory(self, n)

    # ------------------------------------------------------------ recover: re-opening

    def waiting(self, n: RecoverFinally, rec: _Recovery, parent: ET.Element, on_s: str, on_f: str) -> ET.Element:
        """The part of a recover δF's tick before the sound δF's (RecoverFinally.tick): while
        it waits for re-opened δF it returns RUNNING; it stops waiting when they have all
        succeeded again, or when one of them (or a δF out to the branch point) failed for
        good. ``_q<D>__<T>``: D waits for T. Returns the element the δF's own goes in."""
        K = _var("_k", n)
        qs = [(t, _pair("_q", n, t)) for t in rec.targets]
        failed = _any(f"({q} == 1 && {_any(f'{status_var(f)} == 3' for f in rec.chains[id(t)])})" for t, q in qs)
        redone = _all(f"({q} == 0 || {_var('_d', t)} == 1)" for t, q in qs)
        w = self.el(parent, "Sequence", "↺ not waiting for re-opened δF", on_s, on_f)
        self.el(w, "Script", "stop waiting: redone, or failed for good",
                code=_join(f"{K} := ({failed} || {redone}) ? 1 : 0", *(f"{q} := ({K} == 1) ? 0 : {q}" for _, q in qs)))
        self.el(w, "ScriptCondition", "not waiting", code=_all(f"{q} == 0" for _, q in qs))
        return w

    def reopen(self, n: RecoverFinally, rec: _Recovery) -> str:
        """Script run after the child of recover δF ``n`` returned: on FAILURE, what
        RecoverFinally._recovered decides — ``_k<D>`` = 1 when it re-opens, ``_q<D>__<T>`` = 1
        for each target T (what it then does: :meth:`reopened`). Temporaries: ``_n<D>__i`` conjunct i is needed,
        ``_b<D>__i`` the pair chosen for it (0: none), ``_v<D>`` that pair's success tick,
        ``_o<D>__<T>`` T chosen."""
        V, K, U = status_var(n), _var("_k", n), _var("_v", n)
        t1 = f"{TICK} + 1"
        failed, ok, need = [], [], {c: [] for c in rec.needs}  # type: ignore[var-annotated]
        for k in n.subtasks:
            p = k.ppa
            fk = f"({_var('_f', k)} == {t1})"  # parenthesised: BT.CPP refuses math and ! side by side
            L, tc = _var("_l", p.memory), _expr(p.constraint.formula)
            missing = ([(c, f"{L} == 0") for c in conjuncts(p.precondition.formula)]
                       + [(c, _neg(tc)) for c in conjuncts(p.constraint.formula)])
            for c, why in missing:
                need[c].append(f"({fk} && {why} && {_neg(_expr(c))})")
            failed.append(fk)
            ok.append(f"(({_var('_f', k)} != {t1}) || ({status_var(k.children[0])} == 3 && {_expr(p.global_constraint.formula)} && "
                      f"!({tc} && ({status_var(p.action)} == 3 || {_neg(_expr(p.holding.formula))})) && "
                      f"{_any(f'({why} && {_neg(_expr(c))})' for c, why in missing)}))")
        out = [f"{K} := ({V} == 3 && {_any(failed)} && {_all(ok)}) ? 1 : 0"]
        names = {c: _pair("_n", n, str(i)) for i, c in enumerate(rec.needs)}
        best = {c: _pair("_b", n, str(i)) for i, c in enumerate(rec.needs)}
        out += [f"{names[c]} := ({K} == 1 && {_any(need[c])}) ? 1 : 0" for c in rec.needs]
        chosen: dict[int, list[str]] = {id(t): [] for t in rec.targets}
        for c, pairs in rec.needs.items():
            if not pairs:
                continue
            B = best[c]
            out += [f"{B} := 0", f"{U} := 0"]
            for j, q in enumerate(pairs, 1):
                pt = q.provider.ppa
                rem = [f"({_var('_d', f)} == 1 && {status_var(f)} != 3)" for f in q.fins]
                target = q.fins[q.index]
                elig = _all([f"{_var('_w', q.provider)} == 1", _expr(pt.global_constraint.formula), _expr(pt.precondition.formula),
                             rem[q.index],
                             *(f"!{r}" for r in rem[q.index + 1:]), f"{_var('_r', target)} < {target.theta}"])
                u = _var("_u", q.provider)
                out += [f"{B} := ({elig} && {u} > {U}) ? {j} : {B}", f"{U} := ({B} == {j}) ? {u} : {U}"]
                chosen[id(target)].append(f"({names[c]} == 1 && {B} == {j})")
        out.append(f"{K} := ({K} == 1 && "
                   + _all(f"({names[c]} == 0 || {best[c]} != 0)" if pairs else f"{names[c]} == 0"
                          for c, pairs in rec.needs.items()) + ") ? 1 : 0")
        picked = {id(t): _pair("_o", n, t) for t in rec.targets}
        out += [f"{picked[id(t)]} := ({K} == 1 && {_any(chosen[id(t)])}) ? 1 : 0" for t in rec.targets]
        for t in rec.targets:  # a target inside another chosen target is reset with it
            outer = [picked[id(o)] for o in rec.targets if t.id.startswith(o.id + ".")]
            out.append(f"{_pair('_q', n, t)} := ({_all([f'{picked[id(t)]} == 1', *(f'{o} == 0' for o in outer)])}) ? 1 : 0")
        return "; ".join(out)

    def reopened(self, n: RecoverFinally, rec: _Recovery, parent: ET.Element) -> None:
        """What the decision of :meth:`reopen` does, as Scripts skipped unless it was taken:
        each chosen target re-opened (RecoverFinally.reopen: a reset spent, memory and child
        cleared, RUNNING), then D's child reset and D RUNNING, waiting."""
        for t in rec.targets:
            R = _var("_r", t)
            self.el(parent, "Script", f"↺ re-open {t.id}", _skipIf=f"{_pair('_q', n, t)} == 0",
                    code=_join(f"{R} := {R} + 1", f"{_var('_d', t)} := 0", self.reset(t.children), f"{status_var(t)} := 1"))
        self.el(parent, "Script", "↺ reset the child, wait", _skipIf=f"{_var('_k', n)} == 0",
                code=_join(self.reset(n.children), f"{status_var(n)} := 1"))

    def variables(self, nodes: Iterable[Node]) -> list[str]:
        """Every variable of the subtrees of ``nodes`` (what a reset sets to 0)."""
        return [v for top in nodes for n in top.walk() for v in self.memory(n)]

    # ------------------------------------------------------------ elements

    def el(self, parent: ET.Element, tag: str, name: str = "", on_s: str = "", on_f: str = "", **attrs: str) -> ET.Element:
        a = {"name": name or tag}
        a |= {k: v for k, v in attrs.items() if v}
        if on_s:
            a["_onSuccess"] = on_s
        if on_f:
            a["_onFailure"] = on_f
        return ET.SubElement(parent, tag, a)

    def emit(self, n: Node, parent: ET.Element, on_s: str = "", on_f: str = "") -> None:
        """Append the element of ``n``: SUCCESS iff ``n`` succeeds; runs ``on_s``/``on_f`` after."""
        lab = label(n).text
        if self.pure(n) and type(n) is not Condition:  # σ/π over conditions only: their conjunction
            e = self.el(parent, "ReactiveSequence", lab, on_s, on_f)
            for c in n.children:
                self.emit(c, e)
        else:
            e = MAPPINGS.of(n).emit(self, n, parent, lab, status_var(n), on_s, on_f)
        self.rep[id(n)] = e


# ---------------------------------------------------------------- the mapping of each node class
#
# Each function writes the element of one ltlfbt node kind: (emitter, node, parent element,
# its label, its status variable, the parent's bookkeeping on SUCCESS and on FAILURE) →
# the element that stands for the node. MAPPINGS below pairs each node class with its
# function, the state it had when the function was written, its memory and its checks.

Emit = Callable[["_Emitter", Any, ET.Element, str, str, str, str], ET.Element]


def _emit_action(em: _Emitter, n: Action, parent: ET.Element, lab: str, V: str, on_s: str, on_f: str) -> ET.Element:
    T, tmax, poc = _var("_t", n), n.t_max, _bare(_expr(n.post_formula))
    code = (f"{T} := ({V} == 0 || {V} == 2) ? {TICK} : {T}; "
            f"{V} := ({poc}) ? (({TICK} - {T} <= {tmax}) ? 2 : 3) : (({TICK} - {T} < {tmax}) ? 1 : 3); "
            f"{V} == 2")
    return em.el(parent, "ScriptCondition", lab, on_s, on_f, code=code)


def _emit_condition(em: _Emitter, n: Condition, parent: ET.Element, lab: str, V: str, on_s: str,
                    on_f: str) -> ET.Element:
    return em.el(parent, "ScriptCondition", lab, on_s, on_f, code=_bare(_expr(n.formula)))


def _sequence(sticky: bool) -> Emit:
    def emit(em: _Emitter, n: Sequence, parent: ET.Element, lab: str, V: str, on_s: str, on_f: str) -> ET.Element:
        e = em.el(parent, "ReactiveSequence", lab, _join(f"{V} := 2", on_s), on_f, _failureIf=f"{V} == 3" if sticky else "")
        kids = n.children
        for i, c in enumerate(kids):
            em.emit(c, e, "", _join(f"{V} := {em.st(c)}", em.reset(kids[i + 1:])))
        return e
    return emit


def _parallel(sticky: bool) -> Emit:
    def emit(em: _Emitter, n: Parallel, parent: ET.Element, lab: str, V: str, on_s: str, on_f: str) -> ET.Element:
        e = em.el(parent, "Sequence", lab, on_s, on_f, _failureIf=f"{V} == 3" if sticky else "")
        em.el(e, "Script", "π: all succeeded so far", code=f"{V} := 2")
        for c in n.children:
            fs = em.el(e, "ForceSuccess", "tick every child")
            s = em.st(c)
            em.emit(c, fs, "", f"{V} := 3" if s == "3" else f"{V} := ({V} == 3 || {s} == 3) ? 3 : 1")
        em.el(e, "ScriptCondition", "π succeeded", code=f"{V} == 2")
        return e
    return emit


def _selector(sticky: bool) -> Emit:
    def emit(em: _Emitter, n: Selector, parent: ET.Element, lab: str, V: str, on_s: str, on_f: str) -> ET.Element:
        T = _var("_t", n)
        e = em.el(parent, "Sequence", lab, on_s, on_f, _failureIf=f"{V} == 3" if sticky else "")
        em.el(e, "Script", "λ: start tick", code=f"{T} := ({V} == 0) ? {TICK} : {T}")
        cur = em.el(e, "ReactiveFallback", "first child that does not fail", on_f=f"{V} := 3")
        kids = n.children
        for i, c in enumerate(kids):
            later = em.reset(kids[i + 1:])
            if not n.floating[i]:
                cur = em.el(cur, "ReactiveFallback", "no late start", _failureIf=f"{status_var(c)} == 0 && {TICK} != {T}")
            if em.two_valued(c):
                em.emit(c, cur, _join(f"{V} := 2", later))
            else:
                w = em.el(cur, "Sequence", f"child {i}")
                em.emit(c, em.el(w, "ForceSuccess", "tick"))
                Vc = status_var(c)
                em.el(w, "ScriptCondition", "did not fail", code=f"{Vc} != 3", on_s=_join(f"{V} := {Vc}", later))
        em.el(e, "ScriptCondition", "λ succeeded", code=f"{V} == 2")
        return e
    return emit


def _emit_mission(em: _Emitter, n: MissionDecorator, parent: ET.Element, lab: str, V: str, on_s: str,
                  on_f: str) -> ET.Element:
    c = n.children[0]
    e = em.el(parent, "Sequence", lab, _join(f"{V} := 2", on_s), on_f)
    fb = em.el(e, "Fallback", "time left")
    em.el(fb, "ScriptCondition", "before the time limit", code=f"{TICK} < {n.time_limit}")
    em.el(em.el(fb, "ForceFailure", "time is up"), "Script", "reset, FAILURE", code=_join(em.reset([c]), f"{V} := 3"))
    em.emit(c, e, "", f"{V} := {em.st(c)}")
    return e


def _task(sound: bool, rec: bool) -> Emit:
    """δPPATask: the paper's (neither), the sound one (sticky, G constraints kept), recover's
    (sound, and the ticks of its last success ``_u`` and first failure ``_f``, as t + 1; 0: none)."""
    def emit(em: _Emitter, n: TaskDecorator, parent: ET.Element, lab: str, V: str, on_s: str, on_f: str) -> ET.Element:
        c, W, F = n.children[0], _var("_w", n), _var("_f", n)
        e = em.el(parent, "Sequence", lab, _join(f"{V} := 2", f"{W} := 1", f"{_var('_u', n)} := {TICK} + 1" if rec else "",
                                                 on_s), on_f,
                  _failureIf=f"{V} == 3" if sound else "")
        if id(n) in em.late_tasks:
            T = _var("_t", n)
            em.el(e, "Script", "task start tick", code=f"{T} := ({V} == 0) ? {TICK} : {T}")
        if sound and n.obligations:
            obs = " && ".join(_expr(f) for f in em.obligations(n))
            fb = em.el(e, "Fallback", "G constraints kept")
            em.el(fb, "ScriptCondition", "not done, or they hold", code=f"{W} == 0 || ({obs})")
            em.el(em.el(fb, "ForceFailure", "broken"), "Script", "reset, FAILURE",
                  code=_join(em.reset([c]), f"{F} := {TICK} + 1" if rec else "", f"{V} := 3"))
        sc = em.st(c)
        em.emit(c, e, "", _join(f"{F} := ({sc} == 3) ? {TICK} + 1 : {F}" if rec else "", f"{V} := {sc}"))
        return e
    return emit


def _emit_monitor(em: _Emitter, n: MonitorDecorator, parent: ET.Element, lab: str, V: str, on_s: str,
                  on_f: str) -> ET.Element:
    c, M, X = n.children[0], _var("_m", n), _var("_x", n)
    dfa = em.dfas[id(n)]
    e = em.el(parent, "Sequence", lab, on_s, on_f)
    em.emit(c, em.el(e, "ForceSuccess", "tick"), f"{V} := 2", f"{V} := {em.st(c)}")
    steps = [f"{X} := {M}"] + [f"{M} := ({X} == {q}) ? {_decision(tree)} : {M}"
                               for q, tree in enumerate(dfa.step) if tree != q]
    lost = "false" if dfa.false_state is None else f"{M} == {dfa.false_state}"
    verdict = (f"{V} := ({V} == 2) ? (({M} >= {dfa.satisfied_from}) ? 2 : (({lost}) ? 3 : 1)) : "
               f"(({V} == 1 && {lost}) ? 3 : {V})")
    em.el(e, "Script", f"Ψ's monitor: one step ({dfa.states} states)", code=_join(*steps, verdict))
    em.el(e, "ScriptCondition", "δMonitor succeeded", code=f"{V} == 2")
    return e


def _finally(sound: bool) -> Emit:
    """δF: the paper's, or (``sound``) one that also fails a remembered success whose G
    constraints broke; recover's δF adds the re-opening around and inside it."""
    def emit(em: _Emitter, n: FinallyDecorator, parent: ET.Element, lab: str, V: str, on_s: str,
             on_f: str) -> ET.Element:
        c, D, R = n.children[0], _var("_d", n), _var("_r", n)
        broken = " || ".join(f"({_var('_w', t)} == 1 && !({' && '.join(_expr(f) for f in em.obligations(t))}))"
                             for t in n.tasks) if sound else ""  # type: ignore[attr-defined]
        rec = em.recovery.get(id(n))
        if rec is not None and rec.targets:
            parent = em.waiting(n, rec, parent, on_s, on_f)  # type: ignore[arg-type]
            on_s = on_f = ""
        e = em.el(parent, "Fallback", lab, on_s, on_f, _failureIf=f"{V} == 3")
        em.el(e, "ScriptCondition", "succeeded before", code=f"{D} == 1" + (f" && !({broken})" if broken else ""),
              on_s=f"{V} := 2")
        seq = em.el(e, "Sequence", "tick the child")
        fb1 = em.el(seq, "Fallback", "child status")
        if broken:
            em.el(fb1, "ScriptCondition", "a G constraint broke", code=f"{D} == 1", on_s=f"{D} := 0; {V} := 3")
        reopen = ""
        if rec is not None and rec.targets:  # the decision rides on the child's FAILURE; none taken yet
            seq.insert(0, ET.Element("Script", {"name": "↺ no re-opening yet", "code": f"{_var('_k', n)} := 0"}))
            reopen = em.reopen(n, rec)  # type: ignore[arg-type]
        em.emit(c, em.el(fb1, "ForceSuccess", "tick"), f"{V} := 2", _join(f"{V} := {em.st(c)}", reopen))
        if reopen:
            em.reopened(n, rec, seq)  # type: ignore[arg-type]
        fb2 = em.el(seq, "Fallback", "on FAILURE")
        em.el(fb2, "ScriptCondition", "did not fail", code=f"{V} != 3", on_s=f"{D} := ({V} == 2) ? 1 : 0")
        em.el(fb2, "Script", "reset the child; retry or FAILURE", code=_join(em.reset([c]), f"{V} := ({R} < {n.theta}) ? 1 : 3",
                                                                           f"{R} := ({V} == 1) ? {R} + 1 : {R}"))
        em.el(seq, "ScriptCondition", "δF succeeded", code=f"{V} == 2")
        return e
    return emit


def _emit_precondition(em: _Emitter, n: PreconditionMemory, parent: ET.Element, lab: str, V: str, on_s: str,
                       on_f: str) -> ET.Element:
    L = _var("_l", n)
    return _latch(em, n, parent, lab, V, on_s, on_f, f"{L} == 1", "held before", f"{L} := 1")


def _emit_late_guard(em: _Emitter, n: LateGuard, parent: ET.Element, lab: str, V: str, on_s: str,
                     on_f: str) -> ET.Element:
    task = n.task
    test = "true" if task is None else f"{_var('_w', task)} == 1 || {_var('_t', task)} == {TICK}"
    return _latch(em, n, parent, lab, V, on_s, on_f, test, "not late", "")


def _latch(em: _Emitter, n: Node, parent: ET.Element, lab: str, V: str, on_s: str, on_f: str, test: str, what: str,
           child_s: str) -> ET.Element:
    """A decorator that succeeds without its child when ``test`` holds, else passes the child's status."""
    c = n.children[0]
    mine = not em.two_valued(n)
    e = em.el(parent, "Fallback", lab, _join(f"{V} := 2" if mine else "", on_s), on_f)
    em.el(e, "ScriptCondition", what, code=test)
    em.emit(c, e, child_s, f"{V} := {em.st(c)}" if mine else "")
    return e


# ------------------------------------------------------------ what each kind keeps, and what it needs


def _no_memory(em: _Emitter, n: Node) -> list[str]:
    return []


def _task_memory(em: _Emitter, n: Node) -> list[str]:
    return [_var("_w", n)]


def _recover_task_memory(em: _Emitter, n: Node) -> list[str]:
    return [_var("_w", n), _var("_f", n), _var("_u", n)]


def _finally_memory(em: _Emitter, n: Node) -> list[str]:
    out = [_var("_d", n), _var("_r", n)]
    rec = em.recovery.get(id(n))
    if rec is not None:
        out += [_pair("_q", n, t) for t in rec.targets]
    return out


def _no_check(em: _Emitter, n: Node) -> None:
    pass


def _check_condition(em: _Emitter, n: Condition) -> None:
    if n.formula is None:
        raise ExportError(f"condition {n.id} ({n.name}) carries no formula to write as a script")
    em.props |= atoms(n.formula)


def _check_action(em: _Emitter, n: Action) -> None:
    if n.post_formula is None:
        raise ExportError(f"action {n.id} ({n.name}) carries no postcondition formula")
    em.props |= atoms(n.post_formula)
    if n.name in _BUILTIN_IDS or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", n.name):
        raise ExportError(f"action name {n.name!r} is not usable as a BT.CPP node ID (built-in or not an XML name)")


def _check_selector(em: _Emitter, n: Selector) -> None:
    for c, fl in zip(n.children, n.floating):
        if not fl:
            if em.pure(c) or em.two_valued(c):
                raise ExportError(f"selector {n.id}: non-floating child {c.id} keeps no status to test")
            em.nonfloating.add(id(c))


def _check_task(em: _Emitter, n: TaskDecorator) -> None:
    if n.obligations:
        em.obligations(n)  # refuses when they cannot be told from the task


def _check_late_guard(em: _Emitter, n: LateGuard) -> None:
    if n.task is not None:
        em.late_tasks.add(id(n.task))


def _check_finally(em: _Emitter, n: SoundFinally) -> None:
    inside = {id(m) for m in n.walk()}
    for t in n.tasks:
        if id(t) not in inside:
            raise ExportError(f"δF {n.id} guards a task outside its subtree")


def _check_recover_finally(em: _Emitter, n: RecoverFinally) -> None:
    _check_finally(em, n)
    em.recovery[id(n)] = _Recovery(n)


def _check_monitor(em: _Emitter, n: MonitorDecorator) -> None:
    em.dfas[id(n)] = em.monitor_dfa(n)


@dataclass(frozen=True, slots=True)
class NodeMapping:
    """How one node class is written: ``state``, the state (slots) the class had when the
    mapping was written — a class that grows new state (a new flag or memory) may tick
    differently, so it is refused until mapped; ``emit`` its element; ``memory`` the
    variables beyond its status that a reset sets to 0; ``check`` what it needs (run on
    every node before writing, in tree order)."""

    state: frozenset[str]
    emit: Emit
    memory: Callable[[_Emitter, Any], list[str]] = _no_memory
    check: Callable[[_Emitter, Any], None] = _no_check


BASE_STATE = frozenset({"children", "ctx", "id", "name", "status"})
"""The state (slots) of every node: :class:`bt_engine.nodes.Node`'s."""
_TASK = BASE_STATE | {"obligations", "start", "task", "witnessed", "ppa"}
_FINALLY = BASE_STATE | {"done", "resets", "theta"}

MAPPINGS: KindTable[NodeMapping] = KindTable("BehaviorTree.CPP mapping")
"""Node class → how it is written."""

MAPPINGS.add(NodeMapping(BASE_STATE | {"_text", "fn", "formula", "role"}, _emit_condition, check=_check_condition), Condition)
MAPPINGS.add(NodeMapping(BASE_STATE | {"_post_text", "active", "goal", "planner", "poc", "post_formula", "start", "t_max",
                              "task_name"}, _emit_action, check=_check_action), Action)
MAPPINGS.add(NodeMapping(BASE_STATE, _sequence(False)), Sequence)
MAPPINGS.add(NodeMapping(BASE_STATE, _sequence(True)), StickySequence)
MAPPINGS.add(NodeMapping(BASE_STATE | {"floating", "start"}, _selector(False), check=_check_selector), Selector)
MAPPINGS.add(NodeMapping(BASE_STATE | {"floating", "start"}, _selector(True), check=_check_selector), StickySelector)
MAPPINGS.add(NodeMapping(BASE_STATE, _parallel(False)), Parallel)
MAPPINGS.add(NodeMapping(BASE_STATE, _parallel(True)), StickyParallel)
MAPPINGS.add(NodeMapping(BASE_STATE | {"time_limit"}, _emit_mission), MissionDecorator)
MAPPINGS.add(NodeMapping(_TASK, _task(False, False), _task_memory, _check_task), TaskDecorator)
MAPPINGS.add(NodeMapping(_TASK, _task(True, False), _task_memory, _check_task), SoundTask)
MAPPINGS.add(NodeMapping(_TASK | {"failed_at", "succeeded_at", "cause", "fins", "links"}, _task(True, True),
                     _recover_task_memory, _check_task), RecoverTask)
MAPPINGS.add(NodeMapping(_FINALLY, _finally(False), _finally_memory), FinallyDecorator)
MAPPINGS.add(NodeMapping(_FINALLY | {"tasks"}, _finally(True), _finally_memory, _check_finally), SoundFinally)
MAPPINGS.add(NodeMapping(_FINALLY | {"tasks", "subtasks", "waiting", "chains", "reopens", "reopened_for", "index", "log"},
                     _finally(True), _finally_memory, _check_recover_finally), RecoverFinally)
MAPPINGS.add(NodeMapping(BASE_STATE | {"latched"}, _emit_precondition, lambda em, n: [_var("_l", n)]), PreconditionMemory)
MAPPINGS.add(NodeMapping(BASE_STATE | {"task"}, _emit_late_guard, check=_check_late_guard), LateGuard)
MAPPINGS.add(NodeMapping(BASE_STATE | {"formula", "unkept", "monitor", "verdict", "_step"}, _emit_monitor,
                     lambda em, n: [_var("_m", n)], _check_monitor), MonitorDecorator)



class _States(_AbcMapping):
    """Node class → the state its mapping was written for: a live view of :data:`MAPPINGS`
    (what :meth:`_Emitter._check` compares with each class's slots)."""

    def __getitem__(self, cls: type) -> frozenset[str]:
        return MAPPINGS.entries[cls].state

    def __iter__(self) -> Iterator[type]:
        return iter(MAPPINGS.entries)

    def __len__(self) -> int:
        return len(MAPPINGS.entries)


_KNOWN: _AbcMapping[type, frozenset[str]] = _States()


def _decision(tree: object) -> str:
    """A monitor state's successor (an int or ``(proposition, then, else)``) as a script expression."""
    if isinstance(tree, int):
        return str(tree)
    name, then, other = tree  # type: ignore[misc]
    return f"({name} ? {_decision(then)} : {_decision(other)})"


def _neg(code: str) -> str:
    """``!code`` that BT.CPP parses whatever ``code`` is."""
    return f"!{code}" if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", code) else f"!({code})"


def to_btcpp(tree: BehaviorTree) -> BtcppExport:
    """``tree`` as BehaviorTree.CPP v4 XML that ticks exactly like it (see the module docs).

    Raises :class:`ExportError` when some node cannot be written exactly.
    """
    em = _Emitter(tree)
    tid = _identifier(getattr(tree.mission, "name", "") or "Mission")
    root_el = ET.Element("root", {"BTCPP_format": "4", "main_tree_to_execute": tid})
    props = sorted(em.props)
    root_el.append(ET.Comment(
        f" ltlfbt: mission {tid}, {tree.construction} construction, {len(tree.nodes)} ltlfbt nodes. "
        f"Register the action IDs ({', '.join(sorted({a.name for a in tree.actions}))}) as stateful actions; "
        f"before every tick set the bool blackboard entries {', '.join(props)}. docs/btcpp.md "))
    bt_el = ET.SubElement(root_el, "BehaviorTree", {"ID": tid})
    V = status_var(tree.root)
    top = em.el(bt_el, "ReactiveSequence", f"ltlfbt {tid}")
    for n in tree.nodes:
        em.init += em.memory(n)
    init = _join(f"{TICK} := 0", *(f"{v} := 0" for v in em.init))
    em.el(em.el(top, "RunOnce", "first tick", then_skip="true"), "Script", "initial blackboard", code=init)
    body = em.el(top, "ForceSuccess", "tick", on_s=f"{TICK} := {TICK} + 1", _skipIf=f"{V} == 2 || {V} == 3")
    em.emit(tree.root, body)
    acts = em.el(top, "ReactiveFallback", "actions")
    em.el(acts, "ScriptCondition", "mission over", code=f"{V} == 2 || {V} == 3")
    par = em.el(acts, "Parallel", "running actions", success_count="-1", failure_count="1")
    drive: dict[int, ET.Element] = {}
    for a in tree.actions:
        k = em.el(par, "KeepRunningUntilFailure", f"{a.name} while running")
        rs = em.el(em.el(k, "ForceSuccess", "its status is not read"), "ReactiveSequence", "while α runs")
        em.el(rs, "ScriptCondition", f"{label(a).text} RUNNING", code=f"{status_var(a)} == 1")
        drive[id(a)] = em.el(rs, a.name, a.name)
    em.el(top, "ScriptCondition", "mission status", code=f"{V} == 2")
    model = ET.SubElement(root_el, "TreeNodesModel")
    for name in sorted({a.name for a in tree.actions}):
        ET.SubElement(model, "Action", {"ID": name})
    # UIDs: BT.CPP numbers the nodes of a tree from 1 in document order (pre-order).
    order = {id(e): i for i, e in enumerate(bt_el.iter()) if e is not bt_el}
    uids = {n.id: order[id(em.rep[id(n)])] for n in tree.nodes}
    keys = {id(em.rep[id(n)]): n.id for n in tree.nodes} | {id(drive[id(a)]): "α" + a.id for a in tree.actions}
    ET.indent(root_el, space="  ")
    xml = '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root_el, encoding="unicode") + "\n"
    return BtcppExport(
        xml=xml, tree_id=tid, actions=sorted({a.name for a in tree.actions}), propositions=props, uids=uids,
        drive_uids={a.id: order[id(drive[id(a)])] for a in tree.actions}, root_uid=order[id(top)],
        elements=len(order), wrappers=_wrappers(top, keys, order),
        status_vars={n.id: status_var(n) for n in tree.nodes if not em.two_valued(n)})


def _wrappers(top: ET.Element, keys: dict[int, str], order: dict[int, int]) -> dict[int, tuple[str, ...]]:
    """UID of each element that wraps ltlfbt nodes' elements (not itself one) → what it
    shows: one wrapped node ``(id,)``; several under one ltlfbt node, that node's id; action
    nodes of the actions branch, ``("α<id>", …)`` (RUNNING while any runs)."""
    out: dict[int, tuple[str, ...]] = {}

    def walk(el: ET.Element, owner: str) -> list[str]:
        key = keys.get(id(el))
        if key is not None:
            for c in el:
                walk(c, key if not key.startswith("α") else owner)
            return [key]
        below = [k for c in el for k in walk(c, owner)]
        if len(below) == 1 or (below and all(k.startswith("α") for k in below)):
            out[order[id(el)]] = tuple(below)
        elif below:
            out[order[id(el)]] = (owner,)
        return below

    for c in top:
        walk(c, "")
    return out

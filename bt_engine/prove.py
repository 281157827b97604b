"""Proved, not sampled: does a mission's tree ever succeed on a trace that violates Ψ?

:func:`prove` is an explicit-state, breadth-first search over every sequence of
proposition states and action statuses on the *compiled tree itself*, in product with an
automaton of Ψ built from our own semantics (:func:`bt_engine.monitor.explicit_dfa`, the
incremental monitor's progression, minimised; the monitor's own progression when that
automaton is too big). Breadth first, so a counterexample is a shortest one.

**The tree's state.** Between two ticks a compiled tree is its nodes' memories: statuses,
latches, δF memories and resets, witnesses, the δMonitor's progression state, the
recover construction's waiting lists, and clocks (an action's start, the tick). Every
slot of every node class is classified in :data:`STATIC_SLOTS` (set when the tree is
built, never changed by a tick) or :data:`STATE_SLOTS` (saved and restored by value; a
test lists every slot of every node class, so a new node kind must be classified here).
A state's *key* — what decides the tree's future — is the saved vector with the clocks
made relative: a selector's or task's start only ever compares equal to the current tick
on the tick it is set, so it drops out; an action's start becomes its elapsed ticks
(exact counters) or drops out (abstract); the recover construction's ``succeeded_at``
becomes a rank.

**One tick, every way.** The tick runs the real node code on a state object whose every
read of a proposition is a choice (false first, then true), and every choice an action
could make is a choice too: a bound planner may report FAILED at any tick (the action
fails while its postcondition is false), and with abstract counters an action whose
postcondition holds may fail (its T_TaskMax passed). A tick is deterministic given its
choices, so the search enumerates the choice sequences of each tick by replaying it
from the saved state (an odometer over the choices the tick actually made): only
propositions the tree or the automaton reads at that state branch.

**Composition by tasks.** A mission of the sound construction is proved from its tasks
(:func:`_by_tasks`): each distinct δPPATask searched once against its contract (the
:class:`_Freeze` node checks the frozen case), the productions by the argument in
:data:`COMPOSITION_ARGUMENT` (docs/soundness.md), for exactly the node code
:data:`PRODUCTIONS_SHA` pins.

**Composition by operands.** A top-level ∧ of the sound or paper construction is proved operand by
operand (:func:`_by_operands`): the root succeeds only when every operand's subtree
succeeds on the same tick, so it is enough that each subtree, searched alone and ticked on
past its successes, never returns SUCCESS on a prefix that violates its operand. When an
operand's search does not prove it, the whole tree is searched (a counterexample is
always one of the whole tree).

**Counters.** The time limit needs no abstraction: it only ever turns a tick into a
FAILURE, so the successful runs under a limit L are exactly the successful runs of at
most L ticks without it. The search ignores it; a shortest counterexample longer than L
means the mission is safe *with its own limit* (said in the output), and a search that
closes proves the tree for every limit. T_TaskMax: ``exact`` keeps each action's elapsed
ticks in the state (the mission's own limits); ``abstract`` lets every action's timer
expire at any tick (its postcondition true and the action failing), an over-approximation
of every limit, so a PROVED holds for every T_TaskMax; ``auto`` is exact when every limit
is at most :data:`EXACT_T_MAX`. An action's status is otherwise the node's contract:
SUCCESS only when its postcondition holds (what ``Action_X`` means in the trace), RUNNING
only when it does not.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from .compiler import compile_mission
from .guard import MonitorMode
from .mission import Mission, load_mission
from .nodes import Action, Node
from .planning import Feedback, PlannerRegistry
from .semantics import holds
from .status import Status
from .tree import BehaviorTree

__all__ = ["EXACT_T_MAX", "ProofResult", "STATE_SLOTS", "STATIC_SLOTS", "prove", "replay"]

SUCCESS, FAILURE, RUNNING, IDLE = Status.SUCCESS, Status.FAILURE, Status.RUNNING, Status.IDLE
Counters = Literal["auto", "exact", "abstract"]

EXACT_T_MAX = 8
"""``counters="auto"`` keeps T_TaskMax exactly when every action's limit is at most this."""

from .prove_state import (  # noqa: E402  (re-exported: tests and callers import them from here)
    _KEY_DROP,
    BIG,
    STATE_SLOTS,
    STATIC_SLOTS,
    _copy_monitor,
    _Psi,
    _slots,
    _TreeState,
    unclassified_slots,
)


# ---------------------------------------------------------------- choices


class _Chooser:
    """The choices of one tick: replayed from ``prefix``, then the first option of each new
    one; :meth:`advance` moves to the next sequence (an odometer over the last choices)."""

    __slots__ = ("prefix", "arity", "pos")

    def __init__(self) -> None:
        self.prefix: list[int] = []
        self.arity: list[int] = []
        self.pos = 0

    def choose(self, n: int = 2) -> int:
        p = self.pos
        self.pos = p + 1
        if p < len(self.prefix):
            return self.prefix[p]
        self.prefix.append(0)
        self.arity.append(n)
        return 0

    def advance(self) -> bool:
        del self.prefix[self.pos:], self.arity[self.pos:]
        while self.prefix:
            if self.prefix[-1] + 1 < self.arity[-1]:
                self.prefix[-1] += 1
                self.pos = 0
                return True
            self.prefix.pop()
            self.arity.pop()
        return False

    def start(self) -> None:
        self.prefix.clear()
        self.arity.clear()
        self.pos = 0


class _LazyState(Mapping):
    """A state whose propositions are chosen when first read (false first)."""

    __slots__ = ("vals", "ch")

    def __init__(self, ch: _Chooser) -> None:
        self.vals: dict[str, bool] = {}
        self.ch = ch

    def get(self, k: str, default: Any = False) -> bool:  # type: ignore[override]
        v = self.vals.get(k)
        if v is None:
            v = self.vals[k] = bool(self.ch.choose(2))
        return v

    def __getitem__(self, k: str) -> bool:
        return self.get(k)

    def __contains__(self, k: object) -> bool:
        return True

    def __iter__(self):  # the state's propositions are whatever is read
        return iter(self.vals)

    def __len__(self) -> int:
        return len(self.vals)


class _ChoicePlanner:
    """A planner whose every poll may report FAILED (a choice)."""

    __slots__ = ("hooks", "node")

    def __init__(self, hooks: _Hooks) -> None:
        self.hooks = hooks
        self.node: Action | None = None

    def start(self, goal: Any, state: Mapping[str, bool]) -> None:
        pass

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        return self.hooks.poll(self.node)  # type: ignore[arg-type]

    def cancel(self) -> None:
        pass


class _Hooks:
    """Where the actions' choices come from: the search's chooser, or a replay's script
    (action id → what it does at a tick: ``fails`` or ``times out``)."""

    def __init__(self, ch: _Chooser | None, abstract: bool, may_fail: bool = True) -> None:
        self.ch = ch
        self.abstract = abstract
        self.may_fail = may_fail
        self.events: list[tuple[str, str]] = []
        self.script: set[tuple[str, str]] = set()
        self.ticked: list[Action] = []

    def poll(self, a: Action) -> Feedback:
        if not self.may_fail:
            return Feedback.RUNNING
        if self.ch is None:
            return Feedback.FAILED if (a.id, "fails") in self.script else Feedback.RUNNING
        if self.ch.choose(2):
            self.events.append((a.id, "fails"))
            return Feedback.FAILED
        return Feedback.RUNNING

    def expired(self, a: Action) -> bool:
        if self.ch is None:
            return (a.id, "times out") in self.script
        if self.ch.choose(2):
            self.events.append((a.id, "times out"))
            return True
        return False


def _instrument(tree: BehaviorTree, hooks: _Hooks, untimed: bool = False) -> None:
    """Bind every action to a choice planner; with abstract counters, wrap its postcondition
    so that, when it holds, the action may have timed out (its limit set below the elapsed
    ticks for this tick; :meth:`_TreeState.restore` puts it back). ``untimed`` (abstract
    counters) lifts every T_TaskMax: a timeout is then only ever such a choice."""
    reg = PlannerRegistry()

    def make(_name: str) -> _ChoicePlanner:
        return _ChoicePlanner(hooks)

    reg.register("*", make)
    tree.bind(reg)
    for a in tree.actions:
        a.planner.node = a  # type: ignore[union-attr]
        if hooks.abstract or untimed:
            a.t_max = BIG
        orig = a.poc

        def poc(s: Mapping[str, bool], a: Action = a, orig: Any = orig) -> bool:
            v = orig(s)
            hooks.ticked.append(a)  # an action's tick reads its postcondition once
            if v and hooks.abstract and hooks.expired(a):
                a.t_max = -1
            return v

        a.poc = poc
    tree.root.time_limit = BIG  # type: ignore[attr-defined]  # the limit is compared with the shortest run instead


class _Freeze(Node):
    """A δPPATask's contract check (:func:`_by_tasks`): at each SUCCESS of its child it may
    *freeze* it (a choice) — as a sound δF does with its child at its success: the child is
    never ticked again, and the node returns SUCCESS while the G constraints of the witnessed
    tasks below hold (:meth:`SoundFinally.kept`), FAILURE for good once one breaks."""

    __slots__ = ("frozen", "tasks", "chooser")
    kind = "freeze"

    def __init__(self, child: Node, ctx: Any, chooser: _Chooser) -> None:
        from .nodes import TaskDecorator

        Node.__init__(self, "freeze", (child,), ctx)
        self.frozen = False
        self.chooser = chooser
        self.tasks = tuple(t for t in child.walk() if isinstance(t, TaskDecorator) and t.obligations)

    def _clear(self) -> None:
        self.frozen = False

    def tick(self, s: Any) -> Status:
        from .nodes import SoundFinally

        if self.status is FAILURE:
            return FAILURE
        if self.frozen:
            st = SUCCESS if SoundFinally.kept(self, s) else FAILURE  # type: ignore[arg-type]
        else:
            st = self.children[0].tick(s)
            if st is SUCCESS and self.chooser.choose(2):
                self.frozen = True
        self.status = st
        return st


# ---------------------------------------------------------------- the search


@dataclass
class Step:
    """One tick of a counterexample: the propositions chosen (the rest false), what the
    actions did beside doing their job, and the root's status."""

    state: dict[str, bool]
    events: list[tuple[str, str]]
    status: str = "RUNNING"


@dataclass
class ProofResult:
    """What :func:`prove` found."""

    verdict: str  # PROVED, VIOLATED, UNKNOWN
    mission: Mission
    construction: str
    counters: str
    states: int
    transitions: int
    depth: int
    seconds: float
    automaton: str
    steps: list[Step] = field(default_factory=list)
    trace: list[dict[str, bool]] = field(default_factory=list)
    actions: list[dict[str, str]] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    action_names: dict[str, str] = field(default_factory=dict)
    reason: str = ""
    beyond_limit: bool = False
    direction: str = "violation"

    @property
    def exit_code(self) -> int:
        return {"PROVED": 0, "VIOLATED": 1}.get(self.verdict, 3)

    def summary(self) -> str:
        what = ("successful run on a trace violating Ψ" if self.direction == "violation" else
                "failing run on a trace satisfying Ψ with every action doing its job")
        word = self.verdict if self.direction == "violation" else {
            "PROVED": "COMPLETE", "VIOLATED": "INCOMPLETE"}.get(self.verdict, self.verdict)
        head = (f"{word}: {self.mission.name} ({self.construction} construction, θ {self.mission.theta}); "
                f"{self.states} states, {self.transitions} transitions, depth {self.depth}, {self.seconds:.3f} s")
        lines = [head, f"  counters: {self.counters}", f"  automaton: {self.automaton}"]
        if self.verdict == "PROVED":
            lines.append(f"  no {what} exists" + (
                f" within the time limit {self.mission.time_limit} (the shortest is longer)" if self.beyond_limit
                else " (for every time limit)"))
        elif self.verdict == "VIOLATED":
            lines.append(f"  shortest counterexample: {len(self.trace)} steps, a {what}")
        else:
            lines.append(f"  stopped: {self.reason}")
        return "\n".join(lines)


def _counters(m: Mission, tree: BehaviorTree, counters: Counters) -> bool:
    """True when the counters are abstracted."""
    if counters == "exact":
        return False
    if counters == "abstract":
        return True
    return max((a.t_max for a in tree.actions), default=0) > EXACT_T_MAX


def prove(
    mission: Mission | str,
    construction: str | None = None,
    monitor: MonitorMode = "auto",
    max_states: int = 1_000_000,
    timeout: float | None = None,
    counters: Counters = "auto",
    direction: Literal["violation", "completeness"] = "violation",
    compositional: bool | Literal["operands"] = True,
    _after_success: bool = False,
    _freeze: bool = False,
) -> ProofResult:
    """Decide whether the mission's tree can return SUCCESS on a trace where Ψ is false
    (``direction="completeness"``: FAILURE on a trace where Ψ holds while no action fails
    or times out); the shortest such run when it can (module docstring). With
    ``compositional`` (True), a δMonitor of Ψ under the root proves the tree (:func:`_by_monitor`).

    ``compositional``: a sound-construction mission is proved from its tasks (:func:`_by_tasks`),
    else a mission ``∧ L R`` of the sound or paper construction (no δMonitor) operand by
    operand (:func:`_by_operands`, alone with ``"operands"``) when each operand's proof
    succeeds; otherwise, or for a VIOLATED, the whole tree is searched (alone with False)."""
    t0 = time.perf_counter()
    m = load_mission(mission) if not isinstance(mission, Mission) else mission
    tree = compile_mission(m, construction, monitor)
    if compositional and direction == "violation" and not _after_success:
        got = _composed(m, tree, compositional, monitor, max_states, timeout, counters, t0)
        if got is not None:
            return got
        if timeout is not None:
            timeout = max(0.0, timeout - (time.perf_counter() - t0))
    search = _Search(m, tree, monitor, _counters(m, tree, counters), direction, _after_success, _freeze)
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 4 * tree.stack_depth + 1000))
    found, stopped = search.explore(max_states, timeout, t0)
    sys.setrecursionlimit(old)
    return search.result(*search.verdict(found, stopped), t0)


def _composed(m: Mission, tree: BehaviorTree, compositional: bool | Literal["operands"], monitor: MonitorMode,
              max_states: int, timeout: float | None, counters: Counters, t0: float) -> ProofResult | None:
    """The routes tried before the whole tree's search, in order: the δMonitor, the tasks
    (both only with ``compositional`` True), the ∧-operands (None: none of them decided)."""
    got = _by_monitor(m, tree, t0) if compositional is True else None
    if got is None and compositional is True:
        got = _by_tasks(m, tree, monitor, max_states, timeout, counters)
    if got is None:
        got = _by_operands(m, tree, monitor, max_states, timeout, counters)
    return got


def _counters_said(m: Mission, tree: BehaviorTree, abstract: bool, completeness: bool) -> str:
    """The result's ``counters`` line: how T_TaskMax and the time limit enter the search."""
    tmaxes = sorted({a.t_max for a in tree.actions}) if not abstract else []
    cdesc = ("abstract: every action's T_TaskMax may expire at any tick, so a PROVED holds for every T_TaskMax"
             if abstract else f"exact: T_TaskMax {', '.join(map(str, tmaxes)) or '-'} as the mission gives")
    if completeness:
        cdesc = ("every action does its job: no planner failure" + (
            f"; T_TaskMax {', '.join(map(str, tmaxes))} exact (an action the world does not finish in time times out)"
            if tmaxes else ", and no timeout") + f"; time limit {m.time_limit}: runs of fewer ticks")
    else:
        cdesc += f"; time limit: any (a shortest counterexample is compared with the mission's {m.time_limit})"
    return cdesc


class _Search:
    """The whole tree's breadth-first search in product with Ψ's automaton (module docstring).
    Per product state, by its index: the tree's saved state, the automaton's state, the depth
    and the (parent, step) it was reached by; ``seen`` maps a state's key to its index."""

    def __init__(self, m: Mission, tree: BehaviorTree, monitor: MonitorMode, abstract: bool,
                 direction: Literal["violation", "completeness"], after_success: bool, freeze: bool) -> None:
        self.m, self.tree, self.construction, self.monitor = m, tree, tree.construction, monitor
        self.abstract, self.direction, self.after_success = abstract, direction, after_success
        self.completeness = completeness = direction == "completeness"
        self.ch = ch = _Chooser()
        if freeze:  # the contract check of one task (_by_tasks): a δF may freeze it at any success
            root0 = tree.root
            fr = _Freeze(root0.children[0], tree.ctx, ch)
            fr.id = "freeze"
            root0.children = (fr,)
            tree.nodes.insert(1, fr)
        self.psi = _Psi(m, tree)  # before the actions' postconditions are instrumented
        self.hooks = _Hooks(ch, abstract and not completeness, not completeness)  # doing its job: no failure, no timeout
        _instrument(tree, self.hooks, untimed=abstract)
        self.ts = _TreeState(tree, abstract)
        self.cdesc = _counters_said(m, tree, abstract, completeness)
        self.snaps: list[tuple] = []
        self.qs: list[Any] = []
        self.depth_of: list[int] = []
        self.parent: list[tuple[int, Step] | None] = []
        self.seen: dict[tuple, int] = {}
        self.frontier: deque[int] = deque()
        self.transitions = 0

    def explore(self, max_states: int, timeout: float | None, t0: float) -> tuple[tuple[int, Step] | None, str]:
        """Search from the reset tree: the first hit (the state it leaves and the step), and
        why the search stopped short ("" when it closed or hit)."""
        self.tree.reset()
        init = self.ts.save()
        self._add((self.ts.key(0), self.psi.start), init, self.psi.start, 0, None)
        while self.frontier:
            i = self.frontier.popleft()
            d = self.depth_of[i]
            if self.completeness and d >= self.m.time_limit:
                continue
            if timeout is not None and time.perf_counter() - t0 > timeout:
                return None, f"timeout {timeout:g} s after {len(self.snaps)} states, every run of up to {d} ticks explored"
            found, stopped = self._expand(i, d, max_states)
            if found is not None or stopped:
                return found, stopped
        return None, ""

    def _add(self, key: tuple, snap: tuple, q: Any, d: int, parent: tuple[int, Step] | None) -> None:
        self.seen[key] = len(self.snaps)
        self.snaps.append(snap)
        self.qs.append(q)
        self.depth_of.append(d)
        self.parent.append(parent)
        self.frontier.append(len(self.snaps) - 1)

    def _expand(self, i: int, d: int, max_states: int) -> tuple[tuple[int, Step] | None, str]:
        """Tick state ``i`` (at depth ``d``) every way its choices allow, queueing each new
        successor: a hit, or why the search must stop (--max-states), or (None, "")."""
        ch, ts, psi, hooks, root, ctx = self.ch, self.ts, self.psi, self.hooks, self.tree.root, self.tree.ctx
        completeness, after_success = self.completeness, self.after_success
        ch.start()
        while True:
            ts.restore(self.snaps[i])
            ctx.t = d
            hooks.events = []
            lazy = _LazyState(ch)
            st = root.tick(lazy)
            q2 = psi.step(self.qs[i], lazy)
            self.transitions += 1
            step = Step(dict(lazy.vals), list(hooks.events), st.value)
            if not completeness:  # soundness: a SUCCESS on a trace that violates Ψ
                hit = st is SUCCESS and not psi.accepting(q2)
                go_on = (st is RUNNING or st is SUCCESS and after_success) and not psi.true_forever(q2)
            else:  # completeness: a FAILURE on a trace that satisfies Ψ
                hit = st is FAILURE and psi.accepting(q2)
                go_on = st is RUNNING and not psi.false_forever(q2)
            if hit:
                return (i, step), ""
            if go_on and (k := (ts.key(d + 1), q2)) not in self.seen:
                self._add(k, ts.save(), q2, d + 1, (i, step))
            if len(self.snaps) > max_states:
                return None, (f"--max-states {max_states} reached; every run of up to {d} ticks explored "
                              f"({len(self.frontier)} states at depth {d}–{d + 1} left)")
            if not ch.advance():
                return None, ""

    def verdict(self, found: tuple[int, Step] | None, stopped: str) -> tuple[str, list[Step] | None, str, bool]:
        """(verdict, counterexample, reason, beyond the time limit) from what :meth:`explore` found."""
        if stopped:
            return "UNKNOWN", None, stopped, False
        if found is None:
            return "PROVED", None, "", False
        steps = [found[1]]
        j = found[0]
        while self.parent[j] is not None:
            pj, sj = self.parent[j]  # type: ignore[misc]
            steps.append(sj)
            j = pj
        steps.reverse()
        if not self.completeness and len(steps) > self.m.time_limit:
            return "PROVED", None, f"a violation needs {len(steps)} ticks, more than the time limit {self.m.time_limit}", True
        return "VIOLATED", steps, "", False

    def result(self, verdict: str, steps: list[Step] | None, reason: str, beyond: bool, t0: float) -> ProofResult:
        """The :class:`ProofResult`, a counterexample replayed on a fresh tree."""
        res = ProofResult(verdict, self.m, self.construction, self.cdesc, len(self.snaps), self.transitions,
                          max(self.depth_of) if self.depth_of else 0, time.perf_counter() - t0, self.psi.kind,
                          reason=reason, beyond_limit=beyond, direction=self.direction,
                          action_names={a.id: a.name for a in self.tree.actions})
        if steps:
            res.steps = steps
            rep = replay(self.m, self.construction, steps, self.monitor, self.abstract)
            res.trace, res.actions, res.statuses = rep
        return res


def _operands(f: Any, e: Any) -> list[tuple[Any, Any]]:
    """The operands of a top-level chain of ∧ (formula and mission expression, in step)."""
    from .formula import And
    from .grammar import MAnd

    if isinstance(f, And) and isinstance(e, MAnd):
        return _operands(f.left, e.left) + _operands(f.right, e.right)
    return [(f, e)]


PRODUCTIONS_SHA = "3ee79068aedffe37e55be0b697bd795b9bae2b1e5610af8448c8c8d1623ead96"
"""sha256 of the code the production argument of :func:`_by_tasks` reads (:func:`productions_digest`):
when that code changes, the composition is not applied until the argument is re-read and
this is updated (tests/test_prove_compose.py says so)."""


def productions_digest() -> str:
    """sha256 of the source of the mission-level node code the composition argument covers."""
    import hashlib
    import inspect

    from . import nodes as N
    from .guard import MonitorDecorator

    parts = [MonitorDecorator, N.Node.reset, N._halt_from, N.Sequence.tick, N.Selector.__init__, N.Selector.tick, N.Parallel.tick,
             N.StickySequence, N.StickySelector, N.StickyParallel, N.MissionDecorator, N.FinallyDecorator.tick,
             N.FinallyDecorator._settle, N.FinallyDecorator._clear, N.SoundFinally, N.TaskDecorator, N.SoundTask]
    return hashlib.sha256("\n".join(inspect.getsource(x) for x in parts).encode()).hexdigest()


_DIGEST: list[str] = []


def _mission_level_is_sound(e: Any, n: Node) -> bool:
    """True when the tree above the tasks is exactly what the sound builder makes of ``e``:
    the node classes (and selector/sequence flags) the production argument of
    :func:`_by_tasks` covers, and nothing else (no δMonitor, no recover node, no paper node)."""
    from .grammar import MAnd, MFinally, MOr, MTask, MUntil, floating
    from .nodes import SoundFinally, SoundTask, StickyParallel, StickySelector, StickySequence

    stack = [(e, n)]
    while stack:
        e, n = stack.pop()
        if isinstance(e, MTask):
            if type(n) is not SoundTask:
                return False
            continue
        if isinstance(e, MFinally):
            if type(n) is not SoundFinally or len(n.children) != 1:
                return False
            stack.append((e.child, n.children[0]))
            continue
        want = {MAnd: StickyParallel, MOr: StickySelector, MUntil: StickySequence}.get(type(e))
        if want is None or type(n) is not want or len(n.children) != 2:
            return False
        if isinstance(e, MOr) and tuple(n.floating) != (True, floating(e.right)):  # type: ignore[attr-defined]
            return False
        if isinstance(e, MUntil) and not floating(e.right):
            return False
        stack.append((e.left, n.children[0]))
        stack.append((e.right, n.children[1]))
    return True


def _by_tasks(m: Mission, tree: BehaviorTree, monitor: MonitorMode, max_states: int, timeout: float | None,
              counters: Counters) -> ProofResult | None:
    """The compositional proof of a sound-construction mission from its tasks (None when it
    does not apply, or a task's contract does not go through: then the other routes run).

    Each distinct δPPATask is searched alone (its own one-task mission, ticked on past its
    successes) under :class:`_Freeze`, which checks its *contract*: (i) every SUCCESS at
    tick t of the task started at s ends a trace on which the task's formula holds at s,
    and (ii) after a SUCCESS at t, frozen (never ticked again, as a sound δF leaves its
    child), the formula keeps holding at s on [s..t'] while the task's G constraints hold
    on (t..t']. docs/soundness.md § "Proved by composition" argues that every production of
    the sound construction (∧ → sticky π, ∨ → sticky λ with non-floating alternatives
    started only on the first tick, U with a floating right side → sticky σ, F → sound δF
    with its recall, the mission root) turns children that keep the contract into a parent
    that keeps it for its own formula — so the root's SUCCESS implies Ψ. The argument
    covers exactly those node classes: :func:`_mission_level_is_sound` checks the tree is
    made of them (a δMonitor, the recover construction or the paper's nodes: not applied)."""
    import dataclasses

    from .grammar import iter_tasks, recognise_mission

    if not _DIGEST:
        _DIGEST.append(productions_digest())
    if (tree.construction != "sound" or _DIGEST[0] != PRODUCTIONS_SHA
            or not _mission_level_is_sound(m.expr, tree.root.children[0])):
        return None
    t0 = time.perf_counter()
    parts: list[ProofResult] = []
    seen: set[tuple[Any, int]] = set()
    for t in iter_tasks(m.expr):
        key = (t.formula, m.t_task_max_for(t.action))
        if key in seen:
            continue
        seen.add(key)
        left = None if timeout is None else max(0.0, timeout - (time.perf_counter() - t0))
        sub = dataclasses.replace(m, name=f"{m.name}:{t.name}", formula=t.formula, expr=recognise_mission(t.formula),
                                  construction=None, action_t_task_max={t.action: m.t_task_max_for(t.action)})
        budget = max_states - sum(p.states for p in parts)  # --max-states bounds the states of every search together
        r = prove(sub, "sound", monitor, max_states=budget, timeout=left, counters=counters, compositional=False,
                  _after_success=True, _freeze=True)
        if r.verdict != "PROVED":
            return None
        parts.append(r)
    return ProofResult("PROVED", m, "sound", parts[0].counters, sum(p.states for p in parts),
                       sum(p.transitions for p in parts), max(p.depth for p in parts), time.perf_counter() - t0,
                       f"compositional: {len(parts)} distinct δPPATasks each proved against its contract "
                       f"(every success, and a success frozen while its G constraints hold, keeps the task's "
                       f"formula); the productions by docs/soundness.md § Proved by composition")


def _by_monitor(m: Mission, tree: BehaviorTree, t0: float) -> ProofResult | None:
    """PROVED when the root's child is a δMonitor of Ψ itself (None otherwise). δMission passes
    its child's status; the δMonitor, ticked on every tick from the first (the root's only
    child), steps its monitor of Ψ on every state (``Action_X`` read as X's postcondition, as
    the trace records it) and turns a SUCCESS of its child into SUCCESS only when the monitor
    says the trace so far satisfies Ψ. The monitor is the progression prove's own automaton is
    built from (:func:`bt_engine.monitor.explicit_dfa`: the same states and verdicts; it falls
    back to the trace semantics past MAX_CLAUSES), checked against MONA (bt_engine/prove_mona.py):
    the search could add nothing to it."""
    from .guard import MonitorDecorator

    if not _DIGEST:
        _DIGEST.append(productions_digest())
    child = tree.root.children[0]
    if _DIGEST[0] != PRODUCTIONS_SHA or type(child) is not MonitorDecorator or child.formula != m.formula:
        return None
    return ProofResult("PROVED", m, tree.construction, "any: the δMonitor checks Ψ itself, whatever the actions do",
                       0, 0, 0, time.perf_counter() - t0,
                       "δMonitor of Ψ under the root: a SUCCESS passes only when the monitor says the trace so far "
                       "satisfies Ψ (bt_engine/guard.py; the monitor's progression is prove's automaton, checked "
                       "against MONA)")


def _by_operands(m: Mission, tree: BehaviorTree, monitor: MonitorMode, max_states: int, timeout: float | None,
                 counters: Counters) -> ProofResult | None:
    """The compositional proof of a mission ``∧ L R …`` (None when it does not apply or an
    operand's proof does not go through).

    Under δMission, a top-level ∧ is a parallel whose children are ticked every tick from
    the first (a parallel never halts a child, δMission only at the time limit, and the
    tree stops at the first FAILURE). The root succeeds at tick t only when every operand's
    subtree returns SUCCESS at t. So it suffices that, for each operand O, *every* tick on
    which O's subtree returns SUCCESS — the first or a later one, the subtree being ticked
    on after its successes — ends a prefix on which O's formula holds: then Ψ = ∧ of them
    holds at t. Each operand is searched alone (its own subtree as the builder makes it,
    its own formula's automaton), continuing after SUCCESS. The recover construction is
    left whole (a δF may re-open a task of another operand), as is a tree with a δMonitor."""
    import dataclasses

    from .nodes import Parallel

    ops = _operands(m.formula, m.expr)
    if len(ops) < 2 or tree.construction not in ("sound", "paper") or not isinstance(tree.root.children[0], Parallel):
        return None
    t0 = time.perf_counter()
    parts: list[ProofResult] = []
    for k, (f, e) in enumerate(ops):
        left = None if timeout is None else max(0.0, timeout - (time.perf_counter() - t0))
        sub = dataclasses.replace(m, name=f"{m.name}[{k}]", formula=f, expr=e, construction=None)
        r = prove(sub, tree.construction, monitor, max_states=max_states, timeout=left, counters=counters,
                  compositional=False, _after_success=True)
        if r.verdict == "UNKNOWN":  # the whole tree is no easier: say which operand stopped the proof
            r.mission, r.states = m, r.states + sum(p.states for p in parts)
            r.seconds = time.perf_counter() - t0
            r.reason = f"∧-operand {k + 1} of {len(ops)} (the first {k} proved): {r.reason}"
            r.automaton = f"compositional, operand {k + 1}: {r.automaton}"
            return r
        if r.verdict != "PROVED":
            return None  # the whole tree's search gives the counterexample, if there is one
        parts.append(r)
    res = ProofResult("PROVED", m, tree.construction, parts[0].counters, sum(p.states for p in parts),
                      sum(p.transitions for p in parts), max(p.depth for p in parts), time.perf_counter() - t0,
                      f"compositional: {len(parts)} ∧-operands proved one by one (each continued past its "
                      f"successes), automata {', '.join(p.automaton.removeprefix('explicit DFA of Ψ ') for p in parts[:3])}"
                      f"{' …' if len(parts) > 3 else ''}")
    return res


def replay(mission: Mission, construction: str, steps: list[Step], monitor: MonitorMode = "auto",
           abstract: bool = True) -> tuple[list[dict[str, bool]], list[dict[str, str]], list[str]]:
    """Tick a fresh tree on a counterexample's states, its actions failing (or timing out)
    where the counterexample says: the recorded trace, each tick's action statuses (the
    actions ticked then) and the root's statuses."""
    tree = compile_mission(mission, construction, monitor)
    pocs = [(a.name, a.poc) for a in tree.actions]
    hooks = _Hooks(None, abstract)
    _instrument(tree, hooks)
    tree.root.time_limit = mission.time_limit  # type: ignore[attr-defined]  # the real limit
    props = mission.propositions
    trace: list[dict[str, bool]] = []
    acts: list[dict[str, str]] = []
    statuses: list[str] = []
    for s in steps:
        hooks.script = set(s.events)
        if abstract:
            for a in tree.actions:
                a.t_max = BIG
        hooks.ticked = []
        state = dict(s.state)
        st = tree.tick(state)
        step = {k: bool(state.get(k, False)) for k in props}
        for name, fn in pocs:
            step[name] = bool(fn(state))
        trace.append(step)
        acts.append({a.name: a.status.value if a.status is not IDLE else "halted" for a in hooks.ticked})
        statuses.append(st.value)
        if st is not RUNNING:
            break
    return trace, acts, statuses


def write_counterexample(res: ProofResult, fh: Any) -> None:
    """The counterexample as a trace file (JSON Lines) that ``ltlfbt check`` and ``explain``
    read: each step's propositions, and beside them (keys starting with ``@``, which
    readers skip) the tick, the root's status and the actions' statuses."""
    import json

    for k, step in enumerate(res.trace):
        head: dict[str, Any] = {"@t": k, "@status": res.statuses[k] if k < len(res.statuses) else ""}
        if k < len(res.actions) and res.actions[k]:
            head["@actions"] = res.actions[k]
        if k < len(res.steps) and res.steps[k].events:
            head["@events"] = [f"{res.action_names.get(aid, aid)} {what}" for aid, what in res.steps[k].events]
        fh.write(json.dumps({**head, **step}, ensure_ascii=False, separators=(",", ":")) + "\n")


def check_replay(res: ProofResult) -> bool:
    """True when the counterexample's replay on the real tree ends as the verdict says:
    SUCCESS with Ψ false (violation), FAILURE with Ψ true (completeness)."""
    if not res.trace or not res.statuses:
        return False
    ok = holds(res.mission.formula, res.trace)
    if res.direction == "violation":
        return res.statuses[-1] == "SUCCESS" and not ok
    return res.statuses[-1] != "SUCCESS" and ok





# ---------------------------------------------------------------- docs/soundness.md: what is proved


COMPOSITION_ARGUMENT = """### Proved by composition: the contract, and why the productions keep it

Call a mission subtree's *anchor* s the tick it was first ticked since its last reset. Its
**contract**, for its formula φ: (i) whenever it returns SUCCESS at a tick t, φ holds at s
on the trace of steps 0…t; and (ii) if it is *frozen* at such a t — never ticked again, as
a sound δF leaves its child once it has succeeded — then φ keeps holding at s on 0…t' for
every t' such that the G constraints of the tasks it has witnessed hold at every step of
t+1…t' (what the δF's recall checks, `SoundFinally.kept`).

*Tasks are proved.* `_by_tasks` searches each distinct δPPATask alone — its one-task
mission, ticked on past its successes, under a `_Freeze` node that at every SUCCESS may
freeze it (a choice of the search) and then returns SUCCESS while its G constraints hold —
against the task's formula: a PROVED is (i) and (ii) for that task, started at tick 0.
Node behaviour depends on ticks only through differences (an action's elapsed ticks, a
selector's start), so it holds for every anchor. In context every mission subtree is ticked
on a contiguous run of ticks from its anchor until it is reset or frozen (π ticks all its
children every tick; σ ticks its left child every tick and resets its right child whenever
the left is not SUCCESS; λ ticks its first child every tick and resets the second whenever
the first does not fail; δF ticks its child until the child succeeds, then freezes it and
resets it before ticking it again): the search covers every such run.

*The productions are argued*, for the node code of the sound construction (the digest
`PRODUCTIONS_SHA` pins it; composition is not applied when it changes, and only to a tree
made of exactly these classes — `_mission_level_is_sound`):

- **∧ (sticky π).** Both children have the π's anchor s and are ticked every tick; π succeeds
  at t only when both do, so (i) both formulas hold at s. Frozen, both children are frozen at
  a success, and the π's tasks are theirs: (ii) of each gives (ii) of the ∧.
- **∨ (sticky λ).** Through the left child: its anchor is s, (i)/(ii) are its own (the right
  child was reset, so none of its tasks is witnessed). Through the right child: it was first
  ticked when the left failed, and the left's failure sticks, so it is never reset after; if
  it is not floating the λ starts it only on its own first tick, so its anchor is s; if it
  floats (holds at a step ⇒ at every earlier step: F ψ, and ∧, ∨, U-with-floating-right of
  floating parts), it holds at s because it holds at its later anchor. (ii) likewise, the λ's
  recall condition including the right child's tasks.
- **U (sticky σ), right side floating** (a bare right side gets a δMonitor and no
  composition). σ succeeds at t only when the right child does; the right side's formula
  holds at the right child's anchor, so, floating, at s — and φL U φR holds at s with its
  witness at s, the left side owing nothing. Frozen: the right child's (ii), floated to s.
- **F (sound δF, θ resets).** Its child's k-th run has anchor s_k ≥ s. A SUCCESS at t is the
  child's success (then φ at s_k, so F φ at s) or a recall: the child was frozen at its success
  t₀ and every tick of t₀+1…t passed `kept` (a failed one resets the child or fails for good),
  so (ii) gives φ at s_k on 0…t, and F φ at s. Frozen itself by an outer δF at t, its child is
  frozen since t₀ ≤ t with the same tasks, and (ii) of the child gives (ii) of the F.
- **The root δMission** passes its child's status (its time limit only ever fails), the child
  anchored at 0: a SUCCESS at t means Ψ holds at 0 on 0…t.

The task search checks the contract on the real node code, so a broken task node is caught
(tests/test_prove_compose.py removes the late guard, or lets a δF keep a success without its
G constraints: composition then stands down and the whole-tree search finds the violation);
the composed verdict agrees with the whole-tree search on random missions (same file), and
the argument refines "Why the sound construction keeps the promise" below with the frozen
case (ii), which is what makes a remembered success safe.
"""



def route(r: ProofResult) -> str:
    """Which route gave ``r``'s verdict: ``tasks`` (composition), ``∧-operands`` or ``whole tree``."""
    if "δPPATasks" in r.automaton:
        return "tasks"
    if r.automaton.startswith("δMonitor of Ψ"):
        return "δMonitor"
    return "∧-operands" if r.automaton.startswith("compositional") else "whole tree"


_PROVED_ROUTES = """Four routes, tried in this order (the `automaton:` line of the output and the route column
say which gave the verdict): a tree whose root holds a **δMonitor of Ψ** (the sound and
recover constructions put one there for a U with a bare right task; `--monitor always` for
any tree) is PROVED by it — it passes a SUCCESS only when its monitor, the progression
prove's automaton is built from, says the trace so far satisfies Ψ; the **sound**
construction is proved by composition — each distinct δPPATask searched once against its
contract, the productions by the argument below — in time linear in the tasks (100-task
chains and balanced trees in 1–5 s, 1000 tasks in under 20 s on the shared 2-core sandbox,
docs/benchmarks.md § 5); a top-level ∧ of the sound or paper construction operand by
operand; otherwise one search of the whole tree, which takes missions of up to about three
tasks with independent random conditions within a minute — the recover construction (whose
δF re-open tasks of other operands) and the paper's construction go this way. A VIOLATED
always comes from the whole-tree search. Missions larger than that in those constructions
are sampled, by the fuzzer, as below.

*Why composition and not a symbolic engine (a BDD with `dd`, or BMC/k-induction with a SAT
solver).* Measured (docs/benchmarks.md § 5, the "whole tree only" and "∧-operands only"
rows): the whole-tree search of random-task ∧-chains has tens to hundreds of product
states — 54 at two tasks, a few hundred at three — but replays 30–100 ticks per state, one
per combination of the propositions the tree reads and the action statuses; its cost is
that branching, multiplied across the tasks running in parallel, not the number of states.
A BDD or SAT engine would fight the same product, and would need each node kind's tick
written again as a formula — a second model of the node code to keep in step with the
first, which is exactly what prove avoids by running the real nodes. Composition keeps the
real node code for everything it searches and removes the product: each task is searched
alone (tens of states), and the cost is linear in the distinct tasks — 100-task chains and
balanced trees in seconds. What it does not cover (the recover construction's
re-opening across operands, the paper's construction) keeps the whole-tree
search, and beyond its reach the fuzzer.
"""
"""The proved section's routes, and why composition rather than a symbolic engine."""


def proved_section(random_missions: int = 30, seed: int = 5, timeout: float = 10.0,
                   command: str = "python -m bt_engine.prove") -> str:
    """The "What is proved" section that leads docs/soundness.md: prove's verdict on the
    documented classes, the recover shapes, the shipped missions and small random missions."""
    rows, counters = _verdict_rows(timeout)
    rnd, never = _random_tally(random_missions, seed, timeout)
    return f"""## What is proved (`ltlfbt prove`)

*Generated by `{command}`; the sampled results further down are the fuzzer's.*

`ltlfbt prove MISSION` (`bt.prove`) searches, breadth first, every sequence of
proposition states and action statuses — an action may fail at any tick, and may time out
at any tick — on the compiled tree itself (its node code, its memories saved and restored
between ticks), in product with an automaton of Ψ built from our own progression
(bt_engine/monitor.py, minimised, a product over Ψ's top-level ∧ and ∨; each automaton is
checked against ltlf2dfa + MONA's DFA of the same formula in tests/test_prove_mona.py and
the MONA column of docs/benchmarks.md § 5). PROVED means
no run of the tree returns SUCCESS on a trace that violates Ψ; VIOLATED comes with the
shortest such run, replayed on a fresh tree. Counters ({counters.split(';')[0].split(':')[0]} here): every
action's T_TaskMax may expire at any tick, an over-approximation of every limit, so a
PROVED holds for every T_TaskMax; the time limit only ever turns a tick into a FAILURE,
so a PROVED holds for every time limit too. A VIOLATED needs no more than the tree's own
behaviour, except where its replay injects a timeout (an `@events` entry of the trace
file).

{_PROVED_ROUTES}
{COMPOSITION_ARGUMENT}

### The verdicts

{chr(10).join(rows)}

Random missions from M1–M8 (≤ 2 tasks, general-form tasks included, seed {seed}), each
proved in every construction: {rnd}. (UNKNOWN: the search hit {timeout:g} s or 50 000
states.) {never} (tests/test_prove.py checks prove against the fuzzer on random pairs; the
next section, written by `python -m bt_engine.prove_scale --write docs/soundness.md` after this
one, does so at scale.)
"""


def _verdict_rows(timeout: float) -> tuple[list[str], str]:
    """The verdicts table's rows (the shipped missions, the documented classes, the recover
    shapes, each in its constructions) and the last shipped mission's ``counters`` line."""
    from .soundness import CLASSES, RECOVER_SHAPES

    rows = ["| mission | construction | verdict | route | states | seconds | shortest counterexample |",
            "|---|---|---|---|---:|---:|---:|"]

    def row(label: str, m: Mission, c: str) -> ProofResult:
        r = prove(m, c, timeout=timeout)
        cex = f"{len(r.trace)} steps" if r.verdict == "VIOLATED" else "—"
        rows.append(f"| {label} | {c} | **{r.verdict}** | {route(r)} | {r.states} | {r.seconds:.2f} | {cex} |")
        return r

    counters = ""
    for name in ("keydoor", "c2h"):
        m = load_mission(name)
        for c in ("sound", "recover", "paper"):
            counters = row(f"`missions/{name}.toml` (θ {m.theta}, T_TaskMax {m.t_task_max})", m, c).counters
    for cls in CLASSES:
        for c in ("paper", "sound", "recover"):
            row(f"§ {CLASSES.index(cls) + 1} `{cls.key}`", cls.mission(), c)
    for sh in RECOVER_SHAPES:
        for c in ("recover", "sound"):
            row(f"recover shape `{sh.key}`", sh.mission(), c)
    return rows, counters


def _random_tally(random_missions: int, seed: int, timeout: float) -> tuple[str, str]:
    """Small random missions proved in every construction: the tally per construction, and
    the sentence saying whether sound or recover was ever VIOLATED."""
    import random

    from .fuzz import random_mission

    rng = random.Random(seed)
    tally: dict[str, dict[str, int]] = {c: {"PROVED": 0, "VIOLATED": 0, "UNKNOWN": 0} for c in ("sound", "recover", "paper")}
    for _ in range(random_missions):
        m = random_mission(rng, max_tasks=2, time_limit=30, t_task_max=10)
        for c in tally:
            r = prove(m, c, max_states=50_000, timeout=timeout)
            tally[c][r.verdict] += 1
    bad = [c for c in ("sound", "recover") if tally[c]["VIOLATED"]]
    never = ("Sound and recover are never VIOLATED." if not bad else
             f"VIOLATED in {', '.join(bad)}: a bug in the construction — please report.")
    rnd = "; ".join(f"{c}: {t['PROVED']} proved, {t['VIOLATED']} violated, {t['UNKNOWN']} unknown"
                    for c, t in tally.items())
    return rnd, never


def main(argv: list[str] | None = None) -> int:
    """``python -m bt_engine.prove``: print the "What is proved" section of docs/soundness.md."""
    import argparse

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--random-missions", type=int, default=30)
    ap.add_argument("--timeout", type=float, default=10.0)
    ap.add_argument("--write", metavar="DOC", help="put the section at the top of DOC (docs/soundness.md) "
                    "instead of printing it, replacing the one there")
    a = ap.parse_args(argv)
    sec = proved_section(a.random_missions, timeout=a.timeout)
    if not a.write:
        sys.stdout.write(sec)
        return 0
    from pathlib import Path

    path = Path(a.write)
    sys.stdout.write(f"wrote {path}\n")
    path.write_text(splice_proved(path.read_text(encoding="utf-8"), sec), encoding="utf-8")
    return 0


def splice_proved(doc: str, sec: str) -> str:
    """``doc`` with ``sec`` as its first section: the one there replaced, else put after the
    title and its first paragraph."""
    import re

    pat = re.compile(r"^## What is proved \(`ltlfbt prove`\)\n.*?(?=^## )", re.S | re.M)
    if pat.search(doc):
        return pat.sub(lambda _m: sec.rstrip() + "\n\n", doc, count=1)
    head, sep, rest = doc.partition("\n\n")  # the title
    para, sep2, rest2 = rest.partition("\n\n")  # "Generated by …"
    return (head + sep + para + sep2 + sec.rstrip() + "\n\n## What is sampled: the fuzzer, and where the paper's "
            "tree breaks its promise\n\n" + rest2)


if __name__ == "__main__":
    raise SystemExit(main())

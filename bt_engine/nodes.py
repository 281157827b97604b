"""Behavior-tree nodes: composites, decorators and leaves, each a slotted object whose
``tick(state)`` returns a :class:`Status` by plain recursion (no generators: fast).

One class per behaviour: the paper's nodes (:class:`Sequence`, :class:`Selector`,
:class:`Parallel`, :class:`MissionDecorator`, :class:`TaskDecorator`,
:class:`FinallyDecorator`, :class:`PreconditionMemory`, :class:`Condition`,
:class:`Action`) behave exactly as the paper describes; the repaired construction of
``docs/soundness.md`` has its own classes — sticky composites (:class:`StickySequence`,
:class:`StickySelector`, :class:`StickyParallel`: a failure stays until a reset), the
sound δPPATask (:class:`SoundTask`: its failure sticks, a finished task's G constraints
stay guarded), the sound δF (:class:`SoundFinally`: a broken G constraint below a
remembered success counts as a failure) and :class:`LateGuard`. The builder
(:mod:`bt_engine.compiler`) chooses the class; no tick reads a construction flag. The
``recover`` construction's classes are in :mod:`bt_engine.recover`, the δMonitor in
:mod:`bt_engine.guard`. Every exporter and the py_trees mirror look the class up in
their own table (:mod:`bt_engine.kinds`); docs/architecture.md § Adding a node kind.

For hand-built trees, ``Sequence(…, sticky=True)`` (likewise Selector, Parallel) is a
:class:`StickySequence`, ``TaskDecorator(…, sound=True)`` a :class:`SoundTask` and
``FinallyDecorator(…, sound=True)`` a :class:`SoundFinally`: the keyword picks the class
when the node is made, and is not kept.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .planning import Feedback, Goal, Planner
from .printer import to_infix
from .status import Status

__all__ = [
    "PPA",
    "Action",
    "Condition",
    "Context",
    "FinallyDecorator",
    "LateGuard",
    "MissionDecorator",
    "Node",
    "Parallel",
    "PreconditionMemory",
    "Selector",
    "Sequence",
    "SoundFinally",
    "SoundTask",
    "StickyParallel",
    "StickySelector",
    "StickySequence",
    "TaskDecorator",
]

SUCCESS, FAILURE, RUNNING, IDLE = Status.SUCCESS, Status.FAILURE, Status.RUNNING, Status.IDLE
_ALL_FLOATING = {n: (True,) * n for n in range(1, 9)}  # shared: most selectors have 2 children
State = Mapping[str, bool]


@dataclass(slots=True)
class Context:
    """What every node of one tree shares: the current tick and the global blackboard."""

    t: int = 0
    blackboard: dict[str, Any] = field(default_factory=dict)


class Node:
    """Base of every node: identity, children, last status and reset."""

    __slots__ = ("id", "name", "children", "status", "ctx")
    kind = "node"

    def __init__(self, name: str, children: Sequence[Node] = (), ctx: Context | None = None) -> None:
        self.id = ""
        self.name = name
        self.children: tuple[Node, ...] = tuple(children)
        self.status = IDLE
        self.ctx = ctx if ctx is not None else Context()

    def tick(self, s: State) -> Status:  # pragma: no cover - every node overrides it
        raise NotImplementedError

    def reset(self) -> None:
        """Forget everything since the start (statuses, memories, planners) in this subtree."""
        for n in self.walk():
            n.status = IDLE
            n._clear()

    def _clear(self) -> None:
        """Hook: forget this node's own memory."""

    def walk(self) -> list[Node]:
        """This node and its descendants, pre-order (iterative: deep trees are fine)."""
        out: list[Node] = []
        stack: list[Node] = [self]
        while stack:
            n = stack.pop()
            out.append(n)
            stack.extend(reversed(n.children))
        return out

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.id} {self.name!r} {self.status}>"


def _halt_from(children: tuple[Node, ...], start: int) -> None:
    """Reset the children from ``start`` on that a previous tick left active."""
    for c in children[start:]:
        if c.status is not IDLE:
            c.reset()


# ---------------------------------------------------------------- composites


def _flag(args: tuple, kw: dict, name: str, at: int) -> bool:
    """The keyword ``name`` (or positional argument ``at``) a constructor was given, else False."""
    return bool(kw[name] if name in kw else args[at] if len(args) > at else False)


_STICKY_KINDS: dict[type, type] = {}
"""Sequence, Selector, Parallel → the sticky kind ``Cls(…, sticky=True)`` makes."""


class _Composite(Node):
    """A control node over several children. ``Sequence(…, sticky=True)`` (likewise
    Selector, Parallel) makes the sticky kind (:data:`_STICKY_KINDS`); the keyword is not kept."""

    __slots__ = ()

    def __new__(cls, *args: Any, **kw: Any) -> _Composite:
        sticky = _STICKY_KINDS.get(cls)
        if sticky is not None and _flag(args, kw, "sticky", 3):
            cls = sticky
        return object.__new__(cls)

    def __init__(self, name: str, children: Sequence[Node], ctx: Context, sticky: bool = False) -> None:
        Node.__init__(self, name, children, ctx)


class Sequence(_Composite):
    """σ, reactive: ticks children left to right from the first each tick; U in missions."""

    __slots__ = ()
    kind = "sequence"

    def tick(self, s: State) -> Status:
        children = self.children
        for i, c in enumerate(children):
            st = c.tick(s)
            if st is not SUCCESS:
                _halt_from(children, i + 1)
                self.status = st
                return st
        self.status = SUCCESS
        return SUCCESS


class Selector(_Composite):
    """λ, reactive: the first child that does not fail decides; ∨ in tasks and missions.

    ``floating[i]`` says child i's formula still holds at the selector's start when it
    holds later (an F); a child that is not floating is never started after the tick the
    selector started on (the builder gives non-floating children only in the sound
    construction; the paper's selectors have every child floating).
    """

    __slots__ = ("floating", "start")
    kind = "selector"

    def __init__(
        self,
        name: str,
        children: Sequence[Node],
        ctx: Context,
        sticky: bool = False,
        floating: Sequence[bool] | None = None,
    ) -> None:
        Node.__init__(self, name, children, ctx)
        self.floating = tuple(floating) if floating is not None else _ALL_FLOATING.get(len(self.children)) or (
            (True,) * len(self.children))
        self.start = 0

    def tick(self, s: State) -> Status:
        if self.status is IDLE:
            self.start = self.ctx.t
        children = self.children
        for i, c in enumerate(children):
            if c.status is IDLE and not self.floating[i] and self.ctx.t != self.start:
                break
            st = c.tick(s)
            if st is not FAILURE:
                _halt_from(children, i + 1)
                self.status = st
                return st
        self.status = FAILURE
        return FAILURE


class Parallel(_Composite):
    """π: ticks every child every tick; SUCCESS when all succeed, FAILURE when one fails; ∧."""

    __slots__ = ()
    kind = "parallel"

    def tick(self, s: State) -> Status:
        failed = running = False
        for c in self.children:
            st = c.tick(s)
            if st is FAILURE:
                failed = True
            elif st is RUNNING:
                running = True
        st = FAILURE if failed else RUNNING if running else SUCCESS
        self.status = st
        return st


_sequence_tick, _selector_tick, _parallel_tick = Sequence.tick, Selector.tick, Parallel.tick


class StickySequence(Sequence):
    """σ of the sound construction's mission level (U): as :class:`Sequence`, and a
    FAILURE stays until a reset."""

    __slots__ = ()

    def tick(self, s: State) -> Status:
        if self.status is FAILURE:
            return FAILURE
        return _sequence_tick(self, s)


class StickySelector(Selector):
    """λ of the sound construction's mission level (∨): as :class:`Selector`, and a
    FAILURE stays until a reset."""

    __slots__ = ()

    def tick(self, s: State) -> Status:
        if self.status is FAILURE:
            return FAILURE
        return _selector_tick(self, s)


class StickyParallel(Parallel):
    """π of the sound construction's mission level (∧): as :class:`Parallel`, and a
    FAILURE stays until a reset."""

    __slots__ = ()

    def tick(self, s: State) -> Status:
        if self.status is FAILURE:
            return FAILURE
        return _parallel_tick(self, s)


_STICKY_KINDS.update({Sequence: StickySequence, Selector: StickySelector, Parallel: StickyParallel})


# ---------------------------------------------------------------- decorators


class MissionDecorator(Node):
    """δMission, the root: passes its child's status through, FAILURE once time is up."""

    __slots__ = ("time_limit",)
    kind = "mission"

    def __init__(self, name: str, child: Node, ctx: Context, time_limit: int) -> None:
        Node.__init__(self, name, (child,), ctx)
        self.time_limit = time_limit

    def tick(self, s: State) -> Status:
        if self.ctx.t >= self.time_limit:
            self.children[0].reset()
            self.status = FAILURE
            return FAILURE
        st = self.children[0].tick(s)
        self.status = st
        return st


@dataclass(frozen=True, slots=True)
class PPA:
    """The named nodes of one task's PPA subtree (the paper's Fig. 2), as the builder made
    them, for whoever needs them (the recover construction's failure analysis, exporters):

    ``root`` (?) over ``post_branch`` (GC ∧ PoC, and the late guard in the sound
    construction) and ``action_branch`` (⇉ of ``(GC ∧ δF PrC)`` and ``TC U (α ∧ HC)``).
    """

    root: Selector
    post_branch: Parallel
    action_branch: Parallel
    global_constraint: Condition
    """GC of the action branch."""
    memory: PreconditionMemory
    """δF PrC: remembers that the precondition held."""
    precondition: Condition
    constraint: Condition
    """TC, the left operand of the action branch's U."""
    action: Action
    holding: Condition
    """HC beside the action."""
    postcondition: Condition
    """PoC of the postcondition branch."""
    late_guard: LateGuard | None = None
    """The sound construction's δLateGuard in the postcondition branch (None in the paper's)."""


class TaskDecorator(Node):
    """δPPATask, the paper's: passes through its task's status, and knows when the task
    started and whether it has succeeded (its witness). ``obligations`` are the task's G
    constraints (predicates), which only the sound construction checks (:class:`SoundTask`,
    :class:`SoundFinally`); ``ppa`` the named parts of its PPA subtree, when the builder made it."""

    __slots__ = ("obligations", "witnessed", "start", "task", "ppa")
    kind = "task"

    def __new__(cls, *args: Any, **kw: Any) -> TaskDecorator:
        if cls is TaskDecorator and _flag(args, kw, "sound", 4):
            cls = SoundTask
        return object.__new__(cls)

    def __init__(
        self,
        name: str,
        child: Node,
        ctx: Context,
        task: Any = None,
        sound: bool = False,
        obligations: Sequence[Callable[[State], bool]] = (),
        ppa: PPA | None = None,
    ) -> None:
        Node.__init__(self, name, (child,), ctx)
        self.task = task
        self.obligations = tuple(obligations)
        self.ppa = ppa
        self.witnessed = False
        self.start = 0

    def _clear(self) -> None:
        self.witnessed = False

    def obligations_hold(self, s: State) -> bool:
        """True when every guarded G constraint holds in ``s``."""
        for ob in self.obligations:
            if not ob(s):
                return False
        return True

    def tick(self, s: State) -> Status:
        if self.status is IDLE:
            self.start = self.ctx.t
        st = self.children[0].tick(s)
        if st is SUCCESS:
            self.witnessed = True
        self.status = st
        return st


class SoundTask(TaskDecorator):
    """δPPATask of the sound construction: as the paper's, and its failure sticks and, once
    it has succeeded, its G constraints (``obligations``) must keep holding."""

    __slots__ = ()

    def tick(self, s: State) -> Status:
        if self.status is IDLE:
            self.start = self.ctx.t
        elif self.status is FAILURE:
            return FAILURE
        if self.witnessed and self.obligations and not self.obligations_hold(s):
            self.children[0].reset()
            self.status = FAILURE
            return FAILURE
        st = self.children[0].tick(s)
        if st is SUCCESS:
            self.witnessed = True
        self.status = st
        return st


class FinallyDecorator(Node):
    """δF, the paper's: SUCCESS once its child has succeeded; on child FAILURE resets the
    child and returns RUNNING, at most ``theta`` times, then FAILURE for good.
    (``sound=True`` makes a :class:`SoundFinally`, which reads ``tasks``.)"""

    __slots__ = ("theta", "resets", "done")
    kind = "finally"

    def __new__(cls, *args: Any, **kw: Any) -> FinallyDecorator:
        if cls is FinallyDecorator and _flag(args, kw, "sound", 4):
            cls = SoundFinally
        return object.__new__(cls)

    def __init__(self, name: str, child: Node, ctx: Context, theta: int, sound: bool = False,
                 tasks: Sequence[TaskDecorator] | None = None) -> None:
        Node.__init__(self, name, (child,), ctx)
        self.theta = theta
        self.resets = 0
        self.done = False

    def _clear(self) -> None:
        self.resets = 0
        self.done = False

    def tick(self, s: State) -> Status:
        if self.status is FAILURE:
            return FAILURE
        if self.done:
            self.status = SUCCESS
            return SUCCESS
        st = self.children[0].tick(s)
        if st is RUNNING:  # the common case, without the call
            self.status = RUNNING
            return RUNNING
        return self._settle(st)

    def _settle(self, st: Status) -> Status:
        """The end of a tick on the child's status ``st``: a SUCCESS remembered, a FAILURE
        reset and retried (RUNNING) while resets remain, else FAILURE for good."""
        if st is SUCCESS:
            self.done = True
        elif st is FAILURE:
            if self.resets < self.theta:
                self.resets += 1
                self.children[0].reset()
                st = RUNNING
            else:
                self.children[0].reset()
        self.status = st
        return st


class SoundFinally(FinallyDecorator):
    """δF of the sound construction: as the paper's, and while it remembers a success it
    checks the G constraints of the tasks below it (``tasks``, those with obligations); a
    broken one counts as a failure of the child."""

    __slots__ = ("tasks",)

    def __init__(self, name: str, child: Node, ctx: Context, theta: int, sound: bool = True,
                 tasks: Sequence[TaskDecorator] | None = None) -> None:
        FinallyDecorator.__init__(self, name, child, ctx, theta)
        if tasks is None:
            tasks = [n for n in child.walk() if isinstance(n, TaskDecorator)]
        self.tasks: tuple[TaskDecorator, ...] = tuple(t for t in tasks if t.obligations)

    def kept(self, s: State) -> bool:
        """True when no finished task below has broken a G constraint in ``s``."""
        for t in self.tasks:
            if t.witnessed and not t.obligations_hold(s):
                return False
        return True

    def tick(self, s: State) -> Status:
        if self.status is FAILURE:
            return FAILURE
        if self.done:
            return self._recall(s)
        st = self.children[0].tick(s)
        if st is RUNNING:
            self.status = RUNNING
            return RUNNING
        return self._settle(st)

    def _recall(self, s: State) -> Status:
        """A tick with a remembered success: SUCCESS while the G constraints are kept, else
        the memory is dropped and the tick ends as on a FAILURE of the child."""
        if self.kept(s):
            self.status = SUCCESS
            return SUCCESS
        self.done = False
        return self._settle(FAILURE)


class PreconditionMemory(Node):
    """δF over a precondition: remembers that the precondition held once the task's
    action branch began; FAILURE while it has never held."""

    __slots__ = ("latched",)
    kind = "precondition"

    def __init__(self, name: str, child: Node, ctx: Context) -> None:
        Node.__init__(self, name, (child,), ctx)
        self.latched = False

    def _clear(self) -> None:
        self.latched = False

    def tick(self, s: State) -> Status:
        if self.latched:
            self.status = SUCCESS
            return SUCCESS
        st = self.children[0].tick(s)
        if st is SUCCESS:
            self.latched = True
        self.status = st
        return st


class LateGuard(Node):
    """Sound construction only: in a task's postcondition branch, requires the holding
    constraint when the postcondition is reached after the task started and before the
    task has first succeeded — then the success stands for the action branch's U."""

    __slots__ = ("task",)
    kind = "late_guard"

    def __init__(self, name: str, child: Node, ctx: Context, task: TaskDecorator | None = None) -> None:
        Node.__init__(self, name, (child,), ctx)
        self.task = task

    def tick(self, s: State) -> Status:
        task = self.task
        if task is None or task.witnessed or task.start == self.ctx.t:
            self.status = SUCCESS
            return SUCCESS
        st = self.children[0].tick(s)
        self.status = st
        return st


# ---------------------------------------------------------------- leaves


_node_name = Node.name  # the slot, under the properties of Condition
_new = object.__new__


class Condition(Node):
    """κ: SUCCESS when its propositional formula holds in the current state.

    ``text`` is the formula in infix notation and ``name`` ``"role: text"``. The compiler
    builds conditions with :meth:`of` (formula and role, no text): the text is printed on
    first read, as only exporters and displays read it — a 1000-task tree has 7000
    conditions.
    """

    __slots__ = ("fn", "_text", "formula", "role")
    kind = "condition"

    def __init__(self, name: str, fn: Callable[[State], bool], text: str, ctx: Context) -> None:
        Node.__init__(self, name, (), ctx)
        self.fn = fn
        self._text: str | None = text
        self.formula: Any = None
        self.role = ""

    @classmethod
    def of(cls, role: str, formula: Any, fn: Callable[[State], bool], ctx: Context) -> Condition:
        """The condition ``role: formula`` (name and text worked out when first read).

        Sets every slot ``__init__`` would (and the formula and role) without calling it:
        this runs once per condition of a compiled tree.
        """
        c = _new(cls)
        c.id = ""
        _node_name.__set__(c, None)
        c.children = ()
        c.status = IDLE
        c.ctx = ctx
        c.fn = fn
        c._text = None
        c.formula = formula
        c.role = role
        return c

    @property
    def text(self) -> str:
        """The condition's formula in infix notation."""
        t = self._text
        if t is None and self.formula is not None:
            t = self._text = to_infix(self.formula)
        return t  # type: ignore[return-value]

    @text.setter
    def text(self, value: str) -> None:
        self._text = value

    @property  # type: ignore[override]
    def name(self) -> str:
        """``role: text`` for a compiled condition."""
        n = _node_name.__get__(self)
        if n is None and self.formula is not None:
            n = f"{self.role}: {self.text}"
            _node_name.__set__(self, n)
        return n

    @name.setter
    def name(self, value: str) -> None:
        _node_name.__set__(self, value)

    def tick(self, s: State) -> Status:
        st = SUCCESS if self.fn(s) else FAILURE
        self.status = st
        return st


class Action(Node):
    """α: SUCCESS when the postcondition holds within ``t_max`` ticks of the attempt's
    start, RUNNING while it does not and time remains, else FAILURE. A bound planner is
    started with the attempt, polled while running and cancelled when it ends; unbound,
    the node is passive and only watches the postcondition."""

    __slots__ = ("poc", "t_max", "task_name", "_post_text", "post_formula", "planner", "start", "active", "goal")
    kind = "action"

    def __init__(
        self,
        name: str,
        poc: Callable[[State], bool],
        t_max: int,
        ctx: Context,
        task_name: str = "",
        post_text: str = "",
        post_formula: Any = None,
    ) -> None:
        Node.__init__(self, name, (), ctx)
        self.poc = poc
        self.t_max = t_max
        self.task_name = task_name
        # With ``post_formula`` and no ``post_text``, the text is printed on first read.
        self._post_text: str | None = post_text if post_text or post_formula is None else None
        self.post_formula = post_formula
        self.planner: Planner | None = None
        self.start = 0
        self.active = False
        self.goal: Goal | None = None

    @property
    def post_text(self) -> str:
        """The postcondition in infix notation (what a planner's goal says)."""
        t = self._post_text
        if t is None and self.post_formula is not None:
            t = self._post_text = to_infix(self.post_formula)
        return t  # type: ignore[return-value]

    @post_text.setter
    def post_text(self, value: str) -> None:
        self._post_text = value

    def _clear(self) -> None:
        self.stop()

    def stop(self) -> None:
        """Cancel the bound planner's goal if one is out (the node ended, the tree halted, or
        a runner that ticks the tree stops early); a no-op otherwise."""
        if self.active and self.planner is not None:
            self.planner.cancel()
        self.active = False

    def tick(self, s: State) -> Status:
        t = self.ctx.t
        if self.status is IDLE or self.status is SUCCESS:
            self.start = t
        elapsed = t - self.start
        if self.poc(s):
            st = SUCCESS if elapsed <= self.t_max else FAILURE
        elif elapsed < self.t_max:
            st = RUNNING
            planner = self.planner
            if planner is not None:
                if not self.active:
                    self.goal = Goal(self.name, self.task_name, self.post_text)
                    planner.start(self.goal, s)
                    self.active = True
                if planner.poll(s) is Feedback.FAILED:
                    st = FAILURE
        else:
            st = FAILURE
        if st is not RUNNING and self.active:
            self.stop()
        self.status = st
        return st

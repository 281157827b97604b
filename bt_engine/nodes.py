"""Behavior-tree nodes: composites, decorators and leaves, each a slotted object whose
``tick(state)`` returns a :class:`Status` by plain recursion (no generators: fast).

The ``sound`` flags select the repaired construction described in ``docs/soundness.md``:
failures of mission-level nodes stick until a reset, a selector never starts a
non-floating alternative later than it started itself, a task's postcondition branch
that succeeds after the action started also needs the holding constraint, and the G
constraints of a finished task stay guarded. With every flag off a node behaves exactly
as the paper describes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .planning import Feedback, Goal, Planner
from .printer import to_infix
from .status import Status

__all__ = [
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


class _Composite(Node):
    """A control node over several children; ``sticky``: a FAILURE stays until a reset."""

    __slots__ = ("sticky",)

    def __init__(self, name: str, children: Sequence[Node], ctx: Context, sticky: bool = False) -> None:
        Node.__init__(self, name, children, ctx)
        self.sticky = sticky


class Sequence(_Composite):
    """σ, reactive: ticks children left to right from the first each tick; U in missions."""

    __slots__ = ()
    kind = "sequence"

    def tick(self, s: State) -> Status:
        if self.sticky and self.status is FAILURE:
            return FAILURE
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
    holds later (an F); in the sound construction a child that is not floating is never
    started after the tick the selector started on.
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
        _Composite.__init__(self, name, children, ctx, sticky)
        self.floating = tuple(floating) if floating is not None else _ALL_FLOATING.get(len(self.children)) or (
            (True,) * len(self.children))
        self.start = 0

    def tick(self, s: State) -> Status:
        if self.status is IDLE:
            self.start = self.ctx.t
        elif self.sticky and self.status is FAILURE:
            return FAILURE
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
        if self.sticky and self.status is FAILURE:
            return FAILURE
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


class TaskDecorator(Node):
    """δPPATask: passes through its task's status, and knows when the task started and
    whether it has succeeded (its witness). In the sound construction its failure sticks
    and, once it has succeeded, its G constraints (``obligations``) must keep holding."""

    __slots__ = ("sound", "obligations", "witnessed", "start", "task")
    kind = "task"

    def __init__(
        self,
        name: str,
        child: Node,
        ctx: Context,
        task: Any = None,
        sound: bool = False,
        obligations: Sequence[Callable[[State], bool]] = (),
    ) -> None:
        Node.__init__(self, name, (child,), ctx)
        self.task = task
        self.sound = sound
        self.obligations = tuple(obligations)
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
        elif self.sound and self.status is FAILURE:
            return FAILURE
        if self.sound and self.witnessed and self.obligations and not self.obligations_hold(s):
            self.children[0].reset()
            self.status = FAILURE
            return FAILURE
        st = self.children[0].tick(s)
        if st is SUCCESS:
            self.witnessed = True
        self.status = st
        return st


class FinallyDecorator(Node):
    """δF: SUCCESS once its child has succeeded; on child FAILURE resets the child and
    returns RUNNING, at most ``theta`` times, then FAILURE for good.

    In the sound construction, while it remembers a success it also checks the G
    constraints of the tasks below it; a broken one counts as a failure of the child.
    """

    __slots__ = ("theta", "resets", "done", "sound", "tasks")
    kind = "finally"

    def __init__(self, name: str, child: Node, ctx: Context, theta: int, sound: bool = False,
                 tasks: Sequence[TaskDecorator] | None = None) -> None:
        Node.__init__(self, name, (child,), ctx)
        self.theta = theta
        self.resets = 0
        self.done = False
        self.sound = sound
        if tasks is None:  # only the sound construction guards obligations
            tasks = [n for n in child.walk() if isinstance(n, TaskDecorator)] if sound else []
        self.tasks: tuple[TaskDecorator, ...] = tuple(t for t in tasks if t.obligations)

    def _clear(self) -> None:
        self.resets = 0
        self.done = False

    def _recovered(self, s: State) -> bool:
        """Hook, on a FAILURE of the child: True when it was handled another way than a
        reset-and-retry (the ``recover`` construction, bt_engine/recover.py)."""
        return False

    def tick(self, s: State) -> Status:
        if self.status is FAILURE:
            return FAILURE
        if self.done:
            if not (self.sound and any(t.witnessed and not t.obligations_hold(s) for t in self.tasks)):
                self.status = SUCCESS
                return SUCCESS
            self.done = False
            st = FAILURE
        else:
            st = self.children[0].tick(s)
            if st is FAILURE and self._recovered(s):
                self.status = RUNNING
                return RUNNING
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

"""A compiled behavior tree: the root node plus what a runner needs around it — stable
node ids, the action nodes to bind planners to, per-tick trace recording."""

from __future__ import annotations

import functools
import sys
from collections.abc import Iterable, Mapping
from typing import IO, Any

from .nodes import Action, Context, Node, TaskDecorator
from .planning import PlannerRegistry
from .status import Status
from .traceio import trace_line

__all__ = ["BehaviorTree"]


class BehaviorTree:
    """Ticks its root until the root first returns SUCCESS or FAILURE, then stays there.

    Ids are paths of child indices from the root (``0``, ``0.1``, ``0.1.0``…), so the
    same mission always gives the same ids.
    """

    def __init__(self, root: Node, ctx: Context, mission: Any = None, construction: str = "sound") -> None:
        self.root = root
        self.ctx = ctx
        self.mission = mission
        self.construction = construction
        self.nodes: list[Node]
        self.depth: int
        self.nodes, self.depth = self._index(root)
        self.stack_depth = self.depth
        """Nested Python calls a tick may need (the compiler adds its conditions' nesting)."""
        self.actions: list[Action] = [n for n in self.nodes if isinstance(n, Action)]
        self.tasks: list[TaskDecorator] = [n for n in self.nodes if isinstance(n, TaskDecorator)]
        self.ticks = 0
        self.status = Status.IDLE
        self.recovery: Any = None
        """The ``recover`` construction's log of re-openings (a RecoveryLog), else None."""
        self.trace: list[dict[str, bool]] | None = None
        self._sink: IO[str] | None = None
        self._keys: tuple[str, ...] = ()

    @staticmethod
    def _index(root: Node) -> tuple[list[Node], int]:
        """Give every node its id; the nodes in pre-order (as ``root.walk()``) and the depth.

        One iterative pass: a 1000-task tree has ~20 000 nodes and is ~1000 deep.
        """
        root.id = "0"
        nodes: list[Node] = []
        add = nodes.append
        stack: list[tuple[Node, int]] = [(root, 1)]
        pop, push = stack.pop, stack.append
        depth = 0
        while stack:
            n, d = pop()
            add(n)
            kids = n.children
            if kids:
                nid = n.id
                d += 1
                for i in range(len(kids) - 1, -1, -1):
                    c = kids[i]
                    c.id = f"{nid}.{i}"
                    push((c, d))
            elif d > depth:
                depth = d
        return nodes, depth

    @functools.cached_property
    def by_id(self) -> dict[str, Node]:
        """Node id → node (built on first use: hashing ~20 000 ids of a deep tree is not free)."""
        return {n.id: n for n in self.nodes}

    @property
    def blackboard(self) -> dict[str, Any]:
        """The global blackboard shared by every node."""
        return self.ctx.blackboard

    @property
    def done(self) -> bool:
        """True once the root has returned SUCCESS or FAILURE."""
        return self.status is Status.SUCCESS or self.status is Status.FAILURE

    def bind(self, registry: PlannerRegistry) -> BehaviorTree:
        """Give every action node its planner from ``registry`` (unregistered stay passive)."""
        registry.check([a.name for a in self.actions])
        for a in self.actions:
            a.planner = registry.create(a.name)
        return self

    def record(self, sink: IO[str] | None = None, keys: Iterable[str] | None = None) -> BehaviorTree:
        """Keep the trace in ``self.trace``; with ``sink``, also write it as JSON Lines,
        one flushed line per tick. ``keys`` fixes the propositions recorded (default: the
        mission's atoms and whatever each state holds)."""
        self.trace = []
        self._sink = sink
        self._keys = tuple(keys or ())
        return self

    def trace_step(self, state: Mapping[str, bool]) -> dict[str, bool]:
        """The trace entry for ``state``: its propositions plus ``Action_X`` ⇔ X's postcondition."""
        if self._keys:
            step = {k: bool(state.get(k, False)) for k in self._keys}
        else:
            step = {k: bool(v) for k, v in state.items() if isinstance(v, (bool, int))}
        for a in self.actions:
            step[a.name] = bool(a.poc(state))
        return step

    def tick(self, state: Mapping[str, bool], at: float | None = None) -> Status:
        """One tick on ``state`` (proposition → bool; a missing name is false); ``at`` is the
        time the state holds for (recorded as the trace line's ``@time``)."""
        if self.done:
            return self.status
        self.ctx.t = self.ticks
        step = None
        if self.stack_depth > 400:  # a very deep mission: the recursive tick needs a deeper stack
            old = sys.getrecursionlimit()
            sys.setrecursionlimit(max(old, 4 * self.stack_depth + 1000))
            try:
                st = self.root.tick(state)
                if self.trace is not None:
                    step = self.trace_step(state)
            finally:
                sys.setrecursionlimit(old)
        else:
            st = self.root.tick(state)
        if self.trace is not None:
            if step is None:
                step = self.trace_step(state)
            self.trace.append(step)
            if self._sink is not None:
                self._sink.write(trace_line(self.ticks, st.value, step, at))
                self._sink.flush()
        self.ticks += 1
        self.status = st
        if st is not Status.RUNNING:
            for a in self.actions:
                a.stop()
        return st

    def run(self, states: Iterable[Mapping[str, bool]]) -> Status:
        """Tick once per state until the tree halts or the states run out."""
        for s in states:
            if self.tick(s) is not Status.RUNNING:
                break
        return self.status

    def reset(self) -> None:
        """Back to the state before the first tick (the trace is dropped)."""
        self.root.reset()
        self.ticks = 0
        self.status = Status.IDLE
        if self.recovery is not None:
            self.recovery.clear()
        if self.trace is not None:
            self.trace = []

    def statuses(self) -> dict[str, str]:
        """Node id → last status, for status displays."""
        return {n.id: n.status.value for n in self.nodes}

    @functools.cached_property
    def _noted(self) -> list[Node]:
        """The nodes that can say more than their status (the recover construction's δF)."""
        return [n for n in self.nodes if hasattr(type(n), "note")] if self.recovery is not None else []

    def notes(self) -> dict[str, str]:
        """Node id → what the node is doing beyond its status (a recovery under way), for displays."""
        return {n.id: note for n in self._noted if (note := n.note)}  # type: ignore[attr-defined]

    def __len__(self) -> int:
        return len(self.nodes)

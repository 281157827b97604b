"""A compiled behavior tree: the root node plus what a runner needs around it — stable
node ids, the action nodes to bind planners to, per-tick trace recording."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Mapping
from typing import IO, Any

from .nodes import Action, Context, Node, TaskDecorator
from .planning import PlannerRegistry
from .status import Status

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
        self._assign_ids(root)
        self.nodes: list[Node] = root.walk()
        self.by_id: dict[str, Node] = {n.id: n for n in self.nodes}
        self.actions: list[Action] = [n for n in self.nodes if isinstance(n, Action)]
        self.tasks: list[TaskDecorator] = [n for n in self.nodes if isinstance(n, TaskDecorator)]
        self.depth = self._depth(root)
        self.ticks = 0
        self.status = Status.IDLE
        self.trace: list[dict[str, bool]] | None = None
        self._sink: IO[str] | None = None
        self._keys: tuple[str, ...] = ()

    @staticmethod
    def _assign_ids(root: Node) -> None:
        root.id = "0"
        stack = [root]
        while stack:
            n = stack.pop()
            for i, c in enumerate(n.children):
                c.id = f"{n.id}.{i}"
                stack.append(c)

    @staticmethod
    def _depth(root: Node) -> int:
        best, stack = 0, [(root, 1)]
        while stack:
            n, d = stack.pop()
            best = max(best, d)
            stack.extend((c, d + 1) for c in n.children)
        return best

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

    def tick(self, state: Mapping[str, bool]) -> Status:
        """One tick on ``state`` (proposition → bool; a missing name is false)."""
        if self.done:
            return self.status
        self.ctx.t = self.ticks
        if self.depth > 400:  # a very deep mission: the recursive tick needs a deeper stack
            old = sys.getrecursionlimit()
            sys.setrecursionlimit(max(old, 4 * self.depth + 1000))
            try:
                st = self.root.tick(state)
            finally:
                sys.setrecursionlimit(old)
        else:
            st = self.root.tick(state)
        if self.trace is not None:
            step = self.trace_step(state)
            self.trace.append(step)
            if self._sink is not None:
                line = {"@t": self.ticks, "@status": st.value, **step}
                self._sink.write(json.dumps(line, separators=(",", ":")) + "\n")
                self._sink.flush()
        self.ticks += 1
        self.status = st
        if st is not Status.RUNNING:
            for a in self.actions:
                a._stop()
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
        if self.trace is not None:
            self.trace = []

    def statuses(self) -> dict[str, str]:
        """Node id → last status, for status displays."""
        return {n.id: n.status.value for n in self.nodes}

    def __len__(self) -> int:
        return len(self.nodes)

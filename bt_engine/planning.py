"""How action nodes drive planners: a small protocol and a registry that binds by name.

An action node starts a goal when it begins, polls the planner once per tick while it
runs, and cancels the goal when it is halted, fails or succeeds. Whether the action node
succeeds is decided by its postcondition and its time limit (the paper's α rule), never by
the planner's own say-so; a planner that reports ``FAILED`` makes the node fail.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Protocol, runtime_checkable

from .errors import BindingError

__all__ = ["Feedback", "Goal", "Planner", "PlannerFactory", "PlannerRegistry"]


class Feedback(Enum):
    """A planner's answer to a poll."""

    RUNNING = "running"
    """Working on the goal (or waiting): the action node stays RUNNING."""
    DONE = "done"
    """The planner thinks it is done; the postcondition still decides."""
    FAILED = "failed"
    """The planner cannot reach the goal: the action node fails."""


_goal_ids = itertools.count(1)


@dataclass(frozen=True, slots=True)
class Goal:
    """One request to a planner; ``goal_id`` lets a remote planner ignore stale goals."""

    action: str
    task: str
    postcondition: str
    goal_id: int = field(default_factory=lambda: next(_goal_ids))
    params: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class Planner(Protocol):
    """What an action node needs from a planner."""

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        """Begin working towards ``goal``."""

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        """Advance or check on the current goal; called once per tick while it runs."""

    def cancel(self) -> None:
        """Stop working on the current goal (idempotent)."""


PlannerFactory = Callable[[str], Planner]


class PlannerRegistry:
    """Maps action names to planner factories; ``"*"`` serves every action."""

    def __init__(self) -> None:
        self._factories: dict[str, PlannerFactory] = {}

    def register(self, action: str, factory: PlannerFactory | Planner) -> None:
        """Bind ``action`` (e.g. ``Action_Cheese``) to a factory or to one planner instance."""
        if isinstance(factory, Planner):
            instance = factory
            self._factories[action] = lambda _name: instance
        else:
            self._factories[action] = factory

    def names(self) -> list[str]:
        """Actions with a planner."""
        return sorted(self._factories)

    def create(self, action: str) -> Planner | None:
        """A planner for ``action``, or None when nothing is registered (a passive node)."""
        factory = self._factories.get(action) or self._factories.get("*")
        return factory(action) if factory else None

    def check(self, actions: list[str]) -> None:
        """Fail early when a registered name is not an action of the tree."""
        unknown = sorted(set(self._factories) - set(actions) - {"*"})
        if unknown:
            raise BindingError(
                f"planner registered for {', '.join(unknown)}, which the mission has no action node for "
                f"(actions: {', '.join(actions) or 'none'})"
            )

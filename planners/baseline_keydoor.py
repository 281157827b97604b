"""The paper's key-door baseline: the three skills chained with if-else code.

No failure tracking and no retry: each skill is skipped when its postcondition is already
seen, else run once from what perception sees at that moment; whatever happens, the chain
moves on. This is what the paper's Table 3 compares the mission tree against.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping

__all__ = ["STEPS", "baseline_plan"]

# (action, skill, the postcondition that lets the if-else skip it)
STEPS = (
    ("Action_KeyStacked", "StackKey", "KeyStacked"),
    ("Action_KeyDoorPassive", "MoveKeyDoorPassive", "KeyDoorPassive"),
    ("Action_PrizePassive", "MovePrizePassive", "PrizePassive"),
)


def baseline_plan(perceive: Callable[[], Mapping[str, bool]]) -> Iterator[str]:
    """The skills to run, in order: ``if not KeyStacked: StackKey`` and so on.

    ``perceive`` is called before each decision (the caller runs each yielded skill to its end).
    """
    for _action, skill, post in STEPS:
        if not perceive().get(post, False):
            yield skill

"""The tree as indented text, one node per line with box-drawing branches and, after
ticking, each node's last status — for terminals and logs. In the ``recover``
construction a task line says which earlier tasks it may have redone (``↺ KeyStacked ⇐
psi_key``) and, with statuses, a δF line says what it is doing about a recovery."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from ..guard import MonitorDecorator
from ..kinds import KindTable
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
from ..recover import RecoverFinally, RecoverTask
from ..tree import BehaviorTree
from ._labels import label, note, plain, recovery_text

__all__ = ["PANEL", "to_ascii", "to_status_panel"]

_UNICODE_BRANCHES = ("├── ", "└── ", "│   ", "    ")
_ASCII_BRANCHES = ("|-- ", "`-- ", "|   ", "    ")
_ANSI = {"SUCCESS": "\x1b[32m", "FAILURE": "\x1b[31m", "RUNNING": "\x1b[33m", "IDLE": "\x1b[2m"}
_RESET = "\x1b[0m"


def to_ascii(tree: BehaviorTree, statuses: bool = True, unicode: bool = True, color: bool = False,
             notes: Mapping[str, str] | None = None) -> str:
    """One line per node, pre-order; ``unicode=False`` for plain ASCII, ``color`` for ANSI statuses.

    ``notes`` (node id → text, from a ``bt/status`` message) replaces the nodes' own notes:
    a display that mirrors another process's tree has statuses and notes but no live nodes.
    """
    given = dict(notes) if notes is not None else None
    tee, elbow, pipe, blank = _UNICODE_BRANCHES if unicode else _ASCII_BRANCHES
    lines: list[str] = []

    def line(node: Node) -> str:
        text = label(node, unicode).line
        extra = note(node, given) if statuses else recovery_text(node)
        if extra and not unicode:
            extra = plain(extra)
        if not statuses:
            return f"{text}  {extra}" if extra else text
        st = node.status.value
        tag = f"[{st}]"
        text = f"{text}  {_ANSI[st]}{tag}{_RESET}" if color and st in _ANSI else f"{text}  {tag}"
        return f"{text}  {extra}" if extra else text

    def walk(node: Node, prefix: str, branch: str, last: bool) -> None:
        lines.append(prefix + branch + line(node))
        child_prefix = prefix + ((blank if last else pipe) if branch else "")
        for i, c in enumerate(node.children):
            end = i == len(node.children) - 1
            walk(c, child_prefix, elbow if end else tee, end)

    walk(tree.root, "", "", True)
    return "\n".join(lines) + "\n"


PANEL: KindTable[Callable[[Node], bool]] = KindTable("status panel rule")
"""Node class → whether the status panel shows a node of it."""

PANEL.add(lambda node: True, MissionDecorator, FinallyDecorator, SoundFinally, RecoverFinally, TaskDecorator, SoundTask,
          RecoverTask, Selector, StickySelector, Action)
PANEL.add(lambda node: node.name == "∧", Parallel, StickyParallel)  # of the parallels, only the mission's ∧
PANEL.add(lambda node: False, Sequence, StickySequence, Condition, PreconditionMemory, LateGuard, MonitorDecorator)


def to_status_panel(tree: BehaviorTree) -> str:
    """The tree's status lines (plain ASCII) without the task internals, for a small panel
    beside a camera image (perception/video.py): no sequences or conditions, and of the
    parallels only the mission's ∧."""
    lines = to_ascii(tree, statuses=True, unicode=False).splitlines()
    return "\n".join(line for node, line in zip(tree.nodes, lines) if PANEL.of(node)(node))

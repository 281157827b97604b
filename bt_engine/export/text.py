"""The tree as indented text, one node per line with box-drawing branches and, after
ticking, each node's last status — for terminals and logs."""

from __future__ import annotations

from ..nodes import Node
from ..tree import BehaviorTree
from ._labels import label

__all__ = ["to_ascii"]

_UNICODE_BRANCHES = ("├── ", "└── ", "│   ", "    ")
_ASCII_BRANCHES = ("|-- ", "`-- ", "|   ", "    ")
_ANSI = {"SUCCESS": "\x1b[32m", "FAILURE": "\x1b[31m", "RUNNING": "\x1b[33m", "IDLE": "\x1b[2m"}
_RESET = "\x1b[0m"


def to_ascii(tree: BehaviorTree, statuses: bool = True, unicode: bool = True, color: bool = False) -> str:
    """One line per node, pre-order; ``unicode=False`` for plain ASCII, ``color`` for ANSI statuses."""
    tee, elbow, pipe, blank = _UNICODE_BRANCHES if unicode else _ASCII_BRANCHES
    lines: list[str] = []

    def line(node: Node) -> str:
        text = label(node, unicode).line
        if not statuses:
            return text
        st = node.status.value
        tag = f"[{st}]"
        return f"{text}  {_ANSI[st]}{tag}{_RESET}" if color and st in _ANSI else f"{text}  {tag}"

    def walk(node: Node, prefix: str, branch: str, last: bool) -> None:
        lines.append(prefix + branch + line(node))
        child_prefix = prefix + ((blank if last else pipe) if branch else "")
        for i, c in enumerate(node.children):
            end = i == len(node.children) - 1
            walk(c, child_prefix, elbow if end else tee, end)

    walk(tree.root, "", "", True)
    return "\n".join(lines) + "\n"

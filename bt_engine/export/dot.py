"""Graphviz pictures of a tree in the paper's notation: composites as small boxes holding
→ ⇉ ?, decorators as diamonds, actions as boxes, conditions as ovals, each task in its
own labelled cluster; ``render`` runs the ``dot`` binary for SVG or PNG. In the ``recover``
construction a dashed blue arrow runs from a task to each earlier task it may have
redone, labelled with the conditions; with statuses, a δF shows what it is doing about a
recovery under its label, and the arrows of a recovery under way are drawn bold."""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from html import escape
from typing import Literal

from ..errors import CompileError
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
from ._labels import STATUS_COLORS, label, note, recovery_links

__all__ = ["LOOKS", "Look", "node_name", "render", "run_dot", "to_dot"]

FONT = "DejaVu Sans"

@dataclass(frozen=True, slots=True)
class Look:
    """How a node kind is drawn: its shape, extra attributes, how its label is laid out
    (``composite``: big symbol over the name; ``condition``: role over formula; ``plain``:
    bold head over body) and whether its subtree is a labelled cluster (a task)."""

    shape: str
    attrs: tuple[str, ...] = ()
    layout: str = "plain"
    cluster: bool = False


LOOKS: KindTable[Look] = KindTable("DOT look")
"""Node class → how it is drawn."""

LOOKS.add(Look("box", ('style="filled,rounded"',), "composite"), Sequence, StickySequence, Parallel, StickyParallel,
          Selector, StickySelector)
LOOKS.add(Look("diamond", ("margin=0.02",)), MissionDecorator, FinallyDecorator, SoundFinally, RecoverFinally,
          PreconditionMemory, LateGuard)
LOOKS.add(Look("diamond", ("margin=0.02",), cluster=True), TaskDecorator, SoundTask, RecoverTask)
# runtime verification: drawn apart from the paper's nodes
LOOKS.add(Look("diamond", ('style="filled,bold"', 'color="#6a3d9a"', "penwidth=2.2", "margin=0.02")), MonitorDecorator)
LOOKS.add(Look("box", ("penwidth=1.6",)), Action)
LOOKS.add(Look("ellipse", (), "condition"), Condition)


def node_name(node: Node) -> str:
    """The DOT name of ``node``, stable across runs: ``n`` + its id with ``_`` for ``.``."""
    return "n" + node.id.replace(".", "_")


def _quote(text: str) -> str:
    """``text`` as a DOT double-quoted string, backslashes literal."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


RECOVERY_COLOR = "#2b6cb0"


def _html_label(node: Node, extra: str = "") -> str:
    """An HTML-like label: big symbol over name for composites, role over formula for
    conditions; ``extra`` (a recovery note) in small blue type below."""
    lab = label(node)
    layout = LOOKS.of(node).layout
    if layout == "composite":
        rows = [f'<FONT POINT-SIZE="20">{escape(lab.symbol)}</FONT>', f'<FONT POINT-SIZE="9">{escape(lab.head)}</FONT>']
    elif layout == "condition" and lab.body:
        rows = [f'<FONT POINT-SIZE="9">{escape(lab.head)}</FONT>', escape(lab.body)]
    else:
        rows = [f"<B>{escape(lab.head)}</B>"] + ([f'<FONT POINT-SIZE="9">{escape(lab.body)}</FONT>'] if lab.body else [])
    if extra:
        rows.append(f'<FONT POINT-SIZE="8" COLOR="{RECOVERY_COLOR}">{escape(extra)}</FONT>')
    return "<" + "<BR/>".join(rows) + ">"


def _node_line(node: Node, statuses: bool) -> str:
    """The DOT statement of one node: label, shape, fill and a tooltip with its id."""
    lab = label(node)
    status = node.status.value
    fill = STATUS_COLORS.get(status, "#ffffff") if statuses else "#ffffff"
    look = LOOKS.of(node)
    extra = note(node) if statuses else ""
    attrs = [
        f"label={_html_label(node, extra)}",
        f"shape={look.shape}",
        f'fillcolor="{fill}"',
        f"tooltip={_quote(f'{node.id}: {lab.line}' + (f' [{status}]' if statuses else '') + (f' {extra}' if extra else ''))}",
    ]
    attrs += look.attrs
    return f"{node_name(node)} [{', '.join(attrs)}];"


def _emit(node: Node, statuses: bool, out: list[str], depth: int) -> None:
    """Node statements of ``node``'s subtree, a task's subtree inside its own cluster."""
    pad = "  " * depth
    cluster = LOOKS.of(node).cluster
    if cluster:
        out.append(f"{pad}subgraph cluster_{node_name(node)} {{")
        out.append(f'{pad}  label={_quote(node.name)}; tooltip={_quote("task " + node.name)};')
        depth += 1
    out.append("  " * depth + _node_line(node, statuses))
    for c in node.children:
        _emit(c, statuses, out, depth)
    if cluster:
        out.append(f"{pad}}}")


def to_dot(tree: BehaviorTree, statuses: bool = False) -> str:
    """DOT text of ``tree``, top-down, children in tick order; with ``statuses``, fills by last status."""
    name = getattr(tree.mission, "name", "mission")
    title = f"{name} — {tree.construction} construction"
    out = [
        f"digraph {_quote(name)} {{",
        f'  graph [rankdir=TB, ordering=out, splines=line, nodesep=0.18, ranksep=0.32, pad=0.15, fontname="{FONT}", fontsize=14,'
        f" label={_quote(title)}, labelloc=t, labeljust=l, tooltip={_quote(title)}];",
        f'  node [fontname="{FONT}", fontsize=11, style=filled, margin="0.08,0.03", height=0.3, penwidth=1.1];',
        '  edge [arrowhead=none, color="#555555"];',
    ]
    _emit(tree.root, statuses, out, 1)
    for n in tree.nodes:
        # A decorator's edge weighs more, so that it stands straight above its one child.
        weight = " [weight=8]" if len(n.children) == 1 else ""
        for c in n.children:
            out.append(f"  {node_name(n)} -> {node_name(c)}{weight};")
    out += _recovery_edges(tree, statuses)
    out.append("}")
    return "\n".join(out) + "\n"


def _recovery_edges(tree: BehaviorTree, statuses: bool) -> list[str]:
    """``recover`` construction: task → earlier task it may have redone (no effect on the layout)."""
    out = []
    for task in tree.tasks:
        for other, conds in recovery_links(task):
            active = statuses and any(note(f) for f in getattr(other, "fins", ()))
            out.append(
                f"  {node_name(task)} -> {node_name(other)} [constraint=false, style=dashed, color=\"{RECOVERY_COLOR}\", "
                f"fontcolor=\"{RECOVERY_COLOR}\", fontsize=9, arrowhead=vee, penwidth={2.4 if active else 1.0}, "
                f"label={_quote('↺ ' + ', '.join(conds))}, tooltip={_quote(f'{task.name} may have {other.name} redone')}];")
    return out


def render(tree: BehaviorTree, fmt: Literal["svg", "png"] = "svg", statuses: bool = False) -> bytes:
    """``tree`` drawn by Graphviz ``dot`` as SVG or PNG bytes (DOT text sent on stdin)."""
    return run_dot(to_dot(tree, statuses), fmt)


def run_dot(dot_text: str, fmt: Literal["svg", "png"] = "svg") -> bytes:
    """Any DOT text drawn by Graphviz ``dot``; CompileError when dot is missing or fails."""
    if fmt not in ("svg", "png"):
        raise CompileError(f"cannot render to {fmt!r}: choose svg or png")
    exe = shutil.which("dot")
    if exe is None:
        raise CompileError("graphviz 'dot' not found; install the Debian package graphviz")
    try:
        proc = subprocess.run(
            [exe, f"-T{fmt}", *(["-Gdpi=110"] if fmt == "png" else [])],
            input=dot_text.encode("utf-8"),
            capture_output=True,
            timeout=120,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CompileError(f"graphviz 'dot' failed: {exc}") from exc
    if proc.returncode != 0 or not proc.stdout:
        msg = proc.stderr.decode("utf-8", "replace").strip() or f"exit code {proc.returncode}"
        raise CompileError(f"graphviz 'dot' failed: {msg}")
    return proc.stdout

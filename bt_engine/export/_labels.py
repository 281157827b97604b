"""The one place that decides how a node is named on screen: the paper's symbol for its
family, what it is, and its parameter — shared by every exporter so that DOT, Groot2,
ASCII and JSON all say the same thing about a node."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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

__all__ = ["LABELS", "Label", "STATUS_COLORS", "label", "note", "plain", "recovery_links", "recovery_text"]

# Unicode → ASCII, for plain terminals; δ is dropped ("δF" reads "F").
_ASCII = str.maketrans({
    "→": "->", "⇉": "=>", "◇": "<>", "▭": "[]", "○": "()", "¬": "!", "∧": "&", "∨": "|",
    "θ": "theta", "δ": "", "≤": "<=", "≥": ">=", "Ψ": "Psi", "ψ": "psi", "—": "-", "•": "*",
    "↺": "(R)", "×": "x", "⇐": "<=",
})

STATUS_COLORS = {"SUCCESS": "#a8e6a1", "FAILURE": "#f4a3a3", "RUNNING": "#ffd27a", "IDLE": "#ffffff"}
"""Fill colour per last status: green, red, amber, white."""


def plain(text: str) -> str:
    """``text`` in ASCII only: the paper's symbols spelt out, anything else left as ``?``."""
    return text.translate(_ASCII).encode("ascii", "replace").decode("ascii")


@dataclass(frozen=True, slots=True)
class Label:
    """What a node shows: its family's symbol, what it is (``head``) and its parameter (``body``)."""

    symbol: str
    head: str
    body: str = ""
    joiner: str = "  "

    @property
    def text(self) -> str:
        """Head and body on one line, without the symbol: ``δF  θ = 1``, ``GC: ¬Fire``."""
        return f"{self.head}{self.joiner}{self.body}" if self.body else self.head

    @property
    def line(self) -> str:
        """Symbol, head and body on one line: ``◇ δF  θ = 1``."""
        return f"{self.symbol} {self.text}"


# The paper's Table 1: → sequence, ⇉ parallel, ? selector, ◇ decorator, ▭ action, ○ condition.
LABELS: KindTable[Callable[[Node], tuple[str, str, str, str]]] = KindTable("label")
"""Node class → its label's parts: (symbol, head, body, joiner)."""


def _composite(symbol: str) -> Callable[[Node], tuple[str, str, str, str]]:
    return lambda node: (symbol, node.name, "", "  ")


LABELS.add(_composite("→"), Sequence, StickySequence)
LABELS.add(_composite("⇉"), Parallel, StickyParallel)
LABELS.add(_composite("?"), Selector, StickySelector)


@LABELS.register(MissionDecorator)
def _mission(node: MissionDecorator) -> tuple[str, str, str, str]:
    return "◇", "δMission", f"time limit {node.time_limit}", "  "


@LABELS.register(FinallyDecorator, SoundFinally)
def _finally(node: FinallyDecorator) -> tuple[str, str, str, str]:
    return "◇", "δF", f"θ = {node.theta}", "  "


@LABELS.register(RecoverFinally)
def _recover_finally(node: RecoverFinally) -> tuple[str, str, str, str]:
    return "◇", "δF↺", f"θ = {node.theta}", "  "


@LABELS.register(TaskDecorator, SoundTask, RecoverTask)
def _task(node: TaskDecorator) -> tuple[str, str, str, str]:
    return "◇", "δPPATask", node.name, "  "


@LABELS.register(PreconditionMemory)
def _precondition(node: PreconditionMemory) -> tuple[str, str, str, str]:
    return "◇", "δF PrC", "", "  "


@LABELS.register(LateGuard)
def _late_guard(node: LateGuard) -> tuple[str, str, str, str]:
    return "◇", "δLateGuard", node.name, "  "


@LABELS.register(MonitorDecorator)
def _monitor(node: MonitorDecorator) -> tuple[str, str, str, str]:
    n = len(node.unkept)
    why = f" for {n} subformula{'s' if n != 1 else ''} the tree cannot keep" if n else ""
    return "◇", "δMonitor", f"Ψ checked at run time{why}", "  "


@LABELS.register(Action)
def _action(node: Action) -> tuple[str, str, str, str]:
    return "▭", node.name, f"T_TaskMax = {node.t_max}", "  "


@LABELS.register(Condition)
def _condition(node: Condition) -> tuple[str, str, str, str]:
    role, sep, _ = node.name.partition(": ")
    text = node.text or node.name
    return ("○", role, text, ": ") if sep else ("○", text, "", "  ")


def label(node: Node, unicode: bool = True) -> Label:
    """The label of ``node``; with ``unicode=False`` every part is plain ASCII."""
    symbol, head, body, joiner = LABELS.of(node)(node)
    lab = Label(symbol, head, body, joiner)
    if unicode:
        return lab
    return Label(plain(lab.symbol), plain(lab.head), plain(lab.body), lab.joiner)


def recovery_links(node: Node) -> list[tuple[Node, list[str]]]:
    """``recover`` construction: the earlier tasks this task may have redone, each with the
    needed conditions (infix) it provides; empty for every other node."""
    from ..printer import to_infix

    out: dict[int, tuple[Node, list[str]]] = {}
    for cond, task in getattr(node, "links", ()):
        out.setdefault(id(task), (task, []))[1].append(to_infix(cond))
    return list(out.values())


def recovery_text(node: Node) -> str:
    """The static recovery links of a task as one phrase (``↺ KeyStacked ⇐ psi_key``), or ``""``."""
    links = recovery_links(node)
    return "↺ " + "; ".join(f"{', '.join(conds)} ⇐ {task.name}" for task, conds in links) if links else ""


def note(node: Node, notes: dict[str, str] | None = None) -> str:
    """What ``node`` is doing beyond its status (a recovery under way): from ``notes``
    (node id → text, as ``bt/status`` carries them) when given, else from the node."""
    if notes is not None:
        return notes.get(node.id, "")
    return getattr(node, "note", "") or ""

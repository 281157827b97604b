"""The one place that decides how a node is named on screen: the paper's symbol for its
family, what it is, and its parameter — shared by every exporter so that DOT, Groot2,
ASCII and JSON all say the same thing about a node."""

from __future__ import annotations

from dataclasses import dataclass

from ..nodes import Node

__all__ = ["Label", "STATUS_COLORS", "label", "note", "plain", "recovery_links", "recovery_text"]

# The paper's Table 1: → sequence, ⇉ parallel, ? selector, ◇ decorator, ▭ action, ○ condition.
_SYMBOLS = {
    "sequence": "→",
    "parallel": "⇉",
    "selector": "?",
    "mission": "◇",
    "finally": "◇",
    "task": "◇",
    "precondition": "◇",
    "late_guard": "◇",
    "monitor": "◇",
    "action": "▭",
    "condition": "○",
}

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


def _parts(node: Node) -> tuple[str, str, str]:
    kind = node.kind
    if kind == "mission":
        return "δMission", f"time limit {node.time_limit}", "  "  # type: ignore[attr-defined]
    if kind == "finally":
        return "δF↺" if getattr(node, "recover", False) else "δF", f"θ = {node.theta}", "  "  # type: ignore[attr-defined]
    if kind == "task":
        return "δPPATask", node.name, "  "
    if kind == "precondition":
        return "δF PrC", "", "  "
    if kind == "late_guard":
        return "δLateGuard", node.name, "  "
    if kind == "monitor":
        n = len(getattr(node, "unkept", ()))
        why = f" for {n} subformula{'s' if n != 1 else ''} the tree cannot keep" if n else ""
        return "δMonitor", f"Ψ checked at run time{why}", "  "
    if kind == "action":
        return node.name, f"T_TaskMax = {node.t_max}", "  "  # type: ignore[attr-defined]
    if kind == "condition":
        role, sep, _ = node.name.partition(": ")
        text = getattr(node, "text", "") or node.name
        return (role, text, ": ") if sep else (text, "", "  ")
    return node.name, "", "  "


def label(node: Node, unicode: bool = True) -> Label:
    """The label of ``node``; with ``unicode=False`` every part is plain ASCII."""
    head, body, joiner = _parts(node)
    lab = Label(_SYMBOLS.get(node.kind, "•"), head, body, joiner)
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

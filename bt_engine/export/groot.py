"""BehaviorTree.CPP v4 XML that Groot2 opens: σ/λ/π as the built-in ReactiveSequence,
ReactiveFallback and Parallel, every ltlfbt decorator and leaf as a custom node type
declared with its ports in ``<TreeNodesModel>``.

Each element carries the ltlfbt node id in ``_ltlfbt_id``: BT.CPP 4 treats an attribute
starting with a letter as a port and refuses it on a built-in node, but keeps one starting
with ``_`` as a plain attribute (``_uid`` itself is reserved).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

from ..nodes import Node
from ..tree import BehaviorTree
from ._labels import label

__all__ = ["ID_ATTRIBUTE", "to_groot"]

ID_ATTRIBUTE = "_ltlfbt_id"

Port = tuple[str, str, str]  # name, C++ type, description

# Custom node types: kind → (XML tag, ID, ports). Actions get one type per action name.
_CUSTOM: dict[str, tuple[str, str, tuple[Port, ...]]] = {
    "mission": ("Decorator", "MissionDecorator", (("time_limit", "unsigned int", "δMission: FAILURE once this many ticks have passed"),)),
    "finally": ("Decorator", "FinallyDecorator", (("theta", "unsigned int", "δF: max-reset-threshold θ, resets of the child before FAILURE"),)),
    "task": ("Decorator", "TaskDecorator", (("task", "std::string", "δPPATask: the PPA task this subtree implements"),)),
    "precondition": ("Decorator", "PreconditionMemory", ()),
    "late_guard": ("Decorator", "LateGuard", (("task", "std::string", "the task whose holding constraint is required when its postcondition is reached late"),)),
    "condition": ("Condition", "Condition", (("expr", "std::string", "κ: propositional formula over the state"),)),
    "action": ("Action", "", (
        ("t_task_max", "unsigned int", "α: T_TaskMax, ticks allowed to reach the postcondition"),
        ("postcondition", "std::string", "the formula that makes the action succeed"),
    )),
}


def _ports(node: Node) -> dict[str, str]:
    """The port values of a custom node, in the order its model declares them."""
    kind = node.kind
    if kind == "mission":
        return {"time_limit": str(node.time_limit)}  # type: ignore[attr-defined]
    if kind == "finally":
        return {"theta": str(node.theta)}  # type: ignore[attr-defined]
    if kind == "task":
        return {"task": node.name}
    if kind == "late_guard":
        task = getattr(node, "task", None)
        return {"task": task.name if task is not None else ""}
    if kind == "condition":
        return {"expr": getattr(node, "text", node.name)}
    if kind == "action":
        return {"t_task_max": str(node.t_max), "postcondition": getattr(node, "post_text", "")}  # type: ignore[attr-defined]
    return {}


def _identifier(name: str) -> str:
    """A tree or node type ID BT.CPP accepts: letters, digits, ``_`` and ``-``, never ``root``."""
    tid = re.sub(r"[^A-Za-z0-9_-]", "_", name) or "Mission"
    return f"{tid}_mission" if tid.lower() == "root" else tid


_BUILTIN = {"sequence": "ReactiveSequence", "selector": "ReactiveFallback", "parallel": "Parallel"}


def _model_of(node: Node) -> tuple[str, str, tuple[Port, ...]] | None:
    """(tag, ID, ports) of ``node``'s custom type; None for a built-in control node."""
    kind = node.kind
    if kind in _BUILTIN:
        return None
    if kind in _CUSTOM:
        tag, type_id, ports = _CUSTOM[kind]
        return tag, type_id or _identifier(node.name), ports
    tag = "Action" if not node.children else "Decorator" if len(node.children) == 1 else "Control"
    return tag, type(node).__name__, ()


def _element(node: Node, parent: ET.Element, models: dict[tuple[str, str], tuple[Port, ...]]) -> None:
    """Append ``node`` (and its subtree) under ``parent``; record the custom types used."""
    model = _model_of(node)
    if model is None:
        tag = _BUILTIN[node.kind]
        attrs = {"name": label(node).text}
        if tag == "Parallel":
            attrs |= {"success_count": str(len(node.children)), "failure_count": "1"}
    else:
        tag, type_id, ports = model
        models.setdefault((tag, type_id), ports)
        attrs = {"ID": type_id, "name": label(node).text, **_ports(node)}
    attrs[ID_ATTRIBUTE] = node.id
    el = ET.SubElement(parent, tag, attrs)
    for c in node.children:
        _element(c, el, models)


def to_groot(tree: BehaviorTree) -> str:
    """``tree`` as BehaviorTree.CPP v4 XML with a ``<TreeNodesModel>`` for Groot2."""
    tid = _identifier(getattr(tree.mission, "name", "") or "Mission")
    root = ET.Element("root", {"BTCPP_format": "4", "main_tree_to_execute": tid})
    root.append(ET.Comment(f" ltlfbt: mission {tid}, {tree.construction} construction, {len(tree.nodes)} nodes "))
    bt_el = ET.SubElement(root, "BehaviorTree", {"ID": tid})
    models: dict[tuple[str, str], tuple[Port, ...]] = {}
    _element(tree.root, bt_el, models)
    model_el = ET.SubElement(root, "TreeNodesModel")
    for (tag, type_id), ports in models.items():
        m = ET.SubElement(model_el, tag, {"ID": type_id})
        for name, ctype, descr in ports:
            ET.SubElement(m, "input_port", {"name": name, "type": ctype}).text = descr
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"

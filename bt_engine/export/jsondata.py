"""The tree as plain JSON-ready data — every node with its id, kind, label, parameters and
last status — enough to draw or inspect it in another program. In the ``recover``
construction a task lists the earlier tasks it may have redone (``recovery``), a δF says
whether and why it re-opened or waits (``recover``), and the tree carries its log of
re-openings (``recovery``)."""

from __future__ import annotations

from typing import Any

from ..nodes import Node
from ..printer import to_prefix
from ..tree import BehaviorTree
from ._labels import label, note, recovery_links

__all__ = ["FORMAT_VERSION", "to_json"]

FORMAT_VERSION = 1


def _fields(node: Node) -> dict[str, Any]:
    """The kind-specific fields of ``node``."""
    kind = node.kind
    if kind == "mission":
        return {"time_limit": node.time_limit}  # type: ignore[attr-defined]
    if kind == "finally":
        out: dict[str, Any] = {"theta": node.theta}  # type: ignore[attr-defined]
        if getattr(node, "recover", False):
            out["recover"] = {"reopens": node.reopens, "reopened_for": node.reopened_for or None,  # type: ignore[attr-defined]
                              "waiting_for": [f.id for f in node.waiting], "note": note(node) or None}  # type: ignore[attr-defined]
        return out
    if kind == "task":
        links = recovery_links(node)
        if links:
            return {"task": node.name, "recovery": [
                {"task": task.name, "id": task.id, "conditions": conds} for task, conds in links]}
        return {"task": node.name}
    if kind == "late_guard":
        task = getattr(node, "task", None)
        return {"task": task.name if task is not None else None}
    if kind == "action":
        return {"t_task_max": node.t_max, "postcondition": getattr(node, "post_text", ""), "task": getattr(node, "task_name", "")}  # type: ignore[attr-defined]
    if kind == "condition":
        return {"text": getattr(node, "text", node.name)}
    if kind == "monitor":
        v = getattr(node, "verdict", None)
        return {
            "formula": to_prefix(node.formula),  # type: ignore[attr-defined]
            "unkept": [{"subformula": to_prefix(u.formula), "rule": u.rule, "why": u.why}
                       for u in getattr(node, "unkept", ())],
            "verdict": None if v is None else {"satisfied": v.satisfied, "final": v.final, "steps": v.steps},
        }
    return {}


def _node(node: Node) -> dict[str, Any]:
    lab = label(node)
    return {
        "id": node.id,
        "kind": node.kind,
        "name": node.name,
        "label": lab.text,
        "symbol": lab.symbol,
        "status": node.status.value,
        **_fields(node),
        "children": [_node(c) for c in node.children],
    }


def to_json(tree: BehaviorTree) -> dict[str, Any]:
    """``tree`` as a ``json.dumps``-able dict: mission, construction, prefix formula, nested nodes."""
    mission = tree.mission
    formula = getattr(mission, "formula", None)
    out = {
        "format": "ltlfbt-tree",
        "version": FORMAT_VERSION,
        "mission": getattr(mission, "name", None),
        "construction": tree.construction,
        "formula": to_prefix(formula) if formula is not None else None,
        "nodes": len(tree.nodes),
        "root": _node(tree.root),
    }
    if tree.recovery is not None:
        out["recovery"] = [e.as_dict() for e in tree.recovery.events]
    return out

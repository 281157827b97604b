"""The tree as plain JSON-ready data — every node with its id, kind, label, parameters and
last status — enough to draw or inspect it in another program. In the ``recover``
construction a task lists the earlier tasks it may have redone (``recovery``), a δF says
whether and why it re-opened or waits (``recover``), and the tree carries its log of
re-openings (``recovery``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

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
from ..printer import to_prefix
from ..tree import BehaviorTree
from ._labels import label, note, recovery_links

__all__ = ["FIELDS", "FORMAT_VERSION", "to_json"]

FORMAT_VERSION = 1


FIELDS: KindTable[Callable[[Node], dict[str, Any]]] = KindTable("JSON fields")
"""Node class → the kind-specific fields of its JSON object."""

FIELDS.add(lambda node: {}, Sequence, StickySequence, Parallel, StickyParallel, Selector, StickySelector,
           PreconditionMemory)


@FIELDS.register(MissionDecorator)
def _mission(node: MissionDecorator) -> dict[str, Any]:
    return {"time_limit": node.time_limit}


@FIELDS.register(FinallyDecorator, SoundFinally)
def _finally(node: FinallyDecorator) -> dict[str, Any]:
    return {"theta": node.theta}


@FIELDS.register(RecoverFinally)
def _recover_finally(node: RecoverFinally) -> dict[str, Any]:
    return {"theta": node.theta, "recover": {"reopens": node.reopens, "reopened_for": node.reopened_for or None,
                                             "waiting_for": [f.id for f in node.waiting], "note": note(node) or None}}


@FIELDS.register(TaskDecorator, SoundTask, RecoverTask)
def _task(node: TaskDecorator) -> dict[str, Any]:
    links = recovery_links(node)
    if links:
        return {"task": node.name, "recovery": [
            {"task": task.name, "id": task.id, "conditions": conds} for task, conds in links]}
    return {"task": node.name}


@FIELDS.register(LateGuard)
def _late_guard(node: LateGuard) -> dict[str, Any]:
    return {"task": node.task.name if node.task is not None else None}


@FIELDS.register(Action)
def _action(node: Action) -> dict[str, Any]:
    return {"t_task_max": node.t_max, "postcondition": node.post_text, "task": node.task_name}


@FIELDS.register(Condition)
def _condition(node: Condition) -> dict[str, Any]:
    return {"text": node.text}


@FIELDS.register(MonitorDecorator)
def _monitor(node: MonitorDecorator) -> dict[str, Any]:
    v = node.verdict
    return {
        "formula": to_prefix(node.formula),
        "unkept": [{"subformula": to_prefix(u.formula), "rule": u.rule, "why": u.why} for u in node.unkept],
        "verdict": None if v is None else {"satisfied": v.satisfied, "final": v.final, "steps": v.steps},
    }


def _node(node: Node) -> dict[str, Any]:
    lab = label(node)
    return {
        "id": node.id,
        "kind": node.kind,
        "name": node.name,
        "label": lab.text,
        "symbol": lab.symbol,
        "status": node.status.value,
        **FIELDS.of(node)(node),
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

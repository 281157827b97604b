"""Every node kind has its entry in every table that dispatches on node kinds — the BT.CPP
emitter, the JSON fields, the DOT looks, the labels every text format shares, and the
py_trees mirror — and a kind without one fails loudly in each (bt_engine/kinds.py)."""

from __future__ import annotations

import pytest

import bt_engine as bt
from bt_engine import nodes as N
from bt_engine.export import export, to_btcpp
from bt_engine.export._labels import LABELS
from bt_engine.export.btcpp import MAPPINGS, ExportError
from bt_engine.export.dot import LOOKS
from bt_engine.export.jsondata import FIELDS
from bt_engine.export.text import PANEL
from bt_engine.kinds import KindTable, UnmappedKind, node_classes
from bt_engine.tree import BehaviorTree

from .conftest import MISSIONS, ROOT

EVERY_NODE_CLASS = [
    "Action", "Condition", "FinallyDecorator", "LateGuard", "MissionDecorator", "MonitorDecorator", "Parallel",
    "PreconditionMemory", "RecoverFinally", "RecoverTask", "Selector", "Sequence", "SoundFinally", "SoundTask",
    "StickyParallel", "StickySelector", "StickySequence", "TaskDecorator",
]
"""Written out, so that a new class shows up here as a diff, with the tables it needs."""


def _tables() -> dict[str, KindTable]:
    from bench.pytrees_mirror import MIRRORS

    return {"btcpp": MAPPINGS, "json": FIELDS, "dot": LOOKS, "labels (ascii, dot, json, groot)": LABELS,
            "status panel": PANEL, "py_trees mirror": MIRRORS}


def test_the_node_classes_are_the_listed_ones():
    assert [c.__name__ for c in node_classes()] == EVERY_NODE_CLASS


@pytest.mark.parametrize("cls", node_classes(), ids=lambda c: c.__name__)
def test_every_table_has_an_entry_for_every_node_class(cls):
    pytest.importorskip("py_trees")
    missing = [name for name, table in _tables().items() if cls not in table]
    assert not missing, f"{cls.__name__} has no entry in: {', '.join(missing)}"


def test_no_table_has_an_entry_for_a_class_that_is_not_a_node_kind():
    pytest.importorskip("py_trees")
    kinds = set(node_classes())
    for name, table in _tables().items():
        assert set(table) <= kinds, name


class Unmapped(N.Sequence):
    """A new node kind (a subclass of a mapped one) that no table has an entry for."""

    __slots__ = ()


def _tree_with_unmapped() -> BehaviorTree:
    tree = bt.compile_mission(str(MISSIONS / "c2h.toml"), "paper")
    seq = next(n for n in tree.nodes if type(n) is N.Sequence)
    seq.__class__ = Unmapped
    return tree


@pytest.mark.parametrize("fmt", ["ascii", "dot", "json"])
def test_a_kind_without_entries_fails_loudly_in_each_text_exporter(fmt):
    with pytest.raises(UnmappedKind, match="Unmapped"):
        export(_tree_with_unmapped(), fmt)  # type: ignore[arg-type]


def test_a_kind_without_entries_fails_loudly_in_btcpp_and_the_mirror():
    with pytest.raises(ExportError, match="Unmapped"):
        to_btcpp(_tree_with_unmapped())
    pytest.importorskip("py_trees")
    from bench.pytrees_mirror import mirror

    with pytest.raises(UnmappedKind, match="py_trees mirror"):
        mirror(_tree_with_unmapped())


def test_a_table_refuses_a_second_entry_for_a_class():
    t: KindTable[int] = KindTable("test")
    t.add(1, N.Sequence)
    with pytest.raises(ValueError, match="Sequence"):
        t.add(2, N.Sequence)


def test_the_construction_keywords_pick_the_classes():
    """Hand-built trees: ``sticky=``/``sound=`` pick the class when the node is made."""
    ctx = N.Context()
    c = N.Condition("c", lambda s: True, "c", ctx)
    assert type(N.Sequence("σ", [c], ctx, sticky=True)) is N.StickySequence
    assert type(N.Selector("λ", [c], ctx, True)) is N.StickySelector
    assert type(N.Parallel("π", [c], ctx)) is N.Parallel
    assert type(N.TaskDecorator("T", c, ctx, sound=True)) is N.SoundTask
    assert type(N.FinallyDecorator("F", c, ctx, 1, sound=True)) is N.SoundFinally
    assert type(N.FinallyDecorator("F", c, ctx, 1)) is N.FinallyDecorator


def test_each_construction_builds_its_own_classes():
    names = {c: {type(n).__name__ for n in bt.compile_mission(str(MISSIONS / "keydoor.toml"), c).nodes}
             for c in ("paper", "sound", "recover")}
    assert {"TaskDecorator", "FinallyDecorator"} <= names["paper"]
    assert not names["paper"] & {"SoundTask", "SoundFinally", "LateGuard", "StickySequence"}
    assert {"SoundTask", "SoundFinally", "LateGuard"} <= names["sound"]
    assert {"RecoverTask", "RecoverFinally"} <= names["recover"]


def test_the_builder_hands_recover_tasks_their_named_parts():
    tree = bt.compile_mission(str(MISSIONS / "keydoor.toml"), "recover")
    for task in tree.tasks:
        p = task.ppa
        assert p.root is task.children[0] and p.action.kind == "action" and p.memory.children[0] is p.precondition
        assert p.late_guard is not None and p.late_guard.task is task
    with pytest.raises(bt.CompileError, match="PPA"):
        from bt_engine.recover import RecoverTask

        RecoverTask("T", tree.tasks[0].children[0], tree.ctx)


def _architecture_example() -> str:
    """The worked example of docs/architecture.md § Adding a node kind (its Python block)."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## Adding a node kind", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_the_worked_example_of_adding_a_node_kind_works():
    """The docs' δNot, put over a PoC of a compiled tree: every exporter writes it and its
    BT.CPP export and py_trees mirror tick as it does, node for node."""
    pytest.importorskip("py_trees")
    pytest.importorskip("behaviortreepy")
    import random

    from bench.pytrees_mirror import MIRRORS
    from bench.tick import compare, mirror

    from .btcpp_diff import replay

    ns: dict = {"__name__": "architecture_example"}
    exec(compile(_architecture_example(), "docs/architecture.md", "exec"), ns)  # noqa: S102 - the docs' own code
    Not = ns["Not"]
    try:
        tree = bt.compile_mission(str(MISSIONS / "c2h.toml"), "paper")
        for task in tree.tasks:
            post = task.ppa.post_branch
            post.children = tuple(Not("not PoC", c, tree.ctx) if c is task.ppa.postcondition else c for c in post.children)
        tree = BehaviorTree(tree.root, tree.ctx, tree.mission, tree.construction)
        assert sum(type(n) is Not for n in tree.nodes) == len(tree.tasks)
        assert "◇ δNot" in export(tree, "ascii") and '"kind": "not"' in export(tree, "json")
        assert "δNot" in export(tree, "dot")
        rng = random.Random(3)
        ex = to_btcpp(tree)
        ticks = 0
        for _ in range(40):
            bias = {p: rng.choice((0.05, 0.5, 0.95)) for p in ex.propositions}
            states = [{p: rng.random() < bias[p] for p in ex.propositions} for _ in range(40)]
            tree.reset()
            out = replay(tree, states, ex)
            assert out.mismatch is None
            ticks += out.ticks
            root, env, reset = mirror(tree)
            assert compare(tree, root, env, reset, states)[1:] == (0, 0)
        assert ticks > 60  # not only first ticks
    finally:
        for table in (*_tables().values(), MIRRORS):
            table.entries.pop(Not, None)

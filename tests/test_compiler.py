"""Mission → tree: structure, ids, trace recording, and the two constructions."""

from __future__ import annotations

import io
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bt_engine as bt
from bt_engine.formula import And, Atom, Const, Finally, Globally, Next, Not, Or, Until, subformulas
from bt_engine.printer import to_infix, to_prefix
from bt_engine.traceio import read_trace

from .conftest import MISSIONS, formulas


def kinds(node) -> list:
    return [node.kind, [kinds(c) for c in node.children]] if node.children else [node.kind]


def test_operators_map_to_the_paper_nodes():
    """∨ → selector, ∧ → parallel, U → sequence, F → δF, root δMission, leaves δPPATask."""
    t = "(∨ (∧ true g{i}) (∧ (∧ true true) (U true (∧ Action_{i} true))))"
    tree = bt.compile_mission(f"∨ (∧ (U F {t.format(i=0)} F {t.format(i=1)}) F {t.format(i=2)}) {t.format(i=3)}")
    r = tree.root
    assert r.kind == "mission"
    sel = r.children[0]
    assert sel.kind == "selector"
    par, task3 = sel.children
    assert par.kind == "parallel" and task3.kind == "task"
    seq, f2 = par.children
    assert seq.kind == "sequence" and f2.kind == "finally"
    assert [c.kind for c in seq.children] == ["finally", "finally"]


def test_task_subtree_shape_paper():
    """The paper construction's task is δPPATask over ?(⇉(GC,PoC), ⇉(⇉(GC, δF PrC), →(TC, ⇉(α, HC))))."""
    tree = bt.compile_mission(MISSIONS / "keydoor.toml", "paper")
    task = tree.tasks[0]
    assert kinds(task) == ["task", [["selector", [
        ["parallel", [["condition"], ["condition"]]],
        ["parallel", [["parallel", [["condition"], ["precondition", [["condition"]]]]],
                      ["sequence", [["condition"], ["parallel", [["action"], ["condition"]]]]]]],
    ]]]]


def test_sound_task_adds_the_late_guard():
    """The sound construction adds the late guard (over HC) to the postcondition branch."""
    tree = bt.compile_mission(MISSIONS / "keydoor.toml")
    post = tree.tasks[0].children[0].children[0]
    assert [c.kind for c in post.children] == ["condition", "condition", "late_guard"]


def test_node_ids_are_stable_paths():
    """Ids are child-index paths and the same for every compile of a mission."""
    a = bt.compile_mission(MISSIONS / "keydoor.toml")
    b = bt.compile_mission(MISSIONS / "keydoor.toml")
    assert [n.id for n in a.nodes] == [n.id for n in b.nodes]
    assert a.nodes[0].id == "0" and a.nodes[1].id == "0.0"
    assert len(set(n.id for n in a.nodes)) == len(a.nodes)


def test_action_time_limits_come_from_the_mission():
    """T_TaskMax per action: the task's own value, else the mission default."""
    m = bt.load_mission(MISSIONS / "c2h.toml", t_task_max=7)
    tree = bt.compile_mission(m)
    assert {a.name: a.t_max for a in tree.actions} == {"Action_Cheese": 7, "Action_Home": 7}


def test_c2h_run_cheese_then_home():
    """The C2H tree runs the cheese action, then the home action, then succeeds."""
    tree = bt.compile_mission(MISSIONS / "c2h.toml")
    assert tree.tick({}) is bt.Status.RUNNING
    assert tree.actions[0].status is bt.Status.RUNNING  # looking for the cheese
    assert tree.actions[1].status is bt.Status.IDLE
    assert tree.tick({"Cheese": True}) is bt.Status.RUNNING
    assert tree.actions[1].status is bt.Status.RUNNING  # going home
    assert tree.tick({"Cheese": True, "Home": True}) is bt.Status.SUCCESS
    assert tree.done and tree.tick({}) is bt.Status.SUCCESS  # halted


def test_c2h_fire_fails_the_mission():
    """Stepping into the fire breaks the global constraint; with θ = 0 the mission fails."""
    tree = bt.compile_mission(bt.load_mission(MISSIONS / "c2h.toml", theta=0))
    tree.tick({})
    assert tree.tick({"Fire": True}) is bt.Status.FAILURE


def test_trace_recording_in_memory_and_jsonl():
    """Each tick's state, with Action_X ⇔ PoC, is kept and written as a flushed JSON line."""
    tree = bt.compile_mission(MISSIONS / "c2h.toml")
    sink = io.StringIO()
    tree.record(sink)
    states = [{"Cheese": False}, {"Cheese": True}, {"Cheese": True, "Home": True}]
    tree.run(states)
    assert tree.trace[1]["Action_Cheese"] is True and tree.trace[0]["Action_Cheese"] is False
    lines = sink.getvalue().splitlines()
    assert len(lines) == 3 and json.loads(lines[-1])["@status"] == "SUCCESS"
    back = read_trace(io.StringIO(sink.getvalue()))
    assert bt.holds(tree.mission.formula, back)


def test_sound_refuses_until_with_a_bare_right_task_without_the_monitor():
    """U L (task): with monitor="never" the sound construction refuses it (the paper one builds it)."""
    t = "(∨ (∧ true g{i}) (∧ (∧ true p) (U true (∧ Action_{i} true))))"
    text = f"U {t.format(i=0)} {t.format(i=1)}"
    with pytest.raises(bt.MissionGrammarError) as info:
        bt.compile_mission(text, monitor="never")
    assert info.value.rule == "M6/sound" and "F (" in info.value.hint
    assert len(bt.compile_mission(text, "paper")) > 0


def test_sound_keeps_until_with_a_bare_right_task_by_a_monitor():
    """By default U L (task) compiles, with a δMonitor under the root naming the U it keeps."""
    from bt_engine.guard import MonitorDecorator

    t = "(∨ (∧ true g{i}) (∧ (∧ true p) (U true (∧ Action_{i} true))))"
    text = f"U {t.format(i=0)} {t.format(i=1)}"
    tree = bt.compile_mission(text)
    mon = tree.root.children[0]
    assert isinstance(mon, MonitorDecorator) and [u.rule for u in mon.unkept] == ["M6/sound"]
    assert mon.unkept[0].formula == tree.mission.formula
    assert not any(isinstance(n, MonitorDecorator) for n in bt.compile_mission(text, "paper").nodes)
    assert not any(isinstance(n, MonitorDecorator) for n in bt.compile_mission("F " + t.format(i=0)).nodes)


def test_duplicate_action_with_different_postconditions():
    """One action atom cannot stand for two postconditions."""
    t = "(∨ (∧ true {g}) (∧ (∧ true true) (U true (∧ Action_A true))))"
    with pytest.raises(bt.CompileError, match="Action_A"):
        bt.compile_mission(f"U F {t.format(g='x')} F {t.format(g='y')}")


def test_compile_condition():
    """Conditions compile to predicates; missing names are false."""
    fn = bt.compile_condition(bt.parse("¬Fire ∧ (a ∨ b)"))
    assert fn({"a": True}) and not fn({"a": True, "Fire": True}) and not fn({})


def test_mission_file_errors_have_file_positions(tmp_path):
    """A parse error inside a task formula points at its line in the TOML file."""
    p = tmp_path / "bad.toml"
    p.write_text('formula = "F t"\n\n[tasks.t]\nformula = "∨ (∧ a b) (∧ (∧ a c) (U d ∧ Action_T))"\n', encoding="utf-8")
    with pytest.raises(bt.ParseError) as info:
        bt.load_mission(p)
    assert info.value.origin == str(p) and info.value.line == 4


@pytest.mark.parametrize("content,fragment", [
    ("formula = ", "not valid TOML"),
    ('formula = "F t"\nbogus = 1\n', "unknown key"),
    ("name = 'x'\n", "needs a 'formula'"),
    ('formula = "F t"\ntheta = -1\n[tasks.t]\nformula = "∨ (∧ a b) (∧ (∧ a c) (U d (∧ Action_T e)))"\n', "'theta'"),
    ('formula = "F t"\n[tasks.t]\nformula = 3\n', "needs a 'formula' string"),
])
def test_mission_file_errors(tmp_path, content, fragment):
    """Malformed mission files give MissionFileError with a clear message."""
    p = tmp_path / "m.toml"
    p.write_text(content, encoding="utf-8")
    with pytest.raises(bt.MissionFileError, match=fragment):
        bt.load_mission(p)


def test_shipped_missions_load_with_their_notes():
    """Both paper missions load; the ψHome fix is written down."""
    c2h = bt.load_mission(MISSIONS / "c2h.toml")
    assert "¬NotFire" in c2h.notes and "one operand" in c2h.notes
    assert bt.to_prefix(c2h.formula.right) == bt.to_prefix(bt.Finally(c2h.definitions["psi_home"]))
    kd = bt.load_mission(MISSIONS / "keydoor.toml")
    assert kd.theta == 1 and len(kd.tasks) == 3


def test_a_thousand_task_chain_compiles_ticks_and_checks():
    """Deep missions (a left-deep ∧ of 1000 tasks) work end to end: no RecursionError."""
    import random

    from bt_engine.fuzz import random_task

    rng = random.Random(1)
    n = 1000
    defs = "".join(f"T{i} := {bt.to_prefix(random_task(rng, i))};\n" for i in range(n))
    f = "F T0"
    for i in range(1, n):
        f = f"∧ ({f}) (F T{i})"
    tree = bt.compile_mission(defs + f)
    assert len(tree.tasks) == n
    assert tree.tick({}) is bt.Status.RUNNING
    assert not bt.holds(tree.mission.formula, [{}] * 5)
    text = bt.to_prefix(tree.mission.formula)
    assert bt.to_prefix(bt.parse(text)) == text


_STATE_VALUES = st.sampled_from([True, False, 0, 1, 2, None, ""])


@settings(max_examples=300, deadline=None)
@given(formulas(names=["a", "b", "c"]).filter(lambda f: not any(
    isinstance(g, (Next, Finally, Globally, Until)) for g in subformulas(f))),
    st.lists(st.fixed_dictionaries({}, optional={n: _STATE_VALUES for n in "abc"}), min_size=1, max_size=6))
def test_tree_predicates_equal_compile_condition(f, states):
    """The closures the compiler builds for conditions return exactly what the generated
    reference (compile_condition's eval'd source) returns — the value, not only its truth —
    on states with missing names and non-bool values."""
    from bt_engine.compiler import _Predicates

    fast, ref = _Predicates()(f), bt.compile_condition(f)
    for s in states:
        assert fast(s) is ref(s) or fast(s) == ref(s) and type(fast(s)) is type(ref(s))


def test_compiled_tree_uses_the_conditions_it_shows():
    """Each condition node's function agrees with its printed formula, and the labels
    (printed on first read) are the infix text of the task's condition."""
    m = bt.load_mission(MISSIONS / "keydoor.toml")
    tree = bt.compile_mission(m)
    conds = [n for n in tree.nodes if n.kind == "condition"]
    props = m.propositions
    for n in conds:
        ref = bt.compile_condition(bt.parse(n.text))
        for bits in range(1 << min(len(props), 6)):
            s = {p: bool(bits >> i & 1) for i, p in enumerate(props[:6])}
            assert bool(n.fn(s)) == bool(ref(s))
        assert n.name == f"{n.role}: {n.text}"
    task = m.tasks[0]
    assert [n.name for n in tree.tasks[0].walk() if n.kind == "condition"][:2] == [
        f"GC: {to_infix(task.global_post)}", f"PoC: {to_infix(task.postcondition)}"]
    assert tree.actions[0].post_text == to_infix(task.postcondition)


def test_deep_condition_compiles():
    """A condition nested thousands deep still compiles to a closure (no eval, no recursion error)."""
    f = Atom("a")
    for i in range(3000):
        f = And(f, Not(Atom(f"b{i % 3}"))) if i % 2 else Or(Atom("c"), f)
    task = Or(And(Const(True), f), And(And(Const(True), Const(True)), Until(Const(True), And(Atom("Action_X"), Const(True)))))
    tree = bt.compile_mission(bt.load_mission(to_prefix(Finally(task))))
    poc = tree.tasks[0].walk()[4]  # δPPATask, PPA, postcondition, GC, PoC
    assert poc.kind == "condition" and to_prefix(poc.formula) == to_prefix(f)
    for s in ({}, {"a": True}, {"c": True}, {"a": True, "b1": True}, {"a": True, "b0": True, "b2": True}):
        tree.reset()
        tree.tick(s)  # the postcondition branch is ticked first
        assert (poc.status is bt.Status.SUCCESS) == bt.holds(f, [s])

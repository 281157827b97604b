"""PPA task and mission grammar recognition, and the errors for formulas outside them."""

from __future__ import annotations

import pytest

import bt_engine as bt
from bt_engine.grammar import MAnd, MFinally, MOr, MTask, MUntil, floating

from .conftest import MISSIONS

REDUCED = "∨ (∧ NoErr KeyStacked)(∧ (∧ NoErr IsKeyDoor) (U VisibleKeyDoor ∧ Action_KeyStacked NoErr))"
GENERAL = "∨ (∧ (G gc) poc) (∧ (∧ (G gc) (F prc)) (U tc (∧ Action_X (G hc))))"


def T(i: int, pre: str = "true") -> str:
    return f"(∨ (∧ true g{i}) (∧ (∧ true {pre}) (U true (∧ Action_{i} true))))"


def test_reduced_form_task():
    """The paper's ψKey is a reduced-form task with its conditions in place."""
    t = bt.recognise_task(bt.parse(REDUCED), "key")
    assert t.action == "Action_KeyStacked"
    assert bt.to_prefix(t.postcondition) == "KeyStacked"
    assert bt.to_prefix(t.precondition) == "IsKeyDoor"
    assert bt.to_prefix(t.task_constraint) == "VisibleKeyDoor"
    assert bt.to_prefix(t.holding) == "NoErr" and not t.general_form


def test_general_form_task():
    """Eq. (PPATask) with G GC, F PrC and G HC written out."""
    t = bt.recognise_task(bt.parse(GENERAL))
    assert t.g_global and t.f_precondition and t.g_holding
    assert t.name == "X"


def test_propositional_conditions_allowed():
    """Conditions may be any propositional formula."""
    t = bt.recognise_task(bt.parse("∨ (∧ (∧ a ¬b) (∨ c d)) (∧ (∧ (∧ a ¬b) c) (U (∨ a b) (∧ Action_Y ¬d)))"))
    assert bt.to_infix(t.postcondition) == "c ∨ d"


@pytest.mark.parametrize("text,fragment", [
    ("∧ a b", "starts with ∨"),
    ("∨ a (∧ (∧ gc pre) (U tc (∧ Action_X hc)))", "postcondition branch must be ∧ GC PoC"),
    ("∨ (∧ gc poc) (∧ gc (U tc (∧ Action_X hc)))", "action branch"),
    ("∨ (∧ gc poc) (∧ (∧ gc pre) (∧ tc Action_X))", "action part must be U TC"),
    ("∨ (∧ gc poc) (∧ (∧ gc pre) (U tc Action_X))", "after U TC comes ∧ Action HC"),
    ("∨ (∧ gc poc) (∧ (∧ gc pre) (U tc (∧ ¬Action_X hc)))", "action must be an atom"),
    ("∨ (∧ gc (F poc)) (∧ (∧ gc pre) (U tc (∧ Action_X hc)))", "postcondition must be propositional"),
    ("∨ (∧ (G gc) poc) (∧ (∧ gc pre) (U tc (∧ Action_X hc)))", "G on the global constraint in both"),
    ("∨ (∧ gc poc) (∧ (∧ gc pre) (U (X tc) (∧ Action_X hc)))", "task constraint must be propositional"),
])
def test_task_shape_errors(text, fragment):
    """Every departure from Eq. (PPATask) is named."""
    with pytest.raises(bt.MissionGrammarError) as info:
        bt.recognise_task(bt.parse(text))
    assert fragment in info.value.message and info.value.rule == "PPATask"


def test_mission_productions_build_the_expression_tree():
    """M2, M4, M6, M7, M8 map to MOr, MAnd, MUntil, MFinally, MTask."""
    m = bt.load_mission(f"∨ (∧ (U F {T(0)} F {T(1)}) F {T(2)}) {T(3)}")
    e = m.expr
    assert isinstance(e, MOr) and isinstance(e.right, MTask)
    assert isinstance(e.left, MAnd) and isinstance(e.left.left, MUntil) and isinstance(e.left.right, MFinally)
    assert [t.action for t in m.tasks] == ["Action_0", "Action_1", "Action_2", "Action_3"]


def test_keydoor_mission_uses_until_right_nesting():
    """Ψ^KD nests U on the right of U (the documented extension)."""
    m = bt.load_mission(MISSIONS / "keydoor.toml")
    assert isinstance(m.expr, MUntil) and isinstance(m.expr.right, MUntil)
    assert [t.name for t in m.tasks] == ["psi_key", "psi_door", "psi_prize"]


def test_floating():
    """F floats; tasks do not; U floats with its right side."""
    m = bt.load_mission(f"U {T(0)} F {T(1)}")
    assert floating(m.expr) and not floating(m.expr.left)
    assert not floating(bt.load_mission(f"U F {T(0)} {T(1)}").expr)


@pytest.mark.parametrize("text,rule,fragment", [
    ("a", "M8", "bare proposition"),
    ("¬Fire", "M8", "bare proposition"),
    (f"U F {T(0)} a", "M8", "bare proposition"),
    (f"X {T(0)}", "M7", "X is not part of the mission grammar"),
    (f"G {T(0)}", "M7", "G is not allowed at mission level"),
    (f"F (X {T(0)})", "M7", "X is not part of the mission grammar"),
    (f"∨ F {T(0)} (∨ F {T(1)} F {T(2)})", "M2", "right operand of a mission ∨"),
    (f"∧ (∨ F {T(0)} F {T(1)}) F {T(2)}", "M4", "left operand of a mission ∧"),
    (f"∧ F {T(0)} (∧ F {T(1)} F {T(2)})", "M4", "right operand of a mission ∧"),
    (f"∧ F {T(0)} (∨ F {T(1)} F {T(2)})", "M4", "right operand of a mission ∧"),
    (f"U (∧ F {T(0)} F {T(1)}) F {T(2)}", "M6", "left operand of a mission U"),
    (f"U F {T(0)} (∧ F {T(1)} F {T(2)})", "M6", "right operand of a mission U"),
    (f"U F {T(0)} (∨ F {T(1)} F {T(2)})", "M6", "right operand of a mission U"),
    ("F (∨ (∧ a b) c)", "PPATask", "action branch must be"),
    ("F (∨ a (∧ (∧ b c) (U d (∧ Action_Q e))))", "PPATask", "postcondition branch must be"),
])
def test_mission_grammar_errors_name_rule_and_subformula(text, rule, fragment):
    """A formula outside M1–M8 is refused with the rule and the offending subformula."""
    with pytest.raises(bt.MissionGrammarError) as info:
        bt.load_mission(text)
    e = info.value
    assert e.rule == rule and fragment in e.message
    assert e.subformula and e.span is not None


def test_action_atom_used_as_condition_is_refused():
    """Action atoms only stand in the action position."""
    text = f"U F {T(0)} F (∨ (∧ true g1) (∧ (∧ true Action_0) (U true (∧ Action_1 true))))"
    with pytest.raises(bt.MissionGrammarError, match="action atom Action_0"):
        bt.load_mission(text)


def test_grammar_error_position_points_into_the_text():
    """The error span locates the offending subformula in the source."""
    text = f"U F {T(0)} (X a)"
    with pytest.raises(bt.MissionGrammarError) as info:
        bt.load_mission(text)
    assert info.value.span.column == text.index("X a") + 1

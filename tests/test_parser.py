"""The LTLf parser and printers: both syntaxes, one AST, precise errors."""

from __future__ import annotations

import pytest
from hypothesis import given, settings

import bt_engine as bt
from bt_engine.formula import And, Atom, Const, Finally, Globally, Next, Not, Or, Until
from bt_engine.parser import detect_syntax, parse_document
from bt_engine.printer import to_infix, to_prefix

from .conftest import formulas

a, b, c = Atom("a"), Atom("b"), Atom("c")


def test_paper_prefix_until_of_finallies():
    """`U F (ψ1) F (ψ2)` is U(F ψ1, F ψ2)."""
    assert bt.parse("U F (a) F (b)") == Until(Finally(a), Finally(b))


def test_prefix_operands_need_no_parentheses():
    """The paper's `U True ∧ Action_Cheese ¬Fire` is U(True, ∧(Action_Cheese, ¬Fire))."""
    assert bt.parse("U True ∧ Action_Cheese ¬Fire") == Until(Const(True), And(Atom("Action_Cheese"), Not(Atom("Fire"))))


def test_prefix_adjacent_parenthesised_operands():
    """`∨ (∧ ¬Fire Cheese)(∧ x y)` needs no space between operands."""
    f = bt.parse("∨ (∧ ¬Fire Cheese)(∧ x y)")
    assert f == Or(And(Not(Atom("Fire")), Atom("Cheese")), And(Atom("x"), Atom("y")))


def test_infix_precedence_unary_until_and_or():
    """`!a & b | X c` is (¬a ∧ b) ∨ X c; U binds tighter than ∧."""
    assert bt.parse("!a & b | X c") == Or(And(Not(a), b), Next(c))
    assert bt.parse("a & b U c") == And(a, Until(b, c))
    assert bt.parse("a | b & c") == Or(a, And(b, c))


@pytest.mark.parametrize("text,expected", [
    ("a U b U c", Until(Until(a, b), c)),
    ("a & b & c", And(And(a, b), c)),
    ("a | b | c", Or(Or(a, b), c)),
])
def test_infix_binary_operators_are_left_associative(text, expected):
    """All binary operators associate to the left."""
    assert bt.parse(text) == expected


def test_infix_and_prefix_give_the_same_ast():
    """`(F a) U (F b)` and `U F (a) F (b)` are one formula."""
    assert bt.parse("(F a) U (F b)") == bt.parse("U F (a) F (b)")


@pytest.mark.parametrize("text", ["¬a", "!a", "~a", "not a"])
def test_negation_spellings(text):
    """Every spelling of negation parses to Not."""
    assert bt.parse(text) == Not(a)


@pytest.mark.parametrize("op", ["∧", "&", "&&", "and", "/\\"])
def test_conjunction_spellings(op):
    """Every spelling of ∧, infix and prefix."""
    assert bt.parse(f"a {op} b") == And(a, b)
    assert bt.parse(f"{op} a b") == And(a, b)


@pytest.mark.parametrize("op", ["∨", "|", "||", "or", "\\/"])
def test_disjunction_spellings(op):
    """Every spelling of ∨, infix and prefix."""
    assert bt.parse(f"a {op} b") == Or(a, b)
    assert bt.parse(f"{op} a b") == Or(a, b)


@pytest.mark.parametrize("text,value", [("true", True), ("True", True), ("false", False), ("False", False)])
def test_constants(text, value):
    """true/True/false/False are constants."""
    assert bt.parse(text) == Const(value)


@pytest.mark.parametrize("name", ["Fire", "Xa", "Until_x", "F1", "Gx", "notably", "android", "Truex", "orange"])
def test_identifiers_that_start_like_operators_are_atoms(name):
    """`Fire` is an atom, `F` the operator."""
    assert bt.parse(name) == Atom(name)
    assert bt.parse(f"F {name}") == Finally(Atom(name))
    assert bt.parse(f"F({name})") == Finally(Atom(name))


def test_globally_next_finally_operators():
    """X, F, G are unary operators in both syntaxes."""
    assert bt.parse("G X F a") == Globally(Next(Finally(a)))


def test_definitions_are_expanded_in_order():
    """`name := …` defines a name later text can use."""
    f = bt.parse("psi_a := F a; psi_b := ∧ psi_a b\nU psi_a psi_b")
    assert f == Until(Finally(a), And(Finally(a), b))


def test_definitions_without_semicolons_and_with_comments():
    """Definitions may be separated by newlines only; # starts a comment."""
    f = bt.parse("# the key task\nk := F a\nd := F b  # door\nU k d")
    assert f == Until(Finally(a), Finally(b))


def test_document_keeps_definitions():
    """parse_document returns each definition by name."""
    doc = parse_document("x := a & b; y := x | c")
    assert doc.formula is None
    assert doc.definitions == {"x": And(a, b), "y": Or(And(a, b), c)}


def test_detect_syntax():
    """The first binary operator before any operand means prefix."""
    assert detect_syntax("∧ a b") == "prefix"
    assert detect_syntax("a ∧ b") == "infix"
    assert detect_syntax("¬ (∨ a b)") == "prefix"
    assert detect_syntax("x := ∧ a b; x") == "prefix"


def test_forced_syntax():
    """--prefix/--infix parsing can be forced."""
    with pytest.raises(bt.ParseError):
        bt.parse("a & b", syntax="prefix")
    assert bt.parse("a & b", syntax="infix") == And(a, b)


def test_psi_home_typo_reports_the_one_operand_conjunction():
    """The paper's ψHome has an ∧ with one operand: reported at that ∧."""
    text = "∨ (∧ ¬Fire Home)(∧ (∧ ¬NotFire Cheese) (U True ∧ Action_Home))"
    with pytest.raises(bt.ParseError) as info:
        bt.parse(text)
    e = info.value
    assert "'∧' takes 2 operands but has 1" in e.message
    assert (e.line, e.column) == (1, text.index("∧ Action_Home") + 1)
    assert "^" in str(e) and e.hint


@pytest.mark.parametrize("op,need", [("∧", 2), ("∨", 2), ("U", 2), ("¬", 1), ("X", 1), ("F", 1), ("G", 1)])
def test_prefix_arity_errors_for_every_operator(op, need):
    """Each operator with one operand too few is named with its arity."""
    operands = " ".join(["a"] * (need - 1))
    with pytest.raises(bt.ParseError) as info:
        bt.parse(f"∧ z ({op} {operands})".replace("( ", "("), syntax="prefix")
    assert f"'{op}' takes {need}" in info.value.message
    assert info.value.column == 6


@pytest.mark.parametrize("text", ["a &", "a & & b", "(a | b", "a | b)", "U a", "a U"])
def test_infix_errors_have_positions(text):
    """Malformed infix text gives a ParseError with a line and column."""
    with pytest.raises(bt.ParseError) as info:
        bt.parse(text, syntax="infix")
    assert info.value.line == 1 and info.value.column >= 1


def test_unexpected_character():
    """An unknown character is named with its position."""
    with pytest.raises(bt.ParseError) as info:
        bt.parse("a @ b")
    assert "'@'" in info.value.message and info.value.column == 3


def test_multiline_error_position():
    """Errors on later lines report that line."""
    with pytest.raises(bt.ParseError) as info:
        bt.parse("x := a\ny := ∧ b")
    assert info.value.line == 2


def test_empty_and_definitions_only():
    """An empty text and a text of only definitions are errors for parse()."""
    with pytest.raises(bt.ParseError, match="empty"):
        bt.parse("   ")
    with pytest.raises(bt.ParseError, match="no formula"):
        bt.parse("x := a")


def test_duplicate_definition():
    """Defining a name twice is an error at the second definition."""
    with pytest.raises(bt.ParseError, match="defined twice") as info:
        bt.parse("x := a; x := b; x")
    assert info.value.column == 9


def test_canonical_printers():
    """Prefix output parenthesises binary operands; infix output is minimal."""
    f = bt.parse("U True ∧ Action_Cheese ¬Fire")
    assert to_prefix(f) == "U true (∧ Action_Cheese ¬Fire)"
    assert to_infix(f) == "true U (Action_Cheese ∧ ¬Fire)"
    assert to_infix(bt.parse("(a | b) & c"), ascii_only=True) == "(a | b) & c"


@settings(max_examples=400, deadline=None)
@given(formulas())
def test_round_trip_prefix(f):
    """parse(to_prefix(f)) == f, Unicode and ASCII."""
    assert bt.parse(to_prefix(f)) == f
    assert bt.parse(to_prefix(f, ascii_only=True)) == f


@settings(max_examples=400, deadline=None)
@given(formulas())
def test_round_trip_infix(f):
    """parse(to_infix(f)) == f, Unicode and ASCII."""
    assert bt.parse(to_infix(f)) == f
    assert bt.parse(to_infix(f, ascii_only=True)) == f


@settings(max_examples=400, deadline=None)
@given(formulas())
def test_fast_path_agrees_with_lark(f):
    """The hand-written fast path and the lark grammar build the same formula."""
    from bt_engine._fastparse import fast_parse
    from bt_engine.parser import _PARSERS, _Build

    for text, syntax in ((to_prefix(f), "prefix"), (to_infix(f, ascii_only=True), "infix")):
        fast = fast_parse(text, syntax)
        assert fast is not None
        assert fast[1] == _Build(text, "<t>").transform(_PARSERS[syntax].parse(text))


def test_fast_path_defers_every_error_to_lark():
    """Bad input never comes out of the fast path: lark reports it."""
    from bt_engine._fastparse import fast_parse

    for text in ["∧ a", "a &", "(a", "a @ b", "", "x := a; x := b; x", "a b"]:
        assert fast_parse(text, "prefix") is None or fast_parse(text, "infix") is None


def test_deep_missions_parse():
    """A 3000-deep chain parses (no RecursionError)."""
    text = "a" + " & a" * 3000
    assert isinstance(bt.parse(text), And)

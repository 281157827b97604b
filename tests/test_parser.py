"""The LTLf parser and printers: both syntaxes, one AST, precise errors."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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
    ("a U b U c", Until(a, Until(b, c))),
    ("a & b & c", And(And(a, b), c)),
    ("a | b | c", Or(Or(a, b), c)),
])
def test_infix_chains_group_as_flloat_does(text, expected):
    """∧ and ∨ chains group to the left (associative); a U chain to the right, as flloat's n-ary U."""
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


def _nodes(f):
    """Every node of ``f``, pre-order (iterative)."""
    out, stack = [], [f]
    while stack:
        g = stack.pop()
        out.append(g)
        if isinstance(g, (And, Or, Until)):
            stack += [g.right, g.left]
        elif isinstance(g, (Not, Next, Finally, Globally)):
            stack.append(g.arg)
    return out


def _where(f):
    return [(g.span.start, g.span.end, g.span.line, g.span.column) for g in _nodes(f)]


_LAYOUT = st.lists(st.sampled_from(["", " ", "\n", "  # note\n", "\t"]), min_size=1, max_size=30)


@settings(max_examples=300, deadline=None)
@given(formulas(), _LAYOUT)
def test_fast_path_spans_and_hashes_agree_with_lark(f, layout):
    """The fast path's lazy spans resolve to lark's spans (line, column, offsets) for every
    node, in both syntaxes and with comments and line breaks between tokens; its eagerly
    computed hashes equal the ones computed on demand for lark's nodes."""
    from bt_engine._fastparse import fast_parse
    from bt_engine.parser import _PARSERS, _Build

    for text, syntax in ((to_prefix(f), "prefix"), (to_infix(f, ascii_only=True), "infix")):
        spaced = "".join(ch + (layout[i % len(layout)] if ch in " ()" else "") for i, ch in enumerate(text))
        text = "d := " + spaced + "\n;d"
        fast = fast_parse(text, syntax)
        ref = _Build(text, "<t>").transform(_PARSERS[syntax].parse(text))
        assert fast is not None and fast[1] == ref
        assert _where(fast[1]) == _where(ref)
        assert [hash(g) for g in _nodes(fast[1])] == [hash(g) for g in _nodes(ref)]


_PIECES = ["∨", "||", "|", "\\/", "or", "∧", "&&", "&", "/\\", "and", "¬", "!", "~", "not", "U", "X", "F", "G",
           "true", "TRUE", "⊤", "false", "⊥", ":=", ";", "(", ")", "a", "Fire", "F1", "Xa", "orx", "_u", " ", "\n",
           "#c\n", "# c", "1", "é", "@", "=", ":", "/", "\\", "⊤a", "\u00a0", "\v",
           "->", "<->", "→", "↔", "<", "-", "R", "WX", "last", "End", "tRuE", "faLse"]


@settings(max_examples=500, deadline=None)
@given(st.lists(st.sampled_from(_PIECES), max_size=14))
def test_fast_tokenizer_equals_the_exact_one(pieces):
    """The one-findall tokenizer yields the same tokens, kinds and offsets as the exact
    per-token scanner (the terminals of tokens.lark), and rejects the same texts."""
    from bt_engine._fastparse import _exact_tokens, tokenize

    text = "".join(pieces)
    fast, exact = tokenize(text.replace("⊤", "T").replace("⊥", "B")), _exact_tokens(text.replace("⊤", "T").replace("⊥", "B"))
    assert (fast is None) == (exact is None)
    if fast is not None:
        n = len(fast.vals) - 1
        assert fast.vals == exact.vals and fast.kinds == exact.kinds
        assert [(fast.pos.start(i), fast.pos.end(i)) for i in range(n)] == [(exact.pos.start(i), exact.pos.end(i)) for i in range(n)]


@settings(max_examples=500, deadline=None)
@given(st.lists(st.sampled_from(_PIECES), max_size=14))
def test_fast_path_never_accepts_what_lark_rejects(pieces):
    """On arbitrary token soup the fast path either declines (lark then reports the error)
    or returns exactly what lark builds, definitions included."""
    from lark.exceptions import UnexpectedInput

    from bt_engine._fastparse import fast_parse
    from bt_engine.parser import _PARSERS, _Build, _definitions_only

    text = "".join(pieces)
    for syntax in ("prefix", "infix"):
        fast = fast_parse(text, syntax)
        if fast is None:
            continue
        build = _Build(text, "<t>")
        try:
            ref = build.transform(_PARSERS[syntax].parse(text))
        except UnexpectedInput:
            only = _definitions_only(text, syntax, "<t>")
            assert fast[1] is None and only is not None and only.definitions == fast[0]
            continue
        assert fast[1] == ref and fast[0] == build.defs


def test_lazy_spans_pickle_and_copy_as_plain_spans():
    """A formula from the fast path pickles and deep-copies with concrete spans."""
    import copy
    import pickle

    from bt_engine.errors import Span

    f = bt.parse("x := F (a)\n∧ x (¬b)")
    for g in (pickle.loads(pickle.dumps(f)), copy.deepcopy(f)):
        assert g == f and hash(g) == hash(f)
        assert g.right.span == Span(2, 6, 16, 18) == f.right.span  # ¬b on line 2


def test_a_character_no_lexer_knows_is_reported_where_it_is():
    """Found by the fuzzer: infix text with a stray character was read as prefix (and once
    escaped as lark's UnexpectedCharacters); definitions without a formula had no position."""
    for text, col in (("a & 0", 5), ("a | b @", 7), ("A|0", 3)):
        with pytest.raises(bt.ParseError, match="unexpected character") as e:
            bt.parse(text)
        assert e.value.span.column == col, text
    with pytest.raises(bt.ParseError, match="no formula to check") as e:
        bt.parse("A:=H")
    assert (e.value.span.line, e.value.span.column) == (1, 5)


def test_flloat_operators_in_infix():
    """->, <->, R, WX and last read as flloat defines them, in the paper's operators."""
    a, b, c = Atom("a"), Atom("b"), Atom("c")
    assert bt.parse("a -> b", "infix") == Or(Not(a), b)
    assert bt.parse("a -> b -> c", "infix") == Or(Not(Or(Not(a), b)), c)  # left, as flloat's LTLfImplies
    assert bt.parse("a <-> b <-> c", "infix") == Or(And(And(a, b), c), And(And(Not(a), Not(b)), Not(c)))
    assert bt.parse("a R b", "infix") == Not(Until(Not(a), Not(b)))
    assert bt.parse("a R b R c", "infix") == Not(Until(Not(a), Until(Not(b), Not(c))))
    assert bt.parse("a U b R c", "infix") == Until(a, Not(Until(Not(b), Not(c))))  # R binds tighter than U
    assert bt.parse("WX a", "infix") == Not(Next(Not(a)))
    assert bt.parse("G last", "infix") == Globally(Not(Next(Const(True))))
    assert bt.parse("a | b -> c", "infix") == Or(Not(Or(a, b)), c)  # -> binds weaker than ∨


@pytest.mark.parametrize("text,value", [("tRuE", True), ("TrUe", True), ("⊤", True), ("fALSE", False), ("FaLsE", False)])
def test_constants_in_any_case(text, value):
    """true and false in any case are the constants (flloat's (?i:true)), in both syntaxes."""
    assert bt.parse(text) == Const(value) and bt.parse(f"F {text}") == Finally(Const(value))
    assert bt.parse(f"{text} U a", "infix") == Until(Const(value), Atom("a"))


def test_prefix_keeps_the_paper_rules():
    """In prefix notation R, WX, last and end are propositions, and U R b is the paper's U."""
    assert bt.parse("U R b") == Until(Atom("R"), Atom("b"))
    assert bt.parse("∧ WX end", "prefix") == And(Atom("WX"), Atom("end"))
    assert bt.parse("F last", "prefix") == Finally(Atom("last"))


def test_auto_detects_infix_only_keywords():
    """A text without a binary operator is infix when it has WX, last or end."""
    assert detect_syntax("WX a") == "infix" and detect_syntax("G last") == "infix"
    assert detect_syntax("a R b") == "infix" and detect_syntax("F R") == "prefix"
    assert detect_syntax("a -> b") == "infix"


def test_end_is_refused_with_a_hint():
    """end is flloat's keyword that flloat does not implement: a clear error, never a proposition."""
    with pytest.raises(bt.ParseError) as info:
        bt.parse("G (a -> F end)", "infix")
    assert "end" in info.value.message and "last" in info.value.hint and info.value.span.column == 11


def test_implication_in_prefix_is_refused_with_a_hint():
    """-> is infix-only: the prefix error says how to write it."""
    with pytest.raises(bt.ParseError) as info:
        bt.parse("∨ (-> a b) c", "prefix")
    assert "infix" in info.value.hint


def test_infix_printer_parenthesises_nested_until():
    """A U inside a U is parenthesised on either side (flloat and ltlfbt group chains to the right)."""
    a, b, c = Atom("a"), Atom("b"), Atom("c")
    assert to_infix(Until(Until(a, b), c)) == "(a U b) U c"
    assert to_infix(Until(a, Until(b, c))) == "a U (b U c)"
    assert bt.parse("(a U b) U c", "infix") == Until(Until(a, b), c)


def test_parse_refuses_to_print_a_keyword_proposition_in_infix(capsys):
    """A proposition named R has no infix text (R is flloat's release): a clear error, exit 2."""
    from bt_engine.cli import main

    assert main(["parse", "U R b", "--infix"]) == 2
    assert "keyword in infix" in capsys.readouterr().err
    assert main(["parse", "U R b"]) == 0

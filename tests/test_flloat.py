"""Infix notation means what flloat 0.3 means: a differential test against the peer (the
``bench`` extra installs it; ``make setup`` puts it in the venv), on random formulas written
in flloat's own syntax, on the authors' LTLf strings, and on ltlfbt's infix printer output."""

from __future__ import annotations

import random
import warnings

import pytest
from hypothesis import given, settings

import bt_engine as bt
from bt_engine.formula import atoms
from bt_engine.printer import to_infix

from .authors_corpus import MISSIONS, STRINGS, TASKS
from .conftest import formulas, traces

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from flloat.parser.ltlf import LTLfParser  # the peer, as bench/check.py uses it

_FLLOAT = LTLfParser()
NAMES = ["a", "b", "c", "p_1"]  # flloat's names are lower case; none starts with a keyword
_UNARY = ["!", "X", "WX", "F", "G"]
_BINARY = ["&", "&&", "|", "||", "->", "<->", "U", "R"]
_CONST = ["true", "false", "True", "FALSE", "tRuE", "last", "LAST"]


def flloat_text(rng: random.Random, budget: int) -> str:
    """A random formula in flloat's syntax: operands joined by binary operators, each operand
    maybe under unary operators and maybe parenthesised, chains left unparenthesised on
    purpose (precedence and grouping are what is tested)."""

    def operand(b: int) -> str:
        # A space after each unary operator: flloat reads "XG c" as X G c, ltlfbt as the name XG
        # (then refuses the text: two operands in a row); docs/lint.md § Notation.
        pre = "".join(rng.choice(_UNARY) + " " if rng.random() < 0.5 else "" for _ in range(2))
        if b > 1 and rng.random() < 0.5:
            return f"{pre}({expr(b)})"
        if rng.random() < 0.15:
            return pre + rng.choice(_CONST)
        return pre + rng.choice(NAMES)

    def expr(b: int) -> str:
        parts = [operand(b // 2)]
        for _ in range(rng.randint(0, 3) if b > 1 else 0):
            parts += [rng.choice(_BINARY), operand(b // 3)]
        return " ".join(parts)

    return expr(budget)


def random_traces(rng: random.Random, k: int, names: list[str]) -> list[list[dict[str, bool]]]:
    """``k`` random traces of 1–6 steps over ``names``."""
    return [[{n: rng.random() < 0.5 for n in names} for _ in range(rng.randint(1, 6))] for _ in range(k)]


def _agree(text: str, rng: random.Random, k: int = 20, syntax: str = "infix") -> None:
    """ltlfbt's and flloat's readings of ``text`` agree on ``k`` random traces."""
    ours = bt.parse(text, syntax)  # type: ignore[arg-type]
    theirs = _FLLOAT(text)
    for tr in random_traces(rng, k, sorted(atoms(ours)) or NAMES):
        assert bt.holds(ours, tr) == theirs.truth(tr, 0), (text, tr)


def test_random_flloat_formulas_mean_what_flloat_means():
    """300 random formulas in flloat's syntax (every operator, chains, any-case constants,
    last): ltlfbt's infix reading agrees with flloat on 20 random traces each."""
    rng = random.Random(16)
    for _ in range(300):
        _agree(flloat_text(rng, 8), rng)


def test_auto_syntax_reads_flloat_formulas_the_same():
    """Without --infix (auto detection) flloat's formulas mean the same too."""
    rng = random.Random(61)
    for _ in range(150):
        _agree(flloat_text(rng, 6), rng, k=10, syntax="auto")


@pytest.mark.parametrize("where,text", STRINGS)
def test_the_authors_strings_mean_what_flloat_means(where, text):
    """Every LTLf string literal of the authors' LTLf2BT repository agrees with flloat."""
    _agree(text, random.Random(where), k=40)


@pytest.mark.parametrize("name,text,where", TASKS + [m[:3] for m in MISSIONS])
def test_the_authors_tasks_and_missions_mean_what_flloat_means(name, text, where):
    """The authors' tasks and missions as written, read by ltlfbt, agree with flloat."""
    _agree(text, random.Random(name), k=60)


@settings(max_examples=150, deadline=None)
@given(formulas(max_leaves=8, names=["a", "b", "c"]), traces(["a", "b", "c"], max_size=5))
def test_flloat_reads_the_infix_printer_output_the_same(f, tr):
    """to_infix(f, ascii) is flloat syntax that flloat reads as f (a U inside a U is parenthesised)."""
    assert _FLLOAT(to_infix(f, ascii_only=True)).truth(tr, 0) == bt.holds(f, tr)


@pytest.mark.parametrize("text", ["a U b U c", "a R b R c", "a -> b -> c", "a <-> b <-> c", "a U b R c",
                                  "!a U b & c | a", "WX a U b", "F a R b -> c", "X last", "tRuE U falsE"])
def test_chains_and_precedence_as_flloat(text):
    """The chains and precedences where tools differ read as flloat reads them."""
    _agree(text, random.Random(text), k=200)


def test_fast_path_agrees_with_lark_on_flloat_formulas():
    """The fast parser builds what lark builds for flloat's operators, spans included."""
    from bt_engine._fastparse import fast_parse
    from bt_engine.formula import subformulas
    from bt_engine.parser import _PARSERS, _Build

    rng = random.Random(7)
    for _ in range(300):
        text = flloat_text(rng, 8)
        fast = fast_parse(text, "infix")
        ref = _Build(text, "<t>").transform(_PARSERS["infix"].parse(text))
        assert fast is not None and fast[1] == ref, text
        spans = [(g.span.start, g.span.end) if g.span is not None else None for g in subformulas(fast[1])]
        assert spans == [(g.span.start, g.span.end) if g.span is not None else None for g in subformulas(ref)], text

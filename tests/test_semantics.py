"""holds() against the paper's definitions, and the incremental monitor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bt_engine as bt
from bt_engine.formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until

from .conftest import formulas, traces

NAMES = ["a", "b", "c"]


def ref(f: Formula, tr: list[dict[str, bool]], i: int) -> bool:
    """The paper's satisfaction relation, written straight from its definitions."""
    m = len(tr) - 1
    if isinstance(f, Atom):
        return bool(tr[i].get(f.name, False))
    if isinstance(f, Const):
        return f.value
    if isinstance(f, Not):
        return not ref(f.arg, tr, i)
    if isinstance(f, And):
        return ref(f.left, tr, i) and ref(f.right, tr, i)
    if isinstance(f, Or):
        return ref(f.left, tr, i) or ref(f.right, tr, i)
    if isinstance(f, Next):
        return i < m and ref(f.arg, tr, i + 1)
    if isinstance(f, Until):
        return any(ref(f.right, tr, j) and all(ref(f.left, tr, k) for k in range(i, j)) for j in range(i, m + 1))
    if isinstance(f, Globally):
        return all(ref(f.arg, tr, k) for k in range(i, m + 1))
    if isinstance(f, Finally):
        return any(ref(f.arg, tr, k) for k in range(i, m + 1))
    raise TypeError(f)


@settings(max_examples=600, deadline=None)
@given(formulas(names=NAMES), traces(NAMES))
def test_holds_matches_reference(f, tr):
    """The vectorised DP agrees with the definitions at every position."""
    table = bt.evaluate(f, tr)
    assert [bool(x) for x in table[f]] == [ref(f, tr, i) for i in range(len(tr))]


def test_strong_next_is_false_at_the_last_step():
    """X is strong: X true fails on a one-step trace."""
    assert not bt.holds(bt.parse("X true"), [{}])
    assert bt.holds(bt.parse("X true"), [{}, {}])


def test_strong_until_needs_the_right_side():
    """a U b fails when b never holds, even if a always does."""
    assert not bt.holds(bt.parse("a U b"), [{"a": True}] * 3)
    assert bt.holds(bt.parse("a U b"), [{"a": True}, {"a": True}, {"b": True}])


def test_missing_names_are_false():
    """A proposition missing from a step is false."""
    assert bt.holds(bt.parse("G !zz"), [{}, {"a": True}])


def test_until_of_finally_equals_finally():
    """The trap the docs warn about: φ U (F ψ) ≡ F ψ."""
    f, g = bt.parse("(F a) U (F b)"), bt.parse("F b")
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(1, 8))
        tr = [{"a": bool(rng.random() < 0.5), "b": bool(rng.random() < 0.3)} for _ in range(n)]
        assert bt.holds(f, tr) == bt.holds(g, tr)


def test_columnar_trace_matches_list_of_dicts():
    """A Trace of numpy columns gives the same verdicts as the steps it came from."""
    rng = np.random.default_rng(1)
    steps = [{"a": bool(x), "b": bool(y)} for x, y in rng.random((50, 2)) < 0.5]
    cols = bt.Trace({"a": [s["a"] for s in steps], "b": [s["b"] for s in steps]})
    for text in ["a U b", "G (a | F b)", "X X a & !b"]:
        f = bt.parse(text)
        assert bt.holds(f, cols) == bt.holds(f, steps)


def test_holds_at_position_and_errors():
    """`at` picks the position; empty traces and bad positions are TraceErrors."""
    tr = [{"a": False}, {"a": True}]
    assert not bt.holds(bt.parse("a"), tr) and bt.holds(bt.parse("a"), tr, at=1)
    with pytest.raises(bt.TraceError):
        bt.holds(bt.parse("a"), [])
    with pytest.raises(bt.TraceError):
        bt.holds(bt.parse("a"), tr, at=5)
    with pytest.raises(bt.TraceError):
        bt.holds(bt.parse("a"), "not a trace")  # type: ignore[arg-type]


def test_large_trace_is_linear():
    """A 10⁵-step check runs (no quadratic blow-up in U)."""
    n = 100_000
    tr = bt.Trace({"a": np.ones(n, bool), "b": np.r_[np.zeros(n - 1, bool), [True]]})
    assert bt.holds(bt.parse("a U b"), tr)
    assert not bt.holds(bt.parse("G b"), tr)


@settings(max_examples=400, deadline=None)
@given(formulas(names=NAMES, max_leaves=8), traces(NAMES, max_size=7))
def test_monitor_agrees_with_holds_on_every_prefix(f, tr):
    """After k states the monitor's verdict is holds() on the first k states."""
    mon = bt.Monitor(f)
    for k in range(1, len(tr) + 1):
        v = mon.step(tr[k - 1])
        assert v.steps == k
        assert v.satisfied == bt.holds(f, tr[:k])


@settings(max_examples=300, deadline=None)
@given(formulas(names=NAMES, max_leaves=8), traces(NAMES, max_size=5), traces(NAMES, min_size=0, max_size=4))
def test_monitor_final_verdicts_never_change(f, prefix, rest):
    """Once final, no continuation changes the verdict."""
    mon = bt.Monitor(f)
    final = None
    for s in prefix:
        v = mon.step(s)
        if v.final and final is None:
            final = v.satisfied
    if final is not None:
        assert bt.holds(f, prefix + rest) == final


def test_monitor_reports_when_final():
    """F a becomes final (true) at the step a holds; G a final (false) when a fails."""
    mon = bt.Monitor(bt.parse("F a"))
    assert mon.verdict is None
    assert not mon.step({}).final
    v = mon.step({"a": True})
    assert v.satisfied and v.final and mon.final_at == 2
    g = bt.Monitor(bt.parse("G a"))
    assert g.step({"a": True}) == bt.Verdict(True, False, 1)
    assert g.step({}) == bt.Verdict(False, True, 2)


def test_trace_append_matches_from_steps():
    """A Trace grown one step at a time equals the one built from the same steps."""
    rng = np.random.default_rng(3)
    steps = [{"a": bool(x), "b": bool(y)} for x, y in rng.random((40, 2)) < 0.5]
    steps[7]["c"] = True  # a name that shows up late
    grown = bt.Trace()
    for s in steps:
        grown.append(s)
    built = bt.Trace.from_steps(steps)
    assert len(grown) == len(built) == 40
    for name in ("a", "b", "c"):
        assert list(grown.column(name)) == list(built.column(name))
    f = bt.parse("a U (b | c)")
    assert bt.holds(f, grown) == bt.holds(f, steps)

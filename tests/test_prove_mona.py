"""prove's automaton of Ψ against ltlf2dfa + MONA: language equivalence (a product search
for a distinguishing trace) on random LTLf formulas with every operator and on every
automaton prove builds for the shipped missions, the documented classes and random
missions; verdicts on random traces against the trace semantics. Skips only when the
`mona` binary is absent (`make setup` installs it)."""

from __future__ import annotations

import random
import shutil

import pytest

import bt_engine as bt
from bt_engine.fuzz import random_mission
from bt_engine.monitor import explicit_dfa
from bt_engine.prove_mona import cross_check, mission_automata, random_formula, verdicts_agree
from bt_engine.soundness import CLASSES

from .conftest import MISSIONS

pytestmark = pytest.mark.skipif(shutil.which("mona") is None, reason="mona is not installed (apt-get install mona)")


def test_random_formulas_have_monas_language():
    rng = random.Random(7)
    for _ in range(10):
        f = random_formula(rng, depth=3)
        assert cross_check(f) is None, bt.to_prefix(f)
        assert verdicts_agree(f, rng, traces=20) == 20


def test_a_wrong_automaton_is_caught_with_a_shortest_trace():
    f = bt.parse("F a")
    trace = cross_check(f, ours=explicit_dfa(bt.parse("G a")))
    assert trace == [{"a": False}, {"a": True}]  # one step agrees either way; ¬a then a: F a holds, G a not
    trace = cross_check(bt.parse("a U b"), ours=explicit_dfa(bt.parse("F b")))
    assert trace is not None
    assert bt.holds(bt.parse("a U b"), trace) != bt.holds(bt.parse("F b"), trace)


@pytest.mark.parametrize("name", ["keydoor", "c2h"])
def test_shipped_missions_automata_are_monas(name):
    got = mission_automata(bt.load_mission(MISSIONS / f"{name}.toml"))
    assert got and all(ok for _, ok in got), got


def test_documented_classes_and_random_missions_automata_are_monas():
    compared = 0
    for cls in CLASSES:
        for _, ok in mission_automata(cls.mission(), "sound"):
            assert ok is not False, cls.key
            compared += ok is True
    rng = random.Random(3)
    for _ in range(2):
        m = random_mission(rng, max_tasks=2, time_limit=30, t_task_max=10)
        for f, ok in mission_automata(m, "sound"):
            assert ok is not False, bt.to_prefix(f)
            compared += ok is True
    assert compared >= 8


def test_cli_prove_mona(capsys):
    from bt_engine.cli import main

    assert main(["prove", str(MISSIONS / "c2h.toml"), "--mona"]) == 0
    out = capsys.readouterr().out
    assert "MONA: " in out and "DIFFER" not in out

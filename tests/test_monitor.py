"""bt_engine.monitor.explicit_dfa: the incremental monitor as an explicit, minimised
automaton gives the monitor's verdicts step for step (what the BehaviorTree.CPP export of
a δMonitor relies on), and refuses automata past its bounds."""

from __future__ import annotations

import random

import pytest

import bt_engine as bt
from bt_engine.formula import atoms
from bt_engine.fuzz import random_mission
from bt_engine.guard import MonitorDecorator
from bt_engine.monitor import Monitor, MonitorDfa, explicit_dfa

from .conftest import MISSIONS


def _step(dfa: MonitorDfa, q: int, s: dict[str, bool]) -> int:
    """The automaton's successor of ``q`` on state ``s`` (walking its decision tree)."""
    node = dfa.step[q]
    while not isinstance(node, int):
        name, then, other = node  # type: ignore[misc]
        node = then if s.get(name, False) else other
    return node


def _agree(formula: bt.Formula, derived: dict[str, bt.Formula], names: list[str], seed: int, steps: int = 25) -> None:
    """Monitor and automaton fed the same random states give the same verdicts every step."""
    dfa = explicit_dfa(formula, derived)
    fns = {a: bt.compile_condition(f) for a, f in derived.items()}
    rng = random.Random(seed)
    mon, q = Monitor(formula), 0
    for _ in range(steps):
        s = {p: rng.random() < 0.5 for p in names}
        v = mon.step({**s, **{a: bool(fn(s)) for a, fn in fns.items()}})
        q = _step(dfa, q, s)
        assert v.satisfied == (q >= dfa.satisfied_from)
        assert (v.final and not v.satisfied) == (q == dfa.false_state)
        assert (v.final and v.satisfied) == (q == dfa.true_state)


@pytest.mark.parametrize("text", ["F (∧ a (X b))", "G ¬x", "U a b", "∧ (G (∨ a b)) (F c)", "X (U (¬a) (∧ b (X c)))"])
def test_the_automaton_gives_the_monitors_verdicts(text: str) -> None:
    """Plain formulas: same verdict (satisfied, final) as Monitor at every step, 40 random traces."""
    f = bt.parse(text)
    for seed in range(40):
        _agree(f, {}, sorted(atoms(f)), seed)


def test_action_atoms_are_read_as_postconditions_and_random_missions_agree() -> None:
    """Missions that get a δMonitor: Action_X read as X's postcondition, as the δMonitor reads it."""
    rng = random.Random(5)
    done = 0
    while done < 8:
        m = random_mission(rng, max_tasks=3)
        tree = bt.compile_mission(m)
        if not isinstance(tree.root.children[0], MonitorDecorator):
            continue
        derived = {a.name: a.post_formula for a in tree.actions}
        try:
            explicit_dfa(m.formula, derived, max_states=64, max_transitions=20_000)
        except ValueError:
            continue
        for seed in range(10):
            _agree(m.formula, derived, list(m.propositions), seed)
        done += 1


def test_minimised_shipped_formulas() -> None:
    """Ψ^KD and Ψ^C2H are F ψPrize and F ψHome in LTLf: two states, the second final-true."""
    for name in ("keydoor", "c2h"):
        tree = bt.compile_mission(str(MISSIONS / f"{name}.toml"), monitor="always")
        dfa = explicit_dfa(tree.mission.formula, {a.name: a.post_formula for a in tree.actions})
        assert (dfa.states, dfa.satisfied_from, dfa.true_state, dfa.false_state) == (2, 1, 1, None)
        assert not any(p.startswith("Action_") for p in dfa.propositions)


def test_bounds_are_refused_with_the_reason() -> None:
    """Past the bounds: a ValueError that says which one."""
    f = bt.parse("∧ (F a) (∧ (F b) (∧ (F c) (F d)))")  # 16 states: which of a–d have been seen
    assert explicit_dfa(f).states == 16
    with pytest.raises(ValueError, match="16 states after minimising"):
        explicit_dfa(f, max_states=8)
    with pytest.raises(ValueError, match="reads 4 propositions"):
        explicit_dfa(f, max_inputs=3)
    with pytest.raises(ValueError, match="progression steps"):
        explicit_dfa(f, max_transitions=20)

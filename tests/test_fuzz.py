"""The soundness fuzzer: 0 violations for the default construction; the literal one's
counterexamples are real and shrink."""

from __future__ import annotations

import random

import pytest

import bt_engine as bt
from bt_engine.fuzz import fuzz, fuzz_random, random_mission, replay, shrink
from bt_engine.soundness import CLASSES, find_counterexample, sound_result

from .conftest import MISSIONS


@pytest.mark.parametrize("name", ["c2h", "keydoor"])
def test_shipped_missions_have_no_violation_in_ten_thousand_episodes(name):
    """≥ 10⁴ episodes per shipped mission, every success satisfies Ψ."""
    m = bt.load_mission(MISSIONS / f"{name}.toml", time_limit=80, t_task_max=30)
    rep = fuzz(m, 10_000, "sound", seed=7)
    assert rep.episodes == 10_000
    assert rep.successes > 500 and rep.failures > 500  # the worlds exercise both outcomes
    assert rep.violations == []


def test_random_missions_have_no_violation():
    """≥ 10⁴ episodes over random missions from M1–M8, general-form tasks included."""
    rep = fuzz_random(480, 30, "sound", seed=3, general=0.5)
    assert rep.episodes >= 10_000
    assert rep.successes > 1000
    assert rep.violations == []


def test_random_missions_cover_the_grammar():
    """The generator produces every production."""
    from bt_engine.grammar import MAnd, MFinally, MOr, MTask, MUntil

    seen = set()

    def walk(e):
        seen.add(type(e))
        for child in (getattr(e, "child", None), getattr(e, "left", None), getattr(e, "right", None)):
            if child is not None:
                walk(child)

    rng = random.Random(0)
    for _ in range(200):
        walk(random_mission(rng).expr)
    assert seen == {MAnd, MFinally, MOr, MTask, MUntil}


def test_the_literal_construction_does_violate():
    """The fuzzer finds violations of the paper's tree on random missions."""
    rep = fuzz_random(150, 30, "paper", seed=1)
    assert rep.violations


@pytest.mark.parametrize("cls", CLASSES, ids=[c.key for c in CLASSES])
def test_each_unsound_class_has_a_counterexample_and_the_repair_holds(cls):
    """Every documented class: a shrunk counterexample for `paper`, none for `sound`."""
    ep = find_counterexample(cls, 5000)
    assert ep is not None, f"no counterexample for {cls.key}"
    m = cls.mission()
    again = replay(m, "paper", ep.states)
    assert again.status is bt.Status.SUCCESS and not bt.holds(m.formula, again.trace)
    res = sound_result(cls, 1000)
    if isinstance(res, bt.MissionGrammarError):
        assert cls.key == "until-bare-right"
    else:
        assert res.violations == [] and res.successes > 0


def test_shrink_needs_a_violation():
    """Shrinking a non-violating run is an error, not a silent result."""
    m = CLASSES[0].mission()
    with pytest.raises(ValueError):
        shrink(m, "paper", [{"g0": True}])

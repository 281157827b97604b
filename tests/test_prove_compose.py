"""prove by composition (bt_engine/prove.py `_by_tasks`): each δPPATask proved once against
its contract, the productions by the argument of docs/soundness.md. The argument covers
exactly the sound construction's mission-level node code (pinned by a digest); the
task contract check catches a broken task node; the composed verdict agrees with the
whole-tree search; the route scales linearly in the tasks."""

from __future__ import annotations

import random

import pytest

import bt_engine as bt
from bt_engine import nodes as N
from bt_engine.fuzz import random_mission
from bt_engine.prove import PRODUCTIONS_SHA, _by_tasks, productions_digest, prove, route
from bt_engine.soundness import CLASSES

from .conftest import MISSIONS


def _cls(key: str):
    return next(c for c in CLASSES if c.key == key).mission()


def test_the_argument_covers_this_code():
    assert productions_digest() == PRODUCTIONS_SHA, (
        "the mission-level node code changed: re-read docs/soundness.md § Proved by composition against it, "
        "then set bt_engine.prove.PRODUCTIONS_SHA to bt_engine.prove.productions_digest()")


def test_composition_applies_to_the_sound_construction_only():
    m = bt.load_mission(MISSIONS / "keydoor.toml")
    res = prove(m, "sound")
    assert res.verdict == "PROVED" and "δPPATasks" in res.automaton
    for c in ("paper", "recover"):
        assert _by_tasks(m, bt.compile_mission(m, c), "auto", 10_000, None, "auto") is None
    monitored = _cls("until-bare-right")  # U with a bare right task: the sound tree has a δMonitor
    assert _by_tasks(monitored, bt.compile_mission(monitored, "sound"), "auto", 10_000, None, "auto") is None


@pytest.mark.parametrize("construction", ["sound", "recover"])
def test_a_delta_monitor_of_psi_under_the_root_proves_the_tree_and_the_search_agrees(construction):
    m = _cls("until-bare-right")
    res = prove(m, construction)
    assert res.verdict == "PROVED" and route(res) == "δMonitor"
    assert prove(m, construction, compositional=False).verdict == "PROVED"
    paper = prove(m, "paper")  # no δMonitor in the paper's tree: searched, and violated
    assert paper.verdict == "VIOLATED" and route(paper) == "whole tree"
    assert route(prove(m, "paper", monitor="always")) == "δMonitor"


def test_composed_verdict_agrees_with_the_whole_tree_on_random_missions():
    rng = random.Random(4)
    composed = 0
    for _ in range(14):
        m = random_mission(rng, max_tasks=2, time_limit=30, t_task_max=10)
        whole = prove(m, "sound", compositional=False, max_states=50_000, timeout=10)
        parts = prove(m, "sound", max_states=50_000, timeout=10)
        if whole.verdict == "UNKNOWN":
            continue
        assert whole.verdict == parts.verdict == "PROVED", bt.to_prefix(m.formula)
        composed += "δPPATasks" in parts.automaton
    assert composed >= 8


def test_a_broken_task_fails_its_contract(monkeypatch):
    """Without the late guard the sound task is the paper's (§ 1): its contract (i) fails,
    composition does not claim PROVED, and the whole tree is VIOLATED."""
    m = _cls("late-post")
    assert "δPPATasks" in prove(m, "sound").automaton
    monkeypatch.setattr(N.LateGuard, "tick", lambda self, s: N.SUCCESS)
    assert _by_tasks(m, bt.compile_mission(m, "sound"), "auto", 10_000, None, "auto") is None
    assert prove(m, "sound").verdict == "VIOLATED"


def test_a_frozen_task_that_forgets_its_g_constraint_fails_its_contract(monkeypatch):
    """Contract (ii): a δF that keeps a success without checking the G constraints (§ 5's
    literal δF) — the frozen task's formula breaks, so composition stands down."""
    m = _cls("g-global-outlives")
    assert "δPPATasks" in prove(m, "sound").automaton
    monkeypatch.setattr(N.SoundFinally, "kept", lambda self, s: True)
    assert _by_tasks(m, bt.compile_mission(m, "sound"), "auto", 10_000, None, "auto") is None
    assert prove(m, "sound").verdict == "VIOLATED"


@pytest.mark.parametrize("shape", ["chain", "balanced"])
def test_a_hundred_tasks_in_either_shape(shape):
    from bench.compile import mission_text

    res = prove(bt.load_mission(mission_text(100, shape)), "sound", timeout=120)
    assert res.verdict == "PROVED" and "100 distinct δPPATasks" in res.automaton

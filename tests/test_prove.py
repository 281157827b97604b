"""ltlfbt prove: an exhaustive search over the compiled tree × Ψ's automaton. VIOLATED on
every documented unsound class of the literal construction (replayed on the real tree,
no longer than the fuzzer's shrunk counterexample), PROVED for sound and recover on the
shipped missions and the documented shapes, agreement with the fuzzer, and the CLI."""

from __future__ import annotations

import json

import pytest

import bt_engine as bt
from bt_engine.cli import main
from bt_engine.fuzz import shrink
from bt_engine.kinds import node_classes
from bt_engine.prove import check_replay, prove, unclassified_slots
from bt_engine.prove_scale import scale_run
from bt_engine.soundness import CLASSES, RECOVER_SHAPES, find_counterexample

from .conftest import MISSIONS


def test_every_slot_of_every_node_class_is_classified():
    """A new node kind's memory must be saved by the search (or declared static)."""
    for cls in node_classes():
        assert unclassified_slots(cls) == [], cls.__name__


@pytest.mark.parametrize("cls", CLASSES, ids=[c.key for c in CLASSES])
def test_paper_construction_violated_on_every_documented_class(cls):
    m = cls.mission()
    res = prove(m, "paper")
    assert res.verdict == "VIOLATED" and res.exit_code == 1
    # replayed on a fresh real tree: SUCCESS at the last step, Ψ false on the trace
    assert res.statuses[-1] == "SUCCESS" and all(s == "RUNNING" for s in res.statuses[:-1])
    assert not bt.holds(m.formula, res.trace)
    assert check_replay(res)
    ep = find_counterexample(cls, episodes=2000)
    assert ep is not None
    small = shrink(m, "paper", ep.states)
    assert len(res.trace) <= len(small.trace)


@pytest.mark.parametrize("construction", ["sound", "recover"])
@pytest.mark.parametrize("cls", CLASSES, ids=[c.key for c in CLASSES])
def test_sound_and_recover_proved_on_every_documented_class(cls, construction):
    res = prove(cls.mission(), construction)
    assert res.verdict == "PROVED", res.summary()
    assert res.exit_code == 0 and not res.beyond_limit


@pytest.mark.parametrize("construction", ["sound", "recover"])
@pytest.mark.parametrize("name", ["keydoor", "c2h"])
def test_shipped_missions_proved(name, construction):
    res = prove(bt.load_mission(MISSIONS / f"{name}.toml"), construction)
    assert res.verdict == "PROVED", res.summary()
    assert "abstract" in res.counters  # T_TaskMax 1000 / 20: every limit


@pytest.mark.parametrize("name", ["keydoor", "c2h"])
def test_exact_counters_with_small_limits(name):
    m = bt.load_mission(MISSIONS / f"{name}.toml", t_task_max=3, time_limit=12)
    res = prove(m, "sound")
    assert res.verdict == "PROVED" and res.counters.startswith("exact: T_TaskMax 3")


@pytest.mark.parametrize("shape", RECOVER_SHAPES[:3], ids=lambda s: s.key)
def test_recover_shapes_proved(shape):
    res = prove(shape.mission(), "recover", max_states=50_000, timeout=20)
    assert res.verdict == "PROVED", res.summary()


def test_prove_and_fuzzer_agree_on_random_missions():
    """A fuzzer violation is a VIOLATED; a VIOLATED the fuzzer missed is shown real by replay;
    sound and recover are never VIOLATED (the small size of the chaos test below)."""
    rep = scale_run(missions=6, pairs=12, episodes=300, seed=11, max_tasks=2, timeout=10)
    assert rep.missions_proved >= 6 and rep.pairs == 12
    assert rep.disagreements == [] and rep.unsound == []
    assert rep.replayed_real == rep.prove_violated
    assert rep.verdicts["sound"]["VIOLATED"] == rep.verdicts["recover"]["VIOLATED"] == 0
    assert rep.verdicts["paper"]["VIOLATED"] >= 1  # the paper's tree is caught on random missions too


def test_completeness_direction_finds_a_satisfying_trace_the_tree_fails_on():
    m = bt.load_mission(MISSIONS / "c2h.toml")
    res = prove(m, "sound", direction="completeness")
    assert res.verdict == "VIOLATED"
    assert res.statuses[-1] == "FAILURE" and bt.holds(m.formula, res.trace)
    assert check_replay(res)
    assert all(not s.events for s in res.steps)  # no action failed


def test_unknown_on_max_states_and_timeout():
    m = CLASSES[4].mission()
    res = prove(m, "sound", max_states=3)
    assert res.verdict == "UNKNOWN" and res.exit_code == 3 and "max-states" in res.reason
    res = prove(m, "sound", timeout=0.0)
    assert res.verdict == "UNKNOWN" and "timeout" in res.reason


def test_cli_counterexample_round_trip_through_check_and_explain(tmp_path, capsys):
    cls = CLASSES[0]
    mission = tmp_path / "m.txt"
    mission.write_text(cls.text, encoding="utf-8")
    out = tmp_path / "cex.jsonl"
    assert main(["prove", f"@{mission}", "--construction", "paper", "--theta", "0", "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert text.startswith("VIOLATED") and "root SUCCESS" in text
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert lines[-1]["@status"] == "SUCCESS" and "@actions" in lines[0]
    assert main(["check", f"@{mission}", str(out)]) == 1
    assert "violated (2 steps)" in capsys.readouterr().out
    assert main(["explain", f"@{mission}", str(out)]) == 1
    assert "culprit" in capsys.readouterr().out


def test_cli_proved_unknown_and_both(capsys):
    assert main(["prove", str(MISSIONS / "keydoor.toml")]) == 0
    assert capsys.readouterr().out.startswith("PROVED: keydoor (sound construction")
    assert main(["prove", str(MISSIONS / "c2h.toml"), "--both"]) == 0
    text = capsys.readouterr().out
    assert "PROVED" in text and "INCOMPLETE" in text
    assert main(["prove", str(MISSIONS / "keydoor.toml"), "--max-states", "5"]) == 3
    assert "UNKNOWN" in capsys.readouterr().out


def test_cli_bad_input_exit_2(capsys):
    assert main(["prove", "F (a"]) == 2
    assert "error" in capsys.readouterr().err
    assert main(["prove", "/no/such/mission.toml"]) == 2
    capsys.readouterr()
    # a mission the construction cannot keep without a monitor: the compile error
    text = "T0 := ∨ (∧ true g0) (∧ (∧ true p) (U true (∧ Action_0 true)));\n" \
           "T1 := ∨ (∧ true g1) (∧ (∧ true q) (U true (∧ Action_1 true)));\nU (T0) (T1)"
    assert main(["prove", text, "--monitor", "never"]) == 2
    err = capsys.readouterr().err
    assert main(["compile", text, "--monitor", "never"]) == 2
    assert capsys.readouterr().err == err


@pytest.mark.chaos
def test_prove_at_scale_and_against_the_fuzzer_on_a_thousand_pairs():
    """The issue's targets: sound and recover decided (PROVED) on ≥ 500 random missions over
    the whole grammar; prove and the fuzzer (10⁴ episodes) never disagree on ≥ 1000 pairs."""
    rep = scale_run(missions=500, pairs=1000, episodes=10_000)
    assert rep.missions_proved >= 500 and rep.pairs >= 1000
    assert rep.disagreements == [] and rep.unsound == []
    assert rep.verdicts["sound"]["PROVED"] >= 500 and rep.verdicts["recover"]["PROVED"] >= 500
    assert rep.replayed_real == rep.prove_violated


@pytest.mark.parametrize("construction", ["sound", "recover"])
def test_authors_tasks_and_missions_proved(construction):
    from .authors_corpus import MISSIONS as AUTHORS, TASKS

    for name, text, *_ in list(TASKS) + list(AUTHORS):
        res = prove(bt.load_mission(text, time_limit=60, t_task_max=20), construction, timeout=30)
        assert res.verdict == "PROVED", (name, res.summary())


@pytest.mark.parametrize("shape", ["chain", "balanced"])
def test_compositional_agrees_with_the_whole_search(shape):
    from bench.compile import mission_text

    m = bt.load_mission(mission_text(2, shape))
    whole = prove(m, "sound", compositional=False)
    parts = prove(m, "sound")
    assert whole.verdict == parts.verdict == "PROVED"
    assert parts.automaton.startswith("compositional") and not whole.automaton.startswith("compositional")


def test_compositional_falls_back_to_the_whole_tree_for_a_violation():
    cls = next(c for c in CLASSES if c.key == "g-global-outlives")  # ∧ (F T0) (F T1)
    res = prove(cls.mission(), "paper")
    assert res.verdict == "VIOLATED" and check_replay(res) and len(res.trace) == 2
    assert prove(cls.mission(), "sound").automaton.startswith("compositional")


def test_twenty_task_chain_proved_within_a_minute():
    from bench.compile import mission_text

    res = prove(bt.load_mission(mission_text(20, "chain")), "sound", timeout=60)
    assert res.verdict == "PROVED" and "20 distinct δPPATasks" in res.automaton

"""δMonitor (bt_engine/guard.py): a tree for every shape the grammar allows, the guarantee
kept by runtime verification where no arrangement of the paper's nodes keeps it."""

from __future__ import annotations

import json
import os

import pytest

import bt_engine as bt
from bt_engine.export import export
from bt_engine.fuzz import fuzz, fuzz_random, replay
from bt_engine.guard import MonitorDecorator, Refusals
from bt_engine.lint import lint
from bt_engine.nodes import Action, Context, Node
from bt_engine.soundness import CLASSES, find_counterexample
from bt_engine.status import Status

S, F, R = Status.SUCCESS, Status.FAILURE, Status.RUNNING
TASK = "(∨ (∧ true g{i}) (∧ (∧ true p{i}) (U true (∧ Action_{i} true))))"
UNTIL_BARE = f"U {TASK.format(i=0)} {TASK.format(i=1)}"


class Scripted(Node):
    """A leaf that returns the next status of its script at each tick."""

    __slots__ = ("script",)
    kind = "scripted"

    def __init__(self, script: list[Status], ctx: Context) -> None:
        Node.__init__(self, "scripted", (), ctx)
        self.script = list(script)

    def tick(self, s):  # noqa: ANN001, ANN201
        self.status = self.script.pop(0)
        return self.status


def _monitor(formula: str, script: list[Status], actions=None) -> MonitorDecorator:  # noqa: ANN001
    ctx = Context()
    return MonitorDecorator("monitor", Scripted(script, ctx), ctx, bt.parse(formula), actions=actions)


def test_success_waits_until_the_trace_satisfies_the_formula():
    """The child's SUCCESS is RUNNING until the trace so far satisfies Ψ, then SUCCESS."""
    m = _monitor("F (∧ a (X b))", [S, S, S])
    assert m.tick({}) is R  # F (a ∧ X b) not yet
    assert m.tick({"a": True}) is R  # a, but the trace ends here: X b is false
    assert m.tick({"b": True}) is S
    assert m.verdict.satisfied and m.verdict.steps == 3


def test_fails_once_the_formula_can_no_longer_hold():
    """A final false verdict fails the mission, even while the child runs."""
    m = _monitor("G ¬x", [R, R, R])
    assert m.tick({}) is R
    assert m.tick({"x": True}) is F
    assert m.verdict.final and not m.verdict.satisfied


def test_child_failure_passes_and_reset_starts_over():
    """The child's FAILURE is the mission's; a reset forgets the trace seen so far."""
    m = _monitor("F a", [F, S])
    assert m.tick({}) is F
    m.reset()
    assert m.verdict is None
    assert m.tick({"a": True}) is S


def test_action_atoms_are_read_as_their_postconditions():
    """Action_X in Ψ is X's postcondition, as the tree records it in its trace."""
    ctx = Context()
    child = Action("Action_g", lambda s: s.get("g", False), 5, ctx)
    m = MonitorDecorator("monitor", child, ctx, bt.parse("F Action_g"))
    assert m.tick({}) is R
    assert m.tick({"g": True}) is S


def test_refusals_raise_only_in_never_mode():
    """never re-raises the construction's error; auto and always record it."""
    err = bt.MissionGrammarError("no", rule="M6/sound")
    with pytest.raises(bt.MissionGrammarError):
        Refusals("never").refuse(bt.parse("a"), err)
    r = Refusals("auto")
    r.refuse(bt.parse("a"), err)
    assert [u.rule for u in r.unkept] == ["M6/sound"]
    with pytest.raises(ValueError):
        Refusals("sometimes")  # type: ignore[arg-type]


def test_until_with_a_bare_right_task_compiles_under_a_monitor():
    """The shape the sound construction refused compiles, the monitor naming the U it keeps."""
    tree = bt.compile_mission(UNTIL_BARE)
    mon = tree.root.children[0]
    assert isinstance(mon, MonitorDecorator) and mon.unkept[0].rule == "M6/sound"
    assert bt.compile_mission(f"F {TASK.format(i=0)}").root.children[0].kind == "finally"  # no monitor


def test_the_monitor_stops_the_literal_counterexample():
    """The paper tree's shrunk counterexample for U-with-a-bare-right-task: the monitored
    sound tree does not succeed on it."""
    cls = next(c for c in CLASSES if c.key == "until-bare-right")
    ep = find_counterexample(cls, 5000)
    assert ep is not None
    m = cls.mission()
    assert replay(m, "paper", ep.states).status is S
    mine = replay(m, "sound", ep.states)
    assert mine.status is not S or bt.holds(m.formula, mine.trace)


def test_the_monitor_is_visible_in_every_export():
    """ASCII, DOT and JSON show the δMonitor and what it keeps."""
    tree = bt.compile_mission(UNTIL_BARE)
    assert export(tree, "ascii").splitlines()[1].startswith("└── ◇ δMonitor")
    assert "δMonitor" in export(tree, "dot")
    data = json.loads(export(tree, "json"))["root"]["children"][0]
    assert data["kind"] == "monitor" and data["unkept"][0]["rule"] == "M6/sound"
    assert data["formula"].startswith("U ") and data["verdict"] is None


def test_lint_says_which_subformula_needed_the_monitor():
    """runtime-monitor names the U and why; a mission without such a U has no such finding."""
    found = [f for f in lint(bt.load_mission(UNTIL_BARE)) if f.rule == "runtime-monitor"]
    assert len(found) == 1 and "M6/sound" in found[0].message and "U … F (…)" in found[0].details[-1]
    assert not [f for f in lint(bt.load_mission(f"F {TASK.format(i=0)}")) if f.rule == "runtime-monitor"]


def test_monitor_always_makes_the_literal_tree_sound():
    """monitor="always" puts the δMonitor on the paper's tree: no violation where it had some."""
    assert fuzz_random(100, 20, "paper", seed=1).violations  # the literal tree alone violates
    rep = fuzz_random(100, 20, "paper", seed=1, monitor="always")
    assert rep.violations == [] and rep.successes > 300 and rep.monitored == 100


@pytest.mark.parametrize("world,missions,episodes", [("random", 150, 10), ("fair", 80, 10), ("slow", 80, 10)])
def test_the_fuzzer_over_the_whole_grammar_refuses_nothing(world, missions, episodes):
    """Random missions from M1–M8: nothing refused, some monitored, 0 violations."""
    rep = fuzz_random(missions, episodes, "sound", seed=16, world=world)
    assert rep.refused == 0 and rep.monitored > 0
    assert rep.violations == [] and rep.successes > 0


def test_fuzzer_counts_failures_on_satisfying_traces():
    """Both directions: fair-coin worlds make the tree give up some traces that satisfy Ψ."""
    m = bt.load_mission(UNTIL_BARE, time_limit=40, t_task_max=10)
    rep = fuzz(m, 400, "sound", seed=3, world="fair")
    assert rep.violations == [] and 0 < rep.failures_satisfied <= rep.failures


@pytest.mark.chaos  # deselected unless LTLFBT_CHAOS=1 (tests/conftest.py; make chaos)
@pytest.mark.parametrize("construction", ["sound", "recover"])
def test_chaos_whole_grammar_no_violation_in_ten_to_the_five_episodes(construction):
    """≥ 10⁵ episodes over random missions (general-form tasks, every world): nothing refused, 0 violations."""
    assert os.environ.get("LTLFBT_CHAOS") == "1"
    total = 0
    for world, k in (("random", 1200), ("fair", 400), ("slow", 400)):
        rep = fuzz_random(k, 50, construction, seed=1616, general=0.5, world=world)
        assert rep.refused == 0 and rep.monitored > 0
        assert rep.violations == [], rep.violations[:1]
        total += rep.episodes
    assert total >= 100_000


def test_a_huge_monitor_state_falls_back_to_the_dp_semantics():
    """∧ of 12 F (a_i ∨ X b_i): the DNF would have 2^12 clauses; the monitor switches to the
    DP semantics on the trace it has seen, and its verdicts stay those of holds."""
    from bt_engine.monitor import Monitor

    f = bt.parse(" ∧ ".join(f"F (a{i} ∨ X b{i})" for i in range(12)), "infix")
    m = Monitor(f)
    trace = [{f"a{i}": (i + t) % 5 == 0 for i in range(12)} for t in range(8)]
    for t, s in enumerate(trace):
        v = m.step(s)
        assert v.satisfied == bt.holds(f, trace[: t + 1])
    assert not m.exact


# ---------------------------------------------------------------- with the recover construction


def test_recover_refuses_through_the_same_hook():
    """recover refuses the bare-right U exactly as sound does: a δMonitor under auto/always, the
    construction's own error under never; the recover nodes and their log sit below the monitor."""
    from bt_engine.recover import RecoverFinally, RecoverTask

    tree = bt.compile_mission(UNTIL_BARE, "recover")
    mon = tree.root.children[0]
    assert isinstance(mon, MonitorDecorator) and [u.rule for u in mon.unkept] == ["M6/sound"]
    assert tree.recovery is not None and all(isinstance(t, RecoverTask) for t in tree.tasks)
    with pytest.raises(bt.MissionGrammarError, match="right operand of U"):
        bt.compile_mission(UNTIL_BARE, "recover", monitor="never")
    kd = bt.compile_mission("missions/keydoor.toml", "recover", monitor="always")
    assert kd.root.children[0].kind == "monitor" and not kd.root.children[0].unkept
    assert any(isinstance(n, RecoverFinally) for n in kd.nodes)
    assert {t.name: [o.name for _, o in t.links] for t in kd.tasks} == {  # type: ignore[attr-defined]
        "psi_key": [], "psi_door": ["psi_key"], "psi_prize": ["psi_door"]}


def test_the_knocked_key_is_recovered_under_a_monitor():
    """The monitor does not get in recover's way: the scripted knock re-opens ψKey and the
    mission succeeds on a trace that satisfies Ψ, as without the monitor."""
    from bt_engine.soundness import knock_key_states

    tree = bt.compile_mission("missions/keydoor.toml", "recover", monitor="always").record()
    for s in knock_key_states():
        tree.tick(s)
        if tree.done:
            break
    assert tree.status is S and len(tree.recovery) == 1
    assert tree.root.children[0].verdict.satisfied and bt.holds(tree.mission.formula, tree.trace)


@pytest.mark.parametrize("world", ["random", "fair", "slow"])
def test_recover_random_linked_missions_under_the_monitor(world):
    """Random linked missions with recover: nothing refused, some monitored, 0 violations."""
    rep = fuzz_random(120, 10, "recover", seed=16, general=0.5, world=world)
    assert rep.refused == 0 and rep.monitored > 0
    assert rep.violations == [] and rep.successes > 0


@pytest.mark.parametrize("key", ["u-left", "or-provider"])
def test_recover_shapes_reopen_and_keep_the_promise_under_the_monitor(key):
    """A recover shape with monitor="always": re-openings still happen, every success satisfies Ψ."""
    from bt_engine.soundness import RECOVER_SHAPES

    shape = next(s for s in RECOVER_SHAPES if s.key == key)
    rep = fuzz(shape.mission(), 600, "recover", disturb=0.1, monitor="always")
    assert rep.violations == [] and rep.successes > 100 and rep.recoveries > 0

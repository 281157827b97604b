"""BT node semantics, one tick at a time with scripted leaves."""

from __future__ import annotations

from collections.abc import Mapping

import bt_engine as bt
from bt_engine.nodes import (
    Action, Condition, Context, FinallyDecorator, LateGuard, MissionDecorator, Node, Parallel,
    PreconditionMemory, Selector, Sequence, TaskDecorator,
)
from bt_engine.planning import Feedback, Goal, PlannerRegistry

S, F, R, I = bt.Status.SUCCESS, bt.Status.FAILURE, bt.Status.RUNNING, bt.Status.IDLE


class Script(Node):
    """A leaf that returns the next status of its script each tick and counts ticks/resets."""

    __slots__ = ("script", "ticks", "resets")
    kind = "script"

    def __init__(self, *script: bt.Status, ctx: Context | None = None) -> None:
        super().__init__("script", (), ctx)
        self.script = list(script)
        self.ticks = 0
        self.resets = 0

    def tick(self, s: Mapping[str, bool]) -> bt.Status:
        st = self.script[min(self.ticks, len(self.script) - 1)]
        self.ticks += 1
        self.status = st
        return st

    def _clear(self) -> None:
        self.resets += 1


def run(node: Node, n: int, ctx: Context | None = None) -> list[bt.Status]:
    out = []
    for t in range(n):
        if ctx is not None:
            ctx.t = t
        out.append(node.tick({}))
    return out


def test_sequence_is_reactive():
    """Every tick starts at the first child again."""
    a, b = Script(S, S, F), Script(R, S, S)
    seq = Sequence("σ", [a, b], Context())
    assert run(seq, 3) == [R, S, F]
    assert a.ticks == 3 and b.ticks == 2


def test_sequence_halts_children_it_stops_ticking():
    """A running later child is reset when an earlier child stops succeeding."""
    a, b = Script(S, R), Script(R)
    seq = Sequence("σ", [a, b], Context())
    run(seq, 2)
    assert b.resets == 1 and b.status is I


def test_selector_first_non_failure_decides():
    """λ returns the first child that does not fail; FAILURE only when all fail."""
    a, b = Script(F, F, S), Script(R, F, S)
    sel = Selector("λ", [a, b], Context())
    assert run(sel, 3) == [R, F, S]


def test_parallel_ticks_all_children():
    """π: SUCCESS when all succeed, FAILURE when one fails, RUNNING otherwise; all ticked."""
    a, b = Script(S, S, F), Script(R, S, R)
    par = Parallel("π", [a, b], Context())
    assert run(par, 3) == [R, S, F]
    assert a.ticks == b.ticks == 3


def test_finally_resets_and_gives_up_after_theta():
    """δF: child FAILURE → reset + RUNNING up to θ times, then FAILURE for good."""
    child = Script(F)
    df = FinallyDecorator("F", child, Context(), theta=2)
    assert run(df, 4) == [R, R, F, F]
    assert child.resets == 3  # two retries, plus the reset that ends its planners


def test_finally_remembers_success():
    """Once its child succeeded δF succeeds without ticking it again."""
    child = Script(R, S, F)
    df = FinallyDecorator("F", child, Context(), theta=0)
    assert run(df, 4) == [R, S, S, S]
    assert child.ticks == 2


def test_mission_decorator_time_limit():
    """δMission passes statuses through and fails at its time limit."""
    ctx = Context()
    root = MissionDecorator("m", Script(R), ctx, time_limit=3)
    assert run(root, 4, ctx) == [R, R, R, F]


def test_precondition_memory_latches():
    """δF PrC remembers that the precondition held once."""
    ctx = Context()
    pre = PreconditionMemory("pre", Condition("p", lambda s: s.get("p", False), "p", ctx), ctx)
    assert pre.tick({"p": False}) is F
    assert pre.tick({"p": True}) is S
    assert pre.tick({"p": False}) is S
    pre.reset()
    assert pre.tick({"p": False}) is F


def test_action_alpha_rule():
    """α: SUCCESS when PoC and t ≤ T, RUNNING while ¬PoC and t < T, else FAILURE."""
    ctx = Context()
    act = Action("Action_X", lambda s: s.get("x", False), 2, ctx)
    seq = []
    for t, x in enumerate([False, False, False]):
        ctx.t = t
        seq.append(act.tick({"x": x}))
    assert seq == [R, R, F]
    act.reset()
    ctx.t = 10
    assert act.tick({"x": True}) is S


class Recorder:
    """A planner that records the calls it gets."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.calls: list[str] = []
        self.fail_after = fail_after
        self.polls = 0
        self.goal: Goal | None = None

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        self.calls.append("start")
        self.goal = goal

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        self.polls += 1
        self.calls.append("poll")
        return Feedback.FAILED if self.fail_after is not None and self.polls > self.fail_after else Feedback.RUNNING

    def cancel(self) -> None:
        self.calls.append("cancel")


def test_action_drives_its_planner():
    """Start on the first running tick, poll while running, cancel when the postcondition holds."""
    ctx = Context()
    act = Action("Action_X", lambda s: s.get("x", False), 10, ctx, task_name="X", post_text="x")
    p = Recorder()
    act.planner = p
    for t, x in enumerate([False, False, True]):
        ctx.t = t
        act.tick({"x": x})
    assert p.calls == ["start", "poll", "poll", "cancel"]
    assert p.goal is not None and p.goal.action == "Action_X" and p.goal.postcondition == "x"


def test_planner_failure_fails_the_action_and_halt_cancels():
    """A FAILED poll fails the node; a reset cancels a running planner."""
    ctx = Context()
    act = Action("Action_X", lambda s: False, 10, ctx)
    act.planner = Recorder(fail_after=1)
    assert act.tick({}) is R
    ctx.t = 1
    assert act.tick({}) is F
    assert act.planner.calls[-1] == "cancel"
    act2 = Action("Action_Y", lambda s: False, 10, ctx)
    act2.planner = Recorder()
    act2.tick({})
    act2.reset()
    assert act2.planner.calls == ["start", "poll", "cancel"]


def test_sticky_failure_in_the_sound_construction():
    """A sticky composite keeps FAILURE until reset; a plain one re-evaluates."""
    a = Script(F, S)
    assert run(Sequence("σ", [a], Context(), sticky=True), 2) == [F, F]
    b = Script(F, S)
    assert run(Sequence("σ", [b], Context()), 2) == [F, S]


def test_selector_never_starts_a_non_floating_child_late():
    """Sound selector: a bare alternative may only start on the selector's first tick."""
    ctx = Context()
    left, right = Script(R, F), Script(S)
    sel = Selector("λ", [left, right], ctx, sticky=True, floating=(True, False))
    assert run(sel, 2, ctx) == [R, F] and right.ticks == 0
    ctx2 = Context()
    left2, right2 = Script(F), Script(R, S)
    sel2 = Selector("λ", [left2, right2], ctx2, sticky=True, floating=(True, False))
    assert run(sel2, 2, ctx2) == [R, S]


def test_late_guard_checks_holding_constraint_only_mid_task():
    """The late guard passes on the task's first tick and after its first success."""
    ctx = Context()
    hc = Condition("hc", lambda s: s.get("h", False), "h", ctx)
    task = TaskDecorator("T", Script(R, R, S, S), ctx, sound=True)
    guard = LateGuard("g", hc, ctx, task)
    ctx.t = 0
    task.tick({})
    assert guard.tick({}) is S  # first tick: no HC needed
    ctx.t = 1
    task.tick({})
    assert guard.tick({}) is F  # mid-task, h false
    ctx.t = 2
    task.tick({})
    assert guard.tick({}) is S  # witnessed


def test_task_obligations_fail_a_finished_task():
    """Sound δPPATask: once succeeded, a broken G constraint fails it."""
    ctx = Context()
    task = TaskDecorator("T", Script(S), ctx, sound=True, obligations=[lambda s: s.get("h", False)])
    assert task.tick({"h": True}) is S
    assert task.tick({"h": False}) is F
    assert task.tick({"h": True}) is F  # sticky


def test_finally_guards_obligations_of_remembered_tasks():
    """Sound δF: a broken G obligation below a remembered success counts as a failure."""
    ctx = Context()
    task = TaskDecorator("T", Script(S), ctx, sound=True, obligations=[lambda s: s.get("h", False)])
    df = FinallyDecorator("F", task, ctx, theta=1, sound=True)
    assert df.tick({"h": True}) is S
    assert df.tick({"h": False}) is R  # reset, retry
    assert df.tick({"h": True}) is S


def test_registry_binds_by_name_and_rejects_unknown_actions():
    """An unknown action name fails when binding, not when ticking."""
    tree = bt.compile_mission("∨ (∧ true g) (∧ (∧ true true) (U true (∧ Action_G true)))")
    reg = PlannerRegistry()
    p = Recorder()
    reg.register("Action_G", p)
    tree.bind(reg)
    assert tree.actions[0].planner is p
    bad = PlannerRegistry()
    bad.register("Action_Nope", Recorder())
    try:
        tree.bind(bad)
    except bt.BindingError as e:
        assert "Action_Nope" in str(e)
    else:
        raise AssertionError("binding an unknown action must fail")

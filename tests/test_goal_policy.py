"""The RemotePlanner's send policy (services/goal_policy.py) without Zenoh: a list for the
wire, a hand-set clock, liveliness and answers fed in by hand."""

from __future__ import annotations

from bt_engine.planning import Feedback, Goal
from services.goal_policy import GoalPolicy, run_base

BASE = 1 << 16
TOKEN = "ns/@alive/planner/Action_a/"


class Clock:
    """Wall seconds that only move when the test says."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _policy(defer: bool = False, **kw) -> tuple[GoalPolicy, list[tuple[str, int]], Clock]:
    wire: list[tuple[str, int]] = []
    clock = Clock()
    p = GoalPolicy(lambda op, gid, _goal: wire.append((op, gid)), defer=defer, clock=clock, base=BASE, **kw)
    return p, wire, clock


def _goal(n: int = 1) -> Goal:
    return Goal("Action_a", "task", "a", goal_id=n)


def _sent(p: GoalPolicy, n: int = 1) -> None:
    """Planner p1 alive, goal ``n`` started and polled once (so sent, unless deferred)."""
    p.token(TOKEN + "p1", True)
    p.start(_goal(n), {})
    p.poll({})


def test_first_send_waits_for_a_planner_and_goes_out_once():
    p, wire, clock = _policy()
    p.start(_goal(), {})
    assert p.poll({}) is Feedback.RUNNING and wire == [] and p.state == "waiting"  # no planner alive: wait
    p.token(TOKEN + "p1", True)
    p.poll({})
    assert wire == [("start", BASE + 1)] and p.state == "sent" and p.sends == 1
    p.reply(BASE + 1, BASE + 1, True, "p1")
    assert p.state == "accepted" and p.accepted_by == "p1"
    for _ in range(5):  # answered and heard from: nothing more goes out
        clock.t += 1.0
        p.feedback(BASE + 1, "running", "p1")
        p.poll({})
    assert wire == [("start", BASE + 1)]
    assert p.describe() == {"alive": 1, "state": "running", "goal_id": BASE + 1, "by": "p1", "sends": 1,
                            "timeouts": 0, "error": ""}


def test_resent_when_the_planner_comes_back_while_the_goal_is_active():
    p, wire, _clock = _policy()
    _sent(p)
    p.reply(BASE + 1, BASE + 1, True, "p1")
    p.token(TOKEN + "p1", False)  # the planner that accepted it was killed
    assert p.poll({}) is Feedback.RUNNING and p.state == "waiting" and len(wire) == 1  # nobody to send to
    p.token(TOKEN + "p1", True)  # restarted (a new token, same instance name)
    p.poll({})
    assert wire == [("start", BASE + 1), ("start", BASE + 1)]  # the same goal id again
    p.poll({})
    assert len(wire) == 2  # once


def test_a_new_token_resends_a_start_nobody_answered_yet():
    p, wire, _clock = _policy()
    _sent(p)
    p.token(TOKEN + "p2", True)  # another planner appears before any reply
    p.poll({})
    assert wire == [("start", BASE + 1)] * 2
    p.reply(BASE + 1, BASE + 1, True, "p2")
    p.token(TOKEN + "p3", True)  # accepted: a further token changes nothing
    p.poll({})
    assert len(wire) == 2


def test_a_token_of_another_planner_going_away_changes_nothing():
    p, wire, _clock = _policy()
    p.token(TOKEN + "p1", True)
    p.token(TOKEN + "p2", True)
    p.start(_goal(), {})
    p.poll({})
    p.reply(BASE + 1, BASE + 1, True, "p1")
    p.token(TOKEN + "p2", False)
    p.poll({})
    assert wire == [("start", BASE + 1)] and p.accepted_by == "p1"


def test_no_resend_for_a_finished_goal():
    p, wire, clock = _policy()
    _sent(p)
    p.feedback(BASE + 1, "done", "p1")
    assert p.poll({}) is Feedback.DONE
    clock.t += 60.0  # long silent, planner restarted: a done goal is not sent again
    p.token(TOKEN + "p1", False)
    p.token(TOKEN + "p1", True)
    assert p.poll({}) is Feedback.DONE and wire == [("start", BASE + 1)]
    p.cancel()  # the node ended: the goal is cancelled, and then nothing at all
    p.token(TOKEN + "p2", True)
    clock.t += 60.0
    assert p.poll({}) is Feedback.RUNNING
    assert wire == [("start", BASE + 1), ("cancel", BASE + 1)] and p.state == "idle"


def test_cancel_on_halt():
    p, wire, _clock = _policy()
    _sent(p, 7)
    p.cancel()
    assert wire == [("start", BASE + 7), ("cancel", BASE + 7)] and p.goal is None
    p.cancel()  # a second halt: nothing to cancel
    assert len(wire) == 2


def test_stale_feedback_and_replies_are_ignored():
    p, wire, _clock = _policy()
    _sent(p)
    p.cancel()
    p.start(_goal(2), {})
    p.poll({})
    p.feedback(BASE + 1, "done", "p1")  # the old goal's feedback
    p.reply(BASE + 1, BASE + 1, True, "p1")  # the old goal's reply
    p.reply(BASE + 2, BASE + 1, True, "p1")  # a reply naming another goal than the query's
    p.feedback(2, "done", "p1")  # the tree's id without this run's base (another ticker's goal)
    assert p.stale_feedback == 4 and p.state == "sent" and p.accepted_by is None
    assert p.poll({}) is Feedback.RUNNING
    p.feedback(BASE + 2, "done", "p1")
    assert p.poll({}) is Feedback.DONE
    assert wire == [("start", BASE + 1), ("cancel", BASE + 1), ("start", BASE + 2)]


def test_resent_after_reply_timeout_and_after_silence_then_failed():
    p, wire, clock = _policy(reply_timeout=2.0, feedback_timeout=5.0, max_resends=2)
    _sent(p)
    clock.t += 1.9
    p.poll({})
    assert len(wire) == 1  # within the reply time-out
    clock.t += 0.2
    p.poll({})
    assert len(wire) == 2  # no reply in 2 s: again
    p.reply(BASE + 1, BASE + 1, True, "p1")
    for n in (3, 4):  # accepted, then silent for longer than feedback_timeout: again, max_resends times
        clock.t += 5.1
        assert p.poll({}) is Feedback.RUNNING
        assert len(wire) == n and p.resends == n - 2
        p.reply(BASE + 1, BASE + 1, True, "p1")
    clock.t += 5.1
    assert p.poll({}) is Feedback.FAILED and p.state == "failed" and "silent" in p.error
    assert p.poll({}) is Feedback.FAILED and len(wire) == 4


def test_feedback_resets_the_silence_count():
    p, wire, clock = _policy(feedback_timeout=5.0, max_resends=1)
    _sent(p)
    p.reply(BASE + 1, BASE + 1, True, "p1")
    clock.t += 5.1
    p.poll({})
    assert p.resends == 1 and len(wire) == 2
    p.feedback(BASE + 1, "running", "p1")
    assert p.resends == 0
    clock.t += 5.1
    assert p.poll({}) is Feedback.RUNNING and len(wire) == 3  # a fresh silence, not the second in a row


def test_a_rejected_goal_is_sent_again_after_the_reply_timeout():
    p, wire, clock = _policy(reply_timeout=2.0)
    _sent(p)
    p.reply(BASE + 1, BASE + 1, False, "p1", "malformed goal")
    assert p.state == "rejected" and p.error == "malformed goal" and p.poll({}) is Feedback.RUNNING
    clock.t += 2.1
    p.poll({})
    assert len(wire) == 2


def test_deferred_sends_go_out_at_flush():
    p, wire, _clock = _policy(defer=True)
    _sent(p)
    assert wire == []  # nothing inside the tick
    p.flush()
    assert wire == [("start", BASE + 1)]
    p.cancel()
    assert len(wire) == 1
    p.flush()
    assert wire == [("start", BASE + 1), ("cancel", BASE + 1)]


def test_deferred_start_and_halt_in_one_tick_never_reach_the_wire():
    p, wire, _clock = _policy(defer=True)
    _sent(p)
    p.cancel()
    p.flush()
    assert wire == [] and p.sends == 0
    p.start(_goal(2), {})  # a cancel of a goal never sent, from a later tick: not sent either
    p.cancel()
    p.flush()
    assert wire == []


def test_reply_time_outs_are_counted():
    p, _wire, _clock = _policy()
    p.reply_timed_out()
    p.reply_timed_out()
    assert p.describe()["timeouts"] == 2


def test_the_run_base_keeps_the_trees_ids_apart():
    a, b = run_base(lambda: 1000.0), run_base(lambda: 1000.5)  # two tickers started half a second apart
    assert a % (1 << 16) == 0 and b - a == 500 << 16  # room for 65535 goals each

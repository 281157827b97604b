"""The lock-step barrier's rule without Zenoh (services/lockstep.py): who is waited for at
which step as participants join, acknowledge, leave, rejoin and stall."""

from __future__ import annotations

import pytest

from services.common import Stop
from services.lockstep import Barrier, SimSync

P, T, D = "sense/perception/1", "decide/ticker/7", "observe/disturber/9"


def test_one_there_before_the_first_step_is_waited_for_from_it_one_joining_later_from_its_first_ack():
    b = Barrier()
    b.join(T)  # before step 0 (the held start)
    b.begin(0)
    assert b.waiting(0, "decide") == [T]
    b.join(P)  # joined while step 0 was out (a restart): the next step may be none of its business
    b.begin(1)
    assert b.waiting(1, "sense") == []  # step 1 is no frame step: perception is not waited for
    b.ack(P, 10, 20)  # its first frame answered
    for step in range(11, 20):
        b.begin(step)
        assert b.waiting(step, "sense") == [], step
    b.begin(20)
    assert b.waiting(20, "sense") == [P]


def test_next_skips_the_steps_a_participant_does_not_need():
    b = Barrier()
    b.join(T)
    b.begin(0)
    assert b.waiting(0, "decide") == [T]
    assert b.waiting(0, "sense") == []  # stages are apart
    b.ack(T, 0, 10)  # its next tick is at step 10
    for step in range(1, 10):
        b.begin(step)
        assert b.waiting(step, "decide") == [], step
    b.begin(10)
    assert b.waiting(10, "decide") == [T]


def test_a_participant_that_leaves_is_no_longer_waited_for_and_a_restart_rejoins_at_its_first_ack():
    b = Barrier()
    b.join(P)
    b.begin(0)
    b.ack(P, 0, 1)
    b.begin(1)
    assert b.waiting(1, "sense") == [P]
    b.leave(P)  # died mid-step: the barrier releases
    assert b.waiting(1, "sense") == []
    b.join(P)  # restarted while step 1 is out
    b.begin(2)
    assert b.waiting(2, "sense") == []
    b.ack(P, 2, 3)  # its first step answered: from now on waited for
    b.begin(3)
    assert b.waiting(3, "sense") == [P]


def test_an_ack_before_the_token_joins_and_an_old_ack_changes_nothing():
    b = Barrier()
    b.begin(0)
    b.ack(D, 0, 1)  # its token's event not seen yet
    b.begin(1)
    assert b.waiting(1, "observe") == [D]
    b.ack(D, 0, 1)  # a late duplicate of an older ack
    assert b.waiting(1, "observe") == [D]
    b.join(D)  # the token event after its ack: nothing changes
    assert b.waiting(1, "observe") == [D]


def test_a_reset_makes_everyone_due_at_the_new_step_0():
    b = Barrier()
    b.join(P)
    b.join(T)
    b.begin(0)
    b.ack(P, 400, 401)
    b.ack(T, 400, 410)
    b.reset()
    b.begin(0)
    assert b.waiting(0, "sense") == [P] and b.waiting(0, "decide") == [T]


def test_present_names_the_expected_participants_missing():
    b = Barrier()
    b.join(P)
    assert b.present(["perception", "planner", "ticker"]) == ["planner", "ticker"]


def test_a_stage_that_is_not_one_is_refused():
    with pytest.raises(ValueError, match="stage"):
        Barrier().join("nowhere/x/1")


class _FakeSession:
    """Just enough of a zenoh session for SimSync's wait loop (no network)."""

    class _Decl:
        def undeclare(self) -> None:
            pass

        def put(self, _payload) -> None:
            self.puts = getattr(self, "puts", 0) + 1

    def liveliness(self):
        return self

    def declare_subscriber(self, *_a, **_k):
        return self._Decl()

    def declare_publisher(self, *_a, **_k):
        self.pub = self._Decl()
        return self.pub


class _Log:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, fmt, *args) -> None:
        self.lines.append(fmt % args)

    warning = info


def test_a_silent_participant_is_named_and_still_waited_for():
    from services.keys import Keys, Rejects

    clock = [0.0]
    log = _Log()
    sync = SimSync(_FakeSession(), Keys("t"), Rejects(), log, timeout=5.0, wall=lambda: clock[0])
    sync.barrier.join(P)
    sync.begin(0)
    stop = Stop()
    turns = []

    def serve() -> bool:  # the sim serves control meanwhile; the wall clock runs on
        clock[0] += 1.0
        turns.append(clock[0])
        if clock[0] >= 12:
            sync.barrier.ack(P, 0, 1)
        return False

    assert sync.wait(0, "sense", serve, stop)
    assert [s.who for s in sync.stalls] == [(P,), (P,)]  # named at 5 s and 10 s, never given up on
    assert any("alive but silent" in line for line in log.lines)
    assert len(turns) >= 12


def test_a_reset_cuts_a_wait_short():
    from services.keys import Keys, Rejects

    sync = SimSync(_FakeSession(), Keys("t"), Rejects(), _Log())
    sync.barrier.join(T)
    sync.begin(0)
    assert not sync.wait(0, "decide", lambda: True, Stop())


def test_a_last_ack_handed_over_after_the_token_went_joins_nobody():
    """Zenoh may deliver a participant's last ack after its token's DELETE (other threads)."""
    b = Barrier()
    b.join(T)
    b.begin(0)
    b.leave(T)
    b.ack(T, 0, 10)
    b.reset()
    b.begin(0)
    assert b.waiting(0, "decide") == []
    b.join(T)  # the same name back (a restart): waited for again from its first ack
    b.ack(T, 1, 2)
    b.begin(2)
    assert b.waiting(2, "decide") == [T]


def test_the_ticker_asks_to_be_waited_for_at_the_first_step_at_or_after_its_next_tick():
    """A period off the 20 Hz grid rounds up: the sim never waits for a ticker at a step
    before the time it waits for (that would hold both for ever)."""
    from services.clock import SimTime

    st = SimTime()
    st.update(1.0, 20, 20.0)
    assert st.step_at(1.5) == 30 and st.step_at(1.5 - 1e-12) == 30 and st.step_at(1.5 + 1e-12) == 30
    assert st.step_at(1.33) == 27  # 1.35 s: the first step at or after 1.33 s
    assert st.step_at(1.0) == 21  # never the current step again

"""The client side of the planner protocol, free of Zenoh: when a goal goes out, when it goes
out again, when it is cancelled, and what an answer means (services/remote.py wires it to
Zenoh; tests drive it by hand).

- goal ids on the wire are ``base`` plus the tree's goal id: a restarted ticker (whose tree
  counts from 1 again) picks another base and never reuses a live goal's id;
- a goal is sent at the first ``poll`` with a planner alive, and again when no reply came
  within ``reply_timeout``, when the planner that accepted it vanished and a planner is
  (again) available (a new liveliness token), or when it stayed silent for
  ``feedback_timeout`` (a hung planner keeps its token for ~10 s); after ``max_resends``
  silent resends in a row the planner counts as failed;
- feedback and replies for another goal id than the current one are ignored (counted in
  ``stale_feedback``);
- ``cancel`` (the node was halted, failed or succeeded) sends a cancel for the goal; after
  it nothing is sent again for that goal;
- with ``defer=True`` nothing goes out inside a tick: :meth:`flush` after the tick sends
  what the tick decided, less a start cancelled in the same tick and a cancel of a goal
  no planner was ever told of.

The transport is injected: ``send(op, wire_goal_id, goal)`` puts a start or cancel on the
wire; the liveliness and message callbacks of the transport call :meth:`token`,
:meth:`feedback`, :meth:`reply` and :meth:`reply_timed_out`, from any thread (they take the
lock; ``send`` is called outside it). ``clock`` is the wall clock of the silences
(``time.monotonic``): a dead process is dead in wall time.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping

from bt_engine.planning import Feedback, Goal

__all__ = ["GoalPolicy", "Send", "run_base"]

Send = Callable[[str, int, Goal], None]
"""``send(op, wire_goal_id, goal)``: put a ``start`` or ``cancel`` on the wire."""


def run_base(wall: Callable[[], float] = time.time) -> int:
    """A run-unique base for the wire goal ids (milliseconds of the wall clock, shifted)."""
    return (int(wall() * 1000) % (1 << 40)) << 16


class GoalPolicy:
    """One action node's goal, as the planner protocol wants it sent (see the module docstring)."""

    def __init__(self, send: Send, reply_timeout: float = 2.0, feedback_timeout: float = 5.0, max_resends: int = 3,
                 defer: bool = False, clock: Callable[[], float] = time.monotonic, base: int | None = None) -> None:
        self._transport = send
        self.reply_timeout, self.feedback_timeout, self.max_resends = reply_timeout, feedback_timeout, max_resends
        self.defer, self.clock = defer, clock
        self.base = run_base() if base is None else base
        self._lock = threading.Lock()
        self.alive: set[str] = set()  # the planners' liveliness keys
        self.epoch = 0  # bumped whenever a planner token appears
        self.goal: Goal | None = None
        self.sent_at: float | None = None
        self.sent_epoch = -1
        self.accepted_by: str | None = None
        self.last_heard = 0.0
        self.state = "idle"
        self.error = ""
        self.resends = 0
        self.sends = 0
        self.stale_feedback = 0
        self.timeouts = 0  # goal queries no planner answered within reply_timeout
        self._pending: list[tuple[str, Goal]] = []  # decided this tick, sent by flush()
        self._on_wire: int | None = None  # the goal id a planner may know of (a start went out)

    def wire_id(self, goal: Goal) -> int:
        return self.base + goal.goal_id

    # ---- what the transport hears (any thread)

    def token(self, key: str, present: bool) -> None:
        """A planner's liveliness token ``…/<instance>`` appeared (``present``) or went away."""
        with self._lock:
            if present:
                self.alive.add(key)
                self.epoch += 1
            else:
                self.alive.discard(key)
                if self.accepted_by == key.rsplit("/", 1)[-1]:
                    self.accepted_by = None  # resend when a planner is back
                    self.sent_at = None

    def feedback(self, goal_id: int, state: str, planner: str, error: str = "") -> None:
        """A feedback message (``goal_id`` as on the wire)."""
        with self._lock:
            if self.goal is None or goal_id != self.wire_id(self.goal):
                self.stale_feedback += 1
                return
            self.last_heard = self.clock()
            self.resends = 0
            self.accepted_by = planner
            self.state = state
            self.error = error

    def reply(self, sent_id: int, goal_id: int, accepted: bool, planner: str, msg: str = "") -> None:
        """The reply to the goal query sent for ``sent_id``, naming ``goal_id``."""
        with self._lock:
            if self.goal is None or goal_id != sent_id or sent_id != self.wire_id(self.goal):
                self.stale_feedback += 1
                return
            self.last_heard = self.clock()
            if accepted:
                self.accepted_by = planner
                if self.state in ("idle", "sent"):
                    self.state = "accepted"
            else:
                self.state = "rejected"
                self.error = msg

    def reply_timed_out(self) -> None:
        """No planner answered a goal query in time (a cut link, a busy planner)."""
        with self._lock:
            self.timeouts += 1

    # ---- sending

    def _send(self, op: str, goal: Goal) -> None:
        if self.defer:
            self._pending.append((op, goal))
        else:
            self._put(op, goal)

    def flush(self) -> None:
        """Send what this tick decided; a start cancelled in the same tick is never sent."""
        pending, self._pending = self._pending, []
        for i, (op, goal) in enumerate(pending):
            later = [o for o, g in pending[i + 1:] if g.goal_id == goal.goal_id]
            if op == "start" and "cancel" in later:
                continue
            if op == "cancel" and self._on_wire != goal.goal_id:
                continue  # no planner was ever told of it
            self._put(op, goal)

    def _put(self, op: str, goal: Goal) -> None:
        if op == "start":
            self._on_wire = goal.goal_id
            self.sends += 1
        self._transport(op, self.wire_id(goal), goal)

    # ---- the planner protocol

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        with self._lock:
            self.goal = goal
            self.sent_at = None
            self.accepted_by = None
            self.state = "idle"
            self.error = ""
            self.resends = 0

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        now = self.clock()
        send = False
        with self._lock:
            goal = self.goal
            if goal is None:
                return Feedback.RUNNING
            if self.state == "failed":
                return Feedback.FAILED
            if self.state == "done":
                return Feedback.DONE
            if not self.alive:
                self.state = "waiting"  # no planner: wait (the node's time limit bounds this)
                return Feedback.RUNNING
            if self.sent_at is None or self.sent_epoch != self.epoch and self.accepted_by is None:
                send = True
            elif self.accepted_by is None and now - self.sent_at > self.reply_timeout:
                send = True
            elif self.accepted_by is not None and now - max(self.last_heard, self.sent_at) > self.feedback_timeout:
                self.resends += 1
                if self.resends > self.max_resends:
                    self.state = "failed"
                    self.error = f"planner silent for {self.resends} × {self.feedback_timeout:.0f} s"
                    return Feedback.FAILED
                self.accepted_by = None
                send = True
            if send:
                self.sent_at = now
                self.sent_epoch = self.epoch
                if self.state in ("idle", "waiting"):
                    self.state = "sent"
        if send:
            self._send("start", goal)
        return Feedback.RUNNING

    def cancel(self) -> None:
        with self._lock:
            goal, self.goal = self.goal, None
            self.state = "idle"
            self.accepted_by = None
        if goal is not None:
            self._send("cancel", goal)

    def describe(self) -> dict:
        with self._lock:
            return {"alive": len(self.alive), "state": self.state, "goal_id": self.wire_id(self.goal) if self.goal else 0,
                    "by": self.accepted_by or "", "sends": self.sends, "timeouts": self.timeouts, "error": self.error}

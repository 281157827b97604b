"""RemotePlanner: the bt_engine planner protocol (start/poll/cancel) over Zenoh.

- availability: liveliness tokens ``<ns>/@alive/planner/<action>/<instance>`` (history on,
  so tokens declared before we subscribed count);
- a goal goes out as ``session.get(<ns>/planner/<action>, payload=goal)`` with a reply
  callback (never waits inside a tick); the reply says accepted or not;
- feedback arrives on ``<ns>/planner/<action>/feedback``; feedback or replies for another
  goal id than the current one are ignored (counted in ``stale_feedback``);
- the goal is sent again when no reply came within ``reply_timeout``, when the planner that
  accepted it vanished and a planner is (again) available, or when it stayed silent for
  ``feedback_timeout`` (a hung planner keeps its token for ~10 s); after ``max_resends``
  silent resends in a row the planner counts as failed (the action node fails, the tree
  reacts: δF retries);
- ``cancel`` (the node was halted, failed or succeeded) sends a cancel for the goal id.
- with ``defer=True`` (the ticker) nothing goes on the wire inside a tick: ``flush()`` after
  the tick sends what the tick decided. A goal started and halted in the same tick (a
  parallel ticks the action before the condition beside it fails) then costs nothing: the
  planner never sees a start it would have to cancel a millisecond later.

All Zenoh callbacks only set fields under a lock; ``poll`` reads them.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping

from bt_engine.planning import Feedback, Goal

from .keys import Keys, Rejects, encode

__all__ = ["RemotePlanner"]

log = logging.getLogger("ltlfbt.remote")


class RemotePlanner:
    """One action node's planner, served by whichever planner process holds its token."""

    def __init__(self, session, keys: Keys, action: str, rejects: Rejects | None = None,
                 reply_timeout: float = 2.0, feedback_timeout: float = 5.0, max_resends: int = 3,
                 on_send=None, defer: bool = False) -> None:
        import zenoh

        self._zenoh = zenoh
        self.session = session
        self.keys = keys
        self.action = action
        self.rejects = rejects or Rejects(log)
        self.reply_timeout = reply_timeout
        self.feedback_timeout = feedback_timeout
        self.max_resends = max_resends
        self.on_send = on_send  # hook for benchmarks: called with (op, goal_id) as a goal/cancel is sent
        self._lock = threading.Lock()
        self.alive: set[str] = set()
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
        self.defer = defer
        self._pending: list[tuple[str, Goal]] = []  # decided this tick, sent by flush()
        self._on_wire: int | None = None  # the goal id a planner may know of (a start went out)
        # Goal ids on the wire: this ticker's run-unique base plus the tree's goal id, so that
        # a restarted ticker (whose tree counts from 1 again) never reuses a live goal's id.
        self.base = (int(time.time() * 1000) % (1 << 40)) << 16
        self._subs = [
            session.liveliness().declare_subscriber(keys.alive_planners(action), self._on_token, history=True),
            session.declare_subscriber(keys.feedback(action), self._on_feedback),
        ]

    # ---- Zenoh callbacks (other threads)

    def _on_token(self, sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == self._zenoh.SampleKind.PUT:
                self.alive.add(key)
                self.epoch += 1
            else:
                self.alive.discard(key)
                inst = key.rsplit("/", 1)[-1]
                if self.accepted_by == inst:
                    self.accepted_by = None  # resend when a planner is back
                    self.sent_at = None

    def _on_feedback(self, sample) -> None:
        msg = self.rejects.decode("feedback", sample.payload, str(sample.key_expr))
        if msg is None:
            return
        with self._lock:
            if self.goal is None or msg["goal_id"] != self.base + self.goal.goal_id:
                self.stale_feedback += 1
                return
            self.last_heard = time.monotonic()
            self.resends = 0
            self.accepted_by = msg["planner"]
            self.state = msg["state"]
            self.error = msg.get("error", "")

    def _on_reply(self, goal_id: int, reply) -> None:
        try:
            ok = reply.ok
        except Exception:  # noqa: BLE001 - an error reply
            ok = None
        if ok is None:
            try:
                text = reply.err.payload.to_string()
            except Exception:  # noqa: BLE001
                text = ""
            if text == "Timeout":  # no planner answered in time (a cut link, a busy planner): not malformed
                with self._lock:
                    self.timeouts += 1
            else:
                self.rejects.add(f"{self.keys.planner(self.action)} (error reply)", text or "error reply")
            return
        msg = self.rejects.decode("goal_reply", ok.payload, f"reply on {ok.key_expr}")
        if msg is None:
            return
        with self._lock:
            if self.goal is None or msg["goal_id"] != goal_id or goal_id != self.base + self.goal.goal_id:
                self.stale_feedback += 1
                return
            self.last_heard = time.monotonic()
            if msg["accepted"]:
                self.accepted_by = msg["planner"]
                if self.state in ("idle", "sent"):
                    self.state = "accepted"
            else:
                self.state = "rejected"
                self.error = msg.get("msg", "")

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
        gid = self.base + goal.goal_id
        payload = encode("goal", op=op, goal_id=gid, action=goal.action, task=goal.task,
                         postcondition=goal.postcondition, params=dict(goal.params), sent=time.time())
        if self.on_send:
            self.on_send(op, gid)
        try:
            self.session.get(self.keys.planner(self.action), handler=lambda r: self._on_reply(gid, r),
                             payload=payload, consolidation=self._zenoh.ConsolidationMode.NONE,
                             timeout=self.reply_timeout)
        except Exception as exc:  # noqa: BLE001 - a closed session or a transport error: retried later
            log.warning("%s: sending %s failed: %s", self.action, op, exc)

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
        now = time.monotonic()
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
            return {"alive": len(self.alive), "state": self.state, "goal_id": self.base + self.goal.goal_id if self.goal else 0,
                    "by": self.accepted_by or "", "sends": self.sends, "timeouts": self.timeouts, "error": self.error}

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001
                pass

"""RemotePlanner: the bt_engine planner protocol (start/poll/cancel) over Zenoh.

The policy — goal ids, when a goal is sent and sent again, cancels, deferred sends, what a
reply or feedback means — is :class:`services.goal_policy.GoalPolicy` (no Zenoh; tested on
its own). This class only wires it to the key space:

- availability: liveliness tokens ``<ns>/@alive/planner/<action>/<instance>`` (history on,
  so tokens declared before we subscribed count) → :meth:`GoalPolicy.token`;
- a goal goes out as ``session.get(<ns>/planner/<action>, payload=goal)`` with a reply
  callback (never waits inside a tick); the reply → :meth:`GoalPolicy.reply`, a ``Timeout``
  error reply → :meth:`GoalPolicy.reply_timed_out`, another error reply is counted as rejected;
- feedback on ``<ns>/planner/<action>/feedback`` → :meth:`GoalPolicy.feedback`.

All Zenoh callbacks only hand decoded fields to the policy (which locks); ``poll`` reads them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping

from bt_engine.planning import Feedback, Goal

from .goal_policy import GoalPolicy
from .keys import Keys, Rejects, encode

__all__ = ["RemotePlanner"]

log = logging.getLogger("ltlfbt.remote")


class RemotePlanner:
    """One action node's planner, served by whichever planner process holds its token."""

    def __init__(self, session, keys: Keys, action: str, rejects: Rejects | None = None,
                 reply_timeout: float = 2.0, feedback_timeout: float = 5.0, max_resends: int = 3,
                 on_send: Callable[[str, int], None] | None = None, defer: bool = False) -> None:
        import zenoh

        self._zenoh = zenoh
        self.session, self.keys, self.action = session, keys, action
        self.rejects = rejects or Rejects(log)
        self.reply_timeout = reply_timeout
        self.on_send = on_send  # hook for benchmarks: called with (op, goal_id) as a goal/cancel is sent
        self.policy = GoalPolicy(self._put, reply_timeout, feedback_timeout, max_resends, defer)
        self._subs = [
            session.liveliness().declare_subscriber(keys.alive_planners(action), self._on_token, history=True),
            session.declare_subscriber(keys.feedback(action), self._on_feedback),
        ]

    # ---- Zenoh callbacks (other threads)

    def _on_token(self, sample) -> None:
        self.policy.token(str(sample.key_expr), sample.kind == self._zenoh.SampleKind.PUT)

    def _on_feedback(self, sample) -> None:
        msg = self.rejects.decode("feedback", sample.payload, str(sample.key_expr))
        if msg is not None:
            self.policy.feedback(msg["goal_id"], msg["state"], msg["planner"], msg.get("error", ""))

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
                self.policy.reply_timed_out()
            else:
                self.rejects.add(f"{self.keys.planner(self.action)} (error reply)", text or "error reply")
            return
        msg = self.rejects.decode("goal_reply", ok.payload, f"reply on {ok.key_expr}")
        if msg is not None:
            self.policy.reply(goal_id, msg["goal_id"], msg["accepted"], msg["planner"], msg.get("msg", ""))

    # ---- the transport of GoalPolicy

    def _put(self, op: str, gid: int, goal: Goal) -> None:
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

    # ---- the planner protocol (the policy's)

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        self.policy.start(goal, state)

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        return self.policy.poll(state)

    def cancel(self) -> None:
        self.policy.cancel()

    def flush(self) -> None:
        """Send what this tick decided (``defer=True``)."""
        self.policy.flush()

    @property
    def error(self) -> str:
        """The error the planner reports for the current goal ("" while none): the if-else
        baseline ends its skill on it (planners/baseline_keydoor.py), as on SkillPlanner."""
        return self.policy.error

    def describe(self) -> dict:
        return self.policy.describe()

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001
                pass

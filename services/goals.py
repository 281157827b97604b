"""The planner side of the goal protocol, shared by every planner service.

One queryable per action (``<ns>/planner/<action>``), one feedback publisher per action,
one liveliness token per action. A ``start`` for a new goal replaces the active one (one
planner, one goal at a time); a ``start`` for the active goal is acknowledged again (the
ticker re-sends after a restart or a silence); a ``cancel`` for the active goal ends it;
anything malformed is answered ``accepted: false`` and counted.

Dead-man rule: when the ticker's liveliness token (``<ns>/@alive/ticker``) goes away — the
ticker exited, was killed, or was cut off for longer than the Zenoh lease — the active goal
is dropped and the robot stops where it is (``why="ticker-gone"``: a protective stop, grip
kept, no retreat that could drop what it holds): no robot keeps moving for a mission nobody
supervises. A ticker that comes back re-sends its goal (services/remote.py) and the planner
takes it up, from where the arm stopped.

The desk also owns the planner process's :class:`~services.health.Health` (goals in,
feedback out; the planner counts the rest through ``desk.health``).
"""

from __future__ import annotations

from collections.abc import Callable

from bt_engine.planning import Goal

from .health import Health
from .keys import Keys, Rejects, encode

__all__ = ["GoalBook", "GoalDesk"]


class GoalBook:
    """The desk's goal state machine without Zenoh: one goal message in, the reply and the
    feedback states out (what :class:`GoalDesk` puts on the wire, and what the one-process
    pipeline, experiments/keydoor_pipeline.py, hands the ticker's policy directly)."""

    def __init__(self, instance: str, log, on_end: Callable[[str, Goal, str], None] | None = None) -> None:
        self.instance, self.log = instance, log
        self.on_end = on_end  # called with (action, goal, why) when the active goal ends: cancel, replaced, ticker-gone
        self.active: str | None = None
        self.goal: Goal | None = None

    def end(self, why: str = "cancel") -> None:
        """Forget the active goal (after telling ``on_end`` why)."""
        if self.active is not None and self.goal is not None and self.on_end is not None:
            self.on_end(self.active, self.goal, why)
        self.active, self.goal = None, None

    def serve(self, action: str, msg: dict | None) -> tuple[dict, list[tuple[int, str]]]:
        """A decoded goal message for ``action`` (None: undecodable): the ``goal_reply`` fields
        and the feedback to publish as (goal id, state)."""
        if msg is None or msg["action"] != action:
            return dict(accepted=False, goal_id=msg["goal_id"] if msg else 0, planner=self.instance,
                        msg="malformed goal"), []
        gid = msg["goal_id"]
        mine = self.goal is not None and self.goal.goal_id == gid and self.active == action
        reply = dict(accepted=True, goal_id=gid, planner=self.instance)
        if msg["op"] == "cancel":
            if not mine:
                return reply, []
            self.end()
            self.log.info("%s: goal %d cancelled", action, gid)
            return reply, [(gid, "cancelled")]
        if not mine:
            self.end("replaced")  # one planner, one goal: a new goal replaces the old one
            self.active = action
            self.goal = Goal(action, msg.get("task", ""), msg.get("postcondition", ""), goal_id=gid,
                             params=msg.get("params", {}))
            self.log.info("%s: goal %d accepted", action, gid)
        return reply, [(gid, "accepted")]


class GoalDesk:
    """Serves goals for ``actions``; ``active``/``goal`` say what the planner should do now."""

    def __init__(self, session, keys: Keys, actions: tuple[str, ...], instance: str, rejects: Rejects, log,
                 on_end: Callable[[str, Goal, str], None] | None = None) -> None:
        import zenoh

        self.keys, self.instance, self.rejects, self.log = keys, instance, rejects, log
        self.book = GoalBook(instance, log, on_end)
        self.queryables = {a: session.declare_queryable(keys.planner(a), zenoh.handlers.FifoChannel(32)) for a in actions}
        self.publishers = {a: session.declare_publisher(keys.feedback(a)) for a in actions}
        self.tokens = [session.liveliness().declare_token(keys.alive("planner", a, instance)) for a in actions]
        self.health = Health(session, keys, "planner", instance, rejects)
        self._ticker_gone = False  # set from a Zenoh thread, acted on in serve_pending
        self._ticker_sub = session.liveliness().declare_subscriber(keys.alive("ticker"), self._on_ticker, history=True)

    def _on_ticker(self, sample) -> None:
        import zenoh

        if sample.kind == zenoh.SampleKind.DELETE:
            self._ticker_gone = True

    def feedback(self, action: str, goal_id: int, state: str, error: str = "", **extra) -> None:
        """Publish the state of a goal."""
        self.publishers[action].put(encode("feedback", goal_id=goal_id, state=state, planner=self.instance,
                                           error=error, **extra))
        self.health.sent("feedback")

    @property
    def active(self) -> str | None:
        """The action whose goal the planner works on now."""
        return self.book.active

    @property
    def goal(self) -> Goal | None:
        return self.book.goal

    def end(self, why: str = "cancel") -> None:
        """Forget the active goal (after telling ``on_end`` why)."""
        self.book.end(why)

    def serve_pending(self) -> bool:
        """Answer every query waiting; True when there was one."""
        busy = False
        if self._ticker_gone:
            self._ticker_gone = False
            if self.active is not None and self.goal is not None:
                self.log.warning("%s: the ticker is gone: goal %d dropped, arm held where it is", self.active,
                                 self.goal.goal_id)
                self.end("ticker-gone")
        for action, q in self.queryables.items():
            while (query := q.try_recv()) is not None:
                self.health.got("goal")
                self._serve(action, query)
                busy = True
        return busy

    def _serve(self, action: str, query) -> None:
        with query:
            msg = self.rejects.decode("goal", query.payload if query.payload is not None else b"", f"goal on {query.key_expr}")
            reply, feedback = self.book.serve(action, msg)
            query.reply(query.key_expr, encode("goal_reply", **reply))
            for gid, state in feedback:
                self.feedback(action, gid, state)

    def close(self) -> None:
        """Stop the health beat, drop the liveliness tokens."""
        self.health.close()
        self._ticker_sub.undeclare()
        for t in self.tokens:
            t.undeclare()

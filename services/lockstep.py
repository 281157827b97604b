"""Lock-step: the sim advances to step N+1 only once every live participant has acknowledged
step N, as CARLA's synchronous mode, Gazebo's lockstep or ROS ``use_sim_time`` with a
waiting clock — so a run depends on the seed, never on how busy the machine was.

A *participant* is a process whose output the next step depends on. It declares a liveliness
token ``<ns>/@sync/<stage>/<name>/<instance>`` and, once it has consumed a step's messages and
published what it computes from them, puts an ack on ``<ns>/sync/ack/<stage>/<name>/<instance>``
(``step``, ``next``: the first step it must be waited for again; the key says who, so the
secure profile lets each role acknowledge only for itself). One step of the sim, in order:

1. publish ``sim/joints``, ``sim/camera/head`` (its frame steps), ``sim/state``;
2. wait for the ``sense`` participants due (perception at a frame step, every planner at
   every step: its command for step N is applied at N+1);
3. publish ``sim/clock``; wait for the ``decide`` participants due (the ticker or the
   baseline at a tick: what it reads at sim time t is what perception and the planner made
   of the newest frame at or before t, and the goals a tick sends are in the planner before
   step N+1 is published);
4. publish ``sim/sync`` (``stage: observe``) when an ``observe`` participant is due (the
   disturber, the study's watcher: they read the tick's ``bt/status`` and may ask
   ``sim/control`` for a disturbance, which the sim serves while it waits) and wait for it.

Every message of a stage is published before its participants' acks, and a Zenoh link and
the router are FIFO, so a participant that starts a later stage has every earlier output.

Faults: a participant whose token goes (it died) leaves the barrier at once; one that comes
back is waited for again from its first ack (one there before the first step — the held start,
a reset — from that step). One alive but silent past ``--sync-timeout``
wall seconds is named in the sim's log and on ``<ns>/sync/stall`` (the ticker's
``summary.json`` lists them as ``sync_stalls``), and the sim keeps waiting for it: never a
silent free-run.

:class:`Barrier` is the rule without Zenoh (tests/test_lockstep.py); :class:`SimSync` is the
sim's side over Zenoh, :class:`Participant` everyone else's.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from .keys import Keys, Rejects, encode

__all__ = ["STAGES", "Barrier", "Participant", "SimSync", "Stall", "add_sync_arguments"]

STAGES = ("sense", "decide", "observe")
DEFAULT_TIMEOUT = 5.0
RESEND = 0.25  # wall seconds a stage waits before its messages go out again


def add_sync_arguments(ap) -> None:
    """``--free-run`` and ``--sync-timeout`` (the sim's command line, deploy/up, ltlfbt commands)."""
    ap.add_argument("--free-run", action="store_true",
                    help="do not wait for the participants (today's soak-test behaviour): results then "
                         "depend on how busy the machine is")
    ap.add_argument("--sync-timeout", type=float, default=DEFAULT_TIMEOUT, metavar="S",
                    help=f"wall seconds a live participant may keep a step waiting before it is named in the "
                         f"log and in sync_stalls (the sim goes on waiting; default {DEFAULT_TIMEOUT:g})")


@dataclass(slots=True)
class _Member:
    stage: str
    due: int | None  # the first step it must acknowledge (None: not yet known)
    acked: int = -1
    eager: bool = False  # there before the first step: due at it (else from its first ack)


@dataclass(frozen=True, slots=True)
class Stall:
    """A live participant that kept step ``step`` waiting ``waited`` wall seconds so far."""

    step: int
    who: tuple[str, ...]
    waited: float


@dataclass
class Barrier:
    """Who must acknowledge which step (no Zenoh, no clock).

    ``who`` is ``<stage>/<name>/<instance>``. :meth:`begin` is called as the sim publishes a
    step; :meth:`waiting` names the participants of a stage that still owe it.
    """

    members: dict[str, _Member] = field(default_factory=dict)
    step: int = -1  # the step published last
    fresh: bool = True  # no step published since the start or a reset: who joins now is due at the first
    gone: set[str] = field(default_factory=set)  # whose token went: a late ack of theirs joins nobody

    @staticmethod
    def stage_of(who: str) -> str:
        stage = who.split("/", 1)[0]
        if stage not in STAGES:
            raise ValueError(f"{who!r}: a participant's stage is one of {', '.join(STAGES)}")
        return stage

    def join(self, who: str) -> None:
        """A token appeared. Before the first step (the start, a reset: step 0 is held for the
        expected ones) it is waited for from that step; later (a restart) from its first ack —
        the next step published may be none of its business (perception between two frames)."""
        self.gone.discard(who)
        if who not in self.members:
            self.members[who] = _Member(self.stage_of(who), None, eager=self.fresh)

    def leave(self, who: str) -> None:
        """Its token went: nobody waits for it any more (Zenoh may hand over its last ack
        after this, on another thread: that ack is ignored)."""
        self.members.pop(who, None)
        self.gone.add(who)

    def ack(self, who: str, step: int, next_step: int) -> None:
        """``who`` has consumed step ``step`` and need not be waited for before ``next_step``.
        An ack from a participant whose token has not been seen yet joins it."""
        m = self.members.get(who)
        if m is None:
            if who in self.gone:
                return
            self.members[who] = m = _Member(self.stage_of(who), None)
        m.acked = max(m.acked, step)
        m.due = max(m.due if m.due is not None else -1, next_step, step + 1)

    def begin(self, step: int) -> None:
        """The sim publishes ``step``: the participants that were there before the first step
        are due at it."""
        self.step = step
        for m in self.members.values():
            if m.due is None and m.eager:
                m.due = step
        self.fresh = False

    def reset(self) -> None:
        """The scene was reset (its steps count from 0 again): everyone is due at the next step."""
        for m in self.members.values():
            m.due, m.acked, m.eager = None, -1, True
        self.step = -1
        self.fresh = True

    def waiting(self, step: int, stage: str) -> list[str]:
        """The participants of ``stage`` that owe ``step``, sorted."""
        return sorted(w for w, m in self.members.items()
                      if m.stage == stage and m.due is not None and m.due <= step and m.acked < step)

    def present(self, names: Iterable[str]) -> list[str]:
        """Of ``names`` (participant names, without stage and instance), those with no member."""
        have = {w.split("/")[1] for w in self.members if w.count("/") >= 1}
        return [n for n in names if n not in have]


class SimSync:
    """The sim's side of lock-step over Zenoh: tokens and acks in, ``sim/sync`` and
    ``sync/stall`` out; :meth:`wait` blocks on one stage of one step."""

    def __init__(self, session, keys: Keys, rejects: Rejects, log, timeout: float = DEFAULT_TIMEOUT,
                 wall: Callable[[], float] = time.monotonic) -> None:
        import zenoh

        self.keys, self.rejects, self.log, self.timeout, self.wall = keys, rejects, log, timeout, wall
        self.session = session
        self.barrier = Barrier()
        self.events: deque[tuple[str, str, int, int]] = deque()  # (op, who, step, next) from Zenoh threads
        self.wake = threading.Event()
        self.stalls: list[Stall] = []
        self.waits: list[float] = []  # wall seconds each waited-for step spent in the barrier (bench)
        self.seqs: dict[str, int] = {}  # participant name → the props seq its newest ack vouches for
        self._zenoh = zenoh  # before the subscribers: the token history comes at once
        self._subs = [
            session.liveliness().declare_subscriber(keys.sync_token(), self._on_token, history=True),
            session.declare_subscriber(keys.sync_ack(), self._on_ack),
        ]
        self.go_pub = session.declare_publisher(keys.sim_sync)
        self.stall_pub = session.declare_publisher(keys.sync_stall)

    # ---- Zenoh callbacks (other threads): only queue

    def _on_token(self, sample) -> None:
        who = str(sample.key_expr)[len(self.keys.sync_token("")):]
        self.events.append(("join" if sample.kind == self._zenoh.SampleKind.PUT else "leave", who, 0, 0))
        self.wake.set()

    def _on_ack(self, sample) -> None:
        key = str(sample.key_expr)
        msg = self.rejects.decode("sync_ack", sample.payload, key)
        if msg is not None:
            who = key[len(self.keys.sync_ack("")):]
            if "seq" in msg:
                self.seqs[who.split("/")[1] if who.count("/") >= 1 else who] = msg["seq"]
            self.events.append(("ack", who, msg["step"], msg["next"]))
            self.wake.set()

    def _apply(self) -> None:
        while self.events:
            op, who, step, nxt = self.events.popleft()
            try:
                if op == "join":
                    self.barrier.join(who)
                    self.log.info("lock-step: %s joined", who)
                elif op == "leave":
                    self.barrier.leave(who)
                    self.log.info("lock-step: %s left", who)
                else:
                    self.barrier.ack(who, step, nxt)
            except ValueError as exc:
                self.rejects.add("sync", exc)

    # ---- the sim loop's side

    def begin(self, step: int) -> None:
        self._apply()
        self.barrier.begin(step)

    def reset(self) -> None:
        self._apply()
        self.barrier.reset()

    def due(self, step: int, stage: str) -> bool:
        self._apply()
        return bool(self.barrier.waiting(step, stage))

    def go(self, step: int, t: float, stage: str) -> None:
        """Tell the participants of ``stage`` that step ``step`` is theirs now (``sim/sync``)."""
        self.go_pub.put(encode("sync", step=step, t=t, stage=stage))

    def wait(self, step: int, stage: str, serve: Callable[[], bool], stop,
             resend: Callable[[], None] = lambda: None) -> bool:
        """Block until no participant of ``stage`` owes ``step``; ``serve()`` runs meanwhile (the
        sim's control queries) and cuts the wait short when it returns True (a reset). True
        when the stage was complete.

        Every :data:`RESEND` wall seconds of waiting, ``resend()`` puts the stage's messages out
        again: a publisher declared a moment ago may drop a put before it has heard of the
        subscribers (Zenoh's write-side filtering), and a participant that joined while the
        step was out has not seen it. Taking a step twice is harmless by design (the same
        frame gives the same propositions; a planner ignores a joint state it has had)."""
        start = self.wall()
        named = start + self.timeout
        again = start + RESEND
        waited = False
        while not stop:
            self._apply()
            owing = self.barrier.waiting(step, stage)
            if not owing:
                if waited:
                    self.waits.append(self.wall() - start)
                return True
            waited = True
            if serve():
                return False
            now = self.wall()
            if now >= again:
                resend()
                again = now + RESEND
            if now >= named and self._drop_ghosts(owing):
                continue
            if now >= named:
                stall = Stall(step, tuple(owing), round(now - start, 3))
                self.stalls.append(stall)
                self.log.warning("lock-step: step %d has waited %.1f s for %s (alive but silent); still waiting",
                                 step, stall.waited, ", ".join(owing))
                self.stall_pub.put(encode("sync_stall", step=step, who=list(owing), waited=stall.waited))
                named = now + self.timeout
            self.wake.wait(0.002)
            self.wake.clear()
        return False

    def _drop_ghosts(self, owing: list[str]) -> bool:
        """Ask Zenoh which of ``owing`` still hold a token (a missed DELETE must not hold the
        world); those without one leave. True when one left."""
        try:
            alive = {str(r.ok.key_expr)[len(self.keys.sync_token("")):]
                     for r in self.session.liveliness().get(self.keys.sync_token(), timeout=1.0) if r.ok is not None}
        except Exception:  # noqa: BLE001 - a closed session: nothing to learn
            return False
        ghosts = [w for w in owing if w not in alive]
        for w in ghosts:
            self.log.warning("lock-step: %s has no token any more: it left", w)
            self.barrier.leave(w)
        return bool(ghosts)

    def hold(self, names: Iterable[str], serve: Callable[[], bool], stop) -> bool:
        """Before the first step (or after a reset): wait until a participant of each of
        ``names`` has a token, logging who is missing every ``timeout`` seconds. False when
        stopped or cut short by ``serve`` first."""
        names = list(names)
        named = self.wall() + self.timeout
        while not stop:
            self._apply()
            missing = self.barrier.present(names)
            if not missing:
                return True
            if serve():
                return False
            if self.wall() >= named:
                self.log.info("lock-step: holding step 0 for %s", ", ".join(missing))
                named = self.wall() + self.timeout
            self.wake.wait(0.01)
            self.wake.clear()
        return False

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.go_pub.undeclare()
        self.stall_pub.undeclare()


class Participant:
    """A process's side of lock-step: its token and its acks."""

    def __init__(self, session, keys: Keys, stage: str, name: str, instance: str | None = None) -> None:
        Barrier.stage_of(f"{stage}/{name}")
        self.who = f"{stage}/{name}/{instance or os.getpid()}"
        self.pub = session.declare_publisher(keys.sync_ack(self.who))
        self.token = session.liveliness().declare_token(keys.sync_token(self.who))
        self.last: int | None = None

    def ack(self, step: int, next_step: int, seq: int | None = None) -> None:
        """Step ``step`` consumed and answered; wait for me again at ``next_step``. ``seq``:
        the ``seq`` of the last ``props`` message this process put before this ack (the sim
        passes it on in ``sim/clock``: the ticker ticks only once it holds that message)."""
        self.last = step
        extra = {} if seq is None else {"seq": int(seq)}
        self.pub.put(encode("sync_ack", step=int(step), next=int(next_step), **extra))

    def close(self) -> None:
        self.token.undeclare()
        self.pub.undeclare()

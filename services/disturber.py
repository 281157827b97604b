"""The disturber: the paper's person who moves or removes a block while the robot works.

``python -m services.disturber key:move-door --delay 2`` waits until the ticker's
``<ns>/bt/status`` shows the stage's action running (``key`` → Action_KeyStacked, ``door`` →
Action_KeyDoorPassive, ``prize`` → Action_PrizePassive), then ``--delay`` seconds of the
simulation clock (``<ns>/sim/clock``), then asks the sim (``<ns>/sim/control``, op
``disturb``) to do KIND, logs the sim's answer and exits (0 when the sim did it, 1 when the
mission ended or ``--timeout`` wall seconds passed first, 2 on a bad argument).

The moment is tied to the mission and to sim time, not to when the stack happened to start,
so the same arguments disturb the same moment of the task on any machine and at any speed.
"""

from __future__ import annotations

import argparse
import time

from .common import Service, add_config_arguments, config_from_args, open_when_up
from .keys import Keys, Rejects, encode

__all__ = ["main"]


def main(conf, ns: str, stage: str, kind: str, delay: float = 2.0, seed: int = 0, timeout: float = 900.0) -> int:
    from sim.keydoor.disturb import STAGES

    svc = Service("disturber", ns)
    log, keys, stop, rejects = svc.log, svc.keys, svc.stop, svc.rejects
    action = STAGES[stage]
    end = time.monotonic() + timeout
    session = open_when_up(lambda: conf, end, log.info)
    if session is None:
        log.error("no router answered within %.0f s", timeout)
        return 1
    with session:
        try:
            return _disturb_when_due(session, keys, rejects, stop, log, action, kind, delay, seed, end)
        except TimeoutError:
            log.error("gave up after %.0f s: %s never ran", timeout, action)
            return 1


def _disturb_when_due(session, keys: Keys, rejects: Rejects, stop, log, action: str, kind: str, delay: float,
                      seed: int, end: float) -> int:
    """Watch bt/status and the sim clock; disturb at the stage's start + ``delay`` sim seconds.

    A lock-step participant of stage ``observe`` (services/lockstep.py): on each ``sim/sync``
    it reads every status so far, disturbs when due (the sim serves the request while it
    waits), then acknowledges the step — so the disturbance lands on the same step on any
    machine."""
    import zenoh

    from .clock import SimClock
    from .common import Inbox
    from .lockstep import Participant

    status = session.declare_subscriber(keys.bt_status, zenoh.handlers.FifoChannel(1024))
    go = Inbox(session, keys.sim_sync, 16)
    clock = SimClock(session, keys, rejects, stall=end - time.monotonic())
    sync = Participant(session, keys, "observe", "disturber")
    started: float | None = None
    step: int | None = None  # the step the sim waits on us for
    seen: list[float] = []  # sim times of the last two statuses: the tick period, when to look again

    def next_step(n: int) -> int:
        """The next step worth a look: the disturbance's, else the next tick's, else the next."""
        st = clock.state
        if st.t is None:
            return n + 1
        if started is not None:
            return max(n + 1, st.step_at(started + delay - 1e-9))
        if len(seen) == 2 and seen[1] > seen[0]:
            return max(n + 1, st.step_at(seen[1] + (seen[1] - seen[0]) - 1e-9))
        return n + 1

    try:
        while not stop and time.monotonic() < end:
            if (g := go.try_recv()) is not None and (m := rejects.decode("sync", g.payload, "sim/sync")) is not None:
                step = m["step"]
            while (s := status.try_recv()) is not None:
                msg = rejects.decode("status", s.payload, "status")
                if msg is not None and msg["status"] != "RUNNING":
                    log.info("the mission ended (%s) before %s ran: nothing done", msg["status"], action)
                    return 1
                if msg is not None and msg.get("sim_t") is not None:
                    seen[:] = [*seen[-1:], msg["sim_t"]]
                if msg is not None and started is None and action in msg["running"]:
                    started = msg.get("sim_t") if msg.get("sim_t") is not None else clock.now() or 0.0
                    log.info("%s runs (sim %.2f s): %s in %.1f sim seconds", action, started, kind, delay)
            if started is not None and (clock.now() or 0.0) >= started + delay - 1e-9:
                return _disturb(session, keys, rejects, log, kind, seed)
            if step is not None:
                sync.ack(step, next_step(step))
                step = None
            elif g is None:
                go.event.wait(0.01)
                go.event.clear()
    finally:
        sync.close()  # the sim no longer waits for us (an ack owed is dropped with the token)
        go.undeclare()
        clock.close()
    raise TimeoutError


def _disturb(session, keys: Keys, rejects: Rejects, log, kind: str, seed: int) -> int:
    """Ask the sim for the disturbance; 0 when it did it."""
    for reply in session.get(keys.sim_control, payload=encode("control", op="disturb", kind=kind, seed=seed),
                             timeout=10.0):
        ans = rejects.decode("control_reply", reply.ok.payload, "control reply") if reply.ok else None
        if ans is not None:
            log.info("sim: %s", ans["msg"])
            return 0 if ans["ok"] else 1
    log.error("no answer from the sim")
    return 1


if __name__ == "__main__":
    from sim.keydoor.disturb import KINDS, STAGES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(ap)
    ap.add_argument("disturbance", metavar="STAGE:KIND", help=f"STAGE {'|'.join(STAGES)}, KIND {'|'.join(KINDS)}")
    ap.add_argument("--delay", type=float, default=2.0, help="sim seconds into the stage (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random spot a moved block goes to")
    ap.add_argument("--timeout", type=float, default=900.0, help="wall seconds to wait for the stage (default 900)")
    args = ap.parse_args()
    stage, _, kind = args.disturbance.partition(":")
    if stage not in STAGES or kind not in KINDS or args.delay < 0:
        ap.error(f"expected STAGE:KIND with STAGE one of {', '.join(STAGES)} and KIND one of {', '.join(KINDS)}, "
                 f"and --delay ≥ 0; got {args.disturbance!r}")
    raise SystemExit(main(config_from_args(args), args.ns, stage, kind, args.delay, args.seed, args.timeout))

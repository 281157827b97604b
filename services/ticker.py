"""The ticker: loads a mission, compiles it, builds the state vector from ``<ns>/props/**``
and ticks the tree at a fixed period, driving the action nodes through RemotePlanners.

Per tick: drain the proposition subscription (RingChannel, ``try_recv``; never blocks) →
PropStore state (stale sources handled as services/state.py says) → ``tree.tick`` → the
trace line (JSON Lines, flushed per tick) → ``<ns>/bt/status`` and ``<ns>/bt/trace``.
When the root halts: ``<ns>/bt/result`` (outcome and whether the trace satisfies Ψ), also
``summary.json`` beside the trace. Exit code 0 on SUCCESS, 1 on FAILURE, 3 when stopped.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from pathlib import Path

from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .health import Health
from .keys import Keys, Rejects, encode

__all__ = ["main"]


def main(conf, ns: str, mission: str, period: float = 0.5, out: str | None = None,
         wait_for: tuple[str, ...] = ("perception", "planner"), bounds: dict[str, float] | None = None,
         wait_timeout: float = 300.0, video: str | None = None, max_ticks: int | None = None,
         linger: float = 1.0, react: bool = False, hold: float = 30.0) -> int:
    import zenoh

    from bt_engine import PlannerRegistry, compile_mission, holds, load_mission

    from .remote import RemotePlanner
    from .state import PropFeed, PropStore

    log = setup_logging("ticker")
    zenoh.init_log_from_env_or("error")
    keys = Keys(ns)
    stop = Stop()
    m = load_mission(mission)
    tree = compile_mission(m)
    outdir = Path(out) if out else None
    if outdir:
        outdir.mkdir(parents=True, exist_ok=True)
    sink = _open_trace(outdir / "trace.jsonl", log) if outdir else None
    tree.record(sink)
    rejects = Rejects(log)
    store = PropStore(m.formula, bounds or {"perception": 3.0, "planner": 10.0}, hold=hold)
    limit = max_ticks or m.time_limit
    rc = 3
    with zenoh.open(conf) as session:
        token = session.liveliness().declare_token(keys.alive("ticker"))
        # --react: a proposition message also wakes the loop for an extra tick at once
        # (the fixed-period ticks go on); the callback only sets an event.
        wake = threading.Event()
        wake_sub = session.declare_subscriber(keys.props_all, lambda _s: wake.set()) if react else None
        health = Health(session, keys, "ticker", m.name, rejects)
        feed = PropFeed(session, keys, store, rejects, health)
        status_pub = session.declare_publisher(keys.bt_status)
        trace_pub = session.declare_publisher(keys.bt_trace)
        vid = _VideoTap(session, keys, outdir / "video.mp4" if video else None, tree) if video else None
        reg = PlannerRegistry()
        remotes = {a.name: RemotePlanner(session, keys, a.name, rejects, defer=True) for a in tree.actions}
        for name, rp in remotes.items():
            reg.register(name, rp)
        tree.bind(reg)

        log.info("mission %s: %d nodes, %d actions; waiting for %s", m.name, len(tree), len(tree.actions),
                 ", ".join(wait_for) or "nothing")
        feed.wait_heard(wait_for, wait_timeout, stop, log)
        skipped = 0
        next_t = time.monotonic()
        try:
            while not stop and store.heard(wait_for) and tree.ticks < limit:
                wake.clear()
                feed.drain()
                now = time.monotonic()
                state, stale = store.state(now)
                if state is None:
                    skipped += 1
                else:
                    tree.tick(state)
                    for r in remotes.values():
                        r.flush()
                    trace_pub.put(encode("trace", tick=tree.ticks - 1, step=tree.trace[-1]))
                    health.sent("trace")
                running = sorted(a.name for a in tree.actions if a.status.value == "RUNNING")
                status_pub.put(encode(
                    "status", tick=tree.ticks, t=time.time(), status=tree.status.value, statuses=tree.statuses(),
                    stale=stale, running=running, mission=m.name, construction=tree.construction, notes=tree.notes(),
                    planners={n: r.describe() for n, r in remotes.items()}, rejected=dict(rejects.counts)))
                health.sent("status")
                if vid:
                    vid.add(tree, stale)
                if tree.done:
                    break
                if react:
                    if props_sub_pending(wake, next_t + period, stop):
                        continue  # an extra tick now; the fixed schedule is kept
                next_t += period
                stop.wait(next_t - time.monotonic())
                if time.monotonic() - next_t > period:  # fell behind (a slow tick): do not burst
                    next_t = time.monotonic()
            if tree.done or tree.ticks >= limit:
                outcome = tree.status.value if tree.done else "FAILURE"
                sat = bool(holds(m.formula, tree.trace)) if tree.trace else None
                result = dict(outcome=outcome, trace_satisfies=sat, ticks=tree.ticks, mission=m.name, t=time.time())
                log.info("result: %s after %d ticks (%d skipped as stale); trace satisfies the formula: %s",
                         outcome, tree.ticks, skipped, sat)
                if outdir:
                    summary = {**result, "skipped_ticks": skipped, "rejected": dict(rejects.counts),
                               "planners": {n: r.describe() for n, r in remotes.items()},
                               "construction": tree.construction,
                               "recoveries": [e.as_dict() for e in tree.recovery.events] if tree.recovery else []}
                    (outdir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
                payload = encode("result", **result)
                end = time.monotonic() + linger
                while True:  # a late subscriber still sees it; `ltlfbt watch` ends on it
                    session.put(keys.bt_result, payload)
                    if time.monotonic() > end or stop.wait(0.2):
                        break
                rc = 0 if outcome == "SUCCESS" else 1
        finally:
            health.close()
            for a in tree.actions:
                a._stop()  # cancel goals still out there
            for r in remotes.values():
                r.flush()
            for r in remotes.values():
                r.close()
            if vid:
                vid.close()
            if sink:
                sink.close()
            if wake_sub is not None:
                wake_sub.undeclare()
            token.undeclare()
    return rc


def _keep_earlier(path: Path, log, what: str) -> None:
    """Move an earlier run's non-empty ``path`` aside as NAME.N.EXT (the first free N).

    A ticker restarted with the same ``--out`` must not overwrite what its predecessor wrote.
    """
    if path.exists() and path.stat().st_size > 0:
        n = 1
        while (old := path.with_name(f"{path.stem}.{n}{path.suffix}")).exists():
            n += 1
        path.rename(old)
        log.warning("an earlier %s was in %s: kept as %s", what, path.parent, old.name)


def _open_trace(path: Path, log):
    """``path`` opened for writing, an earlier trace there kept as trace.N.jsonl."""
    _keep_earlier(path, log, "trace")
    return path.open("w", encoding="utf-8")


def props_sub_pending(wake: threading.Event, until: float, stop) -> bool:
    """Wait until ``until`` (monotonic) or a proposition message; True when woken by one."""
    while not stop:
        left = until - time.monotonic()
        if left <= 0:
            return False
        if wake.wait(min(left, 0.1)):
            return True
    return False


class _VideoTap:
    """The head camera beside the tree's live statuses (experiments.keydoor_trial._Video)."""

    def __init__(self, session, keys: Keys, path: Path, tree) -> None:
        import zenoh

        from experiments.keydoor_trial import _Video

        _keep_earlier(path, logging.getLogger("ltlfbt.ticker"), "video")
        self.video = _Video(path)
        self.cam = session.declare_subscriber(keys.camera("head"), zenoh.handlers.RingChannel(1))
        self.dets_sub = session.declare_subscriber(keys.detections, zenoh.handlers.RingChannel(1))
        self.rgb = None
        self.dets: dict = {}
        self.rejects = Rejects()

    def add(self, tree, stale: list[str]) -> None:
        """One video frame: the camera beside the tree's statuses."""
        from experiments.keydoor_trial import _compact

        caption = f"BT tick {tree.ticks}  {tree.status.value}" + (f"  stale: {','.join(stale)}" if stale else "")
        if self.read():
            self.frame(_compact(tree), caption)

    def read(self) -> bool:
        """Take the newest camera frame and detections; True once there is a frame to draw."""
        import numpy as np

        s = self.cam.try_recv()
        if s is not None:
            msg = self.rejects.decode("camera", s.payload, "camera")
            if msg:
                self.rgb = np.frombuffer(msg["rgb"], np.uint8).reshape(msg["height"], msg["width"], 3)
                self.in_view = msg["arm_in_view"]
        d = self.dets_sub.try_recv()
        if d is not None:
            msg = self.rejects.decode("detections", d.payload, "detections")
            if msg:
                from perception.keydoor import Detection

                self.dets = {n: Detection.from_wire(n, v) for n, v in msg["dets"].items()}
        return self.rgb is not None

    def frame(self, panel: str, caption: str) -> None:
        """Write the last frame read, with ``panel`` (text) beside it."""
        self.video.add(self.rgb, self.dets, getattr(self, "in_view", False), panel, caption)

    def close(self) -> None:
        self.video.close()


def _bounds(text: str) -> dict[str, float]:
    out = {}
    for part in filter(None, text.split(",")):
        k, _, v = part.partition("=")
        out[k] = float(v)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    ap.add_argument("mission", help="mission file (missions/keydoor.toml)")
    ap.add_argument("--period", type=float, default=0.5, help="tick period in seconds (default 0.5)")
    ap.add_argument("--out", help="directory for trace.jsonl and summary.json")
    ap.add_argument("--wait-for", default="perception,planner", help="sources to hear from before the first tick")
    ap.add_argument("--stale", default="perception=3,planner=10", help="staleness bound per source, seconds")
    ap.add_argument("--hold", type=float, default=30.0,
                    help="seconds a stale source pauses the ticking before its conservative values apply (default 30)")
    ap.add_argument("--video", action="store_true", help="write OUT/video.mp4 (head camera + live tree)")
    ap.add_argument("--max-ticks", type=int)
    ap.add_argument("--react", action="store_true", help="also tick at once when propositions arrive")
    args = ap.parse_args()
    raise SystemExit(main(config_from_args(args), args.ns, args.mission, args.period, args.out,
                          tuple(filter(None, args.wait_for.split(","))), _bounds(args.stale),
                          video=args.video and bool(args.out), max_ticks=args.max_ticks, react=args.react,
                          hold=args.hold))

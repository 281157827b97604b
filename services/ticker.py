"""The ticker: loads a mission, compiles it, builds the state vector from ``<ns>/props/**``
and ticks the tree every ``--period`` seconds of the simulation clock (``<ns>/sim/clock``),
driving the action nodes through RemotePlanners.

Per tick (services/loop.py, shared with the baseline): drain the proposition subscription
(RingChannel, ``try_recv``; never blocks) → PropStore state (stale sources, judged on the wall
clock, handled as services/state.py says) → ``tree.tick`` → the trace line (JSON Lines,
flushed per tick, ``@time`` in sim seconds) → ``<ns>/bt/status`` and ``<ns>/bt/trace``. When the
root halts: ``<ns>/bt/result`` (outcome, whether the trace satisfies Ψ, sim and wall time), also
``summary.json`` beside the trace. Without a sim clock (a world with no simulator, a
benchmark) it ticks on the wall clock. Exit code 0 on SUCCESS, 1 on FAILURE, 3 when stopped.
"""

from __future__ import annotations

import argparse
import logging
import threading
from pathlib import Path

from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .keys import Keys, Rejects
from .loop import TreeRunner
from .mission import MissionIO, keep_earlier, open_trace
from .state import DEFAULT_BOUNDS, PropStore, parse_bounds

__all__ = ["main"]


def main(conf, ns: str, mission: str, period: float = 0.5, out: str | None = None,
         wait_for: tuple[str, ...] = ("perception", "planner"), bounds: dict[str, float] | None = None,
         wait_timeout: float = 300.0, video: bool = False, max_ticks: int | None = None,
         linger: float = 1.0, react: bool = False, hold: float = 30.0, construction: str | None = None) -> int:
    import zenoh

    from bt_engine import compile_mission, load_mission

    log = setup_logging("ticker")
    zenoh.init_log_from_env_or("error")
    keys, stop = Keys(ns), Stop()
    m = load_mission(mission)
    tree = compile_mission(m, construction)  # None: the mission file's construction, else sound
    outdir = Path(out) if out else None
    sink = open_trace(outdir, log)
    tree.record(sink)
    rc = 3
    with zenoh.open(conf) as session:
        io = MissionIO(session, keys, "ticker", m, PropStore(m.formula, bounds or DEFAULT_BOUNDS, hold=hold), log, outdir)
        io.status_extra = lambda: {"construction": tree.construction, "notes": tree.notes()}
        runner = TreeRunner(tree, io.remote_planners([a.name for a in tree.actions], defer=True))
        vid = VideoTap(session, keys, outdir / "video.mp4", tree) if video and outdir else None
        try:
            result = io.run(runner, period, max_ticks or m.time_limit, stop, wait_for, wait_timeout,
                            on_tick=(lambda r: vid.add(tree, r.stale)) if vid else (lambda _r: None),
                            wake=_wake_on_props(session, keys) if react else None)
            if result is not None:
                rc = io.finish(result, linger, stop, construction=tree.construction,
                               recoveries=[e.as_dict() for e in tree.recovery.events] if tree.recovery else [])
        finally:
            runner.stop_actions()
            io.close(vid, sink)
    return rc


def _wake_on_props(session, keys: Keys) -> threading.Event:
    """``--react``: an event set by every proposition message (its callback only sets the
    event; the subscriber is kept on the event and closes with the session)."""
    wake = threading.Event()
    wake.sub = session.declare_subscriber(keys.props_all, lambda _s: wake.set())  # type: ignore[attr-defined]
    return wake


class VideoTap:
    """The head camera beside the tree's live statuses (perception.video.VideoWriter)."""

    def __init__(self, session, keys: Keys, path: Path, tree) -> None:
        import zenoh

        from perception.video import VideoWriter

        keep_earlier(path, logging.getLogger("ltlfbt.ticker"), "video")
        self.video = VideoWriter(path)
        self.cam = session.declare_subscriber(keys.camera("head"), zenoh.handlers.RingChannel(1))
        self.dets_sub = session.declare_subscriber(keys.detections, zenoh.handlers.RingChannel(1))
        self.rgb = None
        self.dets: dict = {}
        self.rejects = Rejects()

    def add(self, tree, stale: list[str]) -> None:
        """One video frame: the camera beside the tree's statuses."""
        from bt_engine.export.text import to_status_panel

        caption = f"BT tick {tree.ticks}  {tree.status.value}" + (f"  stale: {','.join(stale)}" if stale else "")
        if self.read():
            self.frame(to_status_panel(tree), caption)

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


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(ap)
    ap.add_argument("mission", help="mission file (missions/keydoor.toml)")
    ap.add_argument("--period", type=float, default=0.5, help="tick period in sim seconds (default 0.5)")
    ap.add_argument("--out", help="directory for trace.jsonl and summary.json")
    ap.add_argument("--wait-for", default="perception,planner", help="sources to hear from before the first tick")
    ap.add_argument("--stale", default="perception=3,planner=10", help="staleness bound per source, wall seconds")
    ap.add_argument("--hold", type=float, default=30.0,
                    help="wall seconds a stale source pauses the ticking before its conservative values apply (default 30)")
    ap.add_argument("--video", action="store_true", help="write OUT/video.mp4 (head camera + live tree)")
    ap.add_argument("--max-ticks", type=int)
    ap.add_argument("--react", action="store_true", help="also tick at once when propositions arrive")
    ap.add_argument("--construction", help="the tree construction (default: the mission file's, else sound)")
    args = ap.parse_args()
    try:
        bounds = parse_bounds(args.stale)
    except ValueError:
        ap.error(f"--stale: expected SOURCE=SECONDS,…, got {args.stale!r}")
    raise SystemExit(main(config_from_args(args), args.ns, args.mission, args.period, args.out,
                          tuple(filter(None, args.wait_for.split(","))), bounds,
                          video=args.video and bool(args.out), max_ticks=args.max_ticks, react=args.react,
                          hold=args.hold, construction=args.construction))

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

from .common import Service, config_from_args
from .keys import Keys, Rejects
from .loop import TreeRunner
from .mission import MissionIO, add_mission_arguments, keep_earlier, load_for_service, mission_options
from .state import DEFAULT_BOUNDS, PropStore

__all__ = ["main"]


def main(conf, ns: str, mission: str, period: float = 0.5, out: str | None = None,
         wait_for: tuple[str, ...] = ("perception", "planner"), bounds: dict[str, float] | None = None,
         wait_timeout: float = 300.0, video: bool = False, max_ticks: int | None = None,
         linger: float = 1.0, react: bool = False, hold: float = 30.0, construction: str | None = None) -> int:
    from bt_engine import compile_mission
    from bt_engine.errors import LtlfbtError

    svc = Service("ticker", ns)
    if (m := load_for_service(mission, svc.log)) is None:
        return 2
    try:
        tree = compile_mission(m, construction)  # None: the mission file's construction, else sound
    except LtlfbtError as exc:
        svc.log.error("cannot compile the mission: %s", exc)
        return 2
    store = PropStore(m.formula, bounds or DEFAULT_BOUNDS, hold=hold)
    with svc.session(conf) as session, MissionIO(session, svc.keys, "ticker", m, store, svc.log,
                                                  Path(out) if out else None) as io:
        tree.record(io.sink)
        io.status_extra = lambda: {"construction": tree.construction, "notes": tree.notes()}
        runner = TreeRunner(tree, io.remote_planners([a.name for a in tree.actions], defer=True))
        vid = io.own(VideoTap(session, svc.keys, io.outdir / "video.mp4")) if video and io.outdir else None
        return io.execute(runner, period, max_ticks or m.time_limit, svc.stop, wait_for, wait_timeout, linger,
                          halt=runner.stop_actions, summary=lambda: _summary(tree),
                          on_tick=(lambda r: vid.add(tree, r.stale)) if vid else None,
                          wake=_wake_on_props(session, svc.keys) if react else None)


def _summary(tree) -> dict:
    """The ticker's fields of summary.json beyond the result."""
    return {"construction": tree.construction,
            "recoveries": [e.as_dict() for e in tree.recovery.events] if tree.recovery else []}


def _wake_on_props(session, keys: Keys) -> threading.Event:
    """``--react``: an event set by every proposition message (its callback only sets the
    event; the subscriber is kept on the event and closes with the session)."""
    wake = threading.Event()
    wake.sub = session.declare_subscriber(keys.props_all, lambda _s: wake.set())  # type: ignore[attr-defined]
    return wake


class VideoTap:
    """The head camera beside the tree's live statuses (perception.video.VideoWriter)."""

    def __init__(self, session, keys: Keys, path: Path) -> None:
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
    add_mission_arguments(ap, video="head camera + live tree")
    ap.add_argument("--hold", type=float, default=30.0,
                    help="wall seconds a stale source pauses the ticking before its conservative values apply (default 30)")
    ap.add_argument("--react", action="store_true", help="also tick at once when propositions arrive")
    ap.add_argument("--construction", help="the tree construction (default: the mission file's, else sound)")
    args = ap.parse_args()
    opts = mission_options(ap, args)
    raise SystemExit(main(config_from_args(args), args.ns, args.mission, **opts, react=args.react, hold=args.hold,
                          construction=args.construction))

"""The Zenoh side of a mission run, shared by the ticker and the baseline service.

:class:`MissionIO` owns what both mains need around the pure :class:`~services.loop.MissionLoop`:
the liveliness token, health beats, the proposition feed, the simulation clock, the trace
file, the ``<ns>/bt/status`` and ``<ns>/bt/trace`` publishers, and at the end
``summary.json`` and a ``<ns>/bt/result`` repeated for ``linger`` seconds (a late subscriber
still sees it; ``ltlfbt watch`` ends on it); :meth:`MissionIO.execute` is the whole run,
from waiting for the sources to the exit code. :func:`load_for_service` and the shared
command line (:func:`add_mission_arguments`, :func:`mission_options`) are here too. A main
only wires config, session, runner and loop.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, TypeVar

from .clock import SimClock, WallClock
from .common import add_config_arguments
from .health import Health
from .keys import Keys, Rejects, encode
from .lockstep import Participant
from .loop import MissionLoop, Result, Runner, TickReport
from .state import PropFeed, PropStore, parse_bounds

__all__ = ["MissionIO", "add_mission_arguments", "keep_earlier", "load_for_service", "mission_options", "open_trace"]

T = TypeVar("T")
LATE_PROPS = 2.0
"""Wall seconds a tick waits for a props message the sim vouches for before it ticks on."""


def add_mission_arguments(ap: argparse.ArgumentParser, video: str) -> None:
    """The command line the ticker and the baseline share (``video``: what the video shows)."""
    add_config_arguments(ap)
    ap.add_argument("mission", help="mission file (missions/keydoor.toml) or a shipped mission's name")
    ap.add_argument("--period", type=float, default=0.5, help="tick period in sim seconds (default 0.5)")
    ap.add_argument("--out", help="directory for trace.jsonl and summary.json")
    ap.add_argument("--wait-for", default="perception,planner", help="sources to hear from before the first tick")
    ap.add_argument("--stale", default="perception=3,planner=10", help="staleness bound per source, wall seconds")
    ap.add_argument("--video", action="store_true", help=f"write OUT/video.mp4 ({video})")
    ap.add_argument("--max-ticks", type=int, help="stop after N ticks (default: the mission's time limit)")


def mission_options(ap: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Any]:
    """The shared arguments checked (a bad one exits 2 through ``ap.error``), as keyword
    arguments of the ticker's and the baseline's ``main``."""
    try:
        bounds = parse_bounds(args.stale)
    except ValueError:
        ap.error(f"--stale: expected SOURCE=SECONDS,…, got {args.stale!r}")
    if not args.period > 0 or (args.max_ticks is not None and args.max_ticks < 1):
        ap.error("--period must be > 0 and --max-ticks ≥ 1")
    return dict(period=args.period, out=args.out, wait_for=tuple(filter(None, args.wait_for.split(","))),
                bounds=bounds, video=args.video and bool(args.out), max_ticks=args.max_ticks)


def load_for_service(mission: str, log: logging.Logger):
    """The mission (a file or a shipped mission's name), or None after logging why it cannot be
    loaded (the service then exits 2: bad input, no traceback)."""
    from bt_engine import load_mission
    from bt_engine.errors import LtlfbtError

    try:
        return load_mission(mission)
    except (LtlfbtError, OSError) as exc:
        log.error("cannot load the mission: %s", exc)
        return None


def keep_earlier(path: Path, log: logging.Logger, what: str) -> None:
    """Move an earlier run's non-empty ``path`` aside as NAME.N.EXT (the first free N).

    A ticker restarted with the same ``--out`` must not overwrite what its predecessor wrote.
    """
    if path.exists() and path.stat().st_size > 0:
        n = 1
        while (old := path.with_name(f"{path.stem}.{n}{path.suffix}")).exists():
            n += 1
        path.rename(old)
        log.warning("an earlier %s was in %s: kept as %s", what, path.parent, old.name)


def open_trace(outdir: Path | None, log: logging.Logger) -> IO[str] | None:
    """``outdir/trace.jsonl`` opened for writing (an earlier trace there kept as trace.N.jsonl)."""
    if outdir is None:
        return None
    outdir.mkdir(parents=True, exist_ok=True)
    path = outdir / "trace.jsonl"
    keep_earlier(path, log, "trace")
    return path.open("w", encoding="utf-8")


class MissionIO:
    """Transport of one mission run (see the module docstring)."""

    def __init__(self, session, keys: Keys, service: str, mission, store: PropStore, log: logging.Logger,
                 outdir: Path | None = None, sim_time: bool = True, stall: float = 5.0) -> None:
        self.session, self.keys, self.mission, self.store, self.log = session, keys, mission, store, log
        self.outdir = outdir
        self.sink = open_trace(outdir, log)  # the trace file the runner writes (None without outdir)
        self._owned: list[Any] = []
        self.rejects = Rejects(log)
        self.token = session.liveliness().declare_token(keys.alive(service))
        self.health = Health(session, keys, service, mission.name, self.rejects)
        self.feed = PropFeed(session, keys, store, self.rejects, self.health)
        self.clock = SimClock(session, keys, self.rejects, stall=stall) if sim_time else WallClock()
        self.status_pub = session.declare_publisher(keys.bt_status)
        self.trace_pub = session.declare_publisher(keys.bt_trace)
        self.stalls: list[dict] = []  # the sim's lock-step stalls heard during the run (summary.json)
        self.late_props: list[dict] = []  # ticks that waited for props the sim vouched for (summary.json)
        self._stall_sub = session.declare_subscriber(keys.sync_stall, self._on_stall)
        # Declared after every subscriber: once the sim sees the token, this process hears all.
        self.sync = Participant(session, keys, "decide", service) if sim_time else None
        self.remotes: dict[str, Any] = {}
        self.planners: Callable[[], dict[str, Any]] = lambda: {n: r.describe() for n, r in self.remotes.items()}
        self.status_extra: Callable[[], dict[str, Any]] = dict  # more bt/status fields (the ticker's construction)

    def _on_stall(self, sample) -> None:
        msg = self.rejects.decode("sync_stall", sample.payload, "sync/stall")
        if msg is not None:
            self.stalls.append({"step": msg["step"], "who": msg["who"], "waited": msg["waited"]})

    def _ack(self, now: float | None, due: float | None) -> None:
        """Lock-step: this turn's step is answered (its trace, status and goals are out); the
        sim need not wait for this process again before the step of ``due``."""
        st = getattr(self.clock, "state", None)
        if self.sync is None or now is None or st is None or st.t is None:
            return
        self.sync.ack(st.step, st.step_at(due) if due is not None else 2**62)

    def drain(self) -> None:
        """The props so far — in lock-step first every props message the sim vouches for at
        this step (``seqs`` of ``sim/clock``: what each sense participant put before its ack),
        waiting up to :data:`LATE_PROPS` wall seconds for one still on its way, so that a tick
        never reads the frame before the one it should (a late or dropped message; perception
        re-sends its last after 0.5 s). A wait is noted in ``summary.json`` (``late_props``)."""
        self.feed.drain()
        st = getattr(self.clock, "state", None)
        want = dict(getattr(st, "seqs", None) or {})
        if not want or not self.store.behind(want):
            return
        t0 = time.monotonic()
        while (owed := self.store.behind(want)) and time.monotonic() - t0 < LATE_PROPS:
            time.sleep(0.001)
            self.feed.drain()
        late = {"step": st.step, "sources": owed or sorted(want), "waited": round(time.monotonic() - t0, 3),
                "arrived": not owed}
        self.late_props.append(late)
        (self.log.info if late["arrived"] else self.log.warning)("step %d: waited %.3f s for the props of %s%s",
                                                                   st.step, late["waited"], ", ".join(late["sources"]),
                                                                   "" if late["arrived"] else " (not arrived: ticking on)")

    def _first_clock(self, timeout: float, stop) -> None:
        """Wait (bounded) for the sim clock's first message, so that the first tick is at a step."""
        end = time.monotonic() + timeout
        while self.sync is not None and self.clock.now() is None and not stop and time.monotonic() < end:
            stop.wait(0.002)

    def remote_planners(self, actions, defer: bool = False) -> dict[str, Any]:
        """A RemotePlanner for each action (services/remote.py), closed with this IO; bt/status
        and summary.json describe them."""
        from .remote import RemotePlanner

        self.remotes = {a: RemotePlanner(self.session, self.keys, a, self.rejects, defer=defer) for a in actions}
        return self.remotes

    def own(self, thing: T) -> T:
        """``thing`` (a video) is closed with this IO."""
        self._owned.append(thing)
        return thing

    def execute(self, runner: Runner, period: float, limit: int, stop, wait_for: tuple[str, ...], wait_timeout: float,
                linger: float, halt: Callable[[], None], summary: Callable[[], dict[str, Any]] = dict,
                on_tick: Callable[[TickReport], None] | None = None, wake: threading.Event | None = None) -> int:
        """The whole run: :meth:`run`, then :meth:`finish` with the fields of ``summary()``
        (asked only when the mission ended); ``halt()`` however it ends (the goals still out
        are cancelled). The exit code: 0 SUCCESS, 1 FAILURE, 3 stopped first."""
        try:
            result = self.run(runner, period, limit, stop, wait_for, wait_timeout, on_tick or (lambda _r: None), wake)
            return 3 if result is None else self.finish(result, linger, stop, **summary())
        finally:
            halt()

    def report(self, runner: Runner, r: TickReport) -> None:
        """``bt/trace`` for a tick taken, and ``bt/status`` for every turn."""
        if r.ticked and runner.trace:
            self.trace_pub.put(encode("trace", tick=runner.ticks - 1, step=runner.trace[-1], sim_t=r.at))
            self.health.sent("trace")
        self.status_pub.put(encode(
            "status", tick=runner.ticks, t=time.time(), sim_t=r.at, status=runner.status,
            statuses=runner.statuses(), stale=r.stale, running=runner.running, mission=self.mission.name,
            planners=self.planners(), rejected=dict(self.rejects.counts), **self.status_extra()))
        self.health.sent("status")

    def run(self, runner: Runner, period: float, limit: int, stop, wait_for: tuple[str, ...], wait_timeout: float,
            on_tick: Callable[[TickReport], None] = lambda _r: None, wake: threading.Event | None = None) -> Result | None:
        """Wait for the sources, then the loop; its result (None: stopped first)."""
        self.log.info("mission %s; waiting for %s", self.mission.name, ", ".join(wait_for) or "nothing")
        if not self.feed.wait_heard(wait_for, wait_timeout, stop, self.log):
            return None

        later: list[TickReport] = []

        def report(r: TickReport) -> None:
            self.report(runner, r)
            later.append(r)

        def after_turn(now: float | None, due: float | None) -> None:
            self._ack(now, due)  # the turn's status and trace are out: the world may go on
            while later:
                on_tick(later.pop(0))  # the video, while the sim steps

        self._first_clock(min(wait_timeout, 2.0), stop)  # a world without a sim clock (the grid) ticks on wall time
        loop = MissionLoop(runner, self.store, self.clock, period, limit, self.mission.formula,
                           drain=self.drain, report=report, wake=wake, after_turn=after_turn)
        result = loop.run(stop)
        self._leave()
        if result is not None:
            self.log.info("result: %s after %d ticks (%d skipped as stale), %s s simulated, %.1f s wall; "
                          "trace satisfies the formula: %s", result.outcome, result.ticks, result.skipped,
                          "?" if result.sim_time is None else f"{result.sim_time:.1f}", result.wall_time,
                          result.trace_satisfies)
        return result

    def finish(self, result: Result, linger: float, stop, **summary: Any) -> int:
        """``summary.json`` (the result plus ``summary``), ``bt/result`` for ``linger`` seconds;
        the exit code (0 SUCCESS, 1 FAILURE)."""
        fields = {**result.fields(), "mission": self.mission.name}
        if self.outdir:
            doc = {**fields, "skipped_ticks": result.skipped, "rejected": dict(self.rejects.counts),
                   "planners": self.planners(), "sync_stalls": self.stalls, "late_props": self.late_props,
                   "sim_resumes": list(getattr(getattr(self.clock, "state", None), "resumes", [])), **summary}
            (self.outdir / "summary.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        payload = encode("result", t=time.time(), **fields)
        end = time.monotonic() + linger
        while True:
            self.session.put(self.keys.bt_result, payload)
            if time.monotonic() > end or stop.wait(0.2):
                break
        return 0 if result.outcome == "SUCCESS" else 1

    def close(self) -> None:
        """Close the remote planners, what :meth:`own` was given, the trace file, then the rest."""
        for c in (*self.remotes.values(), *self._owned, self.sink):
            if c is not None:
                c.close()
        self.health.close()
        self.clock.close()
        self._stall_sub.undeclare()
        self._leave()
        self.token.undeclare()

    def _leave(self) -> None:
        """Out of the lock-step: the sim no longer waits for this process (its mission ended)."""
        if self.sync is not None:
            self.sync.close()
            self.sync = None

    def __enter__(self) -> MissionIO:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

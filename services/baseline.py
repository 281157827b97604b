"""The if-else baseline as a stack service: the paper's baseline (planners/baseline_keydoor.py)
driving the same remote planners as the ticker, from the same ``<ns>/props/**`` state.

``python -m services.baseline missions/keydoor.toml --out DIR [--video]`` stands where
``python -m services.ticker`` stands, on the same mission loop (services/loop.py): per tick
(``--period``, default 0.5 sim seconds) it drains the
propositions (PropStore, the ticker's staleness rule), records the state as a trace line
(``Action_X`` ⇔ X's postcondition, like the tree's trace), and advances the if-else chain:

- ``if not KeyStacked: StackKey``, then ``if not KeyDoorPassive: MoveKeyDoorPassive``, then
  ``if not PrizePassive: MovePrizePassive`` — each decided on the state seen when the
  previous skill ended;
- a skill is one goal to the planner service of its action (services/remote.py
  RemotePlanner), sent with ``params: {retries: 0}``: one attempt, no retry;
- a skill ends when its postcondition has been seen for ``--settle`` ticks, when the
  planner reports an error (``NoErr`` false for this goal), when the planner fails, or
  after T_TaskMax ticks; whatever happened, the chain moves on (no failure tracking);
- after the last skill: SUCCESS when all three postconditions hold, else FAILURE.

Publishes ``<ns>/bt/status`` (``running`` is the skill's action; ``statuses`` maps each
action to IDLE/RUNNING/SUCCESS/FAILURE), ``<ns>/bt/trace`` per tick, and ``<ns>/bt/result``
at the end, with ``DIR/trace.jsonl`` (flushed per tick) and ``DIR/summary.json`` (the
ticker's fields plus ``mode: baseline`` and ``steps``, what each skill did). Exit code 0 on
SUCCESS, 1 on FAILURE, 2 on a mission the baseline does not know, 3 when stopped.

The chain itself, free of Zenoh, is planners/baseline_keydoor.py's :class:`IfElseRunner`.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path

from planners.baseline_keydoor import IfElseRunner

from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .keys import Keys
from .state import DEFAULT_BOUNDS, PropStore, parse_bounds

__all__ = ["BaselineRunner", "main"]


class BaselineRunner:
    """An :class:`IfElseRunner` as the mission loop's runner (services/loop.py): it keeps the
    trace (``Action_X`` ⇔ X's postcondition, like the tree's) and writes each line to ``sink``."""

    def __init__(self, chain: IfElseRunner, sink=None) -> None:
        self.chain, self.sink = chain, sink
        self.trace: list[dict[str, bool]] = []

    @property
    def ticks(self) -> int:
        return len(self.trace)

    @property
    def status(self) -> str:
        return self.chain.status

    @property
    def done(self) -> bool:
        return self.chain.done

    @property
    def running(self) -> list[str]:
        return self.chain.running

    def statuses(self) -> dict[str, str]:
        return self.chain.statuses()

    def tick(self, state: Mapping[str, bool], at: float | None) -> None:
        self.chain.tick(state)
        step = self.chain.trace_step(state)
        self.trace.append(step)
        if self.sink:
            from bt_engine.traceio import trace_line

            self.sink.write(trace_line(len(self.trace) - 1, self.chain.status, step, at))
            self.sink.flush()

    def time_out(self) -> None:
        self.chain.stop("time limit")


def main(conf, ns: str, mission: str, period: float = 0.5, out: str | None = None,
         wait_for: tuple[str, ...] = ("perception", "planner"), bounds: dict[str, float] | None = None,
         wait_timeout: float = 300.0, video: bool = False, max_ticks: int | None = None,
         linger: float = 1.0, settle: int = 2, retries: int = 0) -> int:
    import zenoh

    from .mission import MissionIO, open_trace

    log = setup_logging("baseline")
    zenoh.init_log_from_env_or("error")
    keys, stop = Keys(ns), Stop()
    m, why = _load(mission)
    if m is None:
        log.error("%s", why)
        return 2
    outdir = Path(out) if out else None
    sink = open_trace(outdir, log)
    rc = 3
    with zenoh.open(conf) as session:
        io = MissionIO(session, keys, "baseline", m, PropStore(m.formula, bounds or DEFAULT_BOUNDS), log, outdir)
        remotes = io.remote_planners([t.action for t in m.tasks])
        runner = BaselineRunner(IfElseRunner.for_mission(m, remotes, settle=settle, retries=retries), sink)
        vid = _BaselineVideo(session, keys, outdir / "video.mp4", None) if video and outdir else None
        try:
            result = io.run(runner, period, max_ticks or m.time_limit, stop, wait_for, wait_timeout,
                            on_tick=(lambda r: vid.draw(runner.chain, runner.ticks, r.stale)) if vid else (lambda _r: None))
            if result is not None:
                for r in runner.chain.runs:
                    log.info("  %s (%s) ticks %s-%s: %s%s", r.skill, r.action, r.started, r.ended, r.how,
                             f" ({r.error})" if r.error else "")
                rc = io.finish(result, linger, stop, mode="baseline", steps=[asdict(r) for r in runner.chain.runs])
        finally:
            if runner.chain.current is not None:
                remotes[runner.chain.current.action].cancel()
            io.close(vid, sink)
    return rc


def _load(mission: str):
    """(the mission, None), or (None, why the baseline cannot run it)."""
    from bt_engine import load_mission
    from bt_engine.errors import LtlfbtError
    from planners.baseline_keydoor import STEPS

    try:
        m = load_mission(mission)
    except (LtlfbtError, OSError) as exc:
        return None, f"cannot load the mission: {exc}"
    actions = {t.action for t in m.tasks}
    if actions != {a for a, _s, _p in STEPS}:
        return None, (f"the if-else baseline knows the key-door actions {', '.join(a for a, _s, _p in STEPS)}; "
                      f"the mission {m.name} has {', '.join(sorted(actions)) or 'none'}")
    return m, None


class _BaselineVideo:
    """The head camera with detections beside the chain's state (the ticker's video, text panel)."""

    def __init__(self, session, keys: Keys, path: Path, _tree) -> None:
        from .ticker import VideoTap

        self.tap = VideoTap(session, keys, path, _tree)

    def draw(self, runner: IfElseRunner, tick: int, stale: list[str]) -> None:
        if not self.tap.read():
            return
        caption = f"baseline tick {tick}  {runner.status}" + (f"  stale: {','.join(stale)}" if stale else "")
        self.tap.frame(runner.panel(), caption)

    def close(self) -> None:
        self.tap.close()


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(ap)
    ap.add_argument("mission", help="mission file (missions/keydoor.toml)")
    ap.add_argument("--period", type=float, default=0.5, help="tick period in sim seconds (default 0.5)")
    ap.add_argument("--out", help="directory for trace.jsonl and summary.json")
    ap.add_argument("--wait-for", default="perception,planner", help="sources to hear from before the first tick")
    ap.add_argument("--stale", default="perception=3,planner=10", help="staleness bound per source, seconds")
    ap.add_argument("--video", action="store_true", help="write OUT/video.mp4 (head camera + the chain's state)")
    ap.add_argument("--max-ticks", type=int, help="stop after N ticks (default: the mission's time limit)")
    ap.add_argument("--settle", type=int, default=2, help="ticks a postcondition must be seen to end a skill (default 2)")
    ap.add_argument("--retries", type=int, default=0, help="re-plans the planner may make per skill (default 0: the paper's baseline)")
    args = ap.parse_args()
    try:
        bounds = parse_bounds(args.stale)
    except ValueError:
        ap.error(f"--stale: expected SOURCE=SECONDS,…, got {args.stale!r}")
    if args.period <= 0 or args.settle < 1 or args.retries < 0 or (args.max_ticks is not None and args.max_ticks < 1):
        ap.error("--period must be > 0, --settle ≥ 1, --retries ≥ 0, --max-ticks ≥ 1")
    raise SystemExit(main(config_from_args(args), args.ns, args.mission, args.period, args.out,
                          tuple(filter(None, args.wait_for.split(","))), bounds, video=args.video,
                          max_ticks=args.max_ticks, settle=args.settle, retries=args.retries))

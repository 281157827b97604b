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

from .common import Service, config_from_args
from .keys import Keys
from .mission import MissionIO, add_mission_arguments, load_for_service, mission_options
from .state import DEFAULT_BOUNDS, PropStore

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

    def stop_actions(self) -> None:
        """Cancel the goal still out there (the skill the chain is on)."""
        if self.chain.current is not None:
            self.chain.planners[self.chain.current.action].cancel()


def main(conf, ns: str, mission: str, period: float = 0.5, out: str | None = None,
         wait_for: tuple[str, ...] = ("perception", "planner"), bounds: dict[str, float] | None = None,
         wait_timeout: float = 300.0, video: bool = False, max_ticks: int | None = None,
         linger: float = 1.0, settle: int = 2, retries: int = 0) -> int:
    svc = Service("baseline", ns)
    if (m := _load(mission, svc.log)) is None:
        return 2
    store = PropStore(m.formula, bounds or DEFAULT_BOUNDS)
    with svc.session(conf) as session, MissionIO(session, svc.keys, "baseline", m, store, svc.log,
                                                  Path(out) if out else None) as io:
        chain = IfElseRunner.for_mission(m, io.remote_planners([t.action for t in m.tasks]), settle=settle,
                                         retries=retries)
        runner = BaselineRunner(chain, io.sink)
        vid = io.own(_BaselineVideo(session, svc.keys, io.outdir / "video.mp4")) if video and io.outdir else None
        return io.execute(runner, period, max_ticks or m.time_limit, svc.stop, wait_for, wait_timeout, linger,
                          halt=runner.stop_actions, summary=lambda: _summary(chain, svc.log),
                          on_tick=(lambda r: vid.draw(chain, runner.ticks, r.stale)) if vid else None)


def _summary(chain: IfElseRunner, log) -> dict:
    """What each skill did: logged, and summary.json's ``mode`` and ``steps``."""
    for r in chain.runs:
        log.info("  %s (%s) ticks %s-%s: %s%s", r.skill, r.action, r.started, r.ended, r.how,
                 f" ({r.error})" if r.error else "")
    return {"mode": "baseline", "steps": [asdict(r) for r in chain.runs]}


def _load(mission: str, log):
    """The mission, or None after logging why the baseline cannot run it."""
    from planners.baseline_keydoor import STEPS

    if (m := load_for_service(mission, log)) is None:
        return None
    actions = {t.action for t in m.tasks}
    if actions != {a for a, _s, _p in STEPS}:
        log.error("the if-else baseline knows the key-door actions %s; the mission %s has %s",
                  ", ".join(a for a, _s, _p in STEPS), m.name, ", ".join(sorted(actions)) or "none")
        return None
    return m


class _BaselineVideo:
    """The head camera with detections beside the chain's state (the ticker's video, text panel)."""

    def __init__(self, session, keys: Keys, path: Path) -> None:
        from .ticker import VideoTap

        self.tap = VideoTap(session, keys, path)

    def draw(self, runner: IfElseRunner, tick: int, stale: list[str]) -> None:
        if not self.tap.read():
            return
        caption = f"baseline tick {tick}  {runner.status}" + (f"  stale: {','.join(stale)}" if stale else "")
        self.tap.frame(runner.panel(), caption)

    def close(self) -> None:
        self.tap.close()


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_mission_arguments(ap, video="head camera + the chain's state")
    ap.add_argument("--settle", type=int, default=2, help="ticks a postcondition must be seen to end a skill (default 2)")
    ap.add_argument("--retries", type=int, default=0, help="re-plans the planner may make per skill (default 0: the paper's baseline)")
    args = ap.parse_args()
    opts = mission_options(ap, args)
    if args.settle < 1 or args.retries < 0:
        ap.error("--settle must be ≥ 1 and --retries ≥ 0")
    raise SystemExit(main(config_from_args(args), args.ns, args.mission, **opts, settle=args.settle,
                          retries=args.retries))

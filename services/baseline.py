"""The if-else baseline as a stack service: the paper's baseline (planners/baseline_keydoor.py)
driving the same remote planners as the ticker, from the same ``<ns>/props/**`` state.

``python -m services.baseline missions/keydoor.toml --out DIR [--video]`` stands where
``python -m services.ticker`` stands: per tick (``--period``, default 0.5 s) it drains the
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

:class:`IfElseRunner` is the chain itself, free of Zenoh: it drives any objects with the
bt_engine planner protocol.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .keys import Keys, Rejects, encode

__all__ = ["IfElseRunner", "SkillRun", "main"]


@dataclass(slots=True)
class SkillRun:
    """What one skill of the chain did (summary.json ``steps``)."""

    action: str
    skill: str
    started: int  # ticks numbered from 1, as in bt/status
    ended: int | None = None
    how: str = ""  # postcondition | error | planner failed | T_TaskMax | time limit
    error: str = ""


class IfElseRunner:
    """The baseline's if-else chain over planner-protocol objects, one :meth:`tick` per state.

    ``planners`` maps each action of planners/baseline_keydoor.STEPS to its planner;
    ``posts`` maps it to its postcondition predicate (default: the STEPS proposition).
    """

    def __init__(self, planners: Mapping[str, object], t_task_max: Callable[[str], int] | int = 1000,
                 settle: int = 2, retries: int = 0, posts: Mapping[str, Callable[[Mapping[str, bool]], bool]] | None = None,
                 tasks: Mapping[str, str] | None = None, post_text: Mapping[str, str] | None = None) -> None:
        from planners.baseline_keydoor import STEPS, baseline_plan

        missing = [a for a, _s, _p in STEPS if a not in planners]
        if missing:
            raise ValueError(f"no planner for {', '.join(missing)}")
        self.planners = planners
        self.t_task_max = t_task_max if callable(t_task_max) else (lambda _a, n=t_task_max: n)
        self.settle = settle
        self.retries = retries
        self.steps_def = STEPS
        self.action_of = {skill: action for action, skill, _p in STEPS}
        self.posts = dict(posts) if posts else {a: (lambda s, p=p: bool(s.get(p, False))) for a, _s, p in STEPS}
        self.tasks = dict(tasks or {})
        self.post_text = dict(post_text or {a: p for a, _s, p in STEPS})
        self.state: Mapping[str, bool] = {}
        self._plan = baseline_plan(lambda: self.state)
        self.current: SkillRun | None = None
        self.held = 0  # consecutive ticks the current skill's postcondition was seen
        self.pause = 0  # ticks to wait before the next decision
        self.runs: list[SkillRun] = []
        self.ticks = 0
        self.status = "RUNNING"

    @property
    def done(self) -> bool:
        return self.status != "RUNNING"

    @property
    def running(self) -> list[str]:
        return [self.current.action] if self.current else []

    def statuses(self) -> dict[str, str]:
        """Each action's status: RUNNING now, SUCCESS/FAILURE as its last run ended, else IDLE."""
        out = {a: "IDLE" for a, _s, _p in self.steps_def}
        for r in self.runs:
            out[r.action] = "RUNNING" if r.ended is None else ("SUCCESS" if r.how == "postcondition" else "FAILURE")
        return out

    def trace_step(self, state: Mapping[str, bool]) -> dict[str, bool]:
        """The trace entry: the state's propositions plus ``Action_X`` ⇔ X's postcondition."""
        step = {k: bool(v) for k, v in state.items() if isinstance(v, (bool, int))}
        for a, post in self.posts.items():
            step[a] = bool(post(state))
        return step

    def _end(self, how: str, error: str = "") -> None:
        run = self.current
        assert run is not None
        run.ended, run.how, run.error = self.ticks + 1, how, error
        self.planners[run.action].cancel()
        self.current = None
        self.pause = self.settle  # let the arm clear the view and perception see the result

    def stop(self, how: str = "time limit") -> None:
        """End the chain now (the mission's time limit): FAILURE unless every postcondition holds."""
        if self.current is not None:
            self._end(how)
        self.status = "SUCCESS" if all(p(self.state) for p in self.posts.values()) else "FAILURE"

    def tick(self, state: Mapping[str, bool]) -> str:
        """Advance the chain on ``state``; the status (RUNNING until the chain has run out)."""
        from bt_engine.planning import Feedback, Goal

        if self.done:
            return self.status
        self.state = state
        if self.current is None and self.pause > 0:
            self.pause -= 1
        elif self.current is None:
            skill = next(self._plan, None)
            if skill is None:
                self.status = "SUCCESS" if all(p(state) for p in self.posts.values()) else "FAILURE"
            else:
                action = self.action_of[skill]
                self.current = SkillRun(action, skill, self.ticks + 1)
                self.runs.append(self.current)
                self.held = 0
                goal = Goal(action, self.tasks.get(action, ""), self.post_text.get(action, ""),
                            params={"retries": self.retries})
                self.planners[action].start(goal, state)
        if self.current is not None:
            run = self.current
            planner = self.planners[run.action]
            fb = planner.poll(state)
            self.held = self.held + 1 if self.posts[run.action](state) else 0
            error = str(getattr(planner, "error", "") or "")
            if self.held >= self.settle:
                self._end("postcondition")
            elif fb is Feedback.FAILED:
                self._end("planner failed", error)
            elif error:
                self._end("error", error)
            elif self.ticks + 1 - run.started >= self.t_task_max(run.action):
                self._end("T_TaskMax")
        self.ticks += 1
        return self.status


def main(conf, ns: str, mission: str, period: float = 0.5, out: str | None = None,
         wait_for: tuple[str, ...] = ("perception", "planner"), bounds: dict[str, float] | None = None,
         wait_timeout: float = 300.0, video: bool = False, max_ticks: int | None = None,
         linger: float = 1.0, settle: int = 2, retries: int = 0) -> int:
    import zenoh

    from bt_engine import holds, load_mission, to_infix
    from bt_engine.compiler import compile_condition
    from bt_engine.errors import LtlfbtError
    from planners.baseline_keydoor import STEPS

    from .health import Health
    from .remote import RemotePlanner
    from .state import PropFeed, PropStore
    from .ticker import _open_trace

    log = setup_logging("baseline")
    zenoh.init_log_from_env_or("error")
    keys = Keys(ns)
    stop = Stop()
    try:
        m = load_mission(mission)
    except (LtlfbtError, OSError) as exc:
        log.error("cannot load the mission: %s", exc)
        return 2
    tasks = {t.action: t for t in m.tasks}
    if set(tasks) != {a for a, _s, _p in STEPS}:
        log.error("the if-else baseline knows the key-door actions %s; the mission %s has %s",
                  ", ".join(a for a, _s, _p in STEPS), m.name, ", ".join(tasks) or "none")
        return 2
    outdir = Path(out) if out else None
    if outdir:
        outdir.mkdir(parents=True, exist_ok=True)
    sink = _open_trace(outdir / "trace.jsonl", log) if outdir else None
    rejects = Rejects(log)
    store = PropStore(m.formula, bounds or {"perception": 3.0, "planner": 10.0})
    limit = max_ticks or m.time_limit
    trace: list[dict[str, bool]] = []
    rc = 3
    with zenoh.open(conf) as session:
        token = session.liveliness().declare_token(keys.alive("baseline"))
        health = Health(session, keys, "baseline", m.name, rejects)
        feed = PropFeed(session, keys, store, rejects, health)
        status_pub = session.declare_publisher(keys.bt_status)
        trace_pub = session.declare_publisher(keys.bt_trace)
        vid = _BaselineVideo(session, keys, outdir / "video.mp4", None) if video and outdir else None
        remotes = {a: RemotePlanner(session, keys, a, rejects) for a in tasks}
        runner = IfElseRunner(remotes, m.t_task_max_for, settle=settle, retries=retries,
                              posts={a: compile_condition(t.postcondition) for a, t in tasks.items()},
                              tasks={a: t.name for a, t in tasks.items()},
                              post_text={a: to_infix(t.postcondition) for a, t in tasks.items()})

        log.info("if-else baseline for %s; waiting for %s", m.name, ", ".join(wait_for) or "nothing")
        feed.wait_heard(wait_for, wait_timeout, stop, log)
        skipped = 0
        next_t = time.monotonic()
        try:
            while not stop and store.heard(wait_for) and not runner.done:
                feed.drain()
                state, stale = store.state(time.monotonic())
                if state is None:
                    skipped += 1
                else:
                    if runner.ticks >= limit:
                        runner.stop("time limit")
                    else:
                        runner.tick(state)
                    step = runner.trace_step(state)
                    trace.append(step)
                    if sink:
                        sink.write(json.dumps({"@t": len(trace) - 1, "@status": runner.status, **step},
                                              separators=(",", ":")) + "\n")
                        sink.flush()
                    trace_pub.put(encode("trace", tick=len(trace) - 1, step=step))
                    health.sent("trace")
                status_pub.put(encode(
                    "status", tick=len(trace), t=time.time(), status=runner.status, statuses=runner.statuses(),
                    stale=stale, running=runner.running, mission=m.name,
                    planners={n: r.describe() for n, r in remotes.items()}, rejected=dict(rejects.counts)))
                health.sent("status")
                if vid:
                    vid.draw(runner, len(trace), stale)
                if runner.done:
                    break
                next_t += period
                stop.wait(next_t - time.monotonic())
                if time.monotonic() - next_t > period:  # fell behind: do not burst
                    next_t = time.monotonic()
            if runner.done:
                sat = bool(holds(m.formula, trace)) if trace else None
                result = dict(outcome=runner.status, trace_satisfies=sat, ticks=len(trace), mission=m.name, t=time.time())
                log.info("result: %s after %d ticks (%d skipped as stale); trace satisfies the formula: %s",
                         runner.status, len(trace), skipped, sat)
                for r in runner.runs:
                    log.info("  %s (%s) ticks %s-%s: %s%s", r.skill, r.action, r.started, r.ended, r.how,
                             f" ({r.error})" if r.error else "")
                if outdir:
                    summary = {**result, "mode": "baseline", "skipped_ticks": skipped, "rejected": dict(rejects.counts),
                               "planners": {n: r.describe() for n, r in remotes.items()},
                               "steps": [asdict(r) for r in runner.runs]}
                    (outdir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
                payload = encode("result", **result)
                end = time.monotonic() + linger
                while True:  # a late subscriber still sees it
                    session.put(keys.bt_result, payload)
                    if time.monotonic() > end or stop.wait(0.2):
                        break
                rc = 0 if runner.status == "SUCCESS" else 1
        finally:
            if runner.current is not None:
                remotes[runner.current.action].cancel()
            for r in remotes.values():
                r.close()
            if vid:
                vid.close()
            if sink:
                sink.close()
            health.close()
            token.undeclare()
    return rc


class _BaselineVideo:
    """The head camera with detections beside the chain's state (the ticker's video, text panel)."""

    def __init__(self, session, keys: Keys, path: Path, _tree) -> None:
        from .ticker import _VideoTap

        self.tap = _VideoTap(session, keys, path, _tree)

    def draw(self, runner: IfElseRunner, tick: int, stale: list[str]) -> None:
        if not self.tap.read():
            return
        lines = ["if-else baseline (no retry)", ""]
        for r in runner.runs:
            lines.append(f"{r.skill}: {'RUNNING' if r.ended is None else ('SUCCESS' if r.how == 'postcondition' else 'FAILURE')}")
            if r.ended is not None and r.how != "postcondition":
                lines.append(f"   {r.how} {r.error[:60]}")
        caption = f"baseline tick {tick}  {runner.status}" + (f"  stale: {','.join(stale)}" if stale else "")
        self.tap.frame("\n".join(lines), caption)

    def close(self) -> None:
        self.tap.close()


if __name__ == "__main__":
    from .ticker import _bounds

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(ap)
    ap.add_argument("mission", help="mission file (missions/keydoor.toml)")
    ap.add_argument("--period", type=float, default=0.5, help="tick period in seconds (default 0.5)")
    ap.add_argument("--out", help="directory for trace.jsonl and summary.json")
    ap.add_argument("--wait-for", default="perception,planner", help="sources to hear from before the first tick")
    ap.add_argument("--stale", default="perception=3,planner=10", help="staleness bound per source, seconds")
    ap.add_argument("--video", action="store_true", help="write OUT/video.mp4 (head camera + the chain's state)")
    ap.add_argument("--max-ticks", type=int, help="stop after N ticks (default: the mission's time limit)")
    ap.add_argument("--settle", type=int, default=2, help="ticks a postcondition must be seen to end a skill (default 2)")
    ap.add_argument("--retries", type=int, default=0, help="re-plans the planner may make per skill (default 0: the paper's baseline)")
    args = ap.parse_args()
    try:
        bounds = _bounds(args.stale)
    except ValueError:
        ap.error(f"--stale: expected SOURCE=SECONDS,…, got {args.stale!r}")
    if args.period <= 0 or args.settle < 1 or args.retries < 0 or (args.max_ticks is not None and args.max_ticks < 1):
        ap.error("--period must be > 0, --settle ≥ 1, --retries ≥ 0, --max-ticks ≥ 1")
    raise SystemExit(main(config_from_args(args), args.ns, args.mission, args.period, args.out,
                          tuple(filter(None, args.wait_for.split(","))), bounds, video=args.video,
                          max_ticks=args.max_ticks, settle=args.settle, retries=args.retries))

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

:class:`IfElseRunner` is the chain itself, free of Zenoh: it drives any objects with the
bt_engine planner protocol.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .keys import Keys
from .state import DEFAULT_BOUNDS, PropStore, parse_bounds

__all__ = ["BaselineRunner", "IfElseRunner", "SkillRun", "main"]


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
        runner = BaselineRunner(_chain(m, remotes, settle, retries), sink)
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


def _chain(m, remotes: Mapping[str, object], settle: int, retries: int) -> IfElseRunner:
    """The if-else chain over the mission's tasks (postconditions compiled from the mission)."""
    from bt_engine import to_infix
    from bt_engine.compiler import compile_condition

    tasks = {t.action: t for t in m.tasks}
    return IfElseRunner(remotes, m.t_task_max_for, settle=settle, retries=retries,
                        posts={a: compile_condition(t.postcondition) for a, t in tasks.items()},
                        tasks={a: t.name for a, t in tasks.items()},
                        post_text={a: to_infix(t.postcondition) for a, t in tasks.items()})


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

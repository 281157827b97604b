"""One key-door trial in one process: the simulated Fetch, camera perception, the three
skills, and either the compiled Ψ^KD tree (``bt``) or the paper's if-else baseline
(planners/baseline_keydoor.py, the same chain the stack's baseline service runs).

Per tick: render the head camera → perception (skipped while the arm is in view, holding
the last propositions) → the state (perception's propositions plus the planners' NoErr) →
one tick of the tree (or the chain) → ``TICK_STEPS`` control steps of the arm. Writes
``trace.jsonl`` (flushed per tick), ``summary.json`` and ``video.mp4`` (the head camera
with detections, and the tree's live statuses beside it: perception/video.py).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from bt_engine import PlannerRegistry, Status, compile_mission, holds, load_mission
from bt_engine.errors import LtlfbtError
from bt_engine.export.text import to_status_panel
from bt_engine.mission import mission_file

if TYPE_CHECKING:
    from planners.baseline_keydoor import IfElseRunner
    from planners.fetch.planner import View

KEYDOOR = mission_file("keydoor")
TICK_STEPS = 10  # control steps (20 Hz) per tick: the tree and perception run at 2 Hz of sim time

__all__ = ["KEYDOOR", "TICK_STEPS", "TrialSummary", "run_trial"]


@dataclass(slots=True)
class TrialSummary:
    """What summary.json holds."""

    mode: str
    seed: int
    disturbance: str | None
    outcome: str
    ticks: int
    sim_time: float
    wall_time: float
    trace_satisfies: bool | None
    ground_truth: dict[str, bool]
    events: list[str] = field(default_factory=list)
    perturbation: str = "nominal"
    perception_frames: int = 0
    perception_skipped: int = 0


class _Rig:
    """The in-process pieces a trial ticks (the env, the arm, perception, the skills) and its
    outputs (events, video, trace file), with the clock, control and observation they share."""

    def __init__(self, env: Any, seed: int, perturbation: Any, out: Path | None, speed: float | None) -> None:
        from perception.keydoor import Perception
        from perception.video import VideoWriter
        from planners.fetch.motion import ArmKinematics
        from sim.keydoor import env as kd
        from sim.keydoor.perturb import Perturbation

        self.env = env or kd.make_env()
        self.env.unwrapped.perturb(perturbation or Perturbation())
        self.env.reset(seed=seed)
        self.u = self.env.unwrapped
        kin = ArmKinematics(self.u)
        from planners.fetch.planner import ArmDriver

        self.driver = ArmDriver(kin, kd.ARM_CLEAR)
        self.skills: dict = {}  # the action planners (the tree's or the baseline's): NoErr comes from them
        self.perception = Perception()
        self.events: list[str] = []
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        self.video = VideoWriter(out / "video.mp4" if out else None)
        self.sink = (out / "trace.jsonl").open("w", encoding="utf-8") if out else None
        self.speed = speed
        self.source: Any = None  # the tree or the chain: its tick count stamps the planners' messages
        self.sim0, self.wall0 = self.clock(), time.time()
        self.control(5)  # let the scene settle

    def clock(self) -> float:
        """Sim seconds (the frames' time base)."""
        return float(self.u.elapsed_steps[0]) / self.u.control_freq

    def control(self, n: int) -> None:
        """``n`` control steps of the arm, paced to ``speed`` if one is set."""
        for _ in range(n):
            arm, g = self.driver.next()
            self.env.step(self.u.action(arm, g))
        if self.speed is not None:  # no faster than ``speed`` sim seconds per wall second
            ahead = (self.clock() - self.sim0) / self.speed - (time.time() - self.wall0)
            if ahead > 0:
                time.sleep(ahead)

    def observe(self) -> tuple[dict[str, bool], Any, bool]:
        """Render the head camera, update perception: the state (with NoErr), the frame, arm in view."""
        from planners.fetch.planner import no_err

        u = self.u
        frame = u.capture_head()
        in_view = u.arm_in_view(frame)
        props = self.perception.update(frame.rgb, frame.depth, frame.intrinsic, frame.extrinsic, frame.sim_time,
                                       in_view)
        return {**props, "NoErr": no_err(self.skills)}, frame, in_view

    def view(self) -> View:
        """What perception last saw, for the skills."""
        from planners.fetch.planner import View

        p = self.perception
        return View(p.detections, p.valid_at, p.props)

    def say(self, msg: str) -> None:
        """An event stamped with the source's tick count."""
        self.events.append(f"tick {self.source.ticks if self.source is not None else 0}: {msg}")

    def close(self) -> None:
        """Finish the video and the trace file."""
        self.video.close()
        if self.sink:
            self.sink.close()


def run_trial(
    mode: str = "bt",
    seed: int = 1,
    disturbance=None,
    out: Path | None = None,
    env=None,
    progress: Callable[[str], None] | None = None,
    mission_path: Path = KEYDOOR,
    max_ticks: int | None = None,
    speed: float | None = None,
    perturbation=None,
    construction: str | None = None,
) -> TrialSummary:
    """One trial; ``env`` may be reused across trials (it is reset with ``seed``). ``speed``:
    at most that many sim seconds per wall second (None: as fast as the machine allows);
    ``construction``: the tree's (``sound``, ``recover``, ``paper``; None: the mission file's)."""
    t0 = time.time()
    rig = _Rig(env, seed, perturbation, out, speed)
    m = load_mission(mission_path)
    limit = max_ticks or m.time_limit
    try:
        if mode == "bt":
            outcome, ticks, trace = _tree(rig, m, construction, disturbance, limit, progress)
        elif mode == "baseline":
            outcome, ticks, trace = _chain(rig, m, disturbance, limit, progress)
        else:
            raise ValueError(f"unknown mode {mode!r}: bt or baseline")
    finally:
        rig.close()
    summary = _summary(rig, m, mode, seed, disturbance, outcome, ticks, trace, t0)
    if out is not None:
        (out / "summary.json").write_text(json.dumps(asdict(summary), indent=2) + "\n", encoding="utf-8")
    return summary


def _tree(rig: _Rig, m: Any, construction: str | None, disturbance: Any, limit: int,
          progress: Callable[[str], None] | None) -> tuple[str, int, list[dict[str, bool]]]:
    """Compile the mission, bind the in-process skills and tick the tree until it ends or the
    time limit: the outcome, the ticks and the trace."""
    from planners.fetch.planner import planners_for

    rig.source = tree = compile_mission(m, construction)
    reg = PlannerRegistry()
    rig.skills.update(planners_for(rig.driver, rig.view, rig.clock, log=rig.say))
    for action, planner in rig.skills.items():
        reg.register(action, planner)
    tree.bind(reg)
    tree.record(rig.sink)
    status = Status.RUNNING
    ticks = 0
    for ticks in range(1, limit + 1):
        state, frame, in_view = rig.observe()
        status = tree.tick(state, rig.clock())
        running = {a.name for a in tree.actions if a.status is Status.RUNNING}
        rig.video.add(frame.rgb, rig.perception.detections, in_view, to_status_panel(tree),
                      f"BT tick {ticks}  {status.value}")
        if progress:
            progress(f"tick {ticks} {status.value} running={','.join(sorted(running)) or '-'}")
        if status is not Status.RUNNING:
            break
        if disturbance is not None and disturbance.due(ticks, running) and (e := disturbance.apply(rig.u, ticks)):
            rig.events.append(e)
        rig.control(TICK_STEPS)
    return status.value, ticks, tree.trace or []


def _chain(rig: _Rig, m: Any, disturbance: Any, limit: int,
           progress: Callable[[str], None] | None) -> tuple[str, int, list[dict[str, bool]]]:
    """The paper's if-else baseline on the in-process skills, one attempt per skill."""
    from planners.baseline_keydoor import IfElseRunner
    from planners.fetch.planner import planners_for

    try:  # one attempt per skill: the paper's baseline does not retry
        rig.skills.update(planners_for(rig.driver, rig.view, rig.clock, retries=0, log=rig.say))
        rig.source = runner = IfElseRunner.for_mission(m, rig.skills)
    except ValueError as exc:
        raise LtlfbtError(str(exc)) from None
    return _baseline(runner, rig.u, rig.perception, rig.observe, rig.control, rig.clock, disturbance, rig.events,
                     rig.video, rig.sink, limit, progress)


def _summary(rig: _Rig, m: Any, mode: str, seed: int, disturbance: Any, outcome: str, ticks: int,
             trace: list[dict[str, bool]], t0: float) -> TrialSummary:
    """The trial's summary: the skills' errors as events, the sim's ground truth, Ψ on the trace."""
    from planners.fetch.planner import skill_errors

    for line in skill_errors(rig.skills).values():
        rig.events.append(f"error: {line}")
    u = rig.u
    gt = {k: bool(v[0]) for k, v in u.evaluate().items()}
    return TrialSummary(
        mode=mode, seed=seed, disturbance=disturbance.label if disturbance else None, outcome=outcome, ticks=ticks,
        sim_time=round(rig.clock() - rig.sim0, 3), wall_time=round(time.time() - t0, 2),
        trace_satisfies=bool(holds(m.formula, trace)) if trace else None, ground_truth=gt, events=rig.events,
        perturbation=u.perturbation.label,
        perception_frames=rig.perception.frames, perception_skipped=rig.perception.skipped,
    )


def _baseline(runner: IfElseRunner, u: Any, perception: Any, observe: Callable[[], tuple[dict[str, bool], Any, bool]],
              control: Callable[[int], None], clock: Callable[[], float], disturbance: Any, events: list[str],
              video: Any, sink: IO[str] | None, limit: int,
              progress: Callable[[str], None] | None) -> tuple[str, int, list[dict[str, bool]]]:
    """Tick the if-else chain on the in-process skills until it ends; the trace is recorded
    like the tree's (``Action_X`` ⇔ X's postcondition)."""
    from bt_engine.traceio import trace_line

    trace: list[dict[str, bool]] = []
    ticks = 0
    while not runner.done:
        state, frame, in_view = observe()
        if ticks >= limit:
            runner.stop("time limit")
        else:
            runner.tick(state)
        ticks += 1
        step = runner.trace_step(state)
        trace.append(step)
        if sink:
            sink.write(trace_line(ticks - 1, runner.status, step, clock()))
            sink.flush()
        running = runner.running
        video.add(frame.rgb, perception.detections, in_view, runner.panel(), f"baseline tick {ticks}  {runner.status}")
        if progress:
            progress(f"tick {ticks} baseline running={','.join(running) or '-'}")
        if runner.done:
            break
        if disturbance is not None and disturbance.due(ticks, set(running)) and (e := disturbance.apply(u, ticks)):
            events.append(e)
        control(TICK_STEPS)
    for r in runner.runs:
        if r.how != "postcondition":
            events.append(f"baseline: {r.skill} ended by {r.how}{': ' + r.error if r.error else ''}")
    return runner.status, ticks, trace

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
    from perception.keydoor import Perception
    from perception.video import VideoWriter
    from planners.fetch.motion import ArmKinematics
    from sim.keydoor import env as kd

    t0 = time.time()
    from sim.keydoor.perturb import Perturbation

    env = env or kd.make_env()
    env.unwrapped.perturb(perturbation or Perturbation())
    env.reset(seed=seed)
    u = env.unwrapped
    kin = ArmKinematics(u)
    from planners.fetch.planner import ArmDriver, View, no_err, planners_for, skill_errors

    driver = ArmDriver(kin, kd.ARM_CLEAR)
    skills: dict = {}  # the action planners (the tree's or the baseline's): NoErr comes from them
    perception = Perception()
    events: list[str] = []
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    video = VideoWriter(out / "video.mp4" if out else None)
    sink = (out / "trace.jsonl").open("w", encoding="utf-8") if out else None

    def clock() -> float:
        """Sim seconds (the frames' time base)."""
        return float(u.elapsed_steps[0]) / u.control_freq

    def control(n: int) -> None:
        for _ in range(n):
            arm, g = driver.next()
            env.step(u.action(arm, g))
        if speed is not None:  # no faster than ``speed`` sim seconds per wall second
            ahead = (clock() - sim0) / speed - (time.time() - wall0)
            if ahead > 0:
                time.sleep(ahead)

    def observe() -> tuple[dict[str, bool], object, bool]:
        frame = u.capture_head()
        in_view = u.arm_in_view(frame)
        props = perception.update(frame.rgb, frame.depth, frame.intrinsic, frame.extrinsic, frame.sim_time, in_view)
        return {**props, "NoErr": no_err(skills)}, frame, in_view

    sim0, wall0 = clock(), time.time()
    control(5)  # let the scene settle
    m = load_mission(mission_path)
    limit = max_ticks or m.time_limit
    status = Status.RUNNING
    ticks = 0
    trace: list[dict[str, bool]] = []

    def view() -> View:
        return View(perception.detections, perception.valid_at, perception.props)

    source = None  # the tree or the chain: its tick count stamps the planners' messages

    def say(msg: str) -> None:
        events.append(f"tick {source.ticks if source is not None else 0}: {msg}")

    try:
        if mode == "bt":
            source = tree = compile_mission(m, construction)
            reg = PlannerRegistry()
            skills.update(planners_for(driver, view, clock, log=say))
            for action, planner in skills.items():
                reg.register(action, planner)
            tree.bind(reg)
            tree.record(sink)
            for ticks in range(1, limit + 1):
                state, frame, in_view = observe()
                status = tree.tick(state, clock())
                running = {a.name for a in tree.actions if a.status is Status.RUNNING}
                video.add(frame.rgb, perception.detections, in_view, to_status_panel(tree), f"BT tick {ticks}  {status.value}")
                if progress:
                    progress(f"tick {ticks} {status.value} running={','.join(sorted(running)) or '-'}")
                if status is not Status.RUNNING:
                    break
                if disturbance is not None and disturbance.due(ticks, running) and (e := disturbance.apply(u, ticks)):
                    events.append(e)
                control(TICK_STEPS)
            trace = tree.trace or []
            outcome = status.value
        elif mode == "baseline":
            from planners.baseline_keydoor import IfElseRunner

            try:  # one attempt per skill: the paper's baseline does not retry
                skills.update(planners_for(driver, view, clock, retries=0, log=say))
                source = runner = IfElseRunner.for_mission(m, skills)
            except ValueError as exc:
                raise LtlfbtError(str(exc)) from None
            outcome, ticks, trace = _baseline(runner, u, perception, observe, control, clock, disturbance, events, video,
                                              sink, limit, progress)
        else:
            raise ValueError(f"unknown mode {mode!r}: bt or baseline")
    finally:
        video.close()
        if sink:
            sink.close()
    for line in skill_errors(skills).values():
        events.append(f"error: {line}")
    gt = {k: bool(v[0]) for k, v in u.evaluate().items()}
    summary = TrialSummary(
        mode=mode, seed=seed, disturbance=disturbance.label if disturbance else None, outcome=outcome, ticks=ticks,
        sim_time=round(clock() - sim0, 3), wall_time=round(time.time() - t0, 2),
        trace_satisfies=bool(holds(m.formula, trace)) if trace else None, ground_truth=gt, events=events,
        perturbation=u.perturbation.label,
        perception_frames=perception.frames, perception_skipped=perception.skipped,
    )
    if out is not None:
        (out / "summary.json").write_text(json.dumps(asdict(summary), indent=2) + "\n", encoding="utf-8")
    return summary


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

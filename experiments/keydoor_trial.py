"""One key-door trial in one process: the simulated Fetch, camera perception, the three
skills, and either the compiled Ψ^KD tree (``bt``) or the paper's if-else baseline.

Per tick: render the head camera → perception (skipped while the arm is in view, holding
the last propositions) → the state (perception's propositions plus the planners' NoErr) →
one tick of the tree → ``TICK_STEPS`` control steps of the arm. Writes ``trace.jsonl``
(flushed per tick), ``summary.json`` and ``video.mp4`` (the head camera with detections,
and the tree's live statuses beside it).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from bt_engine import PlannerRegistry, Status, compile_mission, holds, load_mission
from bt_engine.export.text import to_ascii

ROOT = Path(__file__).resolve().parent.parent
KEYDOOR = ROOT / "missions" / "keydoor.toml"
TICK_STEPS = 10  # control steps (20 Hz) per tick: the tree and perception run at 2 Hz of sim time
COLORS = {"key": (255, 60, 60), "door": (200, 200, 200), "prize": (60, 120, 255)}

__all__ = ["TrialSummary", "make_env", "run_trial"]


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


def make_env():
    """The FetchKeyDoor-v1 env (sim/keydoor/env.py)."""
    from sim.keydoor.env import make_env as make

    return make()


class _Video:
    def __init__(self, path: Path | None, size: tuple[int, int] = (1120, 480)) -> None:
        self.writer = None
        if path is not None:
            self.writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 4.0, size)
        self.size = size

    def add(self, rgb: np.ndarray, dets: dict, stale: bool, tree_text: str, caption: str) -> None:
        if self.writer is None:
            return
        img = cv2.resize(rgb, (640, 480), interpolation=cv2.INTER_NEAREST).copy()
        for name, d in dets.items():
            u, v = int(d.pixel[0] * 2), int(d.pixel[1] * 2)
            cv2.circle(img, (u, v), 14, COLORS[name], 2)
            cv2.putText(img, name, (u + 16, v), cv2.FONT_HERSHEY_SIMPLEX, 0.5, COLORS[name], 1, cv2.LINE_AA)
        if stale:
            cv2.putText(img, "arm in view: propositions held", (10, 470), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 200, 0), 1)
        panel = np.full((480, 480, 3), 24, np.uint8)
        colors = {"SUCCESS": (80, 200, 80), "FAILURE": (230, 80, 80), "RUNNING": (240, 190, 60)}
        y = 16
        cv2.putText(panel, caption, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        for line in tree_text.splitlines():
            y += 12
            if y > 476:
                break
            c = next((col for k, col in colors.items() if k in line), (150, 150, 150))
            cv2.putText(panel, line[:78], (4, y), cv2.FONT_HERSHEY_PLAIN, 0.8, c, 1, cv2.LINE_AA)
        frame = np.concatenate([img, panel], axis=1)
        self.writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()


_PANEL_KINDS = {"mission", "finally", "task", "selector", "action"}


def _compact(tree) -> str:
    """The tree's status lines without the task internals (a video panel is small): no
    sequences or conditions, and of the parallels only the mission's ∧."""
    lines = to_ascii(tree, statuses=True, unicode=False).splitlines()
    return "\n".join(line for node, line in zip(tree.nodes, lines)
                     if node.kind in _PANEL_KINDS or (node.kind == "parallel" and node.name == "∧"))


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
) -> TrialSummary:
    """One trial; ``env`` may be reused across trials (it is reset with ``seed``). ``speed``:
    at most that many sim seconds per wall second (None: as fast as the machine allows)."""
    from perception.keydoor import Perception
    from planners.fetch.motion import ArmKinematics
    from sim.keydoor import env as kd

    t0 = time.time()
    from sim.keydoor.perturb import Perturbation

    env = env or make_env()
    env.unwrapped.perturb(perturbation or Perturbation())
    env.reset(seed=seed)
    u = env.unwrapped
    kin = ArmKinematics(u)
    from planners.fetch.planner import ArmDriver, View, planners_for

    driver = ArmDriver(kin, kd.ARM_CLEAR)
    errors: dict[str, str] = {}
    perception = Perception()
    events: list[str] = []
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    video = _Video(out / "video.mp4" if out else None)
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
        return {**props, "NoErr": not errors}, frame, in_view

    sim0, wall0 = clock(), time.time()
    control(5)  # let the scene settle
    m = load_mission(mission_path)
    limit = max_ticks or m.time_limit
    status = Status.RUNNING
    ticks = 0
    trace: list[dict[str, bool]] = []
    try:
        if mode == "bt":
            tree = compile_mission(m)
            reg = PlannerRegistry()
            def view() -> View:
                return View(perception.detections, perception.valid_at)

            def say(msg: str) -> None:
                events.append(f"tick {tree.ticks}: {msg}")

            for action, planner in planners_for(driver, view, errors, clock, log=say).items():
                reg.register(action, planner)
            tree.bind(reg)
            tree.record(sink)
            for ticks in range(1, limit + 1):
                state, frame, in_view = observe()
                status = tree.tick(state, clock())
                running = {a.name for a in tree.actions if a.status is Status.RUNNING}
                video.add(frame.rgb, perception.detections, in_view, _compact(tree), f"BT tick {ticks}  {status.value}")
                if progress:
                    progress(f"tick {ticks} {status.value} running={','.join(sorted(running)) or '-'}")
                if status is not Status.RUNNING:
                    break
                if disturbance is not None and disturbance.due(ticks, running):
                    events.append(disturbance.apply(u, ticks))
                control(TICK_STEPS)
            trace = tree.trace or []
            outcome = status.value
        elif mode == "baseline":
            outcome, ticks, trace = _baseline(u, driver, perception, observe, control, disturbance, events, video, sink,
                                              limit, progress)
        else:
            raise ValueError(f"unknown mode {mode!r}: bt or baseline")
    finally:
        video.close()
        if sink:
            sink.close()
    for line in errors.values():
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


def _baseline(u, driver, perception, observe, control, disturbance, events, video, sink, limit, progress):
    """Run planners/baseline_keydoor.py's if-else chain; the trace is recorded like the tree's."""
    from planners.baseline_keydoor import STEPS, baseline_plan
    from planners.fetch.skills import SkillError, plan_skill

    trace: list[dict[str, bool]] = []
    ticks = 0
    posts = {action: post for action, _skill, post in STEPS}
    action_of = {skill: action for action, skill, _post in STEPS}
    state: dict[str, bool] = {}

    def tick(running: str | None) -> dict[str, bool]:
        nonlocal ticks, state
        ticks += 1
        state, frame, in_view = observe()
        step = {**state, **{a: bool(state.get(p, False)) for a, p in posts.items()}}
        trace.append(step)
        if sink:
            sink.write(json.dumps({"@t": ticks - 1, **step}, separators=(",", ":")) + "\n")
            sink.flush()
        video.add(frame.rgb, perception.detections, in_view, f"if-else baseline\nrunning: {running or '-'}",
                  f"baseline tick {ticks}")
        if progress:
            progress(f"tick {ticks} baseline running={running or '-'}")
        if disturbance is not None and disturbance.due(ticks, {running} if running else set()):
            events.append(disturbance.apply(u, ticks))
        return state

    tick(None)
    for skill in baseline_plan(lambda: state):
        action = action_of[skill]
        try:
            driver.run(action, plan_skill(driver.kin, skill, perception.detections, driver.clear)[0])
        except SkillError as exc:
            events.append(f"baseline: {exc}")
            break
        while driver.busy and ticks < limit:
            control(10)
            tick(action)
        for _ in range(2):  # let perception see the result with the arm out of the way
            control(10)
            tick(None)
    ok = all(state.get(p) for p in posts.values())
    return ("SUCCESS" if ok else "FAILURE"), ticks, trace

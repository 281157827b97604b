"""The stack's lock-step pipeline in one process: `ltlfbt run keydoor` gives the trace the
distributed stack gives for the same seed and disturbance.

The same work classes the services run, called in the order the lock-step fixes
(services/lockstep.py, docs/keys.md § Lock-step), with the wire encoding between them and no
Zenoh. Per control step N:

1. *sense*: the sim's joint state and, every ``camera_every`` steps, its head camera
   (services.sim.KeydoorSim) → perception (services.perception.FrameToProps) → the planner's
   turn (services.planner.FetchArm): the goals the last tick sent (services.goals.GoalBook),
   the step's joint state and command, every 10 steps a poll of the active goal whose
   feedback and NoErr go to the ticker;
2. *decide*, at a tick (every ``period`` sim seconds): the ticker's own loop
   (services.loop.MissionLoop over a services.state.PropStore, the tree or the if-else chain
   with a services.goal_policy.GoalPolicy per action) — this module is its clock;
3. *observe*: a due disturbance asked of the sim as the study's watcher asks for it
   (experiments/keydoor_study/run.py);
4. the command computed from step N's joints → ``env.step`` → N+1.

What is not modelled is what lock-step makes irrelevant: wall-time re-sends and staleness
(both judged on sim time here: nothing is ever late in one process).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bt_engine.mission import mission_file

__all__ = ["KEYDOOR", "Pipeline", "PipelineRun", "TrialSummary", "run_pipeline"]

KEYDOOR = mission_file("keydoor")

log = logging.getLogger("ltlfbt.pipeline")
INSTANCE = "direct-inproc"  # the planner's instance name (the stack's is STRATEGY-PID)


def _wire(kind: str, fields: dict) -> dict:
    """``fields`` as the receiver decodes them (services/keys.py): the values a process sees."""
    from services.keys import decode, encode

    return decode(kind, encode(kind, **fields))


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


@dataclass
class PipelineRun:
    """What one run did, beyond the trace: for the summary and the video."""

    events: list[str] = field(default_factory=list)
    last_rgb: Any = None
    in_view: bool = False


class Pipeline:
    """The stack's processes in one: the clock :class:`~services.loop.MissionLoop` waits on is
    the world itself, stepped (sense → decide → observe → advance) until a tick is due."""

    def __init__(self, env: Any, seed: int, disturbance: Any = None, speed: float | None = None,
                 say: Callable[[str], None] | None = None, defer: bool = True) -> None:
        from perception.keydoor import Perception
        from planners.fetch.skills import SKILLS
        from services.clock import Pacer
        from services.goal_policy import GoalPolicy
        from services.goals import GoalBook
        from services.keys import Rejects
        from services.perception import FrameToProps
        from services.planner import FetchArm
        from services.sim import CONTROL_HZ, KeydoorSim

        self.run = PipelineRun()
        self.say = say or self.run.events.append
        self.sim = KeydoorSim(env, seed)
        self.seed = seed
        self.rejects = Rejects(log)
        self.frames = FrameToProps(Perception(), self.rejects)
        self.arm = FetchArm(tuple(SKILLS), "direct", self.say)
        self.book = GoalBook(INSTANCE, log, on_end=lambda a, _g, why: self.arm.end(a, why))
        self.goals: list[tuple[str, dict]] = []  # sent by the last tick, served at the planner's next turn
        # The ticker's goals go out after its tick (defer), the baseline's at once, as on the stack.
        self.policies = {a: GoalPolicy(self._sender(a), defer=defer, clock=lambda: self.sim.t) for a in SKILLS}
        for a, pol in self.policies.items():
            pol.token(f"ltlfbt/inproc/@alive/planner/{a}/{INSTANCE}", True)
        self.store: Any = None  # the ticker's PropStore (:meth:`attach`)
        self.outbox: list[tuple[str, dict]] = []  # props messages not yet drained by the ticker
        self.disturbance = disturbance
        self.pace = Pacer(speed, CONTROL_HZ)
        self.last_tick: tuple[int, list[str]] | None = None  # (ticks, running) of the last turn
        self.sensed = False  # this step's sense stage is done (decide and observe to come)
        self.outbox.append(("planner", {"NoErr": self.arm.no_err}))  # the planner's beat heard before the first tick

    # ---- the ticker's side

    def attach(self, store: Any) -> None:
        """The ticker's store (built by the caller with the mission's formula)."""
        self.store = store

    def drain(self) -> None:
        """The props messages so far into the store (the ticker's PropFeed.drain)."""
        while self.outbox:
            source, props = self.outbox.pop(0)
            self.store.update(source, props, self.sim.t)

    def report(self, ticks: int, running: list[str]) -> None:
        """One turn of the ticker: what the observers see of it (bt/status)."""
        self.last_tick = (ticks, list(running))

    def _sender(self, action: str) -> Callable[[str, int, Any], None]:
        def send(op: str, gid: int, goal: Any) -> None:
            self.goals.append((action, _wire("goal", dict(op=op, goal_id=gid, action=goal.action, task=goal.task,
                                                          postcondition=goal.postcondition, params=dict(goal.params),
                                                          sent=0.0))))
        return send

    # ---- the clock (services.clock.Clock)

    def now(self) -> float:
        return self.sim.t

    def wait_until(self, t: float, stop) -> bool:
        """Step the world until a step at or after sim time ``t`` has been sensed."""
        while not stop:
            if not self.sensed:
                self._sense()
            if self.sim.t >= t - 1e-9:
                return True
            self._observe_and_advance()
        return False

    def wall(self) -> float:
        """The store's staleness clock: sim time (in one process nothing is late)."""
        return self.sim.t

    # ---- the world's stages

    def _sense(self) -> None:
        """Step N's sensor messages, perception's answer and the planner's turn."""
        sim = self.sim
        joints = _wire("joints", sim.joints())
        if sim.step % sim.camera_every == 0:
            cam = sim.camera()
            self.run.last_rgb, self.run.in_view = cam, bool(cam["arm_in_view"])
            for kind, fields in self.frames.take(cam, time.time()).items():
                msg = _wire(kind, fields)
                if kind == "props":
                    self.outbox.append(("perception", msg["props"]))
                else:
                    self.arm.detections(msg)
        self._planner_turn(joints)
        self.sensed = True

    def _planner_turn(self, joints: dict) -> None:
        """services.planner._Turn: the goals waiting, then the joint state, its command, a poll when due."""
        while self.goals:
            action, msg = self.goals.pop(0)
            reply, feedback = self.book.serve(action, msg)
            pol = self.policies[action]
            for gid, state in feedback:
                pol.feedback(gid, state, INSTANCE)
            pol.reply(msg["goal_id"], reply["goal_id"], reply["accepted"], reply["planner"], reply.get("msg", ""))
        cmd, due = self.arm.joints(joints)
        if cmd is not None:
            self.sim.command(_wire("cmd", dict(arm=[float(x) for x in cmd[0]], gripper=float(cmd[1]),
                                               source=INSTANCE, step=joints["step"])))
        if due:
            fb, no_err = self.arm.beat(self.book.active, self.book.goal)
            if fb is not None and self.book.active == fb[0]:
                self.policies[fb[0]].feedback(fb[1], fb[2], INSTANCE, fb[3])
            self.outbox.append(("planner", {"NoErr": no_err}))

    def _observe_and_advance(self) -> None:
        """The observers (a due disturbance), then the step."""
        if self.disturbance is not None and self.last_tick is not None:
            self._disturb(*self.last_tick)
        self.last_tick = None
        self.sim.advance()
        self.sensed = False
        self.pace.wait(_NEVER)

    def _disturb(self, ticks: int, running: list[str]) -> None:
        """The study's watcher: at the tick the disturbance is due, ask the sim (a snatch
        before its moment asks again next tick)."""
        from sim.keydoor.disturb import NOTHING_HELD, as_sim_step

        d = self.disturbance
        if not d.due(ticks, set(running)):
            return
        d.fired_at = ticks
        ok, text = self.sim.control(dict(op="disturb", kind=d.kind, seed=self.seed, hold=d.delay))
        if ok and text.endswith(NOTHING_HELD):
            d.fired_at = None
            return
        text = as_sim_step(text)[0]  # as the study writes it
        self.run.events.append(f"tick {ticks}: {text}" if ok else f"tick {ticks}: disturbance refused: {text}")


class _Never:
    """A stop flag that is never set (the pacer's wait)."""

    def __bool__(self) -> bool:
        return False

    def wait(self, seconds: float) -> bool:
        time.sleep(max(0.0, seconds))
        return False


_NEVER = _Never()


def out_paths(out: Path | None) -> tuple[Path | None, Path | None]:
    """trace.jsonl and video.mp4 under ``out`` (None without one)."""
    if out is None:
        return None, None
    out.mkdir(parents=True, exist_ok=True)
    return out / "trace.jsonl", out / "video.mp4"


def run_pipeline(mode: str, seed: int, disturbance: Any = None, out: Path | None = None,
                 progress: Callable[[str], None] | None = None, max_ticks: int | None = None,
                 speed: float | None = None, env: Any = None, perturbation: Any = None,
                 construction: str | None = None, mission_path: str | Path | None = None, period: float = 0.5):
    """One trial through :class:`Pipeline`: the tree (``bt``) or the if-else chain
    (``baseline``) ticked by the ticker's own loop; ``trace.jsonl`` (flushed per tick),
    ``video.mp4`` and the :class:`~experiments.keydoor_trial.TrialSummary`."""
    from bt_engine import holds, load_mission
    from perception.video import VideoWriter
    from services.loop import MissionLoop
    from services.state import DEFAULT_BOUNDS, PropStore
    from sim.keydoor import env as kd
    from sim.keydoor.perturb import Perturbation

    t0 = time.time()
    m = load_mission(str(mission_path or KEYDOOR))
    env = env or kd.make_env()
    env.unwrapped.perturb(perturbation or Perturbation())
    ticked: list[Any] = []  # the runner, once built: the planners' log lines carry its tick
    world = Pipeline(env, seed, disturbance, speed,
                     say=lambda msg: world.run.events.append(f"tick {ticked[0].ticks if ticked else 0}: {msg}"),
                     defer=mode == "bt")
    store = PropStore(m.formula, DEFAULT_BOUNDS)
    world.attach(store)
    trace_path, video_path = out_paths(out)
    sink = trace_path.open("w", encoding="utf-8") if trace_path else None
    video = VideoWriter(video_path)
    try:
        runner, panel = _runner(mode, m, construction, world.policies, sink)
        ticked.append(runner)
        label = "BT" if mode == "bt" else "baseline"

        def report(r) -> None:
            world.report(runner.ticks, runner.running)
            if not r.ticked:
                return
            cam = world.run.last_rgb
            if cam is not None and video_path is not None:
                import numpy as np

                rgb = np.frombuffer(cam["rgb"], np.uint8).reshape(cam["height"], cam["width"], 3)
                video.add(rgb, world.frames.perception.detections, world.run.in_view, panel(),
                          f"{label} tick {runner.ticks}  {runner.status}")
            if progress:
                progress(f"tick {runner.ticks} {runner.status} running={','.join(runner.running) or '-'}")

        loop = MissionLoop(runner, store, world, period, max_ticks or m.time_limit, m.formula, drain=world.drain,
                           report=report, wall=world.wall)
        world.wait_until(0.0, _NEVER)  # step 0 sensed: the first clock the ticker hears
        world.drain()
        result = loop.run(_NEVER)
        if hasattr(runner, "stop_actions"):
            runner.stop_actions()
    finally:
        video.close()
        if sink:
            sink.close()
    trace = runner.trace
    from planners.fetch.planner import skill_errors

    events = world.run.events + [f"error: {line}" for line in skill_errors(world.arm.planners).values()]
    if mode == "baseline":
        events += [f"baseline: {r.skill} ended by {r.how}{': ' + r.error if r.error else ''}"
                   for r in runner.chain.runs if r.how != "postcondition"]
    u = env.unwrapped
    p = world.frames.perception
    return TrialSummary(
        mode=mode, seed=seed, disturbance=disturbance.label if disturbance else None, outcome=result.outcome,
        ticks=result.ticks, sim_time=round(world.sim.t, 3), wall_time=round(time.time() - t0, 2),
        trace_satisfies=bool(holds(m.formula, trace)) if trace else None,
        ground_truth={k: bool(v[0]) for k, v in u.evaluate().items()}, events=events,
        perturbation=u.perturbation.label, perception_frames=p.frames, perception_skipped=p.skipped)


def _runner(mode: str, m: Any, construction: str | None, planners: dict, sink) -> tuple[Any, Callable[[], str]]:
    """The ticker's runner (the compiled tree) or the baseline service's (the if-else chain),
    on the pipeline's goal policies; and the video's side panel."""
    from bt_engine import compile_mission
    from bt_engine.errors import LtlfbtError
    from bt_engine.export.text import to_status_panel
    from services.loop import TreeRunner

    if mode == "bt":
        tree = compile_mission(m, construction)
        tree.record(sink)
        return TreeRunner(tree, planners), lambda: to_status_panel(tree)
    if mode == "baseline":
        from planners.baseline_keydoor import IfElseRunner
        from services.baseline import BaselineRunner

        try:  # one attempt per skill: the paper's baseline does not retry
            chain = IfElseRunner.for_mission(m, planners, settle=2, retries=0)
        except ValueError as exc:
            raise LtlfbtError(str(exc)) from None
        return BaselineRunner(chain, sink), chain.panel
    raise ValueError(f"unknown mode {mode!r}: bt or baseline")

"""The Fetch skills as action-node planners (the bt_engine planner protocol).

One :class:`ArmDriver` owns the arm; each :class:`SkillPlanner` serves one action of Ψ^KD.
On ``start`` a planner plans its skill from the latest perception (never ground truth) and
hands the plan to the driver, which the trial loop steps once per control step. On
``poll`` it checks the grasp, re-plans when an attempt ended without the postcondition
(up to ``retries`` times), and reports an error — the paper's NoErr false — when it cannot
plan or a grasp closes on nothing. Cancelling stops the arm and sends it back to the pose
that clears the camera.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import sapien

from bt_engine.planning import Feedback, Goal
from sim.keydoor.layout import TABLE_Z

from .motion import GRIPPER_CLOSED, GRIPPER_OPEN, ArmKinematics, Waypoint, interpolate
from .skills import HOVER, SKILLS, Plan, SkillError, plan_pick_place, skill_targets

__all__ = ["STRATEGIES", "ArmDriver", "SkillPlanner", "planners_for", "retime"]

STRATEGIES = ("direct", "gentle")
GENTLE = 1.6  # the "gentle" back end moves through the same waypoints 1.6× slower (less swing at the grasp)
EMPTY_GRIP = 0.004  # finger joint opening (m) below which a closed gripper holds nothing


@dataclass(slots=True)
class ArmDriver:
    """The one arm: a queue of per-step targets, or a hold of the last one."""

    kin: ArmKinematics
    clear: np.ndarray
    target: np.ndarray = field(default_factory=lambda: np.zeros(7))
    gripper: float = GRIPPER_OPEN
    queue: list = field(default_factory=list)
    step_index: int = 0
    owner: str | None = None
    check_at: int | None = None
    grasp_failed: bool = False

    def __post_init__(self) -> None:
        self.target = np.array(self.clear, dtype=float)

    def lift(self, start: np.ndarray) -> list[Waypoint]:
        """Straight up to the carrying height, gripper unchanged, when the gripper is below it.

        A plan or a retreat that begins mid-manipulation (a goal cancelled or re-sent, the
        ticker gone) must not swing the arm across the table from down there.
        """
        pose = self.kin.ee_pose(start)
        if pose.p[2] >= TABLE_Z + HOVER - 0.02:
            return []
        up = sapien.Pose(p=[float(pose.p[0]), float(pose.p[1]), TABLE_Z + HOVER], q=pose.q)
        qs = self.kin.line(pose, up, start, 4)
        return [Waypoint(q, self.gripper, 8) for q in qs] if qs else []

    def run(self, owner: str, plan: Plan) -> None:
        """Start executing ``plan`` for ``owner`` (lifting first if the gripper is low).

        A plan that starts with the gripper closed (a goal taken up again after a stop
        mid-carry) keeps the grip down to the grasp point, puts what it holds down there
        and grasps again — opening on the way would drop it anywhere.
        """
        start = self.kin.arm()
        pre = self.lift(start)
        wps, check = list(plan.waypoints), plan.grasp_check_after
        grasp = next((i for i, w in enumerate(wps) if w.gripper == GRIPPER_CLOSED), None)
        if self.gripper == GRIPPER_CLOSED and grasp is not None:
            put_down = Waypoint(wps[grasp].arm, GRIPPER_OPEN, 20)
            wps = [Waypoint(w.arm, GRIPPER_CLOSED, w.steps) for w in wps[:grasp]] + [put_down] + wps[grasp:]
            check += put_down.steps
        self.queue = list(interpolate(start, pre + wps))
        self.step_index = 0
        self.owner = owner
        self.check_at = check + sum(w.steps for w in pre)
        self.grasp_failed = False

    def hold(self) -> None:
        """Abandon the current plan and stay at the last target, gripper as it is."""
        self.queue = []
        self.step_index = 0
        self.check_at = None
        self.owner = None

    def retreat(self) -> None:
        """Abandon the current plan: up if low, then to the clear pose with the gripper open."""
        self.queue = list(interpolate(self.target, self.lift(self.target) + [Waypoint(self.clear, GRIPPER_OPEN, 60)]))
        self.step_index = 0
        self.check_at = None
        self.owner = None

    @property
    def busy(self) -> bool:
        return self.step_index < len(self.queue)

    def next(self) -> tuple[np.ndarray, float]:
        """Arm target and gripper for the next control step."""
        if self.busy:
            self.target, self.gripper = self.queue[self.step_index]
            self.step_index += 1
            if self.check_at is not None and self.step_index == self.check_at:
                fingers = self.kin.qpos()[-2:]
                if float(np.mean(fingers)) < EMPTY_GRIP:
                    self.grasp_failed = True
                    self.retreat()
        return self.target, self.gripper


def retime(plan: Plan, factor: float) -> Plan:
    """The same waypoints, each reached in ``factor`` times as many control steps."""
    wps, total, check = [], 0, None
    for w in plan.waypoints:
        if check is None and total >= plan.grasp_check_after:
            check = sum(x.steps for x in wps)
        total += w.steps
        wps.append(Waypoint(w.arm, w.gripper, max(1, round(w.steps * factor))))
    return Plan(wps, check if check is not None else sum(x.steps for x in wps))


class SkillPlanner:
    """Serves one Ψ^KD action with its pick-and-place skill."""

    def __init__(self, action: str, driver: ArmDriver, seen: Callable[[], dict], errors: dict[str, str],
                 retries: int = 2, settle_ticks: int = 3, strategy: str = "direct") -> None:
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {strategy!r}: {', '.join(STRATEGIES)}")
        self.strategy = strategy
        self.action = action
        self.skill = SKILLS[action]
        self.driver = driver
        self.seen = seen
        self.errors = errors
        self.retries = retries
        self.settle_ticks = settle_ticks
        self.attempts = 0
        self.waiting = 0
        self.goal: Goal | None = None

    def _attempt(self) -> None:
        self.attempts += 1
        self.waiting = 0
        try:
            pick, pz, drop, dz = skill_targets(self.skill, self.seen())
            plan = plan_pick_place(self.driver.kin, pick, pz, drop, dz, self.driver.clear)
        except SkillError as exc:
            self.errors[self.action] = str(exc)
            self.driver.retreat()
            return
        if self.strategy == "gentle":
            plan = retime(plan, GENTLE)
        self.driver.run(self.action, plan)

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        self.goal = goal
        self.attempts = 0
        self.errors.pop(self.action, None)
        self._attempt()

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        if self.action in self.errors:
            return Feedback.RUNNING  # NoErr is false now; the tree reacts through its constraints
        d = self.driver
        if d.owner == self.action and d.grasp_failed:
            self.errors[self.action] = f"{self.skill}: the grasp closed on nothing"
            return Feedback.RUNNING
        if d.busy:
            return Feedback.RUNNING
        # The attempt is over and the tree still runs this action: its postcondition is not
        # (yet) seen. Wait for perception to settle, then try again with what it sees now.
        self.waiting += 1
        if self.waiting >= self.settle_ticks:
            if self.attempts > self.retries:
                self.errors[self.action] = f"{self.skill}: {self.attempts} attempts, postcondition still false"
            else:
                self._attempt()
        return Feedback.RUNNING

    def cancel(self) -> None:
        self.errors.pop(self.action, None)
        if self.driver.owner == self.action:
            self.driver.retreat()

    def hold(self) -> None:
        """Stop where the arm is, grip unchanged (a protective stop: nobody supervises the goal)."""
        self.errors.pop(self.action, None)
        if self.driver.owner == self.action:
            self.driver.hold()


def planners_for(driver: ArmDriver, seen: Callable[[], dict], errors: dict[str, str], **kw) -> dict[str, SkillPlanner]:
    """One planner per Ψ^KD action."""
    return {a: SkillPlanner(a, driver, seen, errors, **kw) for a in SKILLS}

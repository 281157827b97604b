"""The Fetch skills as action-node planners (the bt_engine planner protocol).

One :class:`ArmDriver` owns the arm; each :class:`SkillPlanner` serves one action of Ψ^KD.
A planner never plans from what it saw while its arm was in the way: it first brings the
arm to the look pose (out of the head camera's view), waits for perception's detections
from a frame taken there (never ground truth), plans from them and hands the plan to the
driver, which the host steps once per control step. A grasp that closes on nothing, or an
attempt that ends without the postcondition, sends it back to look and plan again (up to
``retries`` re-plans); it ends FAILED with its reason when it cannot plan, cannot see, or
runs out of attempts, and the paper's NoErr is derived from those reasons in one place
(:func:`skill_errors`). Cancelling sends the arm back to the look pose.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sapien

from bt_engine.planning import Feedback, Goal
from sim.keydoor.layout import TABLE_Z

from .motion import GRIPPER_CLOSED, GRIPPER_OPEN, ArmKinematics, Waypoint, interpolate
from .skills import HOVER, SKILLS, Plan, SkillError, plan_skill

__all__ = ["STRATEGIES", "ArmDriver", "SkillPlanner", "View", "no_err", "planners_for", "retime", "skill_errors"]

STRATEGIES = ("direct", "gentle")
GENTLE = 1.6  # the "gentle" back end moves through the same waypoints 1.6× slower (less swing at the grasp)
EMPTY_GRIP = 0.004  # finger joint opening (m) below which a closed gripper holds nothing
PUT_DOWN_Z = 0.05  # gripper height at which a retreat lets go of what it holds (a block's drop ≤ 1.5 cm)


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
    grip: tuple[float, float] = (EMPTY_GRIP, 0.05)  # finger opening the current plan's grasp must give
    grasp_failed_by: str | None = None  # the owner whose grasp missed (cleared by its next plan)
    grasp_opening: float = 0.0  # the finger opening that made it miss
    put_back: tuple = ()  # the current plan's way back to its pick spot (Plan.put_back)
    carry_from: int | None = None  # queue index from which the current plan carries what it grasped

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
        self.put_back, self.carry_from = tuple(plan.put_back), (self.check_at if plan.put_back else None)
        self.grip = plan.grip
        self.grasp_failed_by = None

    def let_go(self) -> None:
        """Abandon a grasp where it is: open the gripper here (what it holds stays put), then
        straight up and back to the look pose."""
        here = np.array(self.target, dtype=float)
        self.gripper = GRIPPER_OPEN
        self.queue = list(interpolate(here, [Waypoint(here, GRIPPER_OPEN, 20)] + self.lift(here)
                                      + [Waypoint(self.clear, GRIPPER_OPEN, 60)]))
        self.step_index = 0
        self.check_at = self.carry_from = None
        self.owner = None

    def hold(self) -> None:
        """Abandon the current plan and stay at the last target, gripper as it is."""
        self.queue = []
        self.step_index = 0
        self.check_at = None
        self.owner = None

    def put_down(self, start: np.ndarray) -> list[Waypoint]:
        """With the gripper closed (holding something, or so a restarted planner must assume):
        straight down to PUT_DOWN_Z, then open — nothing is let go of in mid-air."""
        if self.gripper != GRIPPER_CLOSED:
            return []
        pose = self.kin.ee_pose(start)
        if pose.p[2] <= TABLE_Z + PUT_DOWN_Z + 0.005:
            return [Waypoint(np.asarray(start, dtype=float), GRIPPER_OPEN, 20)]
        down = sapien.Pose(p=[float(pose.p[0]), float(pose.p[1]), TABLE_Z + PUT_DOWN_Z], q=pose.q)
        qs = self.kin.line(pose, down, start, 4)
        if not qs:
            return []
        return [Waypoint(q, GRIPPER_CLOSED, 10) for q in qs] + [Waypoint(qs[-1], GRIPPER_OPEN, 20)]

    @property
    def carrying(self) -> bool:
        """Past the current plan's grasp check with the gripper closed on something."""
        return (self.carry_from is not None and self.step_index >= self.carry_from and self.gripper == GRIPPER_CLOSED
                and float(np.mean(self.kin.qpos()[-2:])) >= EMPTY_GRIP)

    def retreat(self) -> None:
        """Abandon the current plan: put down what the gripper holds, up if low, then to the
        clear pose with the gripper open. A carry stopped on its way (the goal cancelled: a
        task condition went false, or the planner failed) takes the object back to where it
        was picked — inside the region it came from, where the earlier tasks left it — rather
        than letting go of it wherever the arm happens to be."""
        if self.carrying:
            up = self.lift(self.target)
            path = up + list(self.put_back) + [Waypoint(self.clear, GRIPPER_OPEN, 60)]
            self.queue = list(interpolate(self.target, path))
            self.step_index = 0
            self.check_at = self.carry_from = None
            self.owner = None
            return
        down = self.put_down(self.target)
        here = down[-1].arm if down else self.target
        gripper, self.gripper = self.gripper, (GRIPPER_OPEN if down else self.gripper)
        up = self.lift(here)
        self.gripper = gripper
        self.queue = list(interpolate(self.target, down + up + [Waypoint(self.clear, GRIPPER_OPEN, 60)]))
        self.step_index = 0
        self.check_at = self.carry_from = None
        self.owner = None

    @property
    def busy(self) -> bool:
        return self.step_index < len(self.queue)

    @property
    def at_clear(self) -> bool:
        """Resting at the look pose (out of the head camera's view), gripper open."""
        return not self.busy and self.gripper == GRIPPER_OPEN and bool(np.allclose(self.target, self.clear, atol=1e-3))

    def next(self) -> tuple[np.ndarray, float]:
        """Arm target and gripper for the next control step."""
        if self.busy:
            self.target, self.gripper = self.queue[self.step_index]
            self.step_index += 1
            if self.check_at is not None and self.step_index == self.check_at:
                opening = float(np.mean(self.kin.qpos()[-2:]))
                lo, hi = self.grip
                if not lo <= opening <= hi:
                    failed = self.owner
                    self.let_go()
                    self.grasp_failed_by = failed
                    self.grasp_opening = opening
        return self.target, self.gripper


def retime(plan: Plan, factor: float) -> Plan:
    """The same waypoints, each reached in ``factor`` times as many control steps."""
    wps, total, check = [], 0, None
    for w in plan.waypoints:
        if check is None and total >= plan.grasp_check_after:
            check = sum(x.steps for x in wps)
        total += w.steps
        wps.append(Waypoint(w.arm, w.gripper, max(1, round(w.steps * factor))))
    back = tuple(Waypoint(w.arm, w.gripper, max(1, round(w.steps * factor))) for w in plan.put_back)
    return Plan(wps, check if check is not None else sum(x.steps for x in wps), plan.grip, back)


@dataclass(frozen=True, slots=True)
class View:
    """What perception last saw from a clear view: detections by name, the sim time of the
    frame they come from (``at`` None: nothing usable seen yet) and perception's propositions
    of that frame (the planner takes them as perception says, never recomputes them)."""

    dets: Mapping[str, Any]
    at: float | None
    props: Mapping[str, bool] = field(default_factory=dict)


LOOK_TIMEOUT = 15.0  # sim seconds at the look pose without a usable frame: report an error
LOOK_SETTLE = 0.25  # sim seconds at the look pose before a frame counts as showing the scene as it is


class SkillPlanner:
    """Serves one Ψ^KD action with its pick-and-place skill, re-observing before every plan.

    A goal is a loop of *look* → *act*: the arm goes to the look pose (out of the head
    camera's view) and the planner waits for detections from a frame taken after it got
    there; if they show the postcondition, it waits for the tree to end the goal; otherwise it
    plans from them and acts. A grasp that closes on nothing (the target moved while the arm
    was on its way), or an attempt that ends without the postcondition (the drop spot moved),
    sends it back to look and plan again, up to ``retries`` re-plans; then the goal ends
    FAILED with its reason (:attr:`failure`; the paper's NoErr false, :func:`skill_errors`).
    ``clock`` gives sim seconds; ``seen`` the latest :class:`View`.
    """

    def __init__(self, action: str, driver: ArmDriver, seen: Callable[[], View], clock: Callable[[], float],
                 retries: int = 3, strategy: str = "direct",
                 log: Callable[[str], None] | None = None) -> None:
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {strategy!r}: {', '.join(STRATEGIES)}")
        self.strategy = strategy
        self.action = action
        self.skill = SKILLS[action]
        self.post = action.removeprefix("Action_")
        self.driver = driver
        self.seen = seen
        self.failure = ""  # why the current goal failed ("" while it has not)
        self.clock = clock
        self.retries = retries
        self.log = log or (lambda _msg: None)
        self.attempts = 0
        self.phase = "idle"  # idle | look | act
        self.look_from: float | None = None  # sim time the arm was seen resting at the look pose
        self.goal: Goal | None = None

    @property
    def error(self) -> str:
        """Why the current goal failed ("" while it has not), as a RemotePlanner's ``error``."""
        return self.failure

    def _say(self, msg: str) -> None:
        self.log(f"{self.skill}: {msg}")

    def _fail(self, why: str) -> None:
        self.failure = f"{self.skill}: {why}"
        self._say(f"error: {why}")
        self.phase = "idle"
        self.driver.retreat()

    def _look(self) -> None:
        """Go (back) to the look pose and wait for a fresh view there."""
        self.phase = "look"
        self.look_from = None
        if not self.driver.at_clear:
            self.driver.retreat()

    def _attempt(self, view: View) -> None:
        if self.attempts > self.retries:
            self._fail(f"{self.attempts} attempts, {self.post} still not seen")
            return
        self.attempts += 1
        try:
            plan, t = plan_skill(self.driver.kin, self.skill, dict(view.dets), self.driver.clear)
        except SkillError as exc:
            self._fail(str(exc))
            return
        if self.strategy == "gentle":
            plan = retime(plan, GENTLE)
        self._say(f"attempt {self.attempts}: grasp at ({t.pick.x:.3f}, {t.pick.y:.3f}) yaw {np.rad2deg(t.pick.yaw):.0f}°, "
                  f"put down at ({t.drop.x:.3f}, {t.drop.y:.3f})")
        self.driver.run(self.action, plan)
        self.phase = "act"

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        self.goal = goal
        self.attempts = 0
        self.failure = ""
        self._look()

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        if self.failure:
            return Feedback.FAILED  # until the goal ends; NoErr is false meanwhile (skill_errors)
        if self.phase == "idle":
            return Feedback.RUNNING
        d = self.driver
        if self.phase == "act":
            if d.grasp_failed_by == self.action:
                what = "nothing (the object moved?)" if d.grasp_opening < EMPTY_GRIP else \
                    f"the wrong width ({2 * d.grasp_opening * 100:.1f} cm)"
                self._say(f"the grasp closed on {what}: let go, looking again")
                d.grasp_failed_by = None
                self._look()
            elif not d.busy:
                self._look()  # the attempt is over: see what it did
            return Feedback.RUNNING
        # look: the arm must rest at the look pose, then a frame taken after that decides
        if d.busy:
            return Feedback.RUNNING
        if not d.at_clear:
            d.retreat()
            return Feedback.RUNNING
        now = self.clock()
        if self.look_from is None:
            self.look_from = now
        view = self.seen()
        if view.at is None or view.at < self.look_from + LOOK_SETTLE:
            if now - self.look_from > LOOK_TIMEOUT:
                self._fail(f"no clear view of the table for {LOOK_TIMEOUT:.0f} s")
            return Feedback.RUNNING
        if view.props.get(self.post, False):
            return Feedback.RUNNING  # done as far as the camera can tell: the tree ends the goal
        if self.attempts:
            self._say(f"attempt {self.attempts} ended without {self.post}: planning again from a fresh view")
        self._attempt(view)
        return Feedback.RUNNING

    def cancel(self) -> None:
        self.failure = ""
        self.phase = "idle"
        if self.driver.owner == self.action:
            self.driver.retreat()

    def hold(self) -> None:
        """Stop where the arm is, grip unchanged (a protective stop: nobody supervises the goal)."""
        self.failure = ""
        self.phase = "idle"
        if self.driver.owner == self.action:
            self.driver.hold()


def planners_for(driver: ArmDriver, seen: Callable[[], View], clock: Callable[[], float],
                 **kw: Any) -> dict[str, SkillPlanner]:
    """One planner per Ψ^KD action, all on one arm."""
    return {a: SkillPlanner(a, driver, seen, clock, **kw) for a in SKILLS}


def skill_errors(planners: Mapping[str, SkillPlanner]) -> dict[str, str]:
    """Each failed goal's reason by action: the one place the paper's NoErr comes from
    (:func:`no_err`), in the planner service and in the one-process runner alike."""
    return {a: p.failure for a, p in planners.items() if p.failure}


def no_err(planners: Mapping[str, SkillPlanner]) -> bool:
    """The paper's NoErr: no skill's current goal has failed."""
    return not skill_errors(planners)

"""The Fetch skills' grasp geometry and the look-before-plan logic (planners/fetch), without the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from perception.keydoor import Detection
from planners.fetch.skills import OPEN_HALF, finger_room, grasp_yaws, skill_targets
from sim.keydoor.layout import BLOCKS


def det(name: str, x: float, y: float, top: float | None = None, yaw: float = 0.0) -> Detection:
    return Detection(name, x, y, 2 * BLOCKS[name].half[2] if top is None else top, 300, (0.0, 0.0), 1.0, yaw)


def closing_axis(yaw: float) -> np.ndarray:
    return np.array([-np.sin(yaw), np.cos(yaw)])


def test_fingers_come_down_beside_a_neighbour_not_on_it():
    """A door 5.9 cm from the key along y: the fingers close along x (they would land on the door along y)."""
    key, door = det("key", -0.53, -0.06), det("door", -0.53, -0.119)
    obstacles = [(door.x, door.y, 0.042)]
    assert finger_room(key.x, key.y, 0.0, obstacles) < 0  # yaw 0 closes along y: a finger on the door
    yaw = grasp_yaws(key, obstacles, box=True)[0]
    assert abs(closing_axis(yaw) @ np.array([0.0, 1.0])) < 0.1
    assert finger_room(key.x, key.y, yaw, obstacles) > 0.01


def test_a_box_is_grasped_square_to_its_faces():
    """The gripper yaw is the block's yaw or a quarter turn from it, never across its diagonal."""
    k = det("key", -0.45, 0.0, yaw=0.3)
    yaw = grasp_yaws(k, [], box=True)[0]
    d = (yaw - 0.3) % (np.pi / 2)
    assert min(d, np.pi / 2 - d) < 1e-9


def test_stack_key_puts_the_key_on_the_door_centre_turned_to_its_faces():
    """StackKey: the key from the table (tips just above it), onto the door's centre, faces aligned."""
    t = skill_targets("StackKey", {"key": det("key", -0.45, 0.05, yaw=0.2), "door": det("door", -0.40, -0.1, yaw=-0.3)})[0]
    assert (t.drop.x, t.drop.y) == (-0.40, -0.1)
    turn = (t.drop.yaw - t.pick.yaw) % (np.pi / 2)
    assert min(abs(turn - ((-0.3 - 0.2) % (np.pi / 2))), np.pi / 2 - abs(turn - ((-0.3 - 0.2) % (np.pi / 2)))) < 1e-9
    door_h = 2 * BLOCKS["door"].half[2]
    assert t.drop_z - t.pick_z == pytest.approx(door_h + 0.004)  # set down 4 mm above the door's top
    assert t.grip[0] < BLOCKS["key"].half[0] < t.grip[1]


def test_stack_carry_grips_the_door_along_the_axis_where_the_key_is_centred():
    """MoveKeyDoorPassive: the door's centre, the door axis along which the key is offset least; the
    pads reach beside the key; the expected grip is the door's width, not the key's."""
    door = det("door", -0.45, 0.0, yaw=0.0)
    key = det("key", -0.45 + 0.008, 0.001, top=0.09)  # 8 mm off along x
    ts = skill_targets("MoveKeyDoorPassive", {"key": key, "door": door})
    t = ts[0]
    assert (t.pick.x, t.pick.y) == (door.x, door.y)
    assert abs(closing_axis(t.pick.yaw) @ np.array([1.0, 0.0])) < 1e-6  # closes along y, the key's 1 mm
    door_top = 2 * BLOCKS["door"].half[2]
    assert t.pick_z + 0.029 > door_top + 0.02  # the pads reach 2 cm up beside the key
    assert t.grip[0] > BLOCKS["key"].half[0]  # gripping only the key would read as a miss
    assert t.grip[1] < OPEN_HALF
    assert abs(abs(ts[1].pick.yaw - t.pick.yaw) - np.pi) < 1e-9  # next: the same grasp, the hand turned half round


def test_a_skill_that_cannot_see_its_block_says_which():
    from planners.fetch.skills import SkillError

    with pytest.raises(SkillError, match="cannot see the door"):
        skill_targets("StackKey", {"key": det("key", -0.45, 0.0)})


class _Driver:
    """The ArmDriver surface SkillPlanner uses, without the arm."""

    def __init__(self) -> None:
        self.busy = False
        self.at_clear = True
        self.owner = None
        self.grasp_failed_by = None
        self.grasp_opening = 0.0
        self.kin = None
        self.clear = np.zeros(7)
        self.runs: list[str] = []

    def run(self, owner, plan) -> None:
        self.runs.append(owner)
        self.owner, self.busy, self.at_clear = owner, True, False

    def retreat(self) -> None:
        self.owner, self.busy = None, True

    def hold(self) -> None:
        self.owner = None


def _planner(monkeypatch, view, clock):
    import planners.fetch.planner as fp

    monkeypatch.setattr(fp, "plan_skill", lambda kin, skill, seen, clear: (fp.Plan([], 0), skill_targets(skill, seen)[0]))
    d = _Driver()
    p = fp.SkillPlanner("Action_KeyStacked", d, view, clock, retries=1)
    return p, d


def test_a_skill_plans_only_from_a_frame_taken_after_the_arm_reached_the_look_pose(monkeypatch):
    """start → look; detections from before the arm rested there are not used; a fresh frame → a plan."""
    from bt_engine.planning import Goal
    from planners.fetch.planner import LOOK_SETTLE, View

    t = [10.0]
    seen = [View({"key": det("key", -0.45, 0.05), "door": det("door", -0.40, -0.1)}, 9.0)]
    p, d = _planner(monkeypatch, lambda: seen[0], lambda: t[0])
    p.start(Goal("Action_KeyStacked", "psi_key", "KeyStacked"), {})
    p.poll({})
    assert d.runs == [] and p.phase == "look"  # the view is from 9.0 s, the arm rests there since 10.0 s
    t[0] = 10.5
    seen[0] = View(seen[0].dets, 10.0 + LOOK_SETTLE + 0.1)
    p.poll({})
    assert d.runs == ["Action_KeyStacked"] and p.phase == "act" and not p.failure


def test_a_missed_grasp_looks_again_and_re_plans_then_fails_with_its_reason(monkeypatch):
    """A grasp that closed on nothing: back to look, a new plan from a fresh view; after the
    retries the goal ends FAILED with the reason, and NoErr (derived from it) is false until
    the goal ends."""
    from bt_engine.planning import Feedback, Goal
    from planners.fetch.planner import View, no_err, skill_errors

    t = [0.0]
    seen = [View({"key": det("key", -0.45, 0.05), "door": det("door", -0.40, -0.1)}, None)]
    p, d = _planner(monkeypatch, lambda: seen[0], lambda: t[0])
    p.start(Goal("Action_KeyStacked", "psi_key", "KeyStacked"), {})

    def fresh_view_then_poll() -> None:
        d.busy, d.at_clear = False, True
        p.poll({})  # the arm rests at the look pose from now
        t[0] += 1.0
        seen[0] = View(seen[0].dets, t[0])
        p.poll({})

    fresh_view_then_poll()
    assert d.runs == ["Action_KeyStacked"]
    for attempt in (2, 3):
        d.grasp_failed_by, d.grasp_opening = "Action_KeyStacked", 0.0
        p.poll({})
        assert p.phase == "look"
        fresh_view_then_poll()
        if attempt == 2:
            assert d.runs == ["Action_KeyStacked"] * 2 and not p.failure and no_err({p.action: p})
    assert "KeyStacked still not seen" in p.failure  # retries=1: two attempts, then the goal fails
    assert p.poll({}) is Feedback.FAILED and p.error == p.failure  # FAILED with its reason, until the goal ends
    assert skill_errors({p.action: p}) == {p.action: p.failure} and not no_err({p.action: p})
    p.cancel()
    assert no_err({p.action: p}) and p.poll({}) is Feedback.RUNNING


def test_the_baseline_ends_a_skill_when_its_in_process_planner_reports_an_error(monkeypatch):
    """The one-process baseline moves on at the planner's error, not only at T_TaskMax (it waited
    1000 ticks on every failed skill before SkillPlanner had ``error``)."""
    import planners.fetch.planner as fp
    from planners.baseline_keydoor import IfElseRunner

    monkeypatch.setattr(fp, "plan_skill", lambda kin, skill, seen, clear: (fp.Plan([], 0), skill_targets(skill, seen)[0]))
    t = [0.0]
    d = _Driver()
    planners = {a: fp.SkillPlanner(a, d, lambda: fp.View({}, t[0]), lambda: t[0], retries=0)
                for a in ("Action_KeyStacked", "Action_KeyDoorPassive", "Action_PrizePassive")}  # nothing seen: no plan
    chain = IfElseRunner(planners, t_task_max=1000)
    state = dict.fromkeys(("KeyStacked", "KeyDoorPassive", "PrizePassive"), False)
    for _ in range(40):
        d.busy, d.at_clear = False, True
        chain.tick(state)
        t[0] += 0.5
    first = chain.runs[0]
    assert first.skill == "StackKey" and first.how == "error" and first.ended < 40


def test_a_fresh_view_that_shows_the_postcondition_plans_nothing(monkeypatch):
    """The key seen on the door: the skill waits for the tree to end the goal instead of moving again."""
    from bt_engine.planning import Goal
    from planners.fetch.planner import View

    t = [0.0]
    stacked = {"key": det("key", -0.40, -0.1, top=0.09), "door": det("door", -0.40, -0.1)}
    props = {"KeyStacked": True, "IsKeyDoor": True}  # what perception says of that frame
    p, d = _planner(monkeypatch, lambda: View(stacked, t[0], props), lambda: t[0])
    p.start(Goal("Action_KeyStacked", "psi_key", "KeyStacked"), {})
    p.poll({})
    t[0] = 2.0
    p.poll({})
    assert d.runs == [] and not p.failure


@pytest.mark.sim
def test_ik_answers_depend_on_the_question_not_on_the_calls_before():
    """A planner process serves trial after trial with one ArmKinematics: an IK answer after
    many other calls (random restarts among them) is the answer a fresh one gives, so a trial's
    plans never depend on the trials before it."""
    import sapien

    from planners.fetch.motion import ArmKinematics, down_pose
    from sim.keydoor.layout import ARM_CLEAR, TABLE_Z

    used, fresh = ArmKinematics.from_urdf(), ArmKinematics.from_urdf()
    names = fresh.joint_names
    q = np.zeros(len(names))
    q[fresh.arm_idx] = ARM_CLEAR
    for k in (used, fresh):
        k.set_state(names, q)
    # poses the first try (from the current arm) misses and a random restart reaches
    hard = [down_pose(x, y, TABLE_Z + z, yaw) for x, y, z, yaw in
            ((-0.3, -0.5, 0.35, 0.0), (-0.2, -0.3, 0.02, 0.0), (-0.2, -0.3, 0.15, 1.5), (-0.3, 0.5, 0.35, 3.0))]
    assert all(fresh.ik(p, tries=1) is None for p in hard)
    for p in hard + [sapien.Pose(p=[2.0, 0.0, TABLE_Z])]:  # the other calls: restarts, an unreachable pose
        used.ik(p)
    for p in reversed(hard):
        a, b = used.ik(p), fresh.ik(p)
        assert (a is None) == (b is None) and (a is None or np.array_equal(a, b)), p

"""The three key-door skills as pick-and-place plans in joint space.

Each skill turns perceived block positions (never ground truth) into waypoints: hover above
the object, straight descent, grasp, lift, hover above the goal, straight descent,
release, retreat, back to the pose that clears the head camera's view. A skill that
cannot plan, or whose grasp closes on nothing, fails with a reason; the planner then
reports an error (NoErr false), as the paper's NoErr proposition does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.keydoor.layout import BLOCKS, PASSIVE

from .motion import GRIPPER_CLOSED, GRIPPER_OPEN, ArmKinematics, Waypoint, down_pose

__all__ = ["SKILLS", "Place", "Plan", "SkillError", "plan_pick_place", "skill_targets"]

HOVER = 0.18  # gripper height above the table while carrying
GRASP_DROP = 0.006  # below the object's centre: fingers close around its middle
# Goal spots in the passive region (centre of the key-door stack, centre of the prize).
PASSIVE_KEYDOOR = (PASSIVE.center[0], PASSIVE.center[1] - 0.06)
PASSIVE_PRIZE = (PASSIVE.center[0], PASSIVE.center[1] + 0.08)


class SkillError(Exception):
    """A skill could not plan or lost its grasp."""


@dataclass(frozen=True, slots=True)
class Place:
    """A position on the table and a yaw."""

    x: float
    y: float
    yaw: float = 0.0


@dataclass(frozen=True, slots=True)
class Plan:
    """Waypoints, and the control step after which the grasp must be checked."""

    waypoints: list[Waypoint]
    grasp_check_after: int


def plan_pick_place(kin: ArmKinematics, pick: Place, pick_z: float, drop: Place, drop_z: float,
                    clear: np.ndarray, width_hint: float = 0.0) -> Plan:
    """Waypoints that carry the object at ``pick`` (gripper at height ``pick_z``) to ``drop``."""
    seed = kin.arm()
    hover_pick = kin.ik(down_pose(pick.x, pick.y, HOVER, pick.yaw), seed)
    if hover_pick is None:
        raise SkillError(f"no IK above the object at ({pick.x:.2f}, {pick.y:.2f})")
    descend = kin.line(down_pose(pick.x, pick.y, HOVER, pick.yaw), down_pose(pick.x, pick.y, pick_z, pick.yaw),
                       hover_pick, 6)
    lift = kin.line(down_pose(pick.x, pick.y, pick_z, pick.yaw), down_pose(pick.x, pick.y, HOVER, pick.yaw),
                    descend[-1] if descend else hover_pick, 6)
    hover_drop = kin.ik(down_pose(drop.x, drop.y, HOVER, drop.yaw), lift[-1] if lift else hover_pick)
    if not descend or not lift or hover_drop is None:
        raise SkillError("no straight-line IK for the approach")
    lower = kin.line(down_pose(drop.x, drop.y, HOVER, drop.yaw), down_pose(drop.x, drop.y, drop_z, drop.yaw),
                     hover_drop, 6)
    if not lower:
        raise SkillError(f"no IK to place at ({drop.x:.2f}, {drop.y:.2f})")
    raise_ = kin.line(down_pose(drop.x, drop.y, drop_z, drop.yaw), down_pose(drop.x, drop.y, HOVER, drop.yaw),
                      lower[-1], 4)
    wps = [Waypoint(hover_pick, GRIPPER_OPEN, 60)]
    wps += [Waypoint(q, GRIPPER_OPEN, 8) for q in descend]
    wps += [Waypoint(descend[-1], GRIPPER_CLOSED, 25)]
    check = sum(w.steps for w in wps)
    wps += [Waypoint(q, GRIPPER_CLOSED, 8) for q in lift]
    wps += [Waypoint(hover_drop, GRIPPER_CLOSED, 60)]
    wps += [Waypoint(q, GRIPPER_CLOSED, 8) for q in lower]
    wps += [Waypoint(lower[-1], GRIPPER_OPEN, 20)]
    wps += [Waypoint(q, GRIPPER_OPEN, 8) for q in (raise_ or [])]
    wps += [Waypoint(clear, GRIPPER_OPEN, 60)]
    return Plan(wps, check)


def skill_targets(skill: str, seen: dict) -> tuple[Place, float, Place, float]:
    """(pick place, pick height, drop place, drop height) from perceived blocks ``seen``."""
    key_h, door_h = 2 * BLOCKS["key"].half[2], 2 * BLOCKS["door"].half[2]
    prize_h = 2 * BLOCKS["prize"].half[2]
    need = {"StackKey": ("key", "door"), "MoveKeyDoorPassive": ("key",), "MovePrizePassive": ("prize",)}[skill]
    missing = [n for n in need if n not in seen]
    if missing:
        raise SkillError(f"{skill}: cannot see the {' and the '.join(missing)}")
    if skill == "StackKey":
        k, d = seen["key"], seen["door"]
        return Place(k.x, k.y), key_h / 2 - GRASP_DROP, Place(d.x, d.y), door_h + key_h / 2 + 0.012
    if skill == "MoveKeyDoorPassive":
        # Grip the door just below its top: the key on it sits between the fingers.
        k = seen["key"]
        d = seen.get("door", k)
        x, y = (d.x + k.x) / 2, (d.y + k.y) / 2
        return (Place(x, y), door_h - 0.012, Place(*PASSIVE_KEYDOOR), door_h - 0.008)
    p = seen["prize"]
    return Place(p.x, p.y), prize_h / 2 - GRASP_DROP, Place(*PASSIVE_PRIZE), prize_h / 2 + 0.008


SKILLS = {
    "Action_KeyStacked": "StackKey",
    "Action_KeyDoorPassive": "MoveKeyDoorPassive",
    "Action_PrizePassive": "MovePrizePassive",
}

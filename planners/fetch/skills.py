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

from sim.keydoor.layout import BLOCKS, PASSIVE, TABLE_Z

from .motion import GRIPPER_CLOSED, GRIPPER_OPEN, ArmKinematics, Waypoint, down_pose

__all__ = ["SKILLS", "Place", "Plan", "SkillError", "Targets", "finger_room", "grasp_yaws", "plan_pick_place", "plan_skill",
           "skill_targets"]

HOVER = 0.18  # gripper height above the table while carrying
HOVERS = (HOVER, 0.14, 0.11)  # lower approach heights, for the far side of the table (out of reach at 18 cm)
# The finger pads span from 3.1 cm below the gripper link (the TCP) to 2.9 cm above it, and
# each pad's inner face sits at the finger joint's value from the gripper's centre line.
PAD_BELOW, PAD_ABOVE = 0.031, 0.029
TIP_CLEAR = 0.005  # fingertips this far above the table at a grasp from the table
OPEN_HALF = 0.05  # inner half-gap of the open gripper
PAD_DEPTH = 0.0145  # a pad's thickness across the closing direction (outer face at q + this)
PLACE_CLEAR = 0.004  # an object is lowered to this far above its support, then let go
SLOW = 24  # control steps for the last centimetres of a descent (a gentle put-down)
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
    """Waypoints, the control step after which the grasp is checked, and the finger opening
    (joint value, m) a grasp of the intended object gives: outside it the grasp holds nothing,
    or the wrong thing (the key instead of the door under it)."""

    waypoints: list[Waypoint]
    grasp_check_after: int
    grip: tuple[float, float] = (0.004, OPEN_HALF)
    put_back: tuple[Waypoint, ...] = ()
    """From above the pick spot (gripper closed) down to the grasp pose, open, and up again: how
    a carry stopped on its way returns the object to where it was picked (ArmDriver.retreat)."""


@dataclass(frozen=True, slots=True)
class Targets:
    """Where a skill grasps and puts down (gripper heights of the TCP), and the grip it expects."""

    pick: Place
    pick_z: float
    drop: Place
    drop_z: float
    grip: tuple[float, float]


def plan_pick_place(kin: ArmKinematics, pick: Place, pick_z: float, drop: Place, drop_z: float,
                    clear: np.ndarray, grip: tuple[float, float] = (0.004, OPEN_HALF), hover: float = HOVER) -> Plan:
    """Waypoints that carry the object at ``pick`` (gripper at height ``pick_z``) to ``drop``."""
    seed = kin.arm()
    hover_pick = kin.ik(down_pose(pick.x, pick.y, hover, pick.yaw), seed)
    if hover_pick is None:
        raise SkillError(f"no IK above the object at ({pick.x:.2f}, {pick.y:.2f})")
    descend = kin.line(down_pose(pick.x, pick.y, hover, pick.yaw), down_pose(pick.x, pick.y, pick_z, pick.yaw),
                       hover_pick, 6)
    lift = kin.line(down_pose(pick.x, pick.y, pick_z, pick.yaw), down_pose(pick.x, pick.y, hover, pick.yaw),
                    descend[-1] if descend else hover_pick, 6)
    hover_drop = kin.ik(down_pose(drop.x, drop.y, hover, drop.yaw), lift[-1] if lift else hover_pick)
    if not descend or not lift or hover_drop is None:
        raise SkillError("no straight-line IK for the approach")
    near = drop_z + 0.02  # the last 2 cm slowly: the object touches down gently
    lower = kin.line(down_pose(drop.x, drop.y, hover, drop.yaw), down_pose(drop.x, drop.y, near, drop.yaw),
                     hover_drop, 5)
    last = kin.line(down_pose(drop.x, drop.y, near, drop.yaw), down_pose(drop.x, drop.y, drop_z, drop.yaw),
                    lower[-1], 1) if lower else None
    if not lower or not last:
        raise SkillError(f"no IK to place at ({drop.x:.2f}, {drop.y:.2f})")
    raise_ = kin.line(down_pose(drop.x, drop.y, drop_z, drop.yaw), down_pose(drop.x, drop.y, hover, drop.yaw),
                      last[0], 4)
    wps = [Waypoint(hover_pick, GRIPPER_OPEN, 60)]
    wps += [Waypoint(q, GRIPPER_OPEN, 8) for q in descend]
    wps += [Waypoint(descend[-1], GRIPPER_CLOSED, 25)]
    check = sum(w.steps for w in wps)
    wps += [Waypoint(q, GRIPPER_CLOSED, 8) for q in lift]
    wps += [Waypoint(hover_drop, GRIPPER_CLOSED, 60)]
    wps += [Waypoint(q, GRIPPER_CLOSED, 8) for q in lower]
    wps += [Waypoint(last[0], GRIPPER_CLOSED, SLOW)]
    wps += [Waypoint(last[0], GRIPPER_OPEN, 20)]
    wps += [Waypoint(q, GRIPPER_OPEN, 8) for q in (raise_ or [])]
    wps += [Waypoint(clear, GRIPPER_OPEN, 60)]
    back = ([Waypoint(hover_pick, GRIPPER_CLOSED, 60)] + [Waypoint(q, GRIPPER_CLOSED, 8) for q in descend]
            + [Waypoint(descend[-1], GRIPPER_CLOSED, SLOW), Waypoint(descend[-1], GRIPPER_OPEN, 20)]
            + [Waypoint(q, GRIPPER_OPEN, 8) for q in lift])
    return Plan(wps, check, grip, tuple(back))


def _fold(yaw: float) -> float:
    """A gripper yaw in [-π/2, π/2) (the fingers are symmetric: ψ and ψ + π grasp alike)."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def finger_room(x: float, y: float, yaw: float, obstacles: list[tuple[float, float, float]]) -> float:
    """Clearance (m) between the open fingers of a grasp at (x, y) with ``yaw`` and the nearest
    obstacle, each given as (x, y, radius); negative when a finger would come down on one.

    The fingers close along (−sin ψ, cos ψ); each open pad occupies OPEN_HALF … OPEN_HALF +
    PAD_DEPTH from the centre along it, and its own width across.
    """
    axis = np.array([-np.sin(yaw), np.cos(yaw)])
    across = np.array([np.cos(yaw), np.sin(yaw)])
    room = np.inf
    for ox, oy, r in obstacles:
        rel = np.array([ox - x, oy - y])
        along, side = float(rel @ axis), float(rel @ across)
        for sign in (-1.0, 1.0):  # the two pads: segments along the axis, 2.6 cm wide
            a0, a1 = sorted((sign * OPEN_HALF, sign * (OPEN_HALF + PAD_DEPTH)))
            da = max(a0 - along, 0.0, along - a1)
            ds = max(abs(side) - 0.013, 0.0)
            room = min(room, float(np.hypot(da, ds)) - r)
    return room


def grasp_yaws(target, obstacles: list[tuple[float, float, float]], box: bool) -> list[float]:
    """Gripper yaws for picking ``target`` (a detection), best first: fingers square to a box's
    faces (either axis), any yaw in 15° steps for a cylinder, ranked by the room the open
    fingers leave to ``obstacles`` (then the smaller turn)."""
    cands = [target.yaw, target.yaw + np.pi / 2] if box else list(np.linspace(-np.pi / 2, np.pi / 2, 12, endpoint=False))
    cands = [_fold(c) for c in cands]
    return sorted(cands, key=lambda c: (-round(finger_room(target.x, target.y, c, obstacles), 3), abs(c)))


def _footprint(d, name: str) -> tuple[float, float, float]:
    """(x, y, radius) of a block's footprint: its half-diagonal (a box may turn)."""
    hx, hy, _hz = BLOCKS[name].half
    return d.x, d.y, float(np.hypot(hx, hy)) if BLOCKS[name].shape == "box" else hx


def _with_flips(ts: list[Targets]) -> list[Targets]:
    """Each grasp, then the same grasp with the hand turned half round (the fingers are
    symmetric, the arm's joints are not: one of the two may be out of reach)."""
    flipped = [Targets(Place(t.pick.x, t.pick.y, t.pick.yaw + np.pi), t.pick_z,
                       Place(t.drop.x, t.drop.y, t.drop.yaw + np.pi), t.drop_z, t.grip) for t in ts]
    return [x for pair in zip(ts, flipped) for x in pair]


def skill_targets(skill: str, seen: dict) -> list[Targets]:
    """Grasps and put-downs from perceived blocks ``seen`` (never ground truth), best first.

    - StackKey: the key from the table (fingers square to its faces, on the axis that keeps
      them off the door and the prize), put on the door's centre turned to the door's faces;
    - MoveKeyDoorPassive: the door, gripped from its middle to 5 mm below its top so the pads
      reach 2.4 cm up beside the key (the key cannot stay behind), on the door axis along which
      the key sits most centred; put down in the passive region;
    - MovePrizePassive: the prize (a cylinder) from the table, on the axis with the most room.
    """
    need = {"StackKey": ("key", "door"), "MoveKeyDoorPassive": ("key",), "MovePrizePassive": ("prize",)}[skill]
    missing = [n for n in need if n not in seen]
    if missing:
        raise SkillError(f"{skill}: cannot see the {' and the '.join(missing)}")
    table_grasp = TABLE_Z + PAD_BELOW + TIP_CLEAR  # the TCP of a grasp from the table
    door_h = 2 * BLOCKS["door"].half[2]
    if skill == "StackKey":
        k, d = seen["key"], seen["door"]
        others = [_footprint(seen[n], n) for n in seen if n != "key"]
        turn = (d.yaw - k.yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4  # key's faces onto the door's
        support = float(np.clip(d.top, 0.8 * door_h, 1.2 * door_h))
        half = BLOCKS["key"].half[0]
        return _with_flips([Targets(Place(k.x, k.y, y), table_grasp, Place(d.x, d.y, _fold(y + turn)),
                                    support + (table_grasp - TABLE_Z) + PLACE_CLEAR, (half - 0.006, half + 0.010))
                            for y in grasp_yaws(k, others, box=True)])
    if skill == "MoveKeyDoorPassive":
        k = seen["key"]
        d = seen.get("door")
        if d is None:  # the door hidden under the key: the key's place and faces stand for it
            d = k
        top = float(np.clip(k.top - 2 * BLOCKS["key"].half[2], 0.8 * door_h, 1.2 * door_h))
        pick_z = top - 0.005
        off = np.array([k.x - d.x, k.y - d.y])
        others = [_footprint(seen[n], n) for n in seen if n not in ("key", "door")]

        def score(c: float) -> tuple[float, float]:  # room for the fingers, then the key most centred
            along = abs(float(off @ np.array([-np.sin(c), np.cos(c)])))
            return (-round(min(finger_room(d.x, d.y, c, others), 0.02), 3), along)

        half = BLOCKS["door"].half[0]
        yaws = sorted((_fold(d.yaw), _fold(d.yaw + np.pi / 2)), key=score)
        return _with_flips([Targets(Place(d.x, d.y, y), pick_z, Place(*PASSIVE_KEYDOOR, y),
                                    TABLE_Z + (pick_z - TABLE_Z) + PLACE_CLEAR, (half - 0.006, half + 0.010))
                            for y in yaws])
    p = seen["prize"]
    others = [_footprint(seen[n], n) for n in seen if n != "prize"]
    half = BLOCKS["prize"].half[0]
    return _with_flips([Targets(Place(p.x, p.y, y), table_grasp, Place(*PASSIVE_PRIZE, y), table_grasp + PLACE_CLEAR,
                                (half - 0.006, half + 0.010)) for y in grasp_yaws(p, others, box=False)])


def plan_skill(kin: ArmKinematics, skill: str, seen: dict, clear: np.ndarray) -> tuple[Plan, Targets]:
    """The plan of ``skill`` from perceived blocks: the first of :func:`skill_targets` that
    :func:`plan_pick_place` can reach, and those targets. :class:`SkillError` when it cannot
    see, or reach none of them."""
    why = ""
    for t in skill_targets(skill, seen):
        for hover in HOVERS:
            try:
                return plan_pick_place(kin, t.pick, t.pick_z, t.drop, t.drop_z, clear, t.grip, hover), t
            except SkillError as exc:
                why = str(exc)
    raise SkillError(f"{skill}: no grasp within reach ({why})")


SKILLS = {
    "Action_KeyStacked": "StackKey",
    "Action_KeyDoorPassive": "MoveKeyDoorPassive",
    "Action_PrizePassive": "MovePrizePassive",
}

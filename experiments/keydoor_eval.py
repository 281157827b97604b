"""Perception accuracy, the self-filter, the hold rule and skill success for the key-door task,
on the real simulator.

``python -m experiments.keydoor_eval --scenes 1100 --skills 50`` renders random scenes of
eleven kinds in turn and prints Markdown (the body of docs/perception.md):

- *still scenes* (as placed, key stacked, key touching the door, blocks in the passive region,
  a block removed, the arm over the work area, a block or the stack within 2 cm of an edge of
  the active or the passive region, inside or out): perception's propositions on the frame
  against ``evaluate()``;
- *carried scenes* (the key, the key–door stack, the prize): a frame from the look pose is
  perceived, the skill is planned from it (``plan_skill``) and run by the ``ArmDriver``, and
  the run is stopped at several points from the arm's approach to its retreat. At each stop the
  head camera's frame goes through the self-filter (``arm_in_view``) and ``Perception``'s
  hold rule; the simulator's segmentation image says whether any pixel of the arm or of the
  held block is really in view (a *miss*: in view, not flagged), and a *flip* is a
  proposition that differs from its value before the carry began.

Then each skill runs on seeded scenes set up for it. ``--kinds`` limits the scenes to some
kinds (development, before/after comparisons).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from experiments.stats import wilson

__all__ = ["CARRIED", "KINDS", "InView", "Tally", "border_spot", "carry_scene", "main", "markdown", "measure"]

STILL = ("as placed", "stacked", "touching", "passive", "removed", "arm over the table",
         "border of the active region", "border of the passive region")
CARRIED = {"key carried": "StackKey", "stack carried": "MoveKeyDoorPassive", "prize carried": "MovePrizePassive"}
KINDS = STILL + tuple(CARRIED)
HELD = {"StackKey": ("key",), "MoveKeyDoorPassive": ("key", "door"), "MovePrizePassive": ("prize",)}
ACTION = {"StackKey": "Action_KeyStacked", "MoveKeyDoorPassive": "Action_KeyDoorPassive",
          "MovePrizePassive": "Action_PrizePassive"}
# The robot's arm as the segmentation image names its links (what "the arm in view" means).
ARM_LINKS = ("shoulder_pan_link", "shoulder_lift_link", "upperarm_roll_link", "elbow_flex_link", "forearm_roll_link",
             "wrist_flex_link", "wrist_roll_link", "gripper_link", "l_gripper_finger_link", "r_gripper_finger_link")
BORDER = 0.02  # m: a border scene puts a block's centre this close to an edge, inside or out
STOPS = 6  # frames per carry: arm coming into view, descent, three between grasp and release, arm leaving
LIFTED = 0.01  # m above its resting height: a held block in the air


def border_spot(rng: np.random.Generator, region, band: float = BORDER) -> tuple[float, float, str, float]:
    """A point within ``band`` of one of ``region``'s four edges: (x, y, edge, signed distance
    inside; negative = outside). Uniform along the edge (corners included) and across the band."""
    edge = str(rng.choice(["x0", "x1", "y0", "y1"]))
    d = float(rng.uniform(-band, band))
    if edge in ("x0", "x1"):
        x = region.x0 + d if edge == "x0" else region.x1 - d
        y = float(rng.uniform(region.y0, region.y1))
    else:
        y = region.y0 + d if edge == "y0" else region.y1 - d
        x = float(rng.uniform(region.x0, region.x1))
    return float(x), float(y), edge, d


@dataclass(slots=True)
class Tally:
    """Everything the measurement counts; :func:`markdown` turns it into the document."""

    conf: dict = field(default_factory=dict)  # proposition → Counter of (truth, perceived)
    kinds: dict = field(default_factory=dict)  # kind → Counter(frames, all right, scenes, flagged)
    border: dict = field(default_factory=dict)  # "region edge" → Counter(frames, all right, out of view)
    carry: dict = field(default_factory=dict)  # kind → Counter(frames, in view, held, flagged, missed, …)
    flips: dict = field(default_factory=dict)  # proposition → number of carried frames it flipped in
    wrong: list = field(default_factory=list)  # (kind, proposition, truth, detail) of every disagreement
    misses: list = field(default_factory=list)  # (kind, stop, arm pixels, held-block pixels, links) of every miss
    times: list = field(default_factory=list)  # ms per perceived frame

    def merge(self, other: Tally) -> None:
        """Add ``other``'s counts (a worker's share of the scenes) to these."""
        for name in ("conf", "kinds", "border", "carry"):
            mine = getattr(self, name)
            for k, c in getattr(other, name).items():
                mine.setdefault(k, Counter()).update(c)
        for p, n in other.flips.items():
            self.flips[p] = self.flips.get(p, 0) + n
        self.wrong += other.wrong
        self.misses += other.misses
        self.times += other.times

    def score(self, kind: str, gt: dict[str, bool], props: dict[str, bool], detail: str = "") -> bool:
        """One usable frame against the ground truth; True when every proposition agrees."""
        from perception.keydoor import PROPOSITIONS

        for p in PROPOSITIONS:
            self.conf.setdefault(p, Counter())[(gt[p], props[p])] += 1
            if gt[p] != props[p]:
                self.wrong.append((kind, p, gt[p], detail))
        ok = all(gt[p] == props[p] for p in PROPOSITIONS)
        k = self.kinds.setdefault(kind, Counter())
        k["frames"] += 1
        k["all right"] += ok
        return ok


# ---------------------------------------------------------------- the simulator side


def _settle(env, arm=None, steps: int = 8) -> None:
    from sim.keydoor import env as kd

    a = kd.ARM_CLEAR if arm is None else arm
    for _ in range(steps):
        env.step(np.r_[a, 1.0, kd.HEAD_PAN, kd.HEAD_TILT, kd.TORSO, 0.0, 0.0].astype(np.float32))


class InView:
    """What is really in the head camera's view: the simulator's segmentation image (scoring only)."""

    def __init__(self, u) -> None:
        from sim.keydoor.env import HEAD_CAMERA

        self.cam = u.scene.sensors[HEAD_CAMERA]
        by_name = {getattr(o, "name", ""): i for i, o in u.segmentation_id_map.items()}
        self.arm = np.array([by_name[n] for n in ARM_LINKS if n in by_name])
        self.block = {n: by_name[n] for n in ("key", "door", "prize")}

    def pixels(self, held: Sequence[str] = ()) -> tuple[int, int]:
        """(arm pixels, held-block pixels) in the frame last captured."""
        seg = self._seg()
        arm = int(np.isin(seg, self.arm).sum())
        blocks = int(np.isin(seg, [self.block[n] for n in held]).sum()) if held else 0
        return arm, blocks

    def links(self) -> str:
        """The arm links in view in the frame last captured, with their pixel counts."""
        seg = self._seg()
        return ", ".join(f"{n} {int((seg == i).sum())}" for n, i in zip(ARM_LINKS, self.arm) if (seg == i).any())

    def _seg(self) -> np.ndarray:
        seg = self.cam.get_obs(rgb=False, depth=False, position=False, segmentation=True)["segmentation"]
        return seg[0, ..., 0].cpu().numpy()


def _in_image(frame, pts: np.ndarray, margin: float = 3.0) -> bool:
    """Every point projects inside the image, ``margin`` pixels from its edges (calibration only)."""
    cam = (frame.extrinsic @ np.c_[pts, np.ones(len(pts))].T).T
    if np.any(cam[:, 2] <= 0.05):
        return False
    uvw = (frame.intrinsic @ cam[:, :3].T).T
    uv = uvw[:, :2] / uvw[:, 2:3]
    h, w = frame.depth.shape
    return bool(np.all((uv[:, 0] >= margin) & (uv[:, 0] <= w - 1 - margin) & (uv[:, 1] >= margin)
                       & (uv[:, 1] <= h - 1 - margin)))


def _box_corners(x: float, y: float, name: str, stacked: bool = False) -> np.ndarray:
    """The corners of a block's bounding box standing at (x, y), any yaw (the half-diagonal)."""
    from sim.keydoor.layout import BLOCKS

    s = BLOCKS[name]
    r = float(np.hypot(s.half[0], s.half[1]))
    h = 2 * s.half[2] + (2 * BLOCKS["key"].half[2] if stacked else 0.0)
    return np.array([[x + dx, y + dy, z] for dx in (-r, r) for dy in (-r, r) for z in (0.0, h)])


def _border_scene(u, rng: np.random.Generator, region, view, tally: Tally) -> str:
    """Put a block (or the key–door stack) within 2 cm of an edge of ``region``, where the head
    camera sees it whole and clear of the other blocks; returns "edge d=…" for the record."""
    from sim.keydoor.layout import BLOCKS

    door_top = 2 * BLOCKS["door"].half[2]
    what = str(rng.choice(["key", "door", "prize", "stack"]))
    name = "door" if what == "stack" else what
    poses = u.block_poses()
    others = [n for n in ("key", "door", "prize") if n != name and not (what == "stack" and n == "key")]
    b = tally.border.setdefault(region.name, Counter())
    for _ in range(200):
        x, y, edge, d = border_spot(rng, region)
        if not _in_image(view, _box_corners(x, y, name, what == "stack")):
            b["out of view"] += 1
            continue
        if all(np.hypot(x - poses[n][0], y - poses[n][1]) > 0.09 for n in others):
            break
    else:
        raise RuntimeError("no border spot in view and clear of the other blocks")
    yaw = float(rng.uniform(-np.pi / 4, np.pi / 4))
    u.set_block(name, x, y, yaw)
    if what == "stack":
        u.set_block("key", x + float(rng.uniform(-0.004, 0.004)), y + float(rng.uniform(-0.004, 0.004)),
                    yaw + float(rng.uniform(-0.3, 0.3)), z=door_top + BLOCKS["key"].half[2] + 0.002)
    return f"{what} {region.name} {edge} {'in' if d >= 0 else 'out'} {abs(d) * 1000:.1f} mm"


def _still_scene(env, kind: str, rng: np.random.Generator, kin, view, tally: Tally) -> str:
    """Arrange one still scene of ``kind``; returns a detail for the record of disagreements."""
    from planners.fetch.motion import down_pose
    from sim.keydoor.layout import ACTIVE, BLOCKS, PASSIVE

    u = env.unwrapped
    p = u.block_poses()
    door_top = 2 * BLOCKS["door"].half[2]
    detail = ""
    if kind == "stacked":
        u.set_block("key", float(p["door"][0] + rng.uniform(-0.006, 0.006)), float(p["door"][1] + rng.uniform(-0.006, 0.006)),
                    float(rng.uniform(-0.5, 0.5)), z=door_top + BLOCKS["key"].half[2] + 0.002)
    elif kind == "touching":
        ang = rng.uniform(0, 2 * np.pi)
        r = BLOCKS["door"].half[0] + BLOCKS["key"].half[0] + rng.uniform(-0.002, 0.004)
        x, y = p["door"][0] + r * np.cos(ang), p["door"][1] + r * np.sin(ang)
        if ACTIVE.contains(x, y, 0.03):
            u.set_block("key", float(x), float(y), 0.0)
    elif kind == "passive":
        cx, cy = PASSIVE.center
        u.set_block("door", cx + rng.uniform(-0.06, 0.06), cy - 0.07 + rng.uniform(-0.03, 0.03), float(rng.uniform(-0.5, 0.5)))
        q = u.block_poses()["door"]
        if rng.random() < 0.7:
            u.set_block("key", float(q[0]), float(q[1]), 0.0, z=door_top + BLOCKS["key"].half[2] + 0.002)
        if rng.random() < 0.6:
            u.set_block("prize", cx + rng.uniform(-0.06, 0.06), cy + 0.08 + rng.uniform(-0.03, 0.03))
    elif kind == "removed":
        u.remove_block(str(rng.choice(["key", "door", "prize"])))
    elif kind.startswith("border"):
        detail = _border_scene(u, rng, ACTIVE if "active" in kind else PASSIVE, view, tally)
    if kind == "arm over the table":
        x, y = ACTIVE.center
        q = kin.ik(down_pose(x + rng.uniform(-0.1, 0.1), y + rng.uniform(-0.1, 0.1), rng.uniform(0.12, 0.3)))
        if q is not None:
            _settle(env, q, 60)
            return detail
    _settle(env)
    return detail


def _perceive(perception, frame, flagged: bool, tally: Tally) -> dict[str, bool]:
    t = time.perf_counter()
    props = perception.update(frame.rgb, frame.depth, frame.intrinsic, frame.extrinsic, frame.sim_time, flagged)
    if not flagged:
        tally.times.append((time.perf_counter() - t) * 1000)
    return dict(props)


def _still(env, kind: str, rng, kin, truth: InView, view, tally: Tally) -> None:
    from perception.keydoor import Perception

    u = env.unwrapped
    detail = _still_scene(env, kind, rng, kin, view, tally)
    f = u.capture_head()
    flagged = bool(u.arm_in_view(f))
    arm_px, _ = truth.pixels()
    k = tally.kinds.setdefault(kind, Counter())
    k["scenes"] += 1
    k["flagged"] += flagged
    k["missed"] += arm_px > 0 and not flagged
    if flagged:
        return
    gt = {n: bool(v[0]) for n, v in u.evaluate().items() if n != "success"}
    if kind == "touching":  # where the blocks came to rest decides, not where they were put
        from sim.keydoor.layout import BLOCKS

        q = u.block_poses()
        apart = BLOCKS["key"].half[0] + BLOCKS["door"].half[0] + 0.005
        detail = f"centres {np.hypot(*(q['key'][:2] - q['door'][:2])) * 1000:.1f} mm apart (apart: > {apart * 1000:.0f})"
    ok = tally.score(kind, gt, _perceive(Perception(), f, False, tally), detail)
    if kind.startswith("border"):
        b = tally.border.setdefault(detail.split()[1], Counter())
        b["frames"] += 1
        b["all right"] += ok


def carry_scene(env, kind: str, rng, kin, truth: InView, tally: Tally) -> None:
    """One carry stopped at :data:`STOPS` points: self-filter misses and hold-rule flips (a flip
    counts up to the release; after it the scene has changed)."""
    from perception.keydoor import PROPOSITIONS, Perception
    from planners.fetch.motion import GRIPPER_CLOSED, GRIPPER_OPEN
    from planners.fetch.planner import ArmDriver
    from planners.fetch.skills import SkillError, plan_skill
    from sim.keydoor import env as kd
    from sim.keydoor.layout import BLOCKS

    u = env.unwrapped
    skill = CARRIED[kind]
    c = tally.carry.setdefault(kind, Counter())
    c["scenes"] += 1
    if skill == "MoveKeyDoorPassive":
        d = u.block_poses()["door"]
        u.set_block("key", float(d[0] + rng.uniform(-0.004, 0.004)), float(d[1] + rng.uniform(-0.004, 0.004)),
                    float(rng.uniform(-0.3, 0.3)), z=2 * BLOCKS["door"].half[2] + BLOCKS["key"].half[2] + 0.002)
    _settle(env)
    perception = Perception()
    f = u.capture_head()
    flagged = bool(u.arm_in_view(f))
    before = _perceive(perception, f, flagged, tally)
    if not flagged:
        tally.score(kind, {n: bool(v[0]) for n, v in u.evaluate().items() if n != "success"}, before, "look pose")
    try:
        plan, _t = plan_skill(kin, skill, perception.detections, kd.ARM_CLEAR)
    except SkillError:
        c["no plan"] += 1
        return
    driver = ArmDriver(kin, np.asarray(kd.ARM_CLEAR, dtype=float))
    driver.run(ACTION[skill], plan)
    grips = [g for _a, g in driver.queue]
    close = grips.index(GRIPPER_CLOSED)
    release = close + grips[close:].index(GRIPPER_OPEN)
    descent = plan.waypoints[0].steps  # the approach ends above the object; the descent follows
    start = descent // 2  # the first half of the approach is not measured: the arm jumps there
    stops = sorted({int(rng.integers(start, descent)), int(rng.integers(descent, close)),
                    int(rng.integers(release, len(driver.queue)))}
                   | set(int(s) for s in rng.choice(np.arange(close, release), STOPS - 3, replace=False)))
    arm0 = driver.queue[start - 1][0]
    _set_arm(u, kin, arm0)
    driver.step_index = start
    driver.target = np.asarray(arm0, dtype=float)
    rest = {n: float(u.block_poses()[n][2]) for n in HELD[skill]}
    for s in stops:
        while driver.busy and driver.step_index < s and driver.grasp_failed_by is None:
            arm, g = driver.next()
            env.step(np.r_[arm, g, kd.HEAD_PAN, kd.HEAD_TILT, kd.TORSO, 0.0, 0.0].astype(np.float32))
        if driver.grasp_failed_by is not None:  # the grasp check let go: this carry is over
            c["grasp missed"] += 1
            return
        f = u.capture_head()
        flagged = bool(u.arm_in_view(f))
        poses = u.block_poses()
        held = [n for n in HELD[skill] if poses[n][2] > rest[n] + LIFTED] if s < release else []  # after it: let go
        arm_px, held_px = truth.pixels(held)
        props = _perceive(perception, f, flagged, tally)
        c["frames"] += 1
        c["held"] += bool(held)
        c["arm visible"] += arm_px > 0
        c["held block visible"] += held_px > 0
        c["flagged"] += flagged
        if (arm_px > 0 or held_px > 0) and not flagged:
            c["missed"] += 1
            phase = ("approach" if s < descent else "descent" if s < close else "carry" if s < release else "leaving")
            tally.misses.append((kind, f"{phase} step {s}", arm_px, held_px, truth.links()))
        c["flagged, nothing visible"] += flagged and arm_px == 0 and held_px == 0
        if s < release:
            c["before the release"] += 1
            for p in PROPOSITIONS:
                if props[p] != before[p]:
                    tally.flips[p] = tally.flips.get(p, 0) + 1
            c["frames with a flip"] += any(props[p] != before[p] for p in PROPOSITIONS)
        if not flagged:
            c["usable"] += 1
            tally.score(kind + (" (up to the release)" if s < release else " (arm leaving)"),
                        {n: bool(v[0]) for n, v in u.evaluate().items() if n != "success"}, props, f"step {s}")


def _set_arm(u, kin, arm: np.ndarray) -> None:
    """Put the arm's joints at ``arm`` at once (the rest of the robot as it is)."""
    import torch

    qpos = u.agent.robot.get_qpos().clone()
    qpos[0, torch.as_tensor(kin.arm_idx)] = torch.as_tensor(np.asarray(arm), dtype=qpos.dtype)
    u.agent.robot.set_qpos(qpos)


def measure(env, scenes: int, kinds: Sequence[str] = KINDS, seed: int = 1000, first: int = 0) -> Tally:
    """Scenes ``first`` … ``first + scenes − 1`` of the seeded sequence, ``kinds`` in turn (scene i
    is of kind ``kinds[i % len(kinds)]`` and resets the env with ``seed + i``)."""
    from planners.fetch.motion import ArmKinematics

    tally = Tally()
    rng = np.random.default_rng([seed, first])
    env.reset(seed=seed)
    _settle(env)
    view = env.unwrapped.capture_head()  # the camera's calibration (its pose is fixed)
    truth = InView(env.unwrapped)
    for n, i in enumerate(range(first, first + scenes), 1):
        env.reset(seed=seed + i)
        kin = ArmKinematics(env.unwrapped)
        kind = kinds[i % len(kinds)]
        if kind in CARRIED:
            carry_scene(env, kind, rng, kin, truth, tally)
        else:
            _still(env, kind, rng, kin, truth, view, tally)
        if n % 50 == 0:
            sys.stderr.write(f"  scenes {first}…: {n}/{scenes}\n")
    return tally


def _job(scenes: int, kinds: Sequence[str], first: int, seed: int = 1000) -> Tally:
    """One worker process of ``--jobs``: its own env, its share of the scenes."""
    from sim.keydoor.env import make_env

    env = make_env()
    try:
        return measure(env, scenes, kinds, seed=seed, first=first)
    finally:
        env.close()


def skill_success(env, runs: int, seed: int = 5000) -> dict[str, Counter]:
    """Each skill on ``runs`` seeded scenes set up for it, planned from perception."""
    from perception.keydoor import detect
    from planners.fetch.motion import ArmKinematics, interpolate
    from planners.fetch.skills import SkillError, plan_skill
    from sim.keydoor import env as kd
    from sim.keydoor.layout import BLOCKS, PASSIVE

    out = {s: Counter() for s in ("StackKey", "MoveKeyDoorPassive", "MovePrizePassive")}
    pred = {"StackKey": "KeyStacked", "MoveKeyDoorPassive": "KeyDoorPassive", "MovePrizePassive": "PrizePassive"}
    door_top = 2 * BLOCKS["door"].half[2] + BLOCKS["key"].half[2] + 0.002
    for skill in out:
        for i in range(runs):
            env.reset(seed=seed + i)
            u = env.unwrapped
            p = u.block_poses()
            if skill != "StackKey":
                u.set_block("key", float(p["door"][0]), float(p["door"][1]), 0.0, z=door_top)
            if skill == "MovePrizePassive":
                cx, cy = PASSIVE.center
                u.set_block("door", cx, cy - 0.06, 0.0)
                u.set_block("key", cx, cy - 0.06, 0.0, z=door_top)
            _settle(env)
            kin = ArmKinematics(u)
            f = u.capture_head()
            try:
                plan, _t = plan_skill(kin, skill, detect(f.rgb, f.depth, f.intrinsic, f.extrinsic), kd.ARM_CLEAR)
            except SkillError:
                out[skill]["no plan"] += 1
                continue
            for arm, g in interpolate(kin.arm(), plan.waypoints):
                env.step(np.r_[arm, g, kd.HEAD_PAN, kd.HEAD_TILT, kd.TORSO, 0.0, 0.0].astype(np.float32))
            _settle(env, steps=15)
            ok = bool(u.evaluate()[pred[skill]][0])
            out[skill]["success" if ok else "failure"] += 1
        sys.stderr.write(f"  {skill}: {dict(out[skill])}\n")
    return out


# ---------------------------------------------------------------- the document


def _pct(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"{k / n:.1%} [{lo:.1%}, {hi:.1%}]" if n else "–"


def markdown(t: Tally, skills: dict[str, Counter] | None, scenes: int, runs: int, command: str, wall: float,
             kinds: Sequence[str] = KINDS) -> str:
    """The document (docs/keydoor-perception.md): perception's agreement, the carries, the skills."""
    lines = _md_agreement(t, scenes, command, wall, kinds) + _md_kinds(t, kinds)
    if t.border:
        lines += _md_border(t)
    if t.carry:
        lines += _md_carry(t)
    lines += _md_lists(t)
    if skills:
        lines += _md_skills(skills, runs)
    return "\n".join(lines) + "\n"


def _md_agreement(t: Tally, scenes: int, command: str, wall: float, kinds: Sequence[str]) -> list[str]:
    """The document's head (how it was measured, what perception sees) and the table per proposition."""
    from perception.keydoor import PROPOSITIONS

    lines = [
        "# Key-door perception and skills",
        "",
        f"*Measured by `{command}` ({wall:.0f} s on this 2-core machine, CPU physics and CPU rendering).*",
        "",
        "Perception sees only the head camera's RGB and depth images and the camera's calibration;",
        "the scores compare its propositions with the simulator's ground truth (`evaluate()`).",
        f"{scenes} seeded scenes, {len(kinds)} kinds in turn: " + ", ".join(kinds) + ".",
        "Intervals are Wilson 95 % intervals.",
        "",
        "**When a block is not visible** (removed, or hidden), perception does not detect it and every",
        "proposition about it is false: the propositions claim what the camera shows. **When the robot's",
        "arm is in view** the frame is not used at all: the robot's self-filter (its joint state projected",
        "into the image, `FetchKeyDoorEnv.arm_in_view`) flags it, and `Perception` holds the last valid",
        "propositions with their age (the hold rule).",
        "",
        "## Agreement per proposition (usable frames: the self-filter did not flag them)",
        "",
        "| proposition | true → true | true → false | false → true | false → false | agreement [95 %] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for p in PROPOSITIONS:
        c = t.conf.get(p, Counter())
        n = sum(c.values())
        lines.append(f"| {p} | {c[(True, True)]} | {c[(True, False)]} | {c[(False, True)]} | {c[(False, False)]} | "
                     f"{_pct(c[(True, True)] + c[(False, False)], n)} |")
    return lines


def _md_kinds(t: Tally, kinds: Sequence[str]) -> list[str]:
    """The table per kind of scene: flagged, missed and usable frames, all propositions right."""
    lines = ["", "Per kind of scene (usable frames where every proposition was right; a carried scene's",
             "usable frame is the one from the look pose before the carry; the rows in brackets are the",
             "frames of the carries that the self-filter passed):", "",
             "| scene kind | scenes | flagged | arm visible, not flagged | usable frames | all propositions right [95 %] |",
             "|---|---:|---:|---:|---:|---:|"]
    for k in list(kinds) + [k for k in t.kinds if k not in kinds]:
        c = t.kinds.get(k, Counter())
        scenes_k = c["scenes"] or t.carry.get(k, Counter())["scenes"]
        if c["frames"] or scenes_k:
            still = k in STILL
            lines.append(f"| {k} | {scenes_k or '–'} | {c['flagged'] if still else '–'} | {c['missed'] if still else '–'} | "
                         f"{c['frames']} | "
                         f"{_pct(c['all right'], c['frames'])} |")
    return lines


def _md_border(t: Tally) -> list[str]:
    """The table near the region borders."""
    lines = ["", "Near the region borders (a block or the stack with its centre within 2 cm of an edge, inside",
             "or out; spots where the camera would not see the block whole are drawn again):", "",
             "| region | frames | all propositions right [95 %] | spots drawn again (out of view) |",
             "|---|---:|---:|---:|"]
    for r, c in t.border.items():
        lines.append(f"| {r} | {c['frames']} | {_pct(c['all right'], c['frames'])} | {c['out of view']} |")
    return lines


def _md_carry(t: Tally) -> list[str]:
    """The section on the self-filter and the hold rule while a block is carried: its tables and misses."""
    from perception.keydoor import PROPOSITIONS

    frames = sum(c["frames"] for c in t.carry.values())
    missed = sum(c["missed"] for c in t.carry.values())
    carried = sum(c["before the release"] for c in t.carry.values())
    lines = [
        "",
        "## The self-filter and the hold rule while a block is carried",
        "",
        f"Each carried scene is planned from the frame at the look pose and run by the `ArmDriver`; it is",
        f"stopped at {STOPS} points: the arm coming into view (the second half of its approach), the",
        "descent to the object, three points between the grasp and the release (the block in the gripper",
        "in front of the camera) and the arm leaving after the release. *Visible*: the simulator's",
        "segmentation image has at least one pixel of the arm, or of the lifted block, in the frame;",
        "*missed*: visible but not flagged by the self-filter; a *flip*: a proposition that `Perception`",
        "(with its hold rule) gives differently from the look-pose frame before the carry, counted on",
        "the frames up to the release.",
        "",
        "| carried | scenes | no plan | grasp missed | frames | block in the air | arm visible | held block visible "
        "| flagged | missed | flagged, nothing visible | frames up to the release | with a flip |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for k, c in t.carry.items():
        lines.append(f"| {k} | {c['scenes']} | {c['no plan']} | {c['grasp missed']} | {c['frames']} | {c['held']} | "
                     f"{c['arm visible']} | {c['held block visible']} | {c['flagged']} | {c['missed']} | "
                     f"{c['flagged, nothing visible']} | {c['before the release']} | {c['frames with a flip']} |")
    lo, hi = wilson(missed, frames)
    lines += ["", f"Self-filter misses: {missed} of {frames} frames (95 % interval {lo:.2%} – {hi:.2%}).", "",
              "| proposition | frames up to the release | flips | held unchanged [95 %] |", "|---|---:|---:|---:|"]
    for p in PROPOSITIONS:
        f = t.flips.get(p, 0)
        lines.append(f"| {p} | {carried} | {f} | {_pct(carried - f, carried)} |")
    return lines


def _md_lists(t: Tally) -> list[str]:
    """Every self-filter miss, every disagreement, and perception's median time per frame."""
    lines: list[str] = []
    if t.misses:
        lines += ["", "Every miss (scene kind, stop, arm pixels, held-block pixels, the links in view):", ""]
        lines += [f"- {k}, {stop}: {a} arm px, {b} block px ({links})" for k, stop, a, b, links in t.misses]
    if t.wrong:
        lines += ["", "Every disagreement (scene kind, proposition, ground truth, detail):", ""]
        lines += [f"- {k}: {p} (truth {gt}) {d}".rstrip() for k, p, gt, d in t.wrong]
    if t.times:
        lines += ["", f"Perception time: median {float(np.median(t.times)):.1f} ms per 320×240 frame "
                      "(detection and propositions, OpenCV)."]
    return lines


def _md_skills(skills: dict[str, Counter], runs: int) -> list[str]:
    """The section on the skills: each skill's successes on the scenes set up for it."""
    lines = [
        "",
        "## Skills",
        "",
        f"Each skill on {runs} seeded scenes set up for it (StackKey: blocks as placed; MoveKeyDoorPassive:",
        "key on the door; MovePrizePassive: key and door already in the passive region), planned from one",
        "perceived frame, IK in joint space; success is the skill's ground-truth postcondition afterwards.",
        "",
        "| skill | success | failure | no plan | rate [95 %] |",
        "|---|---:|---:|---:|---:|",
    ]
    for s, c in skills.items():
        n = sum(c.values())
        lines.append(f"| {s} | {c['success']} | {c['failure']} | {c['no plan']} | {_pct(c['success'], n)} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=1100, help="seeded scenes, the kinds in turn (default 1100)")
    ap.add_argument("--skills", type=int, default=50, help="runs of each skill (0: none; default 50)")
    ap.add_argument("--kinds", default=",".join(KINDS), help="comma-separated scene kinds (default: all): "
                    + ", ".join(KINDS))
    ap.add_argument("--seed", type=int, default=1000, help="scene i resets with seed SEED + i (default 1000; "
                    "another seed is another scene sequence, for a measurement on scenes nothing was tuned on)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for the scenes, each with its own "
                    "simulator (default 1); the scenes and their seeds do not depend on it")
    a = ap.parse_args(argv)
    kinds = [k.strip() for k in a.kinds.split(",") if k.strip()]
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds or a.scenes < 0 or a.skills < 0 or a.jobs < 1:
        ap.error(f"--kinds: some of {', '.join(KINDS)}" + (f" (not {', '.join(bad)})" if bad else "")
                 if bad or not kinds else "--scenes and --skills must be ≥ 0, --jobs ≥ 1")
    from sim.keydoor.env import make_env

    t = time.time()
    if a.jobs > 1 and a.scenes:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        cuts = np.linspace(0, a.scenes, a.jobs + 1).round().astype(int)
        tally = Tally()
        with ProcessPoolExecutor(a.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            for part in pool.map(_job, np.diff(cuts).tolist(), [kinds] * a.jobs, cuts[:-1].tolist(), [a.seed] * a.jobs):
                tally.merge(part)
        env = make_env() if a.skills else None
    else:
        env = make_env()
        tally = measure(env, a.scenes, kinds, seed=a.seed)
    skills = skill_success(env, a.skills) if a.skills else None
    cmd = f"python -m experiments.keydoor_eval --scenes {a.scenes} --skills {a.skills}" + \
        (f" --seed {a.seed}" if a.seed != 1000 else "") + \
        (f" --jobs {a.jobs}" if a.jobs > 1 else "")
    if tuple(kinds) != KINDS:
        cmd += f" --kinds '{','.join(kinds)}'"
    sys.stdout.write(markdown(tally, skills, a.scenes, a.skills, cmd, time.time() - t, kinds))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

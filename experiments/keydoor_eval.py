"""Perception accuracy and skill success rates for the key-door task, on the real simulator.

``python -m experiments.keydoor_eval --scenes 500 --skills 50`` renders random scenes of six
kinds (as placed, key stacked, key touching the door, blocks in the passive region, a block
removed, the arm over the work area), runs perception on each frame and compares every
proposition with ``evaluate()``; then runs each skill on seeded scenes set up for it. It
prints Markdown (the body of docs/perception.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import numpy as np

KINDS = ("as placed", "stacked", "touching", "passive", "removed", "arm over the table")


def _settle(env, arm=None, steps: int = 8) -> None:
    from sim.keydoor import env as kd

    a = kd.ARM_CLEAR if arm is None else arm
    for _ in range(steps):
        env.step(np.r_[a, 1.0, kd.HEAD_PAN, kd.HEAD_TILT, kd.TORSO, 0.0, 0.0].astype(np.float32))


def _scene(env, kind: str, rng: np.random.Generator, kin) -> None:
    from planners.fetch.motion import down_pose
    from sim.keydoor.layout import ACTIVE, BLOCKS, PASSIVE

    u = env.unwrapped
    p = u.block_poses()
    door_top = 2 * BLOCKS["door"].half[2]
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
    if kind == "arm over the table":
        x, y = ACTIVE.center
        q = kin.ik(down_pose(x + rng.uniform(-0.1, 0.1), y + rng.uniform(-0.1, 0.1), rng.uniform(0.12, 0.3)))
        if q is not None:
            _settle(env, q, 60)
            return
    _settle(env)


def perception_accuracy(env, scenes: int, seed: int = 1000) -> tuple[dict, dict, float, list[float]]:
    """Confusion counts per proposition (unoccluded frames), occlusion flags, ms per frame."""
    from perception.keydoor import PROPOSITIONS, detect, propositions_from
    from planners.fetch.motion import ArmKinematics

    conf = {p: Counter() for p in PROPOSITIONS}
    occl = Counter()
    per_kind = {k: Counter() for k in KINDS}
    times = []
    rng = np.random.default_rng(seed)
    for i in range(scenes):
        env.reset(seed=seed + i)
        kin = ArmKinematics(env.unwrapped)
        kind = KINDS[i % len(KINDS)]
        _scene(env, kind, rng, kin)
        u = env.unwrapped
        f = u.capture_head()
        gt = {k: bool(v[0]) for k, v in u.evaluate().items() if k != "success"}
        if u.arm_in_view(f):
            occl["flagged"] += 1
            continue
        if kind == "arm over the table":
            occl["missed"] += 1
        t = time.perf_counter()
        props = propositions_from(detect(f.rgb, f.depth, f.intrinsic, f.extrinsic))
        times.append((time.perf_counter() - t) * 1000)
        for p in PROPOSITIONS:
            conf[p][(gt[p], props[p])] += 1
        per_kind[kind]["frames"] += 1
        per_kind[kind]["all right"] += all(gt[p] == props[p] for p in PROPOSITIONS)
        if (i + 1) % 50 == 0:
            sys.stderr.write(f"  {i + 1}/{scenes} scenes\n")
    return conf, {"occlusion": occl, "kinds": per_kind}, float(np.median(times)) if times else 0.0, times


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


def markdown(conf, extra, ms, skills, scenes, runs, command, wall) -> str:
    from perception.keydoor import PROPOSITIONS

    lines = [
        "# Key-door perception and skills",
        "",
        f"*Measured by `{command}` ({wall:.0f} s on this 2-core machine, CPU physics and CPU rendering).*",
        "",
        "Perception sees only the head camera's RGB and depth images and the camera's calibration;",
        "the scores compare its propositions with the simulator's ground truth (`evaluate()`).",
        f"{scenes} random scenes, {len(KINDS)} kinds in turn: " + ", ".join(KINDS) + ".",
        "",
        "**When a block is not visible** (removed, or hidden), perception does not detect it and every",
        "proposition about it is false: the propositions claim what the camera shows. **When the robot's",
        "arm is in view** the frame is not used at all: the robot's self-filter (its joint state projected",
        "into the image) flags it, and the last valid propositions are held with their age.",
        "",
        "## Confusion matrix per proposition (frames with the arm out of view)",
        "",
        "| proposition | true → true | true → false | false → true | false → false | agreement |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for p in PROPOSITIONS:
        c = conf[p]
        n = sum(c.values())
        agree = (c[(True, True)] + c[(False, False)]) / n if n else 0.0
        lines.append(f"| {p} | {c[(True, True)]} | {c[(True, False)]} | {c[(False, True)]} | {c[(False, False)]} | "
                     f"{agree:.1%} |")
    occ = extra["occlusion"]
    lines += ["", "Per kind of scene (frames where every proposition was right):", "",
              "| scene kind | frames | all propositions right |", "|---|---:|---:|"]
    for k, c in extra["kinds"].items():
        if c["frames"]:
            lines.append(f"| {k} | {c['frames']} | {c['all right'] / c['frames']:.1%} |")
    lines += [
        "",
        f"Arm over the table: {occ['flagged']} frames flagged and held, {occ['missed']} not flagged.",
        f"Perception time: median {ms:.1f} ms per 320×240 frame (detection and propositions, OpenCV).",
        "",
        "## Skills",
        "",
        f"Each skill on {runs} seeded scenes set up for it (StackKey: blocks as placed; MoveKeyDoorPassive:",
        "key on the door; MovePrizePassive: key and door already in the passive region), planned from one",
        "perceived frame, IK in joint space; success is the skill's ground-truth postcondition afterwards.",
        "",
        "| skill | success | failure | no plan | rate |",
        "|---|---:|---:|---:|---:|",
    ]
    for s, c in skills.items():
        n = sum(c.values())
        lines.append(f"| {s} | {c['success']} | {c['failure']} | {c['no plan']} | {c['success'] / n:.0%} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=500)
    ap.add_argument("--skills", type=int, default=50)
    a = ap.parse_args(argv)
    from sim.keydoor.env import make_env

    t = time.time()
    env = make_env()
    conf, extra, ms, _ = perception_accuracy(env, a.scenes)
    skills = skill_success(env, a.skills)
    cmd = f"python -m experiments.keydoor_eval --scenes {a.scenes} --skills {a.skills}"
    sys.stdout.write(markdown(conf, extra, ms, skills, a.scenes, a.skills, cmd, time.time() - t))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

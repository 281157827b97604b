"""Joint-space motion for the Fetch arm: IK with SAPIEN's Pinocchio model, then joint
targets interpolated over control steps (the end-effector controllers do not move the arm
on ManiSkill's CPU backend, so the planners do this themselves)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import sapien
from transforms3d.euler import euler2quat
from transforms3d.quaternions import qmult

__all__ = ["FETCH_ARM_JOINTS", "ArmKinematics", "Waypoint", "down_pose"]

GRIPPER_OPEN, GRIPPER_CLOSED = 1.0, -1.0
FETCH_ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint", "elbow_flex_joint",
                    "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint")


def down_pose(x: float, y: float, z: float, yaw: float = 0.0) -> sapien.Pose:
    """World pose of the gripper link pointing straight down at (x, y, z), turned by ``yaw``."""
    q = qmult(euler2quat(0, 0, yaw), euler2quat(0, np.pi / 2, 0))
    return sapien.Pose(p=[x, y, z], q=q)


@dataclass(slots=True)
class Waypoint:
    """Arm joint targets and gripper command to reach in ``steps`` control steps."""

    arm: np.ndarray
    gripper: float
    steps: int


class ArmKinematics:
    """IK for the gripper link over the 7 arm joints of the env's Fetch."""

    def __init__(self, env=None, *, articulation=None, arm_joint_names=None) -> None:
        """From the env's Fetch, or (``env=None``) from an ``articulation`` of a private
        scene — see :meth:`from_urdf` — whose joint state :meth:`set_state` keeps current."""
        self.env = env
        self._state: np.ndarray | None = None
        if env is not None:
            robot = env.agent.robot
            self.art = robot._objs[0]
            names = [j.name for j in env.agent.robot.get_active_joints()]
            arm_names = list(env.agent.arm_joint_names)
        else:
            self.art = articulation
            names = [j.name for j in articulation.get_active_joints()]
            arm_names = list(arm_joint_names or FETCH_ARM_JOINTS)
        self.model = self.art.create_pinocchio_model()
        links = [l.name for l in self.art.get_links()]
        # SAPIEN names links with the articulation's prefix (e.g. "scene-0-fetch_keydoor_gripper_link").
        self.ee = next(i for i, n in enumerate(links) if n.endswith("gripper_link") and "finger" not in n)
        joints = [j.name for j in self.art.get_active_joints()]
        joints = names if len(names) == len(joints) else joints
        self.joint_names = joints
        self.arm_idx = np.array([joints.index(n) for n in arm_names])
        self.mask = np.zeros(len(joints), dtype=int)
        self.mask[self.arm_idx] = 1
        lim = np.array([j.get_limits()[0] for j in self.art.get_active_joints()], dtype=float)[self.arm_idx]
        self.lower, self.upper = lim[:, 0], lim[:, 1]
        self.continuous = ~np.isfinite(self.lower)

    @classmethod
    def from_urdf(cls, urdf: str | None = None, arm_joint_names=None) -> ArmKinematics:
        """Kinematics of the Fetch URDF that ships in mani_skill, loaded into a private SAPIEN
        scene (no env, no rendering): for a planner process that gets the joint state over
        the wire. Call :meth:`set_state` with the sim's joints before planning."""
        if urdf is None:
            import importlib.util
            from pathlib import Path

            spec = importlib.util.find_spec("mani_skill")  # located, not imported (that takes seconds)
            if spec is None or not spec.submodule_search_locations:
                raise RuntimeError("mani_skill is not installed: no Fetch URDF")
            urdf = str(Path(spec.submodule_search_locations[0]) / "assets" / "robots" / "fetch" / "fetch.urdf")
        scene = sapien.Scene()
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        art = loader.load(urdf)
        kin = cls(None, articulation=art, arm_joint_names=arm_joint_names)
        kin._scene = scene  # keep the scene alive with its articulation
        return kin

    def set_state(self, names: list[str], qpos, root: list[float] | None = None) -> None:
        """The robot's joint state (by joint name) and root pose [x, y, z, qw, qx, qy, qz]."""
        q = np.asarray(self.art.get_qpos(), dtype=float) if self._state is None else self._state.copy()
        index = {n: i for i, n in enumerate(self.joint_names)}
        for n, v in zip(names, qpos):
            i = index.get(n)
            if i is not None:
                q[i] = float(v)
        self._state = q
        if root is not None:
            self.art.set_root_pose(sapien.Pose(p=list(root[:3]), q=list(root[3:7])))

    def qpos(self) -> np.ndarray:
        """The full current joint vector."""
        if self._state is not None:
            return self._state.copy()
        return np.asarray(self.art.get_qpos(), dtype=float)

    def arm(self) -> np.ndarray:
        """The current arm joint angles."""
        return self.qpos()[self.arm_idx]

    def ee_pose(self, arm: np.ndarray | None = None) -> sapien.Pose:
        """World pose of the gripper link for ``arm`` joints (default: the current arm)."""
        q = self.qpos()
        if arm is not None:
            q[self.arm_idx] = arm
        self.model.compute_forward_kinematics(q)
        return self.art.get_root_pose() * self.model.get_link_pose(self.ee)

    def _fit(self, q: np.ndarray, near: np.ndarray) -> np.ndarray | None:
        """Wrap each angle to the copy nearest ``near`` (IK ignores 2π); None outside the limits."""
        q = near + (q - near + np.pi) % (2 * np.pi) - np.pi
        finite = ~self.continuous
        lim_ok = np.all(q[finite] >= self.lower[finite] - 1e-6) and np.all(q[finite] <= self.upper[finite] + 1e-6)
        if not lim_ok:
            # a limited joint may need the other copy of its angle, not the nearest one
            for i in np.flatnonzero(finite):
                for cand in (q[i] - 2 * np.pi, q[i] + 2 * np.pi):
                    if self.lower[i] <= cand <= self.upper[i]:
                        q[i] = cand
            if not (np.all(q[finite] >= self.lower[finite] - 1e-6) and np.all(q[finite] <= self.upper[finite] + 1e-6)):
                return None
        return q

    def ik(self, pose: sapien.Pose, seed: np.ndarray | None = None, tries: int = 6) -> np.ndarray | None:
        """Arm joints within limits that put the gripper link at world ``pose``, or None.

        Starts from ``seed`` (default: the current arm), then from random seeds — the same
        ones at every call: an answer depends on the question only, never on the calls before
        it (a planner process serves trial after trial; with one generator for its lifetime a
        trial's plans depended on the trials before it).
        """
        base = self.qpos()
        near = self.arm() if seed is None else np.asarray(seed, dtype=float)
        target = self.art.get_root_pose().inv() * pose
        rng = np.random.default_rng(0)
        for k in range(tries):
            q0 = base.copy()
            q0[self.arm_idx] = near if k == 0 else rng.uniform(
                np.where(self.continuous, -np.pi, self.lower), np.where(self.continuous, np.pi, self.upper))
            q, ok, _err = self.model.compute_inverse_kinematics(
                self.ee, target, initial_qpos=q0, active_qmask=self.mask, max_iterations=1000
            )
            if ok:
                fit = self._fit(np.asarray(q, dtype=float)[self.arm_idx], near)
                if fit is not None:
                    return fit
        return None

    def line(self, start: sapien.Pose, end: sapien.Pose, seed: np.ndarray, pieces: int) -> list[np.ndarray] | None:
        """IK along a straight line (for approach and retreat), each solution seeding the next."""
        out = []
        for k in range(1, pieces + 1):
            a = k / pieces
            p = sapien.Pose(p=(1 - a) * np.asarray(start.p) + a * np.asarray(end.p), q=end.q)
            q = self.ik(p, seed)
            if q is None:
                return None
            out.append(q)
            seed = q
        return out


def interpolate(start: np.ndarray, wps: list[Waypoint]) -> Iterator[tuple[np.ndarray, float]]:
    """Per control step (arm target, gripper) through the waypoints."""
    cur = np.asarray(start, dtype=float)
    for wp in wps:
        for k in range(1, wp.steps + 1):
            yield cur + (wp.arm - cur) * (k / wp.steps), wp.gripper
        cur = wp.arm

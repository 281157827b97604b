"""FetchKeyDoor-v1: the paper's key-door table task for a simulated Fetch (ManiSkill3/SAPIEN).

Physics on the CPU backend, the head camera rendered on the CPU (Mesa lavapipe). The arm is
driven by absolute joint targets (``pd_joint_pos``); on the CPU backend the Fetch's
end-effector controllers do not move the arm, so planners solve IK themselves.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import sapien
import torch
from transforms3d.euler import euler2quat
from transforms3d.quaternions import qmult

from mani_skill.agents.controllers import PDJointPosControllerConfig
from mani_skill.agents.registration import register_agent
from mani_skill.agents.robots.fetch import Fetch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs.pose import Pose

from .perturb import Perturbation
from .layout import (
    ACTIVE,
    ARM_CLEAR,
    BLOCKS,
    PASSIVE,
    REMOVED_Z,
    TABLE_Z,
    Region,
    ground_truth_predicates,
    sample_placements,
)

__all__ = ["ARM_CLEAR", "ENV_ID", "FetchKeyDoorAgent", "FetchKeyDoorEnv", "Frame", "HEAD_CAMERA", "make_env"]

ENV_ID = "FetchKeyDoor-v1"

HEAD_CAMERA = "fetch_head"
# Joint targets of the look-at-the-table pose: torso up, head tilted down, arm tucked to
# the side so that it leaves the head camera's view of both regions clear.
TORSO = 0.30
HEAD_TILT = 0.80
HEAD_PAN = 0.20  # both regions whole in the image, with the head perturbed ±3° (docs/perception.md)


@dataclass(slots=True)
class Frame:
    """One head-camera image: what perception gets (pixels and the camera's calibration)."""

    rgb: np.ndarray  # H×W×3 uint8
    depth: np.ndarray  # H×W float32, metres along the optical axis (0 = no return)
    intrinsic: np.ndarray  # 3×3, OpenCV convention
    extrinsic: np.ndarray  # 4×4 world → camera, OpenCV convention
    sim_time: float = 0.0


@register_agent()
class FetchKeyDoorAgent(Fetch):
    """The Fetch with absolute joint targets for arm and body, and a wider head camera."""

    uid = "fetch_keydoor"

    @property
    def _controller_configs(self):
        cfgs = super()._controller_configs
        body = PDJointPosControllerConfig(
            self.body_joint_names, None, None, 1e4, 1e3, 1e4, normalize_action=False
        )
        base = cfgs["pd_joint_pos"]["base"]
        return {
            "pd_joint_pos": dict(arm=cfgs["pd_joint_pos"]["arm"], gripper=cfgs["pd_joint_pos"]["gripper"],
                                 body=body, base=base),
        }

    @property
    def _sensor_configs(self):
        return [
            CameraConfig(
                uid=HEAD_CAMERA,
                pose=Pose.create_from_pq([0, 0, 0], [1, 0, 0, 0]),
                width=320,
                height=240,
                fov=1.0,
                near=0.01,
                far=10,
                entity_uid="head_camera_link",
            )
        ]


@register_env(ENV_ID, max_episode_steps=100_000)
class FetchKeyDoorEnv(BaseEnv):
    """
    **Task Description:**
    Stack the red key block on the black door block, move key and door together to the
    passive region, then move the blue prize to the passive region (the paper's Ψ^KD).

    **Randomizations:**
    - key, door and prize start at random non-overlapping spots inside the active region
      (a 1 ft × 1 ft square the head camera watches), each with a random yaw
    - seeded: the same seed gives the same scene

    **Success Conditions:**
    - ``KeyDoorPassive`` and ``PrizePassive`` (and the key still on the door)

    ``evaluate()`` returns the ground-truth predicates under the paper's names; they are for
    scoring and tests only: the behavior tree reads perception's propositions.
    """

    SUPPORTED_ROBOTS = ["fetch_keydoor"]
    agent: FetchKeyDoorAgent

    def __init__(self, *args: Any, robot_uids: str = "fetch_keydoor", **kwargs: Any) -> None:
        self.perturbation = Perturbation()
        self._built_sizes: dict[str, tuple[float, float, float]] | None = None
        self.head_pan, self.head_tilt = HEAD_PAN, HEAD_TILT
        self.initial_poses: dict[str, np.ndarray] = {}  # name → the block's pose at the last reset
        kwargs.setdefault("sim_backend", "physx_cpu")
        kwargs.setdefault("render_backend", "cpu")
        kwargs.setdefault("control_mode", "pd_joint_pos")
        kwargs.setdefault("obs_mode", "state_dict")  # render the head camera only on demand
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    @property
    def _default_sensor_configs(self):
        return []

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at([0.25, 0.9, 0.7], [-0.45, 0.1, 0.0])
        return CameraConfig("render_camera", pose, 480, 360, 1.0, 0.01, 100)

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=[-1.05, 0, -0.92]))

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(env=self, robot_init_qpos_noise=0)
        self.table_scene.build()
        self.blocks = {}
        self.half = {n: self.perturbation.half(n) for n in BLOCKS}  # this scene's block sizes
        for name, spec in BLOCKS.items():
            half = self.half[name]
            if spec.shape == "cylinder":
                b = actors.build_cylinder(self.scene, radius=half[0], half_length=half[2], color=spec.color,
                                          name=name, body_type="dynamic", initial_pose=sapien.Pose(p=[0, 0, 1]))
            else:
                b = actors.build_box(self.scene, half_sizes=list(half), color=spec.color, name=name,
                                     body_type="dynamic", initial_pose=sapien.Pose(p=[0, 0, 1]))
            self.blocks[name] = b
        self._built_sizes = dict(self.half)
        for region, color in ((ACTIVE, [0.85, 0.85, 0.8, 1]), (PASSIVE, [0.55, 0.8, 0.55, 1])):
            self._mark(region, color)

    def _mark(self, r: Region, color: list[float]) -> None:
        """A thin visual-only plate on the table marking a region."""
        b = self.scene.create_actor_builder()
        half = [(r.x1 - r.x0) / 2, (r.y1 - r.y0) / 2, 0.0005]
        b.add_box_visual(half_size=half, material=sapien.render.RenderMaterial(base_color=color))
        b.initial_pose = sapien.Pose(p=[(r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2, TABLE_Z + 0.0005])
        b.build_kinematic(name=f"region-{r.name}")

    def perturb(self, p: Perturbation) -> None:
        """Use ``p`` from the next reset on (block sizes: that reset rebuilds the scene)."""
        self.perturbation = p

    def reset(self, *args: Any, seed=None, options: dict | None = None):
        options = dict(options or {})
        if {n: self.perturbation.half(n) for n in BLOCKS} != self._built_sizes and self._built_sizes is not None:
            options["reconfigure"] = True  # other block sizes: build the scene anew
        return super().reset(*args, seed=seed, options=options)

    def _apply_physics(self) -> None:
        """The perturbation's friction and mass on every block."""
        p = self.perturbation
        for b in self.blocks.values():
            comp = b._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
            if not hasattr(b, "_nominal"):
                m0 = comp.collision_shapes[0].physical_material
                b._nominal = (float(comp.mass), float(m0.static_friction), float(m0.dynamic_friction),
                              float(m0.restitution))
            mass, sf, df, rest = b._nominal
            comp.set_mass(mass * p.mass)
            mat = sapien.physx.PhysxMaterial(sf * p.friction, df * p.friction, rest)
            for shape in comp.collision_shapes:
                shape.set_physical_material(mat)

    def action(self, arm: np.ndarray, gripper: float) -> np.ndarray:
        """The full ``pd_joint_pos`` action: arm targets and gripper, the body held where this
        scene keeps it (head pan/tilt, torso), the base still."""
        return np.r_[arm, gripper, self.head_pan, self.head_tilt, TORSO, 0.0, 0.0].astype(np.float32)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        self.table_scene.initialize(env_idx)
        self._apply_physics()
        p = self.perturbation
        self.head_pan, self.head_tilt = HEAD_PAN + p.head[0], HEAD_TILT + p.head[1]
        rng = np.random.default_rng(int(self._episode_seed[0]) if hasattr(self, "_episode_seed") else None)
        placements = options.get("placements") or sample_placements(rng)
        for name, (x, y, yaw) in placements.items():
            self.set_block(name, x, y, yaw)
        # The layout this episode starts from (what a disturbance's landing spot is drawn
        # against, so that it is the same whenever it fires: sim.keydoor.disturb).
        self.initial_poses = self.block_poses()
        qpos = self.agent.robot.get_qpos().clone()
        names = [j.name for j in self.agent.robot.get_active_joints()]
        q = {"torso_lift_joint": TORSO, "head_tilt_joint": self.head_tilt, "head_pan_joint": self.head_pan}
        q.update(dict(zip(self.agent.arm_joint_names, ARM_CLEAR)))
        q.update({"l_gripper_finger_joint": 0.04, "r_gripper_finger_joint": 0.04})
        for k, v in q.items():
            qpos[..., names.index(k)] = float(v)
        self.agent.reset(qpos)
        dx, dy, dyaw = p.base
        self.agent.robot.set_pose(sapien.Pose([-1.05 + dx, dy, -0.92], euler2quat(0, 0, dyaw)))

    def capture_head(self) -> Frame:
        """Render the head camera now (the only rendering the task does)."""
        data = self._get_obs_sensor_data()[HEAD_CAMERA]
        params = self.get_sensor_params()[HEAD_CAMERA]
        ext = np.eye(4)
        ext[:3, :4] = params["extrinsic_cv"][0].cpu().numpy()
        return Frame(
            rgb=data["rgb"][0].cpu().numpy().astype(np.uint8),
            depth=data["depth"][0, ..., 0].cpu().numpy().astype(np.float32) / 1000.0,
            intrinsic=params["intrinsic_cv"][0].cpu().numpy().astype(float),
            extrinsic=ext,
            sim_time=float(self.elapsed_steps[0]) / self.control_freq if hasattr(self, "elapsed_steps") else 0.0,
        )

    _ARM_LINKS = ("shoulder_lift_link", "upperarm_roll_link", "elbow_flex_link", "forearm_roll_link",
                  "wrist_flex_link", "wrist_roll_link", "gripper_link", "l_gripper_finger_link", "r_gripper_finger_link")

    def arm_in_view(self, frame: Frame, margin: int = 100) -> bool:
        """True when the robot's own arm is in (or at the edge of) the head camera's view, or
        when its gripper holds something: the self-filter (frames it flags are not used).

        Robot self-knowledge (joint state, drive targets and camera calibration), not ground
        truth of the scene: the arm's link chain is sampled and projected into the image; a
        point within ``margin`` pixels of the image counts, because the arm's bulk reaches well
        beyond its link axes (a real robot's self-filter would use the URDF's meshes). A gripper
        commanded closed whose fingers stay apart holds an object, and a frame taken then shows
        the table without it even when the arm is out of view (a carry may swing the arm and the
        block outside the image): the frame cannot say where the blocks are.
        """
        robot = self.agent.robot
        names = [j.name for j in robot.get_active_joints()]
        fingers = [names.index(n) for n in ("l_gripper_finger_joint", "r_gripper_finger_joint")]
        opening = float(robot.get_qpos()[0, fingers].mean())
        closing = float(robot.get_drive_targets()[0, fingers].mean()) < opening - 0.002
        if closing and opening > 0.004:
            return True
        links = robot.links_map
        pts = np.array([links[n].pose.p[0].cpu().numpy() for n in self._ARM_LINKS])
        chain = np.concatenate([pts[i] + (pts[i + 1] - pts[i]) * a[:, None]
                                for i in range(len(pts) - 1) for a in [np.linspace(0, 1, 10)]])
        uv, _z = self._project(frame, chain)
        h, w = frame.depth.shape
        inside = (uv[:, 0] > -margin) & (uv[:, 0] < w + margin) & (uv[:, 1] > -margin) & (uv[:, 1] < h + margin)
        return bool(inside.any())

    @staticmethod
    def _project(frame: Frame, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cam = (frame.extrinsic @ np.c_[pts, np.ones(len(pts))].T).T
        keep = cam[:, 2] > 0.05
        uvw = (frame.intrinsic @ cam[keep, :3].T).T
        return uvw[:, :2] / uvw[:, 2:3], cam[keep, 2]

    # ---- manipulation of the scene (disturbances, tests)

    def set_block(self, name: str, x: float, y: float, yaw: float = 0.0, z: float | None = None) -> None:
        """Put a block at (x, y) resting on the table (or at height ``z``) with a yaw."""
        spec = BLOCKS[name]
        zz = TABLE_Z + self.half[name][2] if z is None else z
        q = euler2quat(0, 0, yaw)
        if spec.shape == "cylinder":  # ManiSkill's cylinders lie along x: stand it up
            q = qmult(q, euler2quat(0, -np.pi / 2, 0))
        b = self.blocks[name]
        b.set_pose(Pose.create_from_pq(p=torch.tensor(np.array([[x, y, zz]]), dtype=torch.float32),
                                       q=torch.tensor(np.array([q]), dtype=torch.float32)))
        b.set_linear_velocity(torch.zeros((1, 3)))
        b.set_angular_velocity(torch.zeros((1, 3)))

    def held_block(self, reach: float = 0.035) -> str | None:
        """The block between the fingers (ground truth, for disturbances): of the blocks within
        ``reach`` of the gripper link, the lowest, while the gripper is closed or closing."""
        links = self.agent.robot.links_map
        tcp = links["gripper_link"].pose.p[0].cpu().numpy()
        fingers = self.agent.robot.get_qpos()[0].cpu().numpy()[-2:]
        if float(np.mean(fingers)) > 0.045:  # wide open: holding nothing
            return None
        near = [(float(p[2]), n) for n, p in self.block_poses().items() if float(np.linalg.norm(p[:3] - tcp)) < reach]
        return min(near)[1] if near else None  # of a key on the door, the door is what the pads grip

    def remove_block(self, name: str) -> None:
        """Take a block off the table (parked far below it, out of every view)."""
        self.set_block(name, 3.0 + list(BLOCKS).index(name), 3.0, 0.0, z=REMOVED_Z)

    def block_poses(self) -> dict[str, np.ndarray]:
        """Name → [x, y, z, qw, qx, qy, qz] of each block (ground truth)."""
        return {n: b.pose.raw_pose[0].cpu().numpy().astype(float) for n, b in self.blocks.items()}

    def evaluate(self) -> dict[str, Any]:
        preds = ground_truth_predicates(self.block_poses())
        out = {k: torch.tensor([v]) for k, v in preds.items()}
        out["success"] = torch.tensor([preds["KeyDoorPassive"] and preds["PrizePassive"] and preds["KeyStacked"]])
        return out

    def _get_obs_extra(self, info: dict):
        return {}

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return torch.zeros(1)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return torch.zeros(1)


def make_env(num_envs: int = 1):
    """A FetchKeyDoor-v1 env (one scene; CPU physics, the head camera rendered on demand;
    gymnasium's wrapper: ``.unwrapped`` is the FetchKeyDoorEnv).

    Importing this module registered it with ManiSkill; this is the one place that makes it.
    """
    import gymnasium as gym

    return gym.make(ENV_ID, num_envs=num_envs)

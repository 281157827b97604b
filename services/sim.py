"""The sim service: hosts FetchKeyDoor-v1 and steps it, ``--speed X`` sim seconds per wall
second (``max``: as fast as the machine allows), publishing the simulation clock.

Per control step (1/20 sim s): the latest joint command from ``<ns>/sim/cmd`` (held until
the next one) → ``env.step`` → ``<ns>/sim/clock`` (step, sim time, speed) and ``<ns>/sim/joints``. Every ``camera_every`` steps: the head camera on
``<ns>/sim/camera/head`` (rgb, depth, calibration, and the robot's self-filter flag
``arm_in_view``) and the ground truth on ``<ns>/sim/state``. ``<ns>/sim/control`` (a
queryable, drained in the step loop so the env is only touched from one thread) serves
``reset`` (seed) and ``disturb`` (kind: move-key, remove-door, knock-key…).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from .clock import Pacer, speed_arg
from .common import Service, add_config_arguments, config_from_args
from .keys import encode

__all__ = ["CONTROL_HZ", "KeydoorSim", "main"]


CONTROL_HZ = 20.0  # control steps per sim second


class KeydoorSim:
    """The sim's work without Zenoh: the env, the held joint command, control requests and the
    messages of one step (what the main loop publishes)."""

    def __init__(self, env, seed: int) -> None:
        from sim.keydoor import env as kd

        self.env, self.u, self.seed = env, env.unwrapped, seed
        self.clear = np.array(kd.ARM_CLEAR, dtype=float)
        self.arm, self.gripper = self.clear.copy(), 1.0
        self.step, self.frames = 0, 0
        self.events: list[str] = []
        self.pending: tuple[tuple, Any] | None = None  # a snatch waiting for its moment (disturb)
        self.names = [j.name for j in self.u.agent.robot.get_active_joints()]
        env.reset(seed=seed)
        for _ in range(5):  # let the scene settle
            env.step(self.u.action(self.arm, self.gripper))

    @property
    def t(self) -> float:
        return self.step / CONTROL_HZ

    def command(self, msg: dict) -> None:
        """The planners' newest joint command, held until the next one."""
        self.arm = np.asarray(msg["arm"], dtype=float)
        self.gripper = float(np.clip(msg["gripper"], -1.0, 1.0))

    def control(self, msg: dict) -> tuple[bool, str]:
        """``reset`` (seed), ``disturb`` (kind), ``state``: (done, what happened)."""
        from sim.keydoor.disturb import NOTHING_HELD, parse_disturbance

        if msg["op"] == "reset":
            self.env.reset(seed=int(msg.get("seed", self.seed)))
            self.arm, self.gripper = self.clear.copy(), 1.0
            self.pending = None
            self.events.append(f"step {self.step}: reset seed {msg.get('seed', self.seed)}")
            return True, self.events[-1]
        if msg["op"] == "disturb":
            # A snatch waits for its ``hold``-th call with a block in the gripper: kept until then.
            key = (msg.get("kind"), int(msg.get("seed", self.seed)), int(msg.get("hold", 1)))
            if self.pending is None or self.pending[0] != key:
                try:
                    self.pending = key, parse_disturbance(f"@0:{key[0]}", seed=key[1], delay=key[2])
                except (ValueError, TypeError) as exc:
                    return False, str(exc)
            what = self.pending[1].apply(self.u, self.step)
            if what is None:  # a snatch before its moment: the caller asks again next tick
                return True, f"tick {self.step}: {NOTHING_HELD}"
            self.pending = None
            self.events.append(what)
            return True, self.events[-1]
        return True, "state"

    def advance(self) -> None:
        """One control step."""
        self.env.step(self.u.action(self.arm, self.gripper))
        self.step += 1

    def joints(self) -> dict:
        qpos = self.u.agent.robot.get_qpos()[0].cpu().numpy().astype(float)
        root = self.u.agent.robot.pose.raw_pose[0].cpu().numpy().astype(float)
        return dict(step=self.step, t=self.t, names=self.names, qpos=[float(x) for x in qpos],
                    root=[float(x) for x in root])

    def camera(self) -> dict:
        """The head camera now, with the robot's self-filter flag."""
        f = self.u.capture_head()
        h, w = f.depth.shape
        self.frames += 1
        return dict(seq=self.frames - 1, t=self.t, width=w, height=h, rgb=np.ascontiguousarray(f.rgb).tobytes(),
                    depth=np.ascontiguousarray(f.depth, dtype="<f4").tobytes(),
                    intrinsic=[float(x) for x in f.intrinsic.ravel()], extrinsic=[float(x) for x in f.extrinsic.ravel()],
                    arm_in_view=bool(self.u.arm_in_view(f)))

    def state(self) -> dict:
        """Ground truth (tests and scoring only)."""
        poses = self.u.block_poses()
        return dict(step=self.step, t=self.t, blocks={n: [float(x) for x in p] for n, p in poses.items()},
                    predicates={k: bool(v[0]) for k, v in self.u.evaluate().items()})


def main(conf, ns: str, seed: int = 1, speed: float | None = 1.0, camera_every: int = 10) -> None:
    import zenoh

    from sim.keydoor.env import make_env

    svc = Service("sim", ns)
    sim, keys = KeydoorSim(make_env(), seed), svc.keys
    with svc.session(conf, "keydoor") as session:
        svc.own(sim.env)
        cmd_sub = session.declare_subscriber(keys.sim_cmd, zenoh.handlers.RingChannel(8))
        control = session.declare_queryable(keys.sim_control, zenoh.handlers.FifoChannel(16))
        pubs = {k: session.declare_publisher(key) for k, key in (("camera", keys.camera("head")), ("clock", keys.sim_clock),
                                                                  ("joints", keys.sim_joints), ("state", keys.sim_state))}
        svc.log.info("FetchKeyDoor-v1 seed %d, speed %s (%s steps/s), a camera frame every %d steps", seed,
                     "max" if speed is None else f"{speed:g}", "max" if speed is None else f"{speed * CONTROL_HZ:.0f}",
                     camera_every)
        pace, health = Pacer(speed, CONTROL_HZ), svc.health

        def turn() -> bool:
            while (q := control.try_recv()) is not None:
                svc.serve_control(q, sim.control, sim.events)
            if (latest := health.latest(cmd_sub, "cmd")) is not None:
                sim.command(latest)
            sim.advance()
            for kind, msg in (("clock", dict(step=sim.step, t=sim.t, speed=speed)), ("joints", sim.joints())):
                pubs[kind].put(encode(kind, **msg))
            health.sent("joints")
            if sim.step % camera_every == 0:
                for kind in ("camera", "state"):
                    pubs[kind].put(encode(kind, **getattr(sim, kind)()))
                    health.sent(kind)
            pace.wait(svc.stop)
            return True

        svc.spin(turn)
    svc.log.info("sim stopped after %d steps, %d frames", sim.step, sim.frames)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--speed", type=speed_arg, default=1.0, metavar="X|max",
                    help="sim seconds per wall second (default 1: real time; max: as fast as the machine allows)")
    ap.add_argument("--camera-every", type=int, default=10, help="control steps between head-camera frames")
    args = ap.parse_args()
    main(config_from_args(args), args.ns, args.seed, args.speed, args.camera_every)

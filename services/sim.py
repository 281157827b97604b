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
import time

import numpy as np

from .clock import speed_arg
from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .health import Health
from .keys import Keys, Rejects, encode

__all__ = ["CONTROL_HZ", "main"]


CONTROL_HZ = 20.0  # control steps per sim second


def main(conf, ns: str, seed: int = 1, speed: float | None = 1.0, camera_every: int = 10) -> None:
    import zenoh

    from experiments.keydoor_trial import make_env
    from sim.keydoor import env as kd
    from sim.keydoor.disturb import Disturbance, parse_disturbance

    log = setup_logging("sim")
    zenoh.init_log_from_env_or("error")
    keys = Keys(ns)
    stop = Stop()
    env = make_env()
    env.reset(seed=seed)
    u = env.unwrapped
    names = [j.name for j in u.agent.robot.get_active_joints()]
    rejects = Rejects(log)
    arm = np.array(kd.ARM_CLEAR, dtype=float)
    gripper = 1.0
    step = 0
    frames = 0
    events: list[str] = []
    with zenoh.open(conf) as session:
        cmd_sub = session.declare_subscriber(keys.sim_cmd, zenoh.handlers.RingChannel(8))
        control = session.declare_queryable(keys.sim_control, zenoh.handlers.FifoChannel(16))
        cam_pub = session.declare_publisher(keys.camera("head"))
        clock_pub = session.declare_publisher(keys.sim_clock)
        joints_pub = session.declare_publisher(keys.sim_joints)
        state_pub = session.declare_publisher(keys.sim_state)
        token = session.liveliness().declare_token(keys.alive("sim", "keydoor"))
        health = Health(session, keys, "sim", "keydoor", rejects)
        log.info("FetchKeyDoor-v1 seed %d, speed %s (%s steps/s), a camera frame every %d steps", seed,
                 "max" if speed is None else f"{speed:g}", "max" if speed is None else f"{speed * CONTROL_HZ:.0f}",
                 camera_every)

        def act() -> None:
            env.step(u.action(arm, gripper))

        def publish_frame() -> None:
            nonlocal frames
            f = u.capture_head()
            h, w = f.depth.shape
            cam_pub.put(encode(
                "camera", seq=frames, t=step / CONTROL_HZ, width=w, height=h, rgb=np.ascontiguousarray(f.rgb).tobytes(),
                depth=np.ascontiguousarray(f.depth, dtype="<f4").tobytes(),
                intrinsic=[float(x) for x in f.intrinsic.ravel()], extrinsic=[float(x) for x in f.extrinsic.ravel()],
                arm_in_view=bool(u.arm_in_view(f))))
            health.sent("camera")
            health.sent("state")
            frames += 1
            poses = u.block_poses()
            state_pub.put(encode("state", step=step, t=step / CONTROL_HZ,
                                 blocks={n: [float(x) for x in p] for n, p in poses.items()},
                                 predicates={k: bool(v[0]) for k, v in u.evaluate().items()}))

        def serve(query) -> None:
            nonlocal step, arm, gripper
            health.got("control")
            with query:
                msg = rejects.decode("control", query.payload, f"query on {query.key_expr}") if query.payload else None
                if msg is None:
                    query.reply(keys.sim_control, encode("control_reply", ok=False, msg="malformed control request"))
                    return
                if msg["op"] == "reset":
                    env.reset(seed=int(msg.get("seed", seed)))
                    arm, gripper = np.array(kd.ARM_CLEAR, dtype=float), 1.0
                    events.append(f"step {step}: reset seed {msg.get('seed', seed)}")
                    text = events[-1]
                elif msg["op"] == "disturb":
                    try:
                        d: Disturbance = parse_disturbance(f"@0:{msg['kind']}", seed=int(msg.get("seed", seed)))
                    except ValueError as exc:
                        query.reply(keys.sim_control, encode("control_reply", ok=False, msg=str(exc)))
                        return
                    text = d.apply(u, step)
                    events.append(text)
                else:
                    text = "state"
                log.info("control: %s", text)
                query.reply(keys.sim_control, encode("control_reply", ok=True, msg=text, events=events[-20:]))

        for _ in range(5):  # let the scene settle
            act()
        period = 0.0 if speed is None else 1.0 / (speed * CONTROL_HZ)
        next_t = time.monotonic()
        try:
            while not stop:
                while (q := control.try_recv()) is not None:
                    serve(q)
                latest = health.latest(cmd_sub, "cmd")  # the planners' newest valid command
                if latest is not None:
                    arm = np.asarray(latest["arm"], dtype=float)
                    gripper = float(np.clip(latest["gripper"], -1.0, 1.0))
                act()
                step += 1
                clock_pub.put(encode("clock", step=step, t=step / CONTROL_HZ, speed=speed))
                qpos = u.agent.robot.get_qpos()[0].cpu().numpy().astype(float)
                root = u.agent.robot.pose.raw_pose[0].cpu().numpy().astype(float)
                joints_pub.put(encode("joints", step=step, t=step / CONTROL_HZ, names=names,
                                      qpos=[float(x) for x in qpos], root=[float(x) for x in root]))
                health.sent("joints")
                if step % camera_every == 0:
                    publish_frame()
                if period:
                    next_t += period
                    delay = next_t - time.monotonic()
                    if delay > 0:
                        stop.wait(delay)
                    else:
                        next_t = time.monotonic()  # rendering took longer than a period: do not burst
        finally:
            health.close()
            token.undeclare()
            env.close()
    log.info("sim stopped after %d steps, %d frames", step, frames)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--speed", type=speed_arg, default=1.0, metavar="X|max",
                    help="sim seconds per wall second (default 1: real time; max: as fast as the machine allows)")
    ap.add_argument("--camera-every", type=int, default=10, help="control steps between head-camera frames")
    args = ap.parse_args()
    main(config_from_args(args), args.ns, args.seed, args.speed, args.camera_every)

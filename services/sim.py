"""The sim service: hosts FetchKeyDoor-v1 and steps it, ``--speed X`` sim seconds per wall
second (``max``: as fast as the machine allows), publishing the simulation clock.

Per control step N (1/20 sim s), in lock-step (the default; services/lockstep.py): publish
``<ns>/sim/joints`` and, every ``camera_every`` steps, the head camera on
``<ns>/sim/camera/head`` (rgb, depth, calibration, the robot's self-filter flag
``arm_in_view``, this frame's step and the next one's) and the ground truth on
``<ns>/sim/state`` → wait for perception and the planners → ``<ns>/sim/clock`` (step, sim
time, speed) → wait for the ticker (at a tick) → ``<ns>/sim/sync`` and wait for the observers
(disturber, the study's watcher) when one is due → the newest joint command from
``<ns>/sim/cmd`` (computed from step N's joints) → ``env.step`` → N+1. ``--free-run`` never
waits. ``<ns>/sim/control`` (a queryable, drained in the step loop — also while it waits — so
the env is only touched from one thread) serves ``reset`` (seed; the scene's steps count from 0
again, and ``expect`` holds step 0 for the named participants) and ``disturb`` (kind:
move-key, remove-door, knock-key…).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from .clock import Pacer, speed_arg
from .common import Service, add_config_arguments, config_from_args
from .keys import encode
from .lockstep import SimSync, add_sync_arguments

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
        self.expect: tuple[str, ...] = ()  # participants a reset holds step 0 for (lock-step)
        self.names = [j.name for j in self.u.agent.robot.get_active_joints()]
        self.epoch = 0  # resets so far: a participant that sees it change starts afresh
        self.camera_every = 10
        self._reset(seed)

    def _reset(self, seed: int) -> None:
        """The seed's scene, settled, as step 0 — built anew (about 0.6 s): PhysX keeps solver
        and contact state across a plain reset, so the same seed would step ~1e-5 differently
        after other episodes and a study trial's trace would depend on the trials before it;
        built anew, a fresh sim and a reset give the same world bit for bit (measured: max
        difference 0.0 over 120 steps after different histories)."""
        self.env.reset(seed=seed, options={"reconfigure": True})
        self.arm, self.gripper = self.clear.copy(), 1.0
        for _ in range(5):  # let the scene settle
            self.env.step(self.u.action(self.arm, self.gripper))
        self.step = 0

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
            at = self.step
            self._reset(int(msg.get("seed", self.seed)))
            self.pending = None
            self.epoch += 1
            self.expect = tuple(str(n) for n in msg.get("expect") or ())
            self.events.append(f"step {at}: reset seed {msg.get('seed', self.seed)} (epoch {self.epoch}, step 0)"
                               + (f", holding for {', '.join(self.expect)}" if self.expect else ""))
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

    def checkpoint(self) -> bytes:
        """The whole world and this service's own state (sim/keydoor/checkpoint.py). Taken
        without resyncing the live env, so a run that checkpoints is the run that does not."""
        from sim.keydoor.checkpoint import Checkpoint

        return Checkpoint.capture(self.env, {"step": self.step, "arm": self.arm, "gripper": self.gripper,
                                             "epoch": self.epoch, "frames": self.frames, "events": self.events[-20:]},
                                  resync=False)

    def resume(self, data: bytes) -> str:
        """Back to a checkpoint (a restarted sim); what happened, for the log and the events."""
        from sim.keydoor.checkpoint import Checkpoint

        extra = Checkpoint.restore(self.env, data)
        self.step, self.epoch, self.frames = int(extra["step"]), int(extra["epoch"]), int(extra["frames"])
        self.arm, self.gripper = np.asarray(extra["arm"], dtype=float), float(extra["gripper"])
        self.events = [*extra.get("events", []), f"step {self.step}: resumed from a checkpoint (sim {self.t:.2f} s)"]
        self.expect = ()  # the others are mid-run: they rejoin, nobody is waited for at the start
        return self.events[-1]

    def joints(self) -> dict:
        qpos = self.u.agent.robot.get_qpos()[0].cpu().numpy().astype(float)
        root = self.u.agent.robot.pose.raw_pose[0].cpu().numpy().astype(float)
        return dict(step=self.step, t=self.t, names=self.names, qpos=[float(x) for x in qpos],
                    root=[float(x) for x in root], epoch=self.epoch)

    def camera(self) -> dict:
        """The head camera now, with the robot's self-filter flag."""
        f = self.u.capture_head()
        h, w = f.depth.shape
        self.frames += 1
        return dict(seq=self.frames - 1, t=self.t, width=w, height=h, rgb=np.ascontiguousarray(f.rgb).tobytes(),
                    depth=np.ascontiguousarray(f.depth, dtype="<f4").tobytes(),
                    intrinsic=[float(x) for x in f.intrinsic.ravel()], extrinsic=[float(x) for x in f.extrinsic.ravel()],
                    arm_in_view=bool(self.u.arm_in_view(f)), step=self.step, next=self.step + self.camera_every,
                    epoch=self.epoch)

    def state(self) -> dict:
        """Ground truth (tests and scoring only)."""
        poses = self.u.block_poses()
        return dict(step=self.step, t=self.t, blocks={n: [float(x) for x in p] for n, p in poses.items()},
                    predicates={k: bool(v[0]) for k, v in self.u.evaluate().items()})


class SimLoop:
    """One turn of the sim service: publish the current step, wait for its participants
    (lock-step, services/lockstep.py), then take the newest command and advance. Without a
    :class:`SimSync` (``--free-run``) the same turn never waits."""

    def __init__(self, sim: KeydoorSim, svc: Service, pubs: dict, cmd_sub, control, sync, pace: Pacer,
                 speed: float | None, checkpoint: Path | None = None, every: int = 100) -> None:
        self.sim, self.svc, self.pubs, self.cmd_sub, self.control = sim, svc, pubs, cmd_sub, control
        self.sync, self.pace, self.speed = sync, pace, speed
        self.ckpt, self.every = checkpoint, every  # a checkpoint file, written every ``every`` steps
        self.last: dict[str, bytes] = {}  # this step's messages as sent, by kind

    def serve(self) -> bool:
        """Answer the control queries waiting; True when one of them reset the scene."""
        epoch = self.sim.epoch
        while (q := self.control.try_recv()) is not None:
            self.svc.serve_control(q, self.sim.control, self.sim.events)
        if self.sim.epoch == epoch:
            return False
        if self.sync is not None:
            self.sync.reset()
        return True

    def publish(self, *kinds: str) -> None:
        for kind in kinds:
            msg = self.clock() if kind == "clock" else getattr(self.sim, kind)()
            self.last[kind] = encode(kind, **msg)
            self.pubs[kind].put(self.last[kind])
            self.svc.health.sent(kind)

    def again(self, *kinds: str) -> None:
        """The same messages of this step once more (lock-step's resend: no new frame rendered)."""
        for kind in kinds:
            self.pubs[kind].put(self.last[kind])

    def clock(self) -> dict:
        """The clock message; in lock-step with ``seqs``: for each participant that acked this
        step's sense stage with one, the ``seq`` of the props message it put before (the ticker
        waits for those before it ticks: no tick reads a frame's propositions late)."""
        extra = {"seqs": dict(self.sync.seqs)} if self.sync is not None and self.sync.seqs else {}
        return dict(step=self.sim.step, t=self.sim.t, speed=self.speed, hz=CONTROL_HZ, epoch=self.sim.epoch,
                    lockstep=self.sync is not None, **extra)

    def turn(self) -> bool:
        sim, sync, stop = self.sim, self.sync, self.svc.stop
        if self.serve() or (sync is not None and sim.expect and not sync.hold(sim.expect, self.serve, stop)):
            return True  # a reset: its step 0 is published by the next turn
        sim.expect = ()
        step = sim.step
        if sync is not None:
            sync.begin(step)
        sense = ("joints", *(("camera", "state") if step % sim.camera_every == 0 else ()))
        self.publish(*sense)
        if sync is not None and not sync.wait(step, "sense", self.serve, stop, lambda: self.again(*sense)):
            return True
        self.publish("clock")
        if sync is not None and not sync.wait(step, "decide", self.serve, stop, lambda: self.again("clock")):
            return True
        if sync is not None and sync.due(step, "observe"):
            sync.go(step, sim.t, "observe")
            if not sync.wait(step, "observe", self.serve, stop, lambda: sync.go(step, sim.t, "observe")):
                return True
        if (latest := self.svc.health.latest(self.cmd_sub, "cmd")) is not None:
            sim.command(latest)  # computed from this step's joints: applied to the next one
        sim.advance()
        if self.ckpt is not None and sim.step % self.every == 0:
            from sim.keydoor.checkpoint import Checkpoint

            Checkpoint.save(self.ckpt, sim.checkpoint())
        self.pace.wait(stop)
        return True

    def report(self) -> str:
        """What the barrier cost: waits per step (p50/p99 wall ms) and stalls."""
        if self.sync is None:
            return "free-run"
        w = sorted(self.sync.waits)
        if not w:
            return "lock-step: no wait"
        q = lambda p: 1000 * w[min(len(w) - 1, int(p * len(w)))]  # noqa: E731
        return (f"lock-step: {len(w)} waits on a stage of a step, {sum(w):.1f} s in all, p50 {q(0.5):.2f} ms, "
                f"p99 {q(0.99):.2f} ms, {len(self.sync.stalls)} stalls")


def main(conf, ns: str, seed: int = 1, speed: float | None = 1.0, camera_every: int = 10, lockstep: bool = True,
         sync_timeout: float = 5.0, expect: tuple[str, ...] = (), checkpoint: Path | None = None) -> None:
    import zenoh

    from sim.keydoor.env import make_env

    svc = Service("sim", ns)
    sim, keys = KeydoorSim(make_env(), seed), svc.keys
    sim.camera_every, sim.expect = camera_every, tuple(expect) if lockstep else ()
    resumed = checkpoint is not None and checkpoint.is_file()
    if resumed:
        svc.log.warning("%s", sim.resume(checkpoint.read_bytes()))
    with svc.session(conf, "keydoor") as session:
        svc.own(sim.env)
        cmd_sub = session.declare_subscriber(keys.sim_cmd, zenoh.handlers.RingChannel(8))
        control = session.declare_queryable(keys.sim_control, zenoh.handlers.FifoChannel(16))
        pubs = {k: session.declare_publisher(key) for k, key in (("camera", keys.camera("head")), ("clock", keys.sim_clock),
                                                                  ("joints", keys.sim_joints), ("state", keys.sim_state))}
        sync = svc.own(SimSync(session, keys, svc.rejects, svc.log, sync_timeout)) if lockstep else None
        if sync is not None and resumed:
            sync.barrier.fresh = False  # the others are mid-run: each is waited for from its next ack
        svc.log.info("FetchKeyDoor-v1 seed %d, speed %s (%s steps/s), a camera frame every %d steps, %s", seed,
                     "max" if speed is None else f"{speed:g}", "max" if speed is None else f"{speed * CONTROL_HZ:.0f}",
                     camera_every, "lock-step" + (f" (holding step 0 for {', '.join(sim.expect)})" if sim.expect else "")
                     if lockstep else "free-run")
        loop = SimLoop(sim, svc, pubs, cmd_sub, control, sync, Pacer(speed, CONTROL_HZ), speed, checkpoint)
        svc.spin(loop.turn)
        svc.log.info("sim stopped after %d steps, %d frames; %s", sim.step, sim.frames, loop.report())


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--speed", type=speed_arg, default=1.0, metavar="X|max",
                    help="sim seconds per wall second (default 1: real time; max: as fast as the machine allows)")
    ap.add_argument("--camera-every", type=int, default=10, help="control steps between head-camera frames")
    add_sync_arguments(ap)
    ap.add_argument("--expect", default="", metavar="NAMES",
                    help="lock-step: hold step 0 until a participant of each of these names has joined "
                         "(e.g. perception,planner,ticker: deploy/up passes the processes it starts)")
    ap.add_argument("--checkpoint", type=Path, metavar="FILE",
                    help="write the world to FILE every 5 sim seconds and, when FILE exists at start (a restart), "
                         "resume from it instead of the seed's fresh scene")
    args = ap.parse_args()
    main(config_from_args(args), args.ns, args.seed, args.speed, args.camera_every, not args.free_run,
         args.sync_timeout, tuple(filter(None, args.expect.split(","))), args.checkpoint)

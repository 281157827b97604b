"""A Fetch planner service: serves the key-door actions (all three by default) over the
planner protocol, with one arm and one of two interchangeable back ends (``--strategy
direct`` or ``gentle``, the same skills retimed 1.6× slower).

- ``<ns>/planner/<action>`` (queryable): goal ``start``/``cancel`` with a goal id; a start
  for the goal already running is acknowledged again (the ticker re-sends after a restart
  or silence); a goal is accepted at once and begins when joint state and detections
  have arrived;
- ``<ns>/planner/<action>/feedback``: goal id and state every ``poll_every`` sim steps
  (``failed`` with the skill's reason in ``error`` once it has failed);
- ``<ns>/props/planner``: ``NoErr`` (no skill's goal has failed: planners.fetch.planner.no_err), twice a second, with
  ``valid_at`` the sim time of the last joint state it had taken in (None before any);
- ``<ns>/sim/cmd``: an arm target and gripper command per sim step while it moves the arm;
- ``<ns>/@alive/planner/<action>/<instance>``: one liveliness token per action served.

IK runs on the Fetch URDF in a private SAPIEN scene (ArmKinematics.from_urdf), kept in step
with ``<ns>/sim/joints``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from .common import Service, add_config_arguments, config_from_args
from .goals import GoalDesk
from .keys import encode

__all__ = ["FetchArm", "main"]

HELD_OPENING = 0.035  # finger joint (m) below which a planner that starts finds the gripper closed
RETRIES = 3  # re-plans a skill may make per goal (a goal may ask for fewer: the baseline asks for 0)


class FetchArm:
    """The planner service's work without Zenoh: the arm driver, one SkillPlanner per action,
    the latest detections and joint state (whose sim time is the planners' clock), and
    which goal is started. The main loop feeds it messages and publishes what it returns."""

    def __init__(self, actions: tuple[str, ...], strategy: str, log, poll_every: int = 10) -> None:
        from planners.fetch.motion import ArmKinematics

        self.kin = ArmKinematics.from_urdf()
        self.actions, self.strategy, self.log, self.poll_every = actions, strategy, log, poll_every
        self.epoch = 0
        self.fresh()

    def fresh(self) -> None:
        """Everything but the kinematics as a new process has it: the state a new scene (the
        sim's ``epoch`` changed) starts from, so a trial never depends on the one before."""
        from planners.fetch.planner import ArmDriver, SkillPlanner, View
        from sim.keydoor.layout import ARM_CLEAR

        self.driver = ArmDriver(self.kin, ARM_CLEAR)
        self.view = View({}, None)  # the latest detections, and the sim time of their frame
        self.later: list[dict] = []  # detections of a frame at or after the joint state in hand (lock-step)
        self.sim_t: float | None = None  # sim seconds of the latest joint state
        self.planners = {a: SkillPlanner(a, self.driver, lambda: self.view, lambda: self.sim_t or 0.0,
                                         strategy=self.strategy, log=self.log) for a in self.actions}
        self.started: str | None = None  # the action whose planner has been started on the active goal
        self.last_step: int | None = None

    def detections(self, msg: dict) -> None:
        """A detections message: used from the next joint state after its frame (a frame's
        detections and its step's joint state arrive in either order; lock-step fixes which
        frame a step sees: the newest one before it)."""
        self.later.append(msg)

    def _see(self, step: int | None) -> None:
        from perception.keydoor import Detection
        from planners.fetch.planner import View

        keep = []
        for msg in self.later:
            if step is not None and msg.get("step", -1) >= step:
                keep.append(msg)
            else:
                self.view = View({n: Detection.from_wire(n, v) for n, v in msg["dets"].items()}, msg.get("valid_at"),
                                 msg.get("props", {}))
        self.later = keep

    def joints(self, msg: dict) -> tuple[tuple[np.ndarray, float] | None, bool]:
        """Take a joint state in and step the driver to it: (the command to send, if any;
        whether a poll is due — every ``poll_every`` sim steps)."""
        from planners.fetch.motion import GRIPPER_CLOSED, GRIPPER_OPEN

        if msg.get("epoch", 0) != self.epoch:
            self.epoch = msg.get("epoch", 0)
            later = [m for m in self.later if m.get("epoch", 0) == self.epoch]
            self.fresh()
            self.later = later
        self._see(msg["step"])
        self.kin.set_state(msg["names"], msg["qpos"], msg["root"])
        if self.sim_t is None:  # a restart mid-action: hold where the arm is, the grip as it is
            self.driver.target = self.kin.arm()
            closed = float(np.mean(self.kin.qpos()[-2:])) < HELD_OPENING
            self.driver.gripper = GRIPPER_CLOSED if closed else GRIPPER_OPEN
        step, self.sim_t = msg["step"], float(msg["t"])
        last, self.last_step = self.last_step, step
        if step == last:  # the same step again: nothing to do
            return None, False
        n = 1 if last is None or not 0 < step - last <= 50 else step - last
        moving = self.driver.busy
        for _ in range(n):
            cmd = self.driver.next()
        due = last is not None and step // self.poll_every != last // self.poll_every
        return (cmd if moving or self.started else None), due

    @property
    def no_err(self) -> bool:
        """The paper's NoErr, from the skills' own failures (planners.fetch.planner.no_err)."""
        from planners.fetch.planner import no_err

        return no_err(self.planners)

    def poll(self, action: str | None, goal) -> str | None:
        """Start (once joints and detections are in) and poll the active goal's planner; its
        feedback state (running / accepted / failed, failed as soon as the skill has), None
        without a goal."""
        if action is None:
            return None
        if self.started != action and self.sim_t is not None and self.view.at is not None:
            r = goal.params.get("retries", RETRIES)
            self.planners[action].retries = r if isinstance(r, int) and not isinstance(r, bool) and 0 <= r <= 10 else RETRIES
            self.planners[action].start(goal, {})
            self.started = action
        if self.started != action:
            return "accepted"
        self.planners[action].poll({})
        return "failed" if self.planners[action].failure else "running"

    def beat(self, action: str | None, goal) -> tuple[tuple[str, int, str, str] | None, bool]:
        """One poll of the active goal (:meth:`poll`): its feedback as (action, goal id, state,
        the skill's reason when failed), None without a goal; and NoErr after it."""
        state = self.poll(action, goal)
        fb = None if state is None else (action, goal.goal_id, state,
                                         self.planners[action].failure if state == "failed" else "")
        return fb, self.no_err

    def end(self, action: str, why: str) -> None:
        """The goal ended: cancelled or replaced, the skill retreats; the ticker gone, the arm
        stops where it is (the dead-man rule)."""
        if self.started == action:
            (self.planners[action].hold if why == "ticker-gone" else self.planners[action].cancel)()
        self.started = None


def main(conf, ns: str, actions: tuple[str, ...] | None = None, strategy: str = "direct",
         instance: str | None = None, poll_every: int = 10) -> None:
    from planners.fetch.skills import SKILLS

    from .common import Inbox
    from .lockstep import Participant

    svc = Service("planner", ns, f"planner[{strategy}]")
    keys, actions, instance = svc.keys, tuple(actions or SKILLS), instance or f"{strategy}-{os.getpid()}"
    arm = FetchArm(actions, strategy, svc.log.info, poll_every)
    with svc.session(conf) as session:
        joints_sub = Inbox(session, keys.sim_joints, 64)
        dets_sub = Inbox(session, keys.detections, 64, joints_sub.event)
        cmd_pub, props_pub = session.declare_publisher(keys.sim_cmd), session.declare_publisher(keys.props("planner"))
        desk = svc.own(GoalDesk(session, keys, actions, instance, svc.rejects, svc.log,
                                on_end=lambda a, _g, why: arm.end(a, why)))
        sync = svc.own(Participant(session, keys, "sense", "planner", instance))
        svc.log.info("serving %s as %s", ", ".join(actions), instance)
        turn = _Turn(arm, desk, _Beat(desk, arm, props_pub), joints_sub, dets_sub, cmd_pub, sync, instance, svc.rejects)
        svc.spin(turn, idle=0.005, wake=joints_sub.event)
    svc.log.info("planner %s stopped", instance)


class _Beat:
    """One poll of the active goal, its feedback and ``props/planner`` (NoErr): every
    ``poll_every`` sim steps; while no sim step comes, the last feedback and NoErr again every
    0.5 wall seconds (no poll: what a skill does is decided on sim steps only)."""

    def __init__(self, desk: GoalDesk, arm: FetchArm, props_pub) -> None:
        self.desk, self.arm, self.pub = desk, arm, props_pub
        self.seq = 0
        self.next = time.monotonic()
        self.last: tuple[str, int, str, str] | None = None  # (action, goal id, state, error) of the last feedback

    def now(self) -> None:
        self.last, _ = self.arm.beat(self.desk.active, self.desk.goal)
        self.publish()

    def publish(self) -> None:
        if self.last is not None and self.desk.active == self.last[0]:
            self.desk.feedback(*self.last, t=time.time(), sim_t=self.arm.sim_t or 0.0)
        self.seq += 1
        self.pub.put(encode("props", seq=self.seq, t=time.time(), props={"NoErr": self.arm.no_err},
                            valid_at=self.arm.sim_t))
        self.desk.health.sent("props")
        self.next = time.monotonic() + 0.5

    def if_quiet(self) -> None:
        if time.monotonic() >= self.next:
            self.publish()


class _Turn:
    """One turn of the planner's loop: the newest joint state first (every goal sent before
    its step is then waiting), the goals, the detections, then the step: the command, a poll
    when due, and the lock-step ack (its command for the next step is out)."""

    def __init__(self, arm: FetchArm, desk: GoalDesk, beat: _Beat, joints, dets, cmd_pub, sync, instance: str,
                 rejects) -> None:
        self.arm, self.desk, self.beat, self.joints, self.dets = arm, desk, beat, joints, dets
        self.cmd_pub, self.sync, self.instance, self.rejects = cmd_pub, sync, instance, rejects

    def __call__(self) -> bool:
        arm, desk = self.arm, self.desk
        msg = desk.health.latest(self.joints, "joints")
        busy = desk.serve_pending()
        while (d := self.dets.try_recv()) is not None:
            desk.health.got("detections")
            if (m := self.rejects.decode("detections", d.payload, str(d.key_expr))) is not None:
                arm.detections(m)
        if msg is not None:
            cmd, due = arm.joints(msg)
            if cmd is not None:
                self.cmd_pub.put(encode("cmd", arm=[float(x) for x in cmd[0]], gripper=float(cmd[1]),
                                        source=self.instance, step=msg["step"]))
                desk.health.sent("cmd")
            if due:
                self.beat.now()
            self.sync.ack(msg["step"], msg["step"] + 1)
        self.beat.if_quiet()  # no sim steps: keep NoErr (and feedback) alive in wall time
        return busy or msg is not None


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    ap.add_argument("--actions", default="", help="comma-separated actions to serve (default: all three)")
    ap.add_argument("--strategy", choices=("direct", "gentle"), default="direct")
    ap.add_argument("--instance", help="instance name in the liveliness tokens (default STRATEGY-PID)")
    args = ap.parse_args()
    main(config_from_args(args), args.ns, tuple(filter(None, args.actions.split(","))) or None, args.strategy,
         args.instance)

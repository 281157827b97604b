"""A Fetch planner service: serves the key-door actions (all three by default) over the
planner protocol, with one arm and one of two interchangeable back ends (``--strategy
direct`` or ``gentle``, the same skills retimed 1.6× slower).

- ``<ns>/planner/<action>`` (queryable): goal ``start``/``cancel`` with a goal id; a start
  for the goal already running is acknowledged again (the ticker re-sends after a restart
  or silence); a goal is accepted at once and begins when joint state and detections
  have arrived;
- ``<ns>/planner/<action>/feedback``: goal id and state every ``poll_every`` sim steps;
- ``<ns>/props/planner``: ``NoErr`` (no skill reports an error), twice a second, with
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

from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .goals import GoalDesk
from .keys import Keys, Rejects, encode

__all__ = ["main"]

HELD_OPENING = 0.035  # finger joint (m) below which a planner that starts finds the gripper closed
RETRIES = 3  # re-plans a skill may make per goal (a goal may ask for fewer: the baseline asks for 0)


def main(conf, ns: str, actions: tuple[str, ...] | None = None, strategy: str = "direct",
         instance: str | None = None, poll_every: int = 10) -> None:
    import zenoh

    from perception.keydoor import Detection
    from planners.fetch.motion import GRIPPER_CLOSED, GRIPPER_OPEN, ArmKinematics
    from planners.fetch.planner import ArmDriver, SkillPlanner, View
    from planners.fetch.skills import SKILLS
    from sim.keydoor.layout import ARM_CLEAR

    log = setup_logging(f"planner[{strategy}]")
    zenoh.init_log_from_env_or("error")
    keys = Keys(ns)
    stop = Stop()
    rejects = Rejects(log)
    actions = tuple(actions or SKILLS)
    instance = instance or f"{strategy}-{os.getpid()}"
    kin = ArmKinematics.from_urdf()
    driver = ArmDriver(kin, ARM_CLEAR)
    errors: dict[str, str] = {}
    view = View({}, None)  # the latest detections, and the sim time of their frame
    sim_t = 0.0  # sim seconds of the latest joint state: the planners' clock
    planners = {a: SkillPlanner(a, driver, lambda: view, errors, lambda: sim_t, strategy=strategy, log=log.info)
                for a in actions}
    started = {"yes": False}  # has the active goal's planner been started (needs joints and detections)?
    last_step: int | None = None
    have_joints = have_dets = False
    seq = 0
    with zenoh.open(conf) as session:
        joints_sub = session.declare_subscriber(keys.sim_joints, zenoh.handlers.RingChannel(64))
        dets_sub = session.declare_subscriber(keys.detections, zenoh.handlers.RingChannel(1))
        cmd_pub = session.declare_publisher(keys.sim_cmd)
        props_pub = session.declare_publisher(keys.props("planner"))

        def ended(action: str, _goal, why: str) -> None:
            """Cancelled or replaced: the skill retreats; the ticker gone: the arm stops where it is."""
            if started["yes"]:
                if why == "ticker-gone":
                    planners[action].hold()
                else:
                    planners[action].cancel()
            started["yes"] = False

        desk = GoalDesk(session, keys, actions, instance, rejects, log, on_end=ended)
        log.info("serving %s as %s", ", ".join(actions), instance)

        def poll() -> None:
            nonlocal seq
            a, goal = desk.active, desk.goal
            if a is not None and not started["yes"] and have_joints and have_dets:
                r = goal.params.get("retries", RETRIES)  # re-plans per goal (the baseline asks for 0)
                planners[a].retries = r if isinstance(r, int) and not isinstance(r, bool) and 0 <= r <= 10 else RETRIES
                planners[a].start(goal, {})
                started["yes"] = True
            if a is not None and started["yes"]:
                planners[a].poll({})
                desk.feedback(a, goal.goal_id, "running", errors.get(a, ""), t=time.time(), sim_t=sim_t)
            elif a is not None:
                desk.feedback(a, goal.goal_id, "accepted", t=time.time(), sim_t=sim_t)
            seq += 1
            props_pub.put(encode("props", seq=seq, t=time.time(), props={"NoErr": not errors},
                                 valid_at=sim_t if have_joints else None))
            desk.health.sent("props")

        next_props = time.monotonic()
        try:
            while not stop:
                busy = desk.serve_pending()
                msg = desk.health.latest(dets_sub, "detections")
                if msg is not None:
                    view = View({n: Detection.from_wire(n, v) for n, v in msg["dets"].items()}, msg.get("valid_at"))
                    have_dets = True
                latest = desk.health.latest(joints_sub, "joints")
                if latest is not None:
                    busy = True
                    kin.set_state(latest["names"], latest["qpos"], latest["root"])
                    if not have_joints:  # a restart mid-action: hold where the arm is, the grip as it is
                        driver.target = kin.arm()
                        driver.gripper = GRIPPER_CLOSED if float(np.mean(kin.qpos()[-2:])) < HELD_OPENING else GRIPPER_OPEN
                        have_joints = True
                    step, sim_t = latest["step"], float(latest["t"])
                    n = 1 if last_step is None or not 0 < step - last_step <= 50 else step - last_step
                    polled = last_step is not None and step // poll_every != last_step // poll_every
                    last_step = step
                    moving = driver.busy
                    for _ in range(n):
                        arm, g = driver.next()
                    if moving or started["yes"]:
                        cmd_pub.put(encode("cmd", arm=[float(x) for x in arm], gripper=float(g), source=instance,
                                           step=step))
                        desk.health.sent("cmd")
                    if polled:
                        poll()
                        next_props = time.monotonic() + 0.5
                if time.monotonic() >= next_props:  # no sim steps: keep NoErr (and feedback) alive
                    poll()
                    next_props = time.monotonic() + 0.5
                if not busy:
                    stop.wait(0.002)
        finally:
            desk.close()
    log.info("planner %s stopped", instance)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    ap.add_argument("--actions", default="", help="comma-separated actions to serve (default: all three)")
    ap.add_argument("--strategy", choices=("direct", "gentle"), default="direct")
    ap.add_argument("--instance", help="instance name in the liveliness tokens (default STRATEGY-PID)")
    args = ap.parse_args()
    main(config_from_args(args), args.ns, tuple(filter(None, args.actions.split(","))) or None, args.strategy,
         args.instance)

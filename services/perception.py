"""The perception service: head-camera frames in (``<ns>/sim/camera/head``), the task's
propositions out (``<ns>/props/perception``) and the blocks seen (``<ns>/perception/detections``,
for the planners). A frame with the robot's arm in view is not used (perception.keydoor
holds the last valid propositions; ``valid_at`` says from when). A lock-step participant of
stage ``sense``: each frame is acknowledged once its messages are out."""

from __future__ import annotations

import argparse
import time

import numpy as np

from .common import Inbox, Service, add_config_arguments, config_from_args
from .keys import Rejects, encode

__all__ = ["FrameToProps", "main"]

KEEP_ALIVE = 0.5
"""Wall seconds without a frame after which the last propositions and detections go out again
(the same values: a process that joined since — a ticker after a reset — has something to
start from while the world waits for it, as the planner's NoErr beat does)."""


class FrameToProps:
    """The service's work without Zenoh: a decoded ``camera`` message in, the fields of the
    ``props`` and ``detections`` messages out (none before the first frame without the arm
    in view: nothing is known to say yet)."""

    def __init__(self, perception, rejects: Rejects) -> None:
        self.perception, self.rejects = perception, rejects
        self.seq = 0
        self.epoch = 0

    def take(self, msg: dict, now: float, where: str = "camera") -> dict[str, dict]:
        """``{"props": fields, "detections": fields}`` for one frame, or ``{}``; a frame that fits
        the schema but breaks the maths is counted as rejected (``where``) and gives ``{}``. A
        frame of a new scene (the sim's ``epoch`` changed: a reset) starts from nothing held."""
        if msg.get("epoch", 0) != self.epoch:
            self.epoch = msg.get("epoch", 0)
            self.perception = type(self.perception)()
        p = self.perception
        try:
            h, w = msg["height"], msg["width"]
            rgb = np.frombuffer(msg["rgb"], np.uint8).reshape(h, w, 3)
            depth = np.frombuffer(msg["depth"], "<f4").reshape(h, w)
            K = np.asarray(msg["intrinsic"], float).reshape(3, 3)
            ext = np.asarray(msg["extrinsic"], float).reshape(4, 4)
            props = p.update(rgb, depth, K, ext, float(msg["t"]), bool(msg["arm_in_view"]))
        except Exception as exc:  # noqa: BLE001 - whatever the maths raises, the process goes on
            self.rejects.add(f"{where} (unusable frame)", exc)
            return {}
        if p.valid_at is None:
            return {}  # no frame without the arm in view yet (a restart mid-action)
        self.seq += 1
        dets = {n: d.to_wire() for n, d in p.detections.items()}
        frame = {k: msg[k] for k in ("step", "epoch") if k in msg}
        return {"props": dict(seq=self.seq, t=now, props=dict(props), valid_at=p.valid_at, **frame),
                "detections": dict(seq=self.seq, t=now, dets=dets, valid_at=p.valid_at, props=dict(props), **frame)}


def main(conf, ns: str) -> None:
    from perception.keydoor import Perception

    from .lockstep import Participant

    svc = Service("perception", ns)
    frames = FrameToProps(Perception(), svc.rejects)
    with svc.session(conf, "keydoor") as session:
        sub = Inbox(session, svc.keys.camera("head"), 1)
        pubs = {"props": session.declare_publisher(svc.keys.props("perception")),
                "detections": session.declare_publisher(svc.keys.detections)}
        sync = svc.own(Participant(session, svc.keys, "sense", "perception"))
        svc.log.info("perception up")

        last: dict[str, bytes] = {}
        beat = [time.monotonic()]

        def turn() -> bool:
            if (msg := svc.health.latest(sub, "camera")) is None:
                if last and time.monotonic() - beat[0] >= KEEP_ALIVE:  # a ticker that joined late hears us
                    for kind, payload in last.items():
                        pubs[kind].put(payload)
                    beat[0] = time.monotonic()
                return False
            for kind, fields in frames.take(msg, time.time(), svc.keys.camera("head")).items():
                last[kind] = encode(kind, **fields)
                pubs[kind].put(last[kind])
                svc.health.sent(kind)
            beat[0] = time.monotonic()
            if "step" in msg:  # lock-step: this frame is answered, its props seq vouched for (services/lockstep.py)
                sync.ack(msg["step"], msg.get("next", msg["step"] + 1), frames.seq if frames.seq else None)
            return True

        svc.spin(turn, idle=0.05, wake=sub.event)
    p = frames.perception
    svc.log.info("perception stopped after %d frames (%d with the arm in view)", p.frames, p.skipped)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    args = ap.parse_args()
    main(config_from_args(args), args.ns)

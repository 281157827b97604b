"""The perception service: head-camera frames in (``<ns>/sim/camera/head``), the task's
propositions out (``<ns>/props/perception``) and the blocks seen (``<ns>/perception/detections``,
for the planners). A frame with the robot's arm in view is not used (perception.keydoor
holds the last valid propositions; ``valid_at`` says from when)."""

from __future__ import annotations

import argparse
import time

import numpy as np

from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .health import Health
from .keys import Keys, Rejects, encode

__all__ = ["main"]


def main(conf, ns: str) -> None:
    import zenoh

    from perception.keydoor import Perception

    log = setup_logging("perception")
    zenoh.init_log_from_env_or("error")
    keys = Keys(ns)
    stop = Stop()
    rejects = Rejects(log)
    perception = Perception()
    seq = 0
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(keys.camera("head"), zenoh.handlers.RingChannel(1))
        props_pub = session.declare_publisher(keys.props("perception"))
        dets_pub = session.declare_publisher(keys.detections)
        token = session.liveliness().declare_token(keys.alive("perception", "keydoor"))
        health = Health(session, keys, "perception", "keydoor", rejects)
        log.info("perception up")
        try:
            while not stop:
                s = sub.try_recv()
                if s is None:
                    stop.wait(0.005)
                    continue
                health.got("camera")
                msg = rejects.decode("camera", s.payload, str(s.key_expr))
                if msg is None:
                    continue
                h, w = msg["height"], msg["width"]
                rgb = np.frombuffer(msg["rgb"], np.uint8).reshape(h, w, 3)
                depth = np.frombuffer(msg["depth"], "<f4").reshape(h, w)
                K = np.asarray(msg["intrinsic"], float).reshape(3, 3)
                ext = np.asarray(msg["extrinsic"], float).reshape(4, 4)
                try:
                    props = perception.update(rgb, depth, K, ext, float(msg["t"]), bool(msg["arm_in_view"]))
                except Exception as exc:  # noqa: BLE001 - a frame that fits the schema but breaks the maths
                    rejects.add(f"{s.key_expr} (unusable frame)", exc)
                    continue
                if perception.valid_at is None:
                    continue  # no frame without the arm in view yet (a restart mid-action): nothing known to say
                seq += 1
                props_pub.put(encode("props", seq=seq, t=time.time(), props=dict(props), valid_at=perception.valid_at))
                dets = {n: d.to_wire() for n, d in perception.detections.items()}
                dets_pub.put(encode("detections", seq=seq, t=time.time(), dets=dets, valid_at=perception.valid_at))
                health.sent("props")
                health.sent("detections")
        finally:
            health.close()
            token.undeclare()
    log.info("perception stopped after %d frames (%d with the arm in view)", perception.frames, perception.skipped)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    args = ap.parse_args()
    main(config_from_args(args), args.ns)

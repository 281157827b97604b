"""A plain Zenoh client of the ltlfbt stack: imports only zenoh and msgpack (docs/keys.md).

Reads the propositions of every source once, then (with --disturb KIND) asks the sim to
disturb the scene, e.g. ``--disturb move-prize``.

    python deploy/examples/plain_client.py --connect tcp/127.0.0.1:7447 --disturb move-prize
"""

import argparse
import json
import time

import msgpack
import zenoh

ap = argparse.ArgumentParser()
ap.add_argument("--connect", default="tcp/127.0.0.1:7447")
ap.add_argument("--ns", default="ltlfbt/fetch")
ap.add_argument("--disturb", metavar="KIND", help="move-key|move-door|move-prize|remove-key|…|knock-key")
ap.add_argument("--timeout", type=float, default=20.0)
args = ap.parse_args()

conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
conf.insert_json5("scouting/multicast/enabled", "false")

with zenoh.open(conf) as session:
    sub = session.declare_subscriber(f"{args.ns}/props/**", zenoh.handlers.RingChannel(16))
    seen = {}
    end = time.monotonic() + args.timeout
    while time.monotonic() < end and len(seen) < 2:
        sample = sub.try_recv()
        if sample is None:
            time.sleep(0.05)
            continue
        msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        if msg.get("v") != 1:
            continue
        source = str(sample.key_expr).rsplit("/", 1)[-1]
        seen[source] = msg["props"]
        print(f"props/{source}: {msg['props']}")
    if args.disturb:
        request = msgpack.packb({"v": 1, "op": "disturb", "kind": args.disturb})
        for reply in session.get(f"{args.ns}/sim/control", payload=request, timeout=10.0):
            if reply.ok is not None:
                print("sim:", msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)["msg"])
            else:
                print("sim error:", reply.err.payload.to_string())
    raise SystemExit(0 if seen else 1)

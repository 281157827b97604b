"""A plain Zenoh client of the ltlfbt stack: imports only zenoh and msgpack (docs/keys.md).

Reads the propositions of every source once (until ``--sources`` sources have spoken or
``--timeout`` passes), then (with --disturb KIND) asks the sim to disturb the scene, e.g.
``--disturb move-prize``.

    python deploy/examples/plain_client.py --connect tcp/127.0.0.1:7447 --disturb move-prize

Under the secure profile (docs/security.md) it joins with a role's client config, which
holds the endpoint and that role's user and password: ``ops`` may read and disturb,
``observer`` only read.

    python deploy/examples/plain_client.py --config ~/.config/ltlfbt/secure/ops.json5 --disturb move-door
    LTLFBT_ZENOH_CONFIG=DIR/observer.json5 python deploy/examples/plain_client.py

Exit 0 when it heard propositions (and the sim accepted the disturbance), 1 when not or
when no session could be opened (wrong credentials, no router), 2 on an unreadable config.
"""

import argparse
import json
import os
import sys
import time

import msgpack
import zenoh

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--config", "-c", metavar="FILE", default=os.environ.get("LTLFBT_ZENOH_CONFIG"),
                help="a Zenoh client config, e.g. a secure role's DIR/ops.json5 (default $LTLFBT_ZENOH_CONFIG)")
ap.add_argument("--connect", help="router endpoint (default tcp/127.0.0.1:7447, or the config's)")
ap.add_argument("--ns", default="ltlfbt/fetch")
ap.add_argument("--disturb", metavar="KIND", help="move-key|move-door|move-prize|remove-key|…|knock-key")
ap.add_argument("--sources", type=int, default=2, metavar="N",
                help="stop reading after N proposition sources (default 2: perception and planner)")
ap.add_argument("--timeout", type=float, default=20.0)
args = ap.parse_args()

if args.config:
    try:
        conf = zenoh.Config.from_file(args.config)
    except Exception as exc:  # zenoh raises its ZError for a missing or malformed file alike
        print(f"error: cannot use the config {args.config}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
else:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
if args.connect or not args.config:
    conf.insert_json5("connect/endpoints", json.dumps([args.connect or "tcp/127.0.0.1:7447"]))

try:
    session = zenoh.open(conf)
except zenoh.ZError as exc:
    print(f"error: cannot open a session (wrong credentials, or no router?): {exc}", file=sys.stderr)
    raise SystemExit(1) from None

ok = True
with session:
    sub = session.declare_subscriber(f"{args.ns}/props/**", zenoh.handlers.RingChannel(16))
    seen = {}
    end = time.monotonic() + args.timeout
    while time.monotonic() < end and len(seen) < args.sources:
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
        replies = list(session.get(f"{args.ns}/sim/control", payload=request, timeout=10.0))
        for reply in replies:
            if reply.ok is not None:
                answer = msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
                print("sim:", answer["msg"])
                ok = ok and bool(answer.get("ok"))
            else:
                print("sim error:", reply.err.payload.to_string())
                ok = False
        if not replies:
            print("no reply from the sim (under the secure profile only the ops role may ask)", file=sys.stderr)
            ok = False
raise SystemExit(0 if seen and ok else 1)

"""The embedded Zenoh router: a Python session in ``mode: "router"`` listening on loopback
(tcp/127.0.0.1:7447 by default). Every other process of the stack is a client of it. For
several machines the same deploy/zenoh/*.json5 configs serve zenohd."""

from __future__ import annotations

import argparse

from .common import Service, add_config_arguments, make_config
from .health import Health
from .keys import DEFAULT_PORT

__all__ = ["main"]


def main(conf, ns: str) -> None:
    import zenoh

    svc = Service("router", ns)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:  # an address that does not exist here, a port in use…
        svc.log.error("cannot start the router on %s: %s", conf.get_json("listen/endpoints"), exc)
        raise SystemExit(2) from None
    with session:
        token = session.liveliness().declare_token(svc.keys.alive("router"))
        health = Health(session, svc.keys, "router", str(session.zid()), svc.rejects)
        svc.log.info("router %s up: %s", session.zid(), conf.get_json("listen/endpoints"))
        while not svc.stop.wait(1.0):
            pass
        health.close()
        token.undeclare()
    svc.log.info("router stopped")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    args = ap.parse_args()
    # The loopback default only without --config: a config file's own listen endpoints stand.
    listen = args.listen or (None if args.config else [f"tcp/127.0.0.1:{DEFAULT_PORT}"])
    main(make_config("router", args.connect, listen, args.config), args.ns)

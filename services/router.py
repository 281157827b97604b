"""The embedded Zenoh router: a Python session in ``mode: "router"`` listening on loopback
(tcp/127.0.0.1:7447 by default). Every other process of the stack is a client of it. For
several machines the same deploy/zenoh/*.json5 configs serve zenohd."""

from __future__ import annotations

import argparse

from .common import Stop, add_config_arguments, make_config, setup_logging
from .health import Health
from .keys import DEFAULT_PORT, Keys, Rejects

__all__ = ["main"]


def main(conf, ns: str) -> None:
    import zenoh

    log = setup_logging("router")
    zenoh.init_log_from_env_or("error")
    stop = Stop()
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:  # an address that does not exist here, a port in use…
        log.error("cannot start the router on %s: %s", conf.get_json("listen/endpoints"), exc)
        raise SystemExit(2) from None
    with session:
        token = session.liveliness().declare_token(Keys(ns).alive("router"))
        health = Health(session, Keys(ns), "router", str(session.zid()), Rejects(log))
        log.info("router %s up: %s", session.zid(), conf.get_json("listen/endpoints"))
        while not stop.wait(1.0):
            pass
        health.close()
        token.undeclare()
    log.info("router stopped")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    args = ap.parse_args()
    # The loopback default only without --config: a config file's own listen endpoints stand.
    listen = args.listen or (None if args.config else [f"tcp/127.0.0.1:{DEFAULT_PORT}"])
    main(make_config("router", args.connect, listen, args.config), args.ns)

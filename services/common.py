"""What every service shares: Zenoh configuration from the command line, logging, and a
SIGTERM/SIGINT flag that lets the main loop leave its ``with zenoh.open(...)`` block (an
unclosed session hangs interpreter exit).

``zenoh`` is imported inside the functions that need it, so importing this module is cheap.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import threading
from pathlib import Path
from typing import Any

from .keys import DEFAULT_NS, DEFAULT_PORT

__all__ = ["Stop", "add_config_arguments", "config_from_args", "make_config", "setup_logging"]

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"


def add_config_arguments(ap: argparse.ArgumentParser) -> None:
    """--connect/--listen/--config/--ns, as in zenoh-python's examples."""
    ap.add_argument("--config", "-c", metavar="FILE", help="a Zenoh JSON5 config file (the flags below override it)")
    ap.add_argument("--connect", "-e", action="append", metavar="ENDPOINT",
                    help=f"endpoint to connect to (default tcp/127.0.0.1:{DEFAULT_PORT}, or $LTLFBT_ZENOH_CONNECT)")
    ap.add_argument("--listen", "-l", action="append", metavar="ENDPOINT", help="endpoint to listen on")
    ap.add_argument("--ns", default=os.environ.get("LTLFBT_NS", DEFAULT_NS),
                    help=f"key-space namespace (default {DEFAULT_NS}, or $LTLFBT_NS)")


def make_config(mode: str = "client", connect: list[str] | None = None, listen: list[str] | None = None,
                file: str | None = None):
    """A zenoh.Config: loopback, multicast scouting off, explicit endpoints."""
    import zenoh

    conf = zenoh.Config.from_file(file) if file else zenoh.Config()
    if not file:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if mode == "client" and not connect:
            env = os.environ.get("LTLFBT_ZENOH_CONNECT")
            connect = env.split(",") if env else [f"tcp/127.0.0.1:{DEFAULT_PORT}"]
        if mode == "client":
            conf.insert_json5("listen/endpoints", "[]")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    return conf


def config_from_args(args: argparse.Namespace, mode: str = "client"):
    return make_config(mode, args.connect, args.listen, args.config)


def setup_logging(name: str) -> logging.Logger:
    logging.basicConfig(level=os.environ.get("LTLFBT_LOG", "INFO"),
                        format=f"%(asctime)s {name} %(levelname)s %(message)s")
    return logging.getLogger(f"ltlfbt.{name}")


class Stop:
    """Set by SIGTERM/SIGINT; ``wait(t)`` sleeps up to t seconds and says whether to stop."""

    def __init__(self) -> None:
        self.event = threading.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                signal.signal(sig, self._handler)
            except ValueError:  # not the main thread (tests calling main() in a thread)
                pass

    def _handler(self, *_: Any) -> None:
        self.event.set()

    def __bool__(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()

    def wait(self, seconds: float) -> bool:
        return self.event.wait(max(0.0, seconds))

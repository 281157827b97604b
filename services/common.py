"""What every service shares: Zenoh configuration from the command line, logging, a
SIGTERM/SIGINT flag that lets the main loop leave its ``with zenoh.open(...)`` block (an
unclosed session hangs interpreter exit), and :class:`Service`, the skeleton of every
service's ``main`` (logging, keys, stop flag, rejects; the session with its liveliness token
and health beat, closed in order; the polling loop; the ``sim/control`` answer).

A config file comes from ``--config FILE`` or, for a process started by a supervisor or
:class:`services.launch.Stack`, from ``$LTLFBT_ZENOH_CONFIG`` (one file per process: the
secure profile gives every role its own, deploy/secure/ and docs/security.md).

``zenoh`` is imported inside the functions that need it, so importing this module is cheap.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

from .health import Health
from .keys import DEFAULT_NS, DEFAULT_PORT, Keys, Rejects, encode

__all__ = ["CONFIG_ENV", "ConfigError", "Inbox", "Service", "Stop", "add_config_arguments", "config_from_args", "make_config",
           "open_when_up", "setup_logging"]

T = TypeVar("T")

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
RETRY = "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}"
"""Clients' reconnection back-off (zenoh ``connect/retry``), also in deploy/zenoh/client.json5."""
CONFIG_ENV = "LTLFBT_ZENOH_CONFIG"
"""Environment variable naming a Zenoh config file for this process (when no ``--config``)."""


class ConfigError(ValueError):
    """A Zenoh config file that cannot be read or that zenoh refuses."""


def add_config_arguments(ap: argparse.ArgumentParser) -> None:
    """--connect/--listen/--config/--ns, as in zenoh-python's examples."""
    ap.add_argument("--config", "-c", metavar="FILE",
                    help=f"a Zenoh JSON5 config file (default ${CONFIG_ENV}; the flags below override it)")
    ap.add_argument("--connect", "-e", action="append", metavar="ENDPOINT",
                    help=f"endpoint to connect to (default tcp/127.0.0.1:{DEFAULT_PORT}, or $LTLFBT_ZENOH_CONNECT)")
    ap.add_argument("--listen", "-l", action="append", metavar="ENDPOINT", help="endpoint to listen on")
    ap.add_argument("--ns", default=os.environ.get("LTLFBT_NS", DEFAULT_NS),
                    help=f"key-space namespace (default {DEFAULT_NS}, or $LTLFBT_NS)")


def make_config(mode: str = "client", connect: list[str] | None = None, listen: list[str] | None = None,
                file: str | None = None):
    """A zenoh.Config: loopback, multicast scouting off, explicit endpoints; or ``file``
    (else ``$LTLFBT_ZENOH_CONFIG``) as written, with only explicit ``connect``/``listen`` on top.
    :class:`ConfigError` when the file cannot be used."""
    import zenoh

    file = file or os.environ.get(CONFIG_ENV) or None
    conf = _load(file) if file else zenoh.Config()
    if not file:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if mode == "client" and not connect:
            env = os.environ.get("LTLFBT_ZENOH_CONNECT")
            connect = env.split(",") if env else [f"tcp/127.0.0.1:{DEFAULT_PORT}"]
        if mode == "client":
            conf.insert_json5("listen/endpoints", "[]")
            # After a lost router, try again soon: the default back-off reaches 4 s between
            # attempts, so a router that supervisord restarts in 1 s cost clients up to 8 s.
            conf.insert_json5("connect/retry", RETRY)
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    return conf


def _load(file: str):
    """``zenoh.Config.from_file`` with a clear error; warns when others may read the file
    (a client config of the secure profile holds a password)."""
    import zenoh

    path = Path(file)
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise ConfigError(f"Zenoh config {file}: {exc.strerror or exc}") from None
    try:
        conf = zenoh.Config.from_file(str(path))
    except Exception as exc:  # noqa: BLE001 - zenoh raises its ZError for every kind of bad file
        raise ConfigError(f"Zenoh config {file}: {exc}") from None
    if mode & 0o077 and conf.get_json("transport/auth/usrpwd/password") not in ("null", ""):
        logging.getLogger("ltlfbt.config").warning("%s holds a password but others may read it (mode %o): chmod 600",
                                                   file, mode & 0o777)
    return conf


def config_from_args(args: argparse.Namespace, mode: str = "client"):
    """The config from the command line; a bad config file exits with the reason (status 2)."""
    try:
        return make_config(mode, args.connect, args.listen, args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def setup_logging(name: str) -> logging.Logger:
    logging.basicConfig(level=os.environ.get("LTLFBT_LOG", "INFO"),
                        format=f"%(asctime)s {name} %(levelname)s %(message)s")
    return logging.getLogger(f"ltlfbt.{name}")


def open_when_up(conf: Callable[[], Any], deadline: float | None, say: Callable[[str], Any] = lambda _m: None,
                 every: float = 0.5):
    """A Zenoh session once the router listens (a client cannot open before that), tried every
    ``every`` seconds until ``deadline`` (``time.monotonic``; None: no limit); ``say`` is told
    once that it waits. None on time-out or Ctrl-C."""
    import time

    import zenoh

    said = False
    while True:
        try:
            return zenoh.open(conf())
        except zenoh.ZError as exc:
            if not said:
                say(f"waiting for the router ({str(exc).split('!')[0]})…\n")
                said = True
        if deadline is not None and time.monotonic() >= deadline:
            return None
        try:
            time.sleep(every)
        except KeyboardInterrupt:
            return None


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


class Inbox:
    """A subscriber whose samples wait in a ring of ``size`` (the newest kept) and set
    :attr:`event` as they arrive: ``try_recv`` as a Zenoh channel's, and a loop can sleep on
    the event instead of polling (``Service.spin(…, wake=inbox.event)``)."""

    def __init__(self, session, key: str, size: int = 64, event: threading.Event | None = None) -> None:
        from collections import deque

        self.items: deque = deque(maxlen=size)
        self.event = event or threading.Event()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        self.items.append(sample)
        self.event.set()

    def try_recv(self):
        try:
            return self.items.popleft()
        except IndexError:
            return None

    def undeclare(self) -> None:
        self.sub.undeclare()


class Service:
    """The skeleton of a service's ``main``, written once.

    ``Service(name, ns)`` sets up logging (``label``, default ``name``) and Zenoh's own log
    level, and holds the process's :class:`~services.keys.Keys`, :class:`Stop` and
    :class:`~services.keys.Rejects`. ``with svc.session(conf, instance) as session:`` opens
    the session and, given an ``instance``, declares ``<ns>/@alive/<name>/<instance>`` and
    starts :attr:`health`; however the block is left, what :meth:`own` was given is closed,
    then both end, before the session closes. :meth:`spin` is the polling loop and
    :meth:`serve_control` the sims' answer to ``<ns>/sim/control``.
    """

    def __init__(self, name: str, ns: str, label: str | None = None) -> None:
        import zenoh

        self.name = name
        self.log = setup_logging(label or name)
        zenoh.init_log_from_env_or("error")
        self.keys, self.stop, self.rejects = Keys(ns), Stop(), Rejects(self.log)
        self._health: Health | None = None
        self._owned: list[Any] = []

    @property
    def health(self) -> Health:
        """This process's health beat (inside ``session(conf, instance)`` only)."""
        if self._health is None:
            raise RuntimeError(f"{self.name}: no health beat outside session(conf, instance)")
        return self._health

    def own(self, thing: T) -> T:
        """``thing`` (anything with ``close()``: a goal desk, an env) is closed when the session
        block is left, last owned first, before the health beat and the token end."""
        self._owned.append(thing)
        return thing

    @contextmanager
    def session(self, conf, instance: str | None = None) -> Iterator[Any]:
        """The Zenoh session; with ``instance``, this process's liveliness token and health beat too."""
        import zenoh

        with zenoh.open(conf) as session:
            token = session.liveliness().declare_token(self.keys.alive(self.name, instance)) if instance else None
            self._health = Health(session, self.keys, self.name, instance, self.rejects) if instance else None
            try:
                yield session
            finally:
                while self._owned:
                    self._owned.pop().close()
                if self._health is not None:
                    self._health.close()
                    self._health = None
                if token is not None:
                    token.undeclare()

    def spin(self, turn: Callable[[], bool], idle: float = 0.002, wake: threading.Event | None = None) -> None:
        """Call ``turn`` until stopped; after a turn that found nothing to do (returned False),
        sleep ``idle`` seconds (woken early by a stop, or by ``wake``: an :class:`Inbox`'s
        arrivals, so that a lock-stepped service answers a step at once without busy polling)."""
        while not self.stop:
            if not turn():
                if wake is None:
                    self.stop.wait(idle)
                else:
                    wake.wait(idle)
                    wake.clear()

    def serve_control(self, query, control: Callable[[dict], tuple[bool, str]], events: list[str]) -> None:
        """Answer one ``<ns>/sim/control`` query with ``control(request)`` → (ok, what happened)
        and the last 20 ``events``; a malformed request is answered ``ok: false`` and counted."""
        if self._health is not None:
            self._health.got("control")
        with query:
            msg = self.rejects.decode("control", query.payload if query.payload is not None else b"",
                                      f"query on {query.key_expr}")
            ok, text = control(msg) if msg is not None else (False, "malformed control request")
            if ok:
                self.log.info("control: %s", text)
            query.reply(self.keys.sim_control, encode("control_reply", ok=ok, msg=text, events=events[-20:]))

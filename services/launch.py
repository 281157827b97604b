"""Start stack processes with subprocess (tests, benchmarks; deploy/up uses supervisord).

Each process is ``python -m services.<name> …`` with ``LTLFBT_ZENOH_CONNECT`` pointing at
the router's port, its output in ``<logdir>/<label>.log``; :meth:`Stack.close` ends every
process it started (SIGTERM, then SIGKILL) — use it as a context manager; inside the
``with``, a SIGTERM to the owner (``kill PID``, a supervisor) leaves through ``close`` too,
instead of ending the owner at once and leaving its processes running.

``Stack(endpoint=…)`` puts the router on another endpoint (a Unix socket:
``unixsock-stream/PATH``); ``start(…, env={…})`` adds variables for one process, e.g.
``LTLFBT_ZENOH_CONFIG`` with the role's config of the secure profile (docs/security.md).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path

__all__ = ["Stack", "free_port"]

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _leave_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)  # unwinds through Stack.__exit__, which ends the processes


class Stack:
    def __init__(self, logdir: Path, port: int | None = None, ns: str | None = None,
                 endpoint: str | None = None) -> None:
        self.logdir = Path(logdir)
        self.logdir.mkdir(parents=True, exist_ok=True)
        self.port = port or free_port()
        self.endpoint = endpoint or f"tcp/127.0.0.1:{self.port}"
        self.ns = ns or f"ltlfbt/test{self.port}"
        self.procs: dict[str, subprocess.Popen] = {}
        self._sigterm: object = None  # the SIGTERM handler the with-block replaced
        self.env = {**os.environ, "LTLFBT_ZENOH_CONNECT": self.endpoint, "LTLFBT_NS": self.ns,
                    "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}

    def start(self, label: str, module: str, *args: str, env: Mapping[str, str] | None = None) -> subprocess.Popen:
        """Start ``python -m services.<module> args…`` as ``label``; ``env`` adds to this process's environment."""
        log = (self.logdir / f"{label}.log").open("ab")
        cmd = [sys.executable, "-m", f"services.{module}", *args]
        if module == "router":
            cmd += ["--listen", self.endpoint]
        p = subprocess.Popen(cmd, cwd=ROOT, env={**self.env, **(env or {})}, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        self.procs[label] = p
        return p

    def log(self, label: str) -> str:
        path = self.logdir / f"{label}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def start_keydoor(self, seed: int = 1, speed: str = "1", planner: str = "p1", timeout: float = 300.0,
                      free_run: bool = False) -> None:
        """Router, sim (``--seed``, ``--speed``, lock-step unless ``free_run``), perception and
        one Fetch planner (instance ``planner``), each waited for; RuntimeError with the log of
        one that did not come up."""
        self.start("router", "router")
        if not self.wait_log("router", "up:", 30):
            raise RuntimeError("the router did not come up:\n" + self.log("router")[-2000:])
        self.start("sim", "sim", "--seed", str(seed), "--speed", speed, *(("--free-run",) if free_run else ()))
        self.start("perception", "perception")
        self.start("planner", "planner", "--instance", planner)
        for label, text in (("sim", "steps/s"), ("perception", "perception up"), ("planner", "serving")):
            if not self.wait_log(label, text, timeout):
                raise RuntimeError(f"the {label} service did not come up:\n" + self.log(label)[-3000:])
        if not self.heard(f"{self.ns}/props/perception", timeout):  # the first frame rendered and seen
            raise RuntimeError("perception said nothing:\n" + self.log("sim")[-2000:] + self.log("perception")[-2000:])

    def heard(self, key: str, timeout: float) -> bool:
        """Whether something is put on ``key`` within ``timeout`` seconds (a client session of its own)."""
        import zenoh

        from .common import make_config

        got = threading.Event()
        with zenoh.open(make_config("client", [self.endpoint])) as s:
            sub = s.declare_subscriber(key, lambda _sample: got.set())
            ok = got.wait(timeout)
            sub.undeclare()
        return ok

    def wait_log(self, label: str, text: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.log(label):
                return True
            p = self.procs.get(label)
            if p is not None and p.poll() is not None:
                return text in self.log(label)
            time.sleep(0.2)
        return False

    def kill(self, label: str, sig: int = signal.SIGKILL) -> None:
        p = self.procs.get(label)
        if p is not None and p.poll() is None:
            p.send_signal(sig)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)

    def alive(self, label: str) -> bool:
        p = self.procs.get(label)
        return p is not None and p.poll() is None

    def close(self) -> None:
        for p in reversed(list(self.procs.values())):
            if p.poll() is None:
                p.terminate()
        end = time.monotonic() + 10
        for p in self.procs.values():
            try:
                p.wait(max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)

    def __enter__(self) -> Stack:
        self._sigterm = None
        if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            self._sigterm = signal.signal(signal.SIGTERM, _leave_on_sigterm)
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.close()
        finally:
            if self._sigterm is not None:
                signal.signal(signal.SIGTERM, self._sigterm)

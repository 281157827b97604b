"""The stack a study runs on: router, sim, perception and planner started once, one Zenoh
session, the sim's control requests."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path


class StudyStack:
    """Router, sim, perception and planner (services/launch.py Stack) and one Zenoh session."""

    SERVICES = ("router", "sim", "perception", "planner")

    def __init__(self, logdir: Path, seed: int, speed: float | None, log: Callable[[str], None],
                 free_run: bool = False) -> None:
        self.logdir, self.seed, self.speed, self.log, self.free_run = logdir, seed, speed, log, free_run
        self.stack = None
        self.session = None
        self.starts = 0

    def start(self) -> None:
        import zenoh

        from services.common import make_config
        from services.keys import Keys
        from services.launch import Stack

        self.close()
        self.starts += 1
        st = Stack(self.logdir / f"stack{self.starts}")
        self.stack = st
        t0 = time.monotonic()
        st.start("router", "router")
        if not st.wait_log("router", "up:", 30):
            raise RuntimeError("the router did not come up:\n" + st.log("router")[-2000:])
        st.start("sim", "sim", "--seed", str(self.seed), "--speed", "max" if self.speed is None else f"{self.speed:g}",
                 *(("--free-run",) if self.free_run else ()))
        st.start("perception", "perception")
        st.start("planner", "planner", "--instance", "study")
        for label, text, timeout in (("sim", "steps/s", 300), ("perception", "perception up", 120),
                                     ("planner", "serving", 180)):
            if not st.wait_log(label, text, timeout):
                raise RuntimeError(f"the {label} service did not come up:\n" + st.log(label)[-3000:])
        self.keys = Keys(st.ns)
        self.session = zenoh.open(make_config("client", [st.endpoint]))
        self.status_sub = self.session.declare_subscriber(self.keys.bt_status, zenoh.handlers.FifoChannel(1024))
        self.state_sub = self.session.declare_subscriber(self.keys.sim_state, zenoh.handlers.RingChannel(4))
        self.props_sub = self.session.declare_subscriber(self.keys.props("perception"), zenoh.handlers.RingChannel(8))
        from services.common import Inbox

        self.go = Inbox(self.session, self.keys.sim_sync, 64)  # lock-step: the observers' turn of each step
        self.log(f"stack up in {time.monotonic() - t0:.0f} s (router {st.endpoint}, namespace {st.ns})")

    def healthy(self) -> bool:
        return self.stack is not None and all(self.stack.alive(s) for s in self.SERVICES)

    def ensure(self) -> None:
        """Start the stack, or start it again when one of its services has died."""
        if self.stack is not None and not self.healthy():
            dead = [s for s in self.SERVICES if not self.stack.alive(s)]
            self.log(f"restarting the stack: {', '.join(dead)} died (logs in {self.stack.logdir})")
        if not self.healthy():
            self.start()

    def control(self, timeout: float = 30.0, **req) -> dict:
        """One ``<ns>/sim/control`` request; the sim's reply (``ok`` false when nobody answered)."""
        from services.keys import BadMessage, decode, encode

        payload = encode("control", **req)
        for reply in self.session.get(self.keys.sim_control, payload=payload, timeout=timeout):
            try:
                return decode("control_reply", reply.ok.payload)
            except (BadMessage, AttributeError) as exc:
                return {"ok": False, "msg": f"bad reply: {exc}"}
        return {"ok": False, "msg": "no reply from the sim"}

    def latest_state(self) -> dict | None:
        from services.keys import BadMessage, decode

        last = None
        while (s := self.state_sub.try_recv()) is not None:
            try:
                last = decode("state", s.payload)
            except BadMessage:
                pass
        return last

    def reset(self, seed: int, expect: Sequence[str] = (), timeout: float = 60.0) -> None:
        """Reset the scene. In lock-step the sim then holds its step 0 until a participant of each
        of ``expect`` (the trial's process, the watcher) has joined: their first step is the new
        scene's first, nothing to wait for here. Free-running, wait until perception has used a
        frame of the new scene."""
        from services.keys import BadMessage, decode

        rep = self.control(op="reset", seed=seed, **({} if self.free_run else {"expect": list(expect)}))
        if not rep.get("ok"):
            raise RuntimeError(f"sim reset failed: {rep.get('msg')}")
        self.latest_state()  # drop frames from before the reset
        while self.go.try_recv() is not None:
            pass
        if not self.free_run:
            return
        epoch = int(rep["msg"].split("(epoch ")[1].split(",")[0].split(")")[0]) if "(epoch " in rep["msg"] else None
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            while (p := self.props_sub.try_recv()) is not None:
                try:
                    msg = decode("props", p.payload)
                except BadMessage:
                    continue
                if msg.get("epoch") == epoch and msg.get("valid_at") is not None:
                    return
            time.sleep(0.05)
        self.log(f"warning: perception has not seen the reset scene (seed {seed}) within {timeout:.0f} s")

    def drain_status(self) -> None:
        while self.status_sub.try_recv() is not None:
            pass

    def close(self) -> None:
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001 - closing a session whose router is gone
                pass
            self.session = None
        if self.stack is not None:
            self.stack.close()

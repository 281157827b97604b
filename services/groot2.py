"""The Groot2 monitor protocol for a running mission: what BehaviorTree.CPP's
``Groot2Publisher`` serves, fed from the ticker's ``<ns>/bt/status`` and ``<ns>/bt/trace``,
so that Groot2 or ``btview`` attach to an ltlfbt mission as to a BT.CPP robot.

ZeroMQ REP on PORT (and a PUB on PORT+1, where BT.CPP announces breakpoints; this monitor
never stops the tree, so it stays silent). Requests are multipart; the first frame is the
6-byte header (protocol 2, request type, request id), every reply starts with that header
and the 16-byte tree UUID:

* ``T`` full tree: the BehaviorTree.CPP export of the mission (bt_engine.export.btcpp) with
  a ``_uid`` on every element, numbered as BT.CPP numbers the nodes of that file;
* ``S`` statuses: 3 bytes per element (uint16 UID little-endian, status byte: 0 IDLE,
  1 RUNNING, 2 SUCCESS, 3 FAILURE, 10+s IDLE after s). An ltlfbt node's status is shown on
  the element that stands for it and on the elements that only wrap it, an action's
  RUNNING also on its action node, the tree's on the top element; the export's checks and
  scripts stay IDLE (:func:`status_codes`);
* ``B`` blackboard: MessagePack ``{tree ID: {proposition: bool, "_t": tick}}``, the state
  of the last tick (``Action_X`` entries included, as in the trace);
* ``D`` hooks: ``[]``; ``A``/``X`` (remove/disable all hooks): done, there are none;
  ``r``/``t`` recording and transitions as BT.CPP (timestamps in µs since ``start``);
* ``I``/``R``/``U`` (breakpoints, node substitution): an error reply — read-only monitor.

Import-light: zmq and zenoh are imported when used.
"""

from __future__ import annotations

import argparse
import logging
import os
import struct
import threading
import time
import xml.etree.ElementTree as ET
from collections import deque
from typing import Any

from bt_engine.export.btcpp import STATUS_CODES, BtcppExport, to_btcpp
from bt_engine.tree import BehaviorTree

__all__ = ["Groot2Server", "attach", "main", "status_codes", "tree_xml"]

PROTOCOL = 2
_HEADER = struct.Struct("<BBI")
_IDLE_AFTER = 10  # BT.CPP: a node reset to IDLE shows 10 + its previous status

log = logging.getLogger("ltlfbt.groot2")


def tree_xml(export: BtcppExport) -> str:
    """The export as Groot2Publisher hands it out: ``_uid`` on every node, ``_fullpath`` on the tree."""
    root = ET.fromstring(export.xml)
    for bt_el in root.iter("BehaviorTree"):
        bt_el.set("_fullpath", "")
        for uid, el in enumerate(bt_el.iter()):
            if uid:
                el.set("_uid", str(uid))
    return ET.tostring(root, encoding="unicode")


def status_codes(export: BtcppExport, msg: dict) -> dict[int, int]:
    """UID → status byte (0–3) that a ``bt/status`` message gives the export's elements:
    each ltlfbt node's status on its element and on the elements that only wrap it, RUNNING
    on a running action's action node (and its wrappers) while the mission runs, the tree's
    status on the top element; the export's checks and scripts are absent: IDLE."""
    statuses: dict[str, str] = msg.get("statuses") or {}
    tree_st = STATUS_CODES.get(str(msg.get("status", "IDLE")), 0)
    out = {uid: STATUS_CODES.get(statuses.get(nid, "IDLE"), 0) for nid, uid in export.uids.items()}
    for nid, uid in export.drive_uids.items():
        out[uid] = 1 if statuses.get(nid) == "RUNNING" and tree_st == 1 else 0
    out[export.root_uid] = tree_st
    for uid, shows in export.wrappers.items():  # a wrapper shows the node it wraps
        if shows[0].startswith("α"):
            out[uid] = 1 if any(out[export.drive_uids[a[1:]]] for a in shows) else 0
        else:
            out[uid] = out[export.uids[shows[0]]] if shows[0] else tree_st
    return out


class Groot2Server:
    """Serves one mission's tree, statuses and propositions on ``port`` (a thread).

    :meth:`update_status` and :meth:`update_state` take the ticker's ``bt/status`` and
    ``bt/trace`` messages; the server thread answers from what they left.
    """

    def __init__(self, tree: BehaviorTree, port: int, host: str = "*") -> None:
        import zmq

        self.export = to_btcpp(tree)
        self.xml = tree_xml(self.export).encode("utf-8")
        self.uuid = os.urandom(16)
        n = self.export.elements
        self._status = bytearray(3 * n)
        for uid in range(1, n + 1):
            struct.pack_into("<HB", self._status, 3 * (uid - 1), uid, 0)
        self._last = [0] * (n + 1)  # last non-IDLE status per UID
        self._board: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._recording: float | None = None
        self._transitions: deque[tuple[int, int, int]] = deque(maxlen=1000)
        self.ticks_seen = 0
        self.subscribers: list[Any] = []
        """Zenoh subscribers feeding this server (:func:`attach`), undeclared by :meth:`close`."""
        self._ctx = zmq.Context()
        self._rep = self._ctx.socket(zmq.REP)
        self._rep.setsockopt(zmq.LINGER, 0)
        self._pub = self._ctx.socket(zmq.PUB)
        self._pub.setsockopt(zmq.LINGER, 0)
        try:
            self._rep.bind(f"tcp://{host}:{port}")
            self._pub.bind(f"tcp://{host}:{port + 1}")
        except zmq.ZMQError:
            self._ctx.destroy(linger=0)
            raise
        self.port = port
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="groot2", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ feeding

    def update_status(self, msg: dict) -> None:
        """Take one ``bt/status`` message: ltlfbt node id → status name, and the tree's status."""
        now = time.monotonic()
        codes = status_codes(self.export, msg)
        with self._lock:
            for uid, st in codes.items():
                self._set(uid, st, now)
            self.ticks_seen += 1

    def update_state(self, step: dict, tick: int | None = None) -> None:
        """Take one ``bt/trace`` step (the propositions of a tick) for the blackboard."""
        board = {k: bool(v) for k, v in step.items() if isinstance(v, (bool, int))}
        if tick is not None:
            board["_t"] = int(tick)
        with self._lock:
            self._board = board

    def _set(self, uid: int, st: int, now: float) -> None:
        off = 3 * (uid - 1) + 2
        old = self._status[off]
        if st == 0:
            st = _IDLE_AFTER + self._last[uid] if self._last[uid] else (old if old >= _IDLE_AFTER else 0)
        else:
            self._last[uid] = st
        if st != old:
            self._status[off] = st
            if self._recording is not None:
                self._transitions.append((int((now - self._recording) * 1e6), uid, st % _IDLE_AFTER if st >= _IDLE_AFTER else st))

    # ------------------------------------------------------------ serving

    def _serve(self) -> None:
        import zmq

        poller = zmq.Poller()
        poller.register(self._rep, zmq.POLLIN)
        while not self._stop.is_set():
            try:
                if not poller.poll(100):
                    continue
                frames = self._rep.recv_multipart()
            except zmq.ZMQError:
                if self._stop.is_set():
                    return
                raise
            self._rep.send_multipart(self._reply(frames))

    def _reply(self, frames: list[bytes]) -> list[bytes]:
        """The reply frames for one request (BT.CPP's serverLoop, read-only)."""
        import msgpack

        if not frames or len(frames[0]) != _HEADER.size:
            return [b"error", b"wrong request header"]
        _proto, kind, rid = _HEADER.unpack(frames[0])
        head = _HEADER.pack(PROTOCOL, kind, rid) + self.uuid
        req = chr(kind)
        with self._lock:
            if req == "T":
                return [head, self.xml]
            if req == "S":
                return [head, bytes(self._status)]
            if req == "B":
                if len(frames) != 2:
                    return [b"error", b"must be 2 parts message"]
                return [head, msgpack.packb({self.export.tree_id: dict(self._board)}, use_bin_type=True)]
            if req == "D":
                return [head, b"[]"]
            if req in ("A", "X"):
                return [head]
            if req == "r":
                if len(frames) != 2:
                    return [b"error", b"must be 2 parts message"]
                if frames[1] == b"start":
                    self._recording = time.monotonic()
                    self._transitions.clear()
                    return [head, str(int(time.time() * 1e6)).encode()]
                self._recording = None
                return [head]
            if req == "t":
                out = bytearray()
                for us, uid, st in self._transitions:
                    out += us.to_bytes(6, "little") + struct.pack("<HB", uid, st)
                self._transitions.clear()
                return [head, bytes(out)]
        if req in ("I", "R", "U"):
            return [b"error", b"ltlfbt's Groot2 monitor is read-only: no breakpoints or node substitution"]
        return [b"error", b"Request not recognized"]

    def close(self) -> None:
        """Stop serving and release the ports."""
        for sub in self.subscribers:
            sub.undeclare()
        self.subscribers = []
        self._stop.set()
        self._thread.join(timeout=2)
        self._ctx.destroy(linger=0)

    def __enter__(self) -> Groot2Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def attach(session: Any, keys: Any, server: Groot2Server, rejects: Any) -> list[Any]:
    """Feed ``server`` from ``<ns>/bt/status`` and ``<ns>/bt/trace`` (Zenoh callbacks, so a
    status reaches the monitor as soon as it arrives); returns the subscribers."""

    def on_status(sample: Any) -> None:
        msg = rejects.decode("status", sample.payload, str(sample.key_expr))
        if msg:
            server.update_status(msg)

    def on_trace(sample: Any) -> None:
        msg = rejects.decode("trace", sample.payload, str(sample.key_expr))
        if msg:
            server.update_state(msg.get("step") or {}, msg.get("tick"))

    server.subscribers += [session.declare_subscriber(keys.bt_status, on_status),
                           session.declare_subscriber(keys.bt_trace, on_trace)]
    return server.subscribers


def main(conf: Any, ns: str, port: int, mission: str, construction: str = "sound") -> int:
    """Serve the Groot2 protocol for ``mission`` (the ticker's mission file) until stopped."""
    from bt_engine import compile_mission, load_mission

    from .common import Service

    svc = Service("groot2", ns)
    tree = compile_mission(load_mission(mission), construction)  # type: ignore[arg-type]
    with Groot2Server(tree, port) as server, svc.session(conf) as session:
        attach(session, svc.keys, server, svc.rejects)
        svc.log.info("Groot2 protocol for %s on tcp port %d (and %d)", tree.mission.name, port, port + 1)
        while not svc.stop.wait(1.0):
            pass
    return 0


if __name__ == "__main__":
    from .common import add_config_arguments, config_from_args

    ap = argparse.ArgumentParser(description="Serve the Groot2 monitor protocol for a running ltlfbt mission.")
    add_config_arguments(ap)
    ap.add_argument("--port", type=int, default=1667, help="REP port (PUB on PORT+1); default 1667 as BT.CPP")
    ap.add_argument("--mission", required=True, help="the mission file the ticker runs")
    from bt_engine.mission import CONSTRUCTIONS

    ap.add_argument("--construction", choices=CONSTRUCTIONS, default="sound")
    a = ap.parse_args()
    raise SystemExit(main(config_from_args(a), a.ns, a.port, a.mission, a.construction))

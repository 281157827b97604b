"""The Zenoh key space of the stack and the msgpack schema of every message on it.

Everything a service puts on the wire goes through :func:`encode`; everything it takes off
goes through :func:`decode`, which validates the payload against its schema and raises
:class:`BadMessage` when it does not fit. :class:`Rejects` counts bad messages per source
and logs the first one of each source, so a flood of garbage costs one log line.

Every payload is a msgpack map with ``v`` (the schema version, :data:`VERSION`). A message
whose ``v`` differs is rejected: a peer speaking another version is a deployment error, not
something to guess around. docs/keys.md is the human-readable copy of this module.

Import-light on purpose: msgpack only (no zenoh), so tests and plain tools can use it.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Mapping
from typing import Any

import msgpack

__all__ = [
    "BadMessage", "DEFAULT_NS", "DEFAULT_PORT", "Keys", "Rejects", "SCHEMAS", "VERSION", "decode", "encode",
]

VERSION = 1
DEFAULT_NS = "ltlfbt/fetch"
DEFAULT_PORT = 7447
log = logging.getLogger("ltlfbt.keys")


class Keys:
    """Key expressions under one namespace ``<ns>`` (``ltlfbt/<robot>``)."""

    def __init__(self, ns: str = DEFAULT_NS) -> None:
        self.ns = ns.rstrip("/")

    def camera(self, name: str = "head") -> str:
        return f"{self.ns}/sim/camera/{name}"

    @property
    def sim_clock(self) -> str:
        return f"{self.ns}/sim/clock"

    @property
    def sim_joints(self) -> str:
        return f"{self.ns}/sim/joints"

    @property
    def sim_state(self) -> str:
        return f"{self.ns}/sim/state"

    @property
    def sim_cmd(self) -> str:
        return f"{self.ns}/sim/cmd"

    @property
    def sim_move(self) -> str:
        return f"{self.ns}/sim/move"

    @property
    def sim_control(self) -> str:
        return f"{self.ns}/sim/control"

    @property
    def sim_sync(self) -> str:
        return f"{self.ns}/sim/sync"

    def sync_ack(self, who: str = "**") -> str:
        """A lock-step participant's acks: ``<ns>/sync/ack/<stage>/<name>/<instance>``."""
        return f"{self.ns}/sync/ack/{who}"

    def sync_token(self, who: str = "**") -> str:
        """A lock-step participant's liveliness token: ``<ns>/@sync/<stage>/<name>/<instance>``."""
        return f"{self.ns}/@sync/{who}"

    @property
    def sync_stall(self) -> str:
        return f"{self.ns}/sync/stall"

    def props(self, source: str) -> str:
        return f"{self.ns}/props/{source}"

    @property
    def props_all(self) -> str:
        return f"{self.ns}/props/**"

    @property
    def detections(self) -> str:
        return f"{self.ns}/perception/detections"

    def planner(self, action: str) -> str:
        return f"{self.ns}/planner/{action}"

    def feedback(self, action: str) -> str:
        return f"{self.ns}/planner/{action}/feedback"

    @property
    def bt_status(self) -> str:
        return f"{self.ns}/bt/status"

    @property
    def bt_trace(self) -> str:
        return f"{self.ns}/bt/trace"

    @property
    def bt_result(self) -> str:
        return f"{self.ns}/bt/result"

    def health(self, service: str, instance: str) -> str:
        return f"{self.ns}/health/{service}/{instance}"

    @property
    def health_all(self) -> str:
        return f"{self.ns}/health/**"

    def alive(self, service: str, *names: str) -> str:
        return "/".join([f"{self.ns}/@alive/{service}", *names])

    def alive_planners(self, action: str) -> str:
        """Every planner instance's token for ``action``: ``<ns>/@alive/planner/<action>/<instance>``."""
        return f"{self.ns}/@alive/planner/{action}/**"

    def source_of(self, key: str) -> str:
        """``<ns>/props/<source>`` → ``<source>`` (the rest of the key after ``props/``)."""
        prefix = f"{self.ns}/props/"
        return key[len(prefix):] if key.startswith(prefix) else key


# ---- schemas: field -> (accepted types, required). Numbers: int is accepted for float.

_NUM = (int, float)
_OPT = False
_REQ = True

SCHEMAS: dict[str, dict[str, tuple[tuple[type, ...], bool]]] = {
    # sim -> perception: one head-camera image
    "camera": {
        "seq": ((int,), _REQ), "t": (_NUM, _REQ), "width": ((int,), _REQ), "height": ((int,), _REQ),
        "rgb": ((bytes,), _REQ), "depth": ((bytes,), _REQ), "intrinsic": ((list,), _REQ),
        "extrinsic": ((list,), _REQ), "arm_in_view": ((bool,), _REQ),
        "step": ((int,), _OPT), "next": ((int,), _OPT), "epoch": ((int,), _OPT),
    },
    # sim -> everyone: the simulation clock, every control step (services/clock.py)
    "clock": {"step": ((int,), _REQ), "t": (_NUM, _REQ), "speed": (_NUM + (type(None),), _OPT),
              "hz": (_NUM, _OPT), "epoch": ((int,), _OPT), "lockstep": ((bool,), _OPT), "seqs": ((dict,), _OPT)},
    # sim -> planners: joint state after each control step
    "joints": {
        "step": ((int,), _REQ), "t": (_NUM, _REQ), "names": ((list,), _REQ), "qpos": ((list,), _REQ),
        "root": ((list,), _REQ), "epoch": ((int,), _OPT),
    },
    # sim -> tests/scoring: ground truth (the BT never reads it)
    "state": {"step": ((int,), _REQ), "t": (_NUM, _REQ), "blocks": ((dict,), _REQ), "predicates": ((dict,), _REQ)},
    # planners -> sim: absolute arm joint targets and the gripper command
    "cmd": {"arm": ((list,), _REQ), "gripper": (_NUM, _REQ), "source": ((str,), _OPT), "step": ((int,), _OPT)},
    # grid-world planners -> grid-world sim: one move for the state of sim step ``step``
    "move": {"action": ((str,), _REQ), "step": ((int,), _REQ), "source": ((str,), _OPT)},
    # anyone -> sim: the control queryable's request and reply
    "control": {"op": ((str,), _REQ), "seed": ((int,), _OPT), "kind": ((str,), _OPT), "start": ((str,), _OPT),
                "hold": ((int,), _OPT), "expect": ((list,), _OPT)},
    "control_reply": {"ok": ((bool,), _REQ), "msg": ((str,), _REQ), "events": ((list,), _OPT)},
    # perception / planners -> ticker: propositions of one source
    # (``step``, ``epoch``: the camera frame they come from, when they come from one)
    "props": {"seq": ((int,), _REQ), "t": (_NUM, _REQ), "props": ((dict,), _REQ), "valid_at": (_NUM + (type(None),), _OPT),
              "step": ((int,), _OPT), "epoch": ((int,), _OPT)},
    # perception -> planners: the blocks seen in the last usable frame
    "detections": {"seq": ((int,), _REQ), "t": (_NUM, _REQ), "dets": ((dict,), _REQ),
                   "valid_at": (_NUM + (type(None),), _OPT), "step": ((int,), _OPT), "epoch": ((int,), _OPT),
                   "props": ((dict,), _OPT)},
    # ticker -> planner: the planner queryable's request and reply
    "goal": {
        "op": ((str,), _REQ), "goal_id": ((int,), _REQ), "action": ((str,), _REQ), "task": ((str,), _OPT),
        "postcondition": ((str,), _OPT), "params": ((dict,), _OPT), "sent": (_NUM, _OPT),
    },
    "goal_reply": {"accepted": ((bool,), _REQ), "goal_id": ((int,), _REQ), "planner": ((str,), _REQ), "msg": ((str,), _OPT)},
    # planner -> ticker: progress of one goal
    "feedback": {
        "goal_id": ((int,), _REQ), "state": ((str,), _REQ), "planner": ((str,), _REQ), "progress": (_NUM, _OPT),
        "error": ((str,), _OPT), "t": (_NUM, _OPT), "sim_t": (_NUM, _OPT),
    },
    # ticker -> observers
    "status": {
        "tick": ((int,), _REQ), "t": (_NUM, _REQ), "status": ((str,), _REQ), "statuses": ((dict,), _REQ),
        "stale": ((list,), _REQ), "running": ((list,), _REQ), "mission": ((str,), _OPT),
        "planners": ((dict,), _OPT), "rejected": ((dict,), _OPT), "sim_t": (_NUM + (type(None),), _OPT),
        "construction": ((str,), _OPT), "notes": ((dict,), _OPT),
    },
    "trace": {"tick": ((int,), _REQ), "step": ((dict,), _REQ), "sim_t": (_NUM + (type(None),), _OPT)},
    "result": {
        "outcome": ((str,), _REQ), "trace_satisfies": ((bool, type(None)), _REQ), "ticks": ((int,), _REQ),
        "mission": ((str,), _REQ), "t": (_NUM, _OPT), "sim_time": (_NUM + (type(None),), _OPT),
        "wall_time": (_NUM, _OPT),
    },
    # lock-step (services/lockstep.py): participant -> sim, sim -> observe participants, sim -> anyone
    "sync_ack": {"step": ((int,), _REQ), "next": ((int,), _REQ), "seq": ((int,), _OPT)},
    "sync": {"step": ((int,), _REQ), "t": (_NUM, _REQ), "stage": ((str,), _REQ)},
    "sync_stall": {"step": ((int,), _REQ), "who": ((list,), _REQ), "waited": (_NUM, _REQ)},
    # every service -> observers, once a second: counters since start (services/health.py)
    "health": {
        "service": ((str,), _REQ), "instance": ((str,), _REQ), "pid": ((int,), _REQ), "t": (_NUM, _REQ),
        "uptime": (_NUM, _REQ), "cpu": (_NUM, _REQ), "rss_max": ((int,), _REQ), "rx": ((dict,), _REQ),
        "tx": ((dict,), _REQ), "rejected": ((dict,), _REQ),
    },
}

FEEDBACK_STATES = ("accepted", "running", "done", "failed", "cancelled")


class BadMessage(ValueError):
    """A payload that is not msgpack, not a map, of another schema version, or off schema."""


def encode(kind: str, /, **fields: Any) -> bytes:
    """A msgpack map of ``fields`` plus ``v``; validated first (a bug here must not reach the wire).

    ``kind`` is positional-only, so a message may have a field named ``kind`` of its own
    (``encode("control", op="disturb", kind="move-key")``)."""
    msg = {"v": VERSION, **fields}
    _validate(kind, msg)
    return msgpack.packb(msg, use_bin_type=True)


def decode(kind: str, payload: bytes | bytearray | memoryview | Any) -> dict[str, Any]:
    """The validated map of a ``kind`` message; :class:`BadMessage` otherwise."""
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        try:
            payload = payload.to_bytes()  # zenoh.ZBytes
        except AttributeError:
            raise BadMessage(f"{kind}: payload of type {type(payload).__name__}") from None
    try:
        msg = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types (ExtraData, FormatError, ValueError…)
        raise BadMessage(f"{kind}: not msgpack ({type(exc).__name__})") from None
    if not isinstance(msg, dict):
        raise BadMessage(f"{kind}: not a map but {type(msg).__name__}")
    _validate(kind, msg)
    return msg


def _validate(kind: str, msg: Mapping[str, Any]) -> None:
    schema = SCHEMAS[kind]
    v = msg.get("v")
    if v != VERSION or isinstance(v, bool):
        raise BadMessage(f"{kind}: schema version {v!r}, expected {VERSION}")
    for name, (types, required) in schema.items():
        if name not in msg:
            if required:
                raise BadMessage(f"{kind}: missing {name!r}")
            continue
        val = msg[name]
        if isinstance(val, bool) and bool not in types:  # bool is an int in Python: not here
            raise BadMessage(f"{kind}: {name!r} must be {'/'.join(t.__name__ for t in types)}, got bool")
        if not isinstance(val, types):
            raise BadMessage(f"{kind}: {name!r} must be {'/'.join(t.__name__ for t in types)}, got {type(val).__name__}")
        if isinstance(val, float) and not math.isfinite(val):
            raise BadMessage(f"{kind}: {name!r} is not finite")
    _CHECKS.get(kind, lambda m: None)(msg)


def _numbers(kind: str, name: str, xs: Any, n: int | None = None) -> None:
    if not isinstance(xs, list) or (n is not None and len(xs) != n):
        raise BadMessage(f"{kind}: {name!r} must be a list of {n if n is not None else 'some'} numbers")
    for x in xs:
        if isinstance(x, bool) or not isinstance(x, _NUM) or not math.isfinite(x):
            raise BadMessage(f"{kind}: {name!r} holds a non-number")


def _bool_map(kind: str, name: str, d: Any) -> None:
    for k, val in d.items():
        if not isinstance(k, str) or not isinstance(val, bool):
            raise BadMessage(f"{kind}: {name!r} must map names to booleans")


def _check_camera(m: Mapping[str, Any]) -> None:
    w, h = m["width"], m["height"]
    if not (0 < w <= 4096 and 0 < h <= 4096):
        raise BadMessage("camera: bad image size")
    if len(m["rgb"]) != w * h * 3 or len(m["depth"]) != w * h * 4:
        raise BadMessage("camera: rgb must be w*h*3 bytes and depth w*h float32")
    _numbers("camera", "intrinsic", m["intrinsic"], 9)
    _numbers("camera", "extrinsic", m["extrinsic"], 16)


def _check_joints(m: Mapping[str, Any]) -> None:
    _numbers("joints", "qpos", m["qpos"], len(m["names"]))
    _numbers("joints", "root", m["root"], 7)
    if not all(isinstance(n, str) for n in m["names"]):
        raise BadMessage("joints: names must be strings")


def _check_cmd(m: Mapping[str, Any]) -> None:
    _numbers("cmd", "arm", m["arm"], 7)


# The vocabularies of ``move`` and ``status`` are the grid world's and bt_engine's own,
# imported with the first such message: importing this module stays msgpack-only.


def _check_move(m: Mapping[str, Any]) -> None:
    from sim.gridworld import ACTIONS

    if m["action"] not in ACTIONS:
        raise BadMessage(f"move: action {m['action']!r} is not one of {', '.join(ACTIONS)}")


def _check_control(m: Mapping[str, Any]) -> None:
    if m["op"] not in ("reset", "disturb", "state"):
        raise BadMessage(f"control: op {m['op']!r} is not reset, disturb or state")
    if m["op"] == "disturb" and not isinstance(m.get("kind"), str):
        raise BadMessage("control: disturb needs kind")


def _check_props(m: Mapping[str, Any]) -> None:
    _bool_map("props", "props", m["props"])


def _check_dets(m: Mapping[str, Any]) -> None:
    for name, d in m["dets"].items():
        if not isinstance(name, str) or not isinstance(d, dict):
            raise BadMessage("detections: dets must map names to maps")
        for f in ("x", "y", "top"):
            v = d.get(f)
            if isinstance(v, bool) or not isinstance(v, _NUM) or not math.isfinite(v):
                raise BadMessage(f"detections: {name}.{f} must be a number")
    if "props" in m:
        _bool_map("detections", "props", m["props"])


def _check_goal(m: Mapping[str, Any]) -> None:
    if m["op"] not in ("start", "cancel"):
        raise BadMessage(f"goal: op {m['op']!r} is not start or cancel")


def _check_feedback(m: Mapping[str, Any]) -> None:
    if m["state"] not in FEEDBACK_STATES:
        raise BadMessage(f"feedback: state {m['state']!r} is not one of {', '.join(FEEDBACK_STATES)}")


def _check_status(m: Mapping[str, Any]) -> None:
    from bt_engine.mission import CONSTRUCTIONS
    from bt_engine.status import STATUS_VALUES

    if m["status"] not in STATUS_VALUES:
        raise BadMessage(f"status: {m['status']!r} is not a status")
    for k, v in m["statuses"].items():
        if not isinstance(k, str) or v not in STATUS_VALUES:
            raise BadMessage("status: statuses must map node ids to statuses")
    if m.get("construction", "sound") not in CONSTRUCTIONS:
        raise BadMessage(f"status: construction {m['construction']!r} is not one of {', '.join(CONSTRUCTIONS)}")
    for k, v in m.get("notes", {}).items():
        if not isinstance(k, str) or not isinstance(v, str):
            raise BadMessage("status: notes must map node ids to text")


def _check_trace(m: Mapping[str, Any]) -> None:
    _bool_map("trace", "step", m["step"])


def _check_health(m: Mapping[str, Any]) -> None:
    for name in ("rx", "tx", "rejected"):
        for k, n in m[name].items():
            if not isinstance(k, str) or isinstance(n, bool) or not isinstance(n, int):
                raise BadMessage(f"health: {name!r} must map names to counts")


_CHECKS = {
    "camera": _check_camera, "joints": _check_joints, "cmd": _check_cmd, "move": _check_move, "control": _check_control,
    "props": _check_props, "detections": _check_dets, "goal": _check_goal, "feedback": _check_feedback,
    "status": _check_status, "trace": _check_trace, "health": _check_health,
}


class Rejects:
    """Counts malformed messages per source (a key, a replying peer…); logs the first of each."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.counts: dict[str, int] = {}
        self._log = logger or log
        self._lock = threading.Lock()

    def add(self, source: str, err: Exception | str) -> None:
        with self._lock:
            n = self.counts.get(source, 0) + 1
            self.counts[source] = n
        if n == 1:
            self._log.warning("dropped a malformed message from %s: %s (further ones from it are only counted)",
                              source, err)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def decode(self, kind: str, payload: Any, source: str) -> dict[str, Any] | None:
        """:func:`decode`, or None (counted and logged once) when the message is malformed."""
        try:
            return decode(kind, payload)
        except BadMessage as exc:
            self.add(source, exc)
            return None

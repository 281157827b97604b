"""Malformed payloads for every key a service subscribes to or serves (bounded, loopback).

:func:`payloads` yields, for one schema kind, random bytes, a valid message cut short at a
random byte, valid msgpack of the wrong shape (a list, another kind's message, another
schema version) and the valid message with one field given a value of the wrong type.
:func:`flood` puts them on every subscribed key and sends them as queries to every
queryable, at most ``per_key`` each, and returns how many it sent where. Subscribers that
keep only the newest messages (Zenoh ring channels) drop older ones uncounted by design, so
the keys are flooded in turn, not one after another.
"""

from __future__ import annotations

import random
from collections.abc import Iterator

import msgpack

from services.keys import SCHEMAS, VERSION, Keys, decode, encode

ACTIONS_KD = ("Action_KeyStacked", "Action_KeyDoorPassive", "Action_PrizePassive")
ACTIONS_GRID = ("Action_Cheese", "Action_Home")

_SAMPLE_FIELDS = {
    "camera": dict(seq=1, t=0.0, width=2, height=1, rgb=b"\x00" * 6, depth=b"\x00" * 8, intrinsic=[1.0] * 9,
                   extrinsic=[0.0] * 16, arm_in_view=False),
    "joints": dict(step=1, t=0.0, names=["a"], qpos=[0.0], root=[0.0] * 7),
    "cmd": dict(arm=[0.0] * 7, gripper=1.0),
    "move": dict(action="up", step=1),
    "control": dict(op="state"),
    "props": dict(seq=1, t=0.0, props={"NoErr": True}),
    "detections": dict(seq=1, t=0.0, dets={"key": {"x": 0.0, "y": 0.0, "top": 0.0}}),
    "goal": dict(op="start", goal_id=1, action="Action_X"),
    "feedback": dict(goal_id=1, state="running", planner="x"),
}
_WRONG = [None, "text", -1, 1.5, True, [1, "x"], {"k": []}, b"\xff", 2**40]


def sample(kind: str) -> dict:
    """A valid message of ``kind`` (decoded form)."""
    return decode(kind, encode(kind, **_SAMPLE_FIELDS[kind]))


def payloads(kind: str, rng: random.Random, n: int) -> Iterator[bytes]:
    """``n`` malformed payloads for a ``kind`` receiver."""
    good = sample(kind)
    packed = msgpack.packb(good, use_bin_type=True)
    others = [k for k in _SAMPLE_FIELDS if k != kind]
    for i in range(n):
        r = i % 6
        if r == 0:
            yield bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64)))
        elif r == 1:
            yield packed[: rng.randint(0, len(packed) - 1)]
        elif r == 2:
            yield msgpack.packb(rng.choice([[1, 2, 3], "string", 7, None, {1: 2}]))
        elif r == 3:
            yield msgpack.packb({**good, "v": VERSION + rng.randint(1, 9)}, use_bin_type=True)
        elif r == 4:
            yield _invalid(kind, sample(rng.choice(others)))
        else:
            yield _invalid(kind, {**good, rng.choice(sorted(SCHEMAS[kind])): rng.choice(_WRONG)})


def _invalid(kind: str, msg: dict) -> bytes:
    """``msg`` packed, or a never-valid msgpack byte should ``msg`` happen to fit ``kind``."""
    packed = msgpack.packb(msg, use_bin_type=True)
    try:
        decode(kind, packed)
    except ValueError:
        return packed
    return b"\xc1"


def targets(keys: Keys, world: str) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """(subscribed keys, queryable keys) of a ``keydoor`` or ``grid`` stack, each with its schema kind."""
    actions = ACTIONS_KD if world == "keydoor" else ACTIONS_GRID
    subs = [(keys.props("perception"), "props"), (keys.props("planner"), "props"), (keys.props("sim"), "props"),
            (keys.props("intruder"), "props")] + [(keys.feedback(a), "feedback") for a in actions]
    if world == "keydoor":
        subs += [(keys.sim_cmd, "cmd"), (keys.camera("head"), "camera"), (keys.sim_joints, "joints"),
                 (keys.detections, "detections")]
    else:
        subs += [(keys.sim_move, "move")]
    queries = [(keys.sim_control, "control")] + [(keys.planner(a), "goal") for a in actions]
    return subs, queries


def flood(session, keys: Keys, world: str, per_key: int = 60, seed: int = 0) -> dict[str, int]:
    """Put/send malformed payloads; returns {key: sent}. Queries wait for their reply (≤ 2 s)."""
    rng = random.Random(seed)
    subs, queries = targets(keys, world)
    sent: dict[str, int] = {}
    # Round-robin over the keys: a subscriber's ring buffer keeps the newest messages only
    # (bounded memory under a flood), so each key's junk must arrive among the others'.
    streams = [(key, payloads(kind, rng, per_key)) for key, kind in subs]
    for _ in range(per_key):
        for key, it in streams:
            session.put(key, next(it))
            sent[key] = sent.get(key, 0) + 1
    for key, kind in queries:
        for p in payloads(kind, rng, per_key // 4):
            list(session.get(key, payload=p, timeout=2.0))
            sent[key] = sent.get(key, 0) + 1
    return sent


class HealthWatch:
    """The latest ``<ns>/health/<service>/<instance>`` message of every process."""

    def __init__(self, session, keys: Keys) -> None:
        self.latest: dict[str, dict] = {}
        self._sub = session.declare_subscriber(keys.health_all, self._on)

    def _on(self, sample) -> None:
        try:
            m = decode("health", sample.payload)
        except ValueError:
            return
        self.latest[f"{m['service']}/{m['instance']}"] = m

    def rejected(self, service: str) -> dict[str, int]:
        """Drops per source of every process of ``service`` (summed over instances)."""
        out: dict[str, int] = {}
        for name, m in self.latest.items():
            if name.split("/", 1)[0] == service:
                for src, n in m["rejected"].items():
                    out[src] = out.get(src, 0) + n
        return out

    def close(self) -> None:
        self._sub.undeclare()


def dropped_on(rejected: dict[str, int], key: str) -> int:
    """Drops counted for sources naming ``key`` (a subscribed key, or a query on it)."""
    return sum(n for src, n in rejected.items() if key in src)

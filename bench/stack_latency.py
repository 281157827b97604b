"""Reaction latency of the stack over loopback, beside a raw Zenoh ping-pong in the same run.

Stack path: a proposition change put on ``<ns>/props/bench`` → the router → the ticker
process (``--react``: it ticks as soon as propositions arrive) → its RemotePlanner's goal
``start`` or ``cancel`` query → the router → a fake planner's queryable here. The mission
is one task whose guard ``g`` is toggled: g true starts the action (a goal), g false fails
the task (δF resets it, θ is huge) and halts the action (a cancel). Times are taken with
the system-wide monotonic clock in this process (put and arrival both happen here).

Raw path: a put here → the router → an echo client process → the router → a subscriber here.

    python -m bench.stack_latency [--quick] [-n 300]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

MISSION = """
name = "bench"
formula = "F psi_a"
theta = 1000000
time_limit = 100000000
t_task_max = 100000000
[tasks.psi_a]
formula = "∨ (∧ g a) (∧ (∧ g true) (U true (∧ Action_a g)))"
"""

ECHO = """
import sys, zenoh, json
conf = zenoh.Config(); conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]])); conf.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(conf) as s:
    pub = s.declare_publisher("bench/pong")
    sub = s.declare_subscriber("bench/ping", lambda sample: pub.put(sample.payload))
    print("ready", flush=True)
    sys.stdin.read()
"""


def _pct(xs: list[float]) -> dict:
    a = np.asarray(xs) * 1000.0
    return {"n": len(xs), "p50_ms": round(float(np.percentile(a, 50)), 3), "p99_ms": round(float(np.percentile(a, 99)), 3),
            "max_ms": round(float(a.max()), 3)}


def measure(props_session, planner_session, ns: str, n: int, start_ticker=None, ping_session=None) -> dict:
    """The stack path (proposition put on ``props_session`` → ticker → goal/cancel arriving at
    the fake planner on ``planner_session``) and the raw ping-pong (from ``ping_session``,
    default ``planner_session``, to an echo client on the ticker's router); ``n`` samples each.

    The ticker runs :data:`MISSION` with ``--react --wait-for bench``: ``start_ticker()`` starts
    it once the fake planner is declared (None: it is already running). Both sessions may be
    one (one host) or reach different routers (bench/multihost_latency.py); times come from
    this process's monotonic clock.
    """
    from services.keys import Keys, decode, encode

    keys = Keys(ns)
    arrivals: list[tuple[str, float]] = []
    got = threading.Event()

    def on_goal(query) -> None:
        t = time.monotonic()
        with query:
            msg = decode("goal", query.payload)
            arrivals.append((msg["op"], t))
            query.reply(query.key_expr, encode("goal_reply", accepted=True, goal_id=msg["goal_id"], planner="bench"))
        got.set()

    q = planner_session.declare_queryable(keys.planner("Action_a"), on_goal)
    tok = planner_session.liveliness().declare_token(keys.alive("planner", "Action_a", "bench"))
    pub = props_session.declare_publisher(keys.props("bench"))
    seq = 0

    def put(g: bool) -> float:
        nonlocal seq
        seq += 1
        payload = encode("props", seq=seq, t=time.time(), props={"g": g, "a": False})
        t = time.monotonic()
        pub.put(payload)
        return t

    put(False)
    if start_ticker is not None:
        start_ticker()
    time.sleep(4.0)  # the ticker starts and hears the source
    put(False)
    stack_lat, misses = _toggles(n, put, arrivals, got)
    raw = _ping_pong(ping_session or planner_session, n)
    tok.undeclare()
    q.undeclare()
    pub.undeclare()
    both = stack_lat["start"] + stack_lat["cancel"]
    return {"stack_reaction": _pct(both), "stack_start": _pct(stack_lat["start"]),
            "stack_cancel": _pct(stack_lat["cancel"]), "raw_ping_pong_rtt": _pct(raw), "missed": misses}


def _toggles(n: int, put: Callable[[bool], float], arrivals: list[tuple[str, float]],
             got: threading.Event) -> tuple[dict[str, list[float]], int]:
    """``2 n`` toggles of ``g``, each timed until its goal start or cancel reaches the fake planner:
    the latencies by op, and how many got none within 2 s."""
    stack_lat: dict[str, list[float]] = {"start": [], "cancel": []}
    g = False
    misses = 0
    rng = np.random.default_rng(0)
    for _ in range(2 * n):
        g = not g
        got.clear()
        before = len(arrivals)
        t0 = put(g)
        want = "start" if g else "cancel"
        end = time.monotonic() + 2.0
        hit = None
        while time.monotonic() < end and hit is None:
            got.wait(0.05)
            got.clear()
            hit = next((t for op, t in arrivals[before:] if op == want), None)
        if hit is None:
            misses += 1
        else:
            stack_lat[want].append(hit - t0)
        time.sleep(float(rng.uniform(0.02, 0.05)))
    return stack_lat, misses


def _ping_pong(ps: Any, n: int) -> list[float]:
    """``2 n`` raw ping-pong round trips from session ``ps`` through the same routers (to the echo client)."""
    pongs: list[float] = []
    pong = threading.Event()
    sub = ps.declare_subscriber("bench/pong", lambda _s: (pongs.append(time.monotonic()), pong.set()))
    ping = ps.declare_publisher("bench/ping")
    time.sleep(0.5)
    raw: list[float] = []
    for i in range(n * 2):
        pong.clear()
        t0 = time.monotonic()
        ping.put(b"x" * 64)
        if pong.wait(2.0):
            raw.append(pongs[-1] - t0)
        time.sleep(0.005)
    sub.undeclare()
    return raw


ROWS = (("stack_reaction", "prop change → goal/cancel at planner"), ("stack_start", "  … goal start"),
        ("stack_cancel", "  … cancel"), ("raw_ping_pong_rtt", "raw zenoh ping-pong (round trip)"))


def single_host(n: int) -> dict:
    """:func:`measure` on one machine: router, ticker and echo client on loopback."""
    import zenoh

    from services.common import make_config
    from services.launch import Stack

    tmp = Path(tempfile.mkdtemp(prefix="ltlfbt-bench-"))
    (tmp / "bench.toml").write_text(MISSION, encoding="utf-8")
    with Stack(tmp / "logs") as st:
        st.start("router", "router")
        if not st.wait_log("router", "up:", 20):
            raise SystemExit("router did not start:\n" + st.log("router"))
        echo = subprocess.Popen([sys.executable, "-c", ECHO, st.endpoint], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                text=True)
        try:
            echo.stdout.readline()
            with zenoh.open(make_config("client", [st.endpoint])) as s:
                return measure(s, s, st.ns, n, start_ticker=lambda: st.start(
                    "ticker", "ticker", str(tmp / "bench.toml"), "--react", "--period", "0.5", "--wait-for", "bench",
                    "--stale", "bench=60"))
        finally:
            echo.stdin.close()
            echo.wait(10)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-n", type=int, default=300, help="samples per path (default 300)")
    ap.add_argument("--quick", action="store_true", help="40 samples per path")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args(argv)
    n = 40 if args.quick else args.n
    res = single_host(n)
    print("path                                      n     p50 ms   p99 ms   max ms")
    for name, label in ROWS:
        r = res[name]
        print(f"{label:40s} {r['n']:4d} {r['p50_ms']:9.3f} {r['p99_ms']:8.3f} {r['max_ms']:8.3f}")
    if res["missed"]:
        print(f"({res['missed']} proposition changes got no goal/cancel within 2 s)")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

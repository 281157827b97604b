"""How soon a Groot2-protocol client sees a tick's statuses (target: within 100 ms).

The one-task mission of bench/stack_latency.py runs on a loopback stack (router, ticker
with ``--react``, a planner queryable here that accepts every goal) with
``ltlfbt watch --groot2 PORT`` beside it; btview's Groot2 client polls STATUS every
millisecond. The guard ``g`` is toggled (the action starts, then the task fails and δF
resets it); for every tick whose statuses differ from the tick before, the latency is from
the ticker publishing that tick's ``bt/status`` (its ``t``, wall clock, same machine) to
the first poll that shows it.

    python -m bench.groot2_latency [--quick] [-n 200]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from .stack_latency import MISSION, _pct


def run(n: int) -> dict:
    """``n`` toggles of ``g``; the latencies of the status changes they caused."""
    from bt_engine import compile_mission
    from bt_engine.export import to_btcpp
    from services.launch import free_port

    tmp = Path(tempfile.mkdtemp(prefix="ltlfbt-bench-"))
    mission = tmp / "bench.toml"
    mission.write_text(MISSION, encoding="utf-8")
    ex = to_btcpp(compile_mission(str(mission)))
    port = free_port()
    msgs: list[dict] = []
    snaps: list[tuple[float, dict[int, int]]] = []
    _toggle(n, tmp, mission, port, msgs, snaps)
    return _latencies(ex, msgs, snaps)


def _toggle(n: int, tmp: Path, mission: Path, port: int, msgs: list[dict],
            snaps: list[tuple[float, dict[int, int]]]) -> None:
    """The loopback stack with ``watch --groot2 PORT`` beside it and a Groot2 client polling it;
    ``n`` toggles of ``g``: the ticker's status messages go to ``msgs``, the client's changes to ``snaps``."""
    import zenoh
    from btview.client import Groot2Client

    from services.common import make_config
    from services.keys import Keys, Rejects, decode, encode
    from services.launch import Stack

    rejects = Rejects()
    with Stack(tmp / "logs") as st:
        st.start("router", "router")
        if not st.wait_log("router", "up:", 20):
            raise SystemExit("router did not start:\n" + st.log("router"))
        keys = Keys(st.ns)
        with zenoh.open(make_config("client", [st.endpoint])) as s:
            def on_goal(query) -> None:
                with query:
                    msg = decode("goal", query.payload)
                    query.reply(query.key_expr, encode("goal_reply", accepted=True, goal_id=msg["goal_id"], planner="bench"))

            q = s.declare_queryable(keys.planner("Action_a"), on_goal)
            tok = s.liveliness().declare_token(keys.alive("planner", "Action_a", "bench"))
            sub = s.declare_subscriber(keys.bt_status, lambda smp: msgs.append(rejects.decode("status", smp.payload, "")))
            pub = s.declare_publisher(keys.props("bench"))
            seq = [0]

            def put(g: bool) -> None:
                seq[0] += 1
                pub.put(encode("props", seq=seq[0], t=time.time(), props={"g": g, "a": False}))

            put(False)
            watch = subprocess.Popen([sys.executable, "-m", "ltlfbt", "watch", "--connect", st.endpoint, "--ns", st.ns,
                                      "--groot2", str(port), "--mission", str(mission)], env=st.env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            st.start("ticker", "ticker", str(mission), "--react", "--period", "0.5", "--wait-for", "bench",
                     "--stale", "bench=60")
            client = Groot2Client(port=port, timeout_ms=500)
            stop = threading.Event()
            poller = threading.Thread(target=_poll, args=(client, snaps, stop), daemon=True)
            try:
                end = time.monotonic() + 30
                while not msgs and time.monotonic() < end:
                    put(False)
                    time.sleep(0.2)
                poller.start()
                time.sleep(1.0)
                g = False
                for _ in range(n):
                    g = not g
                    put(g)
                    time.sleep(0.15)
            finally:
                stop.set()
                poller.join(5)
                client.close()
                watch.terminate()
                watch.wait(10)
                for d in (sub, pub, tok, q):
                    d.undeclare()


def _poll(client: Any, snaps: list[tuple[float, dict[int, int]]], stop: threading.Event) -> None:
    """Poll the Groot2 server every millisecond until ``stop``; keep each change of the statuses
    with the wall time it was seen."""
    while not stop.is_set():
        try:
            r = client.poll()
        except Exception:
            time.sleep(0.01)
            continue
        snap = {u: (0 if v.raw >= 10 else v.raw) for u, v in r.statuses.items()}
        if not snaps or snaps[-1][1] != snap:
            snaps.append((time.time(), snap))
        time.sleep(0.001)


def _latencies(ex: Any, msgs: list[dict], snaps: list[tuple[float, dict[int, int]]]) -> dict:
    """For every tick whose statuses differ from the tick before: from its ``bt/status`` to the
    first poll that shows it (the first change is left out: it predates the poller)."""
    from services.groot2 import status_codes

    lat: list[float] = []
    missed = 0
    prev = None
    for m in [m for m in msgs if m]:
        want = status_codes(ex, m)
        if want == prev:
            continue
        prev = want
        seen = next((t for t, snap in snaps if t >= m["t"] - 0.001 and all(snap.get(u) == v for u, v in want.items())), None)
        if seen is None:
            missed += 1
        else:
            lat.append(max(0.0, seen - m["t"]))
    lat = lat[1:]  # the first change predates the poller
    return {"latency": _pct(lat), "missed": missed}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-n", type=int, default=200, help="toggles of the guard (default 200)")
    ap.add_argument("--quick", action="store_true", help="30 toggles")
    args = ap.parse_args(argv)
    res = run(30 if args.quick else args.n)
    r = res["latency"]
    print("ticker publishes a tick → a Groot2 client (btview, 1 ms polls) shows it")
    print(f"  n {r['n']}  p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms  max {r['max_ms']:.2f} ms"
          f"  (changes never seen: {res['missed']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

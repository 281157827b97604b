"""The Groot2 monitor protocol (services/groot2.py), checked with btview's Groot2 client:
the tree it serves is the BehaviorTree.CPP export with the UIDs BT.CPP itself gives that
file (compared with behaviortreepy's own Groot2Publisher); statuses and blackboard come
from the ticker's messages; and, against a real running stack (router, grid-world sim,
planner, ticker, ``ltlfbt watch --groot2``: separate processes over Zenoh), the client
fetches the export and its polled statuses follow the mission tick by tick.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET

import behaviortreepy as btpy
import pytest
import zmq
from btview.client import Groot2Client
from btview.protocol.groot2 import ProtocolError, RequestHeader, RequestType

import bt_engine as bt
from bt_engine.soundness import knock_key_states
from services.groot2 import Groot2Server, status_codes, tree_xml
from services.launch import Stack, free_port

from .btcpp_diff import load
from .conftest import MISSIONS, client_session

C2H = MISSIONS / "c2h.toml"
KEYDOOR = MISSIONS / "keydoor.toml"


def _nodes(xml: str) -> list[tuple[str | None, str, str | None]]:
    bt_el = ET.fromstring(xml).find("BehaviorTree")
    assert bt_el is not None
    return [(el.get("_uid"), el.tag, el.get("name")) for el in bt_el.iter() if el.get("_uid")]


def _free_pair() -> int:
    """A port P with P+1 free too (Groot2 binds both)."""
    while True:
        p = free_port()
        try:
            with __import__("socket").socket() as s:
                s.bind(("127.0.0.1", p + 1))
            return p
        except OSError:
            continue


SERVED = [(KEYDOOR, "sound", "auto"), (KEYDOOR, "paper", "auto"), (C2H, "sound", "auto"), (KEYDOOR, "recover", "auto"),
          (C2H, "recover", "always"), (KEYDOOR, "sound", "always")]


@pytest.mark.parametrize("path,construction,monitor", SERVED, ids=[f"{p.stem}-{c}-{m}" for p, c, m in SERVED])
def test_served_tree_has_the_uids_bt_cpp_gives_it(path, construction, monitor) -> None:
    """FULLTREE: the export, each node's _uid, tag and name as BT.CPP's own Groot2Publisher
    reports them — also for recover's re-opening and a δMonitor."""
    tree = bt.compile_mission(str(path), construction, monitor)
    mine, theirs = _free_pair(), _free_pair()
    with Groot2Server(tree, mine) as server:
        cpp, _ = load(server.export)
        pub = btpy.Groot2Publisher(cpp, theirs)  # noqa: F841 - serves while it lives
        a, b = Groot2Client(port=mine), Groot2Client(port=theirs)
        try:
            ours = a.fetch_tree_xml()
            assert _nodes(ours) == _nodes(b.fetch_tree_xml())
            assert len(_nodes(ours)) == server.export.elements
            assert ours == tree_xml(server.export)
            model = a.fetch_tree()
            assert model.size == server.export.elements
        finally:
            a.close()
            b.close()


_SHORT = [{"NoErr": True, "IsKeyDoor": True, "VisibleKeyDoor": True}, {"NoErr": True, "KeyStacked": True},
          {"NoErr": False}]
FOLLOWED = [("sound", "auto", _SHORT), ("recover", "auto", knock_key_states()), ("recover", "always", knock_key_states())]


@pytest.mark.parametrize("construction,monitor,states", FOLLOWED, ids=["sound", "recover-knocked-key", "recover-monitored"])
def test_statuses_and_blackboard_follow_the_messages(construction, monitor, states) -> None:
    """STATUS: every ltlfbt node's status on its UID (IDLE after X as 10+X); BLACKBOARD: the
    last state — also through recover's re-opening (the knocked key) and under a δMonitor."""
    tree = bt.compile_mission(str(KEYDOOR), construction, monitor)
    port = _free_pair()
    with Groot2Server(tree, port) as server:
        c = Groot2Client(port=port)
        try:
            before = c.poll().statuses
            assert set(before) == set(range(1, server.export.elements + 1))
            assert all(s.raw == 0 for s in before.values())
            seen_running = False
            code = {"RUNNING": 1, "SUCCESS": 2, "FAILURE": 3}
            last: dict[str, int] = {}  # node id → its last status other than IDLE
            for k, s in enumerate(states):
                tree.tick(s)
                msg = {"statuses": tree.statuses(), "status": tree.status.value, "tick": tree.ticks}
                server.update_status(msg)
                server.update_state({**s, "Action_KeyStacked": bool(s.get("KeyStacked"))}, k)
                got = c.poll().statuses
                for n in tree.nodes:
                    raw = got[server.export.uids[n.id]].raw
                    want = bt.Status(n.status.value)
                    if want is bt.Status.IDLE:
                        assert raw == (10 + last[n.id] if n.id in last else 0)
                    else:
                        assert raw == code[want.value]
                        last[n.id] = raw
                for a in tree.actions:
                    running = a.status is bt.Status.RUNNING and tree.status is bt.Status.RUNNING
                    seen_running |= running
                    assert (got[server.export.drive_uids[a.id]].raw == 1) == running
                assert got[server.export.root_uid].raw == code[tree.status.value]
                for uid, shows in server.export.wrappers.items():  # an element that only wraps a node shows it
                    if shows[0].startswith("α"):
                        assert got[uid].raw in (0, 1, 11)
                    else:
                        shown = server.export.uids[shows[0]] if shows[0] else server.export.root_uid
                        assert got[uid].raw == got[shown].raw
                board = c.fetch_blackboard(["keydoor"])
                assert board == {"keydoor": {**{p: bool(v) for p, v in s.items()},
                                             "Action_KeyStacked": bool(s.get("KeyStacked")), "_t": k}}
            assert seen_running
            assert construction != "recover" or len(tree.recovery)  # the re-opening was served too
        finally:
            c.close()


def test_breakpoints_are_refused_and_bad_headers_answered() -> None:
    """A read-only monitor: hook insertion gets an error reply; a bad header gets BT.CPP's error."""
    tree = bt.compile_mission(str(C2H))
    port = _free_pair()
    with Groot2Server(tree, port):
        ctx = zmq.Context()
        s = ctx.socket(zmq.REQ)
        s.setsockopt(zmq.RCVTIMEO, 2000)
        s.connect(f"tcp://127.0.0.1:{port}")
        try:
            s.send_multipart([RequestHeader.new(ord("I")).encode(), b'{"uid": 3}'])
            assert s.recv_multipart()[0] == b"error"
            s.send_multipart([b"xy"])
            assert s.recv_multipart() == [b"error", b"wrong request header"]
            h = RequestHeader.new(RequestType.FULLTREE)
            s.send_multipart([h.encode()])
            reply = s.recv_multipart()
            assert reply[0][:6] == h.encode() and len(reply[0]) == 22 and reply[1].startswith(b"<root")
        finally:
            ctx.destroy(linger=0)
    c = Groot2Client(port=port, timeout_ms=300)
    with pytest.raises(Exception):  # closed: nothing answers any more
        c.fetch_tree()
    c.close()


def test_watch_refuses_a_taken_port(tmp_path) -> None:
    """``ltlfbt watch --groot2`` on a port in use: a clear error and exit 2 once the mission is heard."""
    tree = bt.compile_mission(str(C2H))
    port = _free_pair()
    with Groot2Server(tree, port) as server, Stack(tmp_path) as st:
        st.start("router", "router")
        assert st.wait_log("router", "up:", 20), st.log("router")
        from services.keys import Keys, encode

        watch = subprocess.Popen([sys.executable, "-m", "ltlfbt", "watch", "--connect", st.endpoint, "--ns", st.ns,
                                  "--groot2", str(port), "--mission", str(C2H), "--timeout", "30"],
                                 env=st.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        with client_session(st) as session:
            msg = encode("status", tick=1, t=time.time(), status="RUNNING", statuses=tree.statuses(), stale=[],
                         running=[], mission="c2h", planners={}, rejected={})
            while watch.poll() is None:
                session.put(Keys(st.ns).bt_status, msg)
                time.sleep(0.2)
        out, err = watch.communicate()
        assert watch.returncode == 2 and f"--groot2 {port}" in err, (out, err)
        assert server.ticks_seen == 0


# ---------------------------------------------------------------- against a running stack


@pytest.mark.parametrize("construction", ["sound", "recover"])
def test_btview_follows_a_running_mission(tmp_path, construction) -> None:
    """c2h on the grid-world stack (the ticker's construction: sound, or recover, whose tree
    ``watch`` serves from the status messages): btview fetches the export and polls statuses
    that follow bt/status tick by tick."""
    from services.keys import Keys, Rejects

    tree = bt.compile_mission(str(C2H), construction)
    gport = _free_pair()
    ticks: dict[int, dict] = {}
    snaps: list[tuple[float, dict[int, int]]] = []
    with Stack(tmp_path) as st:
        st.start("router", "router")
        assert st.wait_log("router", "up:", 20), st.log("router")
        st.start("sim", "sim_grid", "--seed", "3", "--p-in", "0.95", "--rate", "4")
        st.start("planner", "planner_grid", "--kind", "pi", "--p-in", "0.95", "--instance", "pi")
        assert st.wait_log("sim", "steps/s", 20) and st.wait_log("planner", "serving", 20), st.log("sim") + st.log("planner")
        watch = subprocess.Popen([sys.executable, "-m", "ltlfbt", "watch", "--connect", st.endpoint, "--ns", st.ns,
                                  "--groot2", str(gport), "--mission", str(C2H), "--timeout", "120"],
                                 env=st.env, stdout=(tmp_path / "watch.log").open("w"), stderr=subprocess.STDOUT)
        rejects = Rejects()
        with client_session(st) as session:
            def on_status(sample) -> None:
                msg = rejects.decode("status", sample.payload, str(sample.key_expr))
                if msg:
                    ticks.setdefault(msg["tick"], msg)

            sub = session.declare_subscriber(Keys(st.ns).bt_status, on_status)
            ticker = st.start("ticker", "ticker", str(C2H), "--out", str(tmp_path / "run"), "--period", "0.3",
                              "--wait-for", "sim", "--stale", "sim=2", "--construction", construction)
            client = Groot2Client(port=gport, timeout_ms=500)
            try:
                fetched = None
                while fetched is None and ticker.poll() is None:
                    try:
                        fetched = client.fetch_tree_xml()
                    except Exception:
                        time.sleep(0.05)
                assert fetched is not None, st.log("ticker") + (tmp_path / "watch.log").read_text()
                assert fetched == tree_xml(bt.export.to_btcpp(tree))  # the tree it fetches is the export
                while ticker.poll() is None:
                    try:
                        r = client.poll()
                    except Exception:
                        break  # the mission ended and watch closed the server
                    snap = {uid: s.raw for uid, s in r.statuses.items()}
                    if not snaps or snaps[-1][1] != snap:
                        snaps.append((time.time(), snap))
                    time.sleep(0.01)
            finally:
                client.close()
                sub.undeclare()
        watch.wait(30)
        assert ticker.wait(30) in (0, 1), st.log("ticker")
    ex = bt.export.to_btcpp(tree)
    expected = [(k, status_codes(ex, ticks[k])) for k in sorted(ticks)]
    changes = [k for i, (k, want) in enumerate(expected) if i == 0 or want != expected[i - 1][1]]
    assert len(changes) >= 3, st.log("ticker")
    # Every snapshot the client saw is the status of one tick, in tick order (IDLE-after-X read as IDLE).
    order: list[int] = []
    latencies: list[float] = []
    for seen_at, snap in snaps:
        plain = {uid: (0 if raw >= 10 else raw) for uid, raw in snap.items()}
        if not any(plain.values()):
            continue  # before the first status
        later = [k for k, want in expected if (not order or k >= order[-1]) and all(plain[u] == v for u, v in want.items())]
        assert later, f"a snapshot that is no tick's status (after tick {order[-1] if order else None}): {plain}"
        order.append(later[0])
        latencies.append(seen_at - ticks[later[0]]["t"])
    assert set(order) <= set(changes) and len(set(order)) >= len(changes) // 2, (order, changes)
    # Latency is for bench/ (docs/benchmarks.md), not asserted; the first change predates the client.
    print(f"groot2: {len(set(order))} of {len(changes)} status changes seen; after the first, seen "
          f"{', '.join(f'{x * 1000:.1f}' for x in latencies[1:])} ms after the ticker published them")

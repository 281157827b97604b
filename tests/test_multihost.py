"""The stack across three hosts: Linux network namespaces joined by veth pairs
(tests/netns.py), one Zenoh router per host started with its deploy/multihost/<host>/router.json5,
every service a client of its own host's router (deploy/multihost/<host>/client.json5):

    ops (ticker) ── robot (sim, perception; the hub router) ── compute (planners)

Cutting robot–compute cuts the planners off from the sim and from the ticker; the ticker
still hears the sim. What the stack does by design, per fault (services/remote.py is the
ticker's side of the goal protocol, services/goals.py the planner's):

- **cut shorter than the feedback timeout** (1.5 s < 5 s < the 10 s Zenoh lease): no Zenoh
  session notices; TCP delivers the backlog when the link returns (``ip link set down`` at
  both ends makes sending fail locally, and Linux then retries every 0.5 s instead of
  backing off); the ticker never re-sends (one goal send) and never loses the planner's
  token. Mission: SUCCESS.
- **cut longer than the lease** (14 s): after 5 s of silence the ticker re-sends the goal
  (the query times out); at ~10 s the routers close the robot–compute session, the
  planner's tokens vanish at the ticker (RemotePlanner waits: no planner, no failure; the
  action's T_TaskMax bounds the wait) and the ticker's token vanishes at the planner
  (dead-man rule: it drops the goal). The compute router keeps reconnecting; once the link
  is back the tokens return, the ticker re-sends the same goal id and the planner takes it
  up. Mission: SUCCESS, later.
- **compute's router killed** (SIGKILL, restarted after 4 s): the robot router sees the
  session close at once: the planners' tokens vanish at the ticker at once; the planners,
  clients of the dead router, keep running and reconnect by themselves when it is back;
  the ticker re-sends. Mission: SUCCESS.
- **100 ms delay + 5 % loss** (tc netem on both links, both ends): the mission's outcome
  must not change. On a kernel without sch_netem this test is skipped with tc's error.

The grid-world missions use c2h.toml with its tick limits raised (`_c2h_net`): the paper's
50-tick limit at a 0.1 s tick period is 5 s, shorter than the faults. The key-door mission
runs across the hosts once, unchanged. Every test checks that trace.jsonl is intact: each
line parses, ``@t`` counts 0, 1, 2, … and the ticks match summary.json.

The long versions (marker ``chaos``: deselected unless ``LTLFBT_CHAOS=1``, `make chaos`) add the
key-door mission with link cuts, a cut between the feedback timeout and the lease, a
flapping link, a cut longer than (θ+1)·T_TaskMax, and the death of the hub's (robot) and
the ticker's (ops) routers — those two fail the mission by design (see each test).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from bt_engine import holds, load_mission
from bt_engine.traceio import read_trace

from .conftest import MISSIONS, ROOT
from .netns import Net, NetStack, netem_unavailable, netns_unavailable

C2H = MISSIONS / "c2h.toml"
KEYDOOR = MISSIONS / "keydoor.toml"
P_IN = "0.95"
# The long versions: deselected unless LTLFBT_CHAOS=1 (tests/conftest.py; `make chaos`).
chaos = pytest.mark.chaos


@pytest.fixture
def hosts(tmp_path):
    """Three fresh namespaces with their routers up; everything torn down afterwards."""
    why = netns_unavailable()
    if why:
        pytest.fail(f"the multi-host tests need network namespaces: {why}")
    with Net() as net, NetStack(net, tmp_path / "logs", ns="ltlfbt/mh") as st:
        st.routers()
        yield st


# ---- helpers


def _c2h_net(tmp: Path, time_limit: int = 3000, t_task_max: int = 1500) -> Path:
    """c2h.toml with other tick limits (the formula, tasks and θ unchanged)."""
    text = C2H.read_text(encoding="utf-8")
    text, n1 = re.subn(r"(?m)^time_limit = \d+", f"time_limit = {time_limit}", text)
    text, n2 = re.subn(r"(?m)^t_task_max = \d+", f"t_task_max = {t_task_max}", text)
    assert n1 == n2 == 1, "c2h.toml changed shape"
    path = tmp / "c2h-net.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _grid(st: NetStack, tmp: Path, mission: Path, seed: str = "3", *ticker_args: str) -> tuple[subprocess.Popen, Path]:
    """Grid sim on robot, policy-iteration planner on compute, observer and ticker on ops."""
    st.start_on("robot", "sim", "sim_grid", "--seed", seed, "--p-in", P_IN, "--rate", "4")
    st.start_on("compute", "planner", "planner_grid", "--kind", "pi", "--p-in", P_IN, "--instance", "pi")
    assert st.wait_log("sim", "steps/s", 30), st.log("sim")
    assert st.wait_log("planner", "serving", 30), st.log("planner")
    st.observe("ops")
    assert st.wait_log("observer", "observing", 30), st.log("observer")
    out = tmp / "run"
    p = st.start_on("ops", "ticker", "ticker", str(mission), "--out", str(out), "--period", "0.1",
                    "--wait-for", "sim", "--stale", "sim=2", *ticker_args)
    return p, out


def _mid_action(st: NetStack, action: str = "Action_Cheese", timeout: float = 60) -> None:
    """Wait until the planner has accepted a goal for ``action`` (the action is under way)."""
    assert st.wait_log("planner", f"{action}: goal", timeout), st.log("planner") + st.log("ticker")
    time.sleep(0.5)


def _finish(st: NetStack, p: subprocess.Popen, out: Path, mission: Path, timeout: float = 120) -> dict:
    """Wait for the ticker; check summary.json against the exit code and the trace (intact)."""
    try:
        rc = p.wait(timeout)
    except subprocess.TimeoutExpired:
        pytest.fail("the mission did not finish:\n" + st.log("ticker")[-3000:])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == (0 if summary["outcome"] == "SUCCESS" else 1), (rc, summary)
    _assert_trace_intact(out / "trace.jsonl", summary)
    steps = read_trace((out / "trace.jsonl").open(), "trace")
    assert summary["trace_satisfies"] == holds(load_mission(mission).formula, steps)
    return summary


def _assert_trace_intact(path: Path, summary: dict) -> None:
    """Every line parses, tick numbers are 0, 1, 2, … with no gap, one line per tick."""
    lines = path.read_text(encoding="utf-8").splitlines()
    ticks = [json.loads(line)["@t"] for line in lines]
    assert ticks == list(range(len(lines))), "tick numbers not consecutive"
    assert len(lines) == summary["ticks"]
    read_trace(path.open(), str(path))  # the trace reader takes it


def _alive_while_running(st: NetStack, action: str) -> list[int]:
    """How many planners the ticker saw for ``action`` at each tick while it was running."""
    return [s["planners"][action]["alive"] for s in st.statuses() if action in s["running"]]


def _cut(st: NetStack, seconds: float, a: str = "robot", b: str = "compute") -> None:
    """Take a–b down for ``seconds``; check that it really is down, and up again after."""
    st.net.cut(a, b)
    try:
        assert not st.net.reachable(b, a), f"{b} still reaches {a} with the link down"
        time.sleep(seconds)
    finally:
        st.net.restore(a, b)
    end = time.monotonic() + 10
    while not st.net.reachable(b, a) and time.monotonic() < end:
        time.sleep(0.1)
    assert st.net.reachable(b, a), f"{b} does not reach {a} after the link came back"


def _live(st: NetStack, *labels: str) -> None:
    for name in labels:
        assert st.alive(name), f"{name} died:\n{st.log(name)[-2000:]}"


# ---- in `make test`


def test_grid_mission_across_hosts(hosts, tmp_path):
    """c2h as published: sim on robot, planner on compute, ticker on ops — SUCCESS."""
    p, out = _grid(hosts, tmp_path, C2H)
    summary = _finish(hosts, p, out, C2H)
    assert summary["outcome"] == "SUCCESS", summary  # seeded, p_in 0.95: this run succeeds
    assert summary["trace_satisfies"] is True
    assert all(v["sends"] == 1 for v in summary["planners"].values()), summary["planners"]
    _live(hosts, "router-robot", "router-compute", "router-ops", "sim", "planner")


def test_grid_short_link_cut(hosts, tmp_path):
    """robot–compute down 1.5 s mid-action: below the 5 s feedback timeout and the 10 s
    lease, nothing notices but the mouse standing still; no re-send, no lost planner."""
    mission = _c2h_net(tmp_path)
    p, out = _grid(hosts, tmp_path, mission)
    _mid_action(hosts)
    _cut(hosts, 1.5)
    summary = _finish(hosts, p, out, mission)
    assert summary["outcome"] == "SUCCESS", summary
    assert summary["planners"]["Action_Cheese"]["sends"] == 1, summary["planners"]
    alive = _alive_while_running(hosts, "Action_Cheese")
    assert alive and min(alive) == 1, alive  # the ticker never lost the planner's token
    _live(hosts, "sim", "planner")


def test_grid_long_link_cut(hosts, tmp_path):
    """robot–compute down 14 s mid-action: longer than the feedback timeout and the lease.
    The ticker re-sends, loses the planner (waits), and re-sends once it is back: SUCCESS."""
    mission = _c2h_net(tmp_path)
    p, out = _grid(hosts, tmp_path, mission)
    _mid_action(hosts)
    _cut(hosts, 14.0)
    summary = _finish(hosts, p, out, mission)
    assert summary["outcome"] == "SUCCESS", summary
    assert summary["planners"]["Action_Cheese"]["sends"] >= 2, summary["planners"]  # re-sent after the silence
    alive = _alive_while_running(hosts, "Action_Cheese")
    assert 0 in alive, alive  # the lease expired: the ticker saw no planner for a while…
    assert alive[-1] == 1, alive  # …and the same planner again once the link was back
    _live(hosts, "sim", "planner", "router-compute")


def test_grid_compute_router_killed(hosts, tmp_path):
    """compute's router SIGKILLed mid-action, restarted 4 s later: the planners (its
    clients) reconnect by themselves, the ticker re-sends: SUCCESS."""
    mission = _c2h_net(tmp_path)
    p, out = _grid(hosts, tmp_path, mission)
    _mid_action(hosts)
    hosts.kill("router-compute", signal.SIGKILL)
    time.sleep(4.0)
    assert hosts.alive("planner"), "the planner exited when its router died:\n" + hosts.log("planner")[-2000:]
    hosts.start_on("compute", "router-compute", "router")
    summary = _finish(hosts, p, out, mission)
    assert summary["outcome"] == "SUCCESS", summary
    assert summary["planners"]["Action_Cheese"]["sends"] >= 2, summary["planners"]
    alive = _alive_while_running(hosts, "Action_Cheese")
    assert 0 in alive and alive[-1] == 1, alive
    _live(hosts, "sim", "planner", "router-compute")


def test_grid_delay_and_loss(hosts, tmp_path):
    """100 ms delay + 5 % loss (tc netem) on both links, both directions: SUCCESS still."""
    why = netem_unavailable(hosts.net)
    if why:
        pytest.skip(why)
    for link in (("robot", "compute"), ("robot", "ops")):
        hosts.net.netem(*link, "delay", "100ms", "loss", "5%")
    mission = _c2h_net(tmp_path)
    p, out = _grid(hosts, tmp_path, mission)
    summary = _finish(hosts, p, out, mission, timeout=240)
    assert summary["outcome"] == "SUCCESS", summary


@pytest.mark.sim
def test_keydoor_mission_across_hosts(hosts, tmp_path):
    """Ψ^KD on the Fetch: sim and perception on robot, planner on compute, ticker on ops."""
    st = hosts
    st.start_on("robot", "sim", "sim", "--seed", "1")
    st.start_on("robot", "perception", "perception")
    st.start_on("compute", "planner", "planner", "--instance", "fetch")
    assert st.wait_log("sim", "steps/s", 180), st.log("sim")
    assert st.wait_log("planner", "serving", 120), st.log("planner")
    out = tmp_path / "kd"
    p = st.start_on("ops", "ticker", "ticker", str(KEYDOOR), "--out", str(out))
    summary = _finish(st, p, out, KEYDOOR, timeout=420)
    assert summary["outcome"] == "SUCCESS", (summary, st.log("ticker")[-2000:])
    assert summary["trace_satisfies"] is True
    assert summary["skipped_ticks"] == 0
    _live(st, "sim", "perception", "planner", "router-robot", "router-compute", "router-ops")


# ---- `make chaos` (LTLFBT_CHAOS=1)


def _keydoor(st: NetStack, tmp: Path, *ticker_args: str) -> tuple[subprocess.Popen, Path]:
    st.start_on("robot", "sim", "sim", "--seed", "1")
    st.start_on("robot", "perception", "perception")
    st.start_on("compute", "planner", "planner", "--instance", "fetch")
    assert st.wait_log("sim", "steps/s", 180), st.log("sim")
    assert st.wait_log("planner", "serving", 120), st.log("planner")
    st.observe("ops")
    out = tmp / "kd"
    return st.start_on("ops", "ticker", "ticker", str(KEYDOOR), "--out", str(out), *ticker_args), out


@pytest.mark.parametrize("seconds", [1.5, 7.0])
@chaos
@pytest.mark.sim
def test_keydoor_short_link_cut(hosts, tmp_path, seconds):
    """robot–compute down mid pick-and-place for 1.5 s or 7 s, inside the planner's
    staleness bound (10 s) and the lease: the arm holds its last command, NoErr stays fresh,
    the goal is kept (7 s: re-sent after the 5 s silence, acknowledged again): SUCCESS."""
    p, out = _keydoor(hosts, tmp_path)
    _mid_action(hosts, "Action_KeyStacked", 120)
    time.sleep(3.0)  # the arm is moving
    _cut(hosts, seconds)
    summary = _finish(hosts, p, out, KEYDOOR, timeout=420)
    assert summary["outcome"] == "SUCCESS", (summary, hosts.log("ticker")[-2000:])


@chaos
@pytest.mark.sim
def test_keydoor_long_link_cut_pauses(hosts, tmp_path):
    """robot–compute down 15 s mid-action. The planner's propositions (NoErr) go stale after
    their 10 s bound and the ticker pauses (``--hold 30``: no ticks, no trace steps, goals
    kept) instead of deciding. The lease (10 s) has expired too: the planner, seeing the
    ticker's token vanish, dropped the goal (dead-man rule) and retreats the arm, gripper
    open, as soon as joint states reach it again, racing the goal the ticker re-sends — so
    the key may be dropped somewhere, and the outcome is SUCCESS (5 runs of 6 here) or an
    honest FAILURE. Either way: a verdict, the pause counted, the trace intact."""
    p, out = _keydoor(hosts, tmp_path, "--hold", "30")
    _mid_action(hosts, "Action_KeyStacked", 120)
    _cut(hosts, 15.0)
    summary = _finish(hosts, p, out, KEYDOOR, timeout=420)
    assert summary["outcome"] in ("SUCCESS", "FAILURE"), summary
    assert summary["skipped_ticks"] > 0, summary
    assert any("planner" in s["stale"] for s in hosts.statuses()), "the planner's propositions never went stale"
    assert summary["planners"]["Action_KeyStacked"]["sends"] >= 2, summary["planners"]


@chaos
@pytest.mark.sim
def test_keydoor_long_link_cut_fails_safe(hosts, tmp_path):
    """The same 15 s cut with ``--hold 2``: 2 s after the planner's NoErr went stale it reads
    false (docs/keys.md § Staleness), the task fails, δF's one retry fails too: FAILURE —
    never a SUCCESS the world did not have."""
    p, out = _keydoor(hosts, tmp_path, "--hold", "2")
    _mid_action(hosts, "Action_KeyStacked", 120)
    _cut(hosts, 15.0)
    summary = _finish(hosts, p, out, KEYDOOR, timeout=420)
    assert summary["outcome"] == "FAILURE", summary
    assert any("planner" in s["stale"] for s in hosts.statuses()), "the planner's propositions never went stale"


@chaos
def test_grid_cut_between_timeout_and_lease(hosts, tmp_path):
    """robot–compute down 7 s: past the 5 s feedback timeout, inside the 10 s lease. The
    ticker re-sends while the session still stands (the query times out); once the link is
    back the planner acknowledges the same goal id again (idempotent); no token is lost:
    SUCCESS."""
    mission = _c2h_net(tmp_path)
    p, out = _grid(hosts, tmp_path, mission)
    _mid_action(hosts)
    _cut(hosts, 7.0)
    summary = _finish(hosts, p, out, mission)
    assert summary["outcome"] == "SUCCESS", summary
    assert summary["planners"]["Action_Cheese"]["sends"] >= 2, summary["planners"]
    alive = _alive_while_running(hosts, "Action_Cheese")
    assert alive and min(alive) == 1, alive


@chaos
def test_grid_flapping_link(hosts, tmp_path):
    """robot–compute down 1 s, up 1 s, eight times over: SUCCESS, one planner all along."""
    mission = _c2h_net(tmp_path)
    p, out = _grid(hosts, tmp_path, mission, seed="5")
    _mid_action(hosts)
    for _ in range(8):
        _cut(hosts, 1.0)
        time.sleep(1.0)
    summary = _finish(hosts, p, out, mission)
    assert summary["outcome"] == "SUCCESS", summary


@chaos
def test_grid_cut_beyond_task_max_fails(hosts, tmp_path):
    """T_TaskMax 80 ticks (8 s at 0.1 s), θ 1, robot–compute down 25 s: the unreachable
    planner's action runs out of time twice (the first attempt and δF's retry): FAILURE.
    By design the network never fails an action itself; its time limit does."""
    mission = _c2h_net(tmp_path, time_limit=3000, t_task_max=80)
    p, out = _grid(hosts, tmp_path, mission)
    _mid_action(hosts)
    _cut(hosts, 25.0)
    summary = _finish(hosts, p, out, mission)
    assert summary["outcome"] == "FAILURE", summary


@pytest.mark.parametrize(("host", "hold", "outcome"),
                         [("robot", "30", "SUCCESS"), ("ops", "30", "SUCCESS"), ("robot", "1", "FAILURE")])
@chaos
def test_grid_world_router_killed(hosts, tmp_path, host, hold, outcome):
    """The router between the ticker and the sim (robot's, the hub, or ops', the ticker's
    own) SIGKILLed for 5 s. The sim's propositions go stale (bound 2 s) and the ticker pauses
    for ``--hold`` seconds: with 30 s the router is back in time, every client reconnects, the
    ticker re-sends its goal (the planner dropped it by the dead-man rule): SUCCESS. With 1 s
    the conservative values apply first: ¬Fire reads false (a stale hazard counts as
    present), the task fails, δF's retry fails: FAILURE. The trace is intact either way."""
    mission = _c2h_net(tmp_path)
    p, out = _grid(hosts, tmp_path, mission, "3", "--hold", hold)
    _mid_action(hosts)
    hosts.kill(f"router-{host}", signal.SIGKILL)
    time.sleep(5.0)
    hosts.start_on(host, f"router-{host}", "router")
    summary = _finish(hosts, p, out, mission)
    assert summary["outcome"] == outcome, summary
    assert summary["skipped_ticks"] > 0, summary  # the ticker paused while the sim was stale
    _live(hosts, "sim", "planner")


@chaos
@pytest.mark.sim
def test_supervisord_hosts(tmp_path):
    """deploy/multihost/up on each host (its namespace), the ops host with ``--wait``: the
    key-door mission across the three supervisord instances ends in SUCCESS; down stops them."""
    env = {**os.environ, "LTLFBT_NS": "ltlfbt/mhsup"}
    up, down = str(ROOT / "deploy/multihost/up"), str(ROOT / "deploy/multihost/down")
    with Net() as net:
        runs = {h: tmp_path / h for h in ("robot", "compute", "ops")}
        try:
            for h in ("robot", "compute"):
                p = subprocess.run([*net.exec_prefix(h), up, h], env={**env, "LTLFBT_RUN": str(runs[h])}, cwd=ROOT,
                                   capture_output=True, text=True, timeout=120)
                assert p.returncode == 0, p.stdout + p.stderr
            p = subprocess.run([*net.exec_prefix("ops"), up, "ops", str(KEYDOOR), "--wait"],
                               env={**env, "LTLFBT_RUN": str(runs["ops"])}, cwd=ROOT, capture_output=True, text=True,
                               timeout=600)
            assert p.returncode == 0 and "result: SUCCESS" in p.stdout, p.stdout + p.stderr
            summary = json.loads((runs["ops"] / "summary.json").read_text())
            _assert_trace_intact(runs["ops"] / "trace.jsonl", summary)
        finally:
            for h in ("robot", "compute", "ops"):
                if (runs[h] / "stack.env").exists():
                    subprocess.run([*net.exec_prefix(h), down, str(runs[h])], cwd=ROOT, capture_output=True, timeout=60)

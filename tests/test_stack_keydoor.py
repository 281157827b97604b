"""The key-door mission over the stack: real processes, real Zenoh (loopback), the real
simulator. One stack (router, sim, perception, planner) serves the whole module.

In order: a plain Zenoh client reads propositions and injects a disturbance; the mission
runs to success while every subscribed key is flooded with malformed payloads and the
planner is SIGKILLed mid-action and restarted; a ticker SIGKILLed mid-mission leaves a
trace readable up to its last tick.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from bt_engine.traceio import read_trace
from services.keys import Keys
from services.launch import ROOT

from .conftest import MISSIONS, assert_mission_succeeded, client_session, keydoor_stack, sim_control
from .flood import ACTIONS_KD, HealthWatch, dropped_on, flood

pytestmark = pytest.mark.sim

SERVICES = ("router", "sim", "perception", "planner")


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with keydoor_stack(tmp_path_factory, "stack", seed=1, speed="max") as st:
        yield st


def test_plain_client_reads_props_and_disturbs(stack):
    p = subprocess.run([sys.executable, str(ROOT / "deploy" / "examples" / "plain_client.py"), "--connect", stack.endpoint,
                        "--ns", stack.ns, "--disturb", "move-prize"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "props/perception:" in p.stdout and "PrizeVisible" in p.stdout
    assert "sim: tick" in p.stdout and "moved the prize" in p.stdout


def test_planner_props_say_of_when_they_are_true(stack):
    """``<ns>/props/planner`` carries ``valid_at``: the sim time of the last joint state the
    planner had taken in (docs/keys.md), so it moves on with the sim and never runs ahead."""
    import zenoh

    from services.keys import decode

    keys = Keys(stack.ns)
    with client_session(stack) as s:
        props = s.declare_subscriber(keys.props("planner"), zenoh.handlers.FifoChannel(64))
        joints = s.declare_subscriber(keys.sim_joints, zenoh.handlers.RingChannel(1))
        got: list[dict] = []
        end = time.monotonic() + 20
        while time.monotonic() < end and len(got) < 4:
            sample = props.try_recv()
            if sample is None:
                time.sleep(0.05)
                continue
            got.append(decode("props", sample.payload))
        newest = decode("joints", joints.recv().payload)["t"]
    assert len(got) >= 4, got
    at = [m["valid_at"] for m in got]
    assert all(isinstance(x, float) and x > 0 for x in at), at
    assert at == sorted(at) and at[-1] > at[0] and at[-1] <= newest, (at, newest)


def _flood(st) -> dict[str, dict[str, int]]:
    """Malformed payloads on every key some service subscribes to or serves (tests/flood.py);
    returns what each service says it dropped, per source, from its health beat."""
    from services.keys import Keys

    keys = Keys(st.ns)
    with client_session(st) as s:
        watch = HealthWatch(s, keys)
        flood(s, keys, "keydoor", per_key=30)
        time.sleep(2.5)  # the next health beats carry the counts
        drops = {svc: watch.rejected(svc) for svc in ("sim", "perception", "planner")}
        watch.close()
    return drops


def test_mission_survives_junk_and_a_planner_sigkill(stack, tmp_path):
    out = tmp_path / "run"
    stack.start("ticker", "ticker", str(MISSIONS / "keydoor.toml"), "--out", str(out))
    assert stack.wait_log("planner", "goal", 90), stack.log("planner") + stack.log("ticker")
    drops = _flood(stack)
    keys = Keys(stack.ns)
    for svc, key in (("sim", keys.sim_cmd), ("sim", keys.sim_control), ("perception", keys.camera("head")),
                     ("planner", keys.sim_joints), ("planner", keys.detections)):
        assert dropped_on(drops[svc], key) > 0, f"{svc} counted no drop on {key}: {drops[svc]}"
    for a in ACTIONS_KD:
        assert dropped_on(drops["planner"], keys.planner(a)) == 30 // 4, drops["planner"]  # every bad goal answered
    time.sleep(2)  # well inside the first pick-and-place
    stack.kill("planner", signal.SIGKILL)
    stack.start("planner2", "planner", "--instance", "p2")
    assert stack.wait_log("planner2", "accepted", 90), stack.log("planner2") + stack.log("ticker")
    p = stack.procs["ticker"]
    try:
        rc = p.wait(240)
    except subprocess.TimeoutExpired:
        pytest.fail("the mission did not finish:\n" + stack.log("ticker")[-3000:])
    summary = assert_mission_succeeded(out, MISSIONS / "keydoor.toml", rc)
    for key in [keys.props("perception"), keys.props("planner"), keys.props("intruder")] + [keys.feedback(a) for a in ACTIONS_KD]:
        assert dropped_on(summary["rejected"], key) > 0, f"the ticker counted no drop on {key}: {summary['rejected']}"
    for name in ("router", "sim", "perception", "planner2"):
        assert stack.alive(name), f"{name} died:\n{stack.log(name)[-2000:]}"
    sim_log = stack.log("sim")  # lock-step: the killed planner left the barrier, the new one joined it
    assert "lock-step: sense/planner/p1 left" in sim_log and "lock-step: sense/planner/p2 joined" in sim_log
    for name in ("sim", "perception", "planner", "ticker"):  # planner: the one killed after the flood
        assert "malformed" in stack.log(name), f"{name} logged no malformed message"


def test_ticker_sigkill_leaves_a_readable_trace(stack, tmp_path):
    assert sim_control(stack, op="reset", seed=2)["ok"]
    out = tmp_path / "killed"
    stack.start("ticker2", "ticker", str(MISSIONS / "keydoor.toml"), "--out", str(out), "--period", "0.2")
    trace = out / "trace.jsonl"
    end = time.monotonic() + 60
    while time.monotonic() < end and (not trace.exists() or trace.read_text().count("\n") < 8):
        time.sleep(0.1)
    stack.kill("ticker2", signal.SIGKILL)
    text = trace.read_text()
    steps = read_trace(trace.open(), "trace")
    assert len(steps) >= 8 and len(steps) == text.count("\n")
    assert json.loads(text.splitlines()[-1])["@t"] == len(steps) - 1
    for name in ("router", "sim", "perception", "planner2"):
        assert stack.alive(name)


def test_mission_survives_a_perception_restart(stack, tmp_path):
    """Perception SIGKILLed while the robot works and started again: the mission still finishes."""
    assert sim_control(stack, op="reset", seed=3)["ok"]
    out = tmp_path / "perception-restart"
    stack.start("ticker3", "ticker", str(MISSIONS / "keydoor.toml"), "--out", str(out))
    trace = out / "trace.jsonl"
    end = time.monotonic() + 90
    while time.monotonic() < end and (not trace.exists() or trace.read_text().count("\n") < 6):
        time.sleep(0.1)
    stack.kill("perception", signal.SIGKILL)
    stack.start("perception2", "perception")
    p = stack.procs["ticker3"]
    try:
        rc = p.wait(240)
    except subprocess.TimeoutExpired:
        pytest.fail("the mission did not finish:\n" + stack.log("ticker3")[-3000:])
    assert_mission_succeeded(out, MISSIONS / "keydoor.toml", rc, stack.log("ticker3")[-2000:])
    assert stack.alive("perception2") and stack.alive("sim") and stack.alive("planner2")

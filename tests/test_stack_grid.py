"""The c2h (mouse-and-cheese) mission over the stack: real processes, real Zenoh
(loopback, router port 7457 so the key-door stack's tests cannot collide with it).

One router and one grid-world sim (services/sim_grid.py, p_in 0.95, seeded) serve the
module; each test resets the sim and starts its own planners (services/planner_grid.py):

- the mission with the policy-iteration planner reaches a verdict, and a SUCCESS trace
  satisfies Ψ^C2H;
- planner swap mid-mission: the policy-iteration planner is stopped once it has the first
  goal, the learned-policy planner is started, and the mission finishes (the ticker
  re-sends the goal to the new planner).
"""

from __future__ import annotations

import json
import signal
import subprocess

import pytest

from bt_engine.traceio import read_trace
from services.launch import Stack

from .conftest import MISSIONS, assert_mission_succeeded, sim_control

C2H = MISSIONS / "c2h.toml"
PORT = 7457
P_IN = "0.95"


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    st = Stack(tmp_path_factory.mktemp("grid-stack"), port=PORT)
    try:
        st.start("router", "router")
        assert st.wait_log("router", "up:", 20), st.log("router")
        st.start("sim", "sim_grid", "--seed", "3", "--p-in", P_IN, "--rate", "4")
        assert st.wait_log("sim", "steps/s", 20), st.log("sim")
        yield st
    finally:
        st.close()


def _reset(st, seed: int) -> None:
    assert sim_control(st, timeout=10.0, op="reset", seed=seed, start="s31")["ok"]


def _planner(st, label: str, kind: str) -> None:
    st.start(label, "planner_grid", "--kind", kind, "--p-in", P_IN, "--instance", label)


def _ticker(st, out, period: str) -> subprocess.Popen:
    return st.start("ticker-" + out.name, "ticker", str(C2H), "--out", str(out), "--period", period,
                    "--wait-for", "sim", "--stale", "sim=2")


def _finish(st, p: subprocess.Popen, out) -> dict:
    try:
        rc = p.wait(40)
    except subprocess.TimeoutExpired:
        pytest.fail("the mission did not finish:\n" + st.log("ticker-" + out.name)[-3000:])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == (0 if summary["outcome"] == "SUCCESS" else 1)
    steps = read_trace((out / "trace.jsonl").open(), "trace")
    assert len(steps) == summary["ticks"]
    if summary["outcome"] == "SUCCESS":
        assert_mission_succeeded(out, C2H, rc)
    return summary


def test_c2h_mission_over_the_stack(stack, tmp_path):
    _reset(stack, 3)
    _planner(stack, "pi1", "pi")
    try:
        assert stack.wait_log("pi1", "serving", 20), stack.log("pi1")
        out = tmp_path / "c2h"
        summary = _finish(stack, _ticker(stack, out, "0.1"), out)
        assert summary["outcome"] in ("SUCCESS", "FAILURE")
        assert summary["outcome"] == "SUCCESS", summary  # seeded, p_in 0.95: this run succeeds
        assert "accepted" in stack.log("pi1")
    finally:
        stack.kill("pi1", signal.SIGTERM)
    assert stack.alive("sim") and stack.alive("router")


def test_planner_swap_mid_mission(stack, tmp_path):
    _reset(stack, 4)
    _planner(stack, "pi2", "pi")
    try:
        assert stack.wait_log("pi2", "serving", 20), stack.log("pi2")
        out = tmp_path / "swap"
        p = _ticker(stack, out, "0.2")
        assert stack.wait_log("pi2", "accepted", 20), stack.log("pi2") + stack.log("ticker-swap")
        stack.kill("pi2", signal.SIGTERM)
        _planner(stack, "learned", "learned")
        summary = _finish(stack, p, out)
        assert summary["outcome"] == "SUCCESS", summary
        assert "accepted" in stack.log("learned"), stack.log("learned")
        assert summary["planners"]["Action_Cheese"]["sends"] >= 2  # the goal went out again after the swap
    finally:
        stack.kill("pi2", signal.SIGTERM)
        stack.kill("learned", signal.SIGTERM)
    assert stack.alive("sim") and stack.alive("router")

"""The key-door stack on the simulation clock at ``--speed max``: real processes, real Zenoh,
the real simulator.

- the trace's time stamps are sim seconds (one tick every 0.5 s of sim time, on the 20 Hz
  step grid), and summary.json carries sim and wall time;
- a planner SIGKILLed mid-mission is noticed by wall-clock liveness (its token goes at the
  ticker, the goal is re-sent to the one started after it) and the mission still succeeds;
- the one-process runner gives the stack's trace of the same scene, byte for byte.
"""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import pytest

from services.launch import Stack

from .conftest import MISSIONS, assert_mission_succeeded, client_session, keydoor_stack, sim_control

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with keydoor_stack(tmp_path_factory, "simclock", seed=4, speed="max") as st:
        yield st


class StatusLog:
    """Every ``bt/status`` message, from a subscriber thread of its own session."""

    def __init__(self, st: Stack) -> None:
        from services.keys import Keys, decode

        self.msgs: list[dict] = []
        self.session = client_session(st)
        lock = threading.Lock()

        def on(sample) -> None:
            with lock:
                self.msgs.append(decode("status", sample.payload))

        self.sub = self.session.declare_subscriber(Keys(st.ns).bt_status, on)

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def _finish(stack: Stack, name: str, out, timeout: float = 400) -> dict:
    try:
        rc = stack.procs[name].wait(timeout)
    except subprocess.TimeoutExpired:
        pytest.fail("the mission did not finish:\n" + stack.log(name)[-3000:])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == (0 if summary["outcome"] == "SUCCESS" else 1)
    return summary


def test_trace_is_stamped_in_sim_seconds_and_a_killed_planner_is_noticed_in_wall_time(stack, tmp_path):
    """--speed max: @time on the sim's 20 Hz grid, 0.5 sim s apart; a planner SIGKILL shows as no planner
    alive at the ticker, the goal goes to the restarted planner, SUCCESS."""
    out = tmp_path / "run"
    watch = StatusLog(stack)
    try:
        stack.start("ticker", "ticker", str(MISSIONS / "keydoor.toml"), "--out", str(out))
        assert stack.wait_log("planner", "attempt 1", 120), stack.log("planner") + stack.log("ticker")
        stack.kill("planner", signal.SIGKILL)
        time.sleep(1.0)  # wall time: the token vanishes within milliseconds of a SIGKILL
        stack.start("planner2", "planner", "--instance", "p2")
        summary = _finish(stack, "ticker", out)
    finally:
        watch.close()
    assert_mission_succeeded(out, MISSIONS / "keydoor.toml", rc=None)  # the exit code: _finish
    assert summary["sim_time"] > 0 and summary["wall_time"] > 0
    lines = [json.loads(x) for x in (out / "trace.jsonl").read_text().splitlines()]
    times = [x["@time"] for x in lines]
    assert all(abs(t * 20 - round(t * 20)) < 1e-6 for t in times)  # whole sim steps
    gaps = [round(b - a, 6) for a, b in zip(times, times[1:])]
    assert gaps.count(0.5) >= 0.9 * len(gaps), gaps  # one tick per 0.5 sim s (a late tick may skip ahead)
    assert summary["sim_time"] == pytest.approx(times[-1] - times[0], abs=1e-3)
    alive = [m["planners"]["Action_KeyStacked"]["alive"] for m in watch.msgs if m.get("planners")]
    assert 0 in alive and alive[-1] >= 1, alive  # seen gone, then back
    assert summary["planners"]["Action_KeyStacked"]["sends"] >= 2  # the goal went out again, to the new planner


@pytest.mark.parametrize("seed", [6])
def test_one_process_gives_the_stacks_trace_byte_for_byte(stack, tmp_path, seed):
    """The same scene in one process (experiments/keydoor_trial.py: the stack's work classes
    in the lock-step's order) and over the stack (a reset that holds step 0 for the ticker, as
    the study's): the same trace.jsonl, byte for byte, and the same summary fields."""
    from experiments.keydoor_trial import run_trial

    assert sim_control(stack, op="reset", seed=seed, expect=["ticker"])["ok"]
    out = tmp_path / "stack"
    stack.start(f"ticker-{seed}", "ticker", str(MISSIONS / "keydoor.toml"), "--out", str(out))
    on_stack = _finish(stack, f"ticker-{seed}", out)
    alone = run_trial("bt", seed, None, tmp_path / "alone")
    assert on_stack["outcome"] == alone.outcome == "SUCCESS", (on_stack, alone)
    assert (out / "trace.jsonl").read_bytes() == (tmp_path / "alone" / "trace.jsonl").read_bytes()
    assert on_stack["ticks"] == alone.ticks and on_stack["sim_time"] == alone.sim_time
    assert_mission_succeeded(out, MISSIONS / "keydoor.toml", rc=None)  # the exit code: _finish

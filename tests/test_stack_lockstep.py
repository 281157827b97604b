"""Lock-step on the real stack (issue 21): real processes, real Zenoh, the real simulator at
``--speed max``.

- the same scene and disturbance, run twice — the second time with both cores kept busy by
  two CPU-bound processes — give the same ``trace.jsonl`` byte for byte (``@time`` included)
  and the same ``summary.json`` but for wall times;
- a reset holds the new step 0 for the trial's process, so the first tick is at sim time 0;
- a planner SIGKILLed mid-goal leaves the barrier (the world goes on) and the planner started
  after it joins it, and the mission still succeeds (in tests/test_stack_keydoor.py).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from services.launch import Stack

from .conftest import MISSIONS, keydoor_stack, sim_control

pytestmark = pytest.mark.sim

SEED, TICKS = 12, 70  # a scene no other test uses; 70 ticks: the key stacked, the door being carried


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with keydoor_stack(tmp_path_factory, "lockstep", seed=1, speed="max") as st:
        yield st


def _run(stack: Stack, name: str, out, busy: int = 0) -> dict:
    """Reset to SEED (step 0 held for the ticker), one ticker for TICKS ticks with a disturbance."""
    assert sim_control(stack, op="reset", seed=SEED, expect=["ticker", "disturber"])["ok"]
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        stack.start(f"disturber-{name}", "disturber", "key:move-door", "--delay", "1.5", "--seed", str(SEED))
        stack.start(name, "ticker", str(MISSIONS / "keydoor.toml"), "--out", str(out), "--max-ticks", str(TICKS))
        try:
            stack.procs[name].wait(400)
        except subprocess.TimeoutExpired:
            pytest.fail("the mission did not finish:\n" + stack.log(name)[-3000:])
    finally:
        for p in burners:
            p.kill()
            p.wait()
    return json.loads((out / "summary.json").read_text())


def test_the_same_scene_gives_the_same_trace_idle_and_with_both_cores_busy(stack, tmp_path):
    a = _run(stack, "ticker-idle", tmp_path / "idle")
    b = _run(stack, "ticker-busy", tmp_path / "busy", busy=2)
    trace_a, trace_b = (tmp_path / "idle" / "trace.jsonl").read_bytes(), (tmp_path / "busy" / "trace.jsonl").read_bytes()
    lines = trace_a.decode().splitlines()
    assert len(lines) == TICKS, lines[-1:]
    assert json.loads(lines[0])["@time"] == 0.0  # the first tick at the new scene's step 0
    assert "moved the door" in stack.log("disturber-ticker-idle") and "moved the door" in stack.log("disturber-ticker-busy")
    assert trace_a == trace_b, next(f"line {i + 1}:\n{x}\n{y}" for i, (x, y) in
                                    enumerate(zip(lines, trace_b.decode().splitlines())) if x != y)
    for d in (a, b):  # but for wall times: the run's wall seconds, the goals' wire ids (the ticker's start time)
        d.pop("wall_time")
        for p in d["planners"].values():
            p.pop("goal_id")
    assert a == b
    assert a["sync_stalls"] == [] and a["sim_resumes"] == []

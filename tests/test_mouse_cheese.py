"""The mouse-and-cheese studies: episodes on the compiled tree, checking, CLI end to end."""

from __future__ import annotations

import csv
import random
import subprocess
import sys

import pytest

import bt_engine as bt
from experiments import mouse_cheese as mc
from planners.policy_iteration import PolicyPlanner, Rewards, solve_c2h
from sim.gridworld import GridWorld, cell_index

from .conftest import MISSIONS, ROOT

C2H = MISSIONS / "c2h.toml"


@pytest.fixture(scope="module")
def runner():
    return mc.C2HRunner(C2H)


def _bind_pi(runner, world, r, p_in):
    c, h = solve_c2h(r, p_in)
    runner.bind(PolicyPlanner(c.policy, world.motor), PolicyPlanner(h.policy, world.motor))


def test_episode_trace_is_what_the_tree_records(runner):
    """The trace rebuilt from the state indices equals tree.record()'s trace, and every success satisfies Ψ."""
    world = GridWorld(0.6, seed=3)
    _bind_pi(runner, world, Rewards(-0.3, 1.0, -2.0), 0.6)
    rng = random.Random(1)
    seq = bytearray()
    successes = 0
    for _ in range(60):
        runner.tree.record()
        out = runner.episode(world, rng.choice(mc.STARTS), seq)
        assert runner.tree.trace == runner.trace(seq)
        assert out.ticks == len(seq) <= runner.mission.time_limit + 1
        if out.success:
            successes += 1
            assert bt.holds(runner.formula, runner.tree.trace)
            assert runner.trace(seq)[-1]["Home"]
    runner.tree.trace = None  # stop recording for the other tests
    assert successes > 10


def test_memoised_verdicts_agree_with_holds():
    """The memo on the atoms' projection gives holds' own verdict, also for a violating trace."""
    memo, direct = mc.C2HRunner(C2H, memo=True), mc.C2HRunner(C2H, memo=False)
    rng = random.Random(5)
    for _ in range(300):  # random state sequences, some of them satisfying Ψ
        n = rng.randint(1, 12)
        seq = bytes(rng.randrange(32) for _ in range(n))
        assert memo.verify(seq) == direct.verify(seq) == bt.holds(direct.formula, direct.trace(seq))
    never_home = bytes([0, 1, 2, 3])  # s11 … s14: Home never holds
    assert not memo.verify(never_home)
    assert memo.holds_calls < memo.checks  # the memo was used


def test_fire_ends_the_episode_two_ticks_later(runner):
    """Stepping into the fire fails the mission after δF's one retry (θ = 1)."""
    world = GridWorld(1.0, seed=0)
    right = [3] * 16  # always right: s41 → s42 is the fire
    runner.bind(PolicyPlanner(right, world.motor), PolicyPlanner(right, world.motor))
    out = runner.episode(world, cell_index(4, 1))
    assert not out.success and out.fire and out.ticks == 3


def test_time_limit_fails_the_episode(runner):
    """A mouse that never reaches the cheese fails at δMission's limit: 51 ticks."""
    world = GridWorld(1.0, seed=0)
    up = [0] * 16
    runner.bind(PolicyPlanner(up, world.motor), PolicyPlanner(up, world.motor))
    out = runner.episode(world, 0)
    assert not out.success and not out.fire and out.ticks == runner.mission.time_limit + 1


def test_success_is_high_with_reliable_moves_and_lower_with_slips():
    """Monotone sanity: p_in = 0.95 with mild rewards succeeds almost always; p_in = 0.4 less."""
    cfg = mc.Config(r_other=(-0.04, -0.2), r_good=(1.0,), r_fire=(-10.0, -1.0), p_in=(0.4, 0.95), episodes=256,
                    studies=("policy-iteration",))
    res = mc.run(cfg, workers=1)
    s = {(r["r_other"], r["r_fire"], r["p_in"]): r for r in res.rows}
    for ro, rf in ((-0.04, -10.0), (-0.2, -1.0)):
        hi, lo = s[ro, rf, 0.95], s[ro, rf, 0.4]
        assert hi["success_probability"] >= 0.9
        assert lo["success_probability"] < hi["success_probability"]
        assert lo["mean_trace_length"] > hi["mean_trace_length"]
    assert s[-0.2, -1.0, 0.4]["success_probability"] < 0.6  # slips make the cheap fire attractive
    assert res.violations == 0


def test_runs_repeat_and_ignore_how_they_are_split():
    """Each setting has its own seeded stream: the same rows whatever else runs alongside."""
    small = mc.Config(r_other=(-0.5,), r_good=(1.0,), r_fire=(-1.0,), p_in=(0.7,), episodes=40,
                      studies=("policy-iteration",))
    big = mc.Config(r_other=(-1.5, -0.5), r_good=(1.0, 5.0), r_fire=(-1.0,), p_in=(0.7, 0.9), episodes=40,
                    studies=("policy-iteration",))
    a = mc.run(small, 1).rows[0]
    b = next(r for r in mc.run(big, 1).rows if (r["r_other"], r["r_good"], r["p_in"]) == (-0.5, 1.0, 0.7))
    assert a == b


def test_bad_mission_is_refused(tmp_path):
    """A mission without the two mouse-and-cheese actions is bad input."""
    f = tmp_path / "other.toml"
    f.write_text((MISSIONS / "keydoor.toml").read_text(encoding="utf-8"), encoding="utf-8")
    with pytest.raises(bt.LtlfbtError):
        mc.C2HRunner(f)


def _ltlfbt(*args, cwd):
    return subprocess.run([sys.executable, "-m", "ltlfbt", *args], capture_output=True, text=True, cwd=cwd, timeout=240)


def test_quick_run_end_to_end(tmp_path):
    """`ltlfbt experiment mouse-cheese --quick --out DIR` writes the CSV and the figures; no violations."""
    out = tmp_path / "mc"
    p = _ltlfbt("experiment", "mouse-cheese", "--quick", "--out", str(out), "--workers", "2", "--no-progress",
                cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "violations: 0" in p.stdout
    with (out / "results.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert set(mc.CSV_COLUMNS) <= set(rows[0])
    studies = [r["study"] for r in rows]
    q = mc.Config.quick()
    assert studies.count("policy-iteration") == q.settings
    assert studies.count("learning") == studies.count("inference") == len(q.learn_p_in) * q.learning_runs
    assert all(r["violations"] == "0" for r in rows)
    for r in rows:
        assert 0.0 <= float(r["success_probability"]) <= 1.0
        assert 1.0 <= float(r["mean_trace_length"]) <= 51.0
    pi = [r for r in rows if r["study"] == "policy-iteration"]
    assert all(int(r["episodes"]) == q.episodes for r in pi)
    assert {float(r["p_in"]) for r in pi} == set(q.p_in)
    for name in mc.FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    # The two-worker run gives the same numbers as one process.
    local = mc.run(mc.Config.quick(studies=("policy-iteration",)), workers=1)
    by_key = {(r["r_other"], r["r_good"], r["r_fire"], r["p_in"]): r for r in local.rows}
    for r in pi:
        want = by_key[float(r["r_other"]), float(r["r_good"]), float(r["r_fire"]), float(r["p_in"])]
        assert int(r["successes"]) == want["successes"]
    # Redrawing from the CSV works without running anything.
    p = _ltlfbt("experiment", "mouse-cheese", "--replot", "--out", str(out), cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("wrote") == len(mc.FIGURES)


@pytest.mark.parametrize("args, message", [
    (["--start", "s55"], "--start"),
    (["--episodes", "0"], "--episodes"),
    (["--gamma", "1.5"], "--gamma"),
    (["--learn-start", "random"], "--learn-start"),
])
def test_bad_options_exit_2(tmp_path, args, message):
    """Bad input is one line on stderr and exit code 2, before any episode runs."""
    p = _ltlfbt("experiment", "mouse-cheese", "--quick", "--out", str(tmp_path), *args, cwd=ROOT)
    assert p.returncode == 2
    assert message in p.stderr and "Traceback" not in p.stderr

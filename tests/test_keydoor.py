"""The Fetch key-door task on the real simulator, real renderer and real OpenCV (no mocks).

One env serves the whole module: creating it and compiling the renderer's shaders takes
about half a minute on the CPU.
"""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import MISSIONS, assert_mission_succeeded

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def env():
    from sim.keydoor.env import make_env

    e = make_env()
    yield e
    e.close()


def stacked_scene(env, seed: int) -> dict:
    """Reset with ``seed``, put the key on the door, let it settle; the block poses."""
    u = env.unwrapped
    env.reset(seed=seed)
    p = u.block_poses()
    u.set_block("key", float(p["door"][0]), float(p["door"][1]), 0.0, z=2 * u.half["door"][2] + u.half["key"][2] + 0.001)
    settle(env, 15)
    return u.block_poses()


def settle(env, steps: int = 5) -> None:
    from sim.keydoor import env as kd

    for _ in range(steps):
        env.step(env.unwrapped.action(kd.ARM_CLEAR, 1.0))


def test_env_predicates_follow_the_scene(env):
    """evaluate() names the paper's predicates and tracks stacking, regions and removal."""
    from sim.keydoor.layout import PASSIVE

    env.reset(seed=4)
    u = env.unwrapped
    settle(env)
    gt = {k: bool(v[0]) for k, v in u.evaluate().items()}
    assert gt["IsKeyDoor"] and gt["VisibleKeyDoor"] and gt["PrizeVisible"] and not gt["KeyStacked"]
    d = u.block_poses()["door"]
    u.set_block("key", float(d[0]), float(d[1]), 0.0, z=0.05 + 0.02)
    u.set_block("prize", *PASSIVE.center)
    settle(env, 10)
    gt = {k: bool(v[0]) for k, v in u.evaluate().items()}
    assert gt["KeyStacked"] and not gt["VisibleKeyDoor"] and gt["PrizePassive"] and not gt["PrizeVisible"]
    u.remove_block("door")
    settle(env)
    assert not bool(u.evaluate()["IsKeyDoor"][0])


def test_same_seed_same_scene(env):
    """Placements are seeded."""
    env.reset(seed=9)
    a = env.unwrapped.block_poses()
    env.reset(seed=9)
    b = env.unwrapped.block_poses()
    env.reset(seed=10)
    c = env.unwrapped.block_poses()
    assert all(np.allclose(a[n][:3], b[n][:3]) for n in a)
    assert not np.allclose(a["key"][:3], c["key"][:3])


@pytest.mark.parametrize("seed", [11, 12, 13, 14])
def test_perception_matches_ground_truth_on_rendered_frames(env, seed):
    """Pixels in, propositions out: they agree with evaluate() on seeded scenes."""
    from perception.keydoor import detect, propositions_from
    from sim.keydoor.layout import PASSIVE

    env.reset(seed=seed)
    u = env.unwrapped
    if seed % 2:
        d = u.block_poses()["door"]
        u.set_block("key", float(d[0]), float(d[1]), 0.3, z=0.07)
    else:
        u.set_block("prize", PASSIVE.center[0] + 0.05, PASSIVE.center[1])
    settle(env, 8)
    f = u.capture_head()
    assert not u.arm_in_view(f)
    props = propositions_from(detect(f.rgb, f.depth, f.intrinsic, f.extrinsic))
    gt = {k: bool(v[0]) for k, v in u.evaluate().items() if k != "success"}
    assert props == gt


def test_perception_reports_a_removed_block_as_unseen(env):
    """A block off the table is not detected and its propositions are false."""
    from perception.keydoor import detect, propositions_from

    env.reset(seed=15)
    u = env.unwrapped
    u.remove_block("prize")
    settle(env)
    f = u.capture_head()
    dets = detect(f.rgb, f.depth, f.intrinsic, f.extrinsic)
    assert "prize" not in dets and {"key", "door"} <= set(dets)
    p = propositions_from(dets)
    assert not p["PrizeVisible"] and not p["PrizePassive"]


@pytest.mark.parametrize("seed", [21, 22])
def test_each_skill_on_seeded_scenes(env, seed):
    """StackKey, MoveKeyDoorPassive, MovePrizePassive in turn, planned from perception only."""
    from perception.keydoor import detect
    from planners.fetch.motion import ArmKinematics
    from planners.fetch.skills import plan_skill
    from sim.keydoor import env as kd

    env.reset(seed=seed)
    u = env.unwrapped
    kin = ArmKinematics(u)
    settle(env)
    expect = {"StackKey": "KeyStacked", "MoveKeyDoorPassive": "KeyDoorPassive", "MovePrizePassive": "PrizePassive"}
    for skill, pred in expect.items():
        f = u.capture_head()
        plan, _t = plan_skill(kin, skill, detect(f.rgb, f.depth, f.intrinsic, f.extrinsic), kd.ARM_CLEAR)
        from planners.fetch.motion import interpolate

        for arm, g in interpolate(kin.arm(), plan.waypoints):
            env.step(env.unwrapped.action(arm, g))
        settle(env, 15)
        assert bool(u.evaluate()[pred][0]), f"{skill} did not make {pred} true"


def test_no_proposition_flips_while_a_block_is_carried_in_front_of_the_camera(env):
    """The key, then the key–door stack, carried by the ArmDriver and stopped at six points from
    the approach to the retreat: every frame with the arm or the held block in view (the
    segmentation image says) is flagged by the self-filter, and up to the release the hold rule
    keeps every proposition as it was before the carry."""
    from experiments.keydoor_eval import STOPS, InView, Tally, carry_scene
    from planners.fetch.motion import ArmKinematics

    tally, rng = Tally(), np.random.default_rng(7)
    truth = InView(env.unwrapped)
    for seed, kind in ((31, "key carried"), (32, "stack carried")):
        env.reset(seed=seed)
        carry_scene(env, kind, rng, ArmKinematics(env.unwrapped), truth, tally)
        c = tally.carry[kind]
        assert c["frames"] == STOPS and c["held"] >= 1 and c["held block visible"] >= 1, dict(c)
        assert c["before the release"] >= STOPS - 1 and c["missed"] == 0, dict(c)
    assert not tally.flips and not tally.wrong


def test_a_cancelled_pick_lifts_straight_up_before_it_retreats(env):
    """ArmDriver.retreat from down at the key: first straight up (gripper unchanged), then away."""
    from perception.keydoor import detect
    from planners.fetch.motion import ArmKinematics
    from planners.fetch.planner import ArmDriver
    from planners.fetch.skills import HOVER, plan_skill
    from sim.keydoor import env as kd

    env.reset(seed=21)
    u = env.unwrapped
    kin = ArmKinematics(u)
    settle(env)
    f = u.capture_head()
    driver = ArmDriver(kin, np.asarray(kd.ARM_CLEAR, dtype=float))
    driver.run("Action_KeyStacked", plan_skill(kin, "StackKey", detect(f.rgb, f.depth, f.intrinsic, f.extrinsic),
                                               kd.ARM_CLEAR)[0])
    down = driver.check_at - 30  # mid-descent, gripper still open
    for _ in range(down):
        arm, g = driver.next()
        env.step(env.unwrapped.action(arm, g))
    low = kin.ee_pose()
    assert low.p[2] < HOVER - 0.05
    driver.retreat()
    lift = driver.lift(driver.target)
    assert lift and all(w.gripper == driver.gripper for w in lift)
    heights = [kin.ee_pose(w.arm).p for w in lift]
    assert all(b[2] > a[2] for a, b in zip(heights, heights[1:])) and abs(heights[-1][2] - HOVER) < 0.02
    assert all(np.hypot(*(p[:2] - low.p[:2])) < 0.03 for p in heights)  # straight up, not across the table
    assert driver.lift(np.asarray(kd.ARM_CLEAR, dtype=float)) == []  # from the clear pose: nothing to lift


def test_bt_trial_succeeds_and_its_trace_satisfies_the_mission(env, tmp_path):
    """An undisturbed trial with the compiled Ψ^KD tree: success, a satisfying trace, the files."""
    from experiments.keydoor_trial import run_trial

    s = run_trial("bt", 1, None, tmp_path, env=env)
    assert s.outcome == "SUCCESS" and s.trace_satisfies and s.ground_truth["success"]
    lines = (tmp_path / "trace.jsonl").read_text(encoding="utf-8").splitlines()
    assert len(lines) == s.ticks
    assert assert_mission_succeeded(tmp_path, MISSIONS / "keydoor.toml", rc=None)["ticks"] == s.ticks
    assert (tmp_path / "video.mp4").stat().st_size > 10_000


def test_baseline_succeeds_undisturbed_and_fails_when_a_block_moves(env, tmp_path):
    """The if-else baseline: fine without disturbance, lost when the door moves during its first task."""
    from experiments.keydoor_trial import run_trial
    from sim.keydoor.disturb import parse_disturbance

    ok = run_trial("baseline", 1, None, tmp_path / "a", env=env)
    assert ok.outcome == "SUCCESS" and ok.ground_truth["success"]
    bad = run_trial("baseline", 1, parse_disturbance("key:move-door", 1), tmp_path / "b", env=env)
    assert bad.outcome == "FAILURE" and not bad.ground_truth["success"]
    assert any("moved the door" in e for e in bad.events)


def test_bt_recovers_from_a_disturbance_during_the_key_task(env, tmp_path):
    """The door moved while the robot carries the key: the tree's action retries and the mission succeeds."""
    from experiments.keydoor_trial import run_trial
    from sim.keydoor.disturb import parse_disturbance

    s = run_trial("bt", 1, parse_disturbance("key:move-door", 1), tmp_path, env=env)
    assert any("moved the door" in e for e in s.events)
    assert s.outcome == "SUCCESS" and s.trace_satisfies and s.ground_truth["success"]
    assert_mission_succeeded(tmp_path, MISSIONS / "keydoor.toml", rc=None)


def test_recover_stacks_a_knocked_key_again_and_finishes(env, tmp_path):
    """door:knock-key while MoveKeyDoorPassive looks at the table: the recover tree re-opens ψKey
    (StackKey runs a second time), retries ψDoor, and the mission succeeds on the real robot."""
    from experiments.keydoor_trial import run_trial
    from sim.keydoor.disturb import parse_disturbance

    s = run_trial("bt", 10, parse_disturbance("door:knock-key", 10, delay=5), tmp_path, env=env, construction="recover")
    assert any("knocked the key" in e for e in s.events)
    assert sum("StackKey: attempt 1" in e for e in s.events) == 2
    assert s.outcome == "SUCCESS" and s.trace_satisfies and s.ground_truth["success"]
    assert_mission_succeeded(tmp_path, MISSIONS / "keydoor.toml", rc=None)


def test_bad_disturbance_is_a_clear_error():
    """A malformed --disturb names the choices."""
    from sim.keydoor.disturb import parse_disturbance

    with pytest.raises(ValueError, match="STAGE:KIND"):
        parse_disturbance("kitchen:explode")


def test_baseline_is_if_else_without_retry():
    """The baseline skips done skills and never repeats one."""
    from planners.baseline_keydoor import baseline_plan

    seen = {"KeyStacked": True}
    assert list(baseline_plan(lambda: seen)) == ["MoveKeyDoorPassive", "MovePrizePassive"]
    assert list(baseline_plan(lambda: {})) == ["StackKey", "MoveKeyDoorPassive", "MovePrizePassive"]


@pytest.mark.parametrize("perturb", [3, 8, 13])
def test_the_stack_is_carried_as_one_piece_on_perturbed_scenes(env, perturb):
    """MoveKeyDoorPassive on perturbed scenes (friction, mass, sizes, base, head), the key up to 8 mm
    off the door's centre: both blocks arrive in the passive region, the key still on the door."""
    from bench.keydoor import Job, skill_alone
    from sim.keydoor.perturb import Perturbation

    try:
        r = skill_alone(env, Job("skill", "MoveKeyDoorPassive", 40000 + perturb, perturb))
        ev = {k: bool(v[0]) for k, v in env.unwrapped.evaluate().items()}
    finally:
        env.unwrapped.perturb(Perturbation())  # the module's other tests use the nominal scene
    assert r["ok"], r["why"]
    assert ev["KeyDoorPassive"] and ev["KeyStacked"]


def test_every_disturbance_kind_does_what_it_says(env):
    """Each KIND on the real sim: moves land upright in the active region ≥ MIN_MOVE away, the stack
    moves as one, a knock unstacks, a removal takes the block off the table; a snatch with the
    gripper empty does nothing and stays due, and fires once the pads hold the block."""
    from perception.keydoor import detect
    from planners.fetch.motion import ArmKinematics
    from planners.fetch.planner import ArmDriver
    from planners.fetch.skills import plan_skill
    from sim.keydoor import env as kd
    from sim.keydoor.disturb import KINDS, MIN_MOVE, NOTHING_HELD, parse_disturbance
    from sim.keydoor.layout import ACTIVE

    u = env.unwrapped

    for kind in KINDS:
        before = stacked_scene(env, 41)
        d = parse_disturbance(f"key:{kind}", seed=3, delay=1)
        assert not d.due(0, set())  # the stage starts at tick 1; a snatch is due from then (it counts the hold)
        assert d.due(1, {"Action_KeyStacked"}) == (kind == "snatch")
        assert d.due(2, {"Action_KeyStacked"})
        what = d.apply(u, 2)
        settle(env, 15)
        after, ev = u.block_poses(), {k: bool(v[0]) for k, v in u.evaluate().items()}
        verb, _, block = kind.partition("-")
        if kind == "snatch":
            assert what is None and d.fired_at is None and d.due(3, {"Action_KeyStacked"})  # empty gripper: waits
            assert not d.due(4, set())  # … only while the stage's action runs
            continue
        assert what and d.fired_at == 2
        if verb == "move":
            for b in (["key", "door"] if block == "stack" else [block]):
                assert np.hypot(*(after[b][:2] - before[b][:2])) >= MIN_MOVE - 0.01, kind
                assert ACTIVE.contains(float(after[b][0]), float(after[b][1])), kind
            if block == "stack":
                assert ev["KeyStacked"]
        elif verb == "knock":
            assert not ev["KeyStacked"] and ev["IsKeyDoor"]
        elif verb == "remove":
            assert after[block][2] < 0 and not ev["IsKeyDoor" if block != "prize" else "PrizeVisible"]

    # snatch, with the pads closed on the stack's door (MoveKeyDoorPassive's grasp)
    stacked_scene(env, 41)
    kin = ArmKinematics(u)
    f = u.capture_head()
    driver = ArmDriver(kin, np.asarray(kd.ARM_CLEAR, dtype=float))
    driver.run("Action_KeyDoorPassive", plan_skill(kin, "MoveKeyDoorPassive", detect(f.rgb, f.depth, f.intrinsic,
                                                                                      f.extrinsic), kd.ARM_CLEAR)[0])
    d = parse_disturbance("door:snatch", seed=3, delay=3)  # on the 3rd tick of the hold
    fired, ticks, holding = None, 0, []
    while driver.busy and fired is None:
        for _ in range(10):
            arm, g = driver.next()
            env.step(u.action(arm, g))
        ticks += 1
        holding.append(u.held_block() is not None)
        if d.due(ticks, {"Action_KeyDoorPassive"}):
            fired = d.apply(u, ticks)
    assert fired and "snatched the door" in fired and d.fired_at == ticks > 2  # waited for the grasp
    assert sum(holding) == 3 and holding[-3:] == [True] * 3  # and for the 3rd tick of the hold
    door = u.block_poses()["door"]
    assert ACTIVE.contains(float(door[0]), float(door[1])) and u.held_block() != "door"  # set down, out of the hand

    # the same over the sim service's control requests (the study asks once per tick)
    from services.sim import KeydoorSim

    sim = KeydoorSim(env, 41)  # its reset builds the scene anew: the kinematics are bound to the new robot
    stacked_scene(env, 41)
    kin = ArmKinematics(u)
    driver = ArmDriver(kin, np.asarray(kd.ARM_CLEAR, dtype=float))
    f = u.capture_head()
    driver.run("Action_KeyDoorPassive", plan_skill(kin, "MoveKeyDoorPassive", detect(f.rgb, f.depth, f.intrinsic,
                                                                                      f.extrinsic), kd.ARM_CLEAR)[0])
    replies, held = [], 0
    while driver.busy and not (replies and "snatched" in replies[-1]):
        for _ in range(10):
            arm, g = driver.next()
            env.step(u.action(arm, g))
        held += u.held_block() is not None
        ok, text = sim.control({"op": "disturb", "kind": "snatch", "seed": 3, "hold": 2})
        replies.append(text)
    assert ok and "snatched the door" in replies[-1] and held == 2 and sim.pending is None
    assert all(r.endswith(NOTHING_HELD) for r in replies[:-1]) and len(replies) > 2


def test_a_carry_stopped_on_its_way_puts_the_stack_back_where_it_was_picked(env):
    """ArmDriver.retreat mid-carry (the tree halted MoveKeyDoorPassive): the stack goes back to
    its pick spot in the active region, key still on the door, not dropped between the regions."""
    from perception.keydoor import detect
    from planners.fetch.motion import ArmKinematics
    from planners.fetch.planner import ArmDriver
    from planners.fetch.skills import plan_skill
    from sim.keydoor import env as kd
    from sim.keydoor.layout import ACTIVE

    u = env.unwrapped
    start = stacked_scene(env, 43)["door"][:2].copy()
    kin = ArmKinematics(u)
    f = u.capture_head()
    driver = ArmDriver(kin, np.asarray(kd.ARM_CLEAR, dtype=float))
    plan, _t = plan_skill(kin, "MoveKeyDoorPassive", detect(f.rgb, f.depth, f.intrinsic, f.extrinsic), kd.ARM_CLEAR)
    driver.run("Action_KeyDoorPassive", plan)
    moved = 0.0
    while driver.busy and moved < 0.08:  # on its way: 8 cm from the pick spot
        arm, g = driver.next()
        env.step(u.action(arm, g))
        moved = float(np.hypot(*(u.block_poses()["door"][:2] - start)))
    assert driver.carrying and moved >= 0.08
    driver.retreat()
    while driver.busy:
        arm, g = driver.next()
        env.step(u.action(arm, g))
    settle(env, 15)
    door = u.block_poses()["door"]
    ev = {k: bool(v[0]) for k, v in u.evaluate().items()}
    assert np.hypot(*(door[:2] - start)) < 0.02 and ACTIVE.contains(float(door[0]), float(door[1]))
    assert ev["KeyStacked"] and driver.at_clear and not driver.carrying

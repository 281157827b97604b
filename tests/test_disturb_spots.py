"""Where a disturbance puts a block: from the seed and the scene's initial layout only (issue 21,
item 3). Pure tests on a stand-in env (no simulator), and one on the real one (``sim``)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.keydoor.disturb import (
    CLEAR,
    EDGE,
    MIN_MOVE,
    knock_angle,
    landing_spot,
    landing_yaw,
    parse_disturbance,
)
from sim.keydoor.layout import ACTIVE, BLOCKS, PASSIVE, sample_placements

MOVES = (["key"], ["door"], ["prize"], ["key", "door"])


def layout(seed: int) -> dict[str, np.ndarray]:
    """The initial poses of ``seed``'s scene as the env lays it out ([x, y, yaw] is enough here)."""
    return {n: np.array(v) for n, v in sample_placements(np.random.default_rng(seed)).items()}


class FakeEnv:
    """What Disturbance.apply touches of FetchKeyDoorEnv: the blocks' poses now and at reset."""

    def __init__(self, initial: dict, current: dict, held: str | None = None) -> None:
        self.initial_poses = {n: np.array([p[0], p[1], 0.02, 1, 0, 0, 0], dtype=float) for n, p in initial.items()}
        self.now = {n: np.array([p[0], p[1], 0.02, 1, 0, 0, 0], dtype=float) for n, p in current.items()}
        self.half = {n: s.half for n, s in BLOCKS.items()}
        self.held, self.sets = held, []

    def block_poses(self) -> dict:
        return {n: p.copy() for n, p in self.now.items()}

    def set_block(self, name, x, y, yaw=0.0, z=None) -> None:
        self.sets.append((name, x, y, yaw, z))
        self.now[name][:2] = x, y

    def held_block(self):
        return self.held

    def remove_block(self, name) -> None:
        self.sets.append((name, "removed"))


def scrambled(initial: dict, seed: int) -> dict:
    """Other current poses than the initial ones: every block somewhere else on the table."""
    rng = np.random.default_rng(seed)
    return {n: (float(rng.uniform(ACTIVE.x0, PASSIVE.x1)), float(rng.uniform(ACTIVE.y0, PASSIVE.y1))) for n in initial}


@pytest.mark.parametrize("kind", ["key:move-key", "door:move-door", "prize:move-prize", "key:move-stack",
                                  "door:knock-key", "door:snatch"])
def test_the_same_seed_and_layout_land_a_block_at_the_same_spot_whatever_the_poses_now(kind):
    """Fired from three different current scenes (as the initial layout, and two scrambled ones),
    the same disturbance sets the same block(s) to the same x, y and yaw; a knock's only
    dependence on now is the door's position (the key lands at the same offset from it)."""
    for seed in (1, 5, 17):
        initial = layout(seed)
        runs = []
        for now in (initial, scrambled(initial, 100 + seed), scrambled(initial, 200 + seed)):
            env = FakeEnv(initial, now, held="door")
            d = parse_disturbance(kind, seed=seed, delay=1)
            assert d.apply(env, 3)
            if kind.endswith("knock-key"):
                door = env.now["door"]
                runs.append([(n, round(x - door[0], 12), round(y - door[1], 12), yaw) for n, x, y, yaw, _z in env.sets])
            else:
                runs.append(env.sets)
        assert runs[0] == runs[1] == runs[2], (kind, seed)


def test_the_spot_does_not_depend_on_the_current_poses_only_on_the_initial_ones():
    """landing_spot sees only the initial layout; an env without one (not a FetchKeyDoorEnv) falls
    back to the poses now."""
    initial = layout(3)
    a = FakeEnv(initial, scrambled(initial, 1))
    b = FakeEnv(initial, scrambled(initial, 2))
    for env in (a, b):
        parse_disturbance("@0:move-door", seed=3).apply(env, 0)
    assert a.sets == b.sets
    assert a.sets[0][1:3] == landing_spot(3, a.initial_poses, ["door"])
    c = FakeEnv(initial, scrambled(initial, 1))
    c.initial_poses = {}
    parse_disturbance("@0:move-door", seed=3).apply(c, 0)
    assert c.sets[0][1:3] == landing_spot(3, scrambled(initial, 1), ["door"])


def test_different_seeds_give_different_spots():
    """Over 200 seeds on one layout, and over 200 seeds each with its own layout: no two spots
    (nor yaws, nor knock directions) alike."""
    initial = layout(0)
    for moved in MOVES:
        spots = {landing_spot(s, initial, moved) for s in range(200)}
        assert len(spots) == 200, moved
        assert len({landing_spot(s, layout(s), moved) for s in range(200)}) == 200, moved
    assert len({landing_yaw(s, "door") for s in range(200)}) == 200
    assert len({knock_angle(s, initial)[0] for s in range(200)}) == 200
    # … and one seed's blocks go to different spots
    assert len({landing_spot(7, initial, m) for m in MOVES}) == len(MOVES)


def test_the_spot_keeps_its_promises_over_many_seeds():
    """Over 500 seeds × key, door, prize, stack: the spot lies in the active region ≥ EDGE inside
    it, ≥ MIN_MOVE from the moved block's initial spot and more than CLEAR from the other blocks'
    (rule 2, always); more than CLEAR from all three initial spots, the moved block's own included
    (rule 1), in ≥ 97 % of them; the yaw in ±0.6. A knock lands the key inside the active region
    and clear of the prize's initial spot (with the door at its initial spot) in ≥ 99 %."""
    rule1 = total = knocks = 0
    for seed in range(500):
        initial = layout(seed)
        for moved in MOVES:
            x, y = landing_spot(seed, initial, moved)
            assert ACTIVE.contains(x, y, EDGE - 1e-9), (seed, moved)
            dist = {n: float(np.hypot(x - p[0], y - p[1])) for n, p in initial.items()}
            assert dist[moved[-1]] >= MIN_MOVE, (seed, moved)
            assert all(d > CLEAR for n, d in dist.items() if n not in moved), (seed, moved, dist)
            rule1 += min(dist.values()) > CLEAR
            total += 1
            assert landing_spot(seed, initial, moved) == (x, y)  # a function: the same again
        assert abs(landing_yaw(seed, "prize")) <= 0.6
        ang, yaw = knock_angle(seed, initial)
        r = BLOCKS["door"].half[0] + BLOCKS["key"].half[0] + 0.03
        k = initial["door"][:2] + r * np.array([np.cos(ang), np.sin(ang)])
        knocks += ACTIVE.contains(*k, BLOCKS["key"].half[0]) and np.hypot(*(k - initial["prize"][:2])) > CLEAR
        assert abs(yaw) <= 0.5
    assert rule1 >= 0.97 * total, rule1 / total
    assert knocks >= 0.99 * 500


@pytest.mark.sim
def test_move_door_lands_at_the_same_spot_from_different_scenes_in_the_real_env():
    """The real env, seed 6: move-door fired once from the scene as reset (after a few steps), and
    once after the key was stacked on the door and the prize pushed aside, lands the door at the
    same x, y, yaw (to float32 rounding of the pose: bitwise here); initial_poses is the reset
    layout."""
    from sim.keydoor import env as kd
    from sim.keydoor.env import make_env

    env = make_env()
    try:
        u = env.unwrapped

        def steps(n: int) -> None:
            for _ in range(n):
                env.step(u.action(kd.ARM_CLEAR, 1.0))

        got = []
        for scene in ("as reset", "stacked"):
            env.reset(seed=6)
            start = {n: p.copy() for n, p in u.initial_poses.items()}
            placed = sample_placements(np.random.default_rng(6))
            for n, (x, y, _yaw) in placed.items():
                assert np.allclose(start[n][:2], [x, y], atol=1e-6)
            steps(5)
            if scene == "stacked":
                p = u.block_poses()
                u.set_block("key", float(p["door"][0]), float(p["door"][1]), 0.0,
                            z=2 * u.half["door"][2] + u.half["key"][2] + 0.001)
                u.set_block("prize", float(p["prize"][0]) + 0.03, float(p["prize"][1]) - 0.02, 0.3)
                steps(12)
            before = u.block_poses()
            what = parse_disturbance("@0:move-door", seed=6).apply(u, 0)
            door = u.block_poses()["door"]
            got.append(door.copy())
            assert what and "moved the door" in what
            assert np.hypot(*(door[:2] - before["door"][:2])) >= MIN_MOVE
            steps(10)
            after = u.block_poses()["door"]
            assert ACTIVE.contains(float(after[0]), float(after[1])) and abs(after[2] - u.half["door"][2]) < 0.005
            for n, p in u.initial_poses.items():  # a disturbance does not touch the initial layout
                assert np.array_equal(p, start[n])
        assert np.array_equal(got[0], got[1]), got
    finally:
        env.close()

"""Sim checkpoints (issue 21, item 4's building block): sim.keydoor.checkpoint.Checkpoint.

The file and format parts run without the simulator; the world's round trip (``sim``) runs
the real env: a perturbed scene, the arm sweeping, the door moved and the prize removed,
checkpointed to a file and restored into freshly made envs.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from sim.keydoor.checkpoint import VERSION, Checkpoint, _flatten, _read, _unflatten

# ---------------------------------------------------------------- without the simulator


def test_extra_round_trips_through_json_and_arrays_without_pickle():
    """None, bool, int, float, str, lists, dicts and numpy arrays (their dtype and shape kept)
    come back as they went in; other objects are refused, not pickled."""
    extra = {"step": 7, "t": 0.35, "name": "sim", "none": None, "ok": True, "arm": np.arange(7, dtype=np.float64) / 3,
             "img": np.ones((2, 3), dtype=np.float32), "events": ["a", "b"], "pending": {"kind": "snatch", "n": [1, 2]},
             "np_scalar": np.float32(1.5)}
    arrays: dict = {}
    meta = json.loads(json.dumps(_flatten(extra, "x", arrays)))
    back = _unflatten(meta, arrays, np.array)
    assert back["arm"].dtype == np.float64 and np.array_equal(back["arm"], extra["arm"])
    assert back["img"].dtype == np.float32 and back["img"].shape == (2, 3)
    assert {k: v for k, v in back.items() if k not in ("arm", "img")} == {
        "step": 7, "t": 0.35, "name": "sim", "none": None, "ok": True, "events": ["a", "b"],
        "pending": {"kind": "snatch", "n": [1, 2]}, "np_scalar": 1.5}
    with pytest.raises(TypeError):
        _flatten({"obj": object()}, "x", {})
    with pytest.raises(TypeError):
        _flatten({1: "int key"}, "x", {})


def test_bytes_that_are_not_a_checkpoint_of_this_version_are_refused():
    with pytest.raises(ValueError, match="not a key-door sim checkpoint"):
        _read(b"garbage")
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.frombuffer(json.dumps({"v": VERSION + 1}).encode(), dtype=np.uint8))
    with pytest.raises(ValueError, match="version"):
        _read(buf.getvalue())


def test_save_is_atomic_and_load_reads_it_back(tmp_path, monkeypatch):
    """save writes a temporary file and renames it over the checkpoint: afterwards no temporary
    is left; a write that fails before the rename leaves the old checkpoint whole."""
    path = tmp_path / "run" / "sim.ckpt"
    Checkpoint.save(path, b"first")
    Checkpoint.save(path, b"second")
    assert Checkpoint.load(path) == b"second"
    assert sorted(p.name for p in path.parent.iterdir()) == ["sim.ckpt"]

    import os

    def boom(*_a, **_k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        Checkpoint.save(path, b"third")
    assert Checkpoint.load(path) == b"second"
    assert sorted(p.name for p in path.parent.iterdir()) == ["sim.ckpt"]
    with pytest.raises(FileNotFoundError):
        Checkpoint.load(tmp_path / "none.ckpt")


# ---------------------------------------------------------------- the real world


def _snap(u) -> dict[str, np.ndarray]:
    robot = u.agent.robot
    return {"blocks": np.concatenate([p for _n, p in sorted(u.block_poses().items())]),
            "qpos": robot.get_qpos()[0].numpy().copy(), "qvel": robot.get_qvel()[0].numpy().copy(),
            "root": robot.pose.raw_pose[0].numpy().copy()}


def _diff(a: dict, b: dict) -> dict[str, float]:
    return {k: float(np.abs(a[k].astype(np.float64) - b[k]).max()) for k in a}


@pytest.mark.sim
def test_a_restored_world_goes_on_like_the_live_one(tmp_path):
    """A perturbed scene (seed 8, Perturbation.draw(5): other block sizes, so the restore rebuilds
    the scene), the arm sweeping towards a goal (the gripper closing from step 30), the door moved
    at step 25 and the prize removed at step 28; at step 35 a checkpoint.

    - Without resync (``capture(…, resync=False)``): a fresh env restored from it has the same
      block poses, qpos, qvel bitwise, but stepping both on with the same commands parts them by
      float32 rounding: measured max |Δ| over 40 steps 7.8e-6 m in block poses, 5.0e-6 rad in
      qpos (asserted < 1e-4), 8.2e-3 rad/s in joint velocities (asserted < 0.1), 0 in the root.
    - With resync (the default): the live env is set to the state it captured; a fresh env
      restored from the file then goes on *bitwise* identical to the live one for 40 steps
      (block poses, qpos, qvel, root pose), and the env's own state (seed, perturbation,
      initial_poses, head, step counts) and the caller's ``extra`` come back; the head camera's
      frames (rgb, depth, calibration, sim time) are the same then."""
    from sim.keydoor import env as kd
    from sim.keydoor.disturb import parse_disturbance
    from sim.keydoor.env import make_env
    from sim.keydoor.perturb import Perturbation

    clear = np.asarray(kd.ARM_CLEAR, dtype=float)
    goal = clear + np.array([0.5, 0.3, 0.0, -0.4, 0.0, 0.3, 0.0])

    def cmd(i: int) -> tuple[np.ndarray, float]:
        return clear + min(1.0, i / 60) * (goal - clear), (1.0 if i < 30 else -1.0)

    envs = []
    try:
        live = make_env()
        envs.append(live)
        u = live.unwrapped
        u.perturb(Perturbation.draw(5))
        live.reset(seed=8)
        for i in range(35):
            if i == 25:
                assert "moved the door" in parse_disturbance("@0:move-door", seed=8).apply(u, i)
            if i == 28:
                parse_disturbance("@0:remove-prize", seed=8).apply(u, i)
            live.step(u.action(*cmd(i)))
        arm, grip = cmd(34)
        extra = {"step": 35, "arm": arm, "gripper": grip, "events": ["moved", "removed"]}

        # ---- without resync: close, not bitwise
        raw = Checkpoint.capture(live, extra, resync=False)
        near = make_env()
        envs.append(near)
        Checkpoint.restore(near, raw)
        assert all(v == 0.0 for v in _diff(_snap(u), _snap(near.unwrapped)).values())
        worst = {"blocks": 0.0, "qpos": 0.0, "qvel": 0.0, "root": 0.0}
        for i in range(35, 75):
            live.step(u.action(*cmd(i)))
            near.step(near.unwrapped.action(*cmd(i)))
            worst = {k: max(v, d) for (k, v), d in zip(worst.items(), _diff(_snap(u), _snap(near.unwrapped)).values())}
        print("without resync, max |Δ| over 40 steps:", worst)
        assert worst["blocks"] < 1e-4 and worst["qpos"] < 1e-4 and worst["qvel"] < 0.1, worst

        # ---- with resync: bitwise, through a file
        arm, grip = cmd(74)
        extra = {"step": 75, "arm": arm, "gripper": grip, "events": ["moved", "removed"]}
        data = Checkpoint.capture(live, extra)
        Checkpoint.save(tmp_path / "sim.ckpt", data)
        fresh = make_env()
        envs.append(fresh)
        f = fresh.unwrapped
        back = Checkpoint.restore(fresh, Checkpoint.load(tmp_path / "sim.ckpt"))
        assert back["step"] == 75 and back["gripper"] == -1.0 and back["events"] == ["moved", "removed"]
        assert np.array_equal(back["arm"], arm) and back["arm"].dtype == np.float64
        info = Checkpoint.info(data)
        assert info["seed"] == 8 and info["elapsed_steps"] == 75 and info["extra"]["step"] == 75
        assert f.perturbation == u.perturbation and f.half == u.half
        assert (f.head_pan, f.head_tilt) == (u.head_pan, u.head_tilt)
        assert int(f.elapsed_steps[0]) == int(u.elapsed_steps[0]) == 75  # (ManiSkill's TimeLimitWrapper counts on it)
        assert set(f.initial_poses) == set(u.initial_poses)
        assert all(np.array_equal(f.initial_poses[n], u.initial_poses[n]) for n in u.initial_poses)
        assert np.array_equal(f.agent.robot.get_drive_targets().numpy(), u.agent.robot.get_drive_targets().numpy())
        a, b = _snap(u), _snap(f)
        assert all(np.array_equal(a[k], b[k]) for k in a)
        assert b["blocks"][2 * 7] > 2.0  # the prize (sorted: door, key, prize) still removed, metres off the table
        for i in range(75, 115):
            live.step(u.action(*cmd(i)))
            fresh.step(f.action(*cmd(i)))
            a, b = _snap(u), _snap(f)
            assert all(np.array_equal(a[k], b[k]) for k in a), (i, _diff(a, b))
        assert f.evaluate()["IsKeyDoor"].item() == u.evaluate()["IsKeyDoor"].item()
        fa, fb = u.capture_head(), f.capture_head()  # what perception would get: the same frame
        assert np.array_equal(fa.rgb, fb.rgb) and np.array_equal(fa.depth, fb.depth)
        assert np.array_equal(fa.extrinsic, fb.extrinsic) and fa.sim_time == fb.sim_time == 115 / 20
    finally:
        for e in envs:
            e.close()

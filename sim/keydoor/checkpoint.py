"""Checkpoints of the key-door sim: its whole world as bytes, and back into a fresh env.

The sim service writes one every few sim seconds and, restarted, resumes from the last one
instead of a fresh scene (issue 21, item 4)::

    from sim.keydoor.checkpoint import Checkpoint
    from sim.keydoor.env import make_env

    data = Checkpoint.capture(env, {"step": sim.step, "arm": sim.arm, "gripper": sim.gripper})
    Checkpoint.save("/var/lib/ltlfbt/sim.ckpt", data)      # atomic: tmp file + fsync + os.replace

    env = make_env()                                       # … in the restarted process
    extra = Checkpoint.restore(env, Checkpoint.load("/var/lib/ltlfbt/sim.ckpt"))
    sim.step, sim.arm, sim.gripper = extra["step"], extra["arm"], extra["gripper"]

What a checkpoint holds:

- ManiSkill's ``get_state_dict()``: every non-static actor (the three blocks, removed ones
  too — a removed block is parked below the table, so its pose is in there; the kinematic
  region plates) as pose + linear and angular velocity, and every articulation (the Fetch)
  as root pose + velocities, qpos and qvel; the controllers' state when they keep one (our
  ``pd_joint_pos`` controllers keep none: their target is the action of each step);
- the robot's joint drive targets and drive velocity targets (what the last step's action
  set; the next step's action sets them anew, so they only matter to a reader between steps);
- the env's own state: the episode seed, the perturbation (block sizes, friction, mass, base
  and head offsets), ``initial_poses`` (the layout disturbances draw against), the head
  pan/tilt, ManiSkill's ``elapsed_steps`` (which ManiSkill's TimeLimitWrapper of ``make_env()``
  counts with; a gymnasium ``TimeLimit``'s own count too, when the env has one);
- ``extra``: whatever the caller keeps (the service's step count, held arm/gripper command,
  pending disturbance…): a dict of str keys whose values are None, bool, int, float, str,
  numpy arrays (any numeric dtype) or lists/dicts of these.

What it does not hold: PhysX's internal solver and contact state (contact caches, friction
anchors, the broadphase's pair order, warm-start impulses). ManiSkill's state API has no
access to them; a restored world starts them afresh, as a ``set_state`` on the live env would.
How closely a restored run follows the original is measured in tests/test_checkpoint.py (and
reported in its docstring): a world restored into a fresh env goes on bitwise like the live
one when the live one was resynced to the state it captured (``capture(…, resync=True)``, the
default); see :meth:`Checkpoint.capture`.

The format: an ``.npz`` (``np.savez``, no pickle) with one array per state tensor and a JSON
header (``__meta__``) for the rest; :data:`VERSION` in the header. Restore refuses another
version.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["VERSION", "Checkpoint"]

VERSION = 1
_META = "__meta__"


class Checkpoint:
    """Capture and restore a FetchKeyDoor-v1 env's world (all static methods; the bytes are the
    checkpoint)."""

    @staticmethod
    def capture(sim_env, extra: dict | None = None, *, resync: bool = True) -> bytes:
        """The world of ``sim_env`` (the gym env of ``make_env()`` or its ``.unwrapped``) now, and
        ``extra``, as bytes. Call it between steps (not from inside one).

        ``resync`` (default): also set ``sim_env`` itself to the captured state, so that the
        live run goes on from exactly what a restored one starts from. Without it a run
        restored from the checkpoint parts from the live one at float32 rounding on the first
        step (tests/test_checkpoint.py, 40 steps on: ≤ 8e-6 m / rad in block poses and qpos,
        ≤ 8e-3 rad/s in joint velocities): setting the state is not a no-op for PhysX (the
        state read back is not all of what it integrates from). With it both go on bitwise alike.
        The price: a run that checkpoints differs by that rounding from one that never does,
        so a run is reproducible when it checkpoints at the same sim steps (schedule
        checkpoints by sim step, not by wall time)."""
        u = sim_env.unwrapped
        arrays: dict[str, np.ndarray] = {}
        meta: dict[str, Any] = {"v": VERSION}
        state = u.get_state_dict()
        if resync:
            u.set_state_dict(state)
        meta["state"] = _flatten(state, "s", arrays)
        robot = u.agent.robot
        arrays["drive_targets"] = _np(robot.get_drive_targets())
        arrays["drive_velocities"] = _np(robot.get_drive_velocities())
        meta["env"] = {
            "seed": int(u._episode_seed[0]),
            "perturbation": asdict(u.perturbation),
            "head": [float(u.head_pan), float(u.head_tilt)],
            "elapsed_steps": int(u.elapsed_steps[0]),
            "time_limit_steps": _time_limit(sim_env, None),
        }
        meta["initial_poses"] = _flatten({n: np.asarray(p) for n, p in u.initial_poses.items()}, "i", arrays)
        meta["extra"] = _flatten(dict(extra or {}), "x", arrays)
        buf = io.BytesIO()
        arrays[_META] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        np.savez(buf, **arrays)
        return buf.getvalue()

    @staticmethod
    def restore(sim_env, data: bytes) -> dict:
        """Put the world of ``data`` into ``sim_env`` (a fresh ``make_env()`` or any FetchKeyDoor
        env): apply the checkpoint's perturbation, reset with its seed (which rebuilds the scene
        when block sizes differ), set the state, the drive targets and the env's own state; the
        ``extra`` the checkpoint was captured with. ValueError on bytes that are not a checkpoint
        of this version."""
        import torch

        from .perturb import Perturbation

        arrays, meta = _read(data)
        u = sim_env.unwrapped
        env = meta["env"]
        p = dict(env["perturbation"])
        p["size"] = {n: tuple(v) for n, v in p["size"].items()}
        p["base"], p["head"] = tuple(p["base"]), tuple(p["head"])
        u.perturb(Perturbation(**p))
        sim_env.reset(seed=env["seed"])
        state = _unflatten(meta["state"], arrays, torch.from_numpy)
        u.set_state_dict(state)
        robot = u.agent.robot
        joints = robot.get_active_joints()
        robot.set_joint_drive_targets(torch.from_numpy(arrays["drive_targets"]), joints)
        robot.set_joint_drive_velocity_targets(torch.from_numpy(arrays["drive_velocities"]), joints)
        u.head_pan, u.head_tilt = env["head"]
        u.initial_poses = _unflatten(meta["initial_poses"], arrays, np.array)
        u._elapsed_steps[:] = env["elapsed_steps"]
        if env["time_limit_steps"] is not None:
            _time_limit(sim_env, env["time_limit_steps"])
        return _unflatten(meta["extra"], arrays, np.array)

    @staticmethod
    def info(data: bytes) -> dict:
        """What a checkpoint says about itself without an env: ``seed``, ``elapsed_steps``,
        ``perturbation`` … (its ``env`` header) and its ``extra``."""
        arrays, meta = _read(data)
        return dict(meta["env"], extra=_unflatten(meta["extra"], arrays, np.array))

    @staticmethod
    def save(path: str | os.PathLike, data: bytes) -> None:
        """Write ``data`` to ``path`` atomically: a temporary file in the same directory, flushed
        to disk, then renamed over ``path`` — a reader (or a restart after a crash mid-write) sees
        the old checkpoint or the new one, whole."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        try:  # the rename itself durable
            dfd = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:
            pass

    @staticmethod
    def load(path: str | os.PathLike) -> bytes:
        """The bytes of the checkpoint at ``path`` (FileNotFoundError when there is none)."""
        return Path(path).read_bytes()


# ---- (de)serialisation without pickle: tensors and arrays into the npz, the rest into JSON


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.array(x)  # a copy, in its own dtype (float32 state stays float32: exact)


def _flatten(obj, key: str, arrays: dict) -> Any:
    """``obj`` as JSON, its tensors and arrays stored in ``arrays`` under ``key``-derived names."""
    if hasattr(obj, "detach") or isinstance(obj, np.ndarray):
        arr = _np(obj)
        if arr.dtype == object:
            raise TypeError(f"{key}: object arrays are not checkpointed")
        arrays[key] = arr
        return {"__array__": key}
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise TypeError(f"{key}: only str keys are checkpointed")
        if "__array__" in obj:
            raise ValueError(f"{key}: '__array__' is a reserved key")
        return {k: _flatten(v, f"{key}/{k}", arrays) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_flatten(v, f"{key}/{i}", arrays) for i, v in enumerate(obj)]
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"{key}: a {type(obj).__name__} is not checkpointed (None, bool, int, float, str, arrays, "
                    "lists and dicts are)")


def _unflatten(obj, arrays: dict, as_array) -> Any:
    if isinstance(obj, dict):
        if set(obj) == {"__array__"}:
            return as_array(arrays[obj["__array__"]])
        return {k: _unflatten(v, arrays, as_array) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unflatten(v, arrays, as_array) for v in obj]
    return obj


def _read(data: bytes) -> tuple[dict, dict]:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop(_META).tobytes().decode())
    except Exception as exc:  # not an npz, no header, bad JSON
        raise ValueError(f"not a key-door sim checkpoint: {exc}") from exc
    if meta.get("v") != VERSION:
        raise ValueError(f"checkpoint version {meta.get('v')!r}, this code reads {VERSION}")
    return arrays, meta


def _time_limit(sim_env, steps: int | None) -> int | None:
    """The gymnasium TimeLimit wrapper's step count (set it when ``steps`` is given); None
    without one."""
    e = sim_env
    while e is not None and e is not getattr(e, "unwrapped", None):
        if hasattr(e, "_elapsed_steps") and hasattr(e, "_max_episode_steps"):
            if steps is not None:
                e._elapsed_steps = steps
            return int(e._elapsed_steps) if e._elapsed_steps is not None else None
        e = getattr(e, "env", None)
    return None

"""Disturbances of the key-door scene — the paper's person "removing or moving blocks".

A disturbance is ``STAGE:KIND``:

- STAGE is ``key``, ``door`` or ``prize`` (fires ``delay`` ticks after that task's action
  first runs, i.e. while the robot is busy with it; ``delay`` None draws it uniformly over
  the action's first :data:`STAGE_TICKS` ticks from the seed) or ``@N`` (fires at tick N);
  a ``snatch`` counts its ``delay`` in the ticks the gripper holds a block instead (drawn
  over the :data:`HOLD_TICKS` of a skill's hold): a person can only snatch from the hand;
- KIND is one of
  - ``move-key``, ``move-door``, ``move-prize``: the block is put upright at a random free
    spot of the active region at least 8 cm from where it was (a key on the door moved
    away from under it drops where it was… the door alone moves);
  - ``move-stack``: key and door moved together, the key staying on the door;
  - ``snatch``: the block the gripper holds (or is closing on) is taken out of the hand and
    set down at a free spot of the active region, on the ``delay``-th tick the gripper holds
    a block while the stage's action runs (until then it waits; a key on the door falls);
  - ``knock-key``: the key is knocked off the door onto the table beside it;
  - ``remove-key``, ``remove-door``, ``remove-prize``: the block is taken away for good.

Every disturbance fires once and is seeded: the same seed moves blocks to the same spots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .layout import ACTIVE, BLOCKS

__all__ = ["KINDS", "MIN_MOVE", "HOLD_TICKS", "NOTHING_HELD", "STAGES", "STAGE_TICKS", "Disturbance", "parse_disturbance"]

STAGES = {"key": "Action_KeyStacked", "door": "Action_KeyDoorPassive", "prize": "Action_PrizePassive"}
MIN_MOVE = 0.08  # m: a moved block lands at least this far from where it was
NOTHING_HELD = "nothing in the gripper to snatch yet"  # what the sim answers a snatch that must wait
STAGE_TICKS = 40  # ticks a stage's action takes, about (a skill is ~45 ticks undisturbed): the window of a drawn moment
# Ticks the gripper holds the block in each skill, undisturbed (20 in StackKey, MoveKeyDoorPassive and
# MovePrizePassive alike: seeds 1-8, one process): the window of a snatch's drawn moment.
HOLD_TICKS = 20
KINDS = ("move-key", "move-door", "move-prize", "move-stack", "snatch", "knock-key", "remove-key", "remove-door",
         "remove-prize")


@dataclass(slots=True)
class Disturbance:
    """One disturbance and whether it has fired."""

    stage: str
    kind: str
    delay: int = 2
    seed: int = 0
    fired_at: int | None = None
    started_at: int | None = None
    held_ticks: int = 0  # a snatch: ticks it has seen the gripper hold a block

    @property
    def label(self) -> str:
        return f"{self.stage}:{self.kind}"

    def due(self, tick: int, running_actions: set[str]) -> bool:
        """Should it fire at ``tick``, given the actions running now?"""
        if self.fired_at is not None:
            return False
        if self.stage.startswith("@"):
            return tick >= int(self.stage[1:])
        running = STAGES[self.stage] in running_actions
        if self.started_at is None and running:
            self.started_at = tick
        if self.kind == "snatch":  # a person snatches from the hand while the stage's action works
            return running and self.started_at is not None  # its moment is counted in the hold: apply
        return self.started_at is not None and tick >= self.started_at + self.delay

    def apply(self, env, tick: int) -> str | None:
        """Do it to the scene; a line saying what happened. A ``snatch`` counts the calls at which
        the gripper holds a block and fires at the ``delay``-th; before that it does nothing and
        returns None (it stays due: call it once per tick while it is due)."""
        self.fired_at = tick
        rng = np.random.default_rng(self.seed + 7919)
        poses = env.block_poses()
        verb, _, block = self.kind.partition("-")
        if verb == "remove":
            env.remove_block(block)
            return f"tick {tick}: removed the {block}"
        if verb == "knock":
            d = poses["door"]
            ang = rng.uniform(0, 2 * np.pi)
            r = BLOCKS["door"].half[0] + BLOCKS["key"].half[0] + 0.03
            env.set_block("key", float(d[0] + r * np.cos(ang)), float(d[1] + r * np.sin(ang)), float(rng.uniform(-0.5, 0.5)))
            return f"tick {tick}: knocked the key off the door"
        if verb == "snatch":
            held = env.held_block()
            self.held_ticks += held is not None
            if held is None or self.held_ticks < self.delay:
                self.fired_at = None
                return None
            x, y = _free_spot(rng, poses, [held], poses[held])
            env.set_block(held, x, y, float(rng.uniform(-0.6, 0.6)))
            return f"tick {tick}: snatched the {held} from the gripper, set it down at ({x:.2f}, {y:.2f})"
        moved = ["key", "door"] if block == "stack" else [block]
        x, y = _free_spot(rng, poses, moved, poses[moved[-1]])
        yaw = float(rng.uniform(-0.6, 0.6))
        if block == "stack":
            d, k = poses["door"], poses["key"]
            env.set_block("door", x, y, yaw)
            env.set_block("key", float(x + k[0] - d[0]), float(y + k[1] - d[1]), yaw,
                          z=float(2 * env.half["door"][2] + env.half["key"][2] + 0.001))
            return f"tick {tick}: moved key and door together to ({x:.2f}, {y:.2f})"
        # Moving the door slides it out from under a key on it: the key drops where it was.
        env.set_block(block, x, y, yaw)
        return f"tick {tick}: moved the {block} to ({x:.2f}, {y:.2f})"


def _free_spot(rng: np.random.Generator, poses: dict, moved: list[str], here) -> tuple[float, float]:
    """A random spot of the active region ≥ 11 cm from the blocks not moved and ≥ MIN_MOVE from ``here``."""
    others = [p for n, p in poses.items() if n not in moved]
    x = y = 0.0
    for _ in range(2000):
        x = float(rng.uniform(ACTIVE.x0 + 0.05, ACTIVE.x1 - 0.05))
        y = float(rng.uniform(ACTIVE.y0 + 0.05, ACTIVE.y1 - 0.05))
        if np.hypot(x - here[0], y - here[1]) >= MIN_MOVE and all(np.hypot(x - p[0], y - p[1]) > 0.11 for p in others):
            break
    return x, y


def parse_disturbance(text: str, seed: int = 0, delay: int | None = 2) -> Disturbance:
    """``STAGE:KIND`` → Disturbance; ValueError with the choices when it is not one.
    ``delay`` None: drawn uniformly with ``seed`` from 1 … STAGE_TICKS − 1 ticks (a snatch:
    from 1 … HOLD_TICKS ticks of the hold)."""
    stage, _, kind = text.partition(":")
    if not kind or kind not in KINDS or not (stage in STAGES or (stage.startswith("@") and stage[1:].isdigit())):
        raise ValueError(
            f"bad disturbance {text!r}: write STAGE:KIND with STAGE one of {', '.join(STAGES)} or @TICK "
            f"and KIND one of {', '.join(KINDS)}"
        )
    if delay is None:
        top = HOLD_TICKS + 1 if kind == "snatch" else STAGE_TICKS
        delay = int(np.random.default_rng([seed, 0xD15]).integers(1, top))
    return Disturbance(stage, kind, delay=delay, seed=seed)

"""Disturbances of the key-door scene — the paper's "removing or moving blocks".

A disturbance is ``STAGE:KIND``:

- STAGE is ``key``, ``door`` or ``prize`` (fires ``delay`` ticks after that task's action
  first runs, i.e. while the robot is busy with it) or ``@N`` (fires at tick N);
- KIND is ``move-key``, ``move-door``, ``move-prize`` (the block is put at a random free
  spot of the active region at least 8 cm from where it was), ``remove-key``, ``remove-door``, ``remove-prize`` (the block
  is taken off the table), or ``knock-key`` (the key is knocked off the door onto the
  table beside it).

Every disturbance fires once and is seeded: the same seed moves blocks to the same spots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .layout import ACTIVE, BLOCKS

__all__ = ["KINDS", "STAGES", "Disturbance", "parse_disturbance"]

STAGES = {"key": "Action_KeyStacked", "door": "Action_KeyDoorPassive", "prize": "Action_PrizePassive"}
MIN_MOVE = 0.08  # m: a moved block lands at least this far from where it was
KINDS = ("move-key", "move-door", "move-prize", "remove-key", "remove-door", "remove-prize", "knock-key")


@dataclass(slots=True)
class Disturbance:
    """One disturbance and whether it has fired."""

    stage: str
    kind: str
    delay: int = 2
    seed: int = 0
    fired_at: int | None = None
    started_at: int | None = None

    @property
    def label(self) -> str:
        return f"{self.stage}:{self.kind}"

    def due(self, tick: int, running_actions: set[str]) -> bool:
        """Should it fire at ``tick``, given the actions running now?"""
        if self.fired_at is not None:
            return False
        if self.stage.startswith("@"):
            return tick >= int(self.stage[1:])
        if self.started_at is None and STAGES[self.stage] in running_actions:
            self.started_at = tick
        return self.started_at is not None and tick >= self.started_at + self.delay

    def apply(self, env, tick: int) -> str:
        """Do it to the scene; a line saying what happened."""
        self.fired_at = tick
        verb, block = self.kind.split("-")
        rng = np.random.default_rng(self.seed + 7919)
        poses = env.block_poses()
        if verb == "remove":
            env.remove_block(block)
            return f"tick {tick}: removed the {block}"
        if verb == "knock":
            d = poses["door"]
            ang = rng.uniform(0, 2 * np.pi)
            r = BLOCKS["door"].half[0] + BLOCKS["key"].half[0] + 0.03
            env.set_block("key", float(d[0] + r * np.cos(ang)), float(d[1] + r * np.sin(ang)), float(rng.uniform(-0.5, 0.5)))
            return f"tick {tick}: knocked the key off the door"
        others = [p for n, p in poses.items() if n != block]
        here = poses[block]
        for _ in range(2000):  # a free spot, and a real move: at least MIN_MOVE from where it was
            x = rng.uniform(ACTIVE.x0 + 0.05, ACTIVE.x1 - 0.05)
            y = rng.uniform(ACTIVE.y0 + 0.05, ACTIVE.y1 - 0.05)
            if np.hypot(x - here[0], y - here[1]) >= MIN_MOVE and all(np.hypot(x - p[0], y - p[1]) > 0.11 for p in others):
                break
        # Moving the door slides it out from under a key on it: the key drops where it was.
        env.set_block(block, float(x), float(y), float(rng.uniform(-0.6, 0.6)))
        return f"tick {tick}: moved the {block} to ({x:.2f}, {y:.2f})"


def parse_disturbance(text: str, seed: int = 0, delay: int = 2) -> Disturbance:
    """``STAGE:KIND`` → Disturbance; ValueError with the choices when it is not one."""
    stage, _, kind = text.partition(":")
    if not kind or kind not in KINDS or not (stage in STAGES or (stage.startswith("@") and stage[1:].isdigit())):
        raise ValueError(
            f"bad disturbance {text!r}: write STAGE:KIND with STAGE one of {', '.join(STAGES)} or @TICK "
            f"and KIND one of {', '.join(KINDS)}"
        )
    return Disturbance(stage, kind, delay=delay, seed=seed)

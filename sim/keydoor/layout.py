"""The key-door table layout and the ground-truth predicates, without the simulator.

World frame as ManiSkill's table scene sets it: the table top is z = 0, x grows away from
the Fetch (its base stands at x = −1.05, the table's near edge near x = −0.74), y to the
robot's left. The active region is the paper's 1 ft × 1 ft square (0.3048 m) the head
camera watches; the passive region is a marked square of the same size to its left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ACTIVE", "ARM_CLEAR", "BLOCKS", "PASSIVE", "REMOVED_Z", "TABLE_Z", "BlockSpec", "Region", "ground_truth_predicates",
           "sample_placements"]

FT = 0.3048
TABLE_Z = 0.0
# Arm joint targets of the tucked pose that leaves the head camera's view of both regions
# clear (gripper at about (-0.75, -0.55, 0.30)): the env's start pose, the planners' rest.
ARM_CLEAR = np.array([-1.165, -0.903, 0.241, 0.381, -0.172, 2.101, -1.062])
REMOVED_Z = -5.0


@dataclass(frozen=True, slots=True)
class Region:
    """An axis-aligned square on the table."""

    name: str
    x0: float
    y0: float
    x1: float
    y1: float

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True when (x, y) lies inside, at least ``margin`` from the edges."""
        return self.x0 + margin <= x <= self.x1 - margin and self.y0 + margin <= y <= self.y1 - margin

    @property
    def center(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2


ACTIVE = Region("active", -0.58, -0.20, -0.58 + FT, -0.20 + FT)
PASSIVE = Region("passive", -0.58, 0.16, -0.58 + FT, 0.16 + FT)


@dataclass(frozen=True, slots=True)
class BlockSpec:
    """Shape, half extents (x, y, z; a cylinder's radius in x) and colour of a block."""

    shape: str
    half: tuple[float, float, float]
    color: tuple[float, float, float, float]


BLOCKS: dict[str, BlockSpec] = {
    "key": BlockSpec("box", (0.02, 0.02, 0.02), (0.9, 0.05, 0.05, 1.0)),
    "door": BlockSpec("box", (0.03, 0.03, 0.025), (0.03, 0.03, 0.03, 1.0)),
    "prize": BlockSpec("cylinder", (0.022, 0.022, 0.025), (0.05, 0.15, 0.9, 1.0)),
}


def sample_placements(rng: np.random.Generator, region: Region = ACTIVE, margin: float = 0.05,
                      min_gap: float = 0.10) -> dict[str, tuple[float, float, float]]:
    """Random non-overlapping (x, y, yaw) for every block inside ``region``."""
    out: dict[str, tuple[float, float, float]] = {}
    while len(out) < len(BLOCKS):
        out.clear()
        for name in BLOCKS:
            for _ in range(200):
                x = rng.uniform(region.x0 + margin, region.x1 - margin)
                y = rng.uniform(region.y0 + margin, region.y1 - margin)
                if all(np.hypot(x - px, y - py) >= min_gap for px, py, _ in out.values()):
                    out[name] = (float(x), float(y), float(rng.uniform(-np.pi / 4, np.pi / 4)))
                    break
    return out


def ground_truth_predicates(poses: dict[str, np.ndarray]) -> dict[str, bool]:
    """The paper's propositions from block poses ([x, y, z, …]); NoErr is the planners'."""
    on_table = {n: p[2] > TABLE_Z - 0.05 for n, p in poses.items()}
    k, d, pz = poses["key"], poses["door"], poses["prize"]
    door_top = TABLE_Z + 2 * BLOCKS["door"].half[2]
    stacked = (
        on_table["key"] and on_table["door"]
        and np.hypot(k[0] - d[0], k[1] - d[1]) < BLOCKS["door"].half[0] + 0.01
        and abs(k[2] - (door_top + BLOCKS["key"].half[2])) < 0.015
    )
    apart = np.hypot(k[0] - d[0], k[1] - d[1]) > BLOCKS["key"].half[0] + BLOCKS["door"].half[0] + 0.005
    in_active = {n: on_table[n] and ACTIVE.contains(p[0], p[1]) for n, p in poses.items()}
    in_passive = {n: on_table[n] and PASSIVE.contains(p[0], p[1]) for n, p in poses.items()}
    return {
        "KeyStacked": bool(stacked),
        "IsKeyDoor": bool(on_table["key"] and on_table["door"]),
        "VisibleKeyDoor": bool(in_active["key"] and in_active["door"] and apart),
        "KeyDoorPassive": bool(in_passive["key"] and in_passive["door"]),
        "PrizePassive": bool(in_passive["prize"]),
        "PrizeVisible": bool(in_active["prize"]),
    }

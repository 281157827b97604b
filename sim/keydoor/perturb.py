"""Perturbed key-door scenes: the physics and geometry a machine or a real lab would vary.

A :class:`Perturbation` is drawn from a seed within :data:`RANGES` and applied by the env at
its next reset (``env.unwrapped.perturb(p)``, then ``reset`` — block sizes need the scene
rebuilt, which that reset does):

- block **friction** (static and dynamic) and **mass**, each scaled by a factor in 1 ± 30 %;
- block **size**: every half extent ± 1 mm (each side ± 2 mm), the perception and the skills
  keep assuming the nominal sizes;
- the robot's **base pose**: x and y ± 5 mm, yaw ± 3° (where it parked);
- the **head camera**: pan and tilt ± 3° (the camera looks from elsewhere; its calibration
  comes with each frame, as on a calibrated robot).

The nominal scene is ``Perturbation()``. Same seed, same perturbation, on any machine.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .layout import BLOCKS

__all__ = ["RANGES", "Perturbation"]

RANGES = {
    "friction": (0.7, 1.3),  # factor on the blocks' static and dynamic friction
    "mass": (0.7, 1.3),  # factor on the blocks' mass
    "size": 0.001,  # ± m on every half extent
    "base_xy": 0.005,  # ± m
    "base_yaw": np.deg2rad(3.0),  # ± rad
    "head": np.deg2rad(3.0),  # ± rad on pan and tilt
}


@dataclass(frozen=True, slots=True)
class Perturbation:
    """Deviations from the nominal scene (all zero / one: nominal)."""

    friction: float = 1.0
    mass: float = 1.0
    size: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # block → half-extent deltas (m)
    base: tuple[float, float, float] = (0.0, 0.0, 0.0)  # dx, dy (m), dyaw (rad)
    head: tuple[float, float] = (0.0, 0.0)  # dpan, dtilt (rad)
    seed: int | None = None

    @classmethod
    def draw(cls, seed: int) -> Perturbation:
        """A perturbation drawn uniformly within :data:`RANGES`."""
        rng = np.random.default_rng([seed, 0x9E37])
        u = rng.uniform
        s = RANGES["size"]
        return cls(
            friction=float(u(*RANGES["friction"])), mass=float(u(*RANGES["mass"])),
            size={n: tuple(float(x) for x in u(-s, s, 3)) for n in BLOCKS},
            base=(float(u(-RANGES["base_xy"], RANGES["base_xy"])), float(u(-RANGES["base_xy"], RANGES["base_xy"])),
                  float(u(-RANGES["base_yaw"], RANGES["base_yaw"]))),
            head=(float(u(-RANGES["head"], RANGES["head"])), float(u(-RANGES["head"], RANGES["head"]))),
            seed=seed)

    def half(self, name: str) -> tuple[float, float, float]:
        """The block's half extents in this scene."""
        d = self.size.get(name, (0.0, 0.0, 0.0))
        h = BLOCKS[name].half
        if BLOCKS[name].shape == "cylinder":  # one radius
            return (h[0] + d[0], h[1] + d[0], h[2] + d[2])
        return (h[0] + d[0], h[1] + d[1], h[2] + d[2])

    @property
    def label(self) -> str:
        if self.seed is None:
            return "nominal"
        return (f"perturbed #{self.seed}: friction ×{self.friction:.2f}, mass ×{self.mass:.2f}, "
                f"base ({self.base[0] * 1000:+.1f}, {self.base[1] * 1000:+.1f}) mm {np.rad2deg(self.base[2]):+.1f}°, "
                f"head {np.rad2deg(self.head[0]):+.1f}°/{np.rad2deg(self.head[1]):+.1f}°")

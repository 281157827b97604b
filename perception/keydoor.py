"""Key-door perception: head-camera pixels → block detections (OpenCV) → the task's
propositions. Only the image, the depth image and the camera calibration go in; never the
simulator's ground truth.

Pipeline: HSV colour masks (red key, black door, blue prize) → morphological clean-up →
the largest connected blob per colour above a minimum area → its pixels back-projected
with the depth image and the camera's intrinsics/extrinsics into table coordinates → the
block's centre (x, y) and top height → region membership and stacking → propositions.

A block that is not seen makes every proposition about it false: the propositions claim
what the camera shows. A frame in which the robot's own arm is in view is not used at all
(see :func:`perceive`); the last valid propositions are held, with their age.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from sim.keydoor.layout import ACTIVE, BLOCKS, PASSIVE, TABLE_Z

__all__ = ["Detection", "Perception", "PROPOSITIONS", "detect", "face_center", "face_yaw", "propositions_from", "shadow"]

PROPOSITIONS = ("KeyStacked", "IsKeyDoor", "VisibleKeyDoor", "KeyDoorPassive", "PrizePassive", "PrizeVisible")
FACE_BAND = 0.004  # m below the highest point that still count as the top face
MIN_AREA = 25  # pixels; a 4 cm block at 0.8 m covers a few hundred
# The renderer's conventions (SAPIEN/ManiSkill): a pixel's centre lies half a pixel from its
# integer index (the principal point of a 320×240 image is (160, 120)), and depth arrives in
# whole millimetres, truncated. Without these corrections every centre is off by ~1.6 mm.
PIXEL_CENTRE = 0.5  # px
DEPTH_STEP = 0.001  # m
TRUNCATED = 0.006  # m: a face this much narrower than the block is partly hidden (see face_center)


@dataclass(slots=True)
class Detection:
    """One block seen in one frame."""

    name: str
    x: float
    y: float
    top: float  # height of the visible top surface above the table
    area: int
    pixel: tuple[float, float]
    confidence: float
    yaw: float = 0.0  # of the top face's sides on the table, in [-π/4, π/4) (a box is the same every 90°)

    def to_wire(self) -> dict:
        """The map of ``<ns>/perception/detections`` (docs/keys.md)."""
        return {"x": self.x, "y": self.y, "top": self.top, "area": self.area, "pixel": list(self.pixel),
                "confidence": self.confidence, "yaw": self.yaw}

    @classmethod
    def from_wire(cls, name: str, d: dict) -> Detection:
        """The inverse of :meth:`to_wire`, for a validated ``detections`` message."""
        return cls(name, float(d["x"]), float(d["y"]), float(d["top"]), int(d.get("area", 0)),
                   tuple(d.get("pixel", (0.0, 0.0))), float(d.get("confidence", 1.0)), float(d.get("yaw", 0.0)))


def _masks(rgb: np.ndarray) -> dict[str, np.ndarray]:
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    red = ((h <= 8) | (h >= 172)) & (s >= 140) & (v >= 60)
    blue = (h >= 100) & (h <= 130) & (s >= 140) & (v >= 50)
    black = (v <= 60) & (s <= 60)  # the lit top face of the black door reads V≈47
    kernel = np.ones((3, 3), np.uint8)
    out = {}
    for name, m in (("key", red), ("prize", blue), ("door", black)):
        m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, kernel)
        out[name] = m
    return out


def _backproject(us: np.ndarray, vs: np.ndarray, depth: np.ndarray, K: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """Pixels with their depth → world points (N×3)."""
    z = depth + DEPTH_STEP / 2
    x = (us + PIXEL_CENTRE - K[0, 2]) * z / K[0, 0]
    y = (vs + PIXEL_CENTRE - K[1, 2]) * z / K[1, 1]
    cam = np.stack([x, y, z, np.ones_like(z)], axis=1)
    world = (np.linalg.inv(ext) @ cam.T).T
    return world[:, :3]


def detect(rgb: np.ndarray, depth: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray) -> dict[str, Detection]:
    """Blocks seen in one frame, by name (a block not seen is absent)."""
    found: dict[str, Detection] = {}
    faces: dict[str, np.ndarray] = {}
    for name, mask in _masks(rgb).items():
        n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            continue
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        area = int(stats[best, cv2.CC_STAT_AREA])
        if area < MIN_AREA:
            continue
        vs, us = np.nonzero(labels == best)
        d = depth[vs, us]
        ok = d > 0
        if ok.sum() < MIN_AREA // 2:
            continue
        pts = _backproject(us[ok].astype(float), vs[ok].astype(float), d[ok], intrinsic, extrinsic)
        above = pts[:, 2] > TABLE_Z + 0.003  # drop table pixels at the blob's edge
        if above.sum() < 5:
            continue
        pts = pts[above]
        top = float(np.percentile(pts[:, 2], 97))
        if top > 0.25:  # something held in the air, not a block on the table
            continue
        # The top face is what the camera sees best: take its points for the centre.
        face = pts[pts[:, 2] >= top - FACE_BAND]
        if len(face) < 5:
            face = pts[pts[:, 2] >= top - 0.015]
        faces[name] = face[:, :2]
        cx, cy = face_center(face[:, :2])
        conf = float(np.clip(area / 150.0, 0.0, 1.0))
        found[name] = Detection(name, cx, cy, top, area, (float(cents[best][0]), float(cents[best][1])), conf,
                                face_yaw(face[:, :2]))
    camera = -extrinsic[:3, :3].T @ extrinsic[:3, 3]
    for name, det in found.items():
        hiders = [shadow(camera, (o.x, o.y, o.top), det.top) for o in found.values()
                  if o.top > det.top + 0.005 and np.hypot(o.x - det.x, o.y - det.y) < 0.09]
        if hiders:
            det.x, det.y = face_center(faces[name], 2 * BLOCKS[name].half[0], hiders)
    return found


def shadow(camera: np.ndarray, point: tuple[float, float, float], z: float) -> np.ndarray:
    """Where the camera's ray through ``point`` meets the plane at height ``z`` (x, y): the middle
    of what a taller block hides of a lower face."""
    c, p = np.asarray(camera, dtype=float), np.asarray(point, dtype=float)
    s = (c[2] - z) / max(c[2] - p[2], 1e-6)
    return (c + (p - c) * s)[:2]


def face_center(xy: np.ndarray, side: float | None = None, hiders: list[np.ndarray] = ()) -> tuple[float, float]:
    """The centre of a top face from its points on the table: the middle of their
    minimum-area rectangle (the points crowd the edge nearest the camera, so their median
    is pulled towards it).

    With the face's known ``side`` and the ``hiders`` (the :func:`shadow` of each taller block
    near it on the face's plane): along an axis on which the points span less than the side by
    :data:`TRUNCATED`, the face is partly hidden — the key behind the door, the door's far rim
    under the key — at the end nearer a hider; the centre is then taken half a side from the
    other end, which the camera does see.
    """
    if len(xy) < 5:
        return float(np.median(xy[:, 0])), float(np.median(xy[:, 1]))
    (cx, cy), _size, deg = cv2.minAreaRect((xy * 1000.0).astype(np.float32))
    c0 = np.array([cx, cy]) / 1000.0
    if side is None or not len(hiders):
        return float(c0[0]), float(c0[1])
    a = np.deg2rad(deg)
    c = c0.copy()
    for axis in (np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])):
        t = (xy - c0) @ axis
        lo, hi = float(t.min()), float(t.max())
        if hi - lo >= side - TRUNCATED:
            continue
        h = min(hiders, key=lambda q: float(np.hypot(*(q - c0))))
        toward = float((h - c0) @ axis)
        mid = lo + side / 2 if toward > 0 else hi - side / 2  # the hidden end is the one nearer the hider
        c = c + axis * (mid - (lo + hi) / 2)
    return float(c[0]), float(c[1])


def face_yaw(xy: np.ndarray) -> float:
    """The yaw of a box's top face from its points on the table (metres), in [-π/4, π/4).

    OpenCV's minimum-area rectangle around the points (in millimetres, so the float points
    keep their precision); a square's sides repeat every 90°, so the angle is taken modulo it.
    """
    if len(xy) < 5:
        return 0.0
    (_cx, _cy), (_w, _h), deg = cv2.minAreaRect((xy * 1000.0).astype(np.float32))
    return float((np.deg2rad(deg) + np.pi / 4) % (np.pi / 2) - np.pi / 4)


def propositions_from(dets: dict[str, Detection]) -> dict[str, bool]:
    """The paper's propositions from detections (a block not seen makes its propositions false)."""
    k, d, p = dets.get("key"), dets.get("door"), dets.get("prize")
    door_h = 2 * BLOCKS["door"].half[2]
    key_h = 2 * BLOCKS["key"].half[2]
    stacked = bool(
        k and d and np.hypot(k.x - d.x, k.y - d.y) < BLOCKS["door"].half[0] + 0.012
        and k.top > door_h + key_h * 0.6
    ) or bool(k and not d and k.top > door_h + key_h * 0.6)  # the key on the door hides the door's top
    apart = bool(k and d and np.hypot(k.x - d.x, k.y - d.y) > BLOCKS["key"].half[0] + BLOCKS["door"].half[0] + 0.005)
    # With the key on top, the door is (mostly) hidden; take the key's place for both.
    kd = [b for b in (k, d) if b is not None]
    both_seen = (k is not None and d is not None) or stacked
    in_active = both_seen and all(ACTIVE.contains(b.x, b.y) for b in kd)
    in_passive = both_seen and all(PASSIVE.contains(b.x, b.y) for b in kd)
    return {
        "KeyStacked": stacked,
        "IsKeyDoor": bool(both_seen),
        "VisibleKeyDoor": bool(in_active and apart and not stacked),
        "KeyDoorPassive": bool(in_passive),
        "PrizePassive": bool(p is not None and PASSIVE.contains(p.x, p.y)),
        "PrizeVisible": bool(p is not None and ACTIVE.contains(p.x, p.y)),
    }


@dataclass(slots=True)
class Perception:
    """Frames in, propositions out; holds the last valid propositions over unusable frames."""

    props: dict[str, bool] = field(default_factory=lambda: dict.fromkeys(PROPOSITIONS, False))
    detections: dict[str, Detection] = field(default_factory=dict)
    valid_at: float | None = None
    frames: int = 0
    skipped: int = 0

    def update(self, rgb: np.ndarray, depth: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray,
               t: float, arm_in_view: bool = False) -> dict[str, bool]:
        """Perceive one frame (skipped when the robot's own arm is in view)."""
        self.frames += 1
        if arm_in_view:
            self.skipped += 1
            return self.props
        self.detections = detect(rgb, depth, intrinsic, extrinsic)
        self.props = propositions_from(self.detections)
        self.valid_at = t
        return self.props

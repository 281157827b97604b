"""Key-door perception on synthetic frames (a pinhole camera looking straight down, no simulator):
region membership at the borders, the hold rule, and the measurement's border sampler."""

from __future__ import annotations

import numpy as np
import pytest

from perception.keydoor import PROPOSITIONS, Perception, detect, propositions_from
from sim.keydoor.layout import ACTIVE, BLOCKS, PASSIVE

W, H, F, CAM_Z = 320, 240, 300.0, 1.0
COLOURS = {"key": (230, 13, 13), "door": (20, 20, 20), "prize": (13, 38, 230)}


def frame(blocks: dict[str, tuple[float, ...]], at: tuple[float, float]) -> tuple[np.ndarray, ...]:
    """RGB, depth, intrinsics, extrinsics of a camera 1 m above ``at`` looking down, with the
    named blocks (axis-aligned; a cylinder for the prize) at (x, y), standing on the table or
    on a support of height z given as a third value (painted in the order given). As the
    simulator renders: pixel centres half a pixel from their index, depth in whole mm."""
    K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
    R = np.diag([1.0, -1.0, -1.0])  # camera x = world x, camera y = −world y, looking down
    ext = np.eye(4)
    ext[:3, :3] = R
    ext[:3, 3] = -R @ np.array([at[0], at[1], CAM_Z])
    us, vs = np.meshgrid(np.arange(W, dtype=float) + 0.5, np.arange(H, dtype=float) + 0.5)
    rgb = np.full((H, W, 3), (200, 200, 190), np.uint8)
    depth = np.full((H, W), CAM_Z, np.float32)
    for name, (bx, by, *base) in blocks.items():
        hx, hy, hz = BLOCKS[name].half
        top = 2 * hz + (base[0] if base else 0.0)
        z = CAM_Z - top  # depth of the top face: its pixels are the ones that see it
        x = at[0] + (us - W / 2) * z / F
        y = at[1] - (vs - H / 2) * z / F
        inside = np.hypot(x - bx, y - by) <= hx if name == "prize" else (abs(x - bx) <= hx) & (abs(y - by) <= hy)
        rgb[inside] = COLOURS[name]
        depth[inside] = z
    return rgb, np.floor(depth * 1000) / 1000, K, ext


def props_of(blocks: dict[str, tuple[float, ...]], at: tuple[float, float]) -> dict[str, bool]:
    return propositions_from(detect(*frame(blocks, at)))


@pytest.mark.parametrize("inside", [0.002, -0.002])
@pytest.mark.parametrize("edge", ["x0", "x1", "y0", "y1"])
def test_a_block_2_mm_from_a_region_edge_is_placed_on_the_right_side(edge, inside):
    """The prize's centre 2 mm inside (or outside) each edge of the passive region: PrizePassive
    follows the centre, as the ground truth does."""
    r = PASSIVE
    cx, cy = r.center
    spot = {"x0": (r.x0 + inside, cy), "x1": (r.x1 - inside, cy), "y0": (cx, r.y0 + inside), "y1": (cx, r.y1 - inside)}[edge]
    p = props_of({"prize": spot}, spot)
    assert p["PrizePassive"] is (inside > 0)


def test_the_stack_at_a_border_counts_by_where_it_stands():
    """Key on the door 5 mm inside the active region's far edge: VisibleKeyDoor is false (stacked),
    IsKeyDoor true; the same pair 5 mm outside the passive region's near edge is not passive."""
    x = ACTIVE.x1 - 0.005
    p = props_of({"door": (x, 0.0), "key": (x, 0.0, 2 * BLOCKS["door"].half[2])}, (x, 0.0))
    assert p["KeyStacked"] and p["IsKeyDoor"] and not p["VisibleKeyDoor"]
    y = PASSIVE.y0 - 0.005
    assert not props_of({"door": (-0.45, y), "key": (-0.45 + 0.08, y + 0.12)}, (-0.45, y))["KeyDoorPassive"]
    assert props_of({"door": (-0.45, y + 0.01), "key": (-0.45 + 0.08, y + 0.12)}, (-0.45, y))["KeyDoorPassive"]


def test_a_face_hidden_at_one_end_is_centred_from_the_end_the_camera_sees():
    """The key's top face with its 1.5 cm nearest the door hidden: its points alone put the centre
    7.5 mm off; with the key's side and the door's shadow, within a millimetre."""
    from perception.keydoor import face_center

    g = np.linspace(-0.0195, 0.0195, 14)
    xs, ys = np.meshgrid(g, g)
    xy = np.c_[xs.ravel(), ys.ravel()] + [-0.40, 0.05]
    seen = xy[xy[:, 0] < -0.40 + 0.02 - 0.015]  # the door stands at +x; 1.5 cm of the face hidden
    plain = face_center(seen)
    assert abs(plain[0] - -0.40) > 0.006
    x, y = face_center(seen, 2 * BLOCKS["key"].half[0], [np.array([-0.36, 0.05])])
    assert abs(x - -0.40) < 0.001 and abs(y - 0.05) < 0.001
    whole = face_center(xy, 2 * BLOCKS["key"].half[0], [np.array([-0.36, 0.05])])  # nothing hidden: no shift
    assert np.allclose(whole, face_center(xy), atol=1e-6)


def test_the_hold_rule_keeps_the_last_propositions_while_the_arm_is_in_view():
    """A frame flagged by the self-filter changes nothing (the propositions, their detections and
    their time stay); the next clear frame is perceived as usual."""
    scene = {"key": (-0.50, -0.05), "door": (-0.40, 0.0), "prize": (-0.45, 0.06)}
    per = Perception()
    seen = per.update(*frame(scene, (-0.45, 0.0)), t=1.0)
    assert seen["IsKeyDoor"] and seen["VisibleKeyDoor"] and seen["PrizeVisible"]
    before, dets = dict(seen), dict(per.detections)
    empty = frame({}, (-0.45, 0.0))  # the arm hides everything
    for t in (1.5, 2.0, 2.5):
        assert per.update(*empty, t=t, arm_in_view=True) == before
    assert per.detections == dets and per.valid_at == 1.0 and per.skipped == 3
    after = per.update(*empty, t=3.0)
    assert not any(after[p] for p in PROPOSITIONS) and per.valid_at == 3.0


def test_the_border_sampler_covers_both_sides_of_every_edge():
    """experiments.keydoor_eval.border_spot: within 2 cm of the named edge, inside and outside."""
    from experiments.keydoor_eval import border_spot

    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(400):
        x, y, edge, d = border_spot(rng, ACTIVE)
        assert abs(d) <= 0.02
        dist = {"x0": x - ACTIVE.x0, "x1": ACTIVE.x1 - x, "y0": y - ACTIVE.y0, "y1": ACTIVE.y1 - y}[edge]
        assert dist == pytest.approx(d)
        if abs(d) > 1e-9:
            assert ACTIVE.contains(x, y) is (d > 0)
        seen.add((edge, d > 0))
    assert len(seen) == 8


def test_the_workers_tallies_add_up():
    """keydoor_eval --jobs: a worker's counts, flips and disagreements are added, not replaced."""
    from experiments.keydoor_eval import Tally

    truth = dict.fromkeys(PROPOSITIONS, False)
    a, b = Tally(), Tally()
    assert a.score("as placed", truth, dict(truth))
    assert not b.score("as placed", truth, {**truth, "PrizeVisible": True}, "prize at the edge")
    b.flips["IsKeyDoor"] = 2
    a.merge(b)
    assert a.kinds["as placed"] == {"frames": 2, "all right": 1}
    assert a.conf["PrizeVisible"][(False, True)] == 1 and a.conf["PrizeVisible"][(False, False)] == 1
    assert a.flips == {"IsKeyDoor": 2} and a.wrong == [("as placed", "PrizeVisible", False, "prize at the edge")]

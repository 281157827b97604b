"""The videos' parts on their own floors: the tree's status panel (bt_engine.export.text)
and the MP4 writer (perception/video.py), without the simulator."""

from __future__ import annotations

import numpy as np

from bt_engine import compile_mission, load_mission
from bt_engine.export.text import to_ascii, to_status_panel


def test_status_panel_keeps_the_mission_structure_and_drops_task_internals():
    tree = compile_mission(load_mission("keydoor"))
    tree.tick({"NoErr": True, "IsKeyDoor": True, "VisibleKeyDoor": True})
    panel = to_status_panel(tree).splitlines()
    full = to_ascii(tree, statuses=True, unicode=False).splitlines()
    assert 0 < len(panel) < len(full) and set(panel) <= set(full)
    kinds = {node.kind for node, line in zip(tree.nodes, full) if line in set(panel)}
    assert "sequence" not in kinds and "condition" not in kinds
    for action in ("Action_KeyStacked", "Action_KeyDoorPassive", "Action_PrizePassive"):
        assert sum(action in line for line in panel) == 1, action
    assert any("[RUNNING]" in line and "Action_KeyStacked" in line for line in panel)


def test_video_writer_writes_the_camera_beside_the_panel(tmp_path):
    import cv2

    from perception.keydoor import Detection
    from perception.video import VideoWriter

    path = tmp_path / "v.mp4"
    v = VideoWriter(path)
    rgb = np.zeros((240, 320, 3), np.uint8)
    dets = {"key": Detection("key", 0.0, 0.0, 0.05, 300, (160.0, 120.0), 0.9)}
    for i in range(3):
        v.add(rgb, dets, stale=i == 1, panel="Action_KeyStacked  [RUNNING]\nother  [IDLE]", caption=f"tick {i}")
    v.close()
    v.close()  # twice is fine
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    assert len(frames) == 3 and frames[0].shape == (480, 1120, 3)
    key = frames[0][240, 320 - 14 : 320 + 15]  # the key's marker: a ring of radius 14 around its pixel × 2
    assert key.max() > 100 and frames[0][240, 320].max() < 60  # drawn ring, dark centre
    assert frames[0][:, 640:].max() > 100  # the panel's text
    assert VideoWriter(None).writer is None  # no path: the same calls write nothing

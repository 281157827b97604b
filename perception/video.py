"""The head-camera video: each frame the camera image with the blocks perception found,
and a text panel beside it (the tree's live statuses, bt_engine.export.text.to_status_panel,
or the if-else baseline's state). Written with OpenCV as MP4 (``mp4v``, 4 frames/s: one
per tick at the paper's 2 Hz, played twice as fast).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

__all__ = ["COLORS", "VideoWriter"]

COLORS = {"key": (255, 60, 60), "door": (200, 200, 200), "prize": (60, 120, 255)}
"""RGB of each block's detection marker."""
_STATUS_COLORS = {"SUCCESS": (80, 200, 80), "FAILURE": (230, 80, 80), "RUNNING": (240, 190, 60)}


class VideoWriter:
    """An MP4 of camera frames beside text panels; ``path=None`` writes nothing (same calls)."""

    def __init__(self, path: Path | None, size: tuple[int, int] = (1120, 480)) -> None:
        self.writer = None
        if path is not None:
            self.writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 4.0, size)
        self.size = size

    def add(self, rgb: np.ndarray, dets: Mapping[str, Any], stale: bool, panel: str, caption: str) -> None:
        """One frame: ``rgb`` (H×W×3) scaled to 640×480 with a marker per detection (objects
        with a ``pixel`` (u, v) in the camera image), ``stale`` noted (the arm is in view,
        propositions held), and ``panel`` (lines of text, coloured by the status each names)
        under ``caption`` on the right."""
        if self.writer is None:
            return
        img = cv2.resize(rgb, (640, 480), interpolation=cv2.INTER_NEAREST).copy()
        sx, sy = 640 / rgb.shape[1], 480 / rgb.shape[0]
        for name, d in dets.items():
            u, v = int(d.pixel[0] * sx), int(d.pixel[1] * sy)
            color = COLORS.get(name, (255, 255, 0))
            cv2.circle(img, (u, v), 14, color, 2)
            cv2.putText(img, name, (u + 16, v), cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA)
        if stale:
            cv2.putText(img, "arm in view: propositions held", (10, 470), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 200, 0), 1)
        side = np.full((480, self.size[0] - 640, 3), 24, np.uint8)
        y = 16
        cv2.putText(side, caption, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        for line in panel.splitlines():
            y += 12
            if y > 476:
                break
            c = next((col for k, col in _STATUS_COLORS.items() if k in line), (150, 150, 150))
            cv2.putText(side, line[:78], (4, y), cv2.FONT_HERSHEY_PLAIN, 0.8, c, 1, cv2.LINE_AA)
        frame = np.concatenate([img, side], axis=1)
        self.writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()
            self.writer = None

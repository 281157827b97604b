"""One key-door trial in one process (`ltlfbt run keydoor`, `python -m bench keydoor`): the
simulated Fetch, camera perception, the three skills, and either the compiled Ψ^KD tree
(``bt``) or the paper's if-else baseline (planners/baseline_keydoor.py).

It is the distributed stack's lock-step pipeline without the processes
(experiments/keydoor_pipeline.py: the services' own work classes in the order the lock
fixes), so a trial gives the trace the stack gives for the same seed, disturbance and
moment — byte for byte (docs/keydoor.md § One process and the stack). Writes
``trace.jsonl`` (flushed per tick), ``summary.json`` and ``video.mp4`` (the head camera with
detections, and the tree's live statuses beside it: perception/video.py).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from .keydoor_pipeline import KEYDOOR, TrialSummary, run_pipeline

TICK_STEPS = 10  # control steps (20 Hz) per tick: the tree and perception run at 2 Hz of sim time

__all__ = ["KEYDOOR", "TICK_STEPS", "TrialSummary", "run_trial"]


def run_trial(
    mode: str = "bt",
    seed: int = 1,
    disturbance=None,
    out: Path | None = None,
    env=None,
    progress: Callable[[str], None] | None = None,
    mission_path: Path = KEYDOOR,
    max_ticks: int | None = None,
    speed: float | None = None,
    perturbation=None,
    construction: str | None = None,
) -> TrialSummary:
    """One trial; ``env`` may be reused across trials (each builds the seed's scene anew, as
    the sim service's reset does). ``speed``: at most that many sim seconds per wall second
    (None: as fast as the machine allows); ``construction``: the tree's (``sound``,
    ``recover``, ``paper``; None: the mission file's)."""
    summary = run_pipeline(mode, seed, disturbance, out, progress, max_ticks, speed, env, perturbation,
                           construction, mission_path, period=TICK_STEPS / 20)
    if out is not None:
        (out / "summary.json").write_text(json.dumps(asdict(summary), indent=2) + "\n", encoding="utf-8")
    return summary

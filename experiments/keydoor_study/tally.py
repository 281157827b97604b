"""The statistics: successes per mode and cell, rates with Wilson 95 % intervals
(experiments/stats.py), the prediction's agreement rule."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

from sim.keydoor.disturb import STAGES

from ..stats import wilson
from .plan import KIND_CELLS, MODES
from .results import Row


def _rate(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"{k}/{n} [{lo:.2f}, {hi:.2f}]" if n else "–"


def _tally(rows: Iterable[Row], key: Callable[[Row], str]) -> dict[str, dict[str, tuple[int, int]]]:
    """mode → key(row) → (successes, trials). TIMEOUT and ERROR count as failures."""
    out: dict[str, dict[str, list[int]]] = {}
    for r in rows:
        c = out.setdefault(r.mode, {}).setdefault(key(r), [0, 0])
        c[0] += r.outcome == "SUCCESS"
        c[1] += 1
    return {m: {k: (v[0], v[1]) for k, v in d.items()} for m, d in out.items()}


def _modes(rows: Iterable[Row]) -> list[str]:
    present = {r.mode for r in rows}
    return [m for m in MODES if m in present]


def _sum(t: Mapping[str, tuple[int, int]], keys: Iterable[str]) -> tuple[int, int]:
    ks = [t.get(k, (0, 0)) for k in keys]
    return sum(k for k, _n in ks), sum(n for _k, n in ks)


def _kind_cells(rows: Iterable[Row]) -> list[str]:
    """The per-kind table's cells: KIND_CELLS' order, then any other cell the rows hold."""
    cells = [f"{s}:{k}" for s in STAGES for k in KIND_CELLS.get(s, ())]
    extra = sorted({r.label for r in rows if r.kind} - set(cells),
                   key=lambda c: (list(STAGES).index(c.split(":")[0]), c))
    return cells + extra


def agreement(predicted: str, k: int, n: int) -> str:
    """``agrees``, ``disagrees`` or ``not run``: a predicted ✓ agrees when the Wilson 95 %
    interval reaches 0.9, a predicted ✗ when it reaches down to 0.1."""
    if n == 0:
        return "not run"
    lo, hi = wilson(k, n)
    ok = hi >= 0.9 if predicted.startswith("✓") else lo <= 0.1
    return "agrees" if ok else "disagrees"

"""The figure: success per cell with Wilson 95 % interval bars, the modes side by side."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..stats import wilson
from .plan import FIGURE
from .results import Row
from .tally import _kind_cells, _modes, _tally


def write_figure(rows: Sequence[Row], out: Path) -> list[Path]:
    """``OUT/keydoor-study-kinds.{png,svg}``: success per cell (undisturbed, then every stage ×
    kind cell) with Wilson 95 % interval bars, the modes side by side; the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = _tally(rows, lambda r: r.label)
    modes = _modes(rows)
    cells = [c for c in ["normal", *_kind_cells(rows)] if any(c in t[m] for m in modes)]
    if not cells:
        return []
    colours = {"baseline": "#9e9e9e", "sound": "#1f77b4", "recover": "#2ca02c"}
    fig, ax = plt.subplots(figsize=(max(6.0, 0.62 * len(cells) + 1.5), 3.8), dpi=110)
    w = 0.8 / len(modes)
    for j, m in enumerate(modes):
        xs, ps, lo, hi = [], [], [], []
        for i, c in enumerate(cells):
            k, n = t[m].get(c, (0, 0))
            if not n:
                continue
            a, b = wilson(k, n)
            xs.append(i - 0.4 + w * (j + 0.5))
            ps.append(k / n)
            lo.append(max(0.0, k / n - a))  # Wilson's bound can land a rounding error past k/n (k = n, k = 0)
            hi.append(max(0.0, b - k / n))
        ax.bar(xs, ps, w * 0.92, color=colours.get(m, "#444"), label=m, yerr=[lo, hi], capsize=2,
               error_kw={"elinewidth": 0.8, "ecolor": "#333"})
    ns = [max(t[m].get(c, (0, 0))[1] for m in modes) for c in cells]
    ax.set_xticks(range(len(cells)), [f"{c}\nn={n}" for c, n in zip(cells, ns)], rotation=60, ha="right", fontsize=7)
    ax.set_ylim(0, 1.2)
    ax.set_yticks([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.set_ylabel("success rate (Wilson 95 %)")
    ax.set_title("Key-door study: success per disturbance cell", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncols=len(modes), loc="upper center", frameon=False)
    fig.tight_layout()
    paths = [Path(out) / f"{FIGURE}.png", Path(out) / f"{FIGURE}.svg"]
    for p in paths:
        fig.savefig(p)
    plt.close(fig)
    return paths

"""The study's trial plan: the modes, the cells, the kinds per stage and the prediction, one
trial (:class:`TrialSpec`), a study's configuration (:class:`Config`, its numbers checked) and
the trials in run order (:func:`plan_trials`, :func:`plan`)."""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bt_engine.mission import mission_file
from sim.keydoor.disturb import KINDS, STAGES, parse_disturbance

ROOT = Path(__file__).resolve().parents[2]  # the checkout: the stack's processes start there
KEYDOOR = mission_file("keydoor")
DOCS_IMG = ROOT / "docs" / "img"
FIGURE = "keydoor-study-kinds"

MODES = ("baseline", "sound", "recover")
LEGACY_MODES = {"bt": "sound"}  # an older study's name for the paper's tree
TREE_MODES = ("sound", "recover")  # the modes that claim the guarantee: every success satisfies Ψ^KD
CELLS = ("normal", "key", "door", "prize")  # the paper's table's columns
ALL_KINDS = KINDS
# The paper's person: the moves and snatches of what the stage's action handles that undo no
# finished task. In the door stage moving the key or the door alone unstacks the key, and this
# sim's snatch takes the door out of the hand and lets the key fall: both undo ψKey (they are
# in the per-kind table, not here).
STAGE_KINDS: dict[str, tuple[str, ...]] = {
    "key": ("move-key", "move-door", "snatch"),
    "door": ("move-stack",),
    "prize": ("move-prize", "snatch"),
}
# Every kind that applies to a stage: it acts on the blocks the stage's action handles, or it
# undoes the previous task as a whole (door: knock-key undoes ψKey; prize: move-stack ψDoor).
KIND_CELLS: dict[str, tuple[str, ...]] = {
    "key": ("move-key", "move-door", "snatch", "remove-key", "remove-door"),
    "door": ("move-stack", "snatch", "knock-key", "move-key", "move-door", "remove-key", "remove-door"),
    "prize": ("move-prize", "snatch", "move-stack", "remove-prize"),
}
# The prediction written in docs/keydoor-study.md before the study ("Prediction, written
# before the next study"): per cell, (baseline, sound, recover); "✓ skill" the action's planner
# answers it inside its goal, "✓ re-open" the recover tree re-runs an earlier task, "✗" none.
_SKILL = ("✗", "✓ skill", "✓ skill")
_REOPEN = ("✗", "✗", "✓ re-open")
_NONE = ("✗", "✗", "✗")
PREDICTION: dict[str, tuple[str, str, str]] = {
    "key:move-key": _SKILL, "key:move-door": _SKILL, "key:snatch": _SKILL,
    "key:remove-key": _NONE, "key:remove-door": _NONE,
    "door:move-stack": _SKILL, "door:snatch": _REOPEN, "door:knock-key": _REOPEN, "door:move-key": _REOPEN,
    "door:move-door": _REOPEN, "door:remove-key": _NONE, "door:remove-door": _NONE,
    "prize:move-prize": _SKILL, "prize:snatch": _SKILL, "prize:move-stack": _REOPEN, "prize:remove-prize": _NONE,
}
PAPER = {  # Table 3 of the paper: (success, failure) per cell
    "baseline": {"normal": (10, 0), "key": (0, 5), "door": (0, 5), "prize": (0, 5)},
    "sound": {"normal": (10, 0), "key": (5, 0), "door": (4, 1), "prize": (3, 2)},
}
MODE_TITLE = {"baseline": "Baseline Conditions", "sound": "Behavior Tree Conditions (sound: the paper's tree)",
              "recover": "Behavior Tree Conditions (recover)"}
TASK_OF_STAGE = {"key": "psi_key", "door": "psi_door", "prize": "psi_prize"}
TABLES = ("paper", "kind")


def check_kinds(kinds: Mapping[str, Sequence[str]]) -> None:
    """ValueError unless every stage is one of STAGES and every kind one of KINDS."""
    for stage, ks in kinds.items():
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r} ({', '.join(STAGES)})")
        bad = [k for k in ks if k not in KINDS]
        if bad:
            raise ValueError(f"{stage}: unknown kind(s) {', '.join(bad)} (sim.keydoor.disturb.KINDS: {', '.join(KINDS)})")


@dataclass(frozen=True, slots=True)
class TrialSpec:
    """One trial. The same index is the same scene, disturbance and moment in every mode."""

    mode: str
    index: int
    seed: int
    stage: str  # normal | key | door | prize
    kind: str = ""  # the disturbance; "" when undisturbed
    delay: int | None = None  # ticks after the stage's action first runs; None when undisturbed
    table: str = "paper"  # paper | kind: which table's plan the trial comes from

    @property
    def name(self) -> str:
        return f"{self.mode}-{self.index:03d}-{self.cell}-seed{self.seed}"

    @property
    def cell(self) -> str:
        """``normal``, or ``STAGE-KIND`` (file names: videos, trial directories)."""
        return f"{self.stage}-{self.kind}" if self.kind else self.stage

    @property
    def disturbance(self) -> str | None:
        return f"{self.stage}:{self.kind}" if self.kind else None


@dataclass
class Config:
    """What a study run needs; the defaults are the full study."""

    out: Path
    trials: int = 100  # the paper's table per mode: 40 undisturbed, 20 per stage
    per_kind: int = 10  # at least this many disturbed trials per mode in every cell of kind_cells
    modes: tuple[str, ...] = MODES
    seed: int = 1
    delay: int | None = None  # None: drawn per trial over the stage's action (parse_disturbance)
    speed: float | None = None  # sim seconds per wall second (None: as fast as the machine allows)
    period: float = 0.5  # tick period, sim seconds: 10 control steps per tick as in the one-process runner
    video: bool = True
    kinds: Mapping[str, Sequence[str]] = field(default_factory=lambda: dict(STAGE_KINDS))
    kind_cells: Mapping[str, Sequence[str]] = field(default_factory=lambda: dict(KIND_CELLS))
    cells: Mapping[str, int] | None = None  # explicit counts of the paper's table (overrides ``trials``)
    trial_timeout: float = 900.0  # wall seconds before a trial process is stopped (outcome TIMEOUT)
    mission: Path = KEYDOOR
    docs: Path | None = None  # copy the figure into this directory (docs/img) at the end
    free_run: bool = False  # the sim does not wait for the stack (services/lockstep.py): not reproducible

    def __post_init__(self) -> None:
        """ValueError (its message the command's error, the option named) on numbers a study cannot run with."""
        unknown = [m for m in self.modes if m not in MODES]
        if not self.modes or unknown:
            raise ValueError(f"--modes: give some of {', '.join(MODES)}"
                             + (f" (not {', '.join(unknown)})" if unknown else ""))
        if self.trials < 1:
            raise ValueError(f"--trials must be at least 1, got {self.trials}")
        if self.per_kind < 0:
            raise ValueError(f"--per-kind must be ≥ 0, got {self.per_kind}")
        if self.delay is not None and not 0 <= self.delay:
            raise ValueError(f"--delay must be ≥ 0, got {self.delay}")
        if not self.period > 0:
            raise ValueError("--period must be positive")
        if self.trial_timeout <= 0:
            raise ValueError("--trial-timeout must be positive")


# ---------------------------------------------------------------- the trial plan


def cell_counts(n: int) -> dict[str, int]:
    """The paper's table for ``n`` trials per mode: the paper's 10 : 5 : 5 : 5 proportions."""
    if n < 1:
        raise ValueError(f"--trials must be at least 1, got {n}")
    normal = max(1, round(n * 10 / 25))
    rest = n - normal
    out = {"normal": normal}
    for i, stage in enumerate(("key", "door", "prize")):
        out[stage] = rest // 3 + (1 if i < rest % 3 else 0)
    return out


def _spread(groups: Sequence[Sequence[tuple[str, str, str]]]) -> list[tuple[str, str, str]]:
    """The groups' items merged so that each group is spread evenly over the run (an
    interrupted study has some of every cell), each group keeping its order."""
    keyed = [((j + 0.5) / len(g), gi, item) for gi, g in enumerate(groups) for j, item in enumerate(g)]
    return [item for *_k, item in sorted(keyed, key=lambda x: (x[0], x[1]))]


def plan_trials(counts: Mapping[str, int], seed: int = 1, modes: Sequence[str] = MODES,
                kinds: Mapping[str, Sequence[str]] = STAGE_KINDS, per_kind: int = 10,
                kind_cells: Mapping[str, Sequence[str]] = KIND_CELLS, delay: int | None = None) -> list[TrialSpec]:
    """The trials in run order: index by index, each index in every mode (a paired design).

    First the paper's table (``counts`` per cell; a stage's kinds a seeded shuffle of
    ``kinds[stage]``, reshuffled each time it is used up), then the per-kind top-up: every
    cell of ``kind_cells`` gets trials until it has ``per_kind`` (the paper's table's trials
    of the cell count). Index i is scene seed ``seed + i``; its moment is
    ``parse_disturbance(..., seed + i, delay).delay`` (``delay`` None: drawn).
    """
    for m in modes:
        if m not in MODES:
            raise ValueError(f"unknown mode {m!r}: {', '.join(MODES)}")
    if per_kind < 0:
        raise ValueError(f"--per-kind must be ≥ 0, got {per_kind}")
    check_kinds(kinds)
    check_kinds(kind_cells)
    groups: list[list[tuple[str, str, str]]] = []
    for cell in CELLS:
        n = counts.get(cell, 0)
        if cell == "normal":
            groups.append([("paper", "normal", "")] * n)
            continue
        pool = list(kinds.get(cell, ()))
        if n and not pool:
            raise ValueError(f"no disturbance kinds for the {cell} stage")
        rng = random.Random(f"{seed}:{cell}")
        drawn: list[str] = []
        while len(drawn) < n:
            batch = pool[:]
            rng.shuffle(batch)
            drawn += batch
        groups.append([("paper", cell, k) for k in drawn[:n]])
    scenes = _spread(groups)
    have = Counter((stage, kind) for _t, stage, kind in scenes if kind)
    extra = [[("kind", stage, kind)] * max(0, per_kind - have[stage, kind])
             for stage in STAGES for kind in dict.fromkeys(kind_cells.get(stage, ()))]
    scenes += _spread([g for g in extra if g])
    specs = []
    for i, (table, stage, kind) in enumerate(scenes):
        s = seed + i
        d = parse_disturbance(f"{stage}:{kind}", seed=s, delay=delay).delay if kind else None
        specs += [TrialSpec(m, i, s, stage, kind, d, table) for m in modes]
    return specs


def plan(cfg: Config) -> list[TrialSpec]:
    """The trials of a study configuration."""
    return plan_trials(cfg.cells or cell_counts(cfg.trials), cfg.seed, cfg.modes, cfg.kinds, cfg.per_kind,
                       cfg.kind_cells, cfg.delay)


def parse_kinds(text: str, base: Mapping[str, Sequence[str]] = STAGE_KINDS) -> dict[str, tuple[str, ...]]:
    """``key=move-key,move-door;door=knock-key`` → per-stage kinds (stages not named keep ``base``'s)."""
    out = {s: tuple(k) for s, k in base.items()}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        stage, _, ks = part.partition("=")
        stage = stage.strip()
        if stage not in STAGES:
            raise ValueError(f"--kinds: unknown stage {stage!r} ({', '.join(STAGES)})")
        names = tuple(k.strip() for k in ks.split(",") if k.strip())
        bad = [k for k in names if k not in KINDS]
        if bad or not names:
            raise ValueError(f"--kinds: {stage}: give some of {', '.join(KINDS)}"
                             + (f" (not {', '.join(bad)})" if bad else ""))
        out[stage] = names
    return out

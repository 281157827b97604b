"""The paper's key-door study (its Table 3) on the distributed stack, in three modes.

Modes: ``baseline`` (the paper's if-else chain, services/baseline.py), ``sound`` (the
compiled Ψ^KD tree, the paper's: ``services.ticker --construction sound``) and ``recover``
(the same tree with mission-level back-chaining, bt_engine/recover.py: ``--construction
recover``). Results of an older study name the tree ``bt``; they are read as ``sound``.

**Two tables, one set of scenes.** Trial ``i`` is scene seed ``seed + i`` in every mode,
with the same disturbance (stage, kind) at the same moment: the modes are compared on the
same scenes.

- *The paper's table* (``table = paper``): per mode 40 undisturbed and 20 disturbed in each
  task stage (``--trials N`` keeps the paper's 10 : 5 : 5 : 5 proportions). A disturbed
  trial's kind is drawn, seeded, uniformly from the *person's* kinds of its stage
  (:data:`STAGE_KINDS`: the moves and snatches of what the stage's action handles that undo
  no finished task — the paper's person "removing or moving blocks", whose tree failed only
  where a violation could not be reversed): key stage move-key, move-door, snatch; door
  stage move-stack; prize stage move-prize, snatch. The draw is balanced (a seeded shuffle
  of the stage's list, reshuffled when used up), so each kind is drawn equally often.
- *Per kind* (``table = kind``): every cell of :data:`KIND_CELLS` — each kind of
  :data:`sim.keydoor.disturb.KINDS` that applies to a stage: what acts on the blocks the
  stage's action handles (key stage: key and door; door stage: the stack and its parts;
  prize stage: the prize), removals included, plus the kind that undoes the previous task as
  a whole (door stage: knock-key; prize stage: move-stack) — has at least ``--per-kind N``
  disturbed trials per mode: the paper's table's trials of that cell count, and the study
  adds the rest (the same rule draws both).

**The moment** of every disturbance is drawn from the trial's seed uniformly over the
stage's action — :func:`sim.keydoor.disturb.parse_disturbance` with ``delay=None``: 1 …
STAGE_TICKS − 1 ticks after the stage's action first runs; a snatch's uniformly over the
hold, its 1st … HOLD_TICKS-th tick with a block in the gripper (``--delay`` fixes it instead).

**The stack.** Router, sim, perception and planner start once (services/launch.py Stack,
logs in ``OUT/logs``). Per trial: the sim is reset with the trial's seed over
``<ns>/sim/control``; the study waits until perception has seen a frame of the new scene;
then a fresh ``python -m services.ticker --construction MODE`` (or ``services.baseline``)
process runs the mission with ``--out OUT/trials/<trial>``. The study watches
``<ns>/bt/status``: the ``running`` actions of each tick go through
:meth:`sim.keydoor.disturb.Disturbance.due`, and when it is due the study asks the sim for
it (``op: disturb``, the trial's seed: the same seed moves a block to the same spot in every
mode). The verdict is the process's summary.json (outcome, whether the trace satisfies Ψ^KD,
the recover tree's re-openings).

**Output.** ``OUT/results.csv`` (one row per trial; a trial whose row is there is not run
again: an interrupted study resumes), ``OUT/table.md`` (the paper's table, the table per
kind, the prediction checked, the issue's targets, every disturbed or failed trial with its
reason), ``OUT/keydoor-study-kinds.{png,svg}`` (success per cell with interval bars, the
modes side by side; copied to ``docs/img/`` when ``Config.docs`` is set),
``OUT/videos/<mode>-<cell>.mp4`` (the first trial of each cell), and per trial
``trace.jsonl``, ``summary.json``, ``status.jsonl`` (every ``bt/status`` seen),
``events.txt`` (the disturbance, the replayed failures and re-openings) and the process's log.

**Failure reasons.** A tree trial's trace is replayed through a fresh compile of the mission
with the trial's construction (no planners: the action nodes only watch their
postconditions, which is all the statuses depend on), and every δF reset, re-opening or
failure is reported with the conditions that were false at that tick (NoErr, the task's
precondition, its constraint) and the planner's error from ``bt/status``. A baseline trial
lists what each skill did.
"""

from __future__ import annotations

import csv
import json
import random
import shutil
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from bt_engine.mission import mission_file
from sim.keydoor.disturb import KINDS, NOTHING_HELD, STAGE_TICKS, STAGES, parse_disturbance

from .stats import wilson

ROOT = Path(__file__).resolve().parent.parent  # the checkout: the stack's processes start there
KEYDOOR = mission_file("keydoor")
DOCS_IMG = ROOT / "docs" / "img"
FIGURE = "keydoor-study-kinds"

__all__ = [
    "ALL_KINDS", "CELLS", "COLUMNS", "KIND_CELLS", "MODES", "PREDICTION", "STAGE_KINDS", "Config", "Row", "TrialSpec",
    "agreement", "cell_counts", "explain_baseline", "explain_bt", "pending", "plan", "plan_trials", "read_csv",
    "render_failures", "render_kind_table", "render_prediction", "render_report", "render_table", "render_targets",
    "run", "wilson", "write_csv", "write_figure",
]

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


COLUMNS = ("mode", "index", "seed", "table", "stage", "kind", "delay", "outcome", "ticks", "wall_s", "trace_satisfies",
           "fired_at", "effect", "reopens", "steps_per_tick", "reason", "ground_truth", "dir")
LEGACY_COLUMNS = ("mode", "index", "seed", "stage", "kind", "outcome", "ticks", "wall_s", "trace_satisfies", "fired_at",
                  "steps_per_tick", "reason", "ground_truth", "dir")  # the two-mode study's results.csv


@dataclass(slots=True)
class Row:
    """One line of results.csv."""

    mode: str
    index: int
    seed: int
    table: str
    stage: str
    kind: str
    delay: int | None
    outcome: str  # SUCCESS | FAILURE | TIMEOUT | ERROR
    ticks: int
    wall_s: float
    trace_satisfies: bool | None
    fired_at: int | None  # the tick the disturbance fired at
    effect: str  # what the sim did (its answer to the disturb request)
    reopens: int  # the recover tree's re-openings (summary.json ``recoveries``)
    steps_per_tick: float | None  # sim control steps per tick (10: the tick period is in sim time)
    reason: str
    ground_truth: str  # the sim's predicates at the end that were true
    dir: str

    @property
    def spec(self) -> TrialSpec:
        return TrialSpec(self.mode, self.index, self.seed, self.stage, self.kind, self.delay, self.table)

    @property
    def label(self) -> str:
        """``normal`` or ``STAGE:KIND``."""
        return f"{self.stage}:{self.kind}" if self.kind else "normal"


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


def pending(out: Path, specs: Sequence[TrialSpec]) -> tuple[list[TrialSpec], dict[tuple[str, int], Row]]:
    """(the trials of ``specs`` not yet in OUT/results.csv, the rows there by (mode, index)).
    ValueError when a row there is another trial than the plan's at its place."""
    csv_path = Path(out) / "results.csv"
    rows: dict[tuple[str, int], Row] = {}
    if csv_path.exists():
        for r in read_csv(csv_path):
            rows[(r.mode, r.index)] = r
    wanted = {(s.mode, s.index): s for s in specs}
    for key, r in rows.items():
        if key in wanted and r.spec != wanted[key]:
            raise ValueError(f"{csv_path} holds trial {r.spec.name} ({r.label}, moment {r.delay}), this study plans "
                             f"{wanted[key].name} (moment {wanted[key].delay}) there: another --seed, --kinds, "
                             "--trials, --per-kind or --delay; use another --out")
    return [s for s in specs if (s.mode, s.index) not in rows], rows


# ---------------------------------------------------------------- statistics and the tables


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


def render_table(rows: Sequence[Row], with_paper: bool = False) -> str:
    """The paper's table (trials of ``table = paper``): Table 3's layout per mode (Status ×
    Normal / disturbances in Task^Key, ^Door, ^Prize), then success rates with Wilson 95 %
    intervals. ``with_paper`` puts the paper's counts beside ours."""
    rows = [r for r in rows if r.table == "paper"]
    t = _tally(rows, lambda r: r.stage)
    modes = _modes(rows)
    lines: list[str] = []
    head = "| Status | Normal | Human disturbances in Task^Key | Task^Door | Task^Prize |"
    for m in modes:
        lines += [f"**{MODE_TITLE[m]}**", "", head, "|---|---:|---:|---:|---:|"]
        for i, label in enumerate(("Success", "Failure")):
            cells = []
            for cell in CELLS:
                k, n = t[m].get(cell, (0, 0))
                ours = (k, n - k)[i]
                cells.append(f"{ours} ({PAPER[m][cell][i]})" if with_paper and m in PAPER else str(ours))
            lines.append(f"| **{label}** | " + " | ".join(cells) + " |")
        lines.append("")
    if with_paper:
        lines += ["Each cell: this reproduction (the paper's Table 3 in parentheses; the paper has no `recover`).", ""]
    lines += ["Success rates with Wilson 95 % confidence intervals:", "",
              "| mode | Normal | Task^Key | Task^Door | Task^Prize | all disturbed | all |", "|---|---|---|---|---|---|---|"]
    groups = [[c] for c in CELLS] + [["key", "door", "prize"], list(CELLS)]
    tallies = [(m, t[m]) for m in modes]
    if with_paper:
        tallies += [(f"paper, {m}", {c: (s, s + f) for c, (s, f) in PAPER[m].items()}) for m in PAPER]
    for name, tm in tallies:
        lines.append(f"| {name} | " + " | ".join(_rate(*_sum(tm, g)) for g in groups) + " |")
    lines += ["", "Trials: " + ", ".join(f"{m} {_sum(t[m], CELLS)[1]}" for m in modes)
              + ". A TIMEOUT or ERROR outcome counts as a failure."]
    if "baseline" in t:
        for m in (x for x in modes if x != "baseline"):
            b, o = _sum(t["baseline"], CELLS[1:]), _sum(t[m], CELLS[1:])
            if b[1] and o[1]:
                (blo, bhi), (olo, ohi) = wilson(*b), wilson(*o)
                apart = "apart" if bhi < olo or ohi < blo else "overlapping"
                lines.append(f"All disturbed, {m} against baseline: [{olo:.2f}, {ohi:.2f}] and [{blo:.2f}, {bhi:.2f}], "
                             f"the intervals {apart}.")
    return "\n".join(lines) + "\n"


def _kind_cells(rows: Iterable[Row]) -> list[str]:
    """The per-kind table's cells: KIND_CELLS' order, then any other cell the rows hold."""
    cells = [f"{s}:{k}" for s in STAGES for k in KIND_CELLS.get(s, ())]
    extra = sorted({r.label for r in rows if r.kind} - set(cells),
                   key=lambda c: (list(STAGES).index(c.split(":")[0]), c))
    return cells + extra


def render_kind_table(rows: Sequence[Row]) -> str:
    """Every stage × kind cell (all the trials of that cell, both tables), per mode success
    with Wilson 95 % intervals; the undisturbed trials as the first line."""
    t = _tally(rows, lambda r: r.label)
    modes = _modes(rows)
    missed = Counter(r.label for r in rows if missed_moment(r))
    lines = ["| stage | kind | " + " | ".join(modes) + " | missed |", "|---|---|" + "---|" * (len(modes) + 1)]
    for cell in ["normal", *_kind_cells(rows)]:
        if not any(cell in t[m] for m in modes):
            continue
        stage, _, kind = cell.partition(":")
        n = sum(t[m].get(cell, (0, 0))[1] for m in modes)
        lines.append(f"| {stage} | {kind or '(undisturbed)'} | "
                     + " | ".join(_rate(*t[m].get(cell, (0, 0))) for m in modes)
                     + (f" | {missed[cell]} of {n} |" if kind else " | |"))
    lines += ["", "Missed: trials (all modes) whose disturbance came after the stage's action had ended, found "
              "nothing to snatch, was refused or never fired — the cell's rate then also counts scenes the person "
              "did not disturb."]
    return "\n".join(lines) + "\n"


def missed_moment(r: Row) -> bool:
    """Did the disturbance of this trial miss the stage's action (after it, nothing to snatch, refused, never)?"""
    if not r.kind:
        return False
    e = r.effect
    return r.fired_at is None or "had ended" in e or "nothing in the gripper" in e or e.startswith("refused")


def agreement(predicted: str, k: int, n: int) -> str:
    """``agrees``, ``disagrees`` or ``not run``: a predicted ✓ agrees when the Wilson 95 %
    interval reaches 0.9, a predicted ✗ when it reaches down to 0.1."""
    if n == 0:
        return "not run"
    lo, hi = wilson(k, n)
    ok = hi >= 0.9 if predicted.startswith("✓") else lo <= 0.1
    return "agrees" if ok else "disagrees"


def render_prediction(rows: Sequence[Row]) -> str:
    """The prediction (:data:`PREDICTION`, docs/keydoor-study.md) beside the measured rate,
    cell by cell and mode by mode; **≠** marks a disagreement."""
    t = _tally(rows, lambda r: r.label)
    modes = _modes(rows)
    lines = ["| stage | kind | " + " | ".join(modes) + " |", "|---|---|" + "---|" * len(modes)]
    verdicts: Counter[str] = Counter()
    wrong: list[str] = []
    for cell, pred in PREDICTION.items():
        stage, _, kind = cell.partition(":")
        out = []
        for m in modes:
            p = pred[MODES.index(m)]
            k, n = t.get(m, {}).get(cell, (0, 0))
            v = agreement(p, k, n)
            verdicts[v] += 1
            if v == "disagrees":
                wrong.append(f"{cell} {m}")
            out.append(f"{p} · {_rate(k, n)}" + (" **≠**" if v == "disagrees" else ""))
        lines.append(f"| {stage} | {kind} | " + " | ".join(out) + " |")
    lines += ["", "Each cell: predicted (✓ skill: the action's planner answers it; ✓ re-open: the recover tree "
              "re-runs an earlier task; ✗: no recovery) · measured successes with the Wilson 95 % interval. A ✓ "
              "agrees when the interval reaches 0.9, a ✗ when it reaches 0.1; **≠** marks a disagreement.", "",
              f"{verdicts['agrees']} agree, {verdicts['disagrees']} disagree, {verdicts['not run']} not run"
              + (f" (disagreeing: {', '.join(wrong)})." if wrong else ".")]
    return "\n".join(lines) + "\n"


def render_targets(rows: Sequence[Row]) -> str:
    """The issue's targets, each with what was measured and whether it is met."""
    paper = _tally([r for r in rows if r.table == "paper"], lambda r: r.stage)
    kinds = _tally(rows, lambda r: r.label)
    lines = ["| target | measured | met |", "|---|---|---|"]

    def add(target: str, kn: tuple[int, int], ok: Callable[[float], bool]) -> None:
        k, n = kn
        lines.append(f"| {target} | {_rate(k, n)} | {('yes' if ok(k / n) else '**no**') if n else '–'} |")

    if "sound" in paper:
        add("paper's table: sound ≥ 90 % of disturbed trials", _sum(paper["sound"], CELLS[1:]), lambda p: p >= 0.9)
    if "baseline" in paper:
        add("paper's table: baseline ≤ 10 % of disturbed trials", _sum(paper["baseline"], CELLS[1:]), lambda p: p <= 0.1)
    if "sound" in paper and "baseline" in paper:
        s, b = _sum(paper["sound"], CELLS[1:]), _sum(paper["baseline"], CELLS[1:])
        if s[1] and b[1]:
            apart = wilson(*b)[1] < wilson(*s)[0]
            lines.append(f"| the sound and baseline intervals apart | {_rate(*s)} vs {_rate(*b)} | "
                         f"{'yes' if apart else '**no**'} |")
    for m in _modes(rows):
        add(f"undisturbed ≥ 98 %: {m}", kinds.get(m, {}).get("normal", (0, 0)), lambda p: p >= 0.98)
    if "recover" in kinds:
        for cell in ("door:knock-key", "door:snatch"):
            add(f"recover {cell} ≥ 90 %", kinds["recover"].get(cell, (0, 0)), lambda p: p >= 0.9)
    if "recover" in kinds and "sound" in kinds:
        worse = []
        for cell in ["normal", *_kind_cells(rows)]:
            r, s = kinds["recover"].get(cell, (0, 0)), kinds["sound"].get(cell, (0, 0))
            if r[1] and s[1] and wilson(*r)[1] < wilson(*s)[0]:
                worse.append(f"{cell} ({_rate(*r)} vs {_rate(*s)})")
        lines.append("| no cell where recover does worse than sound beyond noise (the intervals apart) | "
                     + ("; ".join(worse) or "none") + f" | {'**no**' if worse else 'yes'} |")
    tree_ok = [r for r in rows if r.mode in TREE_MODES and r.outcome == "SUCCESS"]
    bad = [r for r in tree_ok if r.trace_satisfies is not True]
    lines.append(f"| every successful sound/recover trace satisfies Ψ^KD | {len(tree_ok) - len(bad)}/{len(tree_ok)} | "
                 f"{'yes' if not bad else '**no**: ' + ', '.join(f'{r.mode} #{r.index}' for r in bad)} |")
    return "\n".join(lines) + "\n"


def render_success_kinds(rows: Sequence[Row]) -> str:
    """What a SUCCESS in the tables is: the mission process's outcome (the tree's root, the
    baseline's chain) beside the sim's ground truth at the end — all three postconditions
    (``success``), and the trace's verdict under Ψ^KD — per mode."""
    lines = ["| mode | SUCCESS (the tables) | of them: the sim's `success` at the end | of them: the trace satisfies Ψ^KD "
             "| FAILURE with the sim's `success` at the end |", "|---|---:|---:|---:|---:|"]
    for m in _modes(rows):
        mine = [r for r in rows if r.mode == m]
        ok = [r for r in mine if r.outcome == "SUCCESS"]
        sim_ok = sum("success" in r.ground_truth.split() for r in ok)
        sat = sum(r.trace_satisfies is True for r in ok)
        other = sum("success" in r.ground_truth.split() for r in mine if r.outcome != "SUCCESS")
        lines.append(f"| {m} | {len(ok)}/{len(mine)} | {sim_ok}/{len(ok)} | {sat}/{len(ok)} | {other} |")
    return "\n".join(lines) + "\n"


def render_failures(rows: Sequence[Row]) -> str:
    """Every disturbed or failed trial, with what the person did and the reason (for a tree
    success: how it recovered)."""
    lines = ["| mode | trial | seed | disturbance | moment | what the sim did | outcome | ticks | Ψ^KD | reason |",
             "|---|---:|---:|---|---:|---|---|---:|---|---|"]
    for r in sorted(rows, key=lambda r: (MODES.index(r.mode) if r.mode in MODES else 9, r.index)):
        if r.outcome == "SUCCESS" and not r.kind and not r.reason.startswith("recovered"):
            continue
        sat = {True: "✓", False: "✗", None: "–"}[r.trace_satisfies]
        moment = f"+{r.delay}" if r.delay is not None else ""
        if r.fired_at is not None:
            moment += f" (tick {r.fired_at})"
        lines.append(f"| {r.mode} | {r.index} | {r.seed} | {r.label if r.kind else 'none'} | {moment} | "
                     f"{r.effect.replace('|', '/')} | {r.outcome} | {r.ticks} | {sat} | {r.reason.replace('|', '/')} |")
    return "\n".join(lines) + "\n" if len(lines) > 2 else ""


def render_report(rows: Sequence[Row], figure: str | None = None) -> str:
    """table.md: both tables, the prediction checked, the targets, every disturbed or failed trial."""
    text = "## The paper's table\n\n" + render_table(rows, with_paper=True)
    text += "\n## Per kind\n\nSuccesses per stage × kind cell (every trial of the cell, both tables):\n\n"
    text += render_kind_table(rows)
    if figure:
        text += f"\n![Success per cell with Wilson 95 % intervals, the modes side by side]({figure})\n"
    text += "\n## The prediction checked\n\n" + render_prediction(rows)
    text += "\n## Targets\n\n" + render_targets(rows)
    text += ("\n## Which success the tables count\n\nThe mission process's outcome — the tree's root status (sound, "
             "recover), the if-else chain's verdict (baseline: all three postconditions seen after its last skill) — "
             "beside the sim's ground truth at the end of the trial and Ψ^KD on the trace:\n\n" + render_success_kinds(rows))
    fails = render_failures(rows)
    if fails:
        text += ("\n## Every disturbed or failed trial\n\nMoment: ticks after the stage's action first ran (a snatch: "
                 "its tick of the hold, the n-th tick the gripper held a block), and the tick it fired; Ψ^KD: whether "
                 "the trace satisfies the formula.\n\n" + fails)
    return text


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


# ---------------------------------------------------------------- results.csv


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def write_csv(rows: Iterable[Row], path: Path) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_fmt(getattr(r, c)) for c in COLUMNS])
    tmp.replace(path)


def read_csv(path: Path) -> list[Row]:
    """Rows of a results.csv (this study's, or the older two-mode study's: its ``bt`` read as
    ``sound``, its trials in the paper's table with the fixed moment 2); ValueError when it is
    neither."""
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        names = tuple(reader.fieldnames or ())
        if names not in (COLUMNS, LEGACY_COLUMNS):
            raise ValueError(f"{path} is not a results.csv of the key-door study (columns {reader.fieldnames})")
        legacy = names == LEGACY_COLUMNS
        rows = []
        for d in reader:
            def opt(x: str, t):
                return None if x == "" else t(x)
            rows.append(Row(
                mode=LEGACY_MODES.get(d["mode"], d["mode"]), index=int(d["index"]), seed=int(d["seed"]),
                table="paper" if legacy else d["table"], stage=d["stage"], kind=d["kind"],
                delay=(2 if d["kind"] else None) if legacy else opt(d["delay"], int),
                outcome=d["outcome"], ticks=int(d["ticks"]), wall_s=float(d["wall_s"]),
                trace_satisfies=opt(d["trace_satisfies"], lambda x: x == "true"), fired_at=opt(d["fired_at"], int),
                effect="" if legacy else d["effect"], reopens=0 if legacy else int(d["reopens"] or 0),
                steps_per_tick=opt(d["steps_per_tick"], float), reason=d["reason"], ground_truth=d["ground_truth"],
                dir=d["dir"]))
        return rows


# ---------------------------------------------------------------- failure reasons


def _task_reason(task, s: Mapping[str, bool], fresh: bool) -> str:
    """The conditions of ``task`` false in state ``s`` (``fresh``: the attempt's first tick)."""
    from bt_engine.compiler import compile_condition
    from bt_engine.printer import to_infix

    out = []
    if not compile_condition(task.global_action)(s):
        out.append(f"{to_infix(task.global_action)} false")
    if fresh and not compile_condition(task.precondition)(s):
        out.append(f"precondition {to_infix(task.precondition)} false")
    if not compile_condition(task.task_constraint)(s) and not compile_condition(task.postcondition)(s):
        out.append(f"constraint {to_infix(task.task_constraint)} false")
    return ", ".join(out) or "T_TaskMax or a planner failure"


def explain_bt(steps: Sequence[Mapping[str, bool]], mission, statuses: Sequence[Mapping] = (),
               outcome: str | None = None, construction: str = "sound") -> tuple[str, list[str]]:
    """(a one-line reason, the events) for a tree trial, by replaying its trace through the
    tree of ``construction``.

    Each δF reset ("retry"), recover re-opening ("re-opened") or final failure names its
    task, the tick (1-based, as in ``bt/status`` and ``fired_at``) and the conditions false
    there; NoErr false is annotated with the planner's error seen in ``bt/status`` around
    that tick.
    """
    from bt_engine import Status, compile_mission
    from bt_engine.printer import to_infix

    tree = compile_mission(mission, construction)
    finals = [n for n in tree.nodes if n.kind == "finally"]
    task_of = {f.id: next(n for n in f.walk() if n.kind == "task") for f in finals}
    errors_at: dict[int, str] = {}
    for st in statuses:
        errs = "; ".join(f"{p.get('error')}" for _a, p in sorted((st.get("planners") or {}).items())
                         if isinstance(p, dict) and p.get("error"))
        if errs:
            errors_at.setdefault(int(st.get("tick", 0)), errs)
    found: list[tuple[int, str, str, str]] = []  # (tick, task, retry|re-opened|failed, why)
    succeeded: dict[str, int] = {}
    reopened_at: dict[str, list[int]] = {}
    fresh = {f.id: True for f in finals}
    seen = 0
    for t, s in enumerate(steps, 1):
        before = {f.id: (f.resets, f.status, f.done) for f in finals}
        tree.tick(s)
        reopened: set[str] = set()
        events = tree.recovery.events if tree.recovery is not None else []
        for e in events[seen:]:
            reopened |= set(e.reopened)
            for p in e.providers:
                reopened_at.setdefault(p, []).append(t)
                found.append((t, p, "re-opened", f"for {', '.join(e.failed)}, which failed for want of "
                              f"{', '.join(e.conditions)}"))
        seen = len(events)
        for f in finals:
            name = task_of[f.id].name
            resets, status, done = before[f.id]
            if f.done and not done:
                succeeded.setdefault(name, t)
            failed_now = f.resets > resets or (f.status is Status.FAILURE and status is not Status.FAILURE)
            if failed_now and f.id not in reopened:
                why = _task_reason(task_of[f.id].task, s, fresh[f.id])
                if "NoErr false" in why:
                    err = next((errors_at[k] for k in range(t + 1, t - 6, -1) if k in errors_at), "")
                    if err:
                        why += f" (planner: {err})"
                found.append((t, name, "retry" if f.resets > resets else "failed", why))
            fresh[f.id] = failed_now or f.status is Status.IDLE
        if tree.done:
            break
    events_out = [f"tick {t}: {name} {what}: {why}" for t, name, what, why in found]
    final = tree.status.value
    timed_out = len(steps) >= mission.time_limit
    if outcome and final != outcome and not (outcome == "FAILURE" and timed_out):
        events_out.append(f"replay ends {final}, the ticker {outcome} (a planner failure the trace does not show)")
    if outcome == "SUCCESS":
        return ("recovered: " + "; ".join(events_out)) if events_out else "", events_out
    if timed_out:
        return f"time limit ({mission.time_limit} ticks)", events_out
    failed = [x for x in found if x[2] == "failed"]
    if not failed:
        return (events_out[-1] if events_out else f"no task failed in the replay (outcome {outcome})"), events_out
    task = failed[-1][1]
    mine = [(t, name, what, why) for t, name, what, why in found if name == task]
    parts = [f"{name} {what} at tick {t}: {why}" for t, name, what, why in mine]
    posts = {f.name: to_infix(f.task.postcondition) for f in task_of.values()}
    for n, t in succeeded.items():  # an earlier task's achievement undone: its F has succeeded for good
        if n == task or not any(f"{posts[n]} false" in why for *_x, why in mine):
            continue
        if tree.recovery is None:
            parts.append(f"{posts[n]} is {n}'s postcondition: {n} had succeeded at tick {t} and its F is not re-run")
        elif n in reopened_at:
            parts.append(f"{posts[n]} is {n}'s postcondition: {n} had succeeded at tick {t}, was re-opened at tick(s) "
                         f"{', '.join(map(str, reopened_at[n]))} and did not make it true again")
        else:
            parts.append(f"{posts[n]} is {n}'s postcondition: {n} had succeeded at tick {t} and was not re-opened "
                         f"(its θ spent, or it could not start: NoErr or its precondition false)")
    return "; ".join(parts), events_out


def explain_baseline(summary: Mapping, final_state: Mapping[str, bool] | None = None) -> str:
    """What each skill of the if-else chain did, and which postconditions are false at the end."""
    parts = []
    for st in summary.get("steps", []):
        how = st.get("how") or "running"
        if how == "postcondition":
            parts.append(f"{st['skill']} done")
        else:
            parts.append(f"{st['skill']} {how}" + (f" ({st['error']})" if st.get("error") else "")
                         + f" at tick {st.get('ended')}")
    if final_state is not None:
        false = [p for p in ("KeyStacked", "KeyDoorPassive", "PrizePassive") if not final_state.get(p, False)]
        if false and summary.get("outcome") != "SUCCESS":
            parts.append("at the end " + ", ".join(false) + " false; no retry")
    return "; ".join(parts)


# ---------------------------------------------------------------- the stack


class StudyStack:
    """Router, sim, perception and planner (services/launch.py Stack) and one Zenoh session."""

    SERVICES = ("router", "sim", "perception", "planner")

    def __init__(self, logdir: Path, seed: int, speed: float | None, log: Callable[[str], None],
                 free_run: bool = False) -> None:
        self.logdir, self.seed, self.speed, self.log, self.free_run = logdir, seed, speed, log, free_run
        self.stack = None
        self.session = None
        self.starts = 0

    def start(self) -> None:
        import zenoh

        from services.common import make_config
        from services.keys import Keys
        from services.launch import Stack

        self.close()
        self.starts += 1
        st = Stack(self.logdir / f"stack{self.starts}")
        self.stack = st
        t0 = time.monotonic()
        st.start("router", "router")
        if not st.wait_log("router", "up:", 30):
            raise RuntimeError("the router did not come up:\n" + st.log("router")[-2000:])
        st.start("sim", "sim", "--seed", str(self.seed), "--speed", "max" if self.speed is None else f"{self.speed:g}",
                 *(("--free-run",) if self.free_run else ()))
        st.start("perception", "perception")
        st.start("planner", "planner", "--instance", "study")
        for label, text, timeout in (("sim", "steps/s", 300), ("perception", "perception up", 120),
                                     ("planner", "serving", 180)):
            if not st.wait_log(label, text, timeout):
                raise RuntimeError(f"the {label} service did not come up:\n" + st.log(label)[-3000:])
        self.keys = Keys(st.ns)
        self.session = zenoh.open(make_config("client", [st.endpoint]))
        self.status_sub = self.session.declare_subscriber(self.keys.bt_status, zenoh.handlers.FifoChannel(1024))
        self.state_sub = self.session.declare_subscriber(self.keys.sim_state, zenoh.handlers.RingChannel(4))
        self.props_sub = self.session.declare_subscriber(self.keys.props("perception"), zenoh.handlers.RingChannel(8))
        from services.common import Inbox

        self.go = Inbox(self.session, self.keys.sim_sync, 64)  # lock-step: the observers' turn of each step
        self.log(f"stack up in {time.monotonic() - t0:.0f} s (router {st.endpoint}, namespace {st.ns})")

    def healthy(self) -> bool:
        return self.stack is not None and all(self.stack.alive(s) for s in self.SERVICES)

    def ensure(self) -> None:
        """Start the stack, or start it again when one of its services has died."""
        if self.stack is not None and not self.healthy():
            dead = [s for s in self.SERVICES if not self.stack.alive(s)]
            self.log(f"restarting the stack: {', '.join(dead)} died (logs in {self.stack.logdir})")
        if not self.healthy():
            self.start()

    def control(self, timeout: float = 30.0, **req) -> dict:
        """One ``<ns>/sim/control`` request; the sim's reply (``ok`` false when nobody answered)."""
        from services.keys import BadMessage, decode, encode

        payload = encode("control", **req)
        for reply in self.session.get(self.keys.sim_control, payload=payload, timeout=timeout):
            try:
                return decode("control_reply", reply.ok.payload)
            except (BadMessage, AttributeError) as exc:
                return {"ok": False, "msg": f"bad reply: {exc}"}
        return {"ok": False, "msg": "no reply from the sim"}

    def latest_state(self) -> dict | None:
        from services.keys import BadMessage, decode

        last = None
        while (s := self.state_sub.try_recv()) is not None:
            try:
                last = decode("state", s.payload)
            except BadMessage:
                pass
        return last

    def reset(self, seed: int, expect: Sequence[str] = (), timeout: float = 60.0) -> None:
        """Reset the scene. In lock-step the sim then holds its step 0 until a participant of each
        of ``expect`` (the trial's process, the watcher) has joined: their first step is the new
        scene's first, nothing to wait for here. Free-running, wait until perception has used a
        frame of the new scene."""
        from services.keys import BadMessage, decode

        rep = self.control(op="reset", seed=seed, **({} if self.free_run else {"expect": list(expect)}))
        if not rep.get("ok"):
            raise RuntimeError(f"sim reset failed: {rep.get('msg')}")
        self.latest_state()  # drop frames from before the reset
        while self.go.try_recv() is not None:
            pass
        if not self.free_run:
            return
        epoch = int(rep["msg"].split("(epoch ")[1].split(",")[0].split(")")[0]) if "(epoch " in rep["msg"] else None
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            while (p := self.props_sub.try_recv()) is not None:
                try:
                    msg = decode("props", p.payload)
                except BadMessage:
                    continue
                if msg.get("epoch") == epoch and msg.get("valid_at") is not None:
                    return
            time.sleep(0.05)
        self.log(f"warning: perception has not seen the reset scene (seed {seed}) within {timeout:.0f} s")

    def drain_status(self) -> None:
        while self.status_sub.try_recv() is not None:
            pass

    def close(self) -> None:
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001 - closing a session whose router is gone
                pass
            self.session = None
        if self.stack is not None:
            self.stack.close()


def _run_one(ss: StudyStack, cfg: Config, spec: TrialSpec, trialdir: Path, video: bool) -> Row:
    """Reset, run the mode's process, disturb when due, wait for its end; the results row."""
    from bt_engine import load_mission

    m = load_mission(cfg.mission)
    if trialdir.exists():
        shutil.rmtree(trialdir)  # a trial interrupted before its row was written
    trialdir.mkdir(parents=True)
    ss.ensure()
    module = "baseline" if spec.mode == "baseline" else "ticker"
    ss.reset(spec.seed, expect=(module, "watcher"))
    dist = parse_disturbance(spec.disturbance, seed=spec.seed, delay=spec.delay) if spec.disturbance else None
    ss.drain_status()
    ss.latest_state()
    cmd = [sys.executable, "-m", f"services.{module}", str(cfg.mission), "--out", str(trialdir),
           "--period", str(cfg.period)]
    if module == "ticker":
        cmd += ["--construction", spec.mode]
    if video:
        cmd.append("--video")
    logf = (trialdir / f"{module}.log").open("wb")
    t0 = time.monotonic()
    from services.lockstep import Participant

    sync = Participant(ss.session, ss.keys, "observe", "watcher")  # the sim's step 0 waits for it and the process
    proc = subprocess.Popen(cmd, cwd=ROOT, env=ss.stack.env, stdout=logf, stderr=subprocess.STDOUT)
    logf.close()
    try:
        return _watch(ss, cfg, spec, trialdir, proc, t0, module, dist, m, sync)
    finally:
        sync.close()
        if proc.poll() is None:  # an exception on the way: do not leave the process behind
            proc.kill()
            proc.wait()


def _watch(ss: StudyStack, cfg: Config, spec: TrialSpec, trialdir: Path, proc: subprocess.Popen, t0: float,
           module: str, dist, m, sync) -> Row:
    """Follow one running trial to its end: disturb when due, then read its files into a Row.

    A lock-step participant (``sync``, stage ``observe``): at each step the sim hands it (``sim/sync``)
    it reads every status so far, disturbs when due, then acknowledges — the same step on any machine."""
    from bt_engine import holds
    from bt_engine.traceio import read_trace
    from services.keys import BadMessage, decode

    events: list[str] = []
    effect = ""
    every = max(1, round(cfg.period * 20))  # control steps per tick (the sim's 20 Hz)
    first_step = last_step = None
    final_truth: dict[str, bool] = {}
    last_tick = 0
    timed_out = False
    with (trialdir / "status.jsonl").open("w", encoding="utf-8") as status_log:
        statuses: list[dict] = []
        while True:
            ended = proc.poll() is not None
            go = ss.go.try_recv()
            while (s := ss.status_sub.try_recv()) is not None:
                try:
                    msg = decode("status", s.payload)
                except BadMessage:
                    continue
                rec = {"tick": msg["tick"], "status": msg["status"], "running": msg["running"], "stale": msg["stale"],
                       "planners": {a: {"state": p.get("state"), "error": p.get("error", "")}
                                    for a, p in (msg.get("planners") or {}).items() if isinstance(p, dict)}}
                statuses.append(rec)
                status_log.write(json.dumps(rec, separators=(",", ":")) + "\n")
                last_tick = msg["tick"]
                if dist is not None and dist.due(msg["tick"], set(msg["running"])):
                    dist.fired_at = msg["tick"]
                    rep = ss.control(op="disturb", kind=dist.kind, seed=spec.seed, hold=dist.delay)
                    text = str(rep.get("msg", ""))
                    if rep.get("ok") and text.endswith(NOTHING_HELD):
                        dist.fired_at = None  # a snatch waits for its tick of the hold: ask again next tick
                        continue
                    head, sep, rest = text.partition(": ")  # the sim says "tick <its step>: what it did"
                    if sep and head.startswith("tick "):
                        text = f"(sim step {head[5:]}) {rest}"
                        effect = rest
                    else:
                        effect = text
                    if not rep.get("ok"):
                        effect = f"refused: {text}"
                    if STAGES[spec.stage] not in msg["running"]:
                        effect += f" (after {STAGES[spec.stage]} had ended)"
                    events.append(f"tick {msg['tick']}: {text}" if rep.get("ok")
                                  else f"tick {msg['tick']}: disturbance refused: {text}")
            st = ss.latest_state()
            if st is not None:
                if first_step is None:
                    first_step = st["step"]
                last_step = st["step"]
                final_truth = st["predicates"]
            if go is not None:
                step = decode("sync", go.payload)["step"]
                sync.ack(step, (step // every + 1) * every)  # statuses come at ticks: the next tick's step
            if ended:
                break
            if time.monotonic() - t0 > cfg.trial_timeout:
                timed_out = True
                proc.terminate()
                try:
                    proc.wait(20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                break
            if go is None:
                ss.go.event.wait(0.05)
                ss.go.event.clear()
    wall = time.monotonic() - t0
    rc = proc.returncode
    summary_path = trialdir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    trace_path = trialdir / "trace.jsonl"
    try:
        steps = read_trace(trace_path.open(encoding="utf-8"), str(trace_path)) if trace_path.exists() else []
    except Exception:  # noqa: BLE001 - an empty or cut trace (a process that died early)
        steps = []
    sat = summary.get("trace_satisfies")
    if sat is None and steps:
        sat = bool(holds(m.formula, steps))
    outcome = summary.get("outcome") or ("TIMEOUT" if timed_out else "ERROR")
    reason, bt_events = _reason(spec, outcome, steps, statuses, summary, m, dist.fired_at if dist else None)
    events += bt_events
    if timed_out:
        reason = f"stopped after {cfg.trial_timeout:.0f} s wall; " + reason
    elif outcome == "ERROR":
        reason = f"{module} exited {rc} without a result; " + reason
    (trialdir / "events.txt").write_text("\n".join(events) + ("\n" if events else ""), encoding="utf-8")
    spt = (last_step - first_step) / last_tick if first_step is not None and last_step is not None and last_tick else None
    return Row(spec.mode, spec.index, spec.seed, spec.table, spec.stage, spec.kind, spec.delay, outcome,
               int(summary.get("ticks", last_tick)), round(wall, 1), sat, dist.fired_at if dist else None, effect,
               len(summary.get("recoveries") or ()), round(spt, 2) if spt is not None else None, reason,
               " ".join(sorted(k for k, v in final_truth.items() if v)), str(trialdir.relative_to(cfg.out)))


def _reason(spec: TrialSpec, outcome: str, steps: Sequence[Mapping[str, bool]], statuses: Sequence[Mapping],
            summary: Mapping, m, fired: int | None) -> tuple[str, list[str]]:
    """The results row's reason and the tree's replay events for one finished trial."""
    events: list[str] = []
    if spec.mode in TREE_MODES:
        if steps:
            reason, events = explain_bt(steps, m, statuses, outcome, construction=spec.mode)
        else:
            reason = "no trace"
        if outcome == "SUCCESS" and spec.kind and not reason:
            reason = "no task condition went false: the running action still reached its postcondition"
    else:
        reason = explain_baseline(summary, steps[-1] if steps else None) if summary else "no summary"
    if spec.stage == "door" and spec.kind in UNSTACKING and fired is not None:
        reason = (reason + "; " if reason else "") + unstacking_seen(steps, fired)
    if spec.kind and fired is None:
        reason = (reason + "; " if reason else "") + _never_fired(spec, statuses)
    return reason, events


def _never_fired(spec: TrialSpec, statuses: Sequence[Mapping]) -> str:
    """Why a trial's disturbance never fired: its stage never ran, or (a snatch) the gripper
    did not hold a block for the drawn number of ticks while it ran."""
    if not any(STAGES.get(spec.stage) in (st.get("running") or ()) for st in statuses):
        return f"the {spec.stage} stage never ran: no disturbance"
    if spec.kind == "snatch" and spec.delay is not None:
        return f"the snatch never fired: the gripper held no block for {spec.delay} ticks while {STAGES[spec.stage]} ran"
    return "the disturbance never fired"


UNSTACKING = ("knock-key", "snatch", "move-key", "move-door")  # door-stage kinds that take the key off the door


def unstacking_seen(steps: Sequence[Mapping[str, bool]], fired: int) -> str:
    """When the mission first saw KeyStacked false after a door-stage disturbance fired at
    tick ``fired`` (ticks 1-based, ``steps[i]`` is tick i + 1), and what it saw then: whether
    ψKey's constraint VisibleKeyDoor (both blocks in the active region) still held, i.e.
    whether re-stacking the key could start."""
    for i in range(max(fired - 1, 0), len(steps)):
        s = steps[i]
        if not s.get("KeyStacked", True):
            seen = ", ".join(f"{p} {str(bool(s.get(p))).lower()}" for p in ("VisibleKeyDoor", "KeyDoorPassive"))
            return f"KeyStacked seen false at tick {i + 1}, {i + 1 - fired} ticks after the disturbance ({seen})"
    return "KeyStacked never seen false after the disturbance"


def reexplain(out: Path, rows: Sequence[Row], mission: Path = KEYDOOR) -> list[Row]:
    """The rows with their reasons computed again from the trial directories (``--table-only``):
    a study run by an older version gets today's explanations. TIMEOUT/ERROR rows are kept."""
    from bt_engine import load_mission
    from bt_engine.traceio import read_trace

    m = load_mission(mission)
    new = []
    for r in rows:
        d = Path(out) / r.dir
        if r.outcome not in ("SUCCESS", "FAILURE") or not (d / "summary.json").exists():
            new.append(r)
            continue
        summary = json.loads((d / "summary.json").read_text())
        try:
            steps = read_trace((d / "trace.jsonl").open(encoding="utf-8"), str(d / "trace.jsonl"))
        except Exception:  # noqa: BLE001 - a missing or cut trace: keep the row's reason
            new.append(r)
            continue
        statuses = [json.loads(x) for x in (d / "status.jsonl").read_text().splitlines() if x.strip()] \
            if (d / "status.jsonl").exists() else []
        reason, events = _reason(r.spec, r.outcome, steps, statuses, summary, m, r.fired_at)
        old = (d / "events.txt").read_text().splitlines() if (d / "events.txt").exists() else []
        disturb = [x for x in old if "(sim step" in x or "disturbance refused" in x]
        (d / "events.txt").write_text("\n".join(disturb + events) + ("\n" if disturb or events else ""), encoding="utf-8")
        new.append(replace(r, reason=reason, reopens=len(summary.get("recoveries") or ())))
    return new


# ---------------------------------------------------------------- the study


@dataclass
class Result:
    rows: list[Row]
    ran: int
    wall: float
    files: list[Path] = field(default_factory=list)  # table.md, the figures (and their copies in docs/img)


def write_outputs(out: Path, rows: Sequence[Row], docs: Path | None = None,
                  log: Callable[[str], None] = lambda s: None) -> list[Path]:
    """table.md and the figure (copied into ``docs`` when given); the paths written."""
    out = Path(out)
    files: list[Path] = []
    try:
        figs = write_figure(rows, out)
    except ImportError:
        log("no figure: matplotlib is not installed (pip install 'ltlfbt[experiments]')")
        figs = []
    files += figs
    if docs is not None and figs:
        docs.mkdir(parents=True, exist_ok=True)
        for p in figs:
            shutil.copyfile(p, docs / p.name)
            files.append(docs / p.name)
    (out / "table.md").write_text(render_report(rows, figs[0].name if figs else None), encoding="utf-8")
    return [out / "table.md", *files]


def run(cfg: Config, specs: Sequence[TrialSpec] | None = None, progress: Callable[[Row], None] | None = None,
        log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True)) -> Result:
    """Run every trial of ``specs`` (default: the plan of ``cfg``) whose row is not in
    OUT/results.csv yet; write results.csv after each trial, table.md and the figure at the end."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if specs is None:
        specs = plan(cfg)
    csv_path = out / "results.csv"
    todo, rows = pending(out, specs)
    wanted = {(s.mode, s.index) for s in specs}
    videos = out / "videos"
    t0 = time.monotonic()
    if todo:
        log(f"keydoor study: {len(todo)} trial(s) to run, {len(specs) - len(todo)} already in {csv_path}")
        ss = StudyStack(out / "logs", cfg.seed, cfg.speed, log, cfg.free_run)
        try:
            for spec in todo:
                cell_video = videos / f"{spec.mode}-{spec.cell}.mp4"
                want_video = cfg.video and not cell_video.exists()
                trialdir = out / "trials" / spec.name
                row = _run_one(ss, cfg, spec, trialdir, want_video)
                if want_video and (trialdir / "video.mp4").exists():
                    videos.mkdir(exist_ok=True)
                    shutil.move(str(trialdir / "video.mp4"), cell_video)
                rows[(spec.mode, spec.index)] = row
                write_csv(sorted(rows.values(), key=lambda r: (r.index, MODES.index(r.mode))), csv_path)
                if progress:
                    progress(row)
        finally:
            ss.close()
    ordered = sorted(rows.values(), key=lambda r: (r.index, MODES.index(r.mode)))
    write_csv(ordered, csv_path)
    mine = [r for r in ordered if (r.mode, r.index) in wanted]
    files = write_outputs(out, mine, cfg.docs, log)
    return Result(mine, len(todo), time.monotonic() - t0, files)

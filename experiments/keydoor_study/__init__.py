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

**The package**, one module per job: :mod:`.plan` (the modes, cells and kinds, TrialSpec,
Config, the trial plan), :mod:`.stack` (StudyStack), :mod:`.run` (a trial run and watched,
the study), :mod:`.explain` (failure reasons from the replayed traces), :mod:`.results`
(results.csv), :mod:`.tally` (the statistics, Wilson intervals from experiments/stats.py),
:mod:`.report` (the Markdown, table.md), :mod:`.figures` (the figure). Every name below is
re-exported here: ``from experiments import keydoor_study as ks; ks.plan(...)``. ``ks.plan`` and
``ks.run`` are the functions, not the modules of those names: reach a module with
``from experiments.keydoor_study.plan import …``.
"""

from __future__ import annotations

from ..stats import wilson
from .explain import (
    UNSTACKING, explain_baseline, explain_bt, missed_moment, reexplain, unstacking_seen,
)
from .figures import write_figure
from .plan import (
    ALL_KINDS, CELLS, DOCS_IMG, FIGURE, KEYDOOR, KIND_CELLS, LEGACY_MODES, MODE_TITLE, MODES, PAPER, PREDICTION, ROOT,
    STAGE_KINDS, TABLES, TASK_OF_STAGE, TREE_MODES, Config, TrialSpec, cell_counts, check_kinds, parse_kinds, plan,
    plan_trials,
)
from .report import (
    render_failures, render_kind_table, render_prediction, render_report, render_success_kinds, render_table,
    render_targets, write_outputs,
)
from .results import COLUMNS, LEGACY_COLUMNS, Row, pending, read_csv, write_csv
from .run import Result, run
from .stack import StudyStack
from .tally import agreement

__all__ = [
    "ALL_KINDS", "CELLS", "COLUMNS", "KIND_CELLS", "MODES", "PREDICTION", "STAGE_KINDS", "Config", "Row", "TrialSpec",
    "agreement", "cell_counts", "explain_baseline", "explain_bt", "pending", "plan", "plan_trials", "read_csv",
    "render_failures", "render_kind_table", "render_prediction", "render_report", "render_table", "render_targets",
    "run", "wilson", "write_csv", "write_figure",
]

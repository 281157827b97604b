"""The key-door study (the package experiments/keydoor_study/, ``ltlfbt experiment keydoor``) and the
if-else baseline service (services/baseline.py).

Fast tests: the trial plan (the paper's 40 : 20 : 20 : 20 split, the per-kind top-up, the same
scenes in the three modes, kinds per stage from sim.keydoor.disturb.KINDS, the drawn moment,
resumption), Wilson intervals, the tables and the prediction check, the figure, the if-else
chain on scripted planners, the failure explanation of a replayed trace (sound and recover),
the command's bad input and --help.

On the real stack (marker ``sim``, one stack, a few minutes): three trials, one per mode —
sound with the key moved during the key task, baseline and recover with the key removed —
then the same study again (resumed: nothing runs) and ``--table-only``. The long version
(marker ``chaos``, ``LTLFBT_CHAOS=1``) runs ``ltlfbt experiment keydoor --quick --per-kind 0``.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from bt_engine import holds, load_mission
from bt_engine.planning import Feedback
from bt_engine.traceio import read_trace
from experiments import keydoor_study as ks
from sim.keydoor.disturb import HOLD_TICKS, KINDS, STAGE_TICKS, STAGES, parse_disturbance
from planners.baseline_keydoor import IfElseRunner
from services.launch import ROOT

from .conftest import MISSIONS

KD = MISSIONS / "keydoor.toml"


# ---------------------------------------------------------------- the plan


def _by_mode(specs, mode):
    return [s for s in specs if s.mode == mode]


def test_default_plan_is_the_papers_table_and_the_per_kind_cells():
    """40 undisturbed and 20 per stage per mode in the paper's table; ≥ 10 per mode in every kind cell."""
    specs = ks.plan(ks.Config(out=Path("x")))
    for mode in ks.MODES:
        mine = _by_mode(specs, mode)
        paper = Counter(s.stage for s in mine if s.table == "paper")
        assert paper == {"normal": 40, "key": 20, "door": 20, "prize": 20}
        assert all(s.kind in ks.STAGE_KINDS[s.stage] for s in mine if s.table == "paper" and s.kind)
        cells = Counter((s.stage, s.kind) for s in mine if s.kind)
        for stage, kinds in ks.KIND_CELLS.items():
            for kind in kinds:
                assert cells[stage, kind] >= 10, (stage, kind)
        # the top-up adds only what the paper's table lacks
        for (stage, kind), n in cells.items():
            from_paper = sum(1 for s in mine if s.table == "paper" and (s.stage, s.kind) == (stage, kind))
            assert n == max(10, from_paper)
        assert len({s.seed for s in mine}) == len(mine) == len({s.index for s in mine})
    assert len(specs) == 3 * (100 + sum(max(0, 10 - n) for n in (7, 7, 6)) + 10 * (2 + 6 + 2))
    # the paper's table's kinds are drawn balanced: within one of each other per stage
    for stage, kinds in ks.STAGE_KINDS.items():
        n = Counter(s.kind for s in _by_mode(specs, "sound") if s.table == "paper" and s.stage == stage)
        assert set(n) == set(kinds) and max(n.values()) - min(n.values()) <= 1
    assert ks.plan(ks.Config(out=Path("x"))) == specs
    other = ks.plan(ks.Config(out=Path("x"), seed=2))
    assert [s.kind for s in other if s.table == "paper"] != [s.kind for s in specs if s.table == "paper"]


def test_the_same_scene_disturbance_and_moment_in_every_mode():
    """The paired design: an index is one scene, one kind, one moment, in all three modes."""
    specs = ks.plan_trials(ks.cell_counts(25), seed=5, per_kind=3)
    by_index: dict[int, set] = {}
    for s in specs:
        by_index.setdefault(s.index, set()).add((s.seed, s.table, s.stage, s.kind, s.delay))
    assert all(len(v) == 1 for v in by_index.values())
    assert Counter(s.index for s in specs) == {i: 3 for i in by_index}
    assert {s.mode for s in specs} == set(ks.MODES) == {"baseline", "sound", "recover"}
    two = ks.plan_trials(ks.cell_counts(25), seed=5, per_kind=3, modes=("sound", "recover"))
    assert [(s.index, s.stage, s.kind, s.delay) for s in two if s.mode == "sound"] == \
        [(s.index, s.stage, s.kind, s.delay) for s in specs if s.mode == "sound"]
    with pytest.raises(ValueError, match="unknown mode"):
        ks.plan_trials(ks.cell_counts(4), modes=("bt",))


def test_kinds_per_stage_come_from_the_simulators_kinds():
    """Every kind the study uses is one of sim.keydoor.disturb.KINDS, and every KIND has a cell."""
    assert ks.ALL_KINDS is KINDS
    assert set(ks.STAGE_KINDS) == set(ks.KIND_CELLS) == set(STAGES)
    for stage, kinds in ks.STAGE_KINDS.items():
        assert set(kinds) <= set(ks.KIND_CELLS[stage]) <= set(KINDS)
        assert all(k.startswith(("move-", "snatch")) for k in kinds)  # the person moves and snatches
    assert {k for ks_ in ks.KIND_CELLS.values() for k in ks_} == set(KINDS)
    assert "knock-key" in ks.KIND_CELLS["door"] and "remove-prize" in ks.KIND_CELLS["prize"]
    # the prediction covers exactly the per-kind cells
    assert set(ks.PREDICTION) == {f"{s}:{k}" for s, kinds in ks.KIND_CELLS.items() for k in kinds}
    assert all(p[0] == "✗" for p in ks.PREDICTION.values())  # the baseline recovers from nothing
    with pytest.raises(ValueError, match="unknown kind"):
        ks.plan_trials(ks.cell_counts(4), kind_cells={"key": ("fly-away",)})


def test_the_moment_is_drawn_over_the_stages_action():
    """Each disturbed trial's moment is parse_disturbance(delay=None)'s, inside 1 … STAGE_TICKS − 1
    (a snatch's inside the hold, 1 … HOLD_TICKS)."""
    specs = [s for s in ks.plan(ks.Config(out=Path("x"))) if s.mode == "baseline"]
    delays = [s.delay for s in specs if s.kind and s.kind != "snatch"]
    assert all(1 <= d < STAGE_TICKS for d in delays)
    holds = [s.delay for s in specs if s.kind == "snatch"]  # a snatch's: the tick of the hold
    assert all(1 <= d <= HOLD_TICKS for d in holds) and len(set(holds)) > HOLD_TICKS // 2
    assert all(s.delay is None for s in specs if not s.kind)
    for s in specs[:40]:
        if s.kind:
            assert s.delay == parse_disturbance(s.disturbance, seed=s.seed, delay=None).delay
    assert len(set(delays)) > STAGE_TICKS // 2  # drawn, not fixed
    assert min(delays) < STAGE_TICKS / 4 and max(delays) > STAGE_TICKS * 3 / 4
    fixed = ks.plan_trials(ks.cell_counts(8), delay=2, per_kind=0)
    assert {s.delay for s in fixed if s.kind} == {2}


def test_quick_and_custom_plans():
    """--quick is one trial per cell; --per-kind 0 adds nothing; --trials keeps the proportions."""
    quick = ks.plan_trials({c: 1 for c in ks.CELLS}, per_kind=1)
    cells = {(s.stage, s.kind) for s in quick if s.mode == "sound" and s.kind}
    assert len(cells) == sum(len(k) for k in ks.KIND_CELLS.values())
    assert len(quick) == 3 * (1 + len(cells))
    assert len(ks.plan_trials({c: 1 for c in ks.CELLS}, per_kind=0)) == 12
    assert ks.cell_counts(100) == {"normal": 40, "key": 20, "door": 20, "prize": 20}
    assert ks.cell_counts(25) == {"normal": 10, "key": 5, "door": 5, "prize": 5}
    assert sum(ks.cell_counts(7).values()) == 7
    with pytest.raises(ValueError):
        ks.cell_counts(0)
    with pytest.raises(ValueError):
        ks.plan_trials(ks.cell_counts(4), per_kind=-1)


def test_parse_kinds():
    k = ks.parse_kinds("door=knock-key, move-door ; prize=move-prize")
    assert k["door"] == ("knock-key", "move-door") and k["prize"] == ("move-prize",)
    assert k["key"] == ks.STAGE_KINDS["key"]
    assert ks.parse_kinds("door=snatch,move-stack")["door"] == ("snatch", "move-stack")
    for bad in ("door=fly-away", "lid=move-key", "key="):
        with pytest.raises(ValueError):
            ks.parse_kinds(bad)


# ---------------------------------------------------------------- resumption


def _row(mode, index, stage, outcome, kind="", table="paper", delay=None, sat=None):
    return ks.Row(mode, index, index + 1, table, stage, kind, delay if delay is not None else (3 if kind else None),
                  outcome, 10, 1.0, (outcome == "SUCCESS") if sat is None else sat, None, "", 0, 10.0, "", "", "x")


def _from(spec, outcome="SUCCESS"):
    return ks.Row(spec.mode, spec.index, spec.seed, spec.table, spec.stage, spec.kind, spec.delay, outcome, 10, 2.0,
                  True, None, "moved the key", 0, 10.0, "", "", "trials/" + spec.name)


def test_resumption_skips_the_trials_in_results_csv(tmp_path):
    """Rows already in results.csv are not planned again; another plan at their place is refused."""
    specs = ks.plan_trials({c: 1 for c in ks.CELLS}, per_kind=1)
    todo, rows = ks.pending(tmp_path, specs)
    assert todo == specs and rows == {}
    done = [_from(s) for s in specs[:7]]
    ks.write_csv(done, tmp_path / "results.csv")
    assert ks.read_csv(tmp_path / "results.csv") == done  # the CSV round-trips every field
    todo, rows = ks.pending(tmp_path, specs)
    assert todo == specs[7:] and set(rows) == {(s.mode, s.index) for s in specs[:7]}
    with pytest.raises(ValueError, match="another --out"):
        ks.pending(tmp_path, ks.plan_trials({c: 1 for c in ks.CELLS}, seed=9, per_kind=1))
    with pytest.raises(ValueError, match="another --out"):  # the same scenes at another moment
        ks.pending(tmp_path, ks.plan_trials({c: 1 for c in ks.CELLS}, per_kind=1, delay=2))


def test_an_older_two_mode_results_csv_reads_bt_as_sound(tmp_path):
    """The two-mode study's results.csv: its ``bt`` rows are ``sound``, in the paper's table, moment 2."""
    p = tmp_path / "results.csv"
    with p.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(ks.LEGACY_COLUMNS)
        w.writerow(["bt", 3, 4, "key", "move-key", "SUCCESS", 120, 60.5, "true", 47, 9.2, "", "KeyStacked", "trials/x"])
        w.writerow(["baseline", 0, 1, "normal", "", "SUCCESS", 130, 61.0, "true", "", 9.1, "", "", "trials/y"])
    rows = ks.read_csv(p)
    assert [r.mode for r in rows] == ["sound", "baseline"]
    assert rows[0].spec == ks.TrialSpec("sound", 3, 4, "key", "move-key", 2, "paper")
    assert rows[1].delay is None and rows[0].fired_at == 47 and rows[0].reopens == 0
    assert "**Behavior Tree Conditions (sound: the paper's tree)**" in ks.render_table(rows)


# ---------------------------------------------------------------- statistics and the tables


def test_wilson_interval():
    lo, hi = ks.wilson(0, 5)
    assert lo == 0.0 and hi == pytest.approx(0.4345, abs=1e-4)
    lo, hi = ks.wilson(4, 5)
    assert (lo, hi) == (pytest.approx(0.3755, abs=1e-4), pytest.approx(0.9638, abs=1e-4))
    lo, hi = ks.wilson(50, 100)
    assert lo == pytest.approx(1 - hi) and lo == pytest.approx(0.4038, abs=1e-4)
    assert ks.wilson(0, 0) == (0.0, 1.0)


def test_table_has_the_papers_layout_for_three_modes():
    rows = ([_row("baseline", i, "normal", "SUCCESS") for i in range(2)] + [_row("baseline", 2, "key", "FAILURE", "move-key")]
            + [_row("sound", i, "normal", "SUCCESS") for i in range(2)] + [_row("sound", 2, "key", "SUCCESS", "move-key"),
                                                                         _row("sound", 3, "prize", "TIMEOUT", "move-prize")]
            + [_row("recover", 2, "key", "SUCCESS", "move-key"),
               _row("recover", 9, "door", "FAILURE", "knock-key", table="kind")])  # not in the paper's table
    text = ks.render_table(rows)
    lines = text.splitlines()
    titles = ["**Baseline Conditions**", "**Behavior Tree Conditions (sound: the paper's tree)**",
              "**Behavior Tree Conditions (recover)**"]
    assert [lines.index(t) for t in titles] == sorted(lines.index(t) for t in titles)
    head = "| Status | Normal | Human disturbances in Task^Key | Task^Door | Task^Prize |"
    assert text.count(head) == 3
    sound = lines[lines.index(titles[1]):lines.index(titles[2])]
    assert "| **Success** | 2 | 1 | 0 | 0 |" in sound and "| **Failure** | 0 | 0 | 0 | 1 |" in sound  # TIMEOUT fails
    recover = lines[lines.index(titles[2]):]
    assert "| **Success** | 0 | 1 | 0 | 0 |" in recover and "| **Failure** | 0 | 0 | 0 | 0 |" in recover
    assert "| **Success** | 2 | 0 | 0 | 0 |" in lines[:lines.index(titles[1])]
    assert "| sound | 2/2 [0.34, 1.00] | 1/1 [0.21, 1.00] | – | 0/1 [0.00, 0.79] | 1/2 [0.09, 0.91] |" in text
    assert "All disturbed, sound against baseline: [0.09, 0.91] and [0.00, 0.79], the intervals overlapping." in text
    paper = ks.render_table(rows, with_paper=True)
    assert "| **Success** | 2 (10) | 1 (5) | 0 (4) | 0 (3) |" in paper
    assert "| paper, sound | 10/10 [0.72, 1.00] |" in paper
    assert "| **Success** | 0 | 1 | 0 | 0 |" in paper.split(titles[2])[1]  # no paper counts for recover


def test_per_kind_table_counts_both_tables_with_intervals():
    rows = [_row("sound", 1, "door", "FAILURE", "knock-key"), _row("sound", 7, "door", "FAILURE", "knock-key", "kind"),
            _row("recover", 1, "door", "SUCCESS", "knock-key"), _row("recover", 7, "door", "SUCCESS", "knock-key", "kind"),
            _row("sound", 0, "normal", "SUCCESS"), _row("recover", 0, "normal", "SUCCESS")]
    rows[1].fired_at, rows[1].effect = 30, "nothing in the gripper to snatch"
    rows[3].fired_at, rows[3].effect = 30, "knocked the key off the door (after Action_KeyDoorPassive had ended)"
    rows[0].fired_at, rows[0].effect = 12, "knocked the key off the door"
    text = ks.render_kind_table(rows)
    assert text.splitlines()[0] == "| stage | kind | sound | recover | missed |"
    assert "| door | knock-key | 0/2 [0.00, 0.66] | 2/2 [0.34, 1.00] | 3 of 4 |" in text  # rows[2] never fired
    assert "| normal | (undisturbed) | 1/1 [0.21, 1.00] | 1/1 [0.21, 1.00] | |" in text
    assert "move-stack" not in text  # cells without trials are left out


def test_agreement_rule():
    assert ks.agreement("✓ skill", 8, 10) == "agrees"  # the interval reaches 0.9
    assert ks.agreement("✓ skill", 6, 10) == "disagrees"
    assert ks.agreement("✗", 0, 10) == "agrees"
    assert ks.agreement("✗", 1, 10) == "agrees"  # [0.02, 0.40] reaches 0.1
    assert ks.agreement("✗", 4, 10) == "disagrees"
    assert ks.agreement("✓ re-open", 0, 0) == "not run"


def test_prediction_check_marks_the_disagreements():
    rows = ([_row("sound", i, "door", "FAILURE", "knock-key") for i in range(10)]
            + [_row("recover", i, "door", "SUCCESS", "knock-key") for i in range(10)]
            + [_row("sound", 20 + i, "key", "SUCCESS" if i < 5 else "FAILURE", "move-key") for i in range(10)])
    text = ks.render_prediction(rows)
    line = next(x for x in text.splitlines() if x.startswith("| door | knock-key |"))
    assert line == "| door | knock-key | ✗ · 0/10 [0.00, 0.28] | ✓ re-open · 10/10 [0.72, 1.00] |"
    line = next(x for x in text.splitlines() if x.startswith("| key | move-key |"))
    assert line == "| key | move-key | ✓ skill · 5/10 [0.24, 0.76] **≠** | ✓ skill · – |"
    assert "2 agree, 1 disagree, 29 not run (disagreeing: key:move-key sound)." in text
    assert len([x for x in text.splitlines() if x.startswith("| ") and "---" not in x]) == 1 + len(ks.PREDICTION)


def test_targets_report_what_is_met():
    rows = ([_row("sound", i, "key", "SUCCESS", "move-key") for i in range(10)]
            + [_row("baseline", i, "key", "FAILURE", "move-key") for i in range(10)]
            + [_row(m, 50, "normal", "SUCCESS") for m in ks.MODES]
            + [_row("recover", 60 + i, "door", "SUCCESS" if i else "FAILURE", "knock-key", "kind") for i in range(10)]
            + [_row("sound", 60 + i, "door", "SUCCESS", "snatch", "kind") for i in range(10)]
            + [_row("recover", 80 + i, "door", "FAILURE", "snatch", "kind") for i in range(10)]
            + [_row("recover", 99, "prize", "SUCCESS", "move-prize", sat=False)])
    text = ks.render_targets(rows)
    assert "| paper's table: sound ≥ 90 % of disturbed trials | 10/10 [0.72, 1.00] | yes |" in text
    assert "| paper's table: baseline ≤ 10 % of disturbed trials | 0/10 [0.00, 0.28] | yes |" in text
    assert "| the sound and baseline intervals apart | 10/10 [0.72, 1.00] vs 0/10 [0.00, 0.28] | yes |" in text
    assert "| recover door:knock-key ≥ 90 % | 9/10 [0.60, 0.98] | yes |" in text
    assert "| recover door:snatch ≥ 90 % | 0/10 [0.00, 0.28] | **no** |" in text
    assert "door:snatch (0/10 [0.00, 0.28] vs 10/10 [0.72, 1.00]) | **no** |" in text
    assert "| undisturbed ≥ 98 %: recover | 1/1 [0.21, 1.00] | yes |" in text
    assert "| every successful sound/recover trace satisfies Ψ^KD | 31/32 | **no**: recover #99 |" in text


def test_the_figure_of_a_cell_where_every_trial_succeeded(tmp_path):
    """50/50: Wilson's upper bound is 1 − 1e-16, an interval bar must not go negative (matplotlib refuses it)."""
    rows = [_row("sound", i, "normal", "SUCCESS") for i in range(50)]
    assert {f.name for f in ks.write_figure(rows, tmp_path)} == {"keydoor-study-kinds.png", "keydoor-study-kinds.svg"}


def test_report_and_figure(tmp_path):
    """table.md holds every section; the figure is written as PNG and SVG (and copied when asked)."""
    rows = ([_row(m, 0, "normal", "SUCCESS") for m in ks.MODES]
            + [_row(m, 1, "door", "SUCCESS" if m == "recover" else "FAILURE", "knock-key") for m in ks.MODES]
            + [_row(m, 2, "key", "SUCCESS" if m != "baseline" else "FAILURE", "move-key") for m in ks.MODES])
    docs = tmp_path / "docs"
    files = ks.write_outputs(tmp_path, rows, docs)
    names = {f.name for f in files}
    assert {"table.md", "keydoor-study-kinds.png", "keydoor-study-kinds.svg"} <= names
    assert (docs / "keydoor-study-kinds.png").read_bytes() == (tmp_path / "keydoor-study-kinds.png").read_bytes()
    assert (tmp_path / "keydoor-study-kinds.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = (tmp_path / "keydoor-study-kinds.svg").read_text()
    assert "door:knock-key" in svg and "recover" in svg
    table = (tmp_path / "table.md").read_text()
    for section in ("## The paper's table", "## Per kind", "## The prediction checked", "## Targets",
                    "## Every disturbed or failed trial", "](keydoor-study-kinds.png)"):
        assert section in table
    (tmp_path / "o2").mkdir()
    files = ks.write_outputs(tmp_path / "o2", rows)  # no docs directory: nothing copied
    assert all(f.parent == tmp_path / "o2" for f in files)


# ---------------------------------------------------------------- the if-else chain


class Scripted:
    """A planner whose failure (and its reason) the test sets (a unit test of the pure chain)."""

    def __init__(self) -> None:
        self.started, self.cancelled, self.error = [], 0, ""

    def start(self, goal, state):
        self.started.append(goal)
        self.error = ""

    def poll(self, state):
        return Feedback.FAILED if self.error else Feedback.RUNNING

    def cancel(self):
        self.cancelled += 1


ACTIONS = ("Action_KeyStacked", "Action_KeyDoorPassive", "Action_PrizePassive")


def test_if_else_chain_skips_done_steps_moves_on_after_an_error_and_never_retries():
    ps = {a: Scripted() for a in ACTIONS}
    r = IfElseRunner(ps, t_task_max=50, settle=2)
    s = {"NoErr": True, "KeyStacked": True, "KeyDoorPassive": False, "PrizePassive": False}
    r.tick(s)  # KeyStacked is seen: StackKey is skipped, MoveKeyDoorPassive starts
    assert r.running == ["Action_KeyDoorPassive"] and not ps["Action_KeyStacked"].started
    assert ps["Action_KeyDoorPassive"].started[0].params == {"retries": 0}
    ps["Action_KeyDoorPassive"].error = "cannot plan"
    r.tick(s)  # the planner fails with its reason: the step ends, no retry
    assert r.running == [] and ps["Action_KeyDoorPassive"].cancelled == 1
    for _ in range(2):  # the settle pause
        r.tick(s)
        assert r.running == []
    r.tick(s)  # the chain moves on regardless
    assert r.running == ["Action_PrizePassive"] and len(ps["Action_KeyDoorPassive"].started) == 1
    done = {**s, "PrizePassive": True}
    r.tick(done)
    r.tick(done)  # seen for `settle` ticks: done
    assert r.running == []
    while not r.done:
        r.tick(done)
    assert r.status == "FAILURE"  # KeyDoorPassive never held
    assert [(x.skill, x.how) for x in r.runs] == [("MoveKeyDoorPassive", "error"), ("MovePrizePassive", "postcondition")]
    assert r.statuses() == {"Action_KeyStacked": "IDLE", "Action_KeyDoorPassive": "FAILURE",
                            "Action_PrizePassive": "SUCCESS"}
    step = r.trace_step(done)
    assert step["Action_PrizePassive"] is True and step["Action_KeyDoorPassive"] is False


def test_if_else_chain_succeeds_and_bounds_a_step_by_t_task_max():
    ps = {a: Scripted() for a in ACTIONS}
    r = IfElseRunner(ps, t_task_max=3, settle=1)
    s = {"NoErr": True, "KeyStacked": False, "KeyDoorPassive": False, "PrizePassive": False}
    for _ in range(4):
        r.tick(s)
    assert r.runs[0].how == "T_TaskMax" and (r.runs[0].started, r.runs[0].ended) == (1, 4)
    s = {**s, "KeyStacked": True, "KeyDoorPassive": True, "PrizePassive": True}
    while not r.done:
        r.tick(s)
    assert r.status == "SUCCESS" and len(r.runs) == 1  # the other two were seen done and skipped
    with pytest.raises(ValueError):
        IfElseRunner({"Action_KeyStacked": Scripted()})


# ---------------------------------------------------------------- failure reasons


def _kd(**kw):
    base = {"NoErr": True, "KeyStacked": False, "IsKeyDoor": True, "VisibleKeyDoor": True, "KeyDoorPassive": False,
            "PrizePassive": False, "PrizeVisible": True}
    return {**base, **kw}


def test_explain_names_the_constraint_and_the_finished_key_task():
    m = load_mission(KD)
    steps = [_kd()] * 3 + [_kd(KeyStacked=True, VisibleKeyDoor=False)] * 3 + [_kd(VisibleKeyDoor=False)] * 2
    statuses = [{"tick": 4, "planners": {}}]
    reason, events = ks.explain_bt(steps, m, statuses, "FAILURE")
    assert "psi_door retry at tick 7: constraint KeyStacked false" in reason
    assert "psi_door failed at tick 8: precondition KeyStacked false" in reason
    assert "KeyStacked is psi_key's postcondition: psi_key had succeeded at tick 4 and its F is not re-run" in reason
    assert len(events) == 2


def test_explain_quotes_the_planner_error_for_noerr():
    m = load_mission(KD)
    steps = [_kd()] * 2 + [_kd(NoErr=False)] + [_kd()] * 2
    statuses = [{"tick": 3, "planners": {"Action_KeyStacked": {"error": "StackKey: the grasp closed on nothing"}}}]
    reason, events = ks.explain_bt(steps, m, statuses, "RUNNING")
    assert events == ["tick 3: psi_key retry: NoErr false (planner: StackKey: the grasp closed on nothing)"]


def _knocked_during_the_door_task():
    """ψKey done at tick 4, the key knocked off during ψDoor (ticks 7–9), stacked again, then done."""
    return ([_kd()] * 3 + [_kd(KeyStacked=True, VisibleKeyDoor=False)] * 3 + [_kd()] * 3
            + [_kd(KeyStacked=True, VisibleKeyDoor=False)] * 3 + [_kd(KeyStacked=True, VisibleKeyDoor=False, KeyDoorPassive=True)] * 2
            + [_kd(KeyStacked=True, VisibleKeyDoor=False, KeyDoorPassive=True, PrizePassive=True)] * 2)


def test_explain_a_recover_trial_names_the_reopened_task():
    """Replayed with the recover construction, the knocked key re-opens ψKey (no δF retry of ψDoor)."""
    m = load_mission(KD)
    steps = _knocked_during_the_door_task()
    reason, events = ks.explain_bt(steps, m, [], "SUCCESS", construction="recover")
    assert events == ["tick 7: psi_key re-opened: for psi_door, which failed for want of KeyStacked"]
    assert reason == "recovered: " + events[0]
    # the same trace under the sound tree: ψDoor fails, ψKey's F is not re-run
    reason, _events = ks.explain_bt(steps, m, [], "FAILURE", construction="sound")
    assert "psi_door failed at tick 8" in reason and "its F is not re-run" in reason


def test_explain_a_recover_failure_after_a_reopening():
    """The key knocked off twice: θ = 1 allows one re-opening; the failure says it was spent."""
    m = load_mission(KD)
    steps = _knocked_during_the_door_task()[:12] + [_kd()] * 4
    reason, events = ks.explain_bt(steps, m, [], "FAILURE", construction="recover")
    assert events[0] == "tick 7: psi_key re-opened: for psi_door, which failed for want of KeyStacked"
    assert "psi_door failed at tick" in reason
    assert "psi_key had succeeded at tick 4, was re-opened at tick(s) 7" in reason


# ---------------------------------------------------------------- the command


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ltlfbt", "experiment", "keydoor", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args", [("--trials", "0"), ("--modes", "sound,robot"), ("--kinds", "key=fly"),
                                  ("--speed", "0"), ("--mission", "/nonexistent.toml"), ("--per-kind", "-1"),
                                  ("--delay", "-3"), ("--undisturbed", "0"), ("--undisturbed", "5", "--quick")])
def test_cli_refuses_bad_input(args, tmp_path):
    p = _cli("--out", str(tmp_path / "o"), *args)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "keydoor: error:" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize("kw,message", [
    ({"trials": 0}, "--trials must be at least 1, got 0"), ({"per_kind": -1}, "--per-kind must be ≥ 0, got -1"),
    ({"delay": -3}, "--delay must be ≥ 0, got -3"), ({"period": 0.0}, "--period must be positive"),
    ({"trial_timeout": 0.0}, "--trial-timeout must be positive"),
    ({"modes": ("sound", "robot")}, "--modes: give some of baseline, sound, recover (not robot)"),
    ({"modes": ()}, "--modes: give some of baseline, sound, recover")])
def test_the_config_checks_the_studys_numbers(kw, message):
    """Config refuses numbers a study cannot run with, in the command's words (``keydoor: error: …``)."""
    with pytest.raises(ValueError) as err:
        ks.Config(out=Path("x"), **kw)
    assert str(err.value) == message


def test_cli_reports_a_config_error_as_bad_input(tmp_path):
    p = _cli("--out", str(tmp_path / "o"), "--trial-timeout", "0")
    assert p.returncode == 2, p.stdout + p.stderr
    assert "keydoor: error: --trial-timeout must be positive" in p.stderr and "Traceback" not in p.stderr


def test_an_undisturbed_only_plan_has_only_normal_trials():
    """``--undisturbed N`` is the plan ``cells={"normal": N}``, no per-kind top-up: N undisturbed trials per mode."""
    specs = ks.plan(ks.Config(out=Path("/nonexistent"), cells={"normal": 7}, per_kind=0, modes=("sound",)))
    assert len(specs) == 7 and all(s.stage == "normal" and not s.kind for s in specs)


def test_cli_help_teaches():
    """--help names the modes, both tables, the kinds per stage (from KINDS) and gives examples."""
    p = _cli("--help")
    assert p.returncode == 0
    for text in ("baseline", "sound", "recover", "examples:", "--quick", "--per-kind", "resum", "knock-key",
                 "ltlfbt experiment keydoor --out runs/kd-study"):
        assert text in p.stdout, text


def test_cli_refuses_to_resume_another_plan(tmp_path):
    """A results.csv of another plan in --out: a clear error before any stack starts."""
    spec = ks.plan_trials({c: 1 for c in ks.CELLS}, seed=7, per_kind=0)[0]
    ks.write_csv([_from(spec)], tmp_path / "results.csv")
    p = _cli("--out", str(tmp_path), "--quick", "--per-kind", "0")
    assert p.returncode == 2 and "another --out" in p.stderr and "Traceback" not in p.stderr


def test_cli_table_only_needs_a_results_csv(tmp_path):
    p = _cli("--out", str(tmp_path), "--table-only")
    assert p.returncode == 2 and "no " in p.stderr
    (tmp_path / "results.csv").write_text("a,b\n1,2\n")
    p = _cli("--out", str(tmp_path), "--table-only")
    assert p.returncode == 2 and "not a results.csv" in p.stderr


def test_baseline_service_refuses_another_mission(tmp_path):
    p = subprocess.run([sys.executable, "-m", "services.baseline", str(MISSIONS / "c2h.toml"), "--out", str(tmp_path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60,
                       env={**os.environ, "LTLFBT_ZENOH_CONNECT": "tcp/127.0.0.1:1"})
    assert p.returncode == 2 and "knows the key-door actions" in p.stderr


# ---------------------------------------------------------------- on the real stack


def _check_rows(out, rows):
    m = load_mission(KD)
    with (out / "results.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == ks.COLUMNS
        lines = list(reader)
    assert len(lines) == len(rows)
    for r in rows:
        d = out / r.dir
        steps = read_trace((d / "trace.jsonl").open(), "trace")
        summary = json.loads((d / "summary.json").read_text())
        assert r.outcome == summary["outcome"] and r.ticks == summary["ticks"] == len(steps)
        assert r.trace_satisfies is bool(holds(m.formula, steps)) is summary["trace_satisfies"]
        if r.mode != "baseline":
            assert summary["construction"] == r.mode  # the ticker ran the mode's construction
            assert r.reopens == len(summary["recoveries"])
        if r.mode in ks.TREE_MODES and r.outcome == "SUCCESS":
            assert r.trace_satisfies is True  # the tree's guarantee
        if r.outcome != "SUCCESS":
            assert r.reason
        if r.kind:
            assert r.fired_at is not None and r.effect
            assert "(sim step" in (d / "events.txt").read_text()
            status = [json.loads(x) for x in (d / "status.jsonl").read_text().splitlines()]
            first = min(s["tick"] for s in status if STAGES[r.stage] in s["running"])
            assert r.fired_at == first + r.delay  # Disturbance.due with the trial's moment
        assert r.steps_per_tick is not None and r.steps_per_tick > 0


@pytest.mark.sim
def test_study_on_the_stack(tmp_path):
    """One trial per mode on the real stack; resumed; --table-only gives the same table."""
    out = tmp_path / "study"
    specs = [ks.TrialSpec("sound", 0, 13, "key", "move-key", 2), ks.TrialSpec("baseline", 1, 2, "key", "remove-key", 2),
             ks.TrialSpec("recover", 1, 2, "key", "remove-key", 2)]
    cfg = ks.Config(out=out)
    res = ks.run(cfg, specs, log=lambda s: None)
    assert res.ran == 3 and len(res.rows) == 3
    _check_rows(out, res.rows)
    by = {(r.mode, r.index): r for r in res.rows}
    sound_moved, base_removed, rec_removed = by["sound", 0], by["baseline", 1], by["recover", 1]
    # The key gone: no tree can finish, recover neither (there is no earlier task to re-run).
    assert rec_removed.outcome == "FAILURE" and "psi_key failed" in rec_removed.reason and rec_removed.reopens == 0
    assert "IsKeyDoor false" in rec_removed.reason or "VisibleKeyDoor false" in rec_removed.reason
    assert "removed the key" in rec_removed.effect
    # The baseline goes on after the failed StackKey (no retry) and fails at the end.
    summary = json.loads((out / base_removed.dir / "summary.json").read_text())
    assert base_removed.outcome == "FAILURE" and summary["mode"] == "baseline"
    assert [s["skill"] for s in summary["steps"]][:2] == ["StackKey", "MoveKeyDoorPassive"]
    assert summary["steps"][0]["how"] != "postcondition" and "no retry" in base_removed.reason
    # one video per (mode, cell)
    for name in ("sound-key-move-key", "baseline-key-remove-key", "recover-key-remove-key"):
        assert (out / "videos" / f"{name}.mp4").stat().st_size > 10_000, name
    assert not list((out / "trials").glob("*/video.mp4"))
    table = (out / "table.md").read_text()
    assert (out / "keydoor-study-kinds.png").exists() and "## The prediction checked" in table
    assert ks.render_table(res.rows, with_paper=True) in table
    base_part, trees = ks.render_table(res.rows).split("**Behavior Tree Conditions (sound: the paper's tree)**")
    sound_part, rec_part = trees.split("**Behavior Tree Conditions (recover)**")
    assert "| **Success** | 0 | 0 | 0 | 0 |" in base_part and "| **Failure** | 0 | 1 | 0 | 0 |" in base_part
    ok = int(sound_moved.outcome == "SUCCESS")
    assert f"| **Success** | 0 | {ok} | 0 | 0 |" in sound_part and f"| **Failure** | 0 | {1 - ok} | 0 | 0 |" in sound_part
    assert "| **Failure** | 0 | 1 | 0 | 0 |" in rec_part

    # resumed: every row is there, nothing runs (no stack is started: no new stack log directory)
    stacks = sorted(p.name for p in (out / "logs").iterdir())
    again = ks.run(cfg, specs, log=lambda s: None)
    assert again.ran == 0 and [r.outcome for r in again.rows] == [r.outcome for r in res.rows]
    assert sorted(p.name for p in (out / "logs").iterdir()) == stacks, "a resume with nothing to run started a stack"
    with pytest.raises(ValueError, match="another --out"):
        ks.run(cfg, [ks.TrialSpec("sound", 0, 99, "normal", "")], log=lambda s: None)
    (out / "table.md").unlink()
    p = _cli("--out", str(out), "--table-only")
    assert p.returncode == 0, p.stderr
    assert (out / "table.md").read_text() == table
    assert "(10)" in p.stdout  # the paper's counts beside ours


@pytest.mark.sim
@pytest.mark.chaos  # deselected unless LTLFBT_CHAOS=1 (tests/conftest.py; make chaos)
def test_quick_study_command(tmp_path):
    """``--quick --per-kind 0``: the paper's four cells once per mode, end to end."""
    out = tmp_path / "quick"
    p = _cli("--quick", "--per-kind", "0", "--out", str(out), "--no-progress", timeout=5400)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    rows = ks.read_csv(out / "results.csv")
    assert len(rows) == 12 and {(r.mode, r.stage) for r in rows} == {(m, c) for m in ks.MODES for c in ks.CELLS}
    _check_rows(out, rows)
    normal = {r.mode: r for r in rows if r.stage == "normal"}
    assert all(normal[m].outcome == "SUCCESS" for m in ks.MODES)
    assert len(list((out / "videos").glob("*.mp4"))) == 12
    assert "wall time" in p.stdout


def test_the_report_says_which_success_it_counts():
    """A tree SUCCESS with the key knocked off afterwards (Ψ^KD holds, the sim's ``success`` does
    not) and a baseline FAILURE whose scene ended solved are each counted where they belong."""
    rows = [_row("sound", 0, "normal", "SUCCESS"), _row("sound", 1, "door", "SUCCESS", "knock-key"),
            _row("baseline", 0, "normal", "SUCCESS"), _row("baseline", 1, "door", "FAILURE", "knock-key")]
    rows[0].ground_truth = rows[2].ground_truth = "KeyDoorPassive KeyStacked PrizePassive success"
    rows[1].ground_truth = "KeyDoorPassive PrizePassive"
    rows[3].ground_truth = "KeyDoorPassive KeyStacked PrizePassive success"
    text = ks.render_success_kinds(rows)
    assert "| sound | 2/2 | 1/2 | 2/2 | 0 |" in text
    assert "| baseline | 1/2 | 1/1 | 1/1 | 1 |" in text
    assert "## Which success the tables count" in ks.render_report(rows)


def test_when_the_unstacking_was_seen():
    """A door-stage knock's row says when KeyStacked was first seen false and whether ψKey's
    constraint still held then (the difference between a knock recover can and cannot answer)."""
    on = {"KeyStacked": True, "VisibleKeyDoor": False, "KeyDoorPassive": False}
    steps = [on] * 5 + [{"KeyStacked": False, "VisibleKeyDoor": False, "KeyDoorPassive": False}]
    assert ks.unstacking_seen(steps, 3) == ("KeyStacked seen false at tick 6, 3 ticks after the disturbance "
                                            "(VisibleKeyDoor false, KeyDoorPassive false)")
    assert ks.unstacking_seen([on] * 4, 2) == "KeyStacked never seen false after the disturbance"
    assert "VisibleKeyDoor true" in ks.unstacking_seen([on, {"KeyStacked": False, "VisibleKeyDoor": True}], 1)

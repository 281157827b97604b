"""The key-door study (experiments/keydoor_study.py, ``ltlfbt experiment keydoor``) and the
if-else baseline service (services/baseline.py).

Fast tests: the trial plan (the paper's 10 : 5 : 5 : 5 split, paired modes, seeded kinds),
Wilson intervals, the Table 3 layout, the if-else chain on scripted planners, the failure
explanation of a replayed trace, the command's bad input.

On the real stack (marker ``sim``, one stack for the module, about 2–3 minutes): three
trials — a BT trial with the key moved during the key task, the baseline and the BT with
the key removed during the key task — then the same study again (resumed: nothing runs)
and ``--table-only``. The long version (marker ``chaos``, ``LTLFBT_CHAOS=1``) runs
``ltlfbt experiment keydoor --quick``: one trial per cell and mode.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time

import pytest

from bt_engine import holds, load_mission
from bt_engine.planning import Feedback
from bt_engine.traceio import read_trace
from experiments import keydoor_study as ks
from planners.baseline_keydoor import IfElseRunner
from services.launch import ROOT

from .conftest import MISSIONS

KD = MISSIONS / "keydoor.toml"


# ---------------------------------------------------------------- the plan, statistics, the table


def test_default_plan_is_the_papers_split_and_paired():
    specs = ks.plan_trials(ks.cell_counts(25), seed=1)
    assert len(specs) == 50
    for mode in ks.MODES:
        mine = [s for s in specs if s.mode == mode]
        counts = {c: sum(s.stage == c for s in mine) for c in ks.CELLS}
        assert counts == {"normal": 10, "key": 5, "door": 5, "prize": 5}
        assert all(s.kind == "" for s in mine if s.stage == "normal")
        assert all(s.kind in ks.STAGE_KINDS[s.stage] for s in mine if s.stage != "normal")
        assert len({s.seed for s in mine}) == 25
    by_index = {}
    for s in specs:  # the same index is the same scene and disturbance in both modes
        by_index.setdefault(s.index, set()).add((s.seed, s.stage, s.kind))
    assert all(len(v) == 1 for v in by_index.values())
    # kinds are drawn without replacement until a stage's list is used up
    key_kinds = [s.kind for s in specs if s.mode == "bt" and s.stage == "key"]
    assert set(key_kinds[:4]) == set(ks.STAGE_KINDS["key"])
    assert ks.plan_trials(ks.cell_counts(25), seed=1) == specs
    assert [s.kind for s in ks.plan_trials(ks.cell_counts(25), seed=2)] != [s.kind for s in specs]


def test_cell_counts_keep_the_proportions():
    assert ks.cell_counts(100) == {"normal": 40, "key": 20, "door": 20, "prize": 20}
    assert sum(ks.cell_counts(7).values()) == 7
    assert ks.cell_counts(1) == {"normal": 1, "key": 0, "door": 0, "prize": 0}
    with pytest.raises(ValueError):
        ks.cell_counts(0)


def test_parse_kinds():
    k = ks.parse_kinds("door=knock-key, move-door ; prize=move-prize")
    assert k["door"] == ("knock-key", "move-door") and k["prize"] == ("move-prize",)
    assert k["key"] == ks.STAGE_KINDS["key"]
    for bad in ("door=fly-away", "lid=move-key", "key="):
        with pytest.raises(ValueError):
            ks.parse_kinds(bad)


def test_wilson_interval():
    lo, hi = ks.wilson(0, 5)
    assert lo == 0.0 and hi == pytest.approx(0.4345, abs=1e-4)
    lo, hi = ks.wilson(4, 5)
    assert (lo, hi) == (pytest.approx(0.3755, abs=1e-4), pytest.approx(0.9638, abs=1e-4))
    lo, hi = ks.wilson(50, 100)
    assert lo == pytest.approx(1 - hi) and lo == pytest.approx(0.4038, abs=1e-4)
    assert ks.wilson(0, 0) == (0.0, 1.0)


def _row(mode, index, stage, outcome, kind=""):
    return ks.Row(mode, index, index + 1, stage, kind, outcome, 10, 1.0, outcome == "SUCCESS", None, 10.0, "", "", "x")


def test_table_has_the_papers_layout():
    rows = ([_row("baseline", i, "normal", "SUCCESS") for i in range(2)] + [_row("baseline", 2, "key", "FAILURE", "move-key")]
            + [_row("bt", i, "normal", "SUCCESS") for i in range(2)] + [_row("bt", 2, "key", "SUCCESS", "move-key"),
                                                                      _row("bt", 3, "prize", "TIMEOUT", "move-prize")])
    text = ks.render_table(rows)
    lines = text.splitlines()
    assert "**Baseline Conditions**" in lines and "**Behavior Tree Conditions**" in lines
    assert lines.index("**Baseline Conditions**") < lines.index("**Behavior Tree Conditions**")
    head = "| Status | Normal | Human disturbances in Task^Key | Task^Door | Task^Prize |"
    assert text.count(head) == 2
    bt = lines[lines.index("**Behavior Tree Conditions**"):]
    assert "| **Success** | 2 | 1 | 0 | 0 |" in bt and "| **Failure** | 0 | 0 | 0 | 1 |" in bt  # TIMEOUT fails
    assert "| **Success** | 2 | 0 | 0 | 0 |" in lines[:lines.index("**Behavior Tree Conditions**")]
    assert "| bt | 2/2 [0.34, 1.00] |" in text
    paper = ks.render_table(rows, with_paper=True)
    assert "| **Success** | 2 (10) | 1 (5) | 0 (4) | 0 (3) |" in paper


# ---------------------------------------------------------------- the if-else chain


class Scripted:
    """A planner whose error and answers the test sets (a unit test of the pure chain)."""

    def __init__(self) -> None:
        self.started, self.cancelled, self.error = [], 0, ""

    def start(self, goal, state):
        self.started.append(goal)
        self.error = ""

    def poll(self, state):
        return Feedback.RUNNING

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
    r.tick(s)  # the planner reports an error: the step ends, no retry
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


# ---------------------------------------------------------------- the command


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ltlfbt", "experiment", "keydoor", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args", [("--trials", "0"), ("--modes", "bt,robot"), ("--kinds", "key=fly"),
                                  ("--speed", "0"), ("--mission", "/nonexistent.toml")])
def test_cli_refuses_bad_input(args, tmp_path):
    p = _cli("--out", str(tmp_path / "o"), *args)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "keydoor: error:" in p.stderr and "Traceback" not in p.stderr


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
        if r.mode == "bt" and r.outcome == "SUCCESS":
            assert r.trace_satisfies is True  # the tree's guarantee
        if r.outcome != "SUCCESS":
            assert r.reason
        if r.kind:
            assert r.fired_at is not None
            assert "(sim step" in (d / "events.txt").read_text()
            status = [json.loads(x) for x in (d / "status.jsonl").read_text().splitlines()]
            first = min(s["tick"] for s in status if ks_stage_action(r.stage) in s["running"])
            assert r.fired_at == first + 2  # Disturbance.due with the default delay
        assert r.steps_per_tick is not None and r.steps_per_tick > 0


def ks_stage_action(stage: str) -> str:
    from sim.keydoor.disturb import STAGES

    return STAGES[stage]


@pytest.mark.sim
def test_study_on_the_stack(tmp_path):
    out = tmp_path / "study"
    specs = [ks.TrialSpec("bt", 0, 13, "key", "move-key"), ks.TrialSpec("baseline", 1, 2, "key", "remove-key"),
             ks.TrialSpec("bt", 1, 2, "key", "remove-key")]
    cfg = ks.Config(out=out)
    res = ks.run(cfg, specs, log=lambda s: None)
    assert res.ran == 3 and len(res.rows) == 3
    _check_rows(out, res.rows)
    by = {(r.mode, r.index): r for r in res.rows}
    bt_moved, base_removed, bt_removed = by["bt", 0], by["baseline", 1], by["bt", 1]
    # The key gone: no tree can finish; the tree names the precondition it lost.
    assert bt_removed.outcome == "FAILURE" and "psi_key failed" in bt_removed.reason
    assert "IsKeyDoor false" in bt_removed.reason or "VisibleKeyDoor false" in bt_removed.reason
    # The baseline goes on after the failed StackKey (no retry) and fails at the end.
    summary = json.loads((out / base_removed.dir / "summary.json").read_text())
    assert base_removed.outcome == "FAILURE" and summary["mode"] == "baseline"
    assert [s["skill"] for s in summary["steps"]][:2] == ["StackKey", "MoveKeyDoorPassive"]
    assert summary["steps"][0]["how"] != "postcondition" and "no retry" in base_removed.reason
    # one video per (mode, cell): bt-key from the first bt key trial only
    assert (out / "videos" / "bt-key.mp4").stat().st_size > 10_000
    assert (out / "videos" / "baseline-key.mp4").exists()
    assert not list((out / "trials").glob("*/video.mp4"))
    table = (out / "table.md").read_text()
    base_part, bt_part = table.split("**Behavior Tree Conditions**")
    assert "| **Success** | 0 | 0 | 0 | 0 |" in base_part and "| **Failure** | 0 | 1 | 0 | 0 |" in base_part
    bt_ok = int(bt_moved.outcome == "SUCCESS")
    assert f"| **Success** | 0 | {bt_ok} | 0 | 0 |" in bt_part and f"| **Failure** | 0 | {2 - bt_ok} | 0 | 0 |" in bt_part

    # resumed: every row is there, nothing runs (no stack is started)
    t0 = time.monotonic()
    again = ks.run(cfg, specs, log=lambda s: None)
    assert again.ran == 0 and [r.outcome for r in again.rows] == [r.outcome for r in res.rows]
    assert time.monotonic() - t0 < 30
    with pytest.raises(ValueError, match="another --out"):
        ks.run(cfg, [ks.TrialSpec("bt", 0, 99, "normal", "")], log=lambda s: None)
    (out / "table.md").unlink()
    p = _cli("--out", str(out), "--table-only")
    assert p.returncode == 0, p.stderr
    assert (out / "table.md").read_text() == table
    assert "(10)" in p.stdout  # the paper's counts beside ours


@pytest.mark.sim
@pytest.mark.chaos  # deselected unless LTLFBT_CHAOS=1 (tests/conftest.py; make chaos)
def test_quick_study_command(tmp_path):
    out = tmp_path / "quick"
    p = _cli("--quick", "--out", str(out), "--no-progress", timeout=3600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    rows = ks.read_csv(out / "results.csv")
    assert len(rows) == 8 and {(r.mode, r.stage) for r in rows} == {(m, c) for m in ks.MODES for c in ks.CELLS}
    _check_rows(out, rows)
    normal = {r.mode: r for r in rows if r.stage == "normal"}
    assert normal["bt"].outcome == "SUCCESS" and normal["baseline"].outcome == "SUCCESS"
    assert len(list((out / "videos").glob("*.mp4"))) == 8
    assert "wall time" in p.stdout

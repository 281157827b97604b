"""Fault injection on the real stack under the real supervisord (experiments/chaos.py).

The short version for ``make test``: one key-door mission through a run of faults, one of
every service kind — planner SIGKILL (supervisord restarts it; the ticker re-sends the
goal), perception SIGSTOP past its staleness bound (the ticker pauses), sim SIGSTOP (the
world freezes), router SIGKILL (restarted; every client reconnects), ticker SIGSTOP, then
ticker SIGKILL (the planner drops its goal; supervisord restarts the ticker, which keeps the
earlier trace and runs the mission again from the world as it is). The mission must end in
SUCCESS on a trace that satisfies Ψ, and both traces must be whole. ``make chaos`` runs the
fault matrix (each fault alone, repeated) that docs/reliability.md reports.
"""

from __future__ import annotations

import pytest

from bt_engine.traceio import read_trace
from experiments.chaos import Fault, check_trace, parse_fault, run_trial

from .conftest import MISSIONS, assert_mission_succeeded


def test_parse_fault():
    assert parse_fault("planner:KILL") == Fault("planner", "KILL")
    assert parse_fault("sim:stop:4.5") == Fault("sim", "STOP", 4.5)
    assert parse_fault("router:STOP").hold == 3.0
    assert parse_fault("planner:SWAP") == Fault("planner", "SWAP")
    for bad in ("planner", "gripper:KILL", "sim:KILL:3", "sim:STOP:x", "sim:STOP:-1", "sim:HUP", "sim:SWAP"):
        with pytest.raises(ValueError, match="fault"):
            parse_fault(bad)


def test_check_trace_finds_gaps_and_cut_lines(tmp_path):
    p = tmp_path / "t.jsonl"
    p.write_text('{"@t":0,"a":true}\n{"@t":1,"a":false}\n')
    assert check_trace(p) == (True, 2, "")
    p.write_text('{"@t":0,"a":true}\n{"@t":2,"a":false}\n')
    assert check_trace(p)[0] is False
    p.write_text('{"@t":0,"a":true}\n{"@t":1,"a":fa')
    ok, n, why = check_trace(p)
    assert not ok and n == 1 and "t.jsonl" in why


@pytest.mark.sim
def test_mission_survives_a_fault_of_every_service_kind(tmp_path):
    faults = [parse_fault(t) for t in ("planner:KILL", "perception:STOP:5", "sim:STOP:4", "router:KILL", "ticker:STOP:4",
                                       "ticker:KILL")]
    r = run_trial(tmp_path / "run", faults, gap=5.0, timeout=480.0)
    run = tmp_path / "run"
    logs = {p.stem: p.read_text(errors="replace") for p in (run / "logs").glob("*.log")}
    assert not [n for n in r.notes if "not injected" in n], r.notes  # every fault hit a running mission
    assert r.outcome == "SUCCESS" and r.trace_satisfies is True, (r, logs.get("ticker", "")[-3000:])
    assert r.trace_intact and r.traces == 2, r  # the killed ticker's trace kept as trace.1.jsonl, whole
    assert {"planner", "router", "ticker"} <= set(r.restarted.split()), r
    assert "the ticker is gone" in logs["planner"]  # dead-man: no goal outlives its ticker
    assert_mission_succeeded(run, MISSIONS / "keydoor.toml", rc=None)  # and the trace one step a tick
    assert read_trace((run / "trace.1.jsonl").open(), "trace")  # the first ticker's trace, readable


def test_results_round_trip_into_one_table(tmp_path):
    import csv
    from dataclasses import asdict

    from experiments.chaos import FIELDS, TrialResult, read_results, write_table

    rows = [TrialResult("00", "sim:KILL", "SUCCESS", True, 120, 90.0, 1, True, "sim", "world reset"),
            TrialResult("01", "sim:KILL", "FAILURE", False, 80, 95.0, 1, True, "sim", "world reset", ["slow start"])]
    with (tmp_path / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({**asdict(r), "notes": "; ".join(r.notes)})
    back = read_results(tmp_path / "results.csv")
    assert back == rows
    write_table(back, tmp_path / "table.md")
    line = (tmp_path / "table.md").read_text().splitlines()[2]
    assert line.startswith("| `sim:KILL` | 2 | 1 | 2 | sim |") and "FAILURE (slow start)" in line

"""The ``recover`` construction: scripted state sequences (the key knocked off during the
door task is stacked again), what it must not do (re-open for an unrelated failure, beyond
θ), how the exports and `ltlfbt watch` show it, and the fuzzer's check of the guarantee."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import bt_engine as bt
from bt_engine.errors import MissionFileError
from bt_engine.export import export, to_ascii, to_dot, to_json
from bt_engine.fuzz import fuzz, fuzz_random
from bt_engine.recover import RecoverFinally, RecoverTask
from bt_engine.soundness import RECOVER_SHAPES, knock_key_states, recover_result

from .conftest import MISSIONS, ROOT

KEYDOOR = MISSIONS / "keydoor.toml"
BASE = {"NoErr": True, "IsKeyDoor": True, "VisibleKeyDoor": True, "PrizeVisible": True}
KEY, DOOR, PRIZE = {"KeyStacked": True}, {"KeyDoorPassive": True}, {"PrizePassive": True}


def run(tree: bt.BehaviorTree, states: list[dict[str, bool]]) -> list[str]:
    """Root status per tick until the tree halts."""
    out = []
    for s in states:
        out.append(tree.tick(s).value)
        if tree.done:
            break
    return out


def task(tree: bt.BehaviorTree, name: str) -> RecoverTask:
    return next(t for t in tree.tasks if t.name == name)  # type: ignore[return-value]


def action(tree: bt.BehaviorTree, name: str) -> bt.nodes.Action:
    return next(a for a in tree.actions if a.name == name)


# ---------------------------------------------------------------- the key knocked off


def test_knocked_key_is_stacked_again_and_the_door_retried():
    """KeyStacked goes false while ψDoor runs → ψKey re-runs → ψDoor retried → SUCCESS."""
    states = knock_key_states()
    tree = bt.compile_mission(KEYDOOR, "recover").record()
    key, door = [], []
    for s in states:
        tree.tick(s)
        key.append(task(tree, "psi_key").status.value[0] + action(tree, "Action_KeyStacked").status.value[0])
        door.append(task(tree, "psi_door").status.value[0] + action(tree, "Action_KeyDoorPassive").status.value[0])
        if tree.done:
            break
    assert tree.status is bt.Status.SUCCESS and len(key) == len(states)
    # task status + action status per tick (R running, S success, I idle): the key stacked,
    # the door under way, the knock (tick 3) re-opens ψKey, whose action runs again (tick
    # 4); the door starts over once the key is back (tick 5)
    assert key == ["RR", "SI", "SI", "II", "RR", "SI", "SI", "SI"]
    assert door == ["II", "RR", "RR", "II", "II", "RR", "SI", "SI"]
    [event] = tree.recovery.events
    assert (event.tick, event.failed, event.conditions, event.providers) == (3, ["psi_door"], ["KeyStacked"], ["psi_key"])
    assert bt.holds(tree.mission.formula, tree.trace)


def test_the_sound_tree_fails_on_the_same_knock():
    """The paper's δF remembers ψKey's success: the door task's retry finds no key."""
    tree = bt.compile_mission(KEYDOOR, "sound")
    assert run(tree, knock_key_states())[-1] == "FAILURE"
    assert tree.recovery is None


def test_the_recovery_spends_one_of_the_key_tasks_resets():
    """Re-opening is a reset of ψKey's δF: with θ = 1 spent, a second knock is not recovered."""
    tree = bt.compile_mission(KEYDOOR, "recover")
    key_f = task(tree, "psi_key").fins[0]
    states = knock_key_states()[:6]  # key stacked again at tick 5
    run(tree, states)
    assert key_f.resets == 1 and key_f.done and len(tree.recovery) == 1
    again = [BASE | KEY, BASE, BASE, BASE]  # the door under way, then the key knocked again
    assert run(tree, again)[-1] == "FAILURE"
    assert len(tree.recovery) == 1


def test_a_key_task_that_used_its_retry_is_not_reopened():
    """ψKey failed once (its TC broke) and succeeded on its retry: no reset left, so a knock
    during ψDoor goes the sound way."""
    tree = bt.compile_mission(KEYDOOR, "recover")
    states = [BASE, BASE | {"VisibleKeyDoor": False}, BASE, BASE | KEY, BASE | KEY, BASE, BASE, BASE]
    assert run(tree, states)[-1] == "FAILURE"
    assert task(tree, "psi_key").fins[0].resets == 1
    assert len(tree.recovery) == 0


def test_theta_zero_recovers_nothing():
    """θ = 0: no δF may reset its child, so recover is the sound tree."""
    m = bt.load_mission(KEYDOOR, theta=0)
    a, b = bt.compile_mission(m, "recover"), bt.compile_mission(m, "sound")
    assert run(a, knock_key_states()) == run(b, knock_key_states())
    assert len(a.recovery) == 0


@pytest.mark.parametrize("why, during_door", [
    ("NoErr breaks (global and holding constraint)", {"NoErr": False, "KeyStacked": True}),
    ("NoErr breaks while the key is off too", {"NoErr": False}),
])
def test_a_failure_for_another_reason_reopens_nothing(why, during_door):
    """ψDoor fails because NoErr breaks: re-running ψKey cannot help, so nothing is re-opened
    and the tree does exactly what the sound one does."""
    states = [BASE, BASE | KEY, BASE | KEY, BASE | during_door, BASE | KEY, BASE | KEY, BASE | KEY | DOOR]
    a, b = bt.compile_mission(KEYDOOR, "recover"), bt.compile_mission(KEYDOOR, "sound")
    assert run(a, states) == run(b, states), why
    assert len(a.recovery) == 0


def test_a_door_action_that_times_out_reopens_nothing():
    """ψDoor's action runs out of T_TaskMax (the key still on): an unrelated failure."""
    m = bt.load_mission(KEYDOOR, t_task_max=3)
    a, b = bt.compile_mission(m, "recover"), bt.compile_mission(m, "sound")
    states = [BASE, BASE | KEY] + [BASE | KEY] * 12
    assert run(a, states) == run(b, states)
    assert a.status is bt.Status.FAILURE and len(a.recovery) == 0


def test_the_precondition_route():
    """A task whose δF retries it after an unrelated failure, and whose precondition then
    finds the earlier task's postcondition undone, has that task redone."""
    t0 = "T0 := ∨ (∧ true g0) (∧ (∧ true p) (U true (∧ Action_0 true)));"
    t1 = "T1 := ∨ (∧ true g1) (∧ (∧ true g0) (U q (∧ Action_1 true)));"
    tree = bt.compile_mission(bt.load_mission(f"{t0} {t1} ∧ (F T0) (F T1)", theta=2), "recover").record()
    states = [
        {"g0": True, "q": True, "p": True},  # T0 done at once, T1 starts (PrC g0 remembered)
        {"g0": True, "p": True},  # q breaks: T1 fails for an unrelated reason; its δF retries it
        {"p": True, "q": True},  # g0 undone: T1's precondition is false → T0 re-opened
        {"p": True, "q": True},  # T0 runs its action again
        {"g0": True, "p": True, "q": True},  # T0 done again; T1 starts over
        {"g0": True, "g1": True, "q": True},
    ]
    assert run(tree, states) == ["RUNNING"] * 5 + ["SUCCESS"]
    [event] = tree.recovery.events
    assert event.tick == 2 and event.conditions == ["g0"] and event.providers == ["T0"]
    assert task(tree, "T1").fins[0].resets == 1  # the unrelated failure, not the recovery
    assert task(tree, "T0").fins[0].resets == 1  # the re-opening
    assert bt.holds(tree.mission.formula, tree.trace)


def test_a_provider_that_cannot_start_is_not_reopened():
    """ψKey's precondition IsKeyDoor is false at the knock: re-running it would only fail."""
    states = knock_key_states()
    states[3:] = [s | {"IsKeyDoor": False} for s in states[3:]]
    tree = bt.compile_mission(KEYDOOR, "recover")
    assert run(tree, states)[-1] == "FAILURE" and len(tree.recovery) == 0


def test_the_outermost_remembering_f_is_reopened():
    """Provider under two δF: the outer one remembers the success, so it is re-opened."""
    t = "T{i} := ∨ (∧ true g{i}) (∧ (∧ true {pre}) (U {tc} (∧ Action_{i} true)));"
    text = (t.format(i=0, pre="true", tc="true") + t.format(i=2, pre="true", tc="true")
            + t.format(i=1, pre="g0", tc="g0") + " U (F (∧ (F T0) (F T2))) (F T1)")
    tree = bt.compile_mission(bt.load_mission(text, theta=1), "recover")
    states = [{"g0": True, "g2": True}, {"g0": True, "g2": True}, {"g2": True}, {"g2": True}, {"g0": True, "g2": True},
              {"g0": True, "g2": True, "g1": True}]
    assert run(tree, states)[-1] == "SUCCESS"
    [event] = tree.recovery.events
    outer = task(tree, "T0").fins[-1]
    assert event.reopened == [outer.id] and outer is not task(tree, "T0").fins[0]


def test_waiting_ends_when_the_reopened_task_fails_for_good():
    """The re-opened provider's re-run fails for good: the waiting δF stops waiting and
    the failed task goes the sound way (here: the mission ends at once, not at the time limit)."""
    states = knock_key_states()[:5] + [BASE | {"VisibleKeyDoor": False}] * 3
    tree = bt.compile_mission(KEYDOOR, "recover")
    assert run(tree, states) == ["RUNNING"] * 5 + ["FAILURE"]
    assert len(tree.recovery) == 1


def test_reset_forgets_the_recoveries():
    """tree.reset() empties the log and every recovery state."""
    tree = bt.compile_mission(KEYDOOR, "recover")
    run(tree, knock_key_states()[:5])
    assert len(tree.recovery) == 1 and tree.notes()
    tree.reset()
    assert len(tree.recovery) == 0 and tree.notes() == {}
    assert run(tree, knock_key_states())[-1] == "SUCCESS"


# ---------------------------------------------------------------- selecting the construction


def test_compile_structure_and_links():
    """recover has the sound tree's shape, recover δF and tasks, and links from each task to
    the earlier task whose postcondition it needs."""
    rec, sound = bt.compile_mission(KEYDOOR, "recover"), bt.compile_mission(KEYDOOR, "sound")
    assert [n.kind for n in rec.nodes] == [n.kind for n in sound.nodes]
    assert all(isinstance(n, RecoverFinally) for n in rec.nodes if n.kind == "finally")
    links = {t.name: [(bt.to_infix(c), o.name) for c, o in t.links] for t in rec.tasks}  # type: ignore[attr-defined]
    assert links == {"psi_key": [], "psi_door": [("KeyStacked", "psi_key")],
                     "psi_prize": [("KeyDoorPassive", "psi_door")]}


def test_mission_file_construction(tmp_path: Path):
    """`construction = "recover"` in a mission file; an explicit argument wins; a bad value is refused."""
    text = KEYDOOR.read_text(encoding="utf-8")
    p = tmp_path / "kd.toml"
    p.write_text('construction = "recover"\n' + text, encoding="utf-8")
    assert bt.compile_mission(p).construction == "recover"
    assert bt.compile_mission(p, "sound").construction == "sound"
    assert bt.compile_mission(KEYDOOR).construction == "sound"
    p.write_text('construction = "magic"\n' + text, encoding="utf-8")
    with pytest.raises(MissionFileError, match="'construction' must be one of sound, paper, recover"):
        bt.load_mission(p)
    with pytest.raises(bt.CompileError, match="unknown construction"):
        bt.compile_mission(KEYDOOR, "magic")  # type: ignore[arg-type]


def ltlfbt(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ltlfbt", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_cli_compile_and_verify_recover(tmp_path: Path):
    """--construction recover on compile and verify; the mission file's choice is the default."""
    p = ltlfbt("compile", str(KEYDOOR), "--construction", "recover")
    assert p.returncode == 0, p.stderr
    assert "δF↺" in p.stdout and "↺ KeyStacked ⇐ psi_key" in p.stdout
    q = ltlfbt("verify", str(KEYDOOR), "--construction", "recover", "--episodes", "400", "--no-progress")
    assert q.returncode == 0, q.stderr
    assert "recover construction" in q.stdout and "violations 0" in q.stdout
    f = tmp_path / "kd.toml"
    f.write_text('construction = "recover"\n' + KEYDOOR.read_text(encoding="utf-8"), encoding="utf-8")
    r = ltlfbt("compile", str(f), "--format", "json", "-o", str(tmp_path / "kd.json"))
    assert r.returncode == 0 and "recover construction" in r.stderr
    assert json.loads((tmp_path / "kd.json").read_text())["construction"] == "recover"
    bad = ltlfbt("compile", str(KEYDOOR), "--construction", "magic")
    assert bad.returncode == 2 and "invalid choice" in bad.stderr


# ---------------------------------------------------------------- exports and watch


def knocked() -> bt.BehaviorTree:
    """The key-door tree right after the knock has been handled (ψKey re-opened)."""
    tree = bt.compile_mission(KEYDOOR, "recover")
    run(tree, knock_key_states()[:4])
    return tree


def test_ascii_shows_links_and_the_reopening():
    """Static: each task's links; with statuses: what the δF are doing. One line per node."""
    tree = bt.compile_mission(KEYDOOR, "recover")
    static = to_ascii(tree, statuses=False)
    assert "δPPATask  psi_door  ↺ KeyStacked ⇐ psi_key" in static
    assert "psi_prize  ↺ KeyDoorPassive ⇐ psi_door" in static
    tree = knocked()
    live = to_ascii(tree, statuses=True)
    assert len(live.splitlines()) == len(tree.nodes)
    assert "δF↺  θ = 1  [RUNNING]  ↺ re-opened for psi_door (1×)" in live
    assert "[RUNNING]  ↺ waiting for psi_key to be redone" in live
    plain = to_ascii(tree, statuses=True, unicode=False)
    assert plain.isascii() and "(R) waiting for psi_key" in plain


def test_dot_draws_links_and_notes():
    """A dashed arrow per link (outside the layout), bold while a recovery is under way; notes under the δF."""
    tree = bt.compile_mission(KEYDOOR, "recover")
    dot = to_dot(tree)
    links = [ln for ln in dot.splitlines() if "style=dashed" in ln]
    assert len(links) == 2 and all("constraint=false" in ln and "penwidth=1.0" in ln for ln in links)
    assert sum(" -> " in ln for ln in dot.splitlines()) == len(tree.nodes) - 1 + 2
    live = to_dot(knocked(), statuses=True)
    assert "↺ re-opened for psi_door (1×)" in live and "↺ waiting for psi_key to be redone" in live
    key_link = next(ln for ln in live.splitlines() if 'label="↺ KeyStacked"' in ln)
    assert "penwidth=2.4" in key_link


@pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz 'dot' is not installed")
def test_svg_shows_the_reopening():
    """The SVG is valid XML and carries the notes and the link labels."""
    svg = export(knocked(), "svg", statuses=True)
    ET.fromstring(svg.encode("utf-8"))
    svg = svg.replace("&#45;", "-")
    assert "↺ re-opened for psi_door" in svg and "↺ KeyStacked" in svg and "stroke-dasharray" in svg


def test_json_has_links_states_and_the_log():
    """Tasks list their links, recover δF their state, the tree its log of re-openings."""
    data = json.loads(export(knocked(), "json"))
    assert data["construction"] == "recover"
    [event] = data["recovery"]
    assert event["failed"] == ["psi_door"] and event["providers"] == ["psi_key"] and event["tick"] == 3
    nodes = []
    stack = [data["root"]]
    while stack:
        n = stack.pop()
        nodes.append(n)
        stack += n["children"]
    door = next(n for n in nodes if n["kind"] == "task" and n["task"] == "psi_door")
    assert door["recovery"] == [{"task": "psi_key", "id": "0.0.0.0", "conditions": ["KeyStacked"]}]
    key_f = next(n for n in nodes if n["id"] == "0.0.0")
    assert key_f["recover"] == {"reopens": 1, "reopened_for": "psi_door", "waiting_for": [],
                                "note": "↺ re-opened for psi_door (1×)"}
    door_f = next(n for n in nodes if n["id"] == "0.0.1.0")
    assert door_f["recover"]["waiting_for"] == ["0.0.0"]
    assert "recovery" not in to_json(bt.compile_mission(KEYDOOR, "sound"))


def test_watch_renders_the_tickers_notes():
    """`ltlfbt watch` draws a bt/status message (through the wire codec) with the recovery notes
    on a tree it compiled itself with the ticker's construction."""
    pytest.importorskip("msgpack")
    from services.cli import render_status
    from services.keys import BadMessage, decode, encode

    live = knocked()
    wire = encode("status", tick=live.ticks, t=0.0, status=live.status.value, statuses=live.statuses(), stale=[],
                  running=[], mission="keydoor", construction=live.construction, notes=live.notes())
    msg = decode("status", wire)
    mirror = bt.compile_mission(KEYDOOR, msg["construction"])
    text = render_status(mirror, msg)
    assert "keydoor  tick 4  RUNNING" in text
    assert "↺ re-opened for psi_door (1×)" in text and "↺ waiting for psi_key to be redone" in text
    with pytest.raises(BadMessage, match="notes"):
        decode("status", _raw(msg | {"notes": {"0": 3}}))
    with pytest.raises(BadMessage, match="construction"):
        decode("status", _raw(msg | {"construction": "magic"}))


def _raw(msg: dict) -> bytes:
    import msgpack

    return msgpack.packb(msg, use_bin_type=True)


# ---------------------------------------------------------------- the guarantee


@pytest.mark.parametrize("shape", RECOVER_SHAPES, ids=[s.key for s in RECOVER_SHAPES])
def test_recover_shapes_keep_the_promise(shape):
    """Every documented recover shape: 0 violations, and re-openings happen where a link exists."""
    rep = recover_result(shape, 600)
    assert rep.violations == []
    assert rep.successes > 100
    assert (rep.recoveries > 0) == (shape.key != "bare-provider")


def test_keydoor_recover_fuzz():
    """The shipped key-door mission under recover: 0 violations in 3000 episodes, with re-openings."""
    m = bt.load_mission(KEYDOOR, time_limit=80, t_task_max=30)
    rep = fuzz(m, 3000, "recover", seed=7)
    assert rep.violations == [] and rep.recoveries > 20 and rep.recovered > 5


def test_random_linked_missions_keep_the_promise():
    """Random missions over the whole grammar with linked tasks: 0 violations, re-openings seen."""
    rep = fuzz_random(200, 20, "recover", seed=11, general=0.5, disturb=0.1)
    assert rep.episodes >= 3000 and rep.violations == []
    assert rep.recoveries > 0


@pytest.mark.chaos  # deselected unless LTLFBT_CHAOS=1 (tests/conftest.py; make chaos)
def test_recover_fuzz_hundred_thousand_episodes():
    """≥ 10⁵ episodes over random linked missions from M1–M8, and 10⁴ per recover shape."""
    rep = fuzz_random(7000, 20, "recover", seed=2026, general=0.5, disturb=0.1)
    print(f"\nrandom linked missions, recover: {rep.summary()}")
    assert rep.episodes >= 100_000, rep.summary()
    assert rep.violations == [], rep.summary()
    assert rep.recoveries > 100
    for shape in RECOVER_SHAPES:
        r = recover_result(shape, 10_000, seed=5)
        print(f"{shape.key}: {r.summary()}")
        assert r.violations == [], (shape.key, r.summary())
        assert (r.recoveries > 100) == (shape.key != "bare-provider")


def test_recover_is_the_sound_tree_until_it_reopens():
    """On the same states, recover and sound tick alike, node for node, up to the first
    re-opening (random linked missions, states from fuzz episodes, actions passive)."""
    import random

    from bt_engine.fuzz import random_mission, run_episode

    rng = random.Random(5)
    compared = reopened = 0
    for k in range(120):
        m = random_mission(rng, general=0.5, links=0.8)
        try:
            bt.compile_mission(m, "sound")
        except bt.MissionGrammarError:
            continue
        for seed in range(3):
            states = run_episode(m, "sound", 1000 * k + seed, disturb=0.1).states
            a, b = bt.compile_mission(m, "recover"), bt.compile_mission(m, "sound")
            for s in states:
                a.tick(s)
                b.tick(s)
                if len(a.recovery):
                    reopened += 1
                    break
                assert a.statuses() == b.statuses()
                if a.done:
                    break
            compared += 1
    assert compared > 200 and reopened > 0

"""The services' work without Zenoh (each main only wires it): perception's frame → messages,
the grid planner's moves and feedback beat, the grid sim's steps and control requests, the
pacer of a loop that does other work between steps, and the command lines' bad input."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import numpy as np
import pytest

from services.clock import Pacer
from services.keys import Rejects, decode, encode

from .conftest import MISSIONS, ROOT
from .test_perception_keydoor import frame

SCENE = {"key": (-0.50, -0.05), "door": (-0.40, 0.0), "prize": (-0.45, 0.06)}


def _camera(blocks: dict, t: float, arm_in_view: bool = False) -> dict:
    """A ``camera`` message as the sim sends it, through the wire format."""
    rgb, depth, K, ext = frame(blocks, (-0.45, 0.0))
    h, w = depth.shape
    return decode("camera", encode("camera", seq=0, t=t, width=w, height=h, rgb=rgb.tobytes(),
                                   depth=depth.astype("<f4").tobytes(), intrinsic=[float(x) for x in K.ravel()],
                                   extrinsic=[float(x) for x in ext.ravel()], arm_in_view=arm_in_view))


def test_perception_says_nothing_before_a_clear_frame_then_holds_the_last_one():
    from perception.keydoor import Perception
    from services.perception import FrameToProps

    f = FrameToProps(Perception(), Rejects())
    assert f.take(_camera(SCENE, 1.0, arm_in_view=True), 100.0) == {}  # a restart mid-action: nothing known yet
    out = f.take(_camera(SCENE, 1.5), 101.0)
    assert set(out) == {"props", "detections"}
    props, dets = out["props"], out["detections"]
    assert props["seq"] == dets["seq"] == 1 and props["valid_at"] == dets["valid_at"] == 1.5 and props["t"] == 101.0
    assert props["props"]["IsKeyDoor"] and set(dets["dets"]) == {"key", "door", "prize"}
    for kind, fields in out.items():  # what the service puts on the wire fits the schema
        assert decode(kind, encode(kind, **fields))["seq"] == 1
    held = f.take(_camera({}, 2.0, arm_in_view=True), 102.0)  # the arm hides everything: the last valid ones stand
    assert held["props"]["seq"] == 2 and held["props"]["valid_at"] == 1.5 and held["props"]["props"] == props["props"]


def test_perception_counts_a_frame_it_cannot_use_and_goes_on():
    from perception.keydoor import Perception
    from services.perception import FrameToProps

    rejects = Rejects(logging.getLogger("t"))
    f = FrameToProps(Perception(), rejects)
    bad = _camera(SCENE, 1.0)
    bad["intrinsic"] = bad["intrinsic"][:4]  # not a 3×3 matrix (decode refuses it; the guard is for what passes it)
    assert f.take(bad, 100.0, "ns/sim/camera/head") == {}
    assert rejects.counts == {"ns/sim/camera/head (unusable frame)": 1}
    assert f.take(_camera(SCENE, 1.5), 101.0)["props"]["seq"] == 1


class Clock:
    def __init__(self) -> None:
        self.t = 50.0

    def __call__(self) -> float:
        return self.t


def test_grid_mover_moves_by_the_policy_and_beats_without_states():
    from services.planner_grid import GridMover
    from sim.gridworld import ACTIONS, CELLS, FIRE_CELL, HOME_CELL, grid_state

    policies = {"Action_Cheese": [3] * 16, "Action_Home": [0] * 16}
    clock, rejects = Clock(), Rejects()
    g = GridMover(policies, "pi-1", rejects, "ns/props/sim", beat=0.5, clock=clock)

    def props(cell: int, seq: int) -> dict:
        return {"seq": seq, "props": dict(grid_state(cell, False))}

    assert g.turn(None, props(HOME_CELL, 3)) == (None, False)  # no goal: nothing
    assert g.turn("Action_Cheese", props(HOME_CELL, 3)) == (dict(action=ACTIONS[3], step=3, source="pi-1"), True)
    assert g.turn("Action_Home", props(FIRE_CELL, 4)) == (None, True)  # terminal for the task: no move, still feedback
    assert g.turn("Action_Home", props(HOME_CELL, 5)) == (None, True)
    assert g.turn("Action_Home", None) == (None, False)  # no new state, the beat not due
    clock.t += 0.5
    assert g.turn("Action_Home", None) == (None, True)
    assert g.turn("Action_Home", None) == (None, False)
    assert g.turn("Action_Cheese", {"seq": 6, "props": {c: False for c in CELLS}}) == (None, True)  # no cell
    assert rejects.counts == {"ns/props/sim": 1}


def test_grid_sim_steps_takes_moves_for_its_step_and_serves_control():
    from services.sim_grid import GridSim
    from sim.gridworld import CELLS, HOME_CELL

    sim = GridSim(1.0, seed=3, start="s31")  # p_in 1: no slips
    first = sim.props()
    assert sim.step == 0 and first["seq"] == 0 and first["props"]["s31"] and not sim.fresh
    sim.move({"action": "up", "step": 0})
    sim.move({"action": "down", "step": 7})  # chosen for another state: not taken
    assert sim.advance() == "up s31 -> s21" and sim.step == 1 and sim.fresh
    assert sim.props()["props"]["s21"] and sim.advance() == "no move" and CELLS[sim.world.cell] == "s21"
    ok, text = sim.control({"op": "disturb", "kind": "s44"})
    assert ok and "s44" in text and sim.world.cheese and sim.step == 3 and sim.fresh
    sim.move({"action": "left", "step": 2})  # for the state before the disturbance: no longer applies
    sim.advance()
    assert CELLS[sim.world.cell] == "s44"
    assert sim.control({"op": "state"}) == (True, "step 4: mouse on s44 with cheese") and sim.step == 4
    assert sim.control({"op": "disturb", "kind": "s99"})[0] is False and sim.step == 4
    ok, text = sim.control({"op": "reset", "seed": 5})
    assert ok and sim.world.cell == HOME_CELL and not sim.world.cheese and sim.events == [sim.events[0], text]
    assert sim.props()["valid_at"] == 5.0  # the grid's clock is its step


def test_pacer_due_keeps_the_rate_without_bursts():
    clock = Clock()
    p = Pacer(1.0, 4.0, wall=clock)  # 4 steps per second
    assert not p.due()  # the first step one period after the start
    clock.t += 0.25
    assert p.due() and not p.due()
    clock.t += 0.3
    assert p.due()  # a little late: the schedule is kept (next at +0.75)
    clock.t += 0.2
    assert p.due()
    clock.t += 2.0  # far behind: one step, not a burst of eight
    assert p.due() and not p.due()
    clock.t += 0.25
    assert p.due()


def _service(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", f"services.{module}", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=60, env={**os.environ, "LTLFBT_ZENOH_CONNECT": "tcp/127.0.0.1:1"})


@pytest.mark.parametrize("module", ["ticker", "baseline"])
@pytest.mark.parametrize("args,says", [
    (["--period", "0"], "--period must be > 0"),
    (["--max-ticks", "0"], "--max-ticks ≥ 1"),
    (["--stale", "perception"], "--stale: expected"),
])
def test_a_mission_service_refuses_bad_arguments(module, args, says):
    p = _service(module, str(MISSIONS / "keydoor.toml"), *args)
    assert p.returncode == 2 and says in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_the_ticker_refuses_a_mission_it_cannot_load_or_compile(tmp_path):
    p = _service("ticker", str(tmp_path / "nothere.toml"))
    assert p.returncode == 2 and "cannot load the mission" in p.stderr and "Traceback" not in p.stderr, p.stderr
    p = _service("ticker", "keydoor", "--construction", "magic")
    assert p.returncode == 2 and "unknown construction" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_every_service_main_only_wires():
    """Issue 13's measure of a thin service: no ``main`` in services/ is longer than 40 lines
    (def through its last line); the work lives in classes the tests above drive."""
    import ast

    lengths = {}
    for path in sorted((ROOT / "services").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef) and node.name == "main":
                lengths[path.name] = node.end_lineno - node.lineno + 1
    assert {"sim.py", "sim_grid.py", "perception.py", "planner.py", "planner_grid.py", "ticker.py",
            "baseline.py"} <= set(lengths)
    assert all(n <= 40 for n in lengths.values()), lengths

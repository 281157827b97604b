"""The mission loop and the simulation clock (services/loop.py, services/clock.py), without Zenoh."""

from __future__ import annotations

import io
import json

from bt_engine import PlannerRegistry, compile_mission, load_mission
from bt_engine.planning import Feedback
from services.clock import SimTime
from services.loop import MissionLoop, TreeRunner
from services.state import PropStore

from .conftest import MISSIONS


class StepClock:
    """A sim clock that jumps to whatever time the loop waits for (a sim much faster than the loop)."""

    def __init__(self, t: float = 10.0) -> None:
        self.t = t
        self.waits: list[float] = []

    def now(self) -> float:
        return self.t

    def wait_until(self, t: float, stop) -> bool:
        self.waits.append(t)
        self.t = max(self.t, t)
        return True


class DeadClock:
    """A clock that never advances (the simulator died)."""

    def now(self) -> None:
        return None

    def wait_until(self, t: float, stop) -> bool:
        return False


class Never:
    """A stop flag that is never set; ``wait`` only counts."""

    def __init__(self) -> None:
        self.waited = 0.0

    def __bool__(self) -> bool:
        return False

    def wait(self, s: float) -> bool:
        self.waited += s
        return False


class Done:
    """A planner that is done at once."""

    def start(self, goal, state) -> None:
        pass

    def poll(self, state) -> Feedback:
        return Feedback.RUNNING

    def cancel(self) -> None:
        pass


def _c2h_tree(sink=None):
    m = load_mission(MISSIONS / "c2h.toml")
    tree = compile_mission(m)
    reg = PlannerRegistry()
    for a in tree.actions:
        reg.register(a.name, Done())
    tree.bind(reg)
    tree.record(sink)
    return m, tree


def _store(m, state: dict[str, bool]) -> PropStore:
    store = PropStore(m.formula, {"sim": 1e9})
    store.update("sim", state, 0.0)
    return store


def test_sim_time_goes_forward_and_stalls_in_wall_time():
    """SimTime keeps the newest time, ignores an older message, and counts as stalled after ``stall`` wall s."""
    wall = [0.0]
    st = SimTime(stall=5.0, wall=lambda: wall[0])
    assert st.stalled() and st.now() is None
    st.update(1.0, 20)
    st.update(0.5, 30)  # an older time with a newer step: a reordered message, ignored
    assert st.now() == 1.0
    wall[0] = 4.0
    assert not st.stalled()
    st.update(1.0, 20)  # the same time again: not an advance
    wall[0] = 5.5
    assert st.stalled()
    st.update(1.05, 21)
    assert not st.stalled() and st.now() == 1.05
    st.update(0.05, 1)  # the sim was reset: its step went back
    assert st.now() == 0.05


def test_loop_ticks_every_period_of_the_clock_and_stamps_the_trace_with_it():
    """Ticks at clock times t0, t0+p, t0+2p…; the trace lines carry @time; the result has sim and wall time."""
    sink = io.StringIO()
    m, tree = _c2h_tree(sink)
    clock = StepClock(10.0)
    store = _store(m, {"Cheese": False, "Home": False, "Fire": False})
    loop = MissionLoop(TreeRunner(tree), store, clock, period=0.5, limit=7, formula=m.formula)
    res = loop.run(Never())
    assert res is not None and res.outcome == "FAILURE" and res.ticks == 7  # the tick limit
    times = [json.loads(x)["@time"] for x in sink.getvalue().splitlines()]
    assert times == [10.0 + 0.5 * k for k in range(7)]
    assert res.sim_time == 3.0 and res.wall_time >= 0


def test_loop_ticks_on_the_wall_clock_when_the_sim_clock_stops():
    """A dead clock: the loop still ticks (waiting one period on the stop flag each time), trace without @time."""
    sink = io.StringIO()
    m, tree = _c2h_tree(sink)
    stop = Never()
    store = _store(m, {"Cheese": False, "Home": False, "Fire": False})
    res = MissionLoop(TreeRunner(tree), store, DeadClock(), period=0.25, limit=4, formula=m.formula).run(stop)
    assert res is not None and res.ticks == 4 and res.sim_time is None
    assert stop.waited == 1.0
    assert all("@time" not in json.loads(x) for x in sink.getvalue().splitlines())


def test_loop_skips_ticks_while_a_source_is_stale_and_reports_every_turn():
    """A source quiet past its bound pauses the mission: turns are reported as skipped, no tick happens."""
    m, tree = _c2h_tree()
    store = PropStore(m.formula, {"sim": 1.0}, hold=1e9)
    store.update("sim", {"Cheese": False}, 0.0)
    reports = []
    loop = MissionLoop(TreeRunner(tree), store, StepClock(), 0.5, 10, m.formula, report=reports.append,
                       wall=lambda: 100.0)  # the wall clock says the source went quiet long ago

    class StopAfter(Never):
        def __bool__(self) -> bool:
            return len(reports) >= 3

    assert loop.run(StopAfter()) is None  # stopped before the mission ended
    assert [r.ticked for r in reports] == [False, False, False] and reports[-1].skipped == 3
    assert reports[0].stale == ["sim"] and tree.ticks == 0

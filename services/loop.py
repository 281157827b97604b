"""The mission loop the ticker and the baseline share, free of Zenoh.

Every ``period`` seconds of the injected clock (the simulation clock on the robot,
services/clock.py): drain the proposition feed → the state from the
:class:`~services.state.PropStore` (stale sources pause, then get conservative values; the
store judges staleness on the *wall* clock) → one tick of the runner (the compiled tree, or
the if-else chain) → a :class:`TickReport` to the transport (status, trace, video). Ends when
the runner halts, at the mission's tick limit, or on ``stop``; :meth:`MissionLoop.run`
returns the :class:`Result`.

When the clock stops advancing (a simulator that died or hangs), the loop goes on ticking
on the wall clock at the same period, so that the staleness rules — not a frozen clock —
decide what happens to the mission.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from bt_engine import holds

from .clock import Clock

__all__ = ["MissionLoop", "Result", "Runner", "TickReport", "TreeRunner"]


class Runner(Protocol):
    """What the loop ticks: the compiled tree (:class:`TreeRunner`) or the if-else chain."""

    ticks: int

    @property
    def status(self) -> str: ...

    @property
    def done(self) -> bool: ...

    @property
    def running(self) -> list[str]: ...

    @property
    def trace(self) -> list[dict[str, bool]]: ...

    def tick(self, state: Mapping[str, bool], at: float | None) -> None: ...

    def statuses(self) -> dict[str, str]: ...

    def time_out(self) -> None:
        """The mission's tick limit is reached."""


class TreeRunner:
    """A compiled BehaviorTree as a :class:`Runner`, its action nodes bound to ``planners``
    (action → planner-protocol object). After every tick the planners that have a ``flush``
    (the ticker's deferred RemotePlanners) send what the tick decided."""

    def __init__(self, tree, planners: Mapping[str, Any] | None = None) -> None:
        from bt_engine import PlannerRegistry

        self.tree = tree
        self.timed_out = False
        self._flush = [p.flush for p in (planners or {}).values() if hasattr(p, "flush")]
        if planners is not None:
            reg = PlannerRegistry()
            for name, p in planners.items():
                reg.register(name, p)
            tree.bind(reg)

    def after_tick(self) -> None:
        for f in self._flush:
            f()

    @property
    def ticks(self) -> int:
        return self.tree.ticks

    @property
    def status(self) -> str:
        return "FAILURE" if self.timed_out else self.tree.status.value

    @property
    def done(self) -> bool:
        return self.timed_out or self.tree.done

    @property
    def running(self) -> list[str]:
        return sorted(a.name for a in self.tree.actions if a.status.value == "RUNNING")

    @property
    def trace(self) -> list[dict[str, bool]]:
        return self.tree.trace or []

    def tick(self, state: Mapping[str, bool], at: float | None) -> None:
        self.tree.tick(state, at)
        self.after_tick()

    def statuses(self) -> dict[str, str]:
        return self.tree.statuses()

    def time_out(self) -> None:
        self.timed_out = True

    def stop_actions(self) -> None:
        """Cancel the goals still out there (the tree halts its running actions)."""
        for a in self.tree.actions:
            a.stop()
        self.after_tick()


@dataclass(frozen=True, slots=True)
class TickReport:
    """What one turn of the loop did, for the transport to publish."""

    tick: int  # the runner's tick count after this turn
    at: float | None  # clock time of the turn (sim seconds on the robot)
    ticked: bool  # False: skipped (a stale source paused the mission)
    stale: list[str]
    skipped: int  # turns skipped so far


@dataclass(frozen=True, slots=True)
class Result:
    """How the mission ended."""

    outcome: str  # SUCCESS | FAILURE
    trace_satisfies: bool | None
    ticks: int
    skipped: int
    sim_time: float | None  # clock seconds from the first turn to the last
    wall_time: float

    def fields(self) -> dict[str, Any]:
        return {"outcome": self.outcome, "trace_satisfies": self.trace_satisfies, "ticks": self.ticks,
                "sim_time": None if self.sim_time is None else round(self.sim_time, 3),
                "wall_time": round(self.wall_time, 3)}


class MissionLoop:
    """Ticks ``runner`` every ``period`` clock seconds until it halts (or ``limit`` ticks)."""

    def __init__(self, runner: Runner, store, clock: Clock, period: float, limit: int, formula,
                 drain: Callable[[], None] = lambda: None, report: Callable[[TickReport], None] = lambda _r: None,
                 wall: Callable[[], float] = time.monotonic, wake: threading.Event | None = None,
                 after_turn: Callable[[float | None, float | None], None] = lambda _now, _due: None) -> None:
        if period <= 0:
            raise ValueError("the tick period must be > 0")
        self.runner, self.store, self.clock = runner, store, clock
        self.period, self.limit, self.formula = period, limit, formula
        self.drain, self.report, self.wall = drain, report, wall
        self.wake = wake  # set by the transport (a proposition arrived): an extra tick at once
        self.after_turn = after_turn  # (the clock time of the turn or None, the next due time): lock-step's ack
        self.skipped = 0

    def _wait(self, due: float | None, stop) -> tuple[float | None, bool]:
        """Wait for the clock to reach ``due``: (the clock time then — None when it stalled —,
        whether ``wake`` cut the wait short)."""
        until = _Either(stop, self.wake) if self.wake is not None else stop
        if due is None:  # the clock was never heard: one period on the wall clock
            until.wait(self.period)
            if self.wake is not None:
                self.wake.clear()
            return self.clock.now(), False
        if self.clock.wait_until(due, until):
            return self.clock.now(), False
        if self.wake is not None and self.wake.is_set() and not stop:
            self.wake.clear()
            return self.clock.now(), True
        if not stop:
            until.wait(self.period)  # a stopped clock: tick on the wall clock meanwhile
            if self.wake is not None and self.wake.is_set():
                self.wake.clear()
        return None, False

    def run(self, stop) -> Result | None:
        """The loop; the result, or None when stopped before the mission ended."""
        r = self.runner
        wall0 = self.wall()
        start = self.clock.now()
        due = start
        at = start
        while not stop and not r.done:
            if r.ticks >= self.limit:
                r.time_out()
                break
            now, woken = self._wait(due, stop)
            if stop:
                break
            if now is not None:
                at = now
                if start is None:
                    start = now
            self.drain()
            state, stale = self.store.state(self.wall())
            if state is None:
                self.skipped += 1
            else:
                r.tick(state, at if now is not None else None)
            self.report(TickReport(r.ticks, at, state is not None, stale, self.skipped))
            if not woken:  # woken: the fixed schedule is kept
                if now is None:
                    due = self.clock.now()  # re-synchronise when the clock comes back
                else:
                    due = (due if due is not None else now) + self.period
                    if now > due + self.period or now < due - 3 * self.period:
                        due = now + self.period  # fell behind, or the sim was reset: no burst of ticks
            self.after_turn(now, None if r.done else due)
        if not r.done:
            return None
        trace = r.trace
        sim_time = (at - start) if at is not None and start is not None else None
        return Result(r.status, bool(holds(self.formula, trace)) if trace else None, r.ticks, self.skipped,
                      sim_time, self.wall() - wall0)


class _Either:
    """``stop`` or ``wake``, as the clocks' ``wait_until`` takes a stop flag."""

    def __init__(self, stop, wake: threading.Event) -> None:
        self.stop, self.wake = stop, wake

    def __bool__(self) -> bool:
        return bool(self.stop) or self.wake.is_set()

    def wait(self, seconds: float) -> bool:
        end = time.monotonic() + max(0.0, seconds)
        while not self:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.wake.wait(min(left, 0.05))
        return bool(self)

"""The Ψ^C2H episode runner: one compiled mouse-and-cheese tree and grid-world episodes on it.

**Episode.** The mouse is put on its start cell; then, until the root halts: the tree
ticks on the state; the planner of the running action node commands a move on the
world's motor during its poll (a goal cancelled in the same tick withdraws its move); the
world executes it with the slip model (no command: the mouse stays) and gives the next
state. δMission fails the root at the mission's time limit, so a trace has at most
``time_limit + 1`` states.

**Checking.** Every successful trace (the per-tick states with ``Action_X`` ⇔ X's
postcondition, what ``tree.record()`` stores) is checked against the formula with
``bt_engine.holds``; a success that fails the check is a *violation*. Verdicts are memoised
on the trace's projection onto the formula's atoms (``memo=False`` turns that off).

The studies of experiments/mouse_cheese.py and the learned-policy planner service
(services/planner_grid.py) run their episodes here.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import bt_engine as bt
from bt_engine.errors import LtlfbtError
from bt_engine.formula import atoms
from bt_engine.mission import mission_file
from bt_engine.status import Status
from sim.gridworld import FIRE_CELL, PROPOSITIONS, STATES, GridWorld

from .policy_iteration import c2h_registry

__all__ = ["DEFAULT_MISSION", "C2HRunner", "Outcome"]

DEFAULT_MISSION = mission_file("c2h")


@dataclass(slots=True)
class Outcome:
    """One episode: the root's verdict, ticks, how it ended, and the check of ``holds``."""

    success: bool
    ticks: int
    fire: bool
    cheese: bool
    violation: bool


class C2HRunner:
    """One compiled Ψ^C2H tree and what it takes to run episodes on it fast."""

    def __init__(self, mission: Path | str = DEFAULT_MISSION, construction: str = "sound", memo: bool = True) -> None:
        m = bt.load_mission(str(mission))
        self.mission = m
        self.tree = bt.compile_mission(m, construction)  # type: ignore[arg-type]
        names = {a.name for a in self.tree.actions}
        if names != {"Action_Cheese", "Action_Home"}:
            raise LtlfbtError(f"{mission}: the mouse-and-cheese studies need the actions Action_Cheese and "
                              f"Action_Home, the mission has {', '.join(sorted(names)) or 'none'}")
        unknown = sorted(set(m.vocabulary or m.propositions) - set(PROPOSITIONS))
        if unknown:
            raise LtlfbtError(f"{mission}: propositions the grid world does not provide: {', '.join(unknown)}")
        tasks = {t.name: t for t in self.tree.tasks}
        cheese_action = next(a for a in self.tree.actions if a.name == "Action_Cheese")
        self.cheese_task = tasks[cheese_action.task_name]
        self.formula = m.formula
        self.max_ticks = m.time_limit + 1
        # The trace entry of each of the 32 states, as tree.record() writes it.
        self.steps = [self.tree.trace_step(s) for s in STATES]
        fatoms = sorted(atoms(m.formula))
        classes: dict[tuple[bool, ...], int] = {}
        proj = bytearray(range(256))
        for i, st in enumerate(self.steps):
            key = tuple(st.get(a, False) for a in fatoms)
            proj[i] = classes.setdefault(key, len(classes))
        self.projection = bytes(proj)
        self.memo: dict[bytes, bool] | None = {} if memo else None
        self.checks = 0
        self.holds_calls = 0

    def bind(self, cheese: Any, home: Any) -> None:
        """Bind the two action nodes to their planners."""
        self.tree.bind(c2h_registry(cheese, home))

    def trace(self, seq: Iterable[int]) -> list[dict[str, bool]]:
        """The trace of the state indices ``seq``."""
        return [self.steps[i] for i in seq]

    def verify(self, seq: bytes | bytearray) -> bool:
        """``holds(Ψ, trace)`` for a successful trace given by its state indices."""
        self.checks += 1
        memo = self.memo
        if memo is None:
            self.holds_calls += 1
            return bt.holds(self.formula, self.trace(seq))
        key = bytes(seq).translate(self.projection)
        ok = memo.get(key)
        if ok is None:
            self.holds_calls += 1
            ok = bt.holds(self.formula, self.trace(seq))
            if len(memo) >= 200_000:
                memo.clear()
            memo[key] = ok
        return ok

    def episode(self, world: GridWorld, start: int, seq: bytearray | None = None) -> Outcome:
        """Run one episode from ``start``; the state indices seen go into ``seq`` if given."""
        tree = self.tree
        tree.reset()
        s = world.reset(start)
        if seq is None:
            seq = bytearray()
        else:
            del seq[:]
        cheese_task = self.cheese_task
        cheese = False
        tick, step, RUNNING = tree.tick, world.step, Status.RUNNING
        for _ in range(self.max_ticks):
            seq.append(s.index)
            st = tick(s)
            if not cheese and cheese_task.witnessed:
                cheese = True
            if st is not RUNNING:
                break
            s = step()
        else:  # pragma: no cover - δMission always halts the root at the time limit
            raise RuntimeError("the tree did not halt by the mission time limit")
        success = st is Status.SUCCESS
        violation = success and not self.verify(seq)
        return Outcome(success, len(seq), s.cell == FIRE_CELL and not success, cheese, violation)

"""Action-node policies learned from the tree's own return status (paper §6.3, Eq. (1)).

A policy is a state-action table ``π(a|s)`` over the 16 cells and 4 moves, initialised
uniform. :class:`TablePlanner` is the action-node planner that samples a move from it on
every poll and remembers the (cell, move) pairs the world actually executed; a move whose
goal was cancelled in the same tick (the node was halted before the world stepped) is
withdrawn from the motor and forgotten.

After an episode, :func:`eq1_update` applies Eq. (1) along a phase of the trace
``[(s(0), a(0)), …, (s(m), a(m))]``::

    π(a(t)|s(t)) ← π(a(t)|s(t)) + b · μ^(m−t)        for t = 0 … m

with ``b = +1`` when the subtree that judged the phase returned SUCCESS and ``−1`` when
it returned FAILURE, ``μ = 0.9``. The increments of one episode are summed per (s, a)
(a pair visited twice gets both), every entry is then clipped at ``floor`` (a small
positive probability, default :data:`FLOOR` = 0.01, so no move ever becomes impossible and
no row can sum to zero) and each row ``π(·|s)`` is renormalised to sum to one. ``m`` is the
index of the phase's last pair, so the move just before the verdict gets weight ``μ^0 = 1``.

:class:`BTFeedbackLearner` keeps two tables — ``p(a|s, C)`` for ``Action_Cheese`` and
``p(a|s, H)`` for ``Action_Home`` — and splits the trace as the paper says: the pairs
executed while ``Action_Cheese`` ran form ``τ_C`` (the whole trace when the cheese task
never succeeded), updated with the cheese task's verdict; the pairs executed while
``Action_Home`` ran form ``τ_H``, updated with the mission's verdict (it only runs after
the cheese task has succeeded). Reading "b is +1 (−1) when T_ψ returns success
(failure)" with the paper's "use feedback from the PPATask subtree": the cheese phase is
judged by the ψ^Cheese subtree, the home phase by the ψ^Home subtree, whose status is
the root's once the cheese is in.
"""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence

import numpy as np

from bt_engine.planning import Feedback, Goal, PlannerRegistry
from sim.gridworld import N_ACTIONS, N_CELLS, Motor, cell_of

__all__ = ["FLOOR", "MU", "BTFeedbackLearner", "TablePlanner", "eq1_increments", "eq1_update", "uniform_table"]

MU = 0.9
"""The paper's discount of Eq. (1)."""
FLOOR = 0.01
"""Smallest probability an entry keeps after an update (before renormalising)."""


def uniform_table() -> np.ndarray:
    """π(a|s) = 1/4 for every cell and move (16×4)."""
    return np.full((N_CELLS, N_ACTIONS), 1.0 / N_ACTIONS)


def eq1_increments(pairs: Sequence[tuple[int, int]], b: int, mu: float = MU) -> np.ndarray:
    """The summed Eq. (1) increments ``b·μ^(m−t)`` of one phase, as a 16×4 array."""
    inc = np.zeros((N_CELLS, N_ACTIONS))
    m = len(pairs) - 1
    for t, (s, a) in enumerate(pairs):
        inc[s, a] += b * mu ** (m - t)
    return inc


def eq1_update(table: np.ndarray, pairs: Sequence[tuple[int, int]], b: int, mu: float = MU,
               floor: float = FLOOR) -> np.ndarray:
    """Eq. (1) on ``table`` (returned as a new array): add the increments, clip at ``floor``,
    renormalise each row that the phase touched (the others are unchanged and stay normalised)."""
    if b not in (1, -1):
        raise ValueError(f"b is +1 (success) or -1 (failure), got {b}")
    out = table.copy()
    if not pairs:
        return out
    out += eq1_increments(pairs, b, mu)
    touched = sorted({s for s, _ in pairs})
    rows = np.maximum(out[touched], floor)
    out[touched] = rows / rows.sum(axis=1, keepdims=True)
    return out


class TablePlanner:
    """An action-node planner that samples its move from a state-action table and logs
    the executed (cell, move) pairs in ``pairs``."""

    __slots__ = ("table", "cum", "motor", "rng", "pairs", "goal", "_pending")

    def __init__(self, table: np.ndarray, motor: Motor, rng: random.Random) -> None:
        self.motor = motor
        self.rng = rng
        self.pairs: list[tuple[int, int]] = []
        self.goal: Goal | None = None
        self._pending = False
        self.set_table(table)

    def set_table(self, table: np.ndarray) -> None:
        """Use ``table`` from now on (rows must sum to one)."""
        self.table = table
        self.cum = np.cumsum(table, axis=1).tolist()
        for row in self.cum:
            row[-1] = 1.0 + 1e-12  # a draw below 1 always picks some move

    def new_episode(self) -> None:
        """Forget the pairs of the previous episode."""
        self.pairs = []
        self._pending = False

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        self.goal = goal

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        s = cell_of(state)
        u = self.rng.random()
        row = self.cum[s]
        a = 0
        while u >= row[a]:
            a += 1
        self.motor.command(self, a)
        self.pairs.append((s, a))
        return Feedback.RUNNING

    def cancel(self) -> None:
        if self.motor.withdraw(self) and self.pairs:
            self.pairs.pop()  # the move was never executed
        self.goal = None


class BTFeedbackLearner:
    """The two tables of Ψ^C2H, their planners, and the per-episode Eq. (1) update."""

    def __init__(self, motor: Motor, rng: random.Random, mu: float = MU, floor: float = FLOOR) -> None:
        self.mu = mu
        self.floor = floor
        self.cheese = TablePlanner(uniform_table(), motor, rng)
        self.home = TablePlanner(uniform_table(), motor, rng)

    def registry(self) -> PlannerRegistry:
        """Binds ``Action_Cheese`` to p(a|s, C) and ``Action_Home`` to p(a|s, H)."""
        reg = PlannerRegistry()
        reg.register("Action_Cheese", self.cheese)
        reg.register("Action_Home", self.home)
        return reg

    def new_episode(self) -> None:
        """Clear both planners' logs before an episode."""
        self.cheese.new_episode()
        self.home.new_episode()

    def learn(self, cheese_succeeded: bool, mission_succeeded: bool) -> None:
        """Eq. (1) on τ_C with the cheese task's verdict and on τ_H with the mission's."""
        if self.cheese.pairs:
            self.cheese.set_table(eq1_update(self.cheese.table, self.cheese.pairs,
                                             1 if cheese_succeeded else -1, self.mu, self.floor))
        if cheese_succeeded and self.home.pairs:
            self.home.set_table(eq1_update(self.home.table, self.home.pairs,
                                           1 if mission_succeeded else -1, self.mu, self.floor))

"""Policy iteration for the mouse-and-cheese action nodes (paper §6.2), and the planner
that follows such a policy inside a compiled tree.

**Model.** The MDP of one task on the 16 cells of :mod:`sim.gridworld`: the slip model's
transition tensor ``P[a, s, s']``, a reward for *occupying* a cell (Russell & Norvig's
convention) and discount ``γ`` (default :data:`GAMMA` = 0.9). The reward structure is the
paper's ``r = (r_other, r_good, r_fire)``:

* task ``cheese``: ``r_good`` on the cheese cell ``s44``, ``r_fire`` on the fire cell
  ``s42``, ``r_other`` on every other cell (home included: in the cheese task home is an
  ordinary cell);
* task ``home``: ``r_good`` on home ``s31``, ``r_fire`` on ``s42``, ``r_other`` elsewhere
  (the cheese cell included).

The goal cell and the fire cell are **terminal** (absorbing with no further reward): their
value is their own reward, ``V(s) = R(s)``; every other cell has
``V(s) = R(s) + γ Σ_s' P(s'|s, π(s)) V(s')``. The fire is terminal because entering it ends
the mission (the tree's ``¬Fire`` constraints fail); the goal because it ends the task.
With ``γ < 1`` the evaluation system is non-singular for every policy, even for the ones
that never reach a terminal cell (which ``γ = 1`` would make singular).

**Algorithm.** Exact policy iteration: evaluation solves the 16×16 linear system
``(I − γ P_π) V = R`` with ``numpy.linalg.solve``; improvement is greedy on
``Q(a, s) = R(s) + γ (P V)(a, s)``, keeping the current action on ties (within 1e-12), which
makes the iteration stop at a fixed point. It starts from the policy that is greedy for the
immediate reward of the next cell. Actions of terminal cells are irrelevant (left at
*up*, 0).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from bt_engine.planning import Feedback, Goal, PlannerRegistry
from sim.gridworld import (
    ACTIONS,
    CHEESE_CELL,
    FIRE_CELL,
    HOME_CELL,
    N_CELLS,
    Motor,
    cell_of,
    render,
    transition_tensor,
)

__all__ = [
    "GAMMA",
    "PolicyPlanner",
    "Rewards",
    "Solution",
    "Task",
    "c2h_registry",
    "policy_iteration",
    "reward_vector",
    "solve_c2h",
    "solve_many",
    "solve_task",
    "terminal_cells",
]

GAMMA = 0.9
"""The default discount factor (the paper does not state one)."""

Task = Literal["cheese", "home"]
_GOAL = {"cheese": CHEESE_CELL, "home": HOME_CELL}
_ARROWS = "↑↓←→"


@dataclass(frozen=True, slots=True)
class Rewards:
    """The paper's reward triple r = (r_other, r_good, r_fire), r_good = r_cheese = r_home."""

    other: float
    good: float
    fire: float


def _goal(task: str) -> int:
    try:
        return _GOAL[task]
    except KeyError:
        raise ValueError(f"unknown task {task!r}: the mouse-and-cheese tasks are 'cheese' and 'home'") from None


def reward_vector(task: Task, r: Rewards) -> np.ndarray:
    """R(s) for occupying each cell in ``task``."""
    R = np.full(N_CELLS, float(r.other))
    R[_goal(task)] = r.good
    R[FIRE_CELL] = r.fire
    return R


def terminal_cells(task: Task) -> np.ndarray:
    """Boolean mask of the task's absorbing cells: its goal and the fire."""
    t = np.zeros(N_CELLS, dtype=bool)
    t[_goal(task)] = True
    t[FIRE_CELL] = True
    return t


@dataclass(frozen=True, slots=True)
class Solution:
    """A policy (cell → action index) with its values and Q-table."""

    policy: np.ndarray
    values: np.ndarray
    q: np.ndarray
    iterations: int

    def arrows(self) -> str:
        """The policy drawn on the grid as arrows (terminal cells show ↑: their action is never used)."""
        return render([_ARROWS[a] for a in self.policy])


def policy_iteration(
    P: np.ndarray,
    R: np.ndarray,
    terminal: np.ndarray,
    gamma: float = GAMMA,
    policy: np.ndarray | None = None,
    max_iterations: int = 100,
) -> Solution:
    """Exact policy iteration on ``P[a, s, s']``, state rewards ``R`` and a terminal mask."""
    pi, V, Q, it = _policy_iteration(P, R[None], terminal[None], gamma,
                                     None if policy is None else np.asarray(policy)[None], max_iterations)
    return Solution(pi[0], V[0], Q[0], it)


def _policy_iteration(P, R, terminal, gamma, policy, max_iterations):
    """Batched policy iteration: ``B`` problems sharing ``P`` (rewards ``R`` and terminal
    masks of shape ``(B, n)``), evaluated together by one batched ``numpy.linalg.solve``
    per iteration. Returns policies, values, Q-tables and the iteration count of the
    slowest problem (a converged problem no longer changes: ties keep the current action)."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"the discount factor must be in [0, 1), got {gamma}")
    B, n = R.shape
    n_a = P.shape[0]
    live = (~terminal).astype(float)  # (B, n)
    Pt = P[None] * live[:, None, :, None]  # (B, a, s, s'): no transitions out of terminal cells
    Pflat = Pt.reshape(B, n_a * n, n)
    rows = np.arange(n)
    batch = np.arange(B)[:, None]
    flat_rows = rows[None, :]
    eye = np.eye(n)
    if policy is None:  # greedy for the next cell's reward
        policy = np.argmax((Pflat @ R[..., None]).reshape(B, n_a, n), axis=1)
    pi = np.asarray(policy, dtype=np.intp).copy()
    for it in range(1, max_iterations + 1):
        V = np.linalg.solve(eye - gamma * Pt[batch, pi, rows], R[..., None])
        Q = R[:, None, :] + gamma * (Pflat @ V).reshape(B, n_a, n)
        greedy = Q.argmax(axis=1)
        Qf = Q.reshape(B, n_a * n)
        keep = Qf[batch, pi * n + flat_rows] >= Qf[batch, greedy * n + flat_rows] - 1e-12
        new = np.where(keep, pi, greedy)
        if np.array_equal(new, pi):
            break
        pi = new
    pi[terminal] = 0
    return pi, V[..., 0], Q, it


def solve_many(rewards: list[Rewards], p_in: float, gamma: float = GAMMA) -> list[tuple[np.ndarray, np.ndarray]]:
    """(cheese policy, home policy) for each reward triple at one ``p_in``, all solved in
    one batch (what the sweep uses: tens of ms for the 576 reward triples of the paper)."""
    if not rewards:
        return []
    P = transition_tensor(p_in)
    R = np.stack([reward_vector(t, r) for r in rewards for t in ("cheese", "home")])
    T = np.stack([terminal_cells(t) for _ in rewards for t in ("cheese", "home")])
    pi, _, _, _ = _policy_iteration(P, R, T, gamma, None, 100)
    return [(pi[2 * i], pi[2 * i + 1]) for i in range(len(rewards))]


def solve_task(task: Task, rewards: Rewards, p_in: float, gamma: float = GAMMA,
               P: np.ndarray | None = None) -> Solution:
    """The policy-iteration policy for ``task`` under ``rewards`` and slip ``p_in``."""
    if P is None:
        P = transition_tensor(p_in)
    return policy_iteration(P, reward_vector(task, rewards), terminal_cells(task), gamma)


def solve_c2h(rewards: Rewards, p_in: float, gamma: float = GAMMA) -> tuple[Solution, Solution]:
    """The Cheese-task and Home-task policies of one setting, solved together (one batched
    linear solve per iteration). The iteration count is that of the slower task."""
    P = transition_tensor(p_in)
    R = np.stack([reward_vector("cheese", rewards), reward_vector("home", rewards)])
    T = np.stack([terminal_cells("cheese"), terminal_cells("home")])
    pi, V, Q, it = _policy_iteration(P, R, T, gamma, None, 100)
    return Solution(pi[0], V[0], Q[0], it), Solution(pi[1], V[1], Q[1], it)


class PolicyPlanner:
    """An action-node planner that follows a fixed policy: on every poll it looks up the
    mouse's cell in the state and commands the policy's action on the world's motor. It
    never reports DONE or FAILED: the action node's postcondition decides."""

    __slots__ = ("policy", "motor", "goal")

    def __init__(self, policy: np.ndarray | list[int], motor: Motor) -> None:
        self.policy = [int(a) for a in policy]
        if len(self.policy) != N_CELLS:
            raise ValueError(f"a policy needs one action per cell ({N_CELLS}), got {len(self.policy)}")
        self.motor = motor
        self.goal: Goal | None = None

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        self.goal = goal

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        self.motor.command(self, self.policy[cell_of(state)])
        return Feedback.RUNNING

    def cancel(self) -> None:
        self.motor.withdraw(self)
        self.goal = None

    def __repr__(self) -> str:
        return f"<PolicyPlanner {' '.join(ACTIONS[a][0] for a in self.policy)}>"


def c2h_registry(cheese: PolicyPlanner, home: PolicyPlanner) -> PlannerRegistry:
    """A registry binding ``Action_Cheese`` and ``Action_Home`` of Ψ^C2H."""
    reg = PlannerRegistry()
    reg.register("Action_Cheese", cheese)
    reg.register("Action_Home", home)
    return reg

"""Mouse-and-cheese planners: policy iteration and the BT-feedback learner of Eq. (1)."""

from __future__ import annotations

import random

import numpy as np
import pytest

from bt_engine.planning import Feedback, Goal
from planners.c2h_runner import C2HRunner
from planners.bt_feedback import BTFeedbackLearner, TablePlanner, eq1_increments, eq1_update, uniform_table
from planners.policy_iteration import (
    PolicyPlanner,
    Rewards,
    reward_vector,
    solve_c2h,
    solve_many,
    solve_task,
    terminal_cells,
)
from sim.gridworld import (
    CHEESE_CELL,
    DOWN,
    FIRE_CELL,
    HOME_CELL,
    LEFT,
    MOVE,
    N_CELLS,
    RIGHT,
    UP,
    GridWorld,
    Motor,
    cell_index,
    grid_state,
    transition_tensor,
)

from .conftest import MISSIONS

MILD = Rewards(-0.04, 1.0, -10.0)
MISALIGNED = Rewards(-1.5, 0.1, -0.1)
S41 = cell_index(4, 1)


def _follow(policy, start, goal, steps=20):
    """The cells a deterministic (p_in = 1) walk along ``policy`` visits until ``goal``."""
    path = [start]
    while path[-1] != goal and len(path) <= steps:
        path.append(MOVE[path[-1]][int(policy[path[-1]])])
    return path


def test_policy_iteration_reaches_the_cheese_and_home_on_an_easy_setting():
    """p_in = 1, r = (−0.04, 1, −10): from every cell the policies reach their goal, never via the fire."""
    cheese, home = solve_c2h(MILD, 1.0)
    for s in range(N_CELLS):
        if s in (FIRE_CELL, CHEESE_CELL):
            continue
        path = _follow(cheese.policy, s, CHEESE_CELL)
        assert path[-1] == CHEESE_CELL and FIRE_CELL not in path, path
        assert len(path) - 1 <= 6  # the longest shortest path (s11 → s44)
    for s in range(N_CELLS):
        if s in (FIRE_CELL, HOME_CELL):
            continue
        path = _follow(home.policy, s, HOME_CELL)
        assert path[-1] == HOME_CELL and FIRE_CELL not in path, path


def test_policy_iteration_prefers_the_fire_avoiding_path():
    """Next to the fire (s41, cheese to the right beyond it): mild rewards never step right into
    the fire; with a cheap fire and costly steps the policy walks into it (reward misalignment)."""
    for p_in in (0.6, 0.8, 0.95, 1.0):
        pol = solve_task("cheese", MILD, p_in).policy
        assert pol[S41] != RIGHT
        assert FIRE_CELL not in _follow(pol, S41, CHEESE_CELL) or p_in < 1
    assert _follow(solve_task("cheese", MILD, 1.0).policy, S41, CHEESE_CELL)[1] == cell_index(3, 1)
    assert solve_task("cheese", MISALIGNED, 0.8).policy[S41] == RIGHT  # straight into the fire


@pytest.mark.parametrize("p_in", [0.4, 0.7, 0.95])
@pytest.mark.parametrize("task", ["cheese", "home"])
def test_policy_iteration_is_optimal(task, p_in):
    """The values satisfy the Bellman optimality equation and match value iteration."""
    for r in (MILD, MISALIGNED, Rewards(-0.5, 5.0, -1.0)):
        sol = solve_task(task, r, p_in, gamma=0.9)
        R, T = reward_vector(task, r), terminal_cells(task)
        P = transition_tensor(p_in) * (~T)[None, :, None]
        bellman = (R[None, :] + 0.9 * P @ sol.values).max(axis=0)
        np.testing.assert_allclose(sol.values, bellman, atol=1e-9)
        V = np.zeros(N_CELLS)
        for _ in range(2000):
            V = (R[None, :] + 0.9 * P @ V).max(axis=0)
        np.testing.assert_allclose(sol.values, V, atol=1e-8)


def test_batched_solutions_match_single_ones():
    """solve_many (the sweep) gives the same policies as solving each task alone."""
    triples = [Rewards(o, g, f) for o in (-1.5, -0.3, -0.04) for g in (0.1, 2.0) for f in (-10.0, -0.5)]
    for p_in in (0.45, 0.9):
        for r, (pc, ph) in zip(triples, solve_many(triples, p_in)):
            assert (pc == solve_task("cheese", r, p_in).policy).all()
            assert (ph == solve_task("home", r, p_in).policy).all()


def test_policy_planner_commands_the_policy_move():
    """Each poll commands the policy's move for the mouse's cell; cancel withdraws it."""
    motor = Motor()
    policy = [UP] * N_CELLS
    policy[5] = LEFT
    pl = PolicyPlanner(policy, motor)
    pl.start(Goal("Action_Cheese", "psi_cheese", "Cheese"), grid_state(5, False))
    assert pl.poll(grid_state(5, False)) is Feedback.RUNNING
    assert motor.action == LEFT
    pl.cancel()
    assert motor.take() is None


# ---------------------------------------------------------------- Eq. (1)


def test_eq1_update_matches_a_hand_computed_success():
    """b = +1, μ = 0.9 on [(s0,a0), (s1,a1), (s0,a0)]: increments 0.81 + 1 and 0.9, then renormalise."""
    pairs = [(0, RIGHT), (1, DOWN), (0, RIGHT)]
    inc = eq1_increments(pairs, +1, 0.9)
    assert inc[0, RIGHT] == pytest.approx(0.9**2 + 0.9**0)
    assert inc[1, DOWN] == pytest.approx(0.9)
    new = eq1_update(uniform_table(), pairs, +1, mu=0.9, floor=0.01)
    z0 = 0.25 * 4 + 1.81
    np.testing.assert_allclose(new[0], [0.25 / z0, 0.25 / z0, 0.25 / z0, (0.25 + 1.81) / z0])
    z1 = 1 + 0.9
    np.testing.assert_allclose(new[1], [0.25 / z1, (0.25 + 0.9) / z1, 0.25 / z1, 0.25 / z1])
    np.testing.assert_allclose(new[2:], 0.25)  # rows the trace never visited stay as they were
    np.testing.assert_allclose(new.sum(axis=1), 1.0)


def test_eq1_update_matches_a_hand_computed_failure_with_the_floor():
    """b = −1: 0.25 − 0.9 clips at the floor 0.01; 0.25 − 0.81·… stays positive; renormalised."""
    pairs = [(3, UP), (3, LEFT), (7, DOWN)]  # m = 2: weights 0.81, 0.9, 1
    table = uniform_table()
    table[3] = [0.7, 0.1, 0.1, 0.1]
    new = eq1_update(table, pairs, -1, mu=0.9, floor=0.01)
    row3 = np.array([max(0.7 - 0.81, 0.01), 0.1, max(0.1 - 0.9, 0.01), 0.1])
    np.testing.assert_allclose(new[3], row3 / row3.sum())
    row7 = np.array([0.25, max(0.25 - 1.0, 0.01), 0.25, 0.25])
    np.testing.assert_allclose(new[7], row7 / row7.sum())
    assert (new > 0).all()
    with pytest.raises(ValueError):
        eq1_update(table, pairs, 0)


def test_table_planner_forgets_a_withdrawn_move():
    """A move cancelled before the world executed it is not part of the learning trace."""
    motor = Motor()
    table = np.zeros((N_CELLS, 4))
    table[:, DOWN] = 1.0
    pl = TablePlanner(table, motor, random.Random(0))
    pl.poll(grid_state(2, False))
    assert motor.take() == DOWN  # executed
    pl.poll(grid_state(6, False))
    pl.cancel()  # halted in the same tick: withdrawn
    assert pl.pairs == [(2, DOWN)]


def _one_hot(moves: dict[int, int]) -> np.ndarray:
    t = uniform_table()
    for s, a in moves.items():
        t[s] = 0.0
        t[s, a] = 1.0
    return t


def test_learner_splits_the_trace_into_cheese_and_home_phases():
    """A scripted run on the real tree: τ_C ends at the pickup, τ_H runs to home, both get b = +1."""
    runner = C2HRunner(MISSIONS / "c2h.toml")
    world = GridWorld(1.0, seed=0)
    rng = random.Random(0)
    learner = BTFeedbackLearner(world.motor, rng)
    c = {cell_index(3, k): RIGHT for k in (1, 2, 3)} | {cell_index(3, 4): DOWN}
    h = {CHEESE_CELL: UP} | {cell_index(3, k): LEFT for k in (2, 3, 4)}
    learner.cheese.set_table(_one_hot(c))
    learner.home.set_table(_one_hot(h))
    runner.bind(learner.cheese, learner.home)
    learner.new_episode()
    seq = bytearray()
    out = runner.episode(world, HOME_CELL, seq)
    assert out.success and out.cheese and not out.violation
    assert out.ticks == 9  # s31 s32 s33 s34 s44 | s34 s33 s32 s31
    assert learner.cheese.pairs == [(cell_index(3, 1), RIGHT), (cell_index(3, 2), RIGHT),
                                    (cell_index(3, 3), RIGHT), (cell_index(3, 4), DOWN)]
    assert learner.home.pairs == [(CHEESE_CELL, UP), (cell_index(3, 4), LEFT), (cell_index(3, 3), LEFT),
                                  (cell_index(3, 2), LEFT)]
    before_c, before_h = learner.cheese.table.copy(), learner.home.table.copy()
    learner.learn(out.cheese, out.success)
    np.testing.assert_allclose(learner.cheese.table, eq1_update(before_c, learner.cheese.pairs, +1))
    np.testing.assert_allclose(learner.home.table, eq1_update(before_h, learner.home.pairs, +1))


def test_learner_penalises_the_whole_trace_when_the_cheese_task_fails():
    """Into the fire before the cheese: the whole trace is τ_C with b = −1; p(a|s,H) is untouched."""
    runner = C2HRunner(MISSIONS / "c2h.toml")
    world = GridWorld(1.0, seed=0)
    learner = BTFeedbackLearner(world.motor, random.Random(0))
    learner.cheese.set_table(_one_hot({HOME_CELL: DOWN, S41: RIGHT}))
    runner.bind(learner.cheese, learner.home)
    learner.new_episode()
    out = runner.episode(world, HOME_CELL)
    assert not out.success and out.fire and not out.cheese
    assert out.ticks == 4  # s31, s41, s42 (fire: δF retries), s42 (fails)
    assert learner.cheese.pairs == [(HOME_CELL, DOWN), (S41, RIGHT)]
    assert learner.home.pairs == []
    before_c = learner.cheese.table.copy()
    learner.learn(out.cheese, out.success)
    np.testing.assert_allclose(learner.cheese.table, eq1_update(before_c, [(HOME_CELL, DOWN), (S41, RIGHT)], -1))
    np.testing.assert_allclose(learner.home.table, uniform_table())
    # 1 − μ^0 = 0 and the three zeros all clip at the floor: the row is uniform again.
    np.testing.assert_allclose(learner.cheese.table[S41], 0.25)

"""The mouse-and-cheese grid world: cell names, slip model, propositions, motor."""

from __future__ import annotations

import random
from collections import Counter

import numpy as np
import pytest

from sim.gridworld import (
    CELLS,
    CHEESE_CELL,
    DOWN,
    FIRE_CELL,
    HOME_CELL,
    LEFT,
    N_CELLS,
    PROPOSITIONS,
    RIGHT,
    STATES,
    UP,
    GridWorld,
    Motor,
    cell_index,
    cell_name,
    cell_of,
    parse_cell,
    transition_tensor,
)

from .conftest import MISSIONS


def _rc(i: int) -> tuple[int, int]:
    """1-based (row, col) of code index i, computed independently of the module."""
    return i // 4 + 1, i % 4 + 1


def _land(row: int, col: int, action: int) -> tuple[int, int]:
    """Where a move lands on the 4×4 grid, row 1 at the top (a wall bump stays)."""
    dr, dc = {UP: (-1, 0), DOWN: (1, 0), LEFT: (0, -1), RIGHT: (0, 1)}[action]
    r, c = row + dr, col + dc
    return (r, c) if 1 <= r <= 4 and 1 <= c <= 4 else (row, col)


def test_paper_cells_map_to_row_major_indices():
    """s_{j,k} (1-based) is index 4(j−1)+(k−1); cheese s44, fire s42, home s31."""
    assert cell_index(1, 1) == 0 and cell_index(1, 4) == 3 and cell_index(4, 4) == 15
    assert (CHEESE_CELL, FIRE_CELL, HOME_CELL) == (15, 13, 8)
    assert [cell_name(i) for i in range(N_CELLS)] == [f"s{r}{c}" for r in range(1, 5) for c in range(1, 5)]
    assert parse_cell("s42") == parse_cell("4,2") == parse_cell("s_4_2") == FIRE_CELL
    for bad in ("s05", "s50", "x", "s123"):
        with pytest.raises(ValueError):
            parse_cell(bad)


def test_vocabulary_matches_the_mission_file():
    """The world's propositions are exactly the vocabulary of missions/c2h.toml."""
    import bt_engine as bt

    m = bt.load_mission(str(MISSIONS / "c2h.toml"))
    assert set(m.vocabulary) == set(PROPOSITIONS)


@pytest.mark.parametrize("p_in", [0.0, 0.4, 0.45, 0.7, 0.95, 1.0])
def test_transition_rows_sum_to_one(p_in):
    """Every P(·|s, a) is a probability distribution."""
    P = transition_tensor(p_in)
    assert P.shape == (4, 16, 16)
    assert (P >= 0).all()
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)


@pytest.mark.parametrize("p_in", [0.4, 0.8])
def test_transitions_match_the_slip_model(p_in):
    """Intended move with p_in, each perpendicular with (1−p_in)/2, bumps stay put."""
    P = transition_tensor(p_in)
    side = (1 - p_in) / 2
    perp = {UP: (LEFT, RIGHT), DOWN: (LEFT, RIGHT), LEFT: (UP, DOWN), RIGHT: (UP, DOWN)}
    for s in range(N_CELLS):
        for a in range(4):
            want = np.zeros(N_CELLS)
            for act, p in ((a, p_in), (perp[a][0], side), (perp[a][1], side)):
                r, c = _land(*_rc(s), act)
                want[cell_index(r, c)] += p
            np.testing.assert_allclose(P[a, s], want, atol=1e-12, err_msg=f"{CELLS[s]} {a}")
    # Two hand-checked rows: interior s22 up, corner s11 up (up and left bump).
    assert P[UP, cell_index(2, 2), cell_index(1, 2)] == pytest.approx(p_in)
    assert P[UP, cell_index(2, 2), cell_index(2, 1)] == pytest.approx(side)
    assert P[UP, 0, 0] == pytest.approx(p_in + side)
    assert P[UP, 0, 1] == pytest.approx(side)


def test_sampled_steps_follow_the_tensor():
    """GridWorld.step draws its outcomes with the tensor's probabilities (seeded)."""
    p_in = 0.6
    w = GridWorld(p_in, seed=7)
    s = cell_index(2, 2)
    n = 20000
    counts = Counter()
    for _ in range(n):
        w.reset(s)
        counts[w.step(RIGHT).cell] += 1
    P = transition_tensor(p_in)[RIGHT, s]
    for s2, p in enumerate(P):
        if p:
            assert abs(counts[s2] / n - p) < 4 * (p * (1 - p) / n) ** 0.5 + 1e-9
        else:
            assert counts[s2] == 0


def test_states_have_one_cell_and_the_right_flags():
    """Exactly one cell proposition; Fire on s42, Home on s31, Cheese as given."""
    for st in STATES:
        assert sum(st[c] for c in CELLS) == 1
        assert cell_of(st) == st.cell
        assert cell_of(dict(st)) == st.cell  # a plain mapping works too
        assert st["Fire"] == (st.cell == FIRE_CELL)
        assert st["Home"] == (st.cell == HOME_CELL)
        assert set(st) == set(PROPOSITIONS)


def test_cheese_is_picked_up_and_kept():
    """Entering s44 sets Cheese, and it stays true after the mouse leaves."""
    w = GridWorld(1.0, seed=0)
    st = w.reset(cell_index(3, 4))
    assert not st["Cheese"]
    st = w.step(DOWN)
    assert st.cell == CHEESE_CELL and st["Cheese"]
    st = w.step(LEFT)
    assert st.cell == cell_index(4, 3) and st["Cheese"]
    assert w.reset(CHEESE_CELL)["Cheese"]  # starting on the cheese picks it up


def test_motor_commands_are_consumed_and_withdrawn():
    """A step executes the pending command once; a withdrawn command is never executed."""
    w = GridWorld(1.0, seed=0)
    w.reset(cell_index(2, 2))
    a, b = object(), object()
    w.motor.command(a, RIGHT)
    assert not w.motor.withdraw(b)  # only the owner can withdraw
    assert w.step().cell == cell_index(2, 3)
    assert w.step().cell == cell_index(2, 3)  # no command: stays
    w.motor.command(a, DOWN)
    assert w.motor.withdraw(a)
    assert w.step().cell == cell_index(2, 3)
    assert isinstance(w.motor, Motor)


def test_seeded_worlds_repeat():
    """The same seed gives the same run."""
    def run(seed):
        w = GridWorld(0.5, seed=seed)
        w.reset(0)
        rng = random.Random(1)
        return [w.step(rng.randrange(4)).cell for _ in range(200)]

    assert run("a") == run("a")
    assert run("a") != run("b")

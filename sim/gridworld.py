"""The mouse-and-cheese grid world of the paper's §6 (after Russell & Norvig's 4×3 world).

**Task Description.** A mouse moves on a 4×4 grid. Cell ``s_{j,k}`` is row ``j``, column
``k``, both 1-based as in the paper; row 1 is the top row, so *up* decreases the row and
*down* increases it (the layout is a convention of this module: the paper does not draw
the grid, and nothing in the dynamics depends on which way is up). The cheese lies at
``s_{4,4}``, the fire at ``s_{4,2}``, home is ``s_{3,1}``::

          col 1  col 2  col 3  col 4
    row 1  s11    s12    s13    s14
    row 2  s21    s22    s23    s24
    row 3  s31H   s32    s33    s34         H home
    row 4  s41    s42F   s43    s44C        F fire, C cheese

In code a cell is one integer ``i = 4·(j−1) + (k−1)`` (0…15, row-major), so ``s11`` is 0,
``s31`` (home) 8, ``s42`` (fire) 13 and ``s44`` (cheese) 15; :func:`cell_index` and
:func:`cell_name` convert. The paper's ``s_(3,0)`` (learning start) has a 0 index and so is
read with 0-based indices: row 3, column 0 → ``s41`` (see ``docs/mouse-cheese.md``).

**Dynamics.** Four actions: up, down, left, right (0…3). The intended move happens with
probability ``p_in``; otherwise the mouse moves at a right angle to it, each of the two
perpendicular directions with probability ``(1 − p_in)/2``. A move into a wall leaves the
mouse where it is. A step without a motor command (no action node running, or its goal
was cancelled during the tick) leaves the mouse where it is.

**Propositions.** One per cell (``s11`` … ``s44``, exactly one true), ``Cheese`` (the mouse
has the cheese: it is picked up automatically on entering ``s44`` and kept from then on),
``Fire`` (the mouse is on ``s42``) and ``Home`` (the mouse is on ``s31``) — the vocabulary
of ``missions/c2h.toml``.

**Randomizations.** Only the slips, drawn from the world's own ``random.Random`` (seeded):
the same seed gives the same run.

**Success Conditions.** None here: success is what the mission's behavior tree says.
"""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = [
    "ACTIONS",
    "CELLS",
    "CHEESE_CELL",
    "COLS",
    "DOWN",
    "FIRE_CELL",
    "GridState",
    "GridWorld",
    "HOME_CELL",
    "LEFT",
    "MOVE",
    "Motor",
    "N_ACTIONS",
    "N_CELLS",
    "PERPENDICULAR",
    "PROPOSITIONS",
    "RIGHT",
    "ROWS",
    "STATES",
    "UP",
    "cell_index",
    "cell_name",
    "cell_of",
    "grid_state",
    "move",
    "parse_cell",
    "render",
    "slip_outcomes",
    "transition_tensor",
]

ROWS = COLS = 4
N_CELLS = ROWS * COLS
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
ACTIONS = ("up", "down", "left", "right")
N_ACTIONS = len(ACTIONS)
_DELTA = ((-1, 0), (1, 0), (0, -1), (0, 1))  # (drow, dcol) per action
PERPENDICULAR = ((LEFT, RIGHT), (LEFT, RIGHT), (UP, DOWN), (UP, DOWN))
"""The two directions at a right angle to each action, in the order the slip draw uses."""


def cell_index(row: int, col: int) -> int:
    """The code index (0…15) of the paper's cell ``s_{row,col}`` (both 1-based)."""
    if not (1 <= row <= ROWS and 1 <= col <= COLS):
        raise ValueError(f"s{row}{col} is not a cell of the {ROWS}×{COLS} grid (rows and columns are 1…{ROWS})")
    return (row - 1) * COLS + (col - 1)


def cell_name(i: int) -> str:
    """The proposition name of cell ``i``: ``s`` + 1-based row + 1-based column."""
    return f"s{i // COLS + 1}{i % COLS + 1}"


CELLS: tuple[str, ...] = tuple(cell_name(i) for i in range(N_CELLS))
CHEESE_CELL = cell_index(4, 4)
FIRE_CELL = cell_index(4, 2)
HOME_CELL = cell_index(3, 1)
PROPOSITIONS: tuple[str, ...] = ("Cheese", "Fire", "Home", *CELLS)


def parse_cell(text: str) -> int:
    """A cell given as ``s44``, ``s_4_4`` or ``4,4`` (1-based) → its index; ValueError otherwise."""
    t = text.strip().lower().removeprefix("s").strip("_( )").replace("_", ",")
    parts = [p for p in t.replace(",", " ").split() if p] if "," in t or " " in t else list(t)
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise ValueError(f"not a cell: {text!r} (write s11 … s44, row then column, 1-based)")
    return cell_index(int(parts[0]), int(parts[1]))


def move(cell: int, action: int) -> int:
    """Where a deterministic move of ``action`` from ``cell`` ends (a wall bump stays put)."""
    r, c = divmod(cell, COLS)
    dr, dc = _DELTA[action]
    r2, c2 = r + dr, c + dc
    if 0 <= r2 < ROWS and 0 <= c2 < COLS:
        return r2 * COLS + c2
    return cell


MOVE: tuple[tuple[int, ...], ...] = tuple(tuple(move(s, a) for a in range(N_ACTIONS)) for s in range(N_CELLS))
"""``MOVE[cell][action]``: the cell a deterministic move ends in."""

_OUTCOMES: tuple[tuple[tuple[int, int, int], ...], ...] = tuple(
    tuple((MOVE[s][a], MOVE[s][PERPENDICULAR[a][0]], MOVE[s][PERPENDICULAR[a][1]]) for a in range(N_ACTIONS))
    for s in range(N_CELLS)
)


def slip_outcomes(cell: int, action: int) -> tuple[int, int, int]:
    """(intended, first perpendicular, second perpendicular) landing cells."""
    return _OUTCOMES[cell][action]


def _one_hot_outcomes() -> np.ndarray:
    E = np.zeros((3, N_ACTIONS, N_CELLS, N_CELLS))
    for s, per_action in enumerate(_OUTCOMES):
        for a, outs in enumerate(per_action):
            for k, s2 in enumerate(outs):
                E[k, a, s, s2] = 1.0
    return E


_E_INTENDED, _E_PERP1, _E_PERP2 = _one_hot_outcomes()
_E_SIDE = _E_PERP1 + _E_PERP2


def transition_tensor(p_in: float) -> np.ndarray:
    """``P[a, s, s']``: probability that action ``a`` in cell ``s`` lands in ``s'`` (4×16×16).

    Each row sums to one; when two outcomes land on the same cell (a bump), their
    probabilities add up.
    """
    _check_p_in(p_in)
    return p_in * _E_INTENDED + ((1.0 - p_in) / 2.0) * _E_SIDE


def _check_p_in(p_in: float) -> None:
    if not 0.0 <= p_in <= 1.0:
        raise ValueError(f"p_in must be a probability in [0, 1], got {p_in}")


class GridState(dict):
    """A state vector: proposition → bool, plus the mouse's ``cell`` and ``cheese`` as
    attributes so that planners need not search for the one true cell proposition.

    The instances in :data:`STATES` are shared by every world: treat them as read-only.
    """

    __slots__ = ("cell", "cheese", "index")

    def __init__(self, cell: int, cheese: bool) -> None:
        super().__init__({p: False for p in PROPOSITIONS})
        self[CELLS[cell]] = True
        self["Cheese"] = bool(cheese)
        self["Fire"] = cell == FIRE_CELL
        self["Home"] = cell == HOME_CELL
        self.cell = cell
        self.cheese = bool(cheese)
        self.index = cell + N_CELLS * int(bool(cheese))


STATES: tuple[GridState, ...] = tuple(GridState(i % N_CELLS, i >= N_CELLS) for i in range(2 * N_CELLS))
"""Every state the world can be in: ``STATES[cell + 16·cheese]``."""


def grid_state(cell: int, cheese: bool) -> GridState:
    """The shared state for the mouse on ``cell`` with or without the cheese."""
    return STATES[cell + N_CELLS * int(bool(cheese))]


def cell_of(state: Mapping[str, bool]) -> int:
    """The mouse's cell in ``state`` (any mapping with one true cell proposition)."""
    cell = getattr(state, "cell", None)
    if cell is not None:
        return cell
    for i, name in enumerate(CELLS):
        if state.get(name, False):
            return i
    raise ValueError("the state has no true cell proposition (s11 … s44)")


class Motor:
    """The mouse's motor: a planner sets the intended direction during its poll; the
    world consumes it at the next step. Clearing by its owner (a cancelled goal)
    withdraws a command that has not been executed."""

    __slots__ = ("owner", "action")

    def __init__(self) -> None:
        self.owner: object = None
        self.action: int | None = None

    def command(self, owner: object, action: int) -> None:
        """Ask for ``action`` on behalf of ``owner`` (replaces an earlier command)."""
        self.owner = owner
        self.action = action

    def withdraw(self, owner: object) -> bool:
        """Drop ``owner``'s pending command; True when there was one."""
        if self.owner is owner and self.action is not None:
            self.owner = None
            self.action = None
            return True
        return False

    def take(self) -> int | None:
        """The pending command, cleared (None when there is none)."""
        a = self.action
        self.owner = None
        self.action = None
        return a


class GridWorld:
    """The mouse's world: position, cheese, the slip model and the motor."""

    __slots__ = ("p_in", "rng", "cell", "cheese", "motor", "_side")

    def __init__(self, p_in: float, seed: int | str | None = None, start: int = HOME_CELL,
                 rng: random.Random | None = None) -> None:
        _check_p_in(p_in)
        self.p_in = float(p_in)
        self._side = self.p_in + (1.0 - self.p_in) / 2.0
        self.rng = rng if rng is not None else random.Random(seed)
        self.motor = Motor()
        self.cell = start
        self.cheese = start == CHEESE_CELL

    def reset(self, start: int) -> GridState:
        """Put the mouse on ``start`` (picking up the cheese if it starts on it)."""
        if not 0 <= start < N_CELLS:
            raise ValueError(f"no cell {start}")
        self.cell = start
        self.cheese = start == CHEESE_CELL
        self.motor.take()
        return self.state

    @property
    def state(self) -> GridState:
        """The current state vector (a shared, read-only :class:`GridState`)."""
        return STATES[self.cell + N_CELLS if self.cheese else self.cell]

    def step(self, action: int | None = None) -> GridState:
        """Advance one tick: execute ``action``, or the motor's pending command when
        ``action`` is None (no command: stay put). Returns the new state."""
        if action is None:
            action = self.motor.take()
            if action is None:
                return self.state
        u = self.rng.random()
        o = _OUTCOMES[self.cell][action]
        self.cell = o[0] if u < self.p_in else o[1] if u < self._side else o[2]
        if self.cell == CHEESE_CELL:
            self.cheese = True
        return self.state

    def __repr__(self) -> str:
        return f"<GridWorld p_in={self.p_in} mouse at {CELLS[self.cell]}{' with cheese' if self.cheese else ''}>"


def render(cells: Sequence[str] | None = None, cell: int | None = None) -> str:
    """The grid as text (``H`` home, ``F`` fire, ``C`` cheese, ``M`` the mouse), or ``cells``
    (16 short labels, e.g. policy arrows) laid out row by row."""
    labels = list(cells) if cells is not None else [
        "H" if i == HOME_CELL else "F" if i == FIRE_CELL else "C" if i == CHEESE_CELL else "." for i in range(N_CELLS)
    ]
    if cell is not None:
        labels[cell] = "M"
    w = max(len(x) for x in labels)
    return "\n".join(" ".join(labels[r * COLS + c].center(w) for c in range(COLS)) for r in range(ROWS))

"""Disturbances of the key-door scene — the paper's person "removing or moving blocks".

A disturbance is ``STAGE:KIND``:

- STAGE is ``key``, ``door`` or ``prize`` (fires ``delay`` ticks after that task's action
  first runs, i.e. while the robot is busy with it; ``delay`` None draws it uniformly over
  the action's first :data:`STAGE_TICKS` ticks from the seed) or ``@N`` (fires at tick N);
  a ``snatch`` counts its ``delay`` in the ticks the gripper holds a block instead (drawn
  over the :data:`HOLD_TICKS` of a skill's hold): a person can only snatch from the hand;
- KIND is one of
  - ``move-key``, ``move-door``, ``move-prize``: the block is put upright, with a seeded yaw,
    at a free spot of the active region (see :func:`landing_spot`; a key on the door moved
    away from under it drops where it was… the door alone moves);
  - ``move-stack``: key and door moved together, the key set centred on the door;
  - ``snatch``: the block the gripper holds (or is closing on) is taken out of the hand and
    set down at a free spot of the active region, on the ``delay``-th tick the gripper holds
    a block while the stage's action runs (until then it waits; a key on the door falls);
  - ``knock-key``: the key is knocked off the door onto the table beside it, at a seeded
    angle;
  - ``remove-key``, ``remove-door``, ``remove-prize``: the block is taken away for good.

Every disturbance fires once and is seeded, and the same disturbance is the same in every
mode: where a moved or snatched block lands, its yaw and a knock's angle depend only on the
seed, the block(s) it moves and the scene's *initial* layout (the poses the episode was reset
to, ``env.initial_poses``), never on where the blocks are at the moment it fires. (What is
moved still depends on the moment: a snatch takes the block in the hand, a knock puts the
key beside the door where the door is then.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .layout import ACTIVE, BLOCKS

__all__ = ["CLEAR", "EDGE", "KINDS", "MIN_MOVE", "HOLD_TICKS", "NOTHING_HELD", "STAGES", "STAGE_TICKS", "Disturbance",
           "knock_angle", "landing_spot", "landing_yaw", "parse_disturbance"]

STAGES = {"key": "Action_KeyStacked", "door": "Action_KeyDoorPassive", "prize": "Action_PrizePassive"}
MIN_MOVE = 0.08  # m: a moved block lands at least this far from where it started (its initial spot)
NOTHING_HELD = "nothing in the gripper to snatch yet"  # what the sim answers a snatch that must wait


def as_sim_step(text: str) -> tuple[str, bool]:
    """A disturbance's line as the sim says it (``tick <its step>: what it did``) written with
    the sim step named as such, ``(sim step S) what it did``, and whether it had that form."""
    head, sep, rest = text.partition(": ")
    if sep and head.startswith("tick "):
        return f"(sim step {head[5:]}) {rest}", True
    return text, False
STAGE_TICKS = 40  # ticks a stage's action takes, about (a skill is ~45 ticks undisturbed): the window of a drawn moment
# Ticks the gripper holds the block in each skill, undisturbed (20 in StackKey, MoveKeyDoorPassive and
# MovePrizePassive alike: seeds 1-8, one process): the window of a snatch's drawn moment.
HOLD_TICKS = 20
KINDS = ("move-key", "move-door", "move-prize", "move-stack", "snatch", "knock-key", "remove-key", "remove-door",
         "remove-prize")


@dataclass(slots=True)
class Disturbance:
    """One disturbance and whether it has fired."""

    stage: str
    kind: str
    delay: int = 2
    seed: int = 0
    fired_at: int | None = None
    started_at: int | None = None
    held_ticks: int = 0  # a snatch: ticks it has seen the gripper hold a block

    @property
    def label(self) -> str:
        return f"{self.stage}:{self.kind}"

    def due(self, tick: int, running_actions: set[str]) -> bool:
        """Should it fire at ``tick``, given the actions running now?"""
        if self.fired_at is not None:
            return False
        if self.stage.startswith("@"):
            return tick >= int(self.stage[1:])
        running = STAGES[self.stage] in running_actions
        if self.started_at is None and running:
            self.started_at = tick
        if self.kind == "snatch":  # a person snatches from the hand while the stage's action works
            return running and self.started_at is not None  # its moment is counted in the hold: apply
        return self.started_at is not None and tick >= self.started_at + self.delay

    def apply(self, env, tick: int) -> str | None:
        """Do it to the scene; a line saying what happened. A ``snatch`` counts the calls at which
        the gripper holds a block and fires at the ``delay``-th; before that it does nothing and
        returns None (it stays due: call it once per tick while it is due)."""
        self.fired_at = tick
        poses = env.block_poses()
        start = _initial_poses(env, poses)
        verb, _, block = self.kind.partition("-")
        if verb == "remove":
            env.remove_block(block)
            return f"tick {tick}: removed the {block}"
        if verb == "knock":
            d = poses["door"]
            ang, yaw = knock_angle(self.seed, start)
            r = BLOCKS["door"].half[0] + BLOCKS["key"].half[0] + 0.03
            env.set_block("key", float(d[0] + r * np.cos(ang)), float(d[1] + r * np.sin(ang)), yaw)
            return f"tick {tick}: knocked the key off the door"
        if verb == "snatch":
            held = env.held_block()
            self.held_ticks += held is not None
            if held is None or self.held_ticks < self.delay:
                self.fired_at = None
                return None
            x, y = landing_spot(self.seed, start, [held])
            env.set_block(held, x, y, landing_yaw(self.seed, held))
            return f"tick {tick}: snatched the {held} from the gripper, set it down at ({x:.2f}, {y:.2f})"
        moved = ["key", "door"] if block == "stack" else [block]
        x, y = landing_spot(self.seed, start, moved)
        yaw = landing_yaw(self.seed, block)
        if block == "stack":
            env.set_block("door", x, y, yaw)
            env.set_block("key", x, y, yaw, z=float(2 * env.half["door"][2] + env.half["key"][2] + 0.001))
            return f"tick {tick}: moved key and door together to ({x:.2f}, {y:.2f})"
        # Moving the door slides it out from under a key on it: the key drops where it was.
        env.set_block(block, x, y, yaw)
        return f"tick {tick}: moved the {block} to ({x:.2f}, {y:.2f})"


CLEAR = 0.11  # m: a landing spot's distance from the other blocks' initial spots (centre to centre)
EDGE = 0.05  # m: a landing spot's distance from the active region's edges
DRAWS = 4000  # candidate spots drawn per landing spot
_GRID = np.stack(np.meshgrid(np.arange(ACTIVE.x0 + EDGE, ACTIVE.x1 - EDGE + 1e-9, 0.001),
                             np.arange(ACTIVE.y0 + EDGE, ACTIVE.y1 - EDGE + 1e-9, 0.001)), -1).reshape(-1, 2)
_SPOT, _YAW, _KNOCK = 1, 2, 3  # the random streams of one seed


def _rng(seed: int, stream: int, *names: str) -> np.random.Generator:
    """A generator of its own for each (seed, what is drawn, which block): one draw never
    shifts another."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, 7919, stream, *(list(BLOCKS).index(n) for n in names)])


def _initial_poses(env, poses: dict) -> dict:
    """The poses ``env`` was reset to (``env.initial_poses``); an env without them (not a
    FetchKeyDoorEnv) gives its current ones."""
    start = getattr(env, "initial_poses", None)
    return start if start else poses


def landing_spot(seed: int, initial: dict, moved: list[str]) -> tuple[float, float]:
    """Where a disturbance puts the block(s) ``moved`` (their centre; for the stack, the door's):
    a function of ``seed``, ``moved`` and the initial layout ``initial`` (name → pose, x and y
    first) only.

    Of :data:`DRAWS` spots drawn with the seed, uniformly from the active region ≥ :data:`EDGE`
    inside its edges, and after them the points of a 1 mm grid over the same square (in a
    fixed order), the first that is

    1. more than :data:`CLEAR` from *every* block's initial spot, the moved block's own
       included (so also ≥ MIN_MOVE from where it started), else
    2. ≥ :data:`MIN_MOVE` from the moved block's initial spot and more than CLEAR from the
       other blocks' initial spots (the rule before it, now on the initial layout), else
    3. the one with the most slack in rule 2.

    On the layouts of ``sample_placements`` for seeds 0–1999 (× key, door, prize, stack) rule 1
    served 99 % (79 of 8000 went to rule 2), rule 3 never.

    Why the initial spots, all three of them: in the active region a block is only ever at rest
    at a block's initial spot — the key is stacked on the door where the door started, a carry
    stopped on its way puts the object back where it was picked, and a key on a door moved
    away from under it stays at the door's initial spot — or at the one spot a disturbance
    set it down at; the robot puts down nothing else there (the goal spots are in the passive
    region, more than EDGE + the 5.5 cm gap away). So a rule-1 spot is clear, centre to centre by
    more than CLEAR, of every block at rest and of every spot the robot will grasp or stack at,
    whatever happened before the disturbance fires (one disturbance per run). Not guaranteed:
    clearance from a block in the hand mid-carry (it is carried at the skills' HOVER of 18 cm,
    above any block on the table), nor from a block the robot has already put down somewhere
    else after an earlier disturbance.
    """
    xy0 = {n: np.array(p[:2], dtype=float) for n, p in initial.items()}
    rng = _rng(seed, _SPOT, *moved)
    draws = np.c_[rng.uniform(ACTIVE.x0 + EDGE, ACTIVE.x1 - EDGE, DRAWS),
                  rng.uniform(ACTIVE.y0 + EDGE, ACTIVE.y1 - EDGE, DRAWS)]
    slack = []
    for rule in (1, 2):
        for pts in (draws, _GRID):
            dist = {n: np.hypot(*(pts - p).T) for n, p in xy0.items()}
            others = [d for n, d in dist.items() if n not in moved]
            near = np.min(others, axis=0) if others else np.full(len(pts), np.inf)
            if rule == 1:
                ok = np.min(list(dist.values()), axis=0) > CLEAR
            else:
                slack.append(np.minimum(dist[moved[-1]] - MIN_MOVE, near - CLEAR))
                ok = (dist[moved[-1]] >= MIN_MOVE) & (near > CLEAR)
            if ok.any():
                i = int(np.argmax(ok))
                return float(pts[i, 0]), float(pts[i, 1])
    pts, slack = np.r_[draws, _GRID], np.r_[slack[0], slack[1]]
    i = int(np.argmax(slack))
    return float(pts[i, 0]), float(pts[i, 1])


def landing_yaw(seed: int, block: str) -> float:
    """The yaw (rad) a moved or snatched ``block`` (``stack``: the door, and the key on it) is set
    down with, in −0.6 … 0.6: from the seed and the block only."""
    return float(_rng(seed, _YAW, *(["key", "door"] if block == "stack" else [block])).uniform(-0.6, 0.6))


def knock_angle(seed: int, initial: dict) -> tuple[float, float]:
    """(direction, yaw) of a knock: the direction (rad, world frame) the key is knocked off the
    door in and the key's yaw on the table (−0.5 … 0.5). The direction: of 64 seeded
    angles, the first that puts the key, beside the door's initial spot, inside the active
    region (≥ the key's half size inside its edges) and more than CLEAR from the prize's
    initial spot; the first angle if none does. A function of the seed and the initial layout
    only."""
    rng = _rng(seed, _KNOCK)
    angs, yaw = rng.uniform(0, 2 * np.pi, 64), float(rng.uniform(-0.5, 0.5))
    r = BLOCKS["door"].half[0] + BLOCKS["key"].half[0] + 0.03
    d = np.array(initial["door"][:2], dtype=float)
    pts = d + r * np.c_[np.cos(angs), np.sin(angs)]
    m = BLOCKS["key"].half[0]
    ok = ((pts[:, 0] >= ACTIVE.x0 + m) & (pts[:, 0] <= ACTIVE.x1 - m) & (pts[:, 1] >= ACTIVE.y0 + m)
          & (pts[:, 1] <= ACTIVE.y1 - m))
    if "prize" in initial:
        ok &= np.hypot(*(pts - np.array(initial["prize"][:2], dtype=float)).T) > CLEAR
    return float(angs[int(np.argmax(ok))]) if ok.any() else float(angs[0]), yaw


def parse_disturbance(text: str, seed: int = 0, delay: int | None = 2) -> Disturbance:
    """``STAGE:KIND`` → Disturbance; ValueError with the choices when it is not one.
    ``delay`` None: drawn uniformly with ``seed`` from 1 … STAGE_TICKS − 1 ticks (a snatch:
    from 1 … HOLD_TICKS ticks of the hold)."""
    stage, _, kind = text.partition(":")
    if not kind or kind not in KINDS or not (stage in STAGES or (stage.startswith("@") and stage[1:].isdigit())):
        raise ValueError(
            f"bad disturbance {text!r}: write STAGE:KIND with STAGE one of {', '.join(STAGES)} or @TICK "
            f"and KIND one of {', '.join(KINDS)}"
        )
    if delay is None:
        top = HOLD_TICKS + 1 if kind == "snatch" else STAGE_TICKS
        delay = int(np.random.default_rng([seed, 0xD15]).integers(1, top))
    return Disturbance(stage, kind, delay=delay, seed=seed)

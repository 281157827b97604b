"""The differential harness of tests/test_btcpp.py: ltlfbt's tree and its BehaviorTree.CPP
export (loaded with ``behaviortreepy``, BT.CPP 4.8.2) ticked side by side on the same
random states.

Each episode draws a world (:class:`DiffWorld`), ticks ltlfbt's tree on its state, writes
the same propositions to the BT.CPP blackboard and ticks the BT.CPP tree, and compares the
root statuses, every node's status that the export keeps on the blackboard (``_s<id>``) —
and which actions are running: ltlfbt's planners against the BT.CPP action nodes between
``onStart`` and ``onHalted``. The world then moves on (running actions make
their postconditions true now and then), so both trees always see the same states.
"""

from __future__ import annotations

import itertools
import random
from dataclasses import dataclass

import behaviortreepy as btpy

import bt_engine as bt
from bt_engine.compiler import compile_condition
from bt_engine.export.btcpp import STATUS_CODES, BtcppExport, to_btcpp
from bt_engine.formula import atoms
from bt_engine.fuzz import World
from bt_engine.grammar import iter_tasks
from bt_engine.guard import MonitorDecorator, MonitorMode
from bt_engine.mission import Mission
from bt_engine.planning import Feedback, Goal, PlannerRegistry
from bt_engine.status import Status
from bt_engine.tree import BehaviorTree

IDLE = Status.IDLE

__all__ = ["DiffWorld", "Mismatch", "Outcome", "load", "ltlfbt_episode", "replay", "run_episode"]


class DiffWorld(World):
    """A fuzz world with two temperaments, so that episodes both end early and run long.

    *calm* (60 %): postcondition atoms start false and change only by actions and
    disturbances; the other atoms mostly keep values under which every task's global and
    holding constraints hold (one such assignment, drawn at random) — tasks get done, and δF retries, T_TaskMax and the mission time
    limit are reached. *noisy* (the rest, or every world with ``noisy``): every atom has a
    random bias and flip rate — where a δMonitor finds the traces its subtree's shape lets by.
    """

    def __init__(self, mission: Mission, rng: random.Random, disturb: float = 0.02, noisy: bool = False) -> None:
        World.__init__(self, mission, rng, disturb)
        tasks = list(iter_tasks(mission.expr))
        posts = set().union(*(atoms(t.postcondition) for t in tasks))
        calm = rng.random() < 0.6 and not noisy
        good = _good_assignment(tasks, posts, rng) if calm else None
        if good is not None:
            self.bias = {p: 0.0 if p in posts else (0.97 if good.get(p, True) else 0.03) for p in self.props}
            self.flip = {p: 0.0 if p in posts else rng.choice((0.0, 0.01, 0.03)) for p in self.props}
        else:
            self.bias = {p: rng.choice((0.0, 0.3, 0.8, 0.95, 1.0)) for p in self.props}
            self.flip = {p: rng.choice((0.0, 0.01, 0.05, 0.3)) for p in self.props}
        self.state = {p: rng.random() < self.bias[p] for p in self.props}
        self.effect = {a: rng.choice((0.005, 0.03, 0.1, 0.5)) for a in self.effect}

    def flipped(self, p: str) -> bool:
        """A flip redraws the atom from its bias (World.step does the rest: actions, disturbances)."""
        return self.rng.random() < self.bias[p]


def _good_assignment(tasks: list, posts: set[str], rng: random.Random) -> dict[str, bool] | None:
    """A random assignment of the non-postcondition atoms under which every task's global and
    holding constraints hold; None when there is none (or too many atoms to try)."""
    fs = [f for t in tasks for f in (t.global_post, t.global_action, t.holding)]
    names = sorted(set().union(*(atoms(f) for f in fs)) - posts)
    if len(names) > 12:
        return None
    fns = [compile_condition(f) for f in fs]
    ok = []
    for bits in itertools.product((False, True), repeat=len(names)):
        a = dict(zip(names, bits))
        s = {**a, **{p: False for p in posts}}
        if all(fn(s) for fn in fns):
            ok.append(a)
    return rng.choice(ok) if ok else None


class _Planner:
    """ltlfbt's side of an action: running in the world from start to cancel; never fails
    (a BT.CPP action's own status is not read, see docs/btcpp.md)."""

    def __init__(self, world: World, action: str) -> None:
        self.world, self.action = world, action

    def start(self, goal: Goal, state: dict) -> None:
        self.world.active.add(self.action)

    def poll(self, state: dict) -> Feedback:
        return Feedback.RUNNING

    def cancel(self) -> None:
        self.world.active.discard(self.action)


@dataclass(slots=True)
class Mismatch:
    """Where the two trees first disagreed."""

    seed: int
    tick: int
    what: str


def load(export: BtcppExport, active: set[str] | None = None) -> tuple[object, object]:
    """The BT.CPP tree of ``export`` (every proposition false) and its blackboard; each action
    is a stateful node that stays RUNNING and keeps its name in ``active`` while running."""
    factory = btpy.BehaviorTreeFactory()
    run = active if active is not None else set()

    def on_start(node) -> object:
        run.add(node.name())
        return btpy.NodeStatus.RUNNING

    for name in export.actions:
        factory.register_simple_stateful_action(name, on_start, lambda node: btpy.NodeStatus.RUNNING,
                                                lambda node: run.discard(node.name()))
    board = btpy.Blackboard.create()
    for p in export.propositions:
        board.set_bool(p, False)
    return factory.create_tree_from_text(export.xml, board), board


@dataclass(slots=True)
class Outcome:
    """One lockstep episode: ltlfbt's final status, the ticks, the first mismatch (None:
    none), the re-openings the ``recover`` construction made, and the ticks on which a
    δMonitor overrode its subtree's status (SUCCESS held back, or RUNNING turned FAILURE)."""

    status: Status
    ticks: int
    mismatch: Mismatch | None
    reopenings: int = 0
    overrides: int = 0


def run_episode(mission: Mission, construction: str, seed: int, export: BtcppExport | None = None,
                monitor: MonitorMode = "auto", disturb: float = 0.02, noisy: bool = False) -> Outcome:
    """One lockstep episode of ``mission`` compiled with ``construction`` and ``monitor``, in
    the world of ``seed`` (:class:`DiffWorld`); the export of that tree unless ``export`` is given."""
    world = DiffWorld(mission, random.Random(seed), disturb, noisy)
    tree = bt.compile_mission(mission, construction, monitor)  # type: ignore[arg-type]
    export = export or to_btcpp(tree)
    reg = PlannerRegistry()
    reg.register("*", lambda a: _Planner(world, a))
    tree.bind(reg)
    mon = tree.root.children[0] if isinstance(tree.root.children[0], MonitorDecorator) else None
    active: set[str] = set()
    cpp, board = load(export, active)
    props = export.propositions
    out = Outcome(Status.RUNNING, 0, None)
    for k in range(mission.time_limit + 2):
        s = dict(world.state)
        for p in props:
            board.set_bool(p, bool(s.get(p, False)))  # type: ignore[attr-defined]
        st = out.status = tree.tick(s)
        out.ticks = k + 1
        out.reopenings = len(tree.recovery) if tree.recovery is not None else 0
        out.overrides += mon is not None and mon.status is not IDLE and mon.status is not mon.children[0].status
        got = cpp.tick_once().name  # type: ignore[attr-defined]
        if got != st.value:
            out.mismatch = Mismatch(seed, k, f"root: ltlfbt {st.value}, BT.CPP {got}")
        elif (node := _first_other_status(tree, export, board)) is not None:
            out.mismatch = Mismatch(seed, k, node)
        elif active != world.active:
            out.mismatch = Mismatch(seed, k, f"running actions: ltlfbt {sorted(world.active)}, BT.CPP {sorted(active)}")
        elif st is not Status.RUNNING:  # once more: both stay where they halted
            again = cpp.tick_once().name  # type: ignore[attr-defined]
            if again != st.value or active:
                out.mismatch = Mismatch(seed, k + 1, f"after the end: BT.CPP {again}, running {sorted(active)}")
        if out.mismatch is not None or st is not Status.RUNNING:
            return out
        world.step()
    return out


def _first_other_status(tree: BehaviorTree, export: BtcppExport, board: object) -> str | None:
    """The first node whose status the export's blackboard keeps differently from ltlfbt's
    (every node that keeps one: the whole tree agrees after each tick, not only its root)."""
    for n in tree.nodes:
        var = export.status_vars.get(n.id)
        if var is not None:
            want = STATUS_CODES[n.status.value]
            got = int(board.get_double(var))  # type: ignore[attr-defined]
            if got != want:
                return f"node {n.id} ({n.kind} {n.name!r}): ltlfbt {n.status.value}, BT.CPP {var} = {got}"
    return None


def replay(tree: BehaviorTree, states: list[dict[str, bool]], export: BtcppExport | None = None) -> Outcome:
    """Tick ``tree`` (actions passive: no planners) and its export side by side on ``states``;
    compares the root status and which actions run (ltlfbt: the α that are RUNNING)."""
    export = export or to_btcpp(tree)
    mon = tree.root.children[0] if isinstance(tree.root.children[0], MonitorDecorator) else None
    active: set[str] = set()
    cpp, board = load(export, active)
    out = Outcome(Status.RUNNING, 0, None)
    for k, s in enumerate(states):
        for p in export.propositions:
            board.set_bool(p, bool(s.get(p, False)))  # type: ignore[attr-defined]
        st = out.status = tree.tick(s)
        out.ticks = k + 1
        out.overrides += mon is not None and mon.status is not IDLE and mon.status is not mon.children[0].status
        running = {a.name for a in tree.actions if a.status is Status.RUNNING} if st is Status.RUNNING else set()
        got = cpp.tick_once().name  # type: ignore[attr-defined]
        if got != st.value or active != running:
            out.mismatch = Mismatch(-1, k, f"ltlfbt {st.value} running {sorted(running)}, BT.CPP {got} running {sorted(active)}")
        elif (node := _first_other_status(tree, export, board)) is not None:
            out.mismatch = Mismatch(-1, k, node)
        if out.mismatch is not None or st is not Status.RUNNING:
            return out
    return out


def ltlfbt_episode(mission: Mission, construction: str, seed: int, monitor: MonitorMode = "auto",
                   disturb: float = 0.02) -> tuple[list[dict], list[str], list[set[str]]]:
    """ltlfbt alone on the world of ``seed`` (as :func:`run_episode` draws it): the states,
    the root status after each tick, and the running actions after each tick."""
    world = DiffWorld(mission, random.Random(seed), disturb)
    tree = bt.compile_mission(mission, construction, monitor)  # type: ignore[arg-type]
    reg = PlannerRegistry()
    reg.register("*", lambda a: _Planner(world, a))
    tree.bind(reg)
    states: list[dict] = []
    statuses: list[str] = []
    actives: list[set[str]] = []
    for _ in range(mission.time_limit + 2):
        states.append(dict(world.state))
        statuses.append(tree.tick(states[-1]).value)
        actives.append(set(world.active))
        if tree.done:
            break
        world.step()
    return states, statuses, actives

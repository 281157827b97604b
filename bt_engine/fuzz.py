"""The soundness fuzzer: random abstract worlds drive a compiled tree until it halts, and
every trace is checked against the mission formula with :func:`holds` — in both directions.

A world holds the mission's propositions. Each tick, after the tree has ticked on the
current state, it changes in one of three ways (``world``):

``random`` (default)
    every proposition flips with its own probability (0 to 0.3); each running action
    makes its postcondition true with its own probability; a disturbance may undo the
    postcondition of some task; planners fail now and then;
``fair``
    every proposition is a fair coin at every tick, whatever the tree does (the authors'
    experiments drive their trees this way);
``slow``
    a slowly changing world: every proposition flips with probability 0.03, running actions
    make their postconditions true with probability 0.3, a disturbance every ~100 ticks.

Random missions come straight from the productions M1–M8 with random propositional
conditions; with ``links`` some preconditions and task constraints also need the
postcondition of a task ordered before them, which is what the ``recover`` construction
acts on. A *violation* is a trace on which the root returned SUCCESS but the formula
does not hold (there must be none); :func:`shrink` minimises one by replaying the tree.
The other direction is a measure, not a bug: a *failure on a satisfying trace* is a run
the tree gave up (FAILURE) although the trace so far satisfies the formula —
``FuzzReport.failures_satisfied`` counts them, :func:`direction_table` tabulates them.
"""

from __future__ import annotations

import functools
import itertools
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from .compiler import Construction, compile_condition, compile_mission
from .errors import MissionGrammarError
from .guard import MonitorMode
from .formula import And, Atom, Const, Finally, Formula, Globally, Not, Or, Until, atoms
from .grammar import MAnd, MFinally, MissionExpr, MOr, MTask, MUntil, Task, iter_tasks, recognise_mission
from .mission import Mission
from .planning import Feedback, Goal, PlannerRegistry
from .semantics import holds
from .status import Status
from .tree import BehaviorTree

__all__ = ["WORLDS", "Episode", "FuzzReport", "World", "WorldKind", "direction_table", "fuzz", "fuzz_random",
           "link_tasks", "random_mission", "replay", "shrink"]

WorldKind = Literal["random", "fair", "slow"]
WORLDS: tuple[str, ...] = ("random", "fair", "slow")


@functools.lru_cache(maxsize=4096)
def _assignments(f: Formula, want: bool) -> list[dict[str, bool]]:
    """The assignments of ``f``'s atoms (up to 10 of them) that make it ``want``; cached, as
    every episode's world needs them (callers never modify them)."""
    names = sorted(atoms(f))
    fn = compile_condition(f)
    out = []
    for bits in itertools.product((False, True), repeat=min(len(names), 10)):
        a = dict(zip(names, bits))
        if bool(fn(a)) == want:
            out.append(a)
    return out


@functools.lru_cache(maxsize=1024)
def _propositions(f: Formula, actions: tuple[str, ...]) -> list[str]:
    """:attr:`Mission.propositions` (cached: every episode's world reads it)."""
    return sorted(atoms(f) - set(actions))


@functools.lru_cache(maxsize=1024)
def _tasks_by_action(expr: MissionExpr) -> dict[str, Task]:
    """Action → its task (the last one naming it), cached: every episode's world reads it."""
    return {t.action: t for t in iter_tasks(expr)}


@dataclass(frozen=True, slots=True)
class _Facts:
    """What every world of one mission shares: its propositions, its actions, and per action
    the assignments that make its postcondition true and false (:func:`_facts`)."""

    props: list[str]
    actions: tuple[str, ...]
    make_true: dict[str, list[dict[str, bool]]]
    make_false: dict[str, list[dict[str, bool]]]


def _facts(mission: Mission) -> _Facts:
    tasks = _tasks_by_action(mission.expr)
    return _Facts(_propositions(mission.formula, tuple(tasks)), tuple(tasks),
                  {a: _assignments(t.postcondition, True) for a, t in tasks.items()},
                  {a: _assignments(t.postcondition, False) for a, t in tasks.items()})


class World:
    """A random abstract world for one mission (``kind``: see the module docstring).
    ``facts`` (:func:`_facts` of the mission) saves working them out again for each episode."""

    def __init__(self, mission: Mission, rng: random.Random, disturb: float = 0.05, kind: WorldKind = "random",
                 facts: _Facts | None = None) -> None:
        if kind not in WORLDS:
            raise ValueError(f"unknown world {kind!r}; use one of {', '.join(WORLDS)}")
        fx = facts if facts is not None else _facts(mission)
        self.rng = rng
        self.kind = kind
        self.props = fx.props
        self.flip = {p: rng.choice((0.0, 0.0, 0.02, 0.05, 0.15, 0.3)) if kind == "random" else 0.03 for p in self.props}
        self.state: dict[str, bool] = {p: rng.random() < 0.5 for p in self.props}
        self.active: set[str] = set()
        tasks = fx.actions
        self.effect = {a: rng.choice((0.05, 0.15, 0.4, 0.8)) if kind == "random" else 0.3 for a in tasks}
        self.make_true = fx.make_true
        self.make_false = fx.make_false
        self.fail = {a: rng.choice((0.0, 0.0, 0.01)) if kind == "random" else 0.0 for a in tasks}
        self.disturb = disturb if kind == "random" else 0.01 if kind == "slow" else 0.0

    def step(self) -> None:
        """Advance one tick: flips, action effects, maybe a disturbance (fair: coins only)."""
        rng, st = self.rng, self.state
        if self.kind == "fair":
            for p in self.props:
                st[p] = rng.random() < 0.5
            return
        for p, q in self.flip.items():
            if q and rng.random() < q:
                st[p] = self.flipped(p)
        for a in sorted(self.active):  # sorted: a set of str iterates by hash, which differs per process
            if self.make_true[a] and rng.random() < self.effect[a]:
                st.update(rng.choice(self.make_true[a]))
        if self.disturb and rng.random() < self.disturb:
            a = rng.choice(sorted(self.make_false))
            if self.make_false[a]:
                st.update(rng.choice(self.make_false[a]))


    def flipped(self, p: str) -> bool:
        """The new value of ``p`` when it flips (a subclass may redraw it instead)."""
        return not self.state[p]


class _WorldPlanner:
    """Marks its action as running in the world; fails now and then."""

    def __init__(self, world: World, action: str) -> None:
        self.world, self.action = world, action

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        self.world.active.add(self.action)

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        if self.world.fail[self.action] and self.world.rng.random() < self.world.fail[self.action]:
            return Feedback.FAILED
        return Feedback.RUNNING

    def cancel(self) -> None:
        self.world.active.discard(self.action)


@dataclass(slots=True)
class Episode:
    """One run: the states the tree saw, its final status, and the verdict of ``holds`` on
    its trace (None when the tree did not halt)."""

    seed: int
    status: Status
    states: list[dict[str, bool]]
    trace: list[dict[str, bool]]
    satisfied: bool | None
    recoveries: int = 0
    """Re-openings the ``recover`` construction made in this episode."""


@dataclass(slots=True)
class FuzzReport:
    """Counts over all episodes; ``violations`` holds the violating episodes (must be empty)."""

    episodes: int = 0
    successes: int = 0
    failures: int = 0
    unfinished: int = 0
    violations: list[tuple[Mission, Episode]] = field(default_factory=list)
    refused: int = 0
    missions: int = 0
    failures_satisfied: int = 0
    """Failures on a trace that satisfies the formula: the tree gave up a satisfied mission."""
    monitored: int = 0
    """Missions whose tree has a δMonitor (a subformula the construction keeps at run time)."""
    recoveries: int = 0
    """Re-openings over all episodes (``recover`` construction)."""
    recovered: int = 0
    """Successful episodes with at least one re-opening."""

    def merge(self, other: FuzzReport) -> None:
        """Add another report's counts to this one."""
        self.episodes += other.episodes
        self.successes += other.successes
        self.failures += other.failures
        self.unfinished += other.unfinished
        self.violations += other.violations
        self.refused += other.refused
        self.missions += other.missions
        self.failures_satisfied += other.failures_satisfied
        self.monitored += other.monitored
        self.recoveries += other.recoveries
        self.recovered += other.recovered

    def summary(self) -> str:
        """One line of counts."""
        s = (
            f"episodes {self.episodes}  successes {self.successes}  failures {self.failures}  "
            f"violations {len(self.violations)}"
        )
        if self.failures:
            s += f"  failures on satisfying traces {self.failures_satisfied}"
        if self.unfinished:
            s += f"  unfinished {self.unfinished}"
        if self.missions:
            s += f"  missions {self.missions}  refused {self.refused}  monitored {self.monitored}"
        if self.recoveries:
            s += f"  re-openings {self.recoveries} (in {self.recovered} successes)"
        return s


def run_episode(mission: Mission, construction: Construction, seed: int, disturb: float = 0.05,
                world: WorldKind = "random", monitor: MonitorMode = "auto") -> Episode:
    """One episode of ``mission`` in a world drawn from ``seed``."""
    rng = random.Random(seed)
    w = World(mission, rng, disturb, world)
    tree = compile_mission(mission, construction, monitor)
    return _drive(mission, tree, w, seed)


def _drive(mission: Mission, tree: BehaviorTree, world: World, seed: int) -> Episode:
    """Tick ``tree`` (fresh or reset) in ``world``, its actions bound to the world, until it
    halts or the time limit passes; the episode."""
    reg = PlannerRegistry()
    reg.register("*", lambda a: _WorldPlanner(world, a))
    tree.bind(reg).record(keys=_propositions(mission.formula, tuple(_tasks_by_action(mission.expr))))
    states: list[dict[str, bool]] = []
    st = Status.RUNNING
    for _ in range(mission.time_limit + 1):
        s = dict(world.state)
        states.append(s)
        st = tree.tick(s)
        if st is not Status.RUNNING:
            break
        world.step()
    trace = tree.trace or []
    sat = holds(mission.formula, trace) if st is not Status.RUNNING and trace else None
    return Episode(seed, st, states, trace, sat, len(tree.recovery) if tree.recovery is not None else 0)


def fuzz(
    mission: Mission,
    episodes: int,
    construction: Construction = "sound",
    seed: int = 0,
    disturb: float = 0.05,
    progress: Callable[[int], None] | None = None,
    world: WorldKind = "random",
    monitor: MonitorMode = "auto",
    stop_at_violation: bool = False,
    memo: bool = False,
    jobs: int = 1,
    first: int = 0,
) -> FuzzReport:
    """Run ``episodes`` episodes; count outcomes, collect violations and count failures on
    satisfying traces. The tree is compiled once and reset between episodes.
    ``stop_at_violation``: stop after the first violation (when only whether there is one matters).
    ``memo``: tick through :class:`_Memo` (the same episodes, remembered transitions).
    ``jobs``: that many processes (forked), each a contiguous share of the episodes; the report
    is the same as one process's. ``first``: the index of the first episode (its seed)."""
    if jobs > 1 and episodes > 1:
        return _fuzz_jobs(mission, episodes, construction, seed, disturb, progress, world, monitor,
                          stop_at_violation, memo, jobs)
    rep = FuzzReport()
    tree = compile_mission(mission, construction, monitor)
    mm = _Memo(mission, tree) if memo else None
    fx = _facts(mission)
    for i in range(first, first + episodes):
        ep_seed = seed * 1_000_003 + i
        w = World(mission, random.Random(ep_seed), disturb, world, fx)
        if mm is not None:
            ep = _drive_memo(mission, mm, w, ep_seed)
        else:
            tree.reset()
            ep = _drive(mission, tree, w, ep_seed)
        rep.episodes += 1
        rep.recoveries += ep.recoveries
        if ep.status is Status.SUCCESS:
            rep.successes += 1
            rep.recovered += ep.recoveries > 0
            if not ep.satisfied:
                ep.trace = [dict(x) for x in ep.trace]  # the memo shares its trace steps
                rep.violations.append((mission, ep))
                if stop_at_violation:
                    break
        elif ep.status is Status.FAILURE:
            rep.failures += 1
            rep.failures_satisfied += bool(ep.satisfied)
        else:
            rep.unfinished += 1
        if progress:
            progress(1)
    return rep


_JOB: dict[str, object] = {}
"""The mission and options of a :func:`_fuzz_jobs` worker (set once per worker by :func:`_init_job`)."""


def _init_job(job: dict[str, object]) -> None:
    """A worker's start: the mission and options it fuzzes."""
    _JOB.update(job)


def _job_chunk(span: tuple[int, int]) -> tuple[tuple[int, ...], list[Episode]]:
    """One worker's share: its counts and its violating episodes (picklable, without the mission)."""
    j = _JOB
    r = fuzz(j["mission"], span[1], j["construction"], j["seed"], j["disturb"], None, j["world"],  # type: ignore[arg-type]
             j["monitor"], j["stop"], j["memo"], 1, span[0])  # type: ignore[arg-type]
    counts = (r.episodes, r.successes, r.failures, r.unfinished, r.failures_satisfied, r.recoveries, r.recovered)
    return counts, [ep for _, ep in r.violations]


def _fuzz_jobs(mission: Mission, episodes: int, construction: Construction, seed: int, disturb: float,
               progress: Callable[[int], None] | None, world: WorldKind, monitor: MonitorMode,
               stop_at_violation: bool, memo: bool, jobs: int) -> FuzzReport:
    """:func:`fuzz` over ``jobs`` processes, the episodes in contiguous chunks (a few per
    process, for the progress bar), merged in episode order: the same report as one process's
    (with ``stop_at_violation``, the chunks after the first violating one are not counted).
    The workers are spawned, not forked: a fork of a process with other threads (a test run's
    Zenoh sessions) hung a worker for ever on a lock held at the fork (a fresh clone's make test)."""
    import multiprocessing as mp

    compile_mission(mission, construction, monitor)  # a refusal is raised here, not in a worker
    n_chunks = min(episodes, jobs * 4)
    size, extra = divmod(episodes, n_chunks)
    spans, at = [], 0
    for k in range(n_chunks):
        n = size + (k < extra)
        spans.append((at, n))
        at += n
    job = dict(mission=mission, construction=construction, seed=seed, disturb=disturb, world=world, monitor=monitor,
               stop=stop_at_violation, memo=memo)
    rep = FuzzReport()
    with mp.get_context("spawn").Pool(jobs, initializer=_init_job, initargs=(job,)) as pool:
        for (counts, violations), (_, n) in zip(pool.imap(_job_chunk, spans), spans):
            e, s_, f, u, fs, rc, rd = counts
            rep.episodes += e
            rep.successes += s_
            rep.failures += f
            rep.unfinished += u
            rep.failures_satisfied += fs
            rep.recoveries += rc
            rep.recovered += rd
            rep.violations += [(mission, ep) for ep in violations]
            if progress:
                progress(n)
            if stop_at_violation and violations:
                break
    return rep


# ---------------------------------------------------------------- random missions


_PROPS = ("p", "q", "r", "s")


def _random_prop(rng: random.Random, depth: int = 0) -> Formula:
    roll = rng.random()
    if depth >= 2 or roll < 0.55:
        if rng.random() < 0.12:
            return Const(True)
        a = Atom(rng.choice(_PROPS))
        return Not(a) if rng.random() < 0.35 else a
    cls = And if roll < 0.8 else Or
    return cls(_random_prop(rng, depth + 1), _random_prop(rng, depth + 1))


def random_task(rng: random.Random, index: int, general: float = 0.4) -> Formula:
    """A PPA task; with probability ``general`` each of G GC, F PrC, G HC is written out."""
    gc = _random_prop(rng) if rng.random() < 0.6 else Const(True)
    g = rng.random() < general
    gcw = Globally(gc) if g else gc
    prc = _random_prop(rng)
    prcw = Finally(prc) if rng.random() < general else prc
    hc = _random_prop(rng) if rng.random() < 0.6 else Const(True)
    hcw = Globally(hc) if rng.random() < general else hc
    tc = _random_prop(rng) if rng.random() < 0.5 else Const(True)
    poc = Atom(f"g{index}") if rng.random() < 0.8 else And(Atom(f"g{index}"), _random_prop(rng))
    return Or(And(gcw, poc), And(And(gcw, prcw), Until(tc, And(Atom(f"Action_{index}"), hcw))))


def random_mission(
    rng: random.Random, max_tasks: int = 4, general: float = 0.4, time_limit: int = 60, t_task_max: int = 25,
    theta: int | None = None, links: float = 0.0,
) -> Mission:
    """A random mission from productions M1–M8 (and the U-right-U extension); with
    ``links``, tasks then need earlier tasks' postconditions (:func:`link_tasks`)."""
    counter = itertools.count()

    def task() -> Formula:
        return random_task(rng, next(counter), general)

    def mission(budget: int) -> Formula:  # M1 / M2
        if budget >= 2 and rng.random() < 0.25:
            k = rng.randint(1, budget - 1)
            return Or(mission(k), l1(budget - k))
        return l1(budget)

    def l1(budget: int) -> Formula:  # M3 / M4
        if budget >= 2 and rng.random() < 0.3:
            k = rng.randint(1, budget - 1)
            return And(l1(k), l2(budget - k))
        return l2(budget)

    def l2(budget: int) -> Formula:  # M5 / M6
        if budget >= 2 and rng.random() < 0.45:
            k = rng.randint(1, budget - 1)
            return Until(l2(k), l3(budget - k))
        return l3(budget)

    def l3(budget: int) -> Formula:  # M7 / M8
        if budget >= 2 or rng.random() < 0.5:
            return Finally(mission(budget) if budget >= 2 and rng.random() < 0.5 else (task() if budget == 1 else mission(budget)))
        return task()

    n = rng.randint(1, max_tasks)
    f = mission(n)
    if links:
        f = link_tasks(recognise_mission(f), rng, links)
    expr = recognise_mission(f)
    return Mission(
        name="random", formula=f, expr=expr, theta=rng.randint(0, 2) if theta is None else theta,
        time_limit=time_limit, t_task_max=t_task_max,
    )


def fuzz_random(
    missions: int,
    episodes_per_mission: int,
    construction: Construction = "sound",
    seed: int = 0,
    general: float = 0.4,
    progress: Callable[[int], None] | None = None,
    world: WorldKind = "random",
    monitor: MonitorMode = "auto",
    links: float | None = None,
    disturb: float = 0.05,
    theta: int | None = None,
    memo: bool = False,
) -> FuzzReport:
    """Fuzz ``missions`` random missions; missions the construction refuses (only with
    ``monitor="never"``) and missions kept by a δMonitor are counted.

    ``links`` (default 0.8 for ``recover``, else 0): see :func:`link_tasks`; ``theta``
    fixes every mission's θ (default: drawn from 0–2); ``memo``: see :func:`fuzz`.
    """
    from .guard import MonitorDecorator

    if links is None:
        links = 0.8 if construction == "recover" else 0.0
    rng = random.Random(seed)
    total = FuzzReport()
    for k in range(missions):
        m = random_mission(rng, general=general, links=links, theta=theta)
        total.missions += 1
        try:
            tree = compile_mission(m, construction, monitor)
        except MissionGrammarError:
            total.refused += 1
            if progress:
                progress(episodes_per_mission)
            continue
        total.monitored += isinstance(tree.root.children[0], MonitorDecorator)
        total.merge(fuzz(m, episodes_per_mission, construction, seed=seed * 7919 + k, disturb=disturb, progress=progress,
                         world=world, monitor=monitor, memo=memo))
    return total


def direction_table(
    missions: Sequence[tuple[str, Mission]],
    constructions: Sequence[str] = ("sound", "paper"),
    worlds: Sequence[str] = WORLDS,
    episodes: int = 2000,
    random_missions: tuple[int, int] = (0, 0),
    seed: int = 0,
) -> str:
    """Both directions as a Markdown table: per mission, construction and world, the
    successes, the violations (successes on traces that break the formula) and the failures
    on traces that satisfy it. ``random_missions`` = (K, N) adds K random missions × N episodes."""
    head = ("| mission | construction | world | episodes | successes | violations | failures | "
            "failures on satisfying traces |\n|---|---|---|---:|---:|---:|---:|---:|")
    rows = [head]

    def row(name: str, c: str, w: str, rep: FuzzReport) -> None:
        pct = f" ({rep.failures_satisfied / rep.failures:.0%} of failures)" if rep.failures else ""
        rows.append(f"| {name} | {c} | {w} | {rep.episodes} | {rep.successes} | {len(rep.violations)} | {rep.failures} | "
                    f"{rep.failures_satisfied}{pct} |")

    for name, m in missions:
        for c in constructions:
            for w in worlds:
                row(name, c, w, fuzz(m, episodes, c, seed=seed, world=w))  # type: ignore[arg-type]
    k, n = random_missions
    if k:
        for c in constructions:
            for w in worlds:
                row(f"{k} random missions (M1–M8)", c, w, fuzz_random(k, n, c, seed=seed, world=w))  # type: ignore[arg-type]
    return "\n".join(rows) + "\n"


def _before(e: MissionExpr) -> dict[str, list[int]]:
    """Task name → indices of the tasks the mission runs before it and a δF remembers,
    outside the innermost F above it: the tasks left of a U that stands above that F
    (empty for a task with no F above it: nothing would retry it)."""
    out: dict[str, list[int]] = {}
    names = [t.name for t in iter_tasks(e)]
    where = {n: i for i, n in enumerate(names)}
    under_f: set[int] = set()
    # (node, eligible: left of a U above the innermost F so far, pending: left of a U below it, under an F)
    stack: list[tuple[MissionExpr, tuple[int, ...], tuple[int, ...], bool]] = [(e, (), (), False)]
    while stack:
        x, eligible, pending, in_f = stack.pop()
        if isinstance(x, MTask):
            out[x.task.name] = list(eligible) if in_f else []
            if in_f:
                under_f.add(where[x.task.name])
        elif isinstance(x, MFinally):
            stack.append((x.child, eligible + pending, (), True))
        elif isinstance(x, MUntil):
            left = tuple(where[t.name] for t in iter_tasks(x.left))
            stack.append((x.left, eligible, pending, in_f))
            stack.append((x.right, eligible, pending + left, in_f))
        else:
            stack.append((x.left, eligible, pending, in_f))  # type: ignore[attr-defined]
            stack.append((x.right, eligible, pending, in_f))  # type: ignore[attr-defined]
    return {n: [j for j in js if j in under_f] for n, js in out.items()}


def _task_formula(t: Task, prc: Formula, tc: Formula, gc: Formula, hc: Formula) -> Formula:
    """Task ``t`` with the given conditions, its G/F wrappers kept."""
    gcw = Globally(gc) if t.g_global else gc
    prcw = Finally(prc) if t.f_precondition else prc
    hcw = Globally(hc) if t.g_holding else hc
    return Or(And(gcw, t.postcondition), And(And(gcw, prcw), Until(tc, And(Atom(t.action), hcw))))


def link_tasks(e: MissionExpr, rng: random.Random, links: float) -> Formula:
    """The mission's formula with, per task and with probability ``links`` each, the
    precondition and the task constraint needing ``g<j>`` of a task j the mission runs
    before it and remembers (:func:`_before`; any other task one time in ten, or when there
    is none, then with a fifth of the probability); half of the tasks so linked lose their
    other constraints, so they fail only when ``g<j>`` is undone."""
    tasks = list(iter_tasks(e))
    before = _before(e)
    new: dict[str, Formula] = {}
    for i, t in enumerate(tasks):
        if before[t.name] and rng.random() < 0.9:
            pool, p = before[t.name], links
        else:  # a task not run before this one: the recover construction must leave it alone
            pool, p = [j for j in range(len(tasks)) if j != i], links / 5
        prc, tc, gc, hc = t.precondition, t.task_constraint, t.global_action, t.holding
        linked = False
        if pool and rng.random() < p:
            need = Atom(f"g{rng.choice(pool)}")
            prc, linked = (need if rng.random() < 0.7 else And(prc, need)), True
        if pool and rng.random() < p:
            need = Atom(f"g{rng.choice(pool)}")
            tc, linked = (need if tc == Const(True) or rng.random() < 0.7 else And(need, tc)), True
        if linked and rng.random() < 0.5:
            gc = hc = Const(True)
        new[t.name] = _task_formula(t, prc, tc, gc, hc) if linked and t.global_post == t.global_action else t.formula

    def build(x: MissionExpr) -> Formula:
        if isinstance(x, MTask):
            return new[x.task.name]
        if isinstance(x, MFinally):
            return Finally(build(x.child))
        cls = {MOr: Or, MAnd: And, MUntil: Until}[type(x)]
        return cls(build(x.left), build(x.right))  # type: ignore[attr-defined]

    return build(e)


# ---------------------------------------------------------------- shrinking


def replay(mission: Mission, construction: Construction, states: list[dict[str, bool]]) -> Episode:
    """Tick a fresh tree (actions passive) on ``states``; the episode it gives."""
    tree = compile_mission(mission, construction).record()
    st = tree.run(states)
    trace = tree.trace or []
    sat = holds(mission.formula, trace) if st is Status.SUCCESS else None
    return Episode(-1, st, states[: len(trace)], trace, sat)


def _violates(mission: Mission, construction: Construction, states: list[dict[str, bool]]) -> Episode | None:
    if not states:
        return None
    ep = replay(mission, construction, states)
    return ep if ep.status is Status.SUCCESS and ep.satisfied is False else None


def shrink(mission: Mission, construction: Construction, states: list[dict[str, bool]]) -> Episode:
    """A shortest, sparsest state sequence on which the tree still succeeds and the formula fails."""
    best = _violates(mission, construction, states)
    if best is None:
        raise ValueError("the given states do not give a violation")
    cur = [dict(s) for s in best.states]
    changed = True
    while changed:
        changed = False
        for i in range(len(cur)):  # drop one step
            cand = cur[:i] + cur[i + 1 :]
            ep = _violates(mission, construction, cand)
            if ep is not None:
                cur, best, changed = [dict(s) for s in ep.states], ep, True
                break
        if changed:
            continue
        for i, s in enumerate(cur):  # turn one proposition off
            for k in sorted(s):
                if s[k]:
                    cand = [dict(x) for x in cur]
                    cand[i][k] = False
                    ep = _violates(mission, construction, cand)
                    if ep is not None:
                        cur, best, changed = [dict(x) for x in ep.states], ep, True
                        break
            if changed:
                break
    return best


# ---------------------------------------------------------------- memoised ticking


class _MemoPlanner:
    """The planner the memo binds to every action while it computes a new transition: it
    records start/cancel, answers polls from the outcomes already drawn, then draws as
    :class:`_WorldPlanner` does (same random numbers, in the same order)."""

    __slots__ = ("memo", "action")

    def __init__(self, memo: _Memo, action: str) -> None:
        self.memo, self.action = memo, action

    def start(self, goal: Goal, state: Mapping[str, bool]) -> None:
        self.memo.events.append((self.action, True))

    def poll(self, state: Mapping[str, bool]) -> Feedback:
        m = self.memo
        k = len(m.polls)
        if k < len(m.prefix):
            failed = m.prefix[k]
        else:
            w = m.world
            p = w.fail[self.action]
            failed = bool(p and w.rng.random() < p)
        m.polls.append((self.action, failed))
        return Feedback.FAILED if failed else Feedback.RUNNING

    def cancel(self) -> None:
        self.memo.events.append((self.action, False))


class _Memo:
    """A compiled tree's transitions, remembered: (tree state, world state) → the next tree
    state, the root's status, the planners started and cancelled, the re-openings — behind a
    decision tree over the planners' polls, each drawn from the world's random numbers as the
    real planner draws them. The tree's state is :class:`bt_engine.prove._TreeState`'s key (what
    decides its future, clocks relative) plus which planners are out; a new transition is
    computed by the real node code from a saved snapshot ticked at its own tick (the nodes
    read only tick differences). Episodes are then the same, bit for bit, as :func:`_drive`'s
    (tests/test_fuzz.py compares every count), at a dictionary look-up per tick."""

    def __init__(self, mission: Mission, tree: BehaviorTree) -> None:
        from .prove_state import _TreeState

        self.tree = tree
        self.props = _propositions(mission.formula, tuple(_tasks_by_action(mission.expr)))
        reg = PlannerRegistry()
        reg.register("*", lambda a: _MemoPlanner(self, a))
        tree.bind(reg)
        self.ts = _TreeState(tree, abstract=False)
        self.acts = list(tree.actions)
        self.pocs = [(a.name, a.poc) for a in tree.actions]
        self.snaps: list[tuple] = []
        self.at: list[int] = []
        self.ids: dict[tuple, int] = {}
        self.table: dict[tuple[int, tuple[bool, ...]], object] = {}
        self.steps: dict[tuple[bool, ...], dict[str, bool]] = {}
        self.verdicts: dict[tuple, bool] = {}
        self.world: World | None = None
        self.psi = _psi_or_none(mission, tree)
        self.psi_next: dict[tuple[object, tuple[bool, ...]], object] = {}
        self.prefix: list[bool] = []
        self.polls: list[tuple[str, bool]] = []
        self.events: list[tuple[str, bool]] = []
        tree.root.time_limit = 1 << 60  # type: ignore[attr-defined]  # the episode loop keeps the limit
        self.trim(force=True)

    MAX_STATES = 200_000
    """Past this many remembered tree states the memo starts afresh (a δMonitor keeping its whole
    trace never merges states): memory stays bounded, episodes stay the same."""

    def trim(self, force: bool = False) -> None:
        """Forget every transition when there are too many (or ``force``), between episodes."""
        if force or len(self.snaps) > self.MAX_STATES:
            self.snaps, self.at, self.ids, self.table = [], [], {}, {}
            self.tree.reset()
            self.start = self._state_id(0)

    def _state_id(self, t: int) -> int:
        key = (self.ts.key(t), tuple(a.active for a in self.acts))
        got = self.ids.get(key)
        if got is None:
            got = self.ids[key] = len(self.snaps)
            self.snaps.append(self.ts.save())
            self.at.append(t)
        return got

    def _compute(self, sid: int, x: tuple[bool, ...], state: dict[str, bool], prefix: list[bool]) -> tuple:
        """Tick the real tree from state ``sid`` on ``state``, the first polls answered by
        ``prefix`` and the rest drawn; the leaf, and the polls made."""
        import sys

        tree = self.tree
        self.ts.restore(self.snaps[sid])
        t = self.at[sid]
        tree.ctx.t = t
        self.prefix, self.polls, self.events = prefix, [], []
        old = sys.getrecursionlimit()
        sys.setrecursionlimit(max(old, 4 * tree.stack_depth + 1000))
        try:
            st = tree.root.tick(state)
        finally:
            sys.setrecursionlimit(old)
        rec = len(tree.recovery) if tree.recovery is not None else 0
        nxt = self._state_id(t + 1) if st is Status.RUNNING else -1
        return (nxt, st, tuple(self.events), rec), list(self.polls)

    def tick(self, sid: int, state: dict[str, bool]) -> tuple:
        """The leaf ``(next state, status, planner events, re-openings)`` for this tick."""
        x = tuple(state[p] for p in self.props)
        key = (sid, x)
        node = self.table.get(key)
        drawn: list[bool] = []
        parent: list | None = None
        w = self.world
        while isinstance(node, list):  # a poll: [action, when it runs on, when it fails]
            p = w.fail[node[0]]  # type: ignore[union-attr]
            failed = bool(p and w.rng.random() < p)  # type: ignore[union-attr]
            drawn.append(failed)
            parent, node = node, node[2 if failed else 1]
        if node is not None:
            return node  # type: ignore[return-value]
        leaf, polls = self._compute(sid, x, state, drawn)
        # grow the decision tree along the polls this tick made (the first len(drawn) exist)
        chain: object = leaf
        for action, failed in reversed(polls[len(drawn):]):
            n = [action, None, None]
            n[2 if failed else 1] = chain
            chain = n
        if parent is None:
            self.table[key] = chain
        else:
            parent[2 if drawn[-1] else 1] = chain
        return leaf

    def step_of(self, x: tuple[bool, ...], state: dict[str, bool]) -> dict[str, bool]:
        got = self.steps.get(x)
        if got is None:
            got = {k: bool(state.get(k, False)) for k in self.props}
            for name, fn in self.pocs:
                got[name] = bool(fn(state))
            self.steps[x] = got
        return got


def _psi_or_none(mission: Mission, tree: BehaviorTree) -> object | None:
    """prove's automaton of Ψ (explicit DFAs over Ψ's top-level ∧/∨), when every part is one:
    the verdict of an episode is then its state after the trace (the same as :func:`holds`:
    tests/test_prove_mona.py checks these automata against holds and MONA; None: holds)."""
    from .prove_state import _Psi

    psi = _Psi(mission, tree)
    return psi if all(k.startswith("dfa") for k in psi.kinds) else None


def _drive_memo(mission: Mission, memo: _Memo, world: World, seed: int) -> Episode:
    """:func:`_drive` through the memo: the same episode."""
    memo.trim()
    memo.world = world
    props = memo.props
    states: list[dict[str, bool]] = []
    trace: list[dict[str, bool]] = []
    xs: list[tuple[bool, ...]] = []
    st = Status.RUNNING
    sid = memo.start
    recoveries = 0
    limit = mission.time_limit
    active = world.active
    for t in range(limit + 1):
        s = dict(world.state)
        states.append(s)
        x = tuple(s[p] for p in props)
        xs.append(x)
        trace.append(memo.step_of(x, s))
        if t >= limit:  # δMission: time is up (its reset cancels the planners; the episode ends)
            st = Status.FAILURE
            break
        sid, st, events, rec = memo.tick(sid, s)
        recoveries += rec
        for a, started in events:
            if started:
                active.add(a)
            else:
                active.discard(a)
        if st is not Status.RUNNING:
            break
        world.step()
    sat = None
    if st is not Status.RUNNING and memo.psi is not None:
        psi, nxt = memo.psi, memo.psi_next
        q = psi.start
        for x, step in zip(xs, trace):
            q2 = nxt.get((q, x))
            if q2 is None:
                q2 = nxt[(q, x)] = psi.step(q, step)
            q = q2
        sat = psi.accepting(q)
    elif st is not Status.RUNNING:
        key = tuple(xs)
        sat = memo.verdicts.get(key)
        if sat is None:
            if len(memo.verdicts) > 200_000:
                memo.verdicts.clear()
            sat = memo.verdicts[key] = holds(mission.formula, trace)
    return Episode(seed, st, states, trace, sat, recoveries)

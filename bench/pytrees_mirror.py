"""The py_trees 2.6 mirror of a compiled tree, for benchmark 2 (:mod:`bench.tick`): one
py_trees node per bt_engine node, with the same rules (module docstring of bench.tick).

Which py_trees node stands for a bt_engine node is looked up by the node's exact class in
:data:`MIRRORS` (a :class:`bt_engine.kinds.KindTable`, like the exporters' tables): a node
kind without an entry fails loudly; the kinds the mirror does not model have an entry that
says why. Importing this module imports py_trees.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import py_trees as pt

from bt_engine import nodes as N
from bt_engine.guard import MonitorDecorator
from bt_engine.kinds import KindTable
from bt_engine.recover import RecoverFinally, RecoverTask

__all__ = ["MIRRORS", "Env", "bt_reset", "mirror"]

S = pt.common.Status
SUCCESS, FAILURE, RUNNING, INVALID = S.SUCCESS, S.FAILURE, S.RUNNING, S.INVALID


class Env:
    """What the mirror's leaves read: the current state (shared dict) and the tick count."""

    __slots__ = ("state", "t")

    def __init__(self) -> None:
        self.state: Mapping[str, bool] = {}
        self.t = 0


class Memory:
    """Mixin: bt_engine-style memory, cleared only by a bt_engine-style reset (see :func:`bt_reset`)."""

    def clear(self) -> None:
        pass


def bt_reset(node) -> None:
    """bt_engine's Node.reset on a mirrored subtree: py_trees' stop(INVALID) plus the memories."""
    if node.status is not INVALID:
        node.stop(INVALID)
    stack = [node]
    while stack:
        n = stack.pop()
        if isinstance(n, Memory):
            n.clear()
        n.status = INVALID
        stack.extend(n.children)


# ---------------------------------------------------------------- leaves


class Condition(pt.behaviour.Behaviour, Memory):
    def __init__(self, name: str, fn: Callable[[Mapping[str, bool]], bool], env: Env) -> None:
        super().__init__(name)
        self.fn, self.env = fn, env

    def update(self):
        return SUCCESS if self.fn(self.env.state) else FAILURE


class Action(pt.behaviour.Behaviour, Memory):
    """α: the same rule as bt_engine's Action (passive: no planner bound)."""

    def __init__(self, name: str, poc, t_max: int, env: Env) -> None:
        super().__init__(name)
        self.poc, self.t_max, self.env = poc, t_max, env
        self.start = 0
        self.last = None  # bt_engine's status of this node (None = IDLE)

    def clear(self) -> None:
        self.last = None

    def update(self):
        t = self.env.t
        if self.last is None or self.last is SUCCESS:
            self.start = t
        elapsed = t - self.start
        if self.poc(self.env.state):
            st = SUCCESS if elapsed <= self.t_max else FAILURE
        elif elapsed < self.t_max:
            st = RUNNING
        else:
            st = FAILURE
        self.last = st
        return st


# ---------------------------------------------------------------- decorators


class Deco(pt.decorators.Decorator, Memory):
    """Base of the mirror's decorators: each overrides tick(); update() is never called."""

    def update(self):  # pragma: no cover - tick() is overridden
        return self.status


def _finish(node, new):
    """The end of py_trees' Decorator.tick: stop on a final status, set it, yield."""
    if new is not RUNNING:
        node.stop(new)
    node.status = new


class Mission(Deco):
    def __init__(self, name: str, child, env: Env, time_limit: int) -> None:
        super().__init__(name=name, child=child)
        self.env, self.time_limit = env, time_limit

    def tick(self):
        if self.env.t >= self.time_limit:
            bt_reset(self.decorated)
            new = FAILURE
        else:
            yield from self.decorated.tick()
            new = self.decorated.status
        _finish(self, new)
        yield self


class Task(Deco):
    """The paper's δPPATask."""

    def __init__(self, name: str, child, env: Env, obligations) -> None:
        super().__init__(name=name, child=child)
        self.env, self.obligations = env, tuple(obligations)
        self.witnessed = False
        self.start = 0
        self.last = None

    def clear(self) -> None:
        self.witnessed = False
        self.last = None

    def obligations_hold(self, s) -> bool:
        for ob in self.obligations:
            if not ob(s):
                return False
        return True

    def tick(self):
        if self.last is None:
            self.start = self.env.t
        yield from self.decorated.tick()
        new = self.decorated.status
        if new is SUCCESS:
            self.witnessed = True
        self.last = new
        _finish(self, new)
        yield self


class SoundTask(Task):
    """The sound δPPATask: a failure sticks; a finished task's G constraints stay guarded."""

    def tick(self):
        if self.last is None:
            self.start = self.env.t
        elif self.last is FAILURE:
            _finish(self, FAILURE)
            yield self
            return
        if self.witnessed and self.obligations and not self.obligations_hold(self.env.state):
            bt_reset(self.decorated)
            new = FAILURE
        else:
            yield from self.decorated.tick()
            new = self.decorated.status
            if new is SUCCESS:
                self.witnessed = True
        self.last = new
        _finish(self, new)
        yield self


class Finally(Deco):
    """The paper's δF."""

    def __init__(self, name: str, child, env: Env, theta: int) -> None:
        super().__init__(name=name, child=child)
        self.env, self.theta = env, theta
        self.resets = 0
        self.done = False
        self.failed = False
        self.tasks: tuple = ()

    def clear(self) -> None:
        self.resets = 0
        self.done = False
        self.failed = False

    def kept(self, s) -> bool:
        return True

    def tick(self):
        if self.failed:
            _finish(self, FAILURE)
            yield self
            return
        if self.done:
            if self.kept(self.env.state):
                _finish(self, SUCCESS)
                yield self
                return
            self.done = False
            st = FAILURE
        else:
            yield from self.decorated.tick()
            st = self.decorated.status
        if st is SUCCESS:
            self.done = True
        elif st is FAILURE:
            if self.resets < self.theta:
                self.resets += 1
                bt_reset(self.decorated)
                st = RUNNING
            else:
                bt_reset(self.decorated)
                self.failed = True
        _finish(self, st)
        yield self


class SoundFinally(Finally):
    """The sound δF: a broken G constraint below a remembered success counts as a failure."""

    def kept(self, s) -> bool:
        return not any(t.witnessed and not t.obligations_hold(s) for t in self.tasks)


class PreMemory(Deco):
    def __init__(self, name: str, child) -> None:
        super().__init__(name=name, child=child)
        self.latched = False

    def clear(self) -> None:
        self.latched = False

    def tick(self):
        if self.latched:
            _finish(self, SUCCESS)
            yield self
            return
        yield from self.decorated.tick()
        st = self.decorated.status
        if st is SUCCESS:
            self.latched = True
        _finish(self, st)
        yield self


class LateGuard(Deco):
    def __init__(self, name: str, child, env: Env) -> None:
        super().__init__(name=name, child=child)
        self.env = env
        self.task = None

    def tick(self):
        task = self.task
        if task is None or task.witnessed or task.start == self.env.t:
            _finish(self, SUCCESS)
            yield self
            return
        yield from self.decorated.tick()
        _finish(self, self.decorated.status)
        yield self


# ---------------------------------------------------------------- composites


def sticky(base):
    """``base`` (a py_trees composite) whose FAILURE sticks until a bt_engine-style reset."""

    class Sticky(base, Memory):
        """A composite whose FAILURE sticks until a bt_engine-style reset (sound construction).

        py_trees composites end a failing tick with ``self.stop(FAILURE)``; that is where the
        failure is noted. ``tick`` returns the base generator itself (no extra generator
        frame, which py_trees would pay for on every node yielded through it)."""

        failed = False  # a class default: py_trees calls tick() inside Behaviour.__init__

        def clear(self) -> None:
            self.failed = False

        def stop(self, new_status=INVALID) -> None:
            if new_status is FAILURE:
                self.failed = True
            super().stop(new_status)

        def _stuck(self):
            self.status = FAILURE
            yield self

        def tick(self):
            if self.failed:
                return self._stuck()
            return super().tick()

    Sticky.__name__ = f"Sticky{base.__name__}"
    return Sticky


StickySequence, StickySelector, StickyParallel = (sticky(pt.composites.Sequence), sticky(pt.composites.Selector),
                                                  sticky(pt.composites.Parallel))


# ---------------------------------------------------------------- the table


class _Mirror:
    """What one mirror is being built from: the env and the links made once every node exists."""

    def __init__(self) -> None:
        self.env = Env()
        self.by_bt: dict[int, Any] = {}
        self.late: list[tuple[Any, Any]] = []
        self.finals: list[tuple[Any, Any]] = []


Make = Callable[[Any, list, _Mirror], Any]
MIRRORS: KindTable[Make] = KindTable("py_trees mirror")
"""bt_engine node class → (node, its mirrored children, the mirror) → its py_trees node."""


def _refuse(why: str) -> Make:
    def make(n, kids, mb):
        raise NotImplementedError(f"mirror: {why}")
    return make


def _composite(cls, **kw) -> Make:
    return lambda n, kids, mb: cls(name=n.name, children=kids, **kw)


def _selector(cls) -> Make:
    def make(n, kids, mb):
        if not all(n.floating):
            raise NotImplementedError("mirror: a selector with non-floating alternatives (mission ∨, sound)")
        return cls(name=n.name, memory=False, children=kids)
    return make


def _policy():
    return pt.common.ParallelPolicy.SuccessOnAll(synchronise=False)


MIRRORS.add(_composite(pt.composites.Sequence, memory=False), N.Sequence)
MIRRORS.add(_composite(StickySequence, memory=False), N.StickySequence)
MIRRORS.add(_selector(pt.composites.Selector), N.Selector)
MIRRORS.add(_selector(StickySelector), N.StickySelector)
MIRRORS.add(lambda n, kids, mb: pt.composites.Parallel(name=n.name, policy=_policy(), children=kids), N.Parallel)
MIRRORS.add(lambda n, kids, mb: StickyParallel(name=n.name, policy=_policy(), children=kids), N.StickyParallel)
MIRRORS.add(lambda n, kids, mb: Mission(n.name, kids[0], mb.env, n.time_limit), N.MissionDecorator)
MIRRORS.add(lambda n, kids, mb: Task(n.name, kids[0], mb.env, n.obligations), N.TaskDecorator)
MIRRORS.add(lambda n, kids, mb: SoundTask(n.name, kids[0], mb.env, n.obligations), N.SoundTask)
MIRRORS.add(lambda n, kids, mb: PreMemory(n.name, kids[0]), N.PreconditionMemory)
MIRRORS.add(lambda n, kids, mb: Condition(n.name, n.fn, mb.env), N.Condition)
MIRRORS.add(_refuse("the recover construction's δPPATask"), RecoverTask)
MIRRORS.add(_refuse("the recover construction's δF"), RecoverFinally)
MIRRORS.add(_refuse("δMonitor (runtime verification)"), MonitorDecorator)


@MIRRORS.register(N.FinallyDecorator)
def _finally(n, kids, mb):
    m = Finally(n.name, kids[0], mb.env, n.theta)
    mb.finals.append((m, n))
    return m


@MIRRORS.register(N.SoundFinally)
def _sound_finally(n, kids, mb):
    m = SoundFinally(n.name, kids[0], mb.env, n.theta)
    mb.finals.append((m, n))
    return m


@MIRRORS.register(N.LateGuard)
def _late_guard(n, kids, mb):
    m = LateGuard(n.name, kids[0], mb.env)
    mb.late.append((m, n))
    return m


@MIRRORS.register(N.Action)
def _action(n, kids, mb):
    if n.planner is not None:
        raise NotImplementedError("mirror: an action with a bound planner")
    return Action(n.name, n.poc, n.t_max, mb.env)


def mirror(tree) -> tuple[Any, Env, Callable[[], None]]:
    """The py_trees mirror of a compiled tree: (root, env, reset); ``reset.pairs`` lists
    (bt_engine node, py_trees node) for every node."""
    mb = _Mirror()
    pairs: list[tuple[Any, Any]] = []

    def go(n):
        kids = [go(c) for c in n.children]
        m = MIRRORS.of(n)(n, kids, mb)
        mb.by_bt[id(n)] = m
        pairs.append((n, m))
        return m

    root = go(tree.root)
    for m, n in mb.late:
        m.task = mb.by_bt[id(n.task)] if n.task is not None else None
    for m, n in mb.finals:
        m.tasks = tuple(mb.by_bt[id(t)] for t in getattr(n, "tasks", ()))

    def reset() -> None:
        bt_reset(root)
        mb.env.t = 0

    reset.pairs = pairs  # (bt_engine node, py_trees node), for compare()
    return root, mb.env, reset

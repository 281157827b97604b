"""The ``recover`` construction: the sound tree, plus mission-level back-chaining.

When a task fails because a condition it needs — its precondition (while not yet
remembered) or its task constraint — is false, and a false conjunct of that condition is
a conjunct of the postcondition of an earlier task that had succeeded and whose δF
remembers the success, that δF is *re-opened*: its memory is cleared and its child reset
(one of its θ resets), so the earlier task runs again — its precondition checked afresh,
the "important check" the paper says is lost. The δF over the failed task resets its child
without spending a reset of its own and waits until every re-opened δF has succeeded
again, then runs the failed task anew. This is Colledanchise & Ögren's PPA back-chaining
(an action whose postcondition was undone is run again) at the level of a mission.

Why a success still satisfies the formula (docs/soundness.md § recover, in short): a
re-open is exactly the transition a sound δF already makes when a G obligation of a
finished task breaks — memory cleared, child reset, a reset counted, RUNNING — and the
retry of the failed task is an ordinary δF retry; F floats, so any later anchor of either
child is fine. The re-opened δF is the outermost one that remembers the success below the
branch point with the failed task, so no memory keeps a claim based on the old witness.

The failure analysis needs the statuses the PPA subtree left at the failing tick; the
classes here read them from the named parts the builder hands a :class:`RecoverTask`
(a :class:`~bt_engine.nodes.PPA` record), never from child positions.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from .errors import CompileError
from .formula import And, Atom, Const, Formula, Not, Or
from .nodes import PPA, Context, Node, SoundFinally, SoundTask, TaskDecorator
from .printer import to_infix
from .status import Status

__all__ = ["RecoverFinally", "RecoverTask", "RecoveryEvent", "RecoveryLog", "conjuncts", "link"]

SUCCESS, FAILURE, RUNNING, IDLE = Status.SUCCESS, Status.FAILURE, Status.RUNNING, Status.IDLE
State = Mapping[str, bool]


def conjuncts(f: Formula) -> list[Formula]:
    """The operands of a (nested) ∧, left to right; ``f`` itself when it is no ∧; no ``true``."""
    out: list[Formula] = []
    stack = [f]
    while stack:
        x = stack.pop()
        if isinstance(x, And):
            stack.append(x.right)
            stack.append(x.left)
        elif not (isinstance(x, Const) and x.value):
            out.append(x)
    return out


def _value(f: Formula, s: State) -> bool:
    """A propositional formula's value in ``s`` (only at a failure: no need for speed)."""
    if isinstance(f, Atom):
        return bool(s.get(f.name, False))
    if isinstance(f, Const):
        return f.value
    if isinstance(f, Not):
        return not _value(f.arg, s)
    if isinstance(f, And):
        return _value(f.left, s) and _value(f.right, s)
    if isinstance(f, Or):
        return _value(f.left, s) or _value(f.right, s)
    raise CompileError(f"not a propositional condition: {f!r}")  # pragma: no cover - the grammar forbids it


@dataclass(slots=True)
class RecoveryEvent:
    """One recovery: at tick ``tick`` the δF ``at`` saw ``failed`` fail for want of
    ``conditions`` and re-opened the δF(s) ``reopened`` over the tasks ``providers``."""

    tick: int
    at: str
    failed: list[str]
    conditions: list[str]
    reopened: list[str]
    providers: list[str]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"tick": self.tick, "at": self.at, "failed": self.failed, "conditions": self.conditions,
                "reopened": self.reopened, "providers": self.providers}

    def __str__(self) -> str:
        return (f"tick {self.tick}: {', '.join(self.failed)} failed for want of {', '.join(self.conditions)}; "
                f"re-opened {', '.join(self.providers)}")


@dataclass(slots=True)
class RecoveryLog:
    """Every recovery of one tree since its last reset (``BehaviorTree.recovery``)."""

    events: list[RecoveryEvent] = field(default_factory=list)

    def clear(self) -> None:
        self.events.clear()

    def __len__(self) -> int:
        return len(self.events)


class RecoverTask(SoundTask):
    """δPPATask of the recover construction: as the sound one, and on failing it records
    why — the false conjuncts of its precondition or task constraint, or ``None`` when
    anything else failed too (global or holding constraint, the action itself, a broken
    G obligation), in which case running an earlier task again cannot help. It reads the
    statuses of its PPA subtree's parts from ``ppa``, the record the builder made them in."""

    __slots__ = ("failed_at", "succeeded_at", "cause", "fins", "links")

    def __init__(self, name: str, child: Node, ctx: Context, task: Any = None,
                 obligations: Iterable[Any] = (), ppa: PPA | None = None) -> None:
        if ppa is None or ppa.root is not child:
            raise CompileError(f"task {name}: the recover construction needs the named parts of the task's PPA "
                               "subtree (the PPA record its builder made)")
        SoundTask.__init__(self, name, child, ctx, task=task, obligations=tuple(obligations), ppa=ppa)
        self.failed_at = -1
        self.succeeded_at = -1
        self.cause: frozenset[Formula] | None = None
        self.fins: tuple[RecoverFinally, ...] = ()
        """The δF above this task, innermost first (set by :func:`link`)."""
        self.links: tuple[tuple[Formula, RecoverTask], ...] = ()
        """(needed conjunct, earlier task whose postcondition has it): what may be re-opened."""

    def _clear(self) -> None:
        SoundTask._clear(self)
        self.failed_at = -1
        self.succeeded_at = -1
        self.cause = None

    def tick(self, s: State) -> Status:
        prev = self.status
        st = SoundTask.tick(self, s)
        if st is SUCCESS:
            self.succeeded_at = self.ctx.t
        elif st is FAILURE and prev is not FAILURE:
            self.failed_at = self.ctx.t
            self.cause = self._cause(s) if self.children[0].status is FAILURE else None
        return st

    def can_start(self, s: State) -> bool:
        """True when the action branch could start in ``s``: its GC and PrC hold."""
        p = self.ppa
        return p.global_constraint.fn(s) and p.precondition.fn(s)  # type: ignore[union-attr]

    def _cause(self, s: State) -> frozenset[Formula] | None:
        """The false needed conjuncts at a failure, or None when something else failed too."""
        p: PPA = self.ppa  # type: ignore[assignment]
        if p.global_constraint.status is FAILURE or p.action.status is FAILURE or p.holding.status is FAILURE:
            return None
        missing: list[Formula] = []
        if not p.memory.latched and p.precondition.status is FAILURE:
            missing += [c for c in conjuncts(p.precondition.formula) if not _value(c, s)]
        if p.constraint.status is FAILURE:
            missing += [c for c in conjuncts(p.constraint.formula) if not _value(c, s)]
        return frozenset(missing) or None


class RecoverFinally(SoundFinally):
    """δF of the recover construction: the sound δF, plus re-opening (see the module
    docstring). ``reopened_for`` and ``waiting`` say what it is doing, for displays."""

    __slots__ = ("subtasks", "waiting", "chains", "reopens", "reopened_for", "index", "log")

    def __init__(self, name: str, child: Node, ctx: Context, theta: int,
                 tasks: Iterable[TaskDecorator] | None = None) -> None:
        SoundFinally.__init__(self, name, child, ctx, theta, tasks=list(tasks) if tasks is not None else None)
        self.subtasks: tuple[RecoverTask, ...] = ()
        self.index: dict[Formula, tuple[RecoverTask, ...]] = {}
        self.log: RecoveryLog | None = None
        self.waiting: tuple[RecoverFinally, ...] = ()
        self.chains: tuple[tuple[RecoverFinally, ...], ...] = ()
        self.reopens = 0
        self.reopened_for = ""

    def _clear(self) -> None:
        SoundFinally._clear(self)
        self.waiting = ()
        self.chains = ()
        self.reopens = 0
        self.reopened_for = ""

    @property
    def note(self) -> str:
        """What this δF is doing about a recovery, or ``""``."""
        if self.waiting:
            names = ", ".join(_task_names(f) for f in self.waiting)
            return f"↺ waiting for {names} to be redone"
        if self.reopened_for:
            return f"↺ {'redone' if self.done else 're-opened'} for {self.reopened_for} ({self.reopens}×)"
        return ""

    def tick(self, s: State) -> Status:
        if self.waiting:
            if any(f.status is FAILURE for chain in self.chains for f in chain):
                self.waiting = self.chains = ()  # the earlier task will not be redone: run the child as usual
            elif all(f.done for f in self.waiting):
                self.waiting = self.chains = ()
            else:
                self.status = RUNNING
                return RUNNING
        if self.status is FAILURE:
            return FAILURE
        if self.done:
            return self._recall(s)
        st = self.children[0].tick(s)
        if st is RUNNING:
            self.status = RUNNING
            return RUNNING
        if st is FAILURE and self._recovered(s):
            self.status = RUNNING
            return RUNNING
        return self._settle(st)

    def _recovered(self, s: State) -> bool:
        """On a FAILURE of the child: True when it re-opened earlier δF instead of a reset-and-retry."""
        t = self.ctx.t
        failed = [task for task in self.subtasks if task.failed_at == t]
        if not failed:
            return False
        needs: set[Formula] = set()
        for task in failed:
            if task.cause is None:
                return False
            needs |= task.cause
        chosen: dict[int, tuple[RecoverFinally, RecoverTask, tuple[RecoverFinally, ...]]] = {}
        for c in sorted(needs, key=to_infix):
            pick = self._target(c, s)
            if pick is None:
                return False
            chosen.setdefault(id(pick[0]), pick)
        picks = list(chosen.values())
        # A target inside another target is reset with it.
        picks = [p for p in picks if not any(q is not p and p[0].id.startswith(q[0].id + ".") for q in picks)]
        names = ", ".join(sorted({task.name for task in failed}))
        for target, _provider, _chain in picks:
            target.reopen(names)
        self.children[0].reset()
        self.waiting = tuple(p[0] for p in picks)
        self.chains = tuple(p[2] for p in picks)
        if self.log is not None:
            self.log.events.append(RecoveryEvent(
                t, self.id, sorted({task.name for task in failed}), sorted(to_infix(c) for c in needs),
                [p[0].id for p in picks], [p[1].name for p in picks]))
        return True

    def _target(self, c: Formula, s: State) -> tuple[RecoverFinally, RecoverTask, tuple[RecoverFinally, ...]] | None:
        """The δF to re-open so that conjunct ``c`` is made true again, with its provider
        task and the δF from it up to the branch point (if one of them fails for good, the
        provider will not be redone); the latest-succeeded provider wins. A provider whose
        action branch could not start now (GC or PrC false) is passed over: re-running it
        would only spend a reset."""
        best = None
        mine = self.id + "."
        for task in self.index.get(c, ()):
            if not task.witnessed or task.id.startswith(mine) or not task.can_start(s):
                continue
            target = -1
            fins = task.fins
            top = len(fins)
            for i, f in enumerate(fins):  # innermost first; stop at the branch point with this δF
                if self.id.startswith(f.id + "."):
                    top = i
                    break
                if f.done and f.status is not FAILURE:
                    target = i  # the outermost that remembers the success
            if target < 0 or fins[target].resets >= fins[target].theta:
                continue
            if best is None or task.succeeded_at > best[1].succeeded_at:
                best = (fins[target], task, fins[target:top])
        return best

    def reopen(self, by: str) -> None:
        """Forget the remembered success and run the child again: one of the θ resets."""
        self.resets += 1
        self.done = False
        self.children[0].reset()
        self.status = RUNNING
        self.reopens += 1
        self.reopened_for = by


def _task_names(f: RecoverFinally) -> str:
    names = [n.name for n in f.children[0].walk() if isinstance(n, TaskDecorator)]
    return names[0] if len(names) == 1 else f"{f.id} ({', '.join(names)})"


def link(root: Node, log: RecoveryLog) -> None:
    """After ids are given: tell every recover node its δF ancestors, subtree tasks, the
    providers of each needed conjunct, and the shared log."""
    tasks: list[RecoverTask] = []
    fins: list[RecoverFinally] = []
    stack: list[tuple[Node, tuple[RecoverFinally, ...]]] = [(root, ())]
    while stack:
        n, above = stack.pop()
        if isinstance(n, RecoverTask):
            n.fins = above
            tasks.append(n)
            continue  # no mission node below a task
        if isinstance(n, RecoverFinally):
            fins.append(n)
            n.log = log
            above = (n, *above)
        for c in n.children:
            stack.append((c, above))
    index: dict[Formula, list[RecoverTask]] = {}
    for task in tasks:
        for c in dict.fromkeys(conjuncts(task.task.postcondition)):
            index.setdefault(c, []).append(task)
    frozen = {c: tuple(ts) for c, ts in index.items()}
    sub: dict[int, list[RecoverTask]] = {id(f): [] for f in fins}
    for task in tasks:
        for f in task.fins:
            sub[id(f)].append(task)
        if not task.fins:
            continue  # nothing would retry it
        needs = dict.fromkeys(conjuncts(task.task.precondition) + conjuncts(task.task.task_constraint))
        links = []
        for c in needs:
            for other in frozen.get(c, ()):
                if other is not task and any(not task.id.startswith(f.id + ".") for f in other.fins):
                    links.append((c, other))
        task.links = tuple(links)
    for f in fins:
        f.subtasks = tuple(sub[id(f)])
        f.index = frozen

"""Mission → behavior tree, per the paper (§4–5) with the repairs of docs/soundness.md.

Three constructions:

``paper``
    The literal tree: δMission over the operator tree (∨ → Selector, ∧ → Parallel,
    U → Sequence, mission F → δF with reset and θ), each task a δPPATask over the PPA
    subtree of the paper's Fig. 2.
``sound`` (default)
    The same shape with the repairs that make every successful trace satisfy the formula
    for the whole mission grammar: mission-level failures stick until a reset; a
    selector starts a non-floating alternative only on its own first tick; a task's
    postcondition branch needs the holding constraint when reached mid-action; the G
    constraints of a finished task stay guarded; and a non-floating right operand of U,
    which no arrangement of nodes can keep, is kept at run time instead: the tree gets a
    δMonitor under its root (:mod:`bt_engine.guard`; ``monitor="never"`` refuses it).
``recover``
    The sound tree whose δF re-open an earlier finished task when a later task fails
    for want of that task's postcondition (bt_engine/recover.py, docs/soundness.md). It
    refuses what ``sound`` refuses, through the same hook, so it gets the δMonitor too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Literal

from .errors import CompileError, MissionGrammarError
from .formula import And, Atom, Const, Formula, Not, Or
from .grammar import MAnd, MFinally, MissionExpr, MOr, MTask, MUntil, Task, floating, iter_tasks
from .guard import MonitorMode, Refusals, guard
from .mission import CONSTRUCTIONS, Mission
from .nodes import (
    Action,
    Condition,
    Context,
    FinallyDecorator,
    LateGuard,
    MissionDecorator,
    Node,
    Parallel,
    PreconditionMemory,
    Selector,
    Sequence,
    TaskDecorator,
)
from .printer import to_infix, to_prefix
from .tree import BehaviorTree
from ._deep import deep
from .recover import RecoverFinally, RecoverTask, RecoveryLog, link

__all__ = ["CONSTRUCTIONS", "Construction", "compile_condition", "compile_mission", "condition_source"]

Construction = Literal["sound", "paper", "recover"]


def condition_source(f: Formula) -> str:
    """Python expression over ``s`` (the state mapping) for a propositional formula."""
    if isinstance(f, Atom):
        return f"s.get({f.name!r}, False)"
    if isinstance(f, Const):
        return "True" if f.value else "False"
    if isinstance(f, Not):
        return f"(not {condition_source(f.arg)})"
    if isinstance(f, And):
        return f"({condition_source(f.left)} and {condition_source(f.right)})"
    if isinstance(f, Or):
        return f"({condition_source(f.left)} or {condition_source(f.right)})"
    raise CompileError(f"not a propositional condition: {to_prefix(f)}")


def compile_condition(f: Formula) -> Callable[[Mapping[str, bool]], bool]:
    """A fast predicate on states for a propositional formula (generated Python)."""
    return eval(f"lambda s: {condition_source(f)}", {"__builtins__": {}})  # noqa: S307 - source built from the AST


# ---------------------------------------------------------------- predicates as closures
#
# The tree's conditions are built from closures rather than generated source: compiling
# source costs ~50 µs per predicate, a 1000-task mission has thousands of them. Each
# combinator below returns a lambda whose body is exactly the expression
# condition_source() would generate for that node — ``s.get(name, False)``, ``not``,
# ``and``, ``or`` — with the names and constants in closure cells instead of literals, so
# it evaluates the same way at the same speed. An operand that is itself an ∧ or ∨ (or
# the ¬ of one) is a call of its own closure.

_PART = {"A": "s.get({}, False)", "N": "(not s.get({}, False))", "V": "{}", "C": "{}(s)"}


def _combinators() -> dict[str, Callable]:
    src = ["def A(a):\n    return lambda s: s.get(a, False)\n",
           "def N(a):\n    return lambda s: (not s.get(a, False))\n",
           "def V(a):\n    return lambda s: a\n",
           "def notC(a):\n    return lambda s: (not a(s))\n"]
    for op in ("and", "or"):
        for k1 in _PART:
            for k2 in _PART:
                src.append(f"def {op}{k1}{k2}(a, b):\n    return lambda s: ({_PART[k1].format('a')} {op} {_PART[k2].format('b')})\n")
    ns: dict[str, Callable] = {}
    exec("".join(src), {"__builtins__": {}}, ns)  # noqa: S102 - fixed source, no input in it
    return ns


_C = _combinators()
_ATOM, _NEG, _NOT_CALL = _C["A"], _C["N"], _C["notC"]
_TRUE_FN, _FALSE_FN = _C["V"](True), _C["V"](False)
_AND = {k1: {k2: _C[f"and{k1}{k2}"] for k2 in _PART} for k1 in _PART}
_OR = {k1: {k2: _C[f"or{k1}{k2}"] for k2 in _PART} for k1 in _PART}


class _Predicates:
    """The predicates of one tree: ``self(f)`` is a function of the state that returns what
    :func:`compile_condition` ``(f)`` returns; atoms and repeated formulas share one."""

    def __init__(self) -> None:
        self.atoms: dict[str, Callable] = {}
        self.negs: dict[str, Callable] = {}
        # id(formula) → its function; the formulas outlive this object (the mission holds them).
        self.memo: dict[int, Callable] = {}
        self.depth = 0
        """The deepest nesting of closure calls so far (0: every predicate is one call)."""

    def __call__(self, f: Formula) -> Callable[[Mapping[str, bool]], bool]:
        t = type(f)
        if t is Atom:
            fn = self.atoms.get(f.name)  # type: ignore[attr-defined]
            if fn is None:
                fn = self.atoms[f.name] = _ATOM(f.name)  # type: ignore[attr-defined]
            return fn
        if t is Const:
            return _TRUE_FN if f.value else _FALSE_FN  # type: ignore[attr-defined]
        if t is Not and type(f.arg) is Atom:  # type: ignore[attr-defined]
            name = f.arg.name  # type: ignore[attr-defined]
            fn = self.negs.get(name)
            if fn is None:
                fn = self.negs[name] = _NEG(name)
            return fn
        fn = self.memo.get(id(f))
        if fn is None:
            kind, v, depth = self.part(f)
            fn = self.memo[id(f)] = v if kind == "C" else _C[kind](v)
            if depth > self.depth:
                self.depth = depth
        return fn

    def part(self, f: Formula) -> tuple[str, Any, int]:
        """How ``f`` appears as an operand — A atom name, N negated atom name, V constant,
        C function — and the nesting of closure calls below it."""
        t = type(f)
        if t is Atom:
            return "A", f.name, 0  # type: ignore[attr-defined]
        if t is Const:
            return "V", f.value, 0  # type: ignore[attr-defined]
        if t is Not:
            a = f.arg  # type: ignore[attr-defined]
            ta = type(a)
            if ta is Atom:
                return "N", a.name, 0
            if ta is Const:
                return "V", not a.value, 0
            k, v, d = self.part(a)
            return "C", _NOT_CALL(v if k == "C" else _C[k](v)), d + 1
        if t is And or t is Or:
            k1, v1, d1 = self.part(f.left)  # type: ignore[attr-defined]
            k2, v2, d2 = self.part(f.right)  # type: ignore[attr-defined]
            return "C", (_AND if t is And else _OR)[k1][k2](v1, v2), (d1 if d1 > d2 else d2) + 1
        return "C", compile_condition(f), 1  # anything else: the reference (or its error)


class _Builder:
    def __init__(self, mission: Mission, construction: Construction, refusals: Refusals | None = None) -> None:
        self.refusals = refusals if refusals is not None else Refusals("never")
        self.m = mission
        self.sound = construction != "paper"
        self.recover = construction == "recover"
        self.ctx = Context()
        self.pred = _Predicates()
        self.built_tasks: list[TaskDecorator] = []  # in build order, so a subtree's tasks are a slice

    def cond(self, f: Formula, role: str) -> Condition:
        return Condition.of(role, f, self.pred(f), self.ctx)

    def task(self, t: Task) -> Node:
        ctx, sound, pred, cond = self.ctx, self.sound, self.pred, self.cond
        g_parts = ([t.global_post, t.global_action] if t.g_global else []) + ([t.holding] if t.g_holding else [])
        guard = None
        if sound:
            guard = LateGuard("HC if late", cond(t.holding, "HC"), ctx)
            post = Parallel("postcondition", (cond(t.global_post, "GC"), cond(t.postcondition, "PoC"), guard), ctx)
        else:
            post = Parallel("postcondition", (cond(t.global_post, "GC"), cond(t.postcondition, "PoC")), ctx)
        action = Action(
            t.action,
            pred(t.postcondition),
            self.m.t_task_max_for(t.action),
            ctx,
            task_name=t.name,
            post_formula=t.postcondition,
        )
        pre = Parallel(
            "GC ∧ F PrC",
            (cond(t.global_action, "GC"), PreconditionMemory("F PrC", cond(t.precondition, "PrC"), ctx)),
            ctx,
        )
        until = Sequence("U", (cond(t.task_constraint, "TC"), Parallel("Action ∧ HC", (action, cond(t.holding, "HC")), ctx)), ctx)
        body = Selector("PPA", (post, Parallel("action branch", (pre, until), ctx)), ctx)
        if self.recover:
            deco: TaskDecorator = RecoverTask(t.name, body, ctx, task=t, obligations=[pred(part) for part in g_parts])
        else:
            deco = TaskDecorator(t.name, body, ctx, task=t, sound=sound,
                                 obligations=[pred(part) for part in g_parts] if sound else ())
        if guard is not None:
            guard.task = deco
        self.built_tasks.append(deco)
        return deco

    def mission(self, e: MissionExpr) -> Node:
        ctx, sound = self.ctx, self.sound
        if isinstance(e, MTask):
            return self.task(e.task)
        if isinstance(e, MFinally):
            first = len(self.built_tasks)
            child = self.mission(e.child)
            if self.recover:
                return RecoverFinally("F", child, ctx, self.m.theta, tasks=self.built_tasks[first:])
            return FinallyDecorator("F", child, ctx, self.m.theta, sound=sound,
                                    tasks=self.built_tasks[first:] if sound else [])
        if isinstance(e, MOr):
            kids = (self.mission(e.left), self.mission(e.right))
            flo = (True, floating(e.right)) if sound else None
            return Selector("∨", kids, ctx, sticky=sound, floating=flo)
        if isinstance(e, MAnd):
            return Parallel("∧", (self.mission(e.left), self.mission(e.right)), ctx, sticky=sound)
        if isinstance(e, MUntil):
            if sound and not floating(e.right):
                self.refusals.refuse(e.formula, _unanchored_until(self.m, e))
            return Sequence("U", (self.mission(e.left), self.mission(e.right)), ctx, sticky=sound)
        raise CompileError(f"unknown mission node {e!r}")  # pragma: no cover


def _unanchored_until(m: Mission, e: MUntil) -> MissionGrammarError:
    right = to_prefix(e.right.formula)
    return MissionGrammarError(
        "the right operand of U is a task not under F: the formula anchors it at the step the left "
        "side first succeeds and demands the left side at every earlier step, which no tree can check "
        "when the left side takes time",
        rule="M6/sound",
        subformula=to_prefix(e.formula),
        source=m.source,
        span=e.right.formula.span,
        origin=m.origin,
        hint=f"write U … F ({right if len(right) < 40 else 'task'}), or F (∧ (A) (F (B))) to demand the order; "
        "without --monitor never the tree keeps it at run time (a δMonitor); --construction paper builds the literal "
        "tree anyway",
        counterexample="docs/soundness.md § U with a bare right task",
    )


@deep
def compile_mission(mission: Mission | str, construction: Construction | None = None,
                    monitor: MonitorMode = "auto") -> BehaviorTree:
    """The behavior tree for a mission (or mission text / file path).

    ``construction`` defaults to the mission file's ``construction``, else ``sound``.
    ``monitor``: ``auto`` puts a δMonitor under the root when the construction cannot keep
    some subformula by the tree's shape, ``always`` on any tree, ``never`` refuses such a
    mission with the construction's MissionGrammarError.
    """
    from .mission import load_mission

    m = load_mission(mission) if not isinstance(mission, Mission) else mission
    construction = construction or m.construction or "sound"  # type: ignore[assignment]
    if construction not in CONSTRUCTIONS:
        raise CompileError(f"unknown construction {construction!r}; use 'sound', 'paper' or 'recover'")
    actions: dict[str, Task] = {}
    for t in iter_tasks(m.expr):
        prev = actions.get(t.action)
        if prev is not None and prev.postcondition != t.postcondition:
            raise CompileError(
                f"action {t.action} is used by tasks with different postconditions "
                f"({to_infix(prev.postcondition)} vs {to_infix(t.postcondition)}); Action_X stands for X's postcondition"
            )
        actions[t.action] = t
    b = _Builder(m, construction, Refusals(monitor))
    root = MissionDecorator("mission", guard(b.mission(m.expr), m.formula, b.ctx, b.refusals), b.ctx, m.time_limit)
    tree = BehaviorTree(root, b.ctx, mission=m, construction=construction)
    if b.recover:
        tree.recovery = RecoveryLog()
        link(root, tree.recovery)
    tree.stack_depth += b.pred.depth  # a condition nested n deep is n nested calls below its node
    return tree

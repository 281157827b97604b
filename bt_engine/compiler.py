"""Mission → behavior tree, per the paper (§4–5) with the repairs of docs/soundness.md.

Two constructions:

``paper``
    The literal tree: δMission over the operator tree (∨ → Selector, ∧ → Parallel,
    U → Sequence, mission F → δF with reset and θ), each task a δPPATask over the PPA
    subtree of the paper's Fig. 2.
``sound`` (default)
    The same shape with the repairs that make every successful trace satisfy the formula
    for the whole mission grammar: mission-level failures stick until a reset; a
    selector starts a non-floating alternative only on its own first tick; a task's
    postcondition branch needs the holding constraint when reached mid-action; the G
    constraints of a finished task stay guarded; and a non-floating right operand of U is
    refused (no tree can keep the formula's promise there).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Literal

from .errors import CompileError, MissionGrammarError
from .formula import And, Atom, Const, Formula, Not, Or
from .grammar import MAnd, MFinally, MissionExpr, MOr, MTask, MUntil, Task, floating, iter_tasks
from .mission import Mission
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

__all__ = ["Construction", "compile_condition", "compile_mission", "condition_source"]

Construction = Literal["sound", "paper"]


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


def _never(s: Mapping[str, bool]) -> bool:  # placeholder until the batch compile below
    raise RuntimeError("condition used before the tree was finished")


class _Builder:
    def __init__(self, mission: Mission, construction: Construction) -> None:
        self.m = mission
        self.sound = construction == "sound"
        self.ctx = Context()
        # Conditions are compiled in one batch at the end: one eval for the whole tree is far
        # cheaper than one per condition (a 1000-task mission has 7000 of them).
        self.pending: dict[str, list[Callable[[Callable], None]]] = {}
        self.built_tasks: list[TaskDecorator] = []  # in build order, so a subtree's tasks are a slice

    def fn(self, f: Formula, assign: Callable[[Callable], None]) -> None:
        """Ask for the predicate of ``f``; ``assign`` receives it after :meth:`finish`."""
        self.pending.setdefault(condition_source(f), []).append(assign)

    def finish(self) -> None:
        """Compile every requested predicate at once and hand each to whoever asked."""
        sources = list(self.pending)
        if not sources:
            return
        fns = eval("(" + ",".join(f"lambda s: {src}" for src in sources) + ",)", {"__builtins__": {}})  # noqa: S307
        for src, fn in zip(sources, fns):
            for assign in self.pending[src]:
                assign(fn)

    def cond(self, f: Formula, role: str) -> Condition:
        text = to_infix(f)
        node = Condition(f"{role}: {text}", _never, text, self.ctx)
        self.fn(f, lambda fn, node=node: setattr(node, "fn", fn))
        return node

    def task(self, t: Task) -> Node:
        ctx, sound = self.ctx, self.sound
        g_parts = ([t.global_post, t.global_action] if t.g_global else []) + ([t.holding] if t.g_holding else [])
        # The task decorator is created first so that the late guard can point at it.
        post_children: list[Node] = [self.cond(t.global_post, "GC"), self.cond(t.postcondition, "PoC")]
        guard = None
        if sound:
            guard = LateGuard("HC if late", self.cond(t.holding, "HC"), ctx)
            post_children.append(guard)
        post = Parallel("postcondition", post_children, ctx)
        action = Action(
            t.action,
            _never,
            self.m.t_task_max_for(t.action),
            ctx,
            task_name=t.name,
            post_text=to_infix(t.postcondition),
        )
        self.fn(t.postcondition, lambda fn, a=action: setattr(a, "poc", fn))
        pre = Parallel(
            "GC ∧ F PrC",
            [self.cond(t.global_action, "GC"), PreconditionMemory("F PrC", self.cond(t.precondition, "PrC"), ctx)],
            ctx,
        )
        until = Sequence("U", [self.cond(t.task_constraint, "TC"), Parallel("Action ∧ HC", [action, self.cond(t.holding, "HC")], ctx)], ctx)
        body = Selector("PPA", [post, Parallel("action branch", [pre, until], ctx)], ctx)
        deco = TaskDecorator(t.name, body, ctx, task=t, sound=sound)
        if sound and g_parts:
            slots: list = [None] * len(g_parts)
            for i, part in enumerate(g_parts):
                def put(fn, i=i, deco=deco, slots=slots):
                    slots[i] = fn
                    if all(x is not None for x in slots):
                        deco.obligations = tuple(slots)
                self.fn(part, put)
            deco.obligations = (_never,) * len(g_parts)  # non-empty now: F decorators collect this task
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
            return FinallyDecorator("F", child, ctx, self.m.theta, sound=sound,
                                    tasks=self.built_tasks[first:] if sound else [])
        if isinstance(e, MOr):
            kids = [self.mission(e.left), self.mission(e.right)]
            flo = (True, floating(e.right)) if sound else None
            return Selector("∨", kids, ctx, sticky=sound, floating=flo)
        if isinstance(e, MAnd):
            return Parallel("∧", [self.mission(e.left), self.mission(e.right)], ctx, sticky=sound)
        if isinstance(e, MUntil):
            if sound and not floating(e.right):
                raise _unanchored_until(self.m, e)
            return Sequence("U", [self.mission(e.left), self.mission(e.right)], ctx, sticky=sound)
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
        "--construction paper builds the literal tree anyway",
        counterexample="docs/soundness.md § U with a bare right task",
    )


@deep
def compile_mission(mission: Mission | str, construction: Construction = "sound") -> BehaviorTree:
    """The behavior tree for a mission (or mission text / file path)."""
    from .mission import load_mission

    m = load_mission(mission) if not isinstance(mission, Mission) else mission
    if construction not in ("sound", "paper"):
        raise CompileError(f"unknown construction {construction!r}; use 'sound' or 'paper'")
    actions: dict[str, Task] = {}
    for t in iter_tasks(m.expr):
        prev = actions.get(t.action)
        if prev is not None and prev.postcondition != t.postcondition:
            raise CompileError(
                f"action {t.action} is used by tasks with different postconditions "
                f"({to_infix(prev.postcondition)} vs {to_infix(t.postcondition)}); Action_X stands for X's postcondition"
            )
        actions[t.action] = t
    b = _Builder(m, construction)
    root = MissionDecorator("mission", b.mission(m.expr), b.ctx, m.time_limit)
    b.finish()
    return BehaviorTree(root, b.ctx, mission=m, construction=construction)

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

Each construction is a builder class (``_PaperBuilder``, ``_SoundBuilder``,
``_RecoverBuilder``; :data:`_BUILDERS`) whose methods pick the node class of each part —
the tree's shape is written once, in ``_PaperBuilder`` — and hand the named parts of each
task's PPA subtree (a :class:`~bt_engine.nodes.PPA` record) to the nodes that read them.
Conditions are compiled to predicates by :mod:`bt_engine.predicates` (re-exported here).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Literal

from .errors import CompileError, MissionGrammarError
from .formula import Formula
from .grammar import MAnd, MFinally, MissionExpr, MOr, MTask, MUntil, Task, floating, iter_tasks
from .guard import MonitorMode, Refusals, guard
from .mission import CONSTRUCTIONS, Mission
from .nodes import (
    PPA,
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
    SoundFinally,
    SoundTask,
    StickyParallel,
    StickySelector,
    StickySequence,
    TaskDecorator,
)
from .predicates import Predicates, compile_condition, condition_source
from .printer import to_infix, to_prefix
from .tree import BehaviorTree
from ._deep import deep
from .recover import RecoverFinally, RecoverTask, RecoveryLog, link

_Predicates = Predicates  # the name tests and older callers import

__all__ = ["CONSTRUCTIONS", "Construction", "compile_condition", "compile_mission", "condition_source"]

Construction = Literal["sound", "paper", "recover"]


class _PaperBuilder:
    """The ``paper`` construction: the literal tree. Each construction is a builder class
    whose methods pick the node classes; the tree's shape is written once, here."""

    def __init__(self, mission: Mission, refusals: Refusals | None = None) -> None:
        self.refusals = refusals if refusals is not None else Refusals("never")
        self.m = mission
        self.ctx = Context()
        self.pred = Predicates()
        self.built_tasks: list[TaskDecorator] = []  # in build order, so a subtree's tasks are a slice

    def cond(self, f: Formula, role: str) -> Condition:
        return Condition.of(role, f, self.pred(f), self.ctx)

    # ------------------------------------------------------------ a task: the PPA subtree

    def post_branch(self, t: Task) -> tuple[Parallel, Condition, LateGuard | None]:
        """GC ∧ PoC: the postcondition branch, its PoC and (sound) its late guard."""
        poc = self.cond(t.postcondition, "PoC")
        return Parallel("postcondition", (self.cond(t.global_post, "GC"), poc), self.ctx), poc, None

    def ppa(self, t: Task) -> PPA:
        """The PPA subtree of the paper's Fig. 2, its parts named."""
        ctx, cond = self.ctx, self.cond
        post, poc, late = self.post_branch(t)
        action = Action(t.action, self.pred(t.postcondition), self.m.t_task_max_for(t.action), ctx, task_name=t.name,
                        post_formula=t.postcondition)
        gc, prc = cond(t.global_action, "GC"), cond(t.precondition, "PrC")
        memory = PreconditionMemory("F PrC", prc, ctx)
        pre = Parallel("GC ∧ F PrC", (gc, memory), ctx)
        tc, hc = cond(t.task_constraint, "TC"), cond(t.holding, "HC")
        until = Sequence("U", (tc, Parallel("Action ∧ HC", (action, hc), ctx)), ctx)
        branch = Parallel("action branch", (pre, until), ctx)
        body = Selector("PPA", (post, branch), ctx)
        return PPA(root=body, post_branch=post, action_branch=branch, global_constraint=gc, memory=memory,
                   precondition=prc, constraint=tc, action=action, holding=hc, postcondition=poc, late_guard=late)

    def task_node(self, t: Task, parts: PPA) -> TaskDecorator:
        return TaskDecorator(t.name, parts.root, self.ctx, task=t, ppa=parts)

    def task(self, t: Task) -> Node:
        parts = self.ppa(t)
        deco = self.task_node(t, parts)
        if parts.late_guard is not None:
            parts.late_guard.task = deco
        self.built_tasks.append(deco)
        return deco

    def obligations(self, t: Task) -> list[Callable[[Mapping[str, bool]], bool]]:
        """The task's G constraints as predicates (what a finished task keeps guarded)."""
        g_parts = ([t.global_post, t.global_action] if t.g_global else []) + ([t.holding] if t.g_holding else [])
        return [self.pred(part) for part in g_parts]

    # ------------------------------------------------------------ the mission's operators

    def finally_node(self, child: Node, tasks: list[TaskDecorator]) -> Node:
        return FinallyDecorator("F", child, self.ctx, self.m.theta)

    def or_node(self, e: MOr, left: Node, right: Node) -> Node:
        return Selector("∨", (left, right), self.ctx)

    def and_node(self, left: Node, right: Node) -> Node:
        return Parallel("∧", (left, right), self.ctx)

    def check_until(self, e: MUntil) -> None:
        """Hook, before U's operands are built: refuse what the construction cannot keep."""

    def until_node(self, e: MUntil, left: Node, right: Node) -> Node:
        return Sequence("U", (left, right), self.ctx)

    def mission(self, e: MissionExpr) -> Node:
        if isinstance(e, MTask):
            return self.task(e.task)
        if isinstance(e, MFinally):
            first = len(self.built_tasks)
            child = self.mission(e.child)
            return self.finally_node(child, self.built_tasks[first:])
        if isinstance(e, MOr):
            return self.or_node(e, self.mission(e.left), self.mission(e.right))
        if isinstance(e, MAnd):
            return self.and_node(self.mission(e.left), self.mission(e.right))
        if isinstance(e, MUntil):
            self.check_until(e)
            return self.until_node(e, self.mission(e.left), self.mission(e.right))
        raise CompileError(f"unknown mission node {e!r}")  # pragma: no cover

    def finish(self, tree: BehaviorTree) -> None:
        """Hook: after the tree (and its node ids) exist."""


class _SoundBuilder(_PaperBuilder):
    """The ``sound`` construction: the paper's shape with the repairs' node classes
    (sticky mission composites, sound δPPATask and δF, the late guard, non-floating
    alternatives) and a refusal of what no tree can keep (a δMonitor then keeps it)."""

    def post_branch(self, t: Task) -> tuple[Parallel, Condition, LateGuard | None]:
        ctx, cond = self.ctx, self.cond
        late = LateGuard("HC if late", cond(t.holding, "HC"), ctx)
        poc = cond(t.postcondition, "PoC")
        return Parallel("postcondition", (cond(t.global_post, "GC"), poc, late), ctx), poc, late

    def task_node(self, t: Task, parts: PPA) -> TaskDecorator:
        return SoundTask(t.name, parts.root, self.ctx, task=t, obligations=self.obligations(t), ppa=parts)

    def finally_node(self, child: Node, tasks: list[TaskDecorator]) -> Node:
        return SoundFinally("F", child, self.ctx, self.m.theta, tasks=tasks)

    def or_node(self, e: MOr, left: Node, right: Node) -> Node:
        return StickySelector("∨", (left, right), self.ctx, floating=(True, floating(e.right)))

    def and_node(self, left: Node, right: Node) -> Node:
        return StickyParallel("∧", (left, right), self.ctx)

    def check_until(self, e: MUntil) -> None:
        if not floating(e.right):
            self.refusals.refuse(e.formula, _unanchored_until(self.m, e))

    def until_node(self, e: MUntil, left: Node, right: Node) -> Node:
        return StickySequence("U", (left, right), self.ctx)


class _RecoverBuilder(_SoundBuilder):
    """The ``recover`` construction: the sound tree with recover's δPPATask and δF, linked
    once the tree has its ids."""

    def task_node(self, t: Task, parts: PPA) -> TaskDecorator:
        return RecoverTask(t.name, parts.root, self.ctx, task=t, obligations=self.obligations(t), ppa=parts)

    def finally_node(self, child: Node, tasks: list[TaskDecorator]) -> Node:
        return RecoverFinally("F", child, self.ctx, self.m.theta, tasks=tasks)

    def finish(self, tree: BehaviorTree) -> None:
        tree.recovery = RecoveryLog()
        link(tree.root, tree.recovery)


_BUILDERS: dict[str, type[_PaperBuilder]] = {"paper": _PaperBuilder, "sound": _SoundBuilder, "recover": _RecoverBuilder}
"""Construction → its builder (CONSTRUCTIONS names the same three)."""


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
    b = _BUILDERS[construction](m, Refusals(monitor))
    root = MissionDecorator("mission", guard(b.mission(m.expr), m.formula, b.ctx, b.refusals), b.ctx, m.time_limit)
    tree = BehaviorTree(root, b.ctx, mission=m, construction=construction)
    b.finish(tree)
    tree.stack_depth += b.pred.depth  # a condition nested n deep is n nested calls below its node
    return tree

"""Recognise the paper's grammars: PPA tasks (Eq. PPATask, general and reduced form)
and missions (productions M1–M8).

General task form::

    ∨ (∧ (G GC) PoC) (∧ (∧ (G GC) (F PrC)) (U TC (∧ Action (G HC))))

The paper's examples drop the G on GC and HC and the F on PrC; each wrapper is optional
on its own. GC, PoC, PrC, TC and HC are propositional formulas; Action is an atom.

Missions (prefix operators; ∨ weakest, then ∧, then U, then F)::

    M1 Mission ::= L1            M2 Mission ::= ∨ Mission L1
    M3 L1 ::= L2                 M4 L1 ::= ∧ L1 L2
    M5 L2 ::= L3                 M6 L2 ::= U L2 L3
    M7 L3 ::= F (Mission)        M8 L3 ::= (PPATask)

One extension: the right operand of U may itself be a U, as in the paper's own
Ψ^KD = U (F ψKey) (U F ψDoor F ψPrize), which M6 read literally would refuse.

The authors' notation (their LTLf2BT code) is read too, each time with a
:class:`NotationNote`, never silently:

* *action-is-postcondition*: the atom after ``U TC`` is the task's postcondition atom
  itself (``(G(d) & b) | ((G(d) & a) & (c U (b & G(d))))``); it is read as
  ``Action_b``. In every trace ``Action_b`` ⇔ ``b`` (the tree records an action atom as
  its postcondition), so the formula means the same.
* *global-constraint-outside*: ``G(GC)`` (or GC) stands outside the disjunction,
  ``G(c) & (a | (b & (d U (a & G(c)))))``; it is distributed into both branches
  (A ∧ (B ∨ C) ≡ (A ∧ B) ∨ (A ∧ C)). No mission ∧ has a G or a proposition as its left
  operand, so the shape is never ambiguous.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from .errors import MissionGrammarError, Span
from .formula import And, Atom, Binary, Const, Finally, Formula, Globally, Next, Not, Or, Unary, Until, is_propositional
from .printer import to_prefix
from ._deep import deep

__all__ = [
    "MAnd",
    "MFinally",
    "MOr",
    "MTask",
    "MUntil",
    "MissionExpr",
    "NotationNote",
    "Task",
    "floating",
    "iter_tasks",
    "match_task",
    "recognise_mission",
    "recognise_mission_notes",
    "recognise_task",
]


@dataclass(frozen=True, slots=True)
class Task:
    """One PPA task: its conditions and which optional temporal wrappers it uses."""

    name: str
    formula: Formula
    action: str
    postcondition: Formula
    precondition: Formula
    global_post: Formula
    global_action: Formula
    task_constraint: Formula
    holding: Formula
    g_global: bool = False
    f_precondition: bool = False
    g_holding: bool = False
    notes: tuple[NotationNote, ...] = ()
    """How the written formula was read (the authors' notation); empty for the paper's."""
    written: Formula | None = None
    """The formula as written, when ``formula`` is its normal form (``notes`` say why)."""

    @property
    def general_form(self) -> bool:
        """True when any of G GC, F PrC, G HC is written out."""
        return self.g_global or self.f_precondition or self.g_holding


@dataclass(frozen=True, slots=True)
class NotationNote:
    """One reading of the authors' notation: which rule, what it says, where it was written."""

    rule: str  # "action-is-postcondition" or "global-constraint-outside"
    message: str
    span: Span | None = None


@dataclass(frozen=True, slots=True)
class MissionExpr:
    """A node of the mission's expression tree over tasks."""

    formula: Formula


@dataclass(frozen=True, slots=True)
class MTask(MissionExpr):
    """A PPA task used directly (M8)."""

    task: Task


@dataclass(frozen=True, slots=True)
class MFinally(MissionExpr):
    """F (Mission) (M7)."""

    child: MissionExpr


@dataclass(frozen=True, slots=True)
class MOr(MissionExpr):
    """∨ Mission L1 (M2)."""

    left: MissionExpr
    right: MissionExpr


@dataclass(frozen=True, slots=True)
class MAnd(MissionExpr):
    """∧ L1 L2 (M4)."""

    left: MissionExpr
    right: MissionExpr


@dataclass(frozen=True, slots=True)
class MUntil(MissionExpr):
    """U L2 L3 (M6)."""

    left: MissionExpr
    right: MissionExpr


def iter_tasks(e: MissionExpr) -> Iterator[Task]:
    """The tasks of a mission, left to right (iterative: deep missions cost O(size))."""
    stack = [e]
    while stack:
        x = stack.pop()
        if isinstance(x, MTask):
            yield x.task
        elif isinstance(x, MFinally):
            stack.append(x.child)
        else:
            stack.append(x.right)  # type: ignore[attr-defined]
            stack.append(x.left)  # type: ignore[attr-defined]


def floating(e: MissionExpr) -> bool:
    """True when the subformula, holding at some step, also holds at every earlier step.

    F ψ floats; so do ∧ and ∨ of floating parts, and U whose right side floats. A bare
    task does not: it is anchored at the step it starts on.
    """
    if isinstance(e, MFinally):
        return True
    if isinstance(e, MTask):
        return False
    if isinstance(e, MUntil):
        return floating(e.right)
    return floating(e.left) and floating(e.right)  # type: ignore[attr-defined]


# ---------------------------------------------------------------- tasks


class _NoTask(Exception):
    def __init__(self, why: str, at: Formula) -> None:
        self.why = why
        self.at = at


def _prop(f: Formula, role: str) -> Formula:
    if not is_propositional(f):
        raise _NoTask(f"the {role} must be propositional (no X, F, G or U), found {to_prefix(f)}", f)
    return f


def _unwrap(f: Formula, wrapper: type, role: str) -> tuple[Formula, bool]:
    if isinstance(f, wrapper):
        return _prop(f.arg, role), True
    return _prop(f, role), False


def factored(f: Formula) -> bool:
    """True when ``f`` looks like the authors' ``G(GC) ∧ (PoC ∨ (PrC ∧ (TC U …)))`` (cheap test)."""
    if type(f) is not And:
        return False
    r = f.right  # type: ignore[attr-defined]
    return type(r) is Or and type(r.right) is And and type(r.right.right) is Until  # type: ignore[attr-defined]


def _distribute(f: Formula) -> Formula:
    """``∧ GC (∨ PoC (∧ PrC U…))`` → ``∨ (∧ GC PoC) (∧ (∧ GC PrC) U…)``, spans kept."""
    gc, inner = f.left, f.right  # type: ignore[attr-defined]
    act = inner.right
    return Or(And(gc, inner.left, span=inner.left.span), And(And(gc, act.left, span=act.left.span), act.right, span=act.span),
              span=f.span)


def match_task(f: Formula, name: str = "") -> Task:
    """The task when ``f`` has the PPATask shape (or the authors' notation of it, normalised:
    see the module docstring); raises ``_NoTask`` with the first mismatch."""
    notes: list[NotationNote] = []
    written = None
    if factored(f):
        written, f = f, _distribute(f)
        gc = written.left  # type: ignore[attr-defined]
        notes.append(NotationNote(
            "global-constraint-outside",
            f"{to_prefix(gc)} stands outside the task's ∨ (the authors' notation): distributed into both branches",
            written.span))
    if not isinstance(f, Or):
        raise _NoTask(f"a task starts with ∨ (postcondition branch) (action branch), found {_head(f)}", f)
    post, act = f.left, f.right
    if not isinstance(post, And):
        raise _NoTask(f"the postcondition branch must be ∧ GC PoC, found {_head(post)}", post)
    gc_post, g1 = _unwrap(post.left, Globally, "global constraint")
    poc = _prop(post.right, "postcondition")
    if not isinstance(act, And) or not isinstance(act.left, And):
        raise _NoTask(f"the action branch must be ∧ (∧ GC PrC) (U TC (∧ Action HC)), found {_head(act)}", act)
    gc_act, g2 = _unwrap(act.left.left, Globally, "global constraint")
    prc, fpre = _unwrap(act.left.right, Finally, "precondition")
    until = act.right
    if not isinstance(until, Until):
        raise _NoTask(f"the action part must be U TC (∧ Action HC), found {_head(until)}", until)
    tc = _prop(until.left, "task constraint")
    body = until.right
    if not isinstance(body, And):
        raise _NoTask(f"after U TC comes ∧ Action HC, found {_head(body)}", body)
    if not isinstance(body.left, Atom):
        raise _NoTask(f"the action must be an atom such as Action_{name or 'X'}, found {to_prefix(body.left)}", body.left)
    hc, gh = _unwrap(body.right, Globally, "holding constraint")
    if g1 != g2:
        raise _NoTask("use G on the global constraint in both branches or in neither", act.left.left)
    action = body.left.name
    if type(poc) is Atom and poc.name == action and not action.startswith("Action_"):
        action = f"Action_{action}"
        if written is None:
            written = f
        new_body = And(Atom(action, span=body.left.span), body.right, span=body.span)
        f = Or(post, And(act.left, Until(until.left, new_body, span=until.span), span=act.span), span=f.span)
        notes.append(NotationNote(
            "action-is-postcondition",
            f"the action atom {body.left.name} is the task's postcondition (the authors' notation): read as {action}, "
            f"which every trace records as {body.left.name}",
            body.left.span))
    tname = name or action.removeprefix("Action_")
    notes = [NotationNote(n.rule, f"task {tname}: {n.message}", n.span) for n in notes]
    return Task(
        name=tname,
        formula=f,
        action=action,
        postcondition=poc,
        precondition=prc,
        global_post=gc_post,
        global_action=gc_act,
        task_constraint=tc,
        holding=hc,
        g_global=g1,
        f_precondition=fpre,
        g_holding=gh,
        notes=tuple(notes),
        written=written,
    )


def _head(f: Formula) -> str:
    text = to_prefix(f)
    return text if len(text) <= 60 else text[:57] + "…"


def recognise_task(f: Formula, name: str = "", source: str = "", origin: str = "<formula>") -> Task:
    """The PPA task ``f`` is, or a MissionGrammarError saying where it departs from Eq. PPATask."""
    try:
        return match_task(f, name)
    except _NoTask as e:
        raise MissionGrammarError(
            e.why,
            rule="PPATask",
            subformula=to_prefix(f),
            source=source,
            span=e.at.span or f.span,
            origin=origin,
            hint="a task reads ∨ (∧ GC PoC) (∧ (∧ GC PrC) (U TC (∧ Action HC)))",
        ) from None


# ---------------------------------------------------------------- missions


def _condition(f: Formula) -> bool:
    """A propositional formula, or G of one (what a task's branches are made of)."""
    return is_propositional(f.arg if type(f) is Globally else f)  # type: ignore[attr-defined]


def _post_branch(f: Formula) -> bool:
    """``∧ GC PoC`` with G allowed on GC: the left branch of a task, never a mission."""
    return type(f) is And and _condition(f.left) and _condition(f.right)  # type: ignore[attr-defined]


@dataclass(slots=True)
class _Recogniser:
    source: str
    origin: str
    names: dict[Formula, str] = field(default_factory=dict)
    # id(f) → its Task or the _NoTask it raised: each ∨ is matched against the task shape
    # once, though the productions ask for some twice (M2 tries it, M8 uses it). The
    # formulas outlive the recogniser (the mission formula holds them), so ids are unique.
    tried: dict[int, Task | _NoTask] = field(default_factory=dict)
    # id(written task formula) → its normal form, for the tasks written in the authors' notation.
    rewrites: dict[int, Formula] = field(default_factory=dict)
    notes: list[NotationNote] = field(default_factory=list)

    def error(self, f: Formula, rule: str, message: str, hint: str | None = None) -> MissionGrammarError:
        return MissionGrammarError(
            message, rule=rule, subformula=to_prefix(f), source=self.source, span=f.span, origin=self.origin, hint=hint
        )

    def match(self, f: Formula) -> Task | _NoTask:
        """The task ``f`` is, or why it is none."""
        r = self.tried.get(id(f))
        if r is None:
            try:
                r = match_task(f, self.names.get(f, ""))
            except _NoTask as e:
                r = e.with_traceback(None)
            self.tried[id(f)] = r
        return r

    def task(self, f: Formula) -> Task | None:
        r = self.match(f)
        return r if isinstance(r, Task) else None

    def mission(self, f: Formula) -> MissionExpr:
        if isinstance(f, Or) and self.task(f) is None:
            if is_propositional(f.left) or is_propositional(f.right) or _post_branch(f.left):
                return self.l3(f)  # a misshapen task, not a choice of missions: say why
            if isinstance(f.right, Or) and self.task(f.right) is None:
                raise self.error(
                    f.right, "M2",
                    "the right operand of a mission ∨ must be an L1 (∧, U, F or a task), not another ∨",
                    "∨ is left-associative in the mission grammar: write ∨ (∨ A B) C, or wrap the inner ∨ in F (…)",
                )
            return MOr(f, self.mission(f.left), self.l1(f.right))
        return self.l1(f)

    def authors_task(self, f: Formula) -> bool:
        """``∧ GC (∨ …)`` with a propositional or G-wrapped GC: a task in the authors' notation,
        never a mission ∧ (whose left operand is no proposition and no G)."""
        return factored(f) and _condition(f.left)  # type: ignore[attr-defined]

    def l1(self, f: Formula) -> MissionExpr:
        if isinstance(f, And) and not self.authors_task(f):
            if isinstance(f.left, Or) and self.task(f.left) is None:
                raise self.error(
                    f.left, "M4", "the left operand of a mission ∧ must be an L1; a ∨ binds weaker than ∧",
                    "wrap the ∨ in F (…)",
                )
            if isinstance(f.right, (Or, And)) and self.task(f.right) is None:
                raise self.error(
                    f.right, "M4", f"the right operand of a mission ∧ must be an L2 (U, F or a task), found {_head(f.right)}",
                    "∧ is left-associative in the mission grammar: write ∧ (∧ A B) C, or wrap the operand in F (…)",
                )
            return MAnd(f, self.l1(f.left), self.l2(f.right))
        return self.l2(f)

    def l2(self, f: Formula) -> MissionExpr:
        if isinstance(f, Until):
            if isinstance(f.left, (Or, And)) and self.task(f.left) is None:
                raise self.error(
                    f.left, "M6", f"the left operand of a mission U must be an L2 (U, F or a task), found {_head(f.left)}",
                    "U binds tighter than ∧ and ∨: wrap the operand in F (…)",
                )
            if isinstance(f.right, Until):  # the Ψ^KD extension, see the module docstring
                return MUntil(f, self.l2(f.left), self.l2(f.right))
            if isinstance(f.right, (Or, And)) and self.task(f.right) is None:
                raise self.error(
                    f.right, "M6", f"the right operand of a mission U must be an L3 (F (…) or a task), found {_head(f.right)}",
                    "U binds tighter than ∧ and ∨: write ∧ (U A B) C, or wrap the operand in F (…)",
                )
            return MUntil(f, self.l2(f.left), self.l3(f.right))
        return self.l3(f)

    def l3(self, f: Formula) -> MissionExpr:
        if isinstance(f, Finally):
            return MFinally(f, self.mission(f.arg))
        if isinstance(f, Or) or self.authors_task(f):
            r = self.match(f)
            if isinstance(r, Task):
                if r.written is not None and id(f) not in self.rewrites:
                    self.rewrites[id(f)] = r.formula
                    self.notes.extend(r.notes)
                return MTask(f, r)
            raise MissionGrammarError(
                r.why, rule="PPATask", subformula=to_prefix(f), source=self.source,
                span=r.at.span or f.span, origin=self.origin,
                hint="a task reads ∨ (∧ GC PoC) (∧ (∧ GC PrC) (U TC (∧ Action HC)))",
            ) from None
        if isinstance(f, (Atom, Const, Not)) or (isinstance(f, (And,)) and is_propositional(f)):
            raise self.error(
                f, "M8", f"a bare proposition {_head(f)} where a task is required",
                "missions combine PPA tasks ∨ (∧ GC PoC) (∧ (∧ GC PrC) (U TC (∧ Action HC))) with ∨, ∧, U and F; "
                "define the task and use its name",
            )
        if isinstance(f, Next):
            raise self.error(
                f, "M7", "X is not part of the mission grammar: task timing varies, so tasks are ordered with F and U",
                "use U or F (…) to order tasks",
            )
        if isinstance(f, Globally):
            raise self.error(
                f, "M7", "G is not allowed at mission level; it belongs inside a task (G GC, G HC)",
                "put the constraint in each task's global constraint GC",
            )
        raise self.error(f, "M8", f"expected F (mission) or a task, found {_head(f)}")


def _replace(f: Formula, by_id: dict[int, Formula]) -> Formula:
    """``f`` with the subformulas whose ids are in ``by_id`` replaced (spans kept)."""
    memo: dict[int, Formula] = {}

    def go(g: Formula) -> Formula:
        got = by_id.get(id(g))
        if got is not None:
            return got
        done = memo.get(id(g))
        if done is not None:
            return done
        if isinstance(g, Binary):
            left, right = go(g.left), go(g.right)
            out = g if (left is g.left and right is g.right) else type(g)(left, right, span=g.span)
        elif isinstance(g, Unary):
            arg = go(g.arg)
            out = g if arg is g.arg else type(g)(arg, span=g.span)
        else:
            out = g
        memo[id(g)] = out
        return out

    return go(f)


@deep
def recognise_mission_notes(
    f: Formula, names: dict[Formula, str] | None = None, source: str = "", origin: str = "<formula>"
) -> tuple[MissionExpr, list[NotationNote]]:
    """The mission's expression tree and how its authors' notation was read.

    When a task is written in the authors' notation the tree is that of the normalised
    formula (``expr.formula``), in which every task is in the paper's form.
    """
    r = _Recogniser(source, origin, dict(names or {}))
    expr = r.mission(f)
    if not r.rewrites:
        return expr, []
    g = _replace(f, r.rewrites)
    names2 = dict(names or {})
    for written_id, normal in r.rewrites.items():
        task = r.tried.get(written_id)
        if isinstance(task, Task) and task.written is not None and task.written in names2:
            names2[normal] = names2[task.written]
    return _Recogniser(source, origin, names2).mission(g), r.notes


def recognise_mission(
    f: Formula, names: dict[Formula, str] | None = None, source: str = "", origin: str = "<formula>"
) -> MissionExpr:
    """The mission's expression tree, or a MissionGrammarError naming the rule broken.

    ``names`` maps task formulas to the names they were defined under. A task in the
    authors' notation is normalised (``expr.formula`` is then the normalised mission);
    :func:`recognise_mission_notes` also says how.
    """
    return recognise_mission_notes(f, names, source, origin)[0]

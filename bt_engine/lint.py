"""``ltlfbt lint``: what a mission's formula really requires, what the tree enforces
beyond it, and conditions that can never hold. Each rule is documented in docs/lint.md.

Findings carry the file position of what they are about and render as
``file:line:col: level: message`` with indented detail lines.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field

from .predicates import compile_condition
from .formula import And, Atom, Finally, Formula, Not, atoms, subformulas
from .grammar import MAnd, MFinally, MissionExpr, MOr, MTask, MUntil, Task, iter_tasks
from .mission import Mission
from .printer import to_prefix
from .rewrite import RULES, simplify
from .semantics import holds
from ._deep import deep

__all__ = ["Finding", "LINT_RULES", "lint", "named", "ordered_variant", "variant_mission"]

LINT_RULES: dict[str, str] = {
    "weaker-than-tree": "the formula is equivalent to a smaller one that drops a task the tree runs",
    "smaller-formula": "the formula (or a task) is equivalent to a smaller one",
    "unsatisfiable-postcondition": "a task's postcondition contradicts its global constraint: the task never succeeds",
    "unreachable-action": "the postcondition contradicts the holding constraint: the action branch never succeeds",
    "unsatisfiable-precondition": "the precondition contradicts the global constraint: the action never runs",
    "unsatisfiable-task-constraint": "the task constraint is unsatisfiable: the action branch fails at once",
    "vacuous-task": "the postcondition always holds: the task is done before it starts",
    "unsatisfiable-mission": "no trace of a few steps satisfies the mission formula (exact bounded search)",
    "global-constraint-differs": "the two global constraints of a task differ",
    "unknown-proposition": "a proposition not in the mission's declared vocabulary",
    "unbound-action": "an action with no planner declared in [planners]",
    "unknown-planner-action": "[planners] names an action the mission does not have",
    "unused-definition": "a task or definition the mission formula never uses",
    "parallel-dependency": "∧ starts a task whose precondition is another parallel task's postcondition",
    "runtime-monitor": "a subformula no arrangement of the paper's nodes keeps: the tree checks Ψ at run time (δMonitor)",
    "authors-notation": "a task written in the authors' notation, read in the paper's (Action_<PoC>, G(GC) distributed)",
    "normalised-mission": "the mission as compiled, when it was written in the authors' notation",
}

_MAX_EXACT_ATOMS = 16


@dataclass(slots=True)
class Finding:
    """One lint finding."""

    rule: str
    level: str  # "warning" or "info"
    message: str
    origin: str
    line: int
    column: int
    details: list[str] = field(default_factory=list)
    suggestion: str | None = None

    def render(self) -> str:
        """``file:line:col: level: message`` plus indented details."""
        head = f"{self.origin}:{self.line}:{self.column}: {self.level}: {self.message} [{self.rule}]"
        return "\n".join([head, *(f"    {d}" for d in self.details)])

    def as_dict(self) -> dict:
        """JSON-ready."""
        return asdict(self)


def named(f: Formula, names: dict[Formula, str], ascii_only: bool = False) -> str:
    """Prefix text of ``f`` with each known task shown by its name."""
    return to_prefix(f, ascii_only, names)


def _sat(f: Formula) -> bool | None:
    """Propositional satisfiability by enumeration; None when it has too many atoms."""
    names = sorted(atoms(f))
    if len(names) > _MAX_EXACT_ATOMS:
        return None
    fn = compile_condition(f)
    return any(fn(dict(zip(names, bits))) for bits in itertools.product((False, True), repeat=len(names)))


def ordered_variant(e: MissionExpr) -> Formula | None:
    """An order-enforcing formula in the grammar for a U chain: U (F A) R ↦ F (∧ A R')."""
    if not isinstance(e, MUntil):
        return None
    left = e.left.child if isinstance(e.left, MFinally) else e.left
    if isinstance(left, MOr):
        return None
    right = ordered_variant(e.right) if isinstance(e.right, MUntil) else e.right.formula
    if right is None:
        return None
    return Finally(And(left.formula, right))


def _random_traces(m: Mission, count: int, seed: int = 0) -> Iterable[list[dict[str, bool]]]:
    rng = random.Random(seed)
    props = m.propositions
    posts = [(t.action, compile_condition(t.postcondition)) for t in m.tasks]
    for _ in range(count):
        tr = []
        for _ in range(rng.randint(1, 8)):
            s = {p: rng.random() < 0.5 for p in props}
            s.update({a: bool(fn(s)) for a, fn in posts})
            tr.append(s)
        yield tr


def _disagreement(m: Mission, f: Formula, g: Formula, count: int = 3000) -> float:
    diff = sum(holds(f, tr) != holds(g, tr) for tr in _random_traces(m, count))
    return diff / count


class _Linter:
    def __init__(self, m: Mission) -> None:
        self.m = m
        self.tasks = m.tasks
        self.names = {t.formula: t.name for t in self.tasks}
        self.found: list[Finding] = []

    def at(self, name: str, f: Formula | None) -> tuple[int, int]:
        off = f.span.start if f is not None and f.span is not None else 0
        return self.m.position(name, off)

    def add(self, rule: str, level: str, message: str, where: tuple[int, int], details: list[str] | None = None,
            suggestion: str | None = None) -> None:
        self.found.append(Finding(rule, level, message, self.m.origin, where[0], where[1], details or [], suggestion))

    # ---- rules

    def weaker(self) -> None:
        m = self.m
        opaque = set(self.names)
        small, log = simplify(m.formula, opaque)
        if not log:
            return
        used = {t for t in self.tasks if any(g == t.formula for g in subformulas(small))}
        dropped = [t for t in dict.fromkeys(self.tasks) if t not in used]
        rules = ", ".join(dict.fromkeys(f"{RULES[r.rule][0]}" for r in log))
        side = [f"formula:    {named(m.formula, self.names)}", f"equivalent: {named(small, self.names)}   ({rules})"]
        where = self.at("", m.formula)
        if not dropped:
            self.add("smaller-formula", "info", "the mission formula has a smaller equivalent", where, side)
            return
        which = ", ".join(t.name for t in dropped)
        details = side + [f"the tree runs {which} anyway, but a successful run guarantees nothing about "
                          + ("it" if len(dropped) == 1 else "them")]
        suggestion = None
        order = ordered_variant(m.expr)
        if order is not None:
            suggestion = named(order, self.names)
            match = next((k for k, v in m.variants.items() if _same(m, v, order)), None)
            frac = _disagreement(m, m.formula, order)
            details += [
                f"to require the order, write: {suggestion}" + (f"   (variants.{match} in this file)" if match else ""),
                f"  (it differs from the formula on {frac:.0%} of random traces; note that ∧ compiles to a parallel "
                "node, so the later tasks start at once and retry until their preconditions hold)",
            ]
        self.add("weaker-than-tree", "warning",
                 f"the formula does not require {which}: it is equivalent to a formula without "
                 + ("it" if len(dropped) == 1 else "them"),
                 where, details, suggestion)

    def task_conditions(self, t: Task) -> None:
        name = t.name if t.name in self.m.locations or not self.m.locations else ""
        where = self.at(name, t.formula)
        pairs = [
            ("unsatisfiable-postcondition", And(t.global_post, t.postcondition),
             f"task {t.name}: its postcondition {to_prefix(t.postcondition)} contradicts its global constraint "
             f"{to_prefix(t.global_post)}, so the task never succeeds"),
            ("unreachable-action", And(And(t.global_action, t.postcondition), t.holding),
             f"task {t.name}: postcondition {to_prefix(t.postcondition)} and holding constraint {to_prefix(t.holding)} "
             "never hold together, so the action branch never succeeds"),
            ("unsatisfiable-precondition", And(t.global_action, t.precondition),
             f"task {t.name}: its precondition {to_prefix(t.precondition)} can never hold with its global constraint "
             f"{to_prefix(t.global_action)}, so its action never runs"),
            ("unsatisfiable-task-constraint", t.task_constraint,
             f"task {t.name}: its task constraint {to_prefix(t.task_constraint)} never holds, so the action branch "
             "fails at once"),
        ]
        for rule, f, msg in pairs:
            if rule == "unreachable-action" and _sat(And(t.global_post, t.postcondition)) is False:
                continue  # already said: the postcondition itself is unreachable
            if _sat(f) is False:
                self.add(rule, "warning", msg, where)
        if _sat(Not(t.postcondition)) is False:
            self.add("vacuous-task", "warning", f"task {t.name}: its postcondition {to_prefix(t.postcondition)} "
                     "always holds, so it constrains nothing", where)
        if t.global_post != t.global_action:
            self.add("global-constraint-differs", "info",
                     f"task {t.name}: the global constraint is {to_prefix(t.global_post)} in the postcondition branch "
                     f"but {to_prefix(t.global_action)} in the action branch", where,
                     ["Eq. (PPATask) repeats one GC in both branches (the paper's ψHome has ¬NotFire here: a typo)"])
        log = []
        for cond in dict.fromkeys((t.global_post, t.postcondition, t.global_action, t.precondition,
                                   t.task_constraint, t.holding)):
            log += simplify(cond, rules={"double-negation", "idempotence", "absorption", "constants"})[1]
        if log:
            self.add("smaller-formula", "info", f"task {t.name} has a condition with a smaller equivalent", where,
                     [f"{RULES[r.rule][0]}: {to_prefix(r.before)} → {to_prefix(r.after)}" for r in log])

    def satisfiable(self, max_len: int = 6) -> None:
        """unsatisfiable-mission: an exact search over traces of up to ``max_len`` steps."""
        from .monitor import bounded_witness

        m = self.m
        props = m.propositions
        if len(props) > 10:
            return  # 2^n assignments per step: too many to search exactly
        posts = [(t.action, compile_condition(t.postcondition)) for t in self.tasks]
        try:
            witness = bounded_witness(m.formula, props, max_len, lambda s: {a: bool(fn(s)) for a, fn in posts})
        except ValueError:
            return  # too large to search exactly: say nothing rather than guess
        if witness is None:
            self.add("unsatisfiable-mission", "warning",
                     f"no trace of up to {max_len} steps satisfies the mission formula, so the (sound) tree can "
                     "never succeed", self.at("", m.formula),
                     ["the tasks' constraints conflict; `ltlfbt explain` on a trace of a failed run shows where"])

    def vocabulary(self) -> None:
        m = self.m
        if m.vocabulary is not None:
            known = set(m.vocabulary) | set(m.actions)
            for t in self.tasks:
                for g in subformulas(t.formula):
                    if isinstance(g, Atom) and g.name not in known:
                        known.add(g.name)  # once per name
                        self.add("unknown-proposition", "warning",
                                 f"{g.name} is not in the mission's vocabulary (no perception or planner publishes it)",
                                 self.at(t.name if t.name in m.locations else "", g),
                                 [f"vocabulary: {', '.join(m.vocabulary)}"])
        if m.planners is not None:
            for a in m.actions:
                if a not in m.planners:
                    self.add("unbound-action", "warning", f"{a} has no planner in [planners]: its node will be passive "
                             "(RUNNING until the postcondition holds or time runs out)", self.m.position("", 0))
            for a in sorted(set(m.planners) - set(m.actions)):
                self.add("unknown-planner-action", "warning", f"[planners] binds {a}, which no task of the mission has",
                         self.m.position("", 0))
        used = set(self.names.values())
        for name in m.definitions:
            if name not in used:
                self.add("unused-definition", "warning", f"{name} is defined but the mission formula never uses it",
                         self.m.position(name, 0))

    def notation(self) -> None:
        """authors-notation and normalised-mission: how the authors' notation was read."""
        m = self.m
        for note in m.notation:
            off = note.span.start if note.span is not None else 0
            line, col = (note.span.line, note.span.column) if note.span is not None and m.path is not None \
                else m.position("", off)
            self.add("authors-notation", "info", note.message, (line, col))
        if m.notation:
            details = ([f"written:  {to_prefix(m.written)}"] if m.written is not None else []) + [
                f"compiled: {to_prefix(m.formula)}",
                "the two are equivalent on every trace the tree records (Action_X is recorded as X's postcondition)"]
            self.add("normalised-mission", "info", "the mission is compiled in the paper's notation as",
                     self.at("", m.formula), details)

    def monitored(self, construction: str | None) -> None:
        """runtime-monitor: the subformulas the construction keeps only by checking Ψ at run time."""
        from .compiler import compile_mission
        from .errors import LtlfbtError
        from .guard import MonitorDecorator

        try:
            tree = compile_mission(self.m, construction)  # type: ignore[arg-type]
        except LtlfbtError:
            return  # compile reports it
        node = next((n for n in tree.root.children if isinstance(n, MonitorDecorator)), None)
        for u in node.unkept if node is not None else ():
            self.add("runtime-monitor", "info",
                     f"{named(u.formula, self.names)} needs the runtime monitor [{u.rule}]: {u.why}",
                     self.at("", u.formula),
                     ["the tree gets a δMonitor under δMission: it lets SUCCESS through only when the trace so far "
                      "satisfies the mission formula, keeps the mission running while it still can be satisfied, "
                      "and fails it when it no longer can",
                      "to keep the order by the tree's shape instead, put the right operand under F: U … F (…)"])

    def parallel(self, e: MissionExpr) -> None:
        if isinstance(e, MAnd):
            left, right = list(iter_tasks(e.left)), list(iter_tasks(e.right))
            for a, b in itertools.chain(((x, y) for x in left for y in right), ((y, x) for x in left for y in right)):
                shared = atoms(b.precondition) & atoms(a.postcondition)
                if shared and b is not a:
                    self.add("parallel-dependency", "info",
                             f"∧ starts {b.name} together with {a.name}, but {b.name}'s precondition "
                             f"{to_prefix(b.precondition)} depends on {a.name}'s postcondition "
                             f"({', '.join(sorted(shared))})", self.at("", e.formula),
                             [f"{b.name}'s action branch fails until {a.name} is done, and each failure uses one of θ = "
                              f"{self.m.theta} retries of the nearest F: raise θ, or sequence them with U in the tree"])
        for child in (getattr(e, "child", None), getattr(e, "left", None), getattr(e, "right", None)):
            if child is not None and not isinstance(child, MTask):
                self.parallel(child)


def _variant_formula(m: Mission, text: str) -> Formula:
    """A variant's formula, with the mission's task names replaced by their tasks."""
    from .errors import ParseError
    from .parser import parse_document, substitute

    doc = parse_document(text, origin=m.origin)
    if doc.formula is None:
        raise ParseError("the variant has no formula", origin=m.origin)
    return substitute(doc.formula, m.definitions)


def _same(m: Mission, text: str, f: Formula) -> bool:
    from .errors import LtlfbtError

    try:
        return _variant_formula(m, text) == f
    except LtlfbtError:
        return False


@deep
def lint(m: Mission, construction: str | None = "sound") -> list[Finding]:
    """Every finding for ``m``, mission-level first (``construction``: the tree it is compiled to;
    None: the mission file's, else sound)."""
    L = _Linter(m)
    L.notation()
    L.monitored(construction)
    L.weaker()
    L.parallel(m.expr)
    for t in dict.fromkeys(L.tasks):
        L.task_conditions(t)
    if not any(f.level == "warning" for f in L.found if f.rule.startswith(("unsatisfiable", "unreachable"))):
        L.satisfiable()
    L.vocabulary()
    return L.found


def variant_mission(m: Mission, name: str) -> Mission:
    """The mission with its formula replaced by ``variants.NAME`` (same tasks and limits)."""
    from dataclasses import replace

    from .errors import MissionFileError, MissionGrammarError, ParseError
    from .grammar import recognise_mission

    if name not in m.variants:
        known = ", ".join(sorted(m.variants)) or "none"
        raise MissionFileError(f"no variant {name!r} (variants: {known})", origin=m.origin)
    text = m.variants[name]
    names = {f: n for n, f in m.definitions.items()}
    try:
        formula = _variant_formula(m, text)
        expr = recognise_mission(formula, names, text, m.origin)
    except (ParseError, MissionGrammarError) as exc:
        from .mission import _shift

        _shift(exc, m.source, text, m.origin)
        raise
    locations = dict(m.locations)
    from .mission import _locate

    pos = _locate(m.source, text)
    if pos >= 0:
        locations[""] = pos
    return replace(m, name=f"{m.name}.{name}", formula=expr.formula, expr=expr, locations=locations, variants={})



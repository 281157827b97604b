"""δMonitor: runtime verification for the mission shapes no arrangement of the paper's nodes
can keep, so that every mission the grammar allows gets a tree with the guarantee.

The one such shape today is U with a bare task (not under F) on its right, as in the
authors' own ``P3 U P4``: the formula anchors the right task at the step the left side
first succeeds and demands the left side at every earlier step, which no tree can check
while the left side takes time (docs/soundness.md § 4). A construction that cannot keep a
subformula *refuses* it through :meth:`Refusals.refuse`; instead of failing the compile,
the refusal is recorded and the whole mission subtree is put under a
:class:`MonitorDecorator` just below δMission. It feeds the incremental LTLf monitor
(:class:`bt_engine.monitor.Monitor`) the state of every tick, with each action atom
``Action_X`` read as X's postcondition (what the tree records in its trace), and

* lets the subtree's SUCCESS through only when the trace so far satisfies the mission
  formula — so every successful trace satisfies it, by construction;
* keeps the mission RUNNING otherwise (the subtree is ticked on; a later step may satisfy
  the formula), and returns FAILURE once the monitor's verdict is final and false (no
  continuation can satisfy the formula) or when the subtree fails.

Nothing here depends on which construction built the subtree: ``sound``, ``recover`` or
``paper`` (``monitor="always"``) alike.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

from .errors import MissionGrammarError
from .formula import Formula
from .monitor import Monitor, Verdict
from .nodes import Action, Context, Node
from .status import Status

__all__ = ["MonitorDecorator", "MonitorMode", "Refusals", "Unkept", "guard"]

MonitorMode = Literal["auto", "always", "never"]
"""``auto``: a monitor only when the construction refused some subformula; ``always``: on
every tree; ``never``: a refusal is a compile error (the behaviour before monitors)."""

SUCCESS, FAILURE, RUNNING = Status.SUCCESS, Status.FAILURE, Status.RUNNING


@dataclass(frozen=True, slots=True)
class Unkept:
    """A subformula the construction cannot keep by the tree's shape: the rule and why."""

    formula: Formula
    rule: str
    why: str


class Refusals:
    """What a tree builder calls when it cannot keep a subformula (construction-agnostic).

    ``refuse`` raises the builder's error in mode ``never`` and records it otherwise; the
    builder then builds the literal shape and :func:`guard` puts the monitor above it.
    """

    __slots__ = ("mode", "unkept")

    def __init__(self, mode: MonitorMode = "auto") -> None:
        if mode not in ("auto", "always", "never"):
            raise ValueError(f"unknown monitor mode {mode!r}; use auto, always or never")
        self.mode = mode
        self.unkept: list[Unkept] = []

    def refuse(self, formula: Formula, error: MissionGrammarError) -> None:
        """Record that ``formula`` needs the monitor (``error`` says why), or raise it."""
        if self.mode == "never":
            raise error
        self.unkept.append(Unkept(formula, error.rule, error.message))


class _Step:
    """The state of one tick as the monitor reads it: ``Action_X`` is X's postcondition."""

    __slots__ = ("s", "acts")

    def __init__(self, acts: dict[str, Callable[[Mapping[str, bool]], bool]]) -> None:
        self.s: Mapping[str, bool] = {}
        self.acts = acts

    def get(self, name: str, default: bool = False) -> bool:
        fn = self.acts.get(name)
        if fn is not None:
            return bool(fn(self.s))
        return self.s.get(name, default)


class MonitorDecorator(Node):
    """δMonitor: the child's SUCCESS passes only when the trace so far satisfies ``formula``;
    RUNNING while it may still be satisfied, FAILURE once it cannot or the child fails."""

    __slots__ = ("formula", "unkept", "monitor", "verdict", "_step")
    kind = "monitor"

    def __init__(self, name: str, child: Node, ctx: Context, formula: Formula, unkept: tuple[Unkept, ...] = (),
                 actions: dict[str, Callable[[Mapping[str, bool]], bool]] | None = None) -> None:
        Node.__init__(self, name, (child,), ctx)
        self.formula = formula
        self.unkept = tuple(unkept)
        if actions is None:
            actions = {n.name: n.poc for n in child.walk() if isinstance(n, Action)}
        self._step = _Step(dict(actions))
        self.monitor = Monitor(formula)
        self.verdict: Verdict | None = None

    def _clear(self) -> None:
        self.monitor = Monitor(self.formula)
        self.verdict = None

    def tick(self, s: Mapping[str, bool]) -> Status:
        st = self.children[0].tick(s)
        step = self._step
        step.s = s
        v = self.verdict = self.monitor.step(step)  # type: ignore[arg-type]
        if st is SUCCESS:
            st = SUCCESS if v.satisfied else FAILURE if v.final else RUNNING
        elif st is RUNNING and v.final and not v.satisfied:
            st = FAILURE
        self.status = st
        return st


def guard(child: Node, formula: Formula, ctx: Context, refusals: Refusals) -> Node:
    """``child`` under a :class:`MonitorDecorator` when ``refusals`` asks for one, else ``child``."""
    if refusals.mode == "never" or (refusals.mode == "auto" and not refusals.unkept):
        return child
    return MonitorDecorator("monitor", child, ctx, formula, tuple(refusals.unkept))

"""ltlfbt's pure core: LTLf syntax and semantics, the PPA task and mission grammars, the
mission→BT compiler and the BT runtime. No Zenoh, no simulator, no clocks.

>>> import bt_engine as bt
>>> tree = bt.compile_mission("U F (∨ (∧ true a) (∧ (∧ true true) (U true (∧ Action_a true)))) F (∨ (∧ true b) (∧ (∧ true a) (U true (∧ Action_b true))))")
>>> tree.tick({"a": True, "b": True})
<Status.SUCCESS: 'SUCCESS'>
"""

from __future__ import annotations

from .compiler import compile_mission
from .predicates import compile_condition
from .errors import (
    BindingError,
    CompileError,
    LtlfbtError,
    MissionFileError,
    MissionGrammarError,
    ParseError,
    TraceError,
)
from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until
from .grammar import recognise_mission, recognise_task
from .mission import Mission, load_mission
from .monitor import Monitor, Verdict
from .parser import parse, parse_document
from .planning import Feedback, Goal, Planner, PlannerRegistry
from .printer import to_infix, to_prefix
from .prove import ProofResult, prove
from .semantics import Trace, evaluate, holds
from .status import Status
from .tree import BehaviorTree

__all__ = [
    "And", "Atom", "BehaviorTree", "BindingError", "CompileError", "Const", "Feedback", "Finally",
    "Formula", "Globally", "Goal", "LtlfbtError", "Mission", "MissionFileError", "MissionGrammarError",
    "Monitor", "Next", "Not", "Or", "ParseError", "Planner", "PlannerRegistry", "ProofResult", "Status", "Trace",
    "TraceError", "Until", "Verdict", "compile_condition", "compile_mission", "evaluate", "holds",
    "load_mission", "parse", "parse_document", "prove", "recognise_mission", "recognise_task", "to_infix", "to_prefix",
]

"""Missions: a formula over PPA tasks plus the numbers the tree needs (θ, time limits).

A mission comes from a formula text (definitions allowed), from a ``missions/*.toml``
file, or by the name of a mission that ships with ltlfbt (``keydoor``, ``c2h``: the
``missions`` package, found with importlib.resources from any directory)::

    name = "c2h"
    formula = "U F psi_cheese F psi_home"
    theta = 1              # resets a mission-level F may issue
    time_limit = 200       # ticks before δMission fails
    t_task_max = 100       # default per action, in ticks
    construction = "sound" # optional: sound (default), paper or recover
    vocabulary = ["Cheese", "Fire", "Home"]   # optional: what perception/planners publish

    [tasks.psi_cheese]
    formula = "∨ (∧ ¬Fire Cheese) (∧ (∧ ¬Fire True) (U True (∧ Action_Cheese ¬Fire)))"
    t_task_max = 50        # optional, this task's action only
"""

from __future__ import annotations

import importlib.resources
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import MissionFileError, MissionGrammarError, ParseError, Span
from .formula import Atom, Const, Formula, atoms
from .grammar import MissionExpr, NotationNote, Task, iter_tasks, recognise_mission_notes, recognise_task
from .parser import parse_document, substitute
from ._deep import deep

__all__ = ["DEFAULT_THETA", "DEFAULT_TIME_LIMIT", "DEFAULT_T_TASK_MAX", "Mission", "is_mission_ref", "load_mission",
           "mission_file", "shipped_missions"]

DEFAULT_THETA = 1
DEFAULT_TIME_LIMIT = 1000
DEFAULT_T_TASK_MAX = 200

_TOP_KEYS = {"name", "description", "formula", "theta", "time_limit", "t_task_max", "vocabulary", "notes", "tasks",
             "syntax", "variants", "planners", "construction"}
CONSTRUCTIONS = ("sound", "paper", "recover")
"""The tree constructions of bt_engine.compiler, which a mission file may name."""
_TASK_KEYS = {"formula", "t_task_max", "description"}


@dataclass(slots=True)
class Mission:
    """A recognised mission, ready to compile."""

    name: str
    formula: Formula
    expr: MissionExpr
    theta: int = DEFAULT_THETA
    time_limit: int = DEFAULT_TIME_LIMIT
    t_task_max: int = DEFAULT_T_TASK_MAX
    action_t_task_max: dict[str, int] = field(default_factory=dict)
    definitions: dict[str, Formula] = field(default_factory=dict)
    vocabulary: list[str] | None = None
    description: str = ""
    notes: str = ""
    source: str = ""
    origin: str = "<formula>"
    path: Path | None = None
    variants: dict[str, str] = field(default_factory=dict)
    locations: dict[str, int] = field(default_factory=dict)
    """Offset in ``source`` of each formula text: ``""`` the mission's, else the task's name."""
    planners: dict[str, str] | None = None
    """``[planners]``: action → the planner service meant to serve it (for lint)."""
    notation: list[NotationNote] = field(default_factory=list)
    """How tasks written in the authors' notation were read (``formula`` is the normal form)."""
    written: Formula | None = None
    """The mission formula as written, when it differs from ``formula`` (see ``notation``)."""
    construction: str | None = None
    """The file's ``construction`` (sound, paper or recover), used when a caller names none."""

    def position(self, name: str, offset: int = 0) -> tuple[int, int]:
        """1-based (line, column) in ``source`` of ``offset`` within formula text ``name``."""
        pos = self.locations.get(name, 0) + offset
        line = self.source.count("\n", 0, pos) + 1
        col = pos - (self.source.rfind("\n", 0, pos) + 1) + 1
        return line, col

    @property
    def tasks(self) -> list[Task]:
        """The tasks, left to right as they appear in the formula."""
        return list(iter_tasks(self.expr))

    @property
    def actions(self) -> list[str]:
        """Action atoms, each once."""
        return list(dict.fromkeys(t.action for t in self.tasks))

    @property
    def propositions(self) -> list[str]:
        """Every proposition the tree reads (action atoms excluded)."""
        acts = set(self.actions)
        return sorted(atoms(self.formula) - acts)

    def t_task_max_for(self, action: str) -> int:
        """T_TaskMax of ``action`` in ticks."""
        return self.action_t_task_max.get(action, self.t_task_max)


def _check_actions(expr: MissionExpr, source: str, origin: str) -> None:
    tasks = list(iter_tasks(expr))
    acts = {t.action for t in tasks}
    for t in tasks:
        for role, f in (("global constraint", t.global_post), ("global constraint", t.global_action),
                        ("postcondition", t.postcondition), ("precondition", t.precondition),
                        ("task constraint", t.task_constraint), ("holding constraint", t.holding)):
            if type(f) is Const or (type(f) is Atom and f.name not in acts):  # type: ignore[attr-defined]
                continue  # the common cases, without building a set
            used = atoms(f) & acts
            if used:
                name = sorted(used)[0]
                raise MissionGrammarError(
                    f"action atom {name} is used as a {role} of task {t.name}; an action atom only stands "
                    "after U TC (∧ Action HC)",
                    rule="PPATask", source=source, span=f.span, origin=origin,
                    hint=f"use the postcondition of the task whose action is {name} instead",
                )


def _from_formula_text(text: str, origin: str = "<formula>", syntax: str = "auto") -> Mission:
    doc = parse_document(text, syntax, origin)  # type: ignore[arg-type]
    if doc.formula is None:
        raise ParseError("the text defines names but has no mission formula", source=text, origin=origin)
    names = {f: n for n, f in doc.definitions.items()}
    expr, notes = recognise_mission_notes(doc.formula, names, text, origin)
    _check_actions(expr, text, origin)
    return Mission(name="mission", formula=expr.formula, expr=expr, definitions=doc.definitions, source=text, origin=origin,
                   notation=notes, written=doc.formula if notes else None)


def _locate(file_text: str, value: str) -> int:
    """Offset of a one-line TOML string's text in the file, or −1 (multi-line or escaped)."""
    return file_text.find(value) if value and "\n" not in value else -1


def _shift(exc: ParseError | MissionGrammarError, file_text: str, value: str, origin: str) -> None:
    """Point an error inside a TOML string at its place in the file."""
    exc.origin = origin
    pos = _locate(file_text, value)
    if exc.span is None or pos < 0:
        exc.source = value if exc.span else ""
        return
    line0 = file_text.count("\n", 0, pos) + 1
    col0 = pos - (file_text.rfind("\n", 0, pos) + 1) + 1
    s = exc.span
    exc.span = Span(line0 + s.line - 1, col0 + s.column - 1 if s.line == 1 else s.column, pos + s.start, pos + s.end)
    exc.source = file_text


def _shift_note(note: NotationNote, file_text: str, value: str) -> NotationNote:
    """A note about a TOML string's formula, its span moved to the string's place in the file."""
    pos = _locate(file_text, value)
    s = note.span
    if s is None or pos < 0:
        return NotationNote(note.rule, note.message, None)
    line0 = file_text.count("\n", 0, pos) + 1
    col0 = pos - (file_text.rfind("\n", 0, pos) + 1) + 1
    return NotationNote(note.rule, note.message,
                        Span(line0 + s.line - 1, col0 + s.column - 1 if s.line == 1 else s.column, pos + s.start, pos + s.end))


def _int(table: dict[str, Any], key: str, origin: str, default: int, minimum: int = 0) -> int:
    v = table.get(key, default)
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
        raise MissionFileError(f"'{key}' must be a whole number ≥ {minimum}, got {v!r}", origin=origin)
    return v


def _from_file(path: Path) -> Mission:
    """Read, check and recognise one mission file, every error located in it."""
    origin = str(path)
    text, data = _read_toml(path, origin)
    formula_text, syntax, tasks_tbl = _top_level(data, origin)
    tasks = _read_tasks(tasks_tbl, syntax, text, origin)
    expr, formula, written = _read_formula(formula_text, syntax, tasks, text, origin)
    vocab = data.get("vocabulary")
    if vocab is not None and (not isinstance(vocab, list) or not all(isinstance(v, str) for v in vocab)):
        raise MissionFileError("'vocabulary' must be a list of proposition names", origin=origin)
    if (pos := _locate(text, formula_text)) >= 0:
        tasks.locations[""] = pos
    planners = data.get("planners")
    if planners is not None and (not isinstance(planners, dict) or not all(isinstance(v, str) for v in planners.values())):
        raise MissionFileError("'planners' must be a table of Action_X = \"planner name\"", origin=origin)
    construction = data.get("construction")
    if construction is not None and construction not in CONSTRUCTIONS:
        raise MissionFileError(f"'construction' must be one of {', '.join(CONSTRUCTIONS)}, got {construction!r}",
                               origin=origin)
    variants = data.get("variants", {})
    if not isinstance(variants, dict) or not all(isinstance(v, str) for v in variants.values()):
        raise MissionFileError("'variants' must be a table of name = formula strings", origin=origin)
    return Mission(
        name=str(data.get("name", path.stem)),
        formula=formula,
        expr=expr,
        theta=_int(data, "theta", origin, DEFAULT_THETA),
        time_limit=_int(data, "time_limit", origin, DEFAULT_TIME_LIMIT, 1),
        t_task_max=_int(data, "t_task_max", origin, DEFAULT_T_TASK_MAX, 1),
        action_t_task_max=tasks.action_max,
        definitions=tasks.defs,
        vocabulary=vocab,
        description=str(data.get("description", "")),
        notes=str(data.get("notes", "")),
        source=text,
        origin=origin,
        path=path,
        variants=dict(variants),
        locations=tasks.locations,
        planners=dict(planners) if planners is not None else None,
        notation=tasks.notes,
        written=written if formula is not written else None,
        construction=construction,
    )


def _read_toml(path: Path, origin: str) -> tuple[str, dict[str, Any]]:
    """The file's text and its TOML table; a read or TOML error as a MissionFileError at its line."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionFileError(f"cannot read mission file: {exc.strerror or exc}", origin=origin) from None
    except UnicodeDecodeError:
        raise MissionFileError("mission file is not UTF-8 text", origin=origin) from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        line = col = 0
        if "(at line " in msg:
            try:
                tail = msg.rsplit("(at line ", 1)[1].rstrip(")")
                line_s, col_s = tail.split(", column ")
                line, col = int(line_s), int(col_s)
                msg = msg.rsplit(" (at line ", 1)[0]
            except ValueError:
                pass
        raise MissionFileError(f"not valid TOML: {msg}", origin=origin, line=line, column=col) from None


def _top_level(data: dict[str, Any], origin: str) -> tuple[str, str, dict[str, Any]]:
    """The top-level keys checked: (the formula text, the syntax, the tasks table)."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise MissionFileError(f"unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(_TOP_KEYS))}", origin=origin)
    formula_text = data.get("formula")
    if not isinstance(formula_text, str) or not formula_text.strip():
        raise MissionFileError("the mission needs a 'formula' string", origin=origin)
    syntax = data.get("syntax", "auto")
    if syntax not in ("auto", "prefix", "infix"):
        raise MissionFileError(f"'syntax' must be auto, prefix or infix, got {syntax!r}", origin=origin)
    tasks_tbl = data.get("tasks", {})
    if not isinstance(tasks_tbl, dict):
        raise MissionFileError("'tasks' must be a table of [tasks.NAME] sections", origin=origin)
    return formula_text, syntax, tasks_tbl


@dataclass(slots=True)
class _Tasks:
    """What a file's [tasks.NAME] sections give the mission, in the order they are read."""

    defs: dict[str, Formula] = field(default_factory=dict)  # task name → its formula (normal form)
    notes: list[NotationNote] = field(default_factory=list)  # notation notes, located in the file
    names: dict[Formula, str] = field(default_factory=dict)  # formula → the task's name
    locations: dict[str, int] = field(default_factory=dict)  # task name ("" the mission) → offset in the file
    action_max: dict[str, int] = field(default_factory=dict)  # action → its task's t_task_max


def _read_tasks(tasks_tbl: dict[str, Any], syntax: str, text: str, origin: str) -> _Tasks:
    """Recognise each [tasks.NAME] section as a PPA task, in order (a task may use the ones before it)."""
    tasks = _Tasks()
    for tname, tdef in tasks_tbl.items():
        torigin = f"{origin} [tasks.{tname}]"
        if not isinstance(tdef, dict) or not isinstance(tdef.get("formula"), str):
            raise MissionFileError(f"task {tname} needs a 'formula' string", origin=torigin)
        bad = sorted(set(tdef) - _TASK_KEYS)
        if bad:
            raise MissionFileError(f"unknown key(s) {', '.join(bad)} in task {tname}; known: {', '.join(sorted(_TASK_KEYS))}", origin=torigin)
        ftext = tdef["formula"]
        try:
            doc = parse_document(ftext, syntax, origin)
            if doc.formula is None:
                raise ParseError("task formula is empty", origin=origin)
            task = recognise_task(substitute(doc.formula, tasks.defs), tname, ftext, origin)
        except (ParseError, MissionGrammarError) as exc:
            _shift(exc, text, ftext, origin)
            raise
        f = task.formula  # the normal form when the task is in the authors' notation
        tasks.notes += [_shift_note(n, text, ftext) for n in task.notes]
        tasks.defs[tname] = f
        tasks.names[f] = tname
        if (pos := _locate(text, ftext)) >= 0:
            tasks.locations[tname] = pos
        if "t_task_max" in tdef:
            tasks.action_max[task.action] = _int(tdef, "t_task_max", torigin, 0, 1)
    return tasks


def _read_formula(formula_text: str, syntax: str, tasks: _Tasks, text: str,
                  origin: str) -> tuple[MissionExpr, Formula, Formula]:
    """Recognise the mission formula over the tasks: (its mission expression, its formula, the
    formula as written); its notation notes are added to ``tasks.notes``."""
    try:
        doc = parse_document(formula_text, syntax, origin)
        if doc.formula is None:
            raise ParseError("the mission formula is empty", origin=origin)
        tasks.names.update({f: n for n, f in doc.definitions.items()})
        written = substitute(doc.formula, tasks.defs)
        expr, mnotes = recognise_mission_notes(written, tasks.names, formula_text, origin)
        formula = expr.formula
        tasks.notes += [_shift_note(n, text, formula_text) for n in mnotes]
        _check_actions(expr, formula_text, origin)
    except (ParseError, MissionGrammarError) as exc:
        _shift(exc, text, formula_text, origin)
        raise
    return expr, formula, written


@deep
def shipped_missions() -> dict[str, Path]:
    """Name → file of every mission that ships with ltlfbt (none when the ``missions``
    package is not installed, e.g. bt_engine vendored on its own)."""
    try:
        root = importlib.resources.files("missions")
    except ModuleNotFoundError:
        return {}
    return {f.name[: -len(".toml")]: Path(str(f)) for f in root.iterdir() if f.name.endswith(".toml")}


def mission_file(name: str) -> Path:
    """The file of the shipped mission ``name`` (``keydoor``); MissionFileError if there is none."""
    found = shipped_missions().get(name)
    if found is None:
        raise MissionFileError(f"no shipped mission {name!r}; there are: {', '.join(sorted(shipped_missions())) or 'none'}")
    return found


def is_mission_ref(spec: str) -> bool:
    """Does ``spec`` name a mission (a ``.toml`` path, or a shipped mission's name that is no
    file here) rather than a formula? A formula that is just the atom ``keydoor`` would be
    no mission anyway; write it ``(keydoor)``."""
    return spec.endswith(".toml") or (spec in shipped_missions() and not Path(spec).exists())


def load_mission(spec: str | Path | Mission, *, syntax: str = "auto", **overrides: Any) -> Mission:
    """A Mission from a mission file path, a shipped mission's name (``keydoor``), a formula
    text, or a Mission (returned as is).

    ``overrides`` set ``theta``, ``time_limit`` or ``t_task_max`` after loading.
    """
    if isinstance(spec, Mission):
        m = spec
    else:
        p = Path(spec) if isinstance(spec, Path) or (isinstance(spec, str) and spec.endswith(".toml")) else None
        if p is None and isinstance(spec, str) and is_mission_ref(spec):
            p = mission_file(spec)
        if p is not None:
            if not p.exists():
                shipped = ", ".join(sorted(shipped_missions()))
                raise MissionFileError("no such mission file" + (f" (missions that ship with ltlfbt, by name: {shipped})"
                                                                  if shipped else ""), origin=str(p))
            m = _from_file(p)
        else:
            m = _from_formula_text(str(spec), syntax=syntax)
    for k, v in overrides.items():
        if v is not None:
            setattr(m, k, v)
    return m

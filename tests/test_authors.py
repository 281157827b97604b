"""The authors' own task and mission formulas (tests/authors_corpus.py, from their LTLf2BT
repository) compile as written: their notation is read in the paper's, with a note."""

from __future__ import annotations

import io
import random
from contextlib import redirect_stderr, redirect_stdout

import pytest

import bt_engine as bt
from bt_engine.cli import main
from bt_engine.errors import MissionGrammarError
from bt_engine.fuzz import fuzz
from bt_engine.lint import lint

from .authors_corpus import MISSIONS, STRINGS, TASKS

ALL = [(n, t, w) for n, t, w in TASKS] + [(n, t, w) for n, t, w, _ in MISSIONS]


def _trace(m: bt.Mission, rng: random.Random) -> list[dict[str, bool]]:
    """A random trace as the tree records one: Action_X is X's postcondition."""
    posts = [(t.action, bt.compile_condition(t.postcondition)) for t in m.tasks]
    steps = []
    for _ in range(rng.randint(1, 7)):
        s = {p: rng.random() < 0.5 for p in m.propositions}
        s.update({a: bool(fn(s)) for a, fn in posts})
        steps.append(s)
    return steps


@pytest.mark.parametrize("name,text,where", ALL, ids=[n for n, _, _ in ALL])
def test_compiles_as_written(name, text, where):
    """Each task and mission, as the authors wrote it, compiles in both constructions."""
    m = bt.load_mission(text)
    assert len(bt.compile_mission(m)) > 0 and len(bt.compile_mission(m, "paper")) > 0
    assert m.notation and m.written is not None


@pytest.mark.parametrize("name,text,where", TASKS, ids=[n for n, _, _ in TASKS])
def test_action_atom_read_as_action_of_the_postcondition(name, text, where):
    """The action atom is the postcondition: it is read as Action_<PoC>, and said so."""
    m = bt.load_mission(text)
    (task,) = m.tasks
    assert task.action == f"Action_{task.postcondition.name}"
    rules = [n.rule for n in m.notation]
    assert "action-is-postcondition" in rules
    assert ("global-constraint-outside" in rules) == text.startswith("G(")  # the authors' later form


@pytest.mark.parametrize("name,text,where", ALL, ids=[n for n, _, _ in ALL])
def test_the_normal_form_means_what_was_written(name, text, where):
    """On every trace the tree records (Action_X = X's postcondition) the normalised
    mission and the written one agree."""
    m = bt.load_mission(text)
    rng = random.Random(name)
    for _ in range(200):
        tr = _trace(m, rng)
        assert bt.holds(m.formula, tr) == bt.holds(m.written, tr)


@pytest.mark.parametrize("name,text,where,abstract", MISSIONS, ids=[m[0] for m in MISSIONS])
def test_missions_have_no_violation(name, text, where, abstract):
    """The authors' missions, sound construction: every success satisfies Ψ (T U T via the monitor)."""
    m = bt.load_mission(text, time_limit=60, t_task_max=20)
    rep = fuzz(m, 400, "sound", seed=2)
    assert rep.violations == [] and rep.successes > 0
    monitored = bt.compile_mission(m).root.children[0].kind == "monitor"
    assert monitored == (abstract in ("((k) U (l))", "b U v"))  # the bare-task-right-of-U missions


def test_cli_compile_accepts_them_and_says_how_it_read_them():
    """`ltlfbt compile` accepts each formula as written and notes the notation on stderr."""
    for _, text, _ in ALL:
        out, err = io.StringIO(), io.StringIO()
        with redirect_stdout(out), redirect_stderr(err):
            assert main(["compile", text]) == 0
        assert "δMission" in out.getvalue() and "read as Action_" in err.getvalue()


def test_lint_shows_the_normalised_mission():
    """`ltlfbt lint` says where the authors' notation was read and shows the compiled mission."""
    name, text, where, _ = MISSIONS[0]
    found = lint(bt.load_mission(text))
    notes = [f for f in found if f.rule == "authors-notation"]
    assert len(notes) == 4 and all(f.line == 1 for f in notes)
    (norm,) = [f for f in found if f.rule == "normalised-mission"]
    compiled = next(d for d in norm.details if d.startswith("compiled:"))
    assert "Action_poc1" in compiled and "Action_poc2" in compiled
    assert bt.parse(compiled.removeprefix("compiled:").strip()) == bt.load_mission(text).formula


def test_a_mission_file_in_the_authors_notation(tmp_path):
    """Tasks in [tasks.*] in the authors' notation: notes point into the file."""
    p = tmp_path / "authors.toml"
    p.write_text('formula = "F cheese U F home"\nsyntax = "infix"\n\n'
                 f'[tasks.cheese]\nformula = "{TASKS[5][1]}"\n\n[tasks.home]\nformula = "{TASKS[6][1]}"\n',
                 encoding="utf-8")
    m = bt.load_mission(p)
    assert [t.action for t in m.tasks] == ["Action_c", "Action_h"]
    assert {n.span.line for n in m.notation} == {5, 8}
    assert len(bt.compile_mission(m)) > 0


def test_the_older_shapes_are_refused_clearly():
    """The authors' strings that are not PPA tasks (older experiments) get a grammar error, never a crash."""
    older = [t for w, t in STRINGS if w.startswith("mission.py:13")]
    with pytest.raises(MissionGrammarError) as info:
        bt.load_mission(older[0])
    assert info.value.rule == "PPATask"

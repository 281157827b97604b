"""lint rules, the rewrite equivalences, explain's witnesses, and the exact check."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from hypothesis import given, settings

import bt_engine as bt
from bt_engine.explain import explain
from bt_engine.lint import LINT_RULES, lint, variant_mission
from bt_engine.rewrite import RULES, simplify

from .conftest import MISSIONS, ROOT, formulas, traces

NAMES = ["a", "b", "c"]


def task(i: int, gc: str = "true", poc: str | None = None, pre: str = "true", tc: str = "true", hc: str = "true") -> str:
    poc = poc or f"g{i}"
    return f"T{i} := ∨ (∧ {gc} {poc}) (∧ (∧ {gc} {pre}) (U {tc} (∧ Action_{i} {hc})));\n"


def rules_of(text_or_mission) -> set[str]:
    m = text_or_mission if isinstance(text_or_mission, bt.Mission) else bt.load_mission(text_or_mission)
    return {f.rule for f in lint(m)}


# ------------------------------------------------------------------ every rule fires and stays silent when fixed

CASES = {
    "weaker-than-tree": (task(0) + task(1) + "U F T0 F T1", task(0) + task(1) + "F (∧ (T0) (F T1))"),
    "smaller-formula": (task(0, poc="∧ g0 (∨ g0 x)") + "F F T0", task(0) + "F T0"),
    "unsatisfiable-postcondition": (task(0, gc="¬x", poc="∧ g0 x") + "F T0", task(0, gc="¬x", poc="∧ g0 y") + "F T0"),
    "unreachable-action": (task(0, hc="¬g0") + "F T0", task(0, hc="¬x") + "F T0"),
    "unsatisfiable-precondition": (task(0, gc="x", pre="¬x") + "F T0", task(0, gc="x", pre="y") + "F T0"),
    "unsatisfiable-task-constraint": (task(0, tc="∧ y ¬y") + "F T0", task(0, tc="y") + "F T0"),
    "vacuous-task": (task(0, poc="∨ g0 ¬g0") + "F T0", task(0) + "F T0"),
    "global-constraint-differs": (
        "T0 := ∨ (∧ x g0) (∧ (∧ y true) (U true (∧ Action_0 true)));\nF T0", task(0, gc="x") + "F T0"),
    "parallel-dependency": (task(0) + task(1, pre="g0") + "∧ F T0 F T1", task(0) + task(1, pre="z") + "∧ F T0 F T1"),
    "runtime-monitor": (task(0) + task(1) + "U T0 T1", task(0) + task(1) + "U T0 F T1"),
    "authors-notation": ("(G (d) & b) | ((G(d) & a) & (c U (b & G(d))))",
                         "(G (d) & b) | ((G(d) & a) & (c U (Action_b & G(d))))"),
    "normalised-mission": ("G(c) & (a | (b & (d U ((a) & G(c)))))",
                           "(G(c) & a) | ((G(c) & b) & (d U (Action_a & G(c))))"),
}


@pytest.mark.parametrize("rule", sorted(CASES))
def test_rule_fires_and_is_silent_on_the_fix(rule):
    """Each rule fires on its minimal example and not on the fixed version."""
    bad, good = CASES[rule]
    assert rule in rules_of(bad)
    assert rule not in rules_of(good)


def _toml(tmp_path, body: str):
    p = tmp_path / "m.toml"
    p.write_text(body, encoding="utf-8")
    return bt.load_mission(p)


TASK_TOML = '[tasks.t]\nformula = "∨ (∧ ok g) (∧ (∧ ok p) (U true (∧ Action_G ok)))"\n'


def test_unknown_proposition(tmp_path):
    """A proposition outside the declared vocabulary is flagged at its position."""
    m = _toml(tmp_path, 'formula = "F t"\nvocabulary = ["ok", "g"]\n' + TASK_TOML)
    found = [f for f in lint(m) if f.rule == "unknown-proposition"]
    assert [f.message.split()[0] for f in found] == ["p"] and found[0].line == 4
    fixed = _toml(tmp_path, 'formula = "F t"\nvocabulary = ["ok", "g", "p"]\n' + TASK_TOML)
    assert "unknown-proposition" not in rules_of(fixed)


def test_unbound_and_unknown_planner_actions(tmp_path):
    """[planners] must bind every action and only actions."""
    m = _toml(tmp_path, 'formula = "F t"\n[planners]\nAction_H = "x"\n' + TASK_TOML)
    assert {"unbound-action", "unknown-planner-action"} <= rules_of(m)
    fixed = _toml(tmp_path, 'formula = "F t"\n[planners]\nAction_G = "x"\n' + TASK_TOML)
    assert not {"unbound-action", "unknown-planner-action"} & rules_of(fixed)


def test_unused_definition(tmp_path):
    """A task defined but never used."""
    extra = '[tasks.u]\nformula = "∨ (∧ ok h) (∧ (∧ ok p) (U true (∧ Action_H ok)))"\n'
    m = _toml(tmp_path, 'formula = "F t"\n' + TASK_TOML + extra)
    found = [f for f in lint(m) if f.rule == "unused-definition"]
    assert found and "u is defined" in found[0].message and found[0].line == 5
    assert "unused-definition" not in rules_of(_toml(tmp_path, 'formula = "F t"\n' + TASK_TOML))


def test_unsatisfiable_mission_by_bounded_search():
    """Tasks each fine on their own whose combination no trace satisfies (T0's G x vs T1's ¬x)."""
    bad = task(0, gc="G x") + task(1, poc="∧ g1 ¬x") + "∧ (T0) (F T1)"
    found = rules_of(bad)
    assert "unsatisfiable-mission" in found
    assert not {r for r in found if r.startswith("unsatisfiable-") and r != "unsatisfiable-mission"}
    assert "unsatisfiable-mission" not in rules_of(task(0, gc="G x") + task(1) + "∧ (T0) (F T1)")


def test_every_rule_is_documented():
    """docs/lint.md has a section for every rule."""
    doc = (ROOT / "docs" / "lint.md").read_text(encoding="utf-8")
    for rule in LINT_RULES:
        assert f"`{rule}`" in doc, rule


def test_c2h_lint_says_the_cheese_is_not_required():
    """The acceptance check of the issue."""
    m = bt.load_mission(MISSIONS / "c2h.toml")
    f = next(f for f in lint(m) if f.rule == "weaker-than-tree")
    assert "does not require psi_cheese" in f.message
    assert f.suggestion == "F (∧ psi_cheese F psi_home)"
    assert any("variants.ordered" in d for d in f.details)
    assert (f.origin, f.line) == (str(MISSIONS / "c2h.toml"), 5)


def test_ordered_variants_require_the_order():
    """The shipped ordered variants are not weaker than their trees."""
    for name in ("c2h", "keydoor"):
        v = variant_mission(bt.load_mission(MISSIONS / f"{name}.toml"), "ordered")
        assert "weaker-than-tree" not in rules_of(v)


def test_lint_cli_exit_codes(tmp_path):
    """0 with warnings, 1 with --strict, 2 on bad input; --json parses."""
    import json

    run = lambda *a: subprocess.run([sys.executable, "-m", "ltlfbt", "lint", *a], capture_output=True, text=True, cwd=ROOT)  # noqa: E731
    p = run(str(MISSIONS / "c2h.toml"))
    assert p.returncode == 0 and "c2h.toml:5:12: warning:" in p.stdout
    assert run(str(MISSIONS / "c2h.toml"), "--strict").returncode == 1
    assert run(str(MISSIONS / "c2h.toml"), "--variant", "ordered", "--strict").returncode == 0
    data = json.loads(run(str(MISSIONS / "keydoor.toml"), "--json").stdout)
    assert data[0]["rule"] == "weaker-than-tree"
    bad = run("G a")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert run(str(MISSIONS / "c2h.toml"), "--variant", "nope").returncode == 2


# ------------------------------------------------------------------ rewrites are equivalences


@pytest.mark.parametrize("rule", sorted(RULES))
def test_each_rewrite_rule_is_exercised(rule):
    """Every rule has a formula it rewrites."""
    examples = {
        "until-finally": "a U F b", "finally-until": "F (a U b)", "finally-finally": "F F a",
        "globally-globally": "G G a", "double-negation": "!!a", "idempotence": "a & a",
        "absorption": "a & (a | b)", "constants": "a & true",
    }
    _, log = simplify(bt.parse(examples[rule]), rules={rule})
    assert [r.rule for r in log] == [rule]


@settings(max_examples=500, deadline=None)
@given(formulas(names=NAMES, max_leaves=10), traces(NAMES, max_size=7))
def test_rewrites_preserve_holds(f, tr):
    """simplify(f) agrees with f at every position of random traces, and so does each step."""
    g, log = simplify(f)
    table_f, table_g = bt.evaluate(f, tr), bt.evaluate(g, tr)
    assert list(table_f[f]) == list(table_g[g])
    for r in log:
        assert list(bt.evaluate(r.before, tr)[r.before]) == list(bt.evaluate(r.after, tr)[r.after])


# ------------------------------------------------------------------ explain


@settings(max_examples=400, deadline=None)
@given(formulas(names=NAMES, max_leaves=10), traces(NAMES, max_size=7))
def test_explain_reasons_are_true_where_they_say(f, tr):
    """Every reason's subformula has the stated verdict at the stated step; witnesses hold."""
    r = explain(f, tr)
    assert r.value == bt.holds(f, tr)
    for x in r.walk():
        assert bt.holds(x.formula, tr, at=x.step) == x.value
        if x.witness is not None and isinstance(x.formula, (bt.Finally, bt.Until)) and x.value:
            target = x.formula.arg if isinstance(x.formula, bt.Finally) else x.formula.right
            assert bt.holds(target, tr, at=x.witness)
    c = r.culprit()
    assert bt.holds(c.formula, tr, at=c.step) == c.value


def test_explain_cli(tmp_path):
    """explain prints the culprit of a violation and the witnesses of a satisfied formula."""
    t = tmp_path / "t.jsonl"
    t.write_text('{"a": true}\n{"a": false}\n{"b": true}\n', encoding="utf-8")
    run = lambda *a: subprocess.run([sys.executable, "-m", "ltlfbt", "explain", *a], capture_output=True, text=True, cwd=ROOT)  # noqa: E731
    v = run("a U b", str(t))
    assert v.returncode == 1 and "culprit: a is false at step 1" in v.stdout
    s = run("F b", str(t))
    assert s.returncode == 0 and "witness: F b at step 2" in s.stdout
    svg = tmp_path / "why.svg"
    assert run("a U b", str(t), "--svg", str(svg)).returncode == 1
    assert svg.read_text(encoding="utf-8").lstrip().startswith("<?xml")


# ------------------------------------------------------------------ exact check (optional peers)


def test_exact_equivalence_with_mona():
    """ltlf2dfa + MONA (installed by `make setup`) confirm the rewrite and refute a non-equivalence."""
    from bt_engine.exact import available, equivalent

    assert available() is None, available()
    assert shutil.which("mona")
    assert equivalent(bt.parse("(F a) U (F b)"), bt.parse("F b"))
    assert not equivalent(bt.parse("F (a & F b)"), bt.parse("F b"))

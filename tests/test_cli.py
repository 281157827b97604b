"""The `ltlfbt` command as a user runs it: real processes, exit codes, no tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import MISSIONS, ROOT


def ltlfbt(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ltlfbt", *args], input=stdin, capture_output=True, text=True, cwd=ROOT, timeout=300
    )


def no_traceback(p: subprocess.CompletedProcess) -> None:
    assert "Traceback" not in p.stderr and "Traceback" not in p.stdout


def test_help_teaches():
    """--help lists the commands and shows examples."""
    p = ltlfbt("--help")
    assert p.returncode == 0
    for cmd in ("parse", "check", "compile", "verify"):
        assert cmd in p.stdout
    sub = ltlfbt("check", "--help")
    assert "exit" in sub.stdout.lower() and "example" in sub.stdout.lower()


def test_parse_prints_canonical_forms():
    """parse --prefix/--infix/--json."""
    assert ltlfbt("parse", "(F a) U (F b)").stdout.strip() == "U F a F b"
    assert ltlfbt("parse", "--infix", "U F (a) F (b)").stdout.strip() == "F a U F b"
    tree = json.loads(ltlfbt("parse", "--json", "!a & b").stdout)
    assert tree["op"] == "and" and tree["left"] == {"op": "not", "arg": {"op": "atom", "name": "a"}}
    assert ltlfbt("parse", "-", stdin="F (a & G b)\n").stdout.strip() == "F (∧ a G b)"


def test_parse_error_exit_code_and_message():
    """A bad formula: exit 2, the position and a caret on stderr, no traceback."""
    p = ltlfbt("parse", "∨ (∧ ¬Fire Home)(∧ (∧ ¬Fire Cheese) (U True ∧ Action_Home))")
    assert p.returncode == 2
    assert "1:45" in p.stderr and "takes 2 operands" in p.stderr and "^" in p.stderr
    no_traceback(p)


def test_check_exit_codes(tmp_path: Path):
    """check: 0 satisfied, 1 violated, 2 bad input."""
    t = tmp_path / "t.jsonl"
    t.write_text('{"a": true}\n{"b": true, "@t": 1}\n', encoding="utf-8")
    assert ltlfbt("check", "a U b", str(t)).returncode == 0
    v = ltlfbt("check", "G a", str(t))
    assert v.returncode == 1 and "violated" in v.stdout
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"a": true}\n{"a": "yes"}\n', encoding="utf-8")
    b = ltlfbt("check", "G a", str(bad))
    assert b.returncode == 2 and ":2:" in b.stderr
    no_traceback(b)
    assert ltlfbt("check", "G a", str(tmp_path / "missing.jsonl")).returncode == 2
    assert ltlfbt("check", "G (a", str(t)).returncode == 2
    cut = tmp_path / "cut.jsonl"
    cut.write_text('{"a": true}\n{"a": tr', encoding="utf-8")
    assert ltlfbt("check", "G a", str(cut)).returncode == 2


def test_check_with_a_mission_file(tmp_path: Path):
    """check accepts a mission file and uses its formula."""
    t = tmp_path / "t.jsonl"
    t.write_text('{"Cheese": true, "Home": true}\n', encoding="utf-8")
    assert ltlfbt("check", str(MISSIONS / "c2h.toml"), str(t)).returncode == 0


@pytest.mark.parametrize("fmt", ["ascii", "dot", "groot", "json"])
def test_compile_text_formats(fmt):
    """compile prints every text format on stdout."""
    p = ltlfbt("compile", str(MISSIONS / "keydoor.toml"), "--format", fmt)
    assert p.returncode == 0, p.stderr
    assert "Action_KeyStacked" in p.stdout


def test_compile_png_to_file(tmp_path: Path):
    """compile --format png -o writes a PNG."""
    out = tmp_path / "kd.png"
    p = ltlfbt("compile", str(MISSIONS / "keydoor.toml"), "--format", "png", "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compile_grammar_error_exit_2():
    """A formula outside the grammar: the rule on stderr, exit 2."""
    p = ltlfbt("compile", "G a")
    assert p.returncode == 2 and "[M7]" in p.stderr
    no_traceback(p)
    q = ltlfbt("compile", "missions/nope.toml")
    assert q.returncode == 2 and "no such mission file" in q.stderr


def test_verify_counts_and_exit_codes(tmp_path: Path):
    """verify prints the counts; 0 violations for sound, violations and dumps for paper."""
    p = ltlfbt("verify", str(MISSIONS / "c2h.toml"), "--episodes", "300", "--no-progress")
    assert p.returncode == 0, p.stderr
    assert "episodes 300" in p.stdout and "violations 0" in p.stdout
    mission = "T0 := ∨ (∧ true g0) (∧ (∧ true true) (U true (∧ Action_0 h))); T0"
    q = ltlfbt("verify", mission, "--construction", "paper", "--episodes", "2000", "--no-progress",
               "--dump", str(tmp_path / "cex"))
    assert q.returncode == 1 and "counterexample" in q.stdout
    first = sorted((tmp_path / "cex").iterdir())[0]
    # the dumped, shrunk counterexample is a real one: check says violated
    c = ltlfbt("check", "@" + str(first / "mission.txt"), str(first / "shrunk.jsonl"))
    assert c.returncode == 1


def test_verify_random_missions():
    """verify --random-missions fuzzes the grammar."""
    p = ltlfbt("verify", "--random-missions", "20", "--episodes", "400", "--no-progress")
    assert p.returncode == 0 and "random missions" in p.stdout

"""No function over 80 lines outside the tests (#22): a long function is split at its seams
(one helper per sub-command's set-up, per report section, per phase of a run).

A function's length is ``end_lineno - lineno + 1`` of its ``def`` (decorators not counted),
methods and nested functions included. Files still being split are allowed, each with its
reason, until their split lands: then their entry goes (a test fails on a stale entry).
"""

from __future__ import annotations

import ast
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 80
SKIP_DIRS = {"tests", "runs"}  # the tests themselves; run outputs
ALLOWED: dict[str, str] = {}  # file → why it may still hold a long function (none left)


def _sources() -> list[Path]:
    """The repository's Python files outside the tests, hidden folders (.venv, .git) and runs/."""
    out = []
    for folder, dirs, files in os.walk(ROOT):
        top = Path(folder) == ROOT
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and not (top and d in SKIP_DIRS))
        out += [Path(folder, f) for f in sorted(files) if f.endswith(".py")]
    return out


def _long_functions(path: Path) -> list[tuple[str, int, int]]:
    """(name, first line, length) of every function in ``path`` over :data:`LIMIT` lines."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return [(n.name, n.lineno, n.end_lineno - n.lineno + 1) for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) and n.end_lineno - n.lineno + 1 > LIMIT]


def test_no_function_is_over_80_lines():
    """Every function outside tests/ (and the allowed files) has at most 80 lines."""
    long = [f"{p.relative_to(ROOT).as_posix()}:{line} {name} ({n} lines)"
            for p in _sources() if p.relative_to(ROOT).as_posix() not in ALLOWED
            for name, line, n in _long_functions(p)]
    assert not long, f"functions over {LIMIT} lines (split them at their seams):\n" + "\n".join(long)


def test_the_allow_list_is_not_stale():
    """Each allowed file exists and still has a function over 80 lines: once split, its entry goes."""
    stale = [f for f in ALLOWED if not (ROOT / f).is_file() or not _long_functions(ROOT / f)]
    assert not stale, f"no function over {LIMIT} lines left in {', '.join(stale)}: remove it from ALLOWED"


def test_the_walk_sees_the_packages():
    """The walk finds the project's packages (a wrong root would pass vacuously)."""
    tops = {p.relative_to(ROOT).parts[0] for p in _sources()}
    assert {"bt_engine", "experiments", "bench", "services", "ltlfbt"} <= tops

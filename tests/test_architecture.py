"""docs/architecture.md against the code: the floors it draws are the import arrows of the
project's modules (every import, lazy ones included, read from the AST as in
tests/test_import_cycles.py), and perception and planners, which share a floor, do not
import each other."""

from __future__ import annotations

import re

from .conftest import ROOT
from .test_import_cycles import PACKAGES, import_graph

KNOWN_CROSSINGS: dict[tuple[str, str], str] = {}
"""Imports the drawing forbids that the code still makes, each with who owns the fix."""


def floors() -> list[list[str]]:
    """The floors of docs/architecture.md § The floors, top first; a floor of several
    packages (``perception | planners``) lists them all."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    block = text.split("## The floors", 1)[1].split("```", 2)[1]
    out = []
    for line in block.strip("\n").splitlines():
        packages = re.split(r"\s{2,}", line.strip())[0]  # the description follows after a gap
        out.append([p.strip() for p in packages.split("|")])
    return out


def test_the_drawing_names_every_package_once():
    names = [p for floor in floors() for p in floor]
    assert sorted(names) == sorted(PACKAGES) and len(set(names)) == len(names)


def test_every_import_goes_down_a_floor():
    level = {p: i for i, floor in enumerate(floors()) for p in floor}
    wrong = {}
    for mod, deps in import_graph().items():
        for dep in deps:
            a, b = mod.split(".")[0], dep.split(".")[0]
            if a != b and level[b] <= level[a]:
                wrong[(mod, dep)] = "same floor" if level[a] == level[b] else "up a floor"
    new = sorted(k for k in wrong if k not in KNOWN_CROSSINGS)
    assert not new, f"imports that docs/architecture.md's floors forbid: {new}"
    gone = sorted(k for k in KNOWN_CROSSINGS if k not in wrong)
    assert not gone, f"no longer made (take them off KNOWN_CROSSINGS): {gone}"

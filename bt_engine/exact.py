"""Optional exact equivalence of small formulas through ltlf2dfa and MONA (``lint --exact``).

Neither is a dependency of ltlfbt: ltlf2dfa comes with the ``bench`` extra and MONA with the
Debian package ``mona``. Two formulas are equivalent when the DFA of their exclusive-or
accepts nothing.
"""

from __future__ import annotations

import re
import shutil

from .errors import LtlfbtError
from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until, atoms

__all__ = ["available", "equivalent", "to_ltlf2dfa"]


def available() -> str | None:
    """None when ltlf2dfa and mona are both there, else what is missing."""
    try:
        import ltlf2dfa  # noqa: F401
    except ImportError:
        return "ltlf2dfa is not installed (pip install ltlf2dfa, or ltlfbt's bench extra)"
    if shutil.which("mona") is None:
        return "mona is not on PATH (apt-get install mona)"
    return None


def to_ltlf2dfa(f: Formula, rename: dict[str, str]) -> str:
    """ltlf2dfa's infix text for ``f``, atoms renamed to its lowercase identifiers."""
    if isinstance(f, Atom):
        return rename[f.name]
    if isinstance(f, Const):
        return "true" if f.value else "false"
    ops = {Not: "!", Next: "X", Finally: "F", Globally: "G"}
    if type(f) in ops:
        return f"{ops[type(f)]}({to_ltlf2dfa(f.arg, rename)})"  # type: ignore[attr-defined]
    bins = {And: "&", Or: "|", Until: "U"}
    return f"({to_ltlf2dfa(f.left, rename)} {bins[type(f)]} {to_ltlf2dfa(f.right, rename)})"  # type: ignore[attr-defined]


def equivalent(f: Formula, g: Formula) -> bool:
    """True when ``f`` and ``g`` agree on every finite trace (exact, via MONA)."""
    missing = available()
    if missing:
        raise LtlfbtError(f"--exact needs ltlf2dfa and mona: {missing}")
    from ltlf2dfa.parser.ltlf import LTLfParser

    names = sorted(atoms(f) | atoms(g))
    rename = {n: f"p{i}" for i, n in enumerate(names)}
    xor = Or(And(f, Not(g)), And(Not(f), g))
    dot = LTLfParser()(to_ltlf2dfa(xor, rename)).to_dfa()
    if not isinstance(dot, str):
        raise LtlfbtError("ltlf2dfa/mona gave no automaton (it gives up after 30 s)")
    m = re.search(r"node \[shape = doublecircle\];([^\n]*)", dot)
    if m is None:
        raise LtlfbtError("could not read MONA's automaton")
    return not re.search(r"\d", m.group(1))

"""Shared strategies and helpers for the tests."""

from __future__ import annotations

from pathlib import Path

from hypothesis import strategies as st

from bt_engine.formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"

# Names that look like operators or keywords on purpose: the lexer must keep them atoms.
ATOM_NAMES = ["a", "b", "c", "Fire", "Xa", "Until_x", "F1", "Gx", "notably", "android", "Truex", "_u"]


def formulas(max_leaves: int = 12, names: list[str] | None = None) -> st.SearchStrategy[Formula]:
    """Random formulas over ``names`` (default: tricky atom names) and the constants."""
    leaves = st.one_of(
        st.sampled_from(names or ATOM_NAMES).map(Atom),
        st.booleans().map(Const),
    )

    def extend(children: st.SearchStrategy[Formula]) -> st.SearchStrategy[Formula]:
        unary = st.sampled_from([Not, Next, Finally, Globally])
        binary = st.sampled_from([And, Or, Until])
        return st.one_of(
            st.builds(lambda op, a: op(a), unary, children),
            st.builds(lambda op, a, b: op(a, b), binary, children, children),
        )

    return st.recursive(leaves, extend, max_leaves=max_leaves)


def traces(names: list[str], min_size: int = 1, max_size: int = 8) -> st.SearchStrategy[list[dict[str, bool]]]:
    """Random non-empty traces over ``names``."""
    return st.lists(st.fixed_dictionaries({n: st.booleans() for n in names}), min_size=min_size, max_size=max_size)


def pytest_collection_modifyitems(config, items) -> None:
    """Tests marked ``chaos`` (the long fault, fuzz and network runs) are deselected unless
    ``LTLFBT_CHAOS=1`` (``make chaos``), so ``make test`` stays short without skipping."""
    import os

    if os.environ.get("LTLFBT_CHAOS") == "1":
        return
    chaos = [i for i in items if i.get_closest_marker("chaos")]
    if chaos:
        config.hook.pytest_deselected(items=chaos)
        items[:] = [i for i in items if not i.get_closest_marker("chaos")]

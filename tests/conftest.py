"""Shared strategies and helpers for the tests: formula and trace strategies, the key-door
stack (:func:`keydoor_stack`), a Zenoh client session on a stack (:func:`client_session`),
a request to the sim's control queryable (:func:`sim_control`), and the check "the mission
ended SUCCESS and its trace satisfies Ψ" (:func:`assert_mission_succeeded`)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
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


@contextmanager
def keydoor_stack(tmp_path_factory, name: str, seed: int, speed: str = "max") -> Iterator:
    """Router, sim (``seed``, ``speed``), perception and one Fetch planner (``Stack.start_keydoor``)
    logging under a fresh ``tmp_path_factory`` folder ``name``; ended on leaving. For a
    module-scoped ``stack`` fixture: ``with keydoor_stack(tmp_path_factory, "x", seed=1) as st: yield st``."""
    from services.launch import Stack

    st = Stack(tmp_path_factory.mktemp(name))
    try:
        st.start_keydoor(seed=seed, speed=speed)
        yield st
    finally:
        st.close()


def client_session(stack):
    """A Zenoh client session connected to ``stack``'s router only (a context manager; or
    ``.close()`` it)."""
    import zenoh

    from services.common import make_config

    return zenoh.open(make_config("client", [stack.endpoint]))


def sim_control(stack, timeout: float = 30.0, **req) -> dict:
    """One request to ``<ns>/sim/control`` (``op="reset", seed=…``), on a session of its own;
    the sim's first reply, decoded."""
    from services.keys import decode, encode

    with client_session(stack) as s:
        replies = list(s.get(f"{stack.ns}/sim/control", payload=encode("control", **req), timeout=timeout))
    assert replies, f"no reply from {stack.ns}/sim/control to {req}"
    return decode("control_reply", replies[0].ok.payload)


def assert_mission_succeeded(out: Path, mission: Path = MISSIONS / "keydoor.toml", rc: int | None = 0,
                             context: str = "") -> dict:
    """The run in ``out`` ended SUCCESS (with exit code ``rc`` unless None), summary.json says
    its trace satisfies Ψ, trace.jsonl reads back whole (one step per tick) and Ψ of
    ``mission`` holds on it. Returns the summary; ``context`` (a log tail) goes with a failure."""
    from bt_engine import holds, load_mission
    from bt_engine.traceio import read_trace

    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "SUCCESS" and (rc is None or rc == 0), (rc, summary, context)
    assert summary["trace_satisfies"] is True, (summary, context)
    steps = read_trace((out / "trace.jsonl").open(), "trace")
    assert len(steps) == summary["ticks"], (len(steps), summary)
    assert holds(load_mission(mission).formula, steps)
    return summary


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

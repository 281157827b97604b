"""Benchmark 2 — tick: ticks per second of compiled trees, ltlfbt vs the same tree in py_trees 2.6.

Trees: the key-door mission (``missions/keydoor.toml``) and a 100-task mission (a left-deep
∧ chain of ``F (Ti)``, every task ``∨ (∧ NoErr gi) (∧ (∧ NoErr pi) (U ci (∧ Action_i NoErr)))``),
each in both constructions (``paper`` and the default ``sound``).

The py_trees tree is a node-for-node mirror of the compiled one (:func:`mirror`): σ →
``Sequence(memory=False)``, λ → ``Selector(memory=False)``, π → ``Parallel(SuccessOnAll(
synchronise=False))``, κ → a ``Behaviour`` whose ``update`` calls the same compiled
condition on the current state (a shared dict), α → a ``Behaviour`` with the same rule as
:class:`bt_engine.nodes.Action` (SUCCESS when the postcondition holds within T_max, RUNNING
while it does not and time remains, else FAILURE), and every decorator (δMission, δPPATask,
δF, F PrC, the sound construction's late guard) a ``Decorator`` subclass whose ``tick``
follows the bt_engine node line by line, including when it does not tick its child. The
sound construction's sticky composites are subclasses that keep a failure until reset.

States: a precomputed random sequence that keeps both trees RUNNING, so every tick
traverses the same nodes (see :func:`states_for`). Both trees see the same sequence; the
statuses of both are compared tick by tick before timing.

Worker: none (everything runs in this process).
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import REPO, Table, fmt_rate, fmt_ratio

TARGET = 10.0

# ---------------------------------------------------------------- the py_trees mirror


def _py_trees():
    import py_trees

    return py_trees


def mirror(tree) -> tuple[Any, Any, Callable[[], None]]:
    """The py_trees mirror of a compiled tree: (root, env, reset); ``reset.pairs`` lists
    (bt_engine node, py_trees node) for every node. The mirror's classes and the table that
    picks one per bt_engine node class are in :mod:`bench.pytrees_mirror` (imported here,
    so that importing this module needs no py_trees)."""
    from .pytrees_mirror import mirror as build

    return build(tree)


def count_nodes(root) -> int:
    return sum(1 for _ in root.iterate())


# ---------------------------------------------------------------- missions and states


def hundred_task_text(n: int = 100, shape: str = "chain") -> str:
    """``n`` tasks ``Ti := ∨ (∧ NoErr gi) (∧ (∧ NoErr pi) (U ci (∧ Action_i NoErr)))`` under F,
    joined by ∧ as a left-deep chain or a balanced tree (compound right operands under F)."""
    defs = "".join(
        f"T{i} := ∨ (∧ NoErr g{i}) (∧ (∧ NoErr p{i}) (U c{i} (∧ Action_{i} NoErr)));\n" for i in range(n)
    )
    if shape == "chain":
        parts = ["F (T0)"]
        for i in range(1, n):
            parts.insert(0, "∧ (")
            parts.append(f") (F (T{i}))")
        return defs + "".join(parts)

    def bal(lo: int, hi: int) -> str:
        if hi - lo == 1:
            return f"F (T{lo})"
        mid = (lo + hi) // 2
        right = bal(mid, hi)
        return f"∧ ({bal(lo, mid)}) ({right if hi - mid == 1 else f'F ({right})'})"

    return defs + bal(0, n)


def states_for(mission, count: int, seed: int = 7) -> list[dict[str, bool]]:
    """``count`` random states that keep every task of ``mission`` in its action branch.

    Every proposition is a fair coin, except: the global, task and holding constraints of
    every task are made true (here they are atoms or ``true``: NoErr, ci, VisibleKeyDoor …),
    every postcondition false, and every precondition true in the first state (F PrC then
    remembers it). So no node ever halts and both trees tick the same nodes every tick.
    """
    from bt_engine.formula import Atom, Const

    rng = random.Random(seed)
    props = sorted(mission.propositions)
    force_true: set[str] = set()
    force_false: set[str] = set()
    pre: set[str] = set()
    for t in mission.tasks:
        for f in (t.global_post, t.global_action, t.task_constraint, t.holding):
            if isinstance(f, Atom):
                force_true.add(f.name)
            elif not isinstance(f, Const):
                raise ValueError("states_for: constraints must be atoms or constants")
        if not isinstance(t.postcondition, Atom):
            raise ValueError("states_for: postconditions must be atoms")
        force_false.add(t.postcondition.name)
        if isinstance(t.precondition, Atom):
            pre.add(t.precondition.name)
    if force_true & force_false:
        # keydoor: KeyStacked is psi_key's postcondition and psi_door's precondition and constraint,
        # but psi_door is never reached while psi_key runs (U ticks its left side only).
        force_true -= force_false
    out = []
    for i in range(count):
        s = {p: rng.random() < 0.5 for p in props}
        s.update(dict.fromkeys(force_true, True))
        s.update(dict.fromkeys(force_false, False))
        if i == 0:
            s.update({p: True for p in pre if p not in force_false})
        out.append(s)
    return out


# ---------------------------------------------------------------- measuring


def _run_bt(tree, states) -> int:
    """Tick through ``states``; reset and go on when the tree halts. Returns the resets."""
    resets = 0
    tick = tree.tick
    RUNNING = type(tree.status).RUNNING
    for s in states:
        if tick(s) is not RUNNING:
            tree.reset()
            resets += 1
    return resets


def _run_pt(root, env, reset, states) -> int:
    pt = _py_trees()
    RUNNING = pt.common.Status.RUNNING
    resets = 0
    tick_once = root.tick_once
    t = 0
    for s in states:
        env.state = s
        env.t = t
        tick_once()
        t += 1
        if root.status is not RUNNING:
            reset()
            resets += 1
            t = 0
    return resets


def compare(tree, root, env, reset, states) -> tuple[int, int, int]:
    """Tick both from a reset through ``states``; (ticks, root mismatches, node mismatches).

    A node mismatch is a node whose py_trees status is not INVALID and differs from the
    bt_engine node's status after the same tick (py_trees invalidates nodes more often)."""
    pt = _py_trees()
    from bt_engine.status import Status

    tree.reset()
    reset()
    pairs = reset.pairs
    root_bad = node_bad = 0
    for t, s in enumerate(states):
        a = tree.tick(s)
        env.state, env.t = s, t
        root.tick_once()
        if a.value != root.status.value:
            root_bad += 1
        for bn, pn in pairs:
            if pn.status is not pt.common.Status.INVALID and pn.status.value != bn.status.value:
                node_bad += 1
        if a is not Status.RUNNING:
            break
    tree.reset()
    reset()
    return len(states), root_bad, node_bad


def _rates(runs, k: int, budget: float) -> list[float]:
    """Best ticks/s of each ``(run_pass, states, reset)`` over up to ``k`` rounds; in each round
    every contestant makes one pass (interleaved, so that a slow patch of the machine hits
    both), the tree reset (untimed) before each pass. A contestant stops after ``budget`` s."""
    best = [float("inf")] * len(runs)
    spent = [0.0] * len(runs)
    for fn, states, reset in runs:  # warm-up
        reset()
        fn(states[: max(1, len(states) // 10)])
    for _ in range(k):
        for i, (fn, states, reset) in enumerate(runs):
            if spent[i] >= budget:
                continue
            reset()
            t0 = time.perf_counter()
            fn(states)
            dt = time.perf_counter() - t0
            best[i] = min(best[i], dt)
            spent[i] += dt
    for _, _, reset in runs:
        reset()
    return [len(states) / b for (_, states, _), b in zip(runs, best)]


def run(quick: bool = False) -> list[Table]:
    import py_trees  # noqa: F401 - fail early when the peer is missing

    import bt_engine as bt

    k, budget = (2, 1.0) if quick else (30, 20.0)
    n_states = {"keydoor": 300 if quick else 2000, "100 tasks": 30 if quick else 200,
                "100 tasks, balanced": 30 if quick else 200}
    big = 1_000_000_000
    missions = {
        "keydoor": bt.load_mission(str(REPO / "missions" / "keydoor.toml"), time_limit=big, t_task_max=big),
        "100 tasks": bt.load_mission(hundred_task_text(100), time_limit=big, t_task_max=big),
        "100 tasks, balanced": bt.load_mission(hundred_task_text(100, "balanced"), time_limit=big, t_task_max=big),
    }
    t = Table(
        "tick",
        "tick: ticks/s of a compiled tree, ltlfbt vs the same tree in py_trees 2.6",
        ["mission", "construction", "nodes bt", "nodes py_trees", "states", "statuses agree", "ltlfbt ticks/s",
         "py_trees ticks/s", "ltlfbt/py_trees", f"≥ ×{TARGET:.0f}"],
    )
    for label, m in missions.items():
        states = states_for(m, n_states[label])
        for construction in ("paper", "sound"):
            tree = bt.compile_mission(m, construction=construction)
            root, env, reset = mirror(tree)
            n_bt, n_pt = len(tree), count_nodes(root)
            ticks, root_bad, node_bad = compare(tree, root, env, reset, states)
            agree = "yes" if root_bad == node_bad == 0 else f"NO ({root_bad} root, {node_bad} node)"
            res_bt = _run_bt(tree, states)
            tree.reset()
            res_pt = _run_pt(root, env, reset, states)
            reset()
            bt_rate, pt_rate = _rates([(lambda ss: _run_bt(tree, ss), states, tree.reset),
                                       (lambda ss: _run_pt(root, env, reset, ss), states, reset)], k, budget)
            ratio = bt_rate / pt_rate
            halts = "" if res_bt == res_pt == 0 else f" ({res_bt}/{res_pt} halts)"
            t.targets.append((f"tick {label} ({construction}) ≥ ×{TARGET:.0f} py_trees",
                              f"{fmt_rate(bt_rate)} vs {fmt_rate(pt_rate)} ticks/s = {fmt_ratio(ratio)}"
                              + ("" if agree == "yes" else " (statuses differ!)"), ratio >= TARGET and agree == "yes"))
            t.add(label, construction, n_bt, n_pt, f"{len(states)}{halts}", agree, fmt_rate(bt_rate),
                  fmt_rate(pt_rate), fmt_ratio(ratio), "yes" if ratio >= TARGET else "NO")
    t.notes += [
        "keydoor = missions/keydoor.toml; 100 tasks = the left-deep chain ∧ (… ∧ (F (T0)) (F (T1)) …) (F (T99)) "
        "(tree depth ≈ 110) with Ti := ∨ (∧ NoErr gi) (∧ (∧ NoErr pi) (U ci (∧ Action_i NoErr))); "
        "100 tasks, balanced = the same tasks in a balanced ∧ tree (compound right operands under F; depth ≈ 25). "
        "time_limit and t_task_max set to 10⁹ so no timer ends a run.",
        "py_trees ticks with generators: every node a tick visits is yielded up through the generator of each of "
        "its ancestors, so part of its cost per tick grows with nodes × depth; ltlfbt's tick is plain recursion.",
        "States (the same list for both): fair coins, except NoErr, every task constraint and holding constraint "
        "true, every postcondition false, every precondition true in the first state — the trees stay RUNNING "
        "and each tick traverses the same nodes in both (keydoor: U ticks only F ψkey; 100 tasks: all 100 tasks "
        "every tick).",
        "statuses agree: both trees ticked through the states side by side; the root status after every tick and "
        "every py_trees node status that is not INVALID equal the bt_engine node's.",
        f"Ticks/s: best of up to {k} passes through the states (≤ {budget:.0f} s each side) after a warm-up, "
        "ltlfbt and py_trees passes interleaved, the tree reset (untimed) before each pass. ltlfbt: BehaviorTree.tick(state); py_trees: env.state = state, "
        "root.tick_once() (no BehaviourTree wrapper, visitors or blackboard; conditions read a shared dict and "
        "call the same compiled condition functions as ltlfbt).",
        "py_trees mirror: Sequence/Selector(memory=False), Parallel(SuccessOnAll(synchronise=False)); decorators and "
        "leaves are py_trees Decorator/Behaviour subclasses with bt_engine's rules; memories (F PrC latch, δF "
        "resets, α start) are cleared only where bt_engine resets a subtree, not on every py_trees stop(INVALID).",
    ]
    return [t, monitor_table(quick)]


# The authors' T1 U T2 (ppamission.py:434 of their LTLf2BT code; tests/authors_corpus.py), in
# the paper's notation with atom constraints so that states_for keeps it running.
AUTHORS_UNTIL = ("T1 := ∨ (∧ gc1 poc1) (∧ (∧ gc1 prc1) (U tc1 (∧ Action_poc1 gc1)));\n"
                 "T2 := ∨ (∧ gc2 poc2) (∧ (∧ gc2 prc2) (U tc2 (∧ Action_poc2 gc2)));\nU T1 T2")


def monitor_table(quick: bool = False) -> Table:
    """tick-monitor: ticks/s of a tree with the δMonitor beside the same tree without it."""
    import bt_engine as bt

    k, budget = (2, 1.0) if quick else (20, 10.0)
    big = 1_000_000_000
    cases = [
        ("keydoor", str(REPO / "missions" / "keydoor.toml"), "sound", "always", 300 if quick else 2000),
        ("100 tasks", hundred_task_text(100), "sound", "always", 30 if quick else 200),
        ("authors T1 U T2", AUTHORS_UNTIL, "paper", "auto", 300 if quick else 2000),
    ]
    t = Table(
        "tick-monitor",
        "tick: the δMonitor (runtime verification of Ψ) beside the plain tree",
        ["mission", "plain tree", "monitored tree", "states", "plain ticks/s", "monitored ticks/s",
         "monitor µs/tick", "monitored/plain"],
    )
    for label, spec, plain_c, mode, n in cases:
        m = bt.load_mission(spec, time_limit=big, t_task_max=big)
        states = states_for(m, n)
        plain = bt.compile_mission(m, plain_c, monitor="never")
        mon = bt.compile_mission(m, "sound", monitor=mode)
        assert mon.root.children[0].kind == "monitor"
        halts = (_run_bt(plain, states), _run_bt(mon, states))
        plain.reset()
        mon.reset()
        r_plain, r_mon = _rates([(lambda ss: _run_bt(plain, ss), states, plain.reset),
                                 (lambda ss: _run_bt(mon, ss), states, mon.reset)], k, budget)
        h = "" if halts == (0, 0) else f" ({halts[0]}/{halts[1]} halts)"
        t.add(label, f"{plain_c}, {len(plain)} nodes", f"sound + δMonitor, {len(mon)} nodes", f"{len(states)}{h}",
              fmt_rate(r_plain), fmt_rate(r_mon), f"{(1 / r_mon - 1 / r_plain) * 1e6:.1f}", fmt_ratio(r_mon / r_plain))
    t.notes += [
        "plain tree: the same mission without the monitor (keydoor and 100 tasks: the sound tree; the authors' "
        "T1 U T2, which the sound construction keeps only with the monitor: the paper's literal tree, the same "
        "shape). monitored tree: the sound construction with δMonitor under δMission (--monitor always for "
        "keydoor and 100 tasks; by default for T1 U T2).",
        "States: as in the table above (states_for); δMonitor progresses Ψ over the same states each tick, so a "
        "monitored tree may halt where the plain one runs on (halts: plain/monitored, the tree reset each time). "
        "Transitions are memoised per formula: a state and letter seen before cost one dictionary lookup. The "
        "100-task ∧ chain of F is the worst case: its monitor state (a conjunction of 100 disjunctions) passes "
        "256 DNF clauses at once, so the monitor falls back to the DP semantics on the trace seen so far, whose "
        "cost per tick grows with the trace (O(|φ|·t)).",
        f"Ticks/s: best of up to {k} interleaved passes (≤ {budget:.0f} s each side) after a warm-up.",
    ]
    return t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.tick")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--monitor", action="store_true", help="only the δMonitor table, as Markdown")
    a = ap.parse_args(argv)
    if a.monitor:
        print(monitor_table(a.quick).markdown())
        return 0
    for tbl in run(a.quick):
        print(tbl.text(), end="\n\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark 1 — compile: mission text → behavior tree, for missions of 1 … 1000 tasks.

ltlfbt: ``bt.compile_mission(text)`` (parse + recognise + compile) on a text that defines
every task (``T0 := …;`` random PPA tasks from :func:`bt_engine.fuzz.random_task`, seed
fixed) and ends with the mission formula. Two mission shapes: a left-deep chain
``∧ (∧ (F T0) (F T1)) (F T2) …`` (the conjunction of tasks of the issue) and a balanced ∧
tree of the same F(task) leaves. Phase columns: ``bt.parse_document`` (parse),
``bt.load_mission`` (parse + recognise), ``bt.compile_mission`` (everything).

Peer: ltlf2dfa 2.0 (LTLf → DFA through MONA) on the same, fully expanded formula,
``LTLfParser()(infix).to_dfa()``, in a subprocess with a wall-clock timeout per size, sizes
in increasing order, stopping after the first timeout. ltlf2dfa writes one fixed file in
its package directory, so its runs never overlap.

Worker modes (used by the parent through subprocesses)::

    python -m bench.compile --ltlf2dfa FILE        # FILE holds the infix text
    python -m bench.compile --mem SHAPE N [LIMIT]  # peak RSS of compiling an N-task mission
    python -m bench.compile --raised SHAPE N LIMIT # compile time with a raised recursion limit
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

from . import Table, best_of, emit, fmt_ratio, fmt_s, peak_rss_mib, run_worker, to_peer_infix

SIZES = (1, 2, 10, 100, 1000)
QUICK_SIZES = (1, 2, 10, 100, 1000)
SHAPES = ("chain", "balanced")
SHAPE_LABEL = {"chain": "∧ chain", "balanced": "balanced ∧"}
TARGET_S = 0.2
SEED = 1
RAISED_LIMIT = 100_000


def mission_text(n: int, shape: str = "chain", seed: int = SEED) -> str:
    """Definitions of ``n`` random PPA tasks and a mission over ``F (Ti)`` of the given shape."""
    from bt_engine.fuzz import random_task
    from bt_engine.printer import to_prefix

    rng = random.Random(seed)
    defs = "".join(f"T{i} := {to_prefix(random_task(rng, i))};\n" for i in range(n))
    leaves = [f"F (T{i})" for i in range(n)]
    if shape == "chain":
        parts = [leaves[0]]
        for leaf in leaves[1:]:
            parts.insert(0, "∧ (")
            parts.append(f") ({leaf})")
        formula = "".join(parts)
    elif shape == "balanced":
        def bal(lo: int, hi: int) -> str:
            if hi - lo == 1:
                return leaves[lo]
            mid = (lo + hi) // 2
            return f"∧ ({bal(lo, mid)}) ({bal(mid, hi)})"
        formula = bal(0, n)
    else:
        raise ValueError(f"unknown shape {shape!r}")
    return defs + formula


def _measure(fn, k: int, warmup: int, budget: float) -> tuple[float | None, str]:
    """(best seconds, "") or (None, the exception's name) when ``fn`` raises."""
    try:
        t0 = time.perf_counter()
        fn()
        first = time.perf_counter() - t0
    except RecursionError:
        return None, "RecursionError"
    except Exception as exc:  # noqa: BLE001 - reported in the table
        return None, type(exc).__name__
    if first > budget:  # slow: the first run counts as the warm-up and one measurement
        return min(first, best_of(fn, k=1, warmup=0)), ""
    return min(first, best_of(fn, k=k, warmup=max(0, warmup - 1), budget=budget)), ""


# ---------------------------------------------------------------- workers


def _worker_ltlf2dfa(path: str) -> None:
    text = Path(path).read_text(encoding="utf-8")
    from ltlf2dfa.parser.ltlf import LTLfParser

    parser = LTLfParser()
    times, parse_times = [], []
    dot = ""
    budget = 5.0
    while len(times) < 3 and (not times or sum(times) < budget):
        t0 = time.perf_counter()
        f = parser(text)
        t1 = time.perf_counter()
        try:
            dot = f.to_dfa()
        except TypeError:
            # invoke_mona() returns False after MONA's own 30 s timeout; to_dfa then fails.
            emit({"error": "MONA gave up after ltlf2dfa's internal 30 s timeout"})
            return
        t2 = time.perf_counter()
        times.append(t2 - t0)
        parse_times.append(t1 - t0)
    states = {ln.split("->")[0].strip() for ln in dot.splitlines() if "->" in ln and "init" not in ln}
    emit({"seconds": min(times), "parse_seconds": min(parse_times), "runs": len(times), "dfa_states": len(states)})


def _worker_mem(shape: str, n: int, limit: int | None) -> None:
    import bt_engine as bt

    if limit:
        sys.setrecursionlimit(limit)
    text = mission_text(n, shape)
    bt.compile_mission(mission_text(2, shape))  # warm: every lazily built part is built
    before = peak_rss_mib()
    try:
        tree = bt.compile_mission(text)
    except RecursionError:
        emit({"error": "RecursionError"})
        return
    nodes = len(tree)
    peak = peak_rss_mib()
    del tree
    tracemalloc.start()
    tree = bt.compile_mission(text)
    _, traced = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    emit({"before": before, "peak": peak, "traced": traced / 2**20, "nodes": nodes})


def _worker_raised(shape: str, n: int, limit: int) -> None:
    import bt_engine as bt

    sys.setrecursionlimit(limit)
    text = mission_text(n, shape)
    t, err = _measure(lambda: bt.compile_mission(text), k=3, warmup=1, budget=5.0)
    if err:
        emit({"error": err})
        return
    tp, _ = _measure(lambda: bt.parse_document(text), k=3, warmup=1, budget=5.0)
    tl, _ = _measure(lambda: bt.load_mission(text), k=3, warmup=1, budget=5.0)
    emit({"seconds": t, "parse": tp, "load": tl, "nodes": len(bt.compile_mission(text))})


# ---------------------------------------------------------------- the benchmark


def run(quick: bool = False) -> list[Table]:
    import bt_engine as bt

    sizes = QUICK_SIZES if quick else SIZES
    timeout = 20.0 if quick else 60.0
    k, budget = (2, 0.5) if quick else (7, 3.0)

    t = Table(
        "compile",
        "compile: mission text → BT (bt.compile_mission), vs ltlf2dfa 2.0 → DFA",
        ["tasks", "shape", "text KiB", "BT nodes", "parse ms", "+recognise ms", "compile_mission ms",
         f"≤ {TARGET_S} s", "ltlf2dfa s", "ltlf2dfa / ltlfbt"],
    )
    results: dict[tuple[str, int], float | None] = {}
    failed: list[tuple[str, int]] = []
    peer_stop: str | None = None
    peer_cells: dict[int, tuple[str, str]] = {}
    for n in sizes:
        # ltlf2dfa first (one at a time; it is the slow one), on the chain formula (n ≤ 2: same as balanced).
        text = mission_text(n, "chain")
        if peer_stop is not None:
            peer_cells[n] = (f"not run ({peer_stop})", "—")
        else:
            try:
                m = bt.load_mission(text)
                formula = m.formula
                peer_text, _ = to_peer_infix(formula)
            except RecursionError:
                peer_text = None
            if peer_text is None:
                peer_cells[n] = ("not run (RecursionError in ltlfbt)", "—")
            else:
                with tempfile.NamedTemporaryFile("w", suffix=".ltlf", delete=False, encoding="utf-8") as fh:
                    fh.write(peer_text)
                    path = fh.name
                status, data, wall = run_worker("bench.compile", ["--ltlf2dfa", path], timeout)
                Path(path).unlink(missing_ok=True)
                if status == "ok" and data is not None:
                    peer_cells[n] = (fmt_s(data["seconds"], "s"), "")
                    results[("peer", n)] = data["seconds"]
                elif status == "timeout":
                    peer_cells[n] = (f"timeout (> {timeout:.0f} s)", "—")
                    peer_stop = f"timeout at {n} tasks"
                else:
                    peer_cells[n] = (status, "—")
                    peer_stop = f"failed at {n} tasks"
        for shape in SHAPES:
            text = mission_text(n, shape)
            tp, ep = _measure(lambda: bt.parse_document(text), k, 1, budget)
            tl, el = _measure(lambda: bt.load_mission(text), k, 1, budget)
            tc, ec = _measure(lambda: bt.compile_mission(text), k, 1, budget)
            nodes = len(bt.compile_mission(text)) if not ec else None
            results[(shape, n)] = tc
            if ec:
                failed.append((shape, n))
            peer_s, ratio = ("—", "—")
            if shape == "chain":
                peer_s, ratio = peer_cells[n]
                if ratio == "" and tc:
                    ratio = fmt_ratio(results[("peer", n)] / tc)
                elif ratio == "":
                    ratio = "—"
            elif n <= 2:
                peer_s, ratio = "(same formula as chain)", "—"
            met = "—" if n != 1000 else ("yes" if tc is not None and tc <= TARGET_S else "NO")
            t.add(n, SHAPE_LABEL[shape], f"{len(text.encode()) / 1024:.1f}", nodes if nodes else "—",
                  fmt_s(tp) if tp is not None else ep, fmt_s(tl) if tl is not None else el,
                  fmt_s(tc) if tc is not None else ec, met, peer_s, ratio)
    # Diagnostic: what a failed size costs once the recursion limit is out of the way.
    for shape, n in failed:
        status, data, _ = run_worker("bench.compile", ["--raised", shape, str(n), str(RAISED_LIMIT)], 120.0)
        label = f"{SHAPE_LABEL[shape]}, recursion limit {RAISED_LIMIT:,} (diagnostic)"
        if status == "ok" and data:
            met = "yes" if data["seconds"] <= TARGET_S else "NO"
            t.add(n, label, f"{len(mission_text(n, shape).encode()) / 1024:.1f}", data["nodes"], fmt_s(data["parse"]),
                  fmt_s(data["load"]), fmt_s(data["seconds"]), met, "—", "—")
        else:
            t.add(n, label, "—", "—", "—", "—", status, "NO", "—", "—")
    t.notes += [
        f"ltlfbt: best of up to {k} runs after a warm-up (perf_counter), in this process; "
        "phases are separate calls: parse = bt.parse_document, +recognise = bt.load_mission, "
        "compile_mission = parse + recognise + build.",
        f"Tasks: bt_engine.fuzz.random_task(random.Random({SEED}), i), written as definitions 'Ti := …;' "
        "before the mission formula; the same text for every run.",
        f"ltlf2dfa: LTLfParser()(text).to_dfa() on the expanded formula (atoms lower-cased), timed inside a worker "
        f"process (best of up to 3 runs within 5 s; parser construction not timed); {timeout:.0f} s wall-clock "
        "timeout per size, larger sizes skipped after the first timeout. Its DFA step shells out to MONA and "
        "simplifies every edge guard with sympy.",
        "Ratio = ltlf2dfa time / ltlfbt compile_mission time, where both finished.",
    ]
    if failed:
        t.notes.append(
            "RecursionError: the default recursion limit (1000) is too low for a left-deep mission of 1000 tasks; "
            "the diagnostic row reruns it in a subprocess with sys.setrecursionlimit raised."
        )

    mem = Table("compile-memory", "compile: memory of a 1000-task compile (fresh subprocess each)",
                ["mission", "BT nodes", "RSS before MiB", "peak RSS MiB", "growth MiB", "tracemalloc peak MiB"])
    for shape, limit in (("balanced", None), ("chain", None), ("chain", RAISED_LIMIT)):
        label = f"1000 tasks, {SHAPE_LABEL[shape]}" + (f", recursion limit {limit:,}" if limit else "")
        args = ["--mem", shape, "1000"] + ([str(limit)] if limit else [])
        if limit and ("chain", 1000) not in failed:
            continue
        status, data, _ = run_worker("bench.compile", args, 180.0)
        if status == "ok" and data:
            mem.add(label, data["nodes"], f"{data['before']:.1f}", f"{data['peak']:.1f}",
                    f"{data['peak'] - data['before']:.1f}", f"{data['traced']:.1f}")
        else:
            mem.add(label, "—", "—", "—", "—", status)
    mem.notes += [
        "RSS before = peak RSS after imports, text generation and a warm-up compile of a 2-task mission; "
        "peak RSS = ru_maxrss after the compile (the tree still alive); tracemalloc peak = Python-level allocations "
        "of a second compile under tracemalloc.",
    ]
    return [t, mem]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.compile")
    ap.add_argument("--ltlf2dfa", metavar="FILE")
    ap.add_argument("--mem", nargs="+", metavar="ARG")
    ap.add_argument("--raised", nargs=3, metavar="ARG")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    if a.ltlf2dfa:
        _worker_ltlf2dfa(a.ltlf2dfa)
    elif a.mem:
        _worker_mem(a.mem[0], int(a.mem[1]), int(a.mem[2]) if len(a.mem) > 2 else None)
    elif a.raised:
        _worker_raised(a.raised[0], int(a.raised[1]), int(a.raised[2]))
    else:
        for tbl in run(a.quick):
            print(tbl.text(), end="\n\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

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
from collections.abc import Sequence
from pathlib import Path

from . import REPO, Table, best_of, emit, fmt_ratio, fmt_s, peak_rss_mib, reset_peak_rss, rss_mib, run_worker, to_peer_infix

SIZES = (1, 2, 10, 100, 1000)
QUICK_SIZES = (1, 2, 10, 100)
SHAPES = ("chain", "balanced")
SHAPE_LABEL = {"chain": "∧ chain", "balanced": "balanced"}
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
            right = bal(mid, hi)
            # M4 allows only an L2 on the right of ∧: a compound right operand goes under F.
            return f"∧ ({bal(lo, mid)}) ({right if hi - mid == 1 else f'F ({right})'})"
        formula = bal(0, n)
    else:
        raise ValueError(f"unknown shape {shape!r}")
    return defs + formula


def _measure(fn, k: int, budget: float, slow_reruns: int = 1) -> tuple[float | None, str]:
    """(best seconds, "") or (None, the exception's name) when ``fn`` raises.

    The first call is the warm-up; then best of up to ``k`` timed calls within ``budget``
    seconds. A call slower than ``budget`` is only repeated ``slow_reruns`` times (0: the
    warm-up call is the measurement).
    """
    try:
        t0 = time.perf_counter()
        fn()
        first = time.perf_counter() - t0
    except RecursionError:
        return None, "RecursionError"
    except Exception as exc:  # noqa: BLE001 - reported in the table
        return None, type(exc).__name__
    if first > budget:
        return (best_of(fn, k=slow_reruns, warmup=0) if slow_reruns else first), ""
    return best_of(fn, k=k, warmup=0, budget=budget), ""


# ---------------------------------------------------------------- workers


def _worker_ltlf2dfa(path: str, max_runs: int = 3) -> None:
    text = Path(path).read_text(encoding="utf-8")
    from ltlf2dfa.parser.ltlf import LTLfParser

    parser = LTLfParser()
    times, parse_times = [], []
    dot = ""
    budget = 5.0
    while len(times) < max_runs and (not times or sum(times) < budget):
        t0 = time.perf_counter()
        f = parser(text)
        t1 = time.perf_counter()
        try:
            dot = f.to_dfa()
        except TypeError:
            # invoke_mona() returns False after MONA's own 30 s timeout; to_dfa then fails.
            emit({"error": "MONA > 30 s", "elapsed": time.perf_counter() - t0})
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
    reset_peak_rss()
    before = rss_mib()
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


def _worker_raised(shape: str, n: int, limit: int, reruns: int) -> None:
    import bt_engine as bt

    sys.setrecursionlimit(limit)
    text = mission_text(n, shape)
    t, err = _measure(lambda: bt.compile_mission(text), k=3, budget=5.0, slow_reruns=reruns)
    if err:
        emit({"error": err})
        return
    tp, _ = _measure(lambda: bt.parse_document(text), k=3, budget=5.0, slow_reruns=reruns)
    tl, _ = _measure(lambda: bt.load_mission(text), k=3, budget=5.0, slow_reruns=reruns)
    emit({"seconds": t, "parse": tp, "load": tl, "nodes": len(bt.compile_mission(text))})


# ---------------------------------------------------------------- the benchmark


def _peer_row(n: int | str, timeout: float, max_runs: int) -> tuple[str, float | None, bool]:
    """ltlf2dfa on the n-task chain formula (or a mission file's): (cell, seconds or None, stop after this)."""
    import bt_engine as bt

    try:
        spec = n if isinstance(n, str) else mission_text(n, "chain")
        peer_text, _ = to_peer_infix(bt.load_mission(spec).formula)
    except RecursionError:
        return "not run (ltlfbt RecursionError)", None, False
    with tempfile.NamedTemporaryFile("w", suffix=".ltlf", delete=False, encoding="utf-8") as fh:
        fh.write(peer_text)
        path = fh.name
    try:
        status, data, _ = run_worker("bench.compile", ["--ltlf2dfa", path, "--runs", str(max_runs)], timeout)
    finally:
        Path(path).unlink(missing_ok=True)
    if status == "ok" and data is not None:
        return f"{fmt_s(data['seconds'], 's')} ({data['dfa_states']} st.)", data["seconds"], False
    if status == "timeout":
        return f"timeout > {timeout:.0f} s", None, True
    if status == "error: MONA > 30 s":
        # ltlf2dfa's invoke_mona() kills MONA after its own 30 s and returns False; to_dfa() then fails.
        return f"gave up: MONA > 30 s (after {data['elapsed']:.0f} s)" if data else "gave up: MONA > 30 s", None, True
    return status, None, True


def run(quick: bool = False) -> list[Table]:
    """The compile tables: time per mission size and shape (with ltlf2dfa beside), and memory."""
    sizes = QUICK_SIZES if quick else SIZES
    timeout = 20.0 if quick else 60.0
    peer_max = 10 if quick else max(sizes)
    k, budget, reruns = (2, 0.5, 0) if quick else (7, 3.0, 1)

    t = Table(
        "compile",
        "compile: mission text → BT (bt.compile_mission, sound construction) vs ltlf2dfa 2.0 (text → DFA)",
        ["tasks", "shape", "KiB", "nodes", "parse ms", "+recognise ms", "total ms", f"≤ {TARGET_S} s",
         "ltlf2dfa s", "ltlf2dfa/ltlfbt"],
    )
    failed = _size_rows(t, sizes, quick, timeout, peer_max, k, budget, reruns)
    _keydoor_row(t, quick, timeout, k, budget, reruns)
    _raised_rows(t, failed, quick)
    _compile_notes(t, failed, timeout, k, budget, reruns)
    return [t, _memory(quick, failed)]


def _size_rows(t: Table, sizes: Sequence[int], quick: bool, timeout: float, peer_max: int, k: int, budget: float,
               reruns: int) -> list[tuple[str, int]]:
    """One row per size and shape (ltlf2dfa on the chain's row); the (shape, size) pairs that raised."""
    import bt_engine as bt

    failed: list[tuple[str, int]] = []
    at_target: dict[str, str] = {}
    peer_stopped = False
    for n in sizes:
        # ltlf2dfa first, one run at a time; for n ≤ 2 both shapes are the same formula.
        if peer_stopped:
            peer_cell, peer_s = "skipped (a smaller size did not finish)", None
        elif n > peer_max:
            peer_cell, peer_s = "not run (--quick)", None
        else:
            peer_cell, peer_s, peer_stopped = _peer_row(n, timeout, 1 if quick else 3)
        for shape in SHAPES:
            if shape == "balanced" and n <= 2:
                continue  # identical text to the chain
            text = mission_text(n, shape)
            tp, ep = _measure(lambda: bt.parse_document(text), k, budget, reruns)
            tl, el = _measure(lambda: bt.load_mission(text), k, budget, reruns)
            tc, ec = _measure(lambda: bt.compile_mission(text), k, budget, reruns)
            nodes = len(bt.compile_mission(text)) if not ec else "—"
            if ec:
                failed.append((shape, n))
            cell, ratio = ("—", "—")
            if shape == "chain":
                cell = peer_cell
                ratio = fmt_ratio(peer_s / tc) if peer_s is not None and tc else "—"
                if peer_s is not None and tc:
                    t.targets.append((f"(info) ltlf2dfa vs ltlfbt, {n} task(s)", f"{fmt_s(peer_s, 's')} s vs "
                                      f"{fmt_s(tc)} ms = {fmt_ratio(peer_s / tc)}", True))
            met = "—" if n != 1000 else ("yes" if tc is not None and tc <= TARGET_S else "NO")
            if n == 1000:
                at_target[shape] = fmt_s(tc) + " ms" if tc is not None else ec
                t.targets.append((f"compile 1000 tasks ({SHAPE_LABEL[shape]}) ≤ {TARGET_S} s",
                                  at_target[shape], tc is not None and tc <= TARGET_S))
            t.add(n, SHAPE_LABEL[shape] if n > 2 else "chain = balanced", f"{len(text.encode()) / 1024:.1f}", nodes,
                  fmt_s(tp) if tp is not None else ep, fmt_s(tl) if tl is not None else el,
                  fmt_s(tc) if tc is not None else ec, met, cell, ratio)
    return failed


def _keydoor_row(t: Table, quick: bool, timeout: float, k: int, budget: float, reruns: int) -> None:
    """The paper's key-door mission, from its file (3 tasks, 10 propositions), with ltlf2dfa beside it."""
    import bt_engine as bt

    kd = str(REPO / "missions" / "keydoor.toml")
    peer_cell, peer_s, _ = _peer_row(kd, timeout, 1 if quick else 3)
    tl, el = _measure(lambda: bt.load_mission(kd), k, budget, reruns)
    tc, ec = _measure(lambda: bt.compile_mission(kd), k, budget, reruns)
    ratio = fmt_ratio(peer_s / tc) if peer_s is not None and tc else "—"
    if peer_s is not None and tc:
        t.targets.append(("(info) ltlf2dfa vs ltlfbt, keydoor mission", f"{fmt_s(peer_s, 's')} s vs {fmt_s(tc)} ms = {ratio}", True))
    t.add(3, "keydoor.toml", f"{Path(kd).stat().st_size / 1024:.1f}", len(bt.compile_mission(kd)), "—",
          fmt_s(tl) if tl is not None else el, fmt_s(tc) if tc is not None else ec, "—", peer_cell, ratio)


def _raised_rows(t: Table, failed: list[tuple[str, int]], quick: bool) -> None:
    """Diagnostic: what a failed size costs once the recursion limit is out of the way (a subprocess each)."""
    for shape, n in failed:
        args = ["--raised", shape, str(n), str(RAISED_LIMIT)] + (["--quick"] if quick else [])
        status, data, _ = run_worker("bench.compile", args, 180.0)
        label = f"{SHAPE_LABEL[shape]} †"
        if status == "ok" and data:
            met = "yes" if data["seconds"] <= TARGET_S else "NO"
            if n == 1000:
                t.targets.append((f"compile 1000 tasks ({SHAPE_LABEL[shape]}, recursion limit raised) ≤ {TARGET_S} s",
                                  fmt_s(data["seconds"]) + " ms", data["seconds"] <= TARGET_S))
            t.add(n, label, f"{len(mission_text(n, shape).encode()) / 1024:.1f}", data["nodes"], fmt_s(data["parse"]),
                  fmt_s(data["load"]), fmt_s(data["seconds"]), met, "—", "—")
        else:
            t.add(n, label, "—", "—", "—", "—", status, "NO", "—", "—")


def _compile_notes(t: Table, failed: list[tuple[str, int]], timeout: float, k: int, budget: float,
                   reruns: int) -> None:
    """What the compile table's columns mean and how they were measured."""
    t.notes += [
        "shape: chain = left-deep ∧ (∧ (F T0) (F T1)) (F T2) …; balanced = ∧ tree of depth log₂ n, compound right "
        "operands under F as production M4 requires. KiB = size of the mission text (definitions + formula); "
        "nodes = len(tree).",
        (f"ltlfbt: best of up to {k} runs within {budget} s after a warm-up run (perf_counter), in this process"
         + ("; a run slower than the budget is measured once more" if reruns else
            "; a run slower than the budget is measured once (the warm-up run)")
         + ". parse = bt.parse_document, +recognise = bt.load_mission (parse + recognise), "
           "total = bt.compile_mission(text) (parse + recognise + build)."),
        f"Tasks: bt_engine.fuzz.random_task(random.Random({SEED}), i), written as definitions 'Ti := …;' "
        "before the mission formula.",
        f"ltlf2dfa: LTLfParser()(text).to_dfa() on the expanded chain formula (atoms lower-cased; st. = DFA states), "
        f"timed inside a worker process (best of up to 3 runs within 5 s; parser construction not timed); "
        f"{timeout:.0f} s wall-clock timeout per size, larger sizes skipped after the first timeout. "
        "Its DFA step shells out to MONA (which ltlf2dfa itself kills after 30 s: 'gave up'), then simplifies "
        "every edge guard with sympy.",
        "keydoor.toml = the paper's key-door mission Ψ^KD from its file (total = bt.compile_mission(path): file read, "
        "TOML, parse, recognise, build; +recognise = bt.load_mission(path)); ltlf2dfa on the expanded Ψ^KD.",
        "ltlf2dfa/ltlfbt = ltlf2dfa time / ltlfbt total time, where both finished. ltlf2dfa's time depends much on "
        "the task formulas (their atoms and nesting), so it differs from mission to mission of the same size.",
    ]
    if failed:
        t.notes.append(
            f"† the same mission rerun in a subprocess with sys.setrecursionlimit({RAISED_LIMIT}) (diagnostic only): "
            "with the default limit (1000) a left-deep 1000-task mission raises RecursionError."
        )


def _memory(quick: bool, failed: list[tuple[str, int]]) -> Table:
    """Memory of one compile per shape (and the chain with the limit raised when it failed), a fresh subprocess each."""
    mem_n = 100 if quick else 1000
    mem = Table("compile-memory", f"compile: memory of a {mem_n}-task compile (fresh subprocess each)",
                ["mission", "nodes", "RSS before MiB", "peak RSS MiB", "growth MiB", "tracemalloc peak MiB"])
    runs = [("balanced", None), ("chain", None)]
    if ("chain", mem_n) in failed:
        runs.append(("chain", RAISED_LIMIT))
    for shape, limit in runs:
        label = f"{mem_n} tasks, {SHAPE_LABEL[shape]}" + (" †" if limit else "")
        args = ["--mem", shape, str(mem_n)] + ([str(limit)] if limit else [])
        status, data, _ = run_worker("bench.compile", args, 180.0)
        if status == "ok" and data:
            mem.add(label, data["nodes"], f"{data['before']:.1f}", f"{data['peak']:.1f}",
                    f"{data['peak'] - data['before']:.1f}", f"{data['traced']:.1f}")
        else:
            mem.add(label, "—", "—", "—", "—", status)
    mem.notes += [
        "RSS before = VmRSS after imports, text generation and a warm-up compile of a 2-task mission; "
        "peak RSS = VmHWM (reset to the current RSS just before) after the compile, tree alive; tracemalloc peak = Python allocations "
        "of a second compile under tracemalloc. † = recursion limit raised as above.",
    ]
    return mem


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.compile")
    ap.add_argument("--ltlf2dfa", metavar="FILE")
    ap.add_argument("--mem", nargs="+", metavar="ARG")
    ap.add_argument("--raised", nargs=3, metavar="ARG")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    if a.ltlf2dfa:
        _worker_ltlf2dfa(a.ltlf2dfa, a.runs)
    elif a.mem:
        _worker_mem(a.mem[0], int(a.mem[1]), int(a.mem[2]) if len(a.mem) > 2 else None)
    elif a.raised:
        _worker_raised(a.raised[0], int(a.raised[1]), int(a.raised[2]), 0 if a.quick else 1)
    else:
        for tbl in run(a.quick):
            print(tbl.text(), end="\n\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

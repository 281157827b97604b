"""Benchmark 3 — check: ``bt.holds`` of the key-door mission formula on long random traces,
vs flloat 0.3 (``LTLfParser()(text).truth(trace, 0)``) on short ones.

The formula is Ψ^KD of ``missions/keydoor.toml`` with the tasks expanded (10 propositions,
Action_X included). Three random trace families (:func:`trace_columns`):

``fail``
    mission-like, and the mission fails: NoErr true with probability 0.95 at each step,
    IsKeyDoor, VisibleKeyDoor, PrizeVisible fair coins, KeyStacked switches on at a random
    step of the first third, KeyDoorPassive at a random step of the second third,
    PrizePassive never; Action_X = X's postcondition (the paper's definition). Verdict
    false; a checker has to look at the whole trace.
``end``
    the same, but the prize is placed at the last step (NoErr true there): the trace of a
    run whose root succeeded (the ticker stops at the first SUCCESS). Verdict true.
``coin``
    every proposition a fair coin at every step.

ltlfbt's check is the same O(|φ|·|τ|) dynamic program whatever the content; flloat's
recursive evaluation is not, so the comparison reports every family.

Two ltlfbt paths: *columnar* — ``bt.holds(f, bt.Trace(columns))`` from numpy arrays (the
build of the Trace included); *list of dicts* — ``bt.holds(f, steps)``, which converts.

Worker modes::

    python -m bench.check --flloat FILE        # FILE: JSON {formula, traces: [{name: "0101…"}], …}
    python -m bench.check --mem PATH N         # PATH = columnar | list: peak RSS of one check
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import REPO, Table, best_of, emit, fmt_ratio, fmt_s, peak_rss_mib, reset_peak_rss, rss_mib, run_worker, to_peer_infix

if TYPE_CHECKING:
    from bt_engine.formula import Formula

SIZES = (10**2, 10**3, 10**4, 10**5, 10**6)
QUICK_SIZES = (10**2, 10**3, 10**4, 10**5)
PEER_SIZES = (10, 20, 50, 100, 200)
QUICK_PEER_SIZES = (10, 20, 50)
FAMILIES = ("fail", "end", "coin")
TARGET_S = 1.0
SEED = 11


def keydoor():
    import bt_engine as bt

    return bt.load_mission(str(REPO / "missions" / "keydoor.toml"))


def trace_columns(family: str, n: int, rng: np.random.Generator, names: list[str]) -> dict[str, np.ndarray]:
    """A random key-door trace of ``n`` steps as one boolean column per proposition in ``names``."""
    if family == "coin":
        return {p: rng.random(n) < 0.5 for p in names}
    cols = {p: rng.random(n) < 0.5 for p in names}
    cols["NoErr"] = rng.random(n) < 0.95
    steps = np.arange(n)
    t_key = int(rng.integers(0, max(1, n // 3)))
    t_door = int(rng.integers(n // 3, max(n // 3 + 1, 2 * n // 3)))
    cols["KeyStacked"] = steps >= t_key
    cols["KeyDoorPassive"] = steps >= t_door
    cols["PrizePassive"] = np.zeros(n, dtype=bool)
    if family == "end":
        cols["PrizePassive"][-1] = True
        cols["NoErr"][-1] = True
    elif family != "fail":
        raise ValueError(f"unknown family {family!r}")
    for post in ("KeyStacked", "KeyDoorPassive", "PrizePassive"):
        cols[f"Action_{post}"] = cols[post].copy()
    return {p: cols[p] for p in names}


def as_steps(cols: dict[str, np.ndarray]) -> list[dict[str, bool]]:
    """The same trace as a list of one dict per step (what BehaviorTree.record keeps)."""
    names = list(cols)
    return [dict(zip(names, row)) for row in zip(*(cols[p].tolist() for p in names))]


def _bits(col: np.ndarray) -> str:
    return "".join("1" if x else "0" for x in col.tolist())


# ---------------------------------------------------------------- workers


def _worker_flloat(path: str) -> None:
    job = json.loads(Path(path).read_text(encoding="utf-8"))
    from flloat.parser.ltlf import LTLfParser

    f = LTLfParser()(job["formula"])
    out = []
    for tr in job["traces"]:
        n = len(next(iter(tr.values())))
        steps = [{k: v[i] == "1" for k, v in tr.items()} for i in range(n)]
        times, verdict = [], None
        while len(times) < job.get("max_runs", 1) and (not times or sum(times) < job.get("budget", 0)):
            t0 = time.perf_counter()
            verdict = bool(f.truth(steps, 0))
            times.append(time.perf_counter() - t0)
        out.append({"seconds": min(times), "runs": len(times), "verdict": verdict})
    emit({"results": out})


def _worker_mem(path: str, n: int) -> None:
    import bt_engine as bt
    from bt_engine.formula import atoms

    m = keydoor()
    names = sorted(atoms(m.formula))
    cols = trace_columns("fail", n, np.random.default_rng(SEED), names)
    bt.holds(m.formula, bt.Trace(trace_columns("fail", 100, np.random.default_rng(SEED), names)))  # warm
    data = as_steps(cols) if path == "list" else cols

    def check():
        return bt.holds(m.formula, data if path == "list" else bt.Trace(data))

    reset_peak_rss()
    before = rss_mib()
    verdict = check()
    peak = peak_rss_mib()
    tracemalloc.start()
    check()
    _, traced = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    emit({"before": before, "peak": peak, "traced": traced / 2**20, "verdict": verdict})


def _flloat(formula_text: str, traces: list[dict[str, np.ndarray]], names: dict[str, str], timeout: float,
            max_runs: int, budget: float) -> tuple[str, list[dict] | None]:
    job = {
        "formula": formula_text,
        "traces": [{names[p]: _bits(c) for p, c in tr.items()} for tr in traces],
        "max_runs": max_runs,
        "budget": budget,
    }
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False, encoding="utf-8") as fh:
        json.dump(job, fh)
        path = fh.name
    try:
        status, data, _ = run_worker("bench.check", ["--flloat", path], timeout)
    finally:
        Path(path).unlink(missing_ok=True)
    return status, (data or {}).get("results")


# ---------------------------------------------------------------- the benchmark


def run(quick: bool = False) -> list[Table]:
    """The check tables: long traces, flloat like for like (and a batch of verdicts), memory."""
    from bt_engine.formula import atoms

    m = keydoor()
    f = m.formula
    names = sorted(atoms(f))
    peer_text, peer_map = to_peer_infix(f)
    rng = np.random.default_rng(SEED)
    timeout = 20.0 if quick else 60.0
    t = _long_traces(f, names, rng, QUICK_SIZES if quick else SIZES)
    p, agree_all = _versus_flloat(f, names, rng, peer_text, peer_map, QUICK_PEER_SIZES if quick else PEER_SIZES,
                                  timeout)
    batch_n = 100 if quick else 300
    agree_all, batch_line = _verdict_batch(p, f, names, peer_text, peer_map, batch_n, agree_all)
    p.notes += [
        "Same formula and the same trace for both in each row; flloat's atoms are the lower-cased names. "
        f"flloat runs in a worker process (best of up to 3 runs within 3 s; parsing not timed), {timeout:.0f} s "
        "wall-clock timeout per size, larger sizes of a family skipped after a timeout. ltlfbt: best of up to 50 "
        "runs within 0.3 s after warm-ups, formula parsed once.",
        "flloat/ltlfbt = flloat time / ltlfbt columnar time.",
        "Families: fail = mission-like, prize never placed (verdict false: whole trace needed); end = prize placed "
        "at the last step (a successful run's trace); coin = fair coins (the verdict is usually decided in the "
        "first steps, which flloat's short-circuiting evaluation exploits).",
        batch_line,
    ]
    mem = _memory(10**5 if quick else 10**6)
    if not agree_all:
        p.notes.append("DISAGREEMENT between ltlfbt and flloat: see the rows marked NO.")
    return [t, p, mem]


def _long_traces(f: Formula, names: list[str], rng: np.random.Generator, sizes: Sequence[int]) -> Table:
    """ltlfbt alone on long traces: columnar and list of dicts, with the 10⁶-step targets."""
    import bt_engine as bt

    t = Table(
        "check",
        "check: bt.holds(Ψ^KD, trace) on long random traces",
        ["steps", "columnar ms (fail)", "columnar ms (coin)", "list of dicts ms (fail)", "verdict (fail)",
         f"≤ {TARGET_S:.0f} s"],
    )
    for n in sizes:
        cols = trace_columns("fail", n, rng, names)
        coin = trace_columns("coin", n, rng, names)
        k = 7 if n <= 10**5 else 5
        tc = best_of(lambda: bt.holds(f, bt.Trace(cols)), k=k, warmup=1, budget=3.0)
        tcoin = best_of(lambda: bt.holds(f, bt.Trace(coin)), k=k, warmup=1, budget=3.0)
        steps = as_steps(cols)
        tl = best_of(lambda: bt.holds(f, steps), k=3 if n >= 10**6 else k, warmup=1, budget=6.0)
        verdict = bt.holds(f, bt.Trace(cols))
        if bt.holds(f, steps) != verdict:
            verdict = "paths DISAGREE"
        del steps
        met = "—" if n != 10**6 else ("yes" if tc <= TARGET_S else "NO") + " / " + ("yes" if tl <= TARGET_S else "NO")
        if n == 10**6:
            t.targets.append((f"check 10⁶ steps, columnar ≤ {TARGET_S:.0f} s", f"{fmt_s(tc)} ms", tc <= TARGET_S))
            t.targets.append((f"check 10⁶ steps, list of dicts ≤ {TARGET_S:.0f} s", f"{fmt_s(tl)} ms", tl <= TARGET_S))
        t.add(f"{n:,}", fmt_s(tc), fmt_s(tcoin), fmt_s(tl), verdict, met)
    t.notes += [
        "Ψ^KD = missions/keydoor.toml's formula with its three tasks expanded; traces from the families described "
        "below (fail: the mission fails, verdict false; coin: fair coins).",
        "columnar = bt.holds(f, bt.Trace(dict of numpy bool arrays)), the Trace build included; "
        "list of dicts = bt.holds(f, list of one dict per step), conversion to columns included "
        "(the list itself is built beforehand, untimed).",
        "Best of up to 7 runs (5 at 10⁶ columnar, 3 at 10⁶ list) after a warm-up, perf_counter, in this process. "
        "Target column at 10⁶: columnar / list of dicts.",
    ]
    return t


def _versus_flloat(f: Formula, names: list[str], rng: np.random.Generator, peer_text: str, peer_map: dict[str, str],
                   peer_sizes: Sequence[int], timeout: float) -> tuple[Table, bool]:
    """ltlfbt and flloat on the same short traces, family by family: the table, and whether every verdict agreed."""
    import bt_engine as bt

    p = Table(
        "check-flloat",
        "check: ltlfbt vs flloat 0.3 on the same short traces (flloat: LTLfParser()(text).truth(trace, 0))",
        ["family", "steps", "flloat ms", "ltlfbt columnar ms", "ltlfbt list ms", "flloat/ltlfbt", "verdict ltlfbt",
         "verdict flloat", "agree"],
    )
    agree_all = True
    for fam in FAMILIES:
        stopped = False
        last = None
        for n in peer_sizes:
            cols = trace_columns(fam, n, rng, names)
            steps = as_steps(cols)
            tc = best_of(lambda: bt.holds(f, bt.Trace(cols)), k=50, warmup=3, budget=0.3)
            tl = best_of(lambda: bt.holds(f, steps), k=50, warmup=3, budget=0.3)
            v = bt.holds(f, bt.Trace(cols))
            if stopped:
                p.add(fam, n, "skipped (smaller timed out)", fmt_s(tc), fmt_s(tl), "—", v, "—", "—")
                continue
            status, res = _flloat(peer_text, [cols], peer_map, timeout, max_runs=3, budget=3.0)
            if status == "ok" and res:
                fs, fv = res[0]["seconds"], res[0]["verdict"]
                ok = fv == v
                agree_all &= ok
                p.add(fam, n, fmt_s(fs), fmt_s(tc), fmt_s(tl), fmt_ratio(fs / tc), v, fv, "yes" if ok else "NO")
                last = (n, fs, tc)
            else:
                cell = f"timeout > {timeout:.0f} s" if status == "timeout" else status
                p.add(fam, n, cell, fmt_s(tc), fmt_s(tl), "—", v, "—", "—")
                stopped = True
        if last is not None:
            n, fs, tc = last
            p.targets.append((f"(info) flloat vs ltlfbt, '{fam}' traces", f"largest finished: {n} steps, "
                              f"{fmt_s(fs)} ms vs {fmt_s(tc)} ms = {fmt_ratio(fs / tc)}"
                              + ("; next size timed out" if stopped else ""), True))
    return p, agree_all


def _verdict_batch(p: Table, f: Formula, names: list[str], peer_text: str, peer_map: dict[str, str], batch_n: int,
                   agree_all: bool) -> tuple[bool, str]:
    """Verdict agreement on many short traces with both verdicts (a target on ``p``): whether
    everything agreed so far, and the note that says how it went."""
    import bt_engine as bt

    brng = np.random.default_rng(SEED + 1)
    batch = []
    for i in range(batch_n):
        n = int(brng.integers(1, 13))
        if i % 2:
            fam = ("fail", "end")[int(brng.integers(0, 2))]
            batch.append(trace_columns(fam, n, brng, names))
        else:  # coins with a random bias per proposition, for a mix of verdicts
            batch.append({q: brng.random(n) < brng.uniform(0.1, 0.9) for q in names})
    ours = [bt.holds(f, bt.Trace(c)) for c in batch]
    status, res = _flloat(peer_text, batch, peer_map, 120.0, max_runs=1, budget=0.0)
    if status == "ok" and res:
        theirs = [r["verdict"] for r in res]
        same = sum(a == b for a, b in zip(ours, theirs))
        agree_all &= same == batch_n
        p.targets.append(("ltlfbt and flloat verdicts agree", f"{same}/{batch_n} short traces + every row above",
                          agree_all))
        return agree_all, (f"Verdict agreement on {batch_n} further short traces (1–12 steps; half biased coins, "
                           f"half fail/end): {same}/{batch_n} agree ({sum(ours)} true, {batch_n - sum(ours)} false "
                           "by ltlfbt).")
    return agree_all, f"Verdict agreement batch of {batch_n} short traces: flloat {status}."


def _memory(mem_n: int) -> Table:
    """Peak memory of one ``mem_n``-step check per path, each in a fresh subprocess."""
    mem = Table("check-memory", f"check: memory of one {mem_n:,}-step check (fresh subprocess each)",
                ["path", "RSS before MiB", "peak RSS MiB", "growth MiB", "tracemalloc peak MiB", "verdict"])
    for path in ("columnar", "list"):
        status, data, _ = run_worker("bench.check", ["--mem", path, str(mem_n)], 300.0)
        label = "columnar (bt.Trace of numpy arrays)" if path == "columnar" else "list of dicts"
        if status == "ok" and data:
            mem.add(label, f"{data['before']:.1f}", f"{data['peak']:.1f}", f"{data['peak'] - data['before']:.1f}",
                    f"{data['traced']:.1f}", data["verdict"])
        else:
            mem.add(label, "—", "—", "—", status, "—")
    mem.notes += [
        "RSS before = VmRSS with the trace already in memory (numpy columns, or the list of dicts); peak RSS = VmHWM "
        "(reset just before) after bt.holds; tracemalloc peak = allocations of a second check under tracemalloc "
        "(numpy reports its buffers to tracemalloc).",
    ]
    return mem


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.check")
    ap.add_argument("--flloat", metavar="FILE")
    ap.add_argument("--mem", nargs=2, metavar=("PATH", "N"))
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    if a.flloat:
        _worker_flloat(a.flloat)
    elif a.mem:
        _worker_mem(a.mem[0], int(a.mem[1]))
    else:
        for tbl in run(a.quick):
            print(tbl.text(), end="\n\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark — mouse and cheese: policy iteration per setting, episodes per second on the
compiled Ψ^C2H tree, and the wall time of the full default study on 2 workers.

``python -m bench.mouse_cheese [--quick] [--workers N]``

1. *policy iteration*: best-of-k wall time of :func:`planners.policy_iteration.solve_task`
   (one task), :func:`~planners.policy_iteration.solve_c2h` (one setting: the Cheese and
   Home tasks, batched) and :func:`~planners.policy_iteration.solve_many` on the paper's
   576 reward triples at one ``p_in`` (what the sweep runs; per setting amortised).
   Target: one setting well under 1 ms.
2. *episodes*: a seeded uniform sample of the paper's 6912 settings (``--quick``: 96,
   else 192) × 512 episodes, run through :func:`experiments.mouse_cheese.run` on 1 worker and
   on ``--workers`` workers (spawn): episodes/s, ticks/s, µs per tick (tree tick + planner
   poll + world step + bookkeeping), parallel speed-up, and the projection of the full
   default study (3,538,944 policy-iteration + 150,000 learning episodes) from the
   parallel rate.
3. *full study* (not with ``--quick``): the whole default ``ltlfbt experiment
   mouse-cheese`` run on ``--workers`` workers, timed. Target: under 15 minutes on 2 cores.

Every episode in every measurement ticks the real compiled tree and checks every
success with ``holds`` (memoised on the trace's projection onto the formula's atoms,
as in the experiment).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from . import Table, best_of, fmt_rate, fmt_s, machine_info

TARGET_PI_S = 1e-3
TARGET_FULL_S = 15 * 60


def _pi_table(quick: bool) -> Table:
    from experiments.mouse_cheese import PAPER_R_FIRE, PAPER_R_GOOD, PAPER_R_OTHER
    from planners.policy_iteration import Rewards, solve_c2h, solve_many, solve_task

    k = 20 if quick else 200
    r = Rewards(-0.04, 1.0, -10.0)
    bad = Rewards(-1.5, 0.1, -0.1)
    triples = [Rewards(o, g, f) for o in PAPER_R_OTHER for g in PAPER_R_GOOD for f in PAPER_R_FIRE]
    t = Table("mouse_cheese-pi", "mouse and cheese: policy iteration (exact, numpy)",
              ["what", "p_in", "time", "per setting", "iterations"])
    for p in (0.4, 0.95):
        one = best_of(lambda: solve_task("cheese", r, p), k)
        t.add("one task (Cheese), r = (−0.04, 1, −10)", f"{p:g}", f"{fmt_s(one)} ms", "—",
              solve_task("cheese", r, p).iterations)
        both = best_of(lambda: solve_c2h(r, p), k)
        t.add("one setting (Cheese + Home), r = (−0.04, 1, −10)", f"{p:g}", f"{fmt_s(both)} ms", f"{fmt_s(both)} ms",
              solve_c2h(r, p)[0].iterations)
        both_bad = best_of(lambda: solve_c2h(bad, p), k)
        t.add("one setting (Cheese + Home), r = (−1.5, 0.1, −0.1)", f"{p:g}", f"{fmt_s(both_bad)} ms",
              f"{fmt_s(both_bad)} ms", solve_c2h(bad, p)[0].iterations)
        batch = best_of(lambda: solve_many(triples, p), max(3, k // 20))
        t.add(f"all {len(triples)} reward triples, batched", f"{p:g}", f"{fmt_s(batch)} ms",
              f"{fmt_s(batch / len(triples))} ms", "—")
        worst = max(both, both_bad)
        if p == 0.4:
            t.targets.append(("policy iteration, one setting < 1 ms", f"{fmt_s(worst)} ms (p_in {p:g})",
                              worst < TARGET_PI_S))
    t.notes.append("best of k runs (k = %d) after a warm-up; 'one setting' solves both tasks in one batched "
                   "numpy.linalg.solve per iteration" % k)
    return t


def _episodes_table(quick: bool, workers: int) -> tuple[Table, float]:
    from experiments import mouse_cheese as mc

    n_settings = 96 if quick else 192
    cfg = mc.Config(subset=n_settings, studies=("policy-iteration",))
    episodes = cfg.total_episodes()
    full = mc.Config()
    t = Table("mouse_cheese-episodes", f"mouse and cheese: episodes on the compiled Ψ^C2H tree "
              f"({n_settings} settings sampled from the paper's {mc.Config().settings} × {cfg.episodes} episodes)",
              ["workers", "wall", "CPU", "episodes/s", "ticks/s", "µs/tick (CPU)", "mean ticks", "speed-up"])
    walls, cpus = {}, {}
    for w in sorted({1, workers}):
        c0 = _cpu()
        t0 = time.perf_counter()
        res = mc.run(cfg, w)
        wall = time.perf_counter() - t0  # includes starting the workers
        cpu = _cpu() - c0
        ticks = sum(r["mean_trace_length"] * r["episodes"] for r in res.rows)
        walls[w], cpus[w] = wall, cpu
        t.add(w, f"{wall:.1f} s", f"{cpu:.1f} s", fmt_rate(episodes / wall), fmt_rate(ticks / wall),
              f"{cpu / ticks * 1e6:.1f}", f"{ticks / episodes:.1f}", f"{walls[1] / wall:.2f}" if w != 1 else "1")
        assert res.violations == 0, "a successful trace violates Ψ^C2H"
    rate = episodes / walls[workers]
    projected = full.total_episodes() / rate
    ideal = full.total_episodes() * cpus[workers] / episodes / workers
    t.notes.append("CPU = user + system time of this process and its (joined) workers; µs/tick (CPU) = CPU / ticks: "
                   "tree tick + planner poll + world step + episode bookkeeping + the holds check of successes "
                   "(memoised)")
    t.notes.append(f"full default study ({full.total_episodes():,} episodes): {projected / 60:.1f} min at the measured "
                   f"{workers}-worker wall rate; {ideal / 60:.1f} min from the CPU time per episode on {workers} "
                   f"otherwise idle cores")
    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
        t.notes.append(f"load average after the runs: {load} (other work on the machine slows the wall times)")
    except OSError:
        pass
    t.targets.append((f"(info) full default study projected on {workers} workers (wall rate / CPU time)",
                      f"{projected / 60:.1f} / {ideal / 60:.1f} min", True))
    return t, projected


def _cpu() -> float:
    """CPU seconds of this process plus its waited-for children (the pool's workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _full_table(workers: int) -> Table:
    from experiments import mouse_cheese as mc

    cfg = mc.Config()
    t = Table("mouse_cheese-full", "mouse and cheese: the full default study (ltlfbt experiment mouse-cheese)",
              ["workers", "episodes", "wall", "CPU", "episodes/s", "violations"])
    c0 = _cpu()
    t0 = time.perf_counter()
    res = mc.run(cfg, workers)
    wall = time.perf_counter() - t0
    cpu = _cpu() - c0
    with tempfile.TemporaryDirectory() as d:
        mc.write_csv(res.rows, Path(d) / "results.csv")
    t.add(workers, f"{cfg.total_episodes():,}", f"{wall / 60:.1f} min", f"{cpu / 60:.1f} min",
          fmt_rate(cfg.total_episodes() / wall), res.violations)
    t.targets.append((f"full default study on {workers} workers < 15 min", f"{wall / 60:.1f} min", wall < TARGET_FULL_S))
    return t


def run(quick: bool = False, workers: int = 2) -> list[Table]:
    """The tables of this benchmark (the convention of the other bench modules)."""
    tables = [_pi_table(quick)]
    ep, _ = _episodes_table(quick, workers)
    tables.append(ep)
    if not quick:
        tables.append(_full_table(workers))
    return tables


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.mouse_cheese", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sample, no full study (about a minute)")
    ap.add_argument("--workers", type=int, default=2, help="workers for the parallel runs (default 2)")
    a = ap.parse_args(argv)
    info = machine_info()
    print("# python -m bench.mouse_cheese" + (" --quick" if a.quick else ""))
    print("# " + "; ".join(f"{k}: {v}" for k, v in info.items() if k in ("nproc", "cpu", "python", "load average at start")))
    print(flush=True)
    tables = run(a.quick, a.workers)
    for t in tables:
        print(t.text(), end="\n\n", flush=True)
    print("targets:")
    for t in tables:
        for what, measured, ok in t.targets:
            info_only = what.startswith("(info)")
            print(f"  {what.removeprefix('(info) ')}: {measured}" + ("" if info_only else f"  {'met' if ok else 'NOT met'}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

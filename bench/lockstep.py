"""``python -m bench lockstep``: does the stack give the same run on an idle and a busy machine?

The same key-door trials (scenes, disturbances and moments from the study's plan, seeds not
tuned on) run three times on the distributed stack at ``--speed max``, through the study's
own runner (experiments/keydoor_study/: one stack, a reset per trial):

1. lock-step, the machine otherwise idle;
2. lock-step again, with both cores kept busy by two CPU-bound processes;
3. ``--free-run`` on the first ``--free-run-scenes`` scenes, for the cost of the lock.

Per trial it compares ``trace.jsonl`` byte for byte and ``summary.json`` but for wall times;
it reports the throughput (sim seconds per wall second of the ticker's loop, summed over the
same trials) of lock-step and free-run side by side, and the barrier's per-step wait p50/p99
from the sim's log. Prints the tables; ``--doc FILE`` writes them as Markdown with the
command (docs/keydoor.md's determinism table comes from here).
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

WALL_FIELDS = ("wall_time", "late_props")  # late_props: which ticks waited for a message, and how long: load


def _burners(n: int):
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


@contextmanager
def busy(n: int):
    """``n`` CPU-bound processes for the duration (0: none)."""
    procs = _burners(n)
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def same_summary(a: dict, b: dict) -> bool:
    """Equal but for wall times: the run's wall seconds and the goals' wire ids (made from the
    ticker's start time, so that a restarted ticker's goals never collide)."""
    def strip(d: dict) -> dict:
        out = {k: v for k, v in d.items() if k not in WALL_FIELDS}
        out["planners"] = {n: {k: v for k, v in p.items() if k != "goal_id"} for n, p in d.get("planners", {}).items()}
        return out
    return strip(a) == strip(b)


def _files(run: Path, name: str) -> tuple[bytes, dict]:
    d = run / "trials" / name
    trace = (d / "trace.jsonl").read_bytes() if (d / "trace.jsonl").exists() else b""
    summ = json.loads((d / "summary.json").read_text()) if (d / "summary.json").exists() else {}
    return trace, summ


def barrier_waits(run: Path) -> list[str]:
    """The sim's closing lines about the lock ("lock-step: N waits on a stage of a step, … p50 …")."""
    out = []
    for log in sorted((run / "logs").glob("stack*/sim.log")):
        out += re.findall(r"lock-step: \d+ (?:steps waited|waits on a stage).*|lock-step: no (?:step waited|wait)|free-run$",
                          log.read_text())
    return out


def throughput(run: Path, names: list[str]) -> tuple[float, float, float]:
    """(sim seconds, wall seconds, their ratio) of the ticker's loops over ``names``."""
    sim = wall = 0.0
    for n in names:
        _t, s = _files(run, n)
        sim += float(s.get("sim_time") or 0.0)
        wall += float(s.get("wall_time") or 0.0)
    return sim, wall, (sim / wall if wall else 0.0)


def main(argv: list[str] | None = None) -> int:
    from experiments import keydoor_study as ks

    ap = argparse.ArgumentParser(prog="python -m bench lockstep", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=20, help="scenes (each in every mode; default 20)")
    ap.add_argument("--seed", type=int, default=5001, help="scene seed of the first (default 5001: not tuned on)")
    ap.add_argument("--modes", default="sound,recover,baseline")
    ap.add_argument("--free-run-scenes", type=int, default=4, help="scenes also run free (default 4)")
    ap.add_argument("--busy-scenes", type=int, help="run only the first N scenes again under load (default: all)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-lockstep"))
    ap.add_argument("--doc", type=Path, help="also write the tables as Markdown to this file")
    a = ap.parse_args(argv)
    modes = tuple(m for m in a.modes.split(",") if m)
    n_dist = a.scenes * 3 // 4
    counts = {"normal": a.scenes - n_dist, "key": n_dist // 3, "door": n_dist // 3, "prize": n_dist - 2 * (n_dist // 3)}
    specs = ks.plan_trials(counts, seed=a.seed, modes=modes, per_kind=0)
    free_specs = [s for s in specs if s.index < a.free_run_scenes]
    busy_specs = [s for s in specs if a.busy_scenes is None or s.index < a.busy_scenes]
    runs = {"idle": a.out / "lockstep-idle", "busy": a.out / "lockstep-busy", "free": a.out / "free-run"}
    t0 = time.monotonic()
    for label, burn, todo, free in (("idle", 0, specs, False), ("busy", 2, busy_specs, False), ("free", 0, free_specs, True)):
        cfg = ks.Config(out=runs[label], video=False, docs=None, free_run=free)
        print(f"== {label}: {len(todo)} trials{' beside 2 CPU-bound processes' if burn else ''}", flush=True)
        with busy(burn):
            ks.run(cfg, todo, progress=lambda r: print(f"   {r.mode} {r.index} seed {r.seed} {r.stage}:{r.kind} "
                                                        f"{r.outcome} {r.ticks} ticks {r.wall_s} s", flush=True))
    rows, same_t, same_s = [], 0, 0
    for s in busy_specs:
        (ta, sa), (tb, sb) = _files(runs["idle"], s.name), _files(runs["busy"], s.name)
        t_ok, s_ok = bool(ta) and ta == tb, bool(sa) and same_summary(sa, sb)
        same_t += t_ok
        same_s += s_ok
        rows.append(f"| {s.mode} | {s.seed} | {s.disturbance or 'none'} | {sa.get('outcome', '?')} | "
                    f"{sa.get('ticks', '?')} / {sb.get('ticks', '?')} | {'yes' if t_ok else 'NO'} | {'yes' if s_ok else 'NO'} |")
    free_names = [s.name for s in free_specs]
    lock = throughput(runs["idle"], free_names)
    free = throughput(runs["free"], free_names)
    cost = 1 - lock[2] / free[2] if free[2] else float("nan")
    lines = [
        f"Command: `python -m bench lockstep {shlex.join(argv or sys.argv[1:])}` ({time.monotonic() - t0:.0f} s).", "",
        f"**{same_t} of {len(busy_specs)}** trials gave the same `trace.jsonl` byte for byte idle and with both cores "
        f"busy; **{same_s} of {len(busy_specs)}** the same `summary.json` but for wall times and wire goal ids.", "",
        "| mode | seed | disturbance | outcome | ticks idle / busy | trace identical | summary identical |",
        "| --- | --- | --- | --- | --- | --- | --- |", *rows, "",
        f"Throughput on the same {len(free_names)} trials, idle, side by side (sim s per wall s of the ticker's loop): "
        f"lock-step {lock[2]:.2f} ({lock[0]:.0f} sim s in {lock[1]:.0f} s), free-run {free[2]:.2f} "
        f"({free[0]:.0f} sim s in {free[1]:.0f} s): the lock costs {100 * cost:.0f} %.", "",
        "The barrier (the sim's log at the end of each stack): " + "; ".join(
            f"{k}: {', '.join(barrier_waits(runs[k])) or '—'}" for k in ("idle", "busy")), "",
    ]
    text = "\n".join(lines)
    print(text)
    if a.doc:
        a.doc.write_text(text, encoding="utf-8")
    return 0 if same_t == len(busy_specs) else 1


if __name__ == "__main__":
    raise SystemExit(main())

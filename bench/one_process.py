"""``python -m bench one-process``: does one process give the stack's trace, trial for trial?

Reads a study run of the distributed stack at lock-step (``OUT/results.csv`` and each trial's
``trace.jsonl``, as ``python -m bench lockstep`` or ``ltlfbt experiment keydoor`` leave them)
and runs every trial again in one process (experiments/keydoor_pipeline.py: the stack's
work classes in the lock-step's order, no Zenoh) with the same mode, scene seed,
disturbance and moment; compares the two ``trace.jsonl`` byte for byte. Prints the table;
``--doc FILE`` writes it as Markdown with the command (docs/keydoor.md § One process and the
stack). Exit code 0 when every trial compared is identical.
"""

from __future__ import annotations

import argparse
import csv
import shlex
import sys
import time
from collections.abc import Iterator
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench one-process", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stack_run", type=Path, help="a study run of the stack (its results.csv and trials/)")
    ap.add_argument("--trials", type=int, help="only the first N rows of results.csv (after --modes)")
    ap.add_argument("--modes", help="only these modes, e.g. sound,baseline (default: every row)")
    ap.add_argument("--follow", action="store_true",
                    help="the stack run is still going: wait for its rows until --trials of them are compared")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-one-process"))
    ap.add_argument("--doc", type=Path, help="also write the table as Markdown to this file")
    a = ap.parse_args(argv)
    results = a.stack_run / "results.csv"
    if not results.is_file() and not a.follow:
        ap.error(f"no {results}: run `python -m bench lockstep` (or `ltlfbt experiment keydoor`) first")
    if a.follow and a.trials is None:
        ap.error("--follow needs --trials N")
    from sim.keydoor import env as kd

    from experiments.keydoor_pipeline import run_pipeline
    from sim.keydoor.disturb import parse_disturbance

    env = kd.make_env()  # one env for every trial: the pipeline builds the scene anew at each
    t0 = time.monotonic()
    lines, same = [], 0
    for i, r in enumerate(_rows(results, a.modes, a.trials, a.follow), 1):
        seed, mode = int(r["seed"]), r["mode"]
        spec = f"{r['stage']}:{r['kind']}" if r["kind"] else None
        dist = parse_disturbance(spec, seed=seed, delay=int(r["delay"])) if spec else None
        out = a.out / Path(r["dir"]).name
        s = run_pipeline("baseline" if mode == "baseline" else "bt", seed, dist, out, env=env,
                         construction=None if mode == "baseline" else mode)
        theirs = (a.stack_run / r["dir"] / "trace.jsonl").read_bytes()
        ok = bool(theirs) and (out / "trace.jsonl").read_bytes() == theirs
        same += ok
        line = (f"| {mode} | {seed} | {spec or 'none'} | {r['delay'] or '—'} | {r['outcome']} / {s.outcome} | "
                f"{r['ticks']} / {s.ticks} | {'yes' if ok else 'NO'} |")
        lines.append(line)
        print(f"[{i}] {line}", flush=True)
    text = "\n".join([
        f"Command: `python -m bench one-process {shlex.join(argv if argv is not None else sys.argv[1:])}` "
        f"({time.monotonic() - t0:.0f} s).", "",
        f"**{same} of {len(lines)}** trials gave the stack's `trace.jsonl` byte for byte in one process.", "",
        "| mode | seed | disturbance | delay (ticks) | outcome stack / one process | ticks stack / one process "
        "| trace identical |", "| --- | --- | --- | --- | --- | --- | --- |", *lines, ""])
    print(text)
    if a.doc:
        a.doc.parent.mkdir(parents=True, exist_ok=True)
        a.doc.write_text(text, encoding="utf-8")
    return 0 if same == len(lines) else 1


def _rows(results: Path, modes: str | None, n: int | None, follow: bool) -> Iterator[dict[str, str]]:
    """The rows of ``results`` to compare, in order (``follow``: waiting for new ones)."""
    seen: set[str] = set()
    while True:
        rows = []
        if results.is_file():
            with results.open(newline="", encoding="utf-8") as f:
                rows = [r for r in csv.DictReader(f) if not modes or r["mode"] in modes.split(",")]
        for r in rows:
            if r["dir"] in seen or (n is not None and len(seen) >= n):
                continue
            seen.add(r["dir"])
            yield r
        if not follow or (n is not None and len(seen) >= n):
            return
        time.sleep(10)


if __name__ == "__main__":
    raise SystemExit(main())

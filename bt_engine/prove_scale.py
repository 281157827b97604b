"""prove at scale: random missions over the whole grammar, proved, and checked against the fuzzer.

:func:`scale_run` draws random missions from the productions M1–M8 (≤ ``max_tasks``
tasks, general-form tasks, every other mission with cross-task links so that the
``recover`` construction has something to re-open) and

1. proves each in the ``sound``, ``recover`` and ``paper`` constructions, until ``missions``
   of them have a verdict (PROVED or VIOLATED, not UNKNOWN) in both ``sound`` and
   ``recover``; UNKNOWNs are counted and reported, not hidden;
2. fuzzes the first ``pairs`` (mission, construction) pairs with a verdict for ``episodes``
   episodes each and compares: a violation the fuzzer finds must be VIOLATED by prove (a
   *disagreement* otherwise), and every VIOLATED is replayed on a fresh real tree
   (:func:`bt_engine.prove.check_replay`) — a VIOLATED the fuzzer missed is shown real
   that way.

``python -m bt_engine.prove_scale [--write docs/soundness.md]`` runs it (the full size
takes about an hour on two cores: the fuzzing dominates) and writes the "Proved at scale"
section after the proved section of docs/soundness.md; ``make chaos`` runs it through
tests/test_prove.py.
"""

from __future__ import annotations

import random
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from .fuzz import fuzz, random_mission
from .grammar import MAnd, MFinally, MissionExpr, MOr, MTask, MUntil, iter_tasks
from .mission import Mission
from .printer import to_prefix
from .prove import ProofResult, check_replay, prove, route

__all__ = ["ScaleReport", "scale_run", "scale_section"]

CONSTRUCTIONS = ("sound", "recover", "paper")


@dataclass
class ScaleReport:
    """The counts of one :func:`scale_run` (every list is of prefix formulas, for a report)."""

    seed: int
    max_tasks: int
    episodes: int
    drawn: int = 0
    verdicts: dict[str, Counter] = field(default_factory=lambda: {c: Counter() for c in CONSTRUCTIONS})
    routes: dict[str, Counter] = field(default_factory=lambda: {c: Counter() for c in CONSTRUCTIONS})
    """Per construction, which route gave each verdict (:func:`bt_engine.prove.route`)."""
    missions_proved: int = 0
    """Missions with a verdict in both sound and recover (the ≥ 500 target)."""
    skipped_unknown: int = 0
    """Missions drawn whose sound or recover search stopped at the budget (UNKNOWN)."""
    productions: Counter = field(default_factory=Counter)
    pairs: int = 0
    fuzzer_violations: int = 0
    """Pairs on which the fuzzer found a violating success."""
    prove_violated: int = 0
    missed_by_fuzzer: int = 0
    """VIOLATED pairs on which the fuzzer found nothing (each replayed and shown real)."""
    replayed_real: int = 0
    disagreements: list[str] = field(default_factory=list)
    """Fuzzer violation without VIOLATED, or a VIOLATED whose replay is not real."""
    unsound: list[str] = field(default_factory=list)
    """A VIOLATED in sound or recover: a bug in the construction."""
    target_missions: int = 0
    target_pairs: int = 0
    finished: bool = False
    """False while running, and in a report a stopped run left (its counts are how far it got)."""
    seconds_prove: float = 0.0
    seconds_fuzz: float = 0.0
    max_prove_seconds: float = 0.0
    states_total: int = 0


def _productions(e: MissionExpr, out: set[str], top: bool = True) -> None:
    """The mission productions (and task forms) ``e`` uses."""
    if isinstance(e, MTask):
        out.add("task (M8)")
        t = e.task
        if t.g_global or t.g_holding or t.f_precondition:
            out.add("general-form task (G GC / F PrC / G HC)")
        return
    if isinstance(e, MFinally):
        out.add("F over a task (M7)" if isinstance(e.child, MTask) else "F over a mission (M7, nested)")
        _productions(e.child, out, False)
        return
    name = {MOr: "∨ (M1)", MAnd: "∧ (M3)", MUntil: "U (M5)"}[type(e)]
    out.add(name)
    if isinstance(e, MUntil) and not isinstance(e.right, MFinally):
        out.add("U with a bare right task (δMonitor)")
    _productions(e.left, out, False)  # type: ignore[attr-defined]
    _productions(e.right, out, False)  # type: ignore[attr-defined]


def _linked(m: Mission) -> bool:
    """True when some task's precondition or constraint reads another task's postcondition atom."""
    from .formula import atoms

    tasks = list(iter_tasks(m.expr))
    posts = {t.name: atoms(t.postcondition) for t in tasks}
    for t in tasks:
        reads = atoms(t.precondition) | atoms(t.task_constraint)
        if any(reads & p for n, p in posts.items() if n != t.name):
            return True
    return False


def _tell(rep: ScaleReport, progress: Callable[[str], None] | None,
          checkpoint: Callable[[ScaleReport], None] | None, text: str) -> None:
    """Every tenth mission or pair: the progress line and the checkpoint (a resumable section)."""
    if progress:
        progress(text)
    if checkpoint:
        checkpoint(rep)


def scale_run(missions: int = 500, pairs: int = 1000, episodes: int = 10_000, seed: int = 2024, max_tasks: int = 3,
              max_states: int = 200_000, timeout: float = 20.0,
              progress: Callable[[str], None] | None = None,
              checkpoint: Callable[[ScaleReport], None] | None = None) -> ScaleReport:
    """Prove random missions, then compare with the fuzzer (module docstring). Two phases:
    every mission is proved first (cheap), then the pairs are fuzzed (the fuzzing
    dominates); ``checkpoint`` gets the report so far every 10 missions and 10 pairs, so a
    run stopped early still says exactly how far it got."""
    rng = random.Random(seed)
    rep = ScaleReport(seed, max_tasks, episodes, target_missions=missions, target_pairs=pairs)
    todo: list[tuple[Mission, str, ProofResult]] = []  # the pairs with a verdict, in order
    while rep.missions_proved < missions or len(todo) < pairs:
        k = rep.drawn
        rep.drawn += 1
        m = random_mission(rng, max_tasks=max_tasks, time_limit=30, t_task_max=10, links=0.8 if k % 2 else 0.0)
        res = {}
        for c in CONSTRUCTIONS:
            t0 = time.perf_counter()
            r = prove(m, c, max_states=max_states, timeout=timeout)
            dt = time.perf_counter() - t0
            rep.seconds_prove += dt
            rep.max_prove_seconds = max(rep.max_prove_seconds, dt)
            rep.states_total += r.states
            rep.verdicts[c][r.verdict] += 1
            rep.routes[c][f"{route(r)} {r.verdict}"] += 1
            res[c] = r
            if r.verdict == "VIOLATED" and c != "paper":
                rep.unsound.append(f"{c}: {to_prefix(m.formula)}")
            if r.verdict != "UNKNOWN" and len(todo) < pairs:
                todo.append((m, c, r))
        if "UNKNOWN" in (res["sound"].verdict, res["recover"].verdict):
            rep.skipped_unknown += 1
        elif rep.missions_proved < missions:
            rep.missions_proved += 1
            used: set[str] = set()
            _productions(m.expr, used)
            if _linked(m):
                used.add("linked tasks (recover re-opens)")
            rep.productions.update(used)
        if rep.drawn % 10 == 0:
            _tell(rep, progress, checkpoint, f"proving: {rep.drawn} drawn, {rep.missions_proved} decided in "
                                             f"sound+recover, {rep.seconds_prove:.0f} s")
    for m, c, r in todo:
        t0 = time.perf_counter()
        fz = fuzz(m, episodes, c, seed=rep.pairs + 1, stop_at_violation=True, memo=True)  # type: ignore[arg-type]
        rep.seconds_fuzz += time.perf_counter() - t0
        rep.pairs += 1
        what = f"{c}: {to_prefix(m.formula)}"
        if fz.violations:
            rep.fuzzer_violations += 1
            if r.verdict != "VIOLATED":
                rep.disagreements.append(f"fuzzer violation, prove {r.verdict}: {what}")
        if r.verdict == "VIOLATED":
            rep.prove_violated += 1
            if check_replay(r):
                rep.replayed_real += 1
            else:
                rep.disagreements.append(f"VIOLATED not real on replay: {what}")
            rep.missed_by_fuzzer += not fz.violations
        if rep.pairs % 10 == 0:
            _tell(rep, progress, checkpoint, f"fuzzing: {rep.pairs} of {len(todo)} pairs, {rep.fuzzer_violations} "
                                             f"fuzzer violations, {len(rep.disagreements)} disagreements, "
                                             f"{rep.seconds_fuzz:.0f} s")
    rep.finished = True
    return rep


def _machine() -> str:
    import os
    import platform

    model = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {len(os.sched_getaffinity(0))} cores (a shared 2-core sandbox), {platform.python_implementation()} " \
           f"{platform.python_version()}"


def scale_section(rep: ScaleReport, command: str, seconds: float) -> str:
    """The "Proved at scale" section of docs/soundness.md."""
    v = rep.verdicts
    rows = ["| construction | PROVED | VIOLATED | UNKNOWN |", "|---|---:|---:|---:|"]
    for c in CONSTRUCTIONS:
        rows.append(f"| {c} | {v[c]['PROVED']} | {v[c]['VIOLATED']} | {v[c]['UNKNOWN']} |")
    prods = "\n".join(f"| {p} | {n} |" for p, n in sorted(rep.productions.items()))
    by_route = "; ".join(f"{c}: " + ", ".join(f"{k} {n}" for k, n in sorted(rep.routes[c].items()))
                         for c in CONSTRUCTIONS if rep.routes[c])
    by_route = f"\n\nBy route (bt_engine/prove.py `route`): {by_route}." if by_route else ""
    ok = not rep.disagreements and not rep.unsound
    short = []
    if rep.missions_proved < rep.target_missions:
        short.append(f"{rep.missions_proved} of the {rep.target_missions} missions decided")
    if rep.pairs < rep.target_pairs:
        short.append(f"{rep.pairs} of the {rep.target_pairs} pairs fuzzed")
    stopped = ("" if rep.finished else
               f"\n**This run was stopped before its end ({', '.join(short) or 'all counted'}); the counts are how far it got.**\n")
    bad = "".join(f"\n- {d}" for d in rep.disagreements + [f"unsound: {u}" for u in rep.unsound])
    return f"""## Proved at scale: random missions, and prove against the fuzzer

*Generated by `{command}` (bt_engine/prove_scale.py) on {time.strftime('%Y-%m-%d', time.gmtime())}, {_machine()};
{seconds / 60:.0f} minutes ({rep.seconds_prove / 60:.0f} proving, {rep.seconds_fuzz / 60:.0f} fuzzing). `make chaos` runs the same
through tests/test_prove.py; `make test` runs it at a small size.*
{stopped}
{rep.drawn} random missions from M1–M8 (seed {rep.seed}, 1–{rep.max_tasks} tasks, general-form tasks, every other one
with cross-task links), each proved in every construction (budget: 200 000 states or 20 s per search).
**{rep.missions_proved} missions are decided in both `sound` and `recover`** ({rep.skipped_unknown} more
drawn had a search stop at the budget, UNKNOWN, and are not counted); every search, per construction:

{chr(10).join(rows)}{by_route}

The {rep.missions_proved} decided missions use these productions (a mission counts once per production):

| production | missions |
|---|---:|
{prods}

**prove against the fuzzer** on the first {rep.pairs} (mission, construction) pairs with a verdict, {rep.episodes:,}
fuzzer episodes each (the random world; the fuzzer stops at its first violation): the fuzzer found a violating
success on {rep.fuzzer_violations} pairs, prove was VIOLATED on {rep.prove_violated}{", all of them in the paper's construction" if not rep.unsound else ""}; {rep.missed_by_fuzzer} VIOLATED the fuzzer missed, each replayed on a fresh real tree and shown real
(SUCCESS at its last tick, Ψ false on the recorded trace): {rep.replayed_real} of {rep.prove_violated} VIOLATED
replayed real. Disagreements: **{len(rep.disagreements)}**; VIOLATED in sound or recover: **{len(rep.unsound)}**.
{'prove and the fuzzer never disagree, and sound and recover are PROVED on every decided mission.' if ok else 'FAILED:' + bad}
Proving took {rep.seconds_prove:.0f} s in all (the slowest search {rep.max_prove_seconds:.1f} s, {rep.states_total:,}
states over all searches).
"""


def splice_scale(doc: str, sec: str) -> str:
    """``doc`` with ``sec`` replacing its "Proved at scale" section, else put after the proved section."""
    import re

    pat = re.compile(r"^## Proved at scale: .*?(?=^## )", re.S | re.M)
    if pat.search(doc):
        return pat.sub(lambda _m: sec.rstrip() + "\n\n", doc, count=1)
    at = doc.find("## What is sampled")
    if at < 0:
        return doc.rstrip() + "\n\n" + sec
    return doc[:at] + sec.rstrip() + "\n\n" + doc[at:]


def main(argv: list[str] | None = None) -> int:
    """``python -m bt_engine.prove_scale``: the "Proved at scale" section of docs/soundness.md."""
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--missions", type=int, default=500)
    ap.add_argument("--pairs", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--max-tasks", type=int, default=3)
    ap.add_argument("--write", metavar="DOC", help="put the section into DOC (docs/soundness.md)")
    ap.add_argument("--partial", metavar="FILE", help="write the section so far to FILE at every checkpoint "
                    "(a run stopped early keeps its counts)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    command = "python -m bt_engine.prove_scale" + (f" --write {a.write}" if a.write else "")
    for flag, val, default in (("--missions", a.missions, 500), ("--pairs", a.pairs, 1000),
                               ("--episodes", a.episodes, 10_000), ("--seed", a.seed, 2024),
                               ("--max-tasks", a.max_tasks, 3)):
        if val != default:
            command += f" {flag} {val}"

    def keep(rep: ScaleReport) -> None:
        if a.partial:
            Path(a.partial).write_text(scale_section(rep, command, time.perf_counter() - t0), encoding="utf-8")

    rep = scale_run(a.missions, a.pairs, a.episodes, a.seed, a.max_tasks,
                    progress=lambda s: print(s, file=sys.stderr, flush=True), checkpoint=keep)
    sec = scale_section(rep, command, time.perf_counter() - t0)
    keep(rep)
    sys.stdout.write(sec)
    if a.write:
        path = Path(a.write)
        path.write_text(splice_scale(path.read_text(encoding="utf-8"), sec), encoding="utf-8")
        print(f"wrote {path}", file=sys.stderr)
    return 0 if not rep.disagreements and not rep.unsound else 1


if __name__ == "__main__":
    raise SystemExit(main())

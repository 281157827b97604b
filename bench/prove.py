"""``python -m bench prove [--quick] [--timeout S] [--no-write]``: how far ``ltlfbt prove``
(explicit-state, breadth first, over the compiled tree × Ψ's automaton) goes.

Rows: the shipped missions (key-door, c2h) in every construction; the documented unsound
classes; random-task missions of 1, 2, 3, 4, 5, 10, 20, 50, 100 tasks in the ∧-chain and
balanced shapes of ``bench/compile.py`` (sound construction, abstract counters), each
shape stopping at its first UNKNOWN (the search hit ``--timeout``). Writes its section to
``bench/prove_results.md`` and into docs/benchmarks.md (``python -m bench`` keeps it).
"""

from __future__ import annotations

import argparse
import re
import time

from . import REPO, Table, machine_info

SIZES = (1, 2, 3, 4, 5, 10, 20, 50, 100)
BEYOND = (200, 500, 1000)
"""The sound construction's shapes go on past the table's 100 tasks: how far, measured."""
QUICK_SIZES = (1, 2, 3)
RESULTS = REPO / "bench" / "prove_results.md"
DOC = REPO / "docs" / "benchmarks.md"
HEAD = "## 5. prove"


def _row(t: Table, label: str, tasks: int | str, construction: str, res, nodes: int, mona: str = "") -> None:  # noqa: ANN001
    from bt_engine.prove import route

    method = route(res)
    t.add(label, tasks, nodes, construction, method, res.verdict, res.states, res.transitions, res.depth,
          f"{res.seconds:.2f}", mona)


def _mona(m) -> str:  # noqa: ANN001
    """The MONA column: how many of the Ψ automata prove builds for ``m`` equal MONA's DFA
    (language equivalence, bt_engine/prove_mona.py); ``n/a`` without ltlf2dfa or mona."""
    from bt_engine.exact import available
    from bt_engine.prove_mona import mission_automata

    if available() is not None:
        return "n/a"
    got = mission_automata(m)
    equal = sum(ok is True for _, ok in got)
    differ = sum(ok is False for _, ok in got)
    if differ:
        return f"**{differ} of {len(got)} DIFFER**"
    return f"{equal} of {len(got)} equal" + (f" ({len(got) - equal} > 10 atoms)" if equal < len(got) else "")


def run(quick: bool = False, timeout: float = 60.0) -> list[Table]:
    import bt_engine as bt
    from bt_engine.prove import prove
    from bt_engine.soundness import CLASSES

    from .compile import SHAPES, mission_text

    cols = ["mission", "tasks", "nodes", "construction", "method", "verdict", "states", "transitions", "depth", "seconds",
            "Ψ automata = MONA"]
    t = Table("prove", "prove: explicit-state search, tree × Ψ automaton (abstract counters)", cols)
    kd_time = None
    for name in ("keydoor", "c2h"):
        m = bt.load_mission(name)
        mona = _mona(m)
        for c in ("paper", "sound", "recover"):
            res = prove(m, c, timeout=timeout)
            _row(t, name, len(m.tasks), c, res, len(bt.compile_mission(m, c)), mona)
            if name == "keydoor" and c == "sound":
                kd_time = res.seconds
    for cls in CLASSES:
        m = cls.mission()
        mona = _mona(m)
        for c in ("paper", "sound"):
            res = prove(m, c, timeout=timeout)
            _row(t, f"class {cls.key}", len(m.tasks), c, res, len(bt.compile_mission(m, c)), mona)
    reached: dict[str, int] = {}
    t20 = None
    for shape in SHAPES:
        for n in (QUICK_SIZES if quick else SIZES + BEYOND):
            m = bt.load_mission(mission_text(n, shape))
            t0 = time.perf_counter()
            res = prove(m, "sound", timeout=timeout)
            _row(t, f"{shape}", n, "sound", res, len(bt.compile_mission(m)), _mona(m) if n <= (20 if shape == "chain" else 5) else "")
            print(f"  {shape} {n}: {res.verdict} {res.states} states {time.perf_counter() - t0:.1f} s", flush=True)
            if res.verdict != "PROVED":
                break
            reached[shape] = n
            if n == 20 and shape == "chain":
                t20 = res.seconds
    # without task composition, for scale: how far the ∧-operand route and one whole-tree search go,
    # and the recover construction (whole tree: its δF re-open tasks of other operands)
    for label, shape, c, how in (("balanced (∧-operands only)", "balanced", "sound", "operands"),
                                 ("chain (whole tree only)", "chain", "sound", False),
                                 ("chain", "chain", "recover", True), ("balanced", "balanced", "recover", True)):
        for n in (QUICK_SIZES if quick else SIZES):
            m = bt.load_mission(mission_text(n, shape))
            res = prove(m, c, timeout=timeout, compositional=how)
            _row(t, label, n, c, res, len(bt.compile_mission(m, c)))
            print(f"  {label} {c} {n}: {res.verdict} {res.states} states {res.seconds:.1f} s", flush=True)
            if res.verdict != "PROVED":
                break
    t.targets = [
        ("key-door proved < 1 s", f"{kd_time:.2f} s" if kd_time is not None else "-", kd_time is not None and kd_time < 1),
        ("20 tasks proved < 60 s", f"{t20:.1f} s" if t20 is not None else
         f"not reached: proved up to {reached.get('chain', 0)} (chain), {reached.get('balanced', 0)} (balanced) tasks "
         f"within {timeout:g} s", t20 is not None and t20 < 60),
    ]
    return [t]


def verify_speed(episodes: int = 1_000_000, jobs: int = 2, check: int = 100_000) -> Table:
    """``ltlfbt verify missions/keydoor.toml --episodes N --jobs J``, timed as a command (wall
    and CPU, the workers included, and the load average beside it: on a shared machine the
    wall time is the machine's, the CPU time ours), and the same verdicts: on ``check``
    episodes the report of plain ticking, of the memo and of the memo over ``jobs`` processes
    (every count)."""
    import os
    import subprocess
    import sys

    from bt_engine.fuzz import fuzz
    import bt_engine as bt

    ltlfbt = [sys.executable, "-c", "import sys; from ltlfbt.cli import main; sys.exit(main())"]
    t = Table("verify", f"verify: the key-door mission (time limit 80, T_TaskMax 30, as verify caps them)",
              ["run", "episodes", "wall s", "CPU s", "load before", "report"])

    def timed(fn):  # noqa: ANN001, ANN202
        load = os.getloadavg()[0]
        c0, t0 = os.times(), time.perf_counter()
        got = fn()
        wall, c1 = time.perf_counter() - t0, os.times()
        cpu = sum(c1[k] - c0[k] for k in range(4))  # user, system, children's user and system
        return got, wall, cpu, load

    cmd = ltlfbt + ["verify", str(REPO / "missions" / "keydoor.toml"), "--episodes", str(episodes), "--no-progress",
                    "--jobs", str(jobs)]
    out, wall, cpu, load = timed(lambda: subprocess.run(cmd, capture_output=True, text=True, check=False).stdout)
    line = next((x for x in out.splitlines() if x.startswith("episodes ")), out.strip()[-120:])
    t.add(f"`ltlfbt verify missions/keydoor.toml --episodes {episodes} --jobs {jobs}`", episodes, f"{wall:.1f}",
          f"{cpu:.1f}", f"{load:.1f}", line)
    print(f"  verify --jobs {jobs}: {wall:.1f} s wall, {cpu:.1f} s CPU (load {load:.1f}): {line}", flush=True)
    m = bt.load_mission("keydoor")  # capped as ltlfbt verify caps it
    m.time_limit, m.t_task_max = min(m.time_limit, 80), min(m.t_task_max, 30)
    m.action_t_task_max = {k: min(v, 30) for k, v in m.action_t_task_max.items()}

    def counts(r):  # noqa: ANN001, ANN202
        return (r.episodes, r.successes, r.failures, r.unfinished, len(r.violations), r.failures_satisfied)

    ref = None
    same = True
    for label, kw in (("plain ticking (`--no-memo`)", {}), ("memo", {"memo": True}),
                      (f"memo, {jobs} jobs", {"memo": True, "jobs": jobs})):
        r, w, c, ld = timed(lambda kw=kw: fuzz(m, check, "sound", **kw))
        ref = counts(r) if ref is None else ref
        same = same and counts(r) == ref
        t.add(f"fuzz in process: {label}", check, f"{w:.1f}", f"{c:.1f}", f"{ld:.1f}", r.summary())
        print(f"  fuzz {label}: {w:.1f} s wall, {c:.1f} s CPU", flush=True)
    t.notes = [f"wall time is the shared machine's (the load average before each run beside it: other processes "
               f"held the cores); CPU time is the run's own: {cpu:.1f} s over {jobs} processes, about "
               f"{cpu / jobs:.0f} s per core — what the wall time would be on {jobs} free cores, not measured here",
               "the memo (remembered transitions, bt_engine/fuzz.py `_Memo`) and the jobs give the same counts as "
               "plain ticking (the rows above; tests/test_prove_scale.py checks every count and violation on random "
               "missions in every construction and world)"]
    t.targets = [(f"verify --episodes {episodes:,} --jobs {jobs} < 60 s on {jobs} cores",
                  f"{wall:.1f} s wall, {cpu:.1f} s CPU over {jobs} processes (load {load:.1f} before)", wall < 60),
                 ("same verdicts as plain ticking", "identical counts" if same else "COUNTS DIFFER", same)]
    return t


def _table_block(tb: Table, command: str = "") -> str:
    """A table's Markdown and its targets (``command``: said when it differs from the section's)."""
    out = [tb.markdown(), ""]
    if command:
        out = [tb.markdown().split("\n", 1)[0], "", f"*`{command}`; {_when()}.*", "",
               tb.markdown().split("\n", 1)[1].lstrip("\n"), ""]
    for what, measured, ok in tb.targets:
        out.append(f"- target {what}: {measured} — {'met' if ok else 'NOT met'}")
    return "\n".join(out).rstrip() + "\n"


def _when() -> str:
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())


def section(tables: list[Table], command: str) -> str:
    info = machine_info()
    out = [f"{HEAD}\n", f"Generated by `{command}` (bench/prove.py); `python -m bench` keeps this section "
           "(it is `bench/prove_results.md`).", "",
           f"- machine: {info.get('cpu', '?')}, {info.get('nproc', '?')} cores; python {info.get('python', '?')}",
           "- `ltlfbt prove`: breadth-first explicit-state search over every proposition state and action status "
           "(a planner may fail at any tick; abstract counters: any T_TaskMax may expire at any tick) on the compiled "
           "tree, in product with Ψ's automaton (a product over Ψ's top-level ∧/∨ of minimised explicit DFAs). "
           "method: `tasks` = the sound construction by composition (each distinct δPPATask searched once against its "
           "contract, the productions by the argument of docs/soundness.md § Proved by composition; bt_engine/prove.py "
           "`_by_tasks`), `∧-operands` = a top-level ∧ proved operand by operand (each subtree alone, past its "
           "successes; `_by_operands`), `whole tree` = one search. "
           "states = distinct product states (tree memories × automaton state); transitions = ticks replayed. "
           "Ψ automata = MONA: each automaton prove builds (one per operand of Ψ's top-level ∧/∨) compared with "
           "ltlf2dfa 2.0 + MONA's DFA of the same formula by a product search for a distinguishing non-empty trace "
           "(bt_engine/prove_mona.py; operands over more than 10 propositions, and the shapes past 20 (chain) and 5 (balanced) tasks, "
           "are not compared).",
           "- a shape stops at its first UNKNOWN (the per-mission timeout); larger sizes were not run.",
           "- at scale (random missions over the whole grammar, and prove against the fuzzer on (mission, "
           "construction) pairs): docs/soundness.md § Proved at scale (`python -m bt_engine.prove_scale`).", ""]
    for tb in tables:
        out.append(tb.markdown())
        out.append("")
        for what, measured, ok in tb.targets:
            out.append(f"- target {what}: {measured} — {'met' if ok else 'NOT met'}")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def splice(doc: str, sec: str) -> str:
    """``doc`` with its prove section replaced by ``sec`` (or ``sec`` put before the robot side)."""
    pat = re.compile(rf"^{re.escape(HEAD)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pat.search(doc):
        return pat.sub(lambda _m: sec + "\n", doc)
    robot = doc.find("## 4. The robot side")
    if robot < 0:
        return doc.rstrip() + "\n\n" + sec
    return doc[:robot] + sec + "\n" + doc[robot:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench prove", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="sizes 1–3 only, not written")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per mission (default 60)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--verify-only", action="store_true", help="only the verify-speed table, put into the "
                    "section already written (the prove tables are kept)")
    a = ap.parse_args(argv)
    if a.verify_only:
        tb = verify_speed()
        print(tb.text())
        block = _table_block(tb, "python -m bench prove --verify-only")
        sec = RESULTS.read_text(encoding="utf-8")
        pat = re.compile(r"^### verify: .*\Z", re.S | re.M)
        sec = pat.sub(lambda _m: block, sec) if pat.search(sec) else sec.rstrip() + "\n\n" + block
        if not a.no_write:
            RESULTS.write_text(sec, encoding="utf-8")
            DOC.write_text(splice(DOC.read_text(encoding="utf-8"), sec), encoding="utf-8")
            print(f"wrote {RESULTS.relative_to(REPO)} and {DOC.relative_to(REPO)}")
        return 0
    command = "python -m bench prove" + (" --quick" if a.quick else "") + (
        f" --timeout {a.timeout:g}" if a.timeout != 60.0 else "")
    tables = run(a.quick, a.timeout)
    if not a.quick:
        tables.append(verify_speed())
    for tb in tables:
        print(tb.text())
        for what, measured, ok in tb.targets:
            print(f"target {what}: {measured} ({'met' if ok else 'NOT met'})")
    if not a.quick and not a.no_write:
        sec = section(tables, command)
        RESULTS.write_text(sec, encoding="utf-8")
        DOC.write_text(splice(DOC.read_text(encoding="utf-8"), sec), encoding="utf-8")
        print(f"wrote {RESULTS.relative_to(REPO)} and {DOC.relative_to(REPO)}")
    return 0

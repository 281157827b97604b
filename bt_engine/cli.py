"""The pure ``ltlfbt`` commands: parse, check, compile, verify, prove and demo.

They need nothing beyond bt_engine (no simulator, no Zenoh), so ``ltlfbt.cli`` adds the
robot-side commands around them. Bad input of any kind prints one message per problem on
stderr and exits with code 2; nothing here prints a traceback for a user's mistake.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import IO

from .errors import LtlfbtError, TraceError

__all__ = ["add_commands", "main"]

EXIT_OK, EXIT_FALSE, EXIT_BAD = 0, 1, 2

_MISSION_HELP = ("a mission file (missions/*.toml), a shipped mission by name (keydoor, c2h), "
                 "or a formula in prefix or infix notation")


def _read_formula_arg(text: str) -> str:
    """``-`` reads the formula from stdin; ``@file`` from a file."""
    if text == "-":
        return sys.stdin.read()
    if text.startswith("@"):
        path = Path(text[1:])
        try:
            return path.read_text(encoding="utf-8")
        except OSError as exc:
            raise TraceError(f"cannot read formula file: {exc.strerror or exc}", origin=str(path)) from None
    return text


def _mission_arg(args: argparse.Namespace):
    from .mission import is_mission_ref, load_mission

    spec = args.mission
    if not is_mission_ref(spec):
        spec = _read_formula_arg(spec)
    return load_mission(spec, syntax=getattr(args, "syntax", "auto"), theta=getattr(args, "theta", None),
                        time_limit=getattr(args, "time_limit", None), t_task_max=getattr(args, "t_task_max", None))


# ---------------------------------------------------------------- parse


def cmd_parse(args: argparse.Namespace, out: IO[str]) -> int:
    from .parser import parse
    from .printer import to_infix, to_prefix

    f = parse(_read_formula_arg(args.formula), args.syntax, origin="<formula>")
    if args.output == "json":
        out.write(json.dumps(_formula_json(f), ensure_ascii=False) + "\n")
    elif args.output == "infix":
        from ._fastparse import INFIX_WORDS, _CONSTS
        from .formula import atoms

        clash = sorted(n for n in atoms(f) if n in INFIX_WORDS or n in _CONSTS)
        if clash:
            raise LtlfbtError(f"error: proposition {clash[0]} is a keyword in infix notation (flloat's), so no infix "
                              "text can name it; print in prefix notation (the default) or rename it")
        out.write(to_infix(f, args.ascii) + "\n")
    else:
        out.write(to_prefix(f, args.ascii) + "\n")
    return EXIT_OK


def _formula_json(f) -> dict:
    from .formula import Atom, Binary, Const, Unary

    if isinstance(f, Atom):
        return {"op": "atom", "name": f.name}
    if isinstance(f, Const):
        return {"op": "const", "value": f.value}
    if isinstance(f, Unary):
        return {"op": type(f).__name__.lower(), "arg": _formula_json(f.arg)}
    assert isinstance(f, Binary)
    return {"op": type(f).__name__.lower(), "left": _formula_json(f.left), "right": _formula_json(f.right)}


# ---------------------------------------------------------------- check


def cmd_check(args: argparse.Namespace, out: IO[str]) -> int:
    from .mission import is_mission_ref, load_mission
    from .parser import parse
    from .semantics import holds

    spec = args.formula
    if is_mission_ref(spec):
        formula = load_mission(spec).formula
    else:
        formula = parse(_read_formula_arg(spec), args.syntax)
    steps = _read_trace_arg(args.trace)
    ok = holds(formula, steps)
    if not args.quiet:
        out.write(f"{'satisfied' if ok else 'violated'} ({len(steps)} steps)\n")
    return EXIT_OK if ok else EXIT_FALSE


# ---------------------------------------------------------------- compile


def _write(path: Path, data: str | bytes) -> None:
    """Write an exporter's output: bytes as they are, text with a final newline. A missing
    directory is made; a path that cannot be written is a bad-input error (exit 2)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, bytes):
            path.write_bytes(data)
        else:
            path.write_text(data if data.endswith("\n") else data + "\n", encoding="utf-8")
    except FileExistsError:  # a parent on the way is a file
        raise LtlfbtError(f"{path}: cannot write: {path.parent} is not a directory") from None
    except OSError as exc:
        raise LtlfbtError(f"{path}: cannot write: {exc.strerror or exc}") from None


def cmd_compile(args: argparse.Namespace, out: IO[str]) -> int:
    from .compiler import compile_mission
    from .export import export

    m = _mission_arg(args)
    _notes(m)
    tree = compile_mission(m, args.construction, args.monitor)
    data = export(tree, args.format)
    if args.output:
        p = Path(args.output)
        _write(p, data)
        sys.stderr.write(f"wrote {p} ({len(tree)} nodes, {tree.construction} construction)\n")
    elif isinstance(data, bytes):
        if sys.stdout.isatty():
            raise LtlfbtError(f"refusing to write {args.format.upper()} bytes to a terminal; pass -o FILE")
        sys.stdout.buffer.write(data)
    else:
        out.write(data if data.endswith("\n") else data + "\n")
    return EXIT_OK


def _notes(m) -> None:  # noqa: ANN001
    """How the authors' notation was read, on stderr (never silently)."""
    for n in m.notation:
        sys.stderr.write(f"note: {n.message}\n")
    if m.notation:
        sys.stderr.write("note: `ltlfbt lint` shows the normalised mission\n")


# ---------------------------------------------------------------- verify


def _progress(total: int, desc: str, enabled: bool) -> tuple[Callable[[int], None], Callable[[], None]]:
    if not enabled:
        return (lambda n: None), (lambda: None)
    try:
        from tqdm import tqdm  # the experiments extra; the core runs without a bar
    except ImportError:
        return (lambda n: None), (lambda: None)

    bar = tqdm(total=total, desc=desc, unit="ep", file=sys.stderr, dynamic_ncols=True, leave=False)
    return bar.update, bar.close


def _dump(dump: Path, report, construction: str) -> list[Path]:
    from .fuzz import shrink
    from .printer import to_prefix
    from .traceio import write_trace

    dump.mkdir(parents=True, exist_ok=True)
    written = []
    for i, (m, ep) in enumerate(report.violations):
        small = shrink(m, construction, ep.states)
        d = dump / f"violation-{i:03d}"
        d.mkdir(exist_ok=True)
        (d / "mission.txt").write_text(to_prefix(m.formula) + "\n", encoding="utf-8")
        with (d / "trace.jsonl").open("w", encoding="utf-8") as fh:
            write_trace(fh, ep.trace)
        with (d / "shrunk.jsonl").open("w", encoding="utf-8") as fh:
            write_trace(fh, small.trace)
        (d / "README.txt").write_text(
            f"construction: {construction}\nseed: {ep.seed}\nsteps: {len(ep.trace)} (shrunk: {len(small.trace)})\n"
            f"check: ltlfbt check @{d / 'mission.txt'} {d / 'shrunk.jsonl'}\n",
            encoding="utf-8",
        )
        written.append(d)
    return written


def cmd_verify(args: argparse.Namespace, out: IO[str]) -> int:
    from .fuzz import FuzzReport, fuzz, fuzz_random

    show = not args.no_progress and sys.stderr.isatty()
    report = FuzzReport()
    if args.mission:
        m = _mission_arg(args)
        if args.time_limit is None:
            m.time_limit = min(m.time_limit, 80)
        if args.t_task_max is None:
            m.t_task_max = min(m.t_task_max, 30)
            m.action_t_task_max = {k: min(v, 30) for k, v in m.action_t_task_max.items()}
        from .compiler import compile_mission

        _notes(m)
        args.construction = compile_mission(m, args.construction, args.monitor).construction  # refuse early, with the grammar error
        upd, close = _progress(args.episodes, f"verify {m.name}", show)
        try:
            report = fuzz(m, args.episodes, args.construction, seed=args.seed, disturb=args.disturb, progress=upd,
                          world=args.world, monitor=args.monitor, memo=not args.no_memo, jobs=args.jobs)
        finally:
            close()
        out.write(f"{m.name} ({args.construction} construction, time limit {m.time_limit}, T_TaskMax {m.t_task_max}, θ {m.theta})\n")
    if args.random_missions:
        args.construction = args.construction or "sound"
        per = max(1, args.episodes // args.random_missions) if args.mission is None else args.episodes
        upd, close = _progress(per * args.random_missions, "verify random missions", show)
        try:
            rnd = fuzz_random(args.random_missions, per, args.construction, seed=args.seed, progress=upd,
                              world=args.world, monitor=args.monitor, memo=not args.no_memo)
        finally:
            close()
        out.write(f"random missions from M1–M8 ({args.construction} construction): {rnd.summary()}\n")
        report.merge(rnd)
    if args.mission is None and not args.random_missions:
        raise LtlfbtError("give a MISSION, --random-missions K, or both")
    out.write(report.summary() + "\n")
    if args.dump and report.violations:
        for d in _dump(Path(args.dump), report, args.construction):
            out.write(f"  counterexample: {d}\n")
    if report.violations:
        out.write(f"{len(report.violations)} successful trace(s) violate the formula\n")
    return EXIT_OK if not report.violations else EXIT_FALSE


# ---------------------------------------------------------------- prove


EXIT_UNKNOWN = 3


def _cex_table(res) -> str:  # noqa: ANN001
    """A counterexample, one line per tick: the true propositions, the actions ticked and
    their statuses (and any failure the run needs), the root's status."""
    lines = []
    for k, step in enumerate(res.trace):
        true = [n for n, v in step.items() if v and not n.startswith("Action_")] or ["·"]
        acts = res.actions[k] if k < len(res.actions) else {}
        ev = res.steps[k].events if k < len(res.steps) else []
        a = ", ".join(f"{n} {v}" for n, v in acts.items()) or "-"
        if ev:
            a += "; " + ", ".join(f"{res.action_names.get(i, i)} {w}" for i, w in ev)
        lines.append(f"  {k:>3}  {' '.join(true):<40} actions: {a:<40} root {res.statuses[k] if k < len(res.statuses) else ''}")
    return "\n".join(lines)


def _write_cex(res, path: Path) -> None:  # noqa: ANN001
    import io

    from .prove import write_counterexample

    buf = io.StringIO()
    write_counterexample(res, buf)
    _write(path, buf.getvalue())


def cmd_prove(args: argparse.Namespace, out: IO[str]) -> int:
    from .prove import prove

    m = _mission_arg(args)
    _notes(m)
    kw = dict(monitor=args.monitor, max_states=args.max_states, timeout=args.timeout, counters=args.counters,
              compositional=not args.whole)
    res = prove(m, args.construction, **kw)
    out.write(res.summary() + "\n")
    if args.mona:
        from .prove_mona import mission_automata

        got = mission_automata(m, args.construction)
        same = sum(ok is True for _, ok in got)
        differ = sum(ok is False for _, ok in got)
        out.write(f"  MONA: {same} of {len(got)} automata of Ψ equal ltlf2dfa + MONA's DFA"
                  + (f", {differ} DIFFER — please report" if differ else "")
                  + (f", {len(got) - same - differ} not compared (> 10 propositions)" if len(got) - same - differ else "")
                  + "\n")
    if res.verdict == "VIOLATED":
        out.write(_cex_table(res) + "\n")
        if args.out:
            _write_cex(res, Path(args.out))
            out.write(f"  wrote {args.out}: ltlfbt check / explain MISSION {args.out} show the violation\n")
        else:
            out.write("  (--out FILE writes it as a trace file for ltlfbt check and explain)\n")
    if args.both:
        both = prove(m, args.construction, direction="completeness", **kw)
        out.write(both.summary() + "\n")
        if both.verdict == "VIOLATED":
            out.write(_cex_table(both) + "\n")
            if args.out:
                p = Path(args.out)
                q = p.with_name(p.stem + "-fails" + (p.suffix or ".jsonl"))
                _write_cex(both, q)
                out.write(f"  wrote {q}\n")
    return {"PROVED": EXIT_OK, "VIOLATED": EXIT_FALSE}.get(res.verdict, EXIT_UNKNOWN)


# ---------------------------------------------------------------- lint and explain


def cmd_lint(args: argparse.Namespace, out: IO[str]) -> int:
    from .lint import lint, variant_mission

    m = _mission_arg(args)
    targets = [m]
    if args.variant:
        targets = [variant_mission(m, args.variant)]
    elif args.all_variants:
        targets += [variant_mission(m, v) for v in m.variants]
    findings = []
    for t in targets:
        fs = lint(t, args.construction)
        if args.exact:
            _confirm_exactly(t, fs)
        findings += fs
    if args.json:
        out.write(json.dumps([f.as_dict() for f in findings], ensure_ascii=False, indent=2) + "\n")
    else:
        for f in findings:
            out.write(f.render() + "\n")
        warnings = sum(f.level == "warning" for f in findings)
        infos = len(findings) - warnings
        out.write(f"{warnings} warning(s), {infos} note(s)\n" if findings else "no findings\n")
    return EXIT_FALSE if args.strict and any(f.level == "warning" for f in findings) else EXIT_OK


def _confirm_exactly(m, findings) -> None:
    """--exact: check each claimed equivalence with ltlf2dfa + MONA and say what it found."""
    from .exact import available, equivalent
    from .formula import atoms
    from .rewrite import simplify

    missing = available()
    small, log = simplify(m.formula, {t.formula for t in m.tasks})
    for f in findings:
        if f.rule not in ("weaker-than-tree", "smaller-formula") or not log or "formula:" not in "".join(f.details):
            continue
        if missing:
            f.details.append(f"exact check skipped: {missing}")
        elif len(atoms(m.formula)) > 12:
            f.details.append("exact check skipped: more than 12 propositions (MONA's DFA grows exponentially)")
        else:
            same = equivalent(m.formula, small)
            f.details.append("exact check (ltlf2dfa + MONA): " + ("equivalent" if same else "NOT equivalent — please report"))


def cmd_explain(args: argparse.Namespace, out: IO[str]) -> int:
    from .explain import explain, render_svg_dot, render_text
    from .printer import to_infix

    from .mission import is_mission_ref

    names: dict = {}
    if is_mission_ref(args.formula):
        from .mission import load_mission

        m = load_mission(args.formula)
        formula = m.formula
        names = {t.formula: t.name for t in m.tasks}
    else:
        from .parser import parse_document

        doc = parse_document(_read_formula_arg(args.formula), args.syntax)
        if doc.formula is None:
            raise LtlfbtError("no formula to explain")
        formula = doc.formula
        names = {f: n for n, f in doc.definitions.items()}
    steps = _read_trace_arg(args.trace)
    r = explain(formula, steps, names=names)
    out.write(render_text(r, names, max_depth=args.depth) + "\n")
    if r.value:
        wit = [(x.formula, x.witness) for x in r.walk() if x.witness is not None and x.value]
        for f, k in wit:
            out.write(f"witness: {to_infix(f, names=names)} at step {k}\n")
    else:
        c = r.culprit()
        out.write(f"culprit: {c.note}\n" if c.formula.__class__.__name__ == "Atom"
                  else f"culprit: {to_infix(c.formula, names=names)} at step {c.step}: {c.note}\n")
    if args.svg:
        from .export.dot import run_dot

        _write(Path(args.svg), run_dot(render_svg_dot(formula, steps, names), "svg"))
        sys.stderr.write(f"wrote {args.svg}\n")
    return EXIT_OK if r.value else EXIT_FALSE


def _read_trace_arg(arg: str) -> list[dict[str, bool]]:
    from .traceio import read_trace

    if arg == "-":
        return read_trace(sys.stdin, "<stdin>")
    path = Path(arg)
    try:
        with path.open(encoding="utf-8") as fh:
            return read_trace(fh, str(path))
    except OSError as exc:
        raise TraceError(f"cannot read trace: {exc.strerror or exc}", origin=str(path)) from None
    except UnicodeDecodeError:
        raise TraceError("trace file is not UTF-8 text", origin=str(path)) from None


# ---------------------------------------------------------------- demo


def cmd_demo(args: argparse.Namespace, out: IO[str]) -> int:
    """Compile the key-door mission, draw it, and fuzz both constructions."""
    from .compiler import compile_mission
    from .export import export
    from .fuzz import fuzz, fuzz_random
    from .mission import load_mission, mission_file

    mission_path = args.mission or mission_file("keydoor")
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    m = load_mission(mission_path)
    tree = compile_mission(m)
    out.write(f"== {m.name}: {m.description}\n")
    from .printer import to_prefix

    out.write(f"   Ψ = {to_prefix(m.formula)}\n   {m.origin}: {len(m.tasks)} tasks, {len(tree)} nodes\n\n")
    out.write(export(tree, "ascii") + "\n")
    for fmt in ("svg", "png"):
        try:
            p = outdir / f"{m.name}-tree.{fmt}"
            _write(p, export(tree, fmt))
            out.write(f"wrote {p}\n")
        except LtlfbtError as exc:
            out.write(f"(no {fmt}: {exc})\n")
    show = sys.stderr.isatty()
    fm = load_mission(mission_path, time_limit=80, t_task_max=30)
    for construction in ("sound", "paper"):
        upd, close = _progress(args.episodes, f"fuzz {construction}", show)
        try:
            rep = fuzz(fm, args.episodes, construction, seed=args.seed, progress=upd)
        finally:
            close()
        out.write(f"soundness fuzzer, {m.name}, {construction:5} construction: {rep.summary()}\n")
    for construction in ("sound", "paper"):
        upd, close = _progress(args.episodes, f"random missions {construction}", show)
        try:
            rep = fuzz_random(max(1, args.episodes // 50), 50, construction, seed=args.seed, progress=upd)
        finally:
            close()
        out.write(f"soundness fuzzer, random missions, {construction:5} construction: {rep.summary()}\n")
    out.write(
        "\nA violation is a run on which the tree succeeded but the trace breaks the formula. The default\n"
        "(sound) construction must show none; the paper's literal one fails on missions with a task not\n"
        "under F or a G constraint — docs/soundness.md has a minimal counterexample for each class.\n"
    )
    return EXIT_OK


# ---------------------------------------------------------------- wiring


_RAW = argparse.RawDescriptionHelpFormatter
"""Every sub-command's help keeps its description's and examples' line breaks."""


def _add_mission_options(p: argparse.ArgumentParser) -> None:
    from .mission import CONSTRUCTIONS

    p.add_argument("--construction", choices=CONSTRUCTIONS, default=None,
                   help="sound: repaired, every success satisfies the formula; paper: the literal tree; recover: "
                   "sound, and a task that fails for want of an earlier task's postcondition has that task redone "
                   "(default: the mission file's `construction`, else sound)")
    p.add_argument("--monitor", choices=("auto", "always", "never"), default="auto",
                   help="δMonitor (runtime verification of Ψ) under the root: auto (default) when the construction "
                        "cannot keep a subformula by the tree's shape, always, or never (refuse such missions)")
    p.add_argument("--syntax", choices=("auto", "prefix", "infix"), default="auto", help="input notation (default: auto)")
    p.add_argument("--theta", type=int, metavar="N", help="max resets of each mission-level F (overrides the file)")
    p.add_argument("--time-limit", type=int, metavar="TICKS", help="mission time limit of δMission")
    p.add_argument("--t-task-max", type=int, metavar="TICKS", help="default T_TaskMax of every action")


def _add_parse(sub: argparse._SubParsersAction) -> None:
    """The ``parse`` sub-command: a formula printed in canonical form."""
    p = sub.add_parser("parse", help="print a formula in canonical form", formatter_class=_RAW, description=(
        "Parse a formula and print it in canonical form.\n\n"
        "Input notation is detected: prefix when the first binary operator comes before\n"
        "any operand (the paper's `U F (a) F (b)`), infix otherwise (`(F a) U (F b)`).\n"
        "Operators: ¬ ! ~ not | ∧ & and | ∨ | or | X F G U; constants true/false (any case).\n"
        "Infix also reads flloat's -> <-> R WX last (U and R chains group to the right).\n"
        "Definitions may come first: `a := F x; b := F y; a U b`."), epilog=(
        "examples:\n"
        "  ltlfbt parse 'U True ∧ Action_Cheese ¬Fire'\n"
        "  ltlfbt parse --infix 'U F (a) F (b)'       # → F a U F b\n"
        "  ltlfbt parse --json '!a & b | X c'\n"
        "  echo 'F (a & G b)' | ltlfbt parse -"))
    p.add_argument("formula", help="the formula; '-' reads stdin, '@FILE' reads a file")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--prefix", dest="output", action="store_const", const="prefix", help="print prefix notation (default)")
    g.add_argument("--infix", dest="output", action="store_const", const="infix", help="print infix notation")
    g.add_argument("--json", dest="output", action="store_const", const="json", help="print the syntax tree as JSON")
    p.add_argument("--ascii", action="store_true", help="ASCII operators (! & |) instead of ¬ ∧ ∨")
    p.add_argument("--syntax", choices=("auto", "prefix", "infix"), default="auto", help="input notation (default: auto)")
    p.set_defaults(func=cmd_parse, output="prefix")


def _add_check(sub: argparse._SubParsersAction) -> None:
    """The ``check`` sub-command: does a trace satisfy a formula."""
    p = sub.add_parser("check", help="does a trace satisfy a formula? (exit 0 yes, 1 no, 2 bad input)",
                       formatter_class=_RAW, description=(
        "Check a finite trace against an LTLf formula (X strong next, U strong until).\n\n"
        "TRACE is JSON Lines: one object per step mapping proposition names to true/false;\n"
        "a name missing from a step is false; keys starting with @ are ignored.\n"
        "Exit code: 0 satisfied, 1 violated, 2 bad input."), epilog=(
        "example:\n"
        "  printf '{\"a\":true}\\n{\"b\":true}\\n' > t.jsonl\n"
        "  ltlfbt check 'a U b' t.jsonl      # satisfied (2 steps)"))
    p.add_argument("formula", help="formula, '@FILE', '-', or a mission (file or shipped name) whose formula to use")
    p.add_argument("trace", help="trace file (JSON Lines), or '-' for stdin")
    p.add_argument("-q", "--quiet", action="store_true", help="no output, only the exit code")
    p.add_argument("--syntax", choices=("auto", "prefix", "infix"), default="auto", help="input notation (default: auto)")
    p.set_defaults(func=cmd_check)


def _add_compile(sub: argparse._SubParsersAction) -> None:
    """The ``compile`` sub-command: a mission's tree drawn or exported."""
    p = sub.add_parser("compile", help="compile a mission into a behavior tree and draw or export it",
                       formatter_class=_RAW, description=(
        "Recognise a mission (PPA tasks combined by M1–M8) and compile it into a behavior\n"
        "tree: ∨ → selector (?), ∧ → parallel (⇉), U → sequence (→), F → δF decorator,\n"
        "each task → the PPA subtree, under the δMission root."), epilog=(
        "examples:\n"
        "  ltlfbt compile missions/keydoor.toml                      # Unicode tree\n"
        "  ltlfbt compile keydoor                                    # the same, shipped, from anywhere\n"
        "  ltlfbt compile missions/keydoor.toml --format png -o kd.png\n"
        "  ltlfbt compile missions/c2h.toml --format groot -o c2h.xml  # BehaviorTree.CPP 4 / Groot2\n"
        "  ltlfbt compile missions/c2h.toml --construction paper\n"
        "  ltlfbt compile missions/keydoor.toml --construction recover   # ↺: what may be redone"))
    p.add_argument("mission", help=_MISSION_HELP)
    p.add_argument("--format", choices=("ascii", "dot", "svg", "png", "groot", "btcpp", "json"), default="ascii",
                   help="output format (default: ascii); groot (alias btcpp) is BehaviorTree.CPP 4 XML that "
                   "BT.CPP ticks exactly like ltlfbt (docs/btcpp.md)")
    p.add_argument("-o", "--output", metavar="OUT", help="write to OUT instead of stdout")
    _add_mission_options(p)
    p.set_defaults(func=cmd_compile)


def _add_verify(sub: argparse._SubParsersAction) -> None:
    """The ``verify`` sub-command: the fuzzer on a mission's tree."""
    p = sub.add_parser("verify", help="fuzz a mission's tree: every successful trace must satisfy the formula",
                       formatter_class=_RAW, description=(
        "Run the compiled tree in random abstract worlds (propositions flip, actions make\n"
        "their postconditions true with some probability, disturbances undo them) until it\n"
        "halts, and check every trace with the LTLf semantics. Prints episodes, successes,\n"
        "failures, violations (successes on traces that break Ψ) and failures on satisfying\n"
        "traces (runs the tree gave up although Ψ held); exit 1 when any violation is found.\n"
        "Unless given, the time limit is capped at 80 ticks and T_TaskMax at 30. The tree's\n"
        "transitions are remembered as they are met (the same episodes, bit for bit, faster;\n"
        "--no-memo ticks every node every time); --jobs N shares a mission's episodes among N\n"
        "processes (the same report)."), epilog=(
        "examples:\n"
        "  ltlfbt verify missions/keydoor.toml --episodes 10000\n"
        "  ltlfbt verify missions/keydoor.toml --episodes 1000000 --jobs 2\n"
        "  ltlfbt verify missions/c2h.toml --episodes 5000 --construction paper --dump cex/\n"
        "  ltlfbt verify --random-missions 200 --episodes 10000\n"
        "  ltlfbt verify --random-missions 200 --episodes 10000 --construction recover"))
    p.add_argument("mission", nargs="?", help=_MISSION_HELP + " (optional with --random-missions)")
    p.add_argument("--episodes", type=int, default=1000, metavar="N", help="episodes to run (default 1000)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--disturb", type=float, default=0.05, metavar="P", help="per-tick disturbance probability (default 0.05)")
    p.add_argument("--random-missions", type=int, default=0, metavar="K", help="also fuzz K random missions from the grammar")
    p.add_argument("--world", choices=("random", "fair", "slow"), default="random",
                   help="how the abstract world changes: random (default: per-proposition flip rates, actions, "
                        "disturbances), fair (every proposition a fair coin each tick), slow (rare flips)")
    p.add_argument("--dump", metavar="DIR", help="write each violation (trace and a shrunk trace) under DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="processes for a mission's episodes (default 1)")
    p.add_argument("--no-memo", action="store_true", help="tick every node on every tick (no remembered transitions)")
    _add_mission_options(p)
    p.set_defaults(func=cmd_verify)


def _add_prove(sub: argparse._SubParsersAction) -> None:
    """The ``prove`` sub-command: every successful run satisfies Ψ, or the shortest one that breaks it."""
    p = sub.add_parser("prove", help="prove that every successful run of a mission's tree satisfies Ψ, or give "
                       "the shortest run that breaks it", formatter_class=_RAW, description=(
        "Explore every sequence of proposition states and action statuses (an action may fail at\n"
        "any tick, and with abstract counters time out) on the compiled tree, in product with\n"
        "an automaton of Ψ, breadth first; the sound construction by composition (each task\n"
        "searched once against its contract, docs/soundness.md). PROVED: no run returns SUCCESS on a trace where Ψ is\n"
        "false. VIOLATED: the shortest such run (--out FILE writes it as a trace file, with the\n"
        "root's and the actions' statuses beside it). Counters: exact T_TaskMax when every limit\n"
        "is small (≤ 8), else abstracted (a timer may expire at any tick: PROVED holds for every\n"
        "limit); the time limit only shortens runs and is compared with the shortest one.\n"
        "--both also looks for the shortest trace satisfying Ψ on which the tree fails while\n"
        "every action does its job (informational: the exit code is the first search's).\n"
        "Exit: 0 proved, 1 violated, 2 bad input, 3 unknown (--max-states or --timeout hit)."), epilog=(
        "examples:\n"
        "  ltlfbt prove missions/keydoor.toml\n"
        "  ltlfbt prove missions/c2h.toml --construction paper --both\n"
        "  ltlfbt prove MISSION --construction paper --out cex.jsonl && ltlfbt explain MISSION cex.jsonl"))
    p.add_argument("mission", help=_MISSION_HELP)
    p.add_argument("--max-states", type=int, default=1_000_000, metavar="N",
                   help="stop with UNKNOWN after N product states (default 1000000)")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="stop with UNKNOWN after S seconds")
    p.add_argument("--counters", choices=("auto", "exact", "abstract"), default="auto",
                   help="T_TaskMax: exact, abstract (any limit), or auto (exact when every limit is ≤ 8)")
    p.add_argument("--both", action="store_true", help="also the shortest satisfying trace on which the tree fails")
    p.add_argument("--whole", action="store_true", help="search the whole tree (no proof by tasks or "
                   "operand by operand)")
    p.add_argument("--mona", action="store_true", help="also compare each automaton of Ψ with ltlf2dfa + MONA's DFA "
                   "(needs the bench extra and mona)")
    p.add_argument("--out", metavar="FILE", help="write the counterexample as a JSON Lines trace file")
    _add_mission_options(p)
    p.set_defaults(func=cmd_prove)


def _add_lint(sub: argparse._SubParsersAction) -> None:
    """The ``lint`` sub-command: what the formula really requires."""
    p = sub.add_parser("lint", help="what the formula really requires, and conditions that can never hold",
                       formatter_class=_RAW, description=(
        "Report findings as FILE:LINE:COL: LEVEL: MESSAGE [rule]. Rules (docs/lint.md):\n"
        "  weaker-than-tree   the formula is equivalent to a smaller one that drops a task the\n"
        "                     tree runs (φ U F ψ ≡ F ψ …); an order-enforcing variant is proposed\n"
        "  unsatisfiable-*    postcondition/precondition/constraints that can never hold\n"
        "  unknown-proposition, unbound-action, unused-definition, parallel-dependency …\n"
        "Exit: 0 (also with warnings), 1 on warnings with --strict, 2 on bad input."), epilog=(
        "examples:\n"
        "  ltlfbt lint missions/c2h.toml\n"
        "  ltlfbt lint missions/c2h.toml --variant ordered\n"
        "  ltlfbt lint missions/keydoor.toml --all-variants --strict --json\n"
        "  ltlfbt lint missions/c2h.toml --exact        # confirm equivalences with ltlf2dfa + MONA"))
    p.add_argument("mission", help=_MISSION_HELP)
    p.add_argument("--json", action="store_true", help="findings as JSON")
    p.add_argument("--strict", action="store_true", help="exit 1 when there is any warning")
    p.add_argument("--variant", metavar="NAME", help="lint variants.NAME of the mission file instead")
    p.add_argument("--all-variants", action="store_true", help="lint the formula and every variant")
    p.add_argument("--exact", action="store_true", help="confirm equivalences exactly (needs ltlf2dfa and mona)")
    _add_mission_options(p)
    p.set_defaults(func=cmd_lint)


def _add_explain(sub: argparse._SubParsersAction) -> None:
    """The ``explain`` sub-command: why a trace satisfies or violates a formula."""
    p = sub.add_parser("explain", help="why a trace satisfies or violates a formula", formatter_class=_RAW,
                       description=(
        "Walk the verdict down the formula: for a violation, the path of counter-witnesses and the\n"
        "culprit (the smallest subformula and step that make it fail); for a satisfied formula,\n"
        "the witness step of each F and U. --svg draws the formula tree with each subformula's\n"
        "verdict at every step. Exit: 0 satisfied, 1 violated, 2 bad input."), epilog=(
        "example:\n"
        "  ltlfbt explain missions/c2h.toml runs/x/trace.jsonl --svg why.svg"))
    p.add_argument("formula", help="formula, '@FILE', '-', or a mission (file or shipped name)")
    p.add_argument("trace", help="trace file (JSON Lines), or '-'")
    p.add_argument("--svg", metavar="OUT", help="also draw the verdict table as SVG")
    p.add_argument("--depth", type=int, default=12, help="how deep to print the reasons (default 12)")
    p.add_argument("--syntax", choices=("auto", "prefix", "infix"), default="auto", help="input notation")
    p.set_defaults(func=cmd_explain)


def _add_demo(sub: argparse._SubParsersAction) -> None:
    """The ``demo`` sub-command: what ``make demo`` runs."""
    p = sub.add_parser("demo", help="compile and draw the key-door mission, then fuzz it", formatter_class=_RAW,
                       description="What `make demo` runs until the robot stack exists.")
    p.add_argument("--mission", help="mission file or shipped name (default keydoor)")
    p.add_argument("--out", default="runs/demo", help="where to write the pictures (default runs/demo)")
    p.add_argument("--episodes", type=int, default=10000, metavar="N", help="fuzzer episodes per construction")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_demo)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register parse, check, compile, verify, prove, lint, explain and demo on a subparsers object,
    in this order (the order of ``ltlfbt --help``), each by its ``_add_<command>``."""
    _add_parse(sub)
    _add_check(sub)
    _add_compile(sub)
    _add_verify(sub)
    _add_prove(sub)
    _add_lint(sub)
    _add_explain(sub)
    _add_demo(sub)


def build_parser() -> argparse.ArgumentParser:
    """The bt_engine-only command line."""
    ap = argparse.ArgumentParser(prog="ltlfbt", description="LTLf missions → behavior trees")
    add_commands(ap.add_subparsers(dest="command", required=True, metavar="COMMAND"))
    return ap


def run(args: argparse.Namespace) -> int:
    """Run a parsed command; turn every LtlfbtError into exit code 2."""
    try:
        return int(args.func(args, sys.stdout))
    except LtlfbtError as exc:
        sys.stderr.write(f"{exc}\n")
        return EXIT_BAD
    except BrokenPipeError:
        return EXIT_OK
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130


def main(argv: list[str] | None = None) -> int:
    """Entry point of the pure commands."""
    return run(build_parser().parse_args(argv))

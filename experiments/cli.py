"""``ltlfbt experiment …``: the paper's studies as commands.

Registering imports nothing heavy (the key-door study's tables of kinds, for its --help);
each handler imports matplotlib, the simulator and the rest of its experiment when it runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path
from typing import IO, TYPE_CHECKING

from bt_engine.errors import LtlfbtError
from bt_engine.mission import CONSTRUCTIONS

if TYPE_CHECKING:
    from experiments.keydoor_study import Config, Result, TrialSpec

__all__ = ["add_commands", "cmd_keydoor", "cmd_mouse_cheese"]

EXIT_OK, EXIT_FALSE = 0, 1


def _bad(message: str) -> LtlfbtError:
    """A bad-input error in the CLI's one-line style (the CLI exits 2)."""
    return LtlfbtError(f"mouse-cheese: error: {message}")


def _cell(text: str, option: str) -> int | None:
    from sim.gridworld import parse_cell

    if text.strip().lower() == "random":
        return None
    try:
        return parse_cell(text)
    except ValueError as exc:
        raise _bad(f"{option}: {exc}") from None


def _positive(name: str, v: int | None) -> None:
    if v is not None and v < 1:
        raise _bad(f"{name} must be at least 1, got {v}")


def _mission(arg: str | None, default: Path) -> Path:
    """``--mission``: a file, or the name of a shipped mission (``keydoor``); ``default`` without one."""
    from bt_engine.mission import mission_file, shipped_missions

    if not arg:
        return default
    if not Path(arg).exists() and arg in shipped_missions():
        return mission_file(arg)
    return Path(arg)


def _wall(seconds: float) -> str:
    m, s = divmod(seconds, 60)
    return f"{int(m)} min {s:.1f} s" if m else f"{s:.1f} s"


def cmd_mouse_cheese(args: argparse.Namespace, out: IO[str]) -> int:
    """Run the policy-iteration sweep and the BT-feedback learning study; write CSV and figures."""
    from experiments import mouse_cheese as mc

    for name in ("episodes", "workers", "learning_runs", "xi", "inference"):
        _positive("--" + name.replace("_", "-"), getattr(args, name))
    if args.gamma is not None and not 0 <= args.gamma < 1:
        raise _bad(f"--gamma must be in [0, 1), got {args.gamma}")
    if args.mu is not None and not 0 < args.mu <= 1:
        raise _bad(f"--mu must be in (0, 1], got {args.mu}")
    if args.floor is not None and not 0 < args.floor < 0.25:
        raise _bad(f"--floor must be in (0, 0.25), got {args.floor}")
    if args.replot:
        return _replot(Path(args.out), out)
    mission = _mission(args.mission, mc.DEFAULT_MISSION)
    if not mission.is_file():
        raise _bad(f"no mission file {mission}")
    studies = {"all": ("policy-iteration", "learning"), "policy-iteration": ("policy-iteration",),
               "learning": ("learning",)}[args.study]
    base = mc.Config.quick() if args.quick else mc.Config()
    cfg = mc.with_overrides(
        base, episodes=args.episodes, gamma=args.gamma, learning_runs=args.learning_runs, xi=args.xi,
        inference=args.inference, mu=args.mu, floor=args.floor, seed=args.seed, mission=mission,
        construction=args.construction, studies=studies,
    )
    cfg = dataclasses.replace(cfg, start=_cell(args.start, "--start"),
                              learn_start=_cell(args.learn_start, "--learn-start") if args.learn_start else cfg.learn_start,
                     memo=not args.no_memo, greedy_inference=args.inference_mode == "greedy")
    if cfg.learn_start is None:
        raise _bad("--learn-start needs a cell (the paper starts every learning episode on one cell)")
    mc.C2HRunner(cfg.mission, cfg.construction)  # refuse a wrong mission before starting workers
    workers = args.workers or os.cpu_count() or 1
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)

    total = cfg.total_episodes()
    show = args.progress if args.progress is not None else sys.stderr.isatty()
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="mouse-cheese", unit="ep", unit_scale=True, file=sys.stderr,
                   dynamic_ncols=True, mininterval=0.5 if sys.stderr.isatty() else 30.0)
    out.write(f"mouse-cheese: {cfg.mission.name} ({cfg.construction} construction), {total:,} episodes on "
              f"{workers} worker{'s' if workers != 1 else ''}{' (quick)' if args.quick else ''}\n")
    out.flush()
    try:
        res = mc.run(cfg, workers, bar.update if bar else None)
    finally:
        if bar:
            bar.close()
    csv_path = outdir / "results.csv"
    mc.write_csv(res.rows, csv_path)
    figures = mc.write_figures(res.rows, outdir)
    out.write(mc.summary(res) + "\n")
    out.write(f"wrote {csv_path} ({len(res.rows)} rows)\n")
    for p in figures:
        out.write(f"wrote {p}\n")
    out.write(f"wall time {_wall(res.wall)} for the episodes ({total / max(res.wall, 1e-9):,.0f} episodes/s)\n")
    if res.violations:
        out.write(f"{res.violations} successful trace(s) violate Ψ — the construction is broken, please report\n")
        return EXIT_FALSE
    return EXIT_OK


def _replot(outdir: Path, out: IO[str]) -> int:
    from experiments import mouse_cheese as mc

    csv_path = outdir / "results.csv"
    if not csv_path.is_file():
        raise _bad(f"--replot: no {csv_path} (run the experiment with --out {outdir} first)")
    rows = mc.read_csv(csv_path)
    if not rows or "study" not in rows[0]:
        raise _bad(f"--replot: {csv_path} is not a results.csv of this experiment")
    for p in mc.write_figures(rows, outdir):
        out.write(f"wrote {p}\n")
    return EXIT_OK


def _kd_bad(message: str) -> LtlfbtError:
    """A bad-input error in the key-door study's one-line style (the CLI exits 2)."""
    return LtlfbtError(f"keydoor: error: {message}")


def cmd_keydoor(args: argparse.Namespace, out: IO[str]) -> int:
    """Run the key-door study (Table 3 and the table per kind) on the distributed stack."""
    from experiments import keydoor_study as ks

    outdir = Path(args.out)
    to_docs = args.to_docs if args.to_docs is not None else not (args.quick or args.undisturbed)
    docs = ks.DOCS_IMG if to_docs else None
    if args.table_only:
        return _keydoor_table_only(args, outdir, docs, out)
    cfg = _keydoor_config(args, outdir, docs)
    try:
        specs = ks.plan(cfg)
        todo, _done = ks.pending(outdir, specs)
    except ValueError as exc:
        raise _kd_bad(str(exc)) from None
    _keydoor_banner(cfg, specs, todo, outdir, out)
    show = args.progress if args.progress is not None else sys.stderr.isatty()
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(specs) - len(todo), desc="keydoor", unit="trial", file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.05)

    def progress(row) -> None:
        line = (f"  {row.mode:8s} #{row.index:<3d} seed {row.seed:<4d} {row.label:18s} "
                f"{row.outcome:8s} {row.ticks:4d} ticks {row.wall_s:6.1f} s  {row.reason}")
        if bar is not None:
            bar.write(line, file=sys.stderr)
            bar.update(1)
            bar.set_postfix_str(f"{row.mode} {row.label} {row.outcome}")
        else:
            out.write(line + "\n")
            out.flush()

    try:
        try:
            res = ks.run(cfg, specs, progress=progress,
                         log=(lambda s: bar.write(s, file=sys.stderr)) if bar else (lambda s: (out.write(s + "\n"), out.flush())))
        except ValueError as exc:
            raise _kd_bad(str(exc)) from None
        except RuntimeError as exc:
            out.write(f"keydoor: the stack failed: {exc}\n")
            return EXIT_FALSE
    finally:
        if bar is not None:
            bar.close()
    return _keydoor_report(res, outdir, out)


def _keydoor_table_only(args: argparse.Namespace, outdir: Path, docs: Path | None, out: IO[str]) -> int:
    """``--table-only``: explain OUT/results.csv's trials again and rewrite the CSV, table and figure."""
    from experiments import keydoor_study as ks

    csv_path = outdir / "results.csv"
    if not csv_path.is_file():
        raise _kd_bad(f"--table-only: no {csv_path} (run the study with --out {outdir} first)")
    try:
        rows = ks.read_csv(csv_path)
    except ValueError as exc:
        raise _kd_bad(str(exc)) from None
    mission = _mission(args.mission, ks.KEYDOOR)
    rows = ks.reexplain(outdir, rows, mission)
    ks.write_csv(rows, csv_path)
    files = ks.write_outputs(outdir, rows, docs if args.to_docs else None, lambda s: out.write(s + "\n"))
    out.write(ks.render_table(rows, with_paper=True))
    for f in files:
        out.write(f"wrote {f}\n")
    return EXIT_OK


def _keydoor_config(args: argparse.Namespace, outdir: Path, docs: Path | None) -> Config:
    """The study's configuration from the flags, every bad combination refused (exit 2)."""
    from experiments import keydoor_study as ks

    modes = tuple(dict.fromkeys(ks.LEGACY_MODES.get(m.strip(), m.strip()) for m in args.modes.split(",") if m.strip()))
    per_kind = args.per_kind if args.per_kind is not None else (1 if args.quick else 10)
    try:  # the study's numbers are checked by its Config, the kinds by parse_kinds
        cfg = ks.Config(out=outdir, trials=100 if args.trials is None else args.trials, per_kind=per_kind,
                        modes=modes, seed=args.seed, delay=args.delay, speed=args.speed, period=args.period,
                        video=not args.no_video, trial_timeout=args.trial_timeout, docs=docs, free_run=args.free_run)
        kinds = ks.parse_kinds(args.kinds or "")
    except ValueError as exc:
        raise _kd_bad(str(exc)) from None
    mission = _mission(args.mission, ks.KEYDOOR)
    if not mission.is_file():
        raise _kd_bad(f"no mission file {mission}")
    if args.undisturbed is not None and (args.undisturbed < 1 or args.trials is not None or args.quick):
        raise _kd_bad("--undisturbed N: N ≥ 1, and neither --trials nor --quick beside it")
    cells = {c: 1 for c in ks.CELLS} if args.quick and args.trials is None else None
    if args.undisturbed is not None:
        cells, per_kind = {"normal": args.undisturbed}, 0
    return dataclasses.replace(cfg, per_kind=per_kind, kinds=kinds, cells=cells, mission=mission.resolve())


def _keydoor_banner(cfg: Config, specs: list[TrialSpec], todo: list[TrialSpec], outdir: Path, out: IO[str]) -> None:
    """The study's first line: how many trials, in which modes and cells, how many already done."""
    from experiments import keydoor_study as ks

    paper = cfg.cells or ks.cell_counts(cfg.trials)
    n_kind = sum(s.table == "kind" for s in specs) // len(cfg.modes)
    out.write(f"keydoor: {len(specs)} trials ({', '.join(cfg.modes)}; per mode the paper's table "
              + ", ".join(f"{c} {n}" for c, n in paper.items())
              + f", and {n_kind} more for ≥ {cfg.per_kind} per kind cell) on the distributed stack at --speed "
              + ("max" if cfg.speed is None else f"{cfg.speed:g}") + f", results in {outdir}; "
              + f"{len(specs) - len(todo)} already there\n")
    out.flush()


def _keydoor_report(res: Result, outdir: Path, out: IO[str]) -> int:
    """The study's table, the files written, the wall time; exit 1 when a tree's success violates Ψ^KD."""
    from experiments import keydoor_study as ks

    out.write(ks.render_table(res.rows, with_paper=True))
    out.write(f"wrote {outdir / 'results.csv'} ({len(res.rows)} rows)\n")
    for f in res.files:
        out.write(f"wrote {f}\n")
    ran = [r.wall_s for r in res.rows if r.dir and r.wall_s]
    out.write(f"wall time {_wall(res.wall)} for {res.ran} trial(s) run now"
              + (f"; mean {sum(ran) / len(ran):.1f} s per trial over the {len(ran)} in the CSV" if ran else "") + "\n")
    broken = [r for r in res.rows if r.mode in ks.TREE_MODES and r.outcome == "SUCCESS" and r.trace_satisfies is False]
    if broken:
        out.write(f"{len(broken)} successful tree trace(s) violate Ψ^KD — the construction is broken, please report\n")
        return EXIT_FALSE
    return EXIT_OK


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``experiment`` and its studies on a subparsers object."""
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser("experiment", help="run the paper's studies (mouse and cheese, key-door)", formatter_class=fmt,
                       description="The paper's experiments; each writes a CSV and tables or figures to --out.",
                       epilog="examples:\n  ltlfbt experiment mouse-cheese --quick --out runs/mc-quick\n"
                              "  ltlfbt experiment keydoor --out runs/kd-study")
    esub = p.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")

    _add_mouse_cheese(esub, fmt)
    _add_keydoor_arguments(_add_keydoor_parser(esub, fmt))


def _add_mouse_cheese(esub: argparse._SubParsersAction, fmt: type[argparse.HelpFormatter]) -> None:
    """``experiment mouse-cheese``: its parser, description and flags."""
    q = esub.add_parser("mouse-cheese", help="policy-iteration sweep and BT-feedback learning on Ψ^C2H (§6)",
                        formatter_class=fmt, description=(
        "The paper's §6 on the compiled Ψ^C2H tree of missions/c2h.toml, every episode ticking the\n"
        "real tree with both action nodes bound to planners:\n"
        "  policy iteration  r_other × r_good × r_fire × p_in = 16 × 6 × 6 × 12 settings, policies\n"
        "                    for the Cheese and Home tasks (γ 0.9, goal and fire terminal), 512\n"
        "                    episodes each from a random non-fire start cell;\n"
        "  BT feedback       Eq. (1) state-action tables learned from the tree's return status:\n"
        "                    50 runs × ξ = 200 episodes from s41 (the paper's s_(3,0)) per p_in,\n"
        "                    then 50 inference episodes from random starts per learned policy.\n"
        "Every successful trace is checked against Ψ^C2H with holds; a success that fails the\n"
        "check is a violation (exit 1). Writes OUT/results.csv and OUT/mouse-cheese-*.png.\n"
        "The full default run is about 3.6 million episodes: use every core (--workers)."), epilog=(
        "examples:\n"
        "  ltlfbt experiment mouse-cheese --quick --out runs/mc-quick      # seconds\n"
        "  ltlfbt experiment mouse-cheese --workers 2 --out runs/mc         # the paper's full grid\n"
        "  ltlfbt experiment mouse-cheese --study learning --learning-runs 10\n"
        "  ltlfbt experiment mouse-cheese --study policy-iteration --episodes 128 --start s11"))
    q.add_argument("--out", default="runs/mouse-cheese", metavar="DIR", help="output directory (default runs/mouse-cheese)")
    q.add_argument("--quick", action="store_true",
                   help="small grid (3 × 2 × 2 × 4 settings, 64 episodes; 5 learning runs at 4 p_in): seconds")
    q.add_argument("--study", choices=("all", "policy-iteration", "learning"), default="all", help="which study (default all)")
    q.add_argument("--workers", type=int, metavar="N", help="processes (spawn; default: every core)")
    q.add_argument("--episodes", type=int, metavar="N", help="policy-iteration episodes per setting (default 512; quick 64)")
    q.add_argument("--seed", type=int, metavar="S", help="random seed (default 0)")
    q.add_argument("--gamma", type=float, metavar="G", help="policy-iteration discount factor (default 0.9)")
    q.add_argument("--start", default="random", metavar="CELL",
                   help="start cell of the policy-iteration episodes, e.g. s11, or 'random' (default: uniform "
                        "over the non-fire cells)")
    q.add_argument("--learn-start", metavar="CELL", help="start cell of the learning episodes (default s41 = the paper's s_(3,0))")
    q.add_argument("--learning-runs", type=int, metavar="N", help="independent learning runs per p_in (default 50; quick 5)")
    q.add_argument("--xi", type=int, metavar="N", help="episodes per learning run, the paper's ξ (default 200)")
    q.add_argument("--inference", type=int, metavar="N", help="inference episodes per learned policy (default 50)")
    q.add_argument("--inference-mode", choices=("sample", "greedy"), default="sample",
                   help="inference samples moves from the learned tables (default) or takes the most likely move")
    q.add_argument("--mu", type=float, metavar="MU", help="Eq. (1) discount μ (default 0.9)")
    q.add_argument("--floor", type=float, metavar="P", help="Eq. (1) clip floor before renormalising (default 0.01)")
    q.add_argument("--mission", metavar="FILE", help="mission file or shipped name (default c2h)")
    q.add_argument("--construction", choices=CONSTRUCTIONS, default="sound",
                   help="tree construction (default sound)")
    q.add_argument("--no-memo", action="store_true", help="call holds on every successful trace (no memo; slower)")
    q.add_argument("--replot", action="store_true", help="only redraw the figures from OUT/results.csv")
    q.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    q.set_defaults(func=cmd_mouse_cheese, extras=("experiments",))


def _add_keydoor_parser(esub: argparse._SubParsersAction,
                        fmt: type[argparse.HelpFormatter]) -> argparse.ArgumentParser:
    """``experiment keydoor``: its parser, with the description and the epilog's tables of kinds."""
    from sim.keydoor.disturb import HOLD_TICKS, STAGE_TICKS

    from experiments.keydoor_study import KIND_CELLS, STAGE_KINDS

    return esub.add_parser("keydoor", help="the Fetch key-door study, Table 3 (§7) and per kind, on the distributed stack",
                        formatter_class=fmt, description=(
        "The paper's §7 study in three modes, on the same scenes: baseline (the if-else chain,\n"
        "services.baseline), sound (the paper's compiled Ψ^KD tree: services.ticker --construction\n"
        "sound) and recover (the tree that re-runs an earlier task a disturbance has undone:\n"
        "--construction recover); θ = 1. Router, sim, perception and planner start once; per trial\n"
        "the sim is reset with the trial's seed (trial i: seed S + i in every mode), a fresh process\n"
        "runs the mission, and the study fires the trial's disturbance at its moment — drawn from\n"
        f"the seed uniformly over the stage's action, 1 … {STAGE_TICKS - 1} ticks after it first runs\n"
        f"(a snatch: over the hold, on its 1st … {HOLD_TICKS}th tick with a block in the gripper).\n\n"
        "Two tables:\n"
        "  the paper's table  per mode 40 undisturbed and 20 per stage (--trials N: the 10:5:5:5\n"
        "                     proportions), each kind drawn uniformly from the person's kinds of the\n"
        "                     stage (the moves and snatches that undo no finished task);\n"
        "  per kind           every stage × kind cell below with ≥ --per-kind trials per mode (the\n"
        "                     paper's table's trials of a cell count; the study adds the rest).\n"
        "Every failure is explained from its trace; the prediction of docs/keydoor-study.md is\n"
        "checked cell by cell. Writes OUT/results.csv, OUT/table.md, OUT/keydoor-study-kinds.png\n"
        "and .svg (copied to docs/img/ unless --quick), OUT/videos/<mode>-<cell>.mp4 (the first\n"
        "trial of each cell) and OUT/trials/<trial>/. Resumable: trials already in OUT/results.csv\n"
        "are not run again (interrupt with Ctrl-C, run the same command to go on). About 10 s per\n"
        "trial at --speed max on a 2-core machine: the full study (630 trials) about 2 h, --quick\n"
        "(51) about 9 min."),
        epilog=(
        "the paper's table, kinds drawn per stage (--kinds to change):\n"
        + "".join(f"  {s + ':':7s}{' '.join(ks)}\n" for s, ks in STAGE_KINDS.items())
        + "the cells per kind (sim.keydoor.disturb.KINDS as they apply to each stage):\n"
        + "".join(f"  {s + ':':7s}{' '.join(ks)}\n" for s, ks in KIND_CELLS.items())
        + "\nexamples:\n"
        "  ltlfbt experiment keydoor --out runs/kd-study                  # the full study, 630 trials (~2 h)\n"
        "  ltlfbt experiment keydoor --quick --out runs/kd-quick          # 1 trial per cell and mode (51)\n"
        "  ltlfbt experiment keydoor --quick --per-kind 0 --out runs/kd-q # the paper's 4 cells only (12)\n"
        "  ltlfbt experiment keydoor --modes sound,recover --per-kind 20 --out runs/kd-trees\n"
        "  ltlfbt experiment keydoor --kinds 'door=move-stack,snatch' --out runs/kd-snatch\n"
        "  ltlfbt experiment keydoor --table-only --out runs/kd-study     # explain again, redo table.md\n"
        "  ltlfbt experiment keydoor --out runs/kd-study                  # after Ctrl-C: resumes\n"
        "  ltlfbt experiment keydoor --undisturbed 50 --modes sound --out runs/kd-normal  # 50 undisturbed"))


def _add_keydoor_arguments(k: argparse.ArgumentParser) -> None:
    """``experiment keydoor``'s flags."""
    from services.clock import speed_arg

    from experiments.keydoor_study import MODES

    k.add_argument("--out", default="runs/keydoor-study", metavar="DIR", help="output directory (default runs/keydoor-study)")
    k.add_argument("--quick", action="store_true",
                   help="1 trial per cell of the paper's table and per kind cell (per mode); writes nothing to docs/")
    k.add_argument("--modes", default=",".join(MODES), metavar="M,…",
                   help=f"modes to run (default {','.join(MODES)}; bt is read as sound)")
    k.add_argument("--trials", type=int, metavar="N", help="the paper's table per mode (default 100: 40:20:20:20)")
    k.add_argument("--undisturbed", type=int, metavar="N",
                   help="only N undisturbed trials per mode (how reliable the robot is on the stack; no disturbance, "
                        "nothing written to docs/)")
    k.add_argument("--per-kind", type=int, metavar="N",
                   help="at least N disturbed trials per mode in every stage × kind cell (default 10; quick 1; 0: none added)")
    k.add_argument("--seed", type=int, default=1, metavar="S", help="scene seed of trial 0; trial i uses S + i (default 1)")
    k.add_argument("--delay", type=int, default=None, metavar="TICKS",
                   help="fire every disturbance TICKS after the stage's action first runs (default: drawn per trial)")
    k.add_argument("--kinds", metavar="SPEC",
                   help="the paper's table's kinds per stage, e.g. 'door=move-stack,snatch;prize=move-prize'")
    k.add_argument("--speed", type=speed_arg, default=None, metavar="X|max",
                   help="sim seconds per wall second (default max: as fast as the machine allows)")
    k.add_argument("--period", type=float, default=0.5, metavar="S", help="tick period in sim seconds (default 0.5)")
    k.add_argument("--free-run", action="store_true",
                   help="the sim does not wait for the stack (default: lock-step, so every trial gives the same trace "
                        "on any machine; docs/keys.md)")
    k.add_argument("--trial-timeout", type=float, default=900.0, metavar="S",
                   help="stop a trial after S wall seconds (outcome TIMEOUT; default 900)")
    k.add_argument("--mission", metavar="FILE", help="mission file or shipped name (default keydoor)")
    k.add_argument("--no-video", action="store_true", help="record no videos")
    k.add_argument("--to-docs", action=argparse.BooleanOptionalAction, default=None,
                   help="copy the figure into docs/img/ (default: yes, unless --quick; --table-only: only when given)")
    k.add_argument("--table-only", action="store_true",
                   help="run nothing: explain the trials of OUT/results.csv again from their directories, "
                        "rewrite the CSV's reasons, OUT/table.md and the figure")
    k.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar with the time left on stderr (default: when stderr is a terminal)")
    k.set_defaults(func=cmd_keydoor, extras=("sim", "stack", "experiments"))

"""``ltlfbt experiment …``: the paper's studies as commands.

Registering imports nothing heavy; each handler imports numpy, matplotlib and the
experiment module when it runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path
from typing import IO

from bt_engine.errors import LtlfbtError

__all__ = ["add_commands", "cmd_mouse_cheese"]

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
    mission = Path(args.mission) if args.mission else mc.DEFAULT_MISSION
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


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``experiment`` and its studies on a subparsers object."""
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser("experiment", help="run the paper's studies (mouse and cheese)", formatter_class=fmt,
                       description="The paper's experiments; each writes a CSV and figures to --out.",
                       epilog="examples:\n  ltlfbt experiment mouse-cheese --quick --out runs/mc-quick")
    esub = p.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")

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
    q.add_argument("--mission", metavar="FILE", help="mission file (default missions/c2h.toml)")
    q.add_argument("--construction", choices=("sound", "paper"), default="sound", help="tree construction (default sound)")
    q.add_argument("--no-memo", action="store_true", help="call holds on every successful trace (no memo; slower)")
    q.add_argument("--replot", action="store_true", help="only redraw the figures from OUT/results.csv")
    q.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    q.set_defaults(func=cmd_mouse_cheese)

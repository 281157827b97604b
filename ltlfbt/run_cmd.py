"""``ltlfbt run keydoor``: one key-door trial in one process (sim, perception, planners, tree)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import IO

from bt_engine.errors import LtlfbtError

__all__ = ["add_commands"]


def cmd_run_keydoor(args: argparse.Namespace, out: IO[str]) -> int:
    """Run the trial and print where its files are."""
    from sim.keydoor.disturb import parse_disturbance

    try:
        dist = parse_disturbance(args.disturb, seed=args.seed, delay=args.delay) if args.disturb else None
    except ValueError as exc:
        raise LtlfbtError(str(exc)) from None
    outdir = Path(args.out or f"runs/keydoor-{args.mode}-seed{args.seed}-{time.strftime('%Y%m%d-%H%M%S')}")
    from experiments.keydoor_trial import run_trial

    tty = sys.stderr.isatty()

    def progress(msg: str) -> None:
        if tty:
            sys.stderr.write(f"\r\033[K{msg}")
            sys.stderr.flush()
        elif msg.split()[1].endswith("0"):
            sys.stderr.write(msg + "\n")

    sys.stderr.write("starting the simulator (the first camera frame compiles shaders: ~15 s)…\n")
    from sim.keydoor.perturb import Perturbation

    pert = Perturbation.draw(args.perturb) if args.perturb is not None else None
    s = run_trial(args.mode, args.seed, dist, outdir, progress=progress, max_ticks=args.max_ticks, speed=args.speed,
                  perturbation=pert, construction=args.construction)
    if tty:
        sys.stderr.write("\r\033[K")
    if s.perturbation != "nominal":
        out.write(f"{s.perturbation}\n")
    out.write(f"{s.mode} seed {s.seed}{' ' + s.disturbance if s.disturbance else ''}: {s.outcome} after {s.ticks} ticks "
              f"({s.sim_time:.0f} s simulated, {s.wall_time:.0f} s wall); trace satisfies Ψ^KD: {s.trace_satisfies}\n")
    for e in s.events:
        out.write(f"  {e}\n")
    out.write(f"wrote {outdir}/trace.jsonl, summary.json, video.mp4\n")
    return 0 if s.outcome == "SUCCESS" else 1


def add_commands(sub: argparse._SubParsersAction) -> None:
    from services.clock import speed_arg

    """Register ``run``."""
    p = sub.add_parser("run", help="run a mission on the simulated robot (one process)",
                       formatter_class=argparse.RawDescriptionHelpFormatter, description=(
        "Run one trial: the ManiSkill/SAPIEN Fetch, head-camera perception (OpenCV), the three\n"
        "pick-and-place skills, and the compiled Ψ^KD tree (or the paper's if-else baseline).\n"
        "Writes DIR/trace.jsonl (one line per tick), DIR/summary.json and DIR/video.mp4.\n"
        "Exit code 0 when the mission succeeds, 1 when it fails, 2 on bad input."), epilog=(
        "disturbances (STAGE:KIND): STAGE key|door|prize (a few ticks into that task) or @TICK;\n"
        "KIND move-key|move-door|move-prize|move-stack|snatch|knock-key|remove-key|remove-door|remove-prize\n"
        "perturbed scenes (--perturb SEED): friction, mass, sizes, base and head pose varied, seeded\n\n"
        "examples:\n"
        "  ltlfbt run keydoor --seed 1 --out runs/kd1\n"
        "  ltlfbt run keydoor --mode baseline --disturb key:move-door\n"
        "  ltlfbt run keydoor --disturb door:knock-key --seed 3\n"
        "  ltlfbt run keydoor --construction recover --disturb door:knock-key --delay 5\n"
        "  ltlfbt run keydoor --perturb 7 --speed 1   # a perturbed scene, at real time"))
    rs = p.add_subparsers(dest="world", required=True, metavar="WORLD")
    k = rs.add_parser("keydoor", help="the Fetch key-door task (the paper's Ψ^KD)")
    k.add_argument("--mode", choices=("bt", "baseline"), default="bt", help="the mission tree (default) or the if-else baseline")
    k.add_argument("--construction", choices=("sound", "recover", "paper"),
                   help="the tree's construction (default: the mission file's, sound): recover re-runs an earlier "
                        "task a disturbance has undone (docs/soundness.md)")
    k.add_argument("--disturb", metavar="STAGE:KIND", help="one disturbance, e.g. key:move-door")
    k.add_argument("--delay", type=int, default=2, metavar="TICKS", help="ticks into the stage before it fires (default 2)")
    k.add_argument("--seed", type=int, default=1, help="scene seed (default 1)")
    k.add_argument("--out", metavar="DIR", help="output directory (default runs/keydoor-…)")
    k.add_argument("--max-ticks", type=int, metavar="N", help="stop after N ticks (default: the mission time limit)")
    k.add_argument("--perturb", type=int, metavar="SEED",
                   help="a perturbed scene: friction and mass ±30 %%, block sizes ±2 mm, base pose 5 mm/3°, head 3° "
                        "(sim/keydoor/perturb.py), drawn from SEED")
    k.add_argument("--speed", type=speed_arg, default=None, metavar="X|max",
                   help="at most X sim seconds per wall second (default max: as fast as the machine allows)")
    k.set_defaults(func=cmd_run_keydoor, extras=("sim", "stack"))  # the stack's work classes and wire format, in one process

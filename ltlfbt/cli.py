"""``ltlfbt``: dispatches to the pure bt_engine commands (parse, check, compile, verify,
lint, explain, demo) and to the commands of the upper floors (run, experiment, watch).

Each floor registers its commands through an ``add_commands(subparsers)`` function in the
modules listed in ``_FLOORS``; registering imports nothing heavy (no simulator, no Zenoh):
the handlers import what they need when they run. A command that needs an optional extra
says so with ``set_defaults(extras=(...))``; when one is missing, ``ltlfbt`` exits 2 with the
``pip install`` line to run (ltlfbt/extras.py).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from bt_engine import cli as core_cli

from .extras import MissingExtra, extra_of, message, require

__all__ = ["build_parser", "main"]

# Modules above bt_engine that add subcommands, in the order they appear in --help.
_FLOORS = ("ltlfbt.run_cmd", "experiments.cli", "services.cli")

_DESCRIPTION = """\
Write a robot's goal as an LTLf mission, check it against the PPA task and mission
grammar, compile it into a behavior tree whose every successful run satisfies the
goal, and check traces against it.

start here:
  ltlfbt compile missions/keydoor.toml            the key-door tree, drawn in the terminal
  ltlfbt compile missions/keydoor.toml --format png -o tree.png
  ltlfbt lint missions/c2h.toml                   what the formula really requires
  ltlfbt verify missions/keydoor.toml --episodes 10000
  ltlfbt parse 'U F (a) F (b)' --infix
"""


def build_parser() -> argparse.ArgumentParser:
    """The full command line."""
    ap = argparse.ArgumentParser(
        prog="ltlfbt", description=_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="`ltlfbt COMMAND --help` explains each command with examples.",
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    core_cli.add_commands(sub)
    for name in _FLOORS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:  # a real missing dependency inside the module: say so
                raise
            continue
        mod.add_commands(sub)
    return ap


def _command(args: argparse.Namespace) -> str:
    """The command's words as typed (``run keydoor``, ``experiment mouse-cheese``)."""
    sub = next((getattr(args, k) for k in ("world", "experiment", "action") if isinstance(getattr(args, k, None), str)), "")
    return f"{args.command} {sub}".strip()


def main(argv: list[str] | None = None) -> int:
    """Console entry point: the extras check, then the command (exit 2 on bad input)."""
    args = build_parser().parse_args(argv)
    try:
        require(_command(args), getattr(args, "extras", ()))
        return core_cli.run(args)
    except MissingExtra as exc:
        sys.stderr.write(f"{exc}\n")
        return core_cli.EXIT_BAD
    except ModuleNotFoundError as exc:  # part of an extra installed: name the extra all the same
        extra = extra_of(exc.name)
        if extra is None:
            raise
        sys.stderr.write(message(_command(args), {extra: [str(exc.name)]}) + "\n")
        return core_cli.EXIT_BAD

"""``ltlfbt``: dispatches to the pure bt_engine commands (parse, check, compile, verify,
lint, explain, demo) and to the commands of the upper floors (run, experiment, watch).

Each floor registers its commands through an ``add_commands(subparsers)`` function in the
modules listed in ``_FLOORS``; registering imports nothing heavy (no simulator, no Zenoh):
the handlers import what they need when they run.
"""

from __future__ import annotations

import argparse
import importlib

from bt_engine import cli as core_cli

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


def main(argv: list[str] | None = None) -> int:
    """Console entry point."""
    return core_cli.run(build_parser().parse_args(argv))

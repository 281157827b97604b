"""``ltlfbt``: dispatches to the pure bt_engine commands (parse, check, compile, verify,
demo) and to the commands of the upper floors as they are added."""

from __future__ import annotations

import argparse

from bt_engine import cli as core_cli

__all__ = ["build_parser", "main"]

_DESCRIPTION = """\
Write a robot's goal as an LTLf mission, check it against the PPA task and mission
grammar, compile it into a behavior tree whose every successful run satisfies the
goal, and check traces against it.

start here:
  ltlfbt compile missions/keydoor.toml            the key-door tree, drawn in the terminal
  ltlfbt compile missions/keydoor.toml --format png -o tree.png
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
    return ap


def main(argv: list[str] | None = None) -> int:
    """Console entry point."""
    return core_cli.run(build_parser().parse_args(argv))

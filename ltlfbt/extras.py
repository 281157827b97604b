"""The optional extras of the ``ltlfbt`` package and the check the command line runs first.

``pip install ltlfbt`` is the core (lark, numpy): parse, check, compile, verify, lint,
explain and the exporters. Every other command needs an extra (pyproject.toml); a command
registers the extras it needs with ``set_defaults(extras=(...))`` and :func:`require`
turns a missing one into exit code 2 and the ``pip install`` line to run, before the
command imports anything. :func:`extra_of` maps a module that failed to import to its extra,
for an install that has only part of one.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable

from bt_engine.errors import LtlfbtError

__all__ = ["EXTRAS", "MissingExtra", "extra_of", "install_line", "message", "missing", "require"]

EXTRAS: dict[str, tuple[str, ...]] = {
    "sim": ("sapien", "mani_skill", "torch", "gymnasium", "cv2"),
    "stack": ("zenoh", "msgpack", "supervisor", "zmq"),
    "experiments": ("matplotlib", "tqdm"),
    "bench": ("py_trees", "ltlf2dfa", "sympy", "pythomata"),
    "dev": ("pytest", "hypothesis", "importlinter", "behaviortreepy", "btview", "lxml"),
}
"""Extra → the top-level modules it brings (the import names, not the distribution names)."""


class MissingExtra(LtlfbtError):
    """A command needs an extra that is not installed (exit code 2)."""


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None  # located, not imported
    except (ImportError, ValueError):
        return False


def missing(extras: Iterable[str]) -> dict[str, list[str]]:
    """Each of ``extras`` with any module of it that is not installed → those modules."""
    out = {}
    for extra in extras:
        gone = [m for m in EXTRAS[extra] if not _installed(m)]
        if gone:
            out[extra] = gone
    return out


def extra_of(module: str | None) -> str | None:
    """The extra that brings the top-level module of ``module`` (``zenoh.handlers`` → stack)."""
    top = (module or "").partition(".")[0]
    return next((extra for extra, mods in EXTRAS.items() if top in mods), None)


def install_line(extras: Iterable[str]) -> str:
    """``pip install 'ltlfbt[a,b]'`` for ``extras``, in EXTRAS order."""
    wanted = set(extras)
    return f"pip install 'ltlfbt[{','.join(e for e in EXTRAS if e in wanted)}]'"


def message(command: str, gone: dict[str, list[str]], extras: Iterable[str] = ()) -> str:
    """What to tell the user: which extra is missing, and the ``pip install`` line for ``extras``."""
    wanted = tuple(extras) or tuple(gone)
    what = "; ".join(f"the {e} extra (no module {', '.join(mods)})" for e, mods in gone.items())
    names = ",".join(e for e in EXTRAS if e in wanted)
    return (f"ltlfbt {command}: needs {what}. Install with:\n  {install_line(wanted)}\n"
            f"(in a checkout: pip install -e '.[{names}]', or `make setup` for everything)")


def require(command: str, extras: Iterable[str]) -> None:
    """Raise :class:`MissingExtra` when an extra ``command`` needs is not (wholly) installed."""
    extras = tuple(extras)
    gone = missing(extras)
    if gone:
        raise MissingExtra(message(command, gone, extras))

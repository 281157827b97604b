"""Tables keyed by node class: how each exporter (BT.CPP, JSON, DOT, the labels of every
text format) and the py_trees mirror (bench/tick.py) treats each kind of node.

A table is looked up by a node's *exact* class, never through its bases: a new node kind,
even a subclass of a known one, has no entry until one is written beside it, and every
table that lacks one fails loudly (:class:`UnmappedKind`, naming the class and the table)
instead of treating it as its base. ``tests/test_kinds.py`` lists every node class of
:func:`node_classes` and checks that each table has its entry. docs/architecture.md §
Adding a node kind.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

from .errors import CompileError
from .nodes import Node

__all__ = ["KindTable", "UnmappedKind", "node_classes"]

E = TypeVar("E")


class UnmappedKind(CompileError):
    """A node whose class has no entry in a table (an exporter, the mirror)."""


class KindTable(Generic[E]):
    """Node class → entry (a function, a shape, …), looked up by the exact class."""

    __slots__ = ("what", "entries")

    def __init__(self, what: str) -> None:
        self.what = what
        """What the entries are, for the error: ``"BehaviorTree.CPP element"``, ``"DOT shape"``."""
        self.entries: dict[type, E] = {}

    def add(self, entry: E, *classes: type) -> E:
        """``entry`` for each of ``classes`` (a class has one entry per table)."""
        for cls in classes:
            if cls in self.entries:
                raise ValueError(f"{self.what}: {cls.__name__} has an entry already")
            self.entries[cls] = entry
        return entry

    def register(self, *classes: type) -> Callable[[E], E]:
        """Decorator: the decorated function is the entry for ``classes``."""
        def deco(entry: E) -> E:
            return self.add(entry, *classes)
        return deco

    def __getitem__(self, cls: type) -> E:
        try:
            return self.entries[cls]
        except KeyError:
            raise UnmappedKind(
                f"no {self.what} for node class {cls.__module__}.{cls.__qualname__} (kind "
                f"{getattr(cls, 'kind', '?')!r}): every table looks a node up by its exact class; add the "
                f"class's entry beside the others (docs/architecture.md § Adding a node kind)") from None

    def of(self, node: Node) -> E:
        """The entry for ``node``'s class."""
        return self[type(node)]

    def __contains__(self, cls: object) -> bool:
        return cls in self.entries

    def __iter__(self) -> Iterator[type]:
        return iter(self.entries)


def node_classes() -> list[type[Node]]:
    """Every node class bt_engine builds trees from (public, not a private base), sorted by name."""
    from . import guard, recover  # noqa: F401 - their node classes subclass Node on import

    out: set[type[Node]] = set()
    stack: list[type] = [Node]
    while stack:
        cls = stack.pop()
        for sub in cls.__subclasses__():
            stack.append(sub)
            if sub.__module__.startswith("bt_engine.") and not sub.__name__.startswith("_"):
                out.add(sub)
    return sorted(out, key=lambda c: c.__name__)

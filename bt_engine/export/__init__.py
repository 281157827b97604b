"""Exporters: pure functions from a compiled :class:`~bt_engine.tree.BehaviorTree` to text
or bytes — Graphviz DOT/SVG/PNG in the paper's notation, BehaviorTree.CPP v4 XML for
Groot2 (the tree itself: BT.CPP ticks it exactly like ltlfbt), an indented text tree, and JSON. Every exporter names nodes through one labelling
helper, so all formats agree.

>>> import bt_engine as bt
>>> from bt_engine.export import export
>>> tree = bt.compile_mission("F (∨ (∧ true a) (∧ (∧ true true) (U true (∧ Action_a true))))")
>>> print(export(tree, "ascii").splitlines()[1])
└── ◇ δF  θ = 1
"""

from __future__ import annotations

import json
from typing import Literal

from ..errors import CompileError
from ..tree import BehaviorTree
from ._labels import Label, label, plain
from .dot import render, to_dot
from .btcpp import BtcppExport, ExportError, to_btcpp
from .groot import to_groot
from .jsondata import to_json
from .text import to_ascii

__all__ = ["FORMATS", "BtcppExport", "ExportError", "Format", "Label", "export", "label", "plain", "render", "to_ascii",
           "to_btcpp", "to_dot", "to_groot", "to_json"]

Format = Literal["ascii", "dot", "svg", "png", "groot", "btcpp", "json"]
FORMATS: tuple[str, ...] = ("ascii", "dot", "svg", "png", "groot", "btcpp", "json")
"""The formats :func:`export` writes; ``png`` is bytes, the others text; ``btcpp`` is ``groot``."""


def export(tree: BehaviorTree, fmt: Format, statuses: bool = False) -> str | bytes:
    """``tree`` in format ``fmt`` (one of :data:`FORMATS`); ``statuses`` shows last statuses where a format can."""
    if fmt == "ascii":
        return to_ascii(tree, statuses=statuses)
    if fmt == "dot":
        return to_dot(tree, statuses=statuses)
    if fmt == "svg":
        return render(tree, "svg", statuses=statuses).decode("utf-8")
    if fmt == "png":
        return render(tree, "png", statuses=statuses)
    if fmt == "groot" or fmt == "btcpp":
        return to_groot(tree)
    if fmt == "json":
        return json.dumps(to_json(tree), ensure_ascii=False, indent=2) + "\n"
    raise CompileError(f"unknown export format {fmt!r}: choose one of {', '.join(FORMATS)}")

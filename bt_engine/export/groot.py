"""BehaviorTree.CPP v4 XML for BT.CPP and Groot2 (``--format groot``, alias ``btcpp``).

The file is the tree itself, not a drawing of it: :func:`to_groot` writes the export of
:mod:`bt_engine.export.btcpp`, which stock BehaviorTree.CPP 4 loads and ticks exactly like
ltlfbt (built-in nodes and scripts for everything but the mission's actions, which
``<TreeNodesModel>`` declares for Groot2). A tree with a node the exporter cannot express
exactly is refused with :class:`~bt_engine.export.btcpp.ExportError`.
"""

from __future__ import annotations

from ..tree import BehaviorTree
from .btcpp import ExportError, to_btcpp

__all__ = ["ExportError", "to_groot"]


def to_groot(tree: BehaviorTree) -> str:
    """``tree`` as BehaviorTree.CPP v4 XML that ticks like it; Groot2 opens the same file."""
    return to_btcpp(tree).xml

"""The one status enum every node returns."""

from __future__ import annotations

from enum import Enum

__all__ = ["STATUS_VALUES", "Status"]


class Status(Enum):
    """What a node reports after a tick."""

    IDLE = "IDLE"
    """Not ticked since the last reset; a node never returns it from ``tick``."""
    SUCCESS = "SUCCESS"
    """The node achieved what it stands for."""
    FAILURE = "FAILURE"
    """The node cannot achieve it (under the current attempt)."""
    RUNNING = "RUNNING"
    """Still working; tick again."""

    def __str__(self) -> str:
        return self.value


STATUS_VALUES = frozenset(s.value for s in Status)
"""The statuses' names, as a ``bt/status`` message carries them (services/keys.py)."""

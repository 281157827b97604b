"""Deep formulas (a 1000-task mission is a 1000-deep ∧ chain) need a deeper Python stack
than the default recursion limit; the public entry points raise it while they run."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import TypeVar

__all__ = ["deep"]

F = TypeVar("F", bound=Callable)
LIMIT = 60_000


def deep(fn: F) -> F:
    """Run ``fn`` with the recursion limit raised to ``LIMIT`` (restored afterwards)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        old = sys.getrecursionlimit()
        if old >= LIMIT:
            return fn(*args, **kwargs)
        sys.setrecursionlimit(LIMIT)
        try:
            return fn(*args, **kwargs)
        finally:
            sys.setrecursionlimit(old)

    return wrapper  # type: ignore[return-value]

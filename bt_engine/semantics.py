"""Finite-trace LTLf semantics: ``holds(formula, trace)`` by dynamic programming.

Each distinct subformula gets one boolean vector over the trace positions, computed from
its children's vectors with numpy in O(|τ|), so the whole check is O(|φ|·|τ|). X is strong
next (false at the last position) and U strong until, as in the paper.

A trace is a non-empty sequence of mappings from proposition names to booleans (a missing
name is false), or a :class:`Trace` that already holds one column per proposition.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Union

import itertools
import operator

import numpy as np

from .errors import TraceError
from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until, atoms
from ._deep import deep

__all__ = ["Trace", "TraceLike", "evaluate", "holds"]


class Trace:
    """A finite trace stored by column: one boolean numpy vector per proposition.

    Cheap to check many formulas against, and cheap to append to one step at a time.
    """

    __slots__ = ("_columns", "_length", "_rows")

    def __init__(self, columns: Mapping[str, Sequence[bool] | np.ndarray] | None = None, length: int | None = None):
        cols = {k: np.asarray(v, dtype=bool) for k, v in (columns or {}).items()}
        lengths = {len(v) for v in cols.values()}
        if len(lengths) > 1:
            raise TraceError(f"trace columns have different lengths: {sorted(lengths)}")
        n = lengths.pop() if lengths else (length or 0)
        if length is not None and n != length:
            raise TraceError(f"trace columns have length {n}, expected {length}")
        self._columns = cols
        self._length = n
        self._rows: list[Mapping[str, bool]] | None = None

    @classmethod
    def from_steps(cls, steps: Iterable[Mapping[str, bool]], names: Iterable[str] | None = None) -> Trace:
        """Build from step mappings; only ``names`` (default: every name seen) become columns."""
        rows = steps if isinstance(steps, list) else list(steps)
        if names is None:
            seen: dict[str, None] = {}
            for r in rows:
                seen.update(dict.fromkeys(r))
            names = list(seen)
        names = list(names)
        n = len(rows)
        if not names:
            return cls({}, length=n)
        try:
            # Every step has every name (recorded traces do): one pass in C, no Python loop.
            flat = itertools.chain.from_iterable(map(operator.itemgetter(*names), rows))
            table = np.fromiter(flat, dtype=bool, count=n * len(names)).reshape(n, len(names))
            if len(names) == 1:
                table = table.reshape(n, 1)
            cols = {name: table[:, i] for i, name in enumerate(names)}
        except (KeyError, TypeError, ValueError):
            cols = {name: np.fromiter((bool(r.get(name, False)) for r in rows), dtype=bool, count=n) for name in names}
        return cls(cols, length=n)

    def append(self, step: Mapping[str, bool]) -> None:
        """Add one step at the end (amortised O(1) per column); a new name starts all false."""
        n = self._length
        cap = len(next(iter(self._columns.values()))) if self._columns else 0
        for name in set(step) - set(self._columns):
            self._columns[name] = np.zeros(cap, dtype=bool)
        if n >= cap:
            new_cap = max(16, 2 * cap)
            for name, col in self._columns.items():
                grown = np.zeros(new_cap, dtype=bool)
                grown[:n] = col[:n]
                self._columns[name] = grown
        for name, col in self._columns.items():
            col[n] = bool(step.get(name, False))
        self._length = n + 1

    def __len__(self) -> int:
        return self._length

    @property
    def names(self) -> list[str]:
        """Propositions that have a column."""
        return list(self._columns)

    def column(self, name: str) -> np.ndarray:
        """The proposition's values; all false when the trace never mentions it."""
        col = self._columns.get(name)
        return col[: self._length] if col is not None else np.zeros(self._length, dtype=bool)

    def step(self, i: int) -> dict[str, bool]:
        """The mapping at position ``i``."""
        if not 0 <= i < self._length:
            raise IndexError(i)
        return {k: bool(v[i]) for k, v in self._columns.items()}


TraceLike = Union[Trace, Sequence[Mapping[str, bool]]]


def _as_trace(trace: TraceLike, names: Iterable[str]) -> Trace:
    if isinstance(trace, Trace):
        return trace
    if isinstance(trace, (str, bytes)) or not isinstance(trace, Sequence):
        raise TraceError("a trace is a sequence of mappings from proposition names to booleans")
    return Trace.from_steps(trace, names)


def _next_true(v: np.ndarray) -> np.ndarray:
    """Index of the first true at or after each position (len(v) when there is none)."""
    n = len(v)
    idx = np.where(v, np.arange(n), n)
    return np.minimum.accumulate(idx[::-1])[::-1]


@deep
def evaluate(formula: Formula, trace: TraceLike) -> dict[Formula, np.ndarray]:
    """Truth vector of every subformula over every position of the trace."""
    tr = _as_trace(trace, atoms(formula))
    n = len(tr)
    if n == 0:
        raise TraceError("LTLf is defined on non-empty traces; this trace has no step")
    memo: dict[Formula, np.ndarray] = {}

    def go(f: Formula) -> np.ndarray:
        got = memo.get(f)
        if got is not None:
            return got
        if isinstance(f, Atom):
            r = tr.column(f.name)
        elif isinstance(f, Const):
            r = np.full(n, f.value, dtype=bool)
        elif isinstance(f, Not):
            r = ~go(f.arg)
        elif isinstance(f, And):
            r = go(f.left) & go(f.right)
        elif isinstance(f, Or):
            r = go(f.left) | go(f.right)
        elif isinstance(f, Next):
            a = go(f.arg)
            r = np.zeros(n, dtype=bool)
            r[:-1] = a[1:]
        elif isinstance(f, Finally):
            r = np.logical_or.accumulate(go(f.arg)[::-1])[::-1]
        elif isinstance(f, Globally):
            r = np.logical_and.accumulate(go(f.arg)[::-1])[::-1]
        elif isinstance(f, Until):
            a, b = go(f.left), go(f.right)
            nb = _next_true(b)  # first position ≥ i where the right side holds
            na = _next_true(~a)  # first position ≥ i where the left side fails
            r = (nb < n) & (na >= nb)
        else:  # pragma: no cover - every Formula subclass is handled above
            raise TypeError(f"not a formula: {f!r}")
        memo[f] = r
        return r

    go(formula)
    return memo


def holds(formula: Formula, trace: TraceLike, at: int = 0) -> bool:
    """True when the trace satisfies ``formula`` at position ``at`` (default: from the start)."""
    table = evaluate(formula, trace)
    vec = table[formula]
    if not 0 <= at < len(vec):
        raise TraceError(f"position {at} is outside the trace of {len(vec)} steps")
    return bool(vec[at])

"""The project's exceptions, all rooted at :class:`LtlfbtError`.

    LtlfbtError
     ├── ParseError            a formula or mission text that does not parse
     ├── MissionGrammarError   a formula outside the PPA task / mission grammar
     ├── MissionFileError      a mission file that is missing, malformed or inconsistent
     ├── TraceError            a trace file or trace value that is not a trace
     ├── CompileError          a mission that parses but cannot be turned into a tree
     └── BindingError          an action bound to no or to an unknown planner

Every error renders as one or more ``file:line:col: message`` lines via ``str()``, so the
CLI prints them as they are and exits with code 2.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "BindingError",
    "CompileError",
    "LtlfbtError",
    "MissionFileError",
    "MissionGrammarError",
    "ParseError",
    "Span",
    "TraceError",
    "excerpt",
]


@dataclass(frozen=True, slots=True)
class Span:
    """Where a piece of text sits in its source: 1-based line/column and 0-based offsets."""

    line: int
    column: int
    start: int
    end: int


def excerpt(source: str, span: Span) -> str:
    """The source line holding ``span`` with carets under the spanned characters."""
    lines = source.splitlines() or [""]
    text = lines[min(span.line, len(lines)) - 1]
    width = max(1, min(span.end - span.start, len(text) - span.column + 1))
    return f"    {text}\n    {' ' * (span.column - 1)}{'^' * width}"


class LtlfbtError(Exception):
    """Base of every error ltlfbt raises on bad input."""


class ParseError(LtlfbtError):
    """Text that is not a formula: carries line, column, a caret excerpt and a hint."""

    def __init__(
        self,
        message: str,
        *,
        source: str = "",
        span: Span | None = None,
        hint: str | None = None,
        origin: str = "<formula>",
    ) -> None:
        self.message = message
        self.source = source
        self.span = span
        self.hint = hint
        self.origin = origin
        super().__init__(str(self))

    @property
    def line(self) -> int:
        return self.span.line if self.span else 0

    @property
    def column(self) -> int:
        return self.span.column if self.span else 0

    def __str__(self) -> str:
        where = f"{self.origin}:{self.line}:{self.column}" if self.span else self.origin
        out = f"{where}: error: {self.message}"
        if self.span and self.source:
            out += "\n" + excerpt(self.source, self.span)
        if self.hint:
            out += f"\n    hint: {self.hint}"
        return out


class MissionGrammarError(LtlfbtError):
    """A formula that parses but is not a mission of the paper's grammar (M1–M8, PPATask).

    ``rule`` names the production or requirement broken, ``subformula`` the offending part.
    """

    def __init__(
        self,
        message: str,
        *,
        rule: str,
        subformula: str = "",
        source: str = "",
        span: Span | None = None,
        hint: str | None = None,
        origin: str = "<formula>",
        counterexample: str | None = None,
    ) -> None:
        self.message = message
        self.rule = rule
        self.subformula = subformula
        self.source = source
        self.span = span
        self.hint = hint
        self.origin = origin
        self.counterexample = counterexample
        super().__init__(str(self))

    def __str__(self) -> str:
        where = f"{self.origin}:{self.span.line}:{self.span.column}" if self.span else self.origin
        out = f"{where}: error: [{self.rule}] {self.message}"
        if self.subformula:
            out += f"\n    in: {self.subformula}"
        if self.span and self.source:
            out += "\n" + excerpt(self.source, self.span)
        if self.hint:
            out += f"\n    hint: {self.hint}"
        if self.counterexample:
            out += f"\n    counterexample: {self.counterexample}"
        return out


class _Located(LtlfbtError):
    def __init__(self, message: str, *, origin: str = "", line: int = 0, column: int = 0) -> None:
        self.message = message
        self.origin = origin
        self.line = line
        self.column = column
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.origin or "<input>"
        if self.line:
            where += f":{self.line}"
            if self.column:
                where += f":{self.column}"
        return f"{where}: error: {self.message}"


class MissionFileError(_Located):
    """A mission file that cannot be read or is inconsistent (unknown keys, bad values)."""


class TraceError(_Located):
    """A trace that is not a non-empty sequence of proposition → bool mappings."""


class CompileError(LtlfbtError):
    """A mission that is in the grammar but cannot be compiled (e.g. duplicate action names)."""


class BindingError(LtlfbtError):
    """An action bound to a planner that is not registered, or a planner for no action."""

"""A fast path for the parser: a regex tokenizer and hand-written recursive descent that
accept exactly the language of ``prefix.lark`` / ``infix.lark`` and build the same AST.

lark stays the reference: whenever this path finds anything wrong (or anything it is not
sure of) it returns None and :func:`bt_engine.parser.parse_document` re-parses with lark,
which produces the error message. The tests check that both paths agree on random
formulas. About ten times faster than lark on large mission texts.
"""

from __future__ import annotations

import re
import sys

from .errors import Span
from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until

__all__ = ["fast_parse", "token_kinds"]

# Same terminals, same priorities as tokens.lark (keywords before NAME).
_TOKEN = re.compile(
    r"""
    (?:[ \t\f\r\n]+|\#[^\n]*)*    # white space and comments before the token
    (?:
    (?P<OR>∨|\|\||\||\\/|or\b)
  | (?P<AND>∧|&&|&|/\\|and\b)
  | (?P<NOT>¬|!|~|not\b)
  | (?P<UNTIL>U\b)
  | (?P<NEXT>X\b)
  | (?P<FINALLY>F\b)
  | (?P<GLOBALLY>G\b)
  | (?P<TRUE>(?:true|True|TRUE|⊤)(?![A-Za-z0-9_]))
  | (?P<FALSE>(?:false|False|FALSE|⊥)(?![A-Za-z0-9_]))
  | (?P<DEFINE>:=)
  | (?P<NAME>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<SEMI>;)
  | (?P<LPAR>\()
  | (?P<RPAR>\))
  | (?P<END>$)
    )
    """,
    re.VERBOSE,
)
_UNARY = {"NOT": Not, "NEXT": Next, "FINALLY": Finally, "GLOBALLY": Globally}
_BINARY = {"OR": Or, "AND": And, "UNTIL": Until}
_PREC = {"OR": 1, "AND": 2, "UNTIL": 3}


class _Fail(Exception):
    pass


class _OffsetSpan:
    """A Span whose line and column are worked out only when an error message asks."""

    __slots__ = ("start", "end", "_lines")

    def __init__(self, start: int, end: int, lines: list[int]) -> None:
        self.start, self.end, self._lines = start, end, lines

    @property
    def line(self) -> int:
        import bisect

        return bisect.bisect_right(self._lines, self.start)

    @property
    def column(self) -> int:
        return self.start - self._lines[self.line - 1] + 1

    def __eq__(self, other: object) -> bool:
        return isinstance(other, (Span, _OffsetSpan)) and (self.start, self.end) == (other.start, other.end)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Span(line={self.line}, column={self.column}, start={self.start}, end={self.end})"


_cache: tuple[str, list[tuple[str, str, int]] | None] = ("", [])


def _tokens(text: str) -> list[tuple[str, str, int]] | None:
    """(kind, text, offset) per token; None at a character no token matches."""
    global _cache
    if _cache[0] is text:
        return _cache[1]
    out = []
    pos = 0
    n = len(text)
    match = _TOKEN.match
    while True:
        m = match(text, pos)
        if m is None:
            out = None
            break
        kind = m.lastgroup
        if kind == "END":
            break
        start = m.start(kind)
        out.append((kind, m.group(kind), start))
        pos = m.end()
        if pos >= n:
            break
    _cache = (text, out)
    return out


class _Parser:
    def __init__(self, text: str, toks: list[tuple[str, str, int]], syntax: str) -> None:
        self.text = text
        self.toks = toks
        self.i = 0
        self.defs: dict[str, Formula] = {}
        self.syntax = syntax
        # line starts, for line/column of a position
        self.lines = [0] + [m.end() for m in re.finditer("\n", text)]

    def span(self, start: int, end: int) -> Span:
        return _OffsetSpan(start, end, self.lines)  # type: ignore[return-value]

    def peek(self, k: int = 0) -> str:
        j = self.i + k
        return self.toks[j][0] if j < len(self.toks) else "$END"

    def end_of_last(self) -> int:
        kind, val, pos = self.toks[self.i - 1]
        return pos + len(val)

    def document(self) -> tuple[dict[str, Formula], Formula | None]:
        while self.peek() == "NAME" and self.peek(1) == "DEFINE":
            name = self.toks[self.i][1]
            if name in self.defs:
                raise _Fail  # lark reports duplicates with positions
            self.i += 2
            f = self.formula()
            if self.peek() == "SEMI":
                self.i += 1
            self.defs[name] = f
        if self.peek() == "$END":
            if not self.defs:
                raise _Fail  # an empty text: lark's path says so
            return self.defs, None
        f = self.formula()
        if self.peek() != "$END":
            raise _Fail
        return self.defs, f

    def formula(self) -> Formula:
        return self.prefix() if self.syntax == "prefix" else self.infix(1)

    # ---- prefix: every operator before its operands

    def prefix(self) -> Formula:
        kind = self.peek()
        if kind == "$END":
            raise _Fail
        _, val, start = self.toks[self.i]
        if kind in _BINARY:
            self.i += 1
            a = self.prefix()
            b = self.prefix()
            return _BINARY[kind](a, b, span=self.span(start, self.end_of_last()))
        if kind in _UNARY:
            self.i += 1
            a = self.prefix()
            return _UNARY[kind](a, span=self.span(start, self.end_of_last()))
        return self.primary(self.prefix)

    def primary(self, inner) -> Formula:
        kind = self.peek()
        if kind == "$END":
            raise _Fail
        _, val, start = self.toks[self.i]
        if kind == "NAME":
            self.i += 1
            if val in self.defs:
                return self.defs[val]
            return Atom(val, span=self.span(start, start + len(val)))
        if kind == "TRUE" or kind == "FALSE":
            self.i += 1
            return Const(kind == "TRUE", span=self.span(start, start + len(val)))
        if kind == "LPAR":
            self.i += 1
            f = inner()
            if self.peek() != "RPAR":
                raise _Fail
            self.i += 1
            return f
        raise _Fail

    # ---- infix: precedence climbing, every binary operator left-associative

    def infix(self, min_prec: int) -> Formula:
        start = self.toks[self.i][2] if self.i < len(self.toks) else len(self.text)
        left = self.unary()
        while True:
            kind = self.peek()
            prec = _PREC.get(kind)
            if prec is None or prec < min_prec:
                return left
            self.i += 1
            right = self.infix(prec + 1)
            left = _BINARY[kind](left, right, span=self.span(start, self.end_of_last()))

    def unary(self) -> Formula:
        kind = self.peek()
        if kind in _UNARY:
            _, _, start = self.toks[self.i]
            self.i += 1
            a = self.unary()
            return _UNARY[kind](a, span=self.span(start, self.end_of_last()))
        return self.primary(lambda: self.infix(1))


def token_kinds(text: str) -> list[tuple[str, int]] | None:
    """(kind, line) of every token, or None when the text has a character no token matches."""
    toks = _tokens(text)
    if toks is None:
        return None
    out = []
    line, last = 1, 0
    for kind, _val, pos in toks:
        line += text.count("\n", last, pos)
        last = pos
        out.append((kind, line))
    return out


def fast_parse(text: str, syntax: str) -> tuple[dict[str, Formula], Formula | None] | None:
    """(definitions, final formula) — or None whenever lark should decide (and report)."""
    toks = _tokens(text)
    if toks is None:
        return None
    p = _Parser(text, toks, syntax)
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 20 * len(toks) + 1000))
    try:
        return p.document()
    except (_Fail, RecursionError):
        return None
    finally:
        sys.setrecursionlimit(old)

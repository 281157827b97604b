"""A fast path for the parser: a one-regex tokenizer and a hand-written parser that
accept exactly the language of ``prefix.lark`` / ``infix.lark`` and build the same AST,
with the same spans.

lark stays the reference: whenever this path finds anything wrong (or anything it is not
sure of) it returns None and :func:`bt_engine.parser.parse_document` re-parses with lark,
which produces the error message. The tests check that both paths agree on random
formulas, spans included.

Where the speed comes from: the tokenizer is one ``re.findall`` (token texts only) and a
dict lookup per token. Prefix notation is parsed by an explicit stack, one loop iteration
per token, so a 1000-deep mission needs no deep Python recursion. Nodes are built
without ``__init__`` (see :class:`bt_engine.formula._Slots`), with their structural hash
computed on the way up, and with a lazy span: the node points at the text's
:class:`Positions` and the token indices it spans, and offsets, lines and columns are
worked out only when a span is first read (error messages, lint), by scanning the text
once more. A 1000-task mission (120 KiB) parses in about 50 ms.
"""

from __future__ import annotations

import bisect
import re
import sys
from collections.abc import Iterator

from .errors import Span
from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, SpanSource, Until, _Slots

__all__ = ["Tokens", "detect", "fast_parse", "fast_parse_tokens", "token_kinds", "tokenize"]

# Token kinds. Binary operators < 3, unary operators < 7 (the prefix parser's test); then
# the infix-only ones: -> and <-> (their own characters), and R, WX, last, end, which the
# tokenizer gives as NAME and only the infix parser reads as keywords. None is NAME.
OR, AND, UNTIL, NOT, NEXT, FINALLY, GLOBALLY, TRUE, FALSE, LPAR, RPAR, DEFINE, SEMI, END = range(14)
IMPLIES, EQUIV, RELEASE, WEAKNEXT, LAST, ENDKW = range(14, 20)
NAME = None
KIND_NAMES = {
    OR: "OR", AND: "AND", UNTIL: "UNTIL", NOT: "NOT", NEXT: "NEXT", FINALLY: "FINALLY", GLOBALLY: "GLOBALLY",
    TRUE: "TRUE", FALSE: "FALSE", LPAR: "LPAR", RPAR: "RPAR", DEFINE: "DEFINE", SEMI: "SEMI", END: "$END",
    IMPLIES: "IMPLIES", EQUIV: "EQUIV", RELEASE: "RELEASE", WEAKNEXT: "WEAKNEXT", LAST: "LAST", ENDKW: "ENDKW",
    NAME: "NAME",
}


def _cases(word: str) -> list[str]:
    """Every upper/lower-case spelling of ``word``."""
    out = [""]
    for ch in word:
        out = [o + c for o in out for c in {ch.lower(), ch.upper()}]
    return out


# true and false in any case, as flloat reads them (both syntaxes).
_CONSTS: dict[str, int] = {**{v: TRUE for v in _cases("true")}, **{v: FALSE for v in _cases("false")}}
# flloat's keywords that are names in prefix notation: R and WX as written, last and end in any case.
INFIX_WORDS: dict[str, int] = {"R": RELEASE, "WX": WEAKNEXT, **{v: LAST for v in _cases("last")},
                               **{v: ENDKW for v in _cases("end")}}

# The fast scanner: white space and comments (possessive: never backtracked into), then one
# token text: a name or keyword, a two-character operator, any other single character
# (checked afterwards: it must be one of the operator characters), or the end of the text.
# It matches at every position it is tried, so findall covers the text without gaps.
_SCAN = re.compile(r"(?:[ \t\f\r\n]|\#[^\n]*)*+([A-Za-z_][A-Za-z0-9_]*|:=|\|\||&&|\\/|/\\|<->|->|.|\Z)", re.S)
_KIND: dict[str, int] = {
    "∨": OR, "||": OR, "|": OR, "\\/": OR, "or": OR,
    "∧": AND, "&&": AND, "&": AND, "/\\": AND, "and": AND,
    "¬": NOT, "!": NOT, "~": NOT, "not": NOT,
    "U": UNTIL, "X": NEXT, "F": FINALLY, "G": GLOBALLY,
    "true": TRUE, "True": TRUE, "TRUE": TRUE,
    "false": FALSE, "False": FALSE, "FALSE": FALSE,
    "->": IMPLIES, "→": IMPLIES, "<->": EQUIV, "↔": EQUIV,
    ":=": DEFINE, ";": SEMI, "(": LPAR, ")": RPAR, "": END,
}
_NAME_START = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz_")

# The exact scanner, the same terminals and priorities as tokens.lark (keywords before
# NAME). Used for texts with ⊤ or ⊥, whose keyword needs a look-ahead the fast scanner
# does not do.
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
  | (?P<TRUE>(?:(?i:true)|⊤)(?![A-Za-z0-9_]))
  | (?P<FALSE>(?:(?i:false)|⊥)(?![A-Za-z0-9_]))
  | (?P<EQUIV><->|↔)
  | (?P<IMPLIES>->|→)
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
_GROUP_KIND = {name: code for code, name in KIND_NAMES.items() if code is not None and code != END}
_GROUP_KIND["NAME"] = NAME  # type: ignore[assignment]


class _Fail(Exception):
    pass


class Positions(SpanSource):
    """Offsets of a text's tokens, worked out on first use (then kept); the span source
    of every node the fast path builds (``at`` = first token << 32 | last token)."""

    __slots__ = ("text", "_starts", "_ends", "_it", "_lines")

    def __init__(self, text: str, starts: list[int] | None = None, ends: list[int] | None = None) -> None:
        self.text = text
        self._starts: list[int] = starts if starts is not None else []
        self._ends: list[int] = ends if ends is not None else []
        self._it: Iterator[re.Match[str]] | None = None if starts is not None else _SCAN.finditer(text)
        self._lines: list[int] | None = None

    def span_at(self, at: int) -> _TokSpan:  # type: ignore[override]
        """The span from token ``at >> 32`` to token ``at & 0xFFFFFFFF``."""
        return _TokSpan(at >> 32, at & 0xFFFFFFFF, self)

    def _fill(self, i: int) -> None:
        starts, ends, it = self._starts, self._ends, self._it
        if it is None:
            return
        for m in it:
            starts.append(m.start(1))
            ends.append(m.end(1))
            if len(starts) > i:
                return
        self._it = None

    def start(self, i: int) -> int:
        """Offset of token ``i``'s first character."""
        if i >= len(self._starts):
            self._fill(i)
        return self._starts[i]

    def end(self, i: int) -> int:
        """Offset just after token ``i``."""
        if i >= len(self._ends):
            self._fill(i)
        return self._ends[i]

    def _line_starts(self) -> list[int]:
        if self._lines is None:
            self._lines = [0] + [m.end() for m in re.finditer("\n", self.text)]
        return self._lines

    def line(self, offset: int) -> int:
        """1-based line of ``offset``."""
        return bisect.bisect_right(self._line_starts(), offset)

    def column(self, offset: int) -> int:
        """1-based column of ``offset``."""
        return offset - self._line_starts()[self.line(offset) - 1] + 1


class _TokSpan:
    """A :class:`Span` from token ``i`` to token ``j`` (inclusive), resolved on first use."""

    __slots__ = ("_i", "_j", "_pos")

    def __init__(self, i: int, j: int, pos: Positions) -> None:
        self._i, self._j, self._pos = i, j, pos

    @property
    def start(self) -> int:
        return self._pos.start(self._i)

    @property
    def end(self) -> int:
        return self._pos.end(self._j)

    @property
    def line(self) -> int:
        return self._pos.line(self.start)

    @property
    def column(self) -> int:
        return self._pos.column(self.start)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (Span, _TokSpan)):
            return (self.start, self.end) == (other.start, other.end)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Span(line={self.line}, column={self.column}, start={self.start}, end={self.end})"

    def __reduce__(self) -> tuple:
        return Span, (self.line, self.column, self.start, self.end)


class Tokens:
    """A tokenized text: token texts, their kinds (the last is END) and their positions;
    ``words``: the names in it that infix notation reads as keywords (R, WX, last, end)."""

    __slots__ = ("vals", "kinds", "pos", "words")

    def __init__(self, vals: list[str], kinds: list[int | None], pos: Positions, words: set[str] | None = None) -> None:
        self.vals, self.kinds, self.pos = vals, kinds, pos
        self.words: set[str] = words if words is not None else set(INFIX_WORDS).intersection(vals)

    def infix_kinds(self) -> list[int | None]:
        """The kinds as infix notation reads them: R, WX, last and end as keywords."""
        if not self.words:
            return self.kinds
        words = INFIX_WORDS
        return [words.get(v, k) if k is None else k for v, k in zip(self.vals, self.kinds)]


def _exact_tokens(text: str) -> Tokens | None:
    """The tokens by the exact scanner; None at a character no token matches."""
    vals: list[str] = []
    kinds: list[int | None] = []
    starts: list[int] = []
    ends: list[int] = []
    pos = 0
    n = len(text)
    match = _TOKEN.match
    while True:
        m = match(text, pos)
        if m is None:
            return None
        kind = m.lastgroup
        if kind == "END":
            break
        vals.append(m.group(kind))
        kinds.append(_GROUP_KIND[kind] if kind != "NAME" else _CONSTS.get(m.group(kind)))  # type: ignore[index]
        starts.append(m.start(kind))
        ends.append(m.end(kind))
        pos = m.end()
        if pos >= n:
            break
    vals.append("")
    kinds.append(END)
    starts.append(n)
    ends.append(n)
    return Tokens(vals, kinds, Positions(text, starts, ends))


def tokenize(text: str) -> Tokens | None:
    """The text's tokens, or None when it has a character no token matches."""
    if "⊤" in text or "⊥" in text:
        return _exact_tokens(text)
    vals = _SCAN.findall(text)
    # The end of the text matches once, or twice after trailing white space: keep one.
    while vals and vals[-1] == "":
        vals.pop()
    unknown = set(vals).difference(_KIND)
    for v in unknown:
        if v[0] not in _NAME_START:
            return None
    vals.append("")
    kind = _KIND
    consts = unknown.intersection(_CONSTS)
    if consts:  # tRuE, FALSe …
        kind = {**_KIND, **{v: _CONSTS[v] for v in consts}}
    kinds = list(map(kind.get, vals))
    return Tokens(vals, kinds, Positions(text), unknown.intersection(INFIX_WORDS))  # type: ignore[arg-type]


_UNARY_CLS = {NOT: Not, NEXT: Next, FINALLY: Finally, GLOBALLY: Globally}
_BINARY_CLS = {OR: Or, AND: And, UNTIL: Until}
_PREC = {EQUIV: 1, IMPLIES: 2, OR: 3, AND: 4, UNTIL: 5, RELEASE: 6}

# Nodes are built here without __init__: object.__new__ and the slot setters (what
# __init__ does), with the span left to the Positions (token indices in ``_at``) and the
# hash computed at once from the children's — the same value Formula.__hash__ computes.
_new = object.__new__
_S = _Slots
_ATOM_H, _CONST_H = "Atom", "Const"


def _atom(name: str, i: int, pos: Positions) -> Atom:
    o = _new(Atom)
    _S.set_name(o, name)
    _S.set_span(o, pos)
    _S.set_hash(o, hash((_ATOM_H, hash(name))))
    _S.set_at(o, i << 32 | i)
    return o


def _const(value: bool, i: int, pos: Positions) -> Const:
    o = _new(Const)
    _S.set_value(o, value)
    _S.set_span(o, pos)
    _S.set_hash(o, hash((_CONST_H, hash(value))))
    _S.set_at(o, i << 32 | i)
    return o


def _unary(cls: type, arg: Formula, i: int, j: int, pos: Positions) -> Formula:
    o = _new(cls)
    _S.set_arg(o, arg)
    _S.set_span(o, pos)
    _S.set_hash(o, hash((cls.__name__, hash(arg))))
    _S.set_at(o, i << 32 | j)
    return o


def _binary(cls: type, left: Formula, right: Formula, i: int, j: int, pos: Positions) -> Formula:
    o = _new(cls)
    _S.set_left(o, left)
    _S.set_right(o, right)
    _S.set_span(o, pos)
    _S.set_hash(o, hash((cls.__name__, hash(left), hash(right))))
    _S.set_at(o, i << 32 | j)
    return o


# flloat's derived operators in the paper's AST (the printers write them back in these terms).


def _neg(a: Formula, span: object) -> Formula:
    """¬a, or a's operand when a is itself a negation (no ¬¬ in the desugared formula)."""
    return a.arg if type(a) is Not else Not(a, span=span)  # type: ignore[attr-defined,arg-type]


def implies(a: Formula, b: Formula, span: object) -> Formula:
    """a -> b, as ¬a ∨ b (flloat's LTLfImplies.to_nnf)."""
    return Or(_neg(a, span), b, span=span)  # type: ignore[arg-type]


def equiv(ops: list[Formula], span: object) -> Formula:
    """a <-> b <-> …: all true or all false (flloat's LTLfEquivalence.to_nnf)."""
    pos, neg = ops[0], _neg(ops[0], span)
    for o in ops[1:]:
        pos, neg = And(pos, o, span=span), And(neg, _neg(o, span), span=span)  # type: ignore[arg-type]
    return Or(pos, neg, span=span)  # type: ignore[arg-type]


def release(a: Formula, b: Formula, span: object) -> Formula:
    """a R b, as ¬(¬a U ¬b): b holds up to and including the step where a does, or forever."""
    return Not(Until(_neg(a, span), _neg(b, span), span=span), span=span)  # type: ignore[arg-type]


def weak_next(a: Formula, span: object) -> Formula:
    """WX a, as ¬X ¬a: true at the last step."""
    return Not(Next(_neg(a, span), span=span), span=span)  # type: ignore[arg-type]


def last(span: object) -> Formula:
    """flloat's ``last`` (WX false): true exactly at the last step, as ¬X true."""
    return Not(Next(Const(True, span=span), span=span), span=span)  # type: ignore[arg-type]


class _Parser:
    def __init__(self, toks: Tokens, syntax: str) -> None:
        self.vals = toks.vals
        self.kinds = toks.kinds if syntax == "prefix" else toks.infix_kinds()
        self.pos = toks.pos
        self.i = 0
        self.defs: dict[str, Formula] = {}
        self.syntax = syntax

    def document(self) -> tuple[dict[str, Formula], Formula | None]:
        kinds, vals, defs = self.kinds, self.vals, self.defs
        formula = self.prefix if self.syntax == "prefix" else self.infix_formula
        i = 0
        while kinds[i] is NAME and kinds[i + 1] == DEFINE:
            name = vals[i]
            if name in defs:
                raise _Fail  # lark reports duplicates with positions
            f, i = formula(i + 2)
            if kinds[i] == SEMI:
                i += 1
            defs[name] = f
        if kinds[i] == END:
            if not defs:
                raise _Fail  # an empty text: lark's path says so
            return defs, None
        f, i = formula(i)
        if kinds[i] != END:
            raise _Fail
        return defs, f

    # ---- prefix: every operator before its operands, by an explicit stack

    def prefix(self, i: int) -> tuple[Formula, int]:
        """The formula starting at token ``i`` and the index of the token after it."""
        kinds, vals, defs, pos = self.kinds, self.vals, self.defs, self.pos
        binary, unary = _BINARY_CLS, _UNARY_CLS
        new = _new
        set_name, set_value, set_arg = _S.set_name, _S.set_value, _S.set_arg
        set_left, set_right = _S.set_left, _S.set_right
        set_span, set_hash, set_at = _S.set_span, _S.set_hash, _S.set_at
        get_hash = _S.get_hash
        # A frame is None for '(', (class, name, start) for a unary operator, and
        # [class, name, start, left operand or None, its hash] for a binary one.
        frames: list = []
        push, pop = frames.append, frames.pop
        while True:
            k = kinds[i]
            if k == LPAR:  # the most common token in the paper's fully parenthesised style
                push(None)
                i += 1
                continue
            if k is NAME:
                v = vals[i]
                f = defs.get(v)
                if f is None:
                    f = new(Atom)
                    set_name(f, v)
                    set_span(f, pos)
                    h = hash((_ATOM_H, hash(v)))
                    set_hash(f, h)
                    set_at(f, i << 32 | i)
                else:
                    h = get_hash(f)
            elif k < 3:
                c = binary[k]
                push([c, c.__name__, i, None, 0])
                i += 1
                continue
            elif k < 7:
                c = unary[k]
                push((c, c.__name__, i))
                i += 1
                continue
            elif k == TRUE or k == FALSE:
                f = new(Const)
                set_value(f, k == TRUE)
                set_span(f, pos)
                h = hash((_CONST_H, hash(k == TRUE)))
                set_hash(f, h)
                set_at(f, i << 32 | i)
            else:
                raise _Fail
            # An operand (f, hash h) ends at token i: complete every operator it finishes.
            while True:
                if not frames:
                    return f, i + 1
                top = frames[-1]
                if top is None:
                    if kinds[i + 1] != RPAR:
                        raise _Fail
                    i += 1
                    pop()
                    continue
                if type(top) is tuple:
                    g = new(top[0])
                    set_arg(g, f)
                    h = hash((top[1], h))
                elif top[3] is None:
                    top[3] = f
                    top[4] = h
                    break
                else:
                    g = new(top[0])
                    set_left(g, top[3])
                    set_right(g, f)
                    h = hash((top[1], top[4], h))
                pop()  # the operator is complete: the node's span runs from it to token i
                set_span(g, pos)
                set_hash(g, h)
                set_at(g, top[2] << 32 | i)
                f = g
            i += 1

    # ---- infix: precedence climbing as infix.lark (flloat's precedence and grouping)

    def infix_formula(self, i: int) -> tuple[Formula, int]:
        self.i = i
        f = self.infix(1)
        return f, self.i

    def infix(self, min_prec: int) -> Formula:
        start = self.i
        left = self.unary()
        kinds, pos = self.kinds, self.pos
        while True:
            kind = kinds[self.i]
            prec = _PREC.get(kind)  # type: ignore[arg-type]
            if prec is None or prec < min_prec:
                return left
            if kind == EQUIV:  # a chain: all equal
                ops = [left]
                while kinds[self.i] == EQUIV:
                    self.i += 1
                    ops.append(self.infix(prec + 1))
                left = equiv(ops, pos.span_at(start << 32 | self.i - 1))
                continue
            self.i += 1
            right = self.infix(prec if kind == UNTIL or kind == RELEASE else prec + 1)
            if kind == IMPLIES:
                left = implies(left, right, pos.span_at(start << 32 | self.i - 1))
            elif kind == RELEASE:
                left = release(left, right, pos.span_at(start << 32 | self.i - 1))
            else:
                left = _binary(_BINARY_CLS[kind], left, right, start, self.i - 1, pos)  # type: ignore[index]

    def unary(self) -> Formula:
        kind = self.kinds[self.i]
        if kind is not NAME and 3 <= kind < 7:
            start = self.i
            self.i += 1
            a = self.unary()
            return _unary(_UNARY_CLS[kind], a, start, self.i - 1, self.pos)
        if kind == WEAKNEXT:
            start = self.i
            self.i += 1
            a = self.unary()
            return weak_next(a, self.pos.span_at(start << 32 | self.i - 1))
        return self.primary()

    def primary(self) -> Formula:
        i = self.i
        kind = self.kinds[i]
        if kind is NAME:
            self.i += 1
            val = self.vals[i]
            f = self.defs.get(val)
            return f if f is not None else _atom(val, i, self.pos)
        if kind == TRUE or kind == FALSE:
            self.i += 1
            return _const(kind == TRUE, i, self.pos)
        if kind == LAST:
            self.i += 1
            return last(self.pos.span_at(i << 32 | i))
        if kind == LPAR:
            self.i += 1
            f = self.infix(1)
            if self.kinds[self.i] != RPAR:
                raise _Fail
            self.i += 1
            return f
        raise _Fail


_BINARY_KINDS = (OR, AND, UNTIL, IMPLIES, EQUIV)
_OPERAND_KINDS = (NAME, TRUE, FALSE)


def detect(toks: Tokens | None) -> str:
    """``prefix`` when the first binary operator precedes the first operand, else ``infix``.

    See :func:`bt_engine.parser.detect_syntax`; reads only as far as it needs to.
    """
    if toks is None:
        return "prefix"
    kinds, pos, vals = toks.kinds, toks.pos, toks.vals
    release = "R" in toks.words  # R is a binary operator when it is read as infix
    n = len(kinds) - 1  # without END
    i = 0
    seen_operand = False
    after_definition = False
    line = 0
    while i < n:
        kind = kinds[i]
        if after_definition:
            tline = pos.line(pos.start(i))
            if tline != line:
                seen_operand = False
            line = tline
        if kind is NAME and i + 1 < n and kinds[i + 1] == DEFINE:
            if not after_definition:
                line = pos.line(pos.start(i))
            i += 2
            seen_operand = False
            after_definition = True
            continue
        if kind == SEMI:
            seen_operand = False
        elif kind in _BINARY_KINDS or (release and kind is NAME and vals[i] == "R"):
            return "infix" if seen_operand else "prefix"
        elif kind in _OPERAND_KINDS:
            seen_operand = True
        i += 1
    # No binary operator: the syntaxes agree, unless infix reads a name as a keyword (WX, last, end).
    return "infix" if toks.words - {"R"} else "prefix"


def token_kinds(text: str) -> list[tuple[str, int]] | None:
    """(kind, line) of every token, or None when the text has a character no token matches."""
    toks = tokenize(text)
    if toks is None:
        return None
    pos = toks.pos
    return [(KIND_NAMES[k], pos.line(pos.start(i))) for i, k in enumerate(toks.kinds[:-1])]


def fast_parse_tokens(toks: Tokens, syntax: str) -> tuple[dict[str, Formula], Formula | None] | None:
    """(definitions, final formula) of a tokenized text — or None whenever lark should decide."""
    p = _Parser(toks, syntax)
    if syntax == "prefix":  # iterative: no recursion to guard
        try:
            return p.document()
        except _Fail:
            return None
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 20 * len(toks.kinds) + 1000))
    try:
        return p.document()
    except (_Fail, RecursionError):
        return None
    finally:
        sys.setrecursionlimit(old)


def fast_parse(text: str, syntax: str) -> tuple[dict[str, Formula], Formula | None] | None:
    """(definitions, final formula) — or None whenever lark should decide (and report)."""
    toks = tokenize(text)
    if toks is None:
        return None
    return fast_parse_tokens(toks, syntax)

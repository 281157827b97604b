"""Parse LTLf text in the paper's prefix notation or in infix notation, into one AST.

The two syntaxes never disagree on a text both accept: in prefix notation the first
binary operator comes before the first operand, in infix notation after it. ``auto``
uses that rule to pick one, so the error a user sees comes from the syntax they meant.
A text without a binary operator is prefix, unless it has a word only infix notation
reads as a keyword (``WX``, ``last``, ``end``).

Infix notation reads flloat 0.3's files as flloat does (``infix.lark``): ``->``, ``<->``,
``R``, ``WX`` and ``last`` are taken (as ¬a ∨ b, all-equal, ¬(¬a U ¬b), ¬X¬a and ¬X true:
the AST keeps the paper's operators), ``U`` and ``R`` group to the right, ``->`` to the
left, ``true``/``false`` in any case are the constants; ``end``, which flloat declares but
does not implement, is refused. Prefix notation keeps the paper's rules: there ``R``,
``WX``, ``last`` and ``end`` are propositions.

A text may start with named definitions (``psi_key := …``, optional ``;``) that later
definitions and the final formula use by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken, VisitError

from ._fastparse import detect, equiv, fast_parse_tokens, implies, last, release, tokenize, weak_next
from .errors import ParseError, Span
from .formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until
from ._deep import deep

__all__ = ["Document", "Syntax", "detect_syntax", "parse", "parse_document", "substitute"]

Syntax = Literal["auto", "prefix", "infix"]

_HERE = Path(__file__).parent
_PARSERS = {
    name: Lark.open(
        str(_HERE / f"{name}.lark"),
        parser="lalr",
        lexer="basic",
        propagate_positions=True,
        maybe_placeholders=False,
    )
    for name in ("prefix", "infix")
}

_BINARY = {"OR", "AND", "UNTIL"}
_UNARY = {"NOT", "NEXT", "FINALLY", "GLOBALLY"}
_OPERAND = {"NAME", "TRUE", "FALSE"}
_HUMAN = {
    "OR": "'∨'",
    "AND": "'∧'",
    "NOT": "'¬'",
    "UNTIL": "'U'",
    "NEXT": "'X'",
    "FINALLY": "'F'",
    "GLOBALLY": "'G'",
    "TRUE": "'true'",
    "FALSE": "'false'",
    "NAME": "a proposition",
    "DEFINE": "':='",
    "SEMI": "';'",
    "LPAR": "'('",
    "RPAR": "')'",
    "IMPLIES": "'->'",
    "EQUIV": "'<->'",
    "RELEASE": "'R'",
    "WEAKNEXT": "'WX'",
    "LAST": "'last'",
    "ENDKW": "'end'",
    "$END": "the end of the text",
}


@dataclass(slots=True)
class Document:
    """A parsed text: its definitions in order, and its final formula (if any)."""

    definitions: dict[str, Formula] = field(default_factory=dict)
    formula: Formula | None = None
    syntax: Literal["prefix", "infix"] = "prefix"


def _span(meta: object) -> Span | None:
    if getattr(meta, "empty", True):
        return None
    return Span(meta.line, meta.column, meta.start_pos, meta.end_pos)  # type: ignore[attr-defined]


def _tok_span(tok: Token) -> Span:
    return Span(tok.line or 1, tok.column or 1, tok.start_pos or 0, tok.end_pos or (tok.start_pos or 0) + len(tok))


@v_args(meta=True)
class _Build(Transformer):
    """lark tree → Formula, resolving defined names as it goes."""

    def __init__(self, source: str, origin: str) -> None:
        super().__init__()
        self.source = source
        self.origin = origin
        self.defs: dict[str, Formula] = {}
        self.def_spans: dict[str, Span] = {}

    def _un(self, cls: type, meta: object, ch: list) -> Formula:
        return cls(ch[-1], span=_span(meta))

    def _bin(self, cls: type, meta: object, ch: list) -> Formula:
        ops = [c for c in ch if isinstance(c, Formula)]
        return cls(ops[0], ops[1], span=_span(meta))

    def or_(self, meta, ch):  # noqa: D102
        return self._bin(Or, meta, ch)

    def and_(self, meta, ch):  # noqa: D102
        return self._bin(And, meta, ch)

    def until(self, meta, ch):  # noqa: D102
        return self._bin(Until, meta, ch)

    def implies(self, meta, ch):  # noqa: D102
        ops = [c for c in ch if isinstance(c, Formula)]
        return implies(ops[0], ops[1], _span(meta))

    def equiv(self, meta, ch):  # noqa: D102
        return equiv([c for c in ch if isinstance(c, Formula)], _span(meta))

    def release(self, meta, ch):  # noqa: D102
        ops = [c for c in ch if isinstance(c, Formula)]
        return release(ops[0], ops[1], _span(meta))

    def weak_next(self, meta, ch):  # noqa: D102
        return weak_next(ch[-1], _span(meta))

    def last(self, meta, ch):  # noqa: D102
        return last(_span(meta))

    def end_(self, meta, ch):  # noqa: D102
        raise ParseError(
            f"'{ch[0]}' is flloat's keyword for the end of the trace, which flloat declares but does not implement; "
            "it is not a proposition",
            source=self.source, span=_span(meta), origin=self.origin,
            hint="for 'this is the last step' write last (or WX false); to use a proposition of that name, rename it "
                 "or write the formula in prefix notation, where end is a name",
        )

    def not_(self, meta, ch):  # noqa: D102
        return self._un(Not, meta, ch)

    def next_(self, meta, ch):  # noqa: D102
        return self._un(Next, meta, ch)

    def finally_(self, meta, ch):  # noqa: D102
        return self._un(Finally, meta, ch)

    def globally(self, meta, ch):  # noqa: D102
        return self._un(Globally, meta, ch)

    def true(self, meta, ch):  # noqa: D102
        return Const(True, span=_span(meta))

    def false(self, meta, ch):  # noqa: D102
        return Const(False, span=_span(meta))

    def atom(self, meta, ch):  # noqa: D102
        name = str(ch[0])
        if name in self.defs:
            return self.defs[name]
        return Atom(name, span=_span(meta))

    def paren(self, meta, ch):  # noqa: D102
        return ch[1]

    def definition(self, meta, ch):  # noqa: D102
        name_tok: Token = ch[0]
        name = str(name_tok)
        if name in self.defs:
            first = self.def_spans[name]
            raise ParseError(
                f"'{name}' is defined twice (first at line {first.line})",
                source=self.source,
                span=_tok_span(name_tok),
                hint="give each definition its own name",
                origin=self.origin,
            )
        self.defs[name] = ch[2]
        self.def_spans[name] = _tok_span(name_tok)
        return None

    def start(self, meta, ch):  # noqa: D102
        formulas = [c for c in ch if isinstance(c, Formula)]
        return formulas[-1] if formulas else None


def detect_syntax(text: str) -> Literal["prefix", "infix"]:
    """``prefix`` when the first binary operator precedes the first operand, else ``infix``.

    Definitions (``name :=``) start a fresh segment, and so does a line that follows a
    definition (``k := F a⏎U k d`` is prefix). Texts without a binary operator read the
    same in both syntaxes; they are reported as prefix. A text with a character no token
    matches is judged by what comes before that character (its error is reported in the
    syntax the author was writing).
    """
    toks = tokenize(text)
    if toks is None:  # the error path only: the longest prefix that tokenizes
        lo, hi = 0, len(text)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if tokenize(text[:mid]) is None:
                hi = mid
            else:
                lo = mid
        toks = tokenize(text[:lo])
    return detect(toks)  # type: ignore[return-value]


def _arity_problem(tokens: list[Token], stop: int) -> tuple[Token, int, int] | None:
    """In prefix text, the innermost operator left short of operands at token ``stop``.

    Returns ``(operator token, operands needed, operands found)``.
    """
    frames: list[list] = []  # [token, needed, found] or ["(" marker]

    def complete() -> None:
        while frames and frames[-1][0] != "(":
            frames[-1][2] += 1
            if frames[-1][2] < frames[-1][1]:
                return
            frames.pop()

    i = 0
    while i < min(stop, len(tokens)):
        t = tokens[i]
        if t.type == "NAME" and i + 1 < len(tokens) and tokens[i + 1].type == "DEFINE":
            frames.clear()
            i += 2
            continue
        if t.type in _BINARY:
            frames.append([t, 2, 0])
        elif t.type in _UNARY:
            frames.append([t, 1, 0])
        elif t.type in _OPERAND:
            complete()
        elif t.type == "LPAR":
            frames.append(["(", 0, 0])
        elif t.type == "RPAR":
            if frames and frames[-1][0] == "(":
                frames.pop()
                complete()
        i += 1
    for fr in reversed(frames):
        if fr[0] == "(":
            return None
        return fr[0], fr[1], fr[2]
    return None


def _expected(exc: UnexpectedInput) -> str:
    names = sorted({_HUMAN.get(e, e) for e in getattr(exc, "expected", set()) or set()})
    if not names:
        return ""
    if len(names) > 6:
        return "expected an operator, a proposition or '('"
    return "expected " + ", ".join(names[:-1]) + (" or " if len(names) > 1 else "") + names[-1]


def _lex_prefix(text: str) -> list[Token]:
    """The prefix lexer's tokens of ``text`` up to the first character it cannot lex."""
    tokens: list[Token] = []
    try:
        for t in _PARSERS["prefix"].lex(text):
            tokens.append(t)
    except UnexpectedInput:
        pass
    return tokens


def _end_span(text: str) -> Span:
    """Just after the last non-blank character: where something missing was expected."""
    end = len(text.rstrip())
    line = text[:end].count("\n") + 1
    col = end - (text.rfind("\n", 0, end) + 1) + 1
    return Span(line, col, end, end + 1)


def _convert(exc: UnexpectedInput, text: str, syntax: str, origin: str) -> ParseError:
    """Turn lark's exception into a ParseError that says what went wrong and where."""
    if isinstance(exc, UnexpectedCharacters):
        ch = text[exc.pos_in_stream] if exc.pos_in_stream < len(text) else ""
        span = Span(exc.line, exc.column, exc.pos_in_stream, exc.pos_in_stream + 1)
        hint = "operators are ¬ ! ~ not, ∧ & and, ∨ | or, X F G U; propositions are names like Fire or Action_Home"
        if syntax == "infix":
            hint = ("operators are ¬ ! ~ not, ∧ & and, ∨ | or, -> <->, X WX F G U R; "
                    "propositions are names like Fire or Action_Home")
        elif text[exc.pos_in_stream:exc.pos_in_stream + 2] in ("->", "<-") or ch in "→↔":
            hint = ("-> and <-> are infix operators (flloat's); prefix notation has ∨ ∧ ¬ U X F G: write ∨ ¬a b "
                    "for a -> b, or pass --infix")
        return ParseError(f"unexpected character {ch!r}", source=text, span=span, hint=hint, origin=origin)
    tok: Token | None = getattr(exc, "token", None)
    at_end = isinstance(exc, UnexpectedEOF) or (tok is not None and tok.type == "$END")
    if tok is None or at_end:
        span = _end_span(text)
        found = "end of text"
    else:
        span = _tok_span(tok)
        found = repr(str(tok))
    hint = None
    if syntax == "prefix":
        tokens = _lex_prefix(text)
        stop = len(tokens) if at_end or tok is None else next(
            (i for i, t in enumerate(tokens) if t.start_pos == tok.start_pos), len(tokens)
        )
        short = _arity_problem(tokens, stop)
        if short is not None and (at_end or (tok is not None and tok.type in {"RPAR", "DEFINE", "SEMI"})):
            op, need, got = short
            word = "operand" if need == 1 else "operands"
            return ParseError(
                f"'{op}' takes {need} {word} but has {got} before {found}",
                source=text,
                span=_tok_span(op),
                hint=f"in prefix notation '{op}' is followed by its {need} {word}, e.g. "
                + (f"'{op} a b'" if need == 2 else f"'{op} a'"),
                origin=origin,
            )
        if any(t.type in _BINARY for t in tokens):
            hint = "read as prefix notation (an operator comes before any operand); pass --infix to read it as infix"
    elif any(t.type in _BINARY for t in _lex_prefix(text)):
        hint = "read as infix notation (an operand comes before the first binary operator); pass --prefix for the paper's notation"
    expected = _expected(exc)
    msg = (f"unexpected {found}" if tok is not None and not at_end else "unexpected end of text") + (f"; {expected}" if expected else "")
    return ParseError(msg, source=text, span=span, hint=hint, origin=origin)


@deep
def parse_document(text: str, syntax: Syntax = "auto", origin: str = "<formula>") -> Document:
    """Parse definitions and an optional final formula; defined names are expanded."""
    toks = tokenize(text)  # once, for both the syntax detection and the fast path
    chosen = (detect(toks) if toks is not None else detect_syntax(text)) if syntax == "auto" else syntax
    if chosen not in _PARSERS:
        raise ValueError(f"unknown syntax {syntax!r}")
    fast = fast_parse_tokens(toks, chosen) if toks is not None else None
    if fast is not None:
        return Document(fast[0], fast[1], chosen)  # type: ignore[arg-type]
    build = _Build(text, origin)
    try:
        tree = _PARSERS[chosen].parse(text)
    except UnexpectedInput as exc:
        # A text that is only definitions has no final formula: accept it.
        if isinstance(exc, (UnexpectedEOF, UnexpectedToken)):
            doc = _definitions_only(text, chosen, origin)
            if doc is not None:
                return doc
        if not text.strip():
            raise ParseError("empty formula", source=text, origin=origin,
                             hint="write a formula such as 'F Cheese' or 'U F (a) F (b)'") from None
        raise _convert(exc, text, chosen, origin) from None
    try:
        formula = build.transform(tree)
    except VisitError as exc:
        if isinstance(exc.orig_exc, ParseError):
            raise exc.orig_exc from None
        raise
    return Document(dict(build.defs), formula, chosen)


_PROBE = "__ltlfbt_probe__"


def _definitions_only(text: str, syntax: str, origin: str) -> Document | None:
    """The document when ``text`` is a complete list of definitions with no final formula."""
    try:
        tree = _PARSERS[syntax].parse(text + "\n" + _PROBE)
    except UnexpectedInput:
        return None
    build = _Build(text, origin)
    try:
        final = build.transform(tree)
    except VisitError as exc:
        if isinstance(exc.orig_exc, ParseError):
            raise exc.orig_exc from None
        raise
    if not build.defs or final != Atom(_PROBE):
        return None
    return Document(dict(build.defs), None, syntax)  # type: ignore[arg-type]


def parse(text: str, syntax: Syntax = "auto", origin: str = "<formula>") -> Formula:
    """Parse one formula (definitions allowed before it) into the AST.

    >>> parse("U F (a) F (b)") == parse("(F a) U (F b)")
    True
    """
    doc = parse_document(text, syntax, origin)
    if doc.formula is None:
        raise ParseError("the text defines names but has no formula to check", source=text, origin=origin,
                         span=_end_span(text), hint="end the text with the mission formula, e.g. 'U F psi_a F psi_b'")
    return doc.formula


def substitute(f: Formula, defs: dict[str, Formula]) -> Formula:
    """Replace atoms named in ``defs`` by their definitions (used for mission files)."""
    from .formula import Binary, Unary

    if isinstance(f, Atom):
        return defs.get(f.name, f)
    if isinstance(f, Unary):
        arg = substitute(f.arg, defs)
        return f if arg is f.arg else type(f)(arg, span=f.span)
    if isinstance(f, Binary):
        left, right = substitute(f.left, defs), substitute(f.right, defs)
        return f if (left is f.left and right is f.right) else type(f)(left, right, span=f.span)
    return f

"""Bad input never raises anything but the project's own errors.

Hypothesis feeds the parser, the compiler and the mission loader with random text, token
soup, and valid missions cut and mutated; each must return a result or raise an
:class:`~bt_engine.errors.LtlfbtError` that carries a position when it is about the text.
``LTLFBT_FUZZ_EXAMPLES`` sets the examples per test (default 300; ``make chaos`` runs
25 000 per test, 10⁵ in all).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bt_engine as bt
from bt_engine.errors import LtlfbtError, MissionFileError, ParseError

from .conftest import MISSIONS

EXAMPLES = int(os.environ.get("LTLFBT_FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])

TOKENS = ["U", "F", "G", "X", "N", "W", "R", "∧", "∨", "¬", "→", "↔", "&", "|", "!", "->", "<->", "~", "(", ")",
          "true", "false", "True", "a", "b", "Fire", "Action_a", "Action_b", "psi_a", ":=", ";", " ", "\n", "\t",
          "⊤", "⊥", "☃", "\x00", "#", '"', "1", "_"]
SHIPPED = sorted(MISSIONS.glob("*.toml"))
TEXTS = [p.read_text(encoding="utf-8") for p in SHIPPED]


@st.composite
def token_soup(draw) -> str:
    return "".join(draw(st.lists(st.sampled_from(TOKENS), max_size=40)))


@st.composite
def mutated(draw, texts: list[str]) -> str:
    """A shipped text with a few characters deleted, inserted or replaced, or cut short."""
    text = draw(st.sampled_from(texts))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["delete", "insert", "replace", "cut"]))
        i = draw(st.integers(0, max(0, len(text) - 1)))
        if op == "cut":
            text = text[:i]
        elif op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 20)):]
        else:
            piece = draw(st.one_of(st.sampled_from(TOKENS + ["[", "]", "=", "[tasks.x]", "'", '"""', "\\"]),
                                   st.text(max_size=3)))
            text = text[:i] + piece + text[i + (op == "replace"):]
    return text


FORMULAS = [t for m in SHIPPED for t in [bt.load_mission(m).formula] for t in [bt.to_prefix(t), bt.to_infix(t)]]


def _parse_or_own_error(text: str) -> None:
    try:
        bt.parse(text)
    except ParseError as exc:
        if text.strip():  # an empty formula has nothing to point at
            assert exc.span is not None and exc.span.line >= 1, f"no position for {text!r}: {exc}"
    except LtlfbtError:
        pass


@FUZZ
@given(st.one_of(st.text(max_size=60), token_soup(), mutated(FORMULAS)))
def test_parser_raises_only_parse_errors(text):
    _parse_or_own_error(text)


@FUZZ
@given(st.one_of(token_soup(), mutated(FORMULAS)))
def test_compiler_raises_only_own_errors(text):
    try:
        bt.compile_mission(text)
    except LtlfbtError:
        pass


_DIR = Path(tempfile.mkdtemp(prefix="ltlfbt-fuzz-"))


@FUZZ
@given(st.one_of(mutated(TEXTS), st.text(max_size=200)), st.sampled_from(["sound", "paper", "recover"]))
def test_mission_loader_raises_only_own_errors(text, construction):
    path = _DIR / "m.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        m = bt.load_mission(path)
    except MissionFileError as exc:
        assert exc.origin.startswith(str(path))  # the file, or "FILE [tasks.NAME]"
        return
    except LtlfbtError:
        return
    try:
        bt.compile_mission(m, construction)
    except LtlfbtError:
        pass


@FUZZ
@given(st.binary(max_size=300))
def test_mission_loader_takes_any_bytes(data):
    path = _DIR / "b.toml"
    path.write_bytes(data)
    try:
        bt.load_mission(path)
    except LtlfbtError:
        pass

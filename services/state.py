"""The ticker's state vector from proposition sources, with staleness (no Zenoh here).

Each source (``<ns>/props/<source>``) sends a map of propositions; the store keeps the last
map of each source and when it arrived (the receiver's monotonic clock, so clocks of other
machines never matter). A source whose last message is older than its bound is *stale*.

First the ticker **pauses**: for up to ``hold`` seconds of staleness it skips its ticks (no
tick, no trace step, planners keep their goals), so a sensor restarting, or looking at the
robot's own arm, delays the mission instead of failing it. A source stale for longer than
that gets the conservative values below (docs/keys.md § Staleness says why):

- an atom that occurs in the mission formula only positively (under an even number of ¬)
  evaluates to **false**;
- an atom that occurs only negatively evaluates to **true** (so ¬p is false);
- an atom that occurs with both polarities has no conservative value: while it is stale
  the ticker **skips the tick** (no tick, no trace step; planners keep their goals);
- an atom that the formula does not mention keeps its last value (it cannot change Ψ).

Every value chosen this way can only make the formula harder to satisfy, so a success the
tree reports on the resulting trace is never bought with a value the world no longer has.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from bt_engine.formula import Atom, Binary, Const, Formula, Not, Unary

__all__ = ["DEFAULT_BOUNDS", "PropFeed", "PropStore", "parse_bounds", "polarities"]

DEFAULT_BOUNDS = {"perception": 3.0, "planner": 10.0}
"""Staleness bounds (wall seconds) of the key-door sources."""


def parse_bounds(text: str) -> dict[str, float]:
    """``SOURCE=SECONDS,…`` (``--stale``) → bounds; ValueError on anything else."""
    out = {}
    for part in filter(None, text.split(",")):
        k, sep, v = part.partition("=")
        if not sep or not k:
            raise ValueError(part)
        out[k] = float(v)
    return out


def polarities(f: Formula) -> dict[str, set[bool]]:
    """Atom name → the polarities it occurs with (True: positive, False: under an odd number of ¬)."""
    out: dict[str, set[bool]] = {}

    def walk(g: Formula, pos: bool) -> None:
        if isinstance(g, Atom):
            out.setdefault(g.name, set()).add(pos)
        elif isinstance(g, Not):
            walk(g.arg, not pos)
        elif isinstance(g, Unary):
            walk(g.arg, pos)
        elif isinstance(g, Binary):
            walk(g.left, pos)
            walk(g.right, pos)
        elif not isinstance(g, Const):
            raise TypeError(f"unknown formula node {type(g).__name__}")

    walk(f, True)
    return out


@dataclass(slots=True)
class _Source:
    props: dict[str, bool]
    received: float
    seq: int


@dataclass
class PropStore:
    """Last propositions per source, and the state vector the ticker ticks on."""

    formula: Formula
    bounds: Mapping[str, float] = field(default_factory=dict)
    default_bound: float = 3.0
    hold: float = 30.0  # seconds a stale source pauses the ticker before its conservative values apply
    sources: dict[str, _Source] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.polarity = polarities(self.formula)

    def update(self, source: str, props: Mapping[str, bool], now: float, seq: int = 0) -> None:
        self.sources[source] = _Source(dict(props), now, seq)

    def bound(self, source: str) -> float:
        return self.bounds.get(source, self.default_bound)

    def stale(self, now: float) -> list[str]:
        """Sources whose last message is older than their bound."""
        return sorted(s for s, v in self.sources.items() if now - v.received > self.bound(s))

    def behind(self, seqs: Mapping[str, int]) -> list[str]:
        """The sources whose newest message here is older than ``seqs`` says (the props seq each
        put before its lock-step ack, as ``sim/clock`` passes it on), sorted."""
        return sorted(src for src, seq in seqs.items() if (have := self.sources.get(src)) is None or have.seq < seq)

    def heard(self, sources: Iterable[str]) -> bool:
        return all(s in self.sources for s in sources)

    def state(self, now: float) -> tuple[dict[str, bool] | None, list[str]]:
        """(the state vector, the stale sources); the state is None when the tick must be skipped."""
        stale = set(self.stale(now))
        if any(now - self.sources[s].received - self.bound(s) < self.hold for s in stale):
            return None, sorted(stale)  # pause: a source just went quiet
        state: dict[str, bool] = {}
        skip = False
        # Fresh sources first, each group by name: the state's (and the trace line's) order is the
        # same whichever source happened to speak first.
        for name, src in sorted(self.sources.items(), key=lambda kv: (kv[0] in stale, kv[0])):
            for prop, value in src.props.items():
                if name in stale:
                    pol = self.polarity.get(prop)
                    if pol is None:
                        value = state.get(prop, value)
                    elif pol == {True}:
                        value = False
                    elif pol == {False}:
                        value = True
                    else:
                        skip = True
                    if prop in state:  # a fresh source's value wins over a stale one
                        continue
                state[prop] = bool(value)
        return (None if skip else state), sorted(stale)


class PropFeed:
    """``<ns>/props/**`` into a :class:`PropStore`: the ticker's and the baseline's input.

    ``drain()`` takes every message waiting in the subscription (a ring of the newest 64:
    never blocks a tick); ``wait_heard`` blocks until every source in ``sources`` has spoken.
    """

    def __init__(self, session, keys, store: PropStore, rejects, health) -> None:
        import time

        import zenoh

        self._now = time.monotonic
        self.keys, self.store, self.rejects, self.health = keys, store, rejects, health
        self.sub = session.declare_subscriber(keys.props_all, zenoh.handlers.RingChannel(64))

    def drain(self) -> None:
        while (s := self.sub.try_recv()) is not None:
            self.health.got("props")
            key = str(s.key_expr)
            msg = self.rejects.decode("props", s.payload, key)
            if msg is not None:
                self.store.update(self.keys.source_of(key), msg["props"], self._now(), msg["seq"])

    def wait_heard(self, sources: tuple[str, ...], timeout: float, stop, log) -> bool:
        """Drain until every source was heard (or ``timeout`` s, or ``stop``); logs who was not."""
        end = self._now() + timeout
        while not stop and not self.store.heard(sources) and self._now() < end:
            self.drain()
            stop.wait(0.05)
        if not self.store.heard(sources):
            log.error("never heard from %s", ", ".join(s for s in sources if s not in self.store.sources))
            return False
        return True

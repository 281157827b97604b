"""The simulation clock, as ROS has ``use_sim_time`` and ``/clock``.

The sim publishes its time on ``<ns>/sim/clock`` (``step``, ``t`` in sim seconds, ``speed``)
every control step; every service that times behaviour — the ticker's period, the
planners' timing, the trace's time stamps — reads that time. How long a *process* has been
quiet stays on the wall clock: a dead process is dead in wall time (staleness, liveliness,
goal feedback time-outs).

:class:`SimTime` is the clock's state (no Zenoh: testable on its own); :class:`SimClock`
feeds it from the key; :class:`WallClock` is the same interface on the wall clock (a world
without a simulator, tests).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

__all__ = ["Clock", "Pacer", "SimClock", "SimTime", "WallClock", "speed_arg"]


def speed_arg(text: str) -> float | None:
    """``--speed``: sim seconds per wall second, a number > 0, or ``max`` (None: as fast as the
    machine allows). An argparse ``type``."""
    import argparse

    if text == "max":
        return None
    try:
        v = float(text)
    except ValueError:
        v = 0.0
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"a number > 0 or max, not {text!r}")
    return v


class Clock(Protocol):
    """What a loop needs of a clock."""

    def now(self) -> float | None:
        """The current time in seconds, None while unknown."""

    def wait_until(self, t: float, stop) -> bool:
        """Block until the time reaches ``t``; False when it stalls (or ``stop`` is set) first."""


@dataclass
class SimTime:
    """The latest sim time heard, and when (wall) it last advanced.

    ``stall`` wall seconds without an advance count as a stopped simulator: ``wait_until``
    then gives up so that the caller can fall back on its staleness rules.
    """

    stall: float = 5.0
    wall: Callable[[], float] = time.monotonic
    t: float | None = None
    step: int = -1
    advanced_at: float = field(default=0.0)
    hz: float = 20.0  # steps per sim second (the clock message's ``hz``)
    epoch: int | None = None  # the sim's resets so far (the clock message's ``epoch``)
    resumes: list[dict] = field(default_factory=list)  # the clock went back in one epoch: a sim resumed
    seqs: dict[str, int] = field(default_factory=dict)  # props seqs the sim vouches for at this step (lock-step)

    def update(self, t: float, step: int, hz: float | None = None, epoch: int | None = None) -> None:
        """A clock message: times only go forward (an older message is ignored), except
        after a reset of the sim (``step`` back at 0 or below the last) or its resume from a
        checkpoint (back in the same ``epoch``: noted in :attr:`resumes`)."""
        if self.t is None or t > self.t or step < self.step:
            if self.t is None or t != self.t:
                self.advanced_at = self.wall()
            if self.t is not None and step < self.step and epoch is not None and epoch == self.epoch:
                self.resumes.append({"from": round(self.t, 3), "to": round(float(t), 3)})
            self.t, self.step = float(t), int(step)
            if hz:
                self.hz = float(hz)
            self.epoch = epoch

    def step_at(self, t: float) -> int:
        """The first step after the current one whose time is at or after sim time ``t`` (a
        tick period off the 20 Hz grid rounds up: a ticker waiting for ``t`` is never waited
        for at a step before it)."""
        assert self.t is not None
        return self.step + max(1, math.ceil((t - self.t) * self.hz - 1e-6))

    def now(self) -> float | None:
        return self.t

    def stalled(self) -> bool:
        """No advance for ``stall`` wall seconds (or never heard)."""
        return self.t is None or self.wall() - self.advanced_at > self.stall


class SimClock:
    """:class:`SimTime` fed by ``<ns>/sim/clock`` (only the newest message matters; each one
    wakes :meth:`wait_until` at once: in lock-step the sim waits on the ticker's answer)."""

    def __init__(self, session, keys, rejects, stall: float = 5.0) -> None:
        import threading

        from .common import Inbox

        self.state = SimTime(stall=stall)
        self.rejects = rejects
        self.sub = Inbox(session, keys.sim_clock, 1, threading.Event())

    def poll(self) -> None:
        """Take the newest clock message, if any (never blocks)."""
        s = self.sub.try_recv()
        if s is not None:
            msg = self.rejects.decode("clock", s.payload, "clock")
            if msg is not None:
                self.state.update(msg["t"], msg["step"], msg.get("hz"), msg.get("epoch"))
                if self.state.step == msg["step"]:
                    self.state.seqs = dict(msg.get("seqs") or {})

    def now(self) -> float | None:
        self.poll()
        return self.state.now()

    def wait_until(self, t: float, stop) -> bool:
        while not stop:
            self.sub.event.clear()
            self.poll()
            if self.state.t is not None and self.state.t >= t - 1e-9:
                return True
            if self.state.stalled():
                return False
            self.sub.event.wait(0.01)
        return False

    def close(self) -> None:
        self.sub.undeclare()


class WallClock:
    """The clock interface on the wall clock (``time.monotonic``)."""

    def __init__(self, wall: Callable[[], float] = time.monotonic) -> None:
        self.wall = wall

    def now(self) -> float:
        return self.wall()

    def wait_until(self, t: float, stop) -> bool:
        left = t - self.wall()
        if left > 0:
            stop.wait(left)
        return not stop

    def close(self) -> None:
        pass


class Pacer:
    """Keeps a stepping loop at ``speed`` sim seconds per wall second (None: no waiting), for
    ``hz`` steps per sim second; a step that took too long is not made up with a burst."""

    def __init__(self, speed: float | None, hz: float, wall: Callable[[], float] = time.monotonic) -> None:
        self.period = 0.0 if speed is None else 1.0 / (speed * hz)
        self.wall = wall
        self.next = wall()

    def due(self) -> bool:
        """For a loop that does other work between steps (and sleeps on its own): whether the
        next step is due now — the first one period after the pacer was made — and, if so,
        the step after it is scheduled (a step late by more than a period is not made up)."""
        now = self.wall()
        if now < self.next + self.period:
            return False
        self.next = now if now - self.next > 2 * self.period else self.next + self.period
        return True

    def wait(self, stop) -> None:
        """After one step: sleep (on ``stop``) until the next one is due."""
        if not self.period:
            return
        self.next += self.period
        delay = self.next - self.wall()
        if delay > 0:
            stop.wait(delay)
        else:
            self.next = self.wall()

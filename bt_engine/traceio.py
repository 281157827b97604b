"""Read and write traces as JSON Lines: one object per step mapping proposition names to
booleans. Keys starting with ``@`` (tick number, root status…) are metadata and skipped."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import IO

from .errors import TraceError

__all__ = ["read_trace", "trace_line", "write_trace"]


def read_trace(stream: IO[str], origin: str = "<trace>") -> list[dict[str, bool]]:
    """Parse a JSON Lines trace; a TraceError names the line of the first bad step.

    A last line cut short (a process killed mid-write) is reported like any other bad line.
    """
    steps: list[dict[str, bool]] = []
    for lineno, line in enumerate(stream, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise TraceError(f"not JSON: {exc.msg}", origin=origin, line=lineno, column=exc.colno) from None
        if not isinstance(obj, dict):
            raise TraceError(f"a step must be a JSON object, got {type(obj).__name__}", origin=origin, line=lineno)
        step: dict[str, bool] = {}
        for k, v in obj.items():
            if k.startswith("@"):
                continue
            if not isinstance(v, bool):
                raise TraceError(f"proposition {k!r} must be true or false, got {json.dumps(v)}", origin=origin, line=lineno)
            step[k] = v
        steps.append(step)
    if not steps:
        raise TraceError("the trace has no steps (LTLf traces are non-empty)", origin=origin)
    return steps


def write_trace(stream: IO[str], steps: Iterable[Mapping[str, bool]]) -> None:
    """Write steps as JSON Lines."""
    for s in steps:
        stream.write(json.dumps({k: bool(v) for k, v in s.items()}, separators=(",", ":")) + "\n")


def trace_line(tick: int, status: str, step: Mapping[str, bool], time: float | None = None) -> str:
    """One recorded step as a JSON Lines line (newline included), with its metadata: ``@t``
    the tick, ``@time`` the time of the state (the simulator's seconds on the robot), and
    ``@status`` the root's status after the tick. The one writer of trace lines."""
    head: dict[str, object] = {"@t": tick}
    if time is not None:
        head["@time"] = round(float(time), 4)
    head["@status"] = status
    return json.dumps({**head, **step}, separators=(",", ":")) + "\n"

"""ltlfbt benchmarks against peers: ``python -m bench [compile|tick|check] [--quick]``.

Each benchmark module (:mod:`bench.compile`, :mod:`bench.tick`, :mod:`bench.check`) has a
``run(quick) -> list[Table]``. This package holds what they share: best-of-k timing, plain
text and Markdown tables, machine facts, the converter from bt_engine's AST to the infix
syntax of the peers (ltlf2dfa 2.0 and flloat 0.3 read the same grammar), and running a peer
in a subprocess with a wall-clock timeout that also ends the processes the peer started
(ltlf2dfa runs ``mona`` in a session of its own).
"""

from __future__ import annotations

import gc
import json
import os
import platform
import re
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bt_engine.formula import And, Atom, Const, Finally, Formula, Globally, Next, Not, Or, Until

__all__ = [
    "REPO",
    "Table",
    "best_of",
    "fmt_ratio",
    "fmt_rate",
    "fmt_s",
    "machine_info",
    "peak_rss_mib",
    "reset_peak_rss",
    "rss_mib",
    "run_worker",
    "to_peer_infix",
]

REPO = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------- timing


def best_of(fn: Callable[[], Any], k: int = 5, warmup: int = 1, budget: float | None = None) -> float:
    """Best wall time of ``fn()`` over ``k`` runs after ``warmup`` untimed runs (perf_counter).

    With ``budget`` (seconds) stop early once the timed runs have used that much time,
    after at least one run. The garbage collector stays on: it is part of the real cost.
    """
    for _ in range(warmup):
        fn()
    best = float("inf")
    spent = 0.0
    for _ in range(max(1, k)):
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        best = min(best, dt)
        spent += dt
        if budget is not None and spent >= budget:
            break
    gc.collect()
    return best


def _status_kib(key: str) -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return float(line.split()[1])
    except OSError:
        pass
    return None


def rss_mib() -> float:
    """This process's resident set size now, MiB (VmRSS)."""
    v = _status_kib("VmRSS")
    return v / 1024 if v is not None else peak_rss_mib()


def peak_rss_mib() -> float:
    """This process's peak resident set size, MiB: VmHWM of /proc/self/status (which, unlike
    ru_maxrss, does not inherit the parent's peak through fork + exec), else ru_maxrss."""
    v = _status_kib("VmHWM")
    return v / 1024 if v is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def reset_peak_rss() -> bool:
    """Reset VmHWM to the current RSS (Linux ``/proc/self/clear_refs`` ← 5); True if it worked."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


# ---------------------------------------------------------------- formatting


def fmt_s(seconds: float | None, unit: str = "ms") -> str:
    """A duration in ``ms`` or ``s`` with three significant digits."""
    if seconds is None:
        return "—"
    v = seconds * 1000 if unit == "ms" else seconds
    if v >= 100:
        return f"{v:.0f}"
    if v >= 10:
        return f"{v:.1f}"
    if v >= 1:
        return f"{v:.2f}"
    return f"{v:.3f}"


def fmt_rate(per_s: float) -> str:
    """A rate with a k/M suffix."""
    if per_s >= 1e6:
        return f"{per_s / 1e6:.2f}M"
    if per_s >= 1e3:
        return f"{per_s / 1e3:.1f}k"
    return f"{per_s:.0f}"


def fmt_ratio(x: float | None) -> str:
    """``×12.3`` style."""
    if x is None:
        return "—"
    if x >= 100:
        return f"×{x:,.0f}"
    if x >= 10:
        return f"×{x:.1f}"
    return f"×{x:.2f}"


@dataclass
class Table:
    """One result table: title, column names, rows of cells (strings), notes."""

    name: str
    title: str
    columns: list[str]
    rows: list[list[str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    targets: list[tuple[str, str, bool]] = field(default_factory=list)
    right_align_numbers: bool = True
    """(target, what was measured, met?) — collected into the summary."""

    def add(self, *cells: Any) -> None:
        self.rows.append([str(c) for c in cells])

    def _widths(self) -> list[int]:
        w = [len(c) for c in self.columns]
        for r in self.rows:
            for i, c in enumerate(r):
                w[i] = max(w[i], len(c))
        return w

    @staticmethod
    def _numeric(cell: str) -> bool:
        return bool(re.match(r"^×?[-\d.,]+[kM]?$", cell)) and any(ch.isdigit() for ch in cell)

    def text(self) -> str:
        """Plain aligned columns (numbers right-aligned)."""
        w = self._widths()
        out = [self.title, ""]
        out.append("  ".join(c.ljust(w[i]) for i, c in enumerate(self.columns)).rstrip())
        out.append("  ".join("-" * w[i] for i in range(len(w))))
        for r in self.rows:
            cells = [c.rjust(w[i]) if self.right_align_numbers and self._numeric(c) else c.ljust(w[i])
                     for i, c in enumerate(r)]
            out.append("  ".join(cells).rstrip())
        for n in self.notes:
            out.append(f"  * {n}")
        return "\n".join(out)

    def markdown(self) -> str:
        """A GitHub-flavoured Markdown table with the notes as a list below it."""
        def esc(c: str) -> str:
            return c.replace("|", "\\|")

        out = [f"### {self.title}", ""]
        out.append("| " + " | ".join(esc(c) for c in self.columns) + " |")
        out.append("| " + " | ".join("---:" if self.right_align_numbers and any(self._numeric(r[i]) for r in self.rows)
                                     else "---"
                                     for i in range(len(self.columns))) + " |")
        for r in self.rows:
            out.append("| " + " | ".join(esc(c) for c in r) + " |")
        if self.notes:
            out.append("")
            out.extend(f"- {n}" for n in self.notes)
        return "\n".join(out)


# ---------------------------------------------------------------- machine


def machine_info() -> dict[str, str]:
    """nproc, CPU model, Python, OS, load, and the versions of the packages measured."""
    from importlib import metadata

    info: dict[str, str] = {}
    try:
        info["nproc"] = str(len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        info["nproc"] = str(os.cpu_count())
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info["cpu"] = model
    info["python"] = f"{platform.python_implementation()} {platform.python_version()}"
    info["os"] = f"{platform.system()} {platform.release()}"
    try:
        mem_kib = next(int(line.split()[1]) for line in Path("/proc/meminfo").read_text().splitlines()
                       if line.startswith("MemTotal:"))
        info["memory"] = f"{mem_kib / 1024 / 1024:.1f} GiB"
    except (OSError, StopIteration, ValueError):
        pass
    try:
        info["load average at start"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        pass
    versions = []
    for pkg in ("ltlfbt", "numpy", "lark", "py_trees", "flloat", "ltlf2dfa", "sympy"):
        try:
            versions.append(f"{pkg} {metadata.version(pkg)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{pkg} (not installed)")
    try:
        out = subprocess.run(["mona"], capture_output=True, text=True, timeout=10).stdout
        first = out.strip().splitlines()[0] if out.strip() else "mona"
        versions.append(first.split(" for ")[0])
    except (OSError, subprocess.SubprocessError):
        versions.append("mona (not found)")
    info["packages"] = ", ".join(versions)
    try:
        rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        if rev:
            info["commit"] = rev + (" (+ uncommitted changes)" if dirty else "")
        core = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--", "bt_engine"],
                              capture_output=True, text=True, timeout=10).stdout.splitlines()
        if core:
            info["bt_engine differs from the commit in"] = ", ".join(
                sorted(ln[3:].removeprefix("bt_engine/") for ln in core))
    except (OSError, subprocess.SubprocessError):
        pass
    return info


# ---------------------------------------------------------------- peers' syntax

_RESERVED = ("true", "false", "last", "end")


def peer_names(names: Sequence[str]) -> dict[str, str]:
    """An injective map from proposition names to the peers' ``[a-z][a-z0-9_]*`` symbols.

    Lower-cased, other characters turned into ``_``; names that would start with a
    keyword of the peers' lexers (``true``, ``false``, ``last``, ``end``: they are matched
    without a word boundary) or not with a letter get a ``p_`` prefix; clashes a suffix.
    """
    out: dict[str, str] = {}
    used: set[str] = set()
    for n in sorted(names):
        s = re.sub(r"[^a-z0-9_]", "_", n.lower())
        if not re.match(r"[a-z]", s) or s.startswith(_RESERVED):
            s = "p_" + s
        base, k = s, 2
        while s in used:
            s = f"{base}_{k}"
            k += 1
        used.add(s)
        out[n] = s
    return out


def to_peer_infix(f: Formula, names: dict[str, str] | None = None) -> tuple[str, dict[str, str]]:
    """The formula in the infix syntax ltlf2dfa 2.0 and flloat 0.3 both parse
    (``& | ! U X F G true false``), every binary operation parenthesised; and the name map.

    Iterative, so that deep formulas (1000-task chains) do not hit the recursion limit.
    """
    from bt_engine.formula import atoms

    if names is None:
        names = peer_names(sorted(atoms(f)))
    unary = {Not: "!", Next: "X", Finally: "F", Globally: "G"}
    binary = {And: "&", Or: "|", Until: "U"}
    parts: list[str] = []
    stack: list[Any] = [f]
    while stack:
        g = stack.pop()
        if isinstance(g, str):
            parts.append(g)
        elif isinstance(g, Atom):
            parts.append(names[g.name])
        elif isinstance(g, Const):
            parts.append("true" if g.value else "false")
        elif type(g) in unary:
            stack.append(")")
            stack.append(g.arg)
            stack.append(f"{unary[type(g)]}(")
        elif type(g) in binary:
            stack.extend((")", g.right, f" {binary[type(g)]} ", g.left, "("))
        else:  # pragma: no cover
            raise TypeError(f"not a formula: {g!r}")
    return "".join(parts), names


# ---------------------------------------------------------------- subprocess workers


def _descendants(pid: int) -> list[int]:
    """Every live descendant of ``pid`` (by parent links in /proc), deepest last."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(d))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for c in children.get(p, ()):
            out.append(c)
            todo.append(c)
    return out


def _kill_tree(proc: subprocess.Popen) -> None:
    """SIGKILL a worker we started and every process it started (found before the kill)."""
    pids = _descendants(proc.pid)
    for p in [proc.pid, *pids]:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait()


def run_worker(module: str, args: Sequence[str], timeout: float) -> tuple[str, dict[str, Any] | None, float]:
    """Run ``python -m <module> <args>`` from the repository root; its last stdout line is JSON.

    Returns (``"ok"`` | ``"timeout"`` | ``"error: …"``, the JSON or None, wall seconds).
    """
    cmd = [sys.executable, "-m", module, *args]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_tree(proc)
        proc.communicate()
        return "timeout", None, time.perf_counter() - t0
    wall = time.perf_counter() - t0
    lines = [ln for ln in out.splitlines() if ln.strip()]
    if proc.returncode != 0 or not lines:
        last = (err.strip().splitlines() or [f"exit status {proc.returncode}"])[-1]
        return f"error: {last[:120]}", None, wall
    try:
        data = json.loads(lines[-1])
    except json.JSONDecodeError:
        return f"error: bad worker output {lines[-1][:80]!r}", None, wall
    if isinstance(data, dict) and data.get("error"):
        return f"error: {data['error']}", data, wall
    return "ok", data, wall


def emit(data: dict[str, Any]) -> None:
    """A worker's result: one JSON line on stdout."""
    sys.stdout.write(json.dumps(data) + "\n")
    sys.stdout.flush()

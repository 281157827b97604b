"""Fault injection on the distributed stack, under the real supervisord of deploy/up.

A trial starts the key-door stack with ``deploy/up`` (router, sim, perception, planner,
ticker under supervisord, restart policies of deploy/supervisord.conf) in its own run
directory, port and namespace; watches ``<ns>/bt/status`` until an action runs; then
injects its faults in order — ``SIGKILL`` of a service (supervisord restarts it, or not,
as configured), or ``SIGSTOP`` for ``hold`` seconds then ``SIGCONT`` — each ``gap`` seconds
after the previous one; waits for the mission to end; stops the stack (``deploy/down``)
and checks what was kept: every ``trace*.jsonl`` parses, with consecutive ticks.

A fault is ``SERVICE:SIGNAL[:HOLD]`` — ``planner:KILL``, ``sim:STOP:5`` — or ``planner:SWAP``
(supervisorctl stops the planner and starts ``planner-gentle``, the other Fetch back end,
mid-action). What the stack does
for each by design, and what the runs showed, is docs/reliability.md:

    python -m experiments.chaos --out runs/chaos [--faults planner:KILL,router:STOP:4] [--repeat 2]

Each trial writes ``DIR/<n>-<label>/`` (the run directory of deploy/up: logs, traces,
summary.json) and a row of ``DIR/results.csv``; the table for docs/reliability.md is
``DIR/table.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from services.launch import free_port

ROOT = Path(__file__).resolve().parent.parent
SERVICES = ("router", "sim", "perception", "planner", "ticker")
SIGNALS = {"KILL": signal.SIGKILL, "STOP": signal.SIGSTOP, "SWAP": None}
DEFAULT_FAULTS = ("planner:KILL", "planner:STOP:8", "planner:SWAP", "perception:KILL", "perception:STOP:5", "sim:KILL", "sim:STOP:5",
                  "ticker:KILL", "ticker:STOP:5", "router:KILL", "router:STOP:5", "router:STOP:15")

__all__ = ["DEFAULT_FAULTS", "Fault", "TrialResult", "check_trace", "parse_fault", "run_trial"]


@dataclass(frozen=True, slots=True)
class Fault:
    """One injected fault: a signal to one service's process."""

    service: str
    sig: str  # KILL or STOP
    hold: float = 0.0  # seconds between SIGSTOP and SIGCONT

    @property
    def label(self) -> str:
        return f"{self.service}:{self.sig}" + (f":{self.hold:g}" if self.sig == "STOP" else "")


def parse_fault(text: str) -> Fault:
    """``SERVICE:KILL`` or ``SERVICE:STOP:SECONDS``; ValueError says what is wrong."""
    parts = text.strip().split(":")
    if len(parts) not in (2, 3) or parts[0] not in SERVICES or parts[1].upper() not in SIGNALS:
        raise ValueError(f"fault {text!r}: expected SERVICE:KILL or SERVICE:STOP:SECONDS, "
                         f"SERVICE one of {', '.join(SERVICES)}")
    sig = parts[1].upper()
    if sig != "STOP" and len(parts) == 3:
        raise ValueError(f"fault {text!r}: {sig} takes no hold time")
    if sig == "SWAP" and parts[0] != "planner":
        raise ValueError(f"fault {text!r}: only the planner has a second back end to swap in")
    try:
        hold = float(parts[2]) if len(parts) == 3 else (3.0 if sig == "STOP" else 0.0)
    except ValueError:
        raise ValueError(f"fault {text!r}: hold {parts[2]!r} is not a number of seconds") from None
    if not 0 <= hold <= 600:
        raise ValueError(f"fault {text!r}: hold must be 0…600 s")
    return Fault(parts[0], sig, hold)


@dataclass
class TrialResult:
    """One row of results.csv."""

    trial: str
    faults: str
    outcome: str  # SUCCESS, FAILURE, or NONE (no verdict: the mission never ended)
    trace_satisfies: bool | None
    ticks: int
    wall_s: float
    traces: int  # trace files kept (a restarted ticker keeps its predecessor's as trace.1.jsonl)
    trace_intact: bool
    restarted: str  # services whose pid changed (supervisord restarted them)
    observed: str  # what the logs and status showed, briefly
    notes: list[str] = field(default_factory=list)


def check_trace(path: Path) -> tuple[bool, int, str]:
    """(intact, steps, problem): every line is a JSON object and ``@t`` counts up from 0."""
    n = 0
    try:
        with path.open(encoding="utf-8") as f:
            for lineno, line in enumerate(f, 1):
                obj = json.loads(line)
                if not isinstance(obj, dict) or obj.get("@t") != n:
                    return False, n, f"line {lineno}: tick {obj.get('@t') if isinstance(obj, dict) else '?'}, expected {n}"
                n += 1
    except (OSError, json.JSONDecodeError) as exc:
        return False, n, f"{path.name}: {exc}"
    return True, n, ""


class _Supervisor:
    """supervisorctl for one deploy/up run directory."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env

    def ctl(self, *args: str) -> str:
        p = subprocess.run([str(ROOT / ".venv" / "bin" / "supervisorctl"), "-c", str(ROOT / "deploy" / "supervisord.conf"),
                            *args], env=self.env, capture_output=True, text=True, timeout=30)
        return p.stdout

    def pid(self, service: str) -> int:
        out = self.ctl("pid", service).strip()
        return int(out) if out.isdigit() else 0

    def ticker_done(self) -> bool:
        return not any(s in self.ctl("status", "ticker") for s in ("RUNNING", "STARTING", "BACKOFF"))


class _Watch:
    """``<ns>/bt/status`` and ``<ns>/bt/result`` of the run, from a plain Zenoh client."""

    def __init__(self, endpoint: str, ns: str) -> None:
        import zenoh

        from services.common import make_config
        from services.keys import Keys, decode

        self._decode = decode
        keys = Keys(ns)
        end = time.monotonic() + 60  # supervisord starts the router in the background
        while True:
            try:
                self.session = zenoh.open(make_config("client", [endpoint]))
                break
            except zenoh.ZError:
                if time.monotonic() > end:
                    raise RuntimeError(f"no router at {endpoint} after 60 s") from None
                time.sleep(0.5)
        self.lock = threading.Lock()
        self.running: list[str] = []
        self.stale_ticks = 0
        self.ticks = 0
        self.result: dict | None = None
        self.action_seen = threading.Event()
        self._subs = [self.session.declare_subscriber(keys.bt_status, self._on_status),
                      self.session.declare_subscriber(keys.bt_result, self._on_result)]

    def _on_status(self, sample) -> None:
        try:
            m = self._decode("status", sample.payload)
        except ValueError:
            return
        with self.lock:
            self.running = m["running"]
            self.ticks = m["tick"]
            self.stale_ticks += bool(m["stale"])
        if m["running"]:
            self.action_seen.set()

    def _on_result(self, sample) -> None:
        try:
            m = self._decode("result", sample.payload)
        except ValueError:
            return
        with self.lock:
            self.result = m

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


def _inject(sup: _Supervisor, fault: Fault, notes: list[str]) -> None:
    if fault.sig == "SWAP":
        sup.ctl("stop", "planner")
        sup.ctl("start", "planner-gentle")
        return
    pid = sup.pid(fault.service)
    if not pid:
        notes.append(f"{fault.label}: {fault.service} had no process")
        return
    os.kill(pid, SIGNALS[fault.sig])
    if fault.sig == "STOP":
        time.sleep(fault.hold)
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            notes.append(f"{fault.label}: {fault.service} was gone before SIGCONT")


def _observed(run: Path, watch_stale: int, summary: dict | None) -> str:
    """What the logs say the stack did, one clause per thing seen."""
    logs = {p.stem: p.read_text(errors="replace") for p in (run / "logs").glob("*.log")}
    seen = []
    if "accepted" in logs.get("planner-gentle", ""):
        seen.append("the gentle back end took the goal over")
    if "the ticker is gone" in logs.get("planner", ""):
        seen.append("planner dropped its goal when the ticker vanished")
    if summary:
        sends = sum(p.get("sends", 0) for p in summary.get("planners", {}).values())
        if sends > 3:
            seen.append(f"{sends} goal sends for 3 actions (re-sent)")
        if summary.get("skipped_ticks"):
            seen.append(f"{summary['skipped_ticks']} ticks skipped (stale)")
    if watch_stale:
        seen.append(f"{watch_stale} status ticks with a stale source")
    if "earlier trace" in logs.get("ticker", ""):
        seen.append("restarted ticker kept the earlier trace")
    if logs.get("sim", "").count("FetchKeyDoor-v1 seed") > 1:
        seen.append("sim restarted: " + ("resumed from its checkpoint" if "resumed from a checkpoint" in logs["sim"]
                                         else "world reset"))
    if "alive but silent" in logs.get("sim", ""):
        seen.append(f"lock-step stalls named: {logs['sim'].count('alive but silent')}")
    return "; ".join(seen)


def run_trial(out: Path, faults: Sequence[Fault], mission: str = "missions/keydoor.toml", seed: int = 1,
              first_after: float = 2.0, gap: float = 12.0, timeout: float = 600.0) -> TrialResult:
    """Start the stack in ``out``, inject ``faults`` once an action runs, wait for the end."""
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    port = free_port()
    ns = f"ltlfbt/chaos{port}"
    env = {**os.environ, "LTLFBT_RUN": str(out), "LTLFBT_PORT": str(port), "LTLFBT_NS": ns, "LTLFBT_NO_LATEST": "1",
           "LTLFBT_ROOT": str(ROOT), "LTLFBT_PY": str(ROOT / ".venv" / "bin" / "python"), "LTLFBT_SEED": str(seed),
           "LTLFBT_MISSION": str((ROOT / mission).resolve()), "LTLFBT_STRATEGY": "direct"}
    notes: list[str] = []
    t0 = time.monotonic()
    up = subprocess.run([str(ROOT / "deploy" / "up"), mission, "--seed", str(seed)], env=env, cwd=ROOT,
                        capture_output=True, text=True, timeout=120)
    if up.returncode != 0:
        raise RuntimeError(f"deploy/up failed: {up.stdout}{up.stderr}")
    sup = _Supervisor(env)
    watch: _Watch | None = None
    pids: dict[str, int] = {}
    restarted: list[str] = []
    try:
        watch = _Watch(f"tcp/127.0.0.1:{port}", ns)
        if not watch.action_seen.wait(timeout / 2):
            notes.append("no action ever ran")
        pids = {s: sup.pid(s) for s in SERVICES}
        time.sleep(first_after)
        for i, fault in enumerate(faults):
            if i:
                time.sleep(gap)
            if sup.ticker_done():
                notes.append(f"{fault.label}: not injected, the mission had ended")
                continue
            _inject(sup, fault, notes)
        end = t0 + timeout
        polls = 0
        while time.monotonic() < end and polls < 2:
            polls = polls + 1 if sup.ticker_done() else 0
            time.sleep(1.0)
        if polls < 2:
            notes.append(f"timed out after {timeout:.0f} s")
        restarted = [s for s in SERVICES if pids.get(s) and sup.pid(s) not in (0, pids[s])]
        restarted += [s for s in ("ticker",) if "earlier trace" in (out / "logs" / "ticker.log").read_text(errors="replace")
                      and s not in restarted]
    finally:
        if watch is not None:
            watch.close()
        subprocess.run([str(ROOT / "deploy" / "down"), str(out)], env=env, capture_output=True, timeout=120)
    wall = time.monotonic() - t0
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    traces = sorted(out.glob("trace*.jsonl"))
    checks = [check_trace(p) for p in traces]
    notes += [f"{p.name}: {why}" for p, (ok, _, why) in zip(traces, checks) if not ok]
    return TrialResult(
        trial=out.name, faults=" ".join(f.label for f in faults),
        outcome=summary["outcome"] if summary else "NONE",
        trace_satisfies=summary["trace_satisfies"] if summary else None,
        ticks=summary["ticks"] if summary else (checks[-1][1] if checks else 0), wall_s=round(wall, 1),
        traces=len(traces), trace_intact=bool(traces) and all(ok for ok, _, _ in checks),
        restarted=" ".join(sorted(set(restarted))), observed=_observed(out, watch.stale_ticks if watch else 0, summary), notes=notes)


FIELDS = [f for f in TrialResult.__dataclass_fields__]


def write_table(rows: Sequence[TrialResult], path: Path) -> None:
    """docs/reliability.md's table: per fault, trials, survived (SUCCESS with intact traces)."""
    by: dict[str, list[TrialResult]] = {}
    for r in rows:
        by.setdefault(r.faults, []).append(r)
    lines = ["| fault | trials | mission SUCCESS | traces intact | restarted by supervisord | what happened |",
             "| --- | ---: | ---: | ---: | --- | --- |"]
    for label, rs in by.items():
        ok = sum(r.outcome == "SUCCESS" and r.trace_satisfies is True for r in rs)
        intact = sum(r.trace_intact for r in rs)
        restarted = ", ".join(sorted({s for r in rs for s in r.restarted.split()})) or "—"
        what = " / ".join(sorted({r.observed for r in rs if r.observed})) or "—"
        others = "; ".join(f"{r.outcome}" + (f" ({', '.join(r.notes)})" if r.notes else "") for r in rs
                           if r.outcome != "SUCCESS" or r.notes)
        lines.append(f"| `{label}` | {len(rs)} | {ok} | {intact} | {restarted} | {what}"
                     + (f"; otherwise: {others}" if others else "") + " |")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_results(path: Path) -> list[TrialResult]:
    """The rows of a results.csv written by :func:`main`."""
    rows = []
    with Path(path).open(newline="", encoding="utf-8") as f:
        for d in csv.DictReader(f):
            sat = {"True": True, "False": False}.get(d["trace_satisfies"])
            rows.append(TrialResult(d["trial"], d["faults"], d["outcome"], sat, int(d["ticks"]), float(d["wall_s"]),
                                    int(d["traces"]), d["trace_intact"] == "True", d["restarted"], d["observed"],
                                    [n for n in d["notes"].split("; ") if n]))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="directory for the trials, results.csv and table.md")
    ap.add_argument("--faults", default=",".join(DEFAULT_FAULTS),
                    help="comma-separated faults, one trial each (default: every service, KILL and STOP)")
    ap.add_argument("--repeat", type=int, default=1, help="trials per fault (default 1)")
    ap.add_argument("--seed", type=int, default=1, help="scene seed of the first trial (+1 per repeat)")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per trial before giving up (default 600)")
    ap.add_argument("--table-from", nargs="+", type=Path, metavar="CSV",
                    help="only write OUT/table.md from these results.csv files (several runs in one table)")
    args = ap.parse_args(argv)
    if args.table_from:
        args.out.mkdir(parents=True, exist_ok=True)
        write_table([r for p in args.table_from for r in read_results(p)], args.out / "table.md")
        print((args.out / "table.md").read_text(encoding="utf-8"))
        return 0
    try:
        faults = [parse_fault(t) for t in args.faults.split(",") if t.strip()]
    except ValueError as exc:
        ap.error(str(exc))
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    from tqdm import tqdm

    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[TrialResult] = []
    plan = [(f, r) for r in range(args.repeat) for f in faults]
    with (args.out / "results.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for i, (fault, rep) in enumerate(tqdm(plan, desc="chaos trials", unit="trial")):
            name = f"{i:02d}-{fault.label.replace(':', '-')}"
            try:
                r = run_trial(args.out / name, [fault], seed=args.seed + rep, timeout=args.timeout)
            except (RuntimeError, subprocess.TimeoutExpired) as exc:
                r = TrialResult(name, fault.label, "NONE", None, 0, 0.0, 0, False, "", "", [f"harness: {exc}"])
            rows.append(r)
            w.writerow({**asdict(r), "notes": "; ".join(r.notes)})
            f.flush()
            tqdm.write(f"{name}: {r.outcome}, traces intact: {r.trace_intact}, restarted: {r.restarted or '-'}; "
                       f"{r.observed}")
    write_table(rows, args.out / "table.md")
    print((args.out / "table.md").read_text(encoding="utf-8"))
    return 0 if all(r.trace_intact for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())

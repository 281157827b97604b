"""Running the study: per trial a reset, the mode's process, the watcher on ``bt/status`` that
disturbs when due, the trial's files read into a results row; the whole study (:func:`run`)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sim.keydoor.disturb import NOTHING_HELD, STAGES, as_sim_step, parse_disturbance

from .explain import _reason
from .plan import MODES, ROOT, Config, TrialSpec, plan
from .report import write_outputs
from .results import Row, pending, write_csv
from .stack import StudyStack


def _run_one(ss: StudyStack, cfg: Config, spec: TrialSpec, trialdir: Path, video: bool) -> Row:
    """Reset, run the mode's process, disturb when due, wait for its end; the results row."""
    from bt_engine import load_mission

    m = load_mission(cfg.mission)
    if trialdir.exists():
        shutil.rmtree(trialdir)  # a trial interrupted before its row was written
    trialdir.mkdir(parents=True)
    ss.ensure()
    module = "baseline" if spec.mode == "baseline" else "ticker"
    ss.reset(spec.seed, expect=(module, "watcher"))
    dist = parse_disturbance(spec.disturbance, seed=spec.seed, delay=spec.delay) if spec.disturbance else None
    ss.drain_status()
    ss.latest_state()
    cmd = [sys.executable, "-m", f"services.{module}", str(cfg.mission), "--out", str(trialdir),
           "--period", str(cfg.period)]
    if module == "ticker":
        cmd += ["--construction", spec.mode]
    if video:
        cmd.append("--video")
    logf = (trialdir / f"{module}.log").open("wb")
    t0 = time.monotonic()
    from services.lockstep import Participant

    sync = Participant(ss.session, ss.keys, "observe", "watcher")  # the sim's step 0 waits for it and the process
    proc = subprocess.Popen(cmd, cwd=ROOT, env=ss.stack.env, stdout=logf, stderr=subprocess.STDOUT)
    logf.close()
    try:
        return _watch(ss, cfg, spec, trialdir, proc, t0, module, dist, m, sync)
    finally:
        sync.close()
        if proc.poll() is None:  # an exception on the way: do not leave the process behind
            proc.kill()
            proc.wait()


@dataclass
class _Seen:
    """What the watcher has seen of one running trial so far."""

    events: list[str] = field(default_factory=list)
    effect: str = ""
    statuses: list[dict] = field(default_factory=list)
    first_step: int | None = None
    last_step: int | None = None
    final_truth: dict[str, bool] = field(default_factory=dict)
    last_tick: int = 0


def _watch(ss: StudyStack, cfg: Config, spec: TrialSpec, trialdir: Path, proc: subprocess.Popen, t0: float,
           module: str, dist, m, sync) -> Row:
    """Follow one running trial to its end: disturb when due, then read its files into a Row.

    A lock-step participant (``sync``, stage ``observe``): at each step the sim hands it (``sim/sync``)
    it reads every status so far, disturbs when due, then acknowledges — the same step on any machine."""
    from services.keys import decode

    seen = _Seen()
    every = max(1, round(cfg.period * 20))  # control steps per tick (the sim's 20 Hz)
    timed_out = False
    with (trialdir / "status.jsonl").open("w", encoding="utf-8") as status_log:
        while True:
            ended = proc.poll() is not None
            go = ss.go.try_recv()
            _take_statuses(ss, spec, dist, seen, status_log)
            st = ss.latest_state()
            if st is not None:
                if seen.first_step is None:
                    seen.first_step = st["step"]
                seen.last_step = st["step"]
                seen.final_truth = st["predicates"]
            if go is not None:
                step = decode("sync", go.payload)["step"]
                sync.ack(step, (step // every + 1) * every)  # statuses come at ticks: the next tick's step
            if ended:
                break
            if time.monotonic() - t0 > cfg.trial_timeout:
                timed_out = True
                _stop(proc)
                break
            if go is None:
                ss.go.event.wait(0.05)
                ss.go.event.clear()
    return _finish(cfg, spec, trialdir, proc, time.monotonic() - t0, module, dist, m, seen, timed_out)


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _take_statuses(ss: StudyStack, spec: TrialSpec, dist, seen: _Seen, status_log) -> None:
    """Every ``bt/status`` received so far: logged, and the disturbance fired when due."""
    from services.keys import BadMessage, decode

    while (s := ss.status_sub.try_recv()) is not None:
        try:
            msg = decode("status", s.payload)
        except BadMessage:
            continue
        rec = {"tick": msg["tick"], "status": msg["status"], "running": msg["running"], "stale": msg["stale"],
               "planners": {a: {"state": p.get("state"), "error": p.get("error", "")}
                            for a, p in (msg.get("planners") or {}).items() if isinstance(p, dict)}}
        seen.statuses.append(rec)
        status_log.write(json.dumps(rec, separators=(",", ":")) + "\n")
        seen.last_tick = msg["tick"]
        if dist is not None and dist.due(msg["tick"], set(msg["running"])):
            _fire(ss, spec, dist, msg, seen)


def _fire(ss: StudyStack, spec: TrialSpec, dist, msg: dict, seen: _Seen) -> None:
    """Ask the sim for the trial's disturbance at the tick of status ``msg``."""
    dist.fired_at = msg["tick"]
    rep = ss.control(op="disturb", kind=dist.kind, seed=spec.seed, hold=dist.delay)
    text = str(rep.get("msg", ""))
    if rep.get("ok") and text.endswith(NOTHING_HELD):
        dist.fired_at = None  # a snatch waits for its tick of the hold: ask again next tick
        return
    said, stepped = as_sim_step(text)
    seen.effect = said.partition(") ")[2] if stepped else text
    text = said
    if not rep.get("ok"):
        seen.effect = f"refused: {text}"
    if STAGES[spec.stage] not in msg["running"]:
        seen.effect += f" (after {STAGES[spec.stage]} had ended)"
    seen.events.append(f"tick {msg['tick']}: {text}" if rep.get("ok")
                       else f"tick {msg['tick']}: disturbance refused: {text}")


def _finish(cfg: Config, spec: TrialSpec, trialdir: Path, proc: subprocess.Popen, wall: float, module: str, dist, m,
            seen: _Seen, timed_out: bool) -> Row:
    """The trial's files (summary.json, trace.jsonl) and what the watcher saw, as a results row;
    events.txt written."""
    from bt_engine import holds
    from bt_engine.traceio import read_trace

    rc = proc.returncode
    summary_path = trialdir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    trace_path = trialdir / "trace.jsonl"
    try:
        steps = read_trace(trace_path.open(encoding="utf-8"), str(trace_path)) if trace_path.exists() else []
    except Exception:  # noqa: BLE001 - an empty or cut trace (a process that died early)
        steps = []
    sat = summary.get("trace_satisfies")
    if sat is None and steps:
        sat = bool(holds(m.formula, steps))
    outcome = summary.get("outcome") or ("TIMEOUT" if timed_out else "ERROR")
    reason, bt_events = _reason(spec, outcome, steps, seen.statuses, summary, m, dist.fired_at if dist else None)
    events = seen.events + bt_events
    if timed_out:
        reason = f"stopped after {cfg.trial_timeout:.0f} s wall; " + reason
    elif outcome == "ERROR":
        reason = f"{module} exited {rc} without a result; " + reason
    (trialdir / "events.txt").write_text("\n".join(events) + ("\n" if events else ""), encoding="utf-8")
    first, last, ticks = seen.first_step, seen.last_step, seen.last_tick
    spt = (last - first) / ticks if first is not None and last is not None and ticks else None
    return Row(spec.mode, spec.index, spec.seed, spec.table, spec.stage, spec.kind, spec.delay, outcome,
               int(summary.get("ticks", ticks)), round(wall, 1), sat, dist.fired_at if dist else None, seen.effect,
               len(summary.get("recoveries") or ()), round(spt, 2) if spt is not None else None, reason,
               " ".join(sorted(k for k, v in seen.final_truth.items() if v)), str(trialdir.relative_to(cfg.out)))


@dataclass
class Result:
    rows: list[Row]
    ran: int
    wall: float
    files: list[Path] = field(default_factory=list)  # table.md, the figures (and their copies in docs/img)


def run(cfg: Config, specs: Sequence[TrialSpec] | None = None, progress: Callable[[Row], None] | None = None,
        log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True)) -> Result:
    """Run every trial of ``specs`` (default: the plan of ``cfg``) whose row is not in
    OUT/results.csv yet; write results.csv after each trial, table.md and the figure at the end."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if specs is None:
        specs = plan(cfg)
    csv_path = out / "results.csv"
    todo, rows = pending(out, specs)
    wanted = {(s.mode, s.index) for s in specs}
    videos = out / "videos"
    t0 = time.monotonic()
    if todo:
        log(f"keydoor study: {len(todo)} trial(s) to run, {len(specs) - len(todo)} already in {csv_path}")
        ss = StudyStack(out / "logs", cfg.seed, cfg.speed, log, cfg.free_run)
        try:
            for spec in todo:
                cell_video = videos / f"{spec.mode}-{spec.cell}.mp4"
                want_video = cfg.video and not cell_video.exists()
                trialdir = out / "trials" / spec.name
                row = _run_one(ss, cfg, spec, trialdir, want_video)
                if want_video and (trialdir / "video.mp4").exists():
                    videos.mkdir(exist_ok=True)
                    shutil.move(str(trialdir / "video.mp4"), cell_video)
                rows[(spec.mode, spec.index)] = row
                write_csv(sorted(rows.values(), key=lambda r: (r.index, MODES.index(r.mode))), csv_path)
                if progress:
                    progress(row)
        finally:
            ss.close()
    ordered = sorted(rows.values(), key=lambda r: (r.index, MODES.index(r.mode)))
    write_csv(ordered, csv_path)
    mine = [r for r in ordered if (r.mode, r.index) in wanted]
    files = write_outputs(out, mine, cfg.docs, log)
    return Result(mine, len(todo), time.monotonic() - t0, files)

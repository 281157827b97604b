"""The paper's key-door study (its Table 3) on the distributed stack.

Per mode — ``baseline`` (the if-else chain, services/baseline.py) and ``bt`` (the compiled
Ψ^KD tree, services/ticker.py) — 25 trials as in the paper: 10 undisturbed and 15 with one
disturbance each, 5 in each task stage (key, door, prize); θ = 1 (missions/keydoor.toml).
``--trials N`` keeps those proportions (40 % undisturbed, the rest split over the stages).

**The stack.** Router, sim, perception and planner start once (services/launch.py Stack,
logs in ``OUT/logs``). Per trial: the sim is reset with the trial's seed over
``<ns>/sim/control``; the study waits until perception has seen a frame of the new scene;
then a fresh ``python -m services.ticker`` (or ``services.baseline``) process runs the
mission with ``--out OUT/trials/<trial>``. The study watches ``<ns>/bt/status``: the
``running`` actions of each tick go through :meth:`sim.keydoor.disturb.Disturbance.due` —
the same rule as ``ltlfbt run keydoor --disturb``: the disturbance fires ``delay`` ticks
(default 2) after the stage's action first runs — and when it is due the study asks the
sim for it (``op: disturb``, the trial's seed, so the same seed moves a block to the same
spot as in the one-process runner). The trial ends with the process's exit; its verdict
is the process's summary.json (outcome, whether the trace satisfies Ψ^KD).

**Trials.** Trial ``i`` uses scene seed ``seed + i`` in both modes, with the same stage and
kind: the modes are compared on the same scenes and disturbances. The kinds of a stage are
drawn (seeded, without replacement until the list is used up) from the documented
disturbances that act on the blocks the stage's action handles (:data:`STAGE_KINDS`) —
the paper's "removing or moving blocks": key stage, move or remove the key or the door;
door stage, knock the key off the door, move or remove the key or the door; prize stage,
move or remove the prize.

**Output.** ``OUT/results.csv`` (one row per trial), ``OUT/table.md`` (the paper's Table 3
layout, then success rates with Wilson 95 % intervals), ``OUT/videos/<mode>-<cell>.mp4``
(the first trial of each cell is recorded), and per trial ``trace.jsonl``,
``summary.json``, ``status.jsonl`` (every ``bt/status`` seen) and the process's log. A
trial whose row is in results.csv is not run again: an interrupted study resumes.

**Failure reasons.** A BT trial's trace is replayed through a fresh compile of the
mission (no planners: the action nodes only watch their postconditions, which is all the
statuses depend on), and every δF reset or failure is reported with the conditions that
were false at that tick (NoErr, the task's precondition, its constraint) and the
planner's error from ``bt/status``. A baseline trial lists what each skill did.
"""

from __future__ import annotations

import csv
import json
import math
import random
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from bt_engine.mission import mission_file

ROOT = Path(__file__).resolve().parent.parent  # the checkout: the stack's processes start there
KEYDOOR = mission_file("keydoor")

__all__ = [
    "CELLS", "COLUMNS", "MODES", "STAGE_KINDS", "Config", "Row", "TrialSpec", "cell_counts", "explain_baseline",
    "explain_bt", "plan_trials", "read_csv", "render_failures", "render_report", "render_table", "run", "wilson",
]

MODES = ("baseline", "bt")
CELLS = ("normal", "key", "door", "prize")
ALL_KINDS = ("move-key", "move-door", "move-prize", "remove-key", "remove-door", "remove-prize", "knock-key")
# The paper's "removing or moving blocks", applied to the blocks the stage's action handles:
# StackKey picks the key and puts it on the door; MoveKeyDoorPassive carries the key-door
# stack (the key can be knocked off it); MovePrizePassive carries the prize.
STAGE_KINDS: dict[str, tuple[str, ...]] = {
    "key": ("move-key", "move-door", "remove-key", "remove-door"),
    "door": ("knock-key", "move-door", "move-key", "remove-key", "remove-door"),
    "prize": ("move-prize", "remove-prize"),
}
PAPER = {  # Table 3 of the paper: (success, failure) per cell
    "baseline": {"normal": (10, 0), "key": (0, 5), "door": (0, 5), "prize": (0, 5)},
    "bt": {"normal": (10, 0), "key": (5, 0), "door": (4, 1), "prize": (3, 2)},
}
MODE_TITLE = {"baseline": "Baseline Conditions", "bt": "Behavior Tree Conditions"}
TASK_OF_STAGE = {"key": "psi_key", "door": "psi_door", "prize": "psi_prize"}


@dataclass(frozen=True, slots=True)
class TrialSpec:
    """One trial: mode, index (the same index is the same scene in both modes), seed, cell, kind."""

    mode: str
    index: int
    seed: int
    stage: str  # normal | key | door | prize
    kind: str = ""  # the disturbance; "" when undisturbed

    @property
    def name(self) -> str:
        return f"{self.mode}-{self.index:03d}-{self.stage}{'-' + self.kind if self.kind else ''}-seed{self.seed}"

    @property
    def disturbance(self) -> str | None:
        return f"{self.stage}:{self.kind}" if self.kind else None


COLUMNS = ("mode", "index", "seed", "stage", "kind", "outcome", "ticks", "wall_s", "trace_satisfies", "fired_at",
           "steps_per_tick", "reason", "ground_truth", "dir")


@dataclass(slots=True)
class Row:
    """One line of results.csv."""

    mode: str
    index: int
    seed: int
    stage: str
    kind: str
    outcome: str  # SUCCESS | FAILURE | TIMEOUT | ERROR
    ticks: int
    wall_s: float
    trace_satisfies: bool | None
    fired_at: int | None  # the tick the disturbance fired at
    steps_per_tick: float | None  # sim control steps per tick (10: the tick period is in sim time)
    reason: str
    ground_truth: str  # the sim's predicates at the end that were true
    dir: str

    @property
    def spec(self) -> TrialSpec:
        return TrialSpec(self.mode, self.index, self.seed, self.stage, self.kind)


@dataclass
class Config:
    """What a study run needs; the defaults are the paper's study."""

    out: Path
    trials: int = 25
    modes: tuple[str, ...] = MODES
    seed: int = 1
    delay: int = 2
    speed: float | None = None  # sim seconds per wall second (None: as fast as the machine allows)
    period: float = 0.5  # tick period, sim seconds: 10 control steps per tick as in the one-process runner
    video: bool = True
    kinds: Mapping[str, Sequence[str]] = field(default_factory=lambda: dict(STAGE_KINDS))
    cells: Mapping[str, int] | None = None  # explicit per-cell counts (overrides ``trials``)
    trial_timeout: float = 900.0  # wall seconds before a trial process is stopped (outcome TIMEOUT)
    mission: Path = KEYDOOR


# ---------------------------------------------------------------- the trial plan


def cell_counts(n: int) -> dict[str, int]:
    """Trials per cell for ``n`` trials per mode: the paper's 10 : 5 : 5 : 5 proportions."""
    if n < 1:
        raise ValueError(f"--trials must be at least 1, got {n}")
    normal = max(1, round(n * 10 / 25))
    rest = n - normal
    out = {"normal": normal}
    for i, stage in enumerate(("key", "door", "prize")):
        out[stage] = rest // 3 + (1 if i < rest % 3 else 0)
    return out


def plan_trials(counts: Mapping[str, int], seed: int = 1, modes: Sequence[str] = MODES,
                kinds: Mapping[str, Sequence[str]] = STAGE_KINDS) -> list[TrialSpec]:
    """The trials in run order: index by index, each index in every mode (a paired design).

    Index i has scene seed ``seed + i``; the cells come in order normal, key, door, prize;
    a stage's kinds are a seeded shuffle of its list, reshuffled each time it is used up.
    """
    for m in modes:
        if m not in MODES:
            raise ValueError(f"unknown mode {m!r}: {', '.join(MODES)}")
    per_index: list[tuple[str, str]] = []
    for cell in CELLS:
        n = counts.get(cell, 0)
        if cell == "normal":
            per_index += [("normal", "")] * n
            continue
        pool = list(kinds.get(cell, ()))
        if n and not pool:
            raise ValueError(f"no disturbance kinds for the {cell} stage")
        rng = random.Random(f"{seed}:{cell}")
        drawn: list[str] = []
        while len(drawn) < n:
            batch = pool[:]
            rng.shuffle(batch)
            drawn += batch
        per_index += [(cell, k) for k in drawn[:n]]
    return [TrialSpec(m, i, seed + i, cell, kind) for i, (cell, kind) in enumerate(per_index) for m in modes]


def parse_kinds(text: str) -> dict[str, tuple[str, ...]]:
    """``key=move-key,move-door;door=knock-key`` → per-stage kinds (stages not named keep theirs)."""
    out = dict(STAGE_KINDS)
    for part in filter(None, (p.strip() for p in text.split(";"))):
        stage, _, ks = part.partition("=")
        stage = stage.strip()
        if stage not in STAGE_KINDS:
            raise ValueError(f"--kinds: unknown stage {stage!r} (key, door, prize)")
        names = tuple(k.strip() for k in ks.split(",") if k.strip())
        bad = [k for k in names if k not in ALL_KINDS]
        if bad or not names:
            raise ValueError(f"--kinds: {stage}: give some of {', '.join(ALL_KINDS)}"
                             + (f" (not {', '.join(bad)})" if bad else ""))
        out[stage] = names
    return out


# ---------------------------------------------------------------- statistics and the table


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval for k successes out of n (95 % by default); (0, 1) when n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def _counts(rows: Iterable[Row]) -> dict[str, dict[str, tuple[int, int]]]:
    out: dict[str, dict[str, list[int]]] = {}
    for r in rows:
        c = out.setdefault(r.mode, {}).setdefault(r.stage, [0, 0])
        c[0 if r.outcome == "SUCCESS" else 1] += 1
    return {m: {cell: (v[0], v[1]) for cell, v in d.items()} for m, d in out.items()}


def render_table(rows: Sequence[Row], with_paper: bool = False) -> str:
    """Table 3's layout per mode (Status × Normal / disturbances in Task^Key, ^Door, ^Prize), then
    success rates with Wilson 95 % intervals. ``with_paper`` puts the paper's counts beside ours."""
    counts = _counts(rows)
    modes = [m for m in MODES if m in counts]
    lines: list[str] = []
    head = "| Status | Normal | Human disturbances in Task^Key | Task^Door | Task^Prize |"
    for m in modes:
        lines += [f"**{MODE_TITLE[m]}**", "", head, "|---|---:|---:|---:|---:|"]
        for i, label in enumerate(("Success", "Failure")):
            cells = []
            for cell in CELLS:
                ours = counts[m].get(cell, (0, 0))[i]
                cells.append(f"{ours} ({PAPER[m][cell][i]})" if with_paper else str(ours))
            lines.append(f"| **{label}** | " + " | ".join(cells) + " |")
        lines.append("")
    if with_paper:
        lines += ["Each cell: this reproduction (the paper's Table 3 in parentheses).", ""]
    lines += ["Success rates with Wilson 95 % confidence intervals:", "",
              "| mode | Normal | Task^Key | Task^Door | Task^Prize | all disturbed | all |", "|---|---|---|---|---|---|---|"]
    for m in modes:
        out = []
        groups = [[c] for c in CELLS] + [["key", "door", "prize"], list(CELLS)]
        for g in groups:
            k = sum(counts[m].get(c, (0, 0))[0] for c in g)
            n = sum(sum(counts[m].get(c, (0, 0))) for c in g)
            lo, hi = wilson(k, n)
            out.append(f"{k}/{n} [{lo:.2f}, {hi:.2f}]" if n else "–")
        lines.append(f"| {m} | " + " | ".join(out) + " |")
    n_trials = {m: sum(sum(v) for v in counts[m].values()) for m in modes}
    lines += ["", "Trials: " + ", ".join(f"{m} {n_trials[m]}" for m in modes)
              + ". A TIMEOUT or ERROR outcome counts as a failure."]
    return "\n".join(lines) + "\n"


def render_failures(rows: Sequence[Row]) -> str:
    """Every disturbed or failed trial, with its reason (for a BT success: how it recovered)."""
    lines = ["| mode | trial | seed | disturbance | outcome | ticks | Ψ^KD | reason |", "|---|---:|---:|---|---|---:|---|---|"]
    for r in sorted(rows, key=lambda r: (MODES.index(r.mode) if r.mode in MODES else 9, r.index)):
        if r.outcome == "SUCCESS" and not r.kind and not r.reason.startswith("recovered"):
            continue
        dist = f"{r.stage}:{r.kind}" if r.kind else "none"
        sat = {True: "✓", False: "✗", None: "–"}[r.trace_satisfies]
        lines.append(f"| {r.mode} | {r.index} | {r.seed} | {dist} | {r.outcome} | {r.ticks} | {sat} | "
                     f"{r.reason.replace('|', '/')} |")
    return "\n".join(lines) + "\n" if len(lines) > 2 else ""


def render_report(rows: Sequence[Row]) -> str:
    """table.md: the table, then the failures (and BT recoveries) with their reasons."""
    text = render_table(rows)
    fails = render_failures(rows)
    if fails:
        text += "\nEvery disturbed or failed trial (Ψ^KD: whether its trace satisfies the formula):\n\n" + fails
    return text


# ---------------------------------------------------------------- results.csv


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def write_csv(rows: Iterable[Row], path: Path) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_fmt(getattr(r, c)) for c in COLUMNS])
    tmp.replace(path)


def read_csv(path: Path) -> list[Row]:
    """Rows of a results.csv; ValueError when it is not one of this study."""
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or tuple(reader.fieldnames) != COLUMNS:
            raise ValueError(f"{path} is not a results.csv of the key-door study (columns {reader.fieldnames})")
        rows = []
        for d in reader:
            def opt(x: str, t):
                return None if x == "" else t(x)
            rows.append(Row(
                mode=d["mode"], index=int(d["index"]), seed=int(d["seed"]), stage=d["stage"], kind=d["kind"],
                outcome=d["outcome"], ticks=int(d["ticks"]), wall_s=float(d["wall_s"]),
                trace_satisfies=opt(d["trace_satisfies"], lambda x: x == "true"), fired_at=opt(d["fired_at"], int),
                steps_per_tick=opt(d["steps_per_tick"], float), reason=d["reason"], ground_truth=d["ground_truth"],
                dir=d["dir"]))
        return rows


# ---------------------------------------------------------------- failure reasons


def _task_reason(task, s: Mapping[str, bool], fresh: bool) -> str:
    """The conditions of ``task`` false in state ``s`` (``fresh``: the attempt's first tick)."""
    from bt_engine.compiler import compile_condition
    from bt_engine.printer import to_infix

    out = []
    if not compile_condition(task.global_action)(s):
        out.append(f"{to_infix(task.global_action)} false")
    if fresh and not compile_condition(task.precondition)(s):
        out.append(f"precondition {to_infix(task.precondition)} false")
    if not compile_condition(task.task_constraint)(s) and not compile_condition(task.postcondition)(s):
        out.append(f"constraint {to_infix(task.task_constraint)} false")
    return ", ".join(out) or "T_TaskMax or a planner failure"


def explain_bt(steps: Sequence[Mapping[str, bool]], mission, statuses: Sequence[Mapping] = (),
               outcome: str | None = None) -> tuple[str, list[str]]:
    """(a one-line reason, the events) for a BT trial, by replaying its trace through the tree.

    Each δF reset ("retry") or final failure names its task, the tick (1-based, as in
    ``bt/status`` and ``fired_at``) and the conditions false there; NoErr false is annotated
    with the planner's error seen in ``bt/status`` around that tick.
    """
    from bt_engine import Status, compile_mission
    from bt_engine.printer import to_infix

    tree = compile_mission(mission)
    finals = [n for n in tree.nodes if n.kind == "finally"]
    task_of = {f.id: next(n for n in f.walk() if n.kind == "task") for f in finals}
    errors_at: dict[int, str] = {}
    for st in statuses:
        errs = "; ".join(f"{p.get('error')}" for _a, p in sorted((st.get("planners") or {}).items())
                         if isinstance(p, dict) and p.get("error"))
        if errs:
            errors_at.setdefault(int(st.get("tick", 0)), errs)
    found: list[tuple[int, str, str, str]] = []  # (tick, task, retry|failed, why)
    succeeded: dict[str, int] = {}
    fresh = {f.id: True for f in finals}
    for t, s in enumerate(steps, 1):
        before = {f.id: (f.resets, f.status, f.done) for f in finals}
        tree.tick(s)
        for f in finals:
            name = task_of[f.id].name
            resets, status, done = before[f.id]
            if f.done and not done:
                succeeded.setdefault(name, t)
            failed_now = f.resets > resets or (f.status is Status.FAILURE and status is not Status.FAILURE)
            if failed_now:
                why = _task_reason(task_of[f.id].task, s, fresh[f.id])
                if "NoErr false" in why:
                    err = next((errors_at[k] for k in range(t + 1, t - 6, -1) if k in errors_at), "")
                    if err:
                        why += f" (planner: {err})"
                found.append((t, name, "retry" if f.resets > resets else "failed", why))
            fresh[f.id] = failed_now or f.status is Status.IDLE
        if tree.done:
            break
    events = [f"tick {t}: {name} {what}: {why}" for t, name, what, why in found]
    final = tree.status.value
    timed_out = len(steps) >= mission.time_limit
    if outcome and final != outcome and not (outcome == "FAILURE" and timed_out):
        events.append(f"replay ends {final}, the ticker {outcome} (a planner failure the trace does not show)")
    if outcome == "SUCCESS":
        return ("recovered: " + "; ".join(events)) if events else "", events
    if timed_out:
        return f"time limit ({mission.time_limit} ticks)", events
    failed = [x for x in found if x[2] == "failed"]
    if not failed:
        return (events[-1] if events else f"no task failed in the replay (outcome {outcome})"), events
    task = failed[-1][1]
    mine = [(t, name, what, why) for t, name, what, why in found if name == task]
    parts = [f"{name} {what} at tick {t}: {why}" for t, name, what, why in mine]
    posts = {f.name: to_infix(f.task.postcondition) for f in task_of.values()}
    for n, t in succeeded.items():  # an earlier task's achievement undone: its F has succeeded for good
        if n != task and any(f"{posts[n]} false" in why for *_x, why in mine):
            parts.append(f"{posts[n]} is {n}'s postcondition: {n} had succeeded at tick {t} and its F is not re-run")
    return "; ".join(parts), events


def explain_baseline(summary: Mapping, final_state: Mapping[str, bool] | None = None) -> str:
    """What each skill of the if-else chain did, and which postconditions are false at the end."""
    parts = []
    for st in summary.get("steps", []):
        how = st.get("how") or "running"
        if how == "postcondition":
            parts.append(f"{st['skill']} done")
        else:
            parts.append(f"{st['skill']} {how}" + (f" ({st['error']})" if st.get("error") else "")
                         + f" at tick {st.get('ended')}")
    if final_state is not None:
        false = [p for p in ("KeyStacked", "KeyDoorPassive", "PrizePassive") if not final_state.get(p, False)]
        if false and summary.get("outcome") != "SUCCESS":
            parts.append("at the end " + ", ".join(false) + " false; no retry")
    return "; ".join(parts)


# ---------------------------------------------------------------- the stack


class StudyStack:
    """Router, sim, perception and planner (services/launch.py Stack) and one Zenoh session."""

    SERVICES = ("router", "sim", "perception", "planner")

    def __init__(self, logdir: Path, seed: int, speed: float | None, log: Callable[[str], None]) -> None:
        self.logdir, self.seed, self.speed, self.log = logdir, seed, speed, log
        self.stack = None
        self.session = None
        self.starts = 0

    def start(self) -> None:
        import zenoh

        from services.common import make_config
        from services.keys import Keys
        from services.launch import Stack

        self.close()
        self.starts += 1
        st = Stack(self.logdir / f"stack{self.starts}")
        self.stack = st
        t0 = time.monotonic()
        st.start("router", "router")
        if not st.wait_log("router", "up:", 30):
            raise RuntimeError("the router did not come up:\n" + st.log("router")[-2000:])
        st.start("sim", "sim", "--seed", str(self.seed), "--speed", "max" if self.speed is None else f"{self.speed:g}")
        st.start("perception", "perception")
        st.start("planner", "planner", "--instance", "study")
        for label, text, timeout in (("sim", "steps/s", 300), ("perception", "perception up", 120),
                                     ("planner", "serving", 180)):
            if not st.wait_log(label, text, timeout):
                raise RuntimeError(f"the {label} service did not come up:\n" + st.log(label)[-3000:])
        self.keys = Keys(st.ns)
        self.session = zenoh.open(make_config("client", [st.endpoint]))
        self.status_sub = self.session.declare_subscriber(self.keys.bt_status, zenoh.handlers.FifoChannel(1024))
        self.state_sub = self.session.declare_subscriber(self.keys.sim_state, zenoh.handlers.RingChannel(4))
        self.props_sub = self.session.declare_subscriber(self.keys.props("perception"), zenoh.handlers.RingChannel(8))
        self.log(f"stack up in {time.monotonic() - t0:.0f} s (router {st.endpoint}, namespace {st.ns})")

    def healthy(self) -> bool:
        return self.stack is not None and all(self.stack.alive(s) for s in self.SERVICES)

    def ensure(self) -> None:
        """Start the stack, or start it again when one of its services has died."""
        if self.stack is not None and not self.healthy():
            dead = [s for s in self.SERVICES if not self.stack.alive(s)]
            self.log(f"restarting the stack: {', '.join(dead)} died (logs in {self.stack.logdir})")
        if not self.healthy():
            self.start()

    def control(self, timeout: float = 30.0, **req) -> dict:
        """One ``<ns>/sim/control`` request; the sim's reply (``ok`` false when nobody answered)."""
        from services.keys import BadMessage, decode, encode

        payload = encode("control", **req)
        for reply in self.session.get(self.keys.sim_control, payload=payload, timeout=timeout):
            try:
                return decode("control_reply", reply.ok.payload)
            except (BadMessage, AttributeError) as exc:
                return {"ok": False, "msg": f"bad reply: {exc}"}
        return {"ok": False, "msg": "no reply from the sim"}

    def latest_state(self) -> dict | None:
        from services.keys import BadMessage, decode

        last = None
        while (s := self.state_sub.try_recv()) is not None:
            try:
                last = decode("state", s.payload)
            except BadMessage:
                pass
        return last

    def reset(self, seed: int, timeout: float = 60.0) -> None:
        """Reset the scene and wait until perception has used a frame of it."""
        from services.keys import BadMessage, decode

        rep = self.control(op="reset", seed=seed)
        if not rep.get("ok"):
            raise RuntimeError(f"sim reset failed: {rep.get('msg')}")
        self.latest_state()  # drop frames from before the reset
        end = time.monotonic() + timeout
        first = None
        while time.monotonic() < end:
            st = self.latest_state()
            if st is not None and first is None:
                first = st["t"]  # sim time of a frame of the new scene
            if first is not None:
                while (p := self.props_sub.try_recv()) is not None:
                    try:
                        msg = decode("props", p.payload)
                    except BadMessage:
                        continue
                    if msg.get("valid_at") is not None and msg["valid_at"] >= first:
                        return
            time.sleep(0.05)
        self.log(f"warning: perception has not seen the reset scene (seed {seed}) within {timeout:.0f} s")

    def drain_status(self) -> None:
        while self.status_sub.try_recv() is not None:
            pass

    def close(self) -> None:
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001 - closing a session whose router is gone
                pass
            self.session = None
        if self.stack is not None:
            self.stack.close()


def _run_one(ss: StudyStack, cfg: Config, spec: TrialSpec, trialdir: Path, video: bool) -> Row:
    """Reset, run the mode's process, disturb when due, wait for its end; the results row."""
    from bt_engine import load_mission
    from sim.keydoor.disturb import parse_disturbance

    m = load_mission(cfg.mission)
    if trialdir.exists():
        shutil.rmtree(trialdir)  # a trial interrupted before its row was written
    trialdir.mkdir(parents=True)
    ss.ensure()
    ss.reset(spec.seed)
    dist = parse_disturbance(spec.disturbance, seed=spec.seed, delay=cfg.delay) if spec.disturbance else None
    ss.drain_status()
    ss.latest_state()
    module = "ticker" if spec.mode == "bt" else "baseline"
    cmd = [sys.executable, "-m", f"services.{module}", str(cfg.mission), "--out", str(trialdir),
           "--period", str(cfg.period)]
    if video:
        cmd.append("--video")
    logf = (trialdir / f"{module}.log").open("wb")
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=ss.stack.env, stdout=logf, stderr=subprocess.STDOUT)
    logf.close()
    try:
        return _watch(ss, cfg, spec, trialdir, proc, t0, module, dist, m)
    finally:
        if proc.poll() is None:  # an exception on the way: do not leave the process behind
            proc.kill()
            proc.wait()


def _watch(ss: StudyStack, cfg: Config, spec: TrialSpec, trialdir: Path, proc: subprocess.Popen, t0: float,
           module: str, dist, m) -> Row:
    """Follow one running trial to its end: disturb when due, then read its files into a Row."""
    from bt_engine import holds
    from bt_engine.traceio import read_trace
    from services.keys import BadMessage, decode

    events: list[str] = []
    first_step = last_step = None
    final_truth: dict[str, bool] = {}
    last_tick = 0
    timed_out = False
    with (trialdir / "status.jsonl").open("w", encoding="utf-8") as status_log:
        statuses: list[dict] = []
        while True:
            ended = proc.poll() is not None
            while (s := ss.status_sub.try_recv()) is not None:
                try:
                    msg = decode("status", s.payload)
                except BadMessage:
                    continue
                rec = {"tick": msg["tick"], "status": msg["status"], "running": msg["running"], "stale": msg["stale"],
                       "planners": {a: {"state": p.get("state"), "error": p.get("error", "")}
                                    for a, p in (msg.get("planners") or {}).items() if isinstance(p, dict)}}
                statuses.append(rec)
                status_log.write(json.dumps(rec, separators=(",", ":")) + "\n")
                last_tick = msg["tick"]
                if dist is not None and dist.due(msg["tick"], set(msg["running"])):
                    dist.fired_at = msg["tick"]
                    rep = ss.control(op="disturb", kind=dist.kind, seed=spec.seed)
                    text = str(rep.get("msg", ""))
                    head, sep, rest = text.partition(": ")  # the sim says "tick <its step>: what it did"
                    if sep and head.startswith("tick "):
                        text = f"(sim step {head[5:]}) {rest}"
                    events.append(f"tick {msg['tick']}: {text}" if rep.get("ok")
                                  else f"tick {msg['tick']}: disturbance refused: {text}")
            st = ss.latest_state()
            if st is not None:
                if first_step is None:
                    first_step = st["step"]
                last_step = st["step"]
                final_truth = st["predicates"]
            if ended:
                break
            if time.monotonic() - t0 > cfg.trial_timeout:
                timed_out = True
                proc.terminate()
                try:
                    proc.wait(20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                break
            time.sleep(0.05)
    wall = time.monotonic() - t0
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
    reason, bt_events = _reason(spec, outcome, steps, statuses, summary, m, dist is not None and dist.fired_at is not None)
    events += bt_events
    if timed_out:
        reason = f"stopped after {cfg.trial_timeout:.0f} s wall; " + reason
    elif outcome == "ERROR":
        reason = f"{module} exited {rc} without a result; " + reason
    (trialdir / "events.txt").write_text("\n".join(events) + ("\n" if events else ""), encoding="utf-8")
    spt = (last_step - first_step) / last_tick if first_step is not None and last_step is not None and last_tick else None
    return Row(spec.mode, spec.index, spec.seed, spec.stage, spec.kind, outcome, int(summary.get("ticks", last_tick)),
               round(wall, 1), sat, dist.fired_at if dist else None, round(spt, 2) if spt is not None else None,
               reason, " ".join(sorted(k for k, v in final_truth.items() if v)), str(trialdir.relative_to(cfg.out)))


def _reason(spec: TrialSpec, outcome: str, steps: Sequence[Mapping[str, bool]], statuses: Sequence[Mapping],
            summary: Mapping, m, fired: bool) -> tuple[str, list[str]]:
    """The results row's reason and the BT's replay events for one finished trial."""
    events: list[str] = []
    if spec.mode == "bt":
        if steps:
            reason, events = explain_bt(steps, m, statuses, outcome)
        else:
            reason = "no trace"
        if outcome == "SUCCESS" and spec.kind and not reason:
            reason = "no task condition went false: the running action still reached its postcondition"
    else:
        reason = explain_baseline(summary, steps[-1] if steps else None) if summary else "no summary"
    if spec.kind and not fired:
        reason = (reason + "; " if reason else "") + f"the {spec.stage} stage never ran: no disturbance"
    return reason, events


def reexplain(out: Path, rows: Sequence[Row], mission: Path = KEYDOOR) -> list[Row]:
    """The rows with their reasons computed again from the trial directories (``--table-only``):
    a study run by an older version gets today's explanations. TIMEOUT/ERROR rows are kept."""
    from bt_engine import load_mission
    from bt_engine.traceio import read_trace

    m = load_mission(mission)
    new = []
    for r in rows:
        d = Path(out) / r.dir
        if r.outcome not in ("SUCCESS", "FAILURE") or not (d / "summary.json").exists():
            new.append(r)
            continue
        summary = json.loads((d / "summary.json").read_text())
        try:
            steps = read_trace((d / "trace.jsonl").open(encoding="utf-8"), str(d / "trace.jsonl"))
        except Exception:  # noqa: BLE001 - a missing or cut trace: keep the row's reason
            new.append(r)
            continue
        statuses = [json.loads(x) for x in (d / "status.jsonl").read_text().splitlines() if x.strip()] \
            if (d / "status.jsonl").exists() else []
        reason, events = _reason(r.spec, r.outcome, steps, statuses, summary, m, r.fired_at is not None)
        old = (d / "events.txt").read_text().splitlines() if (d / "events.txt").exists() else []
        disturb = [x for x in old if "(sim step" in x or "disturbance refused" in x]
        (d / "events.txt").write_text("\n".join(disturb + events) + ("\n" if disturb or events else ""), encoding="utf-8")
        new.append(replace(r, reason=reason))
    return new


# ---------------------------------------------------------------- the study


@dataclass
class Result:
    rows: list[Row]
    ran: int
    wall: float


def run(cfg: Config, specs: Sequence[TrialSpec] | None = None, progress=None,
        log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True)) -> Result:
    """Run every trial of ``specs`` (default: the plan of ``cfg``) whose row is not in
    OUT/results.csv yet; write results.csv after each trial and table.md at the end."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if specs is None:
        specs = plan_trials(cfg.cells or cell_counts(cfg.trials), cfg.seed, cfg.modes, cfg.kinds)
    csv_path = out / "results.csv"
    rows: dict[tuple[str, int], Row] = {}
    if csv_path.exists():
        for r in read_csv(csv_path):
            rows[(r.mode, r.index)] = r
    wanted = {(s.mode, s.index): s for s in specs}
    for key, r in rows.items():
        if key in wanted and r.spec != wanted[key]:
            raise ValueError(f"{csv_path} holds trial {r.spec.name}, this study plans {wanted[key].name} there: "
                             "another --seed, --kinds or --trials; use another --out")
    todo = [s for s in specs if (s.mode, s.index) not in rows]
    videos = out / "videos"
    t0 = time.monotonic()
    if todo:
        log(f"keydoor study: {len(todo)} trial(s) to run, {len(specs) - len(todo)} already in {csv_path}")
        ss = StudyStack(out / "logs", cfg.seed, cfg.speed, log)
        try:
            for spec in todo:
                cell_video = videos / f"{spec.mode}-{spec.stage}.mp4"
                want_video = cfg.video and not cell_video.exists()
                trialdir = out / "trials" / spec.name
                row = _run_one(ss, cfg, spec, trialdir, want_video)
                if want_video and (trialdir / "video.mp4").exists():
                    videos.mkdir(exist_ok=True)
                    shutil.move(str(trialdir / "video.mp4"), cell_video)
                rows[(spec.mode, spec.index)] = row
                write_csv(sorted(rows.values(), key=lambda r: (r.index, r.mode)), csv_path)
                if progress:
                    progress(row)
        finally:
            ss.close()
    ordered = sorted(rows.values(), key=lambda r: (r.index, r.mode))
    write_csv(ordered, csv_path)
    (out / "table.md").write_text(render_report([r for r in ordered if (r.mode, r.index) in wanted]), encoding="utf-8")
    return Result([r for r in ordered if (r.mode, r.index) in wanted], len(todo), time.monotonic() - t0)

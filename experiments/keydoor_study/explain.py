"""Failure reasons: a tree trial's trace replayed through a fresh compile of the mission, a
baseline trial's skills, when the unstacking was seen, whether a disturbance missed its moment;
a finished study's reasons computed again (:func:`reexplain`)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from sim.keydoor.disturb import STAGES

from .plan import KEYDOOR, TREE_MODES, TrialSpec
from .results import Row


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
               outcome: str | None = None, construction: str = "sound") -> tuple[str, list[str]]:
    """(a one-line reason, the events) for a tree trial, by replaying its trace through the
    tree of ``construction``.

    Each δF reset ("retry"), recover re-opening ("re-opened") or final failure names its
    task, the tick (1-based, as in ``bt/status`` and ``fired_at``) and the conditions false
    there; NoErr false is annotated with the planner's error seen in ``bt/status`` around
    that tick.
    """
    from bt_engine import compile_mission

    tree = compile_mission(mission, construction)
    finals = [n for n in tree.nodes if n.kind == "finally"]
    task_of = {f.id: next(n for n in f.walk() if n.kind == "task") for f in finals}
    found, succeeded, reopened_at = _replay(tree, finals, task_of, steps, _planner_errors(statuses))
    events_out = [f"tick {t}: {name} {what}: {why}" for t, name, what, why in found]
    final = tree.status.value
    timed_out = len(steps) >= mission.time_limit
    if outcome and final != outcome and not (outcome == "FAILURE" and timed_out):
        events_out.append(f"replay ends {final}, the ticker {outcome} (a planner failure the trace does not show)")
    if outcome == "SUCCESS":
        return ("recovered: " + "; ".join(events_out)) if events_out else "", events_out
    if timed_out:
        return f"time limit ({mission.time_limit} ticks)", events_out
    failed = [x for x in found if x[2] == "failed"]
    if not failed:
        return (events_out[-1] if events_out else f"no task failed in the replay (outcome {outcome})"), events_out
    task = failed[-1][1]
    mine = [(t, name, what, why) for t, name, what, why in found if name == task]
    parts = [f"{name} {what} at tick {t}: {why}" for t, name, what, why in mine]
    parts += _undone(task, mine, task_of, succeeded, reopened_at, recovers=tree.recovery is not None)
    return "; ".join(parts), events_out


def _planner_errors(statuses: Sequence[Mapping]) -> dict[int, str]:
    """tick → the planners' errors of the first ``bt/status`` of that tick that has any."""
    errors_at: dict[int, str] = {}
    for st in statuses:
        errs = "; ".join(f"{p.get('error')}" for _a, p in sorted((st.get("planners") or {}).items())
                         if isinstance(p, dict) and p.get("error"))
        if errs:
            errors_at.setdefault(int(st.get("tick", 0)), errs)
    return errors_at


def _replay(tree, finals, task_of, steps: Sequence[Mapping[str, bool]], errors_at: Mapping[int, str]):
    """Tick ``tree`` through ``steps``: (found: (tick, task, retry|re-opened|failed, why), the tick
    each task succeeded at, the ticks each task was re-opened at)."""
    from bt_engine import Status

    found: list[tuple[int, str, str, str]] = []  # (tick, task, retry|re-opened|failed, why)
    succeeded: dict[str, int] = {}
    reopened_at: dict[str, list[int]] = {}
    fresh = {f.id: True for f in finals}
    seen = 0
    for t, s in enumerate(steps, 1):
        before = {f.id: (f.resets, f.status, f.done) for f in finals}
        tree.tick(s)
        reopened: set[str] = set()
        events = tree.recovery.events if tree.recovery is not None else []
        for e in events[seen:]:
            reopened |= set(e.reopened)
            for p in e.providers:
                reopened_at.setdefault(p, []).append(t)
                found.append((t, p, "re-opened", f"for {', '.join(e.failed)}, which failed for want of "
                              f"{', '.join(e.conditions)}"))
        seen = len(events)
        for f in finals:
            name = task_of[f.id].name
            resets, status, done = before[f.id]
            if f.done and not done:
                succeeded.setdefault(name, t)
            failed_now = f.resets > resets or (f.status is Status.FAILURE and status is not Status.FAILURE)
            if failed_now and f.id not in reopened:
                why = _task_reason(task_of[f.id].task, s, fresh[f.id])
                if "NoErr false" in why:
                    err = next((errors_at[k] for k in range(t + 1, t - 6, -1) if k in errors_at), "")
                    if err:
                        why += f" (planner: {err})"
                found.append((t, name, "retry" if f.resets > resets else "failed", why))
            fresh[f.id] = failed_now or f.status is Status.IDLE
        if tree.done:
            break
    return found, succeeded, reopened_at


def _undone(task: str, mine, task_of, succeeded: Mapping[str, int], reopened_at: Mapping[str, list[int]],
            recovers: bool) -> list[str]:
    """For each earlier task whose postcondition was false at ``task``'s failures (``mine``): it
    had succeeded, and whether it was re-opened."""
    from bt_engine.printer import to_infix

    parts = []
    posts = {f.name: to_infix(f.task.postcondition) for f in task_of.values()}
    for n, t in succeeded.items():  # an earlier task's achievement undone: its F has succeeded for good
        if n == task or not any(f"{posts[n]} false" in why for *_x, why in mine):
            continue
        if not recovers:
            parts.append(f"{posts[n]} is {n}'s postcondition: {n} had succeeded at tick {t} and its F is not re-run")
        elif n in reopened_at:
            parts.append(f"{posts[n]} is {n}'s postcondition: {n} had succeeded at tick {t}, was re-opened at tick(s) "
                         f"{', '.join(map(str, reopened_at[n]))} and did not make it true again")
        else:
            parts.append(f"{posts[n]} is {n}'s postcondition: {n} had succeeded at tick {t} and was not re-opened "
                         f"(its θ spent, or it could not start: NoErr or its precondition false)")
    return parts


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


def _reason(spec: TrialSpec, outcome: str, steps: Sequence[Mapping[str, bool]], statuses: Sequence[Mapping],
            summary: Mapping, m, fired: int | None) -> tuple[str, list[str]]:
    """The results row's reason and the tree's replay events for one finished trial."""
    events: list[str] = []
    if spec.mode in TREE_MODES:
        if steps:
            reason, events = explain_bt(steps, m, statuses, outcome, construction=spec.mode)
        else:
            reason = "no trace"
        if outcome == "SUCCESS" and spec.kind and not reason:
            reason = "no task condition went false: the running action still reached its postcondition"
    else:
        reason = explain_baseline(summary, steps[-1] if steps else None) if summary else "no summary"
    if spec.stage == "door" and spec.kind in UNSTACKING and fired is not None:
        reason = (reason + "; " if reason else "") + unstacking_seen(steps, fired)
    if spec.kind and fired is None:
        reason = (reason + "; " if reason else "") + _never_fired(spec, statuses)
    return reason, events


def _never_fired(spec: TrialSpec, statuses: Sequence[Mapping]) -> str:
    """Why a trial's disturbance never fired: its stage never ran, or (a snatch) the gripper
    did not hold a block for the drawn number of ticks while it ran."""
    if not any(STAGES.get(spec.stage) in (st.get("running") or ()) for st in statuses):
        return f"the {spec.stage} stage never ran: no disturbance"
    if spec.kind == "snatch" and spec.delay is not None:
        return f"the snatch never fired: the gripper held no block for {spec.delay} ticks while {STAGES[spec.stage]} ran"
    return "the disturbance never fired"


UNSTACKING = ("knock-key", "snatch", "move-key", "move-door")  # door-stage kinds that take the key off the door


def unstacking_seen(steps: Sequence[Mapping[str, bool]], fired: int) -> str:
    """When the mission first saw KeyStacked false after a door-stage disturbance fired at
    tick ``fired`` (ticks 1-based, ``steps[i]`` is tick i + 1), and what it saw then: whether
    ψKey's constraint VisibleKeyDoor (both blocks in the active region) still held, i.e.
    whether re-stacking the key could start."""
    for i in range(max(fired - 1, 0), len(steps)):
        s = steps[i]
        if not s.get("KeyStacked", True):
            seen = ", ".join(f"{p} {str(bool(s.get(p))).lower()}" for p in ("VisibleKeyDoor", "KeyDoorPassive"))
            return f"KeyStacked seen false at tick {i + 1}, {i + 1 - fired} ticks after the disturbance ({seen})"
    return "KeyStacked never seen false after the disturbance"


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
        reason, events = _reason(r.spec, r.outcome, steps, statuses, summary, m, r.fired_at)
        old = (d / "events.txt").read_text().splitlines() if (d / "events.txt").exists() else []
        disturb = [x for x in old if "(sim step" in x or "disturbance refused" in x]
        (d / "events.txt").write_text("\n".join(disturb + events) + ("\n" if disturb or events else ""), encoding="utf-8")
        new.append(replace(r, reason=reason, reopens=len(summary.get("recoveries") or ())))
    return new


def missed_moment(r: Row) -> bool:
    """Did the disturbance of this trial miss the stage's action (after it, nothing to snatch, refused, never)?"""
    if not r.kind:
        return False
    e = r.effect
    return r.fired_at is None or "had ended" in e or "nothing in the gripper" in e or e.startswith("refused")

"""The key-door robot benchmark: how often the Fetch does its job, and how fast the sim runs.

    python -m bench keydoor [--quick] [--n 200] [--perturbed 100] [--skills 200] [--moves 50]
                            [--jobs 2] [--out runs/bench-keydoor]

In one process per worker (the simulator, perception, skills, and the tree or the if-else
baseline; experiments/keydoor_trial.py), on scenes the skills were not tuned on:

- **undisturbed**: BT and baseline on seeds 1…N, nominal scenes; then on ``--perturbed``
  perturbed scenes (sim/keydoor/perturb.py: friction and mass ±30 %, sizes ±2 mm, base
  5 mm / 3°, head 3°), perturbation seeds 1…P with scene seeds 10001…;
- **moves during the key task** (``key:move-key``, ``key:move-door``): BT and baseline,
  ``--moves`` seeds each (20001…);
- **each skill alone** on ``--skills`` scenes set up for it (half nominal, half perturbed),
  planned from perception, executed by the arm driver, judged by ground truth;
- **speed**: control steps/s without and with the head camera at the perception rate,
  render and perception ms/frame.

Every success rate comes with its N and a Wilson 95 % interval; every successful BT trace is
checked against Ψ^KD. Results are kept per trial in ``OUT/results.jsonl`` (an interrupted run
continues where it stopped). Prints the tables; a full run writes the Markdown section to
``docs/keydoor-bench.md``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shlex
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.stats import wilson

from . import REPO, machine_info

DOC = REPO / "docs" / "keydoor-bench.md"


def rate(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"{k}/{n} = {100 * k / n:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]" if n else "—"


@dataclass(frozen=True, slots=True)
class Job:
    """One trial or one skill run."""

    group: str  # undisturbed | perturbed | moves | skill
    mode: str  # bt | baseline | the skill's name
    seed: int
    perturb: int | None = None
    disturb: str | None = None

    @property
    def key(self) -> str:
        return f"{self.group}/{self.mode}/{self.seed}/{self.perturb}/{self.disturb}"


def jobs(n: int, perturbed: int, moves: int, skills: int) -> list[Job]:
    """Every run, interleaved across the cells: a run stopped early still has every cell."""
    cells: list[list[Job]] = []
    for mode in ("bt", "baseline"):
        cells.append([Job("undisturbed", mode, s) for s in range(1, n + 1)])
        cells.append([Job("perturbed", mode, 10000 + p, p) for p in range(1, perturbed + 1)])
        for kind in ("move-key", "move-door"):
            cells.append([Job("moves", mode, 20000 + s, None, f"key:{kind}") for s in range(1, moves + 1)])
    for skill in ("StackKey", "MoveKeyDoorPassive", "MovePrizePassive"):
        cells.append([Job("skill", skill, 30000 + s, s if s % 2 else None) for s in range(1, skills + 1)])
    longest = max(len(c) for c in cells)
    return [c[i] for i in range(longest) for c in cells if i < len(c)]


def skill_alone(env, job: Job) -> dict:
    """One skill on a scene set up for it; success by ground truth."""
    from perception.keydoor import detect
    from planners.fetch.motion import ArmKinematics
    from planners.fetch.planner import ArmDriver
    from planners.fetch.skills import SkillError, plan_skill
    from sim.keydoor import env as kd
    from sim.keydoor.layout import PASSIVE
    from sim.keydoor.perturb import Perturbation

    u = env.unwrapped
    u.perturb(Perturbation.draw(job.perturb) if job.perturb else Perturbation())
    env.reset(seed=job.seed)
    rng = np.random.default_rng(job.seed)
    p = u.block_poses()
    on_door = 2 * u.half["door"][2] + u.half["key"][2] + 0.001
    if job.mode != "StackKey":  # the key on the door, up to 8 mm off centre, as StackKey leaves it
        off = rng.uniform(-0.008, 0.008, 2)
        u.set_block("key", float(p["door"][0] + off[0]), float(p["door"][1] + off[1]), float(rng.uniform(-0.4, 0.4)),
                    z=on_door)
    if job.mode == "MovePrizePassive":
        cx, cy = PASSIVE.center
        u.set_block("door", cx, cy - 0.06, 0.0)
        u.set_block("key", cx, cy - 0.06, 0.0, z=on_door)

    def steps(n: int, arm=None, g: float = 1.0) -> None:
        for _ in range(n):
            env.step(u.action(kd.ARM_CLEAR if arm is None else arm, g))

    steps(10)
    kin = ArmKinematics(u)
    f = u.capture_head()
    try:
        plan, _t = plan_skill(kin, job.mode, detect(f.rgb, f.depth, f.intrinsic, f.extrinsic), kd.ARM_CLEAR)
    except SkillError as exc:
        return {"ok": False, "why": f"no plan: {exc}"}
    drv = ArmDriver(kin, kd.ARM_CLEAR)
    drv.run(job.mode, plan)
    while drv.busy:
        arm, g = drv.next()
        env.step(u.action(arm, g))
    steps(15)
    ev = {k: bool(v[0]) for k, v in u.evaluate().items()}
    post = {"StackKey": "KeyStacked", "MoveKeyDoorPassive": "KeyDoorPassive", "MovePrizePassive": "PrizePassive"}[job.mode]
    ok = ev[post] and (job.mode == "StackKey" or ev["KeyStacked"])
    why = "" if ok else ("grasp missed" if drv.grasp_failed_by else f"{post}={ev[post]} KeyStacked={ev['KeyStacked']}")
    return {"ok": ok, "why": why}


def _run(env, job: Job, out: Path) -> dict:
    from experiments.keydoor_trial import run_trial
    from sim.keydoor.disturb import parse_disturbance
    from sim.keydoor.perturb import Perturbation

    t0 = time.perf_counter()
    if job.group == "skill":
        res = skill_alone(env, job)
    else:
        dist = parse_disturbance(job.disturb, seed=job.seed) if job.disturb else None
        pert = Perturbation.draw(job.perturb) if job.perturb else None
        keep = out / "trials" / job.key.replace("/", "-")
        s = run_trial(job.mode, job.seed, dist, keep, env=env, perturbation=pert)
        if s.outcome == "SUCCESS" and s.trace_satisfies:
            for f in ("video.mp4",):  # keep the videos of failures only
                (keep / f).unlink(missing_ok=True)
        res = {"ok": s.outcome == "SUCCESS", "satisfies": s.trace_satisfies, "ticks": s.ticks,
               "sim_time": s.sim_time, "why": "; ".join(e for e in s.events if "error" in e)[:300],
               "frames": s.perception_frames}
    res.update(key=job.key, group=job.group, mode=job.mode, seed=job.seed, perturb=job.perturb, disturb=job.disturb,
               wall=round(time.perf_counter() - t0, 2))
    return res


def _worker(todo: list[Job], out: str, q) -> None:
    """One simulator for a share of the jobs; each result onto ``q``."""
    from sim.keydoor.env import make_env

    env = make_env()
    try:
        for job in todo:
            try:
                q.put(_run(env, job, Path(out)))
            except Exception as exc:  # noqa: BLE001 - one broken trial must not end the benchmark
                q.put({"key": job.key, "group": job.group, "mode": job.mode, "ok": False, "error": repr(exc)[:300]})
    finally:
        env.close()
        q.put(None)


def run_jobs(todo: list[Job], out: Path, workers: int) -> Iterator[dict]:
    """Run ``todo`` across ``workers`` simulator processes; results as they come."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    shares = [todo[i::workers] for i in range(workers)]
    procs = [ctx.Process(target=_worker, args=(sh, str(out), q), daemon=True) for sh in shares if sh]
    for p in procs:
        p.start()
    alive = len(procs)
    while alive:
        r = q.get()
        if r is None:
            alive -= 1
        else:
            yield r
    for p in procs:
        p.join()


def speed_rows() -> list[tuple[str, str]]:
    """Control steps/s with and without the camera, render and perception ms/frame."""
    from experiments.keydoor_trial import TICK_STEPS
    from perception.keydoor import detect, propositions_from
    from sim.keydoor import env as kd

    env = kd.make_env()
    env.reset(seed=1)
    u = env.unwrapped
    u.capture_head()
    act = u.action(kd.ARM_CLEAR, 1.0)
    n = 400
    t = time.perf_counter()
    for _ in range(n):
        env.step(act)
    no_cam = n / (time.perf_counter() - t)
    frames, render = [], []
    t = time.perf_counter()
    for i in range(n):
        env.step(act)
        if i % TICK_STEPS == 0:
            r = time.perf_counter()
            frames.append(u.capture_head())
            render.append(time.perf_counter() - r)
    with_cam = n / (time.perf_counter() - t)
    ms = []
    for f in frames:
        t = time.perf_counter()
        propositions_from(detect(f.rgb, f.depth, f.intrinsic, f.extrinsic))
        ms.append((time.perf_counter() - t) * 1000)
    env.close()
    return [("control steps/s, no camera", f"{no_cam:.0f}"),
            (f"control steps/s, head camera every {TICK_STEPS} steps", f"{with_cam:.0f} "
             f"(= {with_cam / 20:.1f} sim s per wall s in one process)"),
            ("head-camera render", f"{1000 * np.median(render):.0f} ms/frame (median)"),
            ("perception", f"{np.median(ms):.1f} ms/frame (median), p95 {np.percentile(ms, 95):.1f} ms")]


def stack_speed(seed: int = 1, free_run: bool = False) -> list[tuple[str, str]]:
    """One undisturbed key-door mission on the stack at ``--speed max`` (router, sim,
    perception, planner, ticker as processes): sim seconds per wall second, steps/s,
    frames/s, perception ms/frame, ticks/s, from summary.json and the health beats."""
    import json as _json
    import tempfile

    import zenoh

    from services.common import make_config
    from services.keys import Keys, decode
    from services.launch import Stack

    tmp = Path(tempfile.mkdtemp(prefix="kd-speed-"))
    st = Stack(tmp)
    beats: dict[str, dict] = {}
    try:
        try:
            st.start_keydoor(seed=seed, speed="max", planner="bench", free_run=free_run)
        except RuntimeError as exc:
            return [("stack at --speed max", str(exc).splitlines()[0])]
        with zenoh.open(make_config("client", [st.endpoint])) as s:
            def on(sample) -> None:
                m = decode("health", sample.payload)
                beats[m["service"]] = m

            sub = s.declare_subscriber(Keys(st.ns).health_all, on)
            time.sleep(3)
            start = {k: dict(v) for k, v in beats.items()}
            out = tmp / "run"
            st.start("ticker", "ticker", str(REPO / "missions" / "keydoor.toml"), "--out", str(out))
            st.procs["ticker"].wait(1800)
            time.sleep(1.5)
            end = {k: dict(v) for k, v in beats.items()}
            sub.undeclare()
        summ = _json.loads((out / "summary.json").read_text())
    finally:
        st.close()
    per0, per1 = start.get("perception"), end.get("perception")
    wall = summ["wall_time"]
    rows = [("stack, undisturbed mission at --speed max" + (" (free-run)" if free_run else " (lock-step)"), f"{summ['outcome']}, {summ['ticks']} ticks, "
             f"{summ['sim_time']:.0f} sim s in {wall:.0f} wall s = **{summ['sim_time'] / wall:.1f} sim s per wall s**"),
            ("ticks/s (wall)", f"{summ['ticks'] / wall:.1f}")]
    steps = summ["sim_time"] * 20 / wall  # 20 control steps per sim second, a frame every 10
    rows.append(("sim control steps/s, head-camera frames/s (wall)", f"{steps:.0f}, {steps / 10:.1f}"))
    if per0 and per1:
        frames = per1["rx"].get("camera", 0) - per0["rx"].get("camera", 0)
        cpu = per1["cpu"] - per0["cpu"]
        rows.append(("perception: frames taken, CPU ms/frame", f"{frames}, {1000 * cpu / max(frames, 1):.1f}"))
    return rows


def tables(results: list[dict]) -> str:
    """The Markdown tables of the results."""
    lines = []
    by = {}
    for r in results:
        by.setdefault((r["group"], r["mode"], r.get("disturb")), []).append(r)

    def cell(group, mode, disturb=None) -> str:
        rs = by.get((group, mode, disturb), [])
        return rate(sum(r["ok"] for r in rs), len(rs))

    lines += ["| scenes | BT | baseline |", "| --- | --- | --- |"]
    lines.append(f"| undisturbed, nominal (seeds 1…) | {cell('undisturbed', 'bt')} | {cell('undisturbed', 'baseline')} |")
    lines.append(f"| undisturbed, perturbed | {cell('perturbed', 'bt')} | {cell('perturbed', 'baseline')} |")
    for kind in ("move-key", "move-door"):
        lines.append(f"| `key:{kind}`: moved ≥ 8 cm, 2 ticks into the key task | {cell('moves', 'bt', f'key:{kind}')} | "
                     f"{cell('moves', 'baseline', f'key:{kind}')} |")
    bt_ok = [r for r in results if r["mode"] == "bt" and r["ok"]]
    sat = sum(bool(r.get("satisfies")) for r in bt_ok)
    lines += ["", f"Successful BT traces that satisfy Ψ^KD: {sat} of {len(bt_ok)}.", ""]
    lines += ["| skill alone | success |", "| --- | --- |"]
    for skill in ("StackKey", "MoveKeyDoorPassive", "MovePrizePassive"):
        lines.append(f"| {skill} | {cell('skill', skill)} |")
    fails = [r for r in results if not r["ok"]]
    if fails:
        lines += ["", "Failures (trace, summary and video in OUT/trials/…):", ""]
        for r in fails[:60]:
            lines.append(f"- `{r['key']}`: {r.get('why') or r.get('error') or 'see its trace'}")
    walls = [r["wall"] for r in results if "wall" in r and r["group"] != "skill"]
    if walls:
        lines += ["", f"Wall time per trial in one process: median {np.median(walls):.1f} s "
                      f"(max {max(walls):.0f} s), {len(walls)} trials."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench keydoor", description=__doc__.split("\n\n")[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="3 scenes per cell: a smoke run (writes nothing to docs/)")
    ap.add_argument("--n", type=int, default=200, help="undisturbed nominal seeds per mode (default 200)")
    ap.add_argument("--perturbed", type=int, default=100, help="perturbed scenes per mode (default 100)")
    ap.add_argument("--moves", type=int, default=50, help="seeds per move kind and mode (default 50)")
    ap.add_argument("--skills", type=int, default=200, help="scenes per skill (default 200)")
    ap.add_argument("--jobs", type=int, default=max(1, min(2, os.cpu_count() or 1)), help="simulator processes")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "bench-keydoor")
    ap.add_argument("--no-speed", action="store_true", help="skip the speed rows")
    ap.add_argument("--free-run", action="store_true",
                    help="the stack's speed row without lock-step (default: lock-step, as the stack runs)")
    ap.add_argument("--report", action="store_true",
                    help="run nothing: write the tables from what OUT/results.jsonl holds (an interrupted run)")
    argv = sys.argv[1:] if argv is None else argv
    a = ap.parse_args(argv)
    command = "python -m bench keydoor" + (" " + shlex.join(a_ for a_ in argv if a_ != "--report") if argv else "")
    if a.quick:
        a.n = a.perturbed = a.moves = a.skills = 3
    a.out.mkdir(parents=True, exist_ok=True)
    store = a.out / "results.jsonl"
    done = {}
    if store.exists():
        for line in store.read_text(encoding="utf-8").splitlines():
            try:
                r = json.loads(line)
                done[r["key"]] = r
            except (json.JSONDecodeError, KeyError):
                continue  # a line cut short by an interruption
    todo = [] if a.report else [j for j in jobs(a.n, a.perturbed, a.moves, a.skills) if j.key not in done]
    wanted = {j.key for j in jobs(a.n, a.perturbed, a.moves, a.skills)}
    t0 = time.perf_counter()
    print(f"# python -m bench keydoor: {len(wanted)} runs, {len(wanted) - len(todo)} already in {store}", flush=True)
    try:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="run", smoothing=0.05)
    except ImportError:  # pragma: no cover - tqdm is in the experiments extra
        bar = None
    with store.open("a", encoding="utf-8") as f:
        for r in run_jobs(todo, a.out, a.jobs):
            done[r["key"]] = r
            f.write(json.dumps(r) + "\n")
            f.flush()
            if bar:
                bar.set_postfix_str(f"{r['key']}: {'ok' if r['ok'] else 'FAIL'}")
                bar.update()
    if bar:
        bar.close()
    results = [done[k] for k in sorted(wanted) if k in done]
    missing = len(wanted) - len(results)
    body = tables(results)
    speed = [] if a.no_speed else speed_rows() + stack_speed(free_run=a.free_run)
    info = machine_info()
    md = ["## Key-door robot benchmark (`python -m bench keydoor`)", "",
          f"- command: `{command}` (from the repository root, in the project's venv)",
          f"- machine: {info.get('cpu', '?')}, {info.get('nproc', '?')} cores; {a.jobs} simulator processes; "
          f"{(time.perf_counter() - t0) / 60:.0f} min for the runs not already stored",
          *([f"- **incomplete**: {len(results)} of the {len(wanted)} runs asked for are done ({missing} not run); "
             "each cell shows its own N"] if missing else []), "", body, ""]
    if speed:
        md += ["| speed | value |", "| --- | --- |"] + [f"| {k} | {v} |" for k, v in speed] + [""]
    text = "\n".join(md)
    print(text)
    if not a.quick:
        DOC.write_text(text + "\n", encoding="utf-8")
        print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

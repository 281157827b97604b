"""Key-door simulation speed: physics+control steps per second with the head camera
rendered at the perception rate, perception milliseconds per frame, and the wall time of
one undisturbed trial (target: under 90 s on 2 cores).

    python -m bench.keydoor [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def measure(quick: bool = False) -> list[tuple[str, str, str]]:
    """Rows of (measure, value, note)."""
    from experiments.keydoor_trial import TICK_STEPS, make_env, run_trial
    from perception.keydoor import detect, propositions_from
    from sim.keydoor import env as kd

    rows = []
    t = time.perf_counter()
    env = make_env()
    env.reset(seed=1)
    rows.append(("env creation", f"{time.perf_counter() - t:.1f} s", "ManiSkill + SAPIEN, CPU backend"))
    u = env.unwrapped
    t = time.perf_counter()
    u.capture_head()
    rows.append(("first head-camera frame", f"{time.perf_counter() - t:.1f} s", "lavapipe compiles its shaders once"))
    act = np.r_[kd.ARM_CLEAR, 1.0, kd.HEAD_PAN, kd.HEAD_TILT, kd.TORSO, 0.0, 0.0].astype(np.float32)
    n = 200 if quick else 1000
    t = time.perf_counter()
    for _ in range(n):
        env.step(act)
    no_cam = n / (time.perf_counter() - t)
    rows.append(("control steps/s, no camera", f"{no_cam:.0f}", "physics at 100 Hz, control at 20 Hz"))
    frames = []
    t = time.perf_counter()
    for i in range(n):
        env.step(act)
        if i % TICK_STEPS == 0:
            frames.append(u.capture_head())
    with_cam = n / (time.perf_counter() - t)
    rows.append((f"control steps/s, camera every {TICK_STEPS} steps", f"{with_cam:.0f}", "the perception rate of a trial"))
    t = time.perf_counter()
    for _ in range(10):
        u.capture_head()
    rows.append(("head-camera render", f"{(time.perf_counter() - t) * 100:.0f} ms/frame", "320×240 RGB + depth"))
    ms = []
    for f in frames:
        t = time.perf_counter()
        propositions_from(detect(f.rgb, f.depth, f.intrinsic, f.extrinsic))
        ms.append((time.perf_counter() - t) * 1000)
    rows.append(("perception", f"{np.median(ms):.1f} ms/frame (median)", f"p95 {np.percentile(ms, 95):.1f} ms; OpenCV"))
    if not quick:
        t = time.perf_counter()
        s = run_trial("bt", 1, None, None, env=env)
        rows.append(("undisturbed BT trial (seed 1)", f"{time.perf_counter() - t:.1f} s wall",
                     f"{s.outcome}, {s.ticks} ticks, {s.sim_time:.0f} s simulated; env already created"))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    rows = measure(a.quick)
    w = max(len(r[0]) for r in rows)
    print(f"{'measure':<{w}}  {'value':<28}  note")
    for r in rows:
        print(f"{r[0]:<{w}}  {r[1]:<28}  {r[2]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

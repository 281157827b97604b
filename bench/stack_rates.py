"""Message rates and CPU of each service of the key-door stack, from their health beats.

Starts router, sim, perception and planner (services/launch.py), lets them settle, then
differences two ``<ns>/health/**`` samples per process over a window: first with no
mission (the *idle* stack: the sim still steps and renders, perception still looks, the
planner holds), then while the ticker runs the key-door mission. Prints one table row per
process and phase: messages/s in and out per kind, CPU in % of one core, peak RSS.

    python -m bench.stack_rates [--window 20] [--quick]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _sample(latest: dict[str, dict], window: float) -> dict[str, dict]:
    """Per process over ``window`` seconds: rates per kind, CPU %, RSS (from two health beats)."""
    first = {k: dict(v) for k, v in latest.items()}
    time.sleep(window)
    out: dict[str, dict] = {}
    for name, b in latest.items():
        a = first.get(name)
        if a is None or b["uptime"] <= a["uptime"]:
            continue
        dt = b["uptime"] - a["uptime"]
        out[name] = {
            "rx": {k: (n - a["rx"].get(k, 0)) / dt for k, n in sorted(b["rx"].items())},
            "tx": {k: (n - a["tx"].get(k, 0)) / dt for k, n in sorted(b["tx"].items())},
            "cpu_pct": 100.0 * (b["cpu"] - a["cpu"]) / dt,
            "rss_mib": b["rss_max"] / 2**20,
        }
    return out


def _wait(cond, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise SystemExit("the stack did not settle")
        time.sleep(0.5)


def _rates(d: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.1f}" for k, v in d.items() if v > 0) or "—"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--window", type=float, default=20.0, help="seconds per measurement window (default 20)")
    ap.add_argument("--quick", action="store_true", help="8-second windows")
    args = ap.parse_args(argv)
    window = 8.0 if args.quick else args.window

    import zenoh

    from services.common import make_config
    from services.keys import Keys, decode
    from services.launch import Stack

    tmp = Path(tempfile.mkdtemp(prefix="ltlfbt-rates-"))
    phases: dict[str, dict[str, dict]] = {}
    with Stack(tmp / "logs") as st:
        st.start("router", "router")
        if not st.wait_log("router", "up:", 20):
            raise SystemExit("router did not start:\n" + st.log("router"))
        st.start("sim", "sim", "--seed", "1")
        st.start("perception", "perception")
        st.start("planner", "planner", "--instance", "bench")
        if not (st.wait_log("sim", "steps/s", 180) and st.wait_log("planner", "serving", 60)):
            raise SystemExit("the stack did not come up:\n" + st.log("sim")[-2000:])
        latest: dict[str, dict] = {}

        def on_health(sample) -> None:
            try:
                m = decode("health", sample.payload)
            except ValueError:
                return
            latest[f"{m['service']}/{m['instance']}"] = m

        with zenoh.open(make_config("client", [st.endpoint])) as s:
            sub = s.declare_subscriber(Keys(st.ns).health_all, on_health)
            # settled: the sim has rendered frames (the first compiles shaders) and perception saw them
            _wait(lambda: latest.get("sim/keydoor", {}).get("tx", {}).get("camera", 0) >= 5
                  and "perception/keydoor" in latest and "router" in {k.split("/")[0] for k in latest}, 180)
            phases["idle"] = _sample(latest, window)
            st.start("ticker", "ticker", str(ROOT / "missions" / "keydoor.toml"), "--out", str(tmp / "mission"))
            if not st.wait_log("planner", "accepted", 60):
                raise SystemExit("the mission did not start:\n" + st.log("ticker")[-2000:])
            _wait(lambda: "ticker/keydoor" in latest, 30)
            phases["mission"] = _sample(latest, window)
            sub.undeclare()
    print(f"window {window:.0f} s per phase; rates in messages/s; CPU in % of one core")
    print(f"{'phase':8s} {'process':24s} {'CPU %':>6s} {'RSS MiB':>8s}  in / out")
    for phase, rows in phases.items():
        for name, r in sorted(rows.items()):
            name = name if not name.startswith("router/") else "router"  # its instance is the zid
            print(f"{phase:8s} {name:24s} {r['cpu_pct']:6.1f} {r['rss_mib']:8.0f}  in: {_rates(r['rx'])}; out: {_rates(r['tx'])}")
        total = sum(r["cpu_pct"] for r in rows.values())
        print(f"{phase:8s} {'all processes':24s} {total:6.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

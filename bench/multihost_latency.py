"""Reaction latency across hosts, beside the one-host figure: bench/stack_latency.py's
measurement (:func:`bench.stack_latency.measure`) run twice in one go.

- one host: bench/stack_latency.py as it is (router, ticker, echo client and the probe on
  loopback);
- across hosts: the three network namespaces of tests/netns.py, each router started with
  its deploy/multihost/<host>/router.json5; the ticker and the echo client on **ops**; the
  probe on **compute**: its fake planner is a client of compute's router (where a planner
  runs), its proposition publisher a client of robot's router (where perception runs, over
  the robot–compute link). A proposition change thus goes compute → robot router → ops
  router → ticker, the goal ops → robot → compute router → fake planner: every hop the real
  stack takes. Raw ping-pong: compute → robot → ops → echo and back. The probe's monotonic
  clock times both ends (one process), as on one host.

Needs root (network namespaces). No delay is added: the links are veth pairs, so this is
the cost of the extra router hops, not of a network.

    .venv/bin/python -m bench.multihost_latency [--quick] [-n 300] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from .stack_latency import ECHO, MISSION, ROWS, measure, single_host

__all__ = ["across_hosts", "main"]

NS = "ltlfbt/bench"


def across_hosts(n: int) -> dict:
    """:func:`measure` with the ticker on ops and the probe on compute (see the module doc)."""
    from services.launch import ROOT
    from tests.netns import Net, NetStack

    tmp = Path(tempfile.mkdtemp(prefix="ltlfbt-bench-mh-"))
    mission = tmp / "bench.toml"
    mission.write_text(MISSION, encoding="utf-8")
    with Net() as net, NetStack(net, tmp / "logs", ns=NS) as st:
        st.routers()
        st.start_on("ops", "ticker", "ticker", str(mission), "--react", "--period", "0.5", "--wait-for", "bench",
                    "--stale", "bench=60")
        echo = subprocess.Popen([*net.exec_prefix("ops"), sys.executable, "-c", ECHO, "tcp/127.0.0.1:7447"],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=st.env)
        try:
            echo.stdout.readline()
            probe = subprocess.run(
                [*net.exec_prefix("compute"), sys.executable, "-m", "bench.multihost_latency", "--probe", "-n", str(n),
                 "--props", f"tcp/{net.addr('robot', 'compute')}:7447", "--planner", "tcp/127.0.0.1:7447"],
                cwd=ROOT, env=st.env, capture_output=True, text=True, timeout=120 + n)
        finally:
            echo.stdin.close()
            echo.wait(10)
        if probe.returncode != 0 or not probe.stdout.strip():
            raise SystemExit(f"the probe failed (exit {probe.returncode}):\n{probe.stderr[-3000:]}\n"
                             f"ticker log:\n{st.log('ticker')[-2000:]}")
        return json.loads(probe.stdout.strip().splitlines()[-1])


def _probe(n: int, props_ep: str, planner_ep: str) -> int:
    """Inside the compute namespace: two sessions, :func:`measure`, the numbers as one JSON line."""
    import zenoh

    from services.common import make_config

    with zenoh.open(make_config("client", [props_ep])) as sp, zenoh.open(make_config("client", [planner_ep])) as spl:
        res = measure(sp, spl, NS, n)
    print(json.dumps(res))
    return 0


def table(one: dict, multi: dict) -> str:
    """A Markdown table: p50/p99 per path, one host beside across hosts."""
    out = ["| path | n | one host p50 ms | one host p99 ms | across hosts p50 ms | across hosts p99 ms |",
           "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for name, label in ROWS:
        a, b = one[name], multi[name]
        out.append(f"| {label.strip()} | {a['n']} / {b['n']} | {a['p50_ms']:.2f} | {a['p99_ms']:.2f} | "
                   f"{b['p50_ms']:.2f} | {b['p99_ms']:.2f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-n", type=int, default=300, help="samples per path (default 300)")
    ap.add_argument("--quick", action="store_true", help="40 samples per path")
    ap.add_argument("--json", metavar="FILE", help="also write both sets of numbers as JSON")
    ap.add_argument("--probe", action="store_true", help=argparse.SUPPRESS)  # the part run inside compute
    ap.add_argument("--props", help=argparse.SUPPRESS)
    ap.add_argument("--planner", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    n = 40 if args.quick else args.n
    if n < 1:
        ap.error("-n must be at least 1")
    if args.probe:
        return _probe(n, args.props, args.planner)
    from tests.netns import netns_unavailable

    why = netns_unavailable()
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    one = single_host(n)
    multi = across_hosts(n)
    print(table(one, multi))
    for label, res in (("one host", one), ("across hosts", multi)):
        if res["missed"]:
            print(f"({label}: {res['missed']} proposition changes got no goal/cancel within 2 s)")
    if args.json:
        Path(args.json).write_text(json.dumps({"one_host": one, "across_hosts": multi}, indent=2) + "\n",
                                   encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

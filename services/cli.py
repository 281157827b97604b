"""``ltlfbt watch`` (the live tree from ``<ns>/bt/status``) and ``ltlfbt stack up|down``
(deploy/up and deploy/down). Import-light: zenoh is imported when a command runs."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

__all__ = ["add_commands", "render_status"]

ROOT = Path(__file__).resolve().parent.parent


def render_status(tree, msg: dict, color: bool = False) -> str:
    """The tree's ASCII drawing with the statuses of one ``bt/status`` message."""
    from bt_engine import Status
    from bt_engine.export.text import to_ascii

    for node in tree.nodes:
        node.status = Status(msg["statuses"].get(node.id, "IDLE"))
    head = f"{msg.get('mission', '?')}  tick {msg['tick']}  {msg['status']}"
    if msg.get("stale"):
        head += f"  STALE: {', '.join(msg['stale'])}"
    lines = [head, to_ascii(tree, statuses=True, color=color, notes=msg.get("notes") or {})]
    for action, p in sorted((msg.get("planners") or {}).items()):
        if isinstance(p, dict):
            lines.append(f"  {action}: {p.get('state')} goal {p.get('goal_id')} by {p.get('by') or '-'}"
                         f" ({p.get('alive')} planner(s) alive){'  ' + p['error'] if p.get('error') else ''}")
    if msg.get("rejected"):
        lines.append(f"  malformed messages dropped: {sum(msg['rejected'].values())}")
    return "\n".join(lines) + "\n"


def cmd_watch(args: argparse.Namespace, out: IO[str]) -> int:
    import zenoh

    from bt_engine import compile_mission, load_mission

    from .common import make_config, open_when_up
    from .keys import Keys, Rejects

    keys = Keys(args.ns)
    rejects = Rejects()
    trees: dict[str, object] = {}
    tty = out.isatty() if hasattr(out, "isatty") else False
    deadline = time.monotonic() + args.timeout if args.timeout else None
    shown = 0
    session = open_when_up(lambda: make_config("client", args.connect or None), deadline, out.write)
    if session is None:
        out.write("no router answered (is the stack up? deploy/up starts it)\n")
        return 3
    with session:
        status = session.declare_subscriber(keys.bt_status, zenoh.handlers.RingChannel(1))
        result = session.declare_subscriber(keys.bt_result, zenoh.handlers.RingChannel(1))
        try:
            while deadline is None or time.monotonic() < deadline:
                r = result.try_recv()
                if r is not None:
                    msg = rejects.decode("result", r.payload, str(r.key_expr))
                    if msg:
                        out.write(f"result: {msg['outcome']} after {msg['ticks']} ticks; trace satisfies the formula: "
                                  f"{msg['trace_satisfies']}\n")
                        return 0 if msg["outcome"] == "SUCCESS" else 1
                s = status.try_recv()
                if s is None:
                    time.sleep(0.05)
                    continue
                msg = rejects.decode("status", s.payload, str(s.key_expr))
                if msg is None:
                    continue
                name = args.mission or str(ROOT / "missions" / f"{msg.get('mission', 'keydoor')}.toml")
                key = f"{name}|{msg.get('construction') or ''}"  # the ticker's construction, so the ids match
                if key not in trees:
                    trees[key] = compile_mission(load_mission(name), msg.get("construction") or None)
                text = render_status(trees[key], msg, color=tty and not args.no_color)
                out.write(("\x1b[H\x1b[2J" if tty else "") + text)
                out.flush()
                shown += 1
                if args.once:
                    return 0
        except KeyboardInterrupt:
            return 0
    if shown == 0:
        out.write(f"no status on {keys.bt_status} (is a ticker running?)\n")
    return 3


def cmd_stack(args: argparse.Namespace, out: IO[str]) -> int:
    script = ROOT / "deploy" / args.action
    cmd = [str(script), *([args.mission] if args.action == "up" and args.mission else [])]
    return subprocess.call(cmd, stdout=sys.stdout, stderr=sys.stderr)


def add_commands(sub: argparse._SubParsersAction) -> None:
    import os

    w = sub.add_parser("watch", help="the live tree of a running stack, from <ns>/bt/status",
                       formatter_class=argparse.RawDescriptionHelpFormatter, description=(
        "Draw the behavior tree of the stack's ticker with each node's status, redrawn every tick,\n"
        "until the mission ends (exit 0 on SUCCESS, 1 on FAILURE, 3 when nothing was heard)."),
        epilog="examples:\n  ltlfbt watch\n  ltlfbt watch --connect tcp/127.0.0.1:7447 --once")
    w.add_argument("--connect", "-e", action="append", metavar="ENDPOINT",
                   help="router endpoint (default tcp/127.0.0.1:7447 or $LTLFBT_ZENOH_CONNECT)")
    w.add_argument("--ns", default=os.environ.get("LTLFBT_NS", "ltlfbt/fetch"), help="namespace (default ltlfbt/fetch)")
    w.add_argument("--mission", help="mission file (default missions/<name in the status>.toml)")
    w.add_argument("--once", action="store_true", help="print one status and exit")
    w.add_argument("--timeout", type=float, default=0.0, help="give up after this many seconds (default: never)")
    w.add_argument("--no-color", action="store_true")
    w.set_defaults(func=cmd_watch)
    s = sub.add_parser("stack", help="start or stop the Zenoh stack under supervisord (deploy/up, deploy/down)")
    s.add_argument("action", choices=("up", "down"))
    s.add_argument("mission", nargs="?", default="missions/keydoor.toml")
    s.set_defaults(func=cmd_stack)

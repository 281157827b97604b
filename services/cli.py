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
GROOT2_LINGER = 2.0
"""Seconds ``watch --groot2`` keeps serving after the mission's result."""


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

    from bt_engine import LtlfbtError, compile_mission, load_mission
    from bt_engine.mission import shipped_missions

    from .common import make_config, open_when_up
    from .keys import Keys, Rejects

    keys = Keys(args.ns)
    rejects = Rejects()
    trees: dict[str, object] = {}
    tty = out.isatty() if hasattr(out, "isatty") else False
    deadline = time.monotonic() + args.timeout if args.timeout else None
    shown = 0
    groot = None  # the Groot2 monitor protocol (services/groot2.py), with --groot2 PORT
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
                        if groot is not None:
                            out.flush()
                            time.sleep(GROOT2_LINGER)  # monitors attached over Groot2 see the final statuses
                        return 0 if msg["outcome"] == "SUCCESS" else 1
                s = status.try_recv()
                if s is None:
                    time.sleep(0.05)
                    continue
                msg = rejects.decode("status", s.payload, str(s.key_expr))
                if msg is None:
                    continue
                name = args.mission or str(msg.get("mission", "keydoor"))  # a shipped mission's name
                if not args.mission and name not in shipped_missions():
                    raise LtlfbtError(f"the ticker runs the mission {name!r}, which does not ship with ltlfbt: "
                                      "pass its file with --mission FILE")
                key = f"{name}|{msg.get('construction') or ''}"  # the ticker's construction, so the ids match
                if key not in trees:
                    trees[key] = compile_mission(load_mission(name), msg.get("construction") or None)
                if args.groot2 and groot is None:
                    groot = _serve_groot2(trees[key], args.groot2, session, keys, rejects, out)
                    groot.update_status(msg)
                text = render_status(trees[key], msg, color=tty and not args.no_color)
                out.write(("\x1b[H\x1b[2J" if tty else "") + text)
                out.flush()
                shown += 1
                if args.once:
                    return 0
        except KeyboardInterrupt:
            return 0
        finally:
            if groot is not None:
                groot.close()
    if shown == 0:
        out.write(f"no status on {keys.bt_status} (is a ticker running?)\n")
    return 3


def _serve_groot2(tree, port: int, session, keys, rejects, out: IO[str]):
    """Start the Groot2 monitor protocol on ``port``, fed from bt/status and bt/trace."""
    import zmq

    from bt_engine.errors import LtlfbtError

    from .groot2 import Groot2Server, attach

    try:
        server = Groot2Server(tree, port)
    except zmq.ZMQError as exc:
        raise LtlfbtError(f"--groot2 {port}: cannot listen on tcp ports {port} and {port + 1}: {exc}") from exc
    attach(session, keys, server, rejects)
    out.write(f"Groot2 monitor protocol on tcp port {port}: attach Groot2, or `btview --port {port}`\n")
    out.flush()
    return server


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
        epilog="examples:\n  ltlfbt watch\n  ltlfbt watch --connect tcp/127.0.0.1:7447 --once\n"
        "  ltlfbt watch --groot2 1667          # and: btview --port 1667")
    w.add_argument("--connect", "-e", action="append", metavar="ENDPOINT",
                   help="router endpoint (default tcp/127.0.0.1:7447 or $LTLFBT_ZENOH_CONNECT)")
    w.add_argument("--ns", default=os.environ.get("LTLFBT_NS", "ltlfbt/fetch"), help="namespace (default ltlfbt/fetch)")
    w.add_argument("--mission", help="mission file (default: the shipped mission named in the status)")
    w.add_argument("--once", action="store_true", help="print one status and exit")
    w.add_argument("--timeout", type=float, default=0.0, help="give up after this many seconds (default: never)")
    w.add_argument("--no-color", action="store_true")
    w.add_argument("--groot2", type=int, metavar="PORT", default=0,
                   help="also serve the Groot2 monitor protocol of BehaviorTree.CPP on PORT (and PORT+1), so "
                   "Groot2 or btview attach to the mission; it serves the final statuses 2 s more (docs/btcpp.md)")
    w.set_defaults(func=cmd_watch, extras=("stack",))
    s = sub.add_parser("stack", help="start or stop the Zenoh stack under supervisord (deploy/up, deploy/down)")
    s.add_argument("action", choices=("up", "down"))
    s.add_argument("mission", nargs="?", default="missions/keydoor.toml")
    s.set_defaults(func=cmd_stack, extras=("sim", "stack"))

"""The grid-world sim service: hosts the mouse-and-cheese world (sim/gridworld.py) and
steps it at a fixed rate.

Per step (``--rate`` per second): the move from ``<ns>/sim/move`` whose ``step`` is the
current step (a move a planner chose for the state it saw; older or missing moves: the
mouse stays, as in the in-process episodes) → ``GridWorld.step`` (the slip model) → the
propositions (``s11`` … ``s44``, ``Cheese``, ``Fire``, ``Home``) on ``<ns>/props/sim`` with
``seq`` = the new step. ``<ns>/sim/control`` (drained in the step loop) serves ``reset``
(``seed`` reseeds the slips, ``start`` a cell name, default the start cell) and ``state``;
``disturb`` with ``kind`` = a cell name (``s23``) puts the mouse there.
"""

from __future__ import annotations

import argparse
import random
import time

from .common import Stop, add_config_arguments, config_from_args, setup_logging
from .health import Health
from .keys import Keys, Rejects, encode

__all__ = ["main"]


def main(conf, ns: str, seed: int = 1, rate: float = 4.0, p_in: float = 0.9, start: str = "s31") -> None:
    import zenoh

    from sim.gridworld import ACTIONS, CELLS, CHEESE_CELL, GridWorld, parse_cell

    log = setup_logging("sim-grid")
    zenoh.init_log_from_env_or("error")
    keys = Keys(ns)
    stop = Stop()
    rejects = Rejects(log)
    start_cell = parse_cell(start)
    world = GridWorld(p_in, seed=seed, start=start_cell)
    step = 0
    events: list[str] = []
    with zenoh.open(conf) as session:
        move_sub = session.declare_subscriber(keys.sim_move, zenoh.handlers.RingChannel(16))
        control = session.declare_queryable(keys.sim_control, zenoh.handlers.FifoChannel(16))
        props_pub = session.declare_publisher(keys.props("sim"))
        token = session.liveliness().declare_token(keys.alive("sim", "gridworld"))
        health = Health(session, keys, "sim", "gridworld", rejects)
        log.info("grid world p_in %.2f seed %d, %.1f steps/s, mouse on %s", p_in, seed, rate, CELLS[world.cell])

        def publish() -> None:
            props_pub.put(encode("props", seq=step, t=time.time(), props={k: bool(v) for k, v in world.state.items()},
                                 valid_at=float(step)))  # the grid's clock is its step
            health.sent("props")

        def serve(query) -> None:
            nonlocal step
            health.got("control")
            with query:
                msg = rejects.decode("control", query.payload, f"query on {query.key_expr}") if query.payload else None
                if msg is None:
                    query.reply(keys.sim_control, encode("control_reply", ok=False, msg="malformed control request"))
                    return
                try:
                    if msg["op"] == "reset":
                        cell = parse_cell(msg["start"]) if "start" in msg else start_cell
                        world.rng = random.Random(int(msg.get("seed", seed)))
                        world.reset(cell)
                        text = f"step {step}: reset seed {msg.get('seed', seed)}, mouse on {CELLS[cell]}"
                    elif msg["op"] == "disturb":
                        cell = parse_cell(msg["kind"])
                        world.cell = cell  # the cheese, once picked up, stays with the mouse
                        world.cheese = world.cheese or cell == CHEESE_CELL
                        text = f"step {step}: mouse put on {CELLS[cell]}"
                    else:
                        text = f"step {step}: mouse on {CELLS[world.cell]}{' with cheese' if world.cheese else ''}"
                except ValueError as exc:
                    query.reply(keys.sim_control, encode("control_reply", ok=False, msg=str(exc)))
                    return
                if msg["op"] != "state":
                    events.append(text)
                    step += 1  # moves chosen for the old state no longer apply
                    publish()
                log.info("control: %s", text)
                query.reply(keys.sim_control, encode("control_reply", ok=True, msg=text, events=events[-20:]))

        period = 1.0 / rate
        next_t = time.monotonic()
        publish()
        try:
            while not stop:
                next_t += period
                while not stop:  # collect moves and control requests until the step is due
                    while (q := control.try_recv()) is not None:
                        serve(q)
                    if stop.wait(min(0.005, next_t - time.monotonic())) or time.monotonic() >= next_t:
                        break
                action = None
                while (s := move_sub.try_recv()) is not None:
                    health.got("move")
                    m = rejects.decode("move", s.payload, str(s.key_expr))
                    if m is not None and m["step"] == step:
                        action = ACTIONS.index(m["action"])
                before = world.cell
                world.step(action)
                step += 1
                if action is not None:
                    log.debug("step %d: %s %s -> %s", step, ACTIONS[action], CELLS[before], CELLS[world.cell])
                publish()
                if time.monotonic() - next_t > period:
                    next_t = time.monotonic()
        finally:
            health.close()
            token.undeclare()
    log.info("grid sim stopped after %d steps", step)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    ap.add_argument("--seed", type=int, default=1, help="seed of the slip draws")
    ap.add_argument("--rate", type=float, default=4.0, help="steps per second of wall time (default 4)")
    ap.add_argument("--p-in", type=float, default=0.9, help="probability of the intended move (default 0.9)")
    ap.add_argument("--start", default="s31", help="start cell (default s31, home)")
    args = ap.parse_args()
    main(config_from_args(args), args.ns, args.seed, args.rate, args.p_in, args.start)

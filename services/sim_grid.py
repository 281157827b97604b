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

from .clock import Pacer
from .common import Service, add_config_arguments, config_from_args
from .keys import encode

__all__ = ["GridSim", "main"]


class GridSim:
    """The grid sim's work without Zenoh: the world and its step (the grid's clock), the
    planners' moves, control requests, and the ``props`` message of each new state."""

    def __init__(self, p_in: float, seed: int = 1, start: str = "s31") -> None:
        from sim.gridworld import GridWorld, parse_cell

        self.seed, self.start = seed, parse_cell(start)
        self.world = GridWorld(p_in, seed=seed, start=self.start)
        self.step = 0
        self.events: list[str] = []
        self.action: int | None = None  # the move chosen for the current step
        self.fresh = True  # a state not yet published

    def move(self, msg: dict) -> None:
        """A planner's move: taken when chosen for the current step (a move for an older state
        no longer applies)."""
        from sim.gridworld import ACTIONS

        if msg["step"] == self.step:
            self.action = ACTIONS.index(msg["action"])

    def advance(self) -> str:
        """One step with the move taken in (none: the mouse stays); what happened."""
        from sim.gridworld import ACTIONS, CELLS

        before, action = self.world.cell, self.action
        self.world.step(action)
        self.step, self.action, self.fresh = self.step + 1, None, True
        return "no move" if action is None else f"{ACTIONS[action]} {CELLS[before]} -> {CELLS[self.world.cell]}"

    def control(self, msg: dict) -> tuple[bool, str]:
        """``reset`` (``seed``, ``start``), ``disturb`` (``kind``: the cell to put the mouse on),
        ``state``: (done, what happened). A reset or disturbance is a new step."""
        from sim.gridworld import CELLS, CHEESE_CELL, parse_cell

        w = self.world
        try:
            if msg["op"] == "reset":
                cell = parse_cell(msg["start"]) if "start" in msg else self.start
                w.rng = random.Random(int(msg.get("seed", self.seed)))
                w.reset(cell)
                text = f"step {self.step}: reset seed {msg.get('seed', self.seed)}, mouse on {CELLS[cell]}"
            elif msg["op"] == "disturb":
                w.cell = parse_cell(msg["kind"])
                w.cheese = w.cheese or w.cell == CHEESE_CELL  # the cheese, once picked up, stays with the mouse
                text = f"step {self.step}: mouse put on {CELLS[w.cell]}"
            else:
                return True, f"step {self.step}: mouse on {CELLS[w.cell]}{' with cheese' if w.cheese else ''}"
        except (ValueError, KeyError) as exc:
            return False, str(exc)
        self.events.append(text)
        self.step, self.action, self.fresh = self.step + 1, None, True  # moves chosen for the old state no longer apply
        return True, text

    def props(self) -> dict:
        """The fields of the ``props`` message of the current state (no longer fresh)."""
        self.fresh = False
        return dict(seq=self.step, t=time.time(), props={k: bool(v) for k, v in self.world.state.items()},
                    valid_at=float(self.step))  # the grid's clock is its step


def main(conf, ns: str, seed: int = 1, rate: float = 4.0, p_in: float = 0.9, start: str = "s31") -> None:
    import zenoh

    from sim.gridworld import CELLS

    svc, sim = Service("sim", ns, "sim-grid"), GridSim(p_in, seed, start)
    with svc.session(conf, "gridworld") as session:
        move_sub = session.declare_subscriber(svc.keys.sim_move, zenoh.handlers.RingChannel(16))
        control = session.declare_queryable(svc.keys.sim_control, zenoh.handlers.FifoChannel(16))
        props_pub = session.declare_publisher(svc.keys.props("sim"))
        svc.log.info("grid world p_in %.2f seed %d, %.1f steps/s, mouse on %s", p_in, seed, rate, CELLS[sim.world.cell])
        pace = Pacer(1.0, rate)

        def turn() -> bool:
            while (q := control.try_recv()) is not None:
                svc.serve_control(q, sim.control, sim.events)
            stepped = pace.due()
            if stepped:
                while (s := move_sub.try_recv()) is not None:
                    svc.health.got("move")
                    if (m := svc.rejects.decode("move", s.payload, str(s.key_expr))) is not None:
                        sim.move(m)
                svc.log.debug("step %d: %s", sim.step + 1, sim.advance())
            if sim.fresh:
                props_pub.put(encode("props", **sim.props()))
                svc.health.sent("props")
            return stepped

        svc.spin(turn, idle=0.005)
    svc.log.info("grid sim stopped after %d steps", sim.step)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    add_config_arguments(ap)
    ap.add_argument("--seed", type=int, default=1, help="seed of the slip draws")
    ap.add_argument("--rate", type=float, default=4.0, help="steps per second of wall time (default 4)")
    ap.add_argument("--p-in", type=float, default=0.9, help="probability of the intended move (default 0.9)")
    ap.add_argument("--start", default="s31", help="start cell (default s31, home)")
    args = ap.parse_args()
    main(config_from_args(args), args.ns, args.seed, args.rate, args.p_in, args.start)

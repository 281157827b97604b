"""A grid-world planner service: serves ``Action_Cheese`` and ``Action_Home`` of Ψ^C2H over
the planner protocol, with one of two interchangeable policy sources:

- ``--kind pi``: policy iteration (planners/policy_iteration.py) for ``--rewards`` and
  ``--p-in``, solved at start-up;
- ``--kind learned``: BT-feedback tables (planners/bt_feedback.py, Eq. (1)) learned
  in-process at start-up on the compiled ``missions/c2h.toml`` tree (``--episodes``
  episodes from home, seeded by ``--seed``; well under a second), then followed greedily
  (the most probable move of each cell).

Keys (the same protocol as the Fetch planner, services/planner.py):

- ``<ns>/planner/<action>`` (queryable): goal ``start``/``cancel``; a start for the goal
  already running is acknowledged again; one mouse, so a new goal replaces the old one;
- ``<ns>/planner/<action>/feedback``: ``running`` with every sim state while a goal is
  active (and twice a second without states);
- ``<ns>/sim/move``: for each new state on ``<ns>/props/sim`` while a goal is active, the
  policy's move for the mouse's cell, tagged with the state's step (none on the task's
  goal cell or the fire: those are terminal for the task);
- ``<ns>/@alive/planner/<action>/<instance>``: one liveliness token per action.
"""

from __future__ import annotations

import argparse
import os
import random
import time
from collections.abc import Callable

from .common import Service, add_config_arguments, config_from_args
from .goals import GoalDesk
from .keys import Rejects, encode

__all__ = ["ACTIONS_SERVED", "GridMover", "learned_policies", "main", "pi_policies"]

ACTIONS_SERVED = ("Action_Cheese", "Action_Home")


def pi_policies(p_in: float, rewards: tuple[float, float, float]) -> dict[str, list[int]]:
    from planners.policy_iteration import Rewards, solve_c2h

    cheese, home = solve_c2h(Rewards(*rewards), p_in)
    return {"Action_Cheese": [int(a) for a in cheese.policy], "Action_Home": [int(a) for a in home.policy]}


def learned_policies(p_in: float, episodes: int = 300, seed: int = 1) -> dict[str, list[int]]:
    """BT-feedback learning (ξ = ``episodes`` from home) on the c2h tree; the greedy tables."""
    from planners.bt_feedback import BTFeedbackLearner
    from planners.c2h_runner import C2HRunner
    from sim.gridworld import HOME_CELL, GridWorld

    runner = C2HRunner()
    rng = random.Random(f"{seed}/learned/{p_in:g}")
    world = GridWorld(p_in, rng=rng)
    learner = BTFeedbackLearner(world.motor, rng)
    runner.bind(learner.cheese, learner.home)
    for _ in range(episodes):
        learner.new_episode()
        o = runner.episode(world, HOME_CELL)
        learner.learn(o.cheese, o.success)
    return {"Action_Cheese": [int(a) for a in learner.cheese.table.argmax(axis=1)],
            "Action_Home": [int(a) for a in learner.home.table.argmax(axis=1)]}


class GridMover:
    """The grid planner's work without Zenoh: for each new sim state while a goal is active,
    the policy's move for the mouse's cell (none on the task's goal cell or the fire: those
    are terminal for the task), and when a ``running`` feedback is due — with every state,
    and every ``beat`` seconds of ``clock`` while no state comes."""

    def __init__(self, policies: dict[str, list[int]], instance: str, rejects: Rejects, where: str = "props/sim",
                 beat: float = 0.5, clock: Callable[[], float] = time.monotonic) -> None:
        from sim.gridworld import CHEESE_CELL, FIRE_CELL, HOME_CELL

        self.policies, self.instance, self.rejects, self.where = policies, instance, rejects, where
        self.terminal = {"Action_Cheese": {CHEESE_CELL, FIRE_CELL}, "Action_Home": {HOME_CELL, FIRE_CELL}}
        self.beat, self.clock = beat, clock
        self.next_feedback = clock()

    def turn(self, action: str | None, state: dict | None) -> tuple[dict | None, bool]:
        """For the active ``action`` (None: no goal) and the newest ``props`` message (None:
        none new): (the fields of the ``move`` to send, or None; whether feedback is due)."""
        from sim.gridworld import ACTIONS, cell_of

        now = self.clock()
        if action is None or state is None and now < self.next_feedback:
            return None, False
        self.next_feedback = now + self.beat
        if state is None:
            return None, True
        try:
            cell = cell_of(state["props"])
        except ValueError as exc:
            self.rejects.add(self.where, exc)
            return None, True
        if cell in self.terminal[action]:
            return None, True
        return dict(action=ACTIONS[self.policies[action][cell]], step=state["seq"], source=self.instance), True


def main(conf, ns: str, kind: str = "pi", p_in: float = 0.9, rewards: tuple[float, float, float] = (-0.04, 1.0, -10.0),
         episodes: int = 300, seed: int = 1, instance: str | None = None) -> None:
    import zenoh

    from sim.gridworld import render

    svc, instance = Service("planner", ns, f"planner-grid[{kind}]"), instance or f"{kind}-{os.getpid()}"
    policies = pi_policies(p_in, rewards) if kind == "pi" else learned_policies(p_in, episodes, seed)
    for a, pol in policies.items():
        svc.log.info("%s policy:\n%s", a, render(["↑↓←→"[x] for x in pol]))
    mover = GridMover(policies, instance, svc.rejects, svc.keys.props("sim"))
    with svc.session(conf) as session:
        props_sub = session.declare_subscriber(svc.keys.props("sim"), zenoh.handlers.RingChannel(16))
        move_pub = session.declare_publisher(svc.keys.sim_move)
        desk = svc.own(GoalDesk(session, svc.keys, ACTIONS_SERVED, instance, svc.rejects, svc.log))
        svc.log.info("serving %s as %s", ", ".join(ACTIONS_SERVED), instance)

        def turn() -> bool:
            busy = desk.serve_pending()
            latest = desk.health.latest(props_sub, "props")
            move, due = mover.turn(desk.active, latest)
            if move is not None:
                move_pub.put(encode("move", **move))
                desk.health.sent("move")
            if due:
                desk.feedback(desk.active, desk.goal.goal_id, "running", t=time.time())
            return busy or latest is not None and desk.active is not None

        svc.spin(turn)
    svc.log.info("planner %s stopped", instance)


def _triple(text: str) -> tuple[float, float, float]:
    parts = [float(x) for x in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("rewards are r_other,r_good,r_fire")
    return parts[0], parts[1], parts[2]


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(ap)
    ap.add_argument("--kind", choices=("pi", "learned"), default="pi", help="policy iteration or BT-feedback learning")
    ap.add_argument("--p-in", type=float, default=0.9, help="the slip model the policies are made for (default 0.9)")
    ap.add_argument("--rewards", type=_triple, default=(-0.04, 1.0, -10.0),
                    help="pi: r_other,r_good,r_fire (default -0.04,1,-10)")
    ap.add_argument("--episodes", type=int, default=300, help="learned: learning episodes at start-up (default 300)")
    ap.add_argument("--seed", type=int, default=1, help="learned: seed of the learning run")
    ap.add_argument("--instance", help="instance name in the liveliness tokens (default KIND-PID)")
    args = ap.parse_args()
    main(config_from_args(args), args.ns, args.kind, args.p_in, args.rewards, args.episodes, args.seed, args.instance)

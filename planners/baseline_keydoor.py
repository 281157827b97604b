"""The paper's key-door baseline: the three skills chained with if-else code.

No failure tracking and no retry: each skill is skipped when its postcondition is already
seen, else run once from what perception sees at that moment; whatever happens, the chain
moves on. This is what the paper's Table 3 compares the mission tree against.

:class:`IfElseRunner` is the chain over objects with the bt_engine planner protocol, one
:meth:`IfElseRunner.tick` per state: the stack's baseline service (services/baseline.py)
drives remote planners with it, the one-process trial (experiments/keydoor_trial.py) the
in-process skills. Per tick it advances the chain; a skill is one goal with
``params: {retries: 0}`` (one attempt) and ends when its postcondition has been seen for
``settle`` ticks, when the planner ends it FAILED (its reason kept), or after T_TaskMax ticks;
whatever happened, the chain moves on. After the last skill: SUCCESS when all three
postconditions hold, else FAILURE.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

from bt_engine.mission import Mission
from bt_engine.planning import Feedback, Goal, Planner

__all__ = ["STEPS", "IfElseRunner", "SkillRun", "baseline_plan"]

# (action, skill, the postcondition that lets the if-else skip it)
STEPS = (
    ("Action_KeyStacked", "StackKey", "KeyStacked"),
    ("Action_KeyDoorPassive", "MoveKeyDoorPassive", "KeyDoorPassive"),
    ("Action_PrizePassive", "MovePrizePassive", "PrizePassive"),
)


def baseline_plan(perceive: Callable[[], Mapping[str, bool]]) -> Iterator[str]:
    """The skills to run, in order: ``if not KeyStacked: StackKey`` and so on.

    ``perceive`` is called before each decision (the caller runs each yielded skill to its end).
    """
    for _action, skill, post in STEPS:
        if not perceive().get(post, False):
            yield skill


@dataclass(slots=True)
class SkillRun:
    """What one skill of the chain did (summary.json ``steps``)."""

    action: str
    skill: str
    started: int  # ticks numbered from 1, as in bt/status
    ended: int | None = None
    how: str = ""  # postcondition | error (FAILED, with the reason) | planner failed (FAILED, none given) | T_TaskMax | time limit
    error: str = ""


class IfElseRunner:
    """The baseline's if-else chain over planner-protocol objects, one :meth:`tick` per state.

    ``planners`` maps each action of :data:`STEPS` to its planner;
    ``posts`` maps it to its postcondition predicate (default: the STEPS proposition).
    """

    def __init__(self, planners: Mapping[str, Planner], t_task_max: Callable[[str], int] | int = 1000,
                 settle: int = 2, retries: int = 0, posts: Mapping[str, Callable[[Mapping[str, bool]], bool]] | None = None,
                 tasks: Mapping[str, str] | None = None, post_text: Mapping[str, str] | None = None) -> None:
        missing = [a for a, _s, _p in STEPS if a not in planners]
        if missing:
            raise ValueError(f"no planner for {', '.join(missing)}")
        self.planners = planners
        self.t_task_max = t_task_max if callable(t_task_max) else (lambda _a, n=t_task_max: n)
        self.settle = settle
        self.retries = retries
        self.steps_def = STEPS
        self.action_of = {skill: action for action, skill, _p in STEPS}
        self.posts = dict(posts) if posts else {a: (lambda s, p=p: bool(s.get(p, False))) for a, _s, p in STEPS}
        self.tasks = dict(tasks or {})
        self.post_text = dict(post_text or {a: p for a, _s, p in STEPS})
        self.state: Mapping[str, bool] = {}
        self._plan = baseline_plan(lambda: self.state)
        self.current: SkillRun | None = None
        self.held = 0  # consecutive ticks the current skill's postcondition was seen
        self.pause = 0  # ticks to wait before the next decision
        self.runs: list[SkillRun] = []
        self.ticks = 0
        self.status = "RUNNING"

    @classmethod
    def for_mission(cls, mission: Mission, planners: Mapping[str, Planner], **kw) -> IfElseRunner:
        """The chain for a key-door ``mission`` (a bt_engine Mission): its tasks' postconditions,
        names and T_TaskMax; ValueError when its actions are not the key-door ones."""
        from bt_engine.compiler import compile_condition
        from bt_engine.printer import to_infix

        tasks = {t.action: t for t in mission.tasks}
        known = [a for a, _s, _p in STEPS]
        if set(tasks) != set(known):
            raise ValueError(f"the if-else baseline knows the key-door actions {', '.join(known)}; the mission "
                             f"{mission.name} has {', '.join(tasks) or 'none'}")
        return cls(planners, mission.t_task_max_for, posts={a: compile_condition(t.postcondition) for a, t in tasks.items()},
                   tasks={a: t.name for a, t in tasks.items()},
                   post_text={a: to_infix(t.postcondition) for a, t in tasks.items()}, **kw)

    @property
    def done(self) -> bool:
        return self.status != "RUNNING"

    @property
    def running(self) -> list[str]:
        return [self.current.action] if self.current else []

    def statuses(self) -> dict[str, str]:
        """Each action's status: RUNNING now, SUCCESS/FAILURE as its last run ended, else IDLE."""
        out = {a: "IDLE" for a, _s, _p in self.steps_def}
        for r in self.runs:
            out[r.action] = "RUNNING" if r.ended is None else ("SUCCESS" if r.how == "postcondition" else "FAILURE")
        return out

    def panel(self) -> str:
        """The chain's state as text lines (a video's side panel): each skill run and how it ended."""
        lines = [f"if-else baseline ({'no retry' if self.retries == 0 else f'{self.retries} retries'})", ""]
        for r in self.runs:
            lines.append(f"{r.skill}: {'RUNNING' if r.ended is None else ('SUCCESS' if r.how == 'postcondition' else 'FAILURE')}")
            if r.ended is not None and r.how != "postcondition":
                lines.append(f"   {r.how} {r.error[:60]}")
        return "\n".join(lines)

    def trace_step(self, state: Mapping[str, bool]) -> dict[str, bool]:
        """The trace entry: the state's propositions plus ``Action_X`` ⇔ X's postcondition."""
        step = {k: bool(v) for k, v in state.items() if isinstance(v, (bool, int))}
        for a, post in self.posts.items():
            step[a] = bool(post(state))
        return step

    def _end(self, how: str, error: str = "") -> None:
        run = self.current
        assert run is not None
        run.ended, run.how, run.error = self.ticks + 1, how, error
        self.planners[run.action].cancel()
        self.current = None
        self.pause = self.settle  # let the arm clear the view and perception see the result

    def stop(self, how: str = "time limit") -> None:
        """End the chain now (the mission's time limit): FAILURE unless every postcondition holds."""
        if self.current is not None:
            self._end(how)
        self.status = "SUCCESS" if all(p(self.state) for p in self.posts.values()) else "FAILURE"

    def tick(self, state: Mapping[str, bool]) -> str:
        """Advance the chain on ``state``; the status (RUNNING until the chain has run out)."""
        if self.done:
            return self.status
        self.state = state
        if self.current is None and self.pause > 0:
            self.pause -= 1
        elif self.current is None:
            skill = next(self._plan, None)
            if skill is None:
                self.status = "SUCCESS" if all(p(state) for p in self.posts.values()) else "FAILURE"
            else:
                action = self.action_of[skill]
                self.current = SkillRun(action, skill, self.ticks + 1)
                self.runs.append(self.current)
                self.held = 0
                goal = Goal(action, self.tasks.get(action, ""), self.post_text.get(action, ""),
                            params={"retries": self.retries})
                self.planners[action].start(goal, state)
        if self.current is not None:
            run = self.current
            planner = self.planners[run.action]
            fb = planner.poll(state)
            self.held = self.held + 1 if self.posts[run.action](state) else 0
            if self.held >= self.settle:
                self._end("postcondition")
            elif fb is Feedback.FAILED:
                error = str(getattr(planner, "error", "") or "")
                self._end("error" if error else "planner failed", error)
            elif self.ticks + 1 - run.started >= self.t_task_max(run.action):
                self._end("T_TaskMax")
        self.ticks += 1
        return self.status

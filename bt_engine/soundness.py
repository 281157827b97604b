"""Where the paper's literal construction breaks its promise, and the evidence.

Each :class:`UnsoundClass` is a mission shape the grammar allows on which the literal
tree (``--construction paper``) can succeed on a trace that violates the formula. The
fuzzer finds a violation, :func:`bt_engine.fuzz.shrink` minimises it, and the sound
construction is run on the same mission to show the repair (or the refusal).
``python -m bt_engine.soundness`` writes docs/soundness.md from these.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

from .compiler import compile_mission
from .errors import MissionGrammarError
from .fuzz import Episode, FuzzReport, fuzz, shrink
from .mission import Mission, load_mission
from .printer import to_infix
from .semantics import evaluate
from .status import Status

__all__ = ["CLASSES", "UnsoundClass", "find_counterexample", "render_markdown", "sound_result"]


@dataclass(frozen=True, slots=True)
class UnsoundClass:
    """One class of counterexample to the literal construction."""

    key: str
    title: str
    kind: str
    text: str
    why: str
    repair: str
    theta: int = 0

    def mission(self) -> Mission:
        """The class's mission, with short limits for fuzzing."""
        return load_mission(self.text, theta=self.theta, time_limit=40, t_task_max=20)


def _t(i: int, gc: str = "true", prc: str = "true", tc: str = "true", hc: str = "true") -> str:
    return f"T{i} := ∨ (∧ {gc} g{i}) (∧ (∧ {gc} {prc}) (U {tc} (∧ Action_{i} {hc})));\n"


CLASSES: tuple[UnsoundClass, ...] = (
    UnsoundClass(
        "late-post", "A task's postcondition branch succeeds after the action started", "a",
        _t(0, hc="h") + "T0",
        "The task formula is anchored at the step the task starts. If the postcondition is false "
        "then, the formula can only hold through the action branch, whose `U TC (∧ Action HC)` "
        "needs the holding constraint HC at the step the postcondition becomes true. The literal "
        "tree ticks its postcondition branch first and succeeds there, never looking at HC.",
        "The postcondition branch gets a *late guard*: when it is reached after the task's first "
        "tick and before the task's first success, it also needs HC.",
    ),
    UnsoundClass(
        "late-alternative", "A bare task is started as a later alternative of ∨", "a",
        _t(0, prc="q", tc="r") + _t(1, prc="p") + "∨ (F T0) (T1)",
        "`∨ M L` holds at the step the selector starts, so a bare task on the right must hold "
        "*there*. The literal selector starts it only when the left side fails, possibly much later, "
        "and the task is then witnessed at the wrong step.",
        "A selector never starts a non-floating alternative (one not under F) after its own first "
        "tick: it fails instead, and an enclosing F may retry the whole choice.",
    ),
    UnsoundClass(
        "failed-retried", "A failed bare task is ticked again and succeeds", "a",
        _t(0, prc="p") + _t(1, prc="q") + "∨ (T0) (F T1)",
        "A reactive selector ticks its failed left task again on the next tick. Its postcondition "
        "branch may then succeed, but the task's formula was false at its anchor (that is why it "
        "failed), and nothing else holds.",
        "Failures of tasks and of mission-level composites stick until an F resets them.",
    ),
    UnsoundClass(
        "until-bare-right", "U with a bare task on the right", "a",
        _t(0, prc="p") + _t(1, prc="q") + "U (T0) (T1)",
        "`U L R` with R a bare task requires R at the step it starts and L at *every* earlier step. "
        "While L is still running, its formula at those steps depends on preconditions the tree "
        "remembered instead of re-checking, so the left side can be false at a step before R starts.",
        "No arrangement of the paper's nodes can check the left side at every step before R, so "
        "the sound construction keeps this U at run time: the tree gets a δMonitor under δMission "
        "(see *The runtime monitor* below) that lets SUCCESS through only when the trace so far "
        "satisfies Ψ. `--monitor never` refuses the mission instead (MissionGrammarError [M6/sound], "
        "suggesting `U L F (R)` or `F (∧ L (F R))`, which keep the order by the tree's shape).",
    ),
    UnsoundClass(
        "g-global-outlives", "A finished task's G GC is broken while the mission goes on", "b",
        _t(0, gc="G h") + _t(1, prc="p") + "∧ (F T0) (F T1)",
        "`G GC` in a general-form task runs to the end of the trace. Once T0 succeeds its F "
        "remembers the success and never ticks T0 again, so the literal tree stops checking GC "
        "while T1 is still working.",
        "A task's G constraints become obligations at its first success; its F (or the task "
        "itself, if it is still ticked) checks them every tick and treats a broken one as a "
        "failure (an F resets and retries).",
        theta=1,
    ),
    UnsoundClass(
        "g-holding-outlives", "A finished task's G HC is broken while the mission goes on", "b",
        _t(0, hc="G h") + _t(1, prc="p") + "∧ (T0) (F T1)",
        "`∧ Action (G HC)` requires HC from the step the action succeeds to the end of the trace; "
        "the literal tree checks HC only until then. (Under F the postcondition branch at the "
        "success step already satisfies the task, so G HC bites on a task the formula anchors.)",
        "As for G GC: G HC is guarded from the task's first success to the end.",
        theta=1,
    ),
)


def find_counterexample(cls: UnsoundClass, episodes: int = 5000, seed: int = 0) -> Episode | None:
    """A shrunk violating episode of the literal construction, or None if none was found."""
    m = cls.mission()
    rep = fuzz(m, episodes, "paper", seed=seed, disturb=0.1)
    if not rep.violations:
        return None
    _, ep = min(rep.violations, key=lambda v: len(v[1].states))
    return shrink(m, "paper", ep.states)


def sound_result(cls: UnsoundClass, episodes: int = 2000, seed: int = 0) -> FuzzReport | MissionGrammarError:
    """The sound construction on the class's mission: a fuzz report, or the refusal."""
    m = cls.mission()
    try:
        compile_mission(m, "sound")
    except MissionGrammarError as exc:
        return exc
    return fuzz(m, episodes, "sound", seed=seed, disturb=0.1)


def _table(m: Mission, ep: Episode) -> str:
    props = sorted({k for s in ep.trace for k in s})
    tree = compile_mission(m, "paper")
    statuses = [tree.tick(s).value for s in ep.states]
    table = evaluate(m.formula, ep.trace)
    rows = ["| step | " + " | ".join(props) + " | root (paper) | " + " | ".join(
        f"{name}" for name in m.definitions) + " | Ψ |",
        "|---:|" + "|".join(":-:" for _ in props) + "|:-:|" + "|".join(":-:" for _ in m.definitions) + "|:-:|"]
    for i, s in enumerate(ep.trace):
        cells = ["1" if s.get(p) else "·" for p in props]
        defs = ["✓" if table[f][i] else "✗" for f in m.definitions.values()]
        rows.append(f"| {i} | " + " | ".join(cells) + f" | {statuses[i]} | " + " | ".join(defs)
                    + f" | {'✓' if table[m.formula][i] else '✗'} |")
    return "\n".join(rows)


_INTRO = """\
# Soundness: where the paper's tree breaks its promise, and the repair

*Generated by `{command}`; regenerate after changing the compiler or the nodes.*

The paper promises that every trace on which the mission tree succeeds satisfies the
mission formula. Read literally, its construction does not keep that promise for every
mission its grammar allows. ltlfbt's soundness fuzzer (`ltlfbt verify`) found two kinds
of counterexample, in six classes below:

- **(a) anchoring**: a task the formula anchors at one step (a bare task, not under F:
  production M8 used directly) is witnessed by the tree at another step;
- **(b) G outlives the task**: a general-form task's `G GC` or `G HC` must hold to the
  end of the trace, but nothing ticks the task once its F remembers the success.

Each class shows a mission, a *shrunk* trace on which the literal tree (`--construction
paper`) returns SUCCESS at the last step while the formula is false (found by the fuzzer,
then minimised by replaying the tree on fewer steps and fewer true propositions), the
verdict of each task formula and of Ψ at each step (✓/✗, from the DP semantics), and
what the default construction (`sound`) does instead. Propositions: `g<i>` is task i's
postcondition, so `Action_<i>` equals it; `p`, `q`, `r`, `h` are conditions. In the
tables a `·` is false.

Both constructions halt (reset) a running child when a reactive composite stops ticking
it, as BehaviorTree.CPP's reactive nodes do; the paper leaves this open, and without it a
resumed task would claim a task constraint it never checked during the gap.

## Why the sound construction keeps the promise

Call a subtree's *anchor* the tick it first ran since its last reset. The invariant: when
a subtree returns SUCCESS at tick t, its formula holds at its anchor on every trace that
extends the first t+1 steps and keeps the G obligations registered so far. For a task this
is the PPA argument plus the late guard (postcondition reached mid-action ⇒ HC checked,
TC was checked every tick before, PrC at the anchor by the memory, which the action branch
consults on the task's first tick). Sticky failure means a task that failed never
succeeds at a later anchor. F floats (F ψ holds at every step before a step where ψ
holds), so any later anchor below an F is fine; ∧ starts both sides at its own anchor and
ticks them every tick; ∨ starts a non-floating right side only at its own anchor; U with
a floating right side holds at its anchor as soon as the right side does, so the left side
owes nothing; U with a bare right side is kept by the runtime monitor instead (or refused
with `--monitor never`). G constraints are the one part of a
task formula that later steps can falsify; they are guarded from the task's first success
until the mission ends. Formulas without G are closed under extension, so a witness stays
a witness.

The fuzzer is the check of that argument: `ltlfbt verify --random-missions 200` runs
random missions from M1–M8 (with general-form tasks), refuses none of them and must find
0 violations; the test suite does the same for ≥ 10⁴ episodes, `make chaos` for ≥ 10⁵
in all three worlds (tests/test_guard.py).
"""

_MONITOR = """## The runtime monitor (δMonitor)

For a shape no arrangement of the paper's nodes can keep — today exactly one, U with a bare
task on its right (class 4 above; the authors' own `P3 U P4` experiment) — a construction
*refuses* the subformula through one hook (`bt_engine.guard.Refusals.refuse`, the same for
the `sound` construction and any other), and instead of failing the compile the tree is
built with the literal shape for it and one extra node just below δMission:

```
◇ δMission  time limit 1000
└── ◇ δMonitor  Ψ checked at run time for 1 subformula the tree cannot keep
    └── → U
        ├── ◇ δPPATask  T0 …
        └── ◇ δPPATask  T1 …
```

δMonitor ticks its child, then feeds the state of the tick to the incremental LTLf monitor
(`bt_engine.monitor.Monitor`, formula progression), reading each action atom `Action_X` as
X's postcondition — exactly what the tree records in its trace. Then:

| child returns | verdict on the trace so far | δMonitor returns |
|---|---|---|
| SUCCESS | Ψ holds | SUCCESS |
| SUCCESS | Ψ does not hold yet, a continuation may satisfy it | RUNNING (the child is ticked on) |
| SUCCESS or RUNNING | final: no continuation can satisfy Ψ | FAILURE |
| RUNNING | not final | RUNNING |
| FAILURE | — | FAILURE |

So every SUCCESS of the root is a trace that satisfies Ψ, by construction; the price is a
progression step per tick (docs/benchmarks.md, *tick*) and runs the tree gives up or
finishes later than the formula would allow (the table below). The node is drawn in every
export (ASCII, DOT/SVG — a bold purple diamond —, JSON with the formula, the kept
subformulas and the last verdict) and in `ltlfbt watch`; `ltlfbt lint` reports each kept
subformula (`runtime-monitor`) with the reason. `--monitor always` puts it on any tree
(the literal `paper` tree included: then it has no violation either); `--monitor never`
restores the refusal.
"""

_NOTATION = """## The authors' notation

The authors' LTLf2BT code (github.com/aadeshnpn/LTLf2BT, the paper's published code; the
corpus with file and line is tests/authors_corpus.py) writes PPA tasks in two forms the
paper's Eq. (PPATask) does not, and ltlfbt reads both, with a note each time (`ltlfbt
compile` prints it on stderr, `ltlfbt lint` reports `authors-notation` and shows the
`normalised-mission` it compiled):

- **the action atom is the postcondition**: `(G(d) & b) | ((G(d) & a) & (c U (b & G(d))))`
  uses `b` both as PoC and as the action's atom. It is read as `Action_b`. The meaning is
  the same: every trace the tree records has `Action_b` ⇔ b.
- **G(GC) outside the disjunction**: `G(c) & (a | (b & (d U (a & G(c)))))` is distributed,
  `(G(c) & a) | ((G(c) & b) & (d U (a & G(c))))` (A ∧ (B ∨ C) ≡ (A ∧ B) ∨ (A ∧ C)). No
  mission ∧ has a G or a proposition as its left operand, so the form is never ambiguous.

Their formulas are flloat syntax; infix notation reads it as flloat does (`->`, `<->`, `R`,
`WX`, `last`; U and R chains grouped to the right; `true`/`false` in any case; `end`,
which flloat does not implement, refused) — docs/lint.md § Notation. All 7 tasks and 7
missions of the corpus compile as written; their 98 LTLf string literals read as flloat
reads them (tests/test_flloat.py).
"""

_DIRECTIONS = """## Both directions: failures on satisfying traces

The promise is one-way: a SUCCESS is a satisfying trace. The authors' experiments also
count the other direction — the tree FAILS on a trace that satisfies the formula (it gave
up a mission the trace would have satisfied). That is a measure, not a bug: a tree decides
with what it has seen, a formula is judged on the whole trace. The fuzzer counts it
(`ltlfbt verify` prints *failures on satisfying traces*) in three worlds: `random` (the
default: per-proposition flip rates, actions that make their postconditions true,
disturbances, planner failures), `fair` (every proposition a fair coin every tick, as the
authors drive their trees) and `slow` (flips with probability 0.03, effective actions,
rare disturbances). A violation is a SUCCESS on a trace that breaks Ψ.

Missions: the shipped c2h and key-door; the authors' `T1 U T2` (ppamission.py:434, bare
task right of U: the sound tree has a δMonitor) and `F(T1) U F(T2)` (test_ppatask_mission.py:293),
both as written in the authors' notation; and {k} random missions from M1–M8 × {n}
episodes. Time limit 80 ticks, T_TaskMax 30; {episodes} episodes per row.

{table}
Reading the table: the `sound` rows have 0 violations everywhere; the `paper` rows have
violations only on the random missions (bare tasks in ∨ and U, G constraints: the classes
above) — on the shipped missions and the authors' two both trees behave alike (on the
authors' `T1 U T2` the δMonitor never had to hold a success back in these runs). Failures
on satisfying traces are frequent in fair-coin worlds (a condition the tree checks flips
back and forth, so a task fails that the formula, judged on the whole trace, would have
let pass) and rarer in slowly changing ones.
"""

# The authors' missions for the table, as written (tests/authors_corpus.py has the provenance).
_T1 = "G(gc1) & (poc1 | (prc1 & (tc1 U ((poc1) & G(gc1)))))"
_T2 = "G(gc2) & (poc2 | (prc2 & (tc2 U ((poc2) & G(gc2)))))"
_CHEESE = "(G (t) & c) | ((G(t) & p) & (a U (c & G(t))))"
_HOME = "(G (t) & h) | ((G(t) & c) & (a U (h & G(t))))"
DIRECTION_MISSIONS: tuple[tuple[str, str], ...] = (
    ("c2h", "missions/c2h.toml"),
    ("keydoor", "missions/keydoor.toml"),
    ("authors T1 U T2", f"({_T1}) U ({_T2})"),
    ("authors F(C) U F(H)", f"(F({_CHEESE})) U (F({_HOME}))"),
)


def directions(episodes: int = 1000, random_missions: tuple[int, int] = (100, 20)) -> str:
    """The both-directions section of docs/soundness.md."""
    from .fuzz import direction_table

    ms = [(name, load_mission(spec, time_limit=80, t_task_max=30)) for name, spec in DIRECTION_MISSIONS]
    table = direction_table(ms, ("sound", "paper"), episodes=episodes, random_missions=random_missions)
    k, n = random_missions
    return _DIRECTIONS.format(table=table, episodes=episodes, k=k, n=n)



def render_markdown(episodes: int = 5000, command: str = "python -m bt_engine.soundness",
                    direction_episodes: int = 1000) -> str:
    """docs/soundness.md."""
    out = [_INTRO.format(command=command)]
    for i, cls in enumerate(CLASSES, 1):
        m = cls.mission()
        out.append(f"## {i}. ({cls.kind}) {cls.title}\n")
        out.append(f"Key: `{cls.key}`. Mission (θ = {cls.theta}):\n\n```\n{cls.text}\n```\n")
        out.append(cls.why + "\n")
        ep = find_counterexample(cls, episodes)
        if ep is None:
            out.append(f"**No counterexample found in {episodes} episodes** of the literal tree.\n")
        else:
            out.append(f"Shrunk counterexample ({len(ep.trace)} steps; the literal tree succeeds at step "
                       f"{len(ep.trace) - 1}, Ψ is false at step 0):\n")
            out.append(_table(m, ep) + "\n")
        out.append(f"**Repair.** {cls.repair}\n")
        res = sound_result(cls, episodes)
        if isinstance(res, MissionGrammarError):
            first = str(res).splitlines()[0]
            out.append(f"Sound construction: refused —\n\n```\n{first}\n```\n")
        else:
            kept = " (kept by the δMonitor)" if compile_mission(m, "sound").root.children[0].kind == "monitor" else ""
            out.append(f"Sound construction on the same mission{kept}: {res.summary()}.\n")
    out.append("## The shipped missions\n")
    for path in ("missions/c2h.toml", "missions/keydoor.toml"):
        m = load_mission(path, time_limit=80, t_task_max=30)
        for c in ("sound", "paper"):
            rep = fuzz(m, episodes, c)
            out.append(f"- `{path}`, {c}: {rep.summary()}")
    out.append(
        "\nNeither shipped mission has a bare task or a G constraint, so both constructions are "
        "sound on them; the differences show on the wider grammar.\n"
    )
    out += [_MONITOR, _NOTATION, directions(direction_episodes)]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Print docs/soundness.md."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=5000)
    a = ap.parse_args(argv)
    cmd = "python -m bt_engine.soundness" + (f" --episodes {a.episodes}" if a.episodes != 5000 else "")
    sys.stdout.write(render_markdown(a.episodes, cmd))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

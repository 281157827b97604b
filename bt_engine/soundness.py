"""Where the paper's literal construction breaks its promise, and the evidence.

Each :class:`UnsoundClass` is a mission shape the grammar allows on which the literal
tree (``--construction paper``) can succeed on a trace that violates the formula. The
fuzzer finds a violation, :func:`bt_engine.fuzz.shrink` minimises it, and the sound
construction is run on the same mission to show the repair (or the refusal). Each
:class:`RecoverShape` is a mission shape on which the ``recover`` construction re-opens
finished tasks, fuzzed to check that re-opening keeps the promise.
``python -m bt_engine.soundness`` writes docs/soundness.md from these.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

from .compiler import compile_mission
from .errors import MissionGrammarError
from .fuzz import Episode, FuzzReport, fuzz, fuzz_random, shrink
from .mission import Mission, load_mission
from .printer import to_infix
from .semantics import evaluate
from .status import Status

__all__ = [
    "CLASSES", "RECOVER_SHAPES", "RecoverShape", "UnsoundClass", "find_counterexample", "knock_key_states",
    "recover_result", "render_markdown", "sound_result",
]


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


@dataclass(frozen=True, slots=True)
class RecoverShape:
    """A mission shape on which the ``recover`` construction re-opens finished tasks."""

    key: str
    title: str
    text: str
    theta: int = 1

    def mission(self) -> Mission:
        """The shape's mission, with short limits for fuzzing."""
        return load_mission(self.text, theta=self.theta, time_limit=60, t_task_max=20)


def _needs(i: int, *earlier: int, tc_only: bool = False, **kw: str) -> str:
    """Task i whose task constraint (and precondition, unless ``tc_only``) needs g<j> of each earlier j."""
    need = " ".join(f"g{j}" for j in earlier)
    cond = f"g{earlier[0]}" if len(earlier) == 1 else "∧ " + need
    return _t(i, prc=kw.pop("prc", "true" if tc_only else cond), tc=cond, **kw)


RECOVER_SHAPES: tuple[RecoverShape, ...] = (
    RecoverShape("u-left", "U: the later task needs the earlier one's postcondition (Ψ^KD's shape)",
                 _t(0, prc="p") + _needs(1, 0) + "U (F T0) (F T1)"),
    RecoverShape("u-chain", "U right-nested: two links, as ψDoor and ψPrize in Ψ^KD",
                 _t(0, prc="p") + _needs(1, 0) + _needs(2, 0, 1) + "U (F T0) (U (F T1) (F T2))"),
    RecoverShape("and", "∧: both sides run together, the right one needs the left's postcondition",
                 _t(0, prc="p") + _needs(1, 0) + "∧ (F T0) (F T1)"),
    RecoverShape("or-provider", "∨ on the provider's side, under an F: the δF that remembers is re-opened",
                 _t(0, prc="p") + _t(2, prc="q") + _needs(1, 0, tc_only=True) + "U (F (∨ (F T0) (F T2))) (F T1)"),
    RecoverShape("or-consumer", "∨ on the consumer's side",
                 _t(0, prc="p") + _needs(1, 0) + _needs(2, 0, tc_only=True) + "U (F T0) (F (∨ (F T1) (F T2)))"),
    RecoverShape("nested-f", "nested F: the outer δF remembers the success, so it is the one re-opened",
                 _t(0, prc="p") + _t(2, prc="q") + _needs(1, 0) + "U (F (∧ (F T0) (F T2))) (F T1)"),
    RecoverShape("g-provider", "a provider with G GC and G HC: its obligations end with the old witness",
                 "T0 := ∨ (∧ G h g0) (∧ (∧ G h p) (U true (∧ Action_0 G h)));\n" + _needs(1, 0)
                 + "U (F T0) (F T1)", theta=2),
    RecoverShape("bare-consumer", "a bare task inside an F needs an earlier task's postcondition",
                 _t(0, prc="p") + _needs(1, 0, tc_only=True) + _t(2, prc="q") + "U (F T0) (F (∧ (T1) (F T2)))"),
    RecoverShape("provider-right-of-u", "the provider is the right side of a U with a bare left side",
                 _t(2, prc="q") + _t(0, prc="p") + _needs(1, 0) + "∧ (U (T2) (F T0)) (F T1)", theta=2),
    RecoverShape("bare-provider", "a bare provider: no δF remembers it, the tree re-runs it by itself; no link",
                 _t(0, prc="p") + _needs(1, 0) + "U (T0) (F T1)"),
)


def recover_result(shape: RecoverShape, episodes: int = 2000, seed: int = 0, construction: str = "recover") -> FuzzReport:
    """A construction (default ``recover``) fuzzed on the shape's mission."""
    return fuzz(shape.mission(), episodes, construction, seed=seed, disturb=0.1)  # type: ignore[arg-type]


def knock_key_states() -> list[dict[str, bool]]:
    """Scripted key-door states: ψKey stacks the key, the key is knocked off while ψDoor
    runs (KeyStacked false, ticks 3–4), ψKey stacks it again, then door and prize."""
    base = {"NoErr": True, "IsKeyDoor": True, "VisibleKeyDoor": True, "PrizeVisible": True}
    key, door, prize = {"KeyStacked": True}, {"KeyDoorPassive": True}, {"PrizePassive": True}
    return [base, base | key, base | key, base, base, base | key, base | key | door, base | key | door | prize]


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

*Generated by `{command} > docs/soundness.md && python -m bt_engine.prove --write docs/soundness.md` (the second puts
the proved section first); regenerate after changing the compiler or the nodes.*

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
*refuses* the subformula through one hook (`bt_engine.guard.Refusals.refuse`, the same
for `sound` and `recover`, which share one builder, and for any other construction), and instead of failing the compile the tree is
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
task right of U: the sound and recover trees have a δMonitor) and `F(T1) U F(T2)`
(test_ppatask_mission.py:293), both as written in the authors' notation; and {k} random missions from M1–M8 × {n}
episodes. Time limit 80 ticks, T_TaskMax 30; {episodes} episodes per row.

{table}
Reading the table: the `sound` and `recover` rows have 0 violations everywhere (for
recover the random missions are linked, `link_tasks`); the `paper` rows have violations
only on the random missions (bare tasks in ∨ and U, G constraints: the classes above) —
on the shipped missions and the authors' two the trees behave alike or nearly (recover
differs only where it re-opens a finished task; on the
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
    table = direction_table(ms, ("sound", "recover", "paper"), episodes=episodes, random_missions=random_missions)
    k, n = random_missions
    return _DIRECTIONS.format(table=table, episodes=episodes, k=k, n=n)


_RECOVER = """\
## recover: re-opening a finished task, and why a success still satisfies the formula

`--construction recover` (or `construction = "recover"` in a mission file, or
`bt.compile_mission(m, construction="recover")`) is the sound construction plus
mission-level back-chaining, in the spirit of the PPA and implicit-sequence practice of
Colledanchise & Ögren (*Behavior Trees in Robotics and AI*, §3.2, §3.5): an action whose
postcondition a disturbance has undone is run again. Where the paper stops — a key
knocked off during the door task is unrecoverable, because ψKey's δF remembers its
success and "an important check is lost" — recover re-runs ψKey, with its precondition
checked afresh, and then retries ψDoor.

**The rule.** When the child of a δF (call it *D*) fails at tick t:

1. every task below D that failed at t must have failed only for want of a *needed
   condition*: its precondition (not yet remembered by its δF PrC) or its task
   constraint was false, while its global constraint, holding constraint, action and G
   obligations were fine — otherwise re-running an earlier task cannot help, and nothing
   is re-opened;
2. each false conjunct of those conditions must be a conjunct of the postcondition of a
   *provider*: a task outside D that has succeeded since its last reset and whose action
   branch could start now (its GC and PrC hold: re-running it otherwise only spends a
   reset); of several, the one that succeeded last;
3. the *target* is the outermost δF above the provider, and below the branch point of
   the provider and D, that remembers its success; it must have a reset left.

If all hold, each target is **re-opened**: its memory is cleared, its child reset, one of
its θ resets spent, and it returns RUNNING (so the provider runs again within its own
θ). D resets its child without spending a reset of its own, waits (RUNNING, ticking
nothing below) until every target has succeeded again, then runs its child anew — the
failed task is retried. If a target, or a δF between it and the branch point, fails for
good, D stops waiting and goes on as the sound δF does. In every other case the δF *is*
the sound δF. With θ = 0 recover is the sound tree. Matching is syntactic, per conjunct
(`KeyStacked` in ψDoor's `TC` is ψKey's `PoC`); `ltlfbt compile --construction recover`
shows each task's links (`↺ KeyStacked ⇐ psi_key`).

**Why every success still satisfies the formula.** The sound argument above is about
statuses and memories; recover adds one transition and one retry, and neither gives a
subtree a success its formula does not back.

- *A re-open is a transition the sound δF already makes.* When a finished task's G
  obligation breaks, the sound δF clears its memory, resets its child, spends a reset
  and returns RUNNING. A re-open is the same transition with another trigger, and the
  argument for δF never used the trigger: every SUCCESS the δF returns afterwards comes
  from a new success of its child, whose anchor is later than the δF's own anchor, and
  F ψ holding at a later step holds at every earlier one (F floats). So F ψ still holds
  at the δF's anchor whenever it says SUCCESS. Its parents see a child go from SUCCESS
  back to RUNNING, which reactive composites already meet (a sequence halts and later
  restarts what is right of it; a selector keeps the child that does not fail; a
  parallel waits), each with its own argument unchanged.
- *No memory keeps a claim on the old witness.* The only memories in a mission tree are
  the δF memories (and, inside tasks, the PrC memory and the witness, which the reset
  clears). The target is the outermost remembering δF below the branch point; every δF
  above the branch point is an ancestor of D, which is being ticked, so none of them
  remembers anything. After the re-open nothing in the tree rests on the provider's old
  success — in particular not its G obligations (G GC, G HC registered at that
  success): the formula no longer needs them, because any later success of the target
  rests on a new witness whose obligations are guarded from the new success on.
- *The tick of the re-open.* The target said SUCCESS earlier in the same tick, but D
  returns RUNNING, and a RUNNING child never lets its parent succeed (a sequence or
  selector returns the status of the child that decides, a parallel needs every child's
  SUCCESS, a δF passes RUNNING), so the root cannot succeed on the stale status; from
  the next tick every status is computed anew.
- *The retry is an F retry.* D's reset of its child and the later fresh start are what
  the sound δF does on any failure; F floats, so a later anchor of D's child is fine. It
  spends none of D's resets, but every recovery spends a reset of a target, so the
  number of recoveries stays bounded by θ per δF (and everything by the time limit).

**Shapes.** Nothing beyond what the sound construction cannot keep (U with a bare
right operand) has to be refused, and that refusal goes through the same hook
(`Refusals.refuse`), so a recover tree gets the δMonitor for it just as a sound one does
(*The runtime monitor* below). A re-opened node is always a δF, whose formula floats; a
bare task (anchored) is never re-opened — no δF remembers it, and its reactive parent
re-ticks it anyway — and a failed bare task is retried only through a δF above it, which
re-anchors that whole child exactly as the sound δF's retry does; a bare task with no δF
above it keeps its sticky failure. For U: its right operand floats (the rest is kept by
the δMonitor), and U L R then holds at its anchor as soon as R does, so re-running a task
of L (the sequence halts R and restarts it afterwards) owes L nothing; the U-right-U
extension is the same. For ∧ both sides keep their anchors; for ∨ the sound selector still never
starts a non-floating alternative late, also after a re-opened alternative fails.

The check of this argument is the fuzzer, on the shapes below (each re-opens in a
different context), on the shipped missions, and on random missions from M1–M8 whose
tasks need the postconditions of tasks the mission orders before them
(`bt_engine.fuzz.link_tasks`; `ltlfbt verify --random-missions K --construction
recover` links them by default). `make chaos` runs ≥ 10⁵ such episodes and 10⁴ per
shape (`tests/test_recover.py`); the normal suite runs a few thousand. Random missions
re-open rarely — most of their random conditions are nothing an earlier task makes true,
or the earlier task has not run yet — so the shapes carry most of the re-openings. The
last chaos run (2026-12-15, `LTLFBT_CHAOS=1 pytest tests/test_recover.py -m chaos`, 8
minutes on 2 shared cores): 110 560 episodes over 7000 random linked missions (1472
refused: that run predates the δMonitor, which now keeps them), 0 violations, 351 re-openings; 10⁴ episodes per shape, 0 violations, 274 to
1592 re-openings per shape (none for `bare-provider`, as it must be).
"""


def _knock_table() -> str:
    """The scripted knocked-key run, sound and recover side by side."""
    m = load_mission("missions/keydoor.toml")
    sound, rec = compile_mission(m, "sound"), compile_mission(m, "recover")
    props = ("KeyStacked", "KeyDoorPassive", "PrizePassive")
    rows = ["| tick | " + " | ".join(props) + " | root (sound) | root (recover) | recover: what the δF do |",
            "|---:|" + ":-:|" * len(props) + ":-:|:-:|:--|"]
    for i, st in enumerate(knock_key_states()):
        a = sound.tick(st).value if not sound.done or i == 0 else f"({sound.status.value})"
        b = rec.tick(st).value
        notes = "; ".join(f"{rec.by_id[k].children[0].name}: {v.removeprefix('↺ ')}" for k, v in rec.notes().items())
        rows.append(f"| {i} | " + " | ".join("1" if st.get(p) else "·" for p in props) + f" | {a} | {b} | {notes} |")
    return "\n".join(rows)


def render_recover(episodes: int = 5000) -> str:
    """The recover section of docs/soundness.md."""
    out = [_RECOVER]
    out.append("### The knocked key, scripted\n")
    out.append(
        "`missions/keydoor.toml`, every other proposition true (NoErr, IsKeyDoor, VisibleKeyDoor, "
        "PrizeVisible); the key is stacked at tick 1 and knocked off at tick 3, while ψDoor runs "
        "(`bt_engine.soundness.knock_key_states`, the unit test's sequence). The sound tree retries "
        "ψDoor, whose precondition then finds no key, and fails; recover re-opens ψKey's δF (its one "
        "reset), ψKey stacks the key again, ψDoor starts over:\n")
    out.append(_knock_table() + "\n")
    out.append(f"### The shapes, fuzzed ({episodes} episodes each, disturbance 0.1 per tick)\n")
    out.append("| shape | mission | recover | sound (for comparison) |\n|---|---|---|---|")
    for sh in RECOVER_SHAPES:
        formula = sh.text.rsplit(";", 1)[-1].strip()
        r, q = recover_result(sh, episodes), recover_result(sh, episodes, construction="sound")
        out.append(f"| `{sh.key}`: {sh.title} (θ = {sh.theta}) | `{formula}` | {r.summary()} | "
                   f"successes {q.successes}, violations {len(q.violations)} |")
    out.append("\nTasks are `T<i> := ∨ (∧ GC g<i>) (∧ (∧ GC PrC) (U TC (∧ Action_<i> HC)))`; a task that "
               "needs g<j> has it as TC and (mostly) PrC; the full texts are `RECOVER_SHAPES` in "
               "`bt_engine/soundness.py`.\n")
    rnd = fuzz_random(max(1, episodes // 25), 25, "recover", seed=1, general=0.5)
    out.append(f"Random linked missions from M1–M8 (recover): {rnd.summary()}.\n")
    return "\n".join(out)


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
    out.append(render_recover(episodes))
    out.append("## The shipped missions\n")
    for path in ("missions/c2h.toml", "missions/keydoor.toml"):
        m = load_mission(path, time_limit=80, t_task_max=30)
        for c in ("sound", "paper", "recover"):
            rep = fuzz(m, episodes, c)
            out.append(f"- `{path}`, {c}: {rep.summary()}")
    out.append(
        "\nNeither shipped mission has a bare task or a G constraint, so all three constructions are "
        "sound on them; the differences show on the wider grammar. Both have a link (ψHome's PrC "
        "needs Cheese; ψDoor needs KeyStacked, ψPrize KeyDoorPassive), so recover re-opens on both.\n"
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

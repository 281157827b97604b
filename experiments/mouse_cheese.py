"""The paper's two mouse-and-cheese planner studies (§6.2 and §6.3) on the compiled Ψ^C2H tree.

Every episode runs the behavior tree compiled from ``missions/c2h.toml`` (one tree per
process, ``tree.reset()`` between episodes) with both action nodes bound to planners:

1. *policy iteration* (:mod:`planners.policy_iteration`): for each setting
   ``(r_other, r_good, r_fire, p_in)`` of the paper's grid, the Cheese-task and Home-task
   policies, then ``episodes`` (default 512) episodes;
2. *BT feedback* (:mod:`planners.bt_feedback`): per ``p_in``, ``runs`` independent learning
   runs of ``ξ`` episodes from the learning start, each followed by ``inference``
   episodes from random starts with the learned tables (no more updates).

**Episode** (planners/c2h_runner.py). The mouse is put on its start cell; then, until the root halts: the tree
ticks on the state; the planner of the running action node commands a move on the
world's motor during its poll (a goal cancelled in the same tick withdraws its move); the
world executes it with the slip model (no command: the mouse stays) and gives the next
state. δMission fails the root at tick ``time_limit`` (50), so a trace has at most 51
states. The *trace length* is the number of ticks (= states in the trace). An episode
that entered the fire fails two ticks later (δF retries once, θ = 1, and the retry fails
at once because the mouse is still in the fire): the *fire* outcome; a failure at the
time limit is the *timeout* outcome.

**Checking.** Every successful trace — the per-tick states with ``Action_X`` ⇔ X's
postcondition, exactly what ``tree.record()`` stores — is checked against Ψ^C2H with
``bt_engine.holds``; a success that fails the check is a *violation* (there must be none).
``holds`` reads only the formula's atoms (Cheese, Fire, Home, Action_Cheese,
Action_Home), so verdicts are memoised on the trace's projection onto those atoms: two
traces with the same projection get the same verdict from ``holds``. ``--no-memo`` turns
the memo off.

**Starts.** The paper does not say where the policy-iteration episodes start: they start
on a cell drawn uniformly from the 15 cells other than the fire (as the inference episodes
of §6.3, which the paper compares them with); ``--start CELL`` fixes one. The learning
runs start on the paper's ``s_(3,0)``, read with 0-based indices as ``s41`` (1-based
row 4, column 1; the paper's other coordinates are 1-based but have no 0, see
``docs/mouse-cheese.md``).

**Randomness.** Each setting (and each learning run) draws from its own ``random.Random``
seeded by the string of the global seed and the setting's parameters: results do not
depend on ``--workers`` or on which other settings run.

**Running it.** ``ltlfbt experiment mouse-cheese [options]`` (experiments/cli.py, which
imports this module; this module imports no command-line code).
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import random
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bt_engine.errors import LtlfbtError
from planners.bt_feedback import FLOOR, MU, BTFeedbackLearner
from planners.c2h_runner import DEFAULT_MISSION, C2HRunner, Outcome
from planners.policy_iteration import GAMMA, PolicyPlanner, Rewards, solve_many
from sim.gridworld import (
    CELLS,
    FIRE_CELL,
    N_CELLS,
    GridWorld,
    cell_index,
)

__all__ = [
    "Config",
    "PAPER_P_IN",
    "PAPER_R_FIRE",
    "PAPER_R_GOOD",
    "PAPER_R_OTHER",
    "run",
    "write_csv",
]


# The paper's grid (§6.2): r_other ∈ {−1.5, −1.4, …, −0.2, −0.1, −0.04} (16 values),
# r_good ∈ {0.1, 0.5, 1, 2, 5, 10}, r_fire ∈ {−10, −5, −2, −1, −0.5, −0.1},
# p_in ∈ {0.4, 0.45, …, 0.95} (12 values): 6912 settings.
PAPER_R_OTHER = tuple(round(-1.5 + 0.1 * i, 2) for i in range(15)) + (-0.04,)
PAPER_R_GOOD = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0)
PAPER_R_FIRE = (-10.0, -5.0, -2.0, -1.0, -0.5, -0.1)
PAPER_P_IN = tuple(round(0.4 + 0.05 * i, 2) for i in range(12))

QUICK_R_OTHER = (-1.5, -0.5, -0.04)
QUICK_R_GOOD = (1.0, 10.0)
QUICK_R_FIRE = (-10.0, -0.1)
QUICK_P_IN = (0.4, 0.6, 0.8, 0.95)

LEARN_START = cell_index(4, 1)  # the paper's s_(3,0), 0-based → s41
STARTS = tuple(i for i in range(N_CELLS) if i != FIRE_CELL)

CSV_COLUMNS = (
    "study", "r_other", "r_good", "r_fire", "p_in", "gamma", "start", "run", "mu", "xi", "floor",
    "time_limit", "episodes", "successes", "success_probability", "mean_trace_length",
    "mean_success_trace_length", "fire_probability", "timeout_probability", "violations",
    "cheese_policy", "home_policy",
)
"""``cheese_policy``/``home_policy``: the policy-iteration policies, one letter per cell
s11 … s44 (u d l r; the goal and fire cells are terminal and show ``u``)."""


@dataclass(frozen=True)
class Config:
    """Everything a run of both studies depends on."""

    r_other: tuple[float, ...] = PAPER_R_OTHER
    r_good: tuple[float, ...] = PAPER_R_GOOD
    r_fire: tuple[float, ...] = PAPER_R_FIRE
    p_in: tuple[float, ...] = PAPER_P_IN
    episodes: int = 512
    gamma: float = GAMMA
    start: int | None = None  # None: uniform over the non-fire cells
    learn_p_in: tuple[float, ...] = PAPER_P_IN
    learning_runs: int = 50
    xi: int = 200
    inference: int = 50
    mu: float = MU
    floor: float = FLOOR
    learn_start: int = LEARN_START
    greedy_inference: bool = False
    seed: int = 0
    mission: Path = DEFAULT_MISSION
    construction: str = "sound"
    memo: bool = True
    studies: tuple[str, ...] = ("policy-iteration", "learning")
    subset: int = 0
    """With ``subset = k > 0`` only k policy-iteration settings drawn uniformly (seeded) from
    the grid run (for benchmarks); 0 runs the whole grid."""

    @classmethod
    def quick(cls, **kw: Any) -> Config:
        """A small grid and few runs: the whole thing in seconds."""
        base = dict(r_other=QUICK_R_OTHER, r_good=QUICK_R_GOOD, r_fire=QUICK_R_FIRE, p_in=QUICK_P_IN,
                    episodes=64, learn_p_in=QUICK_P_IN, learning_runs=5)
        base.update(kw)
        return cls(**base)

    def grid(self) -> list[tuple[float, Rewards]]:
        """The policy-iteration settings that run, as (p_in, rewards)."""
        full = [(p, Rewards(o, g, f)) for p in self.p_in
                for o, g, f in itertools.product(self.r_other, self.r_good, self.r_fire)]
        if 0 < self.subset < len(full):
            keep = sorted(random.Random(f"{self.seed}/subset").sample(range(len(full)), self.subset))
            full = [full[i] for i in keep]
        return full

    @property
    def settings(self) -> int:
        n = len(self.r_other) * len(self.r_good) * len(self.r_fire) * len(self.p_in)
        return min(n, self.subset) if self.subset > 0 else n

    def total_episodes(self) -> int:
        n = 0
        if "policy-iteration" in self.studies:
            n += self.settings * self.episodes
        if "learning" in self.studies:
            n += len(self.learn_p_in) * self.learning_runs * (self.xi + self.inference)
        return n


# ---------------------------------------------------------------- the studies (worker side)


_RUNNER: C2HRunner | None = None


def _init_worker(mission: str, construction: str, memo: bool) -> None:
    global _RUNNER
    _RUNNER = C2HRunner(mission, construction, memo)


def _runner() -> C2HRunner:
    assert _RUNNER is not None, "worker not initialised"
    return _RUNNER


def _fmt(x: float) -> str:
    return f"{x:g}"


class _Tally:
    __slots__ = ("n", "succ", "ticks", "succ_ticks", "fire", "timeout", "viol")

    def __init__(self) -> None:
        self.n = self.succ = self.ticks = self.succ_ticks = self.fire = self.timeout = self.viol = 0

    def add(self, o: Outcome) -> None:
        self.n += 1
        self.ticks += o.ticks
        if o.success:
            self.succ += 1
            self.succ_ticks += o.ticks
            self.viol += o.violation
        elif o.fire:
            self.fire += 1
        else:
            self.timeout += 1

    def row(self, **params: Any) -> dict[str, Any]:
        n = max(self.n, 1)
        return {
            **params,
            "episodes": self.n,
            "successes": self.succ,
            "success_probability": self.succ / n,
            "mean_trace_length": self.ticks / n,
            "mean_success_trace_length": self.succ_ticks / self.succ if self.succ else math.nan,
            "fire_probability": self.fire / n,
            "timeout_probability": self.timeout / n,
            "violations": self.viol,
        }


def _pi_chunk(job: tuple[Config, float, tuple[Rewards, ...]]) -> list[dict[str, Any]]:
    """Policy iteration + episodes for several reward triples at one p_in."""
    cfg, p_in, rewards = job
    runner = _runner()
    rows = []
    seq = bytearray()
    for r, (pc, ph) in zip(rewards, solve_many(list(rewards), p_in, cfg.gamma)):
        rng = random.Random(f"{cfg.seed}/pi/{_fmt(r.other)}/{_fmt(r.good)}/{_fmt(r.fire)}/{_fmt(p_in)}/{_fmt(cfg.gamma)}")
        world = GridWorld(p_in, rng=rng)
        runner.bind(PolicyPlanner(pc, world.motor), PolicyPlanner(ph, world.motor))
        tally = _Tally()
        fixed = cfg.start
        n_starts = len(STARTS)
        for _ in range(cfg.episodes):
            start = fixed if fixed is not None else STARTS[int(rng.random() * n_starts)]
            tally.add(runner.episode(world, start, seq))
        rows.append(tally.row(
            study="policy-iteration", r_other=r.other, r_good=r.good, r_fire=r.fire, p_in=p_in, gamma=cfg.gamma,
            start=CELLS[cfg.start] if cfg.start is not None else "random", time_limit=runner.mission.time_limit,
            cheese_policy="".join("udlr"[a] for a in pc), home_policy="".join("udlr"[a] for a in ph),
        ))
    return rows


def _learn_run(job: tuple[Config, float, int]) -> list[dict[str, Any]]:
    """One learning run of ξ episodes, then inference with the learned tables."""
    cfg, p_in, run = job
    runner = _runner()
    rng = random.Random(f"{cfg.seed}/learn/{_fmt(p_in)}/{run}/{_fmt(cfg.mu)}/{_fmt(cfg.floor)}")
    world = GridWorld(p_in, rng=rng)
    learner = BTFeedbackLearner(world.motor, rng, cfg.mu, cfg.floor)
    runner.bind(learner.cheese, learner.home)
    seq = bytearray()
    learn = _Tally()
    for _ in range(cfg.xi):
        learner.new_episode()
        o = runner.episode(world, cfg.learn_start, seq)
        learner.learn(o.cheese, o.success)
        learn.add(o)
    if cfg.greedy_inference:
        runner.bind(PolicyPlanner(learner.cheese.table.argmax(axis=1), world.motor),
                    PolicyPlanner(learner.home.table.argmax(axis=1), world.motor))
    infer = _Tally()
    for _ in range(cfg.inference):
        learner.new_episode()
        infer.add(runner.episode(world, STARTS[int(rng.random() * len(STARTS))], seq))
    common = dict(p_in=p_in, run=run, mu=cfg.mu, xi=cfg.xi, floor=cfg.floor, time_limit=runner.mission.time_limit)
    return [
        learn.row(study="learning", start=CELLS[cfg.learn_start], **common),
        infer.row(study="inference", start="random", **common),
    ]


def _job(job: tuple[str, Any]) -> tuple[int, list[dict[str, Any]], tuple[int, int]]:
    kind, payload = job
    runner = _runner()
    c0, h0 = runner.checks, runner.holds_calls
    rows = _pi_chunk(payload) if kind == "pi" else _learn_run(payload)
    episodes = sum(r["episodes"] for r in rows)
    return episodes, rows, (runner.checks - c0, runner.holds_calls - h0)


def _jobs(cfg: Config, chunk: int = 24) -> list[tuple[str, Any]]:
    jobs: list[tuple[str, Any]] = []
    if "learning" in cfg.studies:
        jobs += [("learn", (cfg, p, k)) for p in cfg.learn_p_in for k in range(cfg.learning_runs)]
    if "policy-iteration" in cfg.studies:
        by_p: dict[float, list[Rewards]] = {}
        for p, r in cfg.grid():
            by_p.setdefault(p, []).append(r)
        for p, triples in by_p.items():
            for i in range(0, len(triples), chunk):
                jobs.append(("pi", (cfg, p, tuple(triples[i:i + chunk]))))
    return jobs


# ---------------------------------------------------------------- driver


@dataclass
class Result:
    """What :func:`run` gives back: the rows (CSV and figures), counts and timing."""

    config: Config
    rows: list[dict[str, Any]] = field(default_factory=list)
    checks: int = 0
    holds_calls: int = 0
    wall: float = 0.0
    workers: int = 1

    @property
    def violations(self) -> int:
        return sum(int(r["violations"]) for r in self.rows)

    def study(self, name: str) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["study"] == name]


def run(cfg: Config, workers: int = 1, progress: Callable[[int], None] | None = None) -> Result:
    """Run the configured studies on ``workers`` processes (spawn; 1 = in this process)."""
    t0 = time.perf_counter()
    res = Result(cfg, workers=workers)
    jobs = _jobs(cfg)
    # Large jobs first so that the pool does not end on one long straggler.
    jobs.sort(key=lambda j: 0 if j[0] == "pi" else 1)
    if workers <= 1:
        _init_worker(str(cfg.mission), cfg.construction, cfg.memo)
        results: Iterable = map(_job, jobs)
        pool = None
    else:
        import multiprocessing as mp

        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")  # tiny matrices: BLAS threads only get in the way
        pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker,
                                            initargs=(str(cfg.mission), cfg.construction, cfg.memo))
        results = pool.imap_unordered(_job, jobs)
    try:
        for episodes, rows, (checks, calls) in results:
            res.rows += rows
            res.checks += checks
            res.holds_calls += calls
            if progress:
                progress(episodes)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    order = {"policy-iteration": 0, "learning": 1, "inference": 2}
    res.rows.sort(key=lambda r: (order[r["study"]], r.get("r_other", 0), r.get("r_good", 0), r.get("r_fire", 0),
                                 r["p_in"], r.get("run", 0)))
    res.wall = time.perf_counter() - t0
    return res


def write_csv(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """``results.csv``: one row per setting and study; empty cells where a column does not apply."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            w.writerow(["" if (v := r.get(c)) is None or (isinstance(v, float) and math.isnan(v))
                        else (f"{v:.6g}" if isinstance(v, float) else v) for c in CSV_COLUMNS])


def read_csv(path: Path) -> list[dict[str, Any]]:
    """Rows of a ``results.csv`` back, numbers as floats (for re-plotting)."""
    out = []
    with path.open(encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if v == "":
                    row[k] = None
                    continue
                try:
                    row[k] = float(v)
                except ValueError:
                    row[k] = v
            out.append(row)
    return out


# ---------------------------------------------------------------- figures


def _mpl():
    try:
        import matplotlib
    except ImportError:
        raise LtlfbtError("the figures need matplotlib (pip install matplotlib)") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 7.5,
                         "figure.dpi": 110, "savefig.dpi": 130, "axes.grid": True, "grid.alpha": 0.3})
    return plt


def _pick(values: Sequence[float], k: int) -> list[float]:
    """Up to ``k`` values spread over ``values`` (sorted), extremes included."""
    v = sorted(set(values))
    if len(v) <= k:
        return v
    idx = sorted({round(i * (len(v) - 1) / (k - 1)) for i in range(k)})
    return [v[i] for i in idx]


def _near(values: Sequence[float], x: float) -> float:
    return min(values, key=lambda v: abs(v - x))


def plot_policy_iteration(rows: list[dict[str, Any]], path: Path) -> None:
    """Fig. 1 of the paper's layout: one row per r_other, success probability (left) and
    trace length (right) against p_in; one line per r_fire, r_good fixed at 1 (or the
    nearest value in the grid)."""
    plt = _mpl()
    pi = [r for r in rows if r["study"] == "policy-iteration"]
    if not pi:
        return
    r_others = _pick([r["r_other"] for r in pi], 5)
    goods = sorted({r["r_good"] for r in pi})
    good = _near(goods, 1.0)
    fires = sorted({r["r_fire"] for r in pi})
    cmap = plt.get_cmap("plasma")
    colors = {f: cmap(0.1 + 0.75 * i / max(1, len(fires) - 1)) for i, f in enumerate(fires)}
    shown = [r for r in pi if r["r_other"] in r_others and r["r_good"] == good]
    top = max(10.0, 1.08 * max(r["mean_trace_length"] for r in shown))
    fig, axes = plt.subplots(len(r_others), 2, figsize=(8.0, 1.85 * len(r_others) + 1.0), sharex=True,
                             squeeze=False, layout="constrained")
    for i, ro in enumerate(r_others):
        for f in fires:
            pts = sorted((r["p_in"], r["success_probability"], r["mean_trace_length"]) for r in pi
                         if r["r_other"] == ro and r["r_good"] == good and r["r_fire"] == f)
            if not pts:
                continue
            x, ys, yl = zip(*pts)
            axes[i, 0].plot(x, ys, "o-", ms=3, lw=1.3, color=colors[f], label=f"r_fire = {f:g}")
            axes[i, 1].plot(x, yl, "o-", ms=3, lw=1.3, color=colors[f], label=f"r_fire = {f:g}")
        axes[i, 0].set_ylim(-0.03, 1.03)
        axes[i, 0].set_ylabel("success probability")
        axes[i, 1].set_ylabel("trace length (ticks)")
        axes[i, 1].set_ylim(0, top)
        for j in (0, 1):
            axes[i, j].set_title(f"r_other = {ro:g}, r_good = {good:g}", loc="left")
    for j in (0, 1):
        axes[-1, j].set_xlabel("intended-action probability p_in")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    n = int(pi[0]["episodes"])
    fig.suptitle(f"Policy-iteration action nodes on the Ψ^C2H tree ({n} episodes per point)", fontsize=10)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(6, len(labels)), frameon=False)
    fig.savefig(path)
    plt.close(fig)


def plot_sweep(rows: list[dict[str, Any]], path: Path) -> None:
    """The whole sweep: one heat map of success probability over (p_in, r_other) per
    (r_fire, r_good)."""
    import numpy as np

    plt = _mpl()
    pi = [r for r in rows if r["study"] == "policy-iteration"]
    if not pi:
        return
    ros = sorted({r["r_other"] for r in pi})
    goods = sorted({r["r_good"] for r in pi})
    fires = sorted({r["r_fire"] for r in pi})
    ps = sorted({r["p_in"] for r in pi})
    grid = {(r["r_fire"], r["r_good"], r["r_other"], r["p_in"]): r["success_probability"] for r in pi}
    fig, axes = plt.subplots(len(fires), len(goods), figsize=(1.75 * len(goods) + 1.4, 1.55 * len(fires) + 1.0),
                             sharex=True, sharey=True, squeeze=False)
    im = None
    for i, f in enumerate(fires):
        for j, g in enumerate(goods):
            a = np.array([[grid.get((f, g, ro, p), np.nan) for p in ps] for ro in ros])
            ax = axes[i, j]
            im = ax.imshow(a, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="viridis",
                           extent=(-0.5, len(ps) - 0.5, -0.5, len(ros) - 0.5))
            ax.grid(False)
            if i == 0:
                ax.set_title(f"r_good = {g:g}")
            if j == 0:
                ax.set_ylabel(f"r_fire = {f:g}\nr_other")
            if i == len(fires) - 1:
                ax.set_xlabel("p_in")
    xt = sorted({0, len(ps) - 1, *range(0, len(ps), max(1, len(ps) // 3))})
    yt = sorted({0, len(ros) - 1, *range(0, len(ros), max(1, len(ros) // 4))})
    for ax in axes.flat:
        ax.set_xticks(xt, [f"{ps[k]:g}" for k in xt], fontsize=7)
        ax.set_yticks(yt, [f"{ros[k]:g}" for k in yt], fontsize=7)
    fig.suptitle("Policy iteration: success probability over the whole reward × p_in grid", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.9, 0.97))
    cax = fig.add_axes((0.92, 0.15, 0.018, 0.7))
    fig.colorbar(im, cax=cax, label="success probability")
    fig.savefig(path)
    plt.close(fig)


def _boxes(ax, data: dict[float, tuple[list[float], list[float]]], ylabel: str) -> None:
    ps = sorted(data)
    w = 0.018 if len(ps) < 2 else min(0.018, 0.36 * (ps[1] - ps[0]))
    style = dict(widths=w, patch_artist=True, showfliers=True, flierprops=dict(ms=2.5, alpha=0.5),
                 medianprops=dict(color="black", lw=1))
    b1 = ax.boxplot([data[p][0] for p in ps], positions=[p - w * 0.6 for p in ps], **style)
    b2 = ax.boxplot([data[p][1] for p in ps], positions=[p + w * 0.6 for p in ps], **style)
    for b, c in ((b1, "#6baed6"), (b2, "#e6b422")):
        for patch in b["boxes"]:
            patch.set_facecolor(c)
    ax.set_xticks(ps, [f"{p:g}" for p in ps], fontsize=7.5)
    ax.set_xlim(ps[0] - 0.04, ps[-1] + 0.04)
    ax.set_xlabel("intended-action probability p_in")
    ax.set_ylabel(ylabel)
    ax.legend([b1["boxes"][0], b2["boxes"][0]], ["learning", "inference"], loc="best")


def plot_learning(rows: list[dict[str, Any]], path: Path) -> None:
    """Fig. 2 of the paper's layout: learning vs inference, success probability (left) and
    trace length (right), one pair of boxes (over the learning runs) per p_in."""
    plt = _mpl()
    lr = [r for r in rows if r["study"] == "learning"]
    inf = {(r["p_in"], r["run"]): r for r in rows if r["study"] == "inference"}
    if not lr:
        return
    succ: dict[float, tuple[list[float], list[float]]] = {}
    length: dict[float, tuple[list[float], list[float]]] = {}
    for r in lr:
        i = inf.get((r["p_in"], r["run"]))
        if i is None:
            continue
        s = succ.setdefault(r["p_in"], ([], []))
        s[0].append(r["success_probability"])
        s[1].append(i["success_probability"])
        t = length.setdefault(r["p_in"], ([], []))
        t[0].append(r["mean_trace_length"])
        t[1].append(i["mean_trace_length"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    _boxes(axes[0], succ, "success probability")
    axes[0].set_ylim(-0.03, 1.03)
    _boxes(axes[1], length, "mean trace length (ticks)")
    r0 = lr[0]
    n_inf = int(next(iter(inf.values()))["episodes"]) if inf else 0
    fig.suptitle(f"BT-feedback action nodes (Eq. 1, μ = {r0['mu']:g}): {len(lr) // max(1, len(succ))} learning runs per p_in, "
                 f"ξ = {int(r0['xi'])} episodes from {r0['start']}; inference {n_inf} episodes from random starts",
                 fontsize=9.5)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(path)
    plt.close(fig)


def plot_comparison(rows: list[dict[str, Any]], path: Path) -> None:
    """Policy iteration over all reward structures vs the BT-feedback policies, against p_in."""
    import numpy as np

    plt = _mpl()
    pi = [r for r in rows if r["study"] == "policy-iteration"]
    lr = [r for r in rows if r["study"] == "learning"]
    inf = [r for r in rows if r["study"] == "inference"]
    if not pi or not lr:
        return
    fig, ax = plt.subplots(figsize=(10.5, 4.6), layout="constrained")
    ps = sorted({r["p_in"] for r in pi})
    by_p = {p: np.array([r["success_probability"] for r in pi if r["p_in"] == p]) for p in ps}
    q = {k: [np.quantile(by_p[p], k) for p in ps] for k in (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)}
    ax.fill_between(ps, q[0.1], q[0.9], color="0.85", label="policy iteration, 10–90 % of reward structures")
    ax.fill_between(ps, q[0.25], q[0.75], color="0.7", label="policy iteration, 25–75 %")
    ax.plot(ps, q[0.5], "-", color="0.3", lw=1.5, label="policy iteration, median")
    ros, goods, fires = ({r[k] for r in pi} for k in ("r_other", "r_good", "r_fire"))
    named = [("aligned", (max(ros), _near(sorted(goods), 1.0), min(fires)), "tab:green"),
             ("misaligned", (min(ros), min(goods), max(fires)), "tab:red")]
    for label, (ro, g, f), c in named:
        pts = sorted((r["p_in"], r["success_probability"]) for r in pi
                     if (r["r_other"], r["r_good"], r["r_fire"]) == (ro, g, f))
        if pts:
            ax.plot(*zip(*pts), "--", color=c, lw=1.3, label=f"policy iteration, r = ({ro:g}, {g:g}, {f:g}) ({label})")
    for data, label, c, m in ((lr, "BT feedback, learning (mean of runs)", "#3182bd", "s"),
                              (inf, "BT feedback, inference (mean of runs)", "#c8961e", "D")):
        pl = sorted({r["p_in"] for r in data})
        mean = [np.mean([r["success_probability"] for r in data if r["p_in"] == p]) for p in pl]
        ax.plot(pl, mean, m + "-", color=c, lw=1.8, ms=4, label=label)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("intended-action probability p_in")
    ax.set_ylabel("success probability")
    ax.set_title("Policy iteration (every reward structure) vs policies learned from the BT's return status", loc="left")
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=7.5)
    fig.savefig(path)
    plt.close(fig)


FIGURES = {
    "mouse-cheese-policy-iteration.png": plot_policy_iteration,
    "mouse-cheese-sweep.png": plot_sweep,
    "mouse-cheese-learning.png": plot_learning,
    "mouse-cheese-comparison.png": plot_comparison,
}


def write_figures(rows: list[dict[str, Any]], outdir: Path) -> list[Path]:
    """Every figure the rows allow; the paths written."""
    written = []
    studies = {r["study"] for r in rows}
    needs = {
        "mouse-cheese-policy-iteration.png": {"policy-iteration"},
        "mouse-cheese-sweep.png": {"policy-iteration"},
        "mouse-cheese-learning.png": {"learning"},
        "mouse-cheese-comparison.png": {"policy-iteration", "learning"},
    }
    for name, fn in FIGURES.items():
        if needs[name] <= studies:
            p = outdir / name
            fn(rows, p)
            written.append(p)
    return written


# ---------------------------------------------------------------- summary


def summary(res: Result) -> str:
    """What the run showed, in a few lines of text."""
    import numpy as np

    cfg = res.config
    out = []
    pi = res.study("policy-iteration")
    if pi:
        out.append(f"policy iteration: {len(pi)} settings × {cfg.episodes} episodes, γ {cfg.gamma:g}, "
                   f"start {CELLS[cfg.start] if cfg.start is not None else 'random (non-fire cell)'}")
        out.append("  p_in   success (mean over reward structures)  [min … max]   trace length")
        for p in sorted({r["p_in"] for r in pi}):
            s = np.array([r["success_probability"] for r in pi if r["p_in"] == p])
            t = np.array([r["mean_trace_length"] for r in pi if r["p_in"] == p])
            out.append(f"  {p:4.2f}   {s.mean():.3f}                                  [{s.min():.3f} … {s.max():.3f}]  {t.mean():5.1f}")
        strong = [r for r in pi if r["r_other"] <= -1.0]
        mild = [r for r in pi if r["r_other"] >= -0.2]
        if strong and mild:
            lo, hi = min(r["p_in"] for r in pi), max(r["p_in"] for r in pi)
            def m(rs, p, k="success_probability"):
                return float(np.mean([r[k] for r in rs if r["p_in"] == p]))
            out.append(f"  r_other ≤ −1: success {m(strong, hi):.3f} at p_in {hi:g} → {m(strong, lo):.3f} at {lo:g}; "
                       f"fire {m(strong, hi, 'fire_probability'):.3f} → {m(strong, lo, 'fire_probability'):.3f}")
            out.append(f"  r_other ≥ −0.2: success {m(mild, hi):.3f} at p_in {hi:g} → {m(mild, lo):.3f} at {lo:g}")
    lr, inf = res.study("learning"), res.study("inference")
    if lr:
        out.append(f"BT feedback: {cfg.learning_runs} learning runs × ξ {cfg.xi} episodes from {CELLS[cfg.learn_start]} "
                   f"(μ {cfg.mu:g}, floor {cfg.floor:g}); inference {cfg.inference} episodes from random starts"
                   f"{' (greedy)' if cfg.greedy_inference else ''}")
        out.append("  p_in   learning success (median)  inference success (median)  trace length learning / inference")
        for p in sorted({r["p_in"] for r in lr}):
            a = [r for r in lr if r["p_in"] == p]
            b = [r for r in inf if r["p_in"] == p]
            out.append(f"  {p:4.2f}   {np.median([r['success_probability'] for r in a]):.3f}"
                       f"                      {np.median([r['success_probability'] for r in b]):.3f}"
                       f"                        {np.median([r['mean_trace_length'] for r in a]):5.1f} / "
                       f"{np.median([r['mean_trace_length'] for r in b]):5.1f}")
    successes = sum(int(r["successes"]) for r in res.rows)
    out.append(f"violations: {res.violations} (successful traces checked with holds: {res.checks}, of "
               f"{successes} successes; distinct verdicts computed: {res.holds_calls})")
    return "\n".join(out)


def with_overrides(cfg: Config, **kw: Any) -> Config:
    """``cfg`` with the given fields replaced (None values ignored)."""
    return replace(cfg, **{k: v for k, v in kw.items() if v is not None})

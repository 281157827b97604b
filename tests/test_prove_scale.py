"""The memoised fuzzer prove_scale uses (bt_engine/fuzz.py `_Memo`): the same episodes, bit for
bit, as ticking the tree — every count and every violation — on random missions in every
construction and world, and on the shipped missions."""

from __future__ import annotations

import random

import pytest

import bt_engine as bt
from bt_engine.fuzz import fuzz, random_mission

from .conftest import MISSIONS


def _counts(r):
    return (r.episodes, r.successes, r.failures, r.unfinished, r.failures_satisfied, r.recoveries, r.recovered,
            [(ep.seed, ep.status, ep.trace, ep.states) for _, ep in r.violations])


@pytest.mark.parametrize("construction", ["sound", "recover", "paper"])
def test_memo_gives_the_same_episodes_on_random_missions(construction):
    rng = random.Random(17)
    violations = 0
    for i in range(5):
        m = random_mission(rng, max_tasks=3, time_limit=30, t_task_max=10, links=0.8 if i % 2 else 0.0)
        for world in ("random", "fair", "slow"):
            plain = fuzz(m, 80, construction, seed=i, world=world)
            memo = fuzz(m, 80, construction, seed=i, world=world, memo=True)
            assert _counts(plain) == _counts(memo), (construction, world, bt.to_prefix(m.formula))
            violations += len(plain.violations)
    if construction == "paper":
        assert violations > 0  # the comparison covers violating episodes too


@pytest.mark.parametrize("name", ["keydoor", "c2h"])
def test_memo_gives_the_same_episodes_on_the_shipped_missions(name):
    m = bt.load_mission(MISSIONS / f"{name}.toml", time_limit=80, t_task_max=30)
    assert _counts(fuzz(m, 400, "sound", seed=3)) == _counts(fuzz(m, 400, "sound", seed=3, memo=True))


def test_jobs_give_the_same_report_violations_included():
    from bt_engine.soundness import CLASSES

    m = CLASSES[0].mission()  # the paper's tree violates it now and then
    one = fuzz(m, 600, "paper", seed=2)
    two = fuzz(m, 600, "paper", seed=2, memo=True, jobs=2)
    assert one.violations and _counts(one) == _counts(two)


def test_cli_verify_memo_and_jobs_print_what_plain_ticking_prints(capsys):
    from bt_engine.cli import main

    path = str(MISSIONS / "c2h.toml")
    assert main(["verify", path, "--episodes", "400", "--no-progress", "--no-memo"]) == 0
    plain = capsys.readouterr().out
    assert main(["verify", path, "--episodes", "400", "--no-progress", "--jobs", "2"]) == 0
    assert capsys.readouterr().out == plain and "episodes 400" in plain

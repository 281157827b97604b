"""The BehaviorTree.CPP export is the tree: loaded with ``behaviortreepy`` (BT.CPP 4.8.2) it
returns ltlfbt's root status at every tick, in all three constructions (``recover``'s
re-opening included) and with the δMonitor, on shipped and random missions; it refuses what
it cannot express; it validates against BT.CPP's own XSD.

Sizes: ``make test`` runs a few hundred episodes per case; ``make chaos`` (LTLFBT_CHAOS=1)
runs 10⁴ episodes per shipped mission, variant, construction and monitor mode and 10⁴ per
construction on random missions (and on the recover shapes, and on random monitored
missions). The XSD and C++ checks need a BT.CPP build (``LTLFBT_BTCPP_PREFIX``: an install
prefix with ``include/behaviortree_cpp`` and ``lib/libbehaviortree_cpp.so``) and skip only
when there is none.
"""

from __future__ import annotations

import dataclasses
import os
import random
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import behaviortreepy as btpy
import pytest

import bt_engine as bt
from bt_engine.errors import MissionGrammarError
from bt_engine.export import export
from bt_engine.export.btcpp import ExportError, to_btcpp
from bt_engine.fuzz import random_mission
from bt_engine.guard import MonitorDecorator
from bt_engine.nodes import Node, Sequence
from bt_engine.recover import RecoverFinally, RecoverTask
from bt_engine.soundness import CLASSES, RECOVER_SHAPES, RecoverShape, UnsoundClass, find_counterexample
from bt_engine.status import Status
from bt_engine.tree import BehaviorTree

from .btcpp_diff import load, ltlfbt_episode, replay, run_episode

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"
CONSTRUCTIONS = ("sound", "paper", "recover")
CHAOS = os.environ.get("LTLFBT_CHAOS") == "1"


def shipped(name: str, variant: str) -> bt.Mission:
    """A shipped mission; ``short``: the same formula with T_TaskMax 6 and time limit 40, so
    that time-outs and the mission time limit come up often."""
    m = bt.load_mission(str(MISSIONS / f"{name}.toml"))
    return dataclasses.replace(m, t_task_max=6, time_limit=40) if variant == "short" else m


def differential(mission: bt.Mission, construction: str, episodes: int, seed: int = 0, monitor: str = "auto",
                 disturb: float = 0.02, noisy: bool = False) -> Counter:
    """Run ``episodes`` lockstep episodes; fail on the first mismatch; count outcomes,
    re-openings and δMonitor overrides."""
    ex = to_btcpp(bt.compile_mission(mission, construction, monitor))  # type: ignore[arg-type]
    seen: Counter = Counter()
    for i in range(episodes):
        o = run_episode(mission, construction, seed * 1_000_003 + i, ex, monitor, disturb, noisy)  # type: ignore[arg-type]
        bad = o.mismatch
        assert bad is None, f"{mission.name} ({construction}, monitor {monitor}) episode seed {bad.seed}, tick {bad.tick}: {bad.what}"
        seen[o.status] += 1
        seen["ticks"] += o.ticks
        seen["long"] += o.ticks >= 20
        seen["reopenings"] += o.reopenings
        seen["overrides"] += o.overrides
    return seen


SHIPPED = [(m, v, c) for m in ("keydoor", "c2h") for v in ("shipped", "short") for c in CONSTRUCTIONS]


@pytest.mark.parametrize("name,variant,construction", SHIPPED, ids=["-".join(x) for x in SHIPPED])
def test_shipped_missions_tick_alike(name: str, variant: str, construction: str) -> None:
    """Root status (and running actions) equal at every tick, on 150 episodes per case."""
    seen = differential(shipped(name, variant), construction, 150)
    assert seen[Status.SUCCESS] and seen[Status.FAILURE] and seen["long"], seen  # the episodes are not all trivial
    if (name, variant, construction) == ("keydoor", "shipped", "recover"):  # not the sound tree in disguise
        assert seen["reopenings"] > 0, seen


@pytest.mark.chaos
@pytest.mark.parametrize("name,variant,construction", SHIPPED, ids=["-".join(x) for x in SHIPPED])
def test_shipped_missions_tick_alike_long(name: str, variant: str, construction: str) -> None:
    """The same on 10⁴ episodes per case."""
    differential(shipped(name, variant), construction, 10_000, seed=1)


@pytest.mark.parametrize("name,variant,construction", SHIPPED, ids=["-".join(x) for x in SHIPPED])
def test_monitored_shipped_missions_tick_alike(name: str, variant: str, construction: str) -> None:
    """``monitor="always"``: the δMonitor's automaton in the export agrees at every tick (60 episodes per case)."""
    seen = differential(shipped(name, variant), construction, 60, monitor="always")
    assert seen[Status.SUCCESS] and seen[Status.FAILURE], seen


@pytest.mark.chaos
@pytest.mark.parametrize("name", ["keydoor", "c2h"])
def test_monitored_shipped_missions_tick_alike_long(name: str) -> None:
    """The same on 10⁴ episodes per mission (1667 per variant and construction)."""
    for variant in ("shipped", "short"):
        for construction in CONSTRUCTIONS:
            differential(shipped(name, variant), construction, 1667, seed=2, monitor="always")


def _task(i: int, prc: str = "true", tc: str = "true") -> str:
    return f"T{i} := ∨ (∧ true g{i}) (∧ (∧ true {prc}) (U {tc} (∧ Action_{i} true)));\n"


NESTED_AND = RecoverShape(
    "and-nested-f", "∧ beside a nested F: a re-opened δF can fail for good while the waiting δF is still ticked",
    _task(0, prc="p") + _task(2, prc="q") + _task(1, prc="g0", tc="g0") + "∧ (F (∧ (F T0) (F T2))) (F T1)")
"""Where recover's "stop waiting: a re-opened δF failed for good" shows (in the shapes of
docs/soundness.md a sequence resets the waiting δF first)."""


def test_recover_shapes_tick_alike() -> None:
    """The shapes on which recover re-opens (docs/soundness.md § recover), disturbance 0.1: equal
    at every tick, 40 episodes each, and the re-opening is exercised on most of them
    (``bare-provider`` never may: nothing there to re-open)."""
    reopened = {sh.key: differential(sh.mission(), "recover", 40, disturb=0.1)["reopenings"]
                for sh in (*RECOVER_SHAPES, NESTED_AND)}
    assert reopened["bare-provider"] == 0
    assert sum(v > 0 for v in reopened.values()) >= len(reopened) - 3, reopened


@pytest.mark.chaos
@pytest.mark.parametrize("shape", (*RECOVER_SHAPES, NESTED_AND), ids=[s.key for s in (*RECOVER_SHAPES, NESTED_AND)])
def test_recover_shapes_tick_alike_long(shape: RecoverShape) -> None:
    """10⁴ episodes per shape."""
    differential(shape.mission(), "recover", 10_000, seed=3, disturb=0.1)


def random_missions(count: int, construction: str, seed: int, monitored: bool = False, **kw: object) -> list[bt.Mission]:
    """``count`` random missions from the grammar (``recover``: linked, as the fuzzer draws
    them for it); ``monitored``: only missions that get a δMonitor under ``monitor="auto"``
    (a U with a bare right task) and whose automaton the export writes, else only missions
    without one."""
    rng = random.Random(seed)
    out: list[bt.Mission] = []
    links = 0.8 if construction == "recover" else 0.0
    while len(out) < count:
        m = random_mission(rng, links=links, **kw)  # type: ignore[arg-type]
        try:
            bt.compile_mission(m, construction, monitor="never")  # type: ignore[arg-type]
            if monitored:
                continue
        except MissionGrammarError:
            if not monitored:
                continue
            try:
                to_btcpp(bt.compile_mission(m, construction))  # type: ignore[arg-type]
            except ExportError as exc:  # its automaton is over the export's bound: refused (counted in docs)
                assert "too large" in str(exc)
                continue
        out.append(m)
    return out


@pytest.mark.parametrize("construction", CONSTRUCTIONS)
def test_random_missions_tick_alike(construction: str) -> None:
    """Random missions across the grammar (general-form tasks, ∨ ∧ U F nestings, θ 0–2): equal at every tick."""
    seen: Counter = Counter()
    for k, m in enumerate(random_missions(40, construction, seed=3, time_limit=30, t_task_max=8)):
        seen += differential(m, construction, 6, seed=k)
    assert seen[Status.SUCCESS] and seen[Status.FAILURE] and seen["long"]


@pytest.mark.chaos
@pytest.mark.parametrize("construction", CONSTRUCTIONS)
def test_random_missions_tick_alike_long(construction: str) -> None:
    """10⁴ episodes on 500 random missions per construction."""
    for k, m in enumerate(random_missions(500, construction, seed=11, time_limit=40, t_task_max=10)):
        differential(m, construction, 20, seed=k)


@pytest.mark.parametrize("construction", ["sound", "recover"])
def test_random_monitored_missions_tick_alike(construction: str) -> None:
    """Random missions that get a δMonitor (``monitor="auto"``: a U with a bare right task), up to
    3 tasks: equal at every tick, in mixed and in noisy worlds."""
    seen: Counter = Counter()
    for k, m in enumerate(random_missions(12, construction, seed=4, monitored=True, max_tasks=3, time_limit=30,
                                          t_task_max=8)):
        seen += differential(m, construction, 5, seed=k) + differential(m, construction, 5, seed=k, noisy=True)
    assert seen[Status.SUCCESS] and seen[Status.FAILURE], seen


@pytest.mark.parametrize("cls", CLASSES, ids=[c.key for c in CLASSES])
def test_the_monitor_holds_back_the_papers_counterexamples_alike(cls: UnsoundClass) -> None:
    """Where the δMonitor matters — the paper tree succeeding on a trace that breaks Ψ (the
    shrunk counterexamples of docs/soundness.md) — the export's monitor holds the success
    back on the same tick, and agrees on 10 fair-coin ticks after it (random worlds seldom
    meet these traces, so they are replayed here)."""
    ep = find_counterexample(cls, episodes=3000)
    assert ep is not None
    m = cls.mission()
    rng = random.Random(len(cls.key))
    states = ep.states + [{p: rng.random() < 0.5 for p in m.propositions} for _ in range(10)]
    paper = replay(bt.compile_mission(m, "paper"), states)
    assert paper.mismatch is None and paper.status is Status.SUCCESS and paper.ticks == len(ep.states)
    for construction in ("paper", "sound", "recover"):
        out = replay(bt.compile_mission(m, construction, monitor="always"), states)
        assert out.mismatch is None, f"{cls.key} {construction}: tick {out.mismatch.tick}: {out.mismatch.what}"
        if construction == "paper":
            assert out.overrides >= 1 and (out.status is not Status.SUCCESS or out.ticks > len(ep.states))


@pytest.mark.chaos
@pytest.mark.parametrize("construction", ["sound", "recover"])
def test_random_monitored_missions_tick_alike_long(construction: str) -> None:
    """10⁴ episodes on 500 random monitored missions (up to 4 tasks) per construction."""
    for k, m in enumerate(random_missions(500, construction, seed=12, monitored=True, time_limit=40, t_task_max=10)):
        differential(m, construction, 20, seed=k)


@pytest.mark.parametrize("construction", CONSTRUCTIONS)
def test_200_random_missions_load_in_behaviortreepy(construction: str) -> None:
    """200 random missions (up to 6 tasks) load in BT.CPP 4.8.2 without error and tick once."""
    for m in random_missions(200, construction, seed=5, max_tasks=6):
        ex = to_btcpp(bt.compile_mission(m, construction))  # type: ignore[arg-type]
        cpp, _ = load(ex)
        assert cpp.tick_once() in (btpy.NodeStatus.RUNNING, btpy.NodeStatus.SUCCESS, btpy.NodeStatus.FAILURE)


def test_random_monitored_missions_load_in_behaviortreepy() -> None:
    """20 random monitored missions (up to 4 tasks; those whose automaton is within the bound) load and tick once."""
    for m in random_missions(20, "sound", seed=6, monitored=True, max_tasks=4):
        cpp, _ = load(to_btcpp(bt.compile_mission(m)))
        assert cpp.tick_once() in (btpy.NodeStatus.RUNNING, btpy.NodeStatus.SUCCESS, btpy.NodeStatus.FAILURE)


def _theta_plus_one(xml: str, m: bt.Mission) -> str:
    return xml.replace(f"&lt; {m.theta}) ? 1 : 3", f"&lt; {m.theta + 1}) ? 1 : 3")


def _never_reopen(xml: str, m: bt.Mission) -> str:
    return re.sub(r"(_k[0-9_]+) := \((_s[0-9_]+) == 3 &amp;&amp;", r"\1 := (false &amp;&amp; \2 == 3 &amp;&amp;", xml)


def _stop_waiting_early(xml: str, m: bt.Mission) -> str:
    return re.sub(r"(_q[0-9_]+) == 0 \|\| (_d[0-9_]+) == 1", r"\1 == 0 || \2 == 0", xml)


def _waiting_ignores_a_failure(xml: str, m: bt.Mission) -> str:
    def blind(g: re.Match) -> str:
        return re.sub(r"(_s[0-9_]+) == 3", r"\1 == 9", g[0])
    return re.sub(r'name="stop waiting: redone, or failed for good" code="[^"]*"', blind, xml)


def _monitor_never_satisfied(xml: str, m: bt.Mission) -> str:
    return re.sub(r"\? \(\((_m[0-9_]+) &gt;= (\d+)\)", lambda g: f"? (({g[1]} &gt;= {int(g[2]) + 1})", xml)


TEETH = [("keydoor", "sound", "auto", _theta_plus_one), ("keydoor", "recover", "auto", _never_reopen),
         ("keydoor", "recover", "auto", _stop_waiting_early), ("and-nested-f", "recover", "auto", _waiting_ignores_a_failure),
         ("c2h", "sound", "always", _monitor_never_satisfied)]


@pytest.mark.parametrize("name,construction,monitor,mutate", TEETH, ids=[t[3].__name__.strip("_") for t in TEETH])
def test_harness_catches_a_wrong_tree(name: str, construction: str, monitor: str, mutate) -> None:  # noqa: ANN001
    """The differential test has teeth: an export changed in one script — δF's θ raised by
    one; recover never re-opening; a recover δF that stops waiting before the re-opened δF
    is redone, or that keeps waiting when one failed for good; a δMonitor whose satisfied
    states are one fewer — disagrees with ltlfbt."""
    if name == NESTED_AND.key:
        m, episodes, disturb = NESTED_AND.mission(), 600, 0.1
    else:
        m, episodes, disturb = shipped(name, "short" if construction == "sound" else "shipped"), 300, 0.02
    ex = to_btcpp(bt.compile_mission(m, construction, monitor))  # type: ignore[arg-type]
    wrong = dataclasses.replace(ex, xml=mutate(ex.xml, m))
    assert wrong.xml != ex.xml
    assert any(run_episode(m, construction, i, wrong, monitor, disturb).mismatch is not None  # type: ignore[arg-type]
               for i in range(episodes))


# ---------------------------------------------------------------- what the file holds


@pytest.mark.parametrize("name", ["keydoor", "c2h"])
def test_only_the_actions_are_custom_nodes(name: str) -> None:
    """Every element but the actions is a BT.CPP built-in; TreeNodesModel declares the actions, without ports."""
    tree = bt.compile_mission(str(MISSIONS / f"{name}.toml"))
    ex = to_btcpp(tree)
    root = ET.fromstring(ex.xml)
    assert root.get("BTCPP_format") == "4" and root.get("main_tree_to_execute") == ex.tree_id == name
    builtin = {"ReactiveSequence", "ReactiveFallback", "Sequence", "Fallback", "Parallel", "Script",
               "ScriptCondition", "ForceSuccess", "ForceFailure", "KeepRunningUntilFailure", "RunOnce"}
    tags = Counter(el.tag for el in root.find("BehaviorTree").iter())  # type: ignore[union-attr]
    assert set(tags) - builtin - {"BehaviorTree"} == set(ex.actions) == {a.name for a in tree.actions}
    model = root.find("TreeNodesModel")
    assert model is not None and [(m.tag, m.get("ID"), len(m)) for m in model] == [("Action", a, 0) for a in ex.actions]
    assert ex.elements == sum(tags.values()) - 1
    assert "Decorator" not in tags and "Condition" not in tags  # the forms BT.CPP ≥ 4.7 refuses


def test_every_node_has_its_element_and_uid() -> None:
    """Each ltlfbt node maps to a distinct element UID whose element is named by its label."""
    tree = bt.compile_mission(str(MISSIONS / "keydoor.toml"))
    ex = to_btcpp(tree)
    elements = list(ET.fromstring(ex.xml).find("BehaviorTree").iter())[1:]  # type: ignore[union-attr]
    assert len(set(ex.uids.values())) == len(tree.nodes)
    for n in tree.nodes:
        assert elements[ex.uids[n.id] - 1].get("name") == bt.export.label(n).text or n.kind == "action"
    for a in tree.actions:
        assert elements[ex.drive_uids[a.id] - 1].tag == a.name
    for uid, shows in ex.wrappers.items():  # a wrapper holds the element of the node it shows
        inside = {id(e) for e in elements[uid - 1].iter()}
        for k in shows:
            want = ex.drive_uids[k[1:]] if k.startswith("α") else ex.uids[k] if k else ex.root_uid
            assert id(elements[want - 1]) in inside or want < uid


def test_format_btcpp_is_groot() -> None:
    """``--format btcpp`` is an alias of ``groot``."""
    tree = bt.compile_mission(str(MISSIONS / "c2h.toml"))
    assert export(tree, "btcpp") == export(tree, "groot") == to_btcpp(tree).xml


# ---------------------------------------------------------------- refusals


class _Monitor(Node):
    """A node kind the exporter has no mapping for."""

    __slots__ = ()
    kind = "monitor"

    def tick(self, s):  # pragma: no cover - never ticked here
        return self.children[0].tick(s)


def test_refuses_a_node_kind_it_does_not_know() -> None:
    """An unknown node class is refused with its id, kind and why — never written approximately."""
    tree = bt.compile_mission(str(MISSIONS / "c2h.toml"))
    task = tree.tasks[0]
    parent = next(n for n in tree.nodes if task in n.children)
    mon = _Monitor("monitor", (task,), tree.ctx)
    parent.children = tuple(mon if c is task else c for c in parent.children)
    with pytest.raises(ExportError, match=r"'monitor'.*no BehaviorTree.CPP mapping"):
        to_btcpp(BehaviorTree(tree.root, tree.ctx, tree.mission, tree.construction))


def test_refuses_a_subclass_of_a_known_node() -> None:
    """A subclass may tick differently: only the exact node classes are written."""

    class Tweaked(Sequence):
        __slots__ = ()

    tree = bt.compile_mission(str(MISSIONS / "c2h.toml"))
    seq = next(n for n in tree.nodes if type(n) is Sequence)
    seq.__class__ = Tweaked
    with pytest.raises(ExportError, match="Tweaked"):
        to_btcpp(tree)


@pytest.mark.parametrize("cls", [RecoverFinally, RecoverTask, MonitorDecorator], ids=lambda c: c.__name__)
def test_refuses_a_mapped_class_that_grew_state(cls: type, monkeypatch: pytest.MonkeyPatch) -> None:
    """The mapping of each node class is checked against the class's state (its slots): a
    class with a slot the mapping was not written for is refused, never written as it was."""
    from bt_engine.export import btcpp

    known = dict(btcpp._KNOWN)
    known[cls] = known[cls] - {sorted(known[cls] - {"children", "ctx", "id", "name", "status"})[0]}
    monkeypatch.setattr(btcpp, "_KNOWN", known)
    with pytest.raises(ExportError, match=f"{cls.__name__} has changed since its BehaviorTree.CPP mapping was written"):
        to_btcpp(bt.compile_mission(str(MISSIONS / "keydoor.toml"), "recover", monitor="always"))


def test_cli_compiles_recover_and_monitored_trees_for_btcpp(tmp_path: Path) -> None:
    """``ltlfbt compile … --format groot --construction recover`` (and ``--monitor always``)
    writes the export; it loads in behaviortreepy and ticks."""
    for extra in ((), ("--monitor", "always")):
        out = tmp_path / "t.xml"
        p = subprocess.run([sys.executable, "-m", "ltlfbt", "compile", str(MISSIONS / "keydoor.toml"), "--format", "groot",
                            "--construction", "recover", *extra, "-o", str(out)], capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert p.returncode == 0, p.stderr
        tree = bt.compile_mission(str(MISSIONS / "keydoor.toml"), "recover", *(["always"] if extra else []))
        ex = to_btcpp(tree)
        assert out.read_text(encoding="utf-8") == ex.xml
        cpp, _ = load(ex)
        assert cpp.tick_once() == btpy.NodeStatus.RUNNING


def test_refuses_propositions_that_bt_cpp_cannot_name() -> None:
    """``false_alarm`` is refused with the reason, because BT.CPP 4.8's script parser indeed rejects it."""
    m = bt.load_mission("F (∨ (∧ true done) (∧ (∧ true false_alarm) (U true (∧ Action_done true))))")
    with pytest.raises(ExportError, match="false_alarm.*literal"):
        to_btcpp(bt.compile_mission(m))
    xml = '<root BTCPP_format="4"><BehaviorTree ID="M"><ScriptCondition code="!false_alarm"/></BehaviorTree></root>'
    board = btpy.Blackboard.create()
    board.set_bool("false_alarm", False)
    with pytest.raises(Exception, match="expected"):
        btpy.BehaviorTreeFactory().create_tree_from_text(xml, board).tick_once()


@pytest.mark.parametrize("name", ["_s0", "_q0__0_1", "_m0_0"])
def test_refuses_propositions_named_like_the_exports_variables(name: str) -> None:
    """A proposition of the form of the export's own variables (status, recover's waiting
    flags, a monitor's state…) would be overwritten by them: refused."""
    m = bt.load_mission(f"F (∨ (∧ true done) (∧ (∧ true {name}) (U true (∧ Action_done true))))")
    with pytest.raises(ExportError, match=f"{name}.*own blackboard variables"):
        to_btcpp(bt.compile_mission(m))


def test_cli_refuses_with_exit_2(tmp_path: Path) -> None:
    """``ltlfbt compile --format btcpp`` on such a mission: the reason on stderr, exit 2, no file."""
    out = tmp_path / "t.xml"
    p = subprocess.run([sys.executable, "-m", "ltlfbt",
                        "compile", "F (∨ (∧ true done) (∧ (∧ true false_alarm) (U true (∧ Action_done true))))",
                        "--format", "btcpp", "-o", str(out)], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 2 and "false_alarm" in p.stderr and not out.exists(), p.stderr


# ---------------------------------------------------------------- BT.CPP built from source


def _btcpp_prefix() -> Path | None:
    for cand in (os.environ.get("LTLFBT_BTCPP_PREFIX"), "/usr/local", "/usr"):
        if cand and (Path(cand) / "include" / "behaviortree_cpp" / "bt_factory.h").exists() and any(
                (Path(cand) / d / "libbehaviortree_cpp.so").exists() for d in ("lib", "lib64")):
            return Path(cand)
    return None


@pytest.fixture(scope="module")
def btcpp_main(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """docs/btcpp_main.cpp built against the BT.CPP build (skip when there is none)."""
    prefix = _btcpp_prefix()
    if prefix is None or shutil.which("g++") is None:
        pytest.skip("no BehaviorTree.CPP build (set LTLFBT_BTCPP_PREFIX to its install prefix) or no g++")
    lib = next(prefix / d for d in ("lib", "lib64") if (prefix / d / "libbehaviortree_cpp.so").exists())
    exe = tmp_path_factory.mktemp("btcpp") / "btcpp_main"
    subprocess.run(["g++", "-std=c++17", "-O1", f"-I{prefix / 'include'}", str(ROOT / "docs" / "btcpp_main.cpp"),
                    f"-L{lib}", "-lbehaviortree_cpp", f"-Wl,-rpath,{lib}", "-o", str(exe)], check=True)
    return exe


def test_exports_validate_against_the_xsd_of_writeTreeXSD(btcpp_main: Path) -> None:
    """Shipped (also with a δMonitor) and 10 random missions per construction, and 5 random
    monitored ones, validate against BT.CPP's own XSD."""
    from lxml import etree

    trees = [bt.compile_mission(str(MISSIONS / f"{n}.toml"), c, mon) for n in ("keydoor", "c2h") for c in CONSTRUCTIONS
             for mon in ("auto", "always")]
    trees += [bt.compile_mission(m, c) for c in CONSTRUCTIONS for m in random_missions(10, c, seed=9)]
    trees += [bt.compile_mission(m) for m in random_missions(5, "sound", seed=9, monitored=True, max_tasks=3)]
    for tree in trees:
        ex = to_btcpp(tree)
        xsd = subprocess.run([str(btcpp_main), "--xsd", *ex.actions], capture_output=True, check=True).stdout
        schema = etree.XMLSchema(etree.fromstring(xsd))
        assert schema.validate(etree.fromstring(ex.xml.encode())), schema.error_log


@pytest.mark.parametrize("name,construction", [(n, c) for n in ("keydoor", "c2h") for c in CONSTRUCTIONS])
def test_the_docs_main_ticks_like_ltlfbt(btcpp_main: Path, tmp_path: Path, name: str, construction: str) -> None:
    """The C++ main of docs/btcpp.md (plain BT.CPP, no Python), fed 40 episodes' states, prints
    ltlfbt's root status at every tick and starts and halts the actions when ltlfbt does."""
    m = shipped(name, "short")
    ex = to_btcpp(bt.compile_mission(m, construction))  # type: ignore[arg-type]
    (tmp_path / "t.xml").write_text(ex.xml, encoding="utf-8")
    for seed in range(40):
        states, want, actives = ltlfbt_episode(m, construction, seed)
        lines = "".join(" ".join(f"{p}={int(bool(s.get(p)))}" for p in ex.propositions) + "\n" for s in states)
        out = subprocess.run([str(btcpp_main), str(tmp_path / "t.xml"), *ex.actions], input=lines,
                             capture_output=True, text=True, check=True).stdout.splitlines()
        running: set[str] = set()
        got, ran = [], []
        for ln in out:
            word, _, action = ln.partition(" ")
            if word == "start":
                running.add(action)
            elif word == "halt":
                running.discard(action)
            else:
                got.append(ln)
                ran.append(set(running))
        assert (got, ran) == (want, actives), f"{name} {construction} seed {seed}"

"""Exporters: DOT/SVG/PNG through the real Graphviz ``dot``, Groot2 XML, text tree, JSON."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import pytest

import bt_engine as bt
from bt_engine.errors import CompileError
from bt_engine.export import FORMATS, export, label, render, to_ascii, to_dot, to_groot, to_json
from bt_engine.export.dot import node_name
from bt_engine.export.btcpp import to_btcpp

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
CASES = [(m, c) for m in ("c2h", "keydoor") for c in ("sound", "paper", "recover")]
DECORATORS = {"mission", "finally", "task", "precondition", "late_guard"}
needs_dot = pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz 'dot' is not installed")


@pytest.fixture(params=CASES, ids=[f"{m}-{c}" for m, c in CASES])
def tree(request: pytest.FixtureRequest) -> bt.BehaviorTree:
    mission, construction = request.param
    return bt.compile_mission(str(MISSIONS / f"{mission}.toml"), construction=construction)


def ticked(tree: bt.BehaviorTree) -> bt.BehaviorTree:
    """The tree after one tick on a state where every constraint holds and nothing is done."""
    tree.tick({"NoErr": True})
    return tree


def count_nodes(d: dict) -> int:
    return 1 + sum(count_nodes(c) for c in d["children"])


# ---------------------------------------------------------------- DOT, SVG, PNG


def test_dot_has_one_statement_per_node_and_one_edge_per_child(tree: bt.BehaviorTree) -> None:
    """Every tree node is one DOT node statement, every parent→child link one edge."""
    dot = to_dot(tree)
    for n in tree.nodes:
        assert sum(line.lstrip().startswith(f"{node_name(n)} [") for line in dot.splitlines()) == 1
    # plus the recover construction's dashed links, which stay out of the layout
    links = [ln for ln in dot.splitlines() if " -> " in ln and "constraint=false" in ln]
    assert dot.count(" -> ") == len(tree.nodes) - 1 + len(links)
    assert bool(links) == (tree.construction == "recover")  # both shipped missions have a link
    assert "ordering=out" in dot and "rankdir=TB" in dot and "DejaVu Sans" in dot


def test_dot_uses_the_papers_symbols_and_shapes(tree: bt.BehaviorTree) -> None:
    """→ ⇉ ? for composites, diamonds for δ decorators, boxes for actions, ovals for conditions."""
    dot = to_dot(tree)
    kinds = Counter(n.kind for n in tree.nodes)
    for sym in ("→", "⇉", "?", "δMission", "δF", "δPPATask", "δF PrC", "T_TaskMax"):
        assert sym in dot
    assert dot.count("shape=diamond") == sum(kinds[k] for k in DECORATORS)
    assert dot.count("shape=ellipse") == kinds["condition"]
    assert ("δLateGuard" in dot) == (tree.construction != "paper")
    assert "GC</FONT><BR/>" in dot  # conditions show their role over their formula


def test_dot_groups_each_task_in_a_labelled_cluster(tree: bt.BehaviorTree) -> None:
    """One cluster per task, labelled with the task's name."""
    dot = to_dot(tree)
    assert dot.count("subgraph cluster_") == len(tree.tasks)
    for task in tree.tasks:
        assert f"subgraph cluster_{node_name(task)} {{" in dot
        assert f'label="{task.name}";' in dot


def test_dot_statuses_fill_by_last_status(tree: bt.BehaviorTree) -> None:
    """With statuses, each node is filled with its last status's colour; without, all white."""
    assert "#ffd27a" not in to_dot(ticked(tree))
    dot = to_dot(tree, statuses=True)
    colours = {"SUCCESS": "#a8e6a1", "FAILURE": "#f4a3a3", "RUNNING": "#ffd27a", "IDLE": "#ffffff"}
    for n in tree.nodes:
        line = next(ln for ln in dot.splitlines() if ln.lstrip().startswith(f"{node_name(n)} ["))
        assert f'fillcolor="{colours[n.status.value]}"' in line
    assert tree.root.status is bt.Status.RUNNING


@needs_dot
def test_svg_is_valid_xml_with_the_task_names(tree: bt.BehaviorTree) -> None:
    """The SVG parses as XML, holds one group per node and names every task."""
    svg = render(tree, "svg")
    root = ET.fromstring(svg)
    assert root.tag.endswith("svg")
    text = svg.decode("utf-8")
    for task in tree.tasks:
        assert task.name in text
    groups = [g for g in root.iter("{http://www.w3.org/2000/svg}g") if g.get("class") == "node"]
    assert len(groups) == len(tree.nodes)


@needs_dot
def test_png_starts_with_the_png_signature(tree: bt.BehaviorTree) -> None:
    """The PNG bytes start with the PNG magic number."""
    assert render(ticked(tree), "png", statuses=True).startswith(b"\x89PNG\r\n\x1a\n")


def test_render_without_dot_raises_compile_error(tree: bt.BehaviorTree, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """With no ``dot`` on PATH, render says which package to install."""
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(CompileError, match="graphviz 'dot' not found; install the Debian package graphviz"):
        render(tree, "svg")


def test_render_refuses_unknown_formats(tree: bt.BehaviorTree) -> None:
    """Only svg and png are rendered."""
    with pytest.raises(CompileError, match="svg or png"):
        render(tree, "gif")  # type: ignore[arg-type]


@needs_dot
def test_special_characters_are_escaped_everywhere(tree: bt.BehaviorTree) -> None:
    """Names with <, &, quotes and backslashes survive DOT, SVG, Groot and JSON intact."""
    nasty = 'a<b & "c" \\ d>'
    tree.nodes[1].name = nasty
    svg_text = "".join(ET.fromstring(render(tree, "svg")).itertext())
    assert nasty in svg_text
    xml = ET.fromstring(to_groot(tree))
    assert any(el.get("name") == nasty for el in xml.iter())
    assert json.loads(export(tree, "json"))["root"]["children"][0]["name"] == nasty


# ---------------------------------------------------------------- Groot2


def test_groot_is_the_btcpp_export(tree: bt.BehaviorTree) -> None:
    """``groot`` is BehaviorTree.CPP 4 XML with one named element per node (tests/test_btcpp.py ticks it)."""
    ex = to_btcpp(tree)
    assert to_groot(tree) == ex.xml
    root = ET.fromstring(ex.xml)
    assert root.tag == "root" and root.get("BTCPP_format") == "4"
    (bt_el,) = root.findall("BehaviorTree")
    assert root.get("main_tree_to_execute") == bt_el.get("ID") == tree.mission.name
    elements = list(bt_el.iter())[1:]
    names = [elements[ex.uids[n.id] - 1].get("name") for n in tree.nodes]
    assert names == [label(n).text for n in tree.nodes]


# ---------------------------------------------------------------- text


def test_ascii_has_one_line_per_node_with_statuses(tree: bt.BehaviorTree) -> None:
    """After one tick every line ends in its node's last status; the root is RUNNING."""
    text = to_ascii(ticked(tree))
    lines = text.splitlines()
    assert len(lines) == len(tree.nodes)
    assert lines[0].startswith("◇ δMission") and lines[0].endswith("[RUNNING]")
    for line, n in zip(lines, tree.nodes):
        assert line.endswith(f"[{n.status.value}]")
        assert label(n).line in line
    assert any(line.startswith("    ├── ") or line.startswith("    └── ") for line in lines)
    assert "│   " in text


def test_ascii_plain_variant_is_ascii_only(tree: bt.BehaviorTree) -> None:
    """unicode=False gives plain ASCII, still one line per node, with |-- and `-- branches."""
    text = to_ascii(ticked(tree), unicode=False)
    assert text.isascii()
    lines = text.splitlines()
    assert len(lines) == len(tree.nodes)
    assert lines[0].startswith("<> Mission") and "`-- -> U" in lines[1]
    assert "theta = " in text and "|-- " in text


def test_ascii_colour_and_no_statuses(tree: bt.BehaviorTree) -> None:
    """color=True wraps statuses in ANSI codes; statuses=False shows none."""
    coloured = to_ascii(ticked(tree), color=True)
    assert "\x1b[33m[RUNNING]\x1b[0m" in coloured
    bare = to_ascii(tree, statuses=False)
    assert "[" not in bare.replace("[]", "") and "\x1b" not in bare
    assert len(bare.splitlines()) == len(tree.nodes)


# ---------------------------------------------------------------- JSON and dispatch


def test_json_round_trips_and_counts_every_node(tree: bt.BehaviorTree) -> None:
    """to_json survives json.dumps/json.loads unchanged and holds every node once."""
    data = to_json(ticked(tree))
    again = json.loads(json.dumps(data))
    assert again == data
    assert count_nodes(again["root"]) == data["nodes"] == len(tree.nodes)
    assert again["mission"] == tree.mission.name and again["construction"] == tree.construction
    assert again["formula"] == bt.to_prefix(tree.mission.formula)
    assert bt.parse(again["formula"]) == tree.mission.formula


def test_json_carries_kind_specific_fields(tree: bt.BehaviorTree) -> None:
    """θ on δF, the time limit on δMission, T_TaskMax on actions, text on conditions, task on δPPATask."""
    flat: list[dict] = []

    def walk(d: dict) -> None:
        flat.append(d)
        for c in d["children"]:
            walk(c)

    walk(to_json(tree)["root"])
    assert [d["id"] for d in flat] == [n.id for n in tree.nodes]
    for d, n in zip(flat, tree.nodes):
        assert d["kind"] == n.kind and d["label"] == label(n).text and d["status"] == "IDLE"
        expected = {
            "mission": ("time_limit", getattr(n, "time_limit", None)),
            "finally": ("theta", getattr(n, "theta", None)),
            "task": ("task", n.name),
            "action": ("t_task_max", getattr(n, "t_max", None)),
            "condition": ("text", getattr(n, "text", None)),
        }.get(n.kind)
        if expected:
            assert d[expected[0]] == expected[1]


@needs_dot
def test_export_dispatches_every_format(tree: bt.BehaviorTree) -> None:
    """export() gives bytes for png and text for every other format, and refuses unknown ones."""
    for fmt in FORMATS:
        out = export(tree, fmt)  # type: ignore[arg-type]
        assert isinstance(out, bytes if fmt == "png" else str) and out
    assert export(tree, "dot") == to_dot(tree)
    assert export(tree, "groot") == to_groot(tree)
    assert json.loads(export(tree, "json")) == to_json(tree)
    with pytest.raises(CompileError, match="unknown export format"):
        export(tree, "pdf")  # type: ignore[arg-type]


# ---------------------------------------------------------------- the δMonitor in the exports

# A U whose right side is a bare task: no arrangement of nodes keeps it, so every construction
# that repairs the tree (sound, recover) puts a δMonitor under the root for it (bt_engine.guard).
_TASK = "(∨ (∧ true g{i}) (∧ (∧ true p{i}) (U true (∧ Action_{i} true))))"
UNTIL_BARE = f"U {_TASK.format(i=0)} {_TASK.format(i=1)}"
MONITORED = [("keydoor", c, "always") for c in ("sound", "paper", "recover")] + [
    (UNTIL_BARE, c, "auto") for c in ("sound", "recover")]


@pytest.fixture(params=MONITORED, ids=[f"{'bare-U' if m == UNTIL_BARE else m}-{c}-{w}" for m, c, w in MONITORED])
def monitored(request: pytest.FixtureRequest) -> bt.BehaviorTree:
    mission, construction, monitor = request.param
    spec = str(MISSIONS / f"{mission}.toml") if mission == "keydoor" else mission
    return bt.compile_mission(spec, construction=construction, monitor=monitor)


def test_btcpp_writes_the_monitor_as_its_automaton(monitored: bt.BehaviorTree) -> None:
    """BT.CPP gets the δMonitor as built-ins: its element, named by its label, holds the
    child and a Script that steps Ψ's monitor automaton (tests/test_btcpp.py ticks it)."""
    assert monitored.root.children[0].kind == "monitor"
    ex = to_btcpp(monitored)
    assert export(monitored, "btcpp") == export(monitored, "groot") == to_groot(monitored) == ex.xml
    elements = list(ET.fromstring(ex.xml).find("BehaviorTree").iter())[1:]  # type: ignore[union-attr]
    mon = elements[ex.uids["0.0"] - 1]
    assert mon.tag == "Sequence" and mon.get("name") == label(monitored.root.children[0]).text
    step = [el for el in mon if el.tag == "Script"]
    assert len(step) == 1 and "_m0_0 :=" in step[0].get("code", "") and "states" in step[0].get("name", "")


# Three bare tasks in a U chain, each condition its own proposition: a monitor state reads 15.
_WIDE = "(∨ (∧ true g{i}) (∧ (∧ q{i} p{i}) (U r{i} (∧ Action_{i} s{i}))))"
UNTIL_WIDE = f"U {_WIDE.format(i=0)} (U {_WIDE.format(i=1)} {_WIDE.format(i=2)})"


def test_btcpp_refuses_a_monitor_over_its_bound() -> None:
    """A monitor whose automaton is beyond the stated bound is refused with the reason and
    the bound — never a tree without it (which would not keep Ψ)."""
    from bt_engine.export.btcpp import MONITOR_MAX_INPUTS, ExportError

    tree = bt.compile_mission(UNTIL_WIDE)
    for write in (to_btcpp, to_groot, lambda t: export(t, "btcpp")):
        with pytest.raises(ExportError, match=rf"δMonitor 0\.0: its LTLf monitor is too large.*reads 15 propositions "
                                              rf"\(more than {MONITOR_MAX_INPUTS}\).*export a tree without it"):
            write(tree)


def test_the_other_exports_draw_the_monitor(monitored: bt.BehaviorTree) -> None:
    """DOT, ASCII and JSON write the monitored tree whole, whatever the construction."""
    dot = to_dot(monitored)
    assert "δMonitor" in dot and dot.count(" -> ") >= len(monitored.nodes) - 1
    lines = to_ascii(ticked(monitored)).splitlines()
    assert len(lines) == len(monitored.nodes) and lines[1].startswith("└── ◇ δMonitor")
    data = to_json(monitored)
    assert count_nodes(data["root"]) == len(monitored.nodes)
    assert data["root"]["children"][0]["kind"] == "monitor" and data["construction"] == monitored.construction


def test_cli_writes_a_monitored_tree_and_refuses_one_over_the_bound(tmp_path: Path) -> None:
    """``ltlfbt compile --format btcpp``: a mission kept by a δMonitor is written (exit 0); one
    whose monitor is over the bound is refused (exit 2, the reason, no file), as is the same
    mission with ``--monitor never`` (by the construction)."""
    import subprocess
    import sys

    out = tmp_path / "t.xml"
    p = subprocess.run([sys.executable, "-m", "ltlfbt", "compile", UNTIL_BARE, "--format", "btcpp", "-o", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0 and "δMonitor" in out.read_text(encoding="utf-8"), p.stderr
    out.unlink()
    for extra, why in (((), "too large"), (("--monitor", "never"), "right operand of U")):
        p = subprocess.run([sys.executable, "-m", "ltlfbt", "compile", UNTIL_WIDE, "--format", "btcpp",
                            "-o", str(out), *extra], capture_output=True, text=True)
        assert p.returncode == 2 and why in p.stderr and "Traceback" not in p.stderr and not out.exists(), p.stderr

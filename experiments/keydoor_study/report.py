"""The Markdown: the paper's table, the table per kind, the prediction checked, the targets,
every disturbed or failed trial; table.md and the figure written (:func:`write_outputs`)."""

from __future__ import annotations

import shutil
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

from ..stats import wilson
from .explain import missed_moment
from .figures import write_figure
from .plan import CELLS, MODE_TITLE, MODES, PAPER, PREDICTION, TREE_MODES
from .results import Row
from .tally import _kind_cells, _modes, _rate, _sum, _tally, agreement


def render_table(rows: Sequence[Row], with_paper: bool = False) -> str:
    """The paper's table (trials of ``table = paper``): Table 3's layout per mode (Status ×
    Normal / disturbances in Task^Key, ^Door, ^Prize), then success rates with Wilson 95 %
    intervals. ``with_paper`` puts the paper's counts beside ours."""
    rows = [r for r in rows if r.table == "paper"]
    t = _tally(rows, lambda r: r.stage)
    modes = _modes(rows)
    lines: list[str] = []
    head = "| Status | Normal | Human disturbances in Task^Key | Task^Door | Task^Prize |"
    for m in modes:
        lines += [f"**{MODE_TITLE[m]}**", "", head, "|---|---:|---:|---:|---:|"]
        for i, label in enumerate(("Success", "Failure")):
            cells = []
            for cell in CELLS:
                k, n = t[m].get(cell, (0, 0))
                ours = (k, n - k)[i]
                cells.append(f"{ours} ({PAPER[m][cell][i]})" if with_paper and m in PAPER else str(ours))
            lines.append(f"| **{label}** | " + " | ".join(cells) + " |")
        lines.append("")
    if with_paper:
        lines += ["Each cell: this reproduction (the paper's Table 3 in parentheses; the paper has no `recover`).", ""]
    lines += ["Success rates with Wilson 95 % confidence intervals:", "",
              "| mode | Normal | Task^Key | Task^Door | Task^Prize | all disturbed | all |", "|---|---|---|---|---|---|---|"]
    groups = [[c] for c in CELLS] + [["key", "door", "prize"], list(CELLS)]
    tallies = [(m, t[m]) for m in modes]
    if with_paper:
        tallies += [(f"paper, {m}", {c: (s, s + f) for c, (s, f) in PAPER[m].items()}) for m in PAPER]
    for name, tm in tallies:
        lines.append(f"| {name} | " + " | ".join(_rate(*_sum(tm, g)) for g in groups) + " |")
    lines += ["", "Trials: " + ", ".join(f"{m} {_sum(t[m], CELLS)[1]}" for m in modes)
              + ". A TIMEOUT or ERROR outcome counts as a failure."]
    if "baseline" in t:
        for m in (x for x in modes if x != "baseline"):
            b, o = _sum(t["baseline"], CELLS[1:]), _sum(t[m], CELLS[1:])
            if b[1] and o[1]:
                (blo, bhi), (olo, ohi) = wilson(*b), wilson(*o)
                apart = "apart" if bhi < olo or ohi < blo else "overlapping"
                lines.append(f"All disturbed, {m} against baseline: [{olo:.2f}, {ohi:.2f}] and [{blo:.2f}, {bhi:.2f}], "
                             f"the intervals {apart}.")
    return "\n".join(lines) + "\n"


def render_kind_table(rows: Sequence[Row]) -> str:
    """Every stage × kind cell (all the trials of that cell, both tables), per mode success
    with Wilson 95 % intervals; the undisturbed trials as the first line."""
    t = _tally(rows, lambda r: r.label)
    modes = _modes(rows)
    missed = Counter(r.label for r in rows if missed_moment(r))
    lines = ["| stage | kind | " + " | ".join(modes) + " | missed |", "|---|---|" + "---|" * (len(modes) + 1)]
    for cell in ["normal", *_kind_cells(rows)]:
        if not any(cell in t[m] for m in modes):
            continue
        stage, _, kind = cell.partition(":")
        n = sum(t[m].get(cell, (0, 0))[1] for m in modes)
        lines.append(f"| {stage} | {kind or '(undisturbed)'} | "
                     + " | ".join(_rate(*t[m].get(cell, (0, 0))) for m in modes)
                     + (f" | {missed[cell]} of {n} |" if kind else " | |"))
    lines += ["", "Missed: trials (all modes) whose disturbance came after the stage's action had ended, found "
              "nothing to snatch, was refused or never fired — the cell's rate then also counts scenes the person "
              "did not disturb."]
    return "\n".join(lines) + "\n"


def render_prediction(rows: Sequence[Row]) -> str:
    """The prediction (:data:`PREDICTION`, docs/keydoor-study.md) beside the measured rate,
    cell by cell and mode by mode; **≠** marks a disagreement."""
    t = _tally(rows, lambda r: r.label)
    modes = _modes(rows)
    lines = ["| stage | kind | " + " | ".join(modes) + " |", "|---|---|" + "---|" * len(modes)]
    verdicts: Counter[str] = Counter()
    wrong: list[str] = []
    for cell, pred in PREDICTION.items():
        stage, _, kind = cell.partition(":")
        out = []
        for m in modes:
            p = pred[MODES.index(m)]
            k, n = t.get(m, {}).get(cell, (0, 0))
            v = agreement(p, k, n)
            verdicts[v] += 1
            if v == "disagrees":
                wrong.append(f"{cell} {m}")
            out.append(f"{p} · {_rate(k, n)}" + (" **≠**" if v == "disagrees" else ""))
        lines.append(f"| {stage} | {kind} | " + " | ".join(out) + " |")
    lines += ["", "Each cell: predicted (✓ skill: the action's planner answers it; ✓ re-open: the recover tree "
              "re-runs an earlier task; ✗: no recovery) · measured successes with the Wilson 95 % interval. A ✓ "
              "agrees when the interval reaches 0.9, a ✗ when it reaches 0.1; **≠** marks a disagreement.", "",
              f"{verdicts['agrees']} agree, {verdicts['disagrees']} disagree, {verdicts['not run']} not run"
              + (f" (disagreeing: {', '.join(wrong)})." if wrong else ".")]
    return "\n".join(lines) + "\n"


def render_targets(rows: Sequence[Row]) -> str:
    """The issue's targets, each with what was measured and whether it is met."""
    paper = _tally([r for r in rows if r.table == "paper"], lambda r: r.stage)
    kinds = _tally(rows, lambda r: r.label)
    lines = ["| target | measured | met |", "|---|---|---|"]

    def add(target: str, kn: tuple[int, int], ok: Callable[[float], bool]) -> None:
        k, n = kn
        lines.append(f"| {target} | {_rate(k, n)} | {('yes' if ok(k / n) else '**no**') if n else '–'} |")

    if "sound" in paper:
        add("paper's table: sound ≥ 90 % of disturbed trials", _sum(paper["sound"], CELLS[1:]), lambda p: p >= 0.9)
    if "baseline" in paper:
        add("paper's table: baseline ≤ 10 % of disturbed trials", _sum(paper["baseline"], CELLS[1:]), lambda p: p <= 0.1)
    if "sound" in paper and "baseline" in paper:
        s, b = _sum(paper["sound"], CELLS[1:]), _sum(paper["baseline"], CELLS[1:])
        if s[1] and b[1]:
            apart = wilson(*b)[1] < wilson(*s)[0]
            lines.append(f"| the sound and baseline intervals apart | {_rate(*s)} vs {_rate(*b)} | "
                         f"{'yes' if apart else '**no**'} |")
    for m in _modes(rows):
        add(f"undisturbed ≥ 98 %: {m}", kinds.get(m, {}).get("normal", (0, 0)), lambda p: p >= 0.98)
    if "recover" in kinds:
        for cell in ("door:knock-key", "door:snatch"):
            add(f"recover {cell} ≥ 90 %", kinds["recover"].get(cell, (0, 0)), lambda p: p >= 0.9)
    if "recover" in kinds and "sound" in kinds:
        worse = []
        for cell in ["normal", *_kind_cells(rows)]:
            r, s = kinds["recover"].get(cell, (0, 0)), kinds["sound"].get(cell, (0, 0))
            if r[1] and s[1] and wilson(*r)[1] < wilson(*s)[0]:
                worse.append(f"{cell} ({_rate(*r)} vs {_rate(*s)})")
        lines.append("| no cell where recover does worse than sound beyond noise (the intervals apart) | "
                     + ("; ".join(worse) or "none") + f" | {'**no**' if worse else 'yes'} |")
    tree_ok = [r for r in rows if r.mode in TREE_MODES and r.outcome == "SUCCESS"]
    bad = [r for r in tree_ok if r.trace_satisfies is not True]
    lines.append(f"| every successful sound/recover trace satisfies Ψ^KD | {len(tree_ok) - len(bad)}/{len(tree_ok)} | "
                 f"{'yes' if not bad else '**no**: ' + ', '.join(f'{r.mode} #{r.index}' for r in bad)} |")
    return "\n".join(lines) + "\n"


def render_success_kinds(rows: Sequence[Row]) -> str:
    """What a SUCCESS in the tables is: the mission process's outcome (the tree's root, the
    baseline's chain) beside the sim's ground truth at the end — all three postconditions
    (``success``), and the trace's verdict under Ψ^KD — per mode."""
    lines = ["| mode | SUCCESS (the tables) | of them: the sim's `success` at the end | of them: the trace satisfies Ψ^KD "
             "| FAILURE with the sim's `success` at the end |", "|---|---:|---:|---:|---:|"]
    for m in _modes(rows):
        mine = [r for r in rows if r.mode == m]
        ok = [r for r in mine if r.outcome == "SUCCESS"]
        sim_ok = sum("success" in r.ground_truth.split() for r in ok)
        sat = sum(r.trace_satisfies is True for r in ok)
        other = sum("success" in r.ground_truth.split() for r in mine if r.outcome != "SUCCESS")
        lines.append(f"| {m} | {len(ok)}/{len(mine)} | {sim_ok}/{len(ok)} | {sat}/{len(ok)} | {other} |")
    return "\n".join(lines) + "\n"


def render_failures(rows: Sequence[Row]) -> str:
    """Every disturbed or failed trial, with what the person did and the reason (for a tree
    success: how it recovered)."""
    lines = ["| mode | trial | seed | disturbance | moment | what the sim did | outcome | ticks | Ψ^KD | reason |",
             "|---|---:|---:|---|---:|---|---|---:|---|---|"]
    for r in sorted(rows, key=lambda r: (MODES.index(r.mode) if r.mode in MODES else 9, r.index)):
        if r.outcome == "SUCCESS" and not r.kind and not r.reason.startswith("recovered"):
            continue
        sat = {True: "✓", False: "✗", None: "–"}[r.trace_satisfies]
        moment = f"+{r.delay}" if r.delay is not None else ""
        if r.fired_at is not None:
            moment += f" (tick {r.fired_at})"
        lines.append(f"| {r.mode} | {r.index} | {r.seed} | {r.label if r.kind else 'none'} | {moment} | "
                     f"{r.effect.replace('|', '/')} | {r.outcome} | {r.ticks} | {sat} | {r.reason.replace('|', '/')} |")
    return "\n".join(lines) + "\n" if len(lines) > 2 else ""


def render_report(rows: Sequence[Row], figure: str | None = None) -> str:
    """table.md: both tables, the prediction checked, the targets, every disturbed or failed trial."""
    text = "## The paper's table\n\n" + render_table(rows, with_paper=True)
    text += "\n## Per kind\n\nSuccesses per stage × kind cell (every trial of the cell, both tables):\n\n"
    text += render_kind_table(rows)
    if figure:
        text += f"\n![Success per cell with Wilson 95 % intervals, the modes side by side]({figure})\n"
    text += "\n## The prediction checked\n\n" + render_prediction(rows)
    text += "\n## Targets\n\n" + render_targets(rows)
    text += ("\n## Which success the tables count\n\nThe mission process's outcome — the tree's root status (sound, "
             "recover), the if-else chain's verdict (baseline: all three postconditions seen after its last skill) — "
             "beside the sim's ground truth at the end of the trial and Ψ^KD on the trace:\n\n" + render_success_kinds(rows))
    fails = render_failures(rows)
    if fails:
        text += ("\n## Every disturbed or failed trial\n\nMoment: ticks after the stage's action first ran (a snatch: "
                 "its tick of the hold, the n-th tick the gripper held a block), and the tick it fired; Ψ^KD: whether "
                 "the trace satisfies the formula.\n\n" + fails)
    return text


def write_outputs(out: Path, rows: Sequence[Row], docs: Path | None = None,
                  log: Callable[[str], None] = lambda s: None) -> list[Path]:
    """table.md and the figure (copied into ``docs`` when given); the paths written."""
    out = Path(out)
    files: list[Path] = []
    try:
        figs = write_figure(rows, out)
    except ImportError:
        log("no figure: matplotlib is not installed (pip install 'ltlfbt[experiments]')")
        figs = []
    files += figs
    if docs is not None and figs:
        docs.mkdir(parents=True, exist_ok=True)
        for p in figs:
            shutil.copyfile(p, docs / p.name)
            files.append(docs / p.name)
    (out / "table.md").write_text(render_report(rows, figs[0].name if figs else None), encoding="utf-8")
    return [out / "table.md", *files]

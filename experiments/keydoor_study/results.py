"""results.csv: one :class:`Row` per trial, written and read (an older two-mode study's too),
and which trials of a plan are still to run (:func:`pending`)."""

from __future__ import annotations

import csv
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .plan import LEGACY_MODES, TrialSpec

COLUMNS = ("mode", "index", "seed", "table", "stage", "kind", "delay", "outcome", "ticks", "wall_s", "trace_satisfies",
           "fired_at", "effect", "reopens", "steps_per_tick", "reason", "ground_truth", "dir")
LEGACY_COLUMNS = ("mode", "index", "seed", "stage", "kind", "outcome", "ticks", "wall_s", "trace_satisfies", "fired_at",
                  "steps_per_tick", "reason", "ground_truth", "dir")  # the two-mode study's results.csv


@dataclass(slots=True)
class Row:
    """One line of results.csv."""

    mode: str
    index: int
    seed: int
    table: str
    stage: str
    kind: str
    delay: int | None
    outcome: str  # SUCCESS | FAILURE | TIMEOUT | ERROR
    ticks: int
    wall_s: float
    trace_satisfies: bool | None
    fired_at: int | None  # the tick the disturbance fired at
    effect: str  # what the sim did (its answer to the disturb request)
    reopens: int  # the recover tree's re-openings (summary.json ``recoveries``)
    steps_per_tick: float | None  # sim control steps per tick (10: the tick period is in sim time)
    reason: str
    ground_truth: str  # the sim's predicates at the end that were true
    dir: str

    @property
    def spec(self) -> TrialSpec:
        return TrialSpec(self.mode, self.index, self.seed, self.stage, self.kind, self.delay, self.table)

    @property
    def label(self) -> str:
        """``normal`` or ``STAGE:KIND``."""
        return f"{self.stage}:{self.kind}" if self.kind else "normal"


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def write_csv(rows: Iterable[Row], path: Path) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_fmt(getattr(r, c)) for c in COLUMNS])
    tmp.replace(path)


def read_csv(path: Path) -> list[Row]:
    """Rows of a results.csv (this study's, or the older two-mode study's: its ``bt`` read as
    ``sound``, its trials in the paper's table with the fixed moment 2); ValueError when it is
    neither."""
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        names = tuple(reader.fieldnames or ())
        if names not in (COLUMNS, LEGACY_COLUMNS):
            raise ValueError(f"{path} is not a results.csv of the key-door study (columns {reader.fieldnames})")
        legacy = names == LEGACY_COLUMNS
        rows = []
        for d in reader:
            def opt(x: str, t):
                return None if x == "" else t(x)
            rows.append(Row(
                mode=LEGACY_MODES.get(d["mode"], d["mode"]), index=int(d["index"]), seed=int(d["seed"]),
                table="paper" if legacy else d["table"], stage=d["stage"], kind=d["kind"],
                delay=(2 if d["kind"] else None) if legacy else opt(d["delay"], int),
                outcome=d["outcome"], ticks=int(d["ticks"]), wall_s=float(d["wall_s"]),
                trace_satisfies=opt(d["trace_satisfies"], lambda x: x == "true"), fired_at=opt(d["fired_at"], int),
                effect="" if legacy else d["effect"], reopens=0 if legacy else int(d["reopens"] or 0),
                steps_per_tick=opt(d["steps_per_tick"], float), reason=d["reason"], ground_truth=d["ground_truth"],
                dir=d["dir"]))
        return rows


def pending(out: Path, specs: Sequence[TrialSpec]) -> tuple[list[TrialSpec], dict[tuple[str, int], Row]]:
    """(the trials of ``specs`` not yet in OUT/results.csv, the rows there by (mode, index)).
    ValueError when a row there is another trial than the plan's at its place."""
    csv_path = Path(out) / "results.csv"
    rows: dict[tuple[str, int], Row] = {}
    if csv_path.exists():
        for r in read_csv(csv_path):
            rows[(r.mode, r.index)] = r
    wanted = {(s.mode, s.index): s for s in specs}
    for key, r in rows.items():
        if key in wanted and r.spec != wanted[key]:
            raise ValueError(f"{csv_path} holds trial {r.spec.name} ({r.label}, moment {r.delay}), this study plans "
                             f"{wanted[key].name} (moment {wanted[key].delay}) there: another --seed, --kinds, "
                             "--trials, --per-kind or --delay; use another --out")
    return [s for s in specs if (s.mode, s.index) not in rows], rows

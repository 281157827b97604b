"""docs/architecture.md against the code: the floors it draws are the import arrows of the
project's modules (every import, lazy ones included, read from the AST as in
tests/test_import_cycles.py), and perception and planners, which share a floor, do not
import each other; the keys its process drawing names and docs/keys.md's table are the ones
services/keys.py builds."""

from __future__ import annotations

import re

from .conftest import ROOT
from .test_import_cycles import PACKAGES, import_graph

KNOWN_CROSSINGS: dict[tuple[str, str], str] = {}
"""Imports the drawing forbids that the code still makes, each with who owns the fix."""


def floors() -> list[list[str]]:
    """The floors of docs/architecture.md § The floors, top first; a floor of several
    packages (``perception | planners``) lists them all."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    block = text.split("## The floors", 1)[1].split("```", 2)[1]
    out = []
    for line in block.strip("\n").splitlines():
        packages = re.split(r"\s{2,}", line.strip())[0]  # the description follows after a gap
        out.append([p.strip() for p in packages.split("|")])
    return out


def test_the_drawing_names_every_package_once():
    names = [p for floor in floors() for p in floor]
    assert sorted(names) == sorted(PACKAGES) and len(set(names)) == len(names)


def test_every_import_goes_down_a_floor():
    level = {p: i for i, floor in enumerate(floors()) for p in floor}
    wrong = {}
    for mod, deps in import_graph().items():
        for dep in deps:
            a, b = mod.split(".")[0], dep.split(".")[0]
            if a != b and level[b] <= level[a]:
                wrong[(mod, dep)] = "same floor" if level[a] == level[b] else "up a floor"
    new = sorted(k for k in wrong if k not in KNOWN_CROSSINGS)
    assert not new, f"imports that docs/architecture.md's floors forbid: {new}"
    gone = sorted(k for k in KNOWN_CROSSINGS if k not in wrong)
    assert not gone, f"no longer made (take them off KNOWN_CROSSINGS): {gone}"


def _key_patterns() -> dict[str, str]:
    """Every key expression services/keys.py builds, ``<…>`` for each argument, without the
    namespace: what the docs may name."""
    import inspect

    from services.keys import Keys

    keys = Keys("NS")
    out = {}
    for name, member in inspect.getmembers(Keys):
        if name.startswith("_") or name in ("ns", "source_of"):
            continue
        if isinstance(member, property):
            out[name] = getattr(keys, name)
        elif callable(member):
            params = [p for p in inspect.signature(member).parameters.values() if p.name != "self"]
            if any(p.kind is p.VAR_POSITIONAL for p in params):
                out[name] = member(keys, "<service>", "…")
            else:
                out[name] = member(keys, *(f"<{p.name}>" for p in params))
    return {n: k.removeprefix("NS/") for n, k in out.items()}


def _normal(key: str) -> str:
    """A key as the docs write it, its placeholders and wildcards reduced to one mark."""
    return re.sub(r"<[^>]*>|\*\*|…", "<>", key)


def test_every_key_architecture_md_draws_is_one_services_keys_builds():
    """The process drawing names keys (``sim/joints``, ``planner/<action>/feedback``…); each is a
    key of services/keys.py, so the drawing cannot name a topic the code never uses."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    drawing = text.split("## The processes", 1)[1].split("```", 2)[1]
    built = [_normal(k) for k in _key_patterns().values()]
    drawn = set(re.findall(r"(?<![\w./])(?:sim|props|perception|planner|bt|sync|health|@sync|@alive)/[\w<>/@*…]+", drawing))
    assert len(drawn) >= 12, drawn  # the drawing still names the keys

    def builds(key: str) -> bool:  # a key, an instance of one (props/planner), or a family (sync/ack)
        key = _normal(key.rstrip("/"))
        return any(re.fullmatch(re.escape(b).replace("<>", "[^/]+"), key) or b.startswith(key + "/") for b in built)

    unknown = sorted(k for k in drawn if not builds(k))
    assert not unknown, f"docs/architecture.md draws keys services/keys.py does not build: {unknown}"


def test_keys_md_lists_every_key_services_keys_builds():
    """docs/keys.md's table is the key space: every key services/keys.py builds has its row."""
    text = (ROOT / "docs" / "keys.md").read_text(encoding="utf-8")
    rows = {_normal(k) for k in re.findall(r"^\| `<ns>/([^`]+)`", text, re.M)}
    patterns = _key_patterns()
    wildcards = {"props_all": "props/<source>", "health_all": "health/<service>/<instance>",
                 "alive_planners": "@alive/<service>/…", "sync_ack": "sync/ack/<stage>/<name>/<instance>",
                 "sync_token": "@sync/<stage>/<name>/<instance>", "camera": "sim/camera/head",
                 "alive": "@alive/<service>/…"}  # subscriptions over a row, and rows written for the one use
    missing = sorted(n for n, k in patterns.items() if _normal(wildcards.get(n, k)) not in rows)
    assert not missing, f"keys docs/keys.md's table does not list: {[(n, patterns[n]) for n in missing]}"

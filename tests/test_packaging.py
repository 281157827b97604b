"""Packaging and floors: ``pip install .`` alone gives the compiler; the extras bring the
robot; no import runs back up a floor (docs/architecture.md).

The core venv is made once for the module: ``python -m venv --without-pip`` and this
interpreter's pip installing a copy of the checkout into it (``pip --python``), so the venv
holds lark, numpy and ltlfbt and nothing else. Every command runs from a directory that is
not the checkout, so nothing resolves through the source tree.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from .conftest import MISSIONS, ROOT

_SKIP = shutil.ignore_patterns(".git", ".venv", "runs", "out", "build", "*.egg-info", "__pycache__", ".pytest_cache",
                               ".hypothesis", "img")


@pytest.fixture(scope="module")
def core(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("core")
    src, venv, work = base / "src", base / "venv", base / "work"
    shutil.copytree(ROOT, src, ignore=_SKIP)
    work.mkdir()
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    p = subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "-q",
                        "--disable-pip-version-check", str(src)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    return {"venv": venv, "work": work, "src": src}


def _env() -> dict[str, str]:
    """The environment less anything that would reach this checkout or the dev venv."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}


def _ltlfbt(core: dict[str, Path], *args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([str(core["venv"] / "bin" / "ltlfbt"), *args], cwd=core["work"], env=_env(), input=stdin,
                          capture_output=True, text=True, timeout=300)


def test_the_core_installs_lark_numpy_and_nothing_else(core):
    p = subprocess.run([str(core["venv"] / "bin" / "python"), "-c",
                        "import importlib.metadata as m; print(' '.join(sorted(d.metadata['Name'].lower() "
                        "for d in m.distributions())))"], cwd=core["work"], env=_env(), capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["lark", "ltlfbt", "numpy"]


def test_the_core_compiles_verifies_and_exports(core):
    p = _ltlfbt(core, "--help")  # every floor's commands are listed, whether or not their extra is there
    assert p.returncode == 0 and all(c in p.stdout for c in ("compile", "verify", "run", "experiment", "watch")), p.stderr
    kd = str(core["src"] / "missions" / "keydoor.toml")
    p = _ltlfbt(core, "compile", kd)
    assert p.returncode == 0 and "δMission" in p.stdout and "psi_key" in p.stdout, p.stderr
    p = _ltlfbt(core, "verify", "--episodes", "300", "--no-progress")
    assert p.returncode == 2 and "give a MISSION" in p.stderr  # bad input: exit 2, no traceback
    p = _ltlfbt(core, "verify", kd, "--episodes", "300", "--no-progress")
    assert p.returncode == 0 and "violations 0" in p.stdout, p.stdout + p.stderr
    for fmt in ("groot", "btcpp", "json", "dot", "svg"):  # a missing directory is made
        p = _ltlfbt(core, "compile", "keydoor", "--format", fmt, "-o", f"new/dir/kd.{fmt}")
        assert p.returncode == 0, p.stderr
        assert (core["work"] / "new" / "dir" / f"kd.{fmt}").stat().st_size > 200
    p = _ltlfbt(core, "lint", "c2h")
    assert p.returncode == 0 and "weaker-than-tree" in p.stdout, p.stdout + p.stderr
    p = _ltlfbt(core, "parse", "--infix", "U F (a) F (b)")
    assert p.returncode == 0 and p.stdout.strip() == "F a U F b"
    trace = '{"a": true}\n{"b": true}\n'
    assert _ltlfbt(core, "check", "a U b", "-", stdin=trace).returncode == 0
    p = _ltlfbt(core, "explain", "G a", "-", stdin=trace)
    assert p.returncode == 1 and "culprit" in p.stdout, p.stdout + p.stderr


@pytest.mark.parametrize("args,extras", [
    (["run", "keydoor"], "sim,stack"),
    (["experiment", "mouse-cheese", "--quick"], "experiments"),
    (["experiment", "keydoor", "--quick"], "sim,stack,experiments"),
    (["watch", "--once"], "stack"),
    (["stack", "down"], "sim,stack"),
])
def test_a_command_without_its_extra_says_what_to_install(core, args, extras):
    p = _ltlfbt(core, *args)
    assert p.returncode == 2, p.stdout + p.stderr
    assert f"pip install 'ltlfbt[{extras}]'" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_the_extras_table_matches_pyproject():
    """ltlfbt/extras.py names each extra of pyproject.toml, and its modules are what those
    extras install (the dev venv has them all)."""
    import importlib.util

    from ltlfbt.extras import EXTRAS

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(EXTRAS) == set(extras) - {"all"}
    assert extras["all"] == [f"ltlfbt[{','.join(EXTRAS)}]"]
    for extra, modules in EXTRAS.items():
        for m in modules:
            assert importlib.util.find_spec(m) is not None, f"{extra}: no module {m}"


def test_one_opencv_in_the_venv():
    """sapien requires opencv-python and the sim extra names the same wheel: no second wheel
    writing cv2 (``make setup`` removes a headless one an older venv kept)."""
    import importlib.metadata

    wheels = sorted({d.metadata["Name"].lower() for d in importlib.metadata.distributions()
                     if d.metadata["Name"].lower().startswith("opencv")})
    assert wheels == ["opencv-python"], f"{wheels}: run `make setup`"


def test_shipped_missions_by_name_from_any_directory(tmp_path):
    """In the dev venv too: a name is the shipped file; a path is a path; an unknown file says what ships."""
    from bt_engine import load_mission
    from bt_engine.mission import mission_file, shipped_missions

    assert {"keydoor", "c2h"} <= set(shipped_missions())
    assert mission_file("keydoor").read_text() == (MISSIONS / "keydoor.toml").read_text()
    assert load_mission("keydoor").name == "keydoor" and load_mission("c2h").name == "c2h"
    p = subprocess.run([sys.executable, "-m", "ltlfbt", "compile", "nothere.toml"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 2 and "keydoor" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_compile_output_that_cannot_be_written_is_bad_input(tmp_path):
    (tmp_path / "afile").write_text("x")
    p = subprocess.run([sys.executable, "-m", "ltlfbt", "compile", "keydoor", "--format", "json", "-o",
                        str(tmp_path / "afile" / "kd.json")], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 2 and "not a directory" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_the_floors_contract_holds_with_no_exception():
    """bt_engine ← sim ← perception | planners ← services ← experiments ← bench ← ltlfbt (import-linter)."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    for c in conf["contracts"]:
        assert not c.get("ignore_imports") and not c.get("unmatched_ignore_imports_alerting"), c["name"]
    lint = Path(sys.executable).parent / "lint-imports"
    p = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0 and "1 kept, 0 broken" in p.stdout, p.stdout + p.stderr

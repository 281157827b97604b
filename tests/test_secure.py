"""The secure Zenoh profile (deploy/secure/, docs/security.md): real router, real Zenoh,
real services, every process authenticated as its role.

One profile (``deploy/secure/make-credentials``, router on a Unix socket) and one stack
(router, grid-world sim) serve the module. The tests show:

- the files are private (0600, directory 0700, whatever the umask) and the script never
  prints a password; it refuses to overwrite a profile without ``--force`` and bad arguments;
- a client without credentials, with a wrong password or an unknown user cannot open a
  session at all;
- per key, only the right role's messages arrive: a witness in the reading role gets the
  right role's put and never the same put from any other role (``sim/cmd``, ``sim/move``,
  ``props/perception``, ``props/planner``, ``bt/result``, goal feedback, planner tokens);
  only the sim answers ``sim/control``, only the ticker reaches a planner's queryable;
- an authenticated client in the wrong role cannot move the mouse in the real sim (its
  moves never arrive; a planner's identical moves do);
- the c2h mission succeeds under the profile (sim, planner, ticker each in its role).

``test_keydoor_mission_under_the_profile`` (markers ``chaos``, ``sim``; collected only with
``LTLFBT_CHAOS=1``, ``make chaos``) does the key-door mission on the Fetch under the
profile, router on loopback TCP, after a perception-role client failed to move the arm.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from bt_engine import holds, load_mission
from bt_engine.traceio import read_trace
from services.keys import Keys, decode, encode
from services.launch import ROOT, Stack

from .conftest import MISSIONS, assert_mission_succeeded

MAKE = ROOT / "deploy" / "secure" / "make-credentials"
ROLES = ("sim", "perception", "planner", "ticker", "ops", "observer")
C2H = MISSIONS / "c2h.toml"
P_IN = "0.95"


@dataclass
class Profile:
    out: Path
    ns: str
    endpoint: str
    stdout: str
    stderr: str

    def config(self, role: str) -> str:
        return str(self.out / f"{role}.json5")

    def env(self, role: str) -> dict[str, str]:
        return {"LTLFBT_ZENOH_CONFIG": str(self.out / ("router.json5" if role == "router" else f"{role}.json5"))}

    def passwords(self) -> dict[str, str]:
        lines = (self.out / "credentials.txt").read_text().splitlines()
        return dict(line.split(":", 1) for line in lines if line)


def _make(out: Path, *args: str, umask: int = 0o022) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(MAKE), "--out", str(out), *args], capture_output=True, text=True,
                          timeout=60, umask=umask)


def _short_dir() -> Path:
    """A private directory with a short path: a Unix socket's path has at most 107 bytes."""
    return Path(tempfile.mkdtemp(prefix="ltlfbt-sec-"))


def _open(profile: Profile | None, role: str | None = None, **auth: str):
    """A session in ``role`` (its config file), or a client of the profile's router with ``auth`` only."""
    import zenoh

    if role is not None:
        return zenoh.open(zenoh.Config.from_file(profile.config(role)))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([profile.endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    for k, v in auth.items():
        conf.insert_json5(f"transport/auth/usrpwd/{k}", json.dumps(v))
    return zenoh.open(conf)


@pytest.fixture(scope="module")
def profile():
    base = _short_dir()
    out = base / "p"
    ns = f"ltlfbt/secure{os.getpid()}"
    endpoint = f"unixsock-stream/{out}/router.sock"
    p = _make(out, "--ns", ns, "--endpoint", endpoint, umask=0)  # a careless umask: the files stay private
    assert p.returncode == 0, p.stderr
    try:
        yield Profile(out, ns, endpoint, p.stdout, p.stderr)
    finally:
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture(scope="module")
def stack(profile, tmp_path_factory):
    st = Stack(tmp_path_factory.mktemp("secure-stack"), ns=profile.ns, endpoint=profile.endpoint)
    try:
        st.start("router", "router", env=profile.env("router"))
        assert st.wait_log("router", "up:", 20), st.log("router")
        st.start("sim", "sim_grid", "--seed", "3", "--p-in", P_IN, "--rate", "4", env=profile.env("sim"))
        assert st.wait_log("sim", "steps/s", 20), st.log("sim")
        yield st
    finally:
        st.close()


@pytest.fixture(scope="module")
def sessions(profile, stack):
    """One session per role (the would-be attackers), opened once."""
    opened = {role: _open(profile, role) for role in ROLES}
    try:
        yield opened
    finally:
        for s in opened.values():
            s.close()


# ---- the files

def test_credentials_files_are_private(profile):
    out = profile.out
    assert stat.S_IMODE(out.stat().st_mode) == 0o700
    names = {p.name for p in out.iterdir()}
    assert {"credentials.txt", "router.json5", "profile.json"} | {f"{r}.json5" for r in ROLES} <= names
    for p in out.iterdir():
        if p.is_file():
            assert stat.S_IMODE(p.stat().st_mode) == 0o600, f"{p.name}: mode {stat.S_IMODE(p.stat().st_mode):o}"
    pw = profile.passwords()
    assert sorted(pw) == sorted(ROLES)
    assert len(set(pw.values())) == len(ROLES) and all(len(v) >= 32 for v in pw.values())
    for v in pw.values():
        assert v not in profile.stdout and v not in profile.stderr, "make-credentials printed a password"
    for role in ROLES:
        text = (out / f"{role}.json5").read_text()
        assert f'"user": "{role}"' in text and pw[role] in text
        assert all(pw[r] not in text for r in ROLES if r != role)
    router = (out / "router.json5").read_text()
    assert all(v not in router for v in pw.values())
    assert '"default_permission": "deny"' in router and '"enabled": true' in router


def test_make_credentials_refuses_to_overwrite_and_bad_input(tmp_path):
    out = tmp_path / "again"
    assert _make(out).returncode == 0
    before = (out / "credentials.txt").read_text()
    p = _make(out)
    assert p.returncode == 1 and "--force" in p.stderr
    assert (out / "credentials.txt").read_text() == before
    (out / "router.json5").write_text("{}")  # an old profile's rules: --refresh rewrites them, same passwords
    p = _make(out, "--refresh")
    assert p.returncode == 0 and (out / "credentials.txt").read_text() == before, p.stderr
    assert '"default_permission": "deny"' in (out / "router.json5").read_text()
    assert _make(out, "--refresh", "--force").returncode == 2
    assert _make(tmp_path / "nothing", "--refresh").returncode == 2 and not (tmp_path / "nothing").exists()
    os.chmod(out / "ops.json5", 0o644)  # a file someone loosened: --force writes it private again
    p = _make(out, "--force")
    assert p.returncode == 0, p.stderr
    assert (out / "credentials.txt").read_text() != before
    assert stat.S_IMODE((out / "ops.json5").stat().st_mode) == 0o600
    for bad in (["--endpoint", "tcp/0.0.0.0:7447"], ["--endpoint", "unixsock-stream/relative.sock"],
                ["--endpoint", "unixsock-stream/" + "/x" * 80], ["--ns", "ltlfbt/**"], ["--ns", "a//b"]):
        p = _make(tmp_path / "bad", *bad)
        assert p.returncode == 2 and "error" in p.stderr and "Traceback" not in p.stderr, (bad, p.stderr)
    assert not (tmp_path / "bad").exists()


def test_supervisord_conf_gives_every_program_its_role(tmp_path):
    """deploy/up --secure's supervisord config: each program of deploy/supervisord.conf runs as its role."""
    import configparser

    creds, conf = tmp_path / "creds", tmp_path / "supervisord.conf"
    cmd = [sys.executable, str(ROOT / "deploy" / "secure" / "supervisord-conf"), "--creds", str(creds), "--ns",
           "ltlfbt/fetch", "--endpoint", "tcp/127.0.0.1:7447", "--in", str(ROOT / "deploy" / "supervisord.conf"),
           "--out", str(conf)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert stat.S_IMODE((creds / "credentials.txt").stat().st_mode) == 0o600  # made on first use
    cp = configparser.RawConfigParser(strict=True)  # strict: no duplicate keys either
    cp.read_string(conf.read_text())
    programs = [s for s in cp.sections() if s.startswith("program:")]
    assert {"program:router", "program:sim", "program:ticker"} <= set(programs)
    for section in programs:
        name = section.split(":", 1)[1]
        role = next(r for r in ("router", "sim", "perception", "planner", "ticker") if name.startswith(r))
        assert f'LTLFBT_ZENOH_CONFIG="{creds / (role + ".json5")}"' in cp.get(section, "environment"), section
    pw = (creds / "credentials.txt").read_text()
    (creds / "router.json5").write_text("{}")  # made by an older checkout: this one's rules, same passwords
    assert subprocess.run(cmd, capture_output=True, timeout=60).returncode == 0
    assert '"access_control"' in (creds / "router.json5").read_text() and (creds / "credentials.txt").read_text() == pw
    p = subprocess.run(cmd[:5] + ["ltlfbt/other"] + cmd[6:], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "make-credentials --force" in p.stderr  # a profile for another namespace
    bad = tmp_path / "bad.conf"
    bad.write_text("[program:recorder]\ncommand=true\n")
    p = subprocess.run(cmd[:-4] + ["--in", str(bad), "--out", str(tmp_path / "x.conf")], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "recorder" in p.stderr and not (tmp_path / "x.conf").exists()


# ---- authentication

def test_client_without_credentials_is_refused(profile, stack):
    import zenoh

    pw = profile.passwords()
    for auth in ({}, {"user": "planner", "password": pw["planner"] + "x"}, {"user": "planner", "password": pw["ops"]},
                 {"user": "intruder", "password": pw["planner"]}):
        with pytest.raises(zenoh.ZError):
            _open(profile, **auth).close()
    with _open(profile, user="planner", password=pw["planner"]):  # the same client with the right password
        pass
    assert stack.alive("router") and stack.alive("sim")


# ---- authorization: who may put, serve, query, declare tokens

class Inbox:
    """Everything a subscriber (or liveliness subscriber) receives."""

    def __init__(self) -> None:
        self.samples: list[bytes] = []
        self.keys: list[str] = []

    def __call__(self, sample) -> None:
        self.keys.append(str(sample.key_expr))
        self.samples.append(bytes(sample.payload.to_bytes()))

    def wait_for(self, payload: bytes, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if payload in self.samples:
                return True
            time.sleep(0.05)
        return payload in self.samples


def _payload(kind: str, tag: int) -> bytes:
    """A well-formed message of ``kind`` carrying ``tag`` (which role sent it)."""
    if kind == "cmd":
        return encode("cmd", arm=[0.1 * tag] * 7, gripper=-1.0, source=f"tag{tag}", step=tag)
    if kind == "move":
        return encode("move", action="up", step=10_000 + tag, source=f"tag{tag}")
    if kind == "props":
        return encode("props", seq=tag, t=time.time(), props={"KeyStacked": True, "NoErr": True, "Cheese": True})
    if kind == "result":
        return encode("result", outcome="SUCCESS", trace_satisfies=True, ticks=tag, mission="c2h", t=time.time())
    if kind == "feedback":
        return encode("feedback", goal_id=tag, state="done", planner=f"tag{tag}")
    raise ValueError(kind)


# key (under <ns>), message kind, the role that writes it, a role that reads it
WRITES = [
    ("sim/cmd", "cmd", "planner", "sim"),
    ("sim/move", "move", "planner", "sim"),
    ("props/perception", "props", "perception", "ticker"),
    ("props/planner", "props", "planner", "ticker"),
    ("bt/result", "result", "ticker", "observer"),
    ("planner/Action_Cheese/feedback", "feedback", "planner", "ticker"),
]


@pytest.mark.parametrize("key,kind,writer,reader", WRITES, ids=[w[0] for w in WRITES])
def test_only_the_right_role_writes(profile, sessions, key, kind, writer, reader):
    full = f"{profile.ns}/{key}"
    inbox = Inbox()

    def deliver(payload: bytes) -> None:  # the writer's put does reach the reader
        end = time.monotonic() + 10
        while time.monotonic() < end and payload not in inbox.samples:
            sessions[writer].put(full, payload)
            inbox.wait_for(payload, 0.5)
        assert payload in inbox.samples, f"{reader} never received {writer}'s put on {key}"

    with _open(profile, reader) as witness:
        sub = witness.declare_subscriber(full, inbox)
        deliver(_payload(kind, 98))  # the subscription is in place before the forgeries
        forged = {role: _payload(kind, i) for i, role in enumerate(ROLES) if role != writer}
        for _ in range(3):
            for role, payload in forged.items():
                sessions[role].put(full, payload)
        deliver(_payload(kind, 99))
        time.sleep(0.5)
        sub.undeclare()
    leaked = [role for role, payload in forged.items() if payload in inbox.samples]
    assert not leaked, f"puts on {key} from {leaked} reached the {reader}"
    assert all(k == full for k in inbox.keys)


def test_only_the_sim_serves_control(profile, stack, sessions):
    full = f"{profile.ns}/sim/control"
    asked: dict[str, int] = {}

    def fake(role):
        def answer(query) -> None:
            asked[role] = asked.get(role, 0) + 1
            query.reply(full, encode("control_reply", ok=True, msg=f"forged by {role}"))
        return answer

    # (a session's own queryables also answer its own queries, without the router: the
    # querier is another session than the impostors)
    impostors = [sessions[r].declare_queryable(full, fake(r)) for r in ROLES if r != "sim"]
    time.sleep(0.5)
    try:
        req = encode("control", op="state")
        with _open(profile, "ops") as ops:
            replies = [decode("control_reply", r.ok.payload)
                       for r in ops.get(full, payload=req, timeout=5.0, consolidation=_none())]
        assert replies and all(r["msg"].startswith("step ") for r in replies), replies  # the grid sim's answer only
        assert not asked, f"queries reached impostors {sorted(asked)}"
        for role in ("perception", "planner", "ticker", "observer", "sim"):  # only ops may ask
            with _open(profile, role) as s:
                assert not list(s.get(full, payload=req, timeout=2.0)), f"{role} got a control reply"
    finally:
        for q in impostors:
            q.undeclare()
    assert "forged" not in stack.log("sim")


def test_only_the_ticker_reaches_a_planner(profile, sessions):
    """A planner's goal queryable (the way to make a planner move the robot) answers the ticker alone."""
    full = f"{profile.ns}/planner/Action_Probe"
    asked: list[int] = []

    def serve(query) -> None:
        goal = decode("goal", query.payload)
        asked.append(goal["goal_id"])
        query.reply(full, encode("goal_reply", accepted=True, goal_id=goal["goal_id"], planner="probe"))

    with _open(profile, "planner") as planner:
        q = planner.declare_queryable(full, serve)
        time.sleep(0.5)
        for i, role in enumerate(ROLES):
            if role == "ticker":
                continue
            goal = encode("goal", op="start", goal_id=i, action="Action_Probe")
            assert not list(sessions[role].get(full, payload=goal, timeout=2.0)), f"{role} got a goal reply"
        assert not asked, f"goals {asked} reached the planner from other roles than the ticker"
        goal = encode("goal", op="start", goal_id=99, action="Action_Probe")
        replies = list(sessions["ticker"].get(full, payload=goal, timeout=5.0))
        assert asked == [99] and decode("goal_reply", replies[0].ok.payload)["accepted"]
        q.undeclare()


# token key (under <ns>/@alive), the role that declares it, a role that watches it
TOKENS = [
    ("planner/Action_Cheese", "planner", "ticker"),  # a fake planner would be sent goals
    ("ticker", "ticker", "planner"),  # the planners' dead-man rule watches it
    ("sim/keydoor", "sim", "observer"),  # (the grid sim holds sim/gridworld in this module)
]


@pytest.mark.parametrize("key,owner,watcher", TOKENS, ids=[t[0] for t in TOKENS])
def test_only_the_right_role_declares_tokens(profile, sessions, key, owner, watcher):
    base = f"{profile.ns}/@alive/{key}"
    inbox = Inbox()
    with _open(profile, watcher) as w:
        sub = w.liveliness().declare_subscriber(f"{base}/**" if "/" in key else base, inbox, history=True)
        tokens = [sessions[r].liveliness().declare_token(f"{base}/fake-{r}" if "/" in key else base)
                  for r in ROLES if r != owner]
        time.sleep(1.0)
        forged = list(inbox.keys)
        real = sessions[owner].liveliness().declare_token(f"{base}/real" if "/" in key else base)
        end = time.monotonic() + 10
        while time.monotonic() < end and len(inbox.keys) == len(forged):
            time.sleep(0.05)
        time.sleep(0.5)
        for t in (*tokens, real):
            t.undeclare()
        sub.undeclare()
    assert not forged, f"{watcher} saw forged tokens {forged}"
    assert inbox.keys and all("fake" not in k for k in inbox.keys), inbox.keys


# ---- the robot (the grid world's mouse) only moves for planners

def _none():
    import zenoh

    return zenoh.ConsolidationMode.NONE


def _reset(profile, sessions, seed: int) -> None:
    req = encode("control", op="reset", seed=seed, start="s31")
    replies = list(sessions["ops"].get(f"{profile.ns}/sim/control", payload=req, timeout=10.0))
    assert replies and decode("control_reply", replies[0].ok.payload)["ok"]


def _drive(profile, sessions, roles: tuple[str, ...], steps: int, stop_when_moved: bool = False) -> list[int]:
    """``roles`` send the move 'up' for each of ``steps`` sim steps; the mouse's cells meanwhile."""
    from sim.gridworld import cell_of

    cells: list[int] = []
    seen = 0
    inbox = Inbox()
    props = sessions["ticker"].declare_subscriber(f"{profile.ns}/props/sim", inbox)
    end = time.monotonic() + 60
    try:
        while time.monotonic() < end and len(cells) < steps and not (stop_when_moved and len(set(cells)) > 1):
            if len(inbox.samples) > seen:
                seen = len(inbox.samples)
                msg = decode("props", inbox.samples[seen - 1])
                cells.append(cell_of(msg["props"]))
                for role in roles:
                    sessions[role].put(f"{profile.ns}/sim/move",
                                       encode("move", action="up", step=msg["seq"], source=role))
            time.sleep(0.02)
    finally:
        props.undeclare()
    return cells


def test_control_script_as_ops_only(profile, stack):
    """deploy/secure/control (what deploy/up --secure disturbs with) works in the ops role, in no other."""
    control = [sys.executable, str(ROOT / "deploy" / "secure" / "control"), "--ns", profile.ns, "--timeout", "5"]
    p = subprocess.run([*control, "--config", profile.config("ops"), "disturb", "s32"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0 and "mouse put on s32" in p.stdout, p.stdout + p.stderr
    p = subprocess.run([*control, "state"], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "LTLFBT_ZENOH_CONFIG": profile.config("observer")})
    assert p.returncode == 1 and "no reply" in p.stderr, p.stdout + p.stderr
    p = subprocess.run([*control, "--config", str(profile.out / "missing.json5"), "state"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "missing.json5" in p.stderr and "Traceback" not in p.stderr


def test_plain_client_joins_with_a_role_config(profile, stack):
    """deploy/examples/plain_client.py under the profile: with the ops role's config it reads the
    propositions and disturbs; as observer it reads but gets no answer; without credentials it
    cannot open a session (exit 1, a message, no traceback)."""
    client = [sys.executable, str(ROOT / "deploy" / "examples" / "plain_client.py"), "--ns", profile.ns, "--sources", "1",
              "--timeout", "20"]
    env = {k: v for k, v in os.environ.items() if k != "LTLFBT_ZENOH_CONFIG"}
    p = subprocess.run([*client, "--config", profile.config("ops"), "--disturb", "s32"], capture_output=True, text=True,
                       timeout=90, env=env)
    assert p.returncode == 0 and "props/sim:" in p.stdout and "mouse put on s32" in p.stdout, p.stdout + p.stderr
    p = subprocess.run([*client, "--disturb", "s33"], capture_output=True, text=True, timeout=90,
                       env={**env, "LTLFBT_ZENOH_CONFIG": profile.config("observer")})
    assert p.returncode == 1 and "props/sim:" in p.stdout and "no reply" in p.stderr, p.stdout + p.stderr
    p = subprocess.run([*client, "--connect", profile.endpoint], capture_output=True, text=True, timeout=90, env=env)
    assert p.returncode == 1 and "cannot open a session" in p.stderr and "Traceback" not in p.stderr, p.stderr
    p = subprocess.run([*client, "--config", str(profile.out / "missing.json5")], capture_output=True, text=True,
                       timeout=90, env=env)
    assert p.returncode == 2 and "missing.json5" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert stack.alive("sim") and stack.alive("router")


def test_wrong_role_cannot_move_the_mouse(profile, stack, sessions):
    from sim.gridworld import HOME_CELL

    _reset(profile, sessions, 5)
    intruders = tuple(r for r in ROLES if r != "planner")
    cells = _drive(profile, sessions, intruders, 10)
    assert len(cells) == 10, f"the sim did not step: {cells}"
    assert set(cells) == {HOME_CELL}, f"the mouse moved for {intruders}: {cells}"
    cells = _drive(profile, sessions, ("planner",), 10, stop_when_moved=True)
    assert set(cells) != {HOME_CELL}, "the planner's moves did not move the mouse either"
    assert stack.alive("sim")


# ---- the demo mission under the profile

def test_c2h_mission_under_the_profile(profile, stack, sessions, tmp_path):
    _reset(profile, sessions, 3)
    mark = len(stack.log("router"))
    result = Inbox()
    sub = sessions["observer"].declare_subscriber(f"{profile.ns}/bt/result", result)
    stack.start("planner", "planner_grid", "--kind", "pi", "--p-in", P_IN, "--instance", "pi1",
                env=profile.env("planner"))
    try:
        assert stack.wait_log("planner", "serving", 30), stack.log("planner")
        out = tmp_path / "c2h"
        p = stack.start("ticker", "ticker", str(C2H), "--out", str(out), "--period", "0.1", "--wait-for", "sim",
                        "--stale", "sim=2", env=profile.env("ticker"))
        try:
            rc = p.wait(120)
        except subprocess.TimeoutExpired:
            pytest.fail("the mission did not finish:\n" + stack.log("ticker")[-3000:])
        assert_mission_succeeded(out, C2H, rc, stack.log("ticker")[-2000:])
        assert "accepted" in stack.log("planner")
        assert result.samples and decode("result", result.samples[-1])["outcome"] == "SUCCESS"  # observers see it
    finally:
        sub.undeclare()
        stack.kill("planner", signal.SIGTERM)
    assert stack.alive("sim") and stack.alive("router")
    # zenoh logs these when a client undeclares a liveliness subscription or token the ACL had
    # denied: a service using a token its role may not see (the planners' dead-man rule did;
    # the forged tokens of the tests above do too, hence only the log since the mission began)
    log = stack.log("router")[mark:]
    for symptom in ("Unknown interest", "Unknown token"):
        assert symptom not in log, log[-2000:]


# ---- the key-door mission under the profile (long: make chaos)

@pytest.mark.chaos  # deselected unless LTLFBT_CHAOS=1 (tests/conftest.py; make chaos)
@pytest.mark.sim
def test_keydoor_mission_under_the_profile(tmp_path):
    from services.launch import free_port

    out = tmp_path / "profile"
    port = free_port()
    ns = f"ltlfbt/securekd{port}"
    endpoint = f"tcp/127.0.0.1:{port}"
    p = _make(out, "--ns", ns, "--endpoint", endpoint)
    assert p.returncode == 0, p.stderr
    prof = Profile(out, ns, endpoint, p.stdout, p.stderr)
    keys = Keys(ns)
    with Stack(tmp_path / "logs", port=port, ns=ns) as st:
        st.start("router", "router", env=prof.env("router"))
        assert st.wait_log("router", "up:", 20), st.log("router")
        st.start("sim", "sim", "--seed", "1", env=prof.env("sim"))
        st.start("perception", "perception", env=prof.env("perception"))
        assert st.wait_log("sim", "steps/s", 180), st.log("sim")
        joints = Inbox()
        with _open(prof, "observer") as obs, _open(prof, "perception") as intruder:
            sub = obs.declare_subscriber(keys.sim_joints, joints)
            assert _wait(lambda: len(joints.samples) > 5, 60), "no joint states"
            before = decode("joints", joints.samples[-1])
            target = [0.0, 0.5, 0.0, 0.5, 0.0, 0.5, 0.0]  # far from where the arm rests
            end = time.monotonic() + 120
            while time.monotonic() < end and decode("joints", joints.samples[-1])["step"] < before["step"] + 40:
                intruder.put(keys.sim_cmd, encode("cmd", arm=target, gripper=-1.0, source="intruder"))
                time.sleep(0.05)
            after = decode("joints", joints.samples[-1])
            sub.undeclare()
        assert after["step"] >= before["step"] + 40, "the sim did not step while the intruder sent commands"
        moved = max(abs(a - b) for a, b in zip(after["qpos"], before["qpos"]))
        assert moved < 0.01, f"the arm moved by {moved:.3f} rad for a perception-role client"
        st.start("planner", "planner", "--instance", "p1", env=prof.env("planner"))
        assert st.wait_log("planner", "serving", 90), st.log("planner")
        run = tmp_path / "run"
        t = st.start("ticker", "ticker", str(MISSIONS / "keydoor.toml"), "--out", str(run), "--video",
                     env=prof.env("ticker"))
        try:
            rc = t.wait(420)
        except subprocess.TimeoutExpired:
            pytest.fail("the mission did not finish:\n" + st.log("ticker")[-3000:])
        summary = json.loads((run / "summary.json").read_text())
        assert rc == 0 and summary["outcome"] == "SUCCESS", (summary, st.log("ticker")[-2000:])
        assert summary["trace_satisfies"] is True
        assert holds(load_mission(MISSIONS / "keydoor.toml").formula, read_trace((run / "trace.jsonl").open(), "trace"))
        assert (run / "video.mp4").stat().st_size > 10_000  # the ticker's camera and detections arrived
        for name in ("router", "sim", "perception", "planner"):
            assert st.alive(name), f"{name} died:\n{st.log(name)[-2000:]}"


def _wait(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.1)
    return cond()

"""Unit tests of the stack's pure parts: message schemas, staleness, the proposition store."""

from __future__ import annotations

import msgpack
import pytest

from bt_engine import load_mission, parse
from services.keys import SCHEMAS, VERSION, BadMessage, Keys, Rejects, decode, encode
from services.state import PropStore, polarities

from .conftest import MISSIONS


def test_roundtrip_props():
    raw = encode("props", seq=3, t=1.5, props={"NoErr": True, "KeyStacked": False})
    msg = decode("props", raw)
    assert msg["v"] == VERSION and msg["props"] == {"NoErr": True, "KeyStacked": False}


def test_roundtrip_camera():
    raw = encode("camera", seq=0, t=0.0, width=2, height=1, rgb=bytes(6), depth=bytes(8), intrinsic=[0.0] * 9,
                 extrinsic=[0.0] * 16, arm_in_view=False)
    assert decode("camera", raw)["width"] == 2


@pytest.mark.parametrize("payload", [
    b"", b"\xff\xfe garbage", msgpack.packb([1, 2, 3]), msgpack.packb({"v": 2, "seq": 1, "t": 0.0, "props": {}}),
    msgpack.packb({"seq": 1, "t": 0.0, "props": {}}), msgpack.packb({"v": 1, "seq": "1", "t": 0.0, "props": {}}),
    msgpack.packb({"v": 1, "seq": 1, "t": 0.0, "props": {"a": 1}}), msgpack.packb({"v": True, "seq": 1, "t": 0, "props": {}}),
    encode("props", seq=1, t=0.0, props={"a": True})[:-3],
])
def test_malformed_props_rejected(payload):
    with pytest.raises(BadMessage):
        decode("props", payload)


def test_camera_size_checked():
    bad = msgpack.packb({"v": 1, "seq": 0, "t": 0.0, "width": 2, "height": 2, "rgb": bytes(6), "depth": bytes(16),
                         "intrinsic": [0.0] * 9, "extrinsic": [0.0] * 16, "arm_in_view": False})
    with pytest.raises(BadMessage):
        decode("camera", bad)


def test_encode_refuses_off_schema():
    with pytest.raises(BadMessage):
        encode("feedback", goal_id=1, state="sleeping", planner="x")
    with pytest.raises(BadMessage):
        encode("cmd", arm=[0.0] * 6, gripper=1.0)


def test_encode_takes_a_field_named_kind():
    """A disturbance request carries its own ``kind`` (the disturbance): encode's ``kind`` is positional-only."""
    msg = decode("control", encode("control", op="disturb", kind="move-key", seed=3))
    assert (msg["op"], msg["kind"], msg["seed"]) == ("disturb", "move-key", 3)
    with pytest.raises(BadMessage):  # and the schema check still applies: disturb needs its kind
        encode("control", op="disturb")


def test_status_schema_takes_the_engines_statuses():
    from bt_engine import Status

    statuses = {str(i): s.value for i, s in enumerate(Status)}
    msg = decode("status", encode("status", tick=1, t=0.0, status="RUNNING", statuses=statuses, stale=[], running=[]))
    assert msg["statuses"] == statuses
    with pytest.raises(BadMessage):
        encode("status", tick=1, t=0.0, status="PAUSED", statuses={}, stale=[], running=[])


def test_every_schema_has_a_version_check():
    for kind in SCHEMAS:
        with pytest.raises(BadMessage):
            decode(kind, msgpack.packb({"v": 99}))


def test_rejects_counts_and_logs_once(caplog):
    r = Rejects()
    with caplog.at_level("WARNING"):
        for _ in range(5):
            assert r.decode("props", b"junk", "src/a") is None
        r.decode("props", b"junk", "src/b")
    assert r.counts == {"src/a": 5, "src/b": 1}
    assert sum("malformed" in rec.message for rec in caplog.records) == 2


def test_keys():
    k = Keys("ltlfbt/fetch")
    assert k.props("perception") == "ltlfbt/fetch/props/perception"
    assert k.source_of(k.props("planner")) == "planner"
    assert k.alive("planner", "Action_X", "a1") == "ltlfbt/fetch/@alive/planner/Action_X/a1"


def test_polarities():
    f = parse("∧ (U ¬Fire Cheese) (∨ Fire ¬Wet)")
    assert polarities(f) == {"Fire": {True, False}, "Cheese": {True}, "Wet": {False}}


def test_stale_positive_atoms_read_false():
    m = load_mission(MISSIONS / "keydoor.toml")
    s = PropStore(m.formula, {"perception": 1.0}, hold=0.0)
    s.update("perception", {"KeyStacked": True, "Extra": True}, now=0.0)
    s.update("planner", {"NoErr": True}, now=0.0)
    state, stale = s.state(0.5)
    assert state["KeyStacked"] and stale == []
    state, stale = s.state(2.0)
    assert stale == ["perception"] and state["KeyStacked"] is False and state["Extra"] is True
    assert state["NoErr"] is True  # the planner source (default bound 3 s) is still fresh


def test_a_tick_knows_which_props_it_is_still_owed():
    """Lock-step: the sim passes on, per sense participant, the seq of the props message it put
    before its ack; the store names the sources whose newest message is older (the ticker
    waits for them before it ticks), and none once that message is in."""
    m = load_mission(MISSIONS / "keydoor.toml")
    s = PropStore(m.formula)
    assert s.behind({"perception": 1}) == ["perception"]  # never heard
    s.update("perception", {"KeyStacked": False}, now=0.0, seq=41)
    s.update("planner", {"NoErr": True}, now=0.0, seq=7)
    assert s.behind({"perception": 42}) == ["perception"]  # frame 42's props not in yet: the tick waits
    s.update("perception", {"KeyStacked": True}, now=0.1, seq=42)
    assert s.behind({"perception": 42}) == [] and s.behind({}) == []
    assert s.behind({"perception": 40, "planner": 7}) == []  # a newer message than vouched for: fine


def test_stale_negative_atoms_read_true_and_mixed_skip():
    s = PropStore(parse("∧ (U ¬Fire Cheese) (F ¬Wet)"), {"a": 1.0}, hold=0.0)
    s.update("a", {"Wet": False, "Cheese": True}, now=0.0)
    state, _ = s.state(5.0)
    assert state == {"Wet": True, "Cheese": False}
    s.update("a", {"Fire": False}, now=0.0)
    s2 = PropStore(parse("∨ (U ¬Fire Cheese) Fire"), {"a": 1.0}, hold=0.0)
    s2.update("a", {"Fire": False}, now=0.0)
    assert s2.state(5.0)[0] is None
    assert s2.state(0.5)[0] == {"Fire": False}


def test_a_stale_source_pauses_before_its_conservative_values():
    m = load_mission(MISSIONS / "keydoor.toml")
    s = PropStore(m.formula, {"perception": 1.0, "planner": 100.0}, hold=5.0)
    s.update("perception", {"KeyStacked": True}, now=0.0)
    s.update("planner", {"NoErr": True}, now=0.0)
    assert s.state(0.5)[0] == {"KeyStacked": True, "NoErr": True}
    assert s.state(3.0) == (None, ["perception"])  # stale for 2 s: no tick
    state, stale = s.state(6.5)  # stale for 5.5 s > hold: the conservative value
    assert stale == ["perception"] and state["KeyStacked"] is False
    s.update("perception", {"KeyStacked": True}, now=6.6)  # back: ticks as usual
    assert s.state(6.7)[0]["KeyStacked"] is True


def test_gentle_back_end_retimes_the_same_waypoints():
    import numpy as np

    from planners.fetch.motion import Waypoint
    from planners.fetch.planner import retime
    from planners.fetch.skills import Plan

    wps = [Waypoint(np.zeros(7), 1.0, 10), Waypoint(np.ones(7), -1.0, 20), Waypoint(np.ones(7), 1.0, 30)]
    slow = retime(Plan(wps, 30), 1.5)
    assert [w.steps for w in slow.waypoints] == [15, 30, 45]
    assert slow.grasp_check_after == 45  # still right after the gripper closes
    assert all((a.arm == b.arm).all() and a.gripper == b.gripper for a, b in zip(wps, slow.waypoints))


def test_move_schema():
    from sim.gridworld import ACTIONS

    for a in ACTIONS:  # every move of the grid world, and nothing else (below), passes
        assert decode("move", encode("move", action=a, step=1))["action"] == a
    assert decode("move", encode("move", action="left", step=7, source="pi-1"))["action"] == "left"
    assert Keys("ltlfbt/mouse").sim_move == "ltlfbt/mouse/sim/move"
    for bad in ({"v": 1, "action": "jump", "step": 1}, {"v": 1, "action": "up"}, {"v": 1, "action": "up", "step": True}):
        with pytest.raises(BadMessage):
            decode("move", msgpack.packb(bad))


def test_grid_planners_reach_the_goals():
    """Both grid planner services' policies lead the mouse (no slips) from home to the
    cheese without the fire, and back."""
    from services.planner_grid import learned_policies, pi_policies
    from sim.gridworld import CHEESE_CELL, FIRE_CELL, HOME_CELL, move

    for pol in (pi_policies(0.95, (-0.04, 1.0, -10.0)), learned_policies(0.95, 300, 1)):
        for action, start, goal in (("Action_Cheese", HOME_CELL, CHEESE_CELL), ("Action_Home", CHEESE_CELL, HOME_CELL)):
            cell, seen = start, []
            while cell != goal and len(seen) < 16:
                seen.append(cell)
                cell = move(cell, pol[action][cell])
            assert cell == goal and FIRE_CELL not in seen, (action, seen)


def test_a_goal_started_and_halted_in_one_tick_never_reaches_the_wire():
    """RemotePlanner(defer=True) on a live session: flush() after the tick drops a start cancelled in the
    same tick (the policy alone: tests/test_goal_policy.py)."""
    import zenoh

    from bt_engine.planning import Goal
    from services.remote import RemotePlanner

    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        sent: list[str] = []
        rp = RemotePlanner(session, Keys("ltlfbt/unit"), "Action_a", defer=True, on_send=lambda op, _g: sent.append(op))
        rp.policy.token("ltlfbt/unit/@alive/planner/Action_a/p", True)  # as if a planner's token were seen
        rp.start(Goal("Action_a", "", "", goal_id=1), {})
        rp.poll({})
        rp.cancel()
        assert sent == []  # nothing inside the tick
        rp.flush()
        assert sent == [] and rp.policy.sends == 0  # started and halted in one tick: nothing at all
        rp.start(Goal("Action_a", "", "", goal_id=2), {})
        rp.poll({})
        rp.flush()
        assert sent == ["start"] and rp.policy.sends == 1
        rp.cancel()
        rp.flush()
        assert sent == ["start", "cancel"]  # a goal the planner knows of is cancelled
        rp.close()


def test_the_baseline_ends_a_skill_on_the_remote_planners_error():
    """On the stack a skill whose planner ends its goal FAILED ends at once, its reason read
    through RemotePlanner.error (it ran to T_TaskMax, 1000 ticks, before)."""
    import zenoh

    from bt_engine import load_mission
    from planners.baseline_keydoor import IfElseRunner
    from services.remote import RemotePlanner

    m = load_mission(str(MISSIONS / "keydoor.toml"))
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        planners = {t.action: RemotePlanner(session, Keys("ltlfbt/unit"), t.action) for t in m.tasks}
        chain = IfElseRunner.for_mission(m, planners)
        state = dict.fromkeys(m.propositions, False) | {"NoErr": True, "IsKeyDoor": True, "VisibleKeyDoor": True}
        chain.tick(state)
        first = chain.current
        assert first is not None and first.skill == "StackKey"
        pol = planners[first.action].policy
        pol.feedback(pol.wire_id(pol.goal), "failed", "p", "StackKey: 1 attempts, KeyStacked still not seen")
        chain.tick(state)
        assert first.how == "error" and first.ended == 2 and "still not seen" in first.error
        for rp in planners.values():
            rp.close()


def test_a_restarted_ticker_keeps_what_its_predecessor_wrote(tmp_path):
    import logging

    from services.mission import keep_earlier, open_trace

    (tmp_path / "trace.jsonl").write_text('{"@t":0}\n')
    (tmp_path / "trace.1.jsonl").write_text('{"@t":0}\n')  # an even earlier one
    with open_trace(tmp_path, logging.getLogger("t")) as f:
        f.write('{"@t":0,"new":true}\n')
    (tmp_path / "video.mp4").write_bytes(b"old")
    keep_earlier(tmp_path / "video.mp4", logging.getLogger("t"), "video")
    assert (tmp_path / "trace.2.jsonl").read_text() == '{"@t":0}\n' and "new" in (tmp_path / "trace.jsonl").read_text()
    assert (tmp_path / "video.1.mp4").read_bytes() == b"old" and not (tmp_path / "video.mp4").exists()


def test_a_plan_started_mid_carry_puts_down_before_it_grasps_again():
    """ArmDriver.run with the gripper closed: grip kept down to the grasp point, opened there, grasped again."""
    import numpy as np

    from planners.fetch.motion import GRIPPER_CLOSED, GRIPPER_OPEN, ArmKinematics, Waypoint
    from planners.fetch.planner import ArmDriver
    from planners.fetch.skills import Plan
    from sim.keydoor.layout import ARM_CLEAR

    kin = ArmKinematics.from_urdf()
    a, b, c = (np.asarray(ARM_CLEAR, dtype=float) + d for d in (0.1, 0.2, 0.3))
    plan = Plan([Waypoint(a, GRIPPER_OPEN, 10), Waypoint(b, GRIPPER_OPEN, 5), Waypoint(b, GRIPPER_CLOSED, 25),
                 Waypoint(c, GRIPPER_CLOSED, 8)], grasp_check_after=40)
    d = ArmDriver(kin, np.asarray(ARM_CLEAR, dtype=float))
    d.run("x", plan)
    assert [g for _, g in d.queue] == [GRIPPER_OPEN] * 15 + [GRIPPER_CLOSED] * 33 and d.check_at == 40
    d.gripper = GRIPPER_CLOSED  # holding something when the goal comes back
    d.run("x", plan)
    grips = [g for _, g in d.queue]
    assert grips == [GRIPPER_CLOSED] * 15 + [GRIPPER_OPEN] * 20 + [GRIPPER_CLOSED] * 33 and d.check_at == 60
    assert np.allclose(d.queue[34][0], b)  # put down at the grasp point


def test_a_terminated_owner_ends_its_stack(tmp_path) -> None:  # noqa: ANN001
    """SIGTERM to a process inside ``with Stack(...)`` (``kill PID`` on a study) ends the
    processes it started, not only itself (they used to keep running, orphaned)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    code = ("import sys, time\nfrom services.launch import Stack\n"
            f"with Stack({str(tmp_path)!r}) as s:\n"
            "    p = s.start('router', 'router')\n"
            "    assert s.wait_log('router', 'up:', 60), s.log('router')\n"
            "    print(p.pid, flush=True)\n"
            "    time.sleep(120)\n")
    owner = subprocess.Popen([sys.executable, "-c", code], cwd=root, stdout=subprocess.PIPE, text=True)
    router = int(owner.stdout.readline())
    owner.send_signal(signal.SIGTERM)
    assert owner.wait(30) == 128 + signal.SIGTERM
    end = time.monotonic() + 15
    while Path(f"/proc/{router}").exists() and time.monotonic() < end:
        time.sleep(0.1)
    assert not Path(f"/proc/{router}").exists(), "the router outlived the stack's owner"

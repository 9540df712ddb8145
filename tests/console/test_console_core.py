"""The console core over a real memq:// LCM bus: the team view from real
messages, stop-all through the one command publisher, control rules."""
import math

import lcm
import pytest

import lcmtypes
from host.console.core import ConsoleCore, Settings
from host.planner.live import TeamEntry
from host.planner.params import model
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus


@pytest.fixture
def rig():
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    team = [TeamEntry(1, model("p3dx"), (1.0, 2.0, math.pi / 2)), TeamEntry(2, model("amigo"))]
    core = ConsoleCore(bus, clock, Settings(heartbeat_timeout_s=1.0), team)
    got = []
    lc.subscribe("^R[0-9]+_MOTION_CMD$",
                 lambda ch, data: got.append((ch, lcmtypes.motion_cmd_t.decode(data))))

    def pump():
        bus.drain(0.0)
    return core, bus, clock, got, pump


def state(rid, x, y, th, v=0.0):
    m = lcmtypes.robot_state_t()
    m.robot_id, m.x_m, m.y_m, m.theta_rad, m.v_mps = rid, x, y, th, v
    return m


def test_odometry_is_mapped_into_the_common_frame_by_the_team_origin(rig):
    core, bus, clock, _, pump = rig
    bus.publish("R1_STATE", state(1, 1.0, 0.0, 0.0, 0.3))     # 1 m ahead of an origin facing +y
    pump()
    r = {x["id"]: x for x in core.snapshot()["robots"]}
    assert r[1]["odo"] == pytest.approx([1.0, 3.0, math.pi / 2], abs=1e-3)
    assert r[1]["v"] == pytest.approx(0.3)
    assert r[1]["model"] == "p3dx" and r[1]["r"] == pytest.approx(0.3)
    assert r[2]["odo"] is None                     # in the team, never heard


def test_every_source_lands_in_its_robot(rig):
    core, bus, clock, _, pump = rig
    f = lcmtypes.fused_pose_t()
    f.robot_id, f.x_m, f.y_m, f.theta_rad = 7, 0.5, 0.25, 0.1
    bus.publish("R7_FUSED_POSE", f)
    g = lcmtypes.sim_ground_truth_t()
    g.n, g.robot_id, g.x_m, g.y_m, g.theta_rad = 2, [7, 1], [0.51, 1.0], [0.26, 3.0], [0.1, 1.5]
    g.v_mps, g.omega_radps, g.radius_m = [0.2, 0.0], [0.0, 0.0], [0.1, 0.3]
    bus.publish("SIM_GROUND_TRUTH", g)
    d = lcmtypes.layer_depth_t()
    d.robot_id, d.depth, d.released, d.n_neighbours, d.neighbour_id = 7, 2, True, 1, [1]
    bus.publish("R7_LAYER_DEPTH", d)
    k = lcmtypes.link_status_t()
    k.robot_id, k.link_name, k.state, k.packets_ok, k.packets_bad = 7, "arcos", 2, 100, 3
    bus.publish("R7_LINK", k)
    p = lcmtypes.process_status_t()
    p.host, p.name, p.pid, p.state, p.restarts = "base", "planner", 42, 1, 2
    bus.publish("PROCESS_STATUS", p)
    c = lcmtypes.motion_cmd_t()
    c.robot_id, c.mode, c.accel_mps2, c.max_v_mps = 7, c.MODE_ACCEL, 0.2, 0.4
    c.auth.mac = bytes(32)
    bus.publish("R7_MOTION_CMD", c)
    pump()
    snap = core.snapshot()
    r = {x["id"]: x for x in snap["robots"]}[7]
    assert r["fused"] == pytest.approx([0.5, 0.25, 0.1])
    assert r["truth"] == pytest.approx([0.51, 0.26, 0.1]) and r["v_truth"] == pytest.approx(0.2)
    assert r["r"] == pytest.approx(0.1)            # radius from the simulator's truth
    assert (r["depth"], r["released"], r["nbrs"]) == (2, True, [1])
    assert r["links"]["arcos"]["state"] == "up" and r["links"]["arcos"]["bad"] == 3
    assert r["cmd"]["mode"] == "accel" and r["cmd"]["a"] == pytest.approx(0.2)
    assert snap["processes"][0]["name"] == "planner" and snap["processes"][0]["state"] == "running"
    clock.advance(1.5)
    r = {x["id"]: x for x in core.snapshot()["robots"]}[7]
    assert r["stale"]["fused"] and r["age"]["fused"] == pytest.approx(1.5)


def test_team_pose_shown_with_its_spread_and_stale_after_five_seconds(rig):
    core, bus, clock, _, pump = rig
    t = lcmtypes.team_pose_t()
    t.robot_id, t.x_m, t.y_m, t.theta_rad = 2, 1.25, -0.5, 0.75
    t.covariance = [0.0009, 0, 0, 0, 0.0016, 0, 0, 0, 0.01]      # sd 3 cm and 4 cm: 5 cm
    bus.publish("R2_TEAM_POSE", t)
    bad = lcmtypes.team_pose_t(); bad.robot_id = 1
    bus.publish("R2_TEAM_POSE", bad)                               # id contradicts the channel
    nan = lcmtypes.team_pose_t(); nan.robot_id, nan.x_m = 1, math.nan
    bus.publish("R1_TEAM_POSE", nan)                               # no pose: dropped
    pump()
    snap = core.snapshot()
    r = {x["id"]: x for x in snap["robots"]}
    assert r[2]["team"] == pytest.approx([1.25, -0.5, 0.75]) and r[2]["team_sd"] == pytest.approx(0.05)
    assert r[1]["team"] is None and snap["bad"] == 2
    clock.advance(4.0)                     # 1 Hz: not stale after a state's 1 s
    r = {x["id"]: x for x in core.snapshot()["robots"]}[2]
    assert not r["stale"]["team"]
    clock.advance(1.5)
    r = {x["id"]: x for x in core.snapshot()["robots"]}[2]
    assert r["stale"]["team"] and r["age"]["team"] == pytest.approx(5.5)


def test_robot_id_that_contradicts_its_channel_is_dropped_and_counted(rig):
    core, bus, clock, _, pump = rig
    bus.publish("R1_STATE", state(5, 9.0, 9.0, 0.0))
    pump()
    snap = core.snapshot()
    assert snap["bad"] == 1
    assert {x["id"] for x in snap["robots"]} == {1, 2}
    assert all(x["odo"] is None for x in snap["robots"])


def test_stop_all_goes_to_every_robot_through_the_publisher_and_repeats(rig):
    core, bus, clock, got, pump = rig
    bus.publish("R9_STATE", state(9, 0, 0, 0))     # heard, not in the team file
    pump()
    a = core.new_client("page", may_control=True)
    assert core.on_client_message(a, {"type": "stop_all"})["ok"]
    pump()
    assert sorted(ch for ch, _ in got) == ["R1_MOTION_CMD", "R2_MOTION_CMD", "R9_MOTION_CMD"]
    for ch, m in got:
        assert m.mode == m.MODE_ESTOP
        assert m.robot_id == int(ch[1:].split("_")[0])
        assert m.auth.sender_id == "console@base" and m.auth.key_id == 0
        assert m.utime == clock.utime()
    counters = [m.auth.counter for _, m in got]
    assert counters == sorted(set(counters))       # strictly increasing per sender
    got.clear()
    core.tick_stop()
    pump()
    assert len(got) == 3                           # repeated while engaged
    # releasing needs control of the team
    r = core.on_client_message(a, {"type": "resume_all"})
    assert not r["ok"] and core.stop["engaged"]
    assert core.on_client_message(a, {"type": "take", "resource": "team"})["ok"]
    assert core.on_client_message(a, {"type": "resume_all"})["ok"]
    got.clear()
    core.tick_stop()
    pump()
    assert got == [] and not core.stop["engaged"]


def test_watcher_is_refused_and_dead_man_engages_stop_all(rig):
    core, bus, clock, got, pump = rig
    a, b = core.new_client("a", may_control=True), core.new_client("b", may_control=True)
    assert core.on_client_message(a, {"type": "take", "resource": "team"})["ok"]
    r = core.on_client_message(b, {"type": "take", "resource": "team"})
    assert not r["ok"] and "watching" in r["text"]
    clock.advance(0.6)
    core.on_client_message(a, {"type": "hb"})
    clock.advance(0.6)
    assert core.tick_deadman() == [] and not core.stop["engaged"]
    clock.advance(0.5)                             # 1.1 s since a's last heartbeat
    assert core.tick_deadman() == [("team", a)]
    pump()
    assert core.stop["engaged"] and "dead-man" in core.stop["by"]
    assert {ch for ch, _ in got} == {"R1_MOTION_CMD", "R2_MOTION_CMD"}
    assert any("dead-man" in e["text"] for e in core.snapshot()["events"])
    assert core.snapshot()["control"] == {}
    assert core.on_client_message(b, {"type": "take", "resource": "team"})["ok"]


def test_page_closing_while_in_control_stops_the_team(rig):
    core, bus, clock, got, pump = rig
    a = core.new_client("a", may_control=True)
    core.on_client_message(a, {"type": "take", "resource": "team"})
    core.client_gone(a)
    pump()
    assert core.stop["engaged"] and len(got) == 2


@pytest.mark.parametrize("msg", [None, [], "stop_all", {"type": 3}, {"type": "fly"},
                                 {"type": "take", "resource": "moon"}])
def test_malformed_client_messages_are_answered_and_counted(rig, msg):
    core, bus, clock, got, pump = rig
    a = core.new_client("a", may_control=True)
    r = core.on_client_message(a, msg)
    assert r["type"] == "reply" and not r["ok"]
    assert core.bad_client_messages == 1
    assert not core.stop["engaged"] and got == []


def auth_status(rid, unsigned_rejected=0, last=""):
    m = lcmtypes.auth_status_t()
    m.robot_id, m.receiver, m.mode = rid, "arcosd", lcmtypes.auth_status_t.MODE_VERIFY
    m.unsigned_rejected, m.last_rejection = unsigned_rejected, last
    return m


def test_stop_all_is_done_only_when_every_robot_reports_itself_at_rest(rig):
    core, bus, clock, got, pump = rig
    a = core.new_client("page", may_control=True)
    bus.publish("R1_STATE", state(1, 0, 0, 0, v=0.10))           # moving
    bus.publish("R2_STATE", state(2, 0, 0, 0))                   # at rest
    bus.publish("R2_ARCOS_AUTH", auth_status(2))
    pump()
    core.on_client_message(a, {"type": "stop_all"})
    st = core.snapshot()["stop_all"]
    # R2 stands still, but no receiver of it has reported since the stop: it may yet
    # refuse it, so it is not shown stopped
    assert st["engaged"] and not st["done"] and st["at_rest"] == []
    assert st["not_stopped"] == [
        {"id": 1, "why": "no receiver has reported on commands; moving (+0.10 m/s, +0.00 rad/s)"},
        {"id": 2, "why": "receivers not heard since the stop"}]
    clock.advance(0.2)                       # a report too soon after the stop does not count
    bus.publish("R2_ARCOS_AUTH", auth_status(2))
    pump()
    assert core.snapshot()["stop_all"]["at_rest"] == []
    clock.advance(0.2)
    bus.publish("R1_ARCOS_AUTH", auth_status(1))
    bus.publish("R2_ARCOS_AUTH", auth_status(2))
    pump()
    st = core.snapshot()["stop_all"]
    assert not st["done"] and st["at_rest"] == [2]
    assert st["not_stopped"] == [{"id": 1, "why": "moving (+0.10 m/s, +0.00 rad/s)"}]
    # R2's arcosd refuses the console's (unsigned) stops
    bus.publish("R2_ARCOS_AUTH", auth_status(2, 5, "unsigned on R2_MOTION_CMD from console@base: "
                                                   "unsigned command"))
    bus.publish("R1_STATE", state(1, 0, 0, 0))
    pump()
    snap = core.snapshot()
    st = snap["stop_all"]
    assert not st["done"] and [r["id"] for r in st["not_stopped"]] == [2]
    assert st["not_stopped"][0]["why"].startswith("command rejected (arcosd: unsigned")
    assert list(snap["rejecting"]) == ["2"]
    # refusals end, and R1's state goes stale
    clock.advance(2.5)
    bus.publish("R2_STATE", state(2, 0, 0, 0))
    bus.publish("R1_ARCOS_AUTH", auth_status(1))
    bus.publish("R2_ARCOS_AUTH", auth_status(2, 5))
    pump()
    st = core.snapshot()["stop_all"]
    assert [(r["id"], r["why"]) for r in st["not_stopped"]] == [(1, "state stale (2.5 s old)")]
    bus.publish("R1_STATE", state(1, 0, 0, 0))
    pump()
    assert core.snapshot()["stop_all"]["done"]


def test_a_page_without_the_token_only_watches(rig):
    core, bus, clock, got, pump = rig
    w = core.new_client("watcher")
    assert core.welcome(w)["may_control"] is False
    assert core.on_client_message(w, {"type": "hb"}) is None
    for msg in ({"type": "take", "resource": "team"}, {"type": "stop_all"}, {"type": "resume_all"},
                {"type": "rmmt", "robot": 0, "cmd": "stop"}):
        r = core.on_client_message(w, msg)
        assert not r["ok"] and "token" in r["text"]
    pump()
    assert got == [] and core.rejects["no token"] == 4 and not core.stop["engaged"]


def test_every_message_type_checked_has_a_handler(rig):
    from host.console.messages import SCHEMA
    core = rig[0]
    assert all(callable(getattr(core, "_on_" + k, None)) for k in SCHEMA if k != "hb")


def test_hand_over_moves_control_and_the_dead_man_to_the_named_page(rig):
    core, bus, clock, got, pump = rig
    a, b = core.new_client("a", may_control=True), core.new_client("b", may_control=True)
    w = core.new_client("w")
    assert core.on_client_message(a, {"type": "take", "resource": "team"})["ok"]
    assert not core.on_client_message(a, {"type": "handover", "resource": "team", "to": w})["ok"]
    assert not core.on_client_message(b, {"type": "handover", "resource": "team", "to": b})["ok"]
    assert not core.on_client_message(a, {"type": "handover", "resource": "team", "to": 7})["ok"]
    r = core.on_client_message(a, {"type": "handover", "resource": "team", "to": b})
    assert r["ok"] and core.arbiter.holder("team") == b and "handed team over" in core.events[-1]["text"]
    core.client_gone(a)                                   # the old holder's page: no dead-man
    assert not core.stop["engaged"]
    core.client_gone(b)                                   # the new holder's: dead-man
    assert core.stop["engaged"] and "page closed" in core.stop["by"]

"""Live planner core over memq:// with a FakeClock and a kinematic plant."""
import os
import subprocess
import sys

import lcm
import numpy as np
import pytest

import lcmtypes
from mrobot_common import channels
from mrobot_common.daemon import ConfigError, FakeClock
from mrobot_common.lcmbus import Bus
from host.planner.live import PlannerCore, TeamEntry, load_team, main
from host.planner.params import AMIGO, P3DX, preset
from host.planner.placement import place

sys.path.insert(0, os.path.dirname(__file__))
from planner_plant import Plant, run_closed_loop  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def setup(avoidance="slowdown", n_p3dx=6, n_amigo=4, seed=3, lag=0.2, drop=None, team=True):
    clock = FakeClock()
    lc = lcm.LCM("memq://")
    bus = Bus(lc, clock.monotonic, clock.utime)
    models = [P3DX] * n_p3dx + [AMIGO] * n_amigo
    r = np.array([m.radius_m for m in models])
    pl = place(len(models), r, 3.0, np.random.default_rng(seed), max_gap=0.7)
    entries = [TeamEntry(i + 1, m) for i, m in enumerate(models)]
    core = PlannerCore(bus, clock, preset("ch4.3.3", avoidance=avoidance),
                       entries if team else None)
    plant = Plant(bus, clock, [e.robot_id for e in entries], pl.x, pl.y, pl.theta, r, lag_s=lag,
                  drop=drop, rng=np.random.default_rng(seed))
    return clock, bus, core, plant


@pytest.mark.parametrize("avoidance,seed", [("slowdown", 3), ("layered", 2)])
def test_ch433_team_converges_to_13m_without_collisions(avoidance, seed):
    clock, bus, core, plant = setup(avoidance, seed=seed)
    rec = []
    run_closed_loop(core, plant, bus, clock, 120.0, record=rec)
    assert plant.max_contacts == 0 and plant.min_gap > 0
    assert rec[0] < 1.0
    final = np.mean(rec[-25:])
    assert abs(final - 1.3) <= 0.05 * 1.3, final
    assert core.count.commands_sent == 10 * 600
    assert plant.received == core.count.commands_sent


def test_message_loss_is_counted_and_tolerated():
    clock, bus, core, plant = setup(drop=0.3, seed=3)
    rec = []
    run_closed_loop(core, plant, bus, clock, 90.0, record=rec)
    assert core.count.lost_states > 1000
    assert plant.max_contacts == 0
    assert abs(np.mean(rec[-25:]) - 1.3) <= 0.05 * 1.3


def test_asynchronous_state_rates():
    # half the robots report at 10 Hz, the others at 3.3 Hz with random phases
    clock, bus, core, plant = setup(seed=3)
    plant.every = [1, 3] * 5
    plant.phase = list(np.random.default_rng(1).integers(0, 3, 10))
    rec = []
    run_closed_loop(core, plant, bus, clock, 90.0, record=rec)
    assert plant.max_contacts == 0
    assert abs(np.mean(rec[-25:]) - 1.3) <= 0.05 * 1.3
    assert core.count.stale_drops == 0


def test_stale_and_missing_robots_are_dropped_and_stopped():
    clock, bus, core, plant = setup(seed=3)
    stops = []
    bus.subscribe("R5_MOTION_CMD", lambda ch, m: stops.append(m.mode), lcmtypes.motion_cmd_t)
    run_closed_loop(core, plant, bus, clock, 4.0)
    assert stops and set(stops) == {lcmtypes.motion_cmd_t.MODE_ACCEL}
    plant.silent.add(5)
    stops.clear()
    run_closed_loop(core, plant, bus, clock, 3.0)
    assert lcmtypes.motion_cmd_t.MODE_STOP in stops          # after > 1 s of silence
    assert core.count.stale_drops > 0
    # robot 5 is in nobody's neighbourhood any more
    got = {}
    bus.subscribe(channels.get("LAYER_DEPTH").regex(), lambda ch, m: got.__setitem__(m.robot_id, m),
                  lcmtypes.layer_depth_t)
    core.tick(); bus.drain(0)
    assert 5 not in got and all(5 not in m.neighbour_id for m in got.values())
    # a team robot never heard from is counted as missing
    core.tracks[99] = type(core.tracks[1])(TeamEntry(99, P3DX))
    core.tick()
    assert core.count.missing_drops >= 1


def test_bad_states_dropped_with_counts():
    clock, bus, core, plant = setup(team=True)
    m = lcmtypes.robot_state_t()
    m.robot_id = 2
    m.x_m = float("nan")
    bus.publish("R2_STATE", m)
    m2 = lcmtypes.robot_state_t(); m2.robot_id = 3
    bus.publish("R4_STATE", m2)                     # id does not match the channel
    m3 = lcmtypes.robot_state_t(); m3.robot_id = 77
    bus.publish("R77_STATE", m3)                    # not in the team
    bus.lc.publish("R2_STATE", b"garbage")          # undecodable
    for _ in range(2):                              # two publishers using id 6, same seq
        m6 = lcmtypes.robot_state_t(); m6.robot_id = 6; m6.seq = 7
        bus.publish("R6_STATE", m6, stamp=False)
    bus.drain(0)
    core.tick()
    assert core.count.bad_states == 1
    assert core.count.id_mismatch == 1
    assert core.count.unknown_robot == 1
    assert bus.stats("R2_STATE").decode_errors == 1
    assert core.tracks[2].received_at is None
    assert core.count.seq_anomalies == 1


def test_discovery_without_team_file():
    clock, bus, core, plant = setup(team=False)
    run_closed_loop(core, plant, bus, clock, 2.0)
    assert sorted(core.tracks) == list(range(1, 11))


def test_layer_depth_messages():
    clock, bus, core, plant = setup("layered", seed=2)
    got = {}
    bus.subscribe(channels.get("LAYER_DEPTH").regex(), lambda ch, m: got.__setitem__(m.robot_id, m),
                  lcmtypes.layer_depth_t)
    run_closed_loop(core, plant, bus, clock, 1.0)
    assert len(got) == 10
    depths = [m.depth for m in got.values()]
    assert min(depths) == 0 and max(depths) >= 1
    assert any(not m.released for m in got.values())
    for m in got.values():
        assert m.n_neighbours == len(m.neighbour_id) and m.robot_id not in m.neighbour_id


def test_team_file_parsing(tmp_path):
    f = tmp_path / "team.toml"
    f.write_text('[[robot]]\nid = 1\nmodel = "p3dx"\n[[robot]]\nid = 2\nmodel = "amigo"\nx_m = 1.5\n')
    team = load_team(str(f))
    assert [(e.robot_id, e.model.name, e.origin[0]) for e in team] == [(1, "p3dx", 0), (2, "amigo", 1.5)]
    f.write_text('[[robot]]\nid = 1\nmodel = "p3dx"\n[[robot]]\nid = 1\nmodel = "amigo"\n')
    with pytest.raises(ConfigError, match=r"team.toml:5: robot\[1\].id: duplicate"):
        load_team(str(f))
    f.write_text('[[robot]]\nid = 1\nmodel = "tank"\n')
    with pytest.raises(ConfigError, match=r"team.toml:3: robot\[0\].model"):
        load_team(str(f))
    assert main(["--team", str(f), "--lcm-url", "memq://"]) == 2


def test_daemon_help_and_bad_option():
    r = subprocess.run([sys.executable, "-m", "host.planner", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "exit codes" in r.stdout and "--team" in r.stdout
    with pytest.raises(SystemExit) as e:
        main(["--period", "0", "--lcm-url", "memq://"])
    assert e.value.code == 2


def test_select_loop_runs_and_stops_robots_on_exit():
    import time

    from mrobot_common.daemon import Clock
    from host.planner.live import run
    lc = lcm.LCM("memq://")
    got = []
    lc.subscribe("R1_MOTION_CMD", lambda ch, data: got.append(lcmtypes.motion_cmd_t.decode(data).mode))
    t_end = time.monotonic() + 0.8
    seq = [0]

    def until():
        for rid, x in ((1, 0.0), (2, 0.7)):
            s = lcmtypes.robot_state_t()
            s.robot_id, s.x_m, s.seq = rid, x, seq[0]
            lc.publish(f"R{rid}_STATE", s.encode())
        seq[0] += 1
        return time.monotonic() > t_end

    core = run(lc, Clock(), dict(params=preset("ch4.3.3")), 0.1, until=until)
    while lc.handle_timeout(0) > 0:
        pass
    assert core.count.cycles >= 3 and core.count.commands_sent >= 4
    assert lcmtypes.motion_cmd_t.MODE_ACCEL in got
    assert got[-1] == lcmtypes.motion_cmd_t.MODE_STOP


def test_launcher_team_format_start_pose_radius_and_variant_model(tmp_path):
    f = tmp_path / "deploy.toml"
    f.write_text('[team]\nname = "deploy"\n[daemon.planner]\nargs = []\n'
                 '[[robot]]\nid = 0\nmodel = "p3dx-sh"\nradius_m = 0.3\nstart = [1.0, 2.0, 90.0]\n'
                 'daemons = ["arcosd"]\nlinks = { arcos = "socket://127.0.0.1:8101" }\n'
                 '[[robot]]\nid = 1\nmodel = "amigo"\nradius_m = 0.12\nstart = [0.0, 0.0, 0.0]\n')
    team = load_team(str(f))
    assert team[0].model.name == "p3dx" and team[0].model.radius_m == 0.3
    assert team[1].model.radius_m == 0.12
    assert team[0].origin == pytest.approx((1.0, 2.0, np.pi / 2))
    # odometry (0.5, 0, 0) of robot 0 is (1.0, 2.5) heading +90 deg in the common frame
    clock = FakeClock()
    bus = Bus(lcm.LCM("memq://"), clock.monotonic, clock.utime)
    core = PlannerCore(bus, clock, preset("ch4.3.3"), team)
    m = lcmtypes.robot_state_t(); m.robot_id = 0; m.x_m = 0.5
    bus.publish("R0_STATE", m); bus.drain(0)
    t = core.tracks[0]
    assert (t.x, t.y, t.th) == pytest.approx((1.0, 2.5, np.pi / 2))
    f.write_text('[[robot]]\nid = 0\nmodel = "amigo"\nstart = [1.0, 2.0]\n')
    with pytest.raises(ConfigError, match=r"deploy.toml:4: robot\[0\].start"):
        load_team(str(f))

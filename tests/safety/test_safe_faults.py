"""Faults against the real daemons and the firmware simulator in the isolated network:
kill -9 of one robot's arcosd and of the planner mid-deployment, 20 % datagram loss on the
namespace's loopback, serial faults from the simulator's knobs. Each asserts no crash, no
collision (from the simulator's ground truth) and the recovery times, and prints them.

The two kill tests look at one team run (a module fixture: the planner killed while the
team spreads out, then a robot's arcosd once the new planner drives it again); it and the
loss test's run are on the simulated clock (the launcher's ``--time-source bus``): every
time they wait for or measure (``run.clock``) is simulated, so the bounds hold however
loaded the machine is. The serial-fault test drives the simulator in-process on
the wall clock."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import lcm
import pytest

import lcmtypes
from mrobot_common import auth
from team_rig import (DatagramLoss, TeamRun, end_once_converged, first_at_rest, make_key, metrics, nft_available,
                      no_collisions, team_env, truth_samples, write_team)

MC = lcmtypes.motion_cmd_t


def _restarted(listener, name, old_pid):
    m = listener.procs.get(name)
    return m is not None and m.pid not in (0, old_pid) and m.state == 1


def _moving_after(gt, t0, v_eps=0.02, robots=None):
    for m in gt:
        if m.sim_time_s >= t0:
            idx = [k for k in range(m.n) if robots is None or m.robot_id[k] in robots]
            if any(abs(m.v_mps[k]) > v_eps or abs(m.omega_radps[k]) > 0.05 for k in idx):
                return m.sim_time_s
    return None


def _converged(run, env, report):
    gt = truth_samples(run.log)
    contacts, closest = no_collisions(gt)
    m = metrics(run.log, env)
    report.update(contacts=contacts, closest_gap_m=round(closest, 3),
                  settling_time_s=m["settling_time_s"], final_error_pct=round(m["final_error_pct"], 2))
    print(json.dumps(report))
    assert contacts == 0 and m["max_simultaneous_collisions"] == 0 and closest > 0, report
    # converged: settled in the 5 % band around its equilibrium, and that equilibrium near
    # the desired 1.3 m (runs without faults end between -1.5 % and -4.3 %: the Gabriel mean
    # of the final configuration, not the fault)
    assert m["settling_step"] is not None and abs(m["final_error_pct"]) <= 6.0, report
    return gt


#: the robot whose arcosd is killed: a P3-DX that the restarted planner sends on its way
#: at about 0.05 m/s a few seconds after its restart (robot 4, the P3-DX killed when the
#: kill had a run of its own, stays nearly still after the planner's restart)
KILLED = 6


def _speed(m, rid) -> float:
    ids = list(m.robot_id[:m.n])
    return abs(m.v_mps[ids.index(rid)]) if rid in ids else 0.0


@pytest.fixture(scope="module")
def kills(tmp_path_factory):
    """One team run, two faults one after the other: kill -9 of the planner while the team
    spreads out (every robot obeying it), then, once the restarted planner drives robot
    :data:`KILLED` again and it is on its way, kill -9 of that robot's arcosd. Every
    robot's link is a pty (a serial port: the controller keeps its last set-point when the
    daemon dies, until the firmware watchdog, 2 s, or the new daemon's resync). The
    instants are simulated (``run.clock``), the analysis is the tests'."""
    tmp = tmp_path_factory.mktemp("kills")
    env = team_env()
    team = write_team(tmp, pty=True, key_file=make_key(tmp / "team.key"),
                      sim_args=["--gt-rate", "50"])
    run = TeamRun(team, 45.0, env, time_source="bus")
    L, clock = run.listener, run.clock
    ev, r = {}, KILLED
    try:
        pid = L.pid("planner")
        L.wait(lambda: len(L.auth) == 10 and all(a.accepted > 20 for a in L.auth.values()), 30,
               "every robot obeying the planner")
        clock.sleep(3.0)
        ev["planner_kill"] = clock.time()
        os.kill(pid, signal.SIGKILL)
        L.wait(lambda: _restarted(L, "planner", pid), 15, "the launcher restarting the planner")
        ev["planner_restart"] = clock.time()
        # the robot obeying the new planner, and on its way
        pid = L.pid(f"arcosd@r{r}")
        base = L.auth[r].accepted
        L.wait(lambda: L.auth[r].accepted > base + 20, 15, f"robot {r} obeying the restarted planner")
        L.wait(lambda: L.truth and _speed(L.truth[-1][1], r) > 0.04, 20, f"robot {r} on its way")
        ev["arcosd_kill"] = clock.time()
        os.kill(pid, signal.SIGKILL)
        L.wait(lambda: _restarted(L, f"arcosd@r{r}", pid), 15, f"the launcher restarting arcosd@r{r}")
        ev["arcosd_restart"] = clock.time()
        L.wait(lambda: L.links.get(r) is not None and L.links[r].state == 2
               and L.links[r].utime / 1e6 > ev["arcosd_restart"], 15, f"robot {r}'s link up again")
        ev["link_up"] = clock.time()
        ev["accepted_before"] = L.auth[r].accepted if r in L.auth else 0
        L.wait(lambda: L.auth[r].utime / 1e6 > ev["link_up"] and L.auth[r].accepted > 10, 15,
               f"robot {r} obeying the planner again")
        ev["ended_at_s"] = end_once_converged(run, L.truth[-1][1].sim_time_s)   # from now on
        out = run.wait(900)            # wall seconds: a backstop only
    finally:
        run.stop()
    assert run.proc.returncode == 0, out[-3000:]
    ev["sim"] = {k: L.sim_time_at(ev[k]) for k in ("planner_kill", "planner_restart", "arcosd_kill")}
    yield run, truth_samples(run.log), ev


def test_kill9_planner_every_robot_at_rest_within_0_6s_then_team_resumes(kills, py_env):
    run, gt, ev = kills
    tk, tr = ev["sim"]["planner_kill"], ev["sim"]["planner_restart"]
    fastest = max((max(abs(v) for v in m.v_mps[:m.n]) for m in gt if tk - 0.5 <= m.sim_time_s <= tk),
                  default=0.0)
    rest = first_at_rest(gt, tk)
    assert rest is not None, f"the team never came to rest after the planner's kill at {tk:.2f} s"
    moving = _moving_after(gt, tr)
    report = dict(fastest_before_kill_mps=round(fastest, 3), all_at_rest_after_kill_s=round(rest - tk, 3),
                  restart_after_kill_s=round(ev["planner_restart"] - ev["planner_kill"], 3),
                  moving_again_after_restart_s=round(moving - tr, 3) if moving else None,
                  ended_at_s=ev["ended_at_s"])
    print(json.dumps(report))
    assert fastest > 0.05, report            # the team was on its way when the planner died
    assert rest - tk <= 0.6, report
    assert moving is not None, report
    _converged(run, py_env, report)


def test_kill9_arcosd_robot_stops_daemon_restarts_resyncs_team_carries_on(kills, py_env):
    run, gt, ev = kills
    tk = ev["sim"]["arcosd_kill"]
    at_kill = [_speed(m, KILLED) for m in gt if tk - 0.2 <= m.sim_time_s <= tk]
    rest = first_at_rest(gt, tk, robots={KILLED})
    assert rest is not None, f"robot {KILLED} never came to rest after its arcosd's kill at {tk:.2f} s"
    moving = _moving_after(gt, rest, robots={KILLED})
    report = dict(robot=KILLED, speed_at_kill_mps=round(max(at_kill, default=0.0), 3),
                  at_rest_after_kill_s=round(rest - tk, 3),
                  restart_after_kill_s=round(ev["arcosd_restart"] - ev["arcosd_kill"], 3),
                  link_up_after_kill_s=round(ev["link_up"] - ev["arcosd_kill"], 3),
                  moving_again_after_kill_s=round(moving - tk, 3) if moving else None,
                  accepted_before=ev["accepted_before"])
    print(json.dumps(report))
    assert max(at_kill, default=0.0) > 0.03, report      # it was moving when its daemon died
    # at rest no later than the firmware watchdog (2 s) + stopping; moving again later
    assert rest - tk <= 2.3, report
    assert ev["arcosd_restart"] - ev["arcosd_kill"] <= 5.0 and moving is not None, report
    planner_log = (run.out / "planner.log").read_text()
    assert f"robot {KILLED}: state stream restarted" in planner_log, "planner did not re-anchor it"
    _converged(run, py_env, report)


def test_20pct_datagram_loss_no_collision_and_convergence(tmp_path, py_env, udpm_url):
    why = nft_available()
    if why is not None:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the packet-loss test: {why}")
        pytest.skip(f"packet-loss test needs nftables inside the namespace: {why}")
    team = write_team(tmp_path, port_base=8801, key_file=make_key(tmp_path / "team.key"))
    env = dict(py_env, LCM_DEFAULT_URL=udpm_url)
    port = int(udpm_url.split(":")[2].split("?")[0])
    # lossy: the team's own bus (states, commands, statuses: UDP to `port`); not lossy: the
    # simulated clock's messages and acks, on ports of their own (busclock.clock_urls:
    # port + 1000 and + 2000), which DatagramLoss's rule (udp dport == port) leaves alone
    with DatagramLoss(20, port) as loss:
        run = TeamRun(team, 45.0, env, time_source="bus")
        try:
            ended_at = end_once_converged(run, 0.0)
            out = run.wait(900)        # wall seconds: a backstop only
        finally:
            run.stop()
        dropped, _ = loss.counters()
    assert run.proc.returncode == 0, out[-3000:]
    plog = (run.out / "planner.log").read_text()
    stats = dict(kv.rsplit(" ", 1) for kv in plog.rsplit("planner stopped; ", 1)[1].strip().split(", "))
    report = dict(ended_at_s=ended_at, datagrams_dropped=dropped, planner_states=int(stats["states"]),
                  planner_lost_states=int(stats["lost_states"]))
    lost_frac = report["planner_lost_states"] / (report["planner_states"] + report["planner_lost_states"])
    report["planner_state_loss_pct"] = round(100 * lost_frac, 1)
    assert dropped > 1000 and 0.12 < lost_frac < 0.30, report
    _converged(run, py_env, report)


def _signed_driver(url, key_path, robots, stop):
    """Signed velocity commands at 10 Hz to every robot: a slow circle."""
    lc = lcm.LCM(url)
    signer = auth.Signer("driver@test", auth.KeySource(key_path))
    from mrobot_common.lcmbus import Bus
    bus = Bus(lc)
    while not stop.is_set():
        for rid in robots:
            m = MC()
            m.robot_id, m.mode, m.v_mps, m.omega_radps = rid, MC.MODE_VELOCITY, 0.15, 0.1
            signer.publish(bus, f"R{rid}_MOTION_CMD", m)
        stop.wait(0.1)
    for rid in robots:
        m = MC()
        m.robot_id, m.mode = rid, MC.MODE_STOP
        signer.publish(bus, f"R{rid}_MOTION_CMD", m)


def test_serial_faults_no_crash_odometry_continuous_bad_packets_counted(tmp_path, py_env, udpm_url):
    """The firmware simulator in-process (its fault counters readable), the real arcosd as
    processes: robot 0 gets corrupted checksums, robot 1 byte loss, corruption and two link
    drops (1 s: within the SIP timeout; 3 s: the daemon reconnects)."""
    from sim.arcos.cli import build_parser, config_from_args
    from sim.arcos.simulator import Simulator
    cfg = config_from_args(build_parser().parse_args(
        ["--robots", "2", "--tcp-port", "0", "--no-pty", "--ideal", "--startup-delay", "0",
         "--start", "0,0,0;6,0,180", "--lcm-url", udpm_url]))
    cfg.robots[0].faults.update(corrupt=0.05)
    cfg.robots[1].faults.update(byte_loss=0.002, corrupt=0.02)
    sim = Simulator(cfg)
    eps = sim.start()
    sim.start_thread()
    key = make_key(tmp_path / "team.key")
    env = dict(py_env, LCM_DEFAULT_URL=udpm_url)
    states = {0: [], 1: [], "links": {0: [], 1: []}}
    lc = lcm.LCM(udpm_url)
    lc.subscribe("^R[01]_STATE$", lambda c, d: states[int(c[1])].append(
        (time.time(), lcmtypes.robot_state_t.decode(d))))
    lc.subscribe("^R[01]_LINK$", lambda c, d: states["links"][int(c[1])].append(
        (time.time(), lcmtypes.link_status_t.decode(d))))
    procs = [subprocess.Popen([sys.executable, "-m", "onboard.arcosd", "--robot-id", str(i),
                               "--port", ep["url"], "--key-file", str(key), "--sip-timeout", "2.0"],
                              env=env, stdout=subprocess.DEVNULL, stderr=open(tmp_path / f"a{i}.log", "w"))
             for i, ep in enumerate(eps)]
    stop = threading.Event()
    driver = threading.Thread(target=_signed_driver, args=(udpm_url, key, (0, 1), stop), daemon=True)

    def pump(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            lc.handle_timeout(50)

    def up(i):
        return states["links"][i] and states["links"][i][-1][1].state == 2

    try:
        end = time.monotonic() + 20
        while not (up(0) and up(1)) and time.monotonic() < end:
            pump(0.1)
        assert up(0) and up(1), "daemons did not connect"
        driver.start()
        pump(4.0)
        sim.drop_link(1, 1.0)
        pump(4.0)
        t_drop = time.time()
        sim.drop_link(1, 3.0)
        pump(3.0)
        t_restored = time.time()
        while not (up(1) and states["links"][1][-1][0] > t_restored) and time.monotonic() < end + 30:
            pump(0.05)
        t_reup = time.time()
        pump(4.0)
        stop.set()
        driver.join(2)
        pump(1.0)
        assert all(p.poll() is None for p in procs), "an arcosd died"
        truth = [sim.truth(i) for i in range(2)]
        corrupted = [sim.links[i].faults.counters.packets_corrupted for i in range(2)]
        lost = sim.links[1].faults.counters.bytes_lost_out
        sim.stop()                           # the daemons see the link go: final totals
        end2 = time.monotonic() + 10
        while time.monotonic() < end2 and not all(
                states["links"][i][-1][1].state != 2 for i in range(2)):
            pump(0.05)
    finally:
        stop.set()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        codes = [p.wait(10) for p in procs]
        sim.stop()
    assert codes == [0, 0]
    final = [states["links"][i][-1][1] for i in range(2)]
    report = dict(corrupted_sent=corrupted, bytes_lost_to_daemon=lost,
                  packets_bad=[f.packets_bad for f in final], bytes_skipped=[f.bytes_skipped for f in final],
                  connects=[f.connects for f in final],
                  relink_after_restore_s=round(t_reup - t_restored, 3),
                  long_drop_s=round(t_restored - t_drop, 3))
    # every corrupted packet dropped and counted (a corrupted one can hide a false header,
    # so the reader may count a little more, never less)
    assert corrupted[0] > 5 and corrupted[0] <= final[0].packets_bad <= corrupted[0] * 1.5 + 3, report
    assert final[1].packets_bad >= corrupted[1] and final[1].bytes_skipped > 0, report
    assert final[0].connects == 1 and final[1].connects == 2, report   # only the 3 s drop relinks
    assert t_reup - t_restored < 5.0, report
    # odometry continuous: no step between two successive states larger than the motion
    # allows in the time between them on arcosd's own stamps (0.15 m/s driven; a 1 s link
    # drop within the SIP timeout is one step of the second's motion) plus 25 cm: the
    # in-process simulator's thread runs in wall time beside the suite, and one stalled for
    # 1.5 s on a loaded machine moves the robot 0.22 m in one SIP that arcosd stamps a
    # cycle after the last (0.11 m beyond a 5 cm allowance was seen at load 12-20); a
    # mis-decoded packet or a reseed would jump by metres (robot 1 starts at x = 6 m).
    for i in (0, 1):
        seq = [s for _, s in states[i] if math.isfinite(s.x_m)]
        excess = [math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
                  - (0.25 + 0.2 * (b.utime - a.utime) / 1e6)
                  for a, b in zip(seq, seq[1:])]
        report[f"odo_max_step_excess_r{i}_m"] = round(max(excess), 4)
        assert max(excess) < 0, report
    # against the truth: robot 0 exact; robot 1 lost only what it did while unheard
    x0, y0 = truth[0]["x_m"], truth[0]["y_m"]
    s0 = states[0][-1][1]
    err0 = math.hypot(s0.x_m - x0, s0.y_m - y0)
    s1 = states[1][-1][1]
    tx, ty = 6.0 - truth[1]["x_m"], -truth[1]["y_m"]          # robot 1 started facing -x
    err1 = math.hypot(s1.x_m - tx, s1.y_m - ty)
    report.update(odo_error_r0_m=round(err0, 4), odo_error_r1_m=round(err1, 4))
    print(json.dumps(report))
    assert err0 < 0.03, report
    assert err1 < 0.15 * 2.1 + 0.05, report

"""A rogue process inside the isolated network publishes 10,000 forged, altered, replayed,
unknown-key and unsigned motion commands while the signed demo team deploys: none is
obeyed, none of the planner's is rejected, and every arcosd's published counters account
for each rogue command by reason. Collisions and convergence from the simulator's ground
truth. The team and the rogue run on the simulated clock (the launcher's ``--time-source
bus``): the rogue's 500 commands per second and the team's 36 s are simulated seconds, so a
loaded machine slows the run down instead of changing it."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import lcmtypes
from host.replay.logread import events
from mrobot_common import auth
from mrobot_common.busclock import MONO_BASE
from team_rig import CONVERGED_S, TeamRun, end_once_converged, make_key, metrics, no_collisions, truth_samples, write_team

HERE = Path(__file__).resolve().parent
N_ROGUE = 10_000
TEAM_S = 36.0          # simulated s of deployment at least


def legit_commands(log: Path, key: bytes) -> dict[int, int]:
    """Per robot: distinct commands in the log that carry a valid MAC under the team key."""
    seen = {}
    for e in events(log, only={"MOTION_CMD"}):
        m = e.msg
        if m is not None and m.auth.key_id == 1 and auth._mac(key, m) == bytes(m.auth.mac):
            seen.setdefault(m.robot_id, set()).add(m.auth.counter)
    return {r: len(c) for r, c in seen.items()}


def last_auth_status(log: Path) -> dict[int, object]:
    last = {}
    for e in events(log, only={"ARCOS_AUTH"}):
        last[e.msg.robot_id] = e.msg
    return last


def test_rogue_commands_are_never_obeyed_while_a_signed_team_deploys(tmp_path, py_env, udpm_url):
    key_path = make_key(tmp_path / "team.key")
    key = auth.load_keyring(key_path).keys[1]
    team = write_team(tmp_path, port_base=8401, key_file=key_path)
    env = dict(py_env, LCM_DEFAULT_URL=udpm_url)
    # the rogue starts first: on a loaded machine its start-up took so long that the team's
    # 36 s were over before its last 2,000 commands, which no arcosd was left to count
    rogue = subprocess.Popen([sys.executable, str(HERE / "rogue.py"), "--url", udpm_url,
                              "--count", str(N_ROGUE), "--rate", "500", "--time-source", "bus",
                              "--out", str(tmp_path / "rogue.json")],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = None
    try:
        run = TeamRun(team, 600.0, env, time_source="bus")      # ended below
        _, err = rogue.communicate(timeout=900)
        assert rogue.returncode == 0, err[-2000:]
        # a loaded machine's rogue sends slower than its 500 a simulated second: the team
        # runs its 36 s, and on until 2 simulated s after the rogue's last command
        last = json.loads((tmp_path / "rogue.json").read_text())["last_utime"]
        deadline = time.monotonic() + 900                      # wall seconds: a backstop
        while (run.clock.monotonic() - MONO_BASE < TEAM_S or run.clock.utime() < last + 2e6) \
                and time.monotonic() < deadline and run.proc.poll() is None:
            time.sleep(0.2)
        # and on until the team has been 5 s in the band (the check below is on the run's
        # last error: a team still swinging through the band's edge may end just outside
        # it), at the latest 30 simulated s more
        now = run.listener.truth[-1][1].sim_time_s if run.listener.truth else TEAM_S
        end_once_converged(run, now - CONVERGED_S, now + 30.0)
        out = run.wait(900)
    finally:
        if rogue.poll() is None:
            rogue.kill()
            rogue.communicate()
        if run is not None:
            run.stop()
    assert run.proc.returncode == 0, out[-3000:]
    rg = json.loads((tmp_path / "rogue.json").read_text())
    sent = {int(r): k for r, k in rg["sent"].items()}
    assert sum(sum(k.values()) for k in sent.values()) == N_ROGUE
    status = last_auth_status(run.log)
    legit = legit_commands(run.log, key)
    report = {}
    for rid in range(10):
        s, st = sent[rid], status[rid]
        report[rid] = dict(sent=s, accepted=st.accepted, legit=legit.get(rid, 0), bad_mac=st.bad_mac,
                           unknown_key=st.unknown_key, unsigned=st.unsigned_rejected,
                           replayed=st.replayed, stale=st.stale)
        assert st.utime > rg["last_utime"], "the team's run ended before the rogue's last command"
        assert st.mode == lcmtypes.auth_status_t.MODE_VERIFY and st.accepted_unsigned == 0
        # every rogue command rejected, under its own reason: none obeyed
        assert st.bad_mac == s["forged"] + s["wrong_key"] + s["altered"], report[rid]
        assert st.unknown_key == s["unknown_key"], report[rid]
        assert st.unsigned_rejected == s["unsigned"], report[rid]
        assert st.replayed == s["replayed"] and st.stale == 0, report[rid]
        assert st.malformed == 0
        # nothing accepted beyond the planner's own commands (as the log has them: the
        # logger, too, may miss a datagram on a loaded machine, LCM being at-most-once:
        # 5 of 428 beside two CPU hogs, so 2.5 % or 10; a rogue command accepted would
        # also have broken the exact counts by reason above; the
        # reasons above already account for every rogue command), and (allowing for the
        # last second of commands after the final status) all of them accepted
        assert 0 < st.accepted <= legit[rid] + max(10, legit[rid] // 40), report[rid]
        # the last status comes up to 1 s (10 commands) before the log ends; a loaded machine
        # may drop a few datagrams more (LCM is at-most-once)
        assert st.accepted >= legit[rid] - max(25, legit[rid] // 20), report[rid]
    print(json.dumps(report))
    print(json.dumps({"sim_clock": {k: run.clock_summary[k] for k in ("sim_s", "wall_s", "ratio")}}))
    assert run.clock_summary["sim_s"] >= TEAM_S    # the team ran its 36 s on the simulated clock
    gt = truth_samples(run.log)
    contacts, closest = no_collisions(gt)
    m = metrics(run.log, py_env)
    print(json.dumps({k: m[k] for k in ("contact_events", "closest_gap_m", "settling_time_s",
                                         "final_error_pct")}))
    assert contacts == 0 and m["max_simultaneous_collisions"] == 0 and closest > 0
    assert m["settling_step"] is not None and abs(m["final_error_pct"]) <= 6.0

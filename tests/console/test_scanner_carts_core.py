"""Several carts in the console's core over a real memq:// bus: each cart's snapshot carries
its own refusal in words and its own age, control of one cart commands that robot only,
and the dead-man of one cart stops that cart only."""
import math
from pathlib import Path

import lcm
import pytest

import lcmtypes
from host.console.core import ConsoleCore, Settings
from mrobot_common import layout as L
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus

C = lcmtypes.rmmt_cmd_t
LAB = Path(__file__).resolve().parents[2] / "layouts" / "lab.layout"


@pytest.fixture
def rig():
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = ConsoleCore(bus, clock, Settings(heartbeat_timeout_s=1.0), layout=L.load(LAB))
    cmds = []
    lc.subscribe("^R[0-9]+_RMMT_CMD$", lambda ch, d: cmds.append((ch, C.decode(d))))
    return core, bus, clock, cmds, lambda: bus.drain(0.0)


def status(rid, **kw):
    m = lcmtypes.rmmt_status_t()
    m.robot_id, m.ready, m.state = rid, True, m.STATE_READY
    m.tile_x, m.tile_y, m.heading_deg, m.tile_id = 2 + rid, 2, 0, L.tile_name(2 + rid, 2)
    m.last_reject_seq = m.last_accepted_seq = m.last_done_seq = m.last_aborted_seq = -1
    m.last_sample_mean_c = m.last_sample_min_c = m.last_sample_max_c = math.nan
    for k, v in kw.items():
        setattr(m, k, v)
    return m


def test_each_cart_has_its_own_refusal_age_and_commands(rig):
    core, bus, clock, cmds, pump = rig
    for rid in (0, 1):
        bus.publish(f"R{rid}_RMMT_STATUS", status(rid))
    pump()
    snap = core.snapshot()["scanner"]
    assert set(snap) == {"0", "1"} and snap["0"]["refusal"] is None and snap["1"]["refusal"] is None
    a = core.new_client("a", may_control=True)
    assert core.on_client_message(a, {"type": "take", "resource": "scanner:R1"})["ok"]
    r = core.on_client_message(a, {"type": "rmmt", "robot": 1, "cmd": "forward"})
    assert r["ok"]
    refused = core.on_client_message(a, {"type": "rmmt", "robot": 0, "cmd": "forward"})
    assert not refused["ok"] and "take control of scanner:R0" in refused["text"]
    pump()
    assert [ch for ch, _ in cmds] == ["R1_RMMT_CMD"]
    # R1's daemon refuses it: R1's panel says so in words, R0's does not
    bus.publish("R1_RMMT_STATUS", status(1, last_reject_seq=r["seq"], cmds_rejected=1,
                                          last_reject_reason="no scan open: send CMD_START first"))
    pump()
    clock.advance(2.0)
    bus.publish("R0_RMMT_STATUS", status(0))
    pump()
    snap = core.snapshot()["scanner"]
    assert snap["1"]["refusal"] == "R1 refused forward (from a #1): no scan open: press Start scan"
    assert snap["0"]["refusal"] is None
    assert snap["1"]["age"] == 2.0 and snap["0"]["age"] == 0.0        # each cart's own age
    # a refusal of a command another sender sent: the daemon's count and reason, in words
    bus.publish("R0_RMMT_STATUS", status(0, cmds_rejected=3, last_reject_reason="queue full"))
    pump()
    assert core.snapshot()["scanner"]["0"]["refusal"] == \
        "3 refused; the last: queue full: wait for the queued commands to run"
    # R1's daemon refuses another sender's command after the console's: its words are newer
    bus.publish("R1_RMMT_STATUS", status(1, last_reject_seq=r["seq"] + 99, cmds_rejected=2,
                                          last_reject_reason="a command is running"))
    pump()
    assert core.snapshot()["scanner"]["1"]["refusal"] == \
        "2 refused; the last: a command is running: wait until the cart stands"
    # the dead-man of R1's holder stops R1 only
    n = len(cmds)
    clock.advance(1.5)
    core.tick_deadman()
    pump()
    assert [(ch, m.command) for ch, m in cmds[n:]] == [("R1_RMMT_CMD", C.CMD_STOP)]
    assert set(core.scanner.stops) == {1}

"""Senders check what they sign: a command with a field that is not finite or out of
range never goes on the wire (logged and counted); where a robot may be moving, a stop
goes out instead. The planner, the tools' ArcosClient (calibrate, motion_test), the
acquisition daemon's motion commands, ``rmmt_daq send`` and the autonomous-scan executor,
each on a real memq:// bus."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import lcm
import pytest

import lcmtypes
from host.console.commands import CommandPublisher
from host.planner.live import PlannerCore, TeamEntry
from host.planner.params import P3DX, preset
from host.rmmt.executor import ScanExecutor
from mrobot_common import cmdcheck
from mrobot_common import layout as L
from mrobot_common.daemon import ConfigError, FakeClock
from mrobot_common.lcmbus import Bus
from onboard.arcos_client import ArcosClient
from onboard.rmmt_daq import send
from onboard.rmmt_daq.motion import MotionController

MC = lcmtypes.motion_cmd_t
LAYOUTS = Path(__file__).resolve().parents[2] / "layouts"


class Wire:
    """Everything published on a memq:// bus, decoded by channel suffix."""

    TYPES = {"MOTION_CMD": MC, "CALIB_WRITE": lcmtypes.calibration_write_t,
             "MOTOR_ENABLE": lcmtypes.motor_enable_t, "RMMT_CMD": lcmtypes.rmmt_cmd_t}

    def __init__(self):
        self.lc = lcm.LCM("memq://")
        self.clock = FakeClock()
        self.bus = Bus(self.lc, self.clock.monotonic, self.clock.utime)
        self.got = []
        self.lc.subscribe(".*", self._on)

    def _on(self, ch, data):
        for suffix, t in self.TYPES.items():
            if ch.endswith(suffix):
                self.got.append((ch, t.decode(data)))

    def drain(self):
        while self.lc.handle_timeout(0) > 0:
            pass
        return self.got


@pytest.mark.parametrize("accel,alpha", [(math.nan, 0.0), (0.1, math.inf), (1e308, 0.0),
                                         (0.0, -math.inf)])
def test_the_planner_never_signs_a_bad_command_and_stops_the_robot_instead(accel, alpha):
    w = Wire()
    core = PlannerCore(w.bus, w.clock, preset("ch4.3.3"), [TeamEntry(1, P3DX)])
    core._publish_cmd(1, accel, alpha)            # what a control cycle computed
    core.resend(1.0)                              # and its repeat half a period later
    sent = [m for _, m in w.drain()]
    assert len(sent) == 2 and all(m.mode == MC.MODE_STOP for m in sent)
    assert all(cmdcheck.check(m) is None for m in sent)
    assert core.count.commands_refused == 1 and core.refusals.rejected == 1
    core._publish_cmd(1, 0.1, 0.01)               # a good one goes out as computed
    assert w.drain()[-1][1].mode == MC.MODE_ACCEL


def test_the_tools_client_refuses_a_bad_velocity_or_calibration_and_stops():
    w = Wire()
    client = ArcosClient(w.bus, 3, w.clock, pump=lambda t: None, sender="onboard.motion_test")
    for v, om in ((math.nan, 0.0), (1e308, 0.0), (0.1, -math.inf)):
        with pytest.raises(cmdcheck.CommandRefused):
            client.velocity(v, om)
    sent = [m for _, m in w.drain()]
    assert [m.mode for m in sent] == [MC.MODE_STOP] * 3      # only the stops went out
    assert client.refusals.rejected == 3
    with pytest.raises(cmdcheck.CommandRefused, match="ticks_mm: out of range"):
        client.write_calibration({"ticks_mm": 40000})
    assert len(w.drain()) == 3                                # no calibration write sent


def test_the_acquisition_daemon_refuses_a_non_finite_set_point():
    sent, stops = [], []
    mc = MotionController(lambda v, om: sent.append((v, om)), lambda: stops.append(1))
    mc.on_state(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    g = mc.straight(math.nan, 0.0, 0.0, 0.0)                 # a goal from a pose that is not
    mc.on_state(0.0, 0.0, 0.0, 0.0, 0.0, 0.1)
    assert not sent and stops and g.done and "non-finite" in g.failed and mc.refused == 1


@pytest.mark.parametrize("line,field", [("nudge-forward 1e308", "nudge_m"),
                                        ("nudge-left 90", "nudge_deg"),
                                        ("set-tile 1 2 45", "heading_deg"),
                                        ("set-tile 99999999 2 90", "tile_x")])
def test_rmmt_send_names_the_field_it_will_not_send(line, field):
    with pytest.raises(ConfigError, match=f"rmmt_cmd_t.{field}"):
        send.parse_line(line, "cmd: ")


def test_rmmt_send_refuses_to_sign_a_bad_field():
    w = Wire()
    op = send.Operator(w.bus, 0, w.clock, "operator@cli", 1.0, 5.0, 0, None, None)
    with pytest.raises(send.CommandFailed, match="nudge_m: not finite"):
        op._publish(lcmtypes.rmmt_cmd_t.CMD_NUDGE_FORWARD, 7, {"nudge_m": math.nan})
    assert not w.drain() and op.refusals.rejected == 1


def test_rmmt_send_command_line_exits_2_naming_the_field(py_env):
    r = subprocess.run([sys.executable, "-m", "onboard.rmmt_daq", "send", "--robot-id", "0",
                        "--lcm-url", "memq://", "--insecure", "set-tile", "1", "2", "45"],
                       capture_output=True, text=True, env=py_env, timeout=60)
    assert r.returncode == 2 and "rmmt_cmd_t.heading_deg: not 0, 90" in r.stderr, r.stderr


def test_the_scan_executor_never_signs_a_bad_command():
    w = Wire()
    pub = CommandPublisher(w.bus, w.clock, sender="rmmt-scan@test")
    ex = ScanExecutor(pub, 0, L.load(LAYOUTS / "lab.layout"), w.clock, name="x" * 65)
    st = lcmtypes.rmmt_status_t()
    st.robot_id, st.ready = 0, True
    ex.on_status("R0_RMMT_STATUS", st)                       # START would carry the name
    assert ex.phase == "failed" and "rmmt_cmd_t.argument" in ex.error
    assert not w.drain() and ex.field_refusals.rejected == 1


def test_the_scan_command_line_refuses_a_name_the_daemon_would_not_take(py_env):
    r = subprocess.run([sys.executable, "-m", "host.rmmt", "scan", str(LAYOUTS / "lab.layout"),
                        "--robot-id", "0", "--name", "x" * 70, "--insecure", "--lcm-url", "memq://"],
                       capture_output=True, text=True, env=py_env, timeout=60)
    assert r.returncode == 2 and "--name: rmmt_cmd_t.argument" in r.stderr, r.stderr

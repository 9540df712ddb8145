"""Property-based tests through the real receivers: hypothesis draws arbitrary field values
(NaN, +-inf, huge, negative durations and limits, unknown modes and commands, int32
extremes) for every command type, signs them with the team key and sends them to the real
daemons driving the simulators (in-process, one set-up shared by every example, simulated
time on a FakeClock so the load of the machine does not matter). From ground truth
(SIM_GROUND_TRUTH), no robot ever exceeds what the last valid command allowed, and every
bad command is counted on the receiver's check channel."""
from __future__ import annotations

import argparse
import math

import lcm
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import lcmtypes
from mrobot_common import auth, channels, cmdcheck
from mrobot_common.daemon import FakeClock, Loop
from mrobot_common.lcmbus import Bus
from onboard.arcosd import ArcosDaemon, Settings
from sim.arcos import Simulator, build_config
from sim.rmmt.rig import Rig as RmmtRig
from team_rig import make_key

MC = lcmtypes.motion_cmd_t
C = lcmtypes.rmmt_cmd_t
TOL_V, TOL_W = 0.02, 0.05
PROPS = settings(max_examples=25, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

BAD_REALS = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e6, -1e6])
ANY_REAL = st.floats(allow_nan=True, allow_infinity=True)


def key_args(path):
    return argparse.Namespace(key_file=str(path), insecure=False, auth_state=None, cmd_freshness=1.0)


class ArcosSim:
    """sim.arcos (one P3-DX) <-pty-> the real arcosd core, verifying with the team key,
    on one loop and one FakeClock; ground truth on the same memq:// bus."""

    def __init__(self, key_file):
        self.clock = FakeClock()
        self.loop = Loop(self.clock)
        self.lc = lcm.LCM("memq://")
        cfg = build_config(n_robots=1, models=["p3dx"], starts=[(0.0, 0.0, 0.0)], tcp_base=None,
                           truth_errors=False, physics_hz=50.0, lcm_url=None,
                           defaults={"startup_delay_s": (0.0, 0.0)})
        cfg.gt_hz = 50.0
        self.sim = Simulator(cfg, clock=self.clock, lcm=self.lc)
        eps = self.sim.start()
        self.sim.attach(self.loop)
        bus = Bus(self.lc, self.clock.monotonic, self.clock.utime)
        verifier = auth.verifier_from_args(key_args(key_file), self.clock.monotonic, name="arcosd")
        self.d = ArcosDaemon(bus, 1, eps[0]["pty"], clock=self.clock, loop=self.loop,
                             settings=Settings(calib_dir=None), verifier=verifier)
        self.d.start()
        self.signer = auth.signer_from_args(key_args(key_file), "planner@base",
                                            mono=self.clock.monotonic, wall=self.clock.time)
        self.bus = Bus(self.lc, self.clock.monotonic, self.clock.utime)
        self.peak = [0.0, 0.0]
        self.config = None
        self.bus.subscribe("SIM_GROUND_TRUTH", self._on_truth, lcmtypes.sim_ground_truth_t)
        self.bus.subscribe("R1_FW_CONFIG", lambda c, m: setattr(self, "config", m),
                           lcmtypes.firmware_config_t)

    def _on_truth(self, ch, m):
        self.v, self.w = m.v_mps[0], m.omega_radps[0]
        self.peak = [max(self.peak[0], abs(self.v)), max(self.peak[1], abs(self.w))]

    def run(self, seconds):
        end = self.clock.monotonic() + seconds
        while self.clock.monotonic() < end:
            self.loop.run_once(0.0)
            nxt = self.loop._timers[0][0] if self.loop._timers else end
            self.clock.advance(max(1e-4, min(nxt - self.clock.monotonic(), 0.005)))

    def send(self, msg, key="MOTION_CMD"):
        msg.robot_id = 1
        self.signer.publish(self.bus, channels.channel(key, 1), msg)

    def at_rest(self):
        self.send(_motion(MC.MODE_ESTOP))
        self.run(0.8)
        return abs(self.v) < 0.005 and abs(self.w) < 0.01


def _motion(mode, **fields):
    m = MC()
    m.mode = mode
    for k, v in fields.items():
        setattr(m, k, v)
    return m


@pytest.fixture(scope="module")
def arcos(tmp_path_factory):
    a = ArcosSim(make_key(tmp_path_factory.mktemp("props") / "team.key"))
    a.run(3.0)
    assert a.d.link is not None and a.d.link.up, "arcosd did not connect to the simulator"
    yield a
    a.d.shutdown()
    a.sim.close()


@st.composite
def bad_motion(draw):
    """A motion command with arbitrary fields of which at least one is bad: a value that is
    not finite or beyond the envelope, a negative limit or validity, or an unknown mode."""
    mode = draw(st.sampled_from(sorted(cmdcheck.MOTION_MODES - {MC.MODE_STOP, MC.MODE_ESTOP})))
    fields = {f: draw(st.one_of(st.floats(lo, hi), ANY_REAL))
              for f, (lo, hi) in cmdcheck.MOTION_FIELDS.items()}
    which = draw(st.sampled_from(sorted(cmdcheck.MOTION_FIELDS) + ["mode"]))
    if which == "mode":
        mode = draw(st.integers(-128, 127).filter(lambda m: m not in cmdcheck.MOTION_MODES))
    elif which in ("max_v_mps", "max_omega_radps", "valid_for_s"):
        fields[which] = draw(st.one_of(BAD_REALS, st.floats(-1e6, -1e-3)))
    else:
        fields[which] = draw(BAD_REALS)
    return _motion(mode, **fields)


@given(v0=st.floats(0.0, 0.2), w0=st.floats(-0.3, 0.3), bad=bad_motion())
@PROPS
def test_no_motion_command_with_a_bad_field_moves_a_robot_beyond_the_last_valid_one(arcos, v0, w0, bad):
    assert arcos.at_rest()
    arcos.send(_motion(MC.MODE_VELOCITY, v_mps=v0, omega_radps=w0, valid_for_s=0.5))
    arcos.run(0.05)
    arcos.peak = [0.0, 0.0]
    rejected0 = arcos.d.checks.rejected
    for _ in range(8):                         # re-sent at 10 Hz, each freshly signed
        arcos.send(MC.decode(bad.encode()))
        arcos.run(0.1)
    assert arcos.peak[0] <= v0 + TOL_V and arcos.peak[1] <= abs(w0) + TOL_W, \
        (arcos.peak, v0, w0, str(cmdcheck.check(bad)))
    assert abs(arcos.v) < TOL_V and abs(arcos.w) < TOL_W   # the watchdog ended the valid one
    assert arcos.d.checks.rejected - rejected0 == 8


def test_a_set_point_that_is_not_finite_where_it_acts_stops_the_robot(arcos):
    """The acceleration integration and _send_motion never clamp a NaN into a bound (which
    would be max_v): whatever left it in the set-point, the robot stops, and valid commands
    that hold the speed never take it beyond the speed it had."""
    def accel(a, seconds):
        for _ in range(int(round(seconds / 0.1))):
            arcos.send(_motion(MC.MODE_ACCEL, accel_mps2=a, valid_for_s=0.5))
            arcos.run(0.1)
    assert arcos.at_rest()
    accel(0.3, 0.3)
    accel(0.0, 0.5)                                   # steady: the robot at its set-point
    v_before = arcos.v
    assert v_before > 0.03
    stops0 = arcos.d.checks.internal_stops
    arcos.d.motion.sp_v = math.nan                           # what a bug in the integration would leave
    arcos.peak = [0.0, 0.0]
    accel(0.0, 1.0)                                   # valid commands: hold the speed
    assert arcos.peak[0] <= v_before + TOL_V, (arcos.peak, v_before)
    assert arcos.d.checks.internal_stops == stops0 + 1


INT32 = st.integers(-2**31, 2**31 - 1)


@given(flags=st.tuples(st.booleans(), st.booleans(), st.booleans()), values=st.tuples(INT32, INT32, INT32))
@PROPS
def test_calibration_writes_reach_the_firmware_only_in_range(arcos, flags, values):
    m = lcmtypes.calibration_write_t()
    m.set_ticks_mm, m.set_drift_factor, m.set_rev_count = flags
    m.ticks_mm, m.drift_factor, m.rev_count = values
    bad = cmdcheck.check(m)
    writes0, rejected0 = arcos.d.counters["calib_writes"], arcos.d.checks.rejected
    arcos.send(m, "CALIB_WRITE")
    arcos.run(0.3)
    c = arcos.config
    assert c is not None
    assert 1 <= c.ticks_mm <= 32767 and -32768 <= c.drift_factor <= 32767 and 1 <= c.rev_count <= 32767
    if bad is not None:
        assert arcos.d.checks.rejected - rejected0 == 1
        assert arcos.d.counters["calib_writes"] == writes0
    elif any(flags):
        assert arcos.d.counters["calib_writes"] == writes0 + 1
        got = (c.ticks_mm, c.drift_factor, c.rev_count)
        assert all(g == v for f, g, v in zip(flags, got, values) if f)


@given(enable=st.booleans(), standing=st.booleans())
@settings(max_examples=6, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
def test_motor_switching_never_moves_a_robot(arcos, enable, standing):
    assert arcos.at_rest()
    arcos.peak = [0.0, 0.0]
    m = lcmtypes.motor_enable_t()
    m.enable, m.standing_command = enable, standing
    arcos.send(m, "MOTOR_ENABLE")
    arcos.run(0.5)
    assert arcos.peak[0] < TOL_V and arcos.peak[1] < TOL_W
    m = lcmtypes.motor_enable_t()
    m.enable, m.standing_command = True, True
    arcos.send(m, "MOTOR_ENABLE")
    arcos.run(0.3)


# -- the acquisition daemon ------------------------------------------------------------

@pytest.fixture(scope="module")
def rmmt(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rmmt_props")
    r = RmmtRig(tmp, key_file=make_key(tmp / "team.key"))
    r.peak = [0.0, 0.0]

    def on_truth(ch, m):
        r.peak = [max(r.peak[0], abs(m.v_mps[0])), max(r.peak[1], abs(m.omega_radps[0]))]
    r.op_bus.subscribe("SIM_GROUND_TRUTH", on_truth, lcmtypes.sim_ground_truth_t)
    r.wait_ready()
    r.do(C.CMD_START, argument="props", timeout=5)
    yield r
    r.close()


@st.composite
def bad_operator_command(draw):
    """An operator command with arbitrary fields of which at least one is bad."""
    code = draw(st.sampled_from(sorted(cmdcheck.RMMT_COMMANDS)))
    fields = dict(tile_x=draw(st.integers(0, 9)), tile_y=draw(st.integers(0, 9)),
                  heading_deg=draw(st.sampled_from(sorted(cmdcheck.HEADINGS))),
                  nudge_m=draw(st.one_of(st.floats(0.0, 0.5), ANY_REAL)),
                  nudge_deg=draw(st.one_of(st.floats(0.0, 45.0), ANY_REAL)),
                  argument=draw(st.one_of(st.just(""), st.text(max_size=80))))
    which = draw(st.sampled_from(["command", "tile_x", "tile_y", "heading_deg", "nudge_m",
                                  "nudge_deg", "argument"]))
    if which == "command":
        code = draw(st.integers(-128, 127).filter(lambda c: c not in cmdcheck.RMMT_COMMANDS))
    elif which in ("tile_x", "tile_y"):
        fields[which] = draw(st.one_of(st.integers(-2**31, -cmdcheck.TILE_MAX - 1),
                                       st.integers(cmdcheck.TILE_MAX + 1, 2**31 - 1)))
    elif which == "heading_deg":
        fields[which] = draw(st.integers(-32768, 32767).filter(lambda h: h not in cmdcheck.HEADINGS))
    elif which == "argument":
        fields[which] = draw(st.one_of(st.text(min_size=65, max_size=200),
                                       st.text(max_size=20).map(lambda s: s + "\n")))
    else:
        fields[which] = draw(st.one_of(BAD_REALS, st.floats(-1e6, -1e-3)))
    return code, fields


@given(cmd=bad_operator_command())
@PROPS
def test_no_operator_command_with_a_bad_field_moves_the_cart(rmmt, cmd):
    code, fields = cmd
    st0 = rmmt.status
    rmmt.peak = [0.0, 0.0]
    rejected0 = rmmt.daq.acceptance.fields.rejected
    rmmt.send(code, **fields)
    rmmt.run(1.0)
    assert rmmt.daq.acceptance.fields.rejected - rejected0 == 1
    assert rmmt.peak[0] < TOL_V and rmmt.peak[1] < TOL_W, rmmt.peak
    s = rmmt.status
    assert (s.tile_x, s.tile_y, s.heading_deg, s.cmds_accepted) == \
        (st0.tile_x, st0.tile_y, st0.heading_deg, st0.cmds_accepted)

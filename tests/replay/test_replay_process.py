"""Process replay: the recorded demo run through the planner, the localiser and arcosd's
odometry in lockstep (and a recorded RMMT scan through the acquisition controller,
tests/replay/test_replay_rmmt.py), compared with reference logs; a changed gain or
odometry constant must be caught, with a readable diff."""
import dataclasses

import lcmtypes
import pytest

from host.replay import logread, procreplay, specs


@pytest.mark.parametrize("name", sorted(specs.SPECS))
def test_replay_matches_reference(name, update_refs):
    spec = specs.SPECS[name]()
    rep = procreplay.check(spec, specs.input_log(spec), specs.reference_log(name), update=update_refs)
    assert rep.ok, rep.summary()
    n_out = sum(n for n, _ in rep.channels.values())
    assert n_out > 100, rep.channels          # the replay produced real traffic


def test_planner_outputs_every_robot_every_period():
    out = procreplay.run(specs.planner(), specs.INPUT_LOG)
    cmds = [o for o in out if o.channel == "R1_MOTION_CMD"]
    times = sorted({o.utime for o in cmds})
    assert len(times) > 40
    assert {b - a for a, b in zip(times, times[1:])} == {200_000}   # one per 0.2 s tick
    modes = {lcmtypes.motion_cmd_t.decode(o.data).mode for o in cmds}
    assert lcmtypes.motion_cmd_t.MODE_ACCEL in modes


def test_changed_planner_gain_is_caught():
    base = specs.planner()
    ref = procreplay.read_log(specs.reference_log("planner"))
    changed = specs.planner(param_overrides={"k": 1.05})      # force coefficient of (4.7)
    rep = procreplay.compare(changed, procreplay.run(changed, specs.INPUT_LOG), ref)
    assert not rep.ok
    cols = {d.column for d in rep.differences}
    assert "accel_mps2" in cols or "alpha_radps2" in cols
    text = rep.summary()
    assert "outputs DIFFER" in text and "_MOTION_CMD #" in text and "!= reference" in text
    assert procreplay.compare(base, procreplay.run(base, specs.INPUT_LOG), ref).ok


def test_changed_damping_is_caught():
    ref = procreplay.read_log(specs.reference_log("planner"))
    changed = specs.planner(param_overrides={"k_x": 1.2})         # damping k_x = k_y
    assert not procreplay.compare(changed, procreplay.run(changed, specs.INPUT_LOG), ref).ok


def test_changed_odometry_constant_is_caught(monkeypatch):
    from onboard import odometry
    ref = procreplay.read_log(specs.reference_log("odometry"))
    monkeypatch.setattr(odometry, "REV_UNITS", odometry.REV_UNITS * 1.01)
    spec = specs.odometry()
    rep = procreplay.compare(spec, procreplay.run(spec, specs.INPUT_LOG), ref)
    assert not rep.ok
    assert "theta_rad" in {d.column for d in rep.differences}, rep.summary()


def test_odometry_harness_reproduces_the_daemons_recorded_poses():
    """The narrow interface runs arcosd's odometry: fed the accumulators arcosd
    published, it gives back the poses arcosd published, exactly."""
    out = procreplay.run(specs.odometry(), specs.INPUT_LOG)
    replayed = {(o.channel, lcmtypes.robot_state_t.decode(o.data).seq):
                lcmtypes.robot_state_t.decode(o.data) for o in out}
    n = 0
    for ev in logread.events(specs.INPUT_LOG, only={"STATE"}):
        r = replayed.get((ev.channel, ev.msg.seq))
        if ev.msg.pose_source != lcmtypes.robot_state_t.POSE_ENCODER:
            assert r is None
            continue
        if r is None:
            continue                                    # the first state only seeds
        assert (r.x_m, r.y_m, r.theta_rad) == (ev.msg.x_m, ev.msg.y_m, ev.msg.theta_rad)
        n += 1
    assert n > 300
    moved = max(abs(o.x_m) + abs(o.y_m) for o in replayed.values())
    assert moved > 0.1                                   # the robots did drive


def _msg(utime, x):
    m = lcmtypes.fused_pose_t()
    m.utime, m.robot_id, m.x_m = utime, 3, x
    m.covariance = [0.0] * 9
    return m.encode()


def _spec(**kw):
    return procreplay.Spec("t", inputs="X", outputs="R[0-9]+_FUSED_POSE", build=None, **kw)


def test_compare_tolerance_ignored_fields_and_counts():
    ref = [procreplay.Output(10, "R3_FUSED_POSE", _msg(10, 1.0)),
           procreplay.Output(20, "R3_FUSED_POSE", _msg(20, 2.0))]
    near = [procreplay.Output(10, "R3_FUSED_POSE", _msg(10, 1.0 + 1e-12)),
            procreplay.Output(20, "R3_FUSED_POSE", _msg(20, 2.0))]
    assert procreplay.compare(_spec(), near, ref).ok
    far = [near[0], procreplay.Output(20, "R3_FUSED_POSE", _msg(21, 2.5))]
    rep = procreplay.compare(_spec(), far, ref)
    assert not rep.ok
    assert {str(d) for d in rep.differences} == {
        "R3_FUSED_POSE #1 at +0.000 s: x_m 2.5 != reference 2.0",
        "R3_FUSED_POSE #1 at +0.000 s: utime_us 21 != reference 20"}
    ok = procreplay.compare(_spec(ignore={"FUSED_POSE": ("x_m", "utime_us")}), far, ref)
    assert ok.ok
    loose = _spec(tolerance={"x_m": 0.6, "*": 0.0}, ignore={"*": ("utime_us",)})
    assert procreplay.compare(loose, far, ref).ok
    short = procreplay.compare(_spec(), near[:1], ref)
    assert short.count_mismatch == {"R3_FUSED_POSE": (1, 2)}
    assert "1 messages in the replay, 2 in the reference" in short.summary()


def test_unordered_columns_compare_as_sets():
    def depth(nbs):
        m = lcmtypes.layer_depth_t()
        m.robot_id, m.n_neighbours, m.neighbour_id = 1, len(nbs), list(nbs)
        return [procreplay.Output(5, "R1_LAYER_DEPTH", m.encode())]
    spec = procreplay.Spec("t", inputs="X", outputs="R1_LAYER_DEPTH", build=None)
    assert not procreplay.compare(spec, depth([2, 1]), depth([1, 2])).ok
    spec.unordered = {"LAYER_DEPTH": ("neighbour_id",)}
    assert procreplay.compare(spec, depth([2, 1]), depth([1, 2])).ok
    assert not procreplay.compare(spec, depth([2, 3]), depth([1, 2])).ok


def test_publish_times_are_compared():
    ref = [procreplay.Output(10, "R3_FUSED_POSE", _msg(10, 1.0))]
    late = [dataclasses.replace(ref[0], utime=11)]
    rep = procreplay.compare(_spec(), late, ref)
    assert [d.column for d in rep.differences] == ["publish_utime_us"]
    assert procreplay.compare(_spec(compare_time=False), late, ref).ok


def test_reference_logs_are_plain_lcm_logs(tmp_path):
    import lcm
    out = procreplay.run(specs.odometry(), specs.INPUT_LOG)
    path = procreplay.write_log(tmp_path / "o.lcmlog", out)
    evs = list(lcm.EventLog(str(path)))
    assert [(e.channel, e.data, e.timestamp) for e in evs] == \
        [(o.channel, o.data, o.utime) for o in out]


class _TimerCore:
    """A core with timers of its own (as an event loop has): publishes at each deadline
    (x 1.0) and after each input (x 2.0)."""

    def __init__(self, bus, clock):
        self.bus, self.clock = bus, clock
        self.due = [clock.utime() + d for d in (150, 1_000, 1_001, 25_000)]
        self.closed = False

    def _pub(self, x):
        self.bus.lc.publish("R3_FUSED_POSE", _msg(self.clock.utime(), x))

    def next_due_us(self):
        return self.due[0] if self.due else None

    def run_due(self):
        while self.due and self.due[0] <= self.clock.utime():
            self.due.pop(0)
            self._pub(1.0)

    def after_input(self):
        self._pub(2.0)

    def close(self):
        self.closed = True


def test_a_cores_own_timers_run_at_their_deadlines_in_time_order(tmp_path):
    import lcm
    t0 = 1_700_000_000_000_000
    path = tmp_path / "in.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for dt in (0, 1_000, 30_000):
        log.write_event(t0 + dt, "IN", b"x")
    log.close()
    cores = []

    def build(bus, clock):
        cores.append(_TimerCore(bus, clock))
        return cores[0]
    spec = procreplay.Spec("t", inputs="IN", outputs="R3_FUSED_POSE", build=build)
    out = procreplay.run(spec, path)
    got = [(o.utime - t0, lcmtypes.fused_pose_t.decode(o.data).x_m) for o in out]
    # a timer due at an input's time runs before the input, as the daemon's loop would
    assert got == [(0, 2.0), (150, 1.0), (1_000, 1.0), (1_000, 2.0), (1_001, 1.0),
                   (25_000, 1.0), (30_000, 2.0)]
    assert cores[0].closed


def test_tolerances_may_name_columns_by_glob():
    ref = [procreplay.Output(10, "R3_FUSED_POSE", _msg(10, 2.0))]
    far = [procreplay.Output(10, "R3_FUSED_POSE", _msg(10, 2.5))]
    assert procreplay.compare(_spec(tolerance={"x_*": 0.6, "*": 0.0}), far, ref).ok
    assert not procreplay.compare(_spec(tolerance={"y_*": 0.6, "*": 0.0}), far, ref).ok
    assert procreplay.compare(_spec(tolerance={"x_m": 0.6, "x_*": 0.0, "*": 0.0}), far, ref).ok


def test_summary_counts_an_arrays_elements_as_one_field():
    def sample(temps):
        m = lcmtypes.tile_sample_t()
        m.robot_id, m.tile_id = 0, "C3"
        m.temperature_c = list(temps)
        return procreplay.Output(5, "R0_TILE_SAMPLE", m.encode())
    base = [20.0] * 72
    changed = list(base)
    changed[3], changed[40] = 21.0, 19.0
    spec = procreplay.Spec("t", inputs="X", outputs="R0_TILE_SAMPLE", build=None)
    rep = procreplay.compare(spec, [sample(changed)], [sample(base)])
    text = rep.summary()
    assert "R0_TILE_SAMPLE.temperature_c_* (2 elements): 1 message(s) differ" in text
    assert "R0_TILE_SAMPLE #0 at +0.000 s: temperature_c_40 19.0 != reference 20.0" in text

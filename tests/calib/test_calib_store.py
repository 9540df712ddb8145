"""The saved calibration file, and arcosd re-applying it on every connect (the real
arcosd core against the firmware simulator on a pty, one fake clock)."""
import datetime as dt
import math

import pytest

import lcmtypes
from calib_rig import SimRig
from onboard import calibration_store as store

CS = lcmtypes.calibration_status_t


def saved(robot_id=0, **kw):
    values = dict(ticks_mm=131, drift_factor=-81, rev_count=17340)
    values.update(kw)
    return store.SavedCalibration(
        robot_id=robot_id, reference="truth", within_bounds=True, iterations=2,
        saved_at=dt.datetime(2025, 3, 1, 10, 0, tzinfo=dt.timezone.utc), name="robot0",
        subclass="p3dx-sh", serial="SIM",
        residual={"linear_mm_per_3m": 4.2, "rotation_deg_per_180": -0.01},
        start={"ticks_mm": 128, "drift_factor": 0, "rev_count": 16570},
        runs=[{"iteration": 1, "run": 1, "kind": "straight", "odo_x_mm": 997.4,
               "true_th_deg": None, "written": "DriftFactor 0 -> -81"}], **values)


def test_round_trip_and_atomic_replace(tmp_path):
    p = store.save(tmp_path, saved())
    assert p == tmp_path / "robot0.toml"
    c = store.load(p, 0)
    assert (c.ticks_mm, c.drift_factor, c.rev_count) == (131, -81, 17340)
    assert c.saved_at == dt.datetime(2025, 3, 1, 10, 0, tzinfo=dt.timezone.utc)
    assert c.reference == "truth" and c.within_bounds and c.serial == "SIM"
    assert c.residual["linear_mm_per_3m"] == pytest.approx(4.2)
    assert c.runs[0]["written"] == "DriftFactor 0 -> -81" and "true_th_deg" not in c.runs[0]
    store.save(tmp_path, saved(ticks_mm=130))
    assert store.load(p).ticks_mm == 130
    assert store.load(tmp_path / "robot0.toml.prev").ticks_mm == 131
    assert sorted(f.name for f in tmp_path.iterdir()) == ["robot0.toml", "robot0.toml.prev"]


def test_default_dir_from_environment(tmp_path):
    assert store.default_dir({"MROBOT_CALIB_DIR": str(tmp_path)}) == tmp_path
    assert store.default_dir({}).parts[-3:] == ("state", "mrobot", "calibration")


@pytest.mark.parametrize("edit,where", [
    (("ticks_mm = 131", "ticks_mm = 0"), "calibration.ticks_mm: 0 is outside 1..32767"),
    (("ticks_mm = 131", "ticks_mm = 131.5"), "calibration.ticks_mm: must be an integer"),
    (("rev_count = 17340", "rev_count = 70000"), "calibration.rev_count"),
    (("drift_factor = -81", 'drift_factor = "a"'), "calibration.drift_factor"),
    (('reference = "truth"', 'reference = "guess"'), "calibration.reference"),
    (("id = 0", "id = 4"), "robot.id: file is for robot 4, not robot 0"),
    (("saved_at = 2025-03-01T10:00:00Z", "saved_at = 12"), "calibration.saved_at"),
    (("[calibration]", "[calibrations]"), "calibration: missing section"),
])
def test_bad_files_name_file_line_and_field(tmp_path, edit, where):
    p = store.save(tmp_path, saved())
    text = p.read_text()
    assert edit[0] in text
    p.write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(store.CalibrationFileError) as e:
        store.load(p, 0)
    msg = str(e.value)
    assert msg.startswith(f"{p}:") and where in msg
    line = int(msg[len(str(p)) + 1:].split(":")[0])
    if "missing section" not in where:
        assert edit[1].split(" =")[0] in p.read_text().splitlines()[line - 1]


@pytest.mark.parametrize("value,where", [
    ("131.7", "calibration.odometry_ticks_mm: 131.7 is not within 0.5 of ticks_mm 131"),
    ("nan", "calibration.odometry_ticks_mm: must be a finite number"),
    ('"131.2"', "calibration.odometry_ticks_mm: must be a finite number"),
    ("true", "calibration.odometry_ticks_mm: must be a finite number"),
])
def test_bad_odometry_ticks_mm_is_named(tmp_path, value, where):
    p = store.save(tmp_path, saved(odometry_ticks_mm=131.25))
    text = p.read_text()
    assert "odometry_ticks_mm = 131.25" in text
    p.write_text(text.replace("odometry_ticks_mm = 131.25", f"odometry_ticks_mm = {value}"))
    with pytest.raises(store.CalibrationFileError) as e:
        store.load(p, 0)
    msg = str(e.value)
    assert msg.startswith(f"{p}:") and where in msg
    line = int(msg[len(str(p)) + 1:].split(":")[0])
    assert p.read_text().splitlines()[line - 1].startswith("odometry_ticks_mm")


def test_odometry_ticks_mm_round_trip_and_optional(tmp_path):
    p = store.save(tmp_path, saved(odometry_ticks_mm=131.4638))
    assert store.load(p, 0).odometry_ticks_mm == pytest.approx(131.4638)
    p = store.save(tmp_path, saved())
    assert "odometry_ticks_mm =" not in p.read_text()
    assert store.load(p, 0).odometry_ticks_mm is None


def test_toml_syntax_error_has_line(tmp_path):
    p = tmp_path / "robot0.toml"
    p.write_text("[robot]\nid = 0\n[calibration\nticks_mm = 1\n")
    with pytest.raises(store.CalibrationFileError, match=r"robot0.toml:3:"):
        store.load(p)


# -- arcosd re-applies the file ------------------------------------------------------

class Statuses:
    def __init__(self, rig):
        self.items = []
        rig.client.bus.subscribe("R0_CALIB_STATUS", lambda c, m: self.items.append(m), CS)

    def states(self):
        return [m.state for m in self.items]


def fw(rig):
    f = rig.fleet
    return int(f.ticks_mm[0]), int(f.drift[0]), int(f.rev_count[0])


def test_saved_values_written_on_connect_and_confirmed(tmp_path):
    store.save(tmp_path, saved())
    rig = SimRig(calib_dir=tmp_path, truth_errors=False)
    st = Statuses(rig)
    try:
        assert rig.up()
        assert rig.run_until(lambda: CS.STATE_CONFIRMED in st.states(), 3)
        assert st.states()[:2] == [CS.STATE_WRITTEN, CS.STATE_CONFIRMED]
        m = st.items[-1]
        assert (m.ticks_mm, m.drift_factor, m.rev_count) == (131, -81, 17340)
        assert (m.before_ticks_mm, m.before_drift_factor, m.before_rev_count) == (128, 0, 16570)
        assert m.source.endswith("robot0.toml") and m.reference == "truth"
        assert m.saved_at == "2025-03-01T10:00:00Z" and m.connects == 1
        assert fw(rig) == (131, -81, 17340)                 # in the simulated firmware
        c = rig.client.config                               # and in R0_FW_CONFIG
        assert (c.ticks_mm, c.drift_factor, c.rev_count) == (131, -81, 17340)
        cal = rig.daemon.odo.calib                          # arcosd's odometry uses them
        assert (cal.ticks_mm, cal.drift_factor, cal.rev_count) == (131, -81, 17340)
    finally:
        rig.close()


def test_reapplied_after_arcosd_restart_and_after_simulator_restart(tmp_path):
    store.save(tmp_path, saved())
    rig = SimRig(calib_dir=tmp_path, truth_errors=False)
    st = Statuses(rig)
    try:
        assert rig.up() and rig.run_until(lambda: fw(rig) == (131, -81, 17340), 3)
        # arcosd restarts: its CLOSE reverts the firmware to FLASH, the new one re-applies
        rig.stop_daemon()
        assert fw(rig) == (128, 0, 16570)
        rig.start_daemon()
        n = len(st.items)
        assert rig.run_until(lambda: CS.STATE_CONFIRMED in st.states()[n:], 5)
        assert fw(rig) == (131, -81, 17340)
        # the simulator restarts (a controller power cycle): arcosd reconnects and re-applies
        rig.stop_sim()
        rig.start_sim()
        assert fw(rig) == (128, 0, 16570)
        n = len(st.items)
        assert rig.run_until(lambda: CS.STATE_CONFIRMED in st.states()[n:], 10)
        assert fw(rig) == (131, -81, 17340)
        assert st.items[-1].connects == 2 and rig.daemon.reapplier.applied_count == 2
    finally:
        rig.close()


def test_new_file_picked_up_at_the_next_connect(tmp_path):
    rig = SimRig(calib_dir=tmp_path, truth_errors=False)
    st = Statuses(rig)
    try:
        assert rig.up() and rig.run_until(lambda: st.items, 2)
        assert st.states() == [CS.STATE_NONE] and fw(rig) == (128, 0, 16570)
        store.save(tmp_path, saved(ticks_mm=126))
        rig.stop_sim()
        rig.start_sim()
        assert rig.run_until(lambda: CS.STATE_CONFIRMED in st.states(), 10)
        assert fw(rig) == (126, -81, 17340)
    finally:
        rig.close()


def test_corrupt_file_is_reported_and_not_applied(tmp_path):
    p = store.save(tmp_path, saved())
    p.write_text(p.read_text().replace("rev_count = 17340", "rev_count = -5"))
    rig = SimRig(calib_dir=tmp_path, truth_errors=False)
    st = Statuses(rig)
    try:
        assert rig.up() and rig.run_until(lambda: st.items, 2)
        rig.run_for(1.0)
        assert st.states() == [CS.STATE_ERROR]
        assert f"{p}:" in st.items[0].message and "calibration.rev_count" in st.items[0].message
        assert fw(rig) == (128, 0, 16570)
        assert rig.daemon.link.up                          # the daemon keeps running
    finally:
        rig.close()


def test_file_of_another_controller_is_not_applied(tmp_path):
    store.save(tmp_path, saved())                          # serial "SIM"
    rig = SimRig({"serial": "P3DX-0042"}, calib_dir=tmp_path, truth_errors=False)
    st = Statuses(rig)
    try:
        assert rig.up() and rig.run_until(lambda: st.items, 3)
        assert st.states() == [CS.STATE_ERROR]
        assert "'SIM'" in st.items[0].message and "'P3DX-0042'" in st.items[0].message
        assert fw(rig) == (128, 0, 16570)
    finally:
        rig.close()


def test_equal_values_need_no_write(tmp_path):
    store.save(tmp_path, saved(ticks_mm=128, drift_factor=0, rev_count=16570))
    rig = SimRig(calib_dir=tmp_path, truth_errors=False)
    st = Statuses(rig)
    try:
        assert rig.up() and rig.run_until(lambda: st.items, 3)
        assert st.states() == [CS.STATE_CONFIRMED] and "nothing written" in st.items[0].message
        assert not any(cmd in (88, 89, 93) for _, cmd, _ in rig.sim.firmwares[0].history)
    finally:
        rig.close()


def test_firmware_that_refuses_a_value_is_reported_as_mismatch(tmp_path):
    store.save(tmp_path, saved())
    rig = SimRig(calib_dir=tmp_path, truth_errors=False)
    st = Statuses(rig)
    fwr = rig.sim.firmwares[0]
    orig = fwr._dispatch

    def refuse_revcount(cmd, *args):                     # a controller ignoring REVCOUNT
        if cmd != 88:
            orig(cmd, *args)
    fwr._dispatch = refuse_revcount
    try:
        assert rig.up()
        assert rig.run_until(lambda: CS.STATE_MISMATCH in st.states(), 6)
        assert "RevCount 16570 (saved 17340)" in st.items[-1].message
    finally:
        rig.close()


# -- the standing command and motor switching ---------------------------------------

def motion_after_enable(rig):
    hist = rig.sim.firmwares[0].history
    i = max(k for k, (_, cmd, v) in enumerate(hist) if cmd == 4 and v == 1)
    return [(cmd, v) for _, cmd, v in hist[i + 1:] if cmd in (11, 21)]


@pytest.mark.parametrize("standing", [True, False])
def test_standing_command_after_enable(standing):
    rig = SimRig(truth_errors=False, standing_command=standing)
    try:
        assert rig.up()
        rig.run_for(0.3)
        sent = motion_after_enable(rig)
        assert sent == ([(11, 0), (21, 0)] if standing else [])
        assert rig.daemon.counters["standing_commands"] == (1 if standing else 0)
    finally:
        rig.close()


def test_motor_enable_request(tmp_path):
    rig = SimRig(truth_errors=False, standing_command=False)
    try:
        assert rig.up() and rig.fleet.enabled[0]
        rig.client.set_motors(False, False)
        assert not rig.fleet.enabled[0] and not rig.client.state.motors_enabled
        rig.client.set_motors(True, True)
        assert rig.fleet.enabled[0] and rig.client.state.motors_enabled
        assert motion_after_enable(rig) == [(11, 0), (21, 0)]
        rig.client.set_motors(False, False)
        rig.client.set_motors(True, False)
        assert motion_after_enable(rig) == []
        # a request held back and delivered 1.5 s late is ignored and counted (freshness
        # on arcosd's own clock against the sender's counter: mrobot_common.auth)
        m = lcmtypes.motor_enable_t()
        m.utime, m.robot_id, m.enable = rig.clock.utime(), 0, False
        rig.client._auth_counter += 1
        m.auth.sender_id, m.auth.counter = rig.client.sender, rig.client._auth_counter
        rig.run_for(1.5)
        rig.client.bus.publish("R0_MOTOR_ENABLE", m)
        rig.run_for(0.3)
        assert rig.fleet.enabled[0] and rig.daemon.counters["motor_rejected"] == 1
        assert rig.daemon.counters["motor_requests"] == 4
    finally:
        rig.close()


def test_residual_numbers_survive_nan_free(tmp_path):
    c = saved()
    c.residual = {"linear_mm_per_3m": math.inf}
    p = store.save(tmp_path, c)
    with pytest.raises(store.CalibrationFileError, match="residual.linear_mm_per_3m"):
        store.load(p)


# -- the odometry's fractional TicksMM --------------------------------------------

OC = lcmtypes.odometry_calibration_t


def odo_calibs(rig):
    items = []
    rig.client.bus.subscribe("R0_ODO_CALIB", lambda c, m: items.append(m), OC)
    return items


def test_odometry_takes_the_saved_fraction_while_the_firmware_has_its_integer(tmp_path):
    """The firmware runs with the integer, arcosd's odometry with the fraction, and says so
    on R0_ODO_CALIB; when the working TicksMM is changed to another integer (a calibration
    writing trial values), the odometry uses that integer."""
    store.save(tmp_path, saved(odometry_ticks_mm=131.46))
    rig = SimRig(calib_dir=tmp_path, truth_errors=False)
    items = odo_calibs(rig)
    try:
        assert rig.up()
        assert rig.run_until(lambda: items and items[-1].ticks_mm == 131.46, 3)
        m = items[-1]
        assert m.ticks_mm_source == OC.SOURCE_SAVED_FRACTION and m.firmware_ticks_mm == 131
        assert (m.drift_factor, m.rev_count) == (-81, 17340)
        assert m.saved_file.endswith("robot0.toml")
        assert fw(rig) == (131, -81, 17340)
        assert rig.daemon.odo.calib.ticks_mm == 131.46
        # the firmware's own pose (integer) and the odometry (fraction) differ by the ratio
        rig.client.write_calibration({"ticks_mm": 130})
        assert rig.run_until(lambda: items[-1].ticks_mm == 130, 3)
        assert items[-1].ticks_mm_source == OC.SOURCE_INTEGER and items[-1].saved_file == ""
        rig.client.write_calibration({"ticks_mm": 131})
        assert rig.run_until(lambda: items[-1].ticks_mm == 131.46, 3)
    finally:
        rig.close()


def test_fraction_saved_during_the_session_is_taken_at_the_next_configpac(tmp_path):
    rig = SimRig(calib_dir=tmp_path, truth_errors=False)
    items = odo_calibs(rig)
    try:
        assert rig.up() and rig.run_until(lambda: items, 3)
        assert items[-1].ticks_mm == 128 and items[-1].ticks_mm_source == OC.SOURCE_INTEGER
        store.save(tmp_path, saved(ticks_mm=128, drift_factor=0, rev_count=16570,
                                   odometry_ticks_mm=127.8))
        rig.client.request_config()
        assert rig.run_until(lambda: items[-1].ticks_mm == 127.8, 3)
        assert rig.daemon.odo.calib.ticks_mm == 127.8
    finally:
        rig.close()


def test_fraction_of_another_controller_or_a_bad_file_is_not_used(tmp_path):
    store.save(tmp_path, saved(odometry_ticks_mm=131.46))           # serial "SIM"
    rig = SimRig({"serial": "P3DX-0042"}, calib_dir=tmp_path, truth_errors=False)
    items = odo_calibs(rig)
    try:
        assert rig.up() and rig.run_until(lambda: items, 3)
        rig.client.write_calibration({"ticks_mm": 131})
        rig.run_for(0.5)
        assert items[-1].ticks_mm == 131 and items[-1].ticks_mm_source == OC.SOURCE_INTEGER
        p = store.path_for(tmp_path, 0)
        p.write_text(p.read_text().replace('serial = "SIM"', 'serial = "P3DX-0042"')
                     .replace("odometry_ticks_mm = 131.46", "odometry_ticks_mm = 140"))
        rig.client.request_config()
        rig.run_for(0.5)
        assert items[-1].ticks_mm == 131 and rig.daemon.odo.calib.ticks_mm == 131
    finally:
        rig.close()

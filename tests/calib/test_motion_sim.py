"""The motion tests end to end against the simulator (real arcosd core, real pty link,
one fake clock): the thesis's full-length programs, the figures, and the start-up delay
detected against the delay configured in the simulator."""
import json

import numpy as np
import pytest

from calib_rig import SimRig
from onboard import motion_test as mt

PNG = b"\x89PNG\r\n\x1a\n"


def run(rig, name, tmp_path, **kw):
    truth = mt.Truth(rig.client.bus, 0)
    return mt.run_test(rig.client, name, str(tmp_path), say=lambda t: None, truth=truth, **kw)


def read_csv(path):
    import csv
    with open(path) as fh:
        return list(csv.DictReader(fh))


def check_png(path):
    import matplotlib.image as mpimg
    with open(path, "rb") as fh:
        assert fh.read(8) == PNG
    img = mpimg.imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 500
    assert img[..., :3].std() > 0.05               # not a blank canvas


@pytest.mark.parametrize("name,figs", [
    ("linear", ["fig2_3_linear.png", "fig2_4_linear_accumulated.png"]),
    ("rotational", ["fig2_5_rotational.png", "fig2_6_rotational_accumulated.png"]),
    ("mixed", ["fig2_7_mixed_linear.png", "fig2_8_mixed_angular.png", "fig2_9_mixed_trajectory.png"]),
])
def test_program_end_to_end(name, figs, tmp_path):
    rig = SimRig(truth_errors=False)
    try:
        assert rig.up()
        summary, files = run(rig, name, tmp_path)
        print(mt.summary_text(summary))
        rows = read_csv(tmp_path / f"{name}.csv")
        dur = summary["duration_s"]
        prog_rows = [r for r in rows if int(r["stage"]) < len(summary["stages"])]
        # a sample at every SIP (10 Hz) over the whole program
        assert abs(len(prog_rows) - dur * 10) <= 2
        t = np.array([float(r["t_s"]) for r in prog_rows])
        assert np.all(np.diff(t) > 0.05) and np.all(np.diff(t) < 0.15)
        for col in ("v_cmd_mmps", "v_mmps", "w_cmd_degps", "w_degps", "a_mmps2",
                    "a_accum_mmps2", "alpha_accum_degps2", "odo_x_mm", "eq22_x_mm", "true_x_mm"):
            assert col in rows[0], col
        # Eq. 2.1 at the end of each ramp stage is close to the commanded acceleration (it
        # counts from the velocity measured at the stage start, which still lags the
        # set-point where the acceleration changes: within 20 %)
        for st in summary["stages"]:
            for key, cmd in (("a_accum_end_mmps2", st["a_cmd_mmps2"]),
                             ("alpha_accum_end_degps2", st["alpha_cmd_degps2"])):
                if abs(cmd) > 0:
                    assert st[key] == pytest.approx(cmd, rel=0.2), (st["label"], key)
            # the robot follows the set-points: error ~ acceleration x response lag
            lag = 0.35
            assert st["mean_abs_v_error_mmps"] < abs(st["a_cmd_mmps2"]) * lag + 0.5
            assert st["mean_abs_w_error_degps"] < abs(st["alpha_cmd_degps2"]) * lag + 0.5
        # motors enabled long before the program: no start-up delay
        assert summary["delay"]["startup_delay_s"] < 0.1
        e = summary["end_point"]
        assert e["odometry_vs_truth_mm"] < 5.0 and e["eq22_vs_odometry_mm"] < 5.0
        for f in figs:
            assert str(tmp_path / f) in files
            check_png(tmp_path / f)
        js = json.loads((tmp_path / f"{name}_summary.json").read_text())
        assert js["test"] == name and len(js["stages"]) == len(summary["stages"])
        assert "start-up delay" in (tmp_path / f"{name}_summary.txt").read_text()
    finally:
        rig.close()


@pytest.mark.parametrize("name", ["linear", "rotational", "mixed"])
def test_program_after_a_fresh_enable_shows_the_delay(name, tmp_path):
    """As in the thesis's runs: the start-up delay at the beginning of each program. The
    ramp reaches the onset threshold (2 mm/s, 1 deg/s) 0.1-0.2 s after the start anyway, so
    the figure from a ramp underestimates the delay by up to that much."""
    delay = 1.2
    rig = SimRig({"startup_delay_s": delay}, truth_errors=False)
    try:
        assert rig.up()
        summary, _ = run(rig, name, tmp_path, fresh_start=True)
        d = summary["delay"]["startup_delay_s"]
        print(f"{name}: configured {delay} s, detected {d:.2f} s")
        assert delay - 0.4 < d <= delay + 0.1
        if name == "mixed":
            e = summary["end_point"]
            # the commanded (ideal) trajectory runs ahead; Eq. 2.2 of the real velocity does not
            assert e["ideal_vs_odometry_mm"] > 10 > 2 > e["eq22_vs_odometry_mm"]
    finally:
        rig.close()


@pytest.mark.parametrize("delay,sip", [(0.5, 0.1), (1.2, 0.1), (2.0, 0.1), (0.8, 0.05)])
def test_delay_detected_and_removed_by_the_standing_command(delay, sip, tmp_path):
    rig = SimRig({"startup_delay_s": delay}, truth_errors=False, sip_cycle_s=sip)
    try:
        assert rig.up()
        summary, files = run(rig, "delay", tmp_path)
        print(mt.summary_text(summary))
        without = summary["startup_delay_without_standing_command_s"]
        with_ = summary["startup_delay_with_standing_command_s"]
        assert summary["sip_cycle_s"] == pytest.approx(sip)
        assert abs(without - delay) < sip                   # within one SIP cycle
        assert abs(with_) < sip                             # the mitigation removes it
        check_png(tmp_path / "fig2_10_delay.png")
        rows = read_csv(tmp_path / "delay.csv")
        assert {(r["trial"], r["step"]) for r in rows} == {
            ("without", "fresh"), ("without", "warm"), ("with", "fresh"), ("with", "warm")}
    finally:
        rig.close()


def test_standing_command_needs_time_to_release_the_delay(tmp_path):
    """With less settle time than the delay, part of it remains (Ch. 2.6: the command
    'leaves some time for the robots to release the delays')."""
    rig = SimRig({"startup_delay_s": 1.5}, truth_errors=False)
    try:
        assert rig.up()
        summary, _ = run(rig, "delay", tmp_path, settle_s=0.6)
        rest = summary["startup_delay_with_standing_command_s"]
        assert abs(summary["startup_delay_without_standing_command_s"] - 1.5) < 0.1
        # the delay ran from the standing command for the settle time plus the wait for the
        # SIPs to show the motors on (a SIP cycle or two): about 0.7 s of it remain
        assert 0.5 < rest < 1.5 - 0.6 + 0.1
    finally:
        rig.close()


def test_link_loss_during_a_program_is_a_link_error(tmp_path):
    from mrobot_common.daemon import LinkError
    rig = SimRig(truth_errors=False)
    try:
        assert rig.up()
        rig.hooks.append(lambda: rig.clock.monotonic() > 8.0 and rig.sim.drop_link(0))
        with pytest.raises(LinkError, match="R0_STATE"):
            run(rig, "linear", tmp_path)
        assert not (tmp_path / "linear.csv").exists()
    finally:
        rig.close()

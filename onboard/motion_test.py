"""Motion tests of thesis Ch. 2.3-2.6 through ``onboard.arcosd``.

    python -m onboard.motion_test linear     --robot-id 1 --out out/motion
    python -m onboard.motion_test rotational --robot-id 1 --out out/motion
    python -m onboard.motion_test mixed      --robot-id 1 --out out/motion
    python -m onboard.motion_test delay      --robot-id 1 --out out/motion

``linear``, ``rotational`` and ``mixed`` send the programs of onboard/motion_programs.py
as one velocity set-point per SIP and record, at every SIP, the commanded and the
measured velocity (the SIP's, as ARIA's getVel), the odometry and, in a simulator, the
ground truth; then acceleration by differences, Eq. 2.1's accumulated average per
stage, Eq. 2.2's trajectory, and the start-up delay (Ch. 2.6) of the first stage.

``delay`` measures the start-up response delay with and without its mitigation: the
motors are switched off and on through arcosd (``R<id>_MOTOR_ENABLE``) once without
the empty standing command and once with it; after ``--settle`` seconds a velocity
step is commanded, and the latency from the command to the velocity reaching 10 % of
the step is compared with the latency of a step with warm motors (the same step
backwards, which also brings the robot back). The difference is the start-up delay.

Outputs in ``--out``: ``<test>.csv`` (every sample), ``<test>_summary.json`` and
``.txt``, and figures like the thesis's: linear Figs. 2.3/2.4, rotational 2.5/2.6,
mixed 2.7/2.8/2.9, delay 2.10. Exit codes: 0 done, 1 link or I/O error, 2 usage.
"""
from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import sys

import numpy as np

import lcmtypes
from mrobot_common import channels, cliargs, cmdcheck
from mrobot_common.daemon import EXIT_LINK, ConfigError, run_main, setup_logging
from onboard import motion_programs as mp
from onboard.arcos_client import ArcosClient, add_client_args, client_from_args

log = logging.getLogger("motion_test")

TESTS = (*mp.PROGRAM_NAMES, "delay")
ONSET_EPS = {"v": 2.0, "w": 1.0}        # mm/s, deg/s: clearly moving (SIP resolution 1, 0.1)


class Truth:
    """Latest ground-truth pose of one simulated robot (absent on a real robot)."""

    def __init__(self, bus, sim_index: int):
        self.sim_index, self.latest = sim_index, None
        bus.subscribe(channels.channel("SIM_GROUND_TRUTH"), self._on, lcmtypes.sim_ground_truth_t)

    def _on(self, ch, m):
        ids = list(m.robot_id)
        if self.sim_index in ids:
            k = ids.index(self.sim_index)
            self.latest = (m.x_m[k] * 1000.0, m.y_m[k] * 1000.0, m.theta_rad[k],
                           m.v_mps[k] * 1000.0, math.degrees(m.omega_radps[k]))


class Recorder:
    """Rows of samples with poses relative to the first sample (headings unwrapped)."""

    def __init__(self, truth: Truth | None = None):
        self.truth = truth
        self.rows = []
        self._odo0 = self._true0 = None
        self._th = {"odo": (None, 0.0), "true": (None, 0.0)}

    def _unwrap(self, key, th):
        prev, acc = self._th[key]
        acc = acc if prev is None else acc + math.remainder(th - prev, 2 * math.pi)
        self._th[key] = (th, acc)
        return acc

    @staticmethod
    def _rel(origin, x, y):
        c, s = math.cos(origin[2]), math.sin(origin[2])
        dx, dy = x - origin[0], y - origin[1]
        return c * dx + s * dy, -s * dx + c * dy

    def add(self, st, t, **fields) -> dict:
        row = dict(fields, t_s=t, utime=st.utime, v_mmps=st.v_mps * 1000.0,
                   w_degps=math.degrees(st.omega_radps), left_mmps=st.left_wheel_mps * 1000.0,
                   right_mmps=st.right_wheel_mps * 1000.0, odo_x_mm=math.nan,
                   odo_y_mm=math.nan, odo_th_deg=math.nan)
        pose = ArcosClient.pose_mm(st)          # the pose robot_state_t.pose_source names
        if pose is not None:
            if self._odo0 is None:
                self._odo0 = pose
            rx, ry = self._rel(self._odo0, pose[0], pose[1])
            row.update(odo_x_mm=rx, odo_y_mm=ry,
                       odo_th_deg=math.degrees(self._unwrap("odo", pose[2])))
        tr = self.truth.latest if self.truth is not None else None
        if tr is not None:
            if self._true0 is None:
                self._true0 = tr[:3]
            tx, ty = self._rel(self._true0, tr[0], tr[1])
            row.update(true_x_mm=tx, true_y_mm=ty,
                       true_th_deg=math.degrees(self._unwrap("true", tr[2])),
                       true_v_mmps=tr[3], true_w_degps=tr[4])
        self.rows.append(row)
        return row


def _record_until_rest(client, rec, t0_utime, fields, timeout=10.0, quiet_needed=4):
    end = client.clock.monotonic() + timeout
    quiet = 0
    while quiet < quiet_needed and client.clock.monotonic() < end:
        for st in client.take_states():
            rec.add(st, (st.utime - t0_utime) / 1e6, **fields)
            moving = abs(st.v_mps) > 0.0015 or abs(st.omega_radps) > math.radians(0.3)
            quiet = 0 if moving else quiet + 1


def run_program(client: ArcosClient, prog: mp.Program, say=print, truth: Truth | None = None,
                fresh_start: bool = False) -> list[dict]:
    """Run one program; returns the sample rows (commanded and measured)."""
    client.wait_connected()
    client.wait_at_rest()
    if fresh_start:
        say("switching the motors off and on without the standing command")
        client.set_motors(False, False)
        client.set_motors(True, False)
    client.discard_states()
    rec, t0, announced, n = Recorder(truth), None, -1, len(prog.stages)
    done = False
    try:
        while not done:
            for st in client.take_states():
                t0 = st.utime if t0 is None else t0
                t = (st.utime - t0) / 1e6
                k, v, w, a, alpha = prog.setpoint(t)
                if k >= n:
                    done = True
                    break
                client.velocity(v / 1000.0, math.radians(w))
                rec.add(st, t, stage=k, v_cmd_mmps=v, w_cmd_degps=w, a_cmd_mmps2=a,
                        alpha_cmd_degps2=alpha)
                if k != announced:
                    announced = k
                    say(f"  stage {k + 1}/{n} at {t:5.1f} s: {prog.stages[k].label}")
    finally:
        client.stop()
    _record_until_rest(client, rec, t0, dict(stage=n, v_cmd_mmps=0.0, w_cmd_degps=0.0,
                                             a_cmd_mmps2=0.0, alpha_cmd_degps2=0.0))
    return rec.rows


def analyse(rows: list[dict], prog: mp.Program, sip_cycle_s: float) -> dict:
    """Adds the derived columns to ``rows`` and returns the summary."""
    col = lambda k: np.array([r.get(k, np.nan) for r in rows], float)  # noqa: E731
    t, stage = col("t_s"), col("stage").astype(int)
    v, w, vc, wc = col("v_mmps"), col("w_degps"), col("v_cmd_mmps"), col("w_cmd_degps")
    derived = {"a_mmps2": mp.differences(t, v), "alpha_degps2": mp.differences(t, w),
               "a_accum_mmps2": mp.accumulated_average(t, v, stage),
               "alpha_accum_degps2": mp.accumulated_average(t, w, stage)}
    ex, ey, eth = mp.integrate_eq22(t, v, w)
    ix, iy, ith = mp.integrate_eq22(t, vc, wc)
    derived.update(eq22_x_mm=ex, eq22_y_mm=ey, eq22_th_deg=np.degrees(eth),
                   ideal_x_mm=ix, ideal_y_mm=iy, ideal_th_deg=np.degrees(ith))
    for k, arr in derived.items():
        for r, x in zip(rows, arr):
            r[k] = float(x)
    stages = []
    for k, s in enumerate(prog.stages):
        m = stage == k
        if not m.any():
            continue
        last = np.flatnonzero(m)[-1]
        stages.append({
            "stage": k + 1, "label": s.label, "a_cmd_mmps2": s.accel_mmps2,
            "alpha_cmd_degps2": s.alpha_degps2,
            "mean_abs_v_error_mmps": float(np.mean(np.abs(v[m] - vc[m]))),
            "mean_abs_w_error_degps": float(np.mean(np.abs(w[m] - wc[m]))),
            "a_accum_end_mmps2": float(derived["a_accum_mmps2"][last]),
            "alpha_accum_end_degps2": float(derived["alpha_accum_degps2"][last]),
            "a_mean_mmps2": float(np.nanmean(derived["a_mmps2"][m])),
            "alpha_mean_degps2": float(np.nanmean(derived["alpha_degps2"][m]))})
    starts = prog.starts()
    meas = v if prog.axis == "v" else w
    first, rep = prog.stages[0], prog.stages[prog.repeat_of_first]
    direction = lambda s: math.copysign(1.0, (s.v1_mmps - s.v0_mmps) if prog.axis == "v"  # noqa: E731
                                        else (s.w1_degps - s.w0_degps))
    eps = ONSET_EPS[prog.axis]
    on1 = mp.onset(t, meas, starts[0], direction(first), eps, starts[0] + first.duration_s)
    t_rep = starts[prog.repeat_of_first]
    on2 = mp.onset(t, meas, t_rep, direction(rep), eps, t_rep + rep.duration_s)
    delay = {"onset_first_s": None if on1 is None else on1 - starts[0],
             "onset_repeat_s": None if on2 is None else on2 - t_rep,
             "repeat_stage": prog.repeat_of_first + 1, "eps": eps}
    delay["startup_delay_s"] = (None if on1 is None or on2 is None
                                else delay["onset_first_s"] - delay["onset_repeat_s"])
    end = {}
    inprog = np.flatnonzero(stage < len(prog.stages))
    if len(inprog):
        j = inprog[-1]
        odo = (col("odo_x_mm")[j], col("odo_y_mm")[j])
        end = {"odometry_mm": odo, "eq22_mm": (ex[j], ey[j]), "ideal_mm": (ix[j], iy[j]),
               "eq22_vs_odometry_mm": float(math.hypot(ex[j] - odo[0], ey[j] - odo[1])),
               "ideal_vs_odometry_mm": float(math.hypot(ix[j] - odo[0], iy[j] - odo[1]))}
        if "true_x_mm" in rows[j]:
            tru = (rows[j]["true_x_mm"], rows[j]["true_y_mm"])
            end.update(truth_mm=tru, odometry_vs_truth_mm=float(math.hypot(
                odo[0] - tru[0], odo[1] - tru[1])))
    return {"test": prog.name, "duration_s": prog.duration_s, "samples": len(rows),
            "sip_cycle_s": sip_cycle_s, "delay": delay, "stages": stages, "end_point": end}


# ---------------------------------------------------------------------------
# the start-up delay test

def _idle(client, seconds):
    start = None
    while True:
        for st in client.take_states():
            start = st.utime if start is None else start
            if (st.utime - start) / 1e6 >= seconds:
                return


def _step(client, rec, trial, kind, speed_mmps, move_s, timeout_s):
    """Command a velocity step; record until moving for ``move_s`` (or timeout), stop."""
    level = 0.1 * abs(speed_mmps)
    direction = 1.0 if speed_mmps > 0 else -1.0
    fields = dict(trial=trial, step=kind, v_cmd_mmps=speed_mmps, w_cmd_degps=0.0)
    t0 = moving_at = None
    try:
        while True:
            for st in client.take_states():
                t0 = st.utime if t0 is None else t0
                t = (st.utime - t0) / 1e6
                client.velocity(speed_mmps / 1000.0, 0.0)
                rec.add(st, t, **fields)
                if moving_at is None and direction * st.v_mps * 1000.0 >= level:
                    moving_at = t
                if (moving_at is not None and t - moving_at >= move_s) or t >= timeout_s:
                    return t0
    finally:
        client.stop()
        _record_until_rest(client, rec, t0, dict(fields, v_cmd_mmps=0.0))


def run_delay_test(client: ArcosClient, say=print, truth: Truth | None = None,
                   step_mmps: float = 100.0, settle_s: float = 3.0, move_s: float = 1.0,
                   timeout_s: float = 6.0) -> list[dict]:
    client.wait_connected()
    client.wait_at_rest()
    rec = Recorder(truth)
    for trial, standing in (("without", False), ("with", True)):
        say(f"  motors off and on {'with' if standing else 'without'} the standing command, "
            f"{settle_s:g} s settle, then a {step_mmps:g} mm/s step")
        client.set_motors(False, False)
        client.set_motors(True, standing)
        _idle(client, settle_s)
        _step(client, rec, trial, "fresh", step_mmps, move_s, timeout_s)
        _step(client, rec, trial, "warm", -step_mmps, move_s, timeout_s)
    return rec.rows


def analyse_delay(rows, step_mmps: float, sip_cycle_s: float) -> dict:
    out = {"test": "delay", "step_mmps": step_mmps, "level_mmps": 0.1 * step_mmps,
           "sip_cycle_s": sip_cycle_s, "latency_s": {}}
    for trial in ("without", "with"):
        for kind, direction in (("fresh", 1.0), ("warm", -1.0)):
            sel = [r for r in rows if r["trial"] == trial and r["step"] == kind]
            t = [r["t_s"] for r in sel]
            v = [r["v_mmps"] for r in sel]
            out["latency_s"][f"{trial}_{kind}"] = mp.crossing(t, v, 0.1 * step_mmps, 0.0, direction)
    lat = out["latency_s"]
    warm = [x for x in (lat["without_warm"], lat["with_warm"]) if x is not None]
    base = float(np.mean(warm)) if warm else None
    out["warm_latency_s"] = base
    for trial in ("without", "with"):
        f = lat[f"{trial}_fresh"]
        out[f"startup_delay_{trial}_standing_command_s"] = (
            None if f is None or base is None else f - base)
    return out


# ---------------------------------------------------------------------------
# outputs

def write_csv(path, rows):
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def summary_text(s: dict) -> str:
    if s["test"] == "delay":
        lat = s["latency_s"]
        fmt = lambda x: "none" if x is None else f"{round(x, 3) + 0.0:.3f} s"  # noqa: E731
        return "\n".join([
            f"start-up delay test: {s['step_mmps']:g} mm/s steps, latency to "
            f"{s['level_mmps']:g} mm/s (SIP cycle {s['sip_cycle_s']:g} s)",
            f"  without standing command: fresh {fmt(lat['without_fresh'])}, warm "
            f"{fmt(lat['without_warm'])}",
            f"  with standing command:    fresh {fmt(lat['with_fresh'])}, warm {fmt(lat['with_warm'])}",
            f"  start-up delay without the standing command: "
            f"{fmt(s['startup_delay_without_standing_command_s'])}",
            f"  start-up delay with the standing command:    "
            f"{fmt(s['startup_delay_with_standing_command_s'])}"])
    d = s["delay"]
    fmt = lambda x: "none" if x is None else f"{round(x, 2) + 0.0:.2f} s"  # noqa: E731
    lines = [f"{s['test']} test: {s['samples']} samples over {s['duration_s']:g} s",
             f"  start-up delay {fmt(d['startup_delay_s'])} (onset of motion: first stage "
             f"{fmt(d['onset_first_s'])}, stage {d['repeat_stage']} {fmt(d['onset_repeat_s'])})",
             "  stage  commanded        mean |v err|  mean |w err|  Eq. 2.1 at end"]
    for st in s["stages"]:
        lines.append(f"  {st['stage']:>5}  {st['label']:<16} {st['mean_abs_v_error_mmps']:7.2f} mm/s"
                     f"  {st['mean_abs_w_error_degps']:6.2f} deg/s  a {st['a_accum_end_mmps2']:+6.2f}"
                     f" (cmd {st['a_cmd_mmps2']:+.1f}) mm/s2, alpha "
                     f"{st['alpha_accum_end_degps2']:+6.2f} (cmd {st['alpha_cmd_degps2']:+.1f}) deg/s2")
    e = s.get("end_point") or {}
    if e:
        lines.append(f"  end point: odometry ({e['odometry_mm'][0]:.1f}, {e['odometry_mm'][1]:.1f}) mm,"
                     f" Eq. 2.2 differs by {e['eq22_vs_odometry_mm']:.1f} mm, commanded by "
                     f"{e['ideal_vs_odometry_mm']:.1f} mm"
                     + (f", odometry vs truth {e['odometry_vs_truth_mm']:.1f} mm"
                        if "odometry_vs_truth_mm" in e else ""))
    return "\n".join(lines)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def write_outputs(out_dir, name, rows, summary) -> list[str]:
    from onboard import motion_plots
    os.makedirs(out_dir, exist_ok=True)
    files = [os.path.join(out_dir, f"{name}.csv")]
    write_csv(files[0], rows)
    with open(os.path.join(out_dir, f"{name}_summary.json"), "w") as fh:
        json.dump(_jsonable(summary), fh, indent=2)
    text = summary_text(summary)
    with open(os.path.join(out_dir, f"{name}_summary.txt"), "w") as fh:
        fh.write(text + "\n")
    files += [os.path.join(out_dir, f"{name}_summary.json"),
              os.path.join(out_dir, f"{name}_summary.txt")]
    files += motion_plots.figures(out_dir, name, rows, summary)
    return files


# ---------------------------------------------------------------------------
# command line

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m onboard.motion_test",
        description="Motion tests of thesis Ch. 2.3-2.6 through onboard.arcosd: linear, "
                    "rotational and mixed velocity programs, and the start-up delay test.",
        epilog="outputs: TEST.csv, TEST_summary.json/.txt and PNG figures in --out. exit codes: "
               "0 done, 1 link or I/O error or a command refused (a field not finite or out of range), "
               "2 usage or configuration error. See docs/motion_tests.md.")
    p.add_argument("test", choices=TESTS, help="which test")
    p.add_argument("--robot-id", type=cliargs.int_range(0, channels.MAX_ROBOT_ID), required=True,
                   help="robot id (arcosd's channels R<id>_...)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--stage-seconds", type=cliargs.float_range(0.5, 60.0), default=4.0,
                   metavar="S", help="duration of one program stage (default %(default)s, the "
                   "thesis's; the velocities stay, the accelerations scale)")
    p.add_argument("--fresh-start", action="store_true",
                   help="programs: switch the motors off and on without the standing command "
                        "first, so the program starts with the start-up delay (as the thesis's)")
    p.add_argument("--sim-index", type=cliargs.nonneg_int, default=None, metavar="N",
                   help="record SIM_GROUND_TRUTH of this simulated robot (default: the robot id)")
    g = p.add_argument_group("delay test")
    g.add_argument("--step-speed", type=cliargs.float_range(0.01, 1.0), default=0.1,
                   metavar="M/S", help="velocity step (default %(default)s)")
    g.add_argument("--settle", type=cliargs.float_range(0.0, 30.0), default=3.0, metavar="S",
                   help="wait after enabling the motors before the step (default %(default)s; "
                        "must exceed the delay for the standing command to hide it)")
    g.add_argument("--move-seconds", type=cliargs.float_range(0.2, 10.0), default=1.0,
                   metavar="S", help="keep the step this long after motion starts (default "
                   "%(default)s)")
    g.add_argument("--step-timeout", type=cliargs.float_range(1.0, 60.0), default=6.0,
                   metavar="S", help="give up waiting for motion after S (default %(default)s)")
    add_client_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def run_test(client, args_test, out_dir, say=print, truth=None, stage_s=4.0, fresh_start=False,
             step_mmps=100.0, settle_s=3.0, move_s=1.0, step_timeout_s=6.0):
    """Run one test and write its outputs; returns (summary, files)."""
    client.wait_connected()
    sip = (client.config.sip_cycle_ms or 100) / 1000.0
    if args_test == "delay":
        rows = run_delay_test(client, say, truth, step_mmps, settle_s, move_s, step_timeout_s)
        summary = analyse_delay(rows, step_mmps, sip)
    else:
        prog = mp.program(args_test, stage_s)
        say(f"{prog.name} test: {len(prog.stages)} stages, {prog.duration_s:g} s")
        rows = run_program(client, prog, say, truth, fresh_start)
        summary = analyse(rows, prog, sip)
    files = write_outputs(out_dir, args_test, rows, summary)
    return summary, files


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        setup_logging(args.verbose, "motion_test")
        try:
            os.makedirs(args.out, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"--out {args.out}: {e.strerror or e}") from None
        client = client_from_args(args, "onboard.motion_test")
        truth = Truth(client.bus, args.robot_id if args.sim_index is None else args.sim_index)
        try:
            summary, files = run_test(client, args.test, args.out, truth=truth,
                                      stage_s=args.stage_seconds, fresh_start=args.fresh_start,
                                      step_mmps=args.step_speed * 1000.0, settle_s=args.settle,
                                      move_s=args.move_seconds, step_timeout_s=args.step_timeout)
        except KeyboardInterrupt:
            client.stop()
            print("interrupted: robot stopped, nothing written", file=sys.stderr)
            return 130
        except cmdcheck.CommandRefused as e:      # e.g. a --step-speed no robot can drive
            print(f"error: {e}; robot stopped, nothing written", file=sys.stderr)
            return EXIT_LINK
        print(summary_text(summary))
        for f in files:
            print(f"wrote {f}")
        return 0

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())

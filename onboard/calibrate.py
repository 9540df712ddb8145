"""Odometry calibration of one robot (thesis Ch. 2.2) through ``onboard.arcosd``.

The procedure, repeated until one whole iteration needs no correction and every
error is under the thesis's achieved accuracy (under 1 cm per 3 m straight, under
0.9 deg per 180 deg)::

    run 1  straight  --distance forward   -> DriftFactor (which side it drifts to)
    run 2  turn      +--angle (CCW)       -> rotation error, measured
    run 3  straight  --distance back      -> TicksMM (true distance vs the odometry's)
    run 4  turn      -- angle (CW)        -> RevCount (from runs 2 and 4)

so DriftFactor comes first, then TicksMM, then RevCount, and the robot ends where it
started. Each correction is computed from the measurement (onboard/calib_math.py,
docs/calibration.md), written with TICKSMM/DRIFTFACTOR/REVCOUNT over
``R<id>_CALIB_WRITE`` and confirmed from the CONFIGpac (``R<id>_FW_CONFIG``) before
the next run. A correction is written only when its error exceeds ``--margin`` of
the bound. TicksMM is also kept as a fraction for arcosd's encoder odometry (the
firmware takes only the nearest integer), saved as ``odometry_ticks_mm``. The result
is saved per robot (onboard/calibration_store.py); ``onboard.arcosd`` re-applies it on
every connect.

    python -m onboard.calibrate --robot-id 1 --reference operator
    python -m onboard.calibrate --robot-id 0 --reference truth          # simulator
    python -m onboard.calibrate --robot-id 2 --reference camera --rig rig.json

Exit codes: 0 calibrated within the bounds and saved, 1 link or I/O error (arcosd
silent, LCM), 2 usage or configuration error, 3 finished outside the bounds (best
values saved, marked within_bounds = false), 4 aborted (operator quit or Ctrl-C:
the starting working values are written back, nothing saved).
"""
from __future__ import annotations

import argparse
import datetime as dt
import logging
import math
import sys
from dataclasses import dataclass, field

import lcmtypes
from mrobot_common import channels, cliargs, cmdcheck
from mrobot_common.daemon import EXIT_LINK, Clock, ConfigError, LinkError, run_main, setup_logging
from onboard import calib_math as cm
from onboard import calibration_store as store
from onboard.arcos_client import ArcosClient, RunAborted, add_client_args, client_from_args
from onboard.calib_reference import (REDO, STRAIGHT, TURN, CameraReference, OperatorQuit,
                                     OperatorReference, TruthReference)

log = logging.getLogger("calibrate")

EXIT_OUTSIDE_BOUNDS = 3
EXIT_ABORTED = 4
NAMES = {"ticks_mm": "TicksMM", "drift_factor": "DriftFactor", "rev_count": "RevCount"}


@dataclass
class Options:
    distance_mm: float = 1000.0
    speed_mmps: float = 250.0
    angle_deg: float = 180.0
    turn_speed_degps: float = 30.0
    max_iterations: int = 5
    linear_bound_mm: float = cm.LINEAR_BOUND_MM_PER_3M
    rotation_bound_deg: float = cm.ROTATION_BOUND_DEG_PER_180
    margin: float = 0.5
    rest_timeout_s: float = 10.0
    reconnect_timeout_s: float = 30.0
    max_retries: int = 3


@dataclass
class Result:
    values: dict
    start_values: dict
    within_bounds: bool
    iterations: int
    residual: dict
    runs: list = field(default_factory=list)
    reason: str = ""
    odometry_ticks_mm: float | None = None   # fractional TicksMM for arcosd's odometry


class Calibrator:
    def __init__(self, client: ArcosClient, reference, opts: Options | None = None, say=None):
        self.client = client
        self.ref = reference
        self.o = opts or Options()
        self.say = say or (lambda text: print(text, flush=True))
        self.values: dict = {}
        self.start_values: dict = {}
        self.runs: list = []
        self.limit = ""
        # the fractional TicksMM for arcosd's encoder odometry (None: the pose is the
        # firmware's, which only the integer reaches)
        self.fraction: float | None = None

    # -- one run ---------------------------------------------------------------
    def _limits(self):
        c = self.client.config
        a = 0.5 * (c.trans_decel_mmps2 or 300)
        alpha = math.radians(0.5 * (c.rot_decel_degps2 or 100))
        return a, alpha

    def _measure(self, kind: str, label: str, sign: float = 1.0):
        """Drive one run and return (odometry Delta, true Delta). Repeats the run when the
        reference asks (``r``) or the measurement is unusable, and after a lost link."""
        o = self.o
        failures = 0
        while True:
            try:
                self._ensure_values()
                rest = self.client.wait_at_rest(o.rest_timeout_s)
                token = self.ref.start(kind, label, rest.utime)
                self.client.discard_states()
                start = self.client.wait_at_rest(o.rest_timeout_s)
                a, alpha = self._limits()
                if kind == STRAIGHT:
                    self.client.drive_straight(o.distance_mm, o.speed_mmps, a)
                else:
                    self.client.turn(sign * math.radians(o.angle_deg),
                                     math.radians(o.turn_speed_degps), alpha)
                end = self.client.wait_at_rest(o.rest_timeout_s)
                true = self._reference_delta(kind, token, start, end)
            except (RunAborted, LinkError) as e:
                failures += 1
                if failures > o.max_retries:
                    raise LinkError(f"{label}: {e}") from None
                self.say(f"  {label}: {e}; waiting for the robot and repeating the run")
                self._reconnect()
                continue
            if true is None:
                self.say(f"  {label}: redo")
                continue
            odo, true = true
            try:                      # the formulas must be able to use it
                if kind == STRAIGHT:
                    cm.drift_factor_exact(0, odo, true, 330.0)
                    cm.straight_errors(odo, true)
                else:
                    cm.rev_count_exact(1, odo.th_rad, true.th_rad)
            except ValueError as e:
                self.say(f"  {label}: unusable measurement ({e}); repeating the run")
                continue
            return odo, true

    def _reference_delta(self, kind, token, start, end):
        """(odometry Delta, reference Delta) of a run, or None for a redo."""
        odo = cm.relative(self.client._pose_or_abort(start), self.client._pose_or_abort(end))
        if kind == TURN:              # a half turn is ambiguous modulo 2 pi: take the turn itself
            odo = cm.Delta(odo.x_mm, odo.y_mm, self.client.turned_rad)
        true = self.ref.finish(kind, token, odo, end.utime)
        if true == REDO:
            return None
        if kind == TURN:              # the reference's heading change, taken nearest the odometry's
            true = cm.Delta(true.x_mm, true.y_mm, odo.th_rad + math.remainder(
                true.th_rad - odo.th_rad, 2 * math.pi))
        return odo, true

    def _reconnect(self):
        self.client.stop()
        self.client.state = None
        self.client.wait_for(lambda: self.client.state is not None, self.o.reconnect_timeout_s,
                             f"{self.client.ch['STATE']} after the run failed")

    def _odometry_ticks_mm(self) -> float:
        """The TicksMM arcosd's odometry integrates with now (R<id>_ODO_CALIB; an arcosd
        that does not publish it uses the firmware's integer)."""
        oc = self.client.odo_calib
        if oc is not None and oc.ticks_mm > 0:
            return float(oc.ticks_mm)
        return float(self.values["ticks_mm"])

    def _in_fraction(self, odo: cm.Delta) -> cm.Delta:
        """A straight run's odometry as it reads with the fractional TicksMM: its
        distances scale as 1/TicksMM, its heading does not involve TicksMM."""
        if self.fraction is None:
            return odo
        k = self._odometry_ticks_mm() / self.fraction
        return cm.Delta(odo.x_mm * k, odo.y_mm * k, odo.th_rad)

    def _ensure_values(self):
        """After a reconnect arcosd re-applies the saved calibration: put the trial values back."""
        if self.client.calibration_values() != self.values:
            self.client.write_calibration(self.values)

    def _write(self, name: str, value: int, why: str) -> str:
        old = self.values[name]
        self.values[name] = value
        self.client.write_calibration({name: value})
        text = f"{NAMES[name]} {old} -> {value}"
        self.say(f"    write {text} ({why}); read back from CONFIGpac")
        return text

    def _record(self, values, it, n, kind, purpose, odo, true, errors, written):
        """One run for the saved file: the values it ran with, both displacements, errors."""
        self.runs.append({
            "iteration": it, "run": n, "kind": kind, "purpose": purpose, **values,
            "odo_x_mm": odo.x_mm, "odo_y_mm": odo.y_mm, "odo_th_deg": math.degrees(odo.heading()),
            "true_x_mm": true.x_mm, "true_y_mm": true.y_mm,
            "true_th_deg": None if true.th_rad is None else math.degrees(true.th_rad),
            **errors, "written": written})

    # -- the procedure ------------------------------------------------------------
    def straight(self, it, n, purpose):
        label = f"iteration {it}, run {n}: straight {self.o.distance_mm:.0f} mm ({purpose})"
        self.say(label)
        values_before = dict(self.values)
        odo, true = self._measure(STRAIGHT, label)
        odo = self._in_fraction(odo)
        e = cm.straight_errors(odo, true)
        self.say(f"    odometry {odo.path_mm():.1f} mm, true {true.path_mm():.1f} mm; per 3 m: "
                 f"distance {e.distance_mm_per_3m:+.1f} mm, drift {e.drift_mm_per_3m:+.1f} mm, "
                 f"linear {e.linear_mm_per_3m:.1f} mm (bound {self.o.linear_bound_mm:g})")
        written = ""
        tol = self.o.margin * self.o.linear_bound_mm
        v = values_before
        if purpose == "DriftFactor" and abs(e.drift_mm_per_3m) > tol:
            track = cm.track_mm(self.fraction or v["ticks_mm"], v["rev_count"])
            new = cm.to_int("drift_factor", cm.drift_factor_exact(v["drift_factor"], odo, true, track))
            if new != v["drift_factor"]:
                side = "right" if e.drift_mm_per_3m < 0 else "left"
                written = self._write("drift_factor", new, f"drifts {side}")
        elif purpose == "TicksMM" and abs(e.distance_mm_per_3m) > tol:
            exact = cm.ticks_mm_exact(self.fraction or v["ticks_mm"], odo, true)
            new = cm.to_int("ticks_mm", exact)
            how = "falls short" if e.distance_mm_per_3m < 0 else "goes too far"
            if new != v["ticks_mm"]:
                written = self._write("ticks_mm", new, how)
            if self.fraction is not None:
                text = f"odometry TicksMM {self.fraction:.3f} -> {exact:.3f}"
                self.fraction = exact
                self.say(f"    {text} (arcosd's odometry; the firmware keeps the integer {new})")
                written = f"{written}; {text}" if written else text
            elif new == v["ticks_mm"] and abs(e.distance_mm_per_3m) >= self.o.linear_bound_mm:
                self.limit = (f"TicksMM resolution: {new} is the nearest integer to {exact:.2f}, "
                              f"which leaves {cm.ticks_mm_floor(exact):.1f} mm per 3 m")
                self.say(f"    {self.limit}")
        self._record(values_before, it, n, STRAIGHT, purpose, odo, true, e.as_dict(), written)
        return e, written

    def turn(self, it, n, sign):
        label = (f"iteration {it}, run {n}: turn {sign * self.o.angle_deg:+.0f} deg "
                 f"({'CCW' if sign > 0 else 'CW'})")
        self.say(label)
        values_before = dict(self.values)
        odo, true = self._measure(TURN, label, sign)
        err = cm.rotation_error_deg_per_180(odo.th_rad, true.th_rad)
        self.say(f"    odometry {math.degrees(odo.th_rad):+.2f} deg, true "
                 f"{math.degrees(true.th_rad):+.2f} deg; error {err:+.3f} deg per 180 deg "
                 f"(bound {self.o.rotation_bound_deg:g})")
        exact = cm.rev_count_exact(values_before["rev_count"], odo.th_rad, true.th_rad)
        self._record(values_before, it, n, TURN, "RevCount", odo, true,
                     {"rotation_deg_per_180": err}, "")
        return err, exact

    def run(self) -> Result:
        o = self.o
        self.client.wait_connected()
        self.values = self.client.calibration_values()
        if not (self.values["ticks_mm"] and self.values["rev_count"]):
            raise ConfigError(f"robot {self.client.robot_id}: the controller reports no calibration "
                              f"(TicksMM {self.values['ticks_mm']}, RevCount "
                              f"{self.values['rev_count']}; MobileSim and AMRISim do so): nothing "
                              f"to calibrate")
        self.start_values = dict(self.values)
        RS = lcmtypes.robot_state_t
        self.client.wait(lambda: self.client.odo_calib is not None
                         and self.client.state.pose_source != RS.POSE_NONE, 3.0)
        encoder = self.client.state.pose_source == RS.POSE_ENCODER
        self.fraction = self._odometry_ticks_mm() if encoder else None
        self.say(f"robot {self.client.robot_id}: TicksMM {self.values['ticks_mm']}, DriftFactor "
                 f"{self.values['drift_factor']}, RevCount {self.values['rev_count']} "
                 f"(reference: {self.ref.name}); " + (
                     f"arcosd's odometry TicksMM {self.fraction:.3f}" if encoder else
                     "the pose is the firmware's: TicksMM in whole ticks only"))
        within, reason, it, residual = False, "", 0, {}
        for it in range(1, o.max_iterations + 1):
            e1, w1 = self.straight(it, 1, "DriftFactor")
            r2, x2 = self.turn(it, 2, +1.0)
            e3, w3 = self.straight(it, 3, "TicksMM")
            r4, x4 = self.turn(it, 4, -1.0)
            w4 = ""
            if max(abs(r2), abs(r4)) > o.margin * o.rotation_bound_deg:
                new = cm.to_int("rev_count", (x2 + x4) / 2.0)
                if new != self.values["rev_count"]:
                    w4 = self._write("rev_count", new, "turns short"
                                     if new > self.values["rev_count"] else "turns too far")
                    self.runs[-1]["written"] = w4
            residual = {
                "linear_mm_per_3m": max(e1.linear_mm_per_3m, e3.linear_mm_per_3m),
                "distance_mm_per_3m": max(e1.distance_mm_per_3m, e3.distance_mm_per_3m, key=abs),
                "drift_mm_per_3m": max(e1.drift_mm_per_3m, e3.drift_mm_per_3m, key=abs),
                "rotation_deg_per_180": max(r2, r4, key=abs)}
            ok = (residual["linear_mm_per_3m"] < o.linear_bound_mm
                  and abs(residual["rotation_deg_per_180"]) < o.rotation_bound_deg)
            if not (w1 or w3 or w4):
                within = ok
                reason = ("within the bounds" if ok else self.limit or
                          "no correction changes an integer value any more, but the errors exceed "
                          "the bounds (measurement noise?)")
                break
        else:
            reason = f"corrections still needed after {o.max_iterations} iterations"
        self.say(f"{'calibrated' if within else 'NOT within the bounds'} after {it} iteration(s): "
                 f"{reason}")
        return Result(dict(self.values), self.start_values, within, it, residual, self.runs, reason,
                      self.fraction)

    def restore(self):
        """Write the starting working values back (after an abort)."""
        if self.start_values and self.values != self.start_values:
            try:
                self.client.write_calibration(self.start_values)
                self.values = dict(self.start_values)
                self.say("starting working values written back")
            except LinkError as e:
                self.say(f"could not write the starting values back: {e}")


def take_fraction(client: ArcosClient, fraction: float, timeout: float = 3.0) -> str:
    """Ask arcosd for a CONFIGpac read-back, at which it re-reads the saved file and
    takes its fractional TicksMM; say whether it did."""
    def taken():
        oc = client.odo_calib
        return (oc is not None and abs(oc.ticks_mm - fraction) < 1e-6
                and oc.ticks_mm_source == lcmtypes.odometry_calibration_t.SOURCE_SAVED_FRACTION)
    client.request_config()
    if client.wait(taken, timeout):
        return f"arcosd's odometry now uses TicksMM {fraction:.3f}"
    return ("arcosd's odometry did not take the saved TicksMM fraction yet (does it read "
            "another --calib-dir?); it takes it at its next connect")


def saved_record(client: ArcosClient, ref_name: str, result: Result, clock: Clock) -> store.SavedCalibration:
    c = client.config
    when = dt.datetime.fromtimestamp(clock.time(), dt.timezone.utc).replace(microsecond=0)
    return store.SavedCalibration(
        robot_id=client.robot_id, reference=ref_name, saved_at=when,
        within_bounds=result.within_bounds, iterations=result.iterations,
        name=c.robot_name or "", subclass=c.robot_subclass or "", serial=c.serial_number or "",
        residual=result.residual, start=result.start_values, runs=result.runs,
        odometry_ticks_mm=result.odometry_ticks_mm, **result.values)


# ---------------------------------------------------------------------------
# command line

def build_parser() -> argparse.ArgumentParser:
    d = Options()
    p = argparse.ArgumentParser(
        prog="python -m onboard.calibrate",
        description="Calibrate a robot's odometry (DriftFactor, TicksMM, RevCount; thesis Ch. 2.2) "
                    "through onboard.arcosd, and save the result for arcosd to re-apply on "
                    "every connect.",
        epilog="exit codes: 0 within the bounds and saved, 1 link or I/O error or a command "
               "refused (a field not finite or out of range), 2 usage or configuration error, 3 outside the bounds (best values saved), 4 aborted "
               "(starting values written back, nothing saved). See docs/calibration.md.")
    p.add_argument("--robot-id", type=cliargs.int_range(0, channels.MAX_ROBOT_ID), required=True,
                   help="robot id (arcosd's channels R<id>_...)")
    p.add_argument("--reference", choices=("operator", "truth", "camera"), required=True,
                   help="where the true motion comes from: the operator's tape measure, the "
                        "simulator's SIM_GROUND_TRUTH, or the localiser's camera fixes")
    p.add_argument("--calib-dir", default=None, metavar="DIR",
                   help="where to save robot<ID>.toml (default $MROBOT_CALIB_DIR, else "
                        "~/.local/state/mrobot/calibration; give arcosd the same)")
    p.add_argument("--no-save", action="store_true", help="calibrate but do not save")
    g = p.add_argument_group("runs")
    g.add_argument("--distance", type=cliargs.float_range(0.1, 20.0), default=d.distance_mm / 1000,
                   metavar="M", help="straight run length (default %(default)s m, as the thesis)")
    g.add_argument("--speed", type=cliargs.float_range(0.01, 1.5), default=d.speed_mmps / 1000,
                   metavar="M/S", help="straight run speed (default %(default)s)")
    g.add_argument("--angle", type=cliargs.float_range(30.0, 720.0), default=d.angle_deg,
                   metavar="DEG", help="turn angle (default %(default)s)")
    g.add_argument("--turn-speed", type=cliargs.float_range(1.0, 200.0),
                   default=d.turn_speed_degps, metavar="DEG/S",
                   help="turn rate (default %(default)s)")
    g.add_argument("--max-iterations", type=cliargs.int_range(1, 50), default=d.max_iterations,
                   metavar="N", help="give up after N iterations (default %(default)s)")
    g.add_argument("--linear-bound", type=cliargs.positive_float, default=d.linear_bound_mm,
                   metavar="MM", help="end-point error bound per 3 m straight "
                   "(default %(default)s, thesis Ch. 2.2)")
    g.add_argument("--rotation-bound", type=cliargs.positive_float, default=d.rotation_bound_deg,
                   metavar="DEG", help="rotation error bound per 180 deg (default %(default)s)")
    g.add_argument("--margin", type=cliargs.float_range(0.05, 1.0), default=d.margin,
                   metavar="F", help="correct a value when its error exceeds F x the bound "
                   "(default %(default)s)")
    g = p.add_argument_group("references")
    g.add_argument("--sim-index", type=cliargs.nonneg_int, default=None, metavar="N",
                   help="truth: the robot's index in SIM_GROUND_TRUTH (default: the robot id)")
    g.add_argument("--rig", default=None, metavar="FILE.json",
                   help="camera: the localiser's rig file (camera mount, board placement)")
    g.add_argument("--camera-source", choices=("pose", "fused"), default="pose",
                   help="camera: R<id>_CAMERA_POSE through the rig (default) or R<id>_FUSED_POSE")
    g.add_argument("--fixes", type=cliargs.int_range(1, 1000), default=10, metavar="N",
                   help="camera: fixes averaged at rest (default %(default)s)")
    add_client_args(p)
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def options_from_args(args) -> Options:
    return Options(distance_mm=args.distance * 1000.0, speed_mmps=args.speed * 1000.0,
                   angle_deg=args.angle, turn_speed_degps=args.turn_speed,
                   max_iterations=args.max_iterations, linear_bound_mm=args.linear_bound,
                   rotation_bound_deg=args.rotation_bound, margin=args.margin)


def make_reference(args, client):
    if args.reference == "truth":
        return TruthReference(client, args.robot_id if args.sim_index is None else args.sim_index)
    if args.reference == "camera":
        rig = None
        if args.rig:
            from mrobot_common.camera_rig import load_rig
            try:
                rig = load_rig(args.rig)
            except (OSError, ValueError) as e:
                raise ConfigError(f"--rig: {e}") from None
        return CameraReference(client, rig, args.camera_source, args.fixes)
    return OperatorReference()


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        setup_logging(args.verbose, "calibrate")
        opts = options_from_args(args)
        calib_dir = args.calib_dir or store.default_dir()
        client = client_from_args(args, "onboard.calibrate")
        ref = make_reference(args, client)
        cal = Calibrator(client, ref, opts)
        try:
            result = cal.run()
        except (OperatorQuit, KeyboardInterrupt) as e:
            client.stop()
            print(f"aborted: {e or 'interrupted'}", file=sys.stderr)
            cal.restore()
            return EXIT_ABORTED
        except cmdcheck.CommandRefused as e:      # a computed value no robot can take
            client.stop()
            print(f"error: {e}; robot stopped, nothing saved", file=sys.stderr)
            return EXIT_LINK
        if not args.no_save:
            path = store.save(calib_dir, saved_record(client, ref.name, result, client.clock))
            frac = result.odometry_ticks_mm
            print(f"saved {path}: TicksMM {result.values['ticks_mm']}"
                  + (f" (odometry {frac:.3f})" if frac is not None else "") +
                  f", DriftFactor {result.values['drift_factor']}, RevCount "
                  f"{result.values['rev_count']}; residual per 3 m "
                  f"{result.residual['linear_mm_per_3m']:.1f} mm, per 180 deg "
                  f"{abs(result.residual['rotation_deg_per_180']):.2f} deg", flush=True)
            if frac is not None:
                print(take_fraction(client, frac), flush=True)
        return 0 if result.within_bounds else EXIT_OUTSIDE_BOUNDS

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())

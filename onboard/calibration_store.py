"""Saved odometry calibration per robot: the file ``onboard.calibrate`` writes and
``onboard.arcosd`` re-applies on every connect.

ARCOS keeps TicksMM, DriftFactor and RevCount in FLASH; the client commands
TICKSMM (93), DRIFTFACTOR (89) and REVCOUNT (88) change only the *working* values,
which revert when the session closes. So the result of a calibration lives here,
one TOML file per robot id, ``<dir>/robot<ID>.toml``::

    [robot]
    id = 3
    name = "robot0"          # from the CONFIGpac, informational
    subclass = "p3dx-sh"     # checked on apply when both sides name one
    serial = "SIM"           # checked on apply when both sides name one

    [calibration]
    saved_at = 2025-03-01T10:00:00Z
    reference = "truth"      # operator | truth | camera
    within_bounds = true
    iterations = 2
    ticks_mm = 132
    drift_factor = -82
    rev_count = 16901
    odometry_ticks_mm = 131.62   # optional: the fraction arcosd's odometry uses while
                                 # the firmware works with ticks_mm (its nearest integer)

    [residual]               # errors measured in the last iteration
    linear_mm_per_3m = 2.1
    distance_mm_per_3m = 1.9
    drift_mm_per_3m = 0.8
    rotation_deg_per_180 = 0.05

    [start]                  # working values before the calibration
    ticks_mm = 128
    drift_factor = 0
    rev_count = 16570

    [[run]]                  # every measured run, in order
    ...

The directory is ``--calib-dir`` of both tools, else ``$MROBOT_CALIB_DIR``, else
``~/.local/state/mrobot/calibration``. Files are written atomically (temporary
file, fsync, rename; the previous file is kept as ``robot<ID>.toml.prev``), so a
crash never leaves a half-written calibration. A malformed file is reported as
``file:line: field: problem`` and never applied.

The firmware takes only an integer TicksMM, whose step (1/128 of the distance on a
P3-DX) can leave 11.7 mm per 3 m. arcosd integrates its own odometry from the encoder
ticks, so it uses ``odometry_ticks_mm`` instead while the controller's working TicksMM is
the file's ``ticks_mm`` (:meth:`Reapplier.odometry_ticks_mm`, re-read when the file
changes, so a calibration just saved applies at the next CONFIGpac).
"""
from __future__ import annotations

import datetime as _dt
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import lcmtypes
from mrobot_common import tomlfile
from onboard.drivers import arcos_commands as cmds

log = logging.getLogger(__name__)

ENV_DIR = "MROBOT_CALIB_DIR"
REFERENCES = ("operator", "truth", "camera")
#: firmware ranges accepted for each value (the ranges arcosd accepts on R<id>_CALIB_WRITE)
RANGES = {"ticks_mm": (1, 32767), "drift_factor": (-32768, 32767), "rev_count": (1, 32767)}
VALUE_NAMES = ("ticks_mm", "drift_factor", "rev_count")
#: how far the odometry's fractional TicksMM may lie from the firmware's integer
MAX_FRACTION_OFFSET = 0.5
RESIDUAL_KEYS = ("linear_mm_per_3m", "distance_mm_per_3m", "drift_mm_per_3m",
                 "rotation_deg_per_180")

CS = lcmtypes.calibration_status_t


class CalibrationFileError(ValueError):
    """A calibration file that cannot be used; the message is ``file:line: field: problem``."""


def default_dir(env: dict | None = None) -> Path:
    env = os.environ if env is None else env
    if env.get(ENV_DIR):
        return Path(env[ENV_DIR])
    return Path.home() / ".local" / "state" / "mrobot" / "calibration"


def path_for(calib_dir, robot_id: int) -> Path:
    return Path(calib_dir) / f"robot{int(robot_id)}.toml"


@dataclass
class SavedCalibration:
    robot_id: int
    ticks_mm: int
    drift_factor: int
    rev_count: int
    reference: str
    saved_at: _dt.datetime
    within_bounds: bool = False
    iterations: int = 0
    name: str = ""
    subclass: str = ""
    serial: str = ""
    residual: dict = field(default_factory=dict)
    start: dict = field(default_factory=dict)
    runs: list = field(default_factory=list)
    path: str = ""
    odometry_ticks_mm: float | None = None   # fractional TicksMM for arcosd's odometry

    @property
    def values(self) -> dict:
        return {k: getattr(self, k) for k in VALUE_NAMES}


# ---------------------------------------------------------------------------
# reading

def load(path, robot_id: int | None = None) -> SavedCalibration:
    """Read and validate a calibration file; raise :class:`CalibrationFileError`."""
    path = Path(path)
    text, data = tomlfile.load(path, CalibrationFileError, "calibration file")

    def bad(section, key, problem):
        where = f"{section}.{key}" if key else section
        line = (tomlfile.key_line(text, section, key) if key else None) \
            or tomlfile.key_line(text, section) or 1
        return CalibrationFileError(f"{path}:{line}: {where}: {problem}")

    for section in ("robot", "calibration"):
        if not isinstance(data.get(section), dict):
            raise bad(section, None, "missing section")
    rob, cal = data["robot"], data["calibration"]

    def integer(section, table, key, lo, hi):
        v = table.get(key)
        if v is None:
            raise bad(section, key, "missing")
        if isinstance(v, bool) or not isinstance(v, int):
            raise bad(section, key, f"must be an integer, got {v!r}")
        if not lo <= v <= hi:
            raise bad(section, key, f"{v} is outside {lo}..{hi}")
        return v

    rid = integer("robot", rob, "id", 0, 999_999)
    if robot_id is not None and rid != robot_id:
        raise bad("robot", "id", f"file is for robot {rid}, not robot {robot_id}")
    values = {k: integer("calibration", cal, k, *RANGES[k]) for k in VALUE_NAMES}
    fraction = cal.get("odometry_ticks_mm")
    if fraction is not None:
        if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) \
                or not math.isfinite(fraction):
            raise bad("calibration", "odometry_ticks_mm",
                      f"must be a finite number, got {fraction!r}")
        if abs(fraction - values["ticks_mm"]) > MAX_FRACTION_OFFSET:
            raise bad("calibration", "odometry_ticks_mm",
                      f"{fraction} is not within {MAX_FRACTION_OFFSET} of ticks_mm "
                      f"{values['ticks_mm']} (its nearest integer)")
        fraction = float(fraction)
    ref = cal.get("reference")
    if ref not in REFERENCES:
        raise bad("calibration", "reference", f"must be one of {', '.join(REFERENCES)}, got {ref!r}")
    when = cal.get("saved_at")
    if isinstance(when, str):
        try:
            when = _dt.datetime.fromisoformat(when)
        except ValueError:
            raise bad("calibration", "saved_at", f"not a date: {when!r}") from None
    if not isinstance(when, _dt.datetime):
        raise bad("calibration", "saved_at", "missing or not a date-time")
    within = cal.get("within_bounds", False)
    if not isinstance(within, bool):
        raise bad("calibration", "within_bounds", f"must be true or false, got {within!r}")
    residual = data.get("residual", {})
    for k, v in residual.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise bad("residual", k, f"must be a finite number, got {v!r}")
    strings = {}
    for k in ("name", "subclass", "serial"):
        v = rob.get(k, "")
        if not isinstance(v, str):
            raise bad("robot", k, f"must be a string, got {v!r}")
        strings[k] = v
    return SavedCalibration(
        robot_id=rid, reference=ref, saved_at=when, within_bounds=within,
        iterations=int(cal.get("iterations", 0) or 0), residual=dict(residual),
        start=dict(data.get("start", {})), runs=list(data.get("run", [])), path=str(path),
        odometry_ticks_mm=fraction, **values, **strings)


# ---------------------------------------------------------------------------
# writing

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return '"nan"' if math.isnan(v) else ('"inf"' if v > 0 else '"-inf"')
        return repr(round(v, 6))
    if isinstance(v, _dt.datetime):
        return v.astimezone(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    s = str(v).replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ")
    return f'"{s}"'


def _table(lines: list, header: str, items: dict):
    lines.append(header)
    for k, v in items.items():
        if v is None:
            continue
        lines.append(f"{k} = {_toml_value(v)}")
    lines.append("")


def render(c: SavedCalibration) -> str:
    lines = [f"# Odometry calibration of robot {c.robot_id}, written by python -m onboard.calibrate.",
             "# onboard.arcosd writes these working values (TICKSMM 93, DRIFTFACTOR 89,",
             "# REVCOUNT 88) on every connect; its own odometry uses odometry_ticks_mm.",
             "# See docs/calibration.md.", ""]
    _table(lines, "[robot]", {"id": c.robot_id, "name": c.name, "subclass": c.subclass,
                              "serial": c.serial})
    _table(lines, "[calibration]", {"saved_at": c.saved_at, "reference": c.reference,
                                    "within_bounds": c.within_bounds, "iterations": c.iterations,
                                    **c.values, "odometry_ticks_mm": c.odometry_ticks_mm})
    if c.residual:
        _table(lines, "[residual]", c.residual)
    if c.start:
        _table(lines, "[start]", c.start)
    for run in c.runs:
        _table(lines, "[[run]]", run)
    return "\n".join(lines)


def save(calib_dir, c: SavedCalibration) -> Path:
    """Write atomically; the previous file (if any) is kept as ``.prev``. Returns the path."""
    d = Path(calib_dir)
    d.mkdir(parents=True, exist_ok=True)
    final = path_for(d, c.robot_id)
    tmp = final.with_name(final.name + f".tmp{os.getpid()}")
    text = render(c)
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    if final.exists():
        os.replace(final, final.with_name(final.name + ".prev"))
    os.replace(tmp, final)
    try:
        dfd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    c.path = str(final)
    return final


# ---------------------------------------------------------------------------
# arcosd side: re-apply on every connect

class Reapplier:
    """Re-applies the saved calibration of one robot at every connect.

    arcosd calls :meth:`on_connect` when a session comes up and :meth:`on_config`
    with every valid CONFIGpac. The file is read at each connect (a new calibration
    is picked up without a restart). The first CONFIGpac of the session is checked
    against the file's serial number and subclass, then the values that differ are
    written; later CONFIGpacs confirm the read-back. Status messages to publish are
    returned, never raised.
    """

    def __init__(self, calib_dir, robot_id: int, max_readbacks: int = 3):
        self.calib_dir = Path(calib_dir)
        self.robot_id = robot_id
        self.max_readbacks = max_readbacks
        self.path = path_for(self.calib_dir, robot_id)
        self.saved: SavedCalibration | None = None
        self.connects = 0
        self.phase = "idle"            # idle | wait_config | wait_readback | done
        self.readbacks = 0
        self.before = None
        self.last_status: CS | None = None
        self.applied_count = 0
        self._fraction_file = None     # (mtime_ns, size, SavedCalibration or None)

    def on_connect(self, connects: int) -> CS | None:
        self.connects = connects
        self.saved, self.before, self.readbacks = None, None, 0
        if not self.path.exists():
            self.phase = "done"
            return self._status(CS.STATE_NONE, f"no saved calibration ({self.path})")
        try:
            self.saved = load(self.path, self.robot_id)
        except CalibrationFileError as e:
            self.phase = "done"
            log.error("saved calibration not applied: %s", e)
            return self._status(CS.STATE_ERROR, str(e))
        self.phase = "wait_config"
        return None

    def on_config(self, c) -> tuple[bytes, CS | None]:
        """A valid CONFIGpac: returns (bytes to send, status to publish or None)."""
        s = self.saved
        if self.phase == "wait_config" and s is not None:
            self.before = {"ticks_mm": c.ticks_mm, "drift_factor": c.drift_factor,
                           "rev_count": c.rev_count}
            problem = self._identity_problem(c)
            if problem:
                self.phase = "done"
                log.error("saved calibration %s not applied: %s", s.path, problem)
                return b"", self._status(CS.STATE_ERROR, problem)
            diff = {k: v for k, v in s.values.items() if self.before[k] != v}
            if not diff:
                self.phase = "done"
                return b"", self._status(CS.STATE_CONFIRMED, "working values already equal "
                                         "the saved calibration: nothing written")
            out = b""
            if "ticks_mm" in diff:
                out += cmds.ticksmm(s.ticks_mm)
            if "drift_factor" in diff:
                out += cmds.driftfactor(s.drift_factor)
            if "rev_count" in diff:
                out += cmds.revcount(s.rev_count)
            self.phase = "wait_readback"
            self.applied_count += 1
            changes = ", ".join(f"{_NAMES[k]} {self.before[k]} -> {v}" for k, v in diff.items())
            log.info("applying saved calibration %s (%s, reference %s): %s", s.path,
                     _toml_value(s.saved_at), s.reference, changes)
            return out, self._status(CS.STATE_WRITTEN, f"written: {changes}")
        if self.phase == "wait_readback" and s is not None:
            now = {"ticks_mm": c.ticks_mm, "drift_factor": c.drift_factor, "rev_count": c.rev_count}
            if now == s.values:
                self.phase = "done"
                log.info("saved calibration read back: TicksMM %d, DriftFactor %d, RevCount %d",
                         s.ticks_mm, s.drift_factor, s.rev_count)
                fraction = ("" if s.odometry_ticks_mm is None else
                            f"; odometry TicksMM {s.odometry_ticks_mm:.3f}")
                return b"", self._status(CS.STATE_CONFIRMED, "read back from CONFIGpac: " +
                                         ", ".join(f"{_NAMES[k]} {v}" for k, v in now.items())
                                         + fraction)
            self.readbacks += 1
            if self.readbacks >= self.max_readbacks:
                self.phase = "done"
                wrong = ", ".join(f"{_NAMES[k]} {now[k]} (saved {v})"
                                  for k, v in s.values.items() if now[k] != v)
                log.error("saved calibration not taken by the controller: %s", wrong)
                return b"", self._status(CS.STATE_MISMATCH, f"CONFIGpac shows {wrong}")
            return b"", None
        return b"", None

    def odometry_ticks_mm(self, c) -> float | None:
        """The saved fractional TicksMM for the odometry, given a CONFIGpac ``c``: only
        while its working TicksMM is the saved integer and the file is for this controller.
        The file is re-read when it changes (a calibration saved during the session)."""
        try:
            st = self.path.stat()
        except OSError:
            self._fraction_file = None
            return None
        key = (st.st_mtime_ns, st.st_size)
        if self._fraction_file is None or self._fraction_file[0] != key:
            try:
                saved = load(self.path, self.robot_id)
            except CalibrationFileError:
                saved = None             # on_connect reports it; nothing to use
            self._fraction_file = (key, saved)
        s = self._fraction_file[1]
        if s is None or s.odometry_ticks_mm is None or c.ticks_mm != s.ticks_mm:
            return None
        return None if self._identity_problem(c, s) else s.odometry_ticks_mm

    @property
    def awaiting_readback(self) -> bool:
        return self.phase == "wait_readback"

    def _identity_problem(self, c, s: SavedCalibration | None = None) -> str:
        s = s or self.saved
        serial = (c.serial_number or "").strip()
        if s.serial and serial and s.serial != serial:
            return f"{s.path} is for controller serial {s.serial!r}, this one reports {serial!r}"
        sub = (c.subclass or "").strip().lower()
        if s.subclass and sub and s.subclass.lower() != sub:
            return f"{s.path} is for a {s.subclass!r}, this controller reports {sub!r}"
        return ""

    def _status(self, state: int, message: str) -> CS:
        m = CS()
        m.robot_id = self.robot_id
        m.connects = self.connects
        m.state = state
        m.message = message
        m.source = str(self.path) if self.path.exists() else ""
        s = self.saved
        if s is not None:
            m.saved_at = _toml_value(s.saved_at)
            m.reference = s.reference
            m.within_bounds = s.within_bounds
            m.ticks_mm, m.drift_factor, m.rev_count = s.ticks_mm, s.drift_factor, s.rev_count
        if self.before:
            m.before_ticks_mm = self.before["ticks_mm"]
            m.before_drift_factor = self.before["drift_factor"]
            m.before_rev_count = self.before["rev_count"]
        self.last_status = m
        return m


_NAMES = {"ticks_mm": "TicksMM", "drift_factor": "DriftFactor", "rev_count": "RevCount"}

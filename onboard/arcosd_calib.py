"""arcosd's calibration: the CONFIGpac, the saved calibration and calibration writes.

* every CONFIGpac (or none, after the bounded re-requests) resolves the calibration in
  use (the firmware's values, else the model's) and is published on ``R<id>_FW_CONFIG``
  when it changes;
* the saved calibration of ``onboard.calibrate`` is re-applied on every connect and
  reported on ``R<id>_CALIB_STATUS`` (onboard/calibration_store.py); the odometry uses
  its fractional TicksMM, published on ``R<id>_ODO_CALIB``;
* ``R<id>_CALIB_WRITE`` writes TICKSMM/DRIFTFACTOR/REVCOUNT (verified and checked first)
  and re-reads the CONFIGpac; a write with nothing set is a read-back request.
"""
from __future__ import annotations

import logging

import lcmtypes
from mrobot_common import channels
from onboard.arcos_messages import config_key, config_message
from onboard.arcos_sources import CalibrationSources
from onboard.calibration_store import Reapplier
from onboard.drivers import arcos_commands as cmds
from onboard.drivers.arcos_link import LinkDown
from onboard.odometry import Calibration

log = logging.getLogger("arcosd")


class CalibrationKeeper:
    """The calibration of one robot's firmware and odometry. ``odo`` is the daemon's
    EncoderOdometry; ``conn`` its ArcosConnection; ``gate`` its CommandGate."""

    def __init__(self, bus, clock, robot_id: int, conn, odo, gate, settings, counters: dict):
        self.bus, self.clock, self.robot_id = bus, clock, robot_id
        self.conn, self.odo, self.gate, self.counters = conn, odo, gate, counters
        self.ch_config = channels.channel("FW_CONFIG", robot_id)
        self.ch_calib_status = channels.channel("CALIB_STATUS", robot_id)
        self.ch_odo_calib = channels.channel("ODO_CALIB", robot_id)
        self.reapplier = (Reapplier(settings.calib_dir, robot_id)
                          if settings.calib_dir else None)
        self.sources = CalibrationSources(log)
        self._odo_fraction = None        # saved fractional TicksMM in use, or None
        self._odo_resolved = None        # the CalibrationSources result it belongs to
        self._last_fw_config = None

    # -- sessions ------------------------------------------------------------
    def link_up(self, params):
        """Until a CONFIGpac answers, the odometry works with the model's values."""
        if self.sources.last is None:
            self.odo.calib = self.sources.resolve(None, params, provisional=True).calibration

    def on_connect(self):
        """Re-apply the saved calibration (its CONFIGpac read-back checks it)."""
        if self.reapplier is not None:
            self._publish_calib_status(self.reapplier.on_connect(self.conn.connects))

    def on_config(self, c):
        """A CONFIGpac (None: none came after the bounded re-requests)."""
        link = self.conn.link
        res = self.sources.resolve(c, link.params)
        m = config_message(self.robot_id, c, link.identity if link else None, res)
        key = config_key(m)
        if c is not None and self.reapplier is not None and link is not None:
            self._reapply(c, link)
        odo_changed = self._set_odometry_calibration(res, c)
        if key != self._last_fw_config or odo_changed:
            self._last_fw_config = key
            self._publish_odometry_calibration()
            m.utime = self.clock.utime()
            self.bus.publish(self.ch_config, m)

    def _reapply(self, c, link):
        out, status = self.reapplier.on_config(c)
        if out:
            link.send(out)
        if out or self.reapplier.awaiting_readback:
            link.request_config()
        self._publish_calib_status(status)

    def _publish_calib_status(self, status):
        if status is not None:
            status.utime = self.clock.utime()
            self.bus.publish(self.ch_calib_status, status)

    # -- the odometry's calibration ------------------------------------------
    def _set_odometry_calibration(self, res, c) -> bool:
        """The odometry integrates with the calibration in use, but with the saved
        calibration's fractional TicksMM while the firmware works with its integer (the
        firmware takes only integers; docs/calibration.md). True when it changed."""
        calib = res.calibration
        fraction = None
        if calib is not None and c is not None and self.reapplier is not None:
            fraction = self.reapplier.odometry_ticks_mm(c)
        if fraction is not None:
            calib = Calibration(fraction, calib.rev_count, calib.drift_factor).validate()
        changed = calib != self.odo.calib or fraction != self._odo_fraction
        if changed and (fraction is not None or self._odo_fraction is not None):
            log.info("odometry TicksMM %s", f"{fraction:.4f} (saved calibration; the firmware "
                     f"works with {res.values['ticks_mm']})" if fraction is not None
                     else f"{res.values['ticks_mm']} (the firmware's; no saved fraction for it)")
        self.odo.calib = calib
        self._odo_fraction = fraction
        self._odo_resolved = res
        return changed

    def _publish_odometry_calibration(self):
        m = lcmtypes.odometry_calibration_t()
        m.utime, m.robot_id = self.clock.utime(), self.robot_id
        res, cal = self._odo_resolved, self.odo.calib
        m.ticks_mm = float(cal.ticks_mm) if cal is not None else 0.0
        m.drift_factor = int(cal.drift_factor) if cal is not None else 0
        m.rev_count = int(cal.rev_count) if cal is not None else 0
        m.firmware_ticks_mm = int(res.values["ticks_mm"]) if res is not None else 0
        OC = lcmtypes.odometry_calibration_t
        m.ticks_mm_source = (OC.SOURCE_NONE if cal is None else OC.SOURCE_SAVED_FRACTION
                             if self._odo_fraction is not None else OC.SOURCE_INTEGER)
        m.saved_file = str(self.reapplier.path) if self._odo_fraction is not None else ""
        self.bus.publish(self.ch_odo_calib, m)

    # -- R<id>_CALIB_WRITE -----------------------------------------------------
    def on_calib_write(self, ch, msg):
        c = self.counters
        if not self.gate.admits(msg, ch):        # a value outside the firmware's range too
            c["calib_rejected"] += 1
            return
        link = self.conn.link
        if link is None or not link.up:
            c["calib_rejected"] += 1
            log.warning("calibration write rejected: link not up")
            return
        out = b""
        if msg.set_ticks_mm:
            out += cmds.ticksmm(msg.ticks_mm)
        if msg.set_drift_factor:
            out += cmds.driftfactor(msg.drift_factor)
        if msg.set_rev_count:
            out += cmds.revcount(msg.rev_count)
        if not out:                  # nothing to write: a read-back request; the next
            c["calib_reads"] += 1    # CONFIGpac is published even if unchanged
            self._last_fw_config = None
            link.request_config()
            return
        c["calib_writes"] += 1
        try:
            link.send(out)
            link.request_config()
        except LinkDown as e:
            self.conn.drop(str(e))

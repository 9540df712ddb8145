"""Where arcosd's calibration and pose come from, for every kind of ARCOS peer.

Real firmware (AROS, ARCOS, uARCS) reports its calibration in the CONFIGpac and
streams ENCODERpacs on request. MobileSim and AMRISim report TicksMM = RevCount
= 0 and never send an ENCODERpac; a lost or mangled CONFIGpac (pain point P-2)
reads back as zeros too. So each value has a source, said once in the log and
carried in the published messages:

* :class:`CalibrationSources` - TicksMM, RevCount, DriftFactor from the CONFIGpac
  when it reports them, else the model's factory values (``RobotParams``), else
  unknown (no encoder odometry);
* :class:`PoseSelector` - the robot's pose is the daemon's encoder odometry while
  ENCODERpacs are integrated with a known calibration, the firmware's SIP pose
  when the peer sends none (or the calibration is unknown), and no pose at all
  until one of the two is known (never a pose that is not one).

docs/arcos.md ("Peers and fallbacks") describes the rules.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import lcmtypes
from onboard.odometry import Calibration

FC = lcmtypes.firmware_config_t
RS = lcmtypes.robot_state_t
SOURCE_NAMES = {FC.SOURCE_FIRMWARE: "CONFIGpac", FC.SOURCE_MODEL: "model",
                FC.SOURCE_NONE: "unknown"}
POSE_NAMES = {RS.POSE_ENCODER: "encoder odometry", RS.POSE_FIRMWARE: "firmware SIP pose",
              RS.POSE_NONE: "none"}
CALIB_FIELDS = (("ticks_mm", "TicksMM"), ("rev_count", "RevCount"),
                ("drift_factor", "DriftFactor"))


@dataclass(frozen=True)
class Resolved:
    """Calibration values in use and the source of each (firmware_config_t.SOURCE_*)."""
    values: dict            # field -> int (0 when unknown)
    sources: dict           # field -> SOURCE_*

    @property
    def calibration(self) -> Calibration | None:
        v, s = self.values, self.sources
        if FC.SOURCE_NONE in (s["ticks_mm"], s["rev_count"]):
            return None
        return Calibration(v["ticks_mm"], v["rev_count"], v["drift_factor"]).validate()


class CalibrationSources:
    """Resolves the calibration from a CONFIGpac (or none) and the model's table,
    and logs the result once each time it changes."""

    def __init__(self, logger: logging.Logger):
        self.log = logger
        self.last: Resolved | None = None

    def resolve(self, config, params, provisional: bool = False) -> Resolved:
        """``provisional``: the values to use until a CONFIGpac answers (not logged)."""
        model = {"ticks_mm": params.ticks_mm, "rev_count": params.rev_count,
                 "drift_factor": params.drift_factor}
        reported = {}
        if config is not None:
            reported = {"ticks_mm": config.ticks_mm or 0, "rev_count": config.rev_count or 0,
                        "drift_factor": config.drift_factor or 0}
        # the firmware reports its calibration when TicksMM or RevCount is set; a
        # CONFIGpac with both 0 left all three out (its DriftFactor 0 means nothing)
        reports = bool(reported.get("ticks_mm") or reported.get("rev_count"))
        values, sources = {}, {}
        for name, _ in CALIB_FIELDS:
            got = reported.get(name)
            usable = got is not None and (got > 0 if name != "drift_factor" else reports)
            if usable:
                values[name], sources[name] = int(got), FC.SOURCE_FIRMWARE
            elif model[name] is not None:
                values[name], sources[name] = int(model[name]), FC.SOURCE_MODEL
            else:
                values[name], sources[name] = 0, FC.SOURCE_NONE
        res = Resolved(values, sources)
        if provisional:
            return res
        if self.last is None or (res.values, res.sources) != (self.last.values, self.last.sources):
            self._say(res, config, params)
        self.last = res
        return res

    def _say(self, res: Resolved, config, params):
        parts = []
        for name, label in CALIB_FIELDS:
            src = res.sources[name]
            if src == FC.SOURCE_FIRMWARE:
                parts.append(f"{label} {res.values[name]} (CONFIGpac)")
            elif src == FC.SOURCE_MODEL:
                why = "no CONFIGpac" if config is None else "the CONFIGpac reports 0"
                parts.append(f"{label} {res.values[name]} (model {params.subclass}: {why})")
            else:
                parts.append(f"{label} unknown (neither the CONFIGpac nor model "
                             f"{params.subclass} gives it)")
        level = logging.INFO if all(s == FC.SOURCE_FIRMWARE for s in res.sources.values()) \
            else logging.WARNING
        self.log.log(level, "calibration in use: %s", ", ".join(parts))


class PoseSelector:
    """Chooses the robot's pose source (robot_state_t.POSE_*).

    * ENCODER while encoder odometry is live (calibration known, an ENCODERpac
      integrated within ``live_s``);
    * FIRMWARE when, ``decide_s`` after the link came up, no ENCODERpac has been
      integrated yet, or as soon as the calibration is known to be unknown;
    * FIRMWARE -> ENCODER when ENCODERpacs start later (the daemon then starts
      its odometry at the firmware pose, so the pose does not jump);
    * ENCODER -> NONE when the stream stops (the encoder pose would go stale; the
      firmware pose has another origin, so switching to it would be a jump), and
      back to ENCODER when it resumes.
    """

    def __init__(self, logger: logging.Logger, decide_s: float = 1.5, live_s: float = 1.5):
        self.log = logger
        self.decide_s = float(decide_s)
        self.live_s = float(live_s)
        self.source = RS.POSE_NONE
        self.up_at = None
        self.last_step = None          # monotonic time of the last integrated ENCODERpac

    def link_up(self, now: float):
        self.up_at = now

    def encoder_step(self, now: float):
        self.last_step = now

    def encoder_live(self, now: float) -> bool:
        return self.last_step is not None and now - self.last_step <= self.live_s

    def update(self, now: float, calib_known: bool, encoder_given_up: bool = False) -> int:
        live = calib_known and self.encoder_live(now)
        new = self.source
        why = ""
        if live:
            new = RS.POSE_ENCODER
            why = "ENCODERpacs integrated with a known calibration"
        elif self.source == RS.POSE_ENCODER:
            new = RS.POSE_NONE
            why = (f"no ENCODERpac for {self.live_s:.1f} s; no pose until the stream "
                   "returns" if calib_known else "calibration no longer known")
        elif self.source == RS.POSE_NONE and self.last_step is None:
            waited = self.up_at is not None and now - self.up_at >= self.decide_s
            if not calib_known and self.up_at is not None:
                new, why = RS.POSE_FIRMWARE, "calibration unknown: no encoder odometry"
            elif waited or encoder_given_up:
                new = RS.POSE_FIRMWARE
                why = f"no ENCODERpac {self.decide_s:.1f} s after ENCODER 2"
        if new != self.source:
            level = logging.INFO if new == RS.POSE_ENCODER else logging.WARNING
            self.log.log(level, "pose source: %s (%s)", POSE_NAMES[new], why)
            self.source = new
        return self.source

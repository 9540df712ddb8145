"""Scan metrics of a thermal-scanner (RMMT, Ch. 5) run, from ``R<id>_TILE_SAMPLE``
(tile_sample_t: one sample per tile and heading), ``R<id>_DAQ_STATUS`` (daq_status_t)
and, when the log has it, the acquisition daemon's full ``R<id>_RMMT_STATUS``
(rmmt_status_t).

Per robot:

- ``tiles``: distinct tiles sampled (by row and column); ``tiles_total`` and
  ``coverage`` from the last DAQ status when it gives a total;
- ``samples``; ``repeats``: samples at the tile of the sample just before (another
  heading); ``revisits``: samples at a tile sampled before that the cart had left;
- ``turns``: heading changes of more than ``turn_deg`` (default 45) between consecutive
  samples, and ``turned_deg`` the sum of all heading changes;
- ``path_m``: length of the polyline through the sample positions;
- ``scan_time_s``: first to last sample; ``daq_time_s``: first status in a working state
  (moving, acquiring) to the first ``done`` (None if never done);
- ``samples_flagged``: samples with at least one of the 72 sensors marked invalid;
  ``daq_samples_bad``: the DAQ's own count of corrupt records dropped (last status).

From ``R<id>_RMMT_STATUS`` (None without it): ``scan_open_s``, how long the daemon had
the scan open (``scan_open`` from the first status saying so to the first saying it
closed, or to the last status if the log ends first; ``scan_closed`` says which), since
``onboard.rmmt_daq`` never reports ``daq_status_t.STATE_DONE`` (a stopped scan is idle)
and ``daq_time_s`` stays None for its runs; ``settle_min_s``, the shortest settle time
of the samples (each sample's ``last_settle_s``); and from the last status
``obstacles`` (moves blocked and undone), ``pulse_mismatches`` (box counts that
disagreed with the pulses generated), ``errors`` and ``cmds_rejected``.
"""
from __future__ import annotations

import math

N_SENSORS = 72
_FULL = (1 << 32) - 1


def _all_valid(m) -> bool:
    lo, mid, hi = (m.valid_mask_lo & _FULL, m.valid_mask_mid & _FULL, m.valid_mask_hi & 0xFF)
    return lo == _FULL and mid == _FULL and hi == 0xFF


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class ScanTrack:
    def __init__(self, rid: int, turn_deg: float):
        self.rid, self.turn = rid, math.radians(turn_deg)
        self.samples = []               # (utime, row, col, heading, x, y, flagged)
        self.status = []                # (utime, state, tiles_done, tiles_total, bad, recorded)
        self.rmmt = []                  # rmmt_status_t: (utime, message)

    def sample(self, ts, m):
        self.samples.append((m.utime or ts, m.tile_row, m.tile_col, m.heading_rad,
                             m.x_m, m.y_m, not _all_valid(m)))

    def daq(self, ts, m):
        self.status.append((m.utime or ts, m.state, m.tiles_done, m.tiles_total,
                            m.samples_bad, m.samples_recorded))

    def rmmt_status(self, ts, m):
        self.rmmt.append((m.utime or ts, m))

    def metrics(self) -> dict:
        s = self.samples
        seen, repeats, revisits, turns, turned, path = set(), 0, 0, 0, 0.0, 0.0
        for k, (_, r, c, h, x, y, _) in enumerate(s):
            if k:
                _, pr, pc, ph, px, py, _ = s[k - 1]
                d = abs(_wrap(h - ph))
                turned += d
                turns += int(d > self.turn)
                path += math.hypot(x - px, y - py)
                if (r, c) == (pr, pc):
                    repeats += 1
                elif (r, c) in seen:
                    revisits += 1
            seen.add((r, c))
        total = self.status[-1][3] if self.status and self.status[-1][3] > 0 else None
        return {
            "robot_id": self.rid, "samples": len(s), "tiles": len(seen), "tiles_total": total,
            "coverage": (len(seen) / total) if total else None,
            "repeats": repeats, "revisits": revisits, "turns": turns,
            "turned_deg": math.degrees(turned), "path_m": path,
            "scan_time_s": (s[-1][0] - s[0][0]) / 1e6 if len(s) > 1 else 0.0,
            "daq_time_s": self._daq_time(),
            "samples_flagged": sum(1 for q in s if q[6]),
            "daq_samples_bad": self.status[-1][4] if self.status else None,
            "daq_samples_recorded": self.status[-1][5] if self.status else None,
            **self._rmmt_metrics(),
        }

    def _rmmt_metrics(self) -> dict:
        keys = ("scan_open_s", "scan_closed", "settle_min_s", "obstacles", "pulse_mismatches",
                "errors", "cmds_rejected")
        if not self.rmmt:
            return dict.fromkeys(keys)
        opened = next((k for k, (_, m) in enumerate(self.rmmt) if m.scan_open), None)
        closed = None
        if opened is not None:
            closed = next((k for k in range(opened, len(self.rmmt)) if not self.rmmt[k][1].scan_open),
                          None)
        end = closed if closed is not None else len(self.rmmt) - 1
        settle = {m.last_sample_utime: m.last_settle_s for _, m in self.rmmt if m.last_sample_utime}
        last = self.rmmt[-1][1]
        return {"scan_open_s": (None if opened is None
                                else (self.rmmt[end][0] - self.rmmt[opened][0]) / 1e6),
                "scan_closed": closed is not None,
                "settle_min_s": min(settle.values()) if settle else None,
                "obstacles": last.obstacles, "pulse_mismatches": last.pulse_mismatches,
                "errors": last.errors, "cmds_rejected": last.cmds_rejected}

    def _daq_time(self):
        import lcmtypes
        D = lcmtypes.daq_status_t
        start = next((t for t, st, *_ in self.status if st in (D.STATE_MOVING, D.STATE_ACQUIRING)),
                     None)
        done = next((t for t, st, *_ in self.status if st == D.STATE_DONE and
                     (start is None or t >= start)), None)
        if start is None or done is None:
            return None
        return (done - start) / 1e6


_KINDS = {"tile_sample_t": "sample", "daq_status_t": "daq", "rmmt_status_t": "rmmt_status"}


def collect(evs, turn_deg: float = 45.0) -> dict[int, ScanTrack]:
    """Scan tracks per robot from decoded events (``logread.events``)."""
    tracks: dict[int, ScanTrack] = {}
    for ev in evs:
        kind = type(ev.msg).__name__
        if kind not in _KINDS or ev.robot_id is None:
            continue
        tr = tracks.get(ev.robot_id)
        if tr is None:
            tr = tracks[ev.robot_id] = ScanTrack(ev.robot_id, turn_deg)
        getattr(tr, _KINDS[kind])(ev.utime, ev.msg)
    return tracks


def compute(path, turn_deg: float = 45.0) -> list[dict]:
    from host.replay import logread
    tracks = collect(logread.events(path, only={"TILE_SAMPLE", "DAQ_STATUS", "RMMT_STATUS"}),
                     turn_deg)
    return [tracks[k].metrics() for k in sorted(tracks)]

"""What the acquisition daemon tells the console: status, links, pulse counts, samples."""
from __future__ import annotations

import logging
import math

import lcmtypes
from onboard.rmmt_daq.acquisition import sample_summary

log = logging.getLogger("rmmt_daq")
S = lcmtypes.rmmt_status_t
D = lcmtypes.daq_status_t
LS = lcmtypes.link_status_t

_DAQ_STATE = {S.STATE_IDLE: D.STATE_IDLE, S.STATE_READY: D.STATE_IDLE, S.STATE_MOVING: D.STATE_MOVING,
              S.STATE_TURNING: D.STATE_MOVING, S.STATE_SETTLING: D.STATE_ACQUIRING,
              S.STATE_TRIGGERING: D.STATE_ACQUIRING, S.STATE_READING: D.STATE_ACQUIRING,
              S.STATE_PAUSED: D.STATE_PAUSED, S.STATE_ERROR: D.STATE_ERROR}


class StatusPublisher:
    def __init__(self, daemon):
        self.d = daemon
        self._last_cycles = None
        self._counts_key = None
        self._counts_cache = None
        self._tiles_key = None          # (layout, its rows) the free-tile count is of
        self._tiles_total = 0

    def _counts(self):
        key = self.d.scanner.acquisition.samples
        if key != self._counts_key:              # the dataset changed: count again
            self._counts_key, self._counts_cache = key, self.d.dataset.counts()
        return self._counts_cache

    def _free_tiles(self) -> int:
        """Free tiles of the daemon's layout, counted again only when it changes (every
        status message counted them: a hundred tile look-ups twice a second)."""
        lay = self.d.cfg.layout
        key = (lay, lay.rows) if lay else None
        if key is None:
            return 0
        if self._tiles_key is None or self._tiles_key[0] is not lay or self._tiles_key[1] is not lay.rows:
            self._tiles_key, self._tiles_total = key, len(lay.free_tiles())
        return self._tiles_total

    def publish_status(self):
        d, sc = self.d, self.d.scanner
        q, acq = sc.intake, sc.acquisition
        m = S()
        m.utime = d.clock.utime()
        m.robot_id = d.robot_id
        m.state = sc.state
        m.ready = d.ready
        m.mode = sc.mode
        m.scan_open = sc.scan is not None
        m.resumable = q.pending is not None and q.task is None
        m.dataset_path = str(d.dataset.path)
        m.scan_name = (sc.scan or {}).get("name", "")
        m.layout_name = d.cfg.layout.name if d.cfg.layout else ""
        if sc.pose is not None:
            m.tile_x, m.tile_y, m.heading_deg = sc.pose
            m.tile_id = sc.layout_name(sc.pose[0], sc.pose[1])
        cart = sc.cart_floor()
        m.pose_known = cart is not None
        m.cart_x_m, m.cart_y_m, m.cart_theta_rad = cart if cart else (math.nan,) * 3
        counts = self._counts()
        m.tiles_registered = counts["tiles"]
        m.tiles_total = self._free_tiles()
        m.samples_recorded = counts["samples"]
        m.queue_depth = len(q.queue)
        cur = q.current
        m.current_cmd = cur.command if cur is not None else 0
        m.current_cmd_seq = cur.seq if cur is not None else -1
        m.last_done_seq = q.last_done_seq
        m.last_aborted_seq = q.last_aborted_seq
        a = d.acceptance
        m.cmds_accepted, m.cmds_rejected, m.cmds_duplicate = a.accepted, a.rejected, a.duplicates
        m.last_reject_reason = a.last_reason
        m.last_reject_seq = a.last_seq
        m.last_accepted_seq = a.last_accepted_seq
        m.blocked_seq = q.blocked_seq
        m.blocked_tile_x, m.blocked_tile_y = q.blocked_tile
        m.obstacles = q.obstacles
        m.blocked_reason = q.blocked_reason
        if acq.last_sample is not None:
            s = acq.last_sample[0]
            n, mean, lo, hi = sample_summary(s)
            m.last_sample_utime = s.utime
            m.last_sample_tile_x, m.last_sample_tile_y = s.tile
            m.last_sample_valid = n
            m.last_sample_mean_c, m.last_sample_min_c, m.last_sample_max_c = mean, lo, hi
            m.last_settle_s = s.settle_s
        else:
            m.last_sample_mean_c = m.last_sample_min_c = m.last_sample_max_c = math.nan
        m.box_state = d.box_state
        m.box_id = d.box.ident
        c = d.box.counters
        m.box_replies_ok, m.box_replies_bad, m.box_retries = c.replies_ok, c.replies_bad, c.retries
        m.dio_state = d.dio_state
        if d.board is not None:
            m.dio_frames_sent = d.board.frames_sent
            m.dio_underruns = d.board.underruns
            m.trigger_pulses = d.board.trigger_pulses
        m.robot_state = LS.STATE_UP if d.robot_fresh() else LS.STATE_DOWN
        if d.pulses is not None:
            m.cycles_left, m.cycles_right = d.pulses.status()["cycles"]
        if acq.last_sample is not None:
            m.box_cycles_left, m.box_cycles_right = (v // 4 for v in acq.last_sample[0].counts)
        m.pulse_mismatches = acq.pulse_mismatches
        m.errors = q.errors
        m.last_error = q.last_error
        d.bus.publish(d.ch["RMMT_STATUS"], m)
        self._daq_status(m)

    def _daq_status(self, s):
        m = D()
        m.utime = s.utime
        m.robot_id = s.robot_id
        m.state = _DAQ_STATE.get(s.state, D.STATE_IDLE)
        m.dataset_path = s.dataset_path
        m.tile_row, m.tile_col = s.tile_y, s.tile_x
        m.tiles_done = s.tiles_registered
        m.tiles_total = s.tiles_total
        m.samples_recorded = s.samples_recorded
        m.trigger_pulses = s.trigger_pulses
        m.samples_bad = s.box_replies_bad
        m.last_error = s.last_error
        self.d.bus.publish(self.d.ch["DAQ_STATUS"], m)

    def publish_links(self):
        d = self.d
        now = d.clock.monotonic()
        box = LS()
        box.utime = d.clock.utime()
        box.robot_id = d.robot_id
        box.link_name = "mmt"
        box.url = d.cfg.box_url
        box.state = d.box_state
        box.connects = d.box_connects
        c = d.box.counters
        box.packets_ok, box.packets_bad = c.replies_ok, c.replies_bad + c.timeouts
        box.bytes_skipped = d.box_link.overlong if d.box_link else 0
        box.last_packet_age_s = -1.0
        box.last_error = d.box_error or c.last_bad
        d.bus.publish(d.ch["RMMT_LINK"], box)
        dio = LS()
        dio.utime = box.utime
        dio.robot_id = d.robot_id
        dio.link_name = "dio"
        dio.url = d.cfg.dio_url
        dio.connects = d.dio_connects
        b = d.board
        if b is not None:
            age = (now - b.last_rx) if b.last_rx is not None else -1.0
            d.dio_state = LS.STATE_UP if 0 <= age < 3.0 else LS.STATE_CONNECTING
            dio.packets_ok, dio.packets_bad = b.frames_sent, b.errors
            dio.last_packet_age_s = age
            dio.last_error = b.last_error
        else:
            dio.last_error = d.dio_error
            dio.last_packet_age_s = -1.0
        dio.state = d.dio_state
        d.bus.publish(d.ch["RMMT_LINK"], dio)

    def publish_cycles(self):
        d = self.d
        if d.pulses is None:
            return
        st = d.pulses.status()
        key = (st["cycles"], st["played"], st["states_sent"])
        if key == self._last_cycles:
            return
        self._last_cycles = key
        m = lcmtypes.quad_cycles_t()
        m.utime = d.clock.utime()
        m.robot_id = d.robot_id
        m.cycles_left, m.cycles_right = st["cycles"]
        m.played_left, m.played_right = (int(round(v)) for v in st["played"])
        m.carry_left_mm, m.carry_right_mm = st["carry_mm"]
        m.rate_left_hz, m.rate_right_hz = st["rates_hz"]
        m.max_phase_error_deg = st["max_phase_error_deg"]
        m.states_sent = st["states_sent"]
        m.underruns = st["underruns"]
        d.bus.publish(d.ch["QUAD_CYCLES"], m)

    def publish_sample(self, s):
        """The registered tile on R<id>_TILE_SAMPLE (and the log's line)."""
        m = lcmtypes.tile_sample_t()
        m.utime = s.utime
        m.robot_id = self.d.robot_id
        m.tile_id = s.tile_id
        m.tile_col, m.tile_row = s.tile
        m.heading_rad = math.radians(s.heading_deg)
        m.x_m, m.y_m = float(s.cart_pose[0]), float(s.cart_pose[1])
        m.temperature_c = [float(v) if v is not None else math.nan for v in s.values]
        mask = 0
        for i, st in enumerate(s.status):
            if st == "ok":
                mask |= 1 << i
        m.valid_mask_lo = _i32(mask & 0xFFFFFFFF)
        m.valid_mask_mid = _i32((mask >> 32) & 0xFFFFFFFF)
        m.valid_mask_hi = _i32((mask >> 64) & 0xFF)
        self.d.bus.publish(self.d.ch["TILE_SAMPLE"], m)
        n, mean, lo, hi = sample_summary(s)
        log.info("tile %s (%d, %d) heading %d: %d/72 valid, mean %.2f C, settle %.2f s",
                 s.tile_id, s.tile[0], s.tile[1], s.heading_deg, n, mean, s.settle_s)


def _i32(v: int) -> int:
    return v - (1 << 32) if v >= 1 << 31 else v

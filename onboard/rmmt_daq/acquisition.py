"""One tile's acquisition: wait until the sensors have settled and the pulses are out,
raise the trigger, read the box's scan and register it (sample, readings and the
command's completion in one transaction), then publish it. Never a trigger before the
pulses are out."""
from __future__ import annotations

import logging
import math


import lcmtypes
from mrobot_common.rmmt_dataset import Sample
from onboard.rmmt_daq.failures import StepFailed
from onboard.rmmt_daq.tasks import Sleep, Until

log = logging.getLogger("rmmt_daq")
S = lcmtypes.rmmt_status_t


class Acquisition:
    def __init__(self, scanner):
        self.sc = scanner               # the open scan, state; its moves say when the cart stopped
        self.d = scanner.d              # clock, box, board, pulses, dataset
        self.set = scanner.set
        self.samples = 0
        self.last_sample = None         # (Sample, its id in the dataset)
        self.last_settle_s = 0.0
        self.pulse_mismatches = 0

    def acquire(self, msg, target):
        """Settle, trigger, read and register the tile ``target`` for command ``msg``."""
        clock, box, moves = self.d.clock, self.d.box, self.sc.moves
        self.sc.state = S.STATE_SETTLING
        tl = self.sc.timeline
        if moves.end_t is None:
            moves.end_t = clock.monotonic()
        if moves.still_t is None or moves.still_t < moves.end_t:    # the settle runs from
            yield from self._at_rest("settling")                     # the real stop
            moves.still_t = clock.monotonic()
            tl.mark("still", moves.still_t)
        settle_end = moves.still_t + self.set.settle_s
        yield from self._pulses_out()
        tl.mark("pulses out", clock.monotonic())
        before = yield from box.scan_info()
        wait = settle_end - clock.monotonic()
        if wait > 0:
            yield Sleep(wait)
        yield from self._at_rest("triggering")
        self.sc.state = S.STATE_TRIGGERING
        t_trig = clock.monotonic()
        self.d.board.pulse_trigger(self.set.trigger_s)
        tl.mark("trigger", t_trig)
        self.last_settle_s = round(t_trig - moves.still_t, 6)     # to the microsecond
        scan = yield from self._new_scan(before, t_trig)
        tl.mark("scan", clock.monotonic())
        left = self.set.trigger_s - (clock.monotonic() - t_trig)
        if left > 0:
            yield Sleep(left)
        self.sc.state = S.STATE_READING
        readings = yield from box.fetch()
        errs = yield from box.check_errors()
        if errs:
            log.warning("box reported: %s", errs)
        tl.mark("read", clock.monotonic())
        self._register(msg, target, scan, readings)

    def _at_rest(self, what: str):
        """A fresh robot state must show the wheels still: the settle counts from the real
        stop (a drive is done while the firmware brakes its last millimetre, docs/rmmt.md),
        and never a trigger while the cart moves."""
        d = self.d
        ok = yield Until(lambda: d.robot_fresh() and d.motion.at_rest(d.robot.v, d.robot.w),
                         self.set.rest_wait_s)
        if not ok:
            raise StepFailed(f"the robot is not at rest within {self.set.rest_wait_s:g} s "
                             f"({what}); not triggering")

    def _new_scan(self, before, t_trig):
        """The box's scan the trigger at ``t_trig`` made (its number past ``before``'s)."""
        clock, limit = self.d.clock, self.set.trigger_s + self.set.scan_wait_s
        while clock.monotonic() - t_trig < limit:
            yield Sleep(0.25)
            info = yield from self.d.box.scan_info()
            if info.number > before.number:
                return info
        raise StepFailed(f"box made no scan within {limit:g} s of the trigger")

    def _pulses_out(self):
        """Never trigger before the pulses are out: the board reports the movements
        played, then the box's live counts must equal the movement's target."""
        clock, pulses = self.d.clock, self.d.pulses
        ok = yield Until(lambda: pulses.drained(clock.monotonic()), self.set.drain_timeout_s)
        if not ok:
            raise StepFailed(f"the data board has not played the pulses out within "
                             f"{self.set.drain_timeout_s:g} s; not triggering")
        want = pulses.expected_counts()
        t0 = clock.monotonic()
        while True:
            counts = yield from self.d.box.live_counts()
            if tuple(counts) == want:
                return
            if clock.monotonic() - t0 >= self.set.count_wait_s:
                self.pulse_mismatches += 1
                raise StepFailed(f"the box counts {counts[0]},{counts[1]} but the movement's target "
                                 f"is {want[0]},{want[1]} (x4, CW) after {self.set.count_wait_s:g} s: "
                                 "the pulses are not out; not triggering")
            yield Sleep(0.05)

    def _register(self, msg, target, scan, readings):
        sc = self.sc
        tx, ty, h = target
        exp = self.d.pulses.expected_counts()
        counts = (scan.counts_left, scan.counts_right)
        if counts != exp:
            self.pulse_mismatches += 1
            log.warning("box counted %s, the mimicker generated %s", counts, exp)
        cart = sc.cart_floor() or (*sc.geo.tile_center(tx, ty), math.radians(h))
        name = sc.layout_name(tx, ty)
        sample = Sample(tile=(tx, ty), tile_id=name, heading_deg=h, utime=self.d.clock.utime(),
                        cart_pose=cart, box_scan=scan.number, counts=counts, generated=exp,
                        settle_s=self.last_settle_s,
                        premature=self.last_settle_s < self.set.premature_below_s,
                        values=readings.values, status=readings.status,
                        cmd_sender=msg.auth.sender_id, cmd_seq=msg.seq)
        sc.timeline.mark("done", self.d.clock.monotonic())
        done = {"seq": msg.seq, "sender": msg.auth.sender_id, "cmd": msg.command, "pose": [tx, ty, h],
                "base": list(self.d.pulses.account.base),
                "state_seq": self.d.robot.seq if self.d.robot else None,
                "timing": sc.timeline.as_json()}
        sid = self.d.dataset.add_sample(sc.scan["id"], sample, done)
        self.samples += 1
        self.last_sample = (sample, sid)
        self.d.status.publish_sample(sample)


def sample_summary(sample) -> tuple[int, float, float, float]:
    """Valid readings of a sample: count, mean, min, max (NaN when there are none). numpy
    is imported at the first sample, not at the daemon's start-up (a restarted daemon
    joins the simulated clock sooner; while a callback runs, time stands still)."""
    import numpy as np
    vals = np.array([v for v in sample.values if v is not None], float)
    if not len(vals):
        return 0, math.nan, math.nan, math.nan
    return len(vals), float(vals.mean()), float(vals.min()), float(vals.max())

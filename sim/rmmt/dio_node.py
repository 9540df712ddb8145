"""Simulated CAN digital-I/O node: the data board's lines into the interface box.

Implements the node side of the frame layout documented in docs/rmmt.md ("CAN frame
layout"), independently of the driver: OUTPUT (trigger line, node-timed pulses), MOVE
(a segment: signed quarter edges per wheel over a duration, played by the node's own
timer), CONFIG (reset, status request), STATUS reports and a heartbeat.

**A hardware timer.** Every edge has its scheduled time, fixed when its segment starts:
wheel edge ``k`` of ``n`` at ``start + (k + 1/2) D / n``, rounded to the timer's 1 us
tick. However late :meth:`advance` is called (a starved simulator process), the edges it
hands to ``on_words`` carry those times, so the decoder measures the waveform the node
made, not the simulator's scheduling. A segment starts when it arrives at an idle node,
or when the one before it ends; a segment flagged MORE that ends with nothing queued
behind it is an **underrun** (the host fed late): counted, reported, the lines hold and
the continuation starts when it arrives.

Reset clears the queue and the counters and drops the trigger; the quadrature lines keep
their state (a jump to 0 would be a count on the box).
"""
from __future__ import annotations

import bisect
import collections

import numpy as np

QUEUE_SEGMENTS = 16
TIMER_S = 1e-6
F_OUTPUT, F_MOVE, F_CONFIG, F_STATUS, F_HEARTBEAT = 0x200, 0x300, 0x400, 0x180, 0x700
# one wheel's lines by quarter position mod 4 (A bit0, B bit1): A leads B going CW
GRAY = (0b00, 0b01, 0b11, 0b10)


class Segment:
    """One MOVE frame: its edges' times and directions, per wheel."""

    def __init__(self, seq: int, left: int, right: int, duration_s: float, more: bool):
        self.seq, self.left, self.right, self.more = seq, left, right, more
        self.duration_s = duration_s
        self.start = None
        self.end = None
        self.edges = None          # (times, wheel 0/1, step +-1) sorted by time
        self.lists = None          # the same three as Python lists (played edge by edge)
        self.next_edge = 0

    def schedule(self, start: float):
        self.start, self.end = start, start + self.duration_s
        times, wheel, step = [], [], []
        for w, n in ((0, self.left), (1, self.right)):
            if n:
                k = np.arange(abs(n))
                t = start + np.round((k + 0.5) * self.duration_s / abs(n) / TIMER_S) * TIMER_S
                times.append(t)
                wheel.append(np.full(abs(n), w))
                step.append(np.full(abs(n), 1 if n > 0 else -1))
        if times:
            t = np.concatenate(times)
            order = np.argsort(t, kind="stable")
            self.edges = (t[order], np.concatenate(wheel)[order], np.concatenate(step)[order])
        else:
            self.edges = (np.zeros(0), np.zeros(0, int), np.zeros(0, int))
        self.lists = tuple(a.tolist() for a in self.edges)


class DioNode:
    def __init__(self, node: int = 16, on_words=None, on_trigger=None, queue_segments: int = QUEUE_SEGMENTS):
        self.node = node
        self.on_words = on_words or (lambda words, times: None)
        self.on_trigger = on_trigger or (lambda level, t: None)
        self.queue_segments = queue_segments
        self.q = [0, 0]                  # each wheel's quarter position (the lines are its Gray code)
        self.reset_state()
        self.outbox: list[tuple[int, bytes]] = []      # frames to send (id, data)
        self.next_heartbeat = 0.0
        self.frames_in = 0
        self.frames_bad = 0

    def reset_state(self):
        self.queue = collections.deque()   # Segments; queue[0] plays when its start is set
        self.trigger = False
        self.pulse_end = None
        self.underruns = 0
        self.underrun_at: list[float] = []
        self.seq_errors = 0
        self.overflowed = False
        self.refused = False
        self.last_seq = None
        self.done_seq = 0
        self.status_seq = 0
        self.edges_played = 0
        self.segments_played = 0

    @property
    def lines(self) -> int:
        return GRAY[self.q[0] % 4] | (GRAY[self.q[1] % 4] << 2)

    # -- frames in --------------------------------------------------------
    def handle(self, cid: int, data: bytes, now: float):
        self.advance(now)
        base = cid - self.node
        self.frames_in += 1
        if base == F_OUTPUT and len(data) >= 3:
            level = bool(data[0] & 1)
            ms = data[1] | (data[2] << 8)
            self._set_trigger(level, now)
            self.pulse_end = now + ms / 1000.0 if (level and ms) else None
        elif base == F_MOVE and len(data) >= 7:
            self._move(data, now)
        elif base == F_CONFIG and len(data) >= 1:
            if data[0] == 2:                  # reset: queue and counters; the lines hold
                self.reset_state()
                self.on_trigger(False, now)
            elif data[0] == 3:
                self._status()
            else:
                self.frames_bad += 1
        else:
            self.frames_bad += 1

    def _move(self, data: bytes, now: float):
        seq = data[0] & 0x3F
        if self.last_seq is not None and seq != (self.last_seq + 1) % 64:
            self.seq_errors += 1
        self.last_seq = seq
        left = int.from_bytes(data[1:3], "little", signed=True)
        right = int.from_bytes(data[3:5], "little", signed=True)
        ms = data[5] | (data[6] << 8)
        if ms == 0:
            self.refused = True
            self.frames_bad += 1
            self._status()
            return
        if len(self.queue) >= self.queue_segments:
            self.overflowed = True
            self._status()
            return
        seg = Segment(seq, left, right, ms / 1000.0, bool(data[0] & 0x40))
        if not self.queue:                    # idle: it starts now
            seg.schedule(now)
        self.queue.append(seg)

    # -- time ---------------------------------------------------------------
    def advance(self, now: float):
        """Play every edge due before ``now``; end pulses; heartbeat."""
        if self.pulse_end is not None and now >= self.pulse_end:
            t = self.pulse_end
            self.pulse_end = None
            self._play_until(t)
            self._set_trigger(False, t)
            self._status()
        self._play_until(now)
        if now >= self.next_heartbeat:
            self.next_heartbeat = now + 1.0
            self.outbox.append((F_HEARTBEAT + self.node, bytes([0x05])))

    def _play_until(self, now: float):
        """Hands the edges due to ``on_words`` one movement (segment) at a time, so a
        listener never sees the end of one and the start of the next as one change."""
        while self.queue and self.queue[0].start is not None:
            seg = self.queue[0]
            t = seg.edges[0]
            times, wheel, step = seg.lists
            j = bisect.bisect_left(times, now)                 # edges strictly before now
            if j > seg.next_edge:
                q, words = self.q, []
                for i in range(seg.next_edge, j):
                    q[wheel[i]] += step[i]
                    words.append(GRAY[q[0] % 4] | (GRAY[q[1] % 4] << 2))   # self.lines
                self.on_words(np.array(words, np.uint8), t[seg.next_edge:j].copy())
                self.edges_played += j - seg.next_edge
                seg.next_edge = j
            if seg.end > now or seg.next_edge < len(t):
                break
            self.queue.popleft()                  # the segment has played out
            self.segments_played += 1
            self.done_seq = seg.seq
            if self.queue:
                self.queue[0].schedule(seg.end)
            elif seg.more:                        # its continuation has not come: the host is late
                self.underruns += 1
                self.underrun_at.append(round(seg.end, 6))
                self._status()
            else:
                self._status()                    # a movement has played out: report it

    @property
    def playing(self) -> bool:
        return bool(self.queue)

    def _set_trigger(self, level: bool, t: float):
        if level != self.trigger:
            self.trigger = level
            self.on_trigger(level, t)

    # -- frames out -----------------------------------------------------------
    def _status(self):
        self.status_seq = (self.status_seq + 1) % 256
        flags = (1 if self.queue else 0) | (2 if self.pulse_end is not None else 0) \
            | (4 if self.overflowed else 0) | (8 if self.refused else 0)
        data = bytes([self.status_seq, min(255, len(self.queue)),
                      (self.lines & 0x0F) | (0x10 if self.trigger else 0),
                      self.underruns % 256, self.seq_errors % 256, flags,
                      self.last_seq if self.last_seq is not None else 0, self.done_seq])
        self.outbox.append((F_STATUS + self.node, data))

    def take_outbox(self) -> list[tuple[int, bytes]]:
        out, self.outbox = self.outbox, []
        return out

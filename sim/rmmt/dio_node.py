"""Simulated CAN digital-I/O node: the data board's lines into the interface box.

Implements the node side of the frame layout documented in docs/rmmt.md ("Data board
frames"), independently of the driver: OUTPUT (trigger line, node-timed pulses), WAVE
(line words, or a HOLD of some steps, into a FIFO played one per output step), CONFIG (step, reset, status
request), STATUS reports and a heartbeat.

Reset clears the FIFO and the counters and drops the trigger; the quadrature lines keep
their state (a jump to 0 would be a count on the box). Playback: words are played at ``t0 + i * step`` from the moment a stream starts (the
first word arriving at an empty FIFO); if the FIFO runs dry before a frame marked END
the lines hold, an underrun is counted and the next word restarts the clock when it
arrives. The node hands every played word, with its time, to ``on_words`` and every
trigger change to ``on_trigger``.
"""
from __future__ import annotations

import collections
import math

import numpy as np

FIFO_WORDS = 8192
F_OUTPUT, F_WAVE, F_CONFIG, F_STATUS, F_HEARTBEAT = 0x200, 0x300, 0x400, 0x180, 0x700


class DioNode:
    def __init__(self, node: int = 16, on_words=None, on_trigger=None, fifo_words: int = FIFO_WORDS):
        self.node = node
        self.on_words = on_words or (lambda words, times: None)
        self.on_trigger = on_trigger or (lambda level, t: None)
        self.fifo_words = fifo_words
        self.step_s = 250e-6
        self.reset_state()
        self.outbox: list[tuple[int, bytes]] = []      # frames to send (id, data)
        self.next_heartbeat = 0.0
        self.frames_in = 0
        self.frames_bad = 0

    def reset_state(self):
        self.fifo = collections.deque()   # [words, ends_stream] chunks
        self.fifo_len = 0
        self.play_t = None            # time of the next word to play (None: not playing)
        self.last_end = True          # the last chunk played closed its stream
        self.lines = 0
        self.trigger = False
        self.pulse_end = None
        self.underruns = 0
        self.seq_errors = 0
        self.overflowed = False
        self.last_seq = None
        self.status_seq = 0
        self.words_played = 0
        self.streams = 0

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
        elif base == F_WAVE and len(data) >= 2:
            self._wave(data, now)
        elif base == F_CONFIG and len(data) >= 1:
            op = data[0]
            if op == 1 and len(data) >= 3:
                self.step_s = (data[1] | (data[2] << 8)) * 1e-6
            elif op == 2:                     # reset: buffer and counters; the lines hold
                lines = self.lines
                self.reset_state()
                self.lines = lines
                self.on_trigger(False, now)
            elif op == 3:
                self._status()
            else:
                self.frames_bad += 1
        else:
            self.frames_bad += 1

    def _wave(self, data: bytes, now: float):
        seq = data[0] & 0x3F
        end = bool(data[0] & 0x80)
        n = data[1]
        if self.last_seq is not None and seq != (self.last_seq + 1) % 64:
            self.seq_errors += 1
        self.last_seq = seq
        if data[0] & 0x40:                      # HOLD: keep the lines for bytes 2-3 steps
            if len(data) < 4:
                self.frames_bad += 1
                return
            self._queue(int(data[2] | (data[3] << 8)), end, now, hold=True)
            return
        packed = np.frombuffer(bytes(data[2:]), dtype=np.uint8)
        words = np.empty(2 * len(packed), np.uint8)
        words[0::2] = packed & 0x0F
        words[1::2] = packed >> 4
        if n > len(words):
            self.frames_bad += 1
            return
        self._queue(words[:n], end, now)

    def _queue(self, words, end: bool, now: float, hold: bool = False):
        n = words if hold else len(words)
        if self.fifo_len + n > self.fifo_words:
            self.overflowed = True
            self._status()
            return
        if self.play_t is None:
            self.play_t = now
            self.streams += 1
        self.fifo.append([n if hold else words, end])      # an int: that many held steps
        self.fifo_len += n

    # -- time ---------------------------------------------------------------
    def advance(self, now: float):
        """Play every word due by ``now``; end pulses; heartbeat."""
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
        words, times = [], []
        # words due strictly before ``now``: a frame arriving at ``now`` is queued first
        while self.play_t is not None and self.fifo and self.play_t < now - 1e-12:
            chunk, ends = self.fifo[0]
            size = chunk if isinstance(chunk, int) else len(chunk)
            due = max(1, int(math.ceil((now - self.play_t) / self.step_s - 1e-9)))
            k = min(due, size)
            if k and not isinstance(chunk, int):
                words.append(chunk[:k])
                times.append(self.play_t + self.step_s * np.arange(k))
                self.lines = int(chunk[k - 1])
            self.words_played += k
            self.play_t += self.step_s * k
            self.fifo_len -= k
            if k == size:
                self.fifo.popleft()
                self.last_end = ends
                if ends and not self.fifo:    # the stream has played out: report it
                    self.play_t = None
                    self._status()
            else:
                self.fifo[0][0] = (chunk - k) if isinstance(chunk, int) else chunk[k:]
        if words:
            self.on_words(np.concatenate(words), np.concatenate(times))
        if self.play_t is not None and not self.fifo and self.play_t < now - 1e-12:
            if not self.last_end:
                self.underruns += 1
                self._status()
            self.play_t = None

    def _set_trigger(self, level: bool, t: float):
        if level != self.trigger:
            self.trigger = level
            self.on_trigger(level, t)

    # -- frames out -----------------------------------------------------------
    def _status(self):
        self.status_seq = (self.status_seq + 1) % 256
        free = max(0, self.fifo_words - self.fifo_len)
        flags = (1 if self.play_t is not None else 0) | (2 if self.pulse_end is not None else 0) \
            | (4 if self.overflowed else 0)
        data = bytes([self.status_seq, free & 0xFF, free >> 8,
                      (self.lines & 0x0F) | (0x10 if self.trigger else 0),
                      self.underruns % 256, self.seq_errors % 256, flags,
                      self.last_seq if self.last_seq is not None else 0])
        self.outbox.append((F_STATUS + self.node, data))

    def take_outbox(self) -> list[tuple[int, bytes]]:
        out, self.outbox = self.outbox, []
        return out

"""The command window of the autonomous scan (:mod:`host.rmmt.executor`): every command
checked and sent, ``window`` commands kept in the daemon's queue, what the daemon's status
says about them (taken, done, refused, blocked, dropped), and the re-sends of what it has
not taken (each ``resend_s``) or taken but not done (each 10 ``resend_s``).

A mixin of :class:`~host.rmmt.executor.ScanExecutor`; it works on the executor's
``sent`` (sent, not done, oldest first) and ``steps`` (not yet sent) lists."""
from __future__ import annotations

import logging

import lcmtypes
from mrobot_common import channels
from mrobot_common import rmmt_commands as cm

from .scan_step import ScanFailed, Step

log = logging.getLogger("host.rmmt.executor")


class CommandWindow:
    def _session(self, code, st, now, **fields):
        """CMD_START / CMD_STOP of the scan (``self.session``: its seq and when it was
        last sent), re-sent each ``resend_s`` until the daemon reports it done."""
        seq, t = self.session
        if t is None or now - t >= self.resend_s:
            self._scanner(code, seq, **fields)
            self.commands += t is None
            self.resends += t is not None
            self.session = (seq, now)

    def _resend(self, now):
        """Re-send what is not taken yet (taken but not done: rarely, a safety net)."""
        for s in self.sent:
            if now - s.sent_t >= self.resend_s * (1 if not s.accepted else 10):
                self._send(s, now)
                self.resends += 1

    def _feed(self, now):
        """Send the next step once every one sent is taken and the window has room (and
        the gate, if any, lets it go)."""
        if (self.steps and len(self.sent) < self.window
                and all(s.accepted for s in self.sent)
                and (self.gate is None or self.gate(self, self.steps[0]))):
            s = self.steps.pop(0)
            s.seq = self.pub.next_seq()
            if not self.sent:               # the step timeout runs while commands are out,
                self.last_progress_t = now  # not while the gate held them back
            self.sent.append(s)
            self.commands += 1
            self._send(s, now)

    def _send(self, s: Step, now):
        self._scanner(s.code, s.seq)
        s.sent_t = now

    def _scanner(self, code, seq, **fields):
        """Every command goes out here: its fields are checked before it is signed (a bad
        one is counted and fails the scan instead of reaching the robot)."""
        m = lcmtypes.rmmt_cmd_t()
        m.robot_id, m.command, m.seq = self.robot_id, code, seq
        for k, v in fields.items():
            setattr(m, k, v)
        p = self.field_refusals.check(m, channels.channel("RMMT_CMD", self.robot_id))
        if p is not None:
            log.error("refusing to send %s (seq %d): %s", cm.name(code), seq, p)
            raise ScanFailed(f"refusing to send {cm.name(code)}: {p}")
        self.pub.scanner(self.robot_id, code, seq, **fields)

    def _account(self, st, now):
        """What the daemon's status says about the commands in flight (oldest first)."""
        for s in self.sent:
            if not s.accepted and (st.last_accepted_seq >= s.seq or st.current_cmd_seq == s.seq):
                s.accepted = True
        hit = [i for i, s in enumerate(self.sent) if s.seq == st.blocked_seq]
        if hit:                                   # the ones before it ran, it and the rest did not
            for s in self.sent[:hit[0]]:
                self._done(s, now)
            s = self.sent[hit[0]]
            self._blocked(st, s)
            return
        while self.sent:
            s = self.sent[0]
            if st.last_reject_seq == s.seq and not s.accepted:
                if st.last_reject_reason.startswith("queue full"):
                    return                                # taken when re-sent
                self._refused(st, s)
                return
            if st.last_aborted_seq >= s.seq:
                raise ScanFailed(f"{s.word} (seq {s.seq}) dropped by a stop: "
                                 f"{st.last_error or 'CMD_STOP from another sender'}")
            if st.last_done_seq >= s.seq and st.current_cmd_seq != s.seq:
                self.sent.pop(0)
                self._done(s, now)
                continue
            break

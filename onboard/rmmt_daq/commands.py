"""Operator commands of the scanner (``rmmt_cmd_t``) as the daemon judges them (the
vocabulary itself, names and keys, is :mod:`mrobot_common.rmmt_commands`).

Every command the daemon receives goes through :meth:`Acceptance.check` (called from
the daemon's single acceptance function): robot id, authentication and freshness
(:class:`mrobot_common.auth.Verifier`), every field (known command, finite nudges in
range, a heading of 0/90/180/270, a tile in range, a printable scan name:
:mod:`mrobot_common.cmdcheck`, counted by reason in :attr:`Acceptance.fields`),
duplicate (re-sent seq). Rejections are counted by reason and shown
in the status (with the refused seq); duplicates are counted apart (re-sending is how
an operator makes an at-most-once bus reliable). A seq is spent only when the daemon
takes the command (:meth:`Acceptance.consume`): a refused command may be sent again.

Authentication and freshness are the verifier's (HMAC-SHA256, per-sender counter judged on
this machine's clock, docs/safety.md); the daemon's default verifier is the insecure one
(unsigned commands accepted, as in-process tests send them). No check here compares the
sender's clock with this machine's.
"""
from __future__ import annotations

from dataclasses import dataclass

from mrobot_common import auth, cmdcheck
from mrobot_common.rmmt_commands import (ACQUISITION, ADJUSTMENT, FORWARDS, KEYS,  # noqa: F401
                                         KNOWN, MOTION, NAMES, NUDGES, SESSION, THROUGH,
                                         TILE_MOVES, TURNS, WORDS, C, code_of, make, name)


@dataclass
class Verdict:
    ok: bool
    duplicate: bool = False
    reason: str = ""


class Acceptance:
    def __init__(self, robot_id: int, verifier: auth.Verifier, channel: str = ""):
        self.robot_id = robot_id
        self.verifier = verifier
        self.channel = channel
        self.highest: dict[str, int] = {}         # per sender: highest seq accepted
        self.accepted = 0
        self.rejected = 0
        self.duplicates = 0
        self.by_reason: dict[str, int] = {}
        self.last_reason = ""
        self.last_seq = -1
        self.last_accepted_seq = -1               # highest seq taken, any sender
        self.fields = cmdcheck.Counts("rmmt_daq")   # field checks by reason (R<id>_DAQ_CMD_CHECK)

    def seed(self, sender_seqs: dict):
        """Seqs already acted on (from the dataset, after a restart)."""
        for s, q in sender_seqs.items():
            self.highest[s] = max(self.highest.get(s, -1), int(q))
            self.last_accepted_seq = max(self.last_accepted_seq, int(q))

    def _reject(self, reason: str, seq: int = -1) -> Verdict:
        self.rejected += 1
        self.last_seq = seq
        key = reason.split(":")[0]
        self.by_reason[key] = self.by_reason.get(key, 0) + 1
        self.last_reason = reason
        return Verdict(False, reason=reason)

    def check(self, msg) -> Verdict:
        if msg.robot_id != self.robot_id:
            return self._reject(f"wrong robot: {msg.robot_id}, this is {self.robot_id}", msg.seq)
        if self.verifier.check(msg, self.channel) is not None:   # forged, altered, replayed, stale
            return self._reject(f"authentication: {self.verifier.last_rejection}", msg.seq)
        p = self.fields.check(msg, self.channel)   # NaN, inf, out of range, unknown values
        if p is not None:
            if msg.command not in KNOWN:
                return self._reject(f"unknown command: {msg.command} ({p.key})", msg.seq)
            return self._reject(f"bad field: {p}", msg.seq)
        if msg.seq <= self.highest.get(msg.auth.sender_id or "", -1):
            self.duplicates += 1
            return Verdict(False, duplicate=True, reason="duplicate")
        return Verdict(True)

    def consume(self, msg):
        """The command was taken: its seq (and every lower one of that sender) is spent."""
        sender = msg.auth.sender_id or ""
        self.highest[sender] = max(self.highest.get(sender, -1), msg.seq)
        self.last_accepted_seq = max(self.last_accepted_seq, msg.seq)
        self.accepted += 1

    def reject_state(self, reason: str, seq: int = -1) -> Verdict:
        """A command the daemon cannot run in its present state."""
        return self._reject(reason, seq)

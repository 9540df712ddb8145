"""``python -m onboard.rmmt_daq send``: operator commands from the command line or a script.

Each command is published on ``R<id>_RMMT_CMD`` and re-sent (same seq, fresh utime)
until the daemon's status shows it done (``last_done_seq``) or refused
(``last_reject_seq``), so a lost LCM message costs a second, never a command. The
first seq is the current time in milliseconds times 1000, so a restarted sender never
reuses one. When the daemon comes back from a crash paused with an interrupted
command (``resumable``), the sender sends CMD_RESUME and keeps waiting.

Script: one command per line (``#`` comments), a word of
``mrobot_common.rmmt_commands.WORDS`` (f, b, l, r, acquire, nudge-left, ..., start, stop),
optional arguments (``start NAME``, ``set-tile X Y HEADING``, ``nudge-forward M``,
``nudge-left DEG``) and an optional repeat (``f*11``).
"""
from __future__ import annotations

import argparse
import sys
import time

import lcmtypes
from mrobot_common import auth, channels, cliargs, cmdcheck
from mrobot_common.daemon import EXIT_CODES_HELP, ConfigError, run_main
from mrobot_common.lcmbus import Bus, add_lcm_args, open_lcm
from mrobot_common.simtime import add_time_args, clock_from_args
from mrobot_common import rmmt_commands as cm

C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t


class CommandFailed(Exception):
    pass


def parse_line(line: str, where: str = "") -> list[tuple[int, dict]]:
    """One script line -> [(command, fields)], repeats expanded; [] for a blank line."""
    text = line.split("#", 1)[0].strip()
    if not text:
        return []
    words = text.split()
    head, _, rep = words[0].partition("*")
    try:
        code = cm.code_of(head)
        n = int(rep) if rep else 1
        if n < 1:
            raise ValueError(f"repeat count must be >= 1, got {n}")
        args = words[1:]
        fields: dict = {}
        if code == C.CMD_START:
            fields["argument"] = " ".join(args)
        elif code == C.CMD_SET_TILE:
            if len(args) != 3:
                raise ValueError("set-tile needs X Y HEADING")
            fields.update(tile_x=int(args[0]), tile_y=int(args[1]), heading_deg=int(args[2]))
        elif code in (C.CMD_NUDGE_FORWARD, C.CMD_NUDGE_BACKWARD) and args:
            fields["nudge_m"] = cliargs.positive_float(args[0])
        elif code in (C.CMD_NUDGE_LEFT, C.CMD_NUDGE_RIGHT) and args:
            fields["nudge_deg"] = cliargs.positive_float(args[0])
        elif args:
            raise ValueError(f"{head} takes no arguments")
        problem = cmdcheck.check(cm.make(code, 0, 0, **fields))    # what the daemon would refuse
        if problem is not None:
            raise ValueError(f"{head}: {problem}")
    except (ValueError, argparse.ArgumentTypeError) as e:
        raise ConfigError(f"{where}{e}") from None
    return [(code, fields)] * n


def parse_script(text: str, path: str = "<script>") -> list[tuple[int, dict]]:
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        out += parse_line(line, f"{path}:{i}: ")
    return out


class Operator:
    """Sends commands one at a time and waits for each to complete."""

    def __init__(self, bus: Bus, robot_id: int, clock, sender: str = "operator",
                 resend_s: float = 1.0, timeout_s: float = 120.0, retry_errors: int = 0,
                 progress=None, signer: auth.Signer | None = None):
        self.bus = bus
        self.robot_id = robot_id
        self.clock = clock
        self.sender = sender
        # every copy is signed afresh (new counter); seq stays the command's own
        self.signer = signer or auth.Signer(sender, None, wall=clock.time, mono=clock.monotonic)
        self.resend_s = resend_s
        self.timeout_s = timeout_s
        self.retry_errors = retry_errors
        self.progress = progress
        self.seq = int(time.time() * 1000) * 1000
        self.status = None
        self.status_seen = 0
        self.resumes = 0
        self.errors_retried = 0
        self.refusals = cmdcheck.Counts(sender)       # commands refused before signing, by reason
        self.ch_cmd = channels.channel("RMMT_CMD", robot_id)
        bus.subscribe(channels.channel("RMMT_STATUS", robot_id), self._on_status, S)

    def _on_status(self, ch, m):
        self.status = m
        self.status_seen += 1

    def _publish(self, code, seq, fields):
        m = cm.make(code, self.robot_id, seq, sender=self.sender, utime=self.clock.utime(), **fields)
        p = self.refusals.check(m, self.ch_cmd)         # never sign a field the daemon refuses
        if p is not None:
            raise CommandFailed(f"{cm.name(code)} (seq {seq}): refusing to send: {p}")
        self.signer.sign(m)
        self.bus.publish(self.ch_cmd, m, stamp=False)

    def _wait(self, seconds):
        end = self.clock.monotonic() + seconds
        while True:
            left = end - self.clock.monotonic()
            if left <= 0:
                return
            self.bus.drain(min(left, 0.2 * self.resend_s) / getattr(self.clock, "rate", 1.0))

    def wait_status(self, timeout_s: float = 30.0):
        """Wait until the daemon says it takes commands."""
        end = self.clock.monotonic() + timeout_s
        while self.status is None or not self.status.ready:
            if self.clock.monotonic() > end:
                why = "no status" if self.status is None else \
                    f"not ready (box {self.status.box_state}, board {self.status.dio_state}, " \
                    f"robot {self.status.robot_state}: {self.status.last_error})"
                raise CommandFailed(f"robot {self.robot_id}'s acquisition daemon: {why} "
                                    f"after {timeout_s:g} s")
            self._wait(0.2)
        return self.status

    def run(self, code: int, **fields):
        """Send one command and return the status that shows it done."""
        self.seq += 1
        seq = self.seq
        start = self.clock.monotonic()
        last_send = last_resume = -1e9
        while True:
            now = self.clock.monotonic()
            if now - start > self.timeout_s:
                raise CommandFailed(f"{cm.name(code)} (seq {seq}) not done after {self.timeout_s:g} s")
            st = self.status
            if st is None or not st.ready:           # (re)starting: wait, send nothing
                self._wait(0.1 * self.resend_s)
                continue
            if st.last_aborted_seq >= seq and code != C.CMD_STOP:
                raise CommandFailed(f"{cm.name(code)} (seq {seq}) aborted by a stop: {st.last_error}")
            if st.last_done_seq >= seq and st.current_cmd_seq != seq:
                if self.progress:
                    self.progress(code, st, now - start)
                return st
            if st.last_reject_seq == seq:
                raise CommandFailed(f"{cm.name(code)} (seq {seq}) refused: {st.last_reject_reason}")
            stuck = st.state == S.STATE_ERROR or (st.state == S.STATE_PAUSED and st.resumable)
            if stuck and now - last_resume > 3 * self.resend_s:
                if st.state == S.STATE_ERROR:
                    if self.errors_retried >= self.retry_errors:
                        raise CommandFailed(f"{cm.name(code)} (seq {seq}): daemon error: "
                                            f"{st.last_error}")
                    self.errors_retried += 1
                self.resumes += 1
                self.seq += 1
                self._publish(C.CMD_RESUME, self.seq, {})
                last_resume = now
            if now - last_send >= self.resend_s:
                self._publish(code, seq, fields)
                last_send = now
            self._wait(0.1 * self.resend_s)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m onboard.rmmt_daq send", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Send RMMT operator commands and wait for each to complete.",
        epilog="commands: " + ", ".join(sorted(cm.WORDS)) + "\nexamples:\n"
               "  python -m onboard.rmmt_daq send --robot-id 0 start lab acquire f f l f\n"
               "  python -m onboard.rmmt_daq send --robot-id 0 --script scan.txt\n"
               f"{EXIT_CODES_HELP} (1 also: a command was refused or failed)")
    p.add_argument("--robot-id", type=cliargs.int_range(0, channels.MAX_ROBOT_ID), required=True)
    p.add_argument("words", nargs="*", metavar="CMD",
                   help="commands (each word one command; 'start NAME' takes the next word)")
    p.add_argument("--script", default=None, metavar="FILE", help="commands from a file, one per line")
    p.add_argument("--sender", default="operator@cli", help="auth.sender_id (default %(default)s)")
    p.add_argument("--timeout", type=cliargs.positive_float, default=120.0, metavar="S",
                   help="give up on one command after S (simulated) seconds (default %(default)s)")
    p.add_argument("--resend", type=cliargs.positive_float, default=1.0, metavar="S",
                   help="re-send a command not yet done every S seconds (default %(default)s)")
    p.add_argument("--retry-errors", type=cliargs.nonneg_int, default=0, metavar="N",
                   help="send RESUME after up to N daemon errors instead of giving up")
    p.add_argument("-q", "--quiet", action="store_true")
    add_time_args(p)
    add_lcm_args(p)
    auth.add_auth_args(p)
    return p


def _words_to_commands(words: list[str]) -> list[tuple[int, dict]]:
    out, i = [], 0
    while i < len(words):
        w = words[i]
        line = w
        code = cm.code_of(w.partition("*")[0]) if w.partition("*")[0].lower() in cm.WORDS else None
        if code == C.CMD_START and i + 1 < len(words) and words[i + 1].lower() not in cm.WORDS:
            line, i = f"{w} {words[i + 1]}", i + 1
        elif code == C.CMD_SET_TILE:
            line, i = " ".join(words[i:i + 4]), i + 3
        out += parse_line(line, "")
        i += 1
    return out


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    def body():
        cmds = _words_to_commands(args.words)
        if args.script:
            try:
                text = open(args.script).read()
            except OSError as e:
                raise ConfigError(f"--script {args.script}: {e}") from None
            cmds += parse_script(text, args.script)
        if not cmds:
            raise ConfigError("no commands given (words or --script)")
        clock = clock_from_args(args)
        lc = open_lcm(args.lcm_url, args.lcm_recv_buf)
        bus = Bus(lc, clock.monotonic, clock.utime)

        def progress(code, st, dt):
            if not args.quiet:
                print(f"{cm.name(code)} done in {dt:.1f} s: tile {st.tile_id} ({st.tile_x},{st.tile_y}) "
                      f"heading {st.heading_deg}, {st.tiles_registered} tiles, {st.samples_recorded} "
                      f"samples", flush=True)

        signer = auth.signer_from_args(args, args.sender, mono=clock.monotonic, wall=clock.time)
        op = Operator(bus, args.robot_id, clock, args.sender, args.resend, args.timeout,
                      args.retry_errors, progress, signer)
        try:
            op.wait_status(args.timeout)
            for code, fields in cmds:
                op.run(code, **fields)
        except CommandFailed as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        return 0

    return run_main(body)

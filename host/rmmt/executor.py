"""The autonomous scan: a coverage plan fed to the acquisition daemon, command by
command, replanned around tiles found blocked.

:class:`ScanExecutor` is a state machine driven by the daemon's status
(``R<id>_RMMT_STATUS``) and a timer (:meth:`tick`); it never blocks, so the web
console can run one on its event loop and ``python -m host.rmmt scan`` on a plain
loop. Every command goes out through the console's one publisher
(:class:`host.console.commands.CommandPublisher`), so signing applies to it as to
every other command.

1. Wait until the daemon is ready, open the scan (CMD_START ``name``), plan from the
   tile and heading the daemon reports (:func:`host.rmmt.coverage.plan` over the
   layout's free tiles not yet acquired).
2. Keep ``window`` commands in the daemon's queue (the next is sent once the last is
   taken: ``last_accepted_seq``; a command not yet taken is re-sent each ``resend_s``
   with its seq, one taken but not done each 10 ``resend_s``: the daemon ignores a
   duplicate), so it never waits between tiles. A tile acquired once is moved through
   (CMD_MOVE_FORWARD/BACKWARD) when the path crosses it again.
3. When the daemon reports a move blocked (``blocked_seq``: it has driven the cart
   back and dropped its queue), the obstacle's tile is marked blocked, turns are
   forbidden on its eight neighbours (a turn swings the cart over them), and the
   rest is replanned from where the cart stands; targets no longer reachable are
   skipped and reported.
4. A daemon error is answered with CMD_RESUME up to ``retry_errors`` times; at the end
   the scan is closed (CMD_STOP) and :meth:`result` reports tiles acquired, skipped,
   obstacles, replans, moves, turns and the simulated time.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys

import numpy as np

import lcmtypes
from mrobot_common import auth, channels, cliargs, cmdcheck
from mrobot_common import rmmt_commands as cm

from .executor_hooks import FleetHooks
from .scan_replan import Replanner
from .scan_result import ScanResult
from .scan_step import ScanFailed, Step, TileFrame
from .scan_window import CommandWindow

__all__ = ["S", "SENDER", "ScanExecutor", "ScanFailed", "Step", "add_scan_parser", "cmd_scan"]

log = logging.getLogger("host.rmmt.executor")
C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t
SENDER = "rmmt-scan@base"


class ScanExecutor(CommandWindow, Replanner, ScanResult, TileFrame, FleetHooks):
    """The scan's phases (wait, start, run, stop) and its answer to daemon errors; the
    command window (:mod:`.scan_window`), the planning (:mod:`.scan_replan`), the tally and
    result (:mod:`.scan_result`) and a fleet's changes (:mod:`.executor_hooks`) are its
    parts, all on this one state."""

    def __init__(self, publisher, robot_id: int, layout, clock, *, name: str = "",
                 window: int = 2, resend_s: float = 1.0, max_replans: int = 50,
                 retry_errors: int = 3, step_timeout_s: float = 300.0, stop_at_end: bool = True,
                 progress=None, assigned=None, gate=None):
        self.pub = publisher
        self.robot_id = channels.check_robot_id(robot_id)
        self.layout = layout
        self.clock = clock
        self.name = name or f"{layout.name}-auto"
        self.window = window
        self.resend_s = resend_s
        self.max_replans = max_replans
        self.retry_errors = retry_errors
        self.step_timeout_s = step_timeout_s
        self.stop_at_end = stop_at_end
        self.progress = progress
        self.free = layout.free_array()
        self.ny = self.free.shape[0]
        self.done = np.zeros_like(self.free)        # tiles acquired by this scan
        self.no_turn = np.zeros_like(self.free)
        for x, y in layout.tiles("column"):          # fixed obstacles (and corrected layouts')
            self._forbid_turns_around(self._rc((x, y)))
        self.targets = None                         # set at the first plan (reachable free tiles)
        self.assigned = None if assigned is None else np.asarray(assigned, bool)   # a fleet's part
        self.gate = gate                            # gate(executor, step) -> may it be sent now
        self.avoid = None                           # tiles avoided for one plan (another scanner's)
        self.discovered: list[tuple[int, int]] = []
        self.skipped: list[tuple[int, int]] = []
        self.status = None
        self.phase = "wait"                         # wait, start, run, stop, done, failed
        self.error = ""
        self.steps: list[Step] = []                 # not yet sent
        self.sent: list[Step] = []                  # sent, not done
        self.pose = None
        self.session = None                         # (seq, sent_t) of START / STOP
        self.first_plan = None
        self.replans = 0
        self.moves = self.turns = self.through = self.acquired = 0
        self.commands = self.resends = self.resumes = 0
        self.executed: list[str] = []               # command words done, in order
        self.t_start = self.t_end = None
        self.replan_when_idle = False               # a command was refused: replan from the daemon's pose
        self.refusals = 0
        self.field_refusals = cmdcheck.Counts("host.rmmt scan")   # commands it would not sign
        self.last_progress_t = clock.monotonic()
        self._last_resume_t = -1e9

    # -- inputs ------------------------------------------------------------------------
    def on_status(self, ch, m):
        if m.robot_id != self.robot_id:
            return
        self.status = m
        self.tick()

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "failed")

    def abort(self, reason: str):
        """Stop now (dead-man, operator): CMD_STOP to the daemon, the scan fails."""
        if self.finished:
            return
        self._scanner(C.CMD_STOP, self.pub.next_seq())
        self._fail(f"aborted: {reason}")

    # -- the state machine ----------------------------------------------------------------
    def tick(self):
        if self.finished:
            return
        now = self.clock.monotonic()
        st = self.status
        try:
            if self.phase == "wait":
                if st is not None and st.ready:
                    self.session = (self.pub.next_seq(), None)
                    self.phase = "start"
            if self.phase == "start":
                self._session(C.CMD_START, st, now, argument=self.name)
                if st is not None and st.last_done_seq >= self.session[0] and st.scan_open:
                    self.t_start = now
                    self.pose = (st.tile_x, st.tile_y, st.heading_deg)
                    self._plan(first=True)
                    self.phase = "run"
            if self.phase == "run":
                self._run(st, now)
            if self.phase == "stop":
                self._session(C.CMD_STOP, st, now)
                if st is not None and st.last_done_seq >= self.session[0]:
                    self.t_end = now
                    self.phase = "done"
        except ScanFailed as e:
            self._fail(str(e))

    def _run(self, st, now):
        if st is None:
            return
        self._account(st, now)
        if self.phase != "run" or not self._replan_if_idle(st):
            return
        if st.state == S.STATE_ERROR or (st.state == S.STATE_PAUSED and st.resumable):
            self._resume(st, now)
            return
        self._resend(now)
        if self.sent and now - self.last_progress_t > self.step_timeout_s:
            raise ScanFailed(f"{self.sent[0].word} (seq {self.sent[0].seq}) not done after "
                             f"{self.step_timeout_s:g} s")
        self._feed(now)
        if not self.steps and not self.sent:
            if self.avoid is not None:                # what the avoided tiles held back
                self.avoid = None
                self._plan(first=False)
                if self.steps:
                    return
            self._finish()

    def _resume(self, st, now):
        """A daemon error (or a resumable pause) answered with CMD_RESUME, at most
        ``retry_errors`` times and not more often than each 3 ``resend_s``."""
        if now - self._last_resume_t > 3 * self.resend_s:
            if self.resumes >= self.retry_errors:
                raise ScanFailed(f"daemon error: {st.last_error}")
            self.resumes += 1
            self._last_resume_t = now
            log.warning("daemon %s (%s): sending RESUME", "error" if st.state == S.STATE_ERROR
                        else "paused", st.last_error)
            self._scanner(C.CMD_RESUME, self.pub.next_seq())

    def _finish(self):
        obstacles = set(self.discovered)
        self.skipped = [self._xy(t) for t in np.argwhere(self.targets & ~self.done)
                        if self._xy(t) not in obstacles]
        if self.stop_at_end:
            self.session = (self.pub.next_seq(), None)
            self.phase = "stop"
        else:
            self.t_end = self.clock.monotonic()
            self.phase = "done"

    def _fail(self, why: str):
        self.error = why
        self.t_end = self.clock.monotonic()
        self.phase = "failed"
        log.error("autonomous scan failed: %s", why)


# ---------------------------------------------------------------------------
# command line: python -m host.rmmt scan
# ---------------------------------------------------------------------------

def add_scan_parser(sub):
    from mrobot_common.lcmbus import add_lcm_args
    from mrobot_common.simtime import add_time_args
    q = sub.add_parser("scan", help="the autonomous scan through the acquisition daemon",
                       description="Plan a coverage path over the layout's free tiles from the "
                                   "cart's tile and feed it to onboard.rmmt_daq command by "
                                   "command; replan around tiles found blocked; close the scan.",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="The daemon must run with the same layout. Progress is printed "
                              "every 10 tiles; --json writes the result (tiles acquired and "
                              "skipped, obstacles, replans, moves, turns, simulated time).")
    q.add_argument("layout", metavar="LAYOUT")
    q.add_argument("--robot-id", type=cliargs.int_range(0, channels.MAX_ROBOT_ID), required=True)
    q.add_argument("--name", default="", help="scan name (default LAYOUTNAME-auto)")
    q.add_argument("--sender", default=SENDER, help="auth.sender_id (default %(default)s)")
    q.add_argument("--window", type=cliargs.int_range(1, 8), default=2, metavar="N",
                   help="commands kept in the daemon's queue (default %(default)s)")
    q.add_argument("--resend", type=cliargs.float_range(0.05, 60.0), default=1.0, metavar="S",
                   help="re-send a command not yet done every S (simulated) s (default %(default)s)")
    q.add_argument("--max-replans", type=cliargs.int_range(0, 10000), default=50, metavar="N")
    q.add_argument("--retry-errors", type=cliargs.int_range(0, 100), default=3, metavar="N",
                   help="CMD_RESUME after up to N daemon errors (default %(default)s)")
    q.add_argument("--step-timeout", type=cliargs.float_range(1.0, 3600.0), default=300.0,
                   metavar="S", help="give up when no command completes for S s (default %(default)s)")
    q.add_argument("--ready-timeout", type=cliargs.float_range(1.0, 3600.0), default=60.0,
                   metavar="S", help="wait this long for the daemon (default %(default)s s)")
    q.add_argument("--keep-open", action="store_true", help="do not close the scan at the end")
    q.add_argument("--json", default=None, metavar="OUT.json", help="write the result here")
    q.add_argument("-q", "--quiet", action="store_true")
    auth.add_auth_args(q)
    add_time_args(q)
    add_lcm_args(q)
    q.set_defaults(func=cmd_scan)


def cmd_scan(args) -> int:
    from host.console.commands import CommandPublisher
    from mrobot_common.daemon import ConfigError, LinkError
    from mrobot_common.layout import load
    from mrobot_common.lcmbus import Bus, open_lcm
    from mrobot_common.simtime import clock_from_args
    lay = load(args.layout)
    probe = cm.make(C.CMD_START, args.robot_id, 0, argument=args.name or f"{lay.name}-auto")
    if (p := cmdcheck.check(probe)) is not None:     # the scan's START would be refused
        raise ConfigError(f"--name: {p}")
    clock = clock_from_args(args)
    signer = auth.signer_from_args(args, args.sender, mono=clock.monotonic, wall=clock.time)
    bus = Bus(open_lcm(args.lcm_url, args.lcm_recv_buf), clock.monotonic, clock.utime)
    pub = CommandPublisher(bus, clock, signer=signer)

    def progress(ex):
        if not args.quiet and (ex.acquired % 10 == 0 or ex.acquired == int(ex.targets.sum())):
            st = ex.status
            el = clock.monotonic() - ex.t_start
            print(f"scan: {ex.acquired}/{int(ex.targets.sum())} tiles, at {st.tile_id}, "
                  f"{el / 60:.1f} simulated min, {len(ex.discovered)} obstacle(s), "
                  f"{ex.replans} replan(s)", flush=True)

    ex = ScanExecutor(pub, args.robot_id, lay, clock, name=args.name, window=args.window,
                      resend_s=args.resend, max_replans=args.max_replans,
                      retry_errors=args.retry_errors, step_timeout_s=args.step_timeout,
                      stop_at_end=not args.keep_open, progress=progress)
    bus.subscribe(channels.channel("RMMT_STATUS", args.robot_id), ex.on_status, S)
    t0 = clock.monotonic()
    rate = getattr(clock, "rate", 1.0)
    try:
        while not ex.finished:
            bus.drain(0.1 / rate)
            ex.tick()
            if ex.phase == "wait" and clock.monotonic() - t0 > args.ready_timeout:
                raise LinkError(f"robot {args.robot_id}'s acquisition daemon not ready after "
                                f"{args.ready_timeout:g} s (no status on "
                                f"{channels.channel('RMMT_STATUS', args.robot_id)})")
    except KeyboardInterrupt:
        ex.abort("interrupted")
    finally:
        bus.close()
    res = ex.result()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    if not args.quiet:
        print(json.dumps({k: v for k, v in res.items() if k not in ("plan", "executed")}))
    if not res["ok"]:
        print(f"error: {res['error']}", file=sys.stderr)
        return 1
    return 0

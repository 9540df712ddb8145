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
from dataclasses import dataclass

import numpy as np

import lcmtypes
from mrobot_common import auth, channels, cliargs, cmdcheck
from mrobot_common.layout import tile_name
from mrobot_common import rmmt_commands as cm

from . import coverage
from .executor_hooks import FleetHooks
from .grid import HEADINGS_DEG, Grid

log = logging.getLogger("host.rmmt.executor")
C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t
SENDER = "rmmt-scan@base"


@dataclass
class Step:
    word: str                        # daemon command word
    code: int
    pose: tuple                      # (x, y, heading) after the command
    acquire: bool
    pose0: tuple | None = None       # (x, y, heading) before it
    seq: int = -1
    sent_t: float | None = None
    accepted: bool = False


class ScanFailed(Exception):
    pass


def _at(shape, rc) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[rc] = True
    return m


class ScanExecutor(FleetHooks):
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

    def _session(self, code, st, now, **fields):
        seq, t = self.session
        if t is None or now - t >= self.resend_s:
            self._scanner(code, seq, **fields)
            self.commands += t is None
            self.resends += t is not None
            self.session = (seq, now)

    def _run(self, st, now):
        if st is None:
            return
        self._account(st, now)
        if self.phase != "run":
            return
        if self.replan_when_idle:
            if self.sent or st.current_cmd_seq != -1 or st.queue_depth:
                return                                    # what was taken runs first
            self.replan_when_idle = False
            self.pose = (st.tile_x, st.tile_y, st.heading_deg)
            self._plan(first=False)
        if st.state == S.STATE_ERROR or (st.state == S.STATE_PAUSED and st.resumable):
            if now - self._last_resume_t > 3 * self.resend_s:
                if self.resumes >= self.retry_errors:
                    raise ScanFailed(f"daemon error: {st.last_error}")
                self.resumes += 1
                self._last_resume_t = now
                log.warning("daemon %s (%s): sending RESUME", "error" if st.state == S.STATE_ERROR
                            else "paused", st.last_error)
                self._scanner(C.CMD_RESUME, self.pub.next_seq())
            return
        for s in self.sent:          # re-send what is not taken yet (taken: rarely, a safety net)
            if now - s.sent_t >= self.resend_s * (1 if not s.accepted else 10):
                self._send(s, now)
                self.resends += 1
        if self.sent and now - self.last_progress_t > self.step_timeout_s:
            raise ScanFailed(f"{self.sent[0].word} (seq {self.sent[0].seq}) not done after "
                             f"{self.step_timeout_s:g} s")
        if (self.steps and len(self.sent) < self.window
                and all(s.accepted for s in self.sent)
                and (self.gate is None or self.gate(self, self.steps[0]))):
            s = self.steps.pop(0)
            s.seq = self.pub.next_seq()
            self.sent.append(s)
            self.commands += 1
            self._send(s, now)
        if not self.steps and not self.sent:
            if self.avoid is not None:                # what the avoided tiles held back
                self.avoid = None
                self._plan(first=False)
                if self.steps:
                    return
            self._finish()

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

    def _refused(self, st, s: Step):
        """The daemon refused a command (its state or the layout): what it had taken runs
        on; then the rest is replanned from where it says the cart is."""
        self.refusals += 1
        self.replans += 1
        log.warning("%s (seq %d) refused: %s; replanning from the daemon's pose", s.word, s.seq,
                    st.last_reject_reason)
        if self.replans > self.max_replans:
            raise ScanFailed(f"{s.word} (seq {s.seq}) refused: {st.last_reject_reason} "
                             f"(more than {self.max_replans} replans)")
        i = self.sent.index(s)
        self.sent = self.sent[:i]                          # taken before it: still to be done
        self.steps.clear()
        self.replan_when_idle = True

    def _done(self, s: Step, now):
        self.pose = s.pose
        self.executed.append(s.word)
        self.last_progress_t = now
        if s.code in cm.TILE_MOVES:
            self.moves += 1
            self.through += s.code in cm.THROUGH
        elif s.code in cm.TURNS:
            self.turns += 1
        if s.acquire:
            self.done[self._rc(s.pose)] = True
            self.acquired += 1
            if self.progress:
                self.progress(self)

    def _blocked(self, st, s: Step):
        b = (st.blocked_tile_x, st.blocked_tile_y)
        self.discovered.append(b)
        log.warning("%s (seq %d) blocked: obstacle on %s (%s); replanning from %s",
                    s.word, s.seq, self._name(b), st.blocked_reason,
                    self._name((st.tile_x, st.tile_y)))
        if self.layout.in_bounds(*b):
            r, c = self._rc(b)
            self.free[r, c] = False
            self._forbid_turns_around((r, c))
        self.pose = (st.tile_x, st.tile_y, st.heading_deg)
        self.sent.clear()
        self.steps.clear()
        self.replans += 1
        if self.replans > self.max_replans:
            raise ScanFailed(f"more than {self.max_replans} replans")
        self._plan(first=False)

    def _forbid_turns_around(self, rc):
        r, c = rc
        self.no_turn[max(0, r - 1):r + 2, max(0, c - 1):c + 2] = True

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

    # -- planning ---------------------------------------------------------------------------
    def _plan(self, first: bool):
        x, y, h = self.pose
        if not self.layout.is_free(x, y):
            raise ScanFailed(f"the daemon's tile {self._name((x, y))} is not free floor")
        grid = Grid(self.free, self._rc((x, y)), float(h))
        if first:
            self.targets = self.free & coverage.reachable(self.free, grid.start)
            if self.assigned is not None:
                self.targets &= self.assigned
        tg = self.targets & self.free & ~self.done
        if self.avoid is not None:
            grid = Grid(self.free & ~self.avoid | _at(self.free.shape, grid.start), grid.start, float(h))
        p = coverage.plan(grid, tg & grid.free, with_bounds=first,
                          no_turn=self.no_turn if self.no_turn.any() else None)
        if first:
            self.first_plan = p.report()
            self.first_plan["unreachable"] = [self._xy(t) for t in p.unreachable]
        self.steps = []
        for i, (cmd, acq) in enumerate(zip([None] + p.commands, p.acquire)):
            if cmd is None and not acq:
                continue
            word = coverage.DAEMON_WORDS[(cmd, bool(acq) if cmd in (None, "f", "b") else False)]
            pose = (*self._xy(p.tiles[i]), HEADINGS_DEG[p.headings[i]])
            pose0 = (*self._xy(p.tiles[max(0, i - 1)]), HEADINGS_DEG[p.headings[max(0, i - 1)]])
            self.steps.append(Step(word, cm.code_of(word), pose, bool(acq), pose0))
        log.info("%s: %d commands for %d tiles (%d moves, %d turns) from %s heading %d",
                 "plan" if first else f"replan {self.replans}", len(self.steps), int(tg.sum()),
                 p.moves, p.turns, self._name((x, y)), h)

    # -- coordinates ------------------------------------------------------------------------
    def _rc(self, xy) -> tuple[int, int]:
        return self.ny - 1 - int(xy[1]), int(xy[0])

    def _xy(self, rc) -> tuple[int, int]:
        return int(rc[1]), int(self.ny - 1 - rc[0])

    @staticmethod
    def _name(xy) -> str:
        return tile_name(*xy) if min(xy) >= 0 else str(tuple(xy))

    # -- report -----------------------------------------------------------------------------
    def result(self) -> dict:
        targets = int(self.targets.sum()) if self.targets is not None else 0
        sim_s = (self.t_end - self.t_start) if self.t_start is not None and self.t_end else None
        return {"ok": self.phase == "done", "error": self.error, "scan": self.name,
                "layout": self.layout.name, "targets": targets, "acquired": self.acquired,
                "skipped": [list(t) for t in self.skipped],
                "skipped_names": [self._name(t) for t in self.skipped],
                "obstacles": [list(t) for t in self.discovered],
                "obstacle_names": [self._name(t) for t in self.discovered],
                "replans": self.replans, "refusals": self.refusals,
                "moves": self.moves, "turns": self.turns,
                "moves_through": self.through, "commands": self.commands,
                "resends": self.resends, "resumes": self.resumes,
                "simulated_s": round(sim_s, 1) if sim_s is not None else None,
                "plan": self.first_plan, "executed": list(self.executed)}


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

"""The Scanner page's side of the console: the RMMT carts' status and samples, their
operator commands, one operator in control per cart, the dead-man, the autonomous scan.

:class:`ScannerView` folds ``R<id>_RMMT_STATUS``, ``R<id>_TILE_SAMPLE`` and
``R<id>_RMMT_LINK`` into one slot per cart (latest wins; samples are kept in order,
each tile's 8 level means, for the localisation window). :class:`ScannerDesk` takes
the page's commands: every one is an ``rmmt_cmd_t`` through the console's one
publisher (:meth:`host.console.commands.CommandPublisher.scanner`), only from the page
holding ``scanner:R<id>`` (a stop from any page: stopping never needs control). The
dead-man of ``scanner:R<id>``: CMD_STOP to the cart, re-sent until its status shows it
done, and any autonomous scan the page started is aborted. Releasing control does the
same (release means stop: the queue is dropped, nothing runs with nobody in control).

Every command sent waits for the daemon's verdict in its status (``last_reject_seq``,
``last_accepted_seq``): a refusal becomes an event in words with what to do next
(:func:`explain`: "no scan open: press Start scan"), and no verdict within
:data:`VERDICT_WAIT_S` says so too.
"""
from __future__ import annotations

import logging
import math
import sqlite3

import lcmtypes
from mrobot_common import channels
from mrobot_common import rmmt_commands as cm

from .history import levels_of, load_samples

log = logging.getLogger("host.console.scanner")

C = lcmtypes.rmmt_cmd_t
S = lcmtypes.rmmt_status_t

STATE_NAMES = {S.STATE_IDLE: "idle", S.STATE_READY: "ready", S.STATE_MOVING: "moving",
               S.STATE_TURNING: "turning", S.STATE_SETTLING: "settling",
               S.STATE_TRIGGERING: "triggering", S.STATE_READING: "reading",
               S.STATE_PAUSED: "paused", S.STATE_ERROR: "error"}
MODE_NAMES = {S.MODE_NONE: "none", S.MODE_ACQUISITION: "data acquisition",
              S.MODE_ADJUSTMENT: "navigation adjustment"}
LINKS = {0: "down", 1: "connecting", 2: "up", 3: "error"}
#: what the page may send (the daemon's command words); a stop needs no control
PAGE_WORDS = {"forward", "backward", "turn-left", "turn-right", "nudge-left", "nudge-right",
              "nudge-forward", "nudge-backward", "acquire", "move-forward", "move-backward",
              "start", "pause", "resume", "stop"}
STOP_RESEND_S = 0.5
STOP_GIVE_UP_S = 10.0
VERDICT_WAIT_S = 3.0
#: the daemon's refusal (a part of it) -> what the operator reads: the state, what to do
HINTS = [
    ("no scan open", "no scan open: press Start scan"),
    ("tile is unknown", "the cart's tile is unknown: start rmmt_daq with --start-tile, or set it"),
    ("no robot state", "no robot state from onboard.arcosd: check that arcosd runs and the "
                       "robot's link is up"),
    ("data board link is down", "the DIO board's link is down: check its cable (rmmt_daq --dio)"),
    ("interface box link is down", "the interface box's link is down: check its serial cable"),
    ("not free floor", "{reason}: turn (l, r) or nudge first"),
    ("queue full", "{reason}: wait for the queued commands to run"),
    ("a command is running", "{reason}: wait until the cart stands"),
    ("authentication", "the cart's daemon refuses the console's signature ({reason}): start "
                       "the console with the team's key file"),
]


def explain(reason: str) -> str:
    """A daemon's refusal in words, with what to do next."""
    for key, hint in HINTS:
        if key in reason:
            return hint.format(reason=reason)
    return reason or "no reason given"


def resource(robot_id: int) -> str:
    return f"scanner:R{robot_id}"


def _refusal_words(status) -> str | None:
    """The daemon's latest refusal (whoever sent the command) in words, or None."""
    if not status or not status["rejected"]:
        return None
    return f"{status['rejected']} refused; the last: {explain(status['last_reject'])}"


def _f(v, nd=3):
    return round(v, nd) if v is not None and math.isfinite(v) else None


class ScannerView:
    def __init__(self, bus, clock):
        self.clock = clock
        self.carts: dict[int, dict] = {}
        self.samples: dict[int, list] = {}
        self.bad = 0
        self.reloaded: set[int] = set()     # carts whose samples were replaced (from the dataset)
        sub = bus.subscribe
        sub(channels.get("RMMT_STATUS").regex(), self._on_status)
        sub(channels.get("TILE_SAMPLE").regex(), self._on_sample)
        sub(channels.get("RMMT_LINK").regex(), self._on_link)
        self.on_new_cart = None

    def _cart(self, ch, msg_id):
        entry = channels.lookup(ch)
        rid = entry[1] if entry else None
        if rid is None or msg_id != rid:
            self.bad += 1
            return None
        c = self.carts.get(rid)
        if c is None:
            c = self.carts[rid] = {"id": rid, "status": None, "links": {}, "seen": None}
            self.samples[rid] = []
            if self.on_new_cart:
                self.on_new_cart(rid)
        return c

    def _on_status(self, ch, m):
        c = self._cart(ch, m.robot_id)
        if c is None:
            return
        c["raw"] = m
        c["seen"] = self.clock.monotonic()
        if "history" not in c and m.dataset_path:
            self._load_history(c, m.dataset_path)
        c["status"] = {
            "state": STATE_NAMES.get(m.state, str(m.state)), "ready": bool(m.ready),
            "mode": MODE_NAMES.get(m.mode, str(m.mode)), "scan_open": bool(m.scan_open),
            "resumable": bool(m.resumable), "scan": m.scan_name, "layout": m.layout_name,
            "dataset": m.dataset_path, "tile": [m.tile_x, m.tile_y], "tile_id": m.tile_id,
            "heading_deg": m.heading_deg, "pose_known": bool(m.pose_known),
            "cart": [_f(m.cart_x_m), _f(m.cart_y_m), _f(m.cart_theta_rad)],
            "tiles_registered": m.tiles_registered, "tiles_total": m.tiles_total,
            "samples": m.samples_recorded, "queue": m.queue_depth,
            "current": cm.name(m.current_cmd) if m.current_cmd else None,
            "last_done_seq": m.last_done_seq, "rejected": m.cmds_rejected,
            "last_reject": m.last_reject_reason,
            "last_sample": None if not m.last_sample_utime else {
                "tile": [m.last_sample_tile_x, m.last_sample_tile_y], "valid": m.last_sample_valid,
                "mean_c": _f(m.last_sample_mean_c, 2), "min_c": _f(m.last_sample_min_c, 2),
                "max_c": _f(m.last_sample_max_c, 2), "settle_s": _f(m.last_settle_s, 2),
                "utime": m.last_sample_utime},
            "box": LINKS.get(m.box_state, str(m.box_state)), "box_id": m.box_id,
            "dio": LINKS.get(m.dio_state, str(m.dio_state)),
            "robot_state": LINKS.get(m.robot_state, str(m.robot_state)),
            "box_bad": m.box_replies_bad, "underruns": m.dio_underruns,
            "obstacles": m.obstacles, "blocked": [m.blocked_tile_x, m.blocked_tile_y]
            if m.obstacles else None, "errors": m.errors, "last_error": m.last_error}

    def _on_sample(self, ch, m):
        c = self._cart(ch, m.robot_id)
        if c is None:
            return
        t = list(m.temperature_c)
        levels = levels_of(t)
        self.samples[m.robot_id].append({
            "n": len(self.samples[m.robot_id]), "tile": [m.tile_col, m.tile_row],
            "tile_id": m.tile_id, "heading_deg": round(math.degrees(m.heading_rad)) % 360,
            "levels": levels, "valid": sum(1 for v in t if math.isfinite(v)), "utime": m.utime})

    def _load_history(self, c, path):
        """The samples registered before this console heard the cart, from its dataset."""
        rid = c["id"]
        try:
            hist = load_samples(path)
        except (OSError, sqlite3.Error) as e:
            c["history"] = (f"dataset not readable here ({e}): the map shows the samples "
                            f"heard since the console started")
            log.info("R%d: %s", rid, c["history"])
            return
        seen = {(h["utime"], tuple(h["tile"])) for h in hist}
        merged = hist + [x for x in self.samples[rid] if (x["utime"], tuple(x["tile"])) not in seen]
        for i, x in enumerate(merged):
            x["n"] = i
        self.samples[rid] = merged
        self.reloaded.add(rid)
        c["history"] = f"{len(hist)} samples from the dataset {path}"
        log.info("R%d: %s", rid, c["history"])

    def _on_link(self, ch, m):
        c = self._cart(ch, m.robot_id)
        if c is not None:
            c["links"][m.link_name] = {"state": LINKS.get(m.state, str(m.state)),
                                       "error": m.last_error}

    def snapshot(self, team=None) -> dict:
        now = self.clock.monotonic()
        out = {}
        for rid, c in sorted(self.carts.items()):
            d = {"id": rid, "status": c["status"], "links": dict(c["links"]),
                 "samples": len(self.samples[rid]), "history": c.get("history"),
                 "age": round(now - c["seen"], 2) if c["seen"] is not None else None,
                 "refusal": _refusal_words(c["status"])}
            slot = team.robots.get(rid) if team is not None else None
            if slot is not None:
                st = slot.state
                d["battery_v"] = _f(st["battery_v"], 2) if st else None
                d["arcos"] = slot.links.get("arcos", {}).get("state") if slot.links else None
                d["truth"] = [_f(v) for v in (slot.truth["x"], slot.truth["y"], slot.truth["th"])] \
                    if slot.truth else None
            out[str(rid)] = d
        return out


class ScannerDesk:
    """Commands, control and the autonomous scan of the carts (one per robot)."""

    def __init__(self, core, layout=None):
        self.core = core
        self.layout = layout
        self.clock = core.data_clock              # the daemons' time: verdicts, stops
        self.view = ScannerView(core.bus, self.clock)
        self.view.on_new_cart = self.add_cart
        self.stops: dict[int, dict] = {}          # robot -> pending dead-man stop
        self.scans: dict[int, object] = {}        # robot -> ScanExecutor
        self.scan_results: dict[int, dict] = {}
        self.waiting: dict[tuple[int, int], dict] = {}   # (robot, seq) -> command sent
        self.refusals: dict[int, tuple] = {}      # robot -> (latest refusal in words, the
        #                                           daemon's refusal count then)
        core.bus.subscribe(channels.get("RMMT_STATUS").regex(), self._feed_scan)

    def add_cart(self, rid: int):
        res = resource(rid)
        if res not in self.core.arbiter.actions:
            self.core.arbiter.add_resource(res, self._lost)

    # -- client messages -------------------------------------------------------------
    def command(self, cid: str, data: dict) -> dict:
        rid, word = data.get("robot"), data.get("cmd")
        if not isinstance(rid, int) or rid not in self.view.carts:
            return self._bad(f"no scanner robot {rid!r}")
        if word not in PAGE_WORDS:
            return self._bad(f"unknown scanner command {word!r}")
        if word != "stop" and not self.core.arbiter.may_command(cid, resource(rid)):
            return {"type": "reply", "ok": False,
                    "text": f"take control of {resource(rid)} to command it (you are watching)"}
        if rid in self.scans and not self.scans[rid].finished and word != "stop":
            return {"type": "reply", "ok": False,
                    "text": "an autonomous scan is running: stop it first"}
        fields = {}
        if word == "start":
            name = data.get("argument") or ""
            if not isinstance(name, str) or len(name) > 64:
                return self._bad("scan name must be a string of at most 64 characters")
            fields["argument"] = name
        code = cm.code_of(word)
        seq = self.core.commands.next_seq()
        self.core.commands.scanner(rid, code, seq, **fields)
        self.waiting[(rid, seq)] = {"word": word, "sent": self.clock.monotonic(),
                                    "by": self.core._name(cid)}
        if word == "stop" and rid in self.scans:
            self.scans[rid].abort("stop from the console")
        return {"type": "reply", "ok": True, "text": f"{word} sent to R{rid} (waiting for its "
                                                    f"daemon)", "seq": seq}

    def autoscan(self, cid: str, data: dict) -> dict:
        from host.rmmt.executor import ScanExecutor
        rid, action = data.get("robot"), data.get("action")
        if not isinstance(rid, int) or rid not in self.view.carts:
            return self._bad(f"no scanner robot {rid!r}")
        if action not in ("start", "stop"):
            return self._bad(f"autoscan action must be start or stop, got {action!r}")
        running = rid in self.scans and not self.scans[rid].finished
        if action == "stop":
            if running:
                self.scans[rid].abort("stopped from the console")
            return {"type": "reply", "ok": running,
                    "text": "autonomous scan stopped" if running else "no autonomous scan running"}
        if not self.core.arbiter.may_command(cid, resource(rid)):
            return {"type": "reply", "ok": False, "text": f"take control of {resource(rid)} first"}
        if self.layout is None:
            return {"type": "reply", "ok": False,
                    "text": "the console has no layout (--layout): cannot plan a scan"}
        if running:
            return {"type": "reply", "ok": False, "text": "an autonomous scan is already running"}
        name = data.get("name") or f"{self.layout.name}-auto"
        ex = ScanExecutor(self.core.commands, rid, self.layout, self.clock,
                          name=str(name)[:64])
        st = self.view.carts[rid].get("raw")
        if st is not None:
            ex.status = st
        self.scans[rid] = ex
        self.core.event(f"{self.core._name(cid)} started an autonomous scan of "
                        f"{self.layout.name} on R{rid}")
        ex.tick()
        return {"type": "reply", "ok": True, "text": f"autonomous scan {ex.name} started"}

    def _bad(self, text):
        return self.core.refuse("bad field", text)

    # -- dead-man and release -----------------------------------------------------------
    def _lost(self, res, cid, reason):
        self.core.event(f"dead-man: {self.core._name(cid)} lost control of {res} ({reason}): "
                        f"stopping the cart")
        self.stop_cart(int(res.split(":R", 1)[1]), f"dead-man ({reason})")

    def released(self, res, cid):
        """Release means stop: the cart's queue is dropped and the cart stopped."""
        self.core.event(f"{self.core._name(cid)} released {res}: stopping the cart, its "
                        f"queued commands dropped")
        self.stop_cart(int(res.split(":R", 1)[1]), "control released")

    def stop_cart(self, rid: int, why: str):
        """CMD_STOP now, re-sent until the cart's status shows it done; an autonomous scan
        is aborted."""
        ex = self.scans.get(rid)
        if ex is not None and not ex.finished:
            ex.abort(why)
        seq = self.core.commands.next_seq()
        self.core.commands.scanner(rid, C.CMD_STOP, seq)
        now = self.clock.monotonic()
        self.stops[rid] = {"seq": seq, "sent": now, "since": now}

    # -- periodic ------------------------------------------------------------------------
    def tick(self):
        now = self.clock.monotonic()
        self._no_verdicts(now)
        for rid, p in list(self.stops.items()):
            c = self.view.carts.get(rid, {}).get("raw")
            if c is not None and c.last_done_seq >= p["seq"]:
                del self.stops[rid]
            elif now - p["since"] > STOP_GIVE_UP_S:
                self.core.event(f"R{rid}: the cart's daemon never confirmed the stop")
                del self.stops[rid]
            elif now - p["sent"] >= STOP_RESEND_S:
                self.core.commands.scanner(rid, C.CMD_STOP, p["seq"])
                p["sent"] = now
        for rid, ex in list(self.scans.items()):
            if not ex.finished:
                ex.tick()
            elif rid not in self.scan_results:
                self.scan_results[rid] = ex.result()
                r = self.scan_results[rid]
                self.core.event(f"R{rid}: autonomous scan {'done' if r['ok'] else 'ended'}: "
                                f"{r['acquired']}/{r['targets']} tiles, {len(r['obstacles'])} "
                                f"obstacle(s){'' if r['ok'] else ': ' + r['error']}")

    def _verdicts(self, m):
        """The daemon's verdict on the commands sent to it (from its status)."""
        for (rid, seq), w in list(self.waiting.items()):
            if rid != m.robot_id:
                continue
            if m.last_reject_seq == seq:
                del self.waiting[(rid, seq)]
                self._refused(rid, f"R{rid} refused {w['word']} (from {w['by']}): "
                                   f"{explain(m.last_reject_reason)}")
            elif max(m.last_accepted_seq, m.last_done_seq, m.last_aborted_seq) >= seq:
                del self.waiting[(rid, seq)]

    def _no_verdicts(self, now):
        for (rid, seq), w in list(self.waiting.items()):
            if now - w["sent"] < VERDICT_WAIT_S:
                continue
            del self.waiting[(rid, seq)]
            c = self.view.carts.get(rid) or {}
            if c.get("seen") is None or now - c["seen"] > VERDICT_WAIT_S:
                why = "its status is not arriving: is onboard.rmmt_daq running?"
            elif not self.core.commands.signed:
                why = "the console is unsigned: start it with the team's key file"
            else:
                why = "the command may not have reached it (see its R<id>_DAQ_AUTH)"
            self._refused(rid, f"R{rid}: no answer to {w['word']} from the cart's daemon in "
                               f"{VERDICT_WAIT_S:g} s: {why}")

    def _refused(self, rid, text):
        """A refusal (or no verdict) of a command to cart ``rid``: an event, and the
        cart's panel shows it until the next one."""
        raw = self.view.carts.get(rid, {}).get("raw")
        self.refusals[rid] = (text, raw.cmds_rejected if raw is not None else 0)
        self.core.event(text)

    def _feed_scan(self, ch, m):
        if m.robot_id in self.view.carts:
            self._verdicts(m)
        ex = self.scans.get(m.robot_id)
        if ex is not None and not ex.finished:
            ex.on_status(ch, m)

    def snapshot(self) -> dict:
        snap = self.view.snapshot(self.core.view)
        for rid, (text, count) in self.refusals.items():
            d = snap.get(str(rid))
            st = d and d["status"]
            if d is not None and not (st and st["rejected"] > count):   # else the daemon's is newer
                d["refusal"] = text
        for rid, ex in self.scans.items():
            d = snap.get(str(rid))
            if d is None:
                continue
            r = self.scan_results.get(rid) or {}
            d["autoscan"] = {"phase": ex.phase, "name": ex.name, "acquired": ex.acquired,
                             "targets": int(ex.targets.sum()) if ex.targets is not None else None,
                             "obstacles": [list(t) for t in ex.discovered],
                             "replans": ex.replans, "error": ex.error,
                             "skipped": r.get("skipped_names")}
        return snap

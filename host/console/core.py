"""The console's injectable core: team view, control arbiter, stop-all, clients.

No networking here: the web layer (:mod:`host.console.server`) feeds it client
messages (dicts decoded from the WebSocket) and sends back what it returns, and
calls the ``tick_*`` methods on timers. Tests drive it with a ``memq://`` bus and
a :class:`~mrobot_common.daemon.FakeClock`.

Client -> core messages (``type``):

- ``hb``: heartbeat (every ``heartbeat_s``; the dead-man watches it);
- ``take`` / ``release`` ``{resource}``: ask for or give up control (releasing a cart
  stops it);
- ``handover`` ``{resource, to}``: give control to another page with the token;
- ``stop_all``: engage stop-all (any page may: stopping never needs control);
- ``resume_all``: release stop-all (only the holder of ``team``);
- ``rmmt`` ``{robot, cmd, argument?}``: a scanner command (a daemon command word;
  only from the holder of ``scanner:R<id>``, a ``stop`` from anyone);
- ``autoscan`` ``{robot, action: start|stop, name?}``: the autonomous scan of the
  console's layout run by the console (needs control of ``scanner:R<id>``).

Every message is checked first (:mod:`host.console.messages`: known type, fields,
types and ranges); only a page that may control (the server saw the console's token or
a session made from it, :mod:`host.console.access`) may send anything but ``hb``.
Refusals are counted by reason (``rejects``, in the snapshot) and answered in words.

Core -> client: ``welcome`` (client id, heartbeat period, timeout), ``reply``
(``ok``, ``text``) and, from the server's broadcast, ``snapshot`` (the team,
control holders, stop-all state, recent events, the scanner carts, camera frames) and
``samples`` (each cart's new tile samples, in order, never dropped).
"""
from __future__ import annotations

import logging
import secrets
from collections import Counter, deque
from dataclasses import dataclass

from .camera import CameraView
from .commands import CommandPublisher
from .control import ControlArbiter
from .messages import Refused, check, decode
from .scanner import ScannerDesk
from .stopcheck import StopCheck
from .teamview import TeamView

log = logging.getLogger("host.console")

TEAM = "team"
NO_TOKEN = ("watching only: this page has not got the console's token (open the address "
            "with ?token= that the console printed at start)")


@dataclass
class Settings:
    snapshot_hz: float = 20.0          # team snapshots per second to each page (states come at 10 Hz)
    heartbeat_s: float = 0.25          # how often pages send a heartbeat
    heartbeat_timeout_s: float = 1.0   # dead-man: control lost after this silence
    stop_repeat_hz: float = 10.0       # stop-all re-sent this often (the planner commands at 5 Hz)
    stale_s: float = 1.0               # a robot's data older than this is shown stale


class ConsoleCore:
    def __init__(self, bus, clock, settings: Settings | None = None, team=None,
                 publisher: CommandPublisher | None = None, layout=None, scanners=(),
                 data_clock=None):
        self.bus = bus
        self.clock = clock                          # the console's own timers (people)
        self.data_clock = data_clock or clock       # ages of the robots' data (dataclock.py)
        self.settings = settings or Settings()
        self.view = TeamView(bus, self.data_clock, team, self.settings.stale_s)
        self.commands = publisher or CommandPublisher(bus, clock)
        self.arbiter = ControlArbiter(clock, self.settings.heartbeat_timeout_s)
        self.arbiter.add_resource(TEAM, self._team_lost)
        self.stop = {"engaged": False, "by": None, "since_utime": None, "rounds": 0}
        self.events: deque = deque(maxlen=12)
        self._event_seq = 0
        self._client_seq = 0
        self.bad_client_messages = 0
        self.rejects: Counter = Counter()          # refused page messages by reason
        self.may_control: set[str] = set()
        self.boot = secrets.token_hex(4)           # pages see a restart of the console
        self.layout = layout
        self.scanner = ScannerDesk(self, layout)
        for rid in scanners:
            self.scanner.add_cart(rid)
        self.camera = CameraView(bus, clock)
        self.stopcheck = StopCheck(bus, self.data_clock, self.view, self.commands.sender)

    # -- events ----------------------------------------------------------------
    def event(self, text: str) -> None:
        self._event_seq += 1
        self.events.append({"n": self._event_seq, "utime": self.clock.utime(), "text": text})
        log.info("%s", text)

    # -- clients ---------------------------------------------------------------
    def new_client(self, name: str = "", may_control: bool = False) -> str:
        """A page connected; ``may_control``: it showed the console's token."""
        self._client_seq += 1
        cid = f"c{self._client_seq}"
        self.arbiter.connect(cid, f"{name} #{self._client_seq}" if name else cid)
        if may_control:
            self.may_control.add(cid)
        return cid

    def welcome(self, cid: str) -> dict:
        s = self.settings
        return {"type": "welcome", "client": cid, "heartbeat_s": s.heartbeat_s,
                "timeout_s": s.heartbeat_timeout_s, "snapshot_hz": s.snapshot_hz,
                "stale_s": s.stale_s, "boot": self.boot, "may_control": cid in self.may_control,
                "name": self._name(cid), "signed": self.commands.signed}

    def client_gone(self, cid: str) -> None:
        self.may_control.discard(cid)
        self.arbiter.disconnect(cid)

    def refuse(self, reason: str, text: str) -> dict:
        self.bad_client_messages += 1
        self.rejects[reason] += 1
        return {"type": "reply", "ok": False, "text": text, "reason": reason}

    def on_client_text(self, cid: str, text) -> dict | None:
        """One WebSocket frame (``None``: not a text frame); returns the reply."""
        try:
            data = decode(text)
        except Refused as e:
            return self.refuse(e.reason, e.text)
        return self.on_client_message(cid, data)

    def on_client_message(self, cid: str, data) -> dict | None:
        """Handle one decoded client message; returns the reply (None for heartbeats)."""
        try:
            check(data)
        except Refused as e:
            return self.refuse(e.reason, e.text)
        kind = data["type"]
        self.arbiter.heartbeat(cid)          # any message proves the page is alive
        if kind == "hb":
            return None
        if cid not in self.may_control:
            return self.refuse("no token", NO_TOKEN)
        return getattr(self, "_on_" + kind)(cid, data)      # every type of messages.SCHEMA

    def _on_take(self, cid, data):
        res = data["resource"]
        if res not in self.arbiter.actions:
            return self.refuse("bad field", f"unknown resource {res!r}")
        ok, holder = self.arbiter.request(cid, res)
        if ok:
            self.event(f"{self._name(cid)} took control of {res}")
            return {"type": "reply", "ok": True, "text": f"you control {res}"}
        return {"type": "reply", "ok": False,
                "text": f"{res} is controlled by {self._name(holder)}; watching"}

    def _on_release(self, cid, data):
        res = data["resource"]
        ok = self.arbiter.release(cid, res)
        if ok and res.startswith("scanner:"):
            self.scanner.released(res, cid)           # release means stop
        elif ok:
            self.event(f"{self._name(cid)} released {res}")
        return {"type": "reply", "ok": ok,
                "text": f"released {res}" if ok else f"you do not control {res}"}

    def _on_handover(self, cid, data):
        """An explicit hand-over to a named operator's page (instead of release = stop)."""
        res, to = data["resource"], data["to"]
        if to not in self.may_control:
            return self.refuse("bad field", f"{self._name(to)} cannot take control (no token)")
        why = self.arbiter.handover(cid, res, to)
        if why is not None:
            return {"type": "reply", "ok": False, "text": why}
        self.event(f"{self._name(cid)} handed {res} over to {self._name(to)} (whose page now "
                   f"holds the dead-man)")
        return {"type": "reply", "ok": True, "text": f"{res} handed over to {self._name(to)}"}

    def _on_stop_all(self, cid, data):
        self.engage_stop_all(self._name(cid))
        return {"type": "reply", "ok": True, "text": "stop-all engaged"}

    def _on_resume_all(self, cid, data):
        if not self.arbiter.may_command(cid, TEAM):
            return {"type": "reply", "ok": False,
                    "text": "take control of the team to release stop-all"}
        self.release_stop_all(self._name(cid))
        return {"type": "reply", "ok": True, "text": "stop-all released"}

    def _on_rmmt(self, cid, data):
        return self.scanner.command(cid, data)

    def _on_autoscan(self, cid, data):
        return self.scanner.autoscan(cid, data)

    def _name(self, cid: str | None) -> str:
        c = self.arbiter.clients.get(cid) if cid else None
        return c.name if c else str(cid)

    # -- stop-all ----------------------------------------------------------------
    def engage_stop_all(self, by: str) -> None:
        if not self.stop["engaged"]:
            self.stop.update(engaged=True, by=by, since_utime=self.clock.utime())
            self.stopcheck.stop_began()
            self.event(f"stop-all engaged by {by}")
        self.tick_stop()

    def release_stop_all(self, by: str) -> None:
        if self.stop["engaged"]:
            self.stop.update(engaged=False, by=None, since_utime=None)
            self.stopcheck.stop_ended()
            self.event(f"stop-all released by {by}")

    def tick_stop(self) -> int:
        """While stop-all is engaged: a stop to every known robot. Returns robots stopped."""
        if not self.stop["engaged"]:
            return 0
        ids = self.view.robot_ids()
        for rid in ids:
            self.commands.stop_robot(rid)
        self.stop["rounds"] += 1
        return len(ids)

    def _stop_state(self) -> dict:
        """Stop-all as sent, and as the robots report it: ``done`` only when every robot
        known is at rest on its own state (the others listed with the reason)."""
        st = dict(self.stop)
        if st["engaged"]:
            ids = self.view.robot_ids()
            st.update(self.stopcheck.summary(ids, self.settings.stale_s))
            st["done"] = bool(ids) and not st["not_stopped"]
        return st

    def _team_lost(self, resource, cid, reason):
        self.event(f"dead-man: {self._name(cid)} lost control of {resource} ({reason})")
        self.engage_stop_all(f"dead-man ({reason})")

    # -- periodic ----------------------------------------------------------------
    def tick_deadman(self):
        lost = self.arbiter.check()
        self.scanner.tick()
        return lost

    def snapshot(self) -> dict:
        snap = self.view.snapshot()
        snap["type"] = "snapshot"
        snap["control"] = {r: {"client": c, "name": self._name(c)}
                           for r, c in self.arbiter.holders.items()}
        snap["stop_all"] = self._stop_state()
        ids = self.view.robot_ids()
        snap["rejecting"] = {str(r): t for r in ids if (t := self.stopcheck.rejecting(r))}
        snap["events"] = list(self.events)
        snap["commands_sent"] = sum(self.commands.sent.values())
        snap["rejects"] = dict(self.rejects)
        snap["pages"] = [{"client": c, "name": self._name(c)} for c in sorted(self.may_control)]
        snap["signed"] = self.commands.signed
        snap["scanner"] = self.scanner.snapshot()
        snap["camera"] = self.camera.snapshot()
        return snap

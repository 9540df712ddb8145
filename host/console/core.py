"""The console's injectable core: team view, control arbiter, stop-all, clients.

No networking here: the web layer (:mod:`host.console.server`) feeds it client
messages (dicts decoded from the WebSocket) and sends back what it returns, and
calls the ``tick_*`` methods on timers. Tests drive it with a ``memq://`` bus and
a :class:`~mrobot_common.daemon.FakeClock`.

Client -> core messages (``type``):

- ``hb``: heartbeat (every ``heartbeat_s``; the dead-man watches it);
- ``take`` / ``release`` ``{resource}``: ask for or give up control;
- ``stop_all``: engage stop-all (any page may: stopping never needs control);
- ``resume_all``: release stop-all (only the holder of ``team``);
- ``rmmt`` ``{robot, cmd, argument?}``: a scanner command (a daemon command word;
  only from the holder of ``scanner:R<id>``, a ``stop`` from anyone);
- ``autoscan`` ``{robot, action: start|stop, name?}``: the autonomous scan of the
  console's layout run by the console (needs control of ``scanner:R<id>``).

Core -> client: ``welcome`` (client id, heartbeat period, timeout), ``reply``
(``ok``, ``text``) and, from the server's broadcast, ``snapshot`` (the team,
control holders, stop-all state, recent events, the scanner carts, camera frames) and
``samples`` (each cart's new tile samples, in order, never dropped).
"""
from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass

from .camera import CameraView
from .commands import CommandPublisher
from .control import ControlArbiter
from .scanner import ScannerDesk
from .teamview import TeamView

log = logging.getLogger("host.console")

TEAM = "team"


@dataclass
class Settings:
    snapshot_hz: float = 20.0          # team snapshots per second to each page (states come at 10 Hz)
    heartbeat_s: float = 0.25          # how often pages send a heartbeat
    heartbeat_timeout_s: float = 1.0   # dead-man: control lost after this silence
    stop_repeat_hz: float = 10.0       # stop-all re-sent this often (the planner commands at 5 Hz)
    stale_s: float = 1.0               # a robot's data older than this is shown stale


class ConsoleCore:
    def __init__(self, bus, clock, settings: Settings | None = None, team=None,
                 publisher: CommandPublisher | None = None, layout=None, scanners=()):
        self.bus = bus
        self.clock = clock
        self.settings = settings or Settings()
        self.view = TeamView(bus, clock, team, self.settings.stale_s)
        self.commands = publisher or CommandPublisher(bus, clock)
        self.arbiter = ControlArbiter(clock, self.settings.heartbeat_timeout_s)
        self.arbiter.add_resource(TEAM, self._team_lost)
        self.stop = {"engaged": False, "by": None, "since_utime": None, "rounds": 0}
        self.events: deque = deque(maxlen=12)
        self._event_seq = 0
        self._client_seq = 0
        self.bad_client_messages = 0
        self.layout = layout
        self.scanner = ScannerDesk(self, layout)
        for rid in scanners:
            self.scanner.add_cart(rid)
        self.camera = CameraView(bus, clock)

    # -- events ----------------------------------------------------------------
    def event(self, text: str) -> None:
        self._event_seq += 1
        self.events.append({"n": self._event_seq, "utime": self.clock.utime(), "text": text})
        log.info("%s", text)

    # -- clients ---------------------------------------------------------------
    def new_client(self, name: str = "") -> str:
        self._client_seq += 1
        cid = f"c{self._client_seq}"
        self.arbiter.connect(cid, f"{name} #{self._client_seq}" if name else cid)
        return cid

    def welcome(self, cid: str) -> dict:
        s = self.settings
        return {"type": "welcome", "client": cid, "heartbeat_s": s.heartbeat_s,
                "timeout_s": s.heartbeat_timeout_s, "snapshot_hz": s.snapshot_hz}

    def client_gone(self, cid: str) -> None:
        self.arbiter.disconnect(cid)

    def on_client_message(self, cid: str, data) -> dict | None:
        """Handle one decoded client message; returns the reply (None for heartbeats)."""
        if not isinstance(data, dict) or not isinstance(data.get("type"), str):
            self.bad_client_messages += 1
            return {"type": "reply", "ok": False, "text": "malformed message"}
        kind = data["type"]
        self.arbiter.heartbeat(cid)          # any message proves the page is alive
        if kind == "hb":
            return None
        if kind in ("take", "release"):
            res = data.get("resource")
            if res not in self.arbiter.actions:
                self.bad_client_messages += 1
                return {"type": "reply", "ok": False, "text": f"unknown resource {res!r}"}
            if kind == "take":
                ok, holder = self.arbiter.request(cid, res)
                if ok:
                    self.event(f"{self._name(cid)} took control of {res}")
                    return {"type": "reply", "ok": True, "text": f"you control {res}"}
                return {"type": "reply", "ok": False,
                        "text": f"{res} is controlled by {self._name(holder)}; watching"}
            ok = self.arbiter.release(cid, res)
            if ok:
                self.event(f"{self._name(cid)} released {res}")
            return {"type": "reply", "ok": ok,
                    "text": f"released {res}" if ok else f"you do not control {res}"}
        if kind == "stop_all":
            self.engage_stop_all(self._name(cid))
            return {"type": "reply", "ok": True, "text": "stop-all engaged"}
        if kind == "rmmt":
            return self.scanner.command(cid, data)
        if kind == "autoscan":
            return self.scanner.autoscan(cid, data)
        if kind == "resume_all":
            if not self.arbiter.may_command(cid, TEAM):
                return {"type": "reply", "ok": False,
                        "text": "take control of the team to release stop-all"}
            self.release_stop_all(self._name(cid))
            return {"type": "reply", "ok": True, "text": "stop-all released"}
        self.bad_client_messages += 1
        return {"type": "reply", "ok": False, "text": f"unknown message type {kind!r}"}

    def _name(self, cid: str | None) -> str:
        c = self.arbiter.clients.get(cid) if cid else None
        return c.name if c else str(cid)

    # -- stop-all ----------------------------------------------------------------
    def engage_stop_all(self, by: str) -> None:
        if not self.stop["engaged"]:
            self.stop.update(engaged=True, by=by, since_utime=self.clock.utime())
            self.event(f"stop-all engaged by {by}")
        self.tick_stop()

    def release_stop_all(self, by: str) -> None:
        if self.stop["engaged"]:
            self.stop.update(engaged=False, by=None, since_utime=None)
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
        snap["stop_all"] = dict(self.stop)
        snap["events"] = list(self.events)
        snap["commands_sent"] = sum(self.commands.sent.values())
        snap["scanner"] = self.scanner.snapshot()
        snap["camera"] = self.camera.snapshot()
        return snap

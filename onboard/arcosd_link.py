"""arcosd's ARCOS link: the transport opened from a pyserial URL and the session on it.

:class:`ArcosConnection` opens the transport (serial, pty or TCP), runs the
:class:`~onboard.drivers.arcos_link.ArcosLink` handshake, feeds it every received byte
and hands the decoded events (SIP, ENCODERpac, CONFIGpac, up, ...) to the daemon. After
a loss it reconnects (``reconnect_delay_s``), or gives up with a ``LinkError`` after
``max_connect_failures`` consecutive failures; the packet totals run across sessions.
"""
from __future__ import annotations

import logging

import lcmtypes
from mrobot_common.daemon import ConfigError, LinkError
from onboard.arcosd_guard import guard
from onboard.drivers import arcos_commands as cmds
from onboard.drivers.arcos_link import (CLOSING, OPENING, SYNCING, ArcosLink, LinkDown,
                                        open_serial)
from onboard.drivers.arcos_params import UnknownRobotError

log = logging.getLogger("arcosd")

LS = lcmtypes.link_status_t


class ArcosConnection:
    """One robot's ARCOS link across reconnects.

    ``on_events(events)`` gets the link's events, ``on_lost()`` runs when a session is
    dropped (before the reconnect is scheduled), ``on_state(state)`` on every
    ``link_status_t`` state the connection enters, ``on_fatal(exc)`` when the daemon must
    exit (a robot model without a parameter table, too many failed connects)."""

    def __init__(self, url: str, opener, clock, loop, settings, *, on_events, on_lost,
                 on_state, on_fatal):
        self.url = url
        self.opener = opener or (lambda u: open_serial(u, settings.baud))
        self.clock = clock
        self.loop = loop
        self.settings = settings
        self.on_events, self.on_lost = on_events, on_lost
        self.on_state, self.on_fatal = on_state, on_fatal
        self.transport = None
        self.link: ArcosLink | None = None
        self.connects = 0
        self.consecutive_failures = 0
        self.last_error = ""
        self._said_motors = False
        self._reconnect_tid = None
        self._totals = {"ok": 0, "bad": 0, "skipped": 0}

    # -- sessions ------------------------------------------------------------
    def connect(self):
        self._reconnect_tid = None
        if self.loop.stopping:
            return
        s = self.settings
        try:
            self.transport = self.opener(self.url)
        except LinkDown as e:
            self._failed(str(e))
            return
        self.link = ArcosLink(self._write, self.clock, sync_timeout=s.sync_timeout_s,
                              max_sync_attempts=s.max_sync_attempts, sip_timeout=s.sip_timeout_s,
                              config_timeout=s.config_timeout_s,
                              encoder_timeout=s.encoder_timeout_s, pulse_s=s.pulse_s, model=s.model)
        self.loop.add_reader(self.transport.fileno(), guard(self._on_serial))
        self.on_state(LS.STATE_CONNECTING)
        try:
            self.link.start()
        except LinkDown as e:
            self.drop(str(e))

    def mark_up(self, identity):
        """The handshake is done (the link's ``up`` event)."""
        self.connects += 1
        self.consecutive_failures = 0
        self.last_error = ""
        log.info("connected to %s (%s %s) on %s", identity.name, identity.robot_class,
                 identity.subclass, self.url)
        if self.link.motors_enabled_at_open and not self._said_motors:
            self._said_motors = True
            log.info("motors were already enabled at OPEN, before ENABLE 1 (MobileSim and "
                     "AMRISim do this; ARCOS starts with them disabled)")

    def drop(self, reason: str):
        """End the session after a failure and schedule the reconnect."""
        was_up = self.link is not None and self.link.up
        self._close_transport()
        self.on_lost()
        if was_up:
            log.warning("link lost: %s", reason)
        self._failed(reason)

    def close(self):
        """Clean end: STOP, then the link's ENABLE 0 and CLOSE, then the transport."""
        if self.link is not None and self.transport is not None:
            try:
                if self.link.up:
                    self.link.send(cmds.stop())
                self.link.close()
            except LinkDown:
                pass
        self._close_transport()

    def tick(self) -> bool:
        """Run the link's timers (keep-alive, re-requests, SIP timeout) and hand their
        events on; False when that dropped the session."""
        if self.link is not None:
            try:
                self.on_events(self.link.tick())
            except LinkDown as e:
                self.drop(str(e))
                return False
        return True

    def _write(self, data: bytes):
        if self.transport is None:
            raise LinkDown("link not open")
        self.transport.write(data)

    def _on_serial(self):
        if self.transport is None or self.link is None:
            return
        try:
            data = self.transport.read()
            events = self.link.feed(data)
        except LinkDown as e:
            self.drop(str(e))
            return
        except UnknownRobotError as e:
            self.on_fatal(ConfigError(str(e)))
            return
        self.on_events(events)

    def _close_transport(self):
        if self.transport is not None:
            try:
                self.loop.remove_reader(self.transport.fileno())
            except Exception:
                pass
            self.transport.close()
            self.transport = None
        if self.link is not None:
            r = self.link.reader
            self._totals["ok"] += r.packets_ok
            self._totals["bad"] += r.packets_bad + self.link.undecodable
            self._totals["skipped"] += r.bytes_skipped
            self.link = None

    def _failed(self, reason: str):
        self.consecutive_failures += 1
        self.last_error = reason
        log.warning("link %s: %s", self.url, reason)
        self.on_state(LS.STATE_ERROR)
        n = self.settings.max_connect_failures
        if n and self.consecutive_failures >= n:
            self.on_fatal(LinkError(f"{reason} ({self.consecutive_failures} consecutive failures)"))
            return
        if self._reconnect_tid is None:
            self._reconnect_tid = self.loop.call_later(self.settings.reconnect_delay_s,
                                                       guard(self.connect))

    # -- what link_status_t reports ------------------------------------------
    def state(self) -> int:
        if self.link is None:
            return LS.STATE_ERROR if self.last_error else LS.STATE_DOWN
        if self.link.up:
            return LS.STATE_UP
        if self.link.phase in (SYNCING, CLOSING, OPENING):
            return LS.STATE_CONNECTING
        return LS.STATE_DOWN

    def packet_totals(self) -> dict:
        """Packets and skipped bytes since the daemon started, across sessions."""
        ok, bad, skipped = self._totals["ok"], self._totals["bad"], self._totals["skipped"]
        if self.link is not None:
            r = self.link.reader
            ok += r.packets_ok
            bad += r.packets_bad + self.link.undecodable
            skipped += r.bytes_skipped
        return {"packets_ok": ok, "packets_bad": bad, "bytes_skipped": skipped}

"""arcosd's status messages: ``R<id>_LINK`` (link_status_t) on every state change and once
a second, ``R<id>_ARCOS_AUTH`` and ``R<id>_ARCOS_CMD_CHECK`` once a second."""
from __future__ import annotations

import lcmtypes
from mrobot_common import channels

LS = lcmtypes.link_status_t


class StatusPublisher:
    """Publishes what the connection and the command gate know, as they know it."""

    def __init__(self, bus, clock, robot_id: int, conn, gate):
        self.bus, self.clock, self.robot_id = bus, clock, robot_id
        self.conn, self.gate = conn, gate
        self.ch_link = channels.channel("LINK", robot_id)
        self.ch_auth = channels.channel("ARCOS_AUTH", robot_id)
        self.ch_check = channels.channel("ARCOS_CMD_CHECK", robot_id)
        self._last_link_state = None

    def set_state(self, state: int):
        """Publish ``R<id>_LINK`` at once when the link's state changes."""
        if state != self._last_link_state:
            self._last_link_state = state
            self.publish_link()

    def publish_link(self):
        conn = self.conn
        m = LS()
        m.utime = self.clock.utime()
        m.robot_id = self.robot_id
        m.link_name = "arcos"
        m.url = conn.url
        m.state = conn.state()
        m.connects = conn.connects
        c = conn.packet_totals()
        m.packets_ok, m.packets_bad, m.bytes_skipped = c["packets_ok"], c["packets_bad"], c["bytes_skipped"]
        last_rx = conn.link.last_rx if conn.link is not None else None
        m.last_packet_age_s = (self.clock.monotonic() - last_rx) if last_rx is not None else -1.0
        m.last_error = conn.last_error
        self._last_link_state = m.state
        self.bus.publish(self.ch_link, m)

    def publish_auth(self):
        """The verifier's and the field checks' counts; the replay state saved."""
        self.bus.publish(self.ch_auth, self.gate.auth.status(self.robot_id, self.clock.utime()))
        self.bus.publish(self.ch_check, self.gate.checks.status(self.robot_id, self.clock.utime()))
        self.gate.auth.save_state()

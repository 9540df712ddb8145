"""ARCOS host link: byte transport from a pyserial URL and the session state machine.

:class:`SerialTransport` opens any ``serial.serial_for_url`` URL (a tty or pty
path, ``socket://127.0.0.1:PORT``, ``loop://``) non-blocking, for use in a
select loop. :class:`ArcosLink` is transport-agnostic and clock-driven: feed it
received bytes (:meth:`ArcosLink.feed` returns decoded events) and call
:meth:`ArcosLink.tick` periodically; it writes through the ``write`` callable
it was given. Nothing here blocks or sleeps.

Session (protocol notes §3): SYNC0 -> SYNC1 -> SYNC2 (name/class/subclass) ->
OPEN -> first SIP -> ENABLE 1, CONFIG, ENCODER 2. A SIP seen while syncing means
the controller was left open by a dead client: send CLOSE, pause, restart.
A CONFIGpac that is lost or carries zero calibration values is re-requested
(pain point P-2), and an ENCODERpac stream that does not come is re-requested;
every re-request is bounded and backed off (onboard/drivers/arcos_requests.py): a
peer that never reports them (MobileSim and AMRISim: TicksMM = RevCount = 0, no
ENCODERpac) ends with an event saying so, not with requests for ever. Loss of SIPs for
``sip_timeout`` raises :class:`LinkDown`.
"""
from __future__ import annotations

import logging
import re

import serial

from onboard.drivers import arcos_commands as cmds
from onboard.drivers.arcos_packet import PacketError, PacketReader
from onboard.drivers.arcos_params import RobotParams, params_for
from onboard.drivers.arcos_requests import SessionRequests
from onboard.drivers.arcos_sip import (CONFIG_PAC, ENCODER_PAC, SIP_TYPES, decode_config,
                                       decode_encoder, decode_sip, decode_sync2)

log = logging.getLogger(__name__)


class LinkDown(Exception):
    """The link is unusable (I/O error, peer gone, handshake failed, SIP timeout)."""


_SOCKET_RE = re.compile(r"^socket://([^:/]+):(\d{1,5})(/.*)?$")
_KNOWN_SCHEMES = ("socket", "loop", "rfc2217", "spy", "alt", "hwgrep", "cp2110")


def check_url(url: str) -> str:
    """Validate a port URL/path syntactically; raise ValueError with a clear message."""
    if not url or not isinstance(url, str):
        raise ValueError("--port must be a device path or a pyserial URL")
    if "://" in url:
        scheme = url.split("://", 1)[0].lower()
        if scheme not in _KNOWN_SCHEMES:
            raise ValueError(f"--port {url!r}: unknown URL scheme {scheme!r} "
                             f"(use a device path or socket://HOST:PORT)")
        if scheme == "socket":
            m = _SOCKET_RE.match(url)
            if not m or not 0 < int(m.group(2)) < 65536:
                raise ValueError(f"--port {url!r}: expected socket://HOST:PORT")
    elif not url.startswith("/"):
        raise ValueError(f"--port {url!r}: a device path must be absolute (e.g. /dev/ttyS0)")
    return url


class SerialTransport:
    """Non-blocking byte transport over a pyserial URL."""

    def __init__(self, url: str, baud: int = 9600, write_timeout: float = 1.0):
        self.url = url
        try:
            self.port = serial.serial_for_url(url, baudrate=baud, timeout=0,
                                              write_timeout=write_timeout)
        except (serial.SerialException, OSError, ValueError) as e:
            raise LinkDown(f"cannot open {url}: {e}") from None
        if url.startswith("/"):
            try:
                self.port.reset_input_buffer()
            except (serial.SerialException, OSError):
                pass

    def fileno(self) -> int:
        return self.port.fileno()

    def read(self, n: int = 4096) -> bytes:
        try:
            data = self.port.read(n)
        except (serial.SerialException, OSError) as e:
            raise LinkDown(f"read from {self.url} failed: {e}") from None
        return bytes(data)

    def write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as e:
            raise LinkDown(f"write to {self.url} failed: {e}") from None

    def close(self) -> None:
        try:
            self.port.close()
        except (serial.SerialException, OSError):
            pass


def open_serial(url: str, baud: int = 9600) -> SerialTransport:
    """Default link opener used by the daemon."""
    return SerialTransport(url, baud)


# session phases
DOWN, SYNCING, CLOSING, OPENING, UP = "down", "syncing", "closing", "opening", "up"


class ArcosLink:
    """ARCOS session state machine over an injected ``write`` and clock."""

    def __init__(self, write, clock, *, sync_timeout: float = 1.0, max_sync_attempts: int = 10,
                 close_wait: float = 0.3, open_timeout: float = 2.0, sip_timeout: float = 2.0,
                 config_timeout: float = 1.0, encoder_timeout: float = 1.5,
                 pulse_s: float = 0.5, model: str | None = None, enable_motors: bool = True,
                 config_requests: int = 5, config_zero_retries: int = 2,
                 encoder_requests: int = 4):
        self._write = write
        self.clock = clock
        self.sync_timeout = sync_timeout
        self.max_sync_attempts = max_sync_attempts
        self.close_wait = close_wait
        self.open_timeout = open_timeout
        self.sip_timeout = sip_timeout
        self.pulse_s = pulse_s
        self.model = model
        self.enable_motors = enable_motors
        self.reader = PacketReader()
        self.phase = DOWN
        self.identity = None
        self.params: RobotParams | None = None
        self.config = None
        # counters
        self.sync_attempts = 0
        self.left_open_closes = 0
        self.undecodable = 0
        self.pulses = 0
        self.last_rx = None
        self.last_sip = None
        self.last_tx = None
        self.motors_enabled_at_open = None   # FLAGS bit 0 of the first SIP (before ENABLE 1)
        self.encoder_seen = False            # an ENCODERpac arrived in this session
        self._sync_step = 0
        self._deadline = None
        self.requests = SessionRequests(self.send, clock, config_timeout=config_timeout,
                                        encoder_timeout=encoder_timeout,
                                        config_requests=config_requests,
                                        config_zero_retries=config_zero_retries,
                                        encoder_requests=encoder_requests)

    # -- sending -----------------------------------------------------------
    def send(self, packet: bytes):
        self._write(packet)
        self.last_tx = self.clock.monotonic()

    # -- session -----------------------------------------------------------
    def start(self):
        """Begin the handshake (call once after the transport is open)."""
        self.sync_attempts = 0
        self._restart_sync()

    def _restart_sync(self):
        self.phase = SYNCING
        self._sync_step = 0
        self.sync_attempts += 1
        if self.sync_attempts > self.max_sync_attempts:
            self.phase = DOWN
            raise LinkDown(f"could not connect: no robot responding after "
                           f"{self.max_sync_attempts} sync attempts")
        if self.sync_attempts > 1 and self.sync_attempts % 3 == 0:
            self.send(cmds.close())          # dislodge a controller stuck open
        self.send(cmds.sync(0))
        self._deadline = self.clock.monotonic() + self.sync_timeout

    def close(self):
        """Clean session end: ENABLE 0, CLOSE (no waiting)."""
        if self.phase in (OPENING, UP):
            try:
                self.send(cmds.enable(False))
                self.send(cmds.close())
            finally:
                self.phase = DOWN
        self.phase = DOWN

    @property
    def up(self) -> bool:
        return self.phase == UP

    def request_config(self):
        """Ask for a CONFIGpac (a fresh budget of re-requests)."""
        self.requests.request_config()

    @property
    def config_invalid(self) -> int:
        """CONFIGpacs with TicksMM or RevCount 0 since the last request."""
        return self.requests.config_invalid

    @property
    def config_given_up(self) -> bool:
        return self.requests.config_retry.exhausted

    @property
    def encoder_given_up(self) -> bool:
        return self.requests.encoder_retry.exhausted

    # -- receiving ---------------------------------------------------------
    def feed(self, data: bytes) -> list:
        """Process received bytes; returns events ``(kind, value)``:
        ``("up", RobotIdentity)``, ``("sip", Sip)``, ``("encoder", (l, r))``,
        ``("config", ConfigPac)``, ``("packet", payload)`` for other types."""
        events = []
        payloads = self.reader.feed(data)
        if payloads:
            self.last_rx = self.clock.monotonic()
        # ENCODERpacs first: the one following a SIP in the same read belongs to it
        payloads.sort(key=lambda p: 0 if p[0] == ENCODER_PAC else 1)
        for p in payloads:
            try:
                self._dispatch(p, events)
            except PacketError as e:
                self.undecodable += 1
                log.debug("undecodable packet type 0x%02x: %s", p[0], e)
        return events

    def _dispatch(self, p: bytes, events: list):
        now = self.clock.monotonic()
        if self.phase == SYNCING:
            self._on_sync_reply(p, now)
        elif self.phase == OPENING:
            self._on_open_reply(p, now, events)
        elif self.phase == UP:
            self._on_session_packet(p, now, events)
        # CLOSING (and DOWN): nothing is taken until the handshake restarts

    def _on_sync_reply(self, p: bytes, now: float):
        t = p[0]
        if t in SIP_TYPES:
            self.left_open_closes += 1
            log.warning("controller still open from an earlier session: sending CLOSE")
            self.send(cmds.close())
            self.phase = CLOSING
            self._deadline = now + self.close_wait
            return
        if t != self._sync_step:
            log.info("sync: expected reply %d, got type 0x%02x; restarting", self._sync_step, t)
            self._restart_sync()
            return
        if t < 2:
            self._sync_step += 1
            self.send(cmds.sync(self._sync_step))
            self._deadline = now + self.sync_timeout
            return
        self.identity = decode_sync2(p)
        self.params = params_for(self.model or self.identity.subclass,
                                 self.identity.robot_class)
        self.send(cmds.open_())
        self.phase = OPENING
        self._deadline = now + self.open_timeout

    def _on_open_reply(self, p: bytes, now: float, events: list):
        """The first SIP after OPEN: the session is up; ENABLE 1, CONFIG, ENCODER 2."""
        if p[0] not in SIP_TYPES:
            return
        first = decode_sip(p)
        self.phase = UP
        self.last_sip = now
        self.encoder_seen = False
        self.motors_enabled_at_open = first.motors_enabled
        if self.enable_motors:
            self.send(cmds.enable(True))
        self.requests.session_up()
        events.append(("up", self.identity))
        events.append(("sip", first))

    def _on_session_packet(self, p: bytes, now: float, events: list):
        t = p[0]
        if t in SIP_TYPES:
            self.last_sip = now
            events.append(("sip", decode_sip(p)))
        elif t == ENCODER_PAC:
            lr = decode_encoder(p)
            self.requests.encoder_answered(now)
            self.encoder_seen = True
            events.append(("encoder", lr))
        elif t == CONFIG_PAC:
            c = decode_config(p)
            if self.requests.config_answered(c, now):
                self.config = c
                events.append(("config", c))
        else:
            events.append(("packet", p))

    # -- timers ------------------------------------------------------------
    def tick(self) -> list:
        """Run timeouts and keep-alives; raises :class:`LinkDown` when the link is lost.

        Returns events: ``("config_missing", n)`` when ``n`` CONFIG requests went
        unanswered, ``("encoder_missing", n)`` when ``n`` ENCODER requests brought
        no ENCODERpac (each once per session)."""
        now = self.clock.monotonic()
        if self.phase in (SYNCING, OPENING):
            if now >= self._deadline:
                if self.phase == SYNCING:
                    log.info("sync %d: no reply", self._sync_step)
                self._restart_sync()
            return []
        if self.phase == CLOSING:
            if now >= self._deadline:
                self.reader.reset()
                self._restart_sync()
            return []
        if self.phase != UP:
            return []
        if now - self.last_sip > self.sip_timeout:
            self.phase = DOWN
            raise LinkDown(f"no SIP for {now - self.last_sip:.1f} s")
        events = self.requests.tick(now)
        if self.last_tx is None or now - self.last_tx >= self.pulse_s:
            self.pulses += 1
            self.send(cmds.pulse())
        return events


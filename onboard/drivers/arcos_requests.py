"""The CONFIGpac and ENCODERpac requests of one ARCOS session, bounded and backed off.

A CONFIGpac that is lost or carries zero calibration values is re-requested (pain point
P-2), and an ENCODERpac stream that does not come, or stops, is re-requested; every
re-request is bounded and backed off (:class:`Retry`): a peer that never reports them
(MobileSim and AMRISim: TicksMM = RevCount = 0, no ENCODERpac) ends with an event saying
so, not with requests for ever. :class:`ArcosLink <onboard.drivers.arcos_link.ArcosLink>`
owns one :class:`SessionRequests` and sends through its ``send``.
"""
from __future__ import annotations

import logging

from onboard.drivers import arcos_commands as cmds

log = logging.getLogger("onboard.drivers.arcos_link")


class Retry:
    """Bounded, backed-off re-requests of one thing (CONFIGpac, ENCODERpac stream).

    :meth:`sent` after each request arms the next deadline ``first * 2**k``
    (k = requests so far - 1, capped at ``cap`` seconds); :meth:`due` says when to
    send again; after ``limit`` requests :attr:`exhausted` is set instead.
    :meth:`answered` disarms it and resets the count.
    """

    def __init__(self, first: float, limit: int, cap: float = 8.0):
        self.first, self.limit, self.cap = float(first), int(limit), float(cap)
        self.count = 0
        self.total = 0
        self.deadline = None
        self.exhausted = False

    def sent(self, now: float):
        self.count += 1
        self.total += 1
        self.deadline = now + min(self.cap, self.first * 2 ** (self.count - 1))

    def due(self, now: float) -> bool:
        """True when a request is overdue; sets :attr:`exhausted` (once) when the
        budget is spent instead of asking for another one."""
        if self.deadline is None or now < self.deadline:
            return False
        if self.count >= self.limit:
            self.deadline = None
            self.exhausted = True
            return False
        return True

    def answered(self):
        self.deadline = None
        self.count = 0
        self.exhausted = False

    @property
    def armed(self) -> bool:
        return self.deadline is not None


class SessionRequests:
    """CONFIG and ENCODER 2 requests over ``send`` (which notes the transmit time)."""

    def __init__(self, send, clock, *, config_timeout: float, encoder_timeout: float,
                 config_requests: int, config_zero_retries: int, encoder_requests: int):
        self._send = send
        self.clock = clock
        self.config_timeout = config_timeout
        self.encoder_timeout = encoder_timeout
        self.config_requests = 0
        self.config_invalid = 0          # CONFIGpacs with TicksMM or RevCount 0
        self.config_zero_retries = int(config_zero_retries)
        self.encoder_requests = 0
        self.config_retry = Retry(config_timeout, config_requests)
        self.encoder_retry = Retry(encoder_timeout, encoder_requests)
        self._last_encoder = None

    def session_up(self):
        """The session is up: ask for the CONFIGpac and the ENCODERpac stream afresh."""
        self._last_encoder = None
        self.request_config()
        self.encoder_retry.answered()
        self.request_encoder()

    def request_config(self):
        """Ask for a CONFIGpac (a fresh budget of re-requests: a calibration write
        or a new session has a reason to expect a new one)."""
        self.config_retry.answered()
        self.config_invalid = 0
        self._send_config_request()

    def _send_config_request(self):
        self.config_requests += 1
        self._send(cmds.config())
        self.config_retry.sent(self.clock.monotonic())

    def request_encoder(self):
        self.encoder_requests += 1
        self._send(cmds.encoder(cmds.ENCODER_STREAM))
        self.encoder_retry.sent(self.clock.monotonic())

    def encoder_answered(self, now: float):
        self._last_encoder = now
        self.encoder_retry.answered()

    def config_answered(self, c, now: float) -> bool:
        """A CONFIGpac came; False when it is to be asked for again instead of used."""
        self.config_retry.answered()
        if c.ticks_mm and c.rev_count:
            return True
        # zero calibration: a CONFIGpac read back before it was complete
        # (P-2) or a firmware that does not report it (MobileSim, AMRISim).
        # Ask again a few times, sooner than for a lost one; then hand it
        # on as it is and let the daemon fill the gaps from the model.
        self.config_invalid += 1
        if self.config_invalid <= self.config_zero_retries:
            log.info("CONFIGpac with TicksMM=%s RevCount=%s; asking again (%d of %d)",
                     c.ticks_mm, c.rev_count, self.config_invalid, self.config_zero_retries)
            # ask again after 0.2 s, 0.4 s, ...: a zero answer is not a lost request
            self.config_retry.deadline = now + min(0.2, self.config_timeout) * (
                2 ** (self.config_invalid - 1))
            return False
        if self.config_invalid == self.config_zero_retries + 1:
            log.warning("CONFIGpac reports TicksMM=%s RevCount=%s in %d replies: "
                        "the firmware does not report its calibration",
                        c.ticks_mm, c.rev_count, self.config_invalid)
        return True

    def tick(self, now: float) -> list:
        """Re-requests that are due; the ``config_missing`` / ``encoder_missing`` events
        (each once per session) when their budget is spent."""
        events = []
        cr, er = self.config_retry, self.encoder_retry
        if cr.due(now):
            self._send_config_request()
        elif cr.exhausted and cr.total:
            events.append(("config_missing", cr.total))
            cr.total = 0
        if (not er.armed and not er.exhausted and self._last_encoder is not None
                and now - self._last_encoder > self.encoder_timeout):
            log.warning("ENCODERpac stream stopped %.1f s ago; asking again",
                        now - self._last_encoder)
            self._last_encoder = None
            self.request_encoder()
        elif er.due(now):
            self.request_encoder()
        elif er.exhausted and er.total:
            events.append(("encoder_missing", er.total))
            er.total = 0
        return events

"""LCM helpers used by every daemon.

- :func:`resolve_url` / :func:`add_lcm_args`: URL from ``--lcm-url``, then
  ``LCM_DEFAULT_URL``, then the team default.
- :func:`open_lcm`: opens a URL, optionally raising the UDP receive buffer.
- :class:`Bus`: typed subscriptions whose decode errors (foreign or malformed
  messages) are counted and logged, never fatal; per-channel sequence-gap
  counting; publishing with automatic ``utime``/``seq``; a non-blocking
  :meth:`Bus.drain` built on ``handle_timeout`` (never a blocking ``handle()``:
  a signal arriving during ``handle()`` on ``memq://`` kills the process in lcm 1.5.3).
- :class:`Latest`: latest-wins slot for command channels.
"""
from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from typing import Callable

import lcm

from mrobot_common import channels as _channels

log = logging.getLogger(__name__)

#: Team network default: robots and base station, one hop.
TEAM_URL = "udpm://239.255.76.67:7667?ttl=1"
#: Fallback for simulation when no private network namespace can be made:
#: another group and port than the team's, and ttl=0 so nothing leaves the host.
SIM_FALLBACK_URL = "udpm://239.255.76.68:7668?ttl=0"
DEFAULT_RECV_BUF = 2 * 1024 * 1024
#: commands LCM keeps for a daemon's command subscription until its loop handles them.
#: LCM's default (30) drops the rest of a burst without a word: a flood of rogue commands
#: arriving while the loop was busy went partly uncounted, and could push the legitimate
#: commands out with it. Each one is verified (and counted) when handled.
COMMAND_QUEUE = 2000


def resolve_url(arg: str | None = None, env: dict | None = None) -> str:
    env = os.environ if env is None else env
    return arg or env.get("LCM_DEFAULT_URL") or TEAM_URL


def add_lcm_args(parser) -> None:
    parser.add_argument("--lcm-url", default=None,
                        help="LCM URL (default: $LCM_DEFAULT_URL, else %s)" % TEAM_URL)
    parser.add_argument("--lcm-recv-buf", type=int, default=DEFAULT_RECV_BUF, metavar="BYTES",
                        help="UDP receive buffer for udpm URLs (default %(default)s; 0 = OS default)")


def with_recv_buf(url: str, nbytes: int | None) -> str:
    """Add ``recv_buf_size`` to a udpm URL unless it is already set."""
    if not nbytes or not url.startswith("udpm://") or "recv_buf_size=" in url:
        return url
    sep = "&" if "?" in url else "?"
    return f"{url}{sep}recv_buf_size={int(nbytes)}"


def open_lcm(url: str | None = None, recv_buf: int | None = None) -> lcm.LCM:
    url = with_recv_buf(resolve_url(url), recv_buf)
    try:
        return lcm.LCM(url)
    except (RuntimeError, OSError) as e:
        raise OSError(f"cannot open LCM at {url}: {e}") from e


def now_utime() -> int:
    return int(time.time() * 1e6)


@dataclass
class ChannelStats:
    received: int = 0
    decode_errors: int = 0
    seq_gaps: int = 0          # messages missed, summed over gaps
    seq_resets: int = 0        # seq went backwards (publisher restarted)
    duplicates: int = 0
    last_seq: int | None = None
    last_error: str = ""


class SeqTracker:
    """Counts missing sequence numbers per channel."""

    def __init__(self):
        self.stats: dict[str, ChannelStats] = {}

    def get(self, channel: str) -> ChannelStats:
        st = self.stats.get(channel)
        if st is None:
            st = self.stats[channel] = ChannelStats()
        return st

    def update(self, channel: str, seq: int) -> int:
        """Record ``seq``; returns the number of messages missed before it (0 if none)."""
        st = self.get(channel)
        missed = 0
        if st.last_seq is not None:
            if seq == st.last_seq:
                st.duplicates += 1
            elif seq < st.last_seq:
                st.seq_resets += 1
            elif seq > st.last_seq + 1:
                missed = seq - st.last_seq - 1
                st.seq_gaps += missed
        st.last_seq = seq
        return missed


class Latest:
    """Latest-wins slot: keeps only the newest message of a channel until taken."""

    def __init__(self):
        self.msg = None
        self.channel = None
        self.received_at = None
        self.superseded = 0     # messages overwritten before anyone took them

    def put(self, channel, msg, t):
        if self.msg is not None:
            self.superseded += 1
        self.channel, self.msg, self.received_at = channel, msg, t

    def take(self):
        msg, self.msg = self.msg, None
        return msg

    def peek(self):
        return self.msg


class Bus:
    """Typed publish/subscribe over one LCM instance, with counters."""

    def __init__(self, lc: lcm.LCM, clock: Callable[[], float] = time.monotonic,
                 utime: Callable[[], int] = now_utime):
        self.lc = lc
        self.clock = clock
        self.utime = utime
        self.seq = SeqTracker()
        self._pub_seq: dict[str, int] = {}
        self._subs = []
        self.callback_errors = 0
        self.publish_errors = 0         # sends the OS refused (firewall, ENOBUFS): like loss
        self.last_publish_error = ""

    # -- receiving ---------------------------------------------------------
    def subscribe(self, channel: str, callback: Callable, msg_type=None, track_seq: bool = True,
                  queue_capacity: int | None = None):
        """Subscribe ``callback(channel, msg)`` to a channel name or regex.

        ``msg_type`` None resolves the type per message from the channel registry;
        messages that do not decode are counted in ``stats(channel).decode_errors``.
        ``queue_capacity``: messages LCM keeps for this subscription until they are
        handled (LCM's default is 30; its receive thread drops the rest, silently): a
        regex subscription over many robots' channels needs more.
        """
        def handler(ch, data):
            st = self.seq.get(ch)
            cls = msg_type
            if cls is None:
                entry = _channels.lookup(ch)
                if entry is None:
                    st.decode_errors += 1
                    st.last_error = "channel not in registry"
                    log.debug("dropped message on unknown channel %s", ch)
                    return
                cls = entry[0].type
            try:
                msg = cls.decode(data)
            except Exception as e:  # foreign type, truncated, corrupt
                st.decode_errors += 1
                st.last_error = f"{type(e).__name__}: {e}"
                if st.decode_errors in (1, 10, 100) or st.decode_errors % 1000 == 0:
                    log.warning("%s: %d undecodable message(s) as %s (last: %s)",
                                ch, st.decode_errors, cls.__name__, st.last_error)
                return
            st.received += 1
            if track_seq and hasattr(msg, "seq"):
                self.seq.update(ch, msg.seq)
            try:
                callback(ch, msg)
            except Exception:
                self.callback_errors += 1
                raise

        sub = self.lc.subscribe(channel, handler)
        if queue_capacity:
            sub.set_queue_capacity(int(queue_capacity))
        self._subs.append(sub)
        return sub

    def subscribe_latest(self, channel: str, msg_type=None) -> Latest:
        """Latest-wins draining: returns a :class:`Latest` slot kept up to date."""
        slot = Latest()
        self.subscribe(channel, lambda ch, m: slot.put(ch, m, self.clock()), msg_type)
        return slot

    def stats(self, channel: str) -> ChannelStats:
        return self.seq.get(channel)

    def fileno(self) -> int:
        return self.lc.fileno()

    def drain(self, timeout_s: float = 0.0, max_messages: int = 10_000) -> int:
        """Handle every pending message without blocking longer than ``timeout_s``.

        Returns the number handled. The first wait honours ``timeout_s``; the rest
        of the queue is drained with zero timeouts.
        """
        n = 0
        wait_ms = max(0, int(timeout_s * 1000))
        while n < max_messages:
            if self.lc.handle_timeout(wait_ms) <= 0:
                break
            n += 1
            wait_ms = 0
        return n

    # -- sending -----------------------------------------------------------
    def next_seq(self, channel: str) -> int:
        s = self._pub_seq.get(channel, -1) + 1
        self._pub_seq[channel] = s
        return s

    def publish(self, channel: str, msg, stamp: bool = True) -> None:
        """Publish; with ``stamp`` fill ``seq`` (per channel) and a zero ``utime``."""
        if stamp:
            if hasattr(msg, "seq"):
                msg.seq = self.next_seq(channel)
            if getattr(msg, "utime", None) == 0:
                msg.utime = self.utime()
        try:
            self.lc.publish(channel, msg.encode())
        except OSError as e:    # a refused datagram is a lost one: count it, never crash
            self.publish_errors += 1
            self.last_publish_error = f"{channel}: {e}"
            n = self.publish_errors
            if n in (1, 10, 100) or n % 1000 == 0:
                log.warning("%d publish(es) refused by the OS (last: %s)", n,
                            self.last_publish_error)

    def close(self):
        for s in self._subs:
            try:
                self.lc.unsubscribe(s)
            except Exception:
                pass
        self._subs.clear()

"""Command authentication: HMAC-SHA256 in the ``auth_t`` every command embeds.

Three parts, so a daemon plugs it in with a few lines:

* :class:`KeySource` loads a key file (refused when group or world can read it) and
  reloads it when it changes, so keys rotate without stopping the team;
* :class:`Signer` fills ``auth`` of every command a process publishes: sender id, key
  id, a per-sender counter and the MAC over the encoded message with ``mac`` zeroed;
* :class:`Verifier` checks every command a receiver gets and counts what it rejects
  (``bad_mac``: forged or altered, ``unknown_key``, ``replayed``, ``stale``,
  ``unsigned``, ``malformed``); :meth:`Verifier.status` is the receiver's
  ``auth_status_t``.

Freshness never compares clocks of two machines. The counter of a sender is a
microsecond timeline of its own (its wall clock at start, advanced by its monotonic
clock, at least +1 per command). A receiver accepts a counter only above the last one it
accepted from that sender (replay guard) and measures lateness on its *own* monotonic
clock: it learns the offset between the sender's timeline and its clock from the
commands themselves (the largest ``counter - receive time`` seen, allowed to drift by
``drift`` per second) and rejects a command that arrives more than ``window_s`` later
than that offset predicts (a command withheld and released later).

Daemon integration (see docs/safety.md)::

    auth.add_auth_args(parser, receiver=True)   # --key-file --insecure --auth-state --cmd-freshness
    verifier = auth.verifier_from_args(args, clock.monotonic, name="arcosd")
    if verifier.check(msg, channel) is None: ...        # accepted

    signer = auth.signer_from_args(args, "planner@" + socket.gethostname())
    signer.publish(bus, channel, msg)

Key file (TOML, mode 0600; ``python -m mrobot_common.keytool new FILE`` writes one)::

    active = 1                  # the key id senders sign with
    [keys]
    1 = "64 hex digits"         # every key listed here is accepted by receivers
"""
from __future__ import annotations

import hashlib
import hmac
import json
import logging
import os
import re
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from mrobot_common import cliargs, tomlfile
from mrobot_common.daemon import ConfigError

log = logging.getLogger("auth")

MAC_BYTES = 32
KEY_BYTES = 32                       # what `new`/`add` generate
MIN_KEY_BYTES = 16
MAX_KEY_ID = 2 ** 31 - 1
ENV_KEY_FILE = "MROBOT_KEY_FILE"
REASONS = ("bad_mac", "unknown_key", "replayed", "stale", "unsigned", "malformed")
_ZERO_MAC = bytes(MAC_BYTES)

INSECURE_BANNER = ("INSECURE: command authentication is OFF ({why}); any process on the "
                   "network can command the robots. Never run like this next to real robots "
                   "you do not control.")


class AuthConfigError(ConfigError):
    """A key file that cannot be used; the message names the file (exit code 2)."""


# ---------------------------------------------------------------------------
# key files
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Keyring:
    path: Path | None
    keys: dict[int, bytes]
    active: int

    def fingerprint(self, key_id: int) -> str:
        return hashlib.sha256(self.keys[key_id]).hexdigest()[:12]


def _line_of(text: str, key: str, table: str | None = None) -> str:
    line = tomlfile.key_line(text, table, key)
    return f":{line}" if line else ""


def check_permissions(path: Path) -> os.stat_result:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise AuthConfigError(f"{path}: key file not found") from None
    except OSError as e:
        raise AuthConfigError(f"{path}: cannot read the key file: {e.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise AuthConfigError(f"{path}: key file is not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise AuthConfigError(
            f"{path}: key file is accessible by group or others (mode {mode:04o}); "
            f"refusing to use it: run `chmod 600 {path}` (and replace the keys if others "
            f"may have read them)")
    return st


def parse_keyring(text: str, path: Path | None = None) -> Keyring:
    where = str(path) if path else "<key file>"
    raw = tomlfile.parse(text, where, AuthConfigError, "key file")
    for k in raw:
        if k not in ("active", "keys"):
            raise AuthConfigError(f"{where}{_line_of(text, k)}: {k}: unknown field "
                                  f"(expected active and [keys])")
    keys_tbl = raw.get("keys")
    if not isinstance(keys_tbl, dict) or not keys_tbl:
        raise AuthConfigError(f"{where}: keys: needs a [keys] table with at least one key")
    keys: dict[int, bytes] = {}
    for kid, hexkey in keys_tbl.items():
        loc = f"{where}{_line_of(text, kid, 'keys')}: keys.{kid}"
        if not re.fullmatch(r"[0-9]+", kid) or not 1 <= int(kid) <= MAX_KEY_ID:
            raise AuthConfigError(f"{loc}: key id must be an integer 1..{MAX_KEY_ID}")
        if not isinstance(hexkey, str) or not re.fullmatch(r"(?:[0-9a-fA-F]{2})+", hexkey):
            raise AuthConfigError(f"{loc}: must be a string of hex digits")
        key = bytes.fromhex(hexkey)
        if len(key) < MIN_KEY_BYTES:
            raise AuthConfigError(f"{loc}: key too short ({len(key)} bytes; at least "
                                  f"{MIN_KEY_BYTES}, {KEY_BYTES} recommended)")
        keys[int(kid)] = key
    active = raw.get("active")
    loc = f"{where}{_line_of(text, 'active')}: active"
    if isinstance(active, bool) or not isinstance(active, int):
        raise AuthConfigError(f"{loc}: must be the integer id of the key senders sign with")
    if active not in keys:
        raise AuthConfigError(f"{loc}: key {active} is not in [keys] "
                              f"(have {', '.join(map(str, sorted(keys)))})")
    return Keyring(path, keys, active)


def load_keyring(path) -> Keyring:
    """Read and check a key file; every error names the file."""
    path = Path(path)
    check_permissions(path)
    return parse_keyring(tomlfile.read_text(path, AuthConfigError, "the key file"), path)


def format_keyring(ring: Keyring) -> str:
    lines = ["# mrobot command keys: keep this file mode 0600 (python -m mrobot_common.keytool)",
             f"active = {ring.active}", "", "[keys]"]
    lines += [f'{kid} = "{ring.keys[kid].hex()}"' for kid in sorted(ring.keys)]
    return "\n".join(lines) + "\n"


def write_keyring(path, ring: Keyring) -> None:
    """Write atomically with mode 0600 (a reader never sees half a file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, format_keyring(ring).encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


class KeySource:
    """A key file kept current: :meth:`current` re-reads it when its mtime, size or inode
    changed (checked at most every ``check_s``). A broken new version (bad mode, bad
    syntax) is refused loudly and the previous keys stay in use."""

    def __init__(self, path, clock: Callable[[], float] = time.monotonic, check_s: float = 1.0):
        self.path = Path(path)
        self.clock = clock
        self.check_s = check_s
        self.reloads = 0
        self.errors = 0
        self.last_error = ""
        self._sig = self._signature()
        self.ring = load_keyring(self.path)       # at start a bad file is fatal (exit 2)
        self._next_check = clock() + check_s

    def _signature(self):
        try:
            st = os.stat(self.path)
        except OSError:
            return None
        return (st.st_mtime_ns, st.st_size, st.st_ino, st.st_mode)

    def current(self) -> Keyring:
        now = self.clock()
        if now >= self._next_check:
            self._next_check = now + self.check_s
            sig = self._signature()
            if sig != self._sig:
                self._sig = sig
                self._reload()
        return self.ring

    def _reload(self):
        try:
            ring = load_keyring(self.path)
        except AuthConfigError as e:
            self.errors += 1
            self.last_error = str(e)
            log.error("key file reload refused, keeping key ids %s: %s",
                      sorted(self.ring.keys), e)
            return
        if ring != self.ring:
            log.warning("key file %s reloaded: key ids %s, active %d (was %s, active %d)",
                        self.path, sorted(ring.keys), ring.active, sorted(self.ring.keys),
                        self.ring.active)
            self.ring = ring
            self.reloads += 1
        self.last_error = ""


def _mac(key: bytes, msg) -> bytes:
    """HMAC-SHA256 over the encoded message with ``auth.mac`` zeroed (restored after)."""
    saved = msg.auth.mac
    msg.auth.mac = _ZERO_MAC
    try:
        data = msg.encode()
    finally:
        msg.auth.mac = saved
    return hmac.new(key, data, hashlib.sha256).digest()


# ---------------------------------------------------------------------------
# sending
# ---------------------------------------------------------------------------

class Signer:
    """Signs the commands of one sender. ``keys`` None = unsigned (insecure) operation:
    ``key_id`` 0 and a zero MAC, but sender id and counter are still filled."""

    def __init__(self, sender_id: str, keys: KeySource | None, *,
                 wall: Callable[[], float] = time.time,
                 mono: Callable[[], float] = time.monotonic):
        if not sender_id:
            raise ValueError("a sender needs a non-empty sender id")
        self.sender_id = sender_id
        self.keys = keys
        self._mono = mono
        self._epoch_us = int(wall() * 1e6)
        self._mono0 = mono()
        self._last = 0
        self.signed = 0

    @property
    def insecure(self) -> bool:
        return self.keys is None

    def next_counter(self) -> int:
        c = self._epoch_us + int((self._mono() - self._mono0) * 1e6)
        self._last = max(c, self._last + 1)
        return self._last

    def sign(self, msg):
        import lcmtypes
        if not isinstance(getattr(msg, "auth", None), lcmtypes.auth_t):
            msg.auth = lcmtypes.auth_t()
        a = msg.auth
        a.sender_id = self.sender_id
        a.counter = self.next_counter()
        a.mac = _ZERO_MAC
        if self.keys is None:
            a.key_id = 0
        else:
            ring = self.keys.current()
            a.key_id = ring.active
            a.mac = _mac(ring.keys[ring.active], msg)
        self.signed += 1
        return msg

    def publish(self, bus, channel: str, msg) -> None:
        """Stamp ``seq`` (and a zero ``utime``) as :meth:`Bus.publish` would, then sign and
        publish: the MAC covers every field as sent."""
        if hasattr(msg, "seq"):
            msg.seq = bus.next_seq(channel)
        if getattr(msg, "utime", None) == 0:
            msg.utime = bus.utime()
        self.sign(msg)
        bus.publish(channel, msg, stamp=False)


# ---------------------------------------------------------------------------
# receiving
# ---------------------------------------------------------------------------

@dataclass
class _Sender:
    last: int = 0                 # last accepted counter
    offset_us: float | None = None  # learned max(counter - receive time)
    t_us: float = 0.0             # receive time of the last accepted command
    accepted: int = 0


@dataclass
class Verifier:
    """Checks commands for one receiver. ``keys`` None needs ``insecure=True``.

    :meth:`check` returns None when the command is accepted, else the reason (one of
    :data:`REASONS`), counted in :attr:`counters`.
    """
    keys: KeySource | None
    insecure: bool = False
    clock: Callable[[], float] = time.monotonic
    window_s: float = 1.0
    drift: float = 1e-3              # allowed clock-rate difference, s per s
    max_senders: int = 64
    state_path: Path | None = None   # replay high-water marks survive a restart
    name: str = ""
    counters: dict = field(default_factory=dict)
    last_rejection: str = ""

    def __post_init__(self):
        if self.keys is None and not self.insecure:
            raise ValueError("a Verifier needs keys, or insecure=True")
        if not self.window_s > 0:
            raise ValueError("window_s must be > 0")
        self.counters = {"accepted": 0, "accepted_unsigned": 0, **{r: 0 for r in REASONS}}
        self._senders: dict[str, _Sender] = {}
        self._state_dirty = False
        self._next_save = 0.0
        self.state_path = Path(self.state_path) if self.state_path else None
        if self.state_path:
            self._load_state()
        if self.insecure:
            log.warning(INSECURE_BANNER.format(why=f"{self.name or 'receiver'} accepts "
                                                   "unsigned commands"))

    # -- the check ------------------------------------------------------------
    def check(self, msg, channel: str = "") -> str | None:
        a = getattr(msg, "auth", None)
        if a is None:
            return self._reject("malformed", "no auth block", channel, "")
        verified = False
        if a.key_id == 0:
            if not self.insecure:
                return self._reject("unsigned", "unsigned command", channel, a.sender_id)
        elif self.keys is not None:
            key = self.keys.current().keys.get(a.key_id)
            if key is None:
                return self._reject("unknown_key", f"key id {a.key_id}", channel, a.sender_id)
            if len(a.mac) != MAC_BYTES or not hmac.compare_digest(_mac(key, msg), bytes(a.mac)):
                return self._reject("bad_mac", "MAC does not match", channel, a.sender_id)
            verified = True
        # unsigned legacy senders without a counter use their utime as one
        token = a.counter if a.counter > 0 or verified else getattr(msg, "utime", 0)
        if token <= 0:
            return self._reject("malformed", "counter must be > 0", channel, a.sender_id)
        return self._fresh(a.sender_id, int(token), channel, verified)

    def _fresh(self, sender: str, token: int, channel: str, verified: bool) -> str | None:
        now_us = self.clock() * 1e6
        st = self._senders.get(sender)
        if st is not None and token <= st.last:
            return self._reject("replayed", f"counter {token} <= {st.last}", channel, sender)
        offset = None
        if st is not None and st.offset_us is not None:
            offset = st.offset_us - self.drift * max(0.0, now_us - st.t_us)
            late_us = offset - (token - now_us)
            if late_us > self.window_s * 1e6:
                return self._reject("stale", f"{late_us / 1e6:.2f} s late", channel, sender)
        if st is None:
            st = self._new_sender(sender)
        obs = token - now_us
        st.offset_us = obs if offset is None else max(offset, obs)
        st.last, st.t_us = token, now_us
        st.accepted += 1
        self._state_dirty = True
        self.counters["accepted" if verified or not self.insecure else "accepted_unsigned"] += 1
        return None

    def _new_sender(self, sender: str) -> _Sender:
        if len(self._senders) >= self.max_senders:
            oldest = min(self._senders, key=lambda s: self._senders[s].t_us)
            del self._senders[oldest]
        st = self._senders[sender] = _Sender()
        return st

    def _reject(self, reason: str, detail: str, channel: str, sender: str) -> str:
        n = self.counters[reason] = self.counters[reason] + 1
        self.last_rejection = f"{reason} on {channel or '?'} from {sender or '?'}: {detail}"
        if n in (1, 10, 100) or n % 1000 == 0:
            log.warning("%s: rejected %d %s command(s); last: %s", self.name or "receiver", n,
                        reason, self.last_rejection)
        return reason

    @property
    def rejected(self) -> int:
        return sum(self.counters[r] for r in REASONS)

    # -- replay state across restarts -------------------------------------------
    def _load_state(self):
        try:
            data = json.loads(self.state_path.read_text())
            marks = {str(k): int(v) for k, v in data.get("last_counter", {}).items()}
        except FileNotFoundError:
            return
        except (OSError, ValueError, AttributeError, TypeError) as e:
            log.warning("%s: ignoring unreadable replay state %s: %s", self.name,
                        self.state_path, e)
            return
        for sender, last in list(marks.items())[: self.max_senders]:
            self._senders[sender] = _Sender(last=last)

    def save_state(self, force: bool = False) -> None:
        """Write the senders' last counters (atomically); at most once a second."""
        if not self.state_path or not (self._state_dirty or force):
            return
        now = self.clock()
        if not force and now < self._next_save:
            return
        self._next_save = now + 1.0
        tmp = self.state_path.with_name(f".{self.state_path.name}.tmp")
        try:
            tmp.write_text(json.dumps({"last_counter": {s: st.last for s, st in
                                                        self._senders.items()}}))
            os.replace(tmp, self.state_path)
            self._state_dirty = False
        except OSError as e:
            log.warning("%s: cannot save replay state %s: %s", self.name, self.state_path, e)

    # -- status -------------------------------------------------------------------
    def status(self, robot_id: int, utime: int = 0):
        """The receiver's ``auth_status_t`` (publish it on its ``*_AUTH`` channel)."""
        import lcmtypes
        m = lcmtypes.auth_status_t()
        m.utime = utime
        m.robot_id = robot_id
        m.receiver = self.name
        m.mode = m.MODE_INSECURE if self.insecure else m.MODE_VERIFY
        ring = self.keys.current() if self.keys else None
        m.key_file = str(self.keys.path) if self.keys else ""
        m.n_keys = len(ring.keys) if ring else 0
        m.key_ids = sorted(ring.keys) if ring else []
        c = self.counters
        m.accepted, m.accepted_unsigned = c["accepted"], c["accepted_unsigned"]
        m.bad_mac, m.unknown_key, m.replayed = c["bad_mac"], c["unknown_key"], c["replayed"]
        m.stale, m.unsigned_rejected, m.malformed = c["stale"], c["unsigned"], c["malformed"]
        m.senders = len(self._senders)
        m.key_reloads = self.keys.reloads if self.keys else 0
        m.key_errors = self.keys.errors if self.keys else 0
        m.last_rejection = self.last_rejection
        m.key_error = self.keys.last_error if self.keys else ""
        return m


# ---------------------------------------------------------------------------
# command-line glue
# ---------------------------------------------------------------------------

def add_auth_args(parser, receiver: bool = False) -> None:
    g = parser.add_argument_group("command authentication (docs/safety.md)")
    g.add_argument("--key-file", default=None, metavar="FILE",
                   help=f"key file (TOML, mode 0600; default ${ENV_KEY_FILE}); "
                        + ("commands not signed with one of its keys are rejected" if receiver
                           else "commands are signed with its active key"))
    g.add_argument("--insecure", action="store_true",
                   help=("also accept unsigned commands" if receiver else
                         "send unsigned commands when no key file is given")
                        + " (unsafe next to real robots; logged loudly)")
    if receiver:
        g.add_argument("--auth-state", default=None, metavar="FILE",
                       help="keep each sender's last accepted counter here, so commands "
                            "recorded before a restart cannot be replayed after it")
        g.add_argument("--cmd-freshness", type=cliargs.float_range(0.0, 3600.0, lo_open=True),
                       default=1.0, metavar="S",
                       help="reject a command arriving more than S seconds later than its "
                            "sender's counter says, measured on this machine's own clock "
                            "(no clock agreement between machines needed; default %(default)s)")


def _key_source(args, clock) -> KeySource | None:
    path = args.key_file or os.environ.get(ENV_KEY_FILE) or None
    if path is None:
        if args.insecure:
            return None
        raise AuthConfigError(
            "no key file: commands must be signed; give --key-file FILE (or "
            f"${ENV_KEY_FILE}; create one with `python -m mrobot_common.keytool new FILE`), "
            "or --insecure for a lab that chooses unsigned operation")
    return KeySource(path, clock)


def signer_from_args(args, sender_id: str, mono: Callable[[], float] = time.monotonic,
                     wall: Callable[[], float] = time.time) -> Signer:
    keys = _key_source(args, mono)
    if keys is None:
        log.warning(INSECURE_BANNER.format(why=f"{sender_id} sends unsigned commands"))
    return Signer(sender_id, keys, wall=wall, mono=mono)


def verifier_from_args(args, clock: Callable[[], float] = time.monotonic, name: str = "") -> Verifier:
    window = getattr(args, "cmd_freshness", 1.0)
    if not (isinstance(window, (int, float)) and 0 < window < float("inf")):
        raise ConfigError(f"--cmd-freshness must be a finite number > 0, got {window}")
    keys = _key_source(args, clock)
    return Verifier(keys, insecure=args.insecure, clock=clock, window_s=float(window),
                    state_path=getattr(args, "auth_state", None), name=name)

"""Command authentication in the ``auth_t`` every command embeds: a team HMAC-SHA256 key,
or an Ed25519 key per sender role (``key_id < 0``) checked against public keys.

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

Per-role keys (``keytool new FILE --sender ID``; ``keytool team DIR``): a sender's private
key file names its sender id and holds Ed25519 seeds under negative key ids; receivers hold
only a trust file of public keys, each bound to one sender id::

    sender = "planner@base"     # role key file, mode 0600, on the sender's host only
    active = -123456
    [keys]
    -123456 = "64 hex digits"   # Ed25519 seed

    [keys]                      # trust file (public; not writable by group or others)
    -123456 = { sender = "planner@base", public = "64 hex digits" }

``auth_t`` is unchanged: an Ed25519 signature ``R || S`` (64 bytes) travels as ``mac`` = R
and ``sender_id`` = ``ID#`` + base64url(S) (43 characters); it covers the encoded message
with ``mac`` zeroed and ``sender_id`` = ID. :meth:`Verifier.check` strips the suffix, so code
after it sees the plain sender id.
"""
from __future__ import annotations

import base64
import functools
import hashlib
import hmac
import logging
import os
import re
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from mrobot_common import cliargs, replay_state, tomlfile
from mrobot_common.daemon import ConfigError

log = logging.getLogger("auth")

MAC_BYTES = 32
KEY_BYTES = 32                       # what `new`/`add` generate
MIN_KEY_BYTES = 16
MAX_KEY_ID = 2 ** 31 - 1
ENV_KEY_FILE = "MROBOT_KEY_FILE"
ENV_TRUST_FILE = "MROBOT_TRUST_FILE"
REASONS = ("bad_mac", "unknown_key", "replayed", "stale", "unsigned", "malformed",
           "wrong_key", "not_allowed")
SIG_SEP = "#"                        # sender_id = ID + "#" + base64url(S) for Ed25519
MAX_ED_ID = 2 ** 30                  # Ed25519 key ids are -1 .. -MAX_ED_ID
SENDER_RE = re.compile(r"[A-Za-z0-9_.@:+-]{1,64}")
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
    """A key file: HMAC team keys (``sender`` ""), or a role's Ed25519 seeds (negative ids)."""
    path: Path | None
    keys: dict[int, bytes]
    active: int
    sender: str = ""

    @property
    def ed25519(self) -> bool:
        return bool(self.sender)

    def fingerprint(self, key_id: int) -> str:
        if self.ed25519:
            return hashlib.sha256(public_key(self.keys[key_id])).hexdigest()[:12]
        return hashlib.sha256(self.keys[key_id]).hexdigest()[:12]


@dataclass(frozen=True)
class TrustEntry:
    sender: str
    public: bytes


@dataclass(frozen=True)
class Trust:
    """A trust file: Ed25519 public keys by key id, each bound to one sender id."""
    path: Path | None
    keys: dict[int, TrustEntry]

    def fingerprint(self, key_id: int) -> str:
        return hashlib.sha256(self.keys[key_id].public).hexdigest()[:12]


def _ed():
    from cryptography.hazmat.primitives.asymmetric import ed25519
    return ed25519


def public_key(seed: bytes) -> bytes:
    from cryptography.hazmat.primitives import serialization as ser
    return _ed().Ed25519PrivateKey.from_private_bytes(seed).public_key().public_bytes(
        ser.Encoding.Raw, ser.PublicFormat.Raw)


def ed_key_id(public: bytes) -> int:
    """A role key's id, derived from its public key (no team-wide numbering needed)."""
    return -(1 + int.from_bytes(hashlib.sha256(public).digest()[:4], "big") % MAX_ED_ID)


def new_role_key() -> tuple[int, bytes]:
    seed = os.urandom(KEY_BYTES)
    return ed_key_id(public_key(seed)), seed


def _line_of(text: str, key: str, table: str | None = None) -> str:
    line = tomlfile.key_line(text, table, key)
    return f":{line}" if line else ""


def check_permissions(path: Path, what: str = "key file", mask: int = 0o077) -> os.stat_result:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise AuthConfigError(f"{path}: {what} not found") from None
    except OSError as e:
        raise AuthConfigError(f"{path}: cannot read the {what}: {e.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise AuthConfigError(f"{path}: {what} is not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & mask and mask == 0o077:
        raise AuthConfigError(
            f"{path}: key file is accessible by group or others (mode {mode:04o}); "
            f"refusing to use it: run `chmod 600 {path}` (and replace the keys if others "
            f"may have read them)")
    if mode & mask:
        raise AuthConfigError(
            f"{path}: {what} is writable by group or others (mode {mode:04o}); refusing to "
            f"use it (anyone who can write it can add a key): run `chmod 644 {path}`")
    return st


def parse_keyring(text: str, path: Path | None = None) -> Keyring:
    where = str(path) if path else "<key file>"
    raw = tomlfile.parse(text, where, AuthConfigError, "key file")
    for k in raw:
        if k not in ("active", "keys", "sender"):
            raise AuthConfigError(f"{where}{_line_of(text, k)}: {k}: unknown field "
                                  f"(expected active, [keys] and, for a role key, sender)")
    sender = raw.get("sender", "")
    if "sender" in raw and (not isinstance(sender, str) or not SENDER_RE.fullmatch(sender)):
        raise AuthConfigError(f"{where}{_line_of(text, 'sender')}: sender: must be a sender id "
                              f"of 1-64 letters, digits or _.@:+-")
    keys_tbl = raw.get("keys")
    if not isinstance(keys_tbl, dict) or not keys_tbl:
        raise AuthConfigError(f"{where}: keys: needs a [keys] table with at least one key")
    keys: dict[int, bytes] = {}
    for kid, hexkey in keys_tbl.items():
        loc = f"{where}{_line_of(text, kid, 'keys')}: keys.{kid}"
        if sender:
            _check_ed_id(kid, loc)
        elif not re.fullmatch(r"[0-9]+", kid) or not 1 <= int(kid) <= MAX_KEY_ID:
            raise AuthConfigError(f"{loc}: key id must be an integer 1..{MAX_KEY_ID}"
                                  + (" (negative ids are Ed25519 role keys: add sender = ...)"
                                     if kid.startswith("-") else ""))
        if not isinstance(hexkey, str) or not re.fullmatch(r"(?:[0-9a-fA-F]{2})+", hexkey):
            raise AuthConfigError(f"{loc}: must be a string of hex digits")
        key = bytes.fromhex(hexkey)
        if sender and len(key) != KEY_BYTES:
            raise AuthConfigError(f"{loc}: an Ed25519 seed is {KEY_BYTES} bytes, got {len(key)}")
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
    return Keyring(path, keys, active, sender)


def _check_ed_id(kid: str, loc: str) -> None:
    if not re.fullmatch(r"-[0-9]+", kid) or not -MAX_ED_ID <= int(kid) <= -1:
        raise AuthConfigError(f"{loc}: an Ed25519 key id must be an integer -{MAX_ED_ID}..-1")


def parse_trust(text: str, path: Path | None = None) -> Trust:
    where = str(path) if path else "<trust file>"
    raw = tomlfile.parse(text, where, AuthConfigError, "trust file")
    for k in raw:
        if k != "keys":
            raise AuthConfigError(f"{where}{_line_of(text, k)}: {k}: unknown field "
                                  f"(expected [keys])")
    tbl = raw.get("keys")
    if not isinstance(tbl, dict) or not tbl:
        raise AuthConfigError(f"{where}: keys: needs a [keys] table with at least one key")
    keys: dict[int, TrustEntry] = {}
    for kid, ent in tbl.items():
        loc = f"{where}{_line_of(text, kid, 'keys')}: keys.{kid}"
        _check_ed_id(kid, loc)
        if not isinstance(ent, dict) or set(ent) != {"sender", "public"}:
            raise AuthConfigError(f"{loc}: must be {{ sender = \"ID\", public = \"64 hex "
                                  f"digits\" }}")
        snd, pub = ent["sender"], ent["public"]
        if not isinstance(snd, str) or not SENDER_RE.fullmatch(snd):
            raise AuthConfigError(f"{loc}: sender: must be a sender id of 1-64 letters, "
                                  f"digits or _.@:+-")
        if not isinstance(pub, str) or not re.fullmatch(r"[0-9a-fA-F]{64}", pub):
            raise AuthConfigError(f"{loc}: public: must be 64 hex digits (an Ed25519 key)")
        if ed_key_id(bytes.fromhex(pub)) != int(kid):
            raise AuthConfigError(f"{loc}: the id does not belong to this public key "
                                  f"(expected {ed_key_id(bytes.fromhex(pub))})")
        keys[int(kid)] = TrustEntry(snd, bytes.fromhex(pub))
    return Trust(path, keys)


def load_trust(path) -> Trust:
    """Read and check a trust file; one that group or others may write is refused."""
    path = Path(path)
    check_permissions(path, what="trust file", mask=0o022)
    return parse_trust(tomlfile.read_text(path, AuthConfigError, "the trust file"), path)


def format_trust(trust: Trust) -> str:
    lines = ["# mrobot trust file: public keys of the team's senders (python -m "
             "mrobot_common.keytool)", "", "[keys]"]
    lines += [f'{kid} = {{ sender = "{e.sender}", public = "{e.public.hex()}" }}'
              for kid, e in sorted(trust.keys.items(), key=lambda kv: (kv[1].sender, kv[0]))]
    return "\n".join(lines) + "\n"


def write_trust(path, trust: Trust) -> None:
    _write_atomic(Path(path), format_trust(trust), 0o644)


def load_keyring(path) -> Keyring:
    """Read and check a key file; every error names the file."""
    path = Path(path)
    check_permissions(path)
    return parse_keyring(tomlfile.read_text(path, AuthConfigError, "the key file"), path)


def format_keyring(ring: Keyring) -> str:
    lines = ["# mrobot command keys: keep this file mode 0600 (python -m mrobot_common.keytool)"]
    lines += [f'sender = "{ring.sender}"'] if ring.sender else []
    lines += [f"active = {ring.active}", "", "[keys]"]
    lines += [f'{kid} = "{ring.keys[kid].hex()}"' for kid in sorted(ring.keys)]
    return "\n".join(lines) + "\n"


def write_keyring(path, ring: Keyring) -> None:
    """Write atomically with mode 0600 (a reader never sees half a file)."""
    _write_atomic(Path(path), format_keyring(ring), 0o600)


def _write_atomic(path: Path, text: str, mode: int, sync: bool = True) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        os.fchmod(fd, mode)
        os.write(fd, text.encode())
        if sync:
            os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


class KeySource:
    """A key file kept current: :meth:`current` re-reads it when its mtime, size or inode
    changed (checked at most every ``check_s``). A broken new version (bad mode, bad
    syntax) is refused loudly and the previous keys stay in use."""

    def __init__(self, path, clock: Callable[[], float] = time.monotonic, check_s: float = 1.0,
                 loader: Callable = None):
        self.path = Path(path)
        self.loader = loader or load_keyring
        self.clock = clock
        self.check_s = check_s
        self.reloads = 0
        self.errors = 0
        self.last_error = ""
        self._sig = self._signature()
        self.ring = self.loader(self.path)        # at start a bad file is fatal (exit 2)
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
            ring = self.loader(self.path)
        except AuthConfigError as e:
            self.errors += 1
            self.last_error = str(e)
            log.error("key file reload refused, keeping key ids %s: %s",
                      sorted(self.ring.keys), e)
            return
        if ring != self.ring:
            log.warning("key file %s reloaded: key ids %s (was %s)",
                        self.path, sorted(ring.keys), sorted(self.ring.keys))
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


def _signed_bytes(msg, sender: str) -> bytes:
    """What an Ed25519 signature covers: the message with ``mac`` zeroed and ``sender_id``
    the plain sender id (both restored after)."""
    saved = msg.auth.mac, msg.auth.sender_id
    msg.auth.mac, msg.auth.sender_id = _ZERO_MAC, sender
    try:
        return msg.encode()
    finally:
        msg.auth.mac, msg.auth.sender_id = saved


@functools.lru_cache(maxsize=64)
def _private(seed: bytes):
    return _ed().Ed25519PrivateKey.from_private_bytes(seed)


@functools.lru_cache(maxsize=256)
def _public(pub: bytes):
    return _ed().Ed25519PublicKey.from_public_bytes(pub)


def _ed_sign(seed: bytes, msg, sender: str) -> None:
    sig = _private(seed).sign(_signed_bytes(msg, sender))
    msg.auth.mac = sig[:MAC_BYTES]
    msg.auth.sender_id = sender + SIG_SEP + base64.urlsafe_b64encode(sig[MAC_BYTES:]).decode()[:43]


def split_sender(sender_id: str) -> tuple[str, bytes | None]:
    """``ID#<43 base64url>`` -> (ID, the signature's second half); (sender_id, None) if none."""
    base, sep, tail = sender_id.rpartition(SIG_SEP)
    if not sep or len(tail) != 43:
        return sender_id, None
    try:
        half = base64.urlsafe_b64decode(tail + "=")
    except ValueError:
        return base, None
    if len(half) != MAC_BYTES or base64.urlsafe_b64encode(half).decode()[:43] != tail:
        return base, None                  # only the one canonical spelling
    return base, half


# ---------------------------------------------------------------------------
# sending
# ---------------------------------------------------------------------------

class Signer:
    """Signs the commands of one sender. ``keys`` None = unsigned (insecure) operation:
    ``key_id`` 0 and a zero MAC, but sender id and counter are still filled. A role key
    file (Ed25519) names the sender id itself: it replaces ``sender_id``."""

    def __init__(self, sender_id: str, keys: KeySource | None, *,
                 wall: Callable[[], float] = time.time,
                 mono: Callable[[], float] = time.monotonic):
        if not sender_id:
            raise ValueError("a sender needs a non-empty sender id")
        self.sender_id = sender_id
        self.keys = keys
        if keys is not None and keys.current().ed25519:
            self.sender_id = keys.current().sender
            if self.sender_id != sender_id:
                log.info("signing as %s (the sender id of %s)", self.sender_id, keys.path)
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
            if ring.ed25519:
                _ed_sign(ring.keys[ring.active], msg, self.sender_id)
            else:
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


def boot_id() -> str:
    """This boot of the machine: a monotonic clock is comparable only within one."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def _wall_of(clock) -> Callable[[], float]:
    """The wall clock that goes with ``clock`` when it is a Clock's bound ``monotonic``
    (so a simulated, scaled or fake clock pairs with its own ``time``), else time.time."""
    owner = getattr(clock, "__self__", None)
    return getattr(owner, "time", None) or time.time


@dataclass
class Verifier:
    """Checks commands for one receiver. ``keys`` (HMAC team keys) and/or ``trust``
    (Ed25519 public keys of the roles); neither needs ``insecure=True``. ``allow`` maps a
    channel to the sender ids accepted on it (None: no allow-list).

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
    trust: KeySource | None = None   # a KeySource(loader=load_trust)
    allow: dict | None = None        # channel -> frozenset of sender ids ("*": any)
    wall: Callable[[], float] | None = None   # for first contact; default: the clock's own
    first_contact_s: float = 10.0    # a signed sender never seen: counter at most this old
    # (not applied to unsigned commands of insecure mode: anyone can forge their counter)

    def __post_init__(self):
        if self.keys is None and self.trust is None and not self.insecure:
            raise ValueError("a Verifier needs keys, or insecure=True")
        if not self.window_s > 0:
            raise ValueError("window_s must be > 0")
        if not self.first_contact_s > 0:
            raise ValueError("first_contact_s must be > 0")
        self.wall = self.wall or _wall_of(self.clock)
        self.counters = {"accepted": 0, "accepted_unsigned": 0, **{r: 0 for r in REASONS}}
        self._senders: dict[str, _Sender] = {}
        self._unsynced = False
        self._next_save = 0.0
        self._persist_errors = 0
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
        if a.key_id < 0:
            reason = self._check_ed25519(msg, channel)
            if reason:
                return reason
            verified = True
        elif a.key_id == 0:
            if not self.insecure:
                return self._reject("unsigned", "unsigned command", channel, a.sender_id)
        elif self.keys is not None:
            key = self.keys.current().keys.get(a.key_id)
            if key is None:
                return self._reject("unknown_key", f"key id {a.key_id}", channel, a.sender_id)
            if len(a.mac) != MAC_BYTES or not hmac.compare_digest(_mac(key, msg), bytes(a.mac)):
                return self._reject("bad_mac", "MAC does not match", channel, a.sender_id)
            verified = True
        elif not self.insecure:
            return self._reject("unknown_key", f"key id {a.key_id} (no team key file)",
                                channel, a.sender_id)
        if self.allow is not None:
            ok = self.allow.get(channel)
            if ok is None or not (a.sender_id in ok or "*" in ok):
                why = ("no allow-list for this channel" if ok is None else
                       f"not in its allow-list ({', '.join(sorted(ok))})")
                return self._reject("not_allowed", why, channel, a.sender_id)
        # unsigned legacy senders without a counter use their utime as one
        token = a.counter if a.counter > 0 or verified else getattr(msg, "utime", 0)
        if token <= 0:
            return self._reject("malformed", "counter must be > 0", channel, a.sender_id)
        return self._fresh(a.sender_id, int(token), channel, verified)

    def _check_ed25519(self, msg, channel: str) -> str | None:
        """Verify an Ed25519 signature and that the key belongs to the sender id it claims;
        leaves the plain sender id in ``msg.auth.sender_id``."""
        a = msg.auth
        base, half = split_sender(a.sender_id)
        a.sender_id = base
        entry = self.trust.current().keys.get(a.key_id) if self.trust else None
        if entry is None:
            return self._reject("unknown_key", f"key id {a.key_id} not in the trust file",
                                channel, base)
        if half is None or len(a.mac) != MAC_BYTES:
            return self._reject("bad_mac", "no Ed25519 signature", channel, base)
        from cryptography.exceptions import InvalidSignature
        try:
            _public(entry.public).verify(bytes(a.mac) + half, _signed_bytes(msg, base))
        except InvalidSignature:
            return self._reject("bad_mac", "Ed25519 signature does not match", channel, base)
        if base != entry.sender:
            return self._reject("wrong_key", f"signed with the key of {entry.sender} "
                                f"(id {a.key_id})", channel, base)
        return None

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
        elif verified:  # first contact: nothing learned yet, so at most first_contact_s
            age_s = self.wall() - token / 1e6
            if age_s > self.first_contact_s:
                return self._reject("stale", f"first contact with a counter {age_s:.1f} s "
                                    f"older than this receiver's clock (limit "
                                    f"{self.first_contact_s:g} s)", channel, sender)
        if st is None:
            st = self._new_sender(sender)
        obs = token - now_us
        st.offset_us = obs if offset is None else max(offset, obs)
        st.last, st.t_us = token, now_us
        st.accepted += 1
        self._persist()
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
    # Written on every accepted command, before it acts (mrobot_common.replay_state: one
    # pwrite, no fsync -- the page cache outlives a kill -9 of the process), and fsync'd
    # at most once a second by save_state() (power loss). The learned offsets are kept
    # with the boot id: they are on this machine's monotonic clock, valid until a reboot.
    def _state(self) -> dict:
        snd = self._senders
        return {"boot_id": self._boot, "last_counter": {s: st.last for s, st in snd.items()},
                "offset_us": {s: [st.offset_us, st.t_us] for s, st in snd.items()
                              if st.offset_us is not None}}

    def _load_state(self):
        self._boot = boot_id()
        self._file = replay_state.StateFile(self.state_path)
        try:
            data = self._file.load() or {}
            marks = {str(k): int(v) for k, v in data.get("last_counter", {}).items()}
            offs = data.get("offset_us", {}) if data.get("boot_id") == self._boot else {}
            offs = {str(k): (float(v[0]), float(v[1])) for k, v in offs.items()}
        except (OSError, ValueError, AttributeError, TypeError, IndexError) as e:
            log.warning("%s: ignoring unreadable replay state %s: %s", self.name,
                        self.state_path, e)
            return
        for sender, last in list(marks.items())[: self.max_senders]:
            off, t_us = offs.get(sender, (None, 0.0))
            self._senders[sender] = _Sender(last=last, offset_us=off, t_us=t_us)

    def _persist(self) -> None:
        if not self.state_path:
            return
        try:
            self._file.write(self._state())
            self._unsynced = True
        except OSError as e:
            self._persist_errors += 1
            if self._persist_errors in (1, 10, 100) or self._persist_errors % 1000 == 0:
                log.error("%s: cannot save replay state %s (%d times): %s", self.name,
                          self.state_path, self._persist_errors, e)

    def save_state(self, force: bool = False) -> None:
        """Make the replay state durable (fsync); at most once a second."""
        if not self.state_path or not (self._unsynced or force):
            return
        now = self.clock()
        if not force and now < self._next_save:
            return
        self._next_save = now + 1.0
        try:
            if force and not self._unsynced:
                self._file.write(self._state())
            self._file.sync()
            self._unsynced = False
        except OSError as e:
            log.warning("%s: cannot save replay state %s: %s", self.name, self.state_path, e)

    def read_state(self) -> dict:
        """The replay state as a successor would load it (for tools and tests)."""
        return replay_state.StateFile(self.state_path).load() or {}

    # -- status -------------------------------------------------------------------
    def status(self, robot_id: int, utime: int = 0):
        """The receiver's ``auth_status_t`` (publish it on its ``*_AUTH`` channel)."""
        import lcmtypes
        m = lcmtypes.auth_status_t()
        m.utime = utime
        m.robot_id = robot_id
        m.receiver = self.name
        m.mode = m.MODE_INSECURE if self.insecure else m.MODE_VERIFY
        srcs = [k for k in (self.keys, self.trust) if k is not None]
        m.key_file = ", ".join(str(k.path) for k in srcs)
        m.key_ids = sorted(kid for k in srcs for kid in k.current().keys)
        m.n_keys = len(m.key_ids)
        c = self.counters
        m.accepted, m.accepted_unsigned = c["accepted"], c["accepted_unsigned"]
        m.bad_mac, m.unknown_key, m.replayed = c["bad_mac"], c["unknown_key"], c["replayed"]
        m.stale, m.unsigned_rejected, m.malformed = c["stale"], c["unsigned"], c["malformed"]
        m.senders = len(self._senders)
        m.key_reloads = sum(k.reloads for k in srcs)
        m.key_errors = sum(k.errors for k in srcs)
        extra = [f"{r}={c[r]}" for r in ("wrong_key", "not_allowed") if c[r]]
        m.last_rejection = (f"[{' '.join(extra)}] " if extra else "") + self.last_rejection
        m.key_error = "; ".join(k.last_error for k in srcs if k.last_error)
        return m


# ---------------------------------------------------------------------------
# command-line glue
# ---------------------------------------------------------------------------

def add_auth_args(parser, receiver: bool = False) -> None:
    g = parser.add_argument_group("command authentication (docs/safety.md)")
    g.add_argument("--key-file", default=None, metavar="FILE",
                   help=f"key file (TOML, mode 0600; default ${ENV_KEY_FILE}): the team's HMAC "
                        "keys or this sender's own Ed25519 role key; "
                        + ("commands not signed with one of the team keys are rejected"
                           if receiver else "commands are signed with its active key"))
    g.add_argument("--insecure", action="store_true",
                   help=("also accept unsigned commands" if receiver else
                         "send unsigned commands when no key file is given")
                        + " (unsafe next to real robots; logged loudly)")
    if receiver:
        g.add_argument("--trust-file", default=None, metavar="FILE",
                       help=f"public Ed25519 keys of the team's senders, each bound to its "
                            f"sender id (default ${ENV_TRUST_FILE})")
        g.add_argument("--allow", action="append", default=None, metavar="CHANNEL=ID,ID",
                       help="sender ids accepted on CHANNEL (repeat per channel; * = any "
                            "signed sender); given once, a channel without a list accepts none")
        g.add_argument("--auth-state", default=None, metavar="FILE",
                       help="keep each sender's last accepted counter here (written before "
                            "a command acts), so nothing is accepted twice across a restart")
        g.add_argument("--cmd-freshness", type=cliargs.float_range(0.0, 3600.0, lo_open=True),
                       default=1.0, metavar="S",
                       help="reject a command arriving more than S seconds later than its "
                            "sender's counter says, measured on this machine's own clock "
                            "(no clock agreement between machines needed; default %(default)s)")
        g.add_argument("--first-contact-age", type=cliargs.float_range(0.0, 1e9, lo_open=True),
                       default=10.0, metavar="S",
                       help="from a sender this receiver knows nothing of, accept a command "
                            "only if its counter (the sender's clock) is at most S seconds "
                            "older than this machine's clock (default %(default)s)")


def parse_allow(items) -> dict[str, frozenset] | None:
    """``["R3_MOTION_CMD=planner@base,console@base", ...]`` -> {channel: ids}."""
    if not items:
        return None
    out: dict[str, frozenset] = {}
    for it in items:
        ch, sep, ids = it.partition("=")
        names = [n.strip() for n in ids.split(",") if n.strip()]
        if not sep or not ch.strip() or not names:
            raise ConfigError(f"--allow {it!r}: expected CHANNEL=SENDER[,SENDER...]")
        bad = [n for n in names if n != "*" and not SENDER_RE.fullmatch(n)]
        if bad:
            raise ConfigError(f"--allow {it!r}: {bad[0]!r} is not a sender id")
        out[ch.strip()] = out.get(ch.strip(), frozenset()) | frozenset(names)
    return out


def _key_path(args) -> str | None:
    return args.key_file or os.environ.get(ENV_KEY_FILE) or None


def _no_key_error() -> AuthConfigError:
    return AuthConfigError(
        "no key file: commands must be signed; give --key-file FILE (or "
        f"${ENV_KEY_FILE}; create one with `python -m mrobot_common.keytool new FILE`), "
        "or --insecure for a lab that chooses unsigned operation")


def _key_source(args, clock) -> KeySource | None:
    path = _key_path(args)
    if path is None:
        if args.insecure:
            return None
        raise _no_key_error()
    return KeySource(path, clock)


def signer_from_args(args, sender_id: str, mono: Callable[[], float] = time.monotonic,
                     wall: Callable[[], float] = time.time) -> Signer:
    keys = _key_source(args, mono)
    if keys is None:
        log.warning(INSECURE_BANNER.format(why=f"{sender_id} sends unsigned commands"))
    return Signer(sender_id, keys, wall=wall, mono=mono)


def verifier_from_args(args, clock: Callable[[], float] = time.monotonic, name: str = "") -> Verifier:
    """The receiver's Verifier: HMAC team keys from ``--key-file`` (a role key file there is
    this process's own signing key, not a verification key), Ed25519 public keys from
    ``--trust-file``, the allow-lists of ``--allow``."""
    window = getattr(args, "cmd_freshness", 1.0)
    if not (isinstance(window, (int, float)) and 0 < window < float("inf")):
        raise ConfigError(f"--cmd-freshness must be a finite number > 0, got {window}")
    trust_path = getattr(args, "trust_file", None) or os.environ.get(ENV_TRUST_FILE) or None
    trust = KeySource(trust_path, clock, loader=load_trust) if trust_path else None
    keys = None
    if _key_path(args) is not None or trust is None:
        keys = _key_source(args, clock)
        if keys is not None and keys.current().ed25519:
            if trust is None:
                raise AuthConfigError(f"{keys.path}: a role key (sender "
                                      f"{keys.current().sender}) signs; to verify commands "
                                      f"give the team's --trust-file")
            keys = None
    return Verifier(keys, insecure=args.insecure, clock=clock, window_s=float(window),
                    state_path=getattr(args, "auth_state", None), name=name, trust=trust,
                    allow=parse_allow(getattr(args, "allow", None)),
                    first_contact_s=float(getattr(args, "first_contact_age", 10.0)))

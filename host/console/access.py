"""Who may talk to the console: the Origin check and the control token.

The console makes a secret at start (or reads it from ``--token-file``) and prints the
URL that carries it (``/team?token=...``, as Jupyter does). The first request with the
right token gets a session: an ``HttpOnly`` ``SameSite=Strict`` cookie (``Secure`` over
HTTPS), and the token is dropped from the address bar by a redirect. A session is a
random nonce with its HMAC-SHA256 under the token, so a console restarted with the same
``--token-file`` still knows its pages' sessions (a new token ends them all). A page whose
WebSocket carries a valid session (or, for scripts, ``?token=`` or ``Authorization:
token ...`` on the socket's request) may take control; any other page only watches.

The Origin check: a browser names the page that opens a WebSocket or sends a request
other than GET/HEAD in its ``Origin`` header. It must be the console's own origin
(``scheme://Host`` of the request) with a Host that names this machine (an IP literal,
``localhost``, this host's name) -- so a page of another site, or of another port of
this machine, or one reached by DNS rebinding, is refused -- or an origin given with
``--allow-origin``. A request without ``Origin`` is not from a web page (scripts,
``curl``): it passes this check and still needs the token for control.
"""
from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
import secrets
import socket
from collections import Counter
from pathlib import Path
from urllib.parse import urlsplit

MIN_TOKEN_CHARS = 16


class TokenError(ValueError):
    pass


def load_or_make_token(path: str | None) -> str:
    """The token in ``path`` (made there, mode 0600, when the file does not exist), or a
    fresh one when ``path`` is None."""
    if path is None:
        return secrets.token_urlsafe(24)
    p = Path(path)
    if p.exists():
        try:
            tok = p.read_text().strip()
        except (OSError, UnicodeDecodeError) as e:
            raise TokenError(f"--token-file {p}: cannot read it: {e}") from None
        if len(tok) < MIN_TOKEN_CHARS or any(c.isspace() or not c.isprintable() for c in tok):
            raise TokenError(f"--token-file {p}: the token must be one word of at least "
                             f"{MIN_TOKEN_CHARS} printable characters")
        if p.stat().st_mode & 0o077:
            raise TokenError(f"--token-file {p}: others can read it (chmod 600 {p})")
        return tok
    tok = secrets.token_urlsafe(24)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(tok + "\n")
    except OSError as e:
        raise TokenError(f"--token-file {p}: cannot create it: {e}") from None
    return tok


def is_loopback(addr: str) -> bool:
    if addr == "localhost":
        return True
    try:
        return ipaddress.ip_address(addr.strip("[]")).is_loopback
    except ValueError:
        return False


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host.strip("[]"))
        return True
    except ValueError:
        return False


class Access:
    def __init__(self, token: str, tls: bool = False, allow_origins=()):
        self.token = token
        self.tls = tls
        self.scheme = "https" if tls else "http"
        self.allow_origins = {o.rstrip("/") for o in allow_origins}
        self.names = {"localhost", socket.gethostname().lower(), socket.getfqdn().lower()}
        self.port = 0
        self.refused: Counter = Counter()

    @property
    def cookie(self) -> str:
        """The session cookie's name: per port (cookies do not tell ports apart)."""
        return f"mrobot_console_{self.port}"

    # -- origin ---------------------------------------------------------------------
    def origin_refusal(self, headers) -> str | None:
        """None when the request's Origin may talk to the console, else the reason."""
        origin = headers.get("Origin")
        if origin is None:
            return None
        origin = origin.rstrip("/")
        if origin in self.allow_origins:
            return None
        host = headers.get("Host", "")
        if origin != f"{self.scheme}://{host}":
            return f"origin {origin} is not this console's ({self.scheme}://{host})"
        name = (urlsplit(origin).hostname or "").lower()
        if not (_is_ip(name) or name in self.names):
            return f"host name {name} is not a name of this machine (--allow-origin to add one)"
        return None

    # -- token and sessions ---------------------------------------------------------------
    def token_ok(self, given) -> bool:
        return isinstance(given, str) and hmac.compare_digest(given.encode(), self.token.encode())

    def _mac(self, nonce: str) -> str:
        return hmac.new(self.token.encode(), b"session:" + nonce.encode(), hashlib.sha256).hexdigest()

    def new_session(self) -> str:
        nonce = secrets.token_urlsafe(24)
        return f"{nonce}.{self._mac(nonce)}"

    def session_ok(self, sid) -> bool:
        if not (self.token and isinstance(sid, str)) or sid.count(".") != 1:
            return False
        nonce, mac = sid.split(".")
        return hmac.compare_digest(mac.encode(), self._mac(nonce).encode())

    def may_control(self, request) -> bool:
        """The request (a WebSocket's) carries a session, or the token itself."""
        if self.session_ok(request.cookies.get(self.cookie)):
            return True
        auth = request.headers.get("Authorization", "")
        if auth.startswith("token ") and self.token_ok(auth[6:].strip()):
            return True
        return self.token_ok(request.query.get("token"))

    def cookie_args(self) -> dict:
        return {"httponly": True, "samesite": "Strict", "secure": self.tls, "path": "/"}

    def url(self, host: str, port: int, path: str = "/team") -> str:
        return f"{self.scheme}://{host}:{port}{path}?token={self.token}"

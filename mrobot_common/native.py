"""Small C kernels compiled on first use and loaded through ctypes.

The localiser and the planner each ship C sources next to their Python modules
(package data, so a non-editable install has them too). :class:`NativeLib` compiles
them with the system C compiler (``$CC``, default ``cc``; it may carry a wrapper or
flags) into ``<name>-<hash>.so``, the hash covering sources, headers and flags, so an
edited source is rebuilt. Each build goes to a private temporary file that is renamed
into place: parallel processes never load a half-written library.

Where the libraries go (:func:`build_dir`): ``$MROBOT_NATIVE_DIR`` if set, else
``build/native`` beside the installed packages (the repository root of a checkout),
else, when that cannot be written (a system-wide install run by a user),
``$XDG_CACHE_HOME/mrobot/native`` (default ``~/.cache/mrobot/native``).

If no compiler is found or the build fails, :meth:`NativeLib.kernel` returns None,
logging one warning, and the caller uses its numpy path. Env ``MROBOT_NO_NATIVE=1``
forces the numpy path.
"""
from __future__ import annotations

import argparse
import ctypes
import hashlib
import logging
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Callable

log = logging.getLogger(__name__)

CFLAGS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off")
#: build/native beside the installed packages (the repository root in a checkout)
DEFAULT_DIR = Path(__file__).resolve().parents[1] / "build" / "native"
#: what a failed compile or load raises
LOAD_ERRORS = (OSError, ValueError, subprocess.SubprocessError, AttributeError)


def disabled() -> bool:
    """True when env MROBOT_NO_NATIVE asks for the numpy paths."""
    return os.environ.get("MROBOT_NO_NATIVE", "").strip() not in ("", "0")


def _writable(d: Path) -> bool:
    p = d
    while not p.exists():
        if p.parent == p:
            return False
        p = p.parent
    return p.is_dir() and os.access(p, os.W_OK | os.X_OK)


def build_dir() -> Path:
    """Folder for compiled kernels (see the module docstring for the order)."""
    env = os.environ.get("MROBOT_NATIVE_DIR", "").strip()
    if env:
        return Path(env)
    if _writable(DEFAULT_DIR):
        return DEFAULT_DIR
    cache = os.environ.get("XDG_CACHE_HOME", "").strip() or str(Path.home() / ".cache")
    return Path(cache) / "mrobot" / "native"


class NativeLib:
    """One shared library built from ``sources`` (+ ``headers`` in the hash).

    ``bind(cdll)`` declares the argument types and returns what :meth:`load` and
    :meth:`kernel` hand out (the CDLL itself or a function object carrying the rest).
    """

    def __init__(self, name: str, sources, headers=(), *, bind: Callable, what: str):
        self.name = name
        self.sources = tuple(Path(s) for s in sources)
        self.headers = tuple(Path(h) for h in headers)
        self.bind = bind
        self.what = what
        self._lock = threading.Lock()
        self._state: dict = {}

    def library_path(self, build_dir_: Path | None = None) -> Path:
        """Where the library for the current sources lives."""
        h = hashlib.sha256(b"".join(p.read_bytes() for p in self.sources + self.headers)
                           + " ".join(CFLAGS).encode()).hexdigest()[:16]
        return Path(build_dir_ or build_dir()) / f"{self.name}-{h}.so"

    def compile(self, out: Path, cc: str) -> None:
        cmd = shlex.split(cc)
        exe = shutil.which(cmd[0]) if cmd else None
        if exe is None:
            raise OSError(f"C compiler {cc!r} not found")
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=out.stem + ".", suffix=".tmp.so", dir=out.parent)
        os.close(fd)
        try:
            res = subprocess.run([exe, *cmd[1:], *CFLAGS, "-o", tmp, *map(str, self.sources),
                                  "-lm"], capture_output=True, text=True, timeout=120)
            if res.returncode != 0:
                raise OSError(f"{cc} failed (exit {res.returncode}): {res.stderr.strip()[-500:]}")
            os.replace(tmp, out)              # atomic: readers see all or nothing
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def load(self, build_dir_: Path | None = None, cc: str | None = None):
        """Compile if needed, load and bind; raises one of :data:`LOAD_ERRORS`."""
        path = self.library_path(build_dir_)
        if not path.exists():
            self.compile(path, cc or os.environ.get("CC") or "cc")
        return self.bind(ctypes.CDLL(str(path)))

    def kernel(self):
        """The bound library, or None (MROBOT_NO_NATIVE, or the build failed: one warning)."""
        if disabled():
            return None
        try:
            return self._state["lib"]
        except KeyError:
            pass
        with self._lock:
            if "lib" not in self._state:
                try:
                    self._state["lib"] = self.load()
                except LOAD_ERRORS as e:
                    log.warning("%s unavailable, using numpy: %s", self.what, e)
                    self._state["lib"] = None
        return self._state["lib"]

    def main(self, prog: str, argv=None) -> int:
        """``python -m MODULE [--build]``: build, or report whether it is built and loads."""
        p = argparse.ArgumentParser(
            prog=prog,
            description=f"Build or check the {self.what}. Without --build only reports "
                        "whether the library for the current sources is built and loads "
                        "(nothing is compiled).",
            epilog="exit codes: 0 built and loaded, 1 not built (without --build) or the "
                   "build or load failed (the numpy path will be used), 2 usage error")
        p.add_argument("--build", action="store_true",
                       help="compile now if the library for the current sources is not built")
        args = p.parse_args(argv)
        path = self.library_path()
        if not args.build and not path.exists():
            print(f"{self.what} not built (would be {path}); run with --build", file=sys.stderr)
            return 1
        try:
            self.load()
        except LOAD_ERRORS as e:
            print(f"{self.what} {'build' if args.build else 'load'} failed: {e}", file=sys.stderr)
            return 1
        print(f"native kernel ready: {path}")
        return 0

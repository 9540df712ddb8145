"""Reach a TCP port inside the private network namespace the simulations run in
(``sim.isolate``) from this machine's loopback: a browser outside opens
``http://127.0.0.1:PORT`` while the console listens on ``127.0.0.1:PORT`` inside.

Namespaces share the file system, so the two halves meet at a Unix socket: outside,
:func:`serve_tcp` accepts on ``127.0.0.1:PORT`` and connects each client to the socket;
inside, :func:`serve_unix` accepts on the socket and connects to ``127.0.0.1:PORT`` of the
namespace. Each connection is two copying threads (WebSockets and MJPEG streams are plain
byte streams); either side closing ends both directions.

:func:`run_forwarding` runs a command isolated with its port forwarded (the inside half
is ``python -m mrobot_common.portforward inside SOCK PORT -- CMD``, started in the
namespace); the command sees ``MROBOT_FORWARD_PORT=PORT`` whenever that port is reachable
from this machine (also in the ttl=0 fallback, which shares the machine's network; not
when the caller already is inside a namespace, where nothing can be forwarded).
"""
from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading

log = logging.getLogger("mrobot_common.portforward")
ENV_FORWARD = "MROBOT_FORWARD_PORT"
CHUNK = 65536


def _pump(src: socket.socket, dst: socket.socket) -> None:
    try:
        while True:
            data = src.recv(CHUNK)
            if not data:
                break
            dst.sendall(data)
    except OSError:
        pass
    finally:
        for s, how in ((dst, socket.SHUT_WR), (src, socket.SHUT_RD)):
            try:
                s.shutdown(how)
            except OSError:
                pass


def _join(a: socket.socket, connect) -> None:
    try:
        b = connect()
    except OSError as e:
        log.info("forward: cannot reach the other side: %s", e)
        a.close()
        return
    t = threading.Thread(target=_pump, args=(b, a), daemon=True)
    t.start()
    _pump(a, b)
    t.join()
    a.close()
    b.close()


def _accept_loop(listener: socket.socket, connect) -> None:
    while True:
        try:
            conn, _ = listener.accept()
        except OSError:
            return                                  # listener closed
        threading.Thread(target=_join, args=(conn, connect), daemon=True).start()


def _unix_connect(path: str):
    def connect():
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(path)
        return s
    return connect


def _tcp_connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    s.settimeout(None)                     # streams may be idle for long
    return s


def serve_tcp(port: int, sock_path: str) -> socket.socket:
    """Outside: 127.0.0.1:``port`` -> the Unix socket. Returns the listener (close it to stop).
    Raises OSError when the port is taken."""
    ls = socket.socket()
    ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    ls.bind(("127.0.0.1", port))
    ls.listen(16)
    threading.Thread(target=_accept_loop, args=(ls, _unix_connect(sock_path)), daemon=True).start()
    return ls


def serve_unix(sock_path: str, port: int) -> socket.socket:
    """Inside: the Unix socket -> 127.0.0.1:``port`` of this namespace."""
    if os.path.exists(sock_path):
        os.unlink(sock_path)
    ls = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    ls.bind(sock_path)
    os.chmod(sock_path, 0o600)
    ls.listen(16)
    threading.Thread(target=_accept_loop,
                     args=(ls, lambda: _tcp_connect(port)),
                     daemon=True).start()
    return ls


def run_child(argv: list[str], env: dict) -> int:
    """Run ``argv`` to its end, passing SIGINT/SIGTERM on; its exit code."""
    child = subprocess.Popen(argv, env=env)
    old = {s: signal.signal(s, lambda n, f: child.send_signal(n)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return child.wait()
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_forwarding(cmd: list[str], port: int, isolated_command, require: bool = False) -> int:
    """Run ``cmd`` isolated (``isolated_command(cmd, require) -> (argv, env, mode)``, the
    isolation gate's) with ``port`` of its namespace reachable at this machine's
    127.0.0.1:``port``. Raises RuntimeError (no namespace and ``require``) or OSError (the
    port is taken here)."""
    with tempfile.TemporaryDirectory(prefix="mrobot-fwd-") as d:
        sock = os.path.join(d, "port.sock")
        inner = [sys.executable, "-m", "mrobot_common.portforward", "inside", sock, str(port),
                 "--", *cmd]
        argv, env, mode = isolated_command(inner, require)
        if argv == inner:                 # no new namespace: nothing to forward
            if mode == "ttl0":            # the machine's own network: reachable as it is
                env[ENV_FORWARD] = str(port)
            return run_child(list(cmd), env)
        listener = serve_tcp(port, sock)
        try:
            return run_child(argv, env)
        finally:
            listener.close()


def main(argv=None) -> int:
    """``inside SOCK PORT -- CMD``: the namespace's half, then CMD (started by
    :func:`run_forwarding`)."""
    import argparse
    p = argparse.ArgumentParser(prog="python -m mrobot_common.portforward",
                                description="The inside half of a forwarded port: relay the "
                                            "Unix socket SOCK to 127.0.0.1:PORT, run CMD.")
    p.add_argument("where", choices=["inside"])
    p.add_argument("sock", metavar="SOCK")
    p.add_argument("port", type=int, metavar="PORT")
    p.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD [ARGS...]")
    a = p.parse_args(argv)
    cmd = a.cmd[1:] if a.cmd[:1] == ["--"] else a.cmd
    if not cmd:
        p.error("no command given")
    serve_unix(a.sock, a.port)
    return run_child(cmd, dict(os.environ, **{ENV_FORWARD: str(a.port)}))


if __name__ == "__main__":
    sys.exit(main())

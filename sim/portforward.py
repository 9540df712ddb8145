"""Reach a TCP port inside the private network namespace of :mod:`sim.isolate` from this
machine's loopback: a browser outside opens ``http://127.0.0.1:PORT`` while the console
listens on ``127.0.0.1:PORT`` inside.

Namespaces share the file system, so the two halves meet at a Unix socket: outside,
:func:`serve_tcp` accepts on ``127.0.0.1:PORT`` and connects each client to the socket;
inside, :func:`serve_unix` accepts on the socket and connects to ``127.0.0.1:PORT`` of the
namespace. Each connection is two copying threads (WebSockets and MJPEG streams are plain
byte streams); either side closing ends both directions.
"""
from __future__ import annotations

import logging
import os
import socket
import threading

log = logging.getLogger("sim.portforward")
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

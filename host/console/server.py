"""The web layer: aiohttp serving the pages and one WebSocket per page.

One asyncio loop does everything: the LCM file descriptor is a loop reader
(drained without blocking), snapshots, the dead-man check and the stop-all
repeat run on fixed-period timers (missed ticks are skipped, never bunched),
and each page has its own sender task with a latest-wins slot, so a slow page
gets fewer snapshots instead of a growing queue.
"""
from __future__ import annotations

import asyncio
import json
import logging
from importlib import resources

from aiohttp import WSMsgType, web

log = logging.getLogger("host.console.server")

PAGES = {"/": "team.html", "/team": "team.html"}
MAX_CLIENT_MESSAGE = 16 * 1024


def static_dir():
    return resources.files("host.console") / "static"


class PageConn:
    """One page's socket: direct replies in order, snapshots latest-wins."""

    def __init__(self, ws: web.WebSocketResponse):
        self.ws = ws
        self.direct: list[str] = []
        self.snapshot: str | None = None
        self.wake = asyncio.Event()
        self.dropped = 0
        self.sent = 0

    def offer_snapshot(self, text: str):
        if self.snapshot is not None:
            self.dropped += 1
        self.snapshot = text
        self.wake.set()

    def send_direct(self, obj: dict):
        self.direct.append(json.dumps(obj, separators=(",", ":")))
        self.wake.set()

    async def run(self):
        try:
            while not self.ws.closed:
                await self.wake.wait()
                self.wake.clear()
                while self.direct:
                    await self.ws.send_str(self.direct.pop(0))
                if self.snapshot is not None:
                    text, self.snapshot = self.snapshot, None
                    await self.ws.send_str(text)
                    self.sent += 1
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass


async def every(period: float, fn, stopping: asyncio.Event):
    """Call ``fn()`` every ``period`` s on fixed deadlines until ``stopping`` is set."""
    loop = asyncio.get_running_loop()
    t = loop.time() + period
    while not stopping.is_set():
        delay = t - loop.time()
        if delay > 0:
            try:
                await asyncio.wait_for(stopping.wait(), delay)
                return
            except asyncio.TimeoutError:
                pass
        try:
            fn()
        except Exception:
            log.exception("periodic task %s failed", getattr(fn, "__name__", fn))
        t += period
        now = loop.time()
        if t <= now:                                  # fell behind: skip, keep the phase
            t += period * (int((now - t) / period) + 1)


class ConsoleServer:
    def __init__(self, core):
        self.core = core
        self.pages: dict[str, PageConn] = {}
        self.app = web.Application()
        self.app.router.add_get("/ws", self.ws_handler)
        self.app.router.add_get("/api/snapshot", self.api_snapshot)
        for path in PAGES:
            self.app.router.add_get(path, self.page)
        self.app.router.add_get("/static/{name}", self.static)
        self.app.router.add_get("/favicon.ico", self.no_icon)
        self.snapshots_built = 0

    # -- http --------------------------------------------------------------------
    async def page(self, request):
        return self._file(PAGES[request.path])

    async def static(self, request):
        return self._file(request.match_info["name"])

    def _file(self, name: str):
        if "/" in name or name.startswith("."):
            raise web.HTTPNotFound()
        f = static_dir() / name
        if not f.is_file():
            raise web.HTTPNotFound()
        ctype = {"html": "text/html", "js": "application/javascript",
                 "css": "text/css", "svg": "image/svg+xml"}.get(name.rsplit(".", 1)[-1],
                                                                "application/octet-stream")
        return web.Response(body=f.read_bytes(), content_type=ctype,
                            headers={"Cache-Control": "no-cache"})

    async def no_icon(self, request):
        return web.Response(status=204)

    async def api_snapshot(self, request):
        return web.json_response(self.core.snapshot())

    # -- websocket -----------------------------------------------------------------
    async def ws_handler(self, request):
        ws = web.WebSocketResponse(max_msg_size=MAX_CLIENT_MESSAGE)
        await ws.prepare(request)
        cid = self.core.new_client(request.remote or "page")
        conn = self.pages[cid] = PageConn(ws)
        sender = asyncio.create_task(conn.run())
        conn.send_direct(self.core.welcome(cid))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    try:
                        data = json.loads(msg.data)
                    except ValueError:
                        data = None
                    reply = self.core.on_client_message(cid, data)
                    if reply is not None:
                        conn.send_direct(reply)
                elif msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
                else:                                         # binary: not part of the protocol
                    conn.send_direct(self.core.on_client_message(cid, None))
        finally:
            self.pages.pop(cid, None)
            self.core.client_gone(cid)
            sender.cancel()
        return ws

    # -- periodic ------------------------------------------------------------------
    def broadcast(self):
        if not self.pages:
            return
        text = json.dumps(self.core.snapshot(), separators=(",", ":"))
        self.snapshots_built += 1
        for conn in list(self.pages.values()):
            conn.offer_snapshot(text)

    async def run(self, host: str, port: int, stopping: asyncio.Event, ready=None):
        """Serve until ``stopping`` is set. ``ready(port)`` is called once listening."""
        core = self.core
        loop = asyncio.get_running_loop()
        fd = core.bus.fileno()
        loop.add_reader(fd, core.bus.drain, 0.0)
        runner = web.AppRunner(self.app, handle_signals=False, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, host, port, reuse_address=True)
        try:
            await site.start()
        except OSError:
            loop.remove_reader(fd)
            await runner.cleanup()
            raise
        bound = site._server.sockets[0].getsockname()[1] if site._server else port
        if ready:
            ready(bound)
        s = core.settings
        tasks = [asyncio.create_task(every(1.0 / s.snapshot_hz, self.broadcast, stopping)),
                 asyncio.create_task(every(0.1, core.tick_deadman, stopping)),
                 asyncio.create_task(every(1.0 / s.stop_repeat_hz, core.tick_stop, stopping))]
        try:
            await stopping.wait()
        finally:
            for t in tasks:
                t.cancel()
            loop.remove_reader(fd)
            for conn in list(self.pages.values()):
                await conn.ws.close()
            await runner.cleanup()

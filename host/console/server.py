"""The web layer: aiohttp serving the pages and one WebSocket per page.

One asyncio loop does everything: the LCM file descriptor is a loop reader
(drained without blocking), snapshots, the dead-man check and the stop-all
repeat run on fixed-period timers (missed ticks are skipped, never bunched),
and each page has its own sender task with a latest-wins slot, so a slow page
gets fewer snapshots instead of a growing queue. The scanner carts' tile samples go
to each page in order as direct messages (never dropped: the localisation window
colours every tile scanned), and each robot's camera as an MJPEG stream.

Access (:mod:`host.console.access`): every request passes :meth:`ConsoleServer.guard`
(the Origin check on the WebSocket and on every request other than GET/HEAD; the token
exchanged for a session cookie); each page's socket is a watcher or, with a session, a
page that may take control.
"""
from __future__ import annotations

import asyncio
import json
import logging
from importlib import resources

from aiohttp import WSMsgType, web

from .access import Access

log = logging.getLogger("host.console.server")

PAGES = {"/": "team.html", "/team": "team.html", "/scanner": "scanner.html"}
MAX_CLIENT_MESSAGE = 16 * 1024
SAMPLES_PER_MESSAGE = 200
MJPEG_BOUNDARY = "mrobotframe"
MJPEG_POLL_S = 0.05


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
        self.samples_sent: dict[int, int] = {}      # robot -> samples delivered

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


WRONG_TOKEN_PAGE = """<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">
<title>mrobot console: wrong token</title></head><body>
<h1>Wrong token</h1><p>This address carries a token the console did not make. Open the
address the console printed at start (<code>.../team?token=...</code>), or
<a href="{path}">watch without control</a>.</p></body></html>"""


class ConsoleServer:
    def __init__(self, core, access: Access | None = None, ssl_context=None):
        self.core = core
        self.access = access or Access(token="")
        self.ssl_context = ssl_context
        self.pages: dict[str, PageConn] = {}
        self.app = web.Application(middlewares=[self.guard])
        self.app.router.add_get("/ws", self.ws_handler)
        self.app.router.add_get("/api/snapshot", self.api_snapshot)
        for path in PAGES:
            self.app.router.add_get(path, self.page)
        self.app.router.add_get("/api/layout", self.api_layout)
        self.app.router.add_get("/api/scanner", self.api_scanner)
        self.app.router.add_get(r"/video/{rid:\d+}.mjpeg", self.video_stream)
        self.app.router.add_get(r"/video/{rid:\d+}.jpg", self.video_frame)
        self.app.router.add_get("/static/{name}", self.static)
        self.app.router.add_get("/favicon.ico", self.no_icon)
        self.snapshots_built = 0
        self.stopping = None
        self.mjpeg_frames = 0
        self.mjpeg_streams = 0                  # open now

    # -- access --------------------------------------------------------------------
    @web.middleware
    async def guard(self, request, handler):
        acc = self.access
        if request.method not in ("GET", "HEAD") or request.path == "/ws":
            why = acc.origin_refusal(request.headers)
            if why is not None:
                acc.refused["origin"] += 1
                log.warning("refused %s %s: %s", request.method, request.path, why)
                raise web.HTTPForbidden(text=f"refused: {why}")
        if "token" in request.query and request.path != "/ws":
            if not (acc.token and acc.token_ok(request.query["token"])):
                acc.refused["wrong token"] += 1
                log.warning("refused %s: wrong token", request.path)
                return web.Response(status=403, content_type="text/html",
                                    text=WRONG_TOKEN_PAGE.format(path=request.path))
            query = {k: v for k, v in request.query.items() if k != "token"}
            resp = web.HTTPSeeOther(request.rel_url.with_query(query))
            resp.set_cookie(acc.cookie, acc.new_session(), **acc.cookie_args())
            raise resp
        return await handler(request)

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

    async def api_layout(self, request):
        lay = self.core.layout
        if lay is None:
            raise web.HTTPNotFound(text="the console runs without --layout")
        return web.json_response(lay.to_dict())

    async def api_scanner(self, request):
        """The carts (status, links, samples) and the camera frames, for scripts and tests."""
        view = self.core.scanner.view
        return web.json_response({"carts": self.core.scanner.snapshot(),
                                  "samples": {str(r): v for r, v in view.samples.items()},
                                  "camera": self.core.camera.snapshot(),
                                  "mjpeg_streams": self.mjpeg_streams})

    async def video_frame(self, request):
        f = self.core.camera.latest(int(request.match_info["rid"]))
        if f is None:
            raise web.HTTPNotFound(text="no frame from this robot's camera yet")
        return web.Response(body=f["jpeg"], content_type="image/jpeg",
                            headers={"Cache-Control": "no-cache"})

    async def video_stream(self, request):
        """``multipart/x-mixed-replace``: every new frame of the robot's camera."""
        rid = int(request.match_info["rid"])
        if self.core.camera.latest(rid) is None:          # nothing to stream: say so, do not hang
            raise web.HTTPNotFound(text="no frame from this robot's camera yet")
        resp = web.StreamResponse(headers={
            "Content-Type": f"multipart/x-mixed-replace; boundary={MJPEG_BOUNDARY}",
            "Cache-Control": "no-cache"})
        await resp.prepare(request)
        last = None
        self.mjpeg_streams += 1
        try:
            while self.stopping is None or not self.stopping.is_set():
                f = self.core.camera.latest(rid)
                if f is not None and f["n"] != last:
                    last = f["n"]
                    head = (f"--{MJPEG_BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                            f"Content-Length: {len(f['jpeg'])}\r\n\r\n").encode()
                    await resp.write(head + f["jpeg"] + b"\r\n")
                    self.mjpeg_frames += 1
                await asyncio.sleep(MJPEG_POLL_S)
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass
        finally:
            self.mjpeg_streams -= 1
        return resp

    # -- websocket -----------------------------------------------------------------
    async def ws_handler(self, request):
        ws = web.WebSocketResponse(max_msg_size=MAX_CLIENT_MESSAGE)
        await ws.prepare(request)
        may = bool(self.access.token) and self.access.may_control(request)
        if not may and "token" in request.query:
            self.access.refused["wrong token"] += 1
        cid = self.core.new_client(request.remote or "page", may_control=may)
        conn = self.pages[cid] = PageConn(ws)
        sender = asyncio.create_task(conn.run())
        conn.send_direct(self.core.welcome(cid))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    reply = self.core.on_client_text(cid, msg.data)
                    if reply is not None:
                        conn.send_direct(reply)
                elif msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
                else:                                         # binary: not part of the protocol
                    conn.send_direct(self.core.on_client_text(cid, None))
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
        view = self.core.scanner.view
        samples = view.samples
        for rid in view.reloaded:               # replaced from the dataset: send them all again
            for conn in self.pages.values():
                conn.samples_sent[rid] = 0
        view.reloaded.clear()
        for conn in list(self.pages.values()):
            for rid, items in samples.items():
                n = conn.samples_sent.get(rid, 0)
                while n < len(items):
                    part = items[n:n + SAMPLES_PER_MESSAGE]
                    conn.send_direct({"type": "samples", "robot": rid, "from": n, "items": part})
                    n += len(part)
                conn.samples_sent[rid] = n
            conn.offer_snapshot(text)

    async def run(self, host: str, port: int, stopping: asyncio.Event, ready=None):
        """Serve until ``stopping`` is set. ``ready(port)`` is called once listening."""
        core = self.core
        self.stopping = stopping
        loop = asyncio.get_running_loop()
        fd = core.bus.fileno()
        loop.add_reader(fd, core.bus.drain, 0.0)
        runner = web.AppRunner(self.app, handle_signals=False, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, host, port, reuse_address=True, ssl_context=self.ssl_context)
        try:
            await site.start()
        except OSError:
            loop.remove_reader(fd)
            await runner.cleanup()
            raise
        bound = site._server.sockets[0].getsockname()[1] if site._server else port
        self.access.port = bound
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

"""The web front panel: FastAPI on uvicorn, a WebSocket stream, the page of Appendix A-VI.

``hydromodal serve`` binds 127.0.0.1 by default.  Binding any other address requires a
token, printed at start; every HTTP request and WebSocket without it is refused (403).

Who may talk to the panel (docs/architecture.md, "The panel's origin policy"):

* every HTTP request and WebSocket must name, in ``Host``, a loopback name or one of the
  addresses the panel printed (DNS rebinding is refused, 403);
* an ``Origin`` header, when present, must be the panel's own origin (a foreign page's
  fetch or WebSocket is refused, 403); a state-changing request (POST) from a browser
  must be same-origin;
* every response carries ``Referrer-Policy: no-referrer`` (the token never leaves in a
  Referer) and refuses to be framed.

What a client can cost it (the E-stop path does not share any of it):

* request bodies are limited before they are read: :data:`BODY_LIMIT_CONTROL` for the
  controlling client (a plan is at most 1 MB), :data:`BODY_LIMIT_OTHER` for anyone else;
* HTTP requests in flight are capped per peer address and in total (503 beyond), except
  ``POST /api/estop``;
* WebSockets are capped per client id, per peer address and in total; a stream that has
  not acknowledged a frame for :data:`EVICT_S` is closed to make room for a new one;
* one producer task builds each stream frame once for every client; each client has a
  bounded queue of frames (the oldest is dropped and the client told it lost samples).
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from hydromodal.errors import HydromodalError
from hydromodal.jsonsafe import json_safe
from hydromodal.ui.panel import GRACE_S, Panel, PanelPlanError

STATIC = Path(__file__).parent / "static"
SEND_PERIOD_S = 0.04
BODY_LIMIT_CONTROL = 2 * 1024 * 1024  #: a 1 MB plan, JSON-escaped
BODY_LIMIT_OTHER = 16 * 1024          #: E-stop, take_control, ... from a read-only client
MAX_HTTP_TOTAL = 64                   #: HTTP requests in flight, all peers
MAX_HTTP_PER_PEER = 16                #: HTTP requests in flight from one address
MAX_WS_TOTAL = 32                     #: open streams, all peers
MAX_WS_PER_PEER = 16                  #: open streams from one address
MAX_WS_PER_CLIENT = 2                 #: open streams of one client id (a reload overlaps)
QUEUE_FRAMES = 8                      #: frames queued per stream before the oldest is dropped
EVICT_S = 2.0                         #: a stream silent this long may be closed for a new one
WS_MAX_MESSAGE = 4096                 #: the page only ever sends small acknowledgements
ESTOP_WAIT_S = 1.0                    #: how long POST /api/estop waits to see the latch
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")

TOKEN_PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>hydromodal - access token</title>
<style>body{font:15px system-ui,sans-serif;background:#eef1f4;display:flex;justify-content:center;
padding-top:12vh}form{background:#fff;padding:24px 28px;border-radius:8px;
box-shadow:0 1px 3px rgba(0,0,0,.15)}input{font:inherit;width:22em;padding:4px}
.err{color:#b00020}</style></head><body><form method="get" action="/">
<h2>hydromodal front panel</h2>
<p>This panel is served beyond this machine: enter the access token printed by
<code>hydromodal serve</code>.</p>
<p>%s<input name="token" id="token" autofocus autocomplete="off" placeholder="access token">
<button type="submit">Open the panel</button></p></form></body></html>"""

SECURITY_HEADERS = [
    (b"referrer-policy", b"no-referrer"),
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"content-security-policy", b"frame-ancestors 'none'"),
    (b"cache-control", b"no-store"),
]


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and localhost."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def reachable_hosts(host: str) -> list[str]:
    """Addresses a browser can use for a bind address (0.0.0.0 / :: are not one): the
    loopback address and every address of this machine's interfaces."""
    import socket

    if host not in ("0.0.0.0", "::", ""):
        return [host]
    out = ["127.0.0.1"]
    candidates: list[str] = []
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            candidates.append(info[4][0])
    except OSError:
        pass
    try:  # the address of the default route (a hostname may resolve to 127.0.1.1 only)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: nothing is sent by a UDP connect
            candidates.append(s.getsockname()[0])
    except OSError:
        pass
    try:
        import fcntl
        import struct

        for _, name in socket.if_nameindex():
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                try:
                    packed = fcntl.ioctl(s.fileno(), 0x8915,  # SIOCGIFADDR
                                         struct.pack("256s", name.encode()[:15]))
                except OSError:
                    continue
                candidates.append(socket.inet_ntoa(packed[20:24]))
    except (ImportError, OSError):
        pass
    for ip in candidates:
        if ip not in out and not ip.startswith("127."):
            out.append(ip)
    return out


def _clean(obj):
    return json_safe(obj, inf_as_text=True)


def _split_host(value: str) -> tuple[str, int | None]:
    """``host[:port]`` (IPv6 in brackets) → (host, port)."""
    try:
        parts = urlsplit("//" + value)
        return (parts.hostname or "").lower(), parts.port
    except ValueError:
        return "", None


@dataclass
class Policy:
    """The panel's origin policy and its limits (one per application)."""

    hosts: frozenset[str]
    port: int | None = None
    token: str | None = None
    http_in_flight: dict = field(default_factory=dict)
    http_total: int = 0

    def host_ok(self, value: str) -> bool:
        """A ``Host`` header naming a loopback name or a printed address."""
        host, _ = _split_host(value)
        return host in self.hosts

    def origin_ok(self, value: str) -> bool:
        """An ``Origin`` that is the panel's own (scheme http, an allowed host, its port)."""
        try:
            parts = urlsplit(value)
            port = parts.port
        except ValueError:
            return False
        if parts.scheme not in ("http", "https") or (parts.hostname or "").lower() \
                not in self.hosts:
            return False
        if port is None:
            port = 443 if parts.scheme == "https" else 80
        return self.port is None or port == self.port

    def token_ok(self, given: str | None) -> bool:
        """The access token, compared in constant time (hmac.compare_digest)."""
        if self.token is None:
            return True
        if not given:
            return False
        return hmac.compare_digest(given.encode("utf-8", "replace"),
                                   self.token.encode("utf-8"))


def default_hosts(bind: str = "127.0.0.1") -> frozenset[str]:
    """Loopback names plus the addresses printed for ``bind``."""
    names = set(LOOPBACK_NAMES)
    for h in reachable_hosts(bind):
        names.add(h.lower().strip("[]"))
    if bind not in ("0.0.0.0", "::", ""):
        names.add(bind.lower().strip("[]"))
    return frozenset(names)


def _headers(scope) -> dict[bytes, bytes]:
    return {k.lower(): v for k, v in scope.get("headers", [])}


def _cookie(headers: dict[bytes, bytes], name: str) -> str | None:
    raw = headers.get(b"cookie", b"").decode("latin-1")
    for part in raw.split(";"):
        k, _, v = part.strip().partition("=")
        if k == name:
            return v
    return None


def _query(scope, name: str) -> str | None:
    from urllib.parse import parse_qs

    qs = parse_qs(scope.get("query_string", b"").decode("latin-1"))
    v = qs.get(name)
    return v[0] if v else None


async def _json_reply(send, status: int, body: dict, extra=()) -> None:
    data = json.dumps(body).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(data)).encode()),
                            *SECURITY_HEADERS, *extra]})
    await send({"type": "http.response.body", "body": data})


async def _html_reply(send, status: int, html: str, extra=()) -> None:
    data = html.encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"text/html; charset=utf-8"),
                            (b"content-length", str(len(data)).encode()),
                            *SECURITY_HEADERS, *extra]})
    await send({"type": "http.response.body", "body": data})


class Guard:
    """ASGI middleware in front of every route: Host, Origin, token, in-flight caps and
    the body limit, all decided from the headers before the application reads anything."""

    def __init__(self, app, policy: Policy, panel: Panel, hub: Hub) -> None:
        self.app = app
        self.policy = policy
        self.panel = panel
        self.hub = hub

    async def __call__(self, scope, receive, send):
        kind = scope["type"]
        if kind == "websocket":
            return await self._websocket(scope, receive, send)
        if kind != "http":
            return await self.app(scope, receive, send)
        pol = self.policy
        h = _headers(scope)
        method = scope["method"]
        path = scope["path"]
        if not pol.host_ok(h.get(b"host", b"").decode("latin-1")):
            return await _json_reply(send, 403, {"ok": False, "error": "host not allowed"})
        origin = h.get(b"origin")
        if origin is not None and not pol.origin_ok(origin.decode("latin-1")):
            return await _json_reply(send, 403, {"ok": False, "error": "origin not allowed"})
        if method not in ("GET", "HEAD", "OPTIONS"):
            site = h.get(b"sec-fetch-site")
            if origin is None and site not in (None, b"same-origin", b"none"):
                return await _json_reply(send, 403, {"ok": False,
                                                     "error": "cross-site request refused"})
        given_q = _query(scope, "token")
        given = given_q or (h.get(b"x-token") or b"").decode("latin-1") or \
            _cookie(h, "hm_token")
        if not pol.token_ok(given):
            if method == "GET" and path in ("/", "/index.html"):
                wrong = '<span class="err">wrong token.</span> ' if given_q else ""
                return await _html_reply(send, 403, TOKEN_PAGE % wrong)
            return await _json_reply(send, 403, {"ok": False, "error": "token required"})
        cookie = []
        if pol.token is not None:
            cookie = [(b"set-cookie", f"hm_token={pol.token}; HttpOnly; SameSite=Strict; "
                                      "Path=/".encode())]
            if given_q and method == "GET" and path in ("/", "/index.html"):
                # the token leaves the address bar (and the history): the cookie carries it
                await send({"type": "http.response.start", "status": 303,
                            "headers": [(b"location", b"/"), (b"content-length", b"0"),
                                        *SECURITY_HEADERS, *cookie]})
                return await send({"type": "http.response.body", "body": b""})
        peer = (scope.get("client") or ("?", 0))[0]
        estop = path == "/api/estop"
        if not estop:
            if pol.http_total >= MAX_HTTP_TOTAL or \
                    pol.http_in_flight.get(peer, 0) >= MAX_HTTP_PER_PEER:
                return await _json_reply(send, 503, {"ok": False,
                                                     "error": "too many requests in flight"},
                                         [(b"retry-after", b"1")])
        pol.http_total += 1
        pol.http_in_flight[peer] = pol.http_in_flight.get(peer, 0) + 1
        try:
            if method in ("POST", "PUT", "PATCH", "DELETE"):
                client = (h.get(b"x-client") or b"").decode("latin-1")
                limit = BODY_LIMIT_CONTROL if client and client == self.panel.controlling \
                    else BODY_LIMIT_OTHER
                body = await self._read_body(h, receive, limit)
                if body is None:
                    return await _json_reply(
                        send, 413, {"ok": False, "error": f"request body beyond {limit} bytes"
                                    + ("" if limit == BODY_LIMIT_CONTROL
                                       else " (take control first)")},
                        [(b"connection", b"close")])
                done = False

                async def replay():
                    nonlocal done
                    if not done:
                        done = True
                        return {"type": "http.request", "body": body, "more_body": False}
                    return await receive()
                recv = replay
            else:
                recv = receive

            async def send_with_headers(message):
                if message["type"] == "http.response.start":
                    message = {**message, "headers": [*message.get("headers", []),
                                                      *SECURITY_HEADERS, *cookie]}
                await send(message)
            await self.app(scope, recv, send_with_headers)
        finally:
            pol.http_total -= 1
            n = pol.http_in_flight.get(peer, 1) - 1
            if n <= 0:
                pol.http_in_flight.pop(peer, None)
            else:
                pol.http_in_flight[peer] = n

    @staticmethod
    async def _read_body(h, receive, limit: int) -> bytes | None:
        """The body, or None beyond ``limit`` (Content-Length refused before reading)."""
        length = h.get(b"content-length")
        if length is not None:
            try:
                if int(length) > limit:
                    return None
            except ValueError:
                return None
        parts, n = [], 0
        while True:
            msg = await receive()
            if msg["type"] != "http.request":
                break
            chunk = msg.get("body", b"")
            n += len(chunk)
            if n > limit:
                return None
            parts.append(chunk)
            if not msg.get("more_body", False):
                break
        return b"".join(parts)

    async def _websocket(self, scope, receive, send):
        pol = self.policy
        h = _headers(scope)
        origin = h.get(b"origin")
        ok = pol.host_ok(h.get(b"host", b"").decode("latin-1")) and \
            (origin is None or pol.origin_ok(origin.decode("latin-1"))) and \
            pol.token_ok(_query(scope, "token") or _cookie(h, "hm_token"))
        stream = None
        if ok:  # admitted here, before any routing: a refused flood costs little
            client = (_query(scope, "client") or "")[:64]
            peer = (scope.get("client") or ("?", 0))[0]
            self.hub.ensure_running()
            stream = self.hub.admit(client, peer)
        if stream is None:
            msg = await receive()
            if msg["type"] == "websocket.connect":
                # 1008 policy (origin, host, token) or 1013 try again later; HTTP 403
                await send({"type": "websocket.close", "code": 1008 if not ok else 1013})
            return None
        scope.setdefault("state", {})["stream"] = stream
        try:
            return await self.app(scope, receive, send)
        finally:
            self.hub.streams.discard(stream)


@dataclass(eq=False)
class _Stream:
    client: str
    peer: str
    opened: float
    queue: asyncio.Queue
    last_ack: float = 0.0
    dropped: bool = False
    ws: WebSocket | None = None

    def offer(self, frame: tuple[str, int]) -> None:
        if self.queue.full():
            try:
                self.queue.get_nowait()
            except asyncio.QueueEmpty:
                pass
            self.dropped = True
        self.queue.put_nowait(frame)

    def silent_s(self, now: float) -> float:
        return now - max(self.last_ack, self.opened)


class Hub:
    """One producer of stream frames for every WebSocket; admission and eviction."""

    def __init__(self, panel: Panel) -> None:
        self.panel = panel
        self.streams: set[_Stream] = set()
        self.frame_n = 0
        self.frame_times: OrderedDict[int, float] = OrderedDict()
        self._task: asyncio.Task | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._last = panel.seq
        self._cursor = len(panel.ctl.events)

    @property
    def cursor(self) -> int:
        """Events already handed to the streams' frames."""
        return self._cursor

    def ensure_running(self) -> None:
        loop = asyncio.get_running_loop()
        if self._task is None or self._task.done() or self._loop is not loop:
            self._loop = loop
            self._last = self.panel.seq
            self._cursor = len(self.panel.ctl.events)
            self._task = loop.create_task(self._produce())

    async def _produce(self) -> None:
        panel = self.panel
        while True:
            if self.streams:
                try:
                    self._broadcast()
                except Exception:  # noqa: BLE001 - a frame that failed is skipped, not fatal
                    pass
            else:
                self._last = panel.seq
                self._cursor = len(panel.ctl.events)
            await asyncio.sleep(SEND_PERIOD_S)

    def _broadcast(self) -> None:
        panel = self.panel
        samples, self._last, _, _ = panel.since(self._last)
        events = panel.ctl.events[self._cursor:]
        self._cursor += len(events)
        st = panel.status()
        self.frame_n += 1
        now = time.monotonic()
        self.frame_times[self.frame_n] = now
        while len(self.frame_times) > 512:
            self.frame_times.popitem(last=False)
        text = json.dumps(_clean({"n": self.frame_n, "t": time.time(), "samples": samples,
                                  "status": st, "events": [e.to_json() for e in events]}))
        for s in list(self.streams):
            s.offer((text, len(samples)))

    def admit(self, client: str, peer: str) -> _Stream | None:
        """A new stream, or None when the caps are reached and nobody can be evicted."""
        now = time.monotonic()
        mine = [s for s in self.streams if client and s.client == client]
        if len(mine) >= MAX_WS_PER_CLIENT:
            return None
        same_peer = [s for s in self.streams if s.peer == peer]
        for pool, cap in ((same_peer, MAX_WS_PER_PEER), (list(self.streams), MAX_WS_TOTAL)):
            if len(pool) >= cap:
                stale = max(pool, key=lambda s: s.silent_s(now))
                if stale.silent_s(now) < EVICT_S:
                    return None
                self.evict(stale)
        s = _Stream(client, peer, now, asyncio.Queue(maxsize=QUEUE_FRAMES))
        self.streams.add(s)
        return s

    def evict(self, s: _Stream) -> None:
        self.streams.discard(s)

        async def close():
            try:
                if s.ws is not None:
                    await asyncio.wait_for(s.ws.close(code=1013), timeout=1.0)
            except Exception:  # noqa: BLE001 - it is gone either way
                pass
        asyncio.get_running_loop().create_task(close())
        s.offer(("", -1))  # its sender stops

    def ack(self, s: _Stream, n) -> None:
        """A frame acknowledged: the stream is live as of when that frame was made."""
        if not isinstance(n, int) or isinstance(n, bool):
            return
        t = self.frame_times.get(n)
        if t is None:
            return
        s.last_ack = max(s.last_ack, t)
        if s.client:
            self.panel.heartbeat(s.client, t)


def create_app(panel: Panel, token: str | None = None, port: int | None = None,
               hosts: frozenset[str] | None = None, ema=None) -> FastAPI:
    """The ASGI application serving one panel.

    ``port`` is the panel's own port (the same-origin check); ``hosts`` the names a
    ``Host``/``Origin`` may carry (default: loopback names and this machine's addresses);
    ``ema`` the EMA page's desk (:class:`hydromodal.ema.desk.EmaDesk`, routes in
    :mod:`hydromodal.ui.ema_routes`; None: the page shows no EMA).
    """
    app = FastAPI(title="hydromodal front panel", docs_url=None, redoc_url=None)
    policy = Policy(hosts=hosts or default_hosts(), port=port, token=token)
    hub = Hub(panel)
    app.state.hub = hub
    app.state.policy = policy

    _add_page_routes(app)
    _add_control_routes(app, panel)
    _add_recording_routes(app, panel)
    _add_stream_route(app, panel, hub)
    if ema is not None:
        from hydromodal.ui.ema_routes import add_ema_routes

        add_ema_routes(app, panel, ema)
    app.add_middleware(Guard, policy=policy, panel=panel, hub=hub)
    return app


def _add_page_routes(app: FastAPI) -> None:
    """The page (``/``) and its static files."""

    @app.get("/")
    async def index():
        return FileResponse(STATIC / "index.html")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")


def _add_control_routes(app: FastAPI, panel: Panel) -> None:
    """``/api/status``, the E-stop (``/api/estop``) and the commands (``/api/command``)."""

    @app.get("/api/status")
    async def status():
        return _clean(panel.status())

    @app.post("/api/estop")
    async def estop(request: Request):
        """The E-stop alone: no body parsed, no thread, no queue in front of it."""
        t0 = time.monotonic()
        panel.estop_now(request.headers.get("x-client", "") or "http")
        while not panel.estop_latched() and time.monotonic() - t0 < ESTOP_WAIT_S:
            await asyncio.sleep(0.002)
        latched = panel.estop_latched()
        return JSONResponse({"ok": latched, "latched": latched,
                             "ms": round((time.monotonic() - t0) * 1e3, 1),
                             **({} if latched else {"error": "E-stop pressed, not yet seen "
                                                    "latched: use the hardware E-stop"})},
                            status_code=200 if latched else 503)

    @app.post("/api/command")
    async def command(request: Request):
        client = request.headers.get("x-client", "")
        try:
            msg = json.loads(await request.body())
        except (json.JSONDecodeError, ValueError):
            return JSONResponse({"ok": False, "error": "body must be JSON"}, status_code=400)
        if not isinstance(msg, dict) or not client:
            return JSONResponse({"ok": False, "error": "a JSON object and X-Client required"},
                                status_code=400)
        if msg.get("cmd") == "estop":  # never behind the thread pool
            panel.estop_now(client)
            return {"ok": True}
        try:
            result = await asyncio.to_thread(panel.command, client, msg)
        except PanelPlanError as exc:
            return JSONResponse({"ok": False, "error": str(exc), "problems": exc.problems},
                                status_code=422)
        except HydromodalError as exc:
            return JSONResponse({"ok": False, "error": str(exc)}, status_code=422)
        except TimeoutError:
            return JSONResponse({"ok": False, "error": "the control loop did not answer"},
                                status_code=503)
        return _clean({"ok": True, **(result or {})})


def _add_recording_routes(app: FastAPI, panel: Panel) -> None:
    """The recordings' list and downloads, and the (empty) favicon."""

    @app.get("/api/recordings")
    async def recordings():
        return {"recordings": panel.recordings()}

    @app.get("/api/recordings/{name}")
    async def download(name: str):
        path = panel.recording_path(name)
        if path is None:
            return JSONResponse({"ok": False, "error": "no such recording"}, status_code=404)
        if panel.recorder is not None and panel.recording_name == path.name:
            return JSONResponse({"ok": False, "error": "stop the recording first"},
                                status_code=409)
        return FileResponse(path, media_type="application/x-hdf5", filename=path.name)

    @app.get("/favicon.ico")
    async def favicon():
        return Response(status_code=204)


def _add_stream_route(app: FastAPI, panel: Panel, hub: Hub) -> None:
    """The WebSocket stream (``/ws``): the event history first, then the hub's frames;
    the client's acknowledgements keep its control alive."""

    @app.websocket("/ws")
    async def stream(ws: WebSocket):
        s = ws.scope["state"]["stream"]  # admitted by the Guard
        s.ws = ws
        client = s.client
        try:
            await ws.accept()
        except Exception:  # noqa: BLE001 - the peer left during the handshake
            hub.streams.discard(s)
            return
        # the history of events, for this client alone, first
        hello = json.dumps(_clean({"n": 0, "t": time.time(), "samples": [],
                                   "status": panel.status(),
                                   # up to the producer's cursor: the next
                                   # frame carries the rest (no event twice)
                                   "events": [e.to_json() for e in
                                              panel.ctl.events[:hub.cursor][-500:]]}))
        s.queue.put_nowait((hello, 0))

        async def sender():
            while True:
                text, n_samples = await s.queue.get()
                if n_samples < 0:
                    return
                you = bool(client) and panel.controlling == client
                remaining = sum(k for _, k in list(s.queue._queue))  # noqa: SLF001
                head = (f'{{"you_control":{"true" if you else "false"},'
                        f'"lost":{"true" if s.dropped else "false"},"remaining":{remaining},')
                s.dropped = False
                await ws.send_text(head + text[1:])

        task = asyncio.create_task(sender())
        try:
            while True:
                raw = await ws.receive_text()
                if len(raw) > WS_MAX_MESSAGE:
                    break
                try:
                    msg = json.loads(raw)
                except ValueError:
                    continue
                if isinstance(msg, dict) and "ack" in msg:
                    hub.ack(s, msg["ack"])
        except (WebSocketDisconnect, RuntimeError, KeyError):
            pass
        finally:
            hub.streams.discard(s)
            task.cancel()


def uvicorn_config(app, host: str, port: int):
    """The uvicorn settings of the panel (small WebSocket messages, a finite backlog)."""
    import uvicorn

    return uvicorn.Config(app, host=host, port=port, log_level="warning",
                          ws_max_size=WS_MAX_MESSAGE, timeout_keep_alive=5,
                          ws_ping_interval=5.0, ws_ping_timeout=GRACE_S)


def serve(host: str, port: int, panel: Panel, token: str | None, ema=None) -> None:
    """Run uvicorn until interrupted (SIGINT or SIGTERM), then leave the rig safe."""
    import signal
    import threading

    import uvicorn

    def _term(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    if threading.current_thread() is threading.main_thread():
        # uvicorn shuts down on SIGTERM, then re-raises it with the handler found at
        # start: this one, so `kill PID` ends like Ctrl-C (safe stop, recording closed)
        signal.signal(signal.SIGTERM, _term)
    app = create_app(panel, token, port=port, hosts=default_hosts(host), ema=ema)
    panel.start()
    try:
        uvicorn.Server(uvicorn_config(app, host, port)).run()
    finally:
        panel.close()

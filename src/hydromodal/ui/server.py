"""The web front panel: FastAPI on uvicorn, a WebSocket stream, the page of Appendix A-VI.

``hydromodal serve`` binds 127.0.0.1 by default.  Binding any other address requires a
token, printed at start; every HTTP request and WebSocket without it is refused (403).
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import time
from pathlib import Path

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from hydromodal.errors import HydromodalError
from hydromodal.jsonsafe import json_safe
from hydromodal.ui.panel import Panel, PanelPlanError

STATIC = Path(__file__).parent / "static"
SEND_PERIOD_S = 0.04
#: a controlling client whose stream is gone this long loses control (its signal fades
#: out); a page reload reconnects with the same client id well within it
GRACE_S = 5.0  #: a controlling client that reconnects within this keeps control (a reload)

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


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and localhost."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def reachable_hosts(host: str) -> list[str]:
    """Addresses a browser can use for a bind address (0.0.0.0 / :: are not one)."""
    import socket

    if host not in ("0.0.0.0", "::", ""):
        return [host]
    out = ["127.0.0.1"]
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            ip = info[4][0]
            if ip not in out and not ip.startswith("127."):
                out.append(ip)
    except OSError:
        pass
    return out


def _clean(obj):
    return json_safe(obj, inf_as_text=True)


def create_app(panel: Panel, token: str | None = None) -> FastAPI:
    """The ASGI application serving one panel."""
    app = FastAPI(title="hydromodal front panel", docs_url=None, redoc_url=None)
    gone_tasks: dict[str, asyncio.Task] = {}

    def authorised(token_value: str | None) -> bool:
        return token is None or token_value == token

    @app.middleware("http")
    async def check_token(request: Request, call_next):
        if token is not None:
            given = request.query_params.get("token") or request.headers.get("x-token") or \
                request.cookies.get("hm_token")
            if given != token:
                if request.method == "GET" and request.url.path in ("/", "/index.html"):
                    wrong = ('<span class="err">wrong token.</span> '
                             if request.query_params.get("token") else "")
                    return HTMLResponse(TOKEN_PAGE % wrong, status_code=403)
                return JSONResponse({"ok": False, "error": "token required"}, status_code=403)
        resp = await call_next(request)
        if token is not None:
            resp.set_cookie("hm_token", token, httponly=True, samesite="strict")
        return resp

    @app.get("/")
    async def index():
        return FileResponse(STATIC / "index.html")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/status")
    async def status():
        return _clean(panel.status())

    @app.post("/api/command")
    async def command(request: Request):
        client = request.headers.get("x-client", "")
        try:
            msg = await request.json()
        except (json.JSONDecodeError, ValueError):
            return JSONResponse({"ok": False, "error": "body must be JSON"}, status_code=400)
        if not isinstance(msg, dict) or not client:
            return JSONResponse({"ok": False, "error": "a JSON object and X-Client required"},
                                status_code=400)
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

    @app.get("/api/recordings")
    async def recordings():
        return {"recordings": panel.recordings()}

    @app.get("/api/recordings/{name}")
    async def download(name: str):
        safe = Path(name).name
        path = panel.runs_dir / safe
        if safe != name or not path.is_file() or path.suffix != ".h5":
            return JSONResponse({"ok": False, "error": "no such recording"}, status_code=404)
        if panel.recorder is not None and panel.recording_name == safe:
            return JSONResponse({"ok": False, "error": "stop the recording first"},
                                status_code=409)
        return FileResponse(path, media_type="application/x-hdf5", filename=safe)

    @app.get("/favicon.ico")
    async def favicon():
        return Response(status_code=204)

    @app.websocket("/ws")
    async def stream(ws: WebSocket):
        if not authorised(ws.query_params.get("token") or ws.cookies.get("hm_token")):
            await ws.close(code=1008)
            return
        client = ws.query_params.get("client", "")
        await ws.accept()
        task = gone_tasks.pop(client, None)
        if task is not None:
            task.cancel()
        last, cursor = panel.seq, 0
        try:
            while True:
                samples, last, remaining, lost = panel.since(last)
                events, cursor = panel.events_since(cursor)
                st = panel.status()
                st["fifo_remaining"] = remaining
                st["fifo_lost"] = lost
                st["you_control"] = panel.controlling == client and bool(client)
                msg = {"t": time.time(), "samples": samples, "status": st, "events": events}
                await ws.send_text(json.dumps(_clean(msg)))
                await asyncio.sleep(SEND_PERIOD_S)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            if panel.controlling == client and client:
                async def later():
                    await asyncio.sleep(GRACE_S)
                    await asyncio.to_thread(panel.client_gone, client)
                gone_tasks[client] = asyncio.create_task(later())

    return app


def serve(host: str, port: int, panel: Panel, token: str | None) -> None:
    """Run uvicorn until interrupted, then leave the rig safe."""
    import uvicorn

    app = create_app(panel, token)
    panel.start()
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning")
    finally:
        panel.close()

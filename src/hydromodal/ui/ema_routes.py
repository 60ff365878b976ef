"""The EMA page's routes: structures, pre-flight, Start/Abort, progress, results, past runs.

The page is the EMA tab of the one front panel (``static/ema.js``): it shares the panel's
stream (whose acknowledgements keep control), its E-stop and its origin policy (the
:class:`~hydromodal.ui.server.Guard` stands in front of these routes as of every other).
The test itself is the desk's (:class:`hydromodal.ema.desk.EmaDesk`, handed in by
``hydromodal serve``: the panel does not import the EMA).  Operator rules as on the
controller page (docs/model-notes.md §39):

* only the controlling client starts or aborts a test; anyone may look;
* a test starts only with the controller page's rig at rest (CONFIGURE, no signal, no
  modal analysis), and while it runs that page's commands that move are refused;
* the E-stop (``POST /api/estop``) latches the test's trip too and answers once both
  have latched; a lost controlling client aborts the test (the signal fades out);
* nothing moves before Start: structure, pre-flight, past runs and downloads move nothing.
"""

from __future__ import annotations

import asyncio
import json
import math

from fastapi import Request
from fastapi.responses import FileResponse, JSONResponse

from hydromodal.errors import HydromodalError, InputError
from hydromodal.jsonsafe import json_safe

MEDIA = {"report": "text/markdown", "ema.h5": "application/x-hdf5", "uff": "text/plain"}


def _clean(obj):
    return json_safe(obj, inf_as_text=True)


#: what a route refuses with a one-line 422 (bad input, an unreadable upload or file, a
#: runs folder that cannot be written, an identification that cannot be made)
REFUSED = (HydromodalError, ValueError, UnicodeError, OSError)


def _refused(exc: Exception, status: int = 422) -> JSONResponse:
    msg = str(exc) if isinstance(exc, HydromodalError) else f"{type(exc).__name__}: {exc}"
    return JSONResponse({"ok": False, "error": (msg.splitlines() or [""])[0][:300]},
                        status_code=status)


async def _body(request: Request) -> dict:
    try:
        msg = json.loads(await request.body() or b"{}")
    except (json.JSONDecodeError, ValueError):
        raise InputError("body must be JSON") from None
    if not isinstance(msg, dict):
        raise InputError("a JSON object required")
    return msg


def _number(msg: dict, key: str, lo: float, hi: float, default=None) -> float:
    v = msg.get(key, default)
    if v is None or v == "":
        if default is None:
            raise InputError(f"{key}: a value is required")
        v = default
    if isinstance(v, bool):
        raise InputError(f"{key}: {v!r} is not a number")
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{key}: {v!r} is not a number") from None
    if not math.isfinite(x) or not lo <= x <= hi:
        raise InputError(f"{key}: {v!r} outside [{lo:g}, {hi:g}]")
    return x


def ema_request(msg: dict) -> dict:
    """The page's test settings, checked (Hz, s; the desk checks them against the rig)."""
    out = {"f_lo_hz": _number(msg, "f_lo_hz", 0.01, 1000.0),
           "f_hi_hz": _number(msg, "f_hi_hz", 0.01, 1000.0),
           "budget_s": _number(msg, "budget_s", 1.0, 36000.0),
           "line_spacing_hz": _number(msg, "line_spacing_hz", 0.001, 0.5, 0.02),
           "rest_s": _number(msg, "rest_s", 0.0, 600.0, 20.0)}
    dwell = msg.get("dwell", True)
    if not isinstance(dwell, bool):
        raise InputError("dwell: true or false required")
    survey = msg.get("survey", "auto")
    if survey not in ("auto", "multisine"):
        raise InputError("survey: auto or multisine")
    return {**out, "dwell": dwell, "survey": survey}


def add_ema_routes(app, panel, desk) -> None:
    """The EMA page's routes on ``app``; ``desk`` joins the panel's jobs (E-stop, lost
    client, the controller page's refusals)."""
    if desk not in panel.jobs:
        panel.jobs.append(desk)

    def structure_of(msg: dict):
        text = msg.get("text")
        if text is not None and not isinstance(text, str):
            raise InputError("text: the structure file's text")
        return desk.structure(str(msg.get("name") or ""), text)

    @app.get("/api/ema/structures")
    async def structures():
        return {"bundled": desk.structures()}

    @app.post("/api/ema/structure")
    async def structure(request: Request):
        try:
            st, _, name = await asyncio.to_thread(structure_of, await _body(request))
        except REFUSED as exc:
            return _refused(exc)
        return _clean({"ok": True, "file": name, **desk.describe(st)})

    @app.post("/api/ema/preflight")
    async def preflight(request: Request):
        try:
            msg = await _body(request)
            req = ema_request(msg)
            st, _, name = await asyncio.to_thread(structure_of, msg)
            _, plan = await asyncio.to_thread(desk.preflight, st, req, panel.cfg)
        except REFUSED as exc:
            return _refused(exc)
        problems = rig_problems(panel, desk)
        return _clean({"ok": True, "file": name, "plan": plan, "problems": problems,
                       "structure": desk.describe(st)})

    @app.post("/api/ema/start")
    async def start(request: Request):
        client = request.headers.get("x-client", "")
        try:
            panel.require(client)
            msg = await _body(request)
            req = ema_request(msg)
            bad = rig_problems(panel, desk)
            if bad:
                raise InputError(f"pre-flight: {bad[0]}; nothing was started")
            st, text, _ = await asyncio.to_thread(structure_of, msg)

            def check() -> None:  # again, once the job is the desk's (its lock held)
                panel.require(client)
                bad = rig_problems(panel, None)
                if bad:
                    raise InputError(f"pre-flight: {bad[0]}; nothing was started")
            # the panel's configuration now (the Configure tab's changes in it)
            job = await asyncio.to_thread(desk.start, st, text, req, client, panel.cfg,
                                          check)
        except REFUSED as exc:
            return _refused(exc)
        panel.ctl.note("ema", f"EMA of {st.name} started from the panel "
                              f"({req['f_lo_hz']:g}-{req['f_hi_hz']:g} Hz, run {job.out.name})")
        return _clean({"ok": True, **job.status()})

    @app.post("/api/ema/abort")
    async def abort(request: Request):
        try:
            panel.require(request.headers.get("x-client", ""))
        except REFUSED as exc:
            return _refused(exc)
        if not desk.moving:
            return _refused(InputError("no EMA is running"), 409)
        desk.job.abort()
        return {"ok": True}

    _progress(app, desk)
    _past_runs(app, desk)


def _progress(app, desk) -> None:
    """The routes the page polls: the test's status (and live FRFs), the test whole."""
    @app.get("/api/ema/status")
    async def status(live: int = 0):
        job = desk.job
        if job is None:
            return {"job": None}
        out = {"job": job.status()}
        if live:
            out["live"] = await asyncio.to_thread(job.live.snapshot)
        return _clean(out)

    @app.get("/api/ema/job")
    async def job_view():
        """The current (or last) test whole: status, plan, geometry, result when done."""
        job = desk.job
        if job is None:
            return {"job": None, "initial_run": desk.initial_run}

        def whole():  # a result of many sensors is large: off the event loop (the E-stop)
            return _clean({"job": job.status(), "plan": job.plan,
                           "structure": desk.describe(job.structure),
                           "result": job.result_view,
                           "events": job.events[-50:] if not job.moving else []})
        return await asyncio.to_thread(whole)


def _open_request(msg: dict) -> tuple[str, float | None, float | None, int | None]:
    """``(run, f_lo, f_hi, max_modes)`` of an open request (None: the run's own)."""
    def opt(key, lo, hi):
        return None if msg.get(key) in (None, "") else _number(msg, key, lo, hi)

    mm = opt("max_modes", 1, 60)
    return (str(msg.get("run") or ""), opt("f_lo_hz", 0.01, 1000.0),
            opt("f_hi_hz", 0.01, 1000.0), None if mm is None else int(mm))


def _past_runs(app, desk) -> None:
    """The routes of the runs folder: list, open (identify again), download."""
    @app.get("/api/ema/runs")
    async def runs():
        return _clean({"runs": desk.runs(),
                       "initial_run": desk.initial_run})

    @app.post("/api/ema/open")
    async def open_run(request: Request):
        try:
            args = _open_request(await _body(request))
            view = await asyncio.to_thread(desk.open_run, *args)
        except REFUSED as exc:
            return _refused(exc)
        return _clean({"ok": True, **view})

    @app.get("/api/ema/runs/{run}/{kind}")
    async def download(run: str, kind: str):
        try:
            p = desk.file(run, kind)
        except REFUSED as exc:
            return _refused(exc, 404)
        return FileResponse(p, media_type=MEDIA[kind], filename=f"{run}-{p.name}")


def rig_problems(panel, desk) -> list[str]:
    """Why a test may not start now (the one exciter is busy), in words; empty: it may
    (``desk`` None: the desk's own test is not asked about)."""
    ctl = panel.ctl
    out = []
    if desk is not None and desk.moving:
        out.append("an EMA is already running")
    if ctl.tripped:
        out.append(f"a trip is latched ({ctl.tripped}): reset it on the controller page")
    elif ctl.cp.safety.estop:  # pressed, its tick still to come
        out.append("the E-stop is pressed: reset it on the controller page")
    if panel.sequencer is not None:
        out.append("a modal analysis is running on the controller page")
    if ctl.running:
        out.append("a signal is running on the controller page: stop it")
    if ctl.state == "CONTROL" or ctl.requested_state == "CONTROL":
        out.append("the controller page's rig is in CONTROL: switch to Configure first")
    if panel.recorder is not None:
        out.append(f"the controller page is recording ({panel.recording_name}): stop it")
    return out

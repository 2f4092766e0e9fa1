"""The pneu-web application (aiohttp): the page, a JSON API over HTTP, and one WebSocket of live pushes.

Every machine action goes to pneud through the requesting role's own connection (pneu.web.access), so
pneud decides what a role may do. The server keeps only what pneud does not: uploads being planned and
the paths of the jobs it submitted (for the path view). HTTP API (docs/web.md):

    GET  /api/session                     role, limits, decimation
    POST /api/login  {token}              sets the session cookie (only with an access file)
    GET  /api/status | /api/jobs          pneud's status object / job records
    POST /api/cmd/{command}  {args}       home enable disable pause resume abort estop reset override
    POST /api/plans  (multipart)          upload (file) or sample, with cell_mm layer_mm optimizer seed
    GET  /api/plans | /api/plans/{id} | /api/plans/{id}/preview
    POST /api/plans/{id}/submit {speed_scale, start_layer}
    POST /api/jobs/{id}/cancel | resume {layer} | reorder {position}
    GET  /api/jobs/{id}/path | /api/jobs/{id}/figures | /api/figures/{id}/{file}
    GET  /api/identification
    GET  /ws                              pushes: hello, tick (status + decimated points), jobs, plans
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import sys
import time
from pathlib import Path

from aiohttp import WSMsgType, web

from pneu.daemon.client import DaemonError
from pneu.web import access as A
from pneu.web import bridge, plans

STATIC = Path(__file__).resolve().parent / "static"
COOKIE = "pneu_web_token"
COMMANDS = ("home", "enable", "disable", "pause", "resume", "abort", "estop", "reset", "override")
SLOW_S = 300.0  # submit and resume_job reply after validation, which can take minutes on huge jobs
HUB = web.AppKey("hub", object)
ROLE = web.RequestKey("role", str)
FINISHED = ("done", "aborted", "failed", "interrupted", "cancelled")

# HTTP status for pneud's error codes (docs/protocol.md)
HTTP_OF = {"forbidden": 403, "not_found": 404, "wrong_state": 409, "not_homed": 409, "queue_full": 409,
           "job_invalid": 422, "bad_args": 400, "unreachable": 503}


def log(msg: str) -> None:
    print(f"pneu-web: {msg}", file=sys.stderr, flush=True)


def error(status: int, message: str, code: str = "error") -> web.Response:
    return web.json_response({"ok": False, "error": {"code": code, "message": message}}, status=status)


class Options:
    """What the server needs to run (checked by pneu.web.main before anything starts)."""

    def __init__(self, endpoint, telemetry_endpoint=None, roles=None, default_curve=None, config_path=None,
                 rate_hz=50.0, window_s=30.0, max_upload_bytes=64 << 20, identified=None, loopback=True,
                 kin=None, period_s=1e-3):
        self.endpoint = endpoint
        self.telemetry_endpoint = telemetry_endpoint
        self.roles = roles            # {name: access.Role} or None (loopback, everyone is an operator)
        self.default_curve = default_curve
        self.config_path = config_path
        self.rate_hz = rate_hz
        self.window_s = window_s
        self.max_upload_bytes = max_upload_bytes
        self.identified = Path(identified) if identified else None
        self.loopback = loopback
        self.kin = kin
        self.period_s = period_s


class Hub:
    """The server's state: pneud connections, the telemetry bridge, the browsers connected."""

    def __init__(self, opts: Options):
        self.opts = opts
        if opts.roles:
            self.clients = {name: bridge.AsyncClient(opts.endpoint, role.curve) for name, role in opts.roles.items()}
        else:
            self.clients = {A.OPERATOR: bridge.AsyncClient(opts.endpoint, opts.default_curve)}
        # the server's own polling looks with the least power it has
        self.service = self.clients.get(A.OBSERVER) or self.clients[A.OPERATOR]
        self.service_curve = (opts.roles[A.OBSERVER].curve if opts.roles and A.OBSERVER in opts.roles else
                              (opts.roles[A.OPERATOR].curve if opts.roles else opts.default_curve))
        self.decimator = bridge.Decimator(opts.kin, opts.period_s, opts.rate_hz, opts.window_s)
        self.telemetry: bridge.Telemetry | None = None
        self.planner = plans.Planner(opts.config_path)
        self.sockets: dict[web.WebSocketResponse, dict] = {}
        self.jobs: list = []
        self.jobs_json = ""
        self.job_paths: dict[int, int] = {}     # pneud job id -> plan id
        self.figures: dict[int, Path] = {}
        self.figure_dir = self.planner.dir / "figures"
        self.streaming = False
        self.pneud_ok = False
        self.last_error = ""
        self.tasks: list[asyncio.Task] = []
        self.push_count = 0

    # ------------------------------------------------------------------ background tasks
    async def start(self) -> None:
        self.tasks.append(asyncio.ensure_future(self._poll()))
        self.tasks.append(asyncio.ensure_future(self._broadcast()))

    async def stop(self) -> None:
        for t in self.tasks:
            t.cancel()
        for t in self.tasks:
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass
        if self.streaming:
            try:
                await self.service.call("stream", {"on": False}, timeout_s=1.0)
            except DaemonError:
                pass
        for ws in list(self.sockets):
            await ws.close()
        if self.telemetry is not None:
            self.telemetry.close()
        for c in self.clients.values():
            c.close()
        self.planner.close()

    def _telemetry_endpoint(self, status: dict) -> str:
        if self.opts.telemetry_endpoint:
            return self.opts.telemetry_endpoint
        ep = status["endpoints"]["telemetry"]
        m = re.match(r"tcp://(\*|0\.0\.0\.0|\[::\]):(\d+)$", ep)
        if m:  # pneud bound every interface: reach it where its command socket was reached
            host = self.opts.endpoint[len("tcp://"):].rpartition(":")[0]
            ep = f"tcp://{host}:{m.group(2)}"
        return ep

    async def _poll(self) -> None:
        """Once a second: pneud alive, the telemetry subscription, streaming while browsers watch, the jobs."""
        while True:
            try:
                st = await self.service.call("status", timeout_s=2.0)
                self.pneud_ok, self.last_error = True, ""
                if self.telemetry is None:
                    self.telemetry = bridge.Telemetry(self._telemetry_endpoint(st), self.decimator, self.service_curve)
                    self.tasks.append(asyncio.ensure_future(self.telemetry.run()))
                    self.telemetry.status = st
                want = bool(self.sockets)
                if want and not st["telemetry"]["stream"]:
                    await self.service.call("stream", {"on": True}, timeout_s=2.0)
                    self.streaming = True
                elif not want and self.streaming:
                    await self.service.call("stream", {"on": False}, timeout_s=2.0)
                    self.streaming = False
                jobs = (await self.service.call("jobs", timeout_s=2.0))["jobs"]
                text = json.dumps(jobs, sort_keys=True)
                if text != self.jobs_json:
                    self.jobs, self.jobs_json = jobs, text
                    await self._send_all({"type": "jobs", "jobs": jobs})
            except DaemonError as exc:
                self.pneud_ok, self.last_error = False, str(exc)
            except Exception as exc:  # never let the poller die: the page would freeze
                log(f"poll: {type(exc).__name__}: {exc}")
            await asyncio.sleep(1.0)

    async def _broadcast(self) -> None:
        """25 pushes a second: the newest status (when new) and each browser's points since its cursor."""
        seen_status = -1
        plans_json = ""
        while True:
            await asyncio.sleep(0.04)
            if not self.sockets:
                continue
            tel = self.telemetry
            status = None
            if tel is not None and tel.status_seq != seen_status:
                seen_status, status = tel.status_seq, tel.status
            active = [p.public() for p in self.planner.plans.values()]
            text = json.dumps(active)
            if text != plans_json:
                plans_json = text
                await self._send_all({"type": "plans", "plans": active})
            encoded = {}  # browsers at the same cursor (all but a slow one) share one encoded message
            for ws, info in list(self.sockets.items()):
                if info.get("sending") is not None and not info["sending"].done():
                    continue  # a slow browser skips a push; its cursor keeps the points for the next one
                cursor = info["cursor"]
                if cursor not in encoded:
                    pts, new_cursor = self.decimator.since(cursor)
                    msg = {"type": "tick", "pneud": self.pneud_ok, "error": self.last_error}
                    if status is not None:
                        msg["status"] = status
                    if len(pts):
                        msg["points"] = bridge.columns(pts)
                    encoded[cursor] = (json.dumps(msg), new_cursor)
                text, info["cursor"] = encoded[cursor]
                info["sending"] = asyncio.ensure_future(self._send(ws, text))
            self.push_count += 1

    async def _send(self, ws, text: str) -> None:
        try:
            await ws.send_str(text)
        except (ConnectionError, RuntimeError):
            self.sockets.pop(ws, None)

    async def _send_all(self, msg: dict) -> None:
        text = json.dumps(msg)
        for ws in list(self.sockets):
            await self._send(ws, text)


# ---------------------------------------------------------------------- request helpers
def _hub(request) -> Hub:
    return request.app[HUB]


def _role(request) -> str | None:
    hub = _hub(request)
    if not hub.opts.roles:
        return A.OPERATOR
    token = request.cookies.get(COOKIE)
    auth = request.headers.get("Authorization", "")
    if auth.startswith("Bearer "):
        token = auth[len("Bearer "):].strip()
    return A.role_of(hub.opts.roles, token)


LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]", "::1")


@web.middleware
async def guard(request, handler):
    """Same-origin writes only, a loopback Host on a loopback bind (a web page elsewhere cannot drive the
    rig through the user's browser: cross-site POSTs and DNS rebinding), and a token on /api and /ws."""
    hub = _hub(request)
    host = request.host.rsplit(":", 1)[0] if not request.host.startswith("[") else request.host.split("]")[0] + "]"
    if hub.opts.loopback and host not in LOOPBACK_HOSTS:
        return error(403, f"host {request.host!r} refused: this dashboard is bound to loopback", "forbidden")
    if request.method not in ("GET", "HEAD", "OPTIONS") or request.path == "/ws":  # a WebSocket is never CORS-checked
        origin = request.headers.get("Origin")
        if origin is not None and origin.split("://", 1)[-1] != request.host:
            return error(403, f"cross-origin request from {origin} refused", "forbidden")
    path = request.path
    if (path.startswith("/api/") or path == "/ws") and path != "/api/login":
        role = _role(request)
        if role is None:
            return error(401, "log in with a role's token (docs/web.md)", "unauthorized")
        request[ROLE] = role
    return await handler(request)


async def _json_body(request) -> dict:
    if not request.can_read_body:
        return {}
    try:
        body = await request.json()
    except (ValueError, UnicodeDecodeError):
        raise web.HTTPBadRequest(text=json.dumps({"ok": False, "error": {"code": "bad_json",
                                 "message": "request body is not valid JSON"}}), content_type="application/json")
    if not isinstance(body, dict):
        raise web.HTTPBadRequest(text=json.dumps({"ok": False, "error": {"code": "bad_args",
                                 "message": "request body must be a JSON object"}}), content_type="application/json")
    return body


async def _pneud(request, cmd: str, args: dict | None = None, frames=None, timeout_s: float = 5.0):
    """Call pneud as the requesting role; pneud's refusal becomes the HTTP error."""
    client = _hub(request).clients[request[ROLE]]
    try:
        return web.json_response({"ok": True, "result": await client.call(cmd, args, frames, timeout_s)})
    except DaemonError as exc:
        return error(HTTP_OF.get(exc.code, 400 if exc.code != "internal" else 502), str(exc), exc.code)


def _int(request, key: str) -> int:
    try:
        return int(request.match_info[key])
    except ValueError:
        raise web.HTTPNotFound() from None


# ---------------------------------------------------------------------- handlers
async def index(request):
    return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})


async def session(request):
    hub = _hub(request)
    return web.json_response({"role": request[ROLE], "auth": bool(hub.opts.roles), "rate_hz": hub.decimator.rate_hz,
                              "window_s": hub.opts.window_s, "max_upload_bytes": hub.opts.max_upload_bytes,
                              "fields": bridge.POINT_FIELDS, "optimizers": plans.OPTIMIZERS,
                              "suffixes": plans.SUFFIXES, "samples": _sample_names()})


def _sample_names():
    from pneu.planning import samples
    return list(samples.NAMES)


async def login(request):
    hub = _hub(request)
    if not hub.opts.roles:
        return web.json_response({"ok": True, "role": A.OPERATOR})
    body = await _json_body(request)
    role = A.role_of(hub.opts.roles, str(body.get("token", "")))
    if role is None:
        return error(401, "unknown token", "unauthorized")
    resp = web.json_response({"ok": True, "role": role})
    resp.set_cookie(COOKIE, body["token"], httponly=True, samesite="Strict", secure=request.secure)
    return resp


async def status(request):
    return await _pneud(request, "status")


async def jobs(request):
    return await _pneud(request, "jobs")


async def command(request):
    cmd = request.match_info["cmd"]
    if cmd not in COMMANDS:
        return error(404, f"unknown command {cmd!r}; known: {', '.join(COMMANDS)}", "unknown_command")
    body = await _json_body(request)
    args = None
    if cmd == "override":
        if set(body) != {"factor"}:
            return error(400, "override: give {\"factor\": 0.05..1}", "bad_args")
        args = {"factor": body["factor"]}
    elif body:
        return error(400, f"{cmd}: takes no arguments", "bad_args")
    return await _pneud(request, cmd, args)


def _float_opt(fields: dict, key: str, lo: float, hi: float):
    if key not in fields or fields[key] == "":
        return None
    try:
        v = float(fields[key])
    except ValueError:
        raise ValueError(f"{key} must be a number, got {fields[key][:32]!r}") from None
    if not (lo <= v <= hi):
        raise ValueError(f"{key} must lie in [{lo:g}, {hi:g}], got {v:g}")
    return v


async def create_plan(request):
    """Multipart: ``file`` (an upload) or ``sample`` (a name), and the planner's options. 202 + the plan;
    the page follows its progress on the WebSocket (or GET /api/plans/{id})."""
    if request[ROLE] != A.OPERATOR:
        return error(403, "plan: observers may not upload or plan jobs (an operator token is needed)", "forbidden")
    hub = _hub(request)
    limit = hub.opts.max_upload_bytes
    if request.content_length is not None and request.content_length > limit + (1 << 16):
        return error(413, f"upload of {request.content_length} bytes exceeds the limit of {limit} bytes "
                          "(pneu-web --max-upload-mb)", "too_large")
    try:
        reader = await request.multipart()
    except (AssertionError, ValueError, KeyError):
        return error(400, "expected a multipart/form-data upload (fields: file or sample, cell_mm, layer_mm, "
                          "optimizer, seed)", "bad_upload")
    fields, upload_name, data = {}, None, None
    try:
        while True:
            part = await reader.next()
            if part is None:
                break
            if part.name == "file" and part.filename:
                upload_name = Path(part.filename).name
                chunks, size = [], 0
                while True:
                    chunk = await part.read_chunk(1 << 16)
                    if not chunk:
                        break
                    size += len(chunk)
                    if size > limit:
                        return error(413, f"{upload_name}: larger than the upload limit of {limit} bytes "
                                          "(pneu-web --max-upload-mb)", "too_large")
                    chunks.append(chunk)
                data = b"".join(chunks)
            elif part.name in ("sample", "cell_mm", "layer_mm", "optimizer", "seed", "name"):
                fields[part.name] = (await part.read(decode=True)).decode("utf-8", "replace")[:256].strip()
            else:
                return error(400, f"unknown upload field {str(part.name)[:40]!r} (known: file, sample, cell_mm, "
                                  "layer_mm, optimizer, seed, name)", "bad_upload")
    except ValueError as exc:
        return error(400, f"malformed multipart upload: {exc}", "bad_upload")
    if (upload_name is None) == (not fields.get("sample")):
        return error(400, "give exactly one of an uploaded file or a sample name", "bad_upload")
    try:
        options = {"cell_mm": _float_opt(fields, "cell_mm", 0.05, 100.0),
                   "layer_mm": _float_opt(fields, "layer_mm", 0.05, 100.0),
                   "optimizer": fields.get("optimizer") or "best",
                   "seed": int(fields.get("seed") or 0)}
    except ValueError as exc:
        return error(400, f"plan: {exc}", "bad_args")
    if options["optimizer"] not in plans.OPTIMIZERS:
        return error(400, f"plan: optimizer must be one of {', '.join(plans.OPTIMIZERS)}, "
                          f"got {options['optimizer'][:32]!r}", "bad_args")
    if upload_name is not None:
        suffix = Path(upload_name).suffix.lower()
        if suffix not in plans.SUFFIXES:
            return error(415, f"{upload_name}: unsupported file type {suffix or '(none)'!r}: upload an STL, G-code "
                              "(.gcode .gco .g), a points CSV or a job.json", "bad_upload")
        if not data:
            return error(400, f"{upload_name}: the file is empty", "bad_upload")
        plan = hub.planner.new_plan(fields.get("name") or Path(upload_name).stem, upload_name, options)
        path = hub.planner.upload_path(plan, suffix)
        path.write_bytes(data)
        ref = str(path)
    else:
        name = fields["sample"].removeprefix("sample:")
        if name not in _sample_names():
            return error(400, f"unknown sample {name[:40]!r}; known: {', '.join(_sample_names())}", "bad_upload")
        plan = hub.planner.new_plan(fields.get("name") or name, f"sample:{name}", options)
        ref = f"sample:{name}"
    hub.planner.start(plan, ref)
    return web.json_response({"ok": True, "plan": plan.public()}, status=202)


def _plan(request) -> plans.Plan:
    plan = _hub(request).planner.plans.get(_int(request, "id"))
    if plan is None:
        raise web.HTTPNotFound(text=json.dumps({"ok": False, "error": {"code": "not_found", "message":
                               f"no plan {request.match_info['id']}"}}), content_type="application/json")
    return plan


async def list_plans(request):
    return web.json_response({"ok": True, "plans": [p.public() for p in _hub(request).planner.plans.values()]})


async def get_plan(request):
    return web.json_response({"ok": True, "plan": _plan(request).public()})


async def plan_preview(request):
    plan = _plan(request)
    if plan.job_bytes is None:
        return error(409, f"plan {plan.id} is {plan.state}" + (f": {plan.error}" if plan.error else ""), "wrong_state")
    return web.json_response({"ok": True, "path": _hub(request).planner.preview(plan)})


async def submit_plan(request):
    plan = _plan(request)
    if plan.job_bytes is None:
        return error(409, f"plan {plan.id} is {plan.state}" + (f": {plan.error}" if plan.error else ""), "wrong_state")
    body = await _json_body(request)
    bad = set(body) - {"speed_scale", "start_layer"}
    if bad:
        return error(400, f"submit: unknown argument {sorted(bad)[0]!r} (known: speed_scale, start_layer)", "bad_args")
    args = {"name": plan.name, **body}
    resp = await _pneud(request, "submit", args, frames=[plan.job_bytes], timeout_s=SLOW_S)
    if resp.status == 200:
        job_id = json.loads(resp.body)["result"]["job_id"]
        plan.job_ids.append(job_id)
        plan.state = "submitted"
        _hub(request).job_paths[job_id] = plan.id
    return resp


async def job_action(request):
    job_id = _int(request, "id")
    action = request.match_info["action"]
    body = await _json_body(request)
    if action == "cancel":
        if body:
            return error(400, "cancel: takes no arguments", "bad_args")
        return await _pneud(request, "cancel", {"job_id": job_id})
    if action == "resume":
        bad = set(body) - {"layer"}
        if bad:
            return error(400, f"resume: unknown argument {sorted(bad)[0]!r} (known: layer)", "bad_args")
        resp = await _pneud(request, "resume_job", {"job_id": job_id, **body}, timeout_s=SLOW_S)
        if resp.status == 200:
            hub = _hub(request)
            if job_id in hub.job_paths:  # the resumed run prints the same path
                hub.job_paths[json.loads(resp.body)["result"]["job_id"]] = hub.job_paths[job_id]
        return resp
    if action == "reorder":
        if set(body) != {"position"}:
            return error(400, "reorder: give {\"position\": N} (1 = next to start)", "bad_args")
        return await _pneud(request, "reorder", {"job_id": job_id, "position": body["position"]})
    return error(404, f"unknown job action {action!r} (cancel, resume, reorder)", "not_found")


async def job_path(request):
    hub = _hub(request)
    job_id = _int(request, "id")
    plan = hub.planner.plans.get(hub.job_paths.get(job_id, -1))
    if plan is None or plan.job_bytes is None:  # not an error: the page shows the live trace only
        return web.json_response({"ok": True, "path": None,
                                  "reason": "not submitted through this pneu-web: live trace only"})
    return web.json_response({"ok": True, "path": hub.planner.preview(plan)})


async def _record(request, job_id: int) -> dict | None:
    res = await _hub(request).clients[request[ROLE]].call("jobs")
    return {r["id"]: r for r in res["jobs"]}.get(job_id)


async def job_figures(request):
    """The plot-run figures (thesis Figs. 6.70-6.73) of a finished job, drawn on first request from its
    telemetry file (readable when pneu-web runs on pneud's machine)."""
    hub = _hub(request)
    job_id = _int(request, "id")
    try:
        rec = await _record(request, job_id)
    except DaemonError as exc:
        return error(503, str(exc), exc.code)
    if rec is None:
        return error(404, f"no job {job_id}", "not_found")
    if rec["state"] not in FINISHED:
        return error(409, f"job {job_id} is {rec['state']}: figures are drawn once it has finished", "wrong_state")
    tel = rec.get("telemetry")
    if not tel or not Path(tel).is_file() or not os.access(tel, os.R_OK):
        return error(404, f"job {job_id}: its telemetry file {tel} is not readable here (pneu-web must run on "
                          "pneud's machine, or copy the file and run `pneuctl plot-run`)", "not_found")
    out = hub.figure_dir / str(job_id)
    if job_id not in hub.figures:
        out.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "pneu.cli.main"] + (["--config", str(hub.opts.config_path)]
                                                          if hub.opts.config_path else []) + [
            "plot-run", tel, "--out", str(out)]
        proc = await asyncio.create_subprocess_exec(*cmd, stdout=asyncio.subprocess.PIPE,
                                                    stderr=asyncio.subprocess.PIPE)
        _, err = await proc.communicate()
        if proc.returncode != 0:
            msg = err.decode(errors="replace").strip().splitlines()
            return error(422, f"job {job_id}: figures: {msg[-1] if msg else 'plot-run failed'}", "figures_failed")
        hub.figures[job_id] = out
    names = sorted(p.name for p in out.glob("*.png"))
    return web.json_response({"ok": True, "figures": [f"/api/figures/{job_id}/{n}" for n in names]})


async def figure_file(request):
    hub = _hub(request)
    out = hub.figures.get(_int(request, "id"))
    name = request.match_info["name"]
    if out is None or "/" in name or not name.endswith(".png") or not (out / name).is_file():
        raise web.HTTPNotFound()
    return web.FileResponse(out / name)


def _flatten(doc, prefix="") -> list:
    rows = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            rows += _flatten(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(doc, list) and all(not isinstance(v, (dict, list)) for v in doc):
        rows.append([prefix, doc])
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            rows += _flatten(v, f"{prefix}[{i}]")
    else:
        rows.append([prefix, doc])
    return rows


async def identification(request):
    """The identification results, when the identified file exists: its values (flattened), and the
    figures it names (paths ending in .png, relative to the file)."""
    import yaml

    path = _hub(request).opts.identified
    if path is None or not path.is_file():
        return web.json_response({"ok": True, "present": False})
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        return error(422, f"{path}: cannot read: {str(exc).splitlines()[0]}", "bad_file")
    rows = _flatten(doc)
    figures = [k for k, v in rows if isinstance(v, str) and v.endswith(".png") and (path.parent / v).is_file()]
    values = [[k, v] for k, v in rows if k not in figures]
    return web.json_response({"ok": True, "present": True, "file": str(path), "values": values,
                              "figures": [f"/api/identification/figure/{i}" for i in range(len(figures))],
                              "figure_names": figures})


async def identification_figure(request):
    import yaml
    path = _hub(request).opts.identified
    if path is None or not path.is_file():
        raise web.HTTPNotFound()
    rows = _flatten(yaml.safe_load(path.read_text()))
    figs = [v for _, v in rows if isinstance(v, str) and v.endswith(".png") and (path.parent / v).is_file()]
    i = _int(request, "i")
    if not 0 <= i < len(figs):
        raise web.HTTPNotFound()
    return web.FileResponse(path.parent / figs[i])


async def websocket(request):
    hub = _hub(request)
    ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=1 << 16)
    await ws.prepare(request)
    # a new browser gets the whole window first, then only what is new
    hub.sockets[ws] = {"cursor": max(0, hub.decimator.count - hub.decimator.n), "sending": None, "t0": time.time()}
    await ws.send_str(json.dumps({"type": "hello", "role": request[ROLE], "rate_hz": hub.decimator.rate_hz,
                                  "fields": bridge.POINT_FIELDS}))
    await ws.send_str(json.dumps({"type": "jobs", "jobs": hub.jobs}))
    if hub.telemetry is not None and hub.telemetry.status is not None:
        await ws.send_str(json.dumps({"type": "tick", "pneud": hub.pneud_ok, "status": hub.telemetry.status}))
    try:
        async for msg in ws:
            if msg.type == WSMsgType.ERROR:
                break  # the page only listens; anything it sends is ignored
    finally:
        hub.sockets.pop(ws, None)
    return ws


def make_app(opts: Options) -> web.Application:
    app = web.Application(middlewares=[guard], client_max_size=opts.max_upload_bytes + (1 << 16))
    hub = Hub(opts)
    app[HUB] = hub

    async def on_startup(app):
        await hub.start()

    async def on_cleanup(app):
        await hub.stop()

    app.on_startup.append(on_startup)
    app.on_cleanup.append(on_cleanup)
    r = app.router
    r.add_get("/", index)
    r.add_static("/static/", STATIC, show_index=False, follow_symlinks=False)
    r.add_get("/api/session", session)
    r.add_post("/api/login", login)
    r.add_get("/api/status", status)
    r.add_get("/api/jobs", jobs)
    r.add_post("/api/cmd/{cmd}", command)
    r.add_post("/api/plans", create_plan)
    r.add_get("/api/plans", list_plans)
    r.add_get("/api/plans/{id}", get_plan)
    r.add_get("/api/plans/{id}/preview", plan_preview)
    r.add_post("/api/plans/{id}/submit", submit_plan)
    r.add_post("/api/jobs/{id}/{action}", job_action)
    r.add_get("/api/jobs/{id}/path", job_path)
    r.add_get("/api/jobs/{id}/figures", job_figures)
    r.add_get("/api/figures/{id}/{name}", figure_file)
    r.add_get("/api/identification", identification)
    r.add_get("/api/identification/figure/{i}", identification_figure)
    r.add_get("/ws", websocket)
    return app

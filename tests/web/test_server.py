"""pneu-web's HTTP/WebSocket API with aiohttp's test client against a real pneud: every endpoint, bad uploads
(huge, corrupt, wrong type) answered with one clear error and no state change, and role enforcement done
by pneud itself (an observer's CURVE key)."""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import socket
import struct
import time
from pathlib import Path

import pytest
from aiohttp import FormData
from aiohttp.test_utils import TestClient, TestServer

from pneu.daemon import auth
from pneu.planning import samples
from pneu.web.main import add_arguments, build_options
from pneu.web.server import make_app
from pneud_process import PneudProcess

TOYRIG_DIR = Path(__file__).resolve().parents[1]  # tests/toyrig.py
TOY = ["--hal", "toyrig:ToyRig", "--clock", "virtual", "--controller", "fallback"]


def options(argv):
    p = argparse.ArgumentParser()
    p.add_argument("--config")
    add_arguments(p)
    return build_options(p.parse_args(argv))


def run(coro):
    return asyncio.run(coro)


async def _until(pred, timeout_s=60.0, what="condition", poll_s=0.05):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = await pred()
        if v:
            return v
        await asyncio.sleep(poll_s)
    raise AssertionError(f"timed out waiting for {what}")


async def _get(client, url, status=200):
    r = await client.get(url)
    body = await r.json()
    assert r.status == status, (url, r.status, body)
    return body


async def _post(client, url, body=None, status=200, **kw):
    r = await client.post(url, json=body, **kw) if body is not None or not kw else await client.post(url, **kw)
    doc = await r.json()
    assert r.status == status, (url, r.status, doc)
    return doc


async def _plan(client, status=202, **fields):
    form = FormData(default_to_multipart=True)
    for k, v in fields.items():
        if isinstance(v, tuple):
            form.add_field(k, v[1], filename=v[0], content_type="application/octet-stream")
        else:
            form.add_field(k, str(v))
    r = await client.post("/api/plans", data=form)
    doc = await r.json()
    assert r.status == status, doc
    return doc


async def _plan_done(client, plan_id):
    async def done():
        p = (await _get(client, f"/api/plans/{plan_id}"))["plan"]
        return p if p["state"] in ("ready", "failed") else None
    return await _until(done, 120, f"plan {plan_id}")


@pytest.fixture
def toy_pneud(tmp_path):
    d = PneudProcess(tmp_path, TOY, import_dir=TOYRIG_DIR)
    yield d
    d.stop()


def test_every_endpoint_on_the_toy_rig(toy_pneud, tmp_path):
    ident = tmp_path / "identified.yaml"
    fig = tmp_path / "friction.png"
    fig.write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 64)
    opts = options(["--endpoint", toy_pneud.endpoint])
    opts.identified = ident  # the default place; absent at first

    async def scenario():
        async with TestClient(TestServer(make_app(opts))) as c:
            r = await c.get("/")
            assert r.status == 200 and "E-STOP" in await r.text()
            r = await c.get("/static/vendor/uplot/dist/uPlot.iife.min.js")
            assert r.status == 200 and len(await r.read()) > 10_000
            r = await c.get("/static/vendor/three/build/three.module.js")
            assert r.status == 200
            s = await _get(c, "/api/session")
            assert s["role"] == "operator" and s["auth"] is False and s["rate_hz"] == 50.0 and "cuboid" in s["samples"]
            st = (await _get(c, "/api/status"))["result"]
            assert st["state"] == "SAFE" and st["homed"] is False
            assert (await _get(c, "/api/jobs"))["result"]["jobs"] == []
            assert (await _get(c, "/api/identification")) == {"ok": True, "present": False}
            ident.write_text("valve:\n  dead_band_v: 0.12\n  gain: [1.0, 1.1, 0.9]\nfigures:\n  friction: friction.png\n")
            idn = await _get(c, "/api/identification")
            assert idn["present"] and ["valve.dead_band_v", 0.12] in idn["values"]
            assert ["valve.gain", [1.0, 1.1, 0.9]] in idn["values"] and idn["figure_names"] == ["figures.friction"]
            r = await c.get(idn["figures"][0])
            assert r.status == 200 and (await r.read()).startswith(b"\x89PNG")

            # the WebSocket: hello, then ticks with the status and decimated points at the server's rate
            ws = await c.ws_connect("/ws")
            hello = json.loads((await ws.receive()).data)
            assert hello["type"] == "hello" and hello["rate_hz"] == 50.0 and "ee_err_mm" in hello["fields"]
            points, statuses, t0 = 0, 0, time.monotonic()
            t_first = t_last = None
            while time.monotonic() - t0 < 15 and (points < 50 or statuses < 5):
                m = json.loads((await ws.receive(timeout=10)).data)
                if m["type"] == "tick":
                    statuses += "status" in m
                    if "points" in m:
                        points += len(m["points"]["t_s"])
                        t_first = t_first if t_first is not None else m["points"]["t_s"][0]
                        t_last = m["points"]["t_s"][-1]
            assert points >= 50 and statuses >= 5
            # 50 points per second of loop time (the virtual clock runs faster than the wall)
            assert points / (t_last - t_first) == pytest.approx(50.0, rel=0.1)

            # plan a sample while unhomed: the job waits for homing, so queue actions can be tried on it
            p = (await _plan(c, sample="circle"))["plan"]
            assert p["state"] == "planning" and p["source"] == "sample:circle"
            p = await _plan_done(c, p["id"])
            assert p["state"] == "ready" and p["stats"]["points_total"] == 469, p
            assert any(q["id"] == p["id"] for q in (await _get(c, "/api/plans"))["plans"])
            prev = (await _get(c, f"/api/plans/{p['id']}/preview"))["path"]
            assert len(prev["layers"]) == 1 and prev["points"] == 469 and prev["thinned_by"] == 1
            j1 = (await _post(c, f"/api/plans/{p['id']}/submit", {}))["result"]["job_id"]
            j2 = (await _post(c, f"/api/plans/{p['id']}/submit", {"speed_scale": 0.5}))["result"]["job_id"]
            path = (await _get(c, f"/api/jobs/{j1}/path"))["path"]
            assert path["points"] == 469
            unknown = await _get(c, "/api/jobs/999/path")
            assert unknown["path"] is None and "live trace only" in unknown["reason"]

            async def queued():
                recs = (await _get(c, "/api/jobs"))["result"]["jobs"]
                return recs if all(r["state"] == "queued" for r in recs) and len(recs) == 2 else None
            await _until(queued, 30, "jobs queued")
            await _post(c, f"/api/jobs/{j2}/reorder", {"position": 1})
            assert [r["id"] for r in (await _get(c, "/api/jobs"))["result"]["jobs"]] == [j2, j1]
            await _post(c, f"/api/jobs/{j1}/cancel", {})
            recs = {r["id"]: r for r in (await _get(c, "/api/jobs"))["result"]["jobs"]}
            assert recs[j1]["state"] == "cancelled"
            bad = await _post(c, f"/api/jobs/{j1}/cancel", {}, status=409)
            assert bad["error"]["code"] == "wrong_state"

            # controls
            assert (await _post(c, "/api/cmd/home", {}))["result"]["state"] == "HOMING"

            async def printing():
                st = (await _get(c, "/api/status"))["result"]
                return st if st["state"] == "PRINTING" else None
            await _until(printing, 60, "the job to start")
            assert (await _post(c, "/api/cmd/override", {"factor": 0.5}))["ok"]
            assert (await _post(c, "/api/cmd/override", {"factor": 2}, status=400))["error"]["code"] == "bad_args"
            assert (await _post(c, "/api/cmd/pause", {}))["result"]["state"] in ("PAUSED", "PRINTING")
            assert (await _post(c, "/api/cmd/abort", {}))["ok"]

            async def finished():
                r = {x["id"]: x for x in (await _get(c, "/api/jobs"))["result"]["jobs"]}[j2]
                return r if r["state"] in ("aborted", "done") else None
            rec = await _until(finished, 60, "the job to end")
            # history: the finished job, its figures drawn on demand from its telemetry file
            figs = (await _get(c, f"/api/jobs/{j2}/figures"))["figures"]
            assert sorted(Path(u).name for u in figs) == ["fig_6_70_axis_A.png", "fig_6_71_axis_B.png",
                                                          "fig_6_72_axis_C.png", "fig_6_73_end_effector.png"]
            r = await c.get(figs[0])
            assert r.status == 200 and (await r.read()).startswith(b"\x89PNG")
            if rec["state"] == "aborted":
                res = (await _post(c, f"/api/jobs/{j2}/resume", {}))["result"]
                assert res["job_id"] > j2
                assert (await _get(c, f"/api/jobs/{res['job_id']}/path"))["path"]["points"] == 469

                # the resumed job starts whenever the rig is homed and idle: end it before the state controls,
                # which a printing rig refuses (disable: wrong_state in PRINTING)
                async def resumed_ended():
                    r = {x["id"]: x for x in (await _get(c, "/api/jobs"))["result"]["jobs"]}[res["job_id"]]
                    if r["state"] == "queued":
                        await c.post(f"/api/jobs/{res['job_id']}/cancel", json={})
                    elif r["state"] not in ("done", "aborted", "failed", "interrupted", "cancelled"):
                        await c.post("/api/cmd/abort", json={})
                    return r if r["state"] in ("done", "aborted", "failed", "interrupted", "cancelled") else None
                await _until(resumed_ended, 60, "the resumed job to end")
            for cmd in ("estop", "reset", "enable", "disable"):
                assert (await _post(c, f"/api/cmd/{cmd}", {}))["ok"], cmd
            assert (await _post(c, "/api/cmd/move", {}, status=404))["error"]["code"] == "unknown_command"
            assert (await _post(c, "/api/cmd/home", {"x": 1}, status=400))["error"]["code"] == "bad_args"
            await ws.close()

    run(scenario())


def _stl_cube(size_mm=20.0) -> bytes:
    """A binary STL of a closed cube (12 facets), bottom at z = 0."""
    s = size_mm
    v = [(0, 0, 0), (s, 0, 0), (s, s, 0), (0, s, 0), (0, 0, s), (s, 0, s), (s, s, s), (0, s, s)]
    faces = [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7), (0, 1, 5), (0, 5, 4), (1, 2, 6), (1, 6, 5),
             (2, 3, 7), (2, 7, 6), (3, 0, 4), (3, 4, 7)]
    out = io.BytesIO()
    out.write(b"\0" * 80 + struct.pack("<I", len(faces)))
    for f in faces:
        out.write(struct.pack("<3f", 0, 0, 0))
        for i in f:
            out.write(struct.pack("<3f", *v[i]))
        out.write(b"\0\0")
    return out.getvalue()


def test_bad_uploads_are_one_clear_error_and_change_nothing(toy_pneud, cfg):
    opts = options(["--endpoint", toy_pneud.endpoint, "--max-upload-mb", "1"])

    async def scenario():
        async with TestClient(TestServer(make_app(opts))) as c:
            huge = await _plan(c, 413, file=("big.stl", b"\0" * (1 << 20) + b"x" * 4096))
            assert huge["error"]["code"] == "too_large" and "upload limit of 1048576 bytes" in huge["error"]["message"]
            wrong = await _plan(c, 415, file=("model.exe", b"MZ\x90\x00"))
            assert "model.exe: unsupported file type '.exe'" in wrong["error"]["message"]
            empty = await _plan(c, 400, file=("empty.stl", b""))
            assert "empty.stl: the file is empty" in empty["error"]["message"]
            both = await _plan(c, 400, file=("a.stl", _stl_cube()), sample="cuboid")
            assert "exactly one of" in both["error"]["message"]
            assert "exactly one of" in (await _plan(c, 400))["error"]["message"]
            assert "unknown sample 'teapot'" in (await _plan(c, 400, sample="teapot"))["error"]["message"]
            assert "cell_mm must be a number" in (await _plan(c, 400, sample="cuboid", cell_mm="abc"))["error"]["message"]
            assert "cell_mm must lie in" in (await _plan(c, 400, sample="cuboid", cell_mm="-1"))["error"]["message"]
            assert "optimizer must be one of" in (await _plan(c, 400, sample="cuboid", optimizer="x"))["error"]["message"]
            assert "unknown upload field 'evil'" in (await _plan(c, 400, sample="cuboid", evil="1"))["error"]["message"]
            r = await c.post("/api/plans", data=b"not multipart", headers={"Content-Type": "text/plain"})
            assert r.status == 400 and "multipart" in (await r.json())["error"]["message"]
            # corrupt content of an accepted type: planned in the worker, failed with one line naming the file
            corrupt = [("broken.stl", b"solid x\nthis is not an stl\n" * 10),
                       ("job.json", b'{"format": "pneu-job", "version": 2}'),
                       ("bad.json", b"{not json"),
                       ("points.csv", b"x,y,z\n1,2\n"),
                       ("far.json", json.dumps(dict(samples.load("circle", cfg).to_dict(), layers=[
                           {"z": 500.0, "segments": [{"kind": "travel", "points": [[0, 0, 500.0], [1, 0, 500.0]]}]}
                       ])).encode())]
            for name, data in corrupt:
                p = (await _plan(c, file=(name, data)))["plan"]
                p = await _plan_done(c, p["id"])
                assert p["state"] == "failed", (name, p)
                msg = p["error"]
                assert "\n" not in msg and "Traceback" not in msg and len(msg) < 400, (name, msg)
                assert Path(name).stem in msg or name in msg or "layer" in msg, (name, msg)
                r = await _post(c, f"/api/plans/{p['id']}/submit", {}, status=409)
                assert r["error"]["code"] == "wrong_state"
                assert (await _get(c, f"/api/plans/{p['id']}/preview", 409))["error"]["code"] == "wrong_state"
            # a good STL plans (the corrupt ones did not break the worker)
            good = await _plan_done(c, (await _plan(c, file=("cube.stl", _stl_cube()), cell_mm="5",
                                                    layer_mm="5"))["plan"]["id"])
            assert good["state"] == "ready" and good["stats"]["layers"] == 4, good
            # nothing reached pneud
            assert (await _get(c, "/api/jobs"))["result"]["jobs"] == []
            assert (await _get(c, "/api/status"))["result"]["state"] == "SAFE"
            assert (await _get(c, "/api/plans/999", 404))["error"]["code"] == "not_found"
            bad_json = await c.post("/api/cmd/override", data=b"{", headers={"Content-Type": "application/json"})
            assert bad_json.status == 400 and (await bad_json.json())["error"]["code"] == "bad_json"

    run(scenario())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_roles_are_enforced_by_pneud(tmp_path):
    keys = tmp_path / "keys"
    auth.init_keys(keys)
    auth.add_client(keys, "op", "operator")
    auth.add_client(keys, "obs", "observer")
    op_token, obs_token = "o" * 24, "w" * 24
    (tmp_path / "observer.token").write_text(obs_token + "\n")
    access = tmp_path / "web.yaml"
    access.write_text(f"server_key: keys/server.key\n"
                      f"operator: {{token: {op_token}, key: keys/clients/op.key_secret}}\n"
                      f"observer: {{token_file: observer.token, key: keys/clients/obs.key_secret}}\n")
    port = _free_port()
    ep = f"tcp://127.0.0.1:{port}"
    d = PneudProcess(tmp_path, ["--hal", "sim", "--clock", "virtual", "--start", "home", "--keys", str(keys)],
                     endpoint=ep, wait_ready=False)
    try:
        d.client.close()
        from pneu.daemon.client import Client, DaemonError
        probe = Client(ep, 1.0, curve=auth.client_curve(keys / "clients" / "op.key_secret", keys / "server.key"))
        t_end = time.monotonic() + 90
        while True:
            try:
                probe.call("ping", timeout_s=0.5)
                break
            except DaemonError:
                assert time.monotonic() < t_end and d.proc.poll() is None, d.log_text()
        opts = options(["--endpoint", ep, "--access", str(access), "--bind", "0.0.0.0"])
        assert opts.loopback is False and set(opts.roles) == {"operator", "observer"}
        opts.loopback = True  # the test client connects on loopback; the token rules are the same

        async def scenario():
            async with TestClient(TestServer(make_app(opts))) as c:
                r = await c.get("/api/status")
                assert r.status == 401 and (await r.json())["error"]["code"] == "unauthorized"
                r = await c.get("/api/status", headers={"Authorization": "Bearer " + "x" * 24})
                assert r.status == 401
                r = await c.get("/")
                assert r.status == 200  # the page itself asks for the token
                obs = {"Authorization": f"Bearer {obs_token}"}
                op = {"Authorization": f"Bearer {op_token}"}
                assert (await _get_h(c, "/api/session", obs))["role"] == "observer"
                assert (await _get_h(c, "/api/status", obs))["result"]["state"] == "SAFE"
                for cmd in ("home", "estop", "enable", "reset"):
                    r = await c.post(f"/api/cmd/{cmd}", headers=obs)
                    doc = await r.json()
                    assert r.status == 403 and doc["error"]["code"] == "forbidden", (cmd, doc)
                    assert f"{cmd}: observers may not" in doc["error"]["message"]  # pneud's own words
                r = await c.post("/api/plans", data=FormData({"sample": "circle"}, default_to_multipart=True), headers=obs)
                assert r.status == 403
                # an operator's plan, submitted by the observer: refused by pneud
                r = await c.post("/api/plans", data=FormData({"sample": "circle"}, default_to_multipart=True), headers=op)
                plan_id = (await r.json())["plan"]["id"]

                async def ready():
                    p = (await _get_h(c, f"/api/plans/{plan_id}", op))["plan"]
                    return p if p["state"] == "ready" else None
                await _until(ready, 120, "plan")
                r = await c.post(f"/api/plans/{plan_id}/submit", json={}, headers=obs)
                assert r.status == 403 and "submit: observers may not" in (await r.json())["error"]["message"]
                r = await c.post("/api/jobs/1/cancel", json={}, headers=obs)
                assert r.status == 403
                assert (await _get_h(c, "/api/status", op))["result"]["state"] == "SAFE"  # nothing moved
                assert (await _get_h(c, "/api/jobs", op))["result"]["jobs"] == []
                # the websocket needs a token too, and the observer's pushes say which role it is
                r = await c.get("/ws")
                assert r.status == 401
                ws = await c.ws_connect("/ws", headers=obs)
                assert json.loads((await ws.receive()).data)["role"] == "observer"
                await ws.close()
                # the operator may move the rig; login sets the cookie the page then uses
                r = await c.post("/api/login", json={"token": op_token})
                assert r.status == 200 and (await r.json())["role"] == "operator"
                assert (await _post(c, "/api/cmd/home", {}))["result"]["state"] == "HOMING"
                assert (await _post(c, "/api/cmd/estop", {}))["result"]["state"] == "ESTOP"
                r = await c.post("/api/login", json={"token": "nope"})
                assert r.status == 401
                # a page elsewhere cannot drive the rig through the browser
                r = await c.post("/api/cmd/reset", headers={"Origin": "http://evil.example", **op})
                assert r.status == 403 and "cross-origin" in (await r.json())["error"]["message"]
                r = await c.get("/ws", headers={"Origin": "http://evil.example", **op})
                assert r.status == 403  # no cross-site WebSocket either (it would read the telemetry)
                r = await c.get("/api/status", headers={"Host": "evil.example:8780", **op})
                assert r.status == 403 and "bound to loopback" in (await r.json())["error"]["message"]

        run(scenario())
        probe.close()
    finally:
        d.stop()


async def _get_h(client, url, headers, status=200):
    r = await client.get(url, headers=headers)
    doc = await r.json()
    assert r.status == status, (url, doc)
    return doc


@pytest.mark.parametrize("argv, text", [
    (["--bind", "0.0.0.0"], "refusing to listen on 0.0.0.0 without --access"),
    (["--rate-hz", "100"], "--rate-hz must lie in [20, 50]"),
    (["--window-s", "5"], "--window-s must lie in [10, 60] s"),
    (["--port", "0"], "--port must be 1-65535"),
    (["--identified", "/nonexistent.yaml"], "--identified /nonexistent.yaml: no such file"),
    (["--key", "k.key_secret"], "needs both --key"),
])
def test_bad_options_are_one_line_exit_2(argv, text, capsys):
    from pneu.web.main import main
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("doc, text", [
    ("operator: {token: aaaaaaaaaaaaaaaaaaaa}\nadmin: {}\n", "unknown key 'admin'"),
    ("operator: {token: short}\n", "at least 16 characters"),
    ("operator: {token: aaaaaaaaaaaaaaaaaaaa, colour: red}\n", "unknown key 'colour'"),
    ("observer: {token: aaaaaaaaaaaaaaaaaaaa}\n", "an observer needs its CURVE key"),
    ("operator: {token: aaaaaaaaaaaaaaaaaaaa}\nobserver: {token: aaaaaaaaaaaaaaaaaaaa, key: k}\nserver_key: s\n",
     "the same token as operator"),
    ("operator: {token_file: missing.token}\n", "cannot read"),
    ("[1, 2\n", "not valid YAML"),
    ("{}\n", "no role defined"),
])
def test_bad_access_files(tmp_path, doc, text, capsys):
    from pneu.web.main import main
    f = tmp_path / "web.yaml"
    f.write_text(doc)
    assert main(["--access", str(f), "--bind", "0.0.0.0"]) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and len(err.splitlines()) == 1 and str(f) in err, err


def test_pneuctl_web_is_the_same_command(capsys):
    from pneu.cli.main import main as pneuctl
    assert pneuctl(["web", "--bind", "192.0.2.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("pneuctl: error: refusing to listen on 192.0.2.1 without --access: a dashboard reachable from "
                   "other machines needs a token per role (docs/web.md), or bind 127.0.0.1")

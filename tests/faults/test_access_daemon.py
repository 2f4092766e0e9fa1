"""Access control on a running pneud (issue 8 item 5): CURVE on tcp, roles, refusal of public binds."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest
import zmq

from pneu.daemon import auth
from pneu.daemon.client import Client, DaemonError

SIM = ["--hal", "sim", "--clock", "virtual", "--start", "home"]
MOTION = [("home", {}), ("enable", {}), ("disable", {}), ("pause", {}), ("resume", {}), ("abort", {}),
          ("reset", {}), ("override", {"factor": 0.5}), ("move", {"y_mm": [250.0, 250.0, 250.0]}),
          ("cancel", {"job_id": 1}), ("resume_job", {"job_id": 1}), ("submit", {"path": "/x.json"}),
          ("estop", {}), ("shutdown", {})]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _curve(keys, name):
    return auth.client_curve(keys / "clients" / f"{name}.key_secret", keys / "server.key")


def test_curve_roles_on_pneud(keys, tmp_path):
    """Bound on all interfaces with keys; clients connect over loopback with their key pairs."""
    from faults_daemon import Pneud
    port = free_port()
    ep_bind = f"tcp://0.0.0.0:{port}"
    ep = f"tcp://127.0.0.1:{port}"
    d = Pneud(tmp_path, SIM + ["--keys", str(keys)], endpoint=ep_bind, wait_ready=False)
    try:
        d.client.close()
        op = Client(ep, 5.0, curve=_curve(keys, "op"))
        for _ in range(200):
            try:
                op.call("ping", timeout_s=0.5)
                break
            except DaemonError:
                if d.proc.poll() is not None:
                    raise AssertionError(d.log_text())
        st = op.call("status")
        assert st["state"] == "SAFE" and st["endpoints"]["command"] == ep_bind
        obs = Client(ep, 5.0, curve=_curve(keys, "obs"))
        assert obs.call("status")["state"] == "SAFE"
        assert obs.call("jobs")["jobs"] == []
        assert obs.call("stream", {"on": False})["stream"] is False
        for cmd, args in MOTION:
            with pytest.raises(DaemonError) as exc:
                obs.call(cmd, args)
            assert exc.value.code == "forbidden", (cmd, exc.value)
            assert f"{cmd}: observers may not" in str(exc.value)
        assert op.call("status")["state"] == "SAFE"  # nothing the observer sent changed anything
        assert op.call("home")["state"] == "HOMING"  # the operator may move the rig
        assert op.call("abort")["state"] == "SAFE"
        # no key / an unknown key: the handshake fails, the request is never delivered, no reply
        plain = Client(ep, 1.0)
        with pytest.raises(DaemonError, match="no answer"):
            plain.call("home", timeout_s=1.0)
        plain.close()
        import zmq.auth as za
        other = tmp_path / "other"
        other.mkdir()
        _, sec = za.create_certificates(str(other), "eve")
        eve = Client(ep, 1.0, curve=auth.client_curve(sec, keys / "server.key"))
        with pytest.raises(DaemonError, match="no answer"):
            eve.call("home", timeout_s=1.0)
        eve.close()
        assert op.call("status")["state"] == "SAFE"
        # the telemetry socket is CURVE too: an observer subscribes, a stranger gets nothing
        tel = st["endpoints"]["telemetry"].replace("0.0.0.0", "127.0.0.1")
        sub = zmq.Context.instance().socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        auth.make_client(sub, _curve(keys, "obs"))
        sub.setsockopt(zmq.SUBSCRIBE, b"status")
        sub.connect(tel)
        assert sub.poll(3000), "observer got no status publication"
        assert sub.recv_multipart()[0] == b"status"
        sub.close()
        op.close()
        obs.close()
    finally:
        d.stop()


def test_public_tcp_without_keys_is_refused(tmp_path):
    port = free_port()
    r = subprocess.run([sys.executable, "-m", "pneu.daemon.main", *SIM, "--endpoint", f"tcp://0.0.0.0:{port}",
                        "--runtime-dir", str(tmp_path), "--state-dir", str(tmp_path / "state")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "without CURVE keys" in r.stderr


def test_loopback_tcp_without_keys_serves_local_tools(pneud, tmp_path):
    port = free_port()
    d = pneud(SIM, endpoint=f"tcp://127.0.0.1:{port}")
    assert d.call("status")["endpoints"] == {"command": f"tcp://127.0.0.1:{port}",
                                             "telemetry": f"tcp://127.0.0.1:{port + 1}"}
    assert d.call("home")["state"] == "HOMING"  # local peers are operators

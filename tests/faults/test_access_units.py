"""Access control pieces (pneu.daemon.auth) on real ZeroMQ sockets: CURVE handshake, ZAP roles,
endpoint rules, key files."""

from __future__ import annotations

import stat

import pytest
import zmq
import zmq.auth

from pneu.cli.main import main as pneuctl
from pneu.daemon import auth


def _server(ctx, access):
    sock = ctx.socket(zmq.ROUTER)
    sock.setsockopt(zmq.LINGER, 0)
    access.make_server(sock)
    port = sock.bind_to_random_port("tcp://127.0.0.1")
    return sock, f"tcp://127.0.0.1:{port}"


def _client(ctx, ep, curve=None):
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    if curve is not None:
        auth.make_client(s, curve)
    s.connect(ep)
    return s


def _serve_one(sock, access, timeout_ms=1500):
    """Receive one request; answer with the role the User-Id maps to. None if nothing arrived."""
    if not sock.poll(timeout_ms):
        return None
    frames = sock.recv_multipart(copy=False)
    role = access.role(frames[0].get("User-Id"))
    sock.send_multipart([frames[0].bytes, role.encode()])
    return role


def test_curve_roles_from_key_directories_and_strangers_get_nothing(keys, tmp_path):
    ctx = zmq.Context()
    access = auth.Access(keys)
    access.start(ctx)
    try:
        srv, ep = _server(ctx, access)
        got = {}
        for name in ("op", "obs"):
            c = _client(ctx, ep, auth.client_curve(keys / "clients" / f"{name}.key_secret", keys / "server.key"))
            c.send(b"hello")
            assert _serve_one(srv, access) == {"op": "operator", "obs": "observer"}[name]
            assert c.poll(1500)
            got[name] = c.recv()
            c.close()
        assert got == {"op": b"operator", "obs": b"observer"}
        # a key pair the server never saw: the ZAP handler refuses the handshake, nothing is delivered
        stranger_dir = tmp_path / "stranger"
        stranger_dir.mkdir()
        pub, sec = zmq.auth.create_certificates(str(stranger_dir), "eve")
        c = _client(ctx, ep, auth.client_curve(sec, keys / "server.key"))
        c.send(b"start motion")
        assert _serve_one(srv, access, 800) is None
        c.close()
        # no CURVE at all (plain client on the CURVE endpoint): nothing is delivered either
        c = _client(ctx, ep)
        c.send(b"start motion")
        assert _serve_one(srv, access, 800) is None
        c.close()
        srv.close()
    finally:
        access.stop()
        ctx.term()


def test_observer_may_look_but_not_move():
    for cmd in ("ping", "status", "jobs", "stream"):
        assert auth.allowed("observer", cmd) and auth.allowed("operator", cmd)
    for cmd in ("submit", "home", "move", "pause", "resume", "abort", "enable", "disable", "reset",
                "override", "cancel", "resume_job", "shutdown", "estop"):
        assert not auth.allowed("observer", cmd) and auth.allowed("operator", cmd)


@pytest.mark.parametrize("ep, ok", [("tcp://127.0.0.1:5555", True), ("tcp://127.3.4.5:1", True),
                                    ("tcp://localhost:5555", True), ("tcp://[::1]:5555", True),
                                    ("tcp://0.0.0.0:5555", False), ("tcp://192.168.1.20:5555", False),
                                    ("tcp://eth0:5555", False), ("tcp://*:5555", False)])
def test_non_loopback_tcp_needs_keys(ep, ok, keys):
    if ok:
        assert auth.check_endpoints(["ipc:///tmp/x.sock", ep], None) is False
    else:
        with pytest.raises(auth.AccessError, match="without CURVE keys"):
            auth.check_endpoints(["ipc:///tmp/x.sock", ep], None)
    assert auth.check_endpoints([ep], keys) is True
    assert auth.check_endpoints(["ipc:///tmp/x.sock"], keys) is False


def test_pneuctl_keys_files_and_modes(tmp_path, capsys):
    d = tmp_path / "k"
    assert pneuctl(["keys", "init", str(d)]) == 0
    assert pneuctl(["keys", "add-client", str(d), "op1", "--role", "operator"]) == 0
    assert pneuctl(["keys", "add-client", str(d), "obs1", "--role", "observer"]) == 0
    capsys.readouterr()
    assert pneuctl(["keys", "list", str(d)]) == 0
    assert capsys.readouterr().out == "operators: op1\nobservers: obs1\n"
    assert stat.S_IMODE((d / "server.key_secret").stat().st_mode) == 0o600
    assert stat.S_IMODE((d / "clients" / "op1.key_secret").stat().st_mode) == 0o600
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    # the installed public key is the client's own
    assert zmq.auth.load_certificate(str(d / "operators" / "op1.key"))[0] == \
        zmq.auth.load_certificate(str(d / "clients" / "op1.key_secret"))[0]
    assert zmq.auth.load_certificate(str(d / "operators" / "op1.key"))[1] is None  # no secret installed
    # refusals are one line, exit 2
    for argv, text in ((["keys", "init", str(d)], "exists already"),
                       (["keys", "add-client", str(d), "op1", "--role", "operator"], "exists already"),
                       (["keys", "add-client", str(tmp_path / "nokeys"), "x", "--role", "observer"], "not a keys directory"),
                       (["keys", "add-client", str(d), "../evil", "--role", "observer"], "plain file name")):
        assert pneuctl(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and text in err
    with pytest.raises(auth.AccessError, match="server.key_secret not found"):
        auth.Access(tmp_path / "nokeys")

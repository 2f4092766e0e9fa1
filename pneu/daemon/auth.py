"""Access control of pneud (issue 8 item 5): local-only by default, remote tcp only with CURVE.

Rules (docs/security.md):

- ``ipc://`` endpoints: access is the socket file's permission (0660: the daemon's user and group);
  every peer is an operator.
- ``tcp://`` on a loopback address (127.0.0.0/8, ::1, localhost) without keys: local tools only;
  every peer is an operator.
- ``tcp://`` on any other address: refused (:class:`AccessError`, one line, exit 2) unless a keys
  directory is configured (``pneud --keys DIR`` or ``daemon.keys_dir``). With keys, every tcp endpoint
  is a ZeroMQ CURVE server (encrypted, authenticated by a ZAP handler in a thread): a client whose
  public key is in neither role directory cannot complete the handshake and never gets a reply.

Keys directory (made by ``pneuctl keys init DIR`` / ``pneuctl keys add-client DIR NAME --role R``)::

    DIR/server.key          the server's public key (give it to clients)
    DIR/server.key_secret   the server's secret key (stays on the rig, mode 0600)
    DIR/operators/*.key     public keys of clients allowed everything
    DIR/observers/*.key     public keys of clients allowed only OBSERVER_COMMANDS
    DIR/clients/NAME.key_secret   a client's key pair as made by add-client (hand it to that client)

The role of a CURVE peer comes from which directory holds its key: the ZAP handler answers with the
key (z85) as the User-Id, which ZeroMQ attaches to every frame of that peer (``frame.get("User-Id")``),
and :meth:`Access.role` maps it back. A key in both directories is an operator. Key files are read at
start; restart pneud after adding a client.
"""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path

import zmq
import zmq.auth

from pneu.errors import UserError

OPERATOR = "operator"
OBSERVER = "observer"
ROLE_DIRS = {OPERATOR: "operators", OBSERVER: "observers"}
# what an observer may do: look (status, jobs, telemetry); everything else needs an operator
OBSERVER_COMMANDS = frozenset({"ping", "status", "jobs", "stream"})


class AccessError(UserError):
    """An endpoint/keys combination pneud must not serve (one line, exit 2)."""


def tcp_host(endpoint: str) -> str | None:
    """The host part of a ``tcp://HOST:PORT`` endpoint, else None."""
    if not endpoint.startswith("tcp://"):
        return None
    host = endpoint[len("tcp://"):].rpartition(":")[0]
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # an interface name or a hostname: treat as reachable from outside


def check_endpoints(endpoints, keys_dir) -> bool:
    """Raise AccessError for a non-loopback tcp endpoint without keys; True when CURVE must be used
    (keys configured and at least one tcp endpoint)."""
    tcp = [ep for ep in endpoints if tcp_host(ep) is not None]
    if keys_dir is None:
        for ep in tcp:
            if not is_loopback(tcp_host(ep)):
                raise AccessError(f"refusing to listen on {ep} without CURVE keys: remote access needs "
                                  "`pneud --keys DIR` (make them with `pneuctl keys init DIR`), or bind "
                                  "tcp://127.0.0.1:PORT for local tools")
        return False
    return bool(tcp)


def _load_public_keys(directory: Path) -> set[bytes]:
    keys = set()
    if not directory.is_dir():
        return keys
    for path in sorted(directory.glob("*.key")):
        try:
            public, _ = zmq.auth.load_certificate(str(path))
        except (OSError, ValueError) as exc:
            raise AccessError(f"keys: cannot read client key {path}: {exc}") from None
        keys.add(public)
    return keys


class Access:
    """Loaded keys and the ZAP handler thread for one pneud."""

    def __init__(self, keys_dir):
        self.dir = Path(keys_dir)
        secret = self.dir / "server.key_secret"
        if not secret.is_file():
            raise AccessError(f"keys: {secret} not found (make the directory with `pneuctl keys init {self.dir}`)")
        try:
            self.server_public, self.server_secret = zmq.auth.load_certificate(str(secret))
        except (OSError, ValueError) as exc:
            raise AccessError(f"keys: cannot read {secret}: {exc}") from None
        if self.server_secret is None:
            raise AccessError(f"keys: {secret} holds no secret key")
        self.roles: dict[bytes, str] = {}
        for role in (OBSERVER, OPERATOR):  # operator last: a key in both directories is an operator
            for key in _load_public_keys(self.dir / ROLE_DIRS[role]):
                self.roles[key] = role
        self.auth = None

    def callback(self, domain: str, key: bytes) -> bool:
        """ZAP credentials check: ``key`` is the client's public key, z85-encoded."""
        return key in self.roles

    def start(self, ctx: zmq.Context) -> None:
        from zmq.auth.thread import ThreadAuthenticator
        self.auth = ThreadAuthenticator(ctx)
        self.auth.start()
        self.auth.configure_curve_callback("*", credentials_provider=self)

    def stop(self) -> None:
        if self.auth is not None:
            self.auth.stop()
            self.auth = None

    def make_server(self, sock: zmq.Socket) -> None:
        """Turn a socket into a CURVE server (before bind)."""
        sock.curve_secretkey = self.server_secret
        sock.curve_publickey = self.server_public
        sock.curve_server = True

    def role(self, user_id: str | None) -> str:
        """Role of a peer from the frame's User-Id (the z85 key our ZAP handler returned)."""
        if not user_id:
            return OPERATOR  # no ZAP on this endpoint: ipc or loopback tcp (guarded by check_endpoints)
        return self.roles.get(user_id.encode("ascii", "replace"), OBSERVER)


def allowed(role: str, cmd: str) -> bool:
    return role == OPERATOR or cmd in OBSERVER_COMMANDS


# ---------------------------------------------------------------------- key files (pneuctl keys)
def init_keys(directory) -> Path:
    """A new keys directory: server key pair, empty operators/ and observers/. Refuses to overwrite."""
    d = Path(directory)
    if (d / "server.key_secret").exists():
        raise AccessError(f"keys: {d}/server.key_secret exists already; not overwriting the server key")
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(d, 0o700)
    for sub in ("operators", "observers", "clients"):
        (d / sub).mkdir(exist_ok=True, mode=0o700)
    public, secret = zmq.auth.create_certificates(str(d), "server")
    os.chmod(secret, 0o600)
    return Path(public)


def add_client(directory, name: str, role: str) -> tuple[Path, Path]:
    """A client key pair in DIR/clients/ and its public key in the role's directory.
    Returns (secret file to hand to the client, installed public key)."""
    d = Path(directory)
    if role not in ROLE_DIRS:
        raise AccessError(f"keys: role {role!r}: use operator or observer")
    if not name or "/" in name or name.startswith(".") or name == "server":
        raise AccessError(f"keys: client name {name!r}: use a plain file name (not 'server')")
    if not (d / "server.key_secret").is_file():
        raise AccessError(f"keys: {d} is not a keys directory (run `pneuctl keys init {d}` first)")
    clients = d / "clients"
    clients.mkdir(exist_ok=True, mode=0o700)
    if (clients / f"{name}.key_secret").exists():
        raise AccessError(f"keys: client {name!r} exists already in {clients}")
    public, secret = zmq.auth.create_certificates(str(clients), name)
    os.chmod(secret, 0o600)
    target = d / ROLE_DIRS[role] / f"{name}.key"
    target.parent.mkdir(exist_ok=True, mode=0o700)
    target.write_bytes(Path(public).read_bytes())
    return Path(secret), target


def client_curve(secret_file, server_key_file) -> tuple[bytes, bytes, bytes]:
    """(client public, client secret, server public) for a CURVE client socket."""
    try:
        pub, sec = zmq.auth.load_certificate(str(secret_file))
        server_pub, _ = zmq.auth.load_certificate(str(server_key_file))
    except (OSError, ValueError) as exc:
        raise AccessError(f"keys: {exc}") from None
    if sec is None:
        raise AccessError(f"keys: {secret_file} holds no secret key (use the .key_secret file)")
    return pub, sec, server_pub


def make_client(sock: zmq.Socket, curve) -> None:
    """Configure a socket as a CURVE client (before connect)."""
    pub, sec, server_pub = curve
    sock.curve_publickey = pub
    sock.curve_secretkey = sec
    sock.curve_serverkey = server_pub

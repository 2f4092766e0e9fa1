"""Who may use the dashboard, and as which pneud role (docs/web.md, docs/security.md).

- Bound to a loopback address without an access file: every browser on this machine is an operator
  (the same rule as pneud's own ipc and loopback sockets), and pneu-web talks to pneud with its own
  default credentials.
- Any other bind address needs an access file: a browser must present a role's token (the login form sets
  it as a cookie; scripts send ``Authorization: Bearer TOKEN``). Each role talks to pneud through its own
  connection, with that role's CURVE key pair when pneud is remote, so an observer's motion request is
  refused by pneud itself (``forbidden``), not only hidden from the page.

Access file (YAML, strict: an unknown key stops start-up with the key named)::

    server_key: keys/server.key                 # pneud's public key (CURVE), when pneud is on tcp with keys
    operator:
      token_file: web/operator.token            # one line, at least 16 characters; or token: "..."
      key: keys/clients/alice.key_secret        # this role's CURVE client key for pneud
    observer:
      token_file: web/observer.token
      key: keys/clients/wall.key_secret

An observer role needs its CURVE key: without one pneud would see an operator. Relative paths are relative
to the access file.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from pathlib import Path

import yaml

from pneu.errors import UserError

OPERATOR = "operator"
OBSERVER = "observer"
ROLES = (OPERATOR, OBSERVER)
MIN_TOKEN_CHARS = 16


class AccessError(UserError):
    """A bad access file or bind address (one line, exit 2)."""


@dataclass
class Role:
    name: str
    token: str | None
    curve: tuple | None   # (client public, client secret, server public) for pneu.daemon.auth.make_client


def _read_token(path: Path, where: str) -> str:
    try:
        token = path.read_text().strip()
    except OSError as exc:
        raise AccessError(f"{where}: cannot read {path}: {exc.strerror or exc}") from None
    return token


def load(path, server_key_override=None) -> dict[str, Role]:
    """Roles by name from an access file (see the module doc)."""
    from pneu.daemon.auth import client_curve

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise AccessError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise AccessError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise AccessError(f"{path}: expected a mapping with operator/observer roles")
    unknown = set(doc) - {"server_key", *ROLES}
    if unknown:
        raise AccessError(f"{path}: unknown key {sorted(map(str, unknown))[0]!r} (known: server_key, operator, observer)")
    base = path.parent
    server_key = server_key_override or doc.get("server_key")
    roles: dict[str, Role] = {}
    tokens: dict[str, str] = {}
    for name in ROLES:
        spec = doc.get(name)
        if spec is None:
            continue
        where = f"{path}: {name}"
        if not isinstance(spec, dict):
            raise AccessError(f"{where}: expected a mapping with token or token_file, and key")
        bad = set(spec) - {"token", "token_file", "key"}
        if bad:
            raise AccessError(f"{where}: unknown key {sorted(map(str, bad))[0]!r} (known: token, token_file, key)")
        if ("token" in spec) == ("token_file" in spec):
            raise AccessError(f"{where}: give exactly one of token or token_file")
        token = spec["token"] if "token" in spec else _read_token(base / str(spec["token_file"]), where)
        if not isinstance(token, str) or len(token) < MIN_TOKEN_CHARS:
            raise AccessError(f"{where}: the token must be a string of at least {MIN_TOKEN_CHARS} characters")
        if token in tokens:
            raise AccessError(f"{where}: the same token as {tokens[token]}")
        tokens[token] = name
        curve = None
        if spec.get("key") is not None:
            if server_key is None:
                raise AccessError(f"{where}: a CURVE key needs server_key (pneud's server.key)")
            curve = client_curve(base / str(spec["key"]), base / str(server_key))
        elif name == OBSERVER:
            raise AccessError(f"{where}: an observer needs its CURVE key (key: ...): without one pneud would take "
                              "it for an operator (make one with `pneuctl keys add-client DIR NAME --role observer`)")
        roles[name] = Role(name, token, curve)
    if not roles:
        raise AccessError(f"{path}: no role defined (operator and/or observer)")
    return roles


def role_of(roles: dict[str, Role], presented: str | None) -> str | None:
    """The role whose token was presented (compared in constant time), else None."""
    if not presented:
        return None
    found = None
    for role in roles.values():
        if role.token is not None and hmac.compare_digest(role.token.encode(), presented.encode()):
            found = role.name
    return found

"""CurveZMQ keys of the transport: key files, and the settings of a hub and of a peer.

:func:`generate_keypair` writes ``NAME.key`` (public) and ``NAME.key_secret`` (mode 0600) in
the ZeroMQ certificate format; :func:`load_keypair` reads either; :func:`load_authorized_roles`
reads a folder of public keys, ``NAME.key`` or ``NAME.anything.key`` authorising its key for
the peer ``NAME`` only.  :class:`CurveServer` (the hub: its pair and the authorised client
keys, checked by a ZAP handler, :class:`KeyList`) and :class:`CurveClient` (a peer: its pair
and the hub's public key) are what :class:`~coupler.wire.hub.Hub` and
:class:`~coupler.wire.link.PeerLink` take as ``curve=``.
"""

from __future__ import annotations

import datetime
import logging
import os
import pathlib
from dataclasses import dataclass, field
from typing import Iterable

import zmq
from zmq.utils import z85

from coupler.wire.protocol import valid_name

__all__ = ["CurveServer", "CurveClient", "generate_keypair", "load_keypair", "load_authorized_keys",
           "load_authorized_roles", "check_z85_key", "KeyList"]

log = logging.getLogger(__name__)


def check_z85_key(key: bytes | str, what: str) -> bytes:
    if isinstance(key, str):
        key = key.encode("ascii", "replace")
    if not isinstance(key, bytes) or len(key) != 40:
        raise ValueError(f"{what}: a CURVE key is 40 Z85 characters")
    try:
        raw = z85.decode(key)
    except Exception:
        raise ValueError(f"{what}: not valid Z85") from None
    if len(raw) != 32:
        raise ValueError(f"{what}: not a 32-byte key")
    return key


def _key_file_text(public: bytes, secret: bytes | None) -> str:
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    kind = "Secret" if secret is not None else "Public"
    lines = [
        f"#   ZeroMQ CURVE {kind} Certificate (mpsfem coupler)",
        f"#   Generated {stamp}",
    ]
    if secret is not None:
        lines.append("#   Keep this file private: it contains the secret key.")
    else:
        lines.append("#   Give this file to the hub operator to authorise this key.")
    lines += ["", "metadata", "curve", f'    public-key = "{public.decode("ascii")}"']
    if secret is not None:
        lines.append(f'    secret-key = "{secret.decode("ascii")}"')
    return "\n".join(lines) + "\n"


def generate_keypair(directory: str | os.PathLike, name: str) -> tuple[pathlib.Path, pathlib.Path]:
    """Create a CURVE key pair; write ``NAME.key`` (public) and
    ``NAME.key_secret`` (public and secret, mode 0600) in ``directory``.

    Returns ``(public_file, secret_file)``.  Existing files are overwritten.
    """
    if not valid_name(name):
        raise ValueError(f"invalid key name {name!r}")
    d = pathlib.Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    public, secret = zmq.curve_keypair()
    pub_path = d / f"{name}.key"
    sec_path = d / f"{name}.key_secret"
    pub_path.write_text(_key_file_text(public, None), encoding="ascii")
    fd = os.open(sec_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(_key_file_text(public, secret))
    os.chmod(sec_path, 0o600)
    return pub_path, sec_path


def load_keypair(path: str | os.PathLike) -> tuple[bytes, bytes | None]:
    """Read a key file; return ``(public_key, secret_key or None)`` as Z85 bytes."""
    path = pathlib.Path(path)
    public = secret = None
    for lineno, line in enumerate(path.read_text(encoding="ascii").splitlines(), 1):
        text = line.strip()
        if not text or text.startswith("#") or "=" not in text:
            continue
        key, _, value = text.partition("=")
        key, value = key.strip(), value.strip()
        if len(value) >= 2 and value[0] == value[-1] and value[0] in "\"'":
            value = value[1:-1]
        if key == "public-key":
            public = check_z85_key(value, f"{path}:{lineno}")
        elif key == "secret-key":
            secret = check_z85_key(value, f"{path}:{lineno}")
    if public is None:
        raise ValueError(f"{path}: no public-key line")
    if secret is not None and zmq.curve_public(secret) != public:
        raise ValueError(f"{path}: public-key does not match secret-key")
    return public, secret


def load_authorized_keys(directory: str | os.PathLike) -> frozenset[bytes]:
    """The public keys of all ``*.key`` files in ``directory`` (ValueError if it is not a
    folder or holds none: a hub that admits nobody is a misconfiguration, not a policy)."""
    return frozenset(load_authorized_roles(directory)[0])


def load_authorized_roles(directory: str | os.PathLike) -> tuple[frozenset, dict]:
    """(all keys, {peer name: keys}) of the ``*.key`` files in ``directory``: ``NAME.key`` or
    ``NAME.anything.key`` authorises its key for the peer ``NAME`` only."""
    d = pathlib.Path(directory)
    if not d.is_dir():
        raise ValueError(f"{d}: no such folder of authorised keys")
    files = sorted(d.glob("*.key"))
    if not files:
        raise ValueError(f"{d}: no *.key files (the hub would admit nobody)")
    roles: dict[str, set] = {}
    for p in files:
        roles.setdefault(p.name.split(".")[0], set()).add(load_keypair(p)[0])
    keys = frozenset(k for ks in roles.values() for k in ks)
    return keys, {n: frozenset(ks) for n, ks in roles.items()}


@dataclass(frozen=True)
class CurveServer:
    """CURVE settings of a hub: its key pair and the authorised client keys (Z85).

    ``roles`` (peer name -> keys), when given, binds each key to the peer names it may say
    hello as; a key authorised for "fluid" cannot join as "structure"."""

    public_key: bytes
    secret_key: bytes
    authorized: frozenset = field(default_factory=frozenset)
    roles: dict | None = None

    @classmethod
    def from_files(cls, secret_file, authorized_dir) -> "CurveServer":
        public, secret = load_keypair(secret_file)
        if secret is None:
            raise ValueError(f"{secret_file}: no secret-key line (a public .key file, not a .key_secret?)")
        keys, roles = load_authorized_roles(authorized_dir)
        return cls(public, secret, keys, roles)


@dataclass(frozen=True)
class CurveClient:
    """CURVE settings of a peer: its key pair and the hub's public key (Z85)."""

    public_key: bytes
    secret_key: bytes
    server_key: bytes

    @classmethod
    def from_files(cls, secret_file, server_public_file) -> "CurveClient":
        public, secret = load_keypair(secret_file)
        if secret is None:
            raise ValueError(f"{secret_file}: no secret-key line (a public .key file, not a .key_secret?)")
        return cls(public, secret, load_keypair(server_public_file)[0])


class KeyList:
    """Credentials provider for zmq.auth: admits only the listed public keys."""

    def __init__(self, keys: Iterable[bytes]):
        self.keys = frozenset(keys)

    def callback(self, domain: str, key: bytes) -> bool:
        ok = key in self.keys
        if not ok:
            log.warning("CURVE: refused client key %s", key.decode("ascii", "replace"))
        return ok

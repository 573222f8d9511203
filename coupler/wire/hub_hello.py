"""The hub's admission of a hello (mixed into :class:`coupler.wire.hub.Hub`): a name it expects,
the run's token proved with a nonce not seen before (coupler/wire/token.py), a CURVE key authorised
for that name, no second connection under one name; then the welcome, which proves the token back."""
from __future__ import annotations

import logging
import time as _time
from dataclasses import dataclass

from coupler.wire.protocol import Message, ProtocolError
from coupler.wire.token import hello_auth, same_mac, valid_nonce, welcome_proof

log = logging.getLogger("coupler.wire.hub")


@dataclass
class _Peer:
    """A peer the hub admitted: its name, its connection's routing id, when it was last heard and
    last sent to, what its hello said, and whether it has said goodbye."""
    name: str
    rid: bytes
    last_heard: float
    last_sent: float
    info: dict
    departed: bool = False


class HelloAdmission:
    """The hello handling of :class:`coupler.wire.hub.Hub`, which holds the state it reads and sets
    (peer_names, _token, _roles, _frame_user, _rid_name, _peers, _nonces, ...)."""

    def _on_hello(self, rid: bytes, msg: Message) -> None:
        name = msg.sender
        if name not in self.peer_names:
            self._refuse(rid, ProtocolError(
                f"peer name {name!r} is not expected (expected: {', '.join(sorted(self.peer_names))})",
                "unknown_peer"), msg)
            return
        if self._token is not None and not self._token_shown(name, msg.body):
            self._refuse(rid, ProtocolError(
                f"hello as {name!r} without this run's token", "bad_token"), msg)
            return
        if self._roles is not None:
            user = self._frame_user.encode("ascii", "replace") if self._frame_user else None
            if user is None or user not in self._roles.get(name, ()):
                self._refuse(rid, ProtocolError(
                    f"this CURVE key is not authorised to join as {name!r}", "key_not_for_role"), msg)
                return
        other = self._rid_name.get(rid)
        if other is not None and other != name:
            self._refuse(rid, ProtocolError(
                f"this connection already said hello as {other!r}", "duplicate_peer"), msg)
            return
        current = self._peers.get(name)
        if current is not None and current.rid != rid and not current.departed:
            self._refuse(rid, ProtocolError(
                f"a peer named {name!r} is already connected", "duplicate_peer"), msg)
            return
        if current is not None and current.rid != rid:
            self._rid_name.pop(current.rid, None)
        self._raw_pending[name] = 0
        now = _time.monotonic()
        self._checker.forget(name)
        self._checker.check(name, msg.seq)
        nonce = msg.body.get("nonce")
        if self._token is not None and valid_nonce(nonce):
            self._nonces.add(nonce)
        info = {k: v for k, v in msg.body.items() if k not in ("token", "auth")}
        self._peers[name] = _Peer(name, rid, now, now, info)
        self._rid_name[rid] = name
        self._lost.pop(name, None)
        self.peer_info[name] = dict(info)
        log.info("hub: peer %s said hello", name)
        welcome = {
            "accepted": True,
            "heartbeat_interval": self.heartbeat_interval,
            "peer_timeout": self.timeout,
            "max_bytes": self.max_bytes,
            "ref_seq": msg.seq,
        }
        if self._token is not None and valid_nonce(nonce):  # the hub proves it knows the token
            welcome["proof"] = welcome_proof(self._token, name, nonce)
        self._send_to(rid, "hello", welcome, msg.window, msg.time)

    def _token_shown(self, name: str, body: dict) -> bool:
        """The hello proves the run's token: ``auth`` = HMAC(token, name, ``nonce``) with a nonce not
        admitted before (a replay), or (older programs) the token itself as ``token``."""
        nonce = body.get("nonce")
        if "auth" in body:
            return (valid_nonce(nonce) and nonce not in self._nonces
                    and same_mac(body["auth"], hello_auth(self._token, name, nonce)))
        given = body.get("token")
        return isinstance(given, str) and same_mac(given, self._token)

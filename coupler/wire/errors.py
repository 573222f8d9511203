"""What can go wrong on the wire, and the rule a reply must follow.

The exceptions raised by the hub (coupler/wire/hub.py) and the peer link (coupler/wire/link.py):
all derive from :class:`TransportError`.  :data:`REPLY_KIND` names the kind a peer answers each
request kind with, and :func:`check_reply` is the test every reply passes (docs/protocol.md,
section 5): an "error" reply raises :class:`RemoteError`, a reply of another kind, window or
``ref_seq`` than the request's raises :class:`ReplyMismatch`.
"""

from __future__ import annotations

from coupler.wire.protocol import Message, ProtocolError

__all__ = ["REPLY_KIND", "TransportError", "TransportTimeout", "PeerLost", "RemoteError", "HandshakeError",
           "HubNotProven", "BindError", "ReplyMismatch", "check_reply"]

#: The kind a peer answers each request kind with (besides "error").
REPLY_KIND = {
    "hello": "hello",
    "config": "config",
    "advance": "result",
    "save": "save",
    "restore": "restore",
    "finalize": "bye",
}

class TransportError(Exception):
    """Base class of transport errors."""


class TransportTimeout(TransportError, TimeoutError):
    """Nothing (or not everything) expected arrived in time."""


class PeerLost(TransportError):
    """The process ``name`` stopped answering or went away."""

    def __init__(self, name: str, reason: str):
        super().__init__(f"peer {name!r} lost: {reason}")
        self.name = name
        self.reason = reason


class RemoteError(TransportError):
    """The other side answered with an "error" message."""

    def __init__(self, name: str, code: str, reason: str, message: Message | None = None):
        super().__init__(f"{name!r} replied error {code}: {reason}")
        self.name = name
        self.code = code
        self.reason = reason
        self.message = message


class HandshakeError(TransportError):
    """The ZeroMQ handshake failed (e.g. CURVE key not authorised)."""


class HubNotProven(TransportError):
    """The welcome did not prove that the hub knows the run's token: whoever answered is not the
    coupler of this run (e.g. a program that bound its port first); nothing it sends is used."""


class BindError(TransportError):
    """The hub could not bind its endpoint ("cannot bind tcp://...: Address already in use")."""


class ReplyMismatch(TransportError, ProtocolError):
    """A reply that does not answer the request it should (wrong kind, window or ``ref_seq``):
    a protocol error that stops the run."""

    def __init__(self, name: str, reason: str, code: str = "reply_mismatch"):
        ProtocolError.__init__(self, reason, code)
        self.args = (f"protocol error: {name!r}: {reason}",)
        self.name = name

    def __str__(self) -> str:
        return self.args[0]


def check_reply(name: str, reply: Message, expect: str | None, window: int | None = None,
                seq: int | None = None) -> Message:
    """``reply`` if it answers the request (kind ``expect``, ``window``, ``seq``): an error reply
    raises RemoteError, anything else that does not match raises ReplyMismatch."""
    if reply.kind == "error":
        b = reply.body
        raise RemoteError(name, str(b.get("code", "?")), str(b.get("reason", "")), reply)
    if expect is not None and reply.kind != expect:
        raise ReplyMismatch(name, f"expected {expect!r}, got {reply.kind!r} (window {reply.window})",
                            "unexpected_kind")
    if window is not None and reply.window != window:
        raise ReplyMismatch(name, f"{reply.kind} of window {reply.window} in answer to the request "
                                  f"of window {window}")
    if seq is not None and reply.body.get("ref_seq") != seq:
        raise ReplyMismatch(name, f"{reply.kind} (window {reply.window}) names request seq "
                                  f"{reply.body.get('ref_seq')!r:.20}, expected {seq}")
    return reply


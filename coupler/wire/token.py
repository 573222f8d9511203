"""The run token on the wire (docs/protocol.md, section 5): a hello proves it without sending it,
HMAC-SHA256(token, "mpsfem-hello", name, nonce) of a fresh nonce, and the hub's welcome proves it back
with another label, so that neither side learns anything that lets it pass as the other."""
from __future__ import annotations

import hashlib
import hmac
import secrets
from typing import Any

__all__ = ["NONCE_BYTES", "new_nonce", "hello_auth", "welcome_proof", "valid_nonce", "same_mac"]

#: Bytes of randomness in a hello's nonce (sent as hex).
NONCE_BYTES = 16


def new_nonce() -> str:
    """A fresh random nonce for a hello (hex)."""
    return secrets.token_hex(NONCE_BYTES)


def _mac(token: str, label: bytes, name: str, nonce: str) -> str:
    return hmac.new(token.encode(), label + b"\0" + name.encode() + b"\0" + nonce.encode(),
                    hashlib.sha256).hexdigest()


def hello_auth(token: str, name: str, nonce: str) -> str:
    """What a hello as ``name`` carries instead of the token: HMAC-SHA256(token, "mpsfem-hello",
    name, nonce) in hex. Whoever receives it learns nothing that lets it say hello elsewhere
    with another nonce."""
    return _mac(token, b"mpsfem-hello", name, nonce)


def welcome_proof(token: str, name: str, nonce: str) -> str:
    """What the hub's welcome to ``name`` carries: HMAC-SHA256(token, "mpsfem-welcome", name,
    nonce) in hex, computed from the hello's nonce; only a hub that knows the token can send it
    (the other label keeps a peer's own ``hello_auth`` from passing as a proof)."""
    return _mac(token, b"mpsfem-welcome", name, nonce)


def valid_nonce(nonce: Any) -> bool:
    """True for a hello nonce: a str of 16 to 128 hex digits."""
    return isinstance(nonce, str) and 16 <= len(nonce) <= 128 and all(c in "0123456789abcdef" for c in nonce)


def same_mac(given: Any, expected: str) -> bool:
    """``given`` (anything from the wire) equals the hex MAC ``expected``, compared in constant time."""
    return isinstance(given, str) and hmac.compare_digest(given.encode(), expected.encode())

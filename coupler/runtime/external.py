"""The ``external`` adapter: a participant that is another program speaking the wire protocol.

``[structure] adapter = "external"`` with ``command = ["prog", "arg", ...]`` (or the
same under ``[fluid]``). In a three-process run the launcher starts that command in
place of ``mpsfem structure`` and the program connects to the coupler itself. In
``--single-process`` runs (and wherever a participant object is needed)
this adapter stands in for it: it binds a private hub on a loopback endpoint,
starts ``command + [endpoint]``, and forwards each call as the request of
docs/protocol.md (config, advance/result, save, restore, finalize/bye); the program's
``result`` is split into the interface data (``advance``) and the output (``output()``). The
program must connect a DEALER socket to the endpoint given as its last argument
and introduce itself with the name of its role ("structure" or "fluid"); see
``examples/external_beam.py``.
"""
from __future__ import annotations

import os
import subprocess

from adapters.base import Adapter, AdapterError, ErrorCode, split_result


class ExternalAdapter(Adapter):
    name = "external"

    def __init__(self, role="structure"):
        self.role = role
        self.hub = None
        self.proc = None

    def initialize(self, config):
        from coupler.wire.errors import PeerLost, TransportError
        from coupler.wire.hub import Hub

        command = list(config.get("command") or [])
        if not command:
            raise AdapterError(f"{self.role}: adapter \"external\" needs a command", ErrorCode.BAD_CONFIG)
        import secrets

        from coupler.wire.endpoint import TOKEN_ENV

        timeout = float(config.get("heartbeat_timeout", 5.0))
        token = secrets.token_hex(16)  # only the program started here may say hello
        self.hub = Hub("tcp://127.0.0.1:*", [self.role], peer_timeout=timeout, token=token)
        self.proc = subprocess.Popen(command + [self.hub.endpoint], stdin=subprocess.DEVNULL,
                                     env=dict(os.environ, **{TOKEN_ENV: token}))
        try:
            self.hub.wait_for_peers(timeout=float(config.get("start_timeout", 60.0)))
            reply = self.hub.request(self.role, "config", {"config": config}, timeout=600.0)
        except (TransportError, PeerLost) as exc:
            self._kill()
            raise AdapterError(f"{self.role}: external program {command[0]!r}: {exc}",
                               ErrorCode.PEER_FAILED) from None
        return reply.body.get("interface", {})

    #: a request may wait FACTOR x the slowest answer so far, at least FLOOR s (FIRST before any)
    FLOOR, FACTOR, FIRST = 60.0, 20.0, 600.0

    def _call(self, kind, body, window=0, t=0.0, timeout=None):
        import time

        from coupler.wire.errors import RemoteError, TransportError, TransportTimeout

        slowest = getattr(self, "_slowest", None)
        if timeout is None:
            timeout = self.FIRST if slowest is None else max(self.FLOOR, self.FACTOR * slowest)
        t0 = time.perf_counter()
        try:
            reply = self.hub.request(self.role, kind, body, window=window, time=t, timeout=timeout).body
        except RemoteError as exc:
            raise AdapterError(f"{self.role} (external): {exc}", exc.code) from None
        except TransportTimeout:  # alive (heartbeats) but its solver does not answer
            raise AdapterError(f"{self.role} (external): alive but no answer to {kind} of window {window} "
                               f"after {timeout:.3g} s", ErrorCode.PEER_FAILED) from None
        except TransportError as exc:
            raise AdapterError(f"{self.role} (external): {exc}", ErrorCode.PEER_FAILED) from None
        took = time.perf_counter() - t0
        self._slowest = took if slowest is None else max(slowest, took)
        return reply

    def advance(self, window, t, dt, data_in):
        data, self.last_output = split_result(self._call("advance", {"dt": float(dt), "data": data_in},
                                                         window, t).get("data", {}))
        return data

    def save_state(self, tag="window"):
        self._call("save", {"tag": tag})

    def restore_state(self, tag="window"):
        self._call("restore", {"tag": tag})

    def export_state(self):
        return self._call("save", {"tag": "checkpoint", "export": True}).get("state")

    def import_state(self, data):
        self._call("restore", {"tag": "checkpoint", "state": data})

    def finalize(self):
        stats = {}
        try:
            if self.hub is not None:
                stats = self._call("finalize", {}, timeout=30.0).get("stats", {})
        finally:
            if self.proc is not None:
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self._kill()
            if self.hub is not None:
                self.hub.close()
        return stats

    def _kill(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if self.hub is not None:
            self.hub.close()

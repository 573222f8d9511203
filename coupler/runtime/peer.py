"""A participant as a process: ``mpsfem fluid|structure --connect ENDPOINT``.

The peer connects a :class:`coupler.wire.link.PeerLink` named after its role,
says hello, and then answers the coupler's requests one at a time
(docs/protocol.md, section 5):

* ``config {"config": {...}}`` -> builds the adapter named by ``config["adapter"]``
  from its part of the scene (sent by the coupler: no shared files needed) and
  answers ``config {"interface": ...}``;
* ``advance {"dt", "data"}`` -> ``result {"data": ...}``: the adapter's ``advance`` (the interface
  data) and its ``output()`` (stats, frames, probes, ...) in one map (adapters.base.merge_result);
* ``save`` / ``restore {"tag"}`` -> the same kind back; ``save {"export": true}``
  answers with the state as bytes (``"state"``, a checkpoint) and ``restore {"state"}``
  loads such bytes (a restart);
* ``finalize`` -> ``bye {"stats"}``, then the process exits 0.

A request the adapter cannot do is answered with ``error`` (code from the
adapter, an :class:`adapters.base.ErrorCode` such as "diverged" or "out_of_order" for a call its
phase guard refuses, and its message); the peer then waits for the next request (the coupler
decides to stop). If the coupler goes silent for longer
than the heartbeat timeout the peer exits with status 4, naming it. A hello
the coupler refuses (a CURVE key it does not authorise, a wrong run token) is
one line and exit status 2.

The hello carries the run's token from the environment (``MPSFEM_RUN_TOKEN``,
set by ``mpsfem run``) when there is one. A state received in ``restore`` is
data-only msgpack (adapters/statecodec.py); a pickle or a state of the wrong
shape is answered with ``error`` code "bad_state" and never loaded.
"""
from __future__ import annotations

import logging
import os
import sys
import time

from adapters.base import AdapterError, ErrorCode, merge_result
from adapters.registry import create

log = logging.getLogger("mpsfem.peer")

EXIT_LOST = 4
EXIT_REFUSED = 2


def serve(endpoint: str, role: str, *, timeout: float = 5.0, curve=None, stream=sys.stderr) -> int:
    from coupler.wire.protocol import error_body
    from coupler.wire.endpoint import TOKEN_ENV
    from coupler.wire.errors import HandshakeError, PeerLost, RemoteError, TransportTimeout
    from coupler.wire.link import PeerLink

    _warm_up(role)
    link = PeerLink(endpoint, role, hub_timeout=timeout, curve=curve)
    adapter = None
    hello = {"role": role, "program": "mpsfem"}
    if os.environ.get(TOKEN_ENV):
        hello["token"] = os.environ[TOKEN_ENV]
    try:
        try:
            link.hello(hello, timeout=3600.0)
        except PeerLost as exc:
            print(f"mpsfem {role}: {exc}", file=stream)
            return EXIT_LOST
        except HandshakeError as exc:
            print(f"mpsfem {role}: {exc} (check --curve-secret and --curve-server)", file=stream)
            return EXIT_REFUSED
        except RemoteError as exc:
            print(f"mpsfem {role}: the coupler refused this peer: {exc.code}: {exc.reason}", file=stream)
            return EXIT_REFUSED
        while True:
            try:
                msg = link.recv(timeout=1.0)
            except TransportTimeout:
                continue
            except PeerLost as exc:
                print(f"mpsfem {role}: the coupler was lost ({exc}); stopping", file=stream)
                return EXIT_LOST
            kind, body = msg.kind, msg.body
            if kind == "error":
                log.warning("%s: error from the coupler: %s", role, body.get("reason"))
                continue
            try:
                if kind == "config":
                    cfg = body.get("config", {})
                    # tolerate the hub's timeout settings
                    adapter = create(role, cfg.get("adapter", "mps" if role == "fluid" else "beam"))
                    desc = adapter.initialize(cfg)
                    link.reply(msg, "config", {"interface": desc})
                elif kind == "advance":
                    _need(adapter, role)
                    t0 = time.perf_counter()
                    data = adapter.advance(msg.window, msg.time, float(body["dt"]), body.get("data", {}))
                    out = adapter.output()
                    out.setdefault("stats", {}).setdefault("wall", time.perf_counter() - t0)
                    link.reply(msg, "result", {"data": merge_result(data, out)})
                elif kind == "save":
                    _need(adapter, role)
                    tag = body.get("tag", "window")
                    if body.get("export"):  # a checkpoint: the state travels to the coupler
                        link.reply(msg, "save", {"tag": tag, "state": adapter.export_state()})
                    else:
                        adapter.save_state(tag)
                        link.reply(msg, "save", {"tag": tag})
                elif kind == "restore":
                    _need(adapter, role)
                    tag = body.get("tag", "window")
                    if "state" in body:
                        adapter.import_state(body["state"])
                    else:
                        adapter.restore_state(tag)
                    link.reply(msg, "restore", {"tag": tag})
                elif kind == "finalize":
                    stats = adapter.finalize() if adapter is not None else {}
                    link.reply(msg, "bye", {"stats": stats or {}})
                    time.sleep(0.05)
                    return 0
                else:
                    link.reply(msg, "error",
                               error_body(ErrorCode.UNKNOWN_KIND, f"{role} does not handle {kind!r}", msg))
            except AdapterError as exc:
                log.error("%s: %s", role, exc)
                link.reply(msg, "error", error_body(exc.code, str(exc), msg))
            except PeerLost as exc:
                print(f"mpsfem {role}: the coupler was lost ({exc}); stopping", file=stream)
                return EXIT_LOST
            except Exception as exc:  # a bug or an unexpected solver failure: report it, keep serving
                sig = _interrupt_in_chain(exc)
                if sig is not None:  # a signal that surfaced inside compiled code (numba's SystemError): stop
                    raise KeyboardInterrupt(str(sig)) from exc
                log.exception("%s failed on %s", role, kind)
                link.reply(msg, "error",
                           error_body(ErrorCode.SOLVER_ERROR, f"{role}: {type(exc).__name__}: {exc}", msg))
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM/SIGHUP (coupler/runtime/signals.py): tell the coupler
        from coupler.runtime import signals

        signals.stopping()  # a second signal must not cut the goodbye short
        try:
            link.send("error", error_body(ErrorCode.INTERRUPTED, f"the {role} process was stopped ({exc or 'SIGINT'})"))
            time.sleep(0.1)
        except Exception:
            pass
        return 130
    finally:
        link.close()


def _interrupt_in_chain(exc):
    """The KeyboardInterrupt (Ctrl-C, or SIGTERM/SIGHUP turned into one) that caused ``exc``, if any."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _warm_up(role):
    """Compile the numerical kernels before the heartbeat clock starts (compiling holds the GIL)."""
    try:
        if role == "fluid":
            from adapters.mps import warm_up
        else:
            from adapters.beam import warm_up
        warm_up()
    except Exception as exc:  # never fatal: the run itself reports real problems
        log.warning("%s: warm-up failed: %s", role, exc)


def _need(adapter, role):
    if adapter is None:
        raise AdapterError(f"{role}: request before config", ErrorCode.NOT_CONFIGURED)

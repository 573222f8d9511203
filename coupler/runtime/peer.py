"""A participant as a process: ``mpsfem fluid|structure --connect ENDPOINT``.

The peer connects a :class:`coupler.wire.link.PeerLink` named after its role,
says hello, and then answers the coupler's requests one at a time
(docs/protocol.md, section 5):

* ``config {"config": {...}}`` -> builds the adapter named by ``config["adapter"]``
  from its part of the scene (sent by the coupler: no shared files needed) and
  answers ``config {"interface": ...}``. Only the adapter of ``--adapter NAME`` is built when
  one is given (``mpsfem run`` passes the scene's); without it any adapter but ``external``.
  A peer never starts a program named by a received config unless started with
  ``--adapter external``: any other config is answered with ``error`` code "bad_config" and one
  line on stderr;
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

With the run's token from the environment (``MPSFEM_RUN_TOKEN``, set by ``mpsfem run``) the
hello proves the token without sending it, and a welcome that does not prove it back (a program
that bound the coupler's port first) is one line and exit status 2: nothing it sends is used.
The welcome is awaited ``start_timeout`` seconds (``--start-timeout``, default 60 s as
``coupling.start_timeout``; then one line and exit status 4). A state received in ``restore`` is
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


#: How long a peer waits for the coupler's welcome unless told (coupling.start_timeout's default).
START_TIMEOUT = 60.0


def serve(endpoint: str, role: str, *, timeout: float = 5.0, curve=None, stream=sys.stderr,
          adapter_name: str | None = None, start_timeout: float = START_TIMEOUT) -> int:
    """Serve the coupler at ``endpoint`` as ``role``; the exit status. ``adapter_name``: the only
    adapter a config may name (None: any but "external"); ``start_timeout``: seconds to wait for
    the welcome."""
    from coupler.wire.protocol import error_body
    from coupler.wire.errors import PeerLost, TransportTimeout
    from coupler.wire.link import PeerLink

    from coupler.runtime import kernels

    # hello first, compile after: a first run's compile (minutes on a busy machine) must not
    # count against the coupler's start_timeout; the hello says so, the coupler waits and shows it
    compiling = not kernels.compiled(kernels.PACKAGES[role])
    link = PeerLink(endpoint, role, hub_timeout=timeout, curve=curve)
    hello = {"role": role, "program": "mpsfem", "compiling": compiling}
    served = _Served(role, link, stream, adapter_name, error_body)
    try:
        refused = _hello(link, role, endpoint, hello, start_timeout, stream)
        if refused is not None:
            return refused
        if compiling and not _compile(role, link, stream):
            print(f"mpsfem {role}: the coupler was lost while the kernels compiled ({link.lost}); stopping",
                  file=stream)
            return EXIT_LOST
        _warm_up(role)  # loads what the child compiled (about a second)
        while True:
            try:
                msg = link.recv(timeout=1.0)
            except TransportTimeout:
                continue
            except PeerLost as exc:
                print(f"mpsfem {role}: the coupler was lost ({exc}); stopping", file=stream)
                return EXIT_LOST
            if msg.kind == "error":
                log.warning("%s: error from the coupler: %s", role, msg.body.get("reason"))
                continue
            try:
                code = _HANDLERS.get(msg.kind, _on_unknown)(served, msg)
                if code is not None:
                    return code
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
                log.exception("%s failed on %s", role, msg.kind)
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


def _hello(link, role: str, endpoint: str, hello: dict, start_timeout: float, stream):
    """Say hello and wait for the welcome; None when welcomed, else the exit status (with its one line)."""
    from coupler.wire.endpoint import TOKEN_ENV
    from coupler.wire.errors import HandshakeError, HubNotProven, PeerLost, RemoteError, TransportTimeout

    try:  # with a token: HMAC(token, nonce) instead of the token, and the welcome must prove it
        link.hello(hello, timeout=start_timeout, token=os.environ.get(TOKEN_ENV) or None)
    except TransportTimeout:
        print(f"mpsfem {role}: no welcome from the coupler at {endpoint} within {start_timeout:g} s "
              "(--start-timeout); stopping", file=stream)
        return EXIT_LOST
    except HubNotProven as exc:
        print(f"mpsfem {role}: {exc}; stopping without using anything it sent", file=stream)
        return EXIT_REFUSED
    except PeerLost as exc:
        print(f"mpsfem {role}: {exc}", file=stream)
        return EXIT_LOST
    except HandshakeError as exc:
        print(f"mpsfem {role}: {exc} (check --curve-secret and --curve-server)", file=stream)
        return EXIT_REFUSED
    except RemoteError as exc:
        print(f"mpsfem {role}: the coupler refused this peer: {exc.code}: {exc.reason}", file=stream)
        return EXIT_REFUSED
    return None


class _Served:
    """What the request handlers share: the peer's role, its link, its stream, the one adapter it may
    build (None: any but "external"), the adapter once a config built it, and the wire's error_body
    (imported by :func:`serve`, which keeps the wire off this module's import)."""

    def __init__(self, role, link, stream, adapter_name, error_body):
        self.role, self.link, self.stream = role, link, stream
        self.adapter_name, self.error_body = adapter_name, error_body
        self.adapter = None


def _on_config(s: _Served, msg):
    """Build the adapter the config names (if this peer may) and answer with its interface."""
    cfg = msg.body.get("config", {})
    name = cfg.get("adapter", "mps" if s.role == "fluid" else "beam")
    refused = _adapter_refusal(s.role, name, s.adapter_name)
    if refused:  # never build (or start) what this peer was not started for
        print(f"mpsfem {s.role}: {refused}", file=s.stream)
        s.link.reply(msg, "error", s.error_body(ErrorCode.BAD_CONFIG, refused, msg))
        return None
    s.adapter = create(s.role, name)
    desc = s.adapter.initialize(cfg)
    s.link.reply(msg, "config", {"interface": desc})
    return None


def _on_advance(s: _Served, msg):
    """One window: the adapter's advance and its output in one result."""
    _need(s.adapter, s.role)
    t0 = time.perf_counter()
    data = s.adapter.advance(msg.window, msg.time, float(msg.body["dt"]), msg.body.get("data", {}))
    out = s.adapter.output()
    out.setdefault("stats", {}).setdefault("wall", time.perf_counter() - t0)
    s.link.reply(msg, "result", {"data": merge_result(data, out)})
    return None


def _on_save(s: _Served, msg):
    """Keep the state under a tag, or (export) send it to the coupler as a checkpoint."""
    _need(s.adapter, s.role)
    tag = msg.body.get("tag", "window")
    if msg.body.get("export"):  # a checkpoint: the state travels to the coupler
        s.link.reply(msg, "save", {"tag": tag, "state": s.adapter.export_state()})
    else:
        s.adapter.save_state(tag)
        s.link.reply(msg, "save", {"tag": tag})
    return None


def _on_restore(s: _Served, msg):
    """Go back to a tagged state, or load one the coupler sent (a restart)."""
    _need(s.adapter, s.role)
    tag = msg.body.get("tag", "window")
    if "state" in msg.body:
        s.adapter.import_state(msg.body["state"])
    else:
        s.adapter.restore_state(tag)
    s.link.reply(msg, "restore", {"tag": tag})
    return None


def _on_finalize(s: _Served, msg):
    """Say goodbye with the adapter's final stats; the peer then exits 0."""
    stats = s.adapter.finalize() if s.adapter is not None else {}
    s.link.reply(msg, "bye", {"stats": stats or {}})
    time.sleep(0.05)
    return 0


def _on_unknown(s: _Served, msg):
    s.link.reply(msg, "error", s.error_body(ErrorCode.UNKNOWN_KIND, f"{s.role} does not handle {msg.kind!r}", msg))
    return None


#: request kind -> handler(served, msg): None to keep serving, or the peer's exit status
_HANDLERS = {"config": _on_config, "advance": _on_advance, "save": _on_save, "restore": _on_restore,
             "finalize": _on_finalize}


def _interrupt_in_chain(exc):
    """The KeyboardInterrupt (Ctrl-C, or SIGTERM/SIGHUP turned into one) that caused ``exc``, if any."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _compile(role, link, stream) -> bool:
    """A first run: compile the kernels in a child process while this one's transport thread keeps
    answering heartbeats (compiling in this process would hold the GIL for seconds at a time).
    False when the coupler was lost meanwhile."""
    from coupler.runtime import kernels

    print(f"mpsfem {role}: first run on this machine: compiling the numba kernels into numba's cache "
          "(once; about a minute, longer on a busy machine; `mpsfem cache build` does it ahead)", file=stream)
    t0 = time.perf_counter()
    rc = kernels.compile_in_child(role, alive=lambda: link.lost is None)
    if link.lost is not None:
        return False
    if rc != 0:  # never fatal: the kernels then compile on first use, and the run reports real problems
        log.warning("%s: compiling the kernels in a child process failed (exit status %s)", role, rc)
    else:
        log.info("%s: kernels compiled in %.1f s", role, time.perf_counter() - t0)
    return True


def _warm_up(role):
    """Load (or compile) every kernel of a step before the first request."""
    from coupler.runtime import kernels

    try:
        kernels.warm_up(role)
    except Exception as exc:  # never fatal: the run itself reports real problems
        log.warning("%s: warm-up failed: %s", role, exc)


def _adapter_refusal(role, name, allowed):
    """Why a config naming adapter ``name`` is refused by a peer started for ``allowed`` (None:
    any adapter but "external", which starts a program named by the config); "" if accepted."""
    if allowed is not None and name != allowed:
        return (f"refused the coupler's config: it names adapter {str(name)[:40]!r}, this peer was "
                f"started for {allowed!r} (--adapter)")
    if allowed is None and name == "external":
        return ("refused the coupler's config: adapter 'external' would start a program the config "
                "names; start this peer with --adapter external to allow that")
    return ""


def _need(adapter, role):
    if adapter is None:
        raise AdapterError(f"{role}: request before config", ErrorCode.NOT_CONFIGURED)

"""The ``mpsfem`` commands that run a scene: ``run`` (one process, or the coupler and both peers as
three), ``run --restart``, ``coupler`` and the peers ``fluid`` / ``structure``, with their CURVE and
``--bind`` checks."""
from __future__ import annotations

import os
from pathlib import Path
import sys

from coupler.io.output import check_out_folder
from mpsfem.cli_base import UsageError, _outcome, _where, _write_status
from mpsfem.scene import SceneError, load, restart_scene


def _run_coupled(sc, out: Path, quiet: bool, args=None):
    """A scene with a [fluid] and [[structures]]: three processes, or one with --single-process."""
    from coupler.runs import coupled as coupled_run

    if args is None or getattr(args, "single_process", False):
        return coupled_run.run_coupled(sc, out, quiet=quiet)
    return coupled_run.launch(args.scene, args.overrides, sc, out, quiet=quiet)


def _restart(args) -> int:
    """mpsfem run --restart DIR: the same processes as the first run, from the newest checkpoint;
    --set (or a scene given beside it) may change the keys a restart allows (restart_scene)."""
    from coupler.runs import coupled as coupled_run

    out = Path(args.restart)
    if args.out and Path(args.out) != out:
        raise UsageError(f"--out {args.out}: a restart writes into the folder it continues (--restart {out})")
    sc, path, changes = restart_scene(out, args.overrides, args.scene)
    if changes and not args.quiet:
        print(f"mpsfem: the restart changes {', '.join(changes)}", file=sys.stderr)
    check_out_folder(out)
    if sc.coupling is None:
        from coupler.runs.fluid import run_fluid

        res = run_fluid(sc, out, quiet=args.quiet, restart=path)
    elif args.single_process:
        res = coupled_run.run_coupled(sc, out, quiet=args.quiet, restart=path)
    else:
        res = coupled_run.launch(None, changes, sc, out, quiet=args.quiet, restart=True)
    return _outcome(res, args.quiet, f"mpsfem: run {res.status}: {res.message}; {_where(out)}",
                    f"mpsfem: completed to t = {res.time:.4g} s (restarted from {path.name}); results in "
                    f"{out}/results.h5")


def _coupler(args) -> int:
    from coupler.runs import coupled as coupled_run

    restart = None
    if args.restart:
        sc, restart, _ = restart_scene(args.restart, args.overrides, args.scene)
        args.out = args.out or args.restart
    elif not args.scene:
        raise SceneError("", "give a scene (or --restart DIR)")
    else:
        sc = load(args.scene, args.overrides)
    if sc.coupling is None:
        raise SceneError("", f"scene {sc.scene.name!r} is not coupled (it needs a [fluid] and [[structures]])")
    out = Path(args.out) if args.out else Path("runs") / sc.scene.name
    curve = _coupler_curve(args)
    if curve is None and sc.coupling.curve_keys:
        curve = coupled_run.curve_server(sc.coupling.curve_keys)
    _check_bind(args.bind, curve is not None, args.insecure)
    from coupler.wire.endpoint import TOKEN_ENV

    check_out_folder(out)
    import zmq

    from coupler.wire import errors as wire_errors

    bind_error = getattr(wire_errors, "BindError", ())  # the hub's own error for a failed bind, where it has one
    try:
        res = coupled_run.run_coupler(sc, out, args.bind, quiet=args.quiet, curve=curve, restart=restart,
                                      token=os.environ.get(TOKEN_ENV) or None)
    except bind_error as exc:
        raise UsageError(f"--bind: {exc}") from None
    except zmq.ZMQError as exc:  # the hub's bind (pyzmq names the address): one line naming --bind
        if "addr=" not in str(exc):
            raise
        raise UsageError(f"--bind: cannot bind {args.bind}: {str(exc).split(' (addr=')[0]}") from None
    _write_status(args, res.status, res.message)
    return _outcome(res, args.quiet, f"mpsfem coupler: run {res.status}: {res.message}",
                    f"mpsfem coupler: completed {res.steps} fluid steps to t = {res.time:.4g} s in "
                    f"{res.wall_time:.1f} s; results in {out}/results.h5")


def _coupler_curve(args):
    """The coupler's CurveServer from --curve-secret/--curve-authorized (both or neither)."""
    from coupler.wire.keys import CurveServer, load_authorized_roles

    given = _curve_files(args, "--curve-authorized", "the folder of the peers' *.key files", "the coupler's",
                         load_authorized_roles)
    if given is None:
        return None
    public, secret, (keys, roles) = given
    return CurveServer(public, secret, keys, roles)


def _curve_files(args, flag: str, what: str, whose: str, load):
    """(public, secret, ``load(FILE)``) of --curve-secret and ``flag`` FILE, given both or neither (None)."""
    other = getattr(args, flag[2:].replace("-", "_"))
    if not args.curve_secret and not other:
        return None
    if not args.curve_secret:
        raise UsageError(f"{flag} needs --curve-secret ({whose} *.key_secret file)")
    if not other:
        raise UsageError(f"--curve-secret needs {flag} ({what})")
    public, secret = _secret_pair(args.curve_secret)
    try:
        return public, secret, load(other)
    except (OSError, ValueError) as exc:
        raise UsageError(f"{flag}: {_reason(exc)}") from None


def _secret_pair(path):
    """(public, secret) of a *.key_secret file given with --curve-secret."""
    from coupler.wire.keys import load_keypair

    try:
        public, secret = load_keypair(path)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--curve-secret: {_reason(exc)}") from None
    if secret is None:
        raise UsageError(f"--curve-secret: {path} has no secret-key line (a public .key file, not a .key_secret?)")
    return public, secret


def _reason(exc) -> str:
    if isinstance(exc, OSError):
        return f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc)
    return str(exc)


def _check_bind(bind: str, curve: bool, insecure: bool) -> None:
    """A tcp bind beyond loopback without CURVE needs --insecure, and then warns loudly; an IPv6
    address is refused in one line (before: a ZMQError traceback from the hub's bind)."""
    import ipaddress

    if bind.startswith("tcp://["):  # zmq's IPv6 form; the hub and the peers' sockets are IPv4 only
        raise UsageError(f"--bind {bind}: IPv6 addresses are not supported by the coupler's sockets; use an IPv4 "
                         "address (tcp://127.0.0.1:PORT on this machine)")
    if curve or bind.startswith(("ipc://", "inproc://")):  # this machine only (ipc: the file's permissions)
        return
    # tipc://, ws:// and every other transport reach beyond this machine as tcp does: the same rule
    host = bind[len("tcp://"):].rsplit(":", 1)[0].strip("[]") if bind.startswith("tcp://") else ""
    try:
        loopback = host == "localhost" or (bool(host) and ipaddress.ip_address(host).is_loopback)
    except ValueError:  # "*", an interface name or a host name: not provably loopback
        loopback = False
    if loopback:
        return
    if not insecure:
        raise UsageError(f"--bind {bind}: a non-loopback address without CURVE would accept anyone on the "
                         "network, unencrypted; give --curve-secret and --curve-authorized (see mpsfem keygen), "
                         "or --insecure to accept the risk")
    print(f"mpsfem coupler: WARNING: --bind {bind} without CURVE (--insecure): traffic is unencrypted and "
          "anyone who can reach this port can join or read the run", file=sys.stderr)


def _peer(args) -> int:
    from coupler.runtime.peer import serve

    from coupler.wire.keys import CurveClient, load_keypair

    given = _curve_files(args, "--curve-server", "the coupler's public *.key file", "this peer's",
                         lambda path: load_keypair(path)[0])
    curve = None if given is None else CurveClient(*given)
    from coupler.runtime.signals import handled

    with handled(raise_now=True):  # SIGTERM/SIGHUP stop the peer like Ctrl-C
        return serve(args.connect, args.command, timeout=args.timeout, curve=curve, adapter_name=args.adapter,
                     start_timeout=args.start_timeout)


def _run(args) -> int:
    if args.restart:
        return _restart(args)
    if not args.scene:
        raise SceneError("", "give a scene (or --restart DIR)")
    sc = load(args.scene, args.overrides)
    out = Path(args.out) if args.out else Path("runs") / sc.scene.name
    has_fluid, has_structures = sc.fluid is not None, bool(sc.structures)
    if has_fluid and has_structures:
        runner = _run_coupled
    elif has_structures:
        from coupler.runs.structure import run_structure as runner
    else:
        from coupler.runs.fluid import run_fluid as runner

    check_out_folder(out)
    if not args.quiet:
        print(f"mpsfem: running {sc.scene.name} -> {out}/results.h5", file=sys.stderr)
        if has_fluid:
            from coupler.runtime import kernels

            if not kernels.compiled():
                print("mpsfem: first run: compiling the numba kernels into numba's cache before the first "
                      "step (once; later runs load them)", file=sys.stderr)
    res = runner(sc, out, quiet=args.quiet) if runner is not _run_coupled else runner(sc, out, args.quiet, args)
    if res.status == "diverged":
        failed = f"mpsfem: run diverged: {res.message}; the frames written so far are kept in {out}/results.h5"
    elif res.status == "interrupted":
        failed = f"mpsfem: {res.message}; {_where(out)}"
    else:
        failed = f"mpsfem: run {res.status}: {res.message}; {_where(out)}"
    xdmf = "".join(f" and {out}/{n}" for n in ("results.xdmf", "structure.xdmf") if (out / n).exists())
    return _outcome(res, args.quiet, failed, f"mpsfem: completed {res.steps} steps to t = {res.time:.4g} s in "
                                             f"{res.wall_time:.1f} s; results in {out}/results.h5{xdmf}")

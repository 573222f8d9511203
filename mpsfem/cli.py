"""The ``mpsfem`` command line.

    mpsfem run SCENE [--out DIR] [--set KEY=VALUE ...] [--quiet]
    mpsfem run --restart DIR [--set KEY=VALUE ...]    (only t_end, output and checkpoint keys may change)
    mpsfem scenes
    mpsfem validate SCENE [--set KEY=VALUE ...]
    mpsfem verify [CASE ...] [--json]
    mpsfem coupler SCENE --bind ENDPOINT [--out DIR] [--set KEY=VALUE ...]
    mpsfem fluid --connect ENDPOINT        mpsfem structure --connect ENDPOINT
    mpsfem keygen DIR NAME
    mpsfem cache [show|build|clear]
    mpsfem plot DIR [--times t1,t2,...] [--no-animation] [--format png|pdf|svg] [--dpi N] [--magnify M]
    mpsfem export DIR [--vtk] [--csv] [--out DIR]
    mpsfem study SCENE --vary KEY=v1,v2,... [--vary ...] [--set KEY=VALUE ...] [--reference finest|data]
                 [--jobs N] [--out DIR]

A scene with a [fluid] and [[structures]] runs coupled: ``mpsfem run`` starts the
coupler, the fluid and the structure as three processes (``--single-process``
runs the same schedule in one process, without sockets); see docs/coupling.md.

A scene error is one line on stderr and exit code 2, never a traceback.
A diverged run exits with code 3, an interrupted one with 130, a failed one (a write error, an
unexpected exception: the reason is in results.h5 and run.log) with 1. An output folder that
cannot be written, or whose results.h5 is open elsewhere, is one line naming --out and exit 2.
Output cut short by its reader (``mpsfem validate X | head -1``) ends quietly with 141 (128 + SIGPIPE,
as a shell reports a program stopped by SIGPIPE), without a BrokenPipeError traceback.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys

from coupler.io.output import OutputError, check_out_folder
from mpsfem.scene import SceneError, builtin_scenes, load, parse_toml, read_scene_text, restart_scene

EXIT_SCENE = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130
EXIT_FAILED = 1
EXIT_PIPE = 141  # stdout's reader went away (128 + SIGPIPE)


def _where(out: Path) -> str:
    """Where the results are, said only when the file exists."""
    h5 = Path(out) / "results.h5"
    return f"results so far are in {h5}" if h5.is_file() else f"no results were written to {out}"


def _exit_code(status: str) -> int:
    return {"completed": 0, "diverged": EXIT_DIVERGED, "interrupted": EXIT_INTERRUPTED}.get(status, EXIT_FAILED)


def _outcome(res, quiet: bool, failed: str, completed: str) -> int:
    """The exit code of a run's status, and its one line on stderr: ``failed`` when it did not
    complete, else ``completed`` (unless --quiet)."""
    if res.status != "completed":
        print(failed, file=sys.stderr)
        return _exit_code(res.status)
    if not quiet:
        print(completed, file=sys.stderr)
    return 0


class UsageError(ValueError):
    """A bad flag or flag combination (e.g. CURVE settings): one line naming the flag, exit 2."""


def _parser() -> argparse.ArgumentParser:
    from coupler import __version__

    ap = argparse.ArgumentParser(prog="mpsfem", description="MPS-FEM fluid-structure interaction with free surfaces")
    ap.add_argument("--version", action="version", version=f"mpsfem {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scene (a TOML file or a built-in scene name)")
    r.add_argument("scene", nargs="?", help="scene file or built-in name (with --restart: may differ from the run's "
                   "scene only where --set may)")
    r.add_argument("--restart", metavar="DIR", help="continue the run in DIR from its newest checkpoint (--set may "
                   "change scene.t_end, scene.output_interval, output.* and the checkpoint settings only)")
    r.add_argument("--out", help="output folder (default runs/<scene name>)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key by its dotted path (repeatable)")
    r.add_argument("--quiet", action="store_true", help="no progress display")
    r.add_argument("--single-process", action="store_true",
                   help="coupled scenes: run coupler, fluid and structure in this process (no sockets)")
    c = sub.add_parser("coupler", help="the coupler process of a coupled run (binds, waits for fluid and structure)")
    c.add_argument("scene", nargs="?")
    c.add_argument("--restart", metavar="DIR", help="continue the run in DIR from its newest checkpoint")
    c.add_argument("--bind", required=True, help="endpoint, e.g. tcp://0.0.0.0:5555 or ipc:///tmp/mpsfem.ipc")
    c.add_argument("--out", help="output folder (default runs/<scene name>)")
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    c.add_argument("--quiet", action="store_true")
    c.add_argument("--curve-secret", help="CURVE: the coupler's *.key_secret file (tcp across machines)")
    c.add_argument("--curve-authorized", help="CURVE: folder of the peers' authorised *.key files "
                   "(NAME.key or NAME.*.key admits its key as the peer NAME only)")
    c.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback --bind without CURVE (unencrypted, unauthenticated)")
    c.add_argument("--status-file", help=argparse.SUPPRESS)  # mpsfem run: the coupler's last word, as JSON
    for role in ("fluid", "structure"):
        pr = sub.add_parser(role, help=f"the {role} process of a coupled run (gets its scene from the coupler)")
        pr.add_argument("--connect", required=True, help="the coupler's endpoint, e.g. tcp://HOST:5555")
        pr.add_argument("--timeout", type=float, default=5.0, help="seconds of coupler silence before giving up")
        pr.add_argument("--curve-secret", help="CURVE: this peer's *.key_secret file")
        pr.add_argument("--curve-server", help="CURVE: the coupler's public *.key file")
        pr.add_argument("--adapter", metavar="NAME",
                        help="build only this adapter (a config naming another is refused); without it any "
                             "but \"external\", which runs a program the coupler's config names: give "
                             "--adapter external to allow that (mpsfem run passes the scene's adapter)")
        pr.add_argument("--start-timeout", type=float, default=60.0, metavar="S",
                        help="seconds to wait for the coupler's welcome (default 60, as coupling.start_timeout)")
    kg = sub.add_parser("keygen", help="write a CURVE key pair NAME.key / NAME.key_secret into DIR")
    kg.add_argument("dir")
    kg.add_argument("name")
    sub.add_parser("scenes", help="list the built-in scenes")
    ca = sub.add_parser("cache", help="numba's kernel cache: show it, build it ahead of a run, or clear it")
    ca.add_argument("action", nargs="?", choices=("show", "build", "clear"), default="show")
    v = sub.add_parser("validate", help="check a scene without running it")
    v.add_argument("scene")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    f = sub.add_parser("verify", help="run the validation cases and print reference against computed")
    f.add_argument("cases", nargs="*", help="case names (default: all); see --list")
    f.add_argument("--json", action="store_true", help="print JSON instead of a table")
    f.add_argument("--list", action="store_true", help="list the case names")
    pl = sub.add_parser("plot", help="figures (PNG, PDF or SVG, and a GIF) of a run into DIR/plots/ (needs .[plot])")
    pl.add_argument("dir", help="output folder of a run (holding results.h5); may still be running")
    pl.add_argument("--times", help="comma-separated times of the particle snapshots [s]")
    pl.add_argument("--no-animation", action="store_true", help="skip animation.gif")
    pl.add_argument("--format", default="png", help="png (default), pdf or svg: every figure but the GIF")
    pl.add_argument("--dpi", type=float, default=150, help="resolution of PNGs and of the GIF's frames (default 150)")
    pl.add_argument("--magnify", type=float, default=1.0,
                    help="draw structure deflections this many times their size (default 1)")
    ex = sub.add_parser("export", help="a run's results as VTK (.vtp + .pvd) and CSV files into DIR/export/")
    ex.add_argument("dir", help="output folder of a run (holding results.h5); may still be running")
    ex.add_argument("--vtk", action="store_true", help="particles and structures as VTP per frame + .pvd time index")
    ex.add_argument("--csv", action="store_true", help="probes, tip histories and coupling windows as CSV")
    ex.add_argument("--out", help="folder to write into (default DIR/export)")
    st = sub.add_parser("study", help="sweep scene keys, measure wall time and accuracy of each run")
    st.add_argument("scene")
    st.add_argument("--vary", action="append", default=[], metavar="KEY=v1,v2,...",
                    help="a key and its values (repeatable: the cartesian product is run)")
    st.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key in every run (repeatable)")
    st.add_argument("--reference", choices=("finest", "data"),
                    help="errors against the finest run or the scene's reference data "
                         "(default: data where there is some)")
    st.add_argument("--jobs", type=int, default=1, help="runs at a time (default 1)")
    st.add_argument("--out", help="study folder (default studies/<scene name>)")
    st.add_argument("--metric", help="the measured figure to use as the error (default: per kind of scene)")
    st.add_argument("--timeout", type=float, help="seconds after which a run is stopped (status timeout)")
    st.add_argument("--reuse", action="store_true",
                    help="keep runs already completed in DIR/run_XX with the same scene (measure again only)")
    return ap


def main(argv=None) -> int:
    try:
        rc = _main(argv)
        sys.stdout.flush()  # a reader that went away is seen here, not in the interpreter's last flush
    except BrokenPipeError:
        return _reader_gone()
    from coupler.io import output

    # as a program (not a call): an HDF5 file that broke on a failed write would crash at exit
    if output.BROKEN and argv is None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def _reader_gone() -> int:
    """stdout's (or stderr's) reader closed the pipe (``| head -1``): point both at /dev/null so that
    no later write or the interpreter's final flush raises again, and end with EXIT_PIPE."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        for stream in (sys.stdout, sys.stderr):
            os.dup2(devnull, stream.fileno())
    except (OSError, ValueError, AttributeError):  # streams without a descriptor (a test's capture)
        pass
    return EXIT_PIPE


def _main(argv=None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "coupler":
            return _coupler(args)
        if args.command in ("fluid", "structure"):
            return _peer(args)
        if args.command == "keygen":
            from coupler.wire.keys import generate_keypair

            pub, sec = generate_keypair(args.dir, args.name)
            print(f"wrote {pub} and {sec}")
            return 0
        if args.command == "scenes":
            return _scenes()
        if args.command == "cache":
            return _cache(args)
        if args.command == "validate":
            return _validate(args)
        if args.command == "verify":
            return _verify(args)
        if args.command == "plot":
            return _plot(args)
        if args.command == "study":
            return _study(args)
        if args.command == "export":
            return _export(args)
    except SceneError as exc:
        print(f"mpsfem: scene error: {exc}", file=sys.stderr)
        _write_status(args, "failed", f"scene error: {exc}")
        return EXIT_SCENE
    except OutputError as exc:
        print(f"mpsfem: {exc}", file=sys.stderr)
        _write_status(args, "failed", str(exc))
        return EXIT_SCENE
    except UsageError as exc:
        print(f"mpsfem {args.command}: {exc}", file=sys.stderr)
        _write_status(args, "failed", f"mpsfem {args.command}: {exc}")
        return EXIT_SCENE
    except KeyboardInterrupt as exc:
        how = getattr(exc, "signame", "SIGINT")
        print(f"mpsfem: interrupted by {how}", file=sys.stderr)
        _write_status(args, "interrupted", f"interrupted by {how} before the run started")
        return EXIT_INTERRUPTED
    return 1


def _write_status(args, status: str, message: str) -> None:
    """``mpsfem coupler --status-file F``: the coupler's final status and reason as JSON, which the
    launcher of ``mpsfem run`` shows on its last line when no results.h5 says it (best effort)."""
    path = getattr(args, "status_file", None)
    if not path:
        return
    try:
        Path(path).write_text(json.dumps({"status": status, "message": message}))
    except OSError:
        pass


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


def _cache(args) -> int:
    """mpsfem cache [show|build|clear]: what numba has compiled, compile it now, or delete it."""
    from coupler.runtime import kernels

    if args.action == "build":
        try:
            took = kernels.build()
        except RuntimeError as exc:
            print(f"mpsfem cache: {exc}", file=sys.stderr)
            return EXIT_FAILED
        print("built: " + ", ".join(f"{role} kernels in {s:.1f} s" for role, s in took))
    elif args.action == "clear":
        print(f"removed {kernels.clear()} cached kernel files")
    for line in kernels.summary():
        print(line)
    return 0


def _scenes() -> int:
    for name, path in builtin_scenes().items():
        text, src = read_scene_text(str(path))
        raw = parse_toml(text, src)
        desc = raw.get("scene", {}).get("description", "")
        print(f"{name:18s} {desc}")
    return 0


def _validate(args) -> int:
    sc = load(args.scene, args.overrides)
    info = sc.scene
    if sc.fluid is None:
        from coupler.runs.structure import structure_summary

        summary = structure_summary(sc)
        mode = "static" if sc.structure.static else f"dynamic, dt {sc.structure.dt} s"
        print(f"{info.name}: valid; structure only ({mode}), t_end {info.t_end} s")
        print(summary)
        return 0
    from coupler.runs.fluid import build_particles

    fl = sc.fluid
    pos, _, kind, _ = build_particles(sc)
    n_fluid = int((kind == 0).sum())
    print(f"{info.name}: valid; {len(pos)} particles ({n_fluid} fluid), "
          f"t_end {info.t_end} s, spacing {fl.spacing} m")
    from mpsfem.scene_checks import MEMORY_FRACTION, available_memory, memory_estimate

    from fluid_mps.geometry import lattice_interior

    thi = sc.tank.interior[1]
    _, snapped = lattice_interior(sc.tank.interior, fl.spacing, sc.tank.open_top)
    moved = [f"{'xyz'[d]} {thi[d]:g} -> {snapped[d]:.12g} m" for d in range(info.dim) if snapped[d] != thi[d]]
    if moved:
        print(f"  tank: sides not whole multiples of the spacing stand on the nearest lattice plane "
              f"({', '.join(moved)}; tank.interior's lower corner fixes the lattice)")
    need, have = memory_estimate(info.dim, len(pos), n_fluid), available_memory()
    print(f"  memory: about {need / 1e6:.0f} MB estimated for {info.dim}D ({have / 1e9:.3g} GB available; "
          f"scenes above {MEMORY_FRACTION:.0%} of it are refused)")
    if sc.structures and info.dim == 3:
        from adapters.plate import build_plate

        for i, st in enumerate(sc.structures):
            plate = build_plate(st, i)
            print(f"  structure {st.name}: plate {st.length:g} m x {st.width:g} m, h {st.thickness:g} m, "
                  f"{st.elements} x {st.elements_width} MITC4 elements, clamped {', '.join(st.clamped) or '-'}, "
                  f"f1 {plate.natural_frequencies(1)[0][0]:.4g} Hz, {len(st.loads)} load(s)")
    elif sc.structures:
        from coupler.runs.structure import structure_summary

        print(structure_summary(sc))
    if sc.coupling is not None:
        cp, ss, l0 = sc.coupling, sc.structure, fl.spacing
        parts = ", ".join(f"{st.name} {int(round(st.length / l0)) * int(round(st.thickness / l0))} "
                          f"({int(round(st.thickness / l0))} layers)" if getattr(st, "kind", "beam") == "beam" else
                          f"{st.name} about {round(st.length / l0) * round(st.width / l0) * round(st.thickness / l0)}"
                          f" ({int(round(st.thickness / l0))} layers)" for st in sc.structures)
        print(f"  coupled: {cp.scheme}, k {cp.k}, fluid dt {fl.dt:g} s, structure dt "
              f"{ss.dt:g} s, fluid {fl.adapter}, structure {ss.adapter}; "
              f"structure particles: {parts}")
    return 0


def _verify(args) -> int:
    from mpsfem import verify

    if args.list:
        for name, (_, doc) in verify.CASES.items():
            print(f"{name:22s} {doc}")
        return 0
    unknown = [c for c in args.cases if c not in verify.CASES]
    if unknown:
        print(f"mpsfem: unknown verification case(s) {', '.join(unknown)} (known: {', '.join(verify.CASES)})",
              file=sys.stderr)
        return EXIT_SCENE
    rows = verify.run_cases(args.cases or list(verify.CASES))
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(verify.table(rows))
    return 0 if all(r["pass"] for r in rows) else 1


def _plot(args) -> int:
    from mpsfem.plots import have_matplotlib, parse_times, plot_run
    from mpsfem.results import ResultsError

    if not have_matplotlib():
        print("mpsfem plot: matplotlib is not installed (pip install 'mpsfem[plot]' or pip install matplotlib)",
              file=sys.stderr)
        return EXIT_SCENE
    try:
        files, notes = plot_run(args.dir, times=parse_times(args.times), animation=not args.no_animation,
                                fmt=args.format, dpi=args.dpi, magnify=args.magnify)
    except ResultsError as exc:  # PlotError too
        print(f"mpsfem plot: {exc}", file=sys.stderr)
        return EXIT_SCENE
    return _report_files("plot", files, notes)


def _export(args) -> int:
    from mpsfem.export import ExportError, export_run

    vtk, csv_ = (args.vtk, args.csv) if (args.vtk or args.csv) else (True, True)
    try:
        files, notes = export_run(args.dir, vtk=vtk, csv_=csv_, out=args.out)
    except ExportError as exc:
        print(f"mpsfem export: {exc}", file=sys.stderr)
        return EXIT_SCENE
    return _report_files("export", files, notes)


def _report_files(command: str, files, notes) -> int:
    """The notes of ``mpsfem plot|export`` on stderr, the files written one per line on stdout."""
    for n in notes:
        print(f"mpsfem {command}: {n}", file=sys.stderr)
    for p in files:
        print(p)
    return 0


def _study(args) -> int:
    import shlex

    from mpsfem.study import StudyError, parse_vary, run_study

    try:
        varies = [parse_vary(v) for v in args.vary]
        command = "mpsfem study " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["study"] else ""
        res = run_study(args.scene, varies, args.overrides, args.reference, args.jobs, args.out,
                        timeout=args.timeout, metric=args.metric, command=command, reuse=args.reuse)
    except StudyError as exc:
        print(f"mpsfem study: {exc}", file=sys.stderr)
        return EXIT_SCENE
    print(res["markdown"], end="")
    for n in res["notes"]:
        print(f"mpsfem study: {n}", file=sys.stderr)
    print("mpsfem study: wrote " + ", ".join(str(p) for p in res["files"]), file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

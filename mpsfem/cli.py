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
import os
import sys

from coupler.io.output import OutputError
from mpsfem import cli_run, cli_tools
# the exit codes are read as cli.EXIT_* by callers and tests (documented above)
from mpsfem.cli_base import (EXIT_DIVERGED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_PIPE, EXIT_SCENE,  # noqa: F401
                             UsageError, _write_status)
from mpsfem.scene import SceneError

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


def _keygen(args) -> int:
    """mpsfem keygen DIR NAME: a CURVE key pair (NAME.key and NAME.key_secret)."""
    from coupler.wire.keys import generate_keypair

    pub, sec = generate_keypair(args.dir, args.name)
    print(f"wrote {pub} and {sec}")
    return 0


#: command -> function(args) -> exit code (mpsfem/cli_run.py runs scenes, mpsfem/cli_tools.py the rest)
COMMANDS = {
    "run": cli_run._run, "coupler": cli_run._coupler, "fluid": cli_run._peer, "structure": cli_run._peer,
    "keygen": _keygen, "scenes": lambda args: cli_tools._scenes(), "cache": cli_tools._cache,
    "validate": cli_tools._validate, "verify": cli_tools._verify, "plot": cli_tools._plot,
    "study": cli_tools._study, "export": cli_tools._export,
}


def _main(argv=None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    args = _parser().parse_args(argv)
    try:
        command = COMMANDS.get(args.command)
        if command is not None:
            return command(args)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

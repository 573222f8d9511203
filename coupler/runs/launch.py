"""``mpsfem run`` of a coupled scene: the coupler and both peers as three OS processes.

:func:`launch` starts ``mpsfem coupler``, ``mpsfem fluid --connect`` and ``mpsfem structure
--connect`` (or the external program of ``fluid.command`` / ``structure.command``) on ipc or tcp
loopback, shows the coupler's progress and the peers' messages as one stream, and tears all of
them down on Ctrl-C or on the failure of any (the coupler first, so that it finalizes the peers
and writes its status; a launcher that dies takes them along by PR_SET_PDEATHSIG). The run's
result is read back from the coupler's results.h5.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

from adapters import registry
from adapters.base import AdapterError, SceneError
from adapters.spec import Scene
from coupler.runs.fluid import RunResult
from coupler.runtime import signals


def _mpsfem():
    exe = shutil.which("mpsfem")
    return [exe] if exe else [sys.executable, "-m", "coupler.app.cli"]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pump(name, stream, sink):
    for line in iter(stream.readline, ""):
        sink.write(f"[{name}] {line}" if not line.startswith("mpsfem") else line)
        sink.flush()
    stream.close()


def launch(scene: str, overrides, sc: Scene, out, quiet: bool = False, stream=sys.stderr,
           restart: bool = False) -> RunResult:
    """``mpsfem run`` of a coupled scene: three processes, one display, torn down together.

    ``scene`` and ``overrides`` are what the coupler process is started with (it reads the scene
    itself); ``sc`` is the same scene, typed (or its resolved table), for the launcher's settings."""
    from coupler.io.output import check_out_folder

    sc = Scene.coerce(sc)
    out = Path(out)
    t0 = time.perf_counter()
    cp = sc.coupling
    check_external_programs(sc)
    check_out_folder(out)
    tmp = tempfile.mkdtemp(prefix="mpsfem-")
    if cp.transport == "ipc":
        endpoint = f"ipc://{tmp}/coupler.ipc"
    else:
        endpoint = f"tcp://127.0.0.1:{_free_port()}"
    sets = [a for kv in overrides for a in ("--set", kv)]
    base = _mpsfem()
    head = ["coupler", "--restart", str(out)] if restart else ["coupler", scene]
    cmds = {"coupler": base + head + ["--bind", endpoint, "--out", str(out)] + sets
            + (["--quiet"] if quiet else [])}
    timeout = ["--timeout", str(cp.heartbeat_timeout)]
    for role in ("fluid", "structure"):
        part = _participant(sc, role)
        if part.adapter == "external":  # its keys and the run token come in the environment
            cmds[role] = list(part.command) + [endpoint]
        else:
            cmds[role] = base + [role, "--connect", endpoint] + timeout
            if cp.curve_keys:
                keys = Path(cp.curve_keys)
                cmds[role] += ["--curve-secret", str(keys / f"{role}.key_secret"),
                               "--curve-server", str(keys / "coupler.key")]
    procs = {}
    pumps = []
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    # a fresh per-run token: a hello without it is refused (nobody else can join as fluid or
    # structure, CURVE or not); external programs also get their CURVE key files here
    import secrets

    from coupler.wire.endpoint import TOKEN_ENV
    env[TOKEN_ENV] = secrets.token_hex(16)
    envs = {}
    for role in ("fluid", "structure"):
        envs[role] = dict(env)
        if cp.curve_keys and _participant(sc, role).adapter == "external":
            keys = Path(cp.curve_keys)
            envs[role].update(MPSFEM_CURVE_SECRET=str(keys / f"{role}.key_secret"),
                              MPSFEM_CURVE_SERVER=str(keys / "coupler.key"))
    status = None
    guard = signals.handled(raise_now=True)  # SIGTERM/SIGHUP like Ctrl-C: stop the three in order
    guard.__enter__()
    try:
        for name, cmd in cmds.items():
            pipe = None if name == "coupler" else subprocess.PIPE
            # own sessions: a Ctrl-C reaches this launcher only, which then stops the coupler
            # (which finalizes the peers) once, in order; a launcher that dies (even by SIGKILL)
            # takes them along: each gets SIGTERM from the kernel (PR_SET_PDEATHSIG)
            procs[name] = subprocess.Popen(cmd, stdout=pipe, stderr=subprocess.STDOUT if pipe else None,
                                           stdin=subprocess.DEVNULL, text=True, env=envs.get(name, env),
                                           start_new_session=True, preexec_fn=_die_with_parent())
        for name, pr in procs.items():  # the pumps start after the forks (preexec_fn and threads)
            if pr.stdout is not None:
                th = threading.Thread(target=_pump, args=(name, pr.stdout, stream), daemon=True)
                th.start()
                pumps.append(th)
        log_failed = {}
        deadline = None
        while True:
            rc = procs["coupler"].poll()
            if rc is not None:
                break
            for name in ("fluid", "structure"):
                r = procs[name].poll()
                if r not in (None, 0) and name not in log_failed:
                    log_failed[name] = r
                    stream.write(f"mpsfem: the {name} process exited with status {r}\n")
                    deadline = time.monotonic() + cp.heartbeat_timeout + 5.0
            if deadline is not None and time.monotonic() > deadline:
                procs["coupler"].terminate()
            time.sleep(0.1)
    except KeyboardInterrupt as exc:
        status = "interrupted"
        how = f" by {exc.signame}" if isinstance(exc, signals.Interrupted) else ""
        stream.write(f"mpsfem: interrupted{how}; stopping the coupler, fluid and structure\n")
        c = procs.get("coupler")
        if c is not None and c.poll() is None:  # the same signal, so that its status names it
            c.send_signal(getattr(signal, getattr(exc, "signame", "SIGINT"), signal.SIGINT))
        _stop_coupler_then_peers(procs, cp.heartbeat_timeout + 10.0)
    finally:
        _wait_all(procs, cp.heartbeat_timeout + 10.0)
        for th in pumps:
            th.join(timeout=2.0)
        shutil.rmtree(tmp, ignore_errors=True)
        guard.__exit__(None, None, None)
    return _result_from_file(out, status, time.perf_counter() - t0, {n: p.returncode for n, p in procs.items()})


def _participant(sc: Scene, role: str):
    """The section that names the participant of ``role``: ``[fluid]`` or ``[structure]``."""
    return sc.fluid if role == "fluid" else sc.structure


def check_external_programs(sc: Scene) -> None:
    """An ``external`` participant's program must exist before anything starts (SceneError
    naming ``<role>.command``; before, a FileNotFoundError came after the 16 s start-up)."""
    for role in ("fluid", "structure"):
        part = _participant(Scene.coerce(sc), role)
        if part.adapter == "external":
            prog = part.command[0]
            if shutil.which(prog) is None:
                raise SceneError(f"{role}.command",
                                 f"program {prog!r} not found (not on PATH, not an executable file)")
        elif part.adapter not in registry.BUILTIN[role]:
            # a third-party adapter (entry point) is imported now, so that a broken plug-in is
            # named in one line before any process starts
            try:
                registry.load(registry.adapters()[role][part.adapter])
            except AdapterError as exc:
                raise SceneError(f"{role}.adapter", str(exc)) from None


def _die_with_parent():
    """preexec_fn: the child gets SIGTERM when the launcher dies (Linux; elsewhere None)."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def child():
        prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the launcher died before prctl
            os._exit(1)
    return child


def _stop_coupler_then_peers(procs, grace, peer_grace=2.0):
    """After a stop signal: the coupler gets ``grace`` seconds to finalize the peers and write
    its status; once it is gone each peer gets ``peer_grace`` more, then SIGTERM. A peer whose
    finalize was lost in the interrupt (a request in flight) would otherwise wait until it
    declares the coupler lost (heartbeat_timeout) or its send times out."""
    c = procs.get("coupler")
    if c is not None:
        try:
            c.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            c.terminate()
    _wait_all({n: p for n, p in procs.items() if n != "coupler"}, peer_grace)


def _wait_all(procs, grace):
    end = time.monotonic() + grace
    for p in procs.values():
        try:
            p.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.terminate()
    for p in procs.values():
        try:
            p.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _result_from_file(out, status, wall, codes) -> RunResult:
    import h5py

    path = Path(out) / "results.h5"
    message, steps, t = "", 0, 0.0
    try:
        with h5py.File(path, "r") as f:
            st = str(f.attrs.get("status", "interrupted"))
            message = str(f.attrs.get("message", ""))
            steps = int(f.attrs.get("steps", 0))
            times = f.get("coupling/windows/t")
            t = float(times[-1]) if times is not None and len(times) else 0.0
    except OSError:
        st = "interrupted"
        message = f"the coupler wrote no results (exit statuses {codes})"
    if st == "running":
        st, message = "interrupted", f"the coupler stopped before the end (exit statuses {codes})"
    if status == "interrupted" and st == "completed":
        st = "interrupted"
    if st == "completed" and any(c not in (0, None) for c in codes.values()):
        st, message = "interrupted", f"a process failed (exit statuses {codes})"
    return RunResult(st, message, steps, t, wall, {})

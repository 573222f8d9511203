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
import secrets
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
    return [exe] if exe else [sys.executable, "-m", "mpsfem.cli"]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: seconds a process gets after SIGTERM before the launcher sends SIGKILL (a stopped process, or
#: one that ignores SIGTERM, would otherwise keep the launcher waiting for ever)
KILL_GRACE = 10.0


def _pump(name, stream, sink, last=None):
    """Copy a peer's output to ``sink`` line by line; ``last[name]`` keeps its last non-empty line
    (the reason a peer gives when it exits, shown again on the launcher's last line)."""
    for line in iter(stream.readline, ""):
        sink.write(f"[{name}] {line}" if not line.startswith("mpsfem") else line)
        sink.flush()
        if last is not None and line.strip():
            last[name] = line.strip()[:300]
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
    status_file = Path(tmp) / "coupler.status.json"  # the coupler's own last word (mpsfem/cli.py)
    cmds = _commands(sc, endpoint, _coupler_command(scene, overrides, out, quiet, restart, endpoint, status_file))
    procs = {}
    pumps = []
    env, envs = _environments(sc)
    status = None
    last_lines = {}
    log_failed = {}
    stopped = {}
    guard = signals.handled(raise_now=True)  # SIGTERM/SIGHUP like Ctrl-C: stop the three in order
    catcher = guard.__enter__()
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
                th = threading.Thread(target=_pump, args=(name, pr.stdout, stream, last_lines), daemon=True)
                th.start()
                pumps.append(th)
        rc = _watch(procs, catcher, cp.heartbeat_timeout, stream, log_failed, stopped)
        if rc != 0:  # the coupler failed (e.g. it could not bind): nobody is left to finalize the peers
            _wait_all({n: p for n, p in procs.items() if n != "coupler"}, PEER_GRACE)
    except KeyboardInterrupt as exc:
        signals.stopping()  # a second Ctrl-C must not cut the orderly stop short
        status = "interrupted"
        how = f" by {exc.signame}" if isinstance(exc, signals.Interrupted) else ""
        stream.write(f"mpsfem: interrupted{how}; stopping the coupler, fluid and structure\n")
        c = procs.get("coupler")
        if c is not None and c.poll() is None:  # the same signal, so that its status names it
            c.send_signal(getattr(signal, getattr(exc, "signame", "SIGINT"), signal.SIGINT))
        _stop_coupler_then_peers(procs, cp.heartbeat_timeout + 10.0)
    finally:
        signals.stopping()
        _wait_all(procs, cp.heartbeat_timeout + 10.0)
        for th in pumps:
            th.join(timeout=2.0)
        own = _read_status(status_file)
        shutil.rmtree(tmp, ignore_errors=True)
        guard.__exit__(None, None, None)
    codes = {n: p.returncode for n, p in procs.items()}
    res = _result_from_file(out, status, time.perf_counter() - t0, codes, own)
    return _peer_failure(res, log_failed, last_lines, stopped)


def _coupler_command(scene, overrides, out, quiet: bool, restart: bool, endpoint: str, status_file) -> list:
    """The ``mpsfem coupler`` command line: the scene (or the folder it restarts from) and its overrides."""
    sets = [a for kv in overrides for a in ("--set", kv)]
    head = ["coupler", "--restart", str(out)] if restart else ["coupler", scene]
    return (_mpsfem() + head + ["--bind", endpoint, "--out", str(out), "--status-file", str(status_file)]
            + sets + (["--quiet"] if quiet else []))


def _commands(sc: Scene, endpoint: str, coupler: list) -> dict:
    """{process name: command line}: the coupler's, then each participant's (``mpsfem fluid/structure
    --connect`` or the external program, which gets the endpoint as its last argument)."""
    cp = sc.coupling
    cmds = {"coupler": coupler}
    timeout = ["--timeout", str(cp.heartbeat_timeout)]
    for role in ("fluid", "structure"):
        part = _participant(sc, role)
        if part.adapter == "external":  # its keys and the run token come in the environment
            cmds[role] = list(part.command) + [endpoint]
            continue
        # the peer builds only the adapter it is started for (a config naming another, or
        # "external", is refused) and waits for the welcome as long as the coupler for it
        cmds[role] = _mpsfem() + [role, "--connect", endpoint, "--adapter", part.adapter,
                                  "--start-timeout", str(cp.start_timeout)] + timeout
        if cp.curve_keys:
            keys = Path(cp.curve_keys)
            cmds[role] += ["--curve-secret", str(keys / f"{role}.key_secret"),
                           "--curve-server", str(keys / "coupler.key")]
    return cmds


def _environments(sc: Scene):
    """(the coupler's environment, {role: a participant's environment}) with a fresh per-run token: a
    hello without it is refused (nobody else can join as fluid or structure, CURVE or not); external
    programs also get their CURVE key files here."""
    from coupler.wire.endpoint import TOKEN_ENV

    cp = sc.coupling
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env[TOKEN_ENV] = secrets.token_hex(16)
    envs = {}
    for role in ("fluid", "structure"):
        envs[role] = dict(env)
        if cp.curve_keys and _participant(sc, role).adapter == "external":
            keys = Path(cp.curve_keys)
            envs[role].update(MPSFEM_CURVE_SECRET=str(keys / f"{role}.key_secret"),
                              MPSFEM_CURVE_SERVER=str(keys / "coupler.key"))
    return env, envs


def _watch(procs: dict, catcher, heartbeat_timeout: float, stream, log_failed: dict, stopped: dict) -> int:
    """Wait for the coupler to exit (its exit status); a peer that fails is reported once, and the
    coupler, which notices within its heartbeat timeout, is stopped when it outlasts that by 5 s."""
    deadline = None
    while True:
        catcher.check()  # a signal whose exception was dropped
        rc = procs["coupler"].poll()
        if rc is not None:
            return rc
        for name in ("fluid", "structure"):
            r = procs[name].poll()
            if r not in (None, 0) and name not in log_failed:
                log_failed[name] = r
                stream.write(f"mpsfem: the {name} process exited with status {r}\n")
                # the coupler notices within its heartbeat timeout and writes its status
                deadline = time.monotonic() + heartbeat_timeout + 5.0
        if deadline is not None and time.monotonic() > deadline:
            _escalate(procs["coupler"], stopped, "it did not stop after a peer exited")
        time.sleep(0.1)


def _escalate(proc, stopped, why):
    """SIGTERM once, SIGKILL ``KILL_GRACE`` seconds later (``stopped`` remembers when and why)."""
    now = time.monotonic()
    if proc.poll() is not None:
        return
    if "term" not in stopped:
        stopped["term"], stopped["why"] = now, why
        proc.terminate()
    elif now - stopped["term"] > KILL_GRACE and "kill" not in stopped:
        stopped["kill"] = now
        proc.kill()


def _read_status(path):
    """The coupler's status file (``{"status", "message"}``), or None when it wrote none."""
    import json

    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("status"), str):
        return None
    return {"status": data["status"], "message": str(data.get("message", ""))}


def _peer_failure(res: RunResult, failed: dict, last_lines: dict, stopped: dict) -> RunResult:
    """A run that did not complete because a peer failed says so on its last line: "failed",
    the peer, its exit status and its own last line (a refused CURVE key, a lost coupler ...).
    A peer stopped by a signal (exit 130: it said goodbye; killed: the coupler reports it lost) leaves
    the coupler's status ("interrupted") standing."""
    if res.status == "completed":
        return res
    bad = {n: rc for n, rc in failed.items() if rc > 0 and rc != 130}
    if not bad and "kill" not in stopped:
        return res
    parts = [f"the {n} process exited with status {rc}" + (f" ({last_lines[n]})" if n in last_lines else "")
             for n, rc in bad.items()]
    if "kill" in stopped:
        parts.append(f"the coupler was killed after {KILL_GRACE:g} s ({stopped.get('why', '')})")
    reason = "; ".join(parts)
    message = reason if not res.message or res.message in reason else f"{reason}; the coupler: {res.message}"
    return RunResult("failed", message, res.steps, res.time, res.wall_time, res.phase_seconds)


#: seconds the peers get to exit by themselves after the coupler failed, then SIGTERM
PEER_GRACE = 1.0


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
    """Wait ``grace`` seconds for all, then SIGTERM the rest, then SIGKILL after ``KILL_GRACE``."""
    end = time.monotonic() + grace
    for p in procs.values():
        try:
            p.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.terminate()
    for p in procs.values():
        try:
            p.wait(timeout=KILL_GRACE)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _result_from_file(out, status, wall, codes, own=None) -> RunResult:
    """The run's result: results.h5's status, else the coupler's status file ``own`` (a coupler
    that stopped before it wrote results: peers that never connected, a bad restart ...).

    A Ctrl-C that came after the coupler had completed (exit 0, "completed" in the file) leaves
    the run completed: every result was written."""
    import h5py

    path = Path(out) / "results.h5"
    message, steps, t, written = "", 0, 0.0, True
    try:
        with h5py.File(path, "r") as f:
            st = str(f.attrs.get("status", "interrupted"))
            message = str(f.attrs.get("message", ""))
            steps = int(f.attrs.get("steps", 0))
            times = f.get("coupling/windows/t")
            t = float(times[-1]) if times is not None and len(times) else 0.0
    except OSError:
        st, written = ("failed" if status is None else "interrupted"), False
        message = f"the coupler wrote no results (exit statuses {codes})"
    if own is not None and (not written or st == "running" or own["status"] != "completed"):
        st, message = own["status"], own["message"] or message  # the coupler's own word, when it has one
    if st == "running":
        st, message = "failed", f"the coupler stopped before the end (exit statuses {codes})"
    late = status == "interrupted" and st == "completed"  # the signal came after the last window
    if late:
        message = message or "completed before the interrupt arrived"
    stopped_by_us = (130, -signal.SIGINT, -signal.SIGTERM, -signal.SIGHUP) if late else ()
    if st == "completed" and any(c not in (0, None) + stopped_by_us for c in codes.values()):
        st, message = "failed", f"a process failed (exit statuses {codes})"
    return RunResult(st, message, steps, t, wall, {})

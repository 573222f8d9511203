"""What the wire costs a coupled run: three processes against ``--single-process``, start-up subtracted.

    python benchmarks/wire_overhead.py                          # walhorn_obstacle, 3 interleaved pairs
    python benchmarks/wire_overhead.py --load                   # the same with a competing busy loop
    python benchmarks/wire_overhead.py --scene dam_break_plate --long 0.2 --short 0.05
    python benchmarks/wire_overhead.py --idle 10                # CPU of a waiting peer and hub
    python benchmarks/wire_overhead.py --pingpong 2000          # round trip of a window's messages

Per-window overhead (the issue's measure).  For each pair ``i`` the four whole-process runs
``mpsfem run SCENE --set scene.t_end=T --quiet`` with T = ``--long`` and ``--short``, with and
without ``--single-process``, are timed by wall clock (their order rotates from pair to pair, so
that a burst of load falls on each kind alike); then

    overhead = ((T3_long - T3_short) - (T1_long - T1_short)) / (windows_long - windows_short)

(the start-up of the processes, the numba cache loads and the first window's set-up cancel; one
untimed short run of each kind goes first).  The runs use the code on the Python path: set
PYTHONPATH to a copy of a commit (``git archive``) to measure that commit while the tree changes.
The number of windows comes from each run's results.h5 (``coupling/windows/window``).  Printed:
each run, each pair's overhead, and the median over the pairs; also the CPU seconds of all
processes of a run (user + system of the waited children) and the machine's load during the
runs, from /proc/stat: the share of the two cores busy, and the part of it not ours.  A second
measure that bursts of load do not reach: the median over a run's windows of the window's wall
time less the participants' own advance times ("rest", from results.h5: ``wall - wall_fluid -
wall_structure``), three processes against one, of the long runs; and the median of the fluid's
own advance time a window ("fluid"), to see whether the fluid itself runs slower in its own process.

``--load`` starts ``python -c "while 1: pass"`` (same niceness as this script) for the whole
measurement: one core taken by another job, the situation in which the three processes once
collapsed (7.2 ms a window).

``--idle S``: one hub here and one ``PeerLink`` in a child process, introduced, then nothing
but heartbeats for S seconds: the CPU seconds of the waiting peer (reported by the child, from its answer to a first
request on) and of the hub's process (this one, while it sleeps) per second of waiting.

``--pingpong N``: a hub here and a peer process that answers each "advance" with a "result"
of the size the walhorn fluid sends (interface loads and kinematics of 21 nodes, probes); the
median round trip, and the encode / decode times of those messages in this process.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

# as `mpsfem run` sets it for its fluid and structure processes: otherwise --single-process alone
# runs OpenBLAS with a thread per core (cpu time above wall time), which measures BLAS threads,
# not the wire
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _mpsfem():
    import shutil

    exe = shutil.which("mpsfem")
    return [exe] if exe else [sys.executable, "-m", "mpsfem.cli"]


def _cpu_stat():
    """(busy jiffies, total jiffies) of the machine from /proc/stat."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + v[4]
    return sum(v) - idle, sum(v)


def run_once(scene, t_end, single, sets, folder):
    """One whole-process ``mpsfem run``: (wall s, cpu s of the process tree, windows, machine busy share,
    busy share not ours)."""
    out = Path(tempfile.mkdtemp(dir=folder))
    cmd = _mpsfem() + ["run", scene, "--set", f"scene.t_end={t_end}", "--out", str(out / "r"), "--quiet"]
    for kv in sets:
        cmd += ["--set", kv]
    if single:
        cmd.append("--single-process")
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    b0, j0 = _cpu_stat()
    w0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - w0
    b1, j1 = _cpu_stat()
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    import h5py

    with h5py.File(out / "r" / "results.h5", "r") as f:
        w = f["coupling/windows"]
        windows = len(w["window"])
        # a window's wall time less the participants' own (advance measured where it ran): messages,
        # encoding, waiting for a core, and the coupler's bookkeeping; median, so bursts of load drop out
        rest = float(np.median(w["wall"][()] - w["wall_fluid"][()] - w["wall_structure"][()]))
        fluid = float(np.median(w["wall_fluid"][()]))  # the fluid's own advance, where it ran
    tick = os.sysconf("SC_CLK_TCK")
    ncpu = os.cpu_count() or 1
    busy = (b1 - b0) / max(1, j1 - j0)
    others = max(0.0, ((b1 - b0) / tick - cpu) / (wall * ncpu))
    return wall, cpu, windows, busy, others, rest, fluid


def overhead(args) -> None:
    competitor = None
    if args.load:
        competitor = subprocess.Popen([sys.executable, "-c", "while 1: pass"])
        print(f"competing job: pid {competitor.pid} (python -c 'while 1: pass')")
    kinds = [(True, args.long), (False, args.long), (True, args.short), (False, args.short)]
    try:
        with tempfile.TemporaryDirectory(prefix="wire-overhead-") as folder:
            for scene in args.scene:
                for single in (False, True):  # untimed: numba caches loaded, files in the page cache
                    run_once(scene, args.short, single, args.set, folder)
                print(f"\n{scene}: t_end {args.long} and {args.short}, {args.pairs} pairs, "
                      f"load average before {os.getloadavg()[0]:.2f}")
                print(f"{'pair':>4} {'processes':>9} {'t_end':>6} {'windows':>7} {'wall s':>7} {'cpu s':>7} "
                      f"{'busy':>5} {'others':>6} {'rest ms':>7} {'fluid ms':>8}")
                per, cpu_per, rest = [], [], {False: [], True: []}
                for i in range(args.pairs):
                    got = {}
                    order = kinds[i % 4:] + kinds[:i % 4]
                    for single, t_end in order:
                        got[single, t_end] = r = run_once(scene, t_end, single, args.set, folder)
                        print(f"{i:>4} {1 if single else 3:>9} {t_end:>6g} {r[2]:>7} {r[0]:>7.3f} {r[1]:>7.3f} "
                              f"{r[3]:>5.0%} {r[4]:>6.0%} {1e3 * r[5]:>7.3f} {1e3 * r[6]:>8.3f}", flush=True)
                        if t_end == args.long:
                            rest[single].append(r[5])
                    (w3l, c3l, nl, *_), (w3s, c3s, ns, *_) = got[False, args.long], got[False, args.short]
                    (w1l, c1l, *_), (w1s, c1s, *_) = got[True, args.long], got[True, args.short]
                    n = nl - ns
                    per.append(((w3l - w3s) - (w1l - w1s)) / n)
                    cpu_per.append(((c3l - c3s) - (c1l - c1s)) / n)
                    print(f"     pair {i}: {1e3 * per[-1]:.2f} ms a window of wall clock, "
                          f"{1e3 * cpu_per[-1]:.2f} ms of cpu, over {n} windows; "
                          f"single-process {1e3 * (w1l - w1s) / n:.2f} ms a window")
                print(f"{scene}: median overhead {1e3 * statistics.median(per):.2f} ms a window "
                      f"(pairs: {', '.join(f'{1e3 * p:.2f}' for p in per)}), cpu "
                      f"{1e3 * statistics.median(cpu_per):.2f} ms; load average after {os.getloadavg()[0]:.2f}")
                r3, r1 = statistics.median(rest[False]), statistics.median(rest[True])
                print(f"{scene}: in-run median time a window outside the participants' work (rest): three "
                      f"processes {1e3 * r3:.3f} ms, one {1e3 * r1:.3f} ms, difference {1e3 * (r3 - r1):.3f} ms")
    finally:
        if competitor is not None:
            competitor.kill()
            competitor.wait()


_PEER = textwrap.dedent("""
    import time
    try:
        from coupler.wire.link import PeerLink
        from coupler.wire.errors import TransportTimeout
    except ImportError:  # the tree before the split of transport.py
        from coupler.wire.transport import PeerLink, TransportTimeout
    link = PeerLink({endpoint!r}, "fluid")
    link.hello({{}})
    reply = {reply!r}
    import numpy as np
    data = {{k: np.full(n, 0.5) for k, n in reply.items()}}
    first = last = None  # cpu time after the first and after the latest answer
    while True:
        try:
            msg = link.recv(timeout=60.0)
        except TransportTimeout:
            continue
        if msg.kind == "finalize":
            now = time.process_time()
            link.reply(msg, "bye", {{"stats": {{"cpu_all": now - first, "cpu_last": now - last}}}})
            time.sleep(0.2)
            break
        link.reply(msg, "result", {{"data": data}})
        last = time.process_time()
        first = last if first is None else first
    link.close()
""")

#: the arrays of one walhorn window: kinematics of the 21 beam nodes to the fluid, loads and the
#: predicted kinematics back (plus the probes and the interface forces), flattened to their lengths
_RESULT = {"loads": 63, "x": 42, "theta": 21, "force_fluid": 2, "force_face": 2, "probes": 40}


def _hub_with_peer(folder):
    try:
        from coupler.wire.hub import Hub
    except ImportError:  # the tree before the split of transport.py
        from coupler.wire.transport import Hub

    hub = Hub(f"ipc://{folder}/wire.ipc", ["fluid"])
    peer = subprocess.Popen([sys.executable, "-c", _PEER.format(endpoint=hub.endpoint,
                                                                reply=_RESULT)])
    hub.wait_for_peers(60.0)
    return hub, peer


def _finish(hub, peer, which):
    bye = hub.request("fluid", "finalize", {}, timeout=30.0)
    peer.wait(30)
    hub.close()
    return bye.body["stats"][which]


def idle(seconds: float) -> None:
    with tempfile.TemporaryDirectory(prefix="wire-idle-") as folder:
        hub, peer = _hub_with_peer(folder)
        hub.request("fluid", "advance", {}, timeout=30.0)  # first messages (lazy imports) not counted
        c0, w0 = time.process_time(), time.perf_counter()
        time.sleep(seconds)
        hub_cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        peer_cpu = _finish(hub, peer, "cpu_last")
    print(f"idle for {wall:.1f} s: the waiting peer used {1e3 * peer_cpu / wall:.2f} ms of cpu a second, "
          f"the hub's process {1e3 * hub_cpu / wall:.2f} ms a second (heartbeats every 1 s both ways)")


def pingpong(n: int) -> None:
    from coupler.wire.protocol import Message, decode, encode

    body = {"dt": 1e-3, "data": {"kinematics": {"obstacle": {"x": np.zeros((21, 2)), "theta": np.zeros(21)}}}}
    data = {k: np.full(m, 0.5) for k, m in _RESULT.items()}
    for name, b in (("advance", body), ("result", {"data": data, "ref_seq": 1})):
        msg = Message("coupler", name, 3, 0.1, 7, b)
        raw = encode(msg)
        t0 = time.perf_counter()
        for _ in range(2000):
            encode(msg)
        t1 = time.perf_counter()
        for _ in range(2000):
            decode(raw)
        t2 = time.perf_counter()
        print(f"{name}: {len(raw)} bytes, encode {1e6 * (t1 - t0) / 2000:.1f} us, "
              f"decode {1e6 * (t2 - t1) / 2000:.1f} us")
    with tempfile.TemporaryDirectory(prefix="wire-pingpong-") as folder:
        hub, peer = _hub_with_peer(folder)
        hub.request("fluid", "advance", body, window=0, time=0.0)  # the first round trip is not counted
        times = []
        c0 = time.process_time()
        for i in range(1, n + 1):
            t0 = time.perf_counter()
            hub.request("fluid", "advance", body, window=i, time=0.0)
            times.append(time.perf_counter() - t0)
        hub_cpu = time.process_time() - c0
        peer_cpu = _finish(hub, peer, "cpu_all")
    times.sort()
    print(f"round trip advance -> result over ipc, {n} times: median {1e6 * times[n // 2]:.0f} us, "
          f"10 % {1e6 * times[n // 10]:.0f} us, 90 % {1e6 * times[9 * n // 10]:.0f} us; cpu per round trip: "
          f"hub {1e6 * hub_cpu / n:.0f} us, peer {1e6 * peer_cpu / n:.0f} us")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", action="append", help="built-in scene or file (repeatable; default walhorn_obstacle)")
    ap.add_argument("--long", type=float, default=0.3, help="t_end of the long runs (default 0.3)")
    ap.add_argument("--short", type=float, default=0.05, help="t_end of the short runs (default 0.05)")
    ap.add_argument("--pairs", type=int, default=3, help="interleaved pairs (default 3)")
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE passed to every run")
    ap.add_argument("--load", action="store_true", help="a competing busy loop during the runs")
    ap.add_argument("--idle", type=float, metavar="S", help="only: CPU of a peer and a hub waiting S seconds")
    ap.add_argument("--pingpong", type=int, metavar="N", help="only: N advance/result round trips")
    args = ap.parse_args(argv)
    if args.idle:
        return idle(args.idle)
    if args.pingpong:
        return pingpong(args.pingpong)
    args.scene = args.scene or ["walhorn_obstacle"]
    overhead(args)


if __name__ == "__main__":
    main()

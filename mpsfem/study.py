"""``mpsfem study SCENE --vary KEY=v1,v2,...``: a sweep of runs, their cost and their accuracy.

The runs are the cartesian product of the ``--vary`` values (on top of the ``--set``
overrides); each is ``mpsfem run SCENE --out DIR/run_XX --set ... --quiet`` in its own
process, up to ``--jobs`` at a time. For each run the study records its status, its wall
time (``wall_time`` of its results.h5: the run itself; ``process_s``: the whole process,
start-up and imports included) and accuracy figures chosen by the kind of scene
(:func:`mpsfem.analysis.scene_kind`):

* dam break: worst front-position error and front-speed error for T in [1.5, 3.5], against
  Martin & Moyce (1952) (``--reference data``) or the finest run;
* hydrostatic tank: bottom-probe pressure (mean over the last quarter of the run) against
  rho g h or the finest run;
* structures (alone or coupled): tip displacement and f1 against the finest run, or, for
  structure-only scenes with reference data, the elastica table (static tip force) or the
  Euler-Bernoulli f1 (free vibration);
* anything else: RMS difference of the probe pressures against the finest run.

The finest run is the one with the smallest ``fluid.spacing`` (the last values of the other
keys), or, when the spacing is not varied, the one with the last value of the first
``--vary`` key (the last values of the others). A run that diverges or fails is a row with
its status and message; the study carries on.

``--reuse`` keeps the runs already completed in ``DIR/run_XX`` with exactly the same resolved
scene (to measure a sweep again, e.g. against another reference, without running it again).

Writes ``DIR/study.csv``, ``DIR/study.md`` (the Markdown table, also printed) and
``DIR/pareto.png`` (error against wall time, the Pareto front highlighted; needs matplotlib),
through :mod:`mpsfem.study_report`.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
import itertools
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np

from mpsfem import analysis
from mpsfem.scene import SceneError, load_scene, to_toml
from mpsfem.study_report import HEADLINE, convergence_orders, data_description, markdown, write_csv, write_pareto

REFERENCES = ("finest", "data")


METRICS = {  # the figures measure() can return, per scene kind (for --metric)
    "dam_break": ("front_error", "speed_error"),
    "hydrostatic": ("bottom_error", "bottom_pressure"),
    "structure": ("tip_error", "f1_error", "f1", "probe_rms_error", "probe_rms_pa"),
    "generic": ("probe_rms_error", "probe_rms_pa"),
}


class StudyError(Exception):
    """Bad input of ``mpsfem study`` (one line on stderr, exit code 2)."""


@dataclass
class Run:
    index: int
    name: str
    assignments: list  # [(key, value text)]
    overrides: list
    scene: dict
    status: str = "pending"
    message: str = ""
    wall_time: float = float("nan")
    process_s: float = float("nan")
    steps: int | None = None
    particles: int | None = None
    metrics: dict = field(default_factory=dict)
    folder: Path | None = None
    error_name: str = ""
    reused: bool = False
    # coupled runs: mean coupling iterations a window, implicit windows that did not converge,
    # and whether the explicit-coupling oscillation was detected ("yes"/"") - None for fluid runs
    mean_iterations: float | None = None
    nonconverged: int | None = None
    oscillation: str | None = None


# --------------------------------------------------------------------------- input
def split_values(text: str) -> list:
    """Split ``v1,v2,...`` at commas outside brackets and quotes (``[0,1],[1,0]`` is two values)."""
    vals, depth, quote, cur = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            vals.append(cur.strip())
            cur = ""
            continue
        cur += ch
    vals.append(cur.strip())
    return vals


def parse_vary(text: str):
    """``KEY=v1,v2,...`` -> (key, [value texts])."""
    if "=" not in text:
        raise StudyError(f"--vary {text!r}: must read KEY=v1,v2,...")
    key, values = text.split("=", 1)
    key = key.strip()
    if not key:
        raise StudyError(f"--vary {text!r}: empty key")
    vals = split_values(values)
    if not values.strip() or any(v == "" for v in vals):
        raise StudyError(f"--vary {key}: needs a non-empty, comma-separated list of values (got {values!r})")
    return key, vals


def plan(scene: str, varies: list, sets: list) -> list:
    """The runs of a study, each validated (a bad key or value raises StudyError)."""
    if not varies:
        raise StudyError("a study needs at least one --vary KEY=v1,v2,...")
    keys = [k for k, _ in varies]
    if len(set(keys)) != len(keys):
        raise StudyError(f"--vary: each key once (got {', '.join(keys)})")
    runs = []
    for i, combo in enumerate(itertools.product(*[vals for _, vals in varies])):
        assign = list(zip(keys, combo))
        overrides = list(sets) + [f"{k}={v}" for k, v in assign]
        try:
            sc = load_scene(scene, overrides)
        except SceneError as exc:
            where = ", ".join(f"{k}={v}" for k, v in assign)
            raise StudyError(f"scene error in the run with {where}: {exc}") from None
        runs.append(Run(i, f"run_{i:02d}", assign, overrides, sc))
    return runs


def finest(runs: list, varies: list) -> Run:
    """The run taken as reference (see the module docstring)."""
    keys = [k for k, _ in varies]
    last = {k: vals[-1] for k, vals in varies}

    def others_last(r, skip):
        return all(v == last[k] for k, v in r.assignments if k != skip)

    if "fluid.spacing" in keys:
        cands = [r for r in runs if others_last(r, "fluid.spacing")]
        return min(cands, key=lambda r: r.scene["fluid"]["spacing"])
    return next(r for r in runs if others_last(r, None))


def reference_mode(kind: str, sc: dict, requested):
    """'data' or 'finest' (requested, or data where the scene has some)."""
    has_data = kind in ("dam_break", "hydrostatic") or (kind == "structure" and analysis.structure_has_data(sc))
    if requested is None:
        return "data" if has_data else "finest"
    if requested == "data" and not has_data:
        raise StudyError(f"--reference data: scene {sc['scene']['name']!r} has no reference data "
                         f"(a dam break, a hydrostatic tank or a structure-only elastica / free vibration); "
                         f"use --reference finest")
    return requested


# --------------------------------------------------------------------------- running
def _env(jobs: int = 1):
    env = dict(os.environ)
    for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(k, "1")
    # the particle kernels are threaded: the runs running at once share the cores
    env.setdefault("NUMBA_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // max(1, jobs))))
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def reusable(folder: Path, sc: dict) -> bool:
    """Whether ``folder/results.h5`` is a completed run of exactly the scene ``sc`` that reached
    its t_end (``t_final``; a file without it, or short of t_end, is run again: earlier versions
    could record a crashed run as "completed")."""
    import tomllib

    import h5py

    try:
        with h5py.File(folder / "results.h5", "r", locking=False) as f:
            if f.attrs.get("status") != "completed":
                return False
            t_end = sc["scene"]["t_end"]
            if "t_final" not in f.attrs or not float(f.attrs["t_final"]) >= t_end * (1 - 1e-9):
                return False
            return tomllib.loads(f.attrs["scene"]) == tomllib.loads(to_toml(sc))
    except (OSError, KeyError, ValueError):
        return False


def read_run(run: Run, h5: Path) -> str | None:
    """Fill wall time, steps, particles and message of a run from its results.h5; return its status."""
    import h5py

    try:
        with h5py.File(h5, "r", locking=False) as f:
            run.wall_time = float(f.attrs.get("wall_time", float("nan")))
            run.steps = int(f.attrs["steps"]) if "steps" in f.attrs else None
            run.particles = int(f.attrs["n_particles"]) if "n_particles" in f.attrs else None
            run.message = str(f.attrs.get("message", ""))
            if "coupling/windows/iterations" in f:
                its = f["coupling/windows/iterations"][()]
                run.mean_iterations = float(its.mean()) if len(its) else float("nan")
                run.nonconverged = int(f.attrs.get("nonconverged_windows", 0))
                run.oscillation = "yes" if str(f.attrs.get("oscillation", "")) else ""
            return str(f.attrs.get("status", ""))
    except OSError:
        return None


def execute(scene: str, run: Run, out: Path, timeout=None, reuse: bool = False, jobs: int = 1) -> Run:
    """Run one point of the sweep as ``python -m mpsfem.cli run ...`` and read its results
    (``reuse``: keep a completed run of the same scene already in its folder)."""
    folder = out / run.name
    run.folder = folder
    if reuse and reusable(folder, run.scene):
        read_run(run, folder / "results.h5")
        run.status, run.reused = "completed", True
        return run
    cmd = [sys.executable, "-m", "mpsfem.cli", "run", scene, "--out", str(folder), "--quiet"]
    for ov in run.overrides:
        cmd += ["--set", ov]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(jobs), timeout=timeout)
        rc, err = proc.returncode, proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, err = None, (exc.stderr.decode() if isinstance(exc.stderr, bytes) else exc.stderr or "")
    run.process_s = time.perf_counter() - t0
    lines = [ln for ln in (err or "").splitlines() if ln.strip()]
    h5 = folder / "results.h5"
    status = read_run(run, h5) if h5.is_file() else None
    if rc is None:
        run.status, run.message = "timeout", f"stopped after {timeout:g} s (--timeout)"
    elif rc == 0 and status == "completed":
        run.status = "completed"
    elif rc == 3 or status == "diverged":
        run.status = "diverged"
        run.message = run.message or (lines[-1] if lines else "diverged")
    else:
        run.status = "failed"
        run.message = lines[-1] if lines else f"exit code {rc}"
    return run


def measure(run: Run, kind: str, ref_run, mode: str, metric=None) -> dict:
    """Accuracy figures of one completed run (``ref_run`` is the finest run in mode 'finest')."""
    path = run.folder / "results.h5"
    ref = None if mode == "data" else ref_run.folder / "results.h5"
    if kind == "dam_break":
        m = analysis.dam_break_errors(path, ref)
    elif kind == "hydrostatic":
        m = analysis.hydrostatic_errors(path, ref)
    elif kind == "structure":
        m = analysis.structure_data_errors(path) if ref is None else analysis.structure_errors(path, ref)
        if ref is not None and run.scene.get("probes"):
            m.update({k: v for k, v in analysis.probe_rms_errors(path, ref).items() if k != "error"})
    else:
        m = analysis.probe_rms_errors(path, ref)
    if metric and metric not in m:
        raise StudyError(f"--metric {metric}: not measured for this scene (measured: "
                         f"{', '.join(k for k in m if k != 'error')})")
    run.error_name = metric or error_name(kind, mode, m)
    m["error"] = m.get(run.error_name, float("nan"))
    return m


def error_name(kind: str, mode: str, metrics: dict) -> str:
    """The figure that is a run's headline error by default."""
    if kind == "structure":
        return "f1_error" if mode == "data" and "f1_error" in metrics else "tip_error"
    return HEADLINE.get(kind, "error")


def run_study(scene: str, varies: list, sets=(), reference=None, jobs: int = 1, out=None, timeout=None,
              metric=None, log=None, command: str = "", reuse: bool = False) -> dict:
    """Plan, run and measure a study; write study.csv, study.md and pareto.png. Returns a summary
    dict with the runs, the reference run, the mode, the Markdown table and the files written."""
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    if reference is not None and reference not in REFERENCES:
        raise StudyError(f"--reference must be one of {', '.join(REFERENCES)} (got {reference!r})")
    if jobs < 1:
        raise StudyError(f"--jobs must be >= 1 (got {jobs})")
    runs = plan(scene, varies, sets)
    sc0 = runs[0].scene
    kind = analysis.scene_kind(sc0)
    mode = reference_mode(kind, sc0, reference)
    if metric and metric not in METRICS[kind]:
        raise StudyError(f"--metric {metric}: not a figure of a {kind} study (one of {', '.join(METRICS[kind])})")
    ref_run = finest(runs, varies)
    out = Path(out) if out else Path("studies") / sc0["scene"]["name"]
    out.mkdir(parents=True, exist_ok=True)
    log(f"mpsfem study: {len(runs)} runs of {sc0['scene']['name']} ({kind}), {jobs} at a time, into {out}/; "
        f"reference: {'data: ' + data_description(kind, sc0) if mode == 'data' else 'finest run ' + ref_run.name}")
    done = [0]

    def one(r):
        execute(scene, r, out, timeout, reuse, jobs)
        done[0] += 1
        what = ", ".join(f"{k}={v}" for k, v in r.assignments)
        log(f"  [{done[0]}/{len(runs)}] {r.name} {what}: {r.status}, {r.wall_time:.1f} s"
            + (" (reused)" if r.reused else "")
            + (f" ({r.message})" if r.status != "completed" and r.message else ""))
        return r

    if jobs == 1:
        for r in runs:
            one(r)
    else:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            list(pool.map(one, runs))
    ref_ok = mode == "data" or ref_run.status == "completed"
    if not ref_ok:
        log(f"mpsfem study: the reference run {ref_run.name} did not complete ({ref_run.status}); no errors measured")
    for r in runs:
        if r.status == "completed" and ref_ok:
            try:
                r.metrics = measure(r, kind, ref_run, mode, metric)
            except StudyError:
                raise
            except Exception as exc:  # a run whose results cannot be measured stays a row
                r.metrics = {"error": float("nan")}
                r.message = f"not measured: {exc}"
        if r.status == "completed" and ref_ok and not r.message and not np.isfinite(r.metrics.get("error", np.nan)):
            r.message = ("no error measured: nothing to compare" + (
                f" (the front is compared for T in [{analysis.FRONT_WINDOW[0]}, {analysis.FRONT_WINDOW[1]}]: "
                f"the run must reach T = {analysis.FRONT_WINDOW[0]})" if kind == "dam_break" else ""))
    order = convergence_orders(runs, varies)
    files = [write_csv(out / "study.csv", runs, varies, ref_run, mode, order)]
    md = markdown(runs, varies, ref_run, mode, kind, order, command, metric)
    (out / "study.md").write_text(md)
    files.append(out / "study.md")
    notes = []
    png = write_pareto(out / "pareto.png", runs, ref_run, mode, kind, metric)
    if png is None:
        notes.append("pareto.png skipped: matplotlib is not installed (pip install .[plot])")
    else:
        files.append(png)
    return {"runs": runs, "reference": ref_run, "mode": mode, "kind": kind, "markdown": md,
            "files": files, "notes": notes, "out": out}

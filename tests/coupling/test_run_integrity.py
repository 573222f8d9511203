"""Results are never lost or mislabelled: full disks, locked files, crashes, restarts, --reuse.

Fault injection of docs/reliability.md (issue 12 points 6, 7, 10; issue 13 point 4). The full-disk
tests mount a small tmpfs (we run as root in CI; elsewhere they skip with the reason).
"""
from contextlib import contextmanager
import hashlib
import os
from pathlib import Path
import shutil
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from mpsfem import cli
from coupler.runs.coupled import run_coupled
from coupler.runs.fluid import run_fluid
from coupler.io.output import read_frames
from mpsfem.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
FLUID = ["fluid.spacing=0.01", "scene.t_end=0.3", "scene.output_interval=0.01"]
COUPLED = ["scene.t_end=0.5", "coupling.checkpoint_windows=10", "coupling.checkpoint_keep=10"]


def _sets(sets):
    return [a for kv in sets for a in ("--set", kv)]


@contextmanager
def tmpfs(folder: Path, size: int):
    """A tmpfs of ``size`` bytes at ``folder`` (skips the test where mounting is impossible)."""
    folder.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a {size}-byte tmpfs (needs root): {r.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def _sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ------------------------------------------------------------------ full disk
def test_full_disk_stops_a_fluid_run_cleanly_and_keeps_its_frames(tmp_path):
    """Before: segfault (exit 139), status "running". Now: exit 1, one line, status "failed"
    with the reason, and every frame written before is readable."""
    with tmpfs(tmp_path / "disk", 1 << 20) as disk:
        out = disk / "run"
        r = subprocess.run(MPSFEM + ["run", "dam_break", "--out", str(out), "--quiet"] + _sets(FLUID),
                           capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert r.returncode == 1, (r.returncode, r.stderr[-2000:])
        err = r.stderr.strip().splitlines()
        assert len(err) == 1 and "no space left" in err[0], r.stderr[-2000:]
        with h5py.File(out / "results.h5", "r") as f:
            assert f.attrs["status"] == "failed"
            assert "no space left" in f.attrs["message"]
            assert 0.0 < f.attrs["t_final"] < 0.3
        frames = list(read_frames(out / "results.h5"))
        assert len(frames) >= 2
        for k, (t, d) in enumerate(frames):
            assert t == pytest.approx(0.01 * k, abs=1e-3)  # the first step at or after each output time
            assert d["pressure"].shape == (1538,) and np.all(np.isfinite(d["pressure"]))
        assert frames[-1][1]["pressure"].max() > 1000.0  # real data, not zeros


@pytest.mark.parametrize("mode", ["--single-process", "three"])
def test_full_disk_stops_a_coupled_run_cleanly(tmp_path, mode):
    """Before: the coupler segfaulted. Now: exit 1, status "failed" naming the full disk."""
    with tmpfs(tmp_path / "disk", 1 << 20) as disk:
        out = disk / "run"
        argv = ["run", "dam_break_plate", "--out", str(out), "--quiet"] + _sets(COUPLED)
        r = subprocess.run(MPSFEM + argv + ([mode] if mode.startswith("--") else []),
                           capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert r.returncode == 1, (r.returncode, r.stderr[-2000:])
        assert "no space left" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
        with h5py.File(out / "results.h5", "r") as f:
            assert f.attrs["status"] == "failed" and "no space left" in f.attrs["message"]
            assert 0.0 < f.attrs["t_final"] < 0.5
            n = len(f["coupling/windows/window"])
            assert list(f["coupling/windows/window"][()]) == list(range(n))
        assert not list(out.glob("checkpoints/*.tmp"))


def test_a_checkpoint_that_does_not_fit_fails_the_run_and_leaves_no_partial_file(tmp_path, monkeypatch):
    """Before: the OSError of the checkpoint ended the run recorded as "completed" (33 of 51
    frames). Now: "failed" with the reason; the earlier checkpoints stay, no temporary is left."""
    import coupler.io.checkpoint as ck

    calls = []
    real = os.fsync

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 3:  # the third checkpoint (window 30) does not fit
            raise OSError(28, "No space left on device")
        return real(fd)

    monkeypatch.setattr(ck.os, "fsync", fsync)
    out = tmp_path / "run"
    res = run_coupled(load_scene("dam_break_plate", COUPLED), out, quiet=True)
    assert res.status == "failed", res
    assert "No space left" in res.message and res.time == pytest.approx(0.3)
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "failed" and "No space left" in f.attrs["message"]
        assert f.attrs["t_final"] == pytest.approx(0.3)
        assert list(f["coupling/windows/window"][()]) == list(range(30))
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert names == ["window_0000010.ckpt", "window_0000020.ckpt"], names


def test_restart_on_a_full_disk_never_loses_the_results(tmp_path):
    """Before: --restart renamed results.h5 aside, failed, left a 0-byte results.h5, and a second
    --restart renamed that over the backup: the results were gone. Now the earlier results.h5 is
    untouched (same bytes) after each failed restart."""
    full = tmp_path / "full"
    assert run_coupled(load_scene("dam_break_plate", COUPLED), full, quiet=True).status == "completed"
    used = sum(p.stat().st_size for p in full.rglob("*") if p.is_file())
    # room for the run's own files and a little: not for a second copy of results.h5
    with tmpfs(tmp_path / "disk", used + (200 << 10)) as disk:
        out = disk / "run"
        shutil.copytree(full, out)
        before = _sha(out / "results.h5")
        for attempt in range(2):
            r = subprocess.run(MPSFEM + ["run", "--restart", str(out), "--single-process", "--quiet"],
                               capture_output=True, text=True, timeout=120, cwd=ROOT)
            assert r.returncode == 1, (attempt, r.returncode, r.stderr[-2000:])
            assert "no space left" in r.stderr, r.stderr[-2000:]
            assert _sha(out / "results.h5") == before, attempt
            assert not list(out.glob(".results.h5.*")), list(out.iterdir())
        with h5py.File(out / "results.h5", "r") as f:
            assert f.attrs["status"] == "completed" and len(f["fluid/frames"]) == 26


# ------------------------------------------------------------------ a re-run next to open results
def test_rerun_into_a_folder_whose_results_are_open_is_refused_and_keeps_them(tmp_path, capsys):
    """Before: the re-run cut the old results.h5 and run.log to 0 bytes, then failed with a lock
    traceback. Now one line naming --out, exit 2, both files untouched."""
    out = tmp_path / "run"
    assert cli.main(["run", "hydrostatic", "--out", str(out), "--quiet", "--set", "scene.t_end=0.02"]) == 0
    h5, logf = out / "results.h5", out / "run.log"
    before = (_sha(h5), _sha(logf))
    capsys.readouterr()
    with h5py.File(h5, "r") as viewer:  # as ParaView or a notebook holds it
        rc = cli.main(["run", "hydrostatic", "--out", str(out), "--quiet", "--set", "scene.t_end=0.02"])
        err = capsys.readouterr().err.strip()
        assert viewer.attrs["status"] == "completed"
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "--out" in err and "open in another program" in err, err
    assert (_sha(h5), _sha(logf)) == before


def test_rerun_replaces_results_without_truncating_an_open_copy(tmp_path):
    """A reader that opened the earlier results.h5 without HDF5's lock keeps reading it whole
    (the new file is written under another name and renamed over it, never truncated)."""
    out = tmp_path / "run"
    assert cli.main(["run", "hydrostatic", "--out", str(out), "--quiet", "--set", "scene.t_end=0.02"]) == 0
    with h5py.File(out / "results.h5", "r", locking=False) as old:
        n_old = len(old["fluid/frames"])
        assert cli.main(["run", "hydrostatic", "--out", str(out), "--quiet", "--set", "scene.t_end=0.06",
                         "--set", "scene.output_interval=0.01"]) == 0
        assert len(old["fluid/frames"]) == n_old and old["fluid/frames/000000/pressure"].shape[0] > 0
    with h5py.File(out / "results.h5", "r") as new:
        assert len(new["fluid/frames"]) == 7 and new.attrs["t_final"] == pytest.approx(0.06)
    assert not list(out.glob(".results*")), list(out.iterdir())


# ------------------------------------------------------------------ true status
def test_an_unexpected_exception_is_recorded_as_failed(tmp_path, monkeypatch):
    """Before: the exception escaped and results.h5 said "completed". Now: "failed", the reason,
    t_final short of t_end, the traceback in run.log."""
    from fluid_mps import MPSSolver

    real = MPSSolver.step

    def step(self, dt):
        if self.steps == 5:
            raise RuntimeError("injected solver fault")
        return real(self, dt)

    monkeypatch.setattr(MPSSolver, "step", step)
    out = tmp_path / "run"
    res = run_fluid(load_scene("hydrostatic", ["scene.t_end=0.05"]), out, quiet=True)
    assert res.status == "failed" and "injected solver fault" in res.message
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "failed" and "injected solver fault" in f.attrs["message"]
        assert f.attrs["t_final"] < 0.05
    assert "Traceback" in (out / "run.log").read_text()


def test_a_coupled_run_that_crashes_is_recorded_as_failed(tmp_path, monkeypatch):
    """A structure that answers with garbage (here a KeyError in the coupler on its reply)."""
    from adapters.beam import BeamAdapter

    real = BeamAdapter.advance
    count = [0]

    def advance(self, *a, **k):
        count[0] += 1
        out = real(self, *a, **k)
        if count[0] == 4:
            out.pop("kinematics")
        return out

    monkeypatch.setattr(BeamAdapter, "advance", advance)
    out = tmp_path / "run"
    res = run_coupled(load_scene("dam_break_plate", ["scene.t_end=0.1"]), out, quiet=True)
    assert res.status == "failed", res
    assert "kinematics" in res.message
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["status"] == "failed" and f.attrs["t_final"] < 0.1


def test_study_reuse_skips_runs_that_did_not_reach_t_end(tmp_path):
    """A results.h5 that says "completed" but stopped short (as earlier versions wrote after a
    crash), or does not say how far it got, is run again; a true one is reused."""
    from mpsfem.study import reusable

    sc = load_scene("hydrostatic", ["scene.t_end=0.02"])
    out = tmp_path / "run"
    assert run_fluid(sc, out, quiet=True).status == "completed"
    assert reusable(out, sc)
    with h5py.File(out / "results.h5", "r+") as f:
        f.attrs["t_final"] = 0.01
    assert not reusable(out, sc)
    with h5py.File(out / "results.h5", "r+") as f:
        del f.attrs["t_final"]
    assert not reusable(out, sc)


# ------------------------------------------------------------------ window records after a coupler crash
CRASH = textwrap.dedent("""
    import os, sys
    import coupler.io.checkpoint as ck
    from coupler.runs.coupled import run_coupled
    from mpsfem.scene import load_scene

    real = ck.Checkpointer.write
    def write(self, coupling):
        path = real(self, coupling)
        if coupling.window == 20:
            os._exit(9)  # the coupler dies right after its checkpoint
        return path
    ck.Checkpointer.write = write
    run_coupled(load_scene("dam_break_plate", sys.argv[2:]), sys.argv[1], quiet=True)
""")


def test_no_window_record_is_lost_when_the_coupler_dies_after_a_checkpoint(tmp_path):
    """Before: rows are flushed every 2 s, so the windows between the last flush and the
    checkpoint were missing after the restart (39-59 rows in the issue). Now every window 0..49
    is in the restarted file, equal to the uninterrupted run's."""
    out = tmp_path / "crashed"
    r = subprocess.run([sys.executable, "-c", CRASH, str(out)] + COUPLED, capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 9, r.stderr[-2000:]
    r = subprocess.run(MPSFEM + ["run", "--restart", str(out), "--single-process", "--quiet"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    ref = tmp_path / "ref"
    assert run_coupled(load_scene("dam_break_plate", COUPLED), ref, quiet=True).status == "completed"
    with h5py.File(out / "results.h5", "r") as a, h5py.File(ref / "results.h5", "r") as b:
        assert list(a["coupling/windows/window"][()]) == list(range(50))
        for k in ("t", "residual", "fluid_steps"):
            assert np.array_equal(a[f"coupling/windows/{k}"][()], b[f"coupling/windows/{k}"][()]), k
        assert np.array_equal(a["structure/plate/tip"][()], b["structure/plate/tip"][()])
        assert np.array_equal(a["probes/plate_foot/pressure"][()], b["probes/plate_foot/pressure"][()])

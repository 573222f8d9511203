"""Run folders and restarts (issue 23, items 1, 2, 3 and 8): a new run owns its checkpoints, a
restart applies or refuses --set, a damaged state never replaces good results, a damaged
results.h5 does not block a restart, and every run (fluid-only, or stopped early) can restart."""
import hashlib
from pathlib import Path
import shutil
import subprocess
import sys

import h5py
import numpy as np

from adapters.mps import MPSAdapter
from adapters.statecodec import dumps, loads
from mpsfem.scene import load_scene
from coupler.io import checkpoint
from coupler.runs.coupled import run_coupled

ROOT = Path(__file__).resolve().parents[2]
MPSFEM = [sys.executable, "-m", "mpsfem.cli"]
BASE = ["scene.t_end=0.2", "coupling.checkpoint_windows=10", "coupling.checkpoint_interval=0"]


def _run(sets, out):
    res = run_coupled(load_scene("dam_break_plate", sets), out, quiet=True)
    assert res.status == "completed", res.message
    return out


def _restart(out, *extra, three=False):
    cmd = MPSFEM + ["run", "--restart", str(out)] + ([] if three else ["--single-process"]) + list(extra)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=ROOT)


def _sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _series(out):
    with h5py.File(out / "results.h5", "r") as f:
        return (dict(f.attrs), f["coupling/windows/window"][()], f["structure/plate/tip"][()],
                f["probes/plate_foot/pressure"][()])


def _rewrite(path, edit):
    """Decode a checkpoint, let ``edit(st)`` change it, encode it again in place (as a crafted file)."""
    st = checkpoint.load(path)
    edit(st)
    path.write_bytes(dumps(st, checkpoint._classes()))


def _last_line(r):
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    return lines[-1] if lines else ""


# --------------------------------------------------------------------------- item 1
def test_a_new_run_sets_an_earlier_runs_checkpoints_aside(tmp_path):
    """Before: run B into A's folder deleted each checkpoint it wrote (A's had higher numbers) and
    --restart resumed A: B's rows 0-19 then A's, "completed" at A's t_end. Now B moves A's
    checkpoints to checkpoints.previous (run.log says so) and the restart continues B."""
    out = tmp_path / "run"
    _run(["scene.t_end=0.4", "coupling.checkpoint_windows=10", "coupling.checkpoint_interval=0"], out)  # A: 30, 40
    _run(BASE + ["structures.0.youngs_modulus=2e7"], out)  # B: 10, 20
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert names == ["window_0000010.ckpt", "window_0000020.ckpt"], names
    assert "youngs_modulus = 20000000.0" in checkpoint.load(checkpoint.latest(out))["scene"]
    assert sorted(p.name for p in (out / "checkpoints.previous").iterdir()) == ["window_0000030.ckpt",
                                                                               "window_0000040.ckpt"]
    assert "checkpoints.previous" in (out / "run.log").read_text()
    b = _series(out)
    r = _restart(out, "--quiet")
    assert r.returncode == 0, r.stderr
    a = _series(out)
    assert a[0]["t_final"] == 0.2 and list(a[1]) == list(range(20)) and a[0]["run_id"] == b[0]["run_id"]
    assert np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])


def test_restart_refuses_a_results_file_of_another_run(tmp_path):
    """A structure-only run into the folder replaced results.h5 and left the coupled run's
    checkpoints: before, --restart went on from the coupled checkpoint and failed on the other
    file ("KeyError: 'beam'", exit 1); now it is refused in one line naming why (exit 2), before
    anything starts, and the file is untouched."""
    out = _run(BASE, tmp_path / "run")
    r = subprocess.run(MPSFEM + ["run", "cantilever_elastica", "--out", str(out), "--quiet"], capture_output=True,
                       text=True, timeout=180, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    before = _sha(out / "results.h5")
    r = _restart(out)
    assert r.returncode == 2, r.stderr
    assert "--restart" in r.stderr and "results.h5 is of a run without a run id" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert _sha(out / "results.h5") == before


# --------------------------------------------------------------------------- item 2
def test_restart_applies_a_later_end_time(tmp_path):
    """Before: --set scene.t_end=0.3 on a run that ended at 0.2 was ignored ("completed", t_final
    0.2). Now it is applied (also in three processes, where the coupler process gets it) and the
    run equals an uninterrupted one to 0.3."""
    out = _run(BASE, tmp_path / "run")
    r = _restart(out, "--set", "scene.t_end=0.3", three=True)
    assert r.returncode == 0, r.stderr
    assert "the restart changes scene.t_end=0.3" in r.stderr
    ref = _run(["scene.t_end=0.3", "coupling.checkpoint_windows=10"], tmp_path / "ref")
    a, b = _series(out), _series(ref)
    assert a[0]["t_final"] == 0.3 and a[0]["status"] == "completed"
    assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])


def test_restart_refuses_a_change_it_cannot_apply(tmp_path):
    """Before: --set fluid.spacing=0.01, or a scene file with another plate, beside --restart was
    ignored without a word. Now: one line naming the key, exit 2, results.h5 untouched."""
    out = _run(BASE, tmp_path / "run")
    before = _sha(out / "results.h5")
    r = _restart(out, "--set", "fluid.spacing=0.01")
    assert r.returncode == 2 and "fluid.spacing: cannot change on --restart" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    scene = tmp_path / "other.toml"
    text = (ROOT / "mpsfem/scenes/dam_break_plate.toml").read_text()
    scene.write_text(text.replace("youngs_modulus = 1.0e7", "youngs_modulus = 3.0e7"))
    r = _restart(out, str(scene))
    assert r.returncode == 2 and "structures.0.youngs_modulus: cannot change" in r.stderr, r.stderr
    r = _restart(out, "--set", "scene.t_end=0.1")
    assert r.returncode == 2 and "scene.t_end: 0.1 s is not after the checkpoint" in r.stderr, r.stderr
    assert _sha(out / "results.h5") == before


def test_a_checkpoint_whose_stored_scene_was_edited_is_refused(tmp_path):
    """Before: a checkpoint whose scene text said spacing 0.01 (its particles are of 0.02) "completed"
    under the new scene with the old particles. Now the fluid refuses the state naming
    fluid.spacing, the run fails in one line and the earlier results.h5 is untouched."""
    out = _run(BASE, tmp_path / "run")
    before = _sha(out / "results.h5")
    ckpt = checkpoint.latest(out)
    _rewrite(ckpt, lambda st: st.update(scene=st["scene"].replace("spacing = 0.02", "spacing = 0.01")))
    r = _restart(out)
    assert r.returncode == 1, r.stderr
    assert "fluid.spacing is 0.02 in the checkpoint's state, 0.01 in the scene" in _last_line(r), r.stderr
    assert "is left as it was" in _last_line(r)
    assert _sha(out / "results.h5") == before


# --------------------------------------------------------------------------- item 3
def test_a_crafted_state_of_wrong_shapes_leaves_the_results_untouched(tmp_path):
    """Before: a fluid state whose velocities had 5 rows fewer than its positions was loaded and
    the restart "completed" with it, replacing the earlier results.h5 (the issue saw "failed" ones
    replace it too). Now the state is refused before anything is renamed: exit 1, one line naming
    the array, the earlier file byte for byte."""
    out = _run(BASE, tmp_path / "run")
    before = _sha(out / "results.h5")
    classes = MPSAdapter().state_classes()

    def shorten(st):
        fl = loads(st["fluid"], classes)
        fl["solver"].vel = fl["solver"].vel[:-5]
        st["fluid"] = dumps(fl, classes)

    _rewrite(checkpoint.latest(out), shorten)
    r = _restart(out)
    assert r.returncode == 1, r.stderr
    assert "fluid state: vel of shape" in _last_line(r), r.stderr
    assert _sha(out / "results.h5") == before
    assert not list(out.glob(".results.h5.*.part"))


def test_a_damaged_results_file_does_not_block_the_restart(tmp_path):
    """Before: a results.h5 that cannot be read stopped the restart ("failed", exit 1) although the
    checkpoint holds every window record. Now the restart says so, goes on from the checkpoint,
    keeps the damaged file as results.h5.damaged and completes with every window record."""
    out = _run(BASE, tmp_path / "run")
    ref = _series(out)
    damaged = b"\0" * 4096 + (out / "results.h5").read_bytes()[4096:]
    (out / "results.h5").write_bytes(damaged)
    shutil.copy(checkpoint.latest(out), tmp_path / "keep.ckpt")
    (checkpoint.latest(out)).unlink()  # restart from window 10
    r = _restart(out)
    assert r.returncode == 0, r.stderr
    assert "cannot be read" in r.stderr and "results.h5.damaged" in r.stderr, r.stderr
    assert (out / "results.h5.damaged").read_bytes() == damaged
    a = _series(out)
    assert a[0]["status"] == "completed" and list(a[1]) == list(range(20))
    assert np.array_equal(a[2][-10:], ref[2][-10:])  # the samples after the checkpoint


# --------------------------------------------------------------------------- item 8
def test_a_fluid_only_run_restarts_bit_for_bit(tmp_path):
    """Before: fluid-only runs wrote no checkpoints, so --restart said "no checkpoints". Now
    output.checkpoint_steps checkpoints them and a restart repeats the run bit for bit."""
    full = tmp_path / "full"
    sets = ["fluid.spacing=0.02", "scene.t_end=0.15", "output.checkpoint_steps=40", "output.checkpoint_interval=0"]
    r = subprocess.run(MPSFEM + ["run", "dam_break", "--out", str(full), "--quiet"]
                       + [a for kv in sets for a in ("--set", kv)], capture_output=True, text=True, timeout=180,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    part = tmp_path / "part"
    shutil.copytree(full, part)
    files = sorted((part / "checkpoints").glob("step_*.ckpt"))
    assert len(files) == 2
    files[-1].unlink()
    r = _restart(part)
    assert r.returncode == 0, r.stderr
    with h5py.File(full / "results.h5", "r") as a, h5py.File(part / "results.h5", "r") as b:
        assert b.attrs["status"] == "completed" and b.attrs["steps"] == a.attrs["steps"]
        assert sorted(a["fluid/frames"]) == sorted(b["fluid/frames"])
        for name in a["fluid/frames"]:
            for k in ("position", "velocity", "pressure"):
                assert np.array_equal(a[f"fluid/frames/{name}/{k}"][()], b[f"fluid/frames/{name}/{k}"][()]), name
        for name in a["probes"]:
            assert np.array_equal(a[f"probes/{name}/pressure"][()], b[f"probes/{name}/pressure"][()]), name


def test_a_run_stopped_before_its_first_interval_can_restart(tmp_path):
    """Before: by the wall-time interval alone (30 s) a shorter run had no checkpoint to restart
    from. Now the first one comes after the first window; a restart from it repeats the run.
    (An interval of 600 s here: on the old code none within it either, on the new one only that.)"""
    out = _run(["scene.t_end=0.1", "coupling.checkpoint_interval=600"], tmp_path / "run")  # none other in time
    assert [p.name for p in (out / "checkpoints").iterdir()] == ["window_0000001.ckpt"]
    ref = _series(out)
    r = _restart(out)
    assert r.returncode == 0, r.stderr
    a = _series(out)
    assert np.array_equal(a[1], ref[1]) and np.array_equal(a[2], ref[2]) and np.array_equal(a[3], ref[3])

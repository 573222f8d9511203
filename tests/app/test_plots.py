"""`mpsfem plot`: the figures of finished and of still-running runs, and its bad-input errors."""
from pathlib import Path
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

pytest.importorskip("matplotlib")

from mpsfem import cli  # noqa: E402

from mpsfem import plots  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path):
    data = Path(path).read_bytes()
    return data[:8] == PNG and len(data) > 2000


def _written(out):
    return [Path(line) for line in out.strip().splitlines()]


@pytest.fixture(scope="module")
def dam_break_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("db")
    rc = cli.main(["run", "dam_break", "--out", str(out), "--quiet", "--set", "fluid.spacing=0.02",
                   "--set", "scene.t_end=0.1"])
    assert rc == 0
    return out


def test_plot_dam_break(dam_break_run, mpsfem):
    rc, out, err = mpsfem("plot", dam_break_run)
    assert rc == 0, err
    files = _written(out)
    names = {p.name for p in files}
    assert all(p.parent == dam_break_run / "plots" and p.is_file() for p in files)
    snaps = sorted(n for n in names if n.startswith("snapshot_"))
    # default for a fluid scene: six frames evenly spaced over the run, first and last included
    assert len(snaps) == 6 and snaps[0].endswith("t0.0000.png") and snaps[-1].endswith("t0.1000.png")
    for n in ("snapshots.png", "probes.png", "surge_front.png"):
        assert n in names
    for p in files:
        if p.suffix == ".png":
            assert _is_png(p), p
    from PIL import Image

    gif = dam_break_run / "plots" / "animation.gif"
    assert gif in files
    with Image.open(gif) as im:
        assert im.n_frames == 11  # frames at t = 0, 0.01, ..., 0.1


def test_plot_times_pick_nearest_frames(dam_break_run, mpsfem):
    rc, out, err = mpsfem("plot", dam_break_run, "--times", "0.031,0.07,5", "--no-animation")
    assert rc == 0, err
    snaps = sorted(p.name for p in _written(out) if p.name.startswith("snapshot_"))
    with h5py.File(dam_break_run / "results.h5", "r") as f:
        times = np.array([f["fluid/frames"][k].attrs["time"] for k in sorted(f["fluid/frames"])])
    near = [times[np.argmin(np.abs(times - t))] for t in (0.031, 0.07)]
    assert abs(near[0] - 0.03) < 0.005 and abs(near[1] - 0.07) < 0.005
    assert snaps == [f"snapshot_00_t{near[0]:.4f}.png", f"snapshot_01_t{near[1]:.4f}.png"]
    assert "t = 5 s is beyond the last frame" in err
    assert not any(p.suffix == ".gif" for p in _written(out))
    assert sorted(p.name for p in (dam_break_run / "plots").glob("snapshot_*.png")) == snaps  # old ones removed


def test_plot_structure_run(tmp_path, mpsfem):
    out = tmp_path / "pv"
    assert cli.main(["run", "plate_vibration", "--out", str(out), "--quiet", "--set", "scene.t_end=0.5"]) == 0
    rc, stdout, err = mpsfem("plot", out)
    assert rc == 0, err
    names = {p.name for p in _written(stdout)}
    assert names == {"tip_displacement.png", "R_theta.png", "tip_trajectory.png", "structure_shapes.png"}
    assert all(_is_png(out / "plots" / n) for n in names)


WRITER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import numpy as np
    from coupler.io.output import ResultsWriter

    folder = Path(sys.argv[1])
    scene = '''
    [scene]
    name = "fake_coupled"
    t_end = 2.0
    output_interval = 0.25
    [fluid]
    spacing = 0.05
    [[fluid.regions]]
    box = [[0.0, 0.0], [0.5, 1.0]]
    [tank]
    interior = [[0.0, 0.0], [2.0, 1.5]]
    [[structures]]
    name = "plate"
    '''
    w = ResultsWriter(folder, scene, 2, ["foot"])
    w.add_structure("plate", 5)
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 1, (200, 2))
    kind = np.r_[np.zeros(150), np.ones(30), 2 * np.ones(20)]
    for i in range(5):  # frames at t = 0, 0.25, ..., 1.0
        t = 0.25 * i
        for k in range(25):
            ts = t + 0.01 * k
            nodes = np.c_[1.0 + 0.05 * np.sin(ts) * np.linspace(0, 1, 5) ** 2, np.linspace(0, 0.5, 5)]
            w.structure("plate", ts, nodes, nodes[-1] - [1.0, 0.5], 0.5, 90.0)
            w.probe(ts, [100.0 * ts])
        w.frame(t, pos + 0.01 * i, np.zeros((200, 2)), 1000 * pos[:, 1], kind)
    (folder / "ready").touch()
    while not (folder / "go").exists():
        time.sleep(0.05)
    w.close("completed")
""")


def test_plot_of_a_run_in_progress(tmp_path, mpsfem):
    """A writer process holds results.h5 open (status "running"); plotting reads what it flushed."""
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    folder = tmp_path / "live"
    proc = subprocess.Popen([sys.executable, str(script), str(folder)])
    try:
        t0 = time.time()
        while not (folder / "ready").exists():
            assert proc.poll() is None and time.time() - t0 < 60
            time.sleep(0.05)
        with h5py.File(folder / "results.h5", "r", locking=False) as f:
            assert f.attrs["status"] == "running"
        rc, out, err = mpsfem("plot", folder)
        assert rc == 0, err
        assert "still in progress" in err
        names = {p.name for p in _written(out)}
        # a coupled scene: the paper's times within the run (0.5, 0.75, 1 s)
        assert {"snapshot_00_t0.5000.png", "snapshot_01_t0.7500.png", "snapshot_02_t1.0000.png"} <= names
        for n in ("tip_displacement.png", "R_theta.png", "tip_trajectory.png", "probes.png", "animation.gif"):
            assert n in names
        assert "surge_front.png" not in names  # not a dam break
    finally:
        (folder / "go").touch()
        proc.wait(timeout=60)
    assert proc.returncode == 0


def test_partial_datasets_are_cut_or_skipped(tmp_path):
    """Series of unequal length (a writer between two resizes) and an incomplete frame."""
    path = tmp_path / "results.h5"
    with h5py.File(path, "w") as f:
        f.attrs["status"] = "running"
        f.attrs["scene"] = "[scene]\nname = 'x'\nt_end = 1.0\n"
        g = f.create_group("structure/beam")
        g["time"] = np.arange(10.0)
        g["nodes"] = np.zeros((9, 3, 2))
        g["tip"] = np.zeros((9, 2))
        g["R"] = np.ones(10)
        g["theta"] = np.zeros(10)
        fr = f.create_group("fluid/frames/000000")
        fr.attrs["time"] = 0.0
        for k, v in (("position", np.zeros((4, 2))), ("pressure", np.zeros(4)), ("kind", np.zeros(4, "i1"))):
            fr[k] = v
        part = f.create_group("fluid/frames/000001")
        part.attrs["time"] = 0.1
        part["position"] = np.zeros((4, 2))  # pressure and kind not written yet
    with plots.open_results(path) as f:
        s = plots.structure_series(f)["beam"]
        assert {len(v) for k, v in s.items() if k != "reference"} == {9}
        assert plots.frame_index(f) == [(0.0, "000000")]


def test_plot_bad_input(tmp_path, mpsfem, monkeypatch):
    rc, out, err = mpsfem("plot", tmp_path / "nothing")
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "no results.h5" in err and "Traceback" not in err
    rc, _, err = mpsfem("plot", tmp_path, "--times", "0.1,abc")
    assert rc == 2 and len(err.strip().splitlines()) == 1
    monkeypatch.setattr(plots, "have_matplotlib", lambda: False)
    rc, out, err = mpsfem("plot", tmp_path)
    assert rc == 2 and "matplotlib is not installed" in err and len(err.strip().splitlines()) == 1


# --------------------------------------------------------------------------- options and style
@pytest.fixture(scope="module")
def plate_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pv") / "pv"
    assert cli.main(["run", "plate_vibration", "--out", str(out), "--quiet", "--set", "scene.t_end=0.3"]) == 0
    return out


def test_plot_formats_and_dpi(dam_break_run, mpsfem):
    from PIL import Image

    for fmt, magic in (("svg", b"<svg"), ("pdf", b"%PDF")):
        rc, out, err = mpsfem("plot", dam_break_run, "--format", fmt, "--no-animation", "--times", "0.05")
        assert rc == 0, err
        files = _written(out)
        assert files and all(p.suffix == "." + fmt for p in files)
        for p in files:
            head = p.read_bytes()[:400]
            assert magic in head, p
    sizes = {}
    for dpi in (50, 100):
        rc, out, err = mpsfem("plot", dam_break_run, "--dpi", dpi, "--no-animation", "--times", "0.05")
        assert rc == 0, err
        with Image.open(dam_break_run / "plots" / "probes.png") as im:
            sizes[dpi] = im.size
    assert sizes[100][0] == 2 * sizes[50][0] and sizes[100][1] == 2 * sizes[50][1]  # a fixed figure size in inches
    for bad in (["--format", "jpg"], ["--dpi", "0"], ["--magnify", "-2"]):
        rc, out, err = mpsfem("plot", dam_break_run, *bad)
        assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and bad[0] in err


def test_one_viridis_scale_for_snapshots_and_animation(dam_break_run, mpsfem, monkeypatch):
    seen = []
    original = plots.draw_particles

    def spy(ax, fig, frame, spacing, norm, cmap, *rest):
        seen.append((norm.vmin, norm.vmax, cmap.name))
        return original(ax, fig, frame, spacing, norm, cmap, *rest)

    monkeypatch.setattr(plots, "draw_particles", spy)
    rc, out, err = mpsfem("plot", dam_break_run, "--times", "0.02,0.09")
    assert rc == 0, err
    assert len(seen) == 2 + 2 + 11  # two snapshots, their panels, 11 animation frames
    assert len(set(seen)) == 1, set(seen)
    vmin, vmax, cmap = seen[0]
    assert cmap == "viridis"
    assert vmin <= 0.0 < vmax and vmax > 100.0  # hydrostatic-scale pressures of the dam break


def _figures_saved(monkeypatch):
    """Capture every figure as it is saved: {file name: figure drawn}."""
    figs = {}
    original = plots._save

    def spy(fig, path):
        fig.canvas.draw()
        figs[Path(path).stem] = fig
        return original(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    return figs


def test_no_offset_notation(plate_run, mpsfem, monkeypatch):
    """R of the vibrating plate stays within a few micrometres of 3 m: matplotlib's default
    would label that axis '+2.99999' offsets; every axis shows plain values."""
    figs = _figures_saved(monkeypatch)
    rc, _, err = mpsfem("plot", plate_run)
    assert rc == 0, err
    with h5py.File(plate_run / "results.h5", "r") as f:
        R = f["structure/plate/R"][()]
    assert R.max() - R.min() < 1e-3 * R.max()  # the case where an offset would be used
    for name, fig in figs.items():
        for ax in fig.axes:
            for axis in (ax.xaxis, ax.yaxis):
                assert axis.get_major_formatter().get_offset() == "", (name, axis)


def test_magnify_scales_the_drawn_deflection(plate_run, mpsfem, monkeypatch):
    with h5py.File(plate_run / "results.h5", "r") as f:
        nodes = f["structure/plate/nodes"][()]
        root, direction, length = (f["structure/plate"].attrs[k] for k in ("root", "direction", "length"))
    ref_tip = root + length * direction
    tips = {}
    for m in (1, 25):
        figs = _figures_saved(monkeypatch)
        rc, _, err = mpsfem("plot", plate_run, "--magnify", m)
        assert rc == 0, err
        ax = figs["structure_shapes"].axes[0]
        tips[m] = np.array([[ln.get_xdata()[-1], ln.get_ydata()[-1]] for ln in ax.get_lines()])
        if m != 1:
            assert f"deflection x {m}" in ax.get_title()
    deflection = tips[1] - ref_tip
    assert np.abs(deflection).max() > 1e-3  # the plate does bend
    np.testing.assert_allclose(tips[25] - ref_tip, 25 * deflection, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tips[1][-1], nodes[-1, -1], atol=1e-12)  # unmagnified: the true shape

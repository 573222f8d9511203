"""The last step lands on t_end without a sliver step (fluid runs and coupling windows)."""
import h5py
import numpy as np
import pytest

from mpsfem import cli
from coupler.runs.fluid import landing_dt
from coupler.schemes.coupling import Coupling
from coupler.schemes.settings import Settings


@pytest.mark.parametrize("t_end,dt", [(0.1, 0.00099), (0.1, 0.001), (1.0, 0.3), (0.25, 0.1), (0.05, 0.07)])
def test_landing_dt_has_no_sliver(t_end, dt):
    t, steps = 0.0, []
    while t < t_end - 1e-12:
        h = landing_dt(dt, t_end - t)
        assert 0 < h <= dt * (1 + 1e-12)
        steps.append(h)
        t += h
    assert t == pytest.approx(t_end, abs=1e-12)
    assert steps[-1] >= 0.5 * min(dt, t_end) * (1 - 1e-12)  # never a small fraction of a step
    if len(steps) >= 2 and steps[-1] < dt * (1 - 1e-9):
        assert steps[-1] == pytest.approx(steps[-2], rel=1e-12)  # the remainder is split evenly


def _zero_share(g):
    kind, p = g["kind"][()], g["pressure"][()]
    return float((p[kind == 0] == 0.0).mean())


def test_final_frame_pressure_like_its_neighbours(tmp_path):
    """t_end = 0.1 s with dt = 9.9e-4 s: the old last step was 1e-5 s and left 36 % of the fluid
    at p = 0 against 13 % in the frames before; now the last two steps are 5e-4 s each."""
    out = tmp_path / "db"
    rc = cli.main(["run", "dam_break", "--out", str(out), "--quiet", "--set", "fluid.spacing=0.02",
                   "--set", "fluid.dt=0.00099", "--set", "scene.t_end=0.1", "--set", "scene.output_interval=0.01"])
    assert rc == 0
    with h5py.File(out / "results.h5", "r") as f:
        frames = f["fluid/frames"]
        names = sorted(frames)
        assert frames[names[-1]].attrs["time"] == pytest.approx(0.1, abs=1e-12)
        shares = [_zero_share(frames[n]) for n in names[-4:]]
        t = f["probes/right_wall/time"][()]
    before = np.mean(shares[:3])
    assert 0.05 < before < 0.3  # the free surface: a real share to compare with
    assert abs(shares[-1] - before) < 0.04, shares
    last = np.diff(t)[-2:]
    assert last == pytest.approx([5e-4, 5e-4], rel=1e-6)


def test_coupling_windows_share_the_remainder():
    c = Coupling(Settings(k=10, dt_fluid=2e-4, t_end=0.0201), None, None)
    spans = [c.window_span(w) for w in range(c.n_windows)]
    assert c.n_windows == 11
    starts, lengths = np.array(spans).T
    np.testing.assert_allclose(starts[1:], np.cumsum(lengths)[:-1], atol=1e-15)  # contiguous
    assert starts[-1] + lengths[-1] == pytest.approx(0.0201, abs=1e-15)
    np.testing.assert_allclose(lengths[:9], 0.002, rtol=1e-12)
    np.testing.assert_allclose(lengths[9:], 0.00105, rtol=1e-9)  # not 0.002 and then 0.0001
    whole = Coupling(Settings(k=10, dt_fluid=2e-4, t_end=0.02), None, None)
    assert whole.n_windows == 10
    np.testing.assert_allclose([whole.window_span(w)[1] for w in range(10)], 0.002, rtol=1e-9)

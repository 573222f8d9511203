"""benchmarks/seed_report.py on a synthetic results.h5 (no simulation)."""
import importlib.util
from pathlib import Path

import h5py
import numpy as np

SPEC = importlib.util.spec_from_file_location(
    "seed_report", Path(__file__).resolve().parents[2] / "benchmarks" / "seed_report.py")
seed_report = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(seed_report)


def _write(path, t_end=10.0):
    t = np.arange(0.0, t_end + 1e-9, 0.002)
    L = 3.0
    phi = np.radians(35.0) * np.exp(-((t - 1.0) / 0.4) ** 2)       # chord rotation, peak at 1 s
    shrink = 0.05 * np.sin(phi) ** 2                                 # R 5 % shorter at most
    R = L * (1.0 - shrink)
    theta = 90.0 - np.degrees(phi)
    tip = np.c_[R * np.sin(phi), R * np.cos(phi) - L]
    with h5py.File(path, "w") as f:
        f.attrs.update(status="finished", n_particles=100, n_fluid=80, n_structure_particles=20,
                       wall_time=123.0, scene="")
        g = f.create_group("structure/window")
        for k, v in dict(time=t, tip=tip, R=R, theta=theta).items():
            g[k] = v
        w = f.create_group("coupling/windows")
        w["t"] = t[1:]
        w["wall"] = np.full(len(t) - 1, 0.01)


def test_seed_summary_finds_peak_return_and_settling(tmp_path):
    _write(tmp_path / "results.h5")
    s = seed_report.seed_summary(tmp_path)
    assert abs(s["t_peak_tip"] - 1.0) < 0.003 and abs(s["t_min_theta"] - 1.0) < 0.003
    assert abs(s["min_theta"] - 55.0) < 0.01
    assert abs(s["max_R_shrink_pct"] - 100 * 0.05 * np.sin(np.radians(35)) ** 2) < 1e-4
    assert s["return_pct_of_peak"] < 1e-3 and 3.0 <= s["t_return"] <= 5.0
    assert s["settle_tip_x_range"] < 1e-9
    assert abs(s["wall_per_sim_s"] - 5.0) < 1e-6
    assert "4.54" in seed_report.markdown([s])


def test_seed_summary_partial_run(tmp_path):
    _write(tmp_path / "results.h5", t_end=2.0)
    s = seed_report.seed_summary(tmp_path / "results.h5")
    assert s["t_reached"] == 2.0 and "t_return" not in s and "settle_mean_tip_abs" not in s

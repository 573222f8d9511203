"""Every built-in scene, coarsened to a run of a second or so, against numbers stored from the
pre-refactor code (as scikit-fem and SPHinXsys keep their examples as regression tests).

Each scene runs in this process through ``mpsfem.cli.main(["run", NAME, "--set", ...,
"--single-process"])`` with the overrides of ``COARSE`` (coarser spacing, shorter t_end; the
elastic window's water column starts against the window, so that the window is loaded from the
first coupling window instead of after 0.5 s of flow). ``measure`` reads back from results.h5:
the step count and end time; from the last particle frame the largest fluid pressure, the mean
height of the fluid and its largest speed; the last pressure of every probe; the last tip position
of every structure; the last coupling window's load.

How STORED was made: by this file's ``__main__`` run on the pre-refactor code (commit 8a9b005,
whose command line was ``coupler.cli``), from a worktree OLD of that commit:

    cd OLD && PYTHONPATH=OLD python NEW/tests/app/test_builtin_scenes.py coupler.cli

which prints the table below (``python tests/app/test_builtin_scenes.py`` prints it for this
tree). The tolerance is rel 1e-9: the refactor keeps results bitwise, so any change of the
numerics, a default or the output shows here.
"""
import importlib
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest

COARSE = {
    "cantilever_elastica": [],
    "dam_break": ["fluid.spacing=0.02", "scene.t_end=0.1"],
    "dam_break_ko": ["fluid.spacing=0.0146", "scene.t_end=0.08"],
    "dam_break_3d": ["fluid.spacing=0.025", "scene.t_end=0.05"],
    "dam_break_plate": ["scene.t_end=0.3"],
    "dam_break_plate_3d": ["scene.t_end=0.3"],
    "elastic_window": ["fluid.spacing=0.075", "fluid.dt=5e-4", "fluid.regions.0.box=[[2.0, 0.0], [5.0, 3.0]]",
                       "scene.t_end=0.05", "scene.output_interval=0.025"],
    "hydrostatic": ["fluid.spacing=0.03", "scene.t_end=0.1"],
    "hydrostatic_3d": ["fluid.spacing=0.05", "scene.t_end=0.05", "scene.output_interval=0.025"],
    "kleefsman_box_3d": ["fluid.spacing=0.05", "tank.interior=[[-0.03, 0.0, 0.0], [3.22, 1.0, 1.0]]",  # 65 x 20
                         "scene.t_end=0.05", "scene.output_interval=0.025"],
    "plate_vibration": ["scene.t_end=0.1"],
    "walhorn_obstacle": ["fluid.spacing=0.006", "fluid.dt=5e-4", "scene.t_end=0.16"],   # see STORED_LATER
    "walhorn_obstacle_3d": ["fluid.spacing=0.006", "fluid.dt=5e-4", "scene.t_end=0.16",    # 4 particles across
                            "tank.interior=[[0.0, 0.0, 0.0], [0.584, 0.024, 0.4]]", "structures.0.width=0.024",
                            "fluid.regions.0.box=[[0.0, 0.0, 0.0], [0.146, 0.024, 0.292]]"],
}

# printed by the pre-refactor code (commit 8a9b005) as the module docstring says; do not edit by hand
STORED = {
    'cantilever_elastica': {'steps': 10, 't_final': 1.0, 'tip_beam': [-0.5549809196341454, -0.8108023355302165]},
    'dam_break': {'steps': 109, 't_final': 0.1, 'p_max': 3277.697841567675, 'y_mean': 0.1688654231378416,
                  'speed_max': 1.8254209673716855, 'probe_right_wall': 0.0},
    'dam_break_ko': {'steps': 102, 't_final': 0.08, 'p_max': 2285.5539950514735, 'y_mean': 0.1257176090400372,
                     'speed_max': 1.4938831171738565, 'probe_right_wall': 0.0},
    'dam_break_plate': {'steps': 300, 't_final': 0.3, 'p_max': 5429.452918729903, 'y_mean': 0.09392615772222905,
                        'speed_max': 2.9168684639388593, 'probe_plate_foot': 4497.4251055128,
                        'tip_plate': [0.00536540524697325, -4.4057409003197164e-05], 'load': -540.6236579901737},
    'elastic_window': {'steps': 100, 't_final': 0.049999999999999996, 'p_max': 19846.258512986453,
                       'y_mean': 1.4907910374072315, 'speed_max': 1.1069697600632105, 'probe_left_wall_bottom': 0.0,
                       'probe_window_foot_left': 7607.174565174747,
                       'tip_window': [-9.869603024563215e-05, 3.823762571357164e-07], 'load': -7604.887939296994},
    'hydrostatic': {'steps': 65, 't_final': 0.1, 'p_max': 2906.4933886050794, 'y_mean': 0.14943954691799421,
                    'speed_max': 0.021599239510671067, 'probe_bottom': 3029.1238327464257,
                    'probe_mid_depth': 1514.9747004939215},
    'plate_vibration': {'steps': 50, 't_final': 0.1, 'tip_plate': [0.05038458384842861, -0.0005264684407066448]},
}

# walhorn_obstacle to 0.2 s (stored above from 8a9b005 until 2026-12-22) ends after the impact, where the flow
# amplifies round-off: a change of 1e-10 in the beam's Newton tolerance moves its last p_max by 90 %, and the
# numpy 2.4 / scipy 1.17 of that day moved it from 6128 to 5180 Pa on the unchanged code. It now runs to 0.16 s,
# held to rel 1e-6 as the 3D scenes; but the fluid's own round-off is amplified before that: the coarsest AMG
# level's LU of 2026-12-23 (fluid_mps.amg.coarse_factor, which replaced LAPACK's inverse because that rounded
# differently with the number of BLAS threads) moved p_max 9589 -> 6093 Pa and the load -313 -> -161 N/m. So
# these numbers hold the code's arithmetic bit for bit, not a physical tolerance; stored from that commit
STORED_LATER = {
    'walhorn_obstacle': {'steps': 320, 't_final': 0.16, 'p_max': 6093.176599018116, 'y_mean': 0.0840295813577544,
                         'speed_max': 3.5014653992836156,
                         'tip_obstacle': [0.0032931420447108567, -4.47922111575757e-05], 'load': -161.05314473962488},
}

# the 3D scenes came after the refactor: their numbers are from the commit that added them (2D unaffected),
# held to rel 1e-6, not 1e-9: the 3D kernels are still being made faster, and a change of the summation
# order (the AMG-CG's, 42c61f0) moves their digits at 1e-9 (p_max 1794.56998942 -> 1794.56999202). The two
# coupled plate scenes are from the commit that gave the plate its membrane (2026-12-22; a rayleigh alpha1 of
# 1e-9 moves their numbers by less than 1e-10); kleefsman_box_3d from the commit that added it (2026-12-23)
STORED_3D = {
    'dam_break_3d': {'steps': 44, 't_final': 0.05, 'p_max': 1794.5699894207387, 'y_mean': 0.19075889009359953,
                     'speed_max': 0.8290521048916526, 'probe_right_wall': 0.0},
    'dam_break_plate_3d': {'steps': 300, 't_final': 0.3, 'p_max': 3110.160412618982, 'y_mean': 0.09066508704411008,
                           'speed_max': 2.9769361990552348, 'probe_plate_foot': 2305.761813800424,
                           'tip_plate': [0.005277542601463457, 3.0816260825015267e-06], 'load': -32.20394651008652},
    'hydrostatic_3d': {'steps': 21, 't_final': 0.05, 'p_max': 3134.718415153211, 'y_mean': 0.14896447914176636,
                       'speed_max': 0.0908024790999946, 'probe_bottom': 3268.1889073584866,
                       'probe_mid_depth': 1590.52356979225},
    'kleefsman_box_3d': {'steps': 29, 't_final': 0.05, 'p_max': 7066.326504377979, 'y_mean': 0.2688801493835147,
                         'speed_max': 0.9538164343254566, 'probe_P1': 0.0, 'probe_P2': 0.0, 'probe_P3': 0.0,
                         'probe_P4': 0.0, 'probe_P5': 0.0, 'probe_P6': 0.0, 'probe_P7': 0.0, 'probe_P8': 0.0},
    'walhorn_obstacle_3d': {'steps': 320, 't_final': 0.16, 'p_max': 3531.2138504031964, 'y_mean': 0.08232474046579265,
                            'speed_max': 3.1129002449453047,
                            'tip_obstacle': [0.0012070157585039084, 7.5094739214796405e-06],
                            'load': -2.474048982935648},
}
STORED.update(STORED_3D)
STORED.update(STORED_LATER)
REL = {name: 1e-6 for name in (*STORED_3D, *STORED_LATER)}


def measure(main, name, out) -> dict:
    """Run the scene NAME coarsened by COARSE through the command line ``main`` into ``out``; its numbers."""
    argv = ["run", name, "--out", str(out), "--quiet", "--single-process"]
    for o in COARSE[name]:
        argv += ["--set", o]
    assert main(argv) == 0
    got = {}
    with h5py.File(Path(out) / "results.h5", "r") as f:
        got["steps"] = int(f.attrs["steps"])
        got["t_final"] = float(f.attrs["t_final"])
        if "fluid/frames" in f:
            last = f["fluid/frames"][sorted(f["fluid/frames"])[-1]]
            fluid = last["kind"][()] == 0
            got["p_max"] = float(last["pressure"][()][fluid].max())
            got["y_mean"] = float(last["position"][()][fluid, -1].mean())  # the vertical axis (z in 3D)
            vel = last["velocity"][()][fluid]
            got["speed_max"] = float((np.hypot(*vel.T) if vel.shape[1] == 2 else np.linalg.norm(vel, axis=1)).max())
        for probe in f.get("probes", {}):
            got[f"probe_{probe}"] = float(f[f"probes/{probe}/pressure"][-1])
        for st in f.get("structure", {}):
            tip = f[f"structure/{st}/tip"][-1]
            got[f"tip_{st}"] = [float(tip[0]), float(tip[1] if len(tip) == 2 else tip[2])]  # x and the vertical
        if "coupling/windows" in f:
            got["load"] = float(f["coupling/windows/load"][-1])
    return got


def test_every_builtin_scene_has_stored_numbers():
    from mpsfem.scene import builtin_scenes

    assert sorted(builtin_scenes()) == sorted(STORED) == sorted(COARSE)


@pytest.mark.parametrize("name", sorted(COARSE))
def test_builtin_scene_matches_stored_numbers(name, tmp_path):
    from mpsfem.cli import main

    got = measure(main, name, tmp_path / name)
    want = STORED[name]
    assert sorted(got) == sorted(want)
    assert got["steps"] == want["steps"]
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=REL.get(name, 1e-9), abs=1e-300), key


if __name__ == "__main__":
    cli = importlib.import_module(sys.argv[1] if len(sys.argv) > 1 else "mpsfem.cli")
    with tempfile.TemporaryDirectory() as tmp:
        table = {n: measure(cli.main, n, Path(tmp) / n) for n in COARSE}
    print("STORED = {")
    for n, nums in table.items():
        line, lead = f"    {n!r}: {{", " " * (len(repr(n)) + 7)
        for i, (k, v) in enumerate(nums.items()):
            item = f"{k!r}: {v!r}" + ("}," if i == len(nums) - 1 else ",")
            if len(line) + len(item) > 118:
                print(line.rstrip())
                line = lead
            line += item + " "
        print(line.rstrip())
    print("}")

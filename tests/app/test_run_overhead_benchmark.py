"""benchmarks/run_overhead.py's bare loop takes the steps of ``mpsfem run`` (FluidRun).

Its interleaved measurement steps a bare solver and a FluidRun alternately and refuses to report
when their particles differ. After FluidRun's last step began to land on t_end without a sliver
(``coupler.runs.fluid.landing_dt``) the bare loop still took ``min(dt, t_end - t)``, so the two
parted at the last step and the script stopped with "a and b took different steps"; this test
failed on that code.
"""
import importlib.util
from pathlib import Path

from mpsfem.scene import load_scene


def _script():
    spec = importlib.util.spec_from_file_location(
        "run_overhead", Path(__file__).resolve().parents[2] / "benchmarks" / "run_overhead.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_bare_loop_and_fluidrun_take_the_same_steps(tmp_path):
    ro = _script()
    # 0.1 s at 0.02 m: the auto dt leaves between one and two steps' worth at the end (the landing rule acts)
    sc = load_scene("dam_break", ["fluid.spacing=0.02", "scene.t_end=0.1"])
    a, b, b_fixed, a_setup, steps = ro.interleaved(sc, str(tmp_path))   # raises SystemExit when they differ
    assert steps == ro.bare_loop(sc) > 10

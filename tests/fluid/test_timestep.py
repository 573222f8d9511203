"""One rule for ``fluid.dt = "auto"`` (issue 24 item 1; docs/method.md, "The time step").

* The dt a coupled scene fixes when it is read equals the first step a fluid-only run of the same
  fluid takes (MPSSolver.stable_dt at t = 0), for every built-in scene with a fluid. Before, the
  parser took the water column as H in sqrt(2 g H) and the solver the particle domain: the parser's
  dt was 1.42-1.69 times the solver's (dam_break_plate: 0.00143 s against 0.000922 s).
* A coupled run whose flow passes the Courant limit stops as "diverged" (exit 3) naming fluid.dt,
  coupling.k and the Courant number reached, instead of stepping on silently.
"""
import h5py
import pytest

from adapters.spec import Scene
from coupler.runs.fluid import build_solver
from fluid_mps.timestep import COURANT_LIMIT, auto_dt, courant_number
from mpsfem.scene import builtin_scenes, load_scene


def _fluid_scenes():
    return sorted(n for n in builtin_scenes() if "fluid" in load_scene(n))


def _solver_first_dt(sc: dict) -> float:
    """The step a fluid-only run of this scene's fluid takes first (its particles at rest)."""
    solver = build_solver(Scene.coerce(sc))
    return solver.stable_dt(sc["fluid"]["courant"])


@pytest.mark.parametrize("name", _fluid_scenes())
def test_parser_auto_dt_is_the_solvers_first_step(name):
    """A coupled scene's dt = "auto" is the solver's; a fluid-only scene's parser rule gives the same."""
    base = load_scene(name)
    if "coupling" in base:  # the built-in coupled scenes fix fluid.dt: ask for the auto one
        sc = load_scene(name, ['fluid.dt="auto"'])
        parsed = sc["fluid"]["dt"]
        assert sc["structure"]["dt"] == pytest.approx(sc["coupling"]["k"] * parsed, rel=1e-12)
    else:
        from mpsfem.scene import initial_auto_dt

        sc = base
        parsed = initial_auto_dt(sc)
    assert parsed == pytest.approx(_solver_first_dt(sc), rel=1e-12), name


def test_auto_dt_rule():
    """C l0 / max(u_max, u_ref), capped by 0.2 l0^2 / nu; the Courant number is u dt / l0."""
    assert auto_dt(0.01, 0.2, 0.0, 2.0) == pytest.approx(0.001)
    assert auto_dt(0.01, 0.2, 4.0, 2.0) == pytest.approx(0.0005)
    assert auto_dt(0.01, 0.2, 0.0, 2.0, viscosity=1.0) == pytest.approx(2e-5)
    assert courant_number(4.0, 0.0005, 0.01) == pytest.approx(0.2)
    assert COURANT_LIMIT == 0.5


def test_coupled_run_past_the_courant_limit_stops(tmp_path, monkeypatch, capsys):
    """dam_break_plate with fluid.dt = 0.003 s, accepted when read (Courant 0.47 for the water column's
    sqrt(2 g H) = 2.8 m/s at l0 = 0.02 m): the collapsing column's front passes u dt / l0 = 0.5 near
    t = 0.24 s. The code before went on to t_end as "completed" without a word; now the run stops as
    diverged with the reason, the window past the limit recorded."""
    from mpsfem.cli import main

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "fast"
    argv = ["run", "dam_break_plate", "--single-process", "--quiet", "--out", str(out),
            "--set", "fluid.dt=0.003", "--set", "scene.t_end=0.3", "--set", "scene.output_interval=0.3"]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 3, err
    assert "Courant number" in err and "fluid.dt" in err and "coupling.k" in err, err
    with h5py.File(out / "results.h5") as f:
        assert f.attrs["status"] == "diverged"
        message = f.attrs["message"]
        message = message.decode() if isinstance(message, bytes) else message
        assert "passed the limit 0.5" in message
        assert float(f.attrs["t_final"]) < 0.3

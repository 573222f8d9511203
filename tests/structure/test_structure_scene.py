"""Structure scenes: [[structures]] / [structure] keys, errors with exit code 2, structure-only runs
through `mpsfem run`, the /structure/<name> datasets of results.h5 and the structure verify cases."""
import math

import h5py
import numpy as np
import pytest

from mpsfem import cli

from mpsfem import verify
from mpsfem.analysis import crossing_frequency
from mpsfem.scene import SceneError, builtin_scenes, load_scene, markdown, parse_toml, resolve, to_toml

STRIP = """
[scene]
name = "strip"
t_end = {t_end}

[structure]
dt = {dt}
{structure}

[[structures]]
name = "strip"
root = [0.0, 0.0]
direction = [1.0, 0.0]
length = 1.0
thickness = 0.01
density = 1000.0
youngs_modulus = 1.2e9
elements = 10
{extra}

[[structures.loads]]
kind = "tip_force"
force = {force}
ramp_time = {ramp}
"""


def _scene(tmp_path, name="s.toml", t_end=0.1, dt=0.01, structure="", extra="", force="[0.0, -10.0]", ramp=0.0,
           tail=""):
    p = tmp_path / name
    p.write_text(STRIP.format(t_end=t_end, dt=dt, structure=structure, extra=extra, force=force, ramp=ramp) + tail)
    return p


def _cli(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _series(path, name):
    with h5py.File(path, "r") as f:
        g = f[f"structure/{name}"]
        return {k: g[k][()] for k in g}, dict(f.attrs)


# ------------------------------------------------------------------------------------------ scene keys
def test_builtin_structure_scenes_load_and_round_trip():
    names = builtin_scenes()
    for n in ("cantilever_elastica", "plate_vibration"):
        assert n in names
        sc = load_scene(n)
        assert "fluid" not in sc and sc["structures"]
        assert resolve(parse_toml(to_toml(sc), "round trip")) == sc
    st = load_scene("plate_vibration")["structures"][0]
    got = (st["length"], st["thickness"], st["youngs_modulus"], st["density"], st["elements"])
    assert got == (3.0, 0.15, 1e9, 2700.0, 60)


def test_fluid_scenes_resolve_without_structure_keys():
    sc = load_scene("hydrostatic")
    assert "structures" not in sc and "structure" not in sc


def test_structure_defaults(tmp_path):
    sc = load_scene(str(_scene(tmp_path)))
    st, p = sc["structures"][0], sc["structure"]
    assert st["kind"] == "beam" and st["geometry"] == "corotational" and st["rayleigh"] == [0.0, 0.0]
    assert st["poisson_ratio"] == 0.3 and st["plane_strain"] is False
    assert st["loads"] == [{"kind": "tip_force", "force": [0.0, -10.0], "ramp_time": 0.0, "release_time": "never"}]
    assert p["integrator"] == "newmark" and (p["beta"], p["gamma"]) == (0.25, 0.5) and p["static"] is False


def test_set_overrides_reach_structures_and_their_loads(tmp_path):
    sc = load_scene(str(_scene(tmp_path)), ["structures.0.density=50", "structures.0.rayleigh=[0.1, 0.002]",
                                            "structures.0.loads.0.force=[1.0, 2.0]", "structure.integrator=\"hht\""])
    st = sc["structures"][0]
    assert st["density"] == 50.0 and st["rayleigh"] == [0.1, 0.002]
    assert st["loads"][0]["force"] == [1.0, 2.0] and sc["structure"]["integrator"] == "hht"
    with pytest.raises(SceneError) as e:
        load_scene(str(_scene(tmp_path)), ["structures.3.density=50"])
    assert "out of range" in e.value.reason


def test_docs_list_the_structure_keys():
    md = markdown()
    for key in ("## `[[structures]]`", "## `[[structures.loads]]`", "## `[structure]`", "`youngs_modulus`",
                "`release_time`", "`newton_max_iterations`", "`load_steps`"):
        assert key in md


BAD = [
    ("structures.0.youngs_modulus=-1.0", "structures.0.youngs_modulus", "must be > 0"),
    ("structures.0.youngs_modulus=0", "structures.0.youngs_modulus", "must be > 0"),
    ("structures.0.density=0.0", "structures.0.density", "must be > 0"),
    ("structures.0.thickness=-0.01", "structures.0.thickness", "must be > 0"),
    ("structures.0.length=0.0", "structures.0.length", "must be > 0"),
    ("structures.0.elements=0", "structures.0.elements", "must be > 0"),
    ("structures.0.elements=2.5", "structures.0.elements", "must be an integer"),
    ("structures.0.direction=[0.0, 0.0]", "structures.0.direction", "zero vector"),
    ("structures.0.poisson_ratio=0.5", "structures.0.poisson_ratio", "(-1, 0.5)"),
    ("structures.0.rayleigh=[-0.1, 0.0]", "structures.0.rayleigh", ">= 0"),
    ("structures.0.geometry=\"nonlinear\"", "structures.0.geometry", "must be one of"),
    ("structures.0.kind=\"shell\"", "structures.0.kind", "must be one of"),
    ("structures.0.loads.0.kind=\"wind\"", "structures.0.loads.0.kind", "must be one of"),
    ("structures.0.loads.0.value=3.0", "structures.0.loads.0.value", "does not apply"),
    ("structures.0.loads.0.ramp_time=-1.0", "structures.0.loads.0.ramp_time", ">= 0"),
    ("structures.0.bogus=1", "structures.0.bogus", "unknown key"),
]


@pytest.mark.parametrize("override, key, reason", BAD)
def test_bad_structure_keys_name_key_and_structure(tmp_path, override, key, reason):
    with pytest.raises(SceneError) as e:
        load_scene(str(_scene(tmp_path)), [override])
    assert e.value.key == key
    assert reason in e.value.reason
    assert 'structure "strip"' in e.value.reason


@pytest.mark.parametrize("command", ["validate", "run"])
def test_scene_error_is_one_line_with_exit_code_2(tmp_path, capsys, command):
    p = _scene(tmp_path)
    rc, out, err = _cli(capsys, command, p, "--set", "structures.0.youngs_modulus=-1.0", *(
        ["--out", tmp_path / "o", "--quiet"] if command == "run" else []))
    assert rc == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert "structures.0.youngs_modulus" in lines[0] and 'structure "strip"' in lines[0]
    assert not (tmp_path / "o" / "results.h5").exists()


def test_structure_outside_the_tank(tmp_path):
    tank = "\n[tank]\ninterior = [[0.0, 0.0], [0.8, 0.5]]\n"
    with pytest.raises(SceneError) as e:  # free end at x = 1.0 > 0.8
        load_scene(str(_scene(tmp_path, tail=tank)))
    assert e.value.key == "structures.0.length" and "outside the tank" in e.value.reason
    assert 'structure "strip"' in e.value.reason
    with pytest.raises(SceneError) as e:
        load_scene(str(_scene(tmp_path, tail=tank)), ["structures.0.root=[-0.1, 0.0]"])
    assert e.value.key == "structures.0.root"
    sc = load_scene(str(_scene(tmp_path, tail=tank)), ["structures.0.length=0.8"])  # tip on the wall: inside
    assert sc["tank"]["interior"][1][0] == 0.8


def test_scene_needs_fluid_or_structures_and_unique_names(tmp_path):
    p = tmp_path / "empty.toml"
    p.write_text('[scene]\nname = "e"\nt_end = 1.0\n')
    with pytest.raises(SceneError) as e:
        load_scene(str(p))
    assert e.value.key == "fluid"
    text = _scene(tmp_path).read_text()
    twice = text + text[text.index("[[structures]]"):]
    p.write_text(twice)
    with pytest.raises(SceneError) as e:
        load_scene(str(p))
    assert e.value.key == "structures.1.name" and "unique" in e.value.reason
    p.write_text(text + "\n[[probes]]\nname = \"p\"\nposition = [0.0, 0.0]\n")
    with pytest.raises(SceneError) as e:
        load_scene(str(p))
    assert e.value.key == "probes"


def test_validate_structure_scene(capsys):
    rc, out, err = _cli(capsys, "validate", "plate_vibration")
    assert rc == 0
    assert "structure only" in out and "60 elements" in out
    assert "f1 1.639 Hz" in out  # Euler-Bernoulli of the seed plate (1.64 Hz)


# ------------------------------------------------------------------------------------------ runs
def test_dynamic_run_writes_the_structure_datasets(tmp_path, capsys):
    p = _scene(tmp_path, t_end=0.1, dt=0.01, force="[0.0, -200.0]", ramp=0.05)
    rc, _, err = _cli(capsys, "run", p, "--out", tmp_path / "o", "--quiet")
    assert rc == 0, err
    d, attrs = _series(tmp_path / "o" / "results.h5", "strip")
    assert attrs["status"] == "completed" and attrs["steps"] == 10
    nt, nn = 11, 11
    assert d["time"].shape == (nt,) and d["nodes"].shape == (nt, nn, 2) and d["tip"].shape == (nt, 2)
    assert d["R"].shape == (nt,) and d["theta"].shape == (nt,)
    np.testing.assert_allclose(d["time"], np.linspace(0.0, 0.1, nt), atol=1e-12)
    # root first and clamped; the free end is root + L direction + tip displacement
    np.testing.assert_allclose(d["nodes"][:, 0], 0.0, atol=1e-14)
    np.testing.assert_allclose(d["nodes"][:, -1], np.array([1.0, 0.0]) + d["tip"], atol=1e-14)
    np.testing.assert_allclose(d["nodes"][0, :, 0], np.linspace(0, 1, nn), atol=1e-14)
    chord = d["nodes"][:, -1] - d["nodes"][:, 0]
    np.testing.assert_allclose(d["R"], np.hypot(chord[:, 0], chord[:, 1]), rtol=1e-12)
    np.testing.assert_allclose(d["theta"], np.degrees(np.arctan2(chord[:, 1], chord[:, 0])), atol=1e-10)
    assert d["tip"][-1, 1] < -1e-3 and d["theta"][-1] < -0.1 and d["R"][-1] < 1.0  # bends down, R shrinks
    assert d["theta"][0] == 0.0 and d["R"][0] == 1.0
    # structure.xdmf: one polyline per output_interval (0.05 s default) and the last sample
    import xml.etree.ElementTree as ET

    grids = ET.parse(tmp_path / "o" / "structure.xdmf").getroot().find("Domain/Grid")
    times = [float(g.find("Time").get("Value")) for g in grids]
    np.testing.assert_allclose(times, [0.0, 0.05, 0.1], atol=1e-9)


def test_static_elastica_scene_through_the_cli(tmp_path, capsys):
    rc, _, err = _cli(capsys, "run", "cantilever_elastica", "--out", tmp_path / "ce", "--quiet")
    assert rc == 0, err
    d, attrs = _series(tmp_path / "ce" / "results.h5", "beam")
    assert attrs["status"] == "completed"
    np.testing.assert_allclose(d["load_factor"], np.arange(11) / 10, atol=1e-12)
    w, u = -d["tip"][-1, 1], -d["tip"][-1, 0]  # k = 10: Mattiasson (1981) 0.81061, 0.55500
    assert abs(w / 0.81061 - 1) < 0.005 and abs(u / 0.55500 - 1) < 0.005
    assert abs(d["theta"][-1] - math.degrees(math.atan2(-0.81061, 1 - 0.55500))) < 0.1


def test_set_density_changes_the_frequency(tmp_path):
    """f1 ~ sqrt(E I / (rho A)): a quarter of the density doubles f1 of the seed plate."""
    from coupler.runs.structure import run_structure

    sc = load_scene("plate_vibration", ["structures.0.density=675", "structures.0.elements=20", "scene.t_end=1.0"])
    res = run_structure(sc, tmp_path / "pv", quiet=True)
    assert res.status == "completed"
    d, _ = _series(tmp_path / "pv" / "results.h5", "plate")
    f = crossing_frequency(d["time"], d["tip"][:, 0])
    assert abs(f / (2 * 1.6385) - 1) < 0.01


def test_newton_failure_is_reported_and_earlier_output_kept(tmp_path, capsys):
    p = _scene(tmp_path, t_end=0.5, dt=0.01, structure="newton_max_iterations = 4\nnewton_bisections = 0",
               force="[0.0, -2.0e4]", ramp=0.2)
    rc, _, err = _cli(capsys, "run", p, "--out", tmp_path / "o", "--quiet")
    assert rc == 3
    assert "Traceback" not in err and 'structure "strip"' in err and "time step 2" in err
    d, attrs = _series(tmp_path / "o" / "results.h5", "strip")
    assert attrs["status"] == "diverged" and 'structure "strip"' in attrs["message"] and "t = 0.02" in attrs["message"]
    assert d["time"].tolist() == [0.0, 0.01]
    assert np.all(np.isfinite(d["nodes"]))


def test_static_failure_names_the_load_factor(tmp_path, capsys):
    p = _scene(tmp_path, structure="static = true\nload_steps = 1\nnewton_max_iterations = 1", force="[0.0, -2.0e3]")
    rc, _, err = _cli(capsys, "run", p, "--out", tmp_path / "o", "--quiet")
    assert rc == 3 and "load factor" in err and 'structure "strip"' in err
    d, attrs = _series(tmp_path / "o" / "results.h5", "strip")
    assert attrs["status"] == "diverged"
    assert d["time"][0] == 0.0 and np.all(np.isfinite(d["tip"]))


# ------------------------------------------------------------------------------------------ verify
def test_verify_lists_structure_cases(capsys):
    for name in ("structure", "cantilever_elastica", "plate_vibration"):
        assert name in verify.CASES
    for name in ("operators", "hydrostatic", "dam_break"):  # fluid cases untouched
        assert name in verify.CASES


def test_verify_structure_rows_convert_library_cases(monkeypatch):
    import structure_fem.verification as sv

    fake = [{"case": "a", "quantity": "w", "reference": 2.0, "computed": 2.002, "error": 1e-3, "tolerance": 5e-3,
             "pass": True},
            {"case": "b", "quantity": "f1", "reference": 1.0, "computed": 1.1, "error": 0.1, "tolerance": 0.01,
             "pass": False}]
    monkeypatch.setattr(sv, "cases", lambda: fake)
    rows = verify.case_structure()
    assert [r["case"] for r in rows] == ["structure", "structure"]
    assert rows[0]["quantity"] == "a: w" and rows[0]["pass"] is True
    assert abs(rows[0]["error"] - 1e-3) < 1e-12 and rows[1]["pass"] is False


def test_verify_scene_cases_pass():
    rows = verify.case_cantilever_elastica() + verify.case_plate_vibration()
    assert len(rows) == 9 + 3
    for r in rows:
        assert r["pass"], r
    f1 = [r for r in rows if r["quantity"].startswith("f1 [Hz] from")][0]
    assert abs(f1["computed"] - 1.6385) < 0.005
    zeta = [r for r in rows if "damping ratio" in r["quantity"]][0]
    assert abs(zeta["computed"] - 0.1287) < 0.002  # alpha2 omega1 / 2 = 0.13 with alpha2 = 0.025


@pytest.mark.parametrize("load, q", [
    ('kind = "pressure"\nvalue = 50.0\nface = "left"', 50.0),      # pushes the left (+y) face down
    ('kind = "gravity"\nacceleration = [0.0, -9.81]', 1000.0 * 0.01 * 9.81),
])
def test_static_distributed_loads_match_q_L4_over_8EI(tmp_path, capsys, load, q):
    text = _scene(tmp_path, structure="static = true", extra='geometry = "linear"').read_text()
    text = text[:text.index("[[structures.loads]]")] + "[[structures.loads]]\n" + load + "\n"
    p = tmp_path / "q.toml"
    p.write_text(text)
    rc, _, err = _cli(capsys, "run", p, "--out", tmp_path / "o", "--quiet")
    assert rc == 0, err
    d, _ = _series(tmp_path / "o" / "results.h5", "strip")
    EI = 1.2e9 * 0.01 ** 3 / 12
    assert abs(-d["tip"][-1, 1] / (q / (8 * EI)) - 1) < 0.005


def test_release_time_gives_free_vibration_about_the_undeformed_shape(tmp_path):
    """A tip force held until t = 0.05 s, then removed: afterwards the linear beam swings about 0."""
    from coupler.runs.structure import run_structure

    p = _scene(tmp_path, t_end=0.6, dt=0.002, extra='geometry = "linear"', force="[0.0, -5.0]", ramp=0.0)
    sc = load_scene(str(p), ["structures.0.loads.0.release_time=0.05", "structure.initial=\"static\""])
    assert run_structure(sc, tmp_path / "o", quiet=True).status == "completed"
    d, _ = _series(tmp_path / "o" / "results.h5", "strip")
    w = d["tip"][:, 1]
    w_static = -5.0 / (3 * 100.0)
    assert abs(w[0] / w_static - 1) < 1e-9          # starts in the static shape of the full load
    hold = d["time"] < 0.05 - 1e-9
    np.testing.assert_allclose(w[hold], w_static, rtol=1e-6)   # held: stays put
    free = d["time"] > 0.1
    assert abs(w[free].mean()) < 0.2 * abs(w_static)          # released: oscillates about 0
    assert w[free].max() > 0.8 * abs(w_static)

"""docs/architecture.md, "Write your own adapter" (a), run as written: the page's adapter code and
its entry point become a package on sys.path, a coupled scene runs with it in one process, and its
tip history matches the built-in linear beam's (the same equations, solved by structure_fem)."""
import re
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np

from adapters import registry

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "architecture.md"
SETS = ["scene.t_end=0.35", "structures.0.geometry=linear", "output.frames=false", "output.xdmf=false"]


def _section_a() -> str:
    text = DOC.read_text()
    start = text.index("### (a) In the same process")
    return text[start:text.index("### (b)", start)]


def _blocks(section: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", section, flags=re.S | re.M)


def _install(tmp_path, monkeypatch):
    """The page's package and entry point, found by importlib.metadata through sys.path."""
    section = _section_a()
    (code,) = _blocks(section, "python")
    (toml,) = _blocks(section, "toml")
    pkg = tmp_path / "my_beam"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "adapter.py").write_text(code)
    points = tomllib.loads(toml)["project"]["entry-points"][registry.GROUP]
    info = tmp_path / "my_beam-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-beam\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{registry.GROUP}]\n"
                                           + "".join(f"{k} = {v}\n" for k, v in points.items()))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "my_beam", raising=False)
    monkeypatch.delitem(sys.modules, "my_beam.adapter", raising=False)
    (name,) = points
    return name.partition(".")[2]


def _tip(out):
    with h5py.File(out / "results.h5") as f:
        return f["structure/plate/tip"][()], f.attrs["status"]


def test_the_pages_adapter_runs_a_coupled_scene_like_the_builtin_linear_beam(tmp_path, monkeypatch):
    from mpsfem.scene import load_scene
    from coupler.runs.coupled import run_coupled

    name = _install(tmp_path / "site", monkeypatch)
    assert name == "linear_cantilever"
    assert registry.adapters()["structure"][name] == "my_beam.adapter:LinearCantilever"
    mine = run_coupled(load_scene("dam_break_plate", SETS + [f"structure.adapter={name}"]), tmp_path / "mine",
                       quiet=True)
    beam = run_coupled(load_scene("dam_break_plate", SETS), tmp_path / "beam", quiet=True)
    assert mine.status == beam.status == "completed"
    tip_m, status = _tip(tmp_path / "mine")
    tip_b, _ = _tip(tmp_path / "beam")
    assert status == "completed" and tip_m.shape == tip_b.shape == (36, 2)
    peak = np.abs(tip_b[:, 0]).max()
    assert peak > 5e-3  # the water pushed the plate over millimetres
    # measured: 9e-14 m at a 9.4 mm peak (the page quotes it); round-off of two linear solvers
    assert np.abs(tip_m - tip_b).max() < 1e-9 * peak


def test_the_pages_adapter_saves_and_restores_a_step_exactly(tmp_path, monkeypatch):
    from mpsfem.scene import load_scene
    from coupler.runs.coupled import participant_configs

    name = _install(tmp_path / "site", monkeypatch)
    a = registry.create("structure", name)
    _, scfg = participant_configs(load_scene("dam_break_plate", SETS))
    desc = a.initialize(scfg)
    nn = len(desc["structures"][0]["nodes"])
    dt = scfg["dt"]
    F = np.zeros((nn, 3))
    F[1:, 0] = 50.0 * 0.02
    a.advance(0, 0.0, dt, {"loads": {"plate": F}})
    a.save_state("window")
    first = a.advance(1, dt, dt, {"loads": {"plate": F}})["kinematics"]["plate"]
    a.advance(2, 2 * dt, dt, {"loads": {"plate": 2 * F}})
    a.restore_state("window")
    again = a.advance(1, dt, dt, {"loads": {"plate": F}})["kinematics"]["plate"]
    assert first["x"][-1, 0] > desc["structures"][0]["nodes"][-1, 0]  # pushed along +x
    for q in ("x", "theta", "v", "omega", "a", "alpha"):
        assert np.array_equal(first[q], again[q]), q
    restored = type(a)()
    restored.initialize(scfg)
    restored.import_state(a.export_state())  # a checkpoint: data-only bytes, same state
    assert np.array_equal(restored.kinematics()["plate"]["x"], a.kinematics()["plate"]["x"])


def _documented_modules() -> set[str]:
    """The .py files the "Modules" table of the page names (``a/b.py``, ``c.py`` in a cell: both in a/)."""
    text = DOC.read_text()
    table = text[text.index("## Modules"):text.index("\n## ", text.index("## Modules") + 1)]
    named = set()
    for row in table.splitlines():
        if not row.startswith("| `"):
            continue
        folder = ""
        for item in re.findall(r"`([^`]+)`", row.split("|")[1]):
            if "/" in item:
                folder = item.rpartition("/")[0]
                named.add(item)
            else:
                named.add(f"{folder}/{item}")
    return {m for m in named if m.endswith(".py")}


def test_the_module_table_names_every_module_and_only_existing_ones():
    present = {str(p.relative_to(ROOT)) for pkg in ("fluid_mps", "structure_fem", "adapters", "coupler", "mpsfem")
               for p in (ROOT / pkg).rglob("*.py") if p.name != "__init__.py"}
    named = _documented_modules()
    assert not present - named, f"docs/architecture.md has no row for {sorted(present - named)}"
    assert not named - present, f"docs/architecture.md names modules that do not exist: {sorted(named - present)}"

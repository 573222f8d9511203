"""Checkpoints name their classes by module path: files written before the schemes moved still load."""
import msgpack
import numpy as np
import pytest

from adapters import create
from coupler.io import checkpoint
from coupler.schemes.accelerators import IQNILS
from coupler.schemes.coupling import Coupling
from coupler.schemes.handles import LocalHandle
from coupler.schemes.records import WindowRecord
from coupler.schemes.settings import Settings
from mpsfem.scene import resolve  # the schema fills in every default

BEAM = {"name": "plate", "root": [0.0, 0.0], "direction": [0.0, 1.0], "length": 1.0, "thickness": 0.05,
        "elements": 6, "density": 1000.0, "youngs_modulus": 1e7, "rayleigh": [0.0, 0.0], "geometry": "linear"}


def _toy_checkpoint(tmp_path):
    """A checkpoint of three implicit IQN-ILS windows of the added-mass toy (current class names)."""
    s = Settings(k=5, dt_fluid=0.002, t_end=0.03, scheme="implicit", accelerator="iqn-ils", tolerance=1e-6)
    c = Coupling(s, LocalHandle("fluid", create("fluid", "added_mass")),
                 LocalHandle("structure", create("structure", "beam")))
    c.initialize({"options": {"added_mass": 100.0, "pressure": 100.0}},
                 {"scene": resolve({"scene": {"name": "toy", "t_end": 1.0},
                                   "structure": {"dt": 0.01}, "structures": [BEAM]}), "dt": 0.01})
    c.run()
    ck = checkpoint.Checkpointer(tmp_path, 0.0, 0, 2, "[scene]\n")
    return c, ck.write(c)


def _renamed(path, old_module):
    """The file with every accelerator and record class renamed to ``old_module.Class``."""
    top = msgpack.unpackb(path.read_bytes(), raw=False)
    seen = set()

    def walk(node):
        if isinstance(node, dict):
            if node.get("__t__") == "obj":
                name = node["class"].rpartition(".")[2]
                node["class"] = f"{old_module}.{name}"
                seen.add(node["class"])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(top)
    out = path.with_name("old.ckpt")
    out.write_bytes(msgpack.packb(top, use_bin_type=True))
    return out, seen


@pytest.mark.parametrize("old", ["coupler.schedule", "coupler.schemes.schedule"])
def test_checkpoint_of_an_earlier_layout_loads(tmp_path, old):
    c, path = _toy_checkpoint(tmp_path)
    new = checkpoint.load(path)
    old_path, names = _renamed(path, old)
    assert names == {f"{old}.IQNILS", f"{old}.WindowRecord"}  # the file really names the old classes
    st = checkpoint.load(old_path)
    assert isinstance(st["acc"], IQNILS) and all(isinstance(r, WindowRecord) for r in st["records"])
    assert [r.residual for r in st["records"]] == [r.residual for r in c.records]
    assert len(st["records"]) == 3 and st["window"] == 3
    assert len(st["acc"].history) == len(new["acc"].history) > 0
    for (v0, w0), (v1, w1) in zip(new["acc"].history, st["acc"].history):
        assert all(np.array_equal(a, b) for a, b in zip(v0 + w0, v1 + w1))


def test_a_class_of_no_layout_is_refused(tmp_path):
    _, path = _toy_checkpoint(tmp_path)
    bad, _ = _renamed(path, "coupler.elsewhere")
    with pytest.raises(checkpoint.CheckpointError, match="coupler.elsewhere.IQNILS"):
        checkpoint.load(bad)

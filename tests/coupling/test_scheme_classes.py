"""One class per coupling scheme, chosen by a table; the safeguards as named objects; the interface
layout the only place in the schemes that knows a 2D beam from a 3D plate (issue 24 item 4)."""
import ast
import inspect

import numpy as np
import pytest

from adapters import create
from coupler.schemes import explicit, implicit, safeguards, scheme
from coupler.schemes.coupling import SCHEME_CLASSES, Coupling
from coupler.schemes.handles import LocalHandle
from coupler.schemes.layout import InterfaceLayout
from coupler.schemes.safeguards import WindowResult
from coupler.schemes.scheme import Scheme
from coupler.schemes.settings import SCHEMES, Settings
from mpsfem.scene import resolve  # the schema fills in every default

BEAM = {"name": "plate", "root": [0.0, 0.0], "direction": [0.0, 1.0], "length": 1.0, "thickness": 0.05,
        "elements": 4, "density": 1000.0, "youngs_modulus": 1e7, "rayleigh": [0.0, 0.0], "geometry": "linear"}
# what may tell a scheme the shape of the interface data: names and strings (docstrings aside)
SHAPE_WORDS = ("plate", "beam")
SHAPE_NAMES = {"dim", "ndim", "kind", "shape", "reshape", "axes", "direction"}


def _toy(scheme_name, t_end=0.02):
    """The added-mass toy fluid on a 4-element beam, initialized."""
    s = Settings(k=5, dt_fluid=0.002, t_end=t_end, scheme=scheme_name, tolerance=1e-6)
    c = Coupling(s, LocalHandle("fluid", create("fluid", "added_mass")),
                 LocalHandle("structure", create("structure", "beam")))
    c.initialize({"options": {"added_mass": 5.0 * 50.0, "pressure": 100.0}},
                 {"scene": resolve({"scene": {"name": "toy", "t_end": 1.0},
                                   "structure": {"dt": 0.01}, "structures": [BEAM]}), "dt": 0.01})
    return c


def test_the_table_names_one_scheme_class_per_scheme():
    assert set(SCHEME_CLASSES) == set(SCHEMES)
    assert [SCHEME_CLASSES[n] for n in ("serial-explicit", "parallel-explicit", "implicit")] == \
        [explicit.SerialExplicit, explicit.ParallelExplicit, implicit.Implicit]
    for name, cls in SCHEME_CLASSES.items():
        assert issubclass(cls, Scheme) and cls.name == name
        c = _toy(name)
        assert type(c.scheme) is cls and c.scheme.c is c
    with pytest.raises(ValueError, match="unknown coupling scheme"):
        Coupling(Settings(k=5, dt_fluid=0.002, t_end=0.01, scheme="monolithic"), None, None)


@pytest.mark.parametrize("name", SCHEMES)
def test_each_scheme_takes_a_window_as_a_named_result(name):
    """A scheme's window is a WindowResult (named fields, no positional tuple); the facade records it."""
    c = _toy(name)
    t, dt = c.window_span(0)
    out = c.scheme.window(0, t, dt)
    assert isinstance(out, WindowResult)
    assert out.iterations >= 1 and np.isfinite(out.residual)
    assert set(out.fluid) >= {"loads", "stats"} and "kinematics" in out.structure
    rec = _toy(name).step_window()
    assert rec.window == 0 and rec.iterations == out.iterations and rec.residual == out.residual


def _code_words(module):
    """The identifiers and the non-docstring string constants of a module's source."""
    tree = ast.parse(inspect.getsource(module))
    docs = {id(node.body[0].value) for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef)) and node.body
            and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant)}
    words = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            words.append(node.id)
        elif isinstance(node, ast.Attribute):
            words.append(node.attr)
        elif isinstance(node, ast.arg):
            words.append(node.arg)
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            words.append(node.name)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            words.append(node.value)
    return words


@pytest.mark.parametrize("module", [scheme, explicit, implicit, safeguards], ids=lambda m: m.__name__)
def test_no_scheme_knows_beam_from_plate_or_2d_from_3d(module):
    """The schemes and their safeguards read the interface data only through the layout: no name or
    string of their code says plate, beam, dim, kind, shape (the old coupling.py had
    ``st.get("kind") == "plate"`` and the 2D shapes in its unpacking)."""
    words = _code_words(module)
    assert words  # the walk found the code
    bad = sorted({w for w in words if w in SHAPE_NAMES or any(s in w.lower() for s in SHAPE_WORDS)})
    assert not bad, f"{module.__name__} reads the interface data by shape: {bad}"


def test_safeguards_are_named_objects():
    """Trust region, Newton fallback, window splits and the explicit checks are dataclasses with
    named fields; the checks read their thresholds from the settings."""
    from dataclasses import fields, is_dataclass

    for cls in (safeguards.TrustRegion, safeguards.NewtonFallback, safeguards.WindowSplit,
                safeguards.InstabilityCheck, safeguards.OscillationCheck, WindowResult,
                safeguards.Evaluation, safeguards.Iterate):
        assert is_dataclass(cls) and fields(cls)
    s = Settings(k=5, dt_fluid=0.002, t_end=0.1)
    assert safeguards.InstabilityCheck.of(s).limit == s.instability_limit
    assert safeguards.OscillationCheck.of(s).windows == s.oscillation_windows
    cut = safeguards.WindowSplit.of(2, 0.01, 0.002)
    assert cut.fluid_steps == 5 and cut.first(0.01) == pytest.approx(0.004)
    assert cut.applies(1e-3, 1e-4) and not cut.applies(1e-5, 1e-4)
    assert not safeguards.WindowSplit.of(0, 0.01, 0.002).applies(1e-3, 1e-4)


def _beam_2d(nn=5):
    desc = [{"name": "b", "nodes": np.zeros((nn, 2)), "length": 1.0, "n_elements": nn - 1, "thickness": 0.05,
             "direction": [0.0, 2.0]}]
    rng = np.random.default_rng(3)
    kin = {"b": {"x": rng.normal(size=(nn, 2)), "theta": rng.normal(size=nn)}}
    return desc, kin


def _plate_3d(nn=6):
    axes = np.eye(3)[[1, 2, 0]]
    desc = [{"name": "p", "kind": "plate", "nodes": np.zeros((nn, 3)), "length": 0.5, "n_elements": 4,
             "thickness": 0.02, "axes": axes.ravel().tolist(), "load_columns": 5}]
    rng = np.random.default_rng(4)
    kin = {"p": {"x": rng.normal(size=(nn, 3)), "theta": rng.normal(size=(nn, 3))}}
    return desc, kin


@pytest.mark.parametrize("case", [_beam_2d, _plate_3d], ids=["beam 2D", "plate 3D"])
def test_layout_pack_unpack_round_trip(case):
    """pack then unpack gives every structure's x and theta back in their shapes (the scale of a
    rotation a power of two here, so exactly), and pack of that gives the same vector."""
    desc, kin = case()
    lay = InterfaceLayout.from_description(desc, kin)
    d = lay.pack(kin)
    name = desc[0]["name"]
    assert d.shape == (kin[name]["x"].size + kin[name]["theta"].size,)
    back = lay.unpack(d)
    for q in ("x", "theta"):
        assert back[name][q].shape == kin[name][q].shape
        assert np.array_equal(back[name][q], kin[name][q]), q
    assert np.array_equal(lay.pack(back), d)
    assert lay.farthest(d, kin) == 0.0


def test_layout_loads_normals_and_fields_of_beam_and_plate():
    """The layout holds what the schemes used to read by kind: zero loads of each structure's
    columns, the load along the initial normal, Aitken's fields (per field for beams, one for a plate)."""
    desc, kin = _beam_2d()
    beam = InterfaceLayout.from_description(desc, kin)
    assert beam.zero_loads()["b"].shape == (5, 3)
    assert np.allclose(beam.normals["b"], [-1.0, 0.0]) and beam.axes == {}
    F = np.zeros((5, 3))
    F[:, 0] = -2.0  # along the normal -x
    assert beam.normal_load({"b": F}) == pytest.approx(10.0)
    groups = beam.field_groups()
    assert len(groups) == 3 and all(P.shape == (15, 5) for P in groups)
    desc, kin = _plate_3d()
    plate = InterfaceLayout.from_description(desc, kin)
    assert plate.zero_loads()["p"].shape == (6, 5)
    assert plate.field_groups() is None and plate.axes["p"].shape == (3, 3)
    F = np.zeros((6, 5))
    F[:, 0] = 1.5  # F_w
    assert plate.normal_load({"p": F}) == pytest.approx(9.0)
    assert plate.thickness == 0.02

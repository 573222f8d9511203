"""The coupling Settings are built from the typed spec: a [coupling] key is declared once (issue 24, item 3).

On 758da93 a key had to be written in the schema, the typed spec, docs/scenes.md, the Settings dataclass
and the hand-written list of coupler/runs/coupled.py ``settings()``; a key added to the first three reached
no scheme, and Settings kept its own defaults, one of them wrong (``accelerator = "aitken"`` against the
schema's ``"iqn-ils"``). Now :meth:`Settings.from_spec` copies every field by name, Settings' defaults
equal the schema's, and every key of the schema's ``[coupling]`` is either a Settings field or listed in
``USED_ELSEWHERE`` with modules that do name it.
"""
import ast
import importlib.util
from dataclasses import MISSING, field, fields, make_dataclass
from types import SimpleNamespace

import pytest

from adapters.spec import CouplingSpec
from mpsfem.scene import load
from mpsfem.schema import SCHEMA
from coupler.runs.coupled import settings
from coupler.schemes.settings import FROM_RUN, USED_ELSEWHERE, Settings

SETTINGS = {f.name: f for f in fields(Settings)}
SPEC = [f.name for f in fields(CouplingSpec)]


def test_settings_defaults_equal_the_schema():
    """Settings' defaults serve tests that build one in code: they must be the scene's defaults."""
    differ = {n: (f.default, SCHEMA["coupling"][n].default) for n, f in SETTINGS.items()
              if f.default is not MISSING and f.default != SCHEMA["coupling"][n].default}
    assert not differ, differ


def _names_in(module: str) -> set:
    """The attribute names and string constants of a module's source (what it reads a key by)."""
    tree = ast.parse(open(importlib.util.find_spec(module).origin).read())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            out.add(node.attr)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            out.add(node.value)
    return out


def test_every_coupling_key_reaches_a_consumer():
    keys = set(SCHEMA["coupling"])
    unused = sorted(k for k in keys if k not in SETTINGS and k not in USED_ELSEWHERE)
    assert not unused, f"[coupling] keys that reach neither Settings nor USED_ELSEWHERE: {unused}"
    assert not set(SETTINGS) & set(USED_ELSEWHERE), "a key is a Settings field or used elsewhere, not both"
    assert set(USED_ELSEWHERE) <= keys, f"stale USED_ELSEWHERE entries: {sorted(set(USED_ELSEWHERE) - keys)}"
    assert set(SETTINGS) - set(FROM_RUN) <= keys, "a Settings field that is no [coupling] key"
    for key, modules in USED_ELSEWHERE.items():
        assert modules, key
        for m in modules:
            assert key in _names_in(m), f"USED_ELSEWHERE says {m} reads coupling.{key}, but it never names it"


def test_schema_and_spec_hold_the_same_keys():
    assert SPEC == list(SCHEMA["coupling"])


def test_from_spec_copies_every_field_by_name():
    values = {n: object() for n in SPEC}  # one distinct value per field: a missed or crossed copy shows
    s = Settings.from_spec(CouplingSpec(**values), dt_fluid=0.25, t_end=3.0)
    assert (s.dt_fluid, s.t_end) == (0.25, 3.0)
    for n in SETTINGS:
        if n not in FROM_RUN:
            assert getattr(s, n) is values[n], n


def test_a_spec_lacking_a_settings_field_is_an_error():
    values = {n: 1 for n in SETTINGS if n not in FROM_RUN and n != "tolerance"}
    with pytest.raises(TypeError, match="tolerance"):
        Settings.from_spec(SimpleNamespace(**values), dt_fluid=0.1, t_end=1.0)


def test_a_new_key_needs_no_third_list():
    """A key added to the spec and to Settings reaches Settings without another edit."""
    spec_cls = make_dataclass("Spec", [("new_key", float)], bases=(CouplingSpec,), frozen=True)
    settings_cls = make_dataclass("NewSettings", [("new_key", float, field(default=0.0))], bases=(Settings,))
    values = {n: 1 for n in SPEC}
    s = settings_cls.from_spec(spec_cls(new_key=7.5, **values), dt_fluid=0.1, t_end=1.0)
    assert s.new_key == 7.5


def test_a_scene_s_keys_reach_settings():
    overrides = ["coupling.scheme=implicit", "coupling.accelerator=aitken", "coupling.relaxation=0.3",
                 "coupling.tolerance=2e-5", "coupling.max_iterations=17", "coupling.on_nonconvergence=warn",
                 "coupling.iqn_columns=11", "coupling.iqn_reuse=3", "coupling.trust_region=0.25",
                 "coupling.newton_fallback=false", "coupling.window_splits=1", "coupling.predictor=acceleration",
                 "coupling.instability_windows=4", "coupling.oscillation_threshold=0.05",
                 "coupling.acceleration_relaxation=0.8"]
    scene = load("dam_break_plate", overrides)
    s = settings(scene)
    assert (s.dt_fluid, s.t_end) == (scene.fluid.dt, scene.scene.t_end)
    for n in SETTINGS:
        if n not in FROM_RUN:
            assert getattr(s, n) == getattr(scene.coupling, n), n
    assert (s.accelerator, s.max_iterations, s.newton_fallback) == ("aitken", 17, False)

"""The typed scene (adapters/spec.py) and the one source of the settings (mpsfem/schema.py)."""
import dataclasses

import pytest

import structure_fem as sf
from adapters.base import SceneError
from adapters.spec import (CouplingSpec, FluidSpec, LoadSpec, OutputSpec, ProbeSpec, RegionSpec, Scene, SceneInfo,
                           StructureSettings, StructureSpec, TankSpec, WallSpec, scene_of)
from mpsfem import schema
from mpsfem.scene import builtin_scenes, load, load_scene, to_toml
from fluid_mps import MPSParameters
from fluid_mps.ppe import PPESolver

SPEC_OF = {"scene": SceneInfo, "fluid": FluidSpec, "tank": TankSpec, "output": OutputSpec,
           "structure": StructureSettings, "coupling": CouplingSpec}
ARRAY_SPEC_OF = {"fluid.regions": RegionSpec, "walls": WallSpec, "probes": ProbeSpec, "structures": StructureSpec,
                 "structures.loads": LoadSpec}
DERIVED = {"fluid": ("regions", "domain"), "structures": ("loads",)}


def _names(cls):
    return [f.name for f in dataclasses.fields(cls)]


@pytest.mark.parametrize("name", sorted(builtin_scenes()))
def test_scene_round_trips_through_the_typed_form(name):
    sc = load_scene(name)
    scene = Scene.from_dict(sc)
    assert scene.to_dict() == sc and list(scene.to_dict()) == list(sc)
    assert to_toml(scene) == to_toml(sc)  # results.h5 stores the same text
    assert hash(scene) == hash(Scene.from_dict(sc))  # frozen all the way down
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.scene.t_end = 1.0


def test_spec_fields_are_the_schema_keys():
    for sec, cls in SPEC_OF.items():
        assert _names(cls) == list(schema.SCHEMA[sec]) + list(DERIVED.get(sec, ())), sec
    for sec, cls in ARRAY_SPEC_OF.items():
        assert _names(cls) == list(schema.ARRAYS[sec]) + list(DERIVED.get(sec, ())), sec


def test_a_participant_section_missing_a_key_names_it():
    cfg = {"scene": {k: v for k, v in load_scene("dam_break_plate").items() if k in ("scene", "structures", "output")}}
    assert scene_of(cfg).structure is None and scene_of(cfg).structures[0].name == "plate"
    del cfg["scene"]["structures"][0]["youngs_modulus"]
    with pytest.raises(SceneError, match=r"^structures\.0\.youngs_modulus: is missing"):
        scene_of(cfg)


def test_defaults_are_the_solvers_own():
    """The schema's defaults of MPS parameters, beams and the beam integrator are those of the code."""
    mps = {f.name: f.default for f in dataclasses.fields(MPSParameters) if f.default is not dataclasses.MISSING}
    fluid = schema.SCHEMA["fluid"]
    shared = [k for k in mps if k in fluid]
    assert len(shared) == 25
    for k in shared:
        assert fluid[k].default == (list(mps[k]) if isinstance(mps[k], tuple) else mps[k]), k
    beam, st = sf.Beam(), schema.ARRAYS["structures"]
    assert (st["poisson_ratio"].default, st["elements"].default, st["geometry"].default) == (beam.nu, beam.n_elements,
                                                                                             beam.geometry)
    assert tuple(st["rayleigh"].default) == beam.rayleigh and st["damping_stiffness"].default == beam.rayleigh_stiffness
    assert st["direction"].default == list(beam.direction) and st["plane_strain"].default == beam.plane_strain
    solver = sf.BeamSolver(beam)
    ss = schema.SCHEMA["structure"]
    assert (ss["beta"].default, ss["gamma"].default, ss["newton_tolerance"].default,
            ss["newton_max_iterations"].default) == (solver.beta, solver.gamma, solver.tol, solver.max_iter)
    import inspect

    code = {k: p.default for k, p in inspect.signature(sf.BeamSolver).parameters.items()
            if p.default is not inspect.Parameter.empty and k != "t0"}
    assert code == schema.SOLVER
    assert {k: getattr(beam, k) for k in schema.BEAM if k != "direction"} == {
        k: v for k, v in schema.BEAM.items() if k != "direction"}


def test_choices_come_from_the_code():
    from coupler.schemes.settings import ACCELERATORS, SCHEMES

    assert schema.SCHEMA["fluid"]["ppe_method"].choices == PPESolver.METHODS
    assert schema.SCHEMA["coupling"]["scheme"].choices == SCHEMES
    assert schema.SCHEMA["coupling"]["accelerator"].choices == ACCELERATORS
    # written out (the schema does not import structure_fem), held equal here
    assert schema.ARRAYS["structures"]["geometry"].choices == sf.beam.GEOMETRIES
    assert schema.ARRAYS["structures"]["damping_stiffness"].choices == sf.beam.RAYLEIGH_STIFFNESS
    for scheme in schema.SCHEMA["structure"]["integrator"].choices:
        sf.BeamSolver(sf.Beam(n_elements=2), scheme=scheme)
    with pytest.raises(sf.StructureInputError):
        sf.BeamSolver(sf.Beam(n_elements=2), scheme="euler")


def test_a_third_party_adapter_is_accepted_by_validation(monkeypatch):
    import adapters.registry as registry

    with pytest.raises(SceneError, match="structure.adapter: must be one of"):
        load_scene("dam_break_plate", ['structure.adapter="my_fem"'])
    real = registry._entry_points

    def with_mine():
        found = real()
        found["structure"]["my_fem"] = "my_package.adapter:MyStructure"
        return found

    monkeypatch.setattr(registry, "_entry_points", with_mine)
    assert load("dam_break_plate", ['structure.adapter="my_fem"']).structure.adapter == "my_fem"

"""The typed scene: frozen dataclasses of a resolved scene, one per section.

The application layer (mpsfem/scene.py) reads the TOML, applies ``--set`` overrides,
checks every key against its schema (mpsfem/schema.py: types, defaults, units, choices)
and fills in every default; :meth:`Scene.from_dict` then turns that resolved table into these
objects once. Everything below the application layer (the run drivers, the schemes, the
adapters and their builders) reads the scene only through them, so no layer but the
application knows the file format. The classes carry no defaults of their own: every value
comes from the schema, through the resolved table.

A participant's config still travels as plain data (msgpack, docs/protocol.md) to a remote
peer: :meth:`Scene.to_dict` gives the resolved table back exactly (same keys, same order), and
the adapter turns what it receives into its spec with :func:`scene_of`. A missing key raises
:class:`~adapters.base.SceneError` naming its dotted path.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from .base import SceneError

Box = tuple  # ((x0, y0), (x1, y1))
Vector = tuple


def _frozen(v):
    """Lists (and lists of lists) as tuples: a frozen spec holds nothing mutable."""
    if isinstance(v, (list, tuple)):
        return tuple(_frozen(x) for x in v)
    return v


def _plain(v):
    """The inverse of :func:`_frozen`: tuples back to lists (the resolved table's form)."""
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


# the spec classes below are declarations, one field a schema key (tests/app/test_scene_spec.py keeps the
# names equal to the schema's): lists of fields of the same shape by design (duplicates lists them)
class _Section:
    """A table of a scene: one field per schema key, built from and written back to a dict."""

    NESTED: dict = {}  # field -> spec class of its array of tables
    OPTIONAL: tuple = ()  # fields that a table may lack (None; left out of to_dict)

    @classmethod
    def from_dict(cls, table: dict, prefix: str):
        if not isinstance(table, dict):
            raise SceneError(prefix, "must be a table")
        kw = {}
        for f in fields(cls):
            if f.name not in table:
                if f.name in cls.OPTIONAL:
                    kw[f.name] = None
                    continue
                raise SceneError(f"{prefix}.{f.name}", "is missing")
            v = table[f.name]
            sub = cls.NESTED.get(f.name)
            if sub is not None:
                if not isinstance(v, (list, tuple)):
                    raise SceneError(f"{prefix}.{f.name}", "must be an array of tables")
                kw[f.name] = tuple(sub.from_dict(t, f"{prefix}.{f.name}.{i}") for i, t in enumerate(v))
            else:
                kw[f.name] = _frozen(v)
        return cls(**kw)

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name in self.OPTIONAL:
                continue
            if f.name in self.NESTED:
                out[f.name] = [x.to_dict() for x in v]
            else:
                out[f.name] = _plain(v)
        return out


@dataclass(frozen=True)
class SceneInfo(_Section):
    """``[scene]``."""
    name: str
    description: str
    dim: int
    t_end: float
    output_interval: float


@dataclass(frozen=True)
class RegionSpec(_Section):
    """``[[fluid.regions]]``: a box filled with fluid particles."""
    box: Box


@dataclass(frozen=True)
class FluidSpec(_Section):
    """``[fluid]`` (the MPS parameters of fluid_mps.MPSParameters and the run's settings), its
    regions and the derived particle domain ``((lo), (hi))``."""
    spacing: float
    dt: Any  # float | "auto"
    courant: float
    density: float
    viscosity: float
    gravity: Vector
    re_ratio: float
    gamma: float
    surface_threshold: float
    surface_beta: float
    surface_beta_low: float
    gradient: str
    negative_pressure: str
    compressibility: float
    wall_neumann: bool
    collision: bool
    collision_distance: float
    restitution: float
    ppe_method: str
    ppe_tolerance: float
    ppe_replay_tolerance: float
    ppe_maxiter: int
    ppe_residual_limit: float
    on_ppe_nonconvergence: str
    warm_start: bool
    amg_rebuild_interval: int
    velocity_limit: float
    max_particles: int
    threads: int
    interface_load: str
    freeze_in_iterations: bool
    adapter: str
    command: tuple
    regions: tuple
    domain: Box | None

    NESTED = {"regions": RegionSpec}
    OPTIONAL = ("domain",)


@dataclass(frozen=True)
class TankSpec(_Section):
    """``[tank]``."""
    interior: Box
    open_top: bool


@dataclass(frozen=True)
class WallSpec(_Section):
    """``[[walls]]``: a rigid solid box."""
    name: str
    box: Box


@dataclass(frozen=True)
class ProbeSpec(_Section):
    """``[[probes]]``: a pressure sensor."""
    name: str
    position: Vector


@dataclass(frozen=True)
class OutputSpec(_Section):
    """``[output]``."""
    frames: bool
    xdmf: bool
    checkpoint_interval: float
    checkpoint_steps: int


@dataclass(frozen=True)
class LoadSpec(_Section):
    """``[[structures.loads]]``: only the keys of its kind are set (the others are None)."""
    kind: str
    force: Vector | None
    value: float | None
    face: str | None
    follower: bool | None
    acceleration: Vector | None
    ramp_time: float
    release_time: Any  # float | "never"

    OPTIONAL = ("force", "value", "face", "follower", "acceleration")


@dataclass(frozen=True)
class StructureSpec(_Section):
    """``[[structures]]``: one clamped-free plate (a structure_fem.Beam, or the skfem continuum)."""
    name: str
    kind: str
    root: Vector
    direction: Vector
    length: float
    thickness: float
    density: float
    youngs_modulus: float
    poisson_ratio: float
    plane_strain: bool
    elements: int
    rayleigh: tuple
    geometry: str
    damping_stiffness: str
    loads: tuple

    NESTED = {"loads": LoadSpec}


@dataclass(frozen=True)
class PlateSpec(_Section):
    """``[[structures]]`` of kind ``"plate"`` (adapters/plate.py): a rectangular plate ``length x width`` whose
    mid-surface corner ``(0, 0)`` is ``origin``, side ``length`` along ``axis_a``, side ``width`` along
    ``axis_b`` (or ``e2 = normal x e1``: one of the two), ``elements x elements_width`` MITC4 elements, edges
    ``x0, x1`` (the sides of width b at 0 and a along e1) and ``y0, y1`` clamped, simply supported or free,
    the wetted ``faces`` (``"top"``: the side of ``e1 x e2``; ``"bottom"``)."""
    name: str
    kind: str
    origin: Vector
    axis_a: Vector
    axis_b: Vector | None
    normal: Vector | None
    length: float
    width: float
    thickness: float
    density: float
    youngs_modulus: float
    poisson_ratio: float
    elements: int
    elements_width: int
    clamped: tuple
    simply_supported: tuple
    faces: tuple
    rayleigh: tuple
    membrane: bool | None = None
    loads: tuple = ()

    NESTED = {"loads": LoadSpec}
    OPTIONAL = ("axis_b", "normal", "membrane")

    @property
    def has_membrane(self) -> bool:
        """The plate carries in-plane loads (``membrane``; absent means the schema's default, true)."""
        return self.membrane is None or bool(self.membrane)

    @property
    def load_columns(self) -> int:
        """Values per node of the plate's interface loads: 5 with the membrane, 3 without
        (adapters/plate_interface.py)."""
        return 5 if self.has_membrane else 3


@dataclass(frozen=True)
class StructureSettings(_Section):
    """``[structure]``: the time integration and the participant of every structure."""
    dt: float
    static: bool
    integrator: str
    beta: float
    gamma: float
    rho_inf: float
    hht_alpha: float
    newton_tolerance: float
    newton_max_iterations: int
    newton_bisections: int
    load_steps: int
    initial: str
    output_every: int
    adapter: str
    command: tuple


@dataclass(frozen=True)
class CouplingSpec(_Section):
    """``[coupling]`` of a scene with a fluid and structures (docs/coupling.md)."""
    k: int
    scheme: str
    accelerator: str
    relaxation: float
    tolerance: float
    max_iterations: int
    on_nonconvergence: str
    iqn_columns: int
    iqn_reuse: int
    iqn_filter: float
    trust_region: float
    newton_fallback: bool
    newton_max_unknowns: int
    window_splits: int
    predictor: str
    transport: str
    heartbeat_timeout: float
    start_timeout: float
    instability_growth: float
    instability_windows: int
    instability_floor: float
    instability_limit: float
    oscillation_windows: int
    oscillation_threshold: float
    acceleration_relaxation: float
    checkpoint_interval: float
    checkpoint_windows: int
    checkpoint_keep: int
    curve_keys: str


# section of a resolved scene -> (attribute of Scene, spec class, array of tables?)
SECTIONS = {"scene": (SceneInfo, False), "fluid": (FluidSpec, False), "tank": (TankSpec, False),
            "output": (OutputSpec, False), "walls": (WallSpec, True), "probes": (ProbeSpec, True),
            "structures": (StructureSpec, True), "structure": (StructureSettings, False),
            "coupling": (CouplingSpec, False)}


@dataclass(frozen=True)
class Scene:
    """A resolved scene. A section the scene (or the part of it a participant received) does not
    have is None: ``fluid`` and ``tank`` in a structure-only scene, ``structures``, ``structure``
    and ``coupling`` in a fluid-only one."""
    scene: SceneInfo
    fluid: FluidSpec | None = None
    tank: TankSpec | None = None
    output: OutputSpec | None = None
    walls: tuple | None = None
    probes: tuple | None = None
    structures: tuple | None = None
    structure: StructureSettings | None = None
    coupling: CouplingSpec | None = None
    order: tuple = ()  # the sections in the order of the resolved table (to_dict keeps it)

    @classmethod
    def from_dict(cls, sc: dict) -> "Scene":
        """The typed form of a resolved scene table (or of the sections a participant received)."""
        if not isinstance(sc, dict):
            raise SceneError("", "a scene must be a table")
        if "scene" not in sc:
            raise SceneError("scene", "section is missing")
        kw = {}
        for key in sc:
            if key not in SECTIONS:
                raise SceneError(key, "unknown section")
            spec, array = SECTIONS[key]
            if array:
                if not isinstance(sc[key], (list, tuple)):
                    raise SceneError(key, "must be an array of tables")
                kw[key] = tuple(_array_spec(spec, t).from_dict(t, f"{key}.{i}") for i, t in enumerate(sc[key]))
            else:
                kw[key] = spec.from_dict(sc[key], key)
        return cls(order=tuple(sc), **kw)

    @classmethod
    def coerce(cls, sc) -> "Scene":
        """``sc`` itself when it is a Scene, else the Scene of a resolved scene table."""
        return sc if isinstance(sc, Scene) else cls.from_dict(sc)

    def to_dict(self, sections=None) -> dict:
        """The resolved table (``sections``: only these, in this order, those the scene has)."""
        out = {}
        for key in (self.order if sections is None else sections):
            v = getattr(self, key, None)
            if v is None or key not in self.order:
                continue
            out[key] = [x.to_dict() for x in v] if SECTIONS[key][1] else v.to_dict()
        return out

    def to_toml(self) -> str:
        """The scene as TOML (:func:`scene_toml`): what results.h5 and the checkpoints store."""
        return scene_toml(self.to_dict())

    @property
    def dim(self) -> int:
        return self.scene.dim

    @property
    def coupled(self) -> bool:
        return self.fluid is not None and bool(self.structures)


def _array_spec(spec, table):
    """The spec class of one entry of an array of tables: a ``[[structures]]`` entry of kind "plate" (a 3D
    scene's) is a :class:`PlateSpec`."""
    if spec is StructureSpec and isinstance(table, dict) and table.get("kind") == "plate":
        return PlateSpec
    return spec


def scene_toml(table: dict) -> str:
    """A resolved scene table as TOML (tomli-w, so any string comes back as it went in), without the
    derived ``fluid.domain``; it round-trips through the application's resolve."""
    import tomli_w

    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if k != "domain"}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return tomli_w.dumps(clean(table))


def scene_of(config: dict) -> Scene:
    """The typed scene of a participant's initialize config (``config["scene"]``, plain data
    as it came over the wire or from the coupler in this process)."""
    if "scene" not in config:
        raise SceneError("scene", "the participant's config has no scene")
    return Scene.coerce(config["scene"])

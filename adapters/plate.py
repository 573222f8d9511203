"""The ``plate`` structure adapter: structure_fem's MITC4 Mindlin-Reissner plate in a 3D scene.

Each ``[[structures]]`` entry (a :class:`PlateSpec`) is one :class:`structure_fem.Plate`, placed in
the scene by :class:`~adapters.plate_interface.PlateFrame` and stepped by its own
:class:`structure_fem.PlateSolver` (Newmark / generalized-alpha / HHT on the sparse matrices, Rayleigh
damping ``C = alpha1 M + alpha2 K``; structure_fem/plate_dynamics.py eqs. D1-D2), with its
:class:`structure_fem.Membrane` (the in-plane part; ``membrane = true``, the default) stepped beside it by
a second solver of the same scheme (flat and linear, the two are uncoupled). The window's
interface loads are the nodal ``(F_w, M_x, M_y)`` (with the membrane ``(F_w, M_x, M_y, F_1, F_2)``) the
fluid side maps from its particle forces
(:meth:`~adapters.plate_interface.PlateInterface.nodal_loads`, the transpose of the particle motion),
the mean over the k fluid steps of the window (eq. 15), held over the step; the scene's own loads
(``pressure`` on a face, ``gravity``: its normal part bends the plate, its in-plane part loads the
membrane) are added at the end of each step. ``advance`` returns the global
nodal kinematics of :class:`~adapters.plate_interface.PlateFrame` at ``t + dt`` (x, theta, v, omega,
a, alpha; (nn, 3) each; x, v, a with the membrane's in-plane motion), from which the fluid places the
face particles.

The plate's typed entry is :class:`adapters.spec.PlateSpec` (re-exported here); a participant's
``config["scene"]`` carries the plate tables as plain dicts (every key given, as the application's
resolve fills them) or a :class:`~adapters.spec.Scene` whose ``structures`` are PlateSpecs.
"""
from __future__ import annotations

import math
import time
import numpy as np

from .base import Adapter, AdapterError, ErrorCode, SceneError
from .mapping import MappingError
from .plate_interface import PlateFrame, PlateInterface, plate_frame
from .spec import PlateSpec, Scene, StructureSettings
from .structure_setup import window_load

__all__ = ["PlateAdapter", "PlateSpec", "build_plate", "interface_entry", "plate_axes", "plate_interface"]

# structure_fem.Plate argument -> key of the plate's [[structures]] entry
_PLATE_KEYS = {"a": "length", "b": "width", "thickness": "thickness", "E": "youngs_modulus",
               "nu": "poisson_ratio", "density": "density", "nx": "elements", "ny": "elements_width",
               "clamped": "clamped", "simply_supported": "simply_supported", "rayleigh": "rayleigh",
               "rayleigh.alpha1": "rayleigh", "rayleigh.alpha2": "rayleigh"}


def plate_axes(st: PlateSpec, prefix: str) -> np.ndarray:
    """The rows e1, e2, n of a plate's frame (errors name ``prefix.axis_a`` / ``.axis_b``)."""
    try:
        return plate_frame(st.axis_a, st.axis_b, st.normal)
    except (MappingError, ValueError) as exc:
        key = "axis_b" if "axis_b" in str(exc) or "second" in str(exc) else "axis_a"
        raise SceneError(f"{prefix}.{key}", str(exc)) from None


def _entry(st, i: int) -> PlateSpec:
    if isinstance(st, PlateSpec):
        return st
    if not isinstance(st, dict):  # e.g. a beam's StructureSpec
        raise SceneError(f"structures.{i}.kind", f"the plate adapter needs kind = \"plate\", got "
                         f"{getattr(st, 'kind', type(st).__name__)!r}")
    return PlateSpec.from_dict(st, f"structures.{i}")


def build_plate(st: PlateSpec, i: int):
    """The :class:`structure_fem.Plate` of ``[[structures]]`` entry ``i`` (errors as SceneError)."""
    import structure_fem as sf

    st = _entry(st, i)
    if st.kind != "plate":
        raise SceneError(f"structures.{i}.kind", f"the plate adapter needs kind = \"plate\", got {st.kind!r}")
    try:
        return sf.Plate(a=st.length, b=st.width, thickness=st.thickness, E=st.youngs_modulus, nu=st.poisson_ratio,
                        density=st.density, nx=st.elements, ny=st.elements_width, clamped=tuple(st.clamped),
                        simply_supported=tuple(st.simply_supported), rayleigh=tuple(st.rayleigh))
    except sf.StructureInputError as exc:
        key = _PLATE_KEYS.get(exc.key, exc.key)
        raise SceneError(f"structures.{i}.{key}", f"{exc.reason} (structure \"{st.name}\")") from None


def build_scene_load(st: PlateSpec, i: int, plate, frame: PlateFrame, membrane=None):
    """The plate's own loads as ``f(t) -> (ndof,)`` (``None`` when it has none): ``pressure`` ``value`` on
    the ``face`` ("top" pushes along -n, "bottom" along +n) and ``gravity`` (its normal component, the
    weight rho h g . n per area), each with ``ramp_time`` and ``release_time``. With the plate's
    ``membrane`` the vector is (bending ndof + membrane ndof,): gravity's in-plane part, rho h g . e1 and
    . e2 per area, as consistent nodal forces of the membrane."""
    parts = []
    per_node = plate.pressure_load(1.0)[0::3] if membrane is not None else None    # int N_a dA
    for j, ld in enumerate(st.loads):
        key = f"structures.{i}.loads.{j}"
        if ld.kind == "pressure":
            if ld.face not in ("top", "bottom"):
                raise SceneError(f"{key}.face", f"a plate's face is \"top\" or \"bottom\", got {ld.face!r}")
            q = -float(ld.value) if ld.face == "top" else float(ld.value)
        elif ld.kind == "gravity":
            g = np.asarray(ld.acceleration, float).reshape(-1)
            if g.shape != (3,):
                raise SceneError(f"{key}.acceleration", "must be a 3-vector in a 3D scene")
            q = plate.density * plate.thickness * float(g @ frame.n)
        else:
            raise SceneError(f"{key}.kind", f"a plate takes \"pressure\" and \"gravity\" loads, got {ld.kind!r}")
        release = math.inf if ld.release_time == "never" else float(ld.release_time)
        F = plate.pressure_load(q)
        if membrane is not None:
            gm = (plate.density * plate.thickness * np.array([g @ frame.e1, g @ frame.e2])
                  if ld.kind == "gravity" else np.zeros(2))
            F = np.concatenate([F, np.outer(per_node, gm).ravel()])
        parts.append((F, float(ld.ramp_time), release))
    if not parts:
        return None
    ndof = plate.ndof + (membrane.ndof if membrane is not None else 0)

    def load(t):
        out = np.zeros(ndof)
        for F, ramp, release in parts:
            if math.isfinite(t) and t >= release:
                continue
            out += F * (min(1.0, t / ramp) if ramp > 0.0 and math.isfinite(t) else 1.0)
        return out

    return load


def interface_entry(st: PlateSpec, frame: PlateFrame, root_xy=None, tip_xy=None) -> dict:
    """The interface description of one plate for the fluid (what :func:`plate_interface` reads back).
    ``n_elements`` and ``length`` give the coupler its rotation scale (element length along e1); ``root``
    and ``direction`` (3-vectors: the centre of the clamped edge, the unit vector from it to the tip
    point of the samples) describe it as the beam's entry does."""
    root = frame.to_global([[*(root_xy if root_xy is not None else (0.0, 0.0)), 0.0]])[0]
    tip = frame.to_global([[*(tip_xy if tip_xy is not None else (st.length, 0.0)), 0.0]])[0]
    return {"name": st.name, "kind": "plate", "root": root.tolist(),
            "direction": ((tip - root) / np.linalg.norm(tip - root)).tolist(),
            "origin": frame.origin.tolist(), "axes": frame.R.tolist(),
            "length": float(st.length), "width": float(st.width), "thickness": float(st.thickness),
            "n_elements": int(st.elements), "elements": [int(st.elements), int(st.elements_width)],
            "closed": [*st.clamped, *st.simply_supported], "faces": list(st.faces),
            "density": float(st.density), "nodes": frame.nodes_ref.copy(),
            "membrane": st.has_membrane, "load_columns": st.load_columns}


def plate_interface(entry: dict, spacing: float) -> PlateInterface:
    """The fluid side's :class:`PlateInterface` of an :func:`interface_entry` at particle spacing l0."""
    return PlateInterface(entry["origin"], entry["axes"], entry["length"], entry["width"], entry["thickness"],
                          entry["elements"], spacing, closed=tuple(entry["closed"]), faces=tuple(entry["faces"]),
                          name=entry["name"], membrane=bool(entry.get("membrane", False)))


def plate_config(config: dict) -> tuple[StructureSettings, float, tuple]:
    """(``[structure]``, the structure dt, the plates) of a structure participant's config."""
    raw = config.get("scene")
    if raw is None:
        raise AdapterError("structure: the participant's config has no scene", ErrorCode.BAD_CONFIG)
    try:
        if isinstance(raw, Scene):
            dim, settings, entries = raw.dim, raw.structure, tuple(raw.structures or ())
        else:
            if not isinstance(raw, dict):
                raise SceneError("scene", "must be a table")
            dim = (raw.get("scene") or {}).get("dim", 3)
            settings = StructureSettings.from_dict(raw["structure"], "structure") if "structure" in raw else None
            entries = tuple(raw.get("structures") or ())
        if dim != 3:
            raise SceneError("scene.dim", f"a plate structure needs dim = 3, got {dim!r}")
        if not entries:
            raise SceneError("structures", "the scene has no [[structures]]")
        if settings is None:
            raise SceneError("structure", "the scene has no [structure] table")
        entries = tuple(_entry(st, i) for i, st in enumerate(entries))
    except SceneError as exc:
        raise AdapterError(f"structure: {exc}", ErrorCode.BAD_CONFIG) from None
    return settings, float(config.get("dt") or settings.dt), entries


class _One:
    """One plate: its spec, model, placement, solver, own loads and output point."""

    def __init__(self, st: PlateSpec, i: int, settings: StructureSettings):
        import structure_fem as sf

        self.spec = st
        self.plate = build_plate(st, i)
        self.frame = PlateFrame(st.origin, plate_axes(st, f"structures.{i}"), st.length, st.width, st.elements,
                                st.elements_width)
        if np.shape(self.frame.origin) != (3,) or not np.all(np.isfinite(self.frame.origin)):
            raise SceneError(f"structures.{i}.origin", "must be a finite 3-vector")
        self.membrane = sf.Membrane(self.plate) if st.has_membrane else None
        scheme = dict(scheme=settings.integrator, beta=settings.beta, gamma=settings.gamma, rho_inf=settings.rho_inf,
                      alpha=settings.hht_alpha)
        try:
            self.solver = sf.PlateSolver(self.plate, **scheme)
            self.msolver = sf.PlateSolver(self.membrane, **scheme) if self.membrane is not None else None
        except sf.StructureInputError as exc:
            raise SceneError(f"structure.{exc.key}", exc.reason) from None
        self.scene_load = build_scene_load(st, i, self.plate, self.frame, self.membrane)
        self.load_columns = st.load_columns
        a, b = st.length, st.width
        # the tip: the centre of the edge opposite the first clamped (or supported) one when that edge is
        # free (a cantilever), else the centre of the plate
        supported = (*st.clamped, *st.simply_supported)
        first = supported[:1]
        pts = {"x0": ((0.0, 0.5 * b), (a, 0.5 * b)), "x1": ((a, 0.5 * b), (0.0, 0.5 * b)),
               "y0": ((0.5 * a, 0.0), (0.5 * a, b)), "y1": ((0.5 * a, b), (0.5 * a, 0.0))}
        opposite = {"x0": "x1", "x1": "x0", "y0": "y1", "y1": "y0"}
        root, tip = pts[first[0]] if first else ((0.0, 0.0), (0.5 * a, 0.5 * b))
        if first and opposite[first[0]] in supported:
            tip = (0.5 * a, 0.5 * b)
        self.root_xy, self.tip_xy, self.centre_xy = np.array(root), np.array(tip), np.array([0.5 * a, 0.5 * b])
        self.tip_rotation = 2 if not first or first[0] in ("x0", "x1") else 1   # theta_y about e2, else theta_x

    def kinematics(self) -> dict:
        s, m = self.solver, self.msolver
        return self.frame.kinematics(s.u, s.v, s.a, None if m is None else (m.u, m.v, m.a))

    def advance(self, h, F):
        """One step ``h`` of the plate (and of its membrane) under the window's nodal loads ``F`` (nn x
        load_columns) plus the scene's own loads; returns the Newton iterations (1: linear)."""
        L = F.reshape(self.frame.n_nodes, self.load_columns)
        Fb, Fm = L[:, :3].ravel(), L[:, 3:].ravel()
        if self.scene_load is not None:       # the scene's own loads at the end of the step, evaluated once
            extra = self.scene_load(self.solver.time + h)
            Fb, Fm = Fb + extra[:self.plate.ndof], Fm + extra[self.plate.ndof:]
        its = self.solver.advance(h, Fb).iterations
        if self.msolver is not None:
            self.msolver.advance(h, Fm)
        return its

    def point(self, u, xy) -> np.ndarray:
        """(w, theta_x, theta_y) of dof vector ``u`` interpolated at the in-plane point ``xy``."""
        e, r, s = self.frame.locate(np.asarray(xy, float)[None, :])
        from structure_fem.plate import shape_functions

        N = shape_functions(r, s)[0][0]
        return N @ np.asarray(u, float).reshape(-1, 3)[self.frame.elements[e[0]]]

    def samples(self) -> dict:
        """time, nodes (nn, 3), tip (3,) displacement of the tip point, R (root to tip), theta (tip rotation
        about the clamped edge), energy, tip_deflection and centre_deflection (w) [m]."""
        s, ms = self.solver, self.msolver
        u = s.u
        tip = self.point(u, self.tip_xy)
        root = self.point(u, self.root_xy)
        d_tip, d_root = tip[0] * self.frame.n, root[0] * self.frame.n
        energy = s.total_energy()
        if ms is not None:                    # the membrane's in-plane motion of the two points
            e12 = self.frame.R[:2]
            d_tip = d_tip + self.membrane.displacement_at(ms.u, [self.tip_xy])[0] @ e12
            d_root = d_root + self.membrane.displacement_at(ms.u, [self.root_xy])[0] @ e12
            energy += ms.total_energy()
        X_tip = self.frame.to_global([[*self.tip_xy, 0.0]])[0] + d_tip
        X_root = self.frame.to_global([[*self.root_xy, 0.0]])[0] + d_root
        m = None if ms is None else (ms.u, ms.u, ms.u)
        return {"time": s.time, "nodes": self.frame.kinematics(u, u, u, m)["x"], "tip": d_tip,
                "R": float(np.linalg.norm(X_tip - X_root)), "theta": float(tip[self.tip_rotation]),
                "energy": energy, "tip_deflection": float(tip[0]),
                "centre_deflection": float(self.point(u, self.centre_xy)[0])}


class PlateAdapter(Adapter):
    """``structure.adapter = "plate"``: one MITC4 plate per ``[[structures]]`` entry (module docstring)."""

    role = "structure"
    name = "plate"

    def initialize(self, config: dict) -> dict:
        import structure_fem as sf

        self.settings, self.dt, entries = plate_config(config)
        self.plates = {}
        try:
            for i, st in enumerate(entries):
                self.plates[st.name] = _One(st, i, self.settings)
        except (sf.StructureInputError, SceneError) as exc:
            raise AdapterError(f"structure: {exc}", ErrorCode.BAD_CONFIG) from None
        self.steps = 0
        return {"structures": [interface_entry(p.spec, p.frame, p.root_xy, p.tip_xy) for p in self.plates.values()],
                "kinematics": self.kinematics(), "output": self.samples()}

    def kinematics(self) -> dict:
        return {n: p.kinematics() for n, p in self.plates.items()}

    def samples(self) -> dict:
        """Per plate: what results.h5 records of it (:meth:`_One.samples`)."""
        return {n: p.samples() for n, p in self.plates.items()}

    def advance(self, window, t, dt, data_in):
        import structure_fem as sf

        t0 = time.perf_counter()
        loads = data_in.get("loads", {})
        n_sub = max(1, int(round(dt / self.dt)))
        h = dt / n_sub
        iters = 0
        for name, p in self.plates.items():
            layout = "n_nodes x 5: F_w, M_x, M_y, F_1, F_2" if p.load_columns == 5 else "n_nodes x 3: F_w, M_x, M_y"
            F = window_load(loads, name, p.frame.n_nodes * p.load_columns, window, layout)
            for _ in range(n_sub):
                try:
                    iters += p.advance(h, F)
                except sf.StructureInputError as exc:
                    raise AdapterError(f"structure {name!r}: {exc}", ErrorCode.DIVERGED) from None
        self.steps += n_sub
        self.last_output = {"output": self.samples(),
                            "stats": {"steps": n_sub, "iterations": iters, "wall": time.perf_counter() - t0}}
        return {"kinematics": self.kinematics()}

    def state_classes(self) -> tuple:
        from structure_fem.plate_dynamics import PlateState

        return (PlateState,)

    def _state(self):
        out = {n: p.solver.state() for n, p in self.plates.items()}
        out.update({f"{n}/membrane": p.msolver.state() for n, p in self.plates.items() if p.msolver is not None})
        return out

    def _set_state(self, state):
        parts = [(n, p.solver, p.plate.ndof) for n, p in self.plates.items()]
        parts += [(f"{n}/membrane", p.msolver, p.membrane.ndof)
                  for n, p in self.plates.items() if p.msolver is not None]
        for key_n, _, ndof in parts:  # every plate checked before any is touched
            if key_n not in state:
                raise AdapterError(f"structure: the state has no {key_n!r} (a plate without its membrane?)",
                                   ErrorCode.BAD_STATE)
            for key in ("u", "v", "a", "f_int", "f_ext"):
                shape = np.shape(getattr(state[key_n], key))
                if shape != (ndof,):
                    raise AdapterError(f"structure {key_n!r}: the state's {key} has shape {shape}, the plate has "
                                       f"{ndof} dofs (another mesh?)", ErrorCode.BAD_STATE)
        for key_n, solver, _ in parts:
            solver.set_state(state[key_n])

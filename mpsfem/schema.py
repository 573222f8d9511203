"""The scene schema: every key of a scene file, once, with its type, default, unit and meaning.

:data:`SCHEMA` holds the tables (``[scene]``, ``[fluid]``, ...), :data:`ARRAYS` the arrays of
tables (``[[fluid.regions]]``, ``[[walls]]``, ...). ``docs/scenes.md`` is generated from them
(mpsfem/schema_docs.py; ``python -m mpsfem.scene > docs/scenes.md``), so the documentation cannot
drift from the code. Choices and defaults come from the code that implements them where the
schema may import it: the PPE solvers of fluid_mps, the coupling schemes and accelerators, the
adapters of adapters.registry (with those of third-party entry points, looked up when a scene is
checked), the defaults of :class:`fluid_mps.MPSParameters`. structure_fem's are written out in
:data:`BEAM`, :data:`SOLVER`, :data:`GEOMETRIES` and :data:`RAYLEIGH_STIFFNESS` (a fluid-only run
never imports structure_fem) and tests/app/test_scene_spec.py holds them equal to the code's.
mpsfem/scene.py checks a scene against the schema; adapters/spec.py holds the typed sections
it resolves into.
"""
from __future__ import annotations

import inspect
from dataclasses import MISSING, dataclass, fields
from typing import Any

from adapters.registry import adapters as _registered
from mpsfem import schema_docs
from mpsfem.scene_checks import MAX_STEPS, MIN_DT, NOT_IN_SCENES
from coupler.schemes.settings import ACCELERATORS, SCHEMES
from fluid_mps import MPSParameters
from fluid_mps.ppe import PPESolver

REQUIRED = object()
OPTIONAL = object()  # a key that may be left out (then it is absent from the resolved table)


@dataclass(frozen=True)
class Key:
    type: str  # float | int | bool | str | strlist | vector | pair | box | float_or_auto | float_or_never
    default: Any
    unit: str
    doc: str
    choices: tuple = ()
    minimum: float | None = None  # inclusive
    positive: bool = False  # strictly > 0
    maximum: float | None = None


def _code_defaults(cls_or_function) -> dict[str, Any]:
    """Defaults of a dataclass's fields or of a function's keyword arguments."""
    if hasattr(cls_or_function, "__dataclass_fields__"):
        out = {}
        for f in fields(cls_or_function):
            if f.default is not MISSING:
                out[f.name] = f.default
            elif f.default_factory is not MISSING:
                out[f.name] = f.default_factory()
        return out
    return {k: p.default for k, p in inspect.signature(cls_or_function).parameters.items()
            if p.default is not inspect.Parameter.empty}


MPS = _code_defaults(MPSParameters)  # [fluid] keys that are MPS parameters
# structure_fem's own defaults and choices, written out because a fluid-only run must not import
# structure_fem (tests/fluid/test_stability.py); tests/app/test_scene_spec.py holds them equal to the code's
BEAM = {"direction": (0.0, 1.0), "nu": 0.3, "n_elements": 20, "rayleigh": (0.0, 0.0), "geometry": "corotational",
        "plane_strain": False, "rayleigh_stiffness": "material"}  # structure_fem.Beam argument -> default
SOLVER = {"scheme": "newmark", "beta": 0.25, "gamma": 0.5, "rho_inf": 0.9, "alpha": -0.05, "tol": 1.0e-8,
          "max_iter": 30, "bisections": 4}  # structure_fem.BeamSolver argument -> default
INTEGRATORS = ("newmark", "generalized-alpha", "hht")  # BeamSolver(scheme=...)
GEOMETRIES = ("corotational", "linear")  # structure_fem.beam.GEOMETRIES
RAYLEIGH_STIFFNESS = ("material", "tangent", "initial")  # structure_fem.beam.RAYLEIGH_STIFFNESS


class _adapter_names:
    """The choices of ``<role>.adapter``: the adapters of adapters.registry, the built-in ones and
    those of entry points, looked up when a scene is checked (so an adapter installed later counts).
    The ones of scene_checks.NOT_IN_SCENES are left out of the listed choices but still pass the choice
    check, so that scene_checks refuses them with their reason rather than as an unknown name."""

    def __init__(self, role: str):
        self.role = role

    def __iter__(self):
        return iter(tuple(n for n in _registered()[self.role] if (self.role, n) not in NOT_IN_SCENES))

    def __contains__(self, name) -> bool:
        return name in _registered()[self.role]

    def __bool__(self) -> bool:
        return True

    def __repr__(self) -> str:
        return repr(tuple(self))


BOX_DOC = "[[x0, y0], [x1, y1]]: lower-left and upper-right corners"  # ([[x0, y0, z0], [x1, y1, z1]] in 3D)


def dim_default(value, dim: int):
    """A vector default in ``dim`` coordinates: the schema writes them in 2D (x, y) with the last
    axis vertical, so in 3D a 2D default (a, b) becomes (a, 0, b) (gravity (0, -9.81) -> (0, 0, -9.81))."""
    if dim == 3 and isinstance(value, list) and len(value) == 2 and not isinstance(value[0], list):
        return [value[0], 0.0, value[1]]
    return value

# the tables are data, one Key a key: rows of the same shape by design (duplicates lists them)
SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "name": Key("str", REQUIRED, "", "Scene name; also the default output folder runs/<name>: no '/', no "
            "control or format characters (e.g. the right-to-left override U+202E), not \".\" or \"..\"."),
        "description": Key("str", "", "", "One line shown by `mpsfem scenes`."),
        "dim": Key("int", 2, "",
            "Number of space dimensions, 2 (x, y) or 3 (x, y, z); the last axis is vertical. Vector keys and box "
            "corners take dim coordinates; a 2D default (a, b) reads (a, 0, b) in 3D (gravity [0, 0, -9.81]). "
            "[[structures]] are beams in 2D and plates (kind = \"plate\") in 3D.", choices=(2, 3)),
        "t_end": Key("float", REQUIRED, "s", "Simulated end time.", positive=True),
        "output_interval": Key("float", 0.05, "s", "Simulated time between saved particle frames.", positive=True),
    },
    "fluid": {
        "spacing": Key("float", REQUIRED, "m", "Initial particle spacing l0.", positive=True),
        "dt": Key("float_or_auto", "auto", "s",
            "Fluid time step, or \"auto\": dt = courant l0 / max(|u|max, sqrt(2 g H)), capped by 0.2 l0^2/nu. "
            f"A step below {MIN_DT:g} s, or one that needs more than {MAX_STEPS:.0e} steps to t_end, is refused."),
        "courant": Key("float", 0.2, "",
            "Courant number used when dt = \"auto\" (at most 0.5).", positive=True, maximum=0.5),
        "density": Key("float", MPS["density"], "kg/m^3", "Fluid density rho.", positive=True),
        "viscosity": Key("float", MPS["viscosity"], "m^2/s",
            "Kinematic viscosity nu (0 skips the viscous term).", minimum=0.0),
        "gravity": Key("vector", list(MPS["gravity"]), "m/s^2", "Gravity vector g."),
        "re_ratio": Key("float", MPS["re_ratio"], "",
            "Influence radius re / l0 (the paper uses 2.1).", minimum=1.5, maximum=4.5),
        "gamma": Key("float", MPS["gamma"], "",
            "Weight of the number-density term in the mixed-source PPE (eq. 8).", minimum=0.0, maximum=1.0),
        "surface_threshold": Key("float", MPS["surface_threshold"], "",
            "Free surface when |F| > surface_threshold |F|0 (eq. 10) and n < surface_beta n0.", positive=True),
        "surface_beta": Key("float", MPS["surface_beta"], "",
            "Particles with n >= surface_beta n0 are never free-surface particles.", positive=True, maximum=1.0),
        "surface_beta_low": Key("float", MPS["surface_beta_low"], "",
            "Particles with n < surface_beta_low n0 are always free-surface particles.", positive=True, maximum=1.0),
        "gradient": Key("str", MPS["gradient"], "",
            "Pressure gradient model: \"sum\" (eq. 3, (P_i + P_j)) or \"min\" (Koshizuka 1998, P_j - P_min).",
            choices=("sum", "min")),
        "negative_pressure": Key("str", MPS["negative_pressure"], "",
            "\"clamp\" sets negative PPE pressures to 0 (no tension in free-surface flow); \"keep\" keeps them.",
            choices=("clamp", "keep")),
        "compressibility": Key("float", MPS["compressibility"], "1/Pa",
            "Quasi-compressibility alpha of the PPE diagonal (Ikeda et al. 2001): -alpha rho/dt^2 P on the left"
            " of eq. 8; damps the pressure spikes that break dam breaks at fine spacing (docs/validation.md); 0"
            " = off.", minimum=0.0),
        "wall_neumann": Key("bool", MPS["wall_neumann"], "",
            "Dummy particles enter the PPE rows as P_i + rho g.dr (hydrostatic Neumann wall) instead of being "
            "left out."),
        "collision": Key("bool", MPS["collision"], "",
            "Collision model of Lee et al. (2011) against particle clustering."),
        "collision_distance": Key("float", MPS["collision_distance"], "l0",
            "Pairs closer than this (in spacings) that approach are corrected.", positive=True, maximum=1.0),
        "restitution": Key("float", MPS["restitution"], "",
            "Restitution coefficient of the collision model.", minimum=0.0, maximum=1.0),
        "ppe_method": Key("str", MPS["ppe_method"], "",
            "PPE solver: \"amg\" (CG + reused smoothed-aggregation AMG, numba), \"pyamg\" (the same with pyamg and "
            "scipy's CG), \"ic0\", \"jacobi\", \"direct\".", choices=PPESolver.METHODS),
        "ppe_tolerance": Key("float", MPS["ppe_tolerance"], "",
            "Relative residual at which the PPE iteration stops.", positive=True, maximum=0.01),
        "ppe_replay_tolerance": Key("float", MPS["ppe_replay_tolerance"], "",
            "The PPE tolerance in the re-iterations of an implicit window (fluid.freeze_in_iterations): the "
            "fluid's response is only as smooth as its PPE solution, and with ppe_tolerance the coupling "
            "residual of a plate at rest stalled near 1e-6 of its thickness (docs/coupling.md).", positive=True,
            maximum=0.01),
        "ppe_maxiter": Key("int", MPS["ppe_maxiter"], "", "Iteration limit of the PPE solver.", positive=True),
        "ppe_residual_limit": Key("float", MPS["ppe_residual_limit"], "",
            "A PPE solve that stops at ppe_maxiter with a relative residual above ppe_tolerance is counted "
            "(results.h5 attributes ppe_missed, ppe_worst_residual); above max(ppe_residual_limit, "
            "ppe_tolerance) it has failed (see on_ppe_nonconvergence). Measured: every solve of the built-in "
            "scenes reaches 1e-8 in at most 17 iterations (docs/accuracy.md).", positive=True, maximum=0.1),
        "on_ppe_nonconvergence": Key("str", MPS["on_ppe_nonconvergence"], "",
            "A failed PPE solve (above ppe_residual_limit): \"stop\" ends the run with status \"diverged\" and says"
            " what to change; \"warn\" logs it, counts it (results.h5 attribute ppe_failed) and goes on.",
            choices=("stop", "warn")),
        "warm_start": Key("bool", MPS["warm_start"], "", "Start the PPE iteration from the previous pressure."),
        "amg_rebuild_interval": Key("int", MPS["amg_rebuild_interval"], "steps",
            "Steps between AMG hierarchy rebuilds (and cell reordering of particles).", positive=True),
        "velocity_limit": Key("float", MPS["velocity_limit"], "m/s",
            "Speed beyond which the run is declared diverged; 0 = 10 sqrt(2 g H) + 10 m/s.", minimum=0.0),
        "max_particles": Key("int", 2000000, "",
            "Size guard: a scene whose tank, walls and fluid would make more particles than this is refused "
            "before anything is built (raise it to run such a scene).", positive=True),
        "threads": Key("int", MPS["threads"], "",
            "Threads of the particle kernels (0 = all cores). More than 1 pays only on cores nobody else uses: "
            "a kernel waits for its slowest thread, and a descheduled one stalls the step (measured: 17x slower"
            " beside another simulation on 2 cores). Results are the same bits for any count.", minimum=0),
        "interface_load": Key("str", "reaction", "",
            "Load handed to the structures: \"reaction\" (each structure particle gets minus its share of the "
            "fluid's eq. 3 pressure force, so the structure receives exactly what the fluid loses) or "
            "\"pressure\" (wetted face pressures times face length; docs/method.md).",
            choices=("reaction", "pressure")),
        "freeze_in_iterations": Key("bool", True, "",
            "Implicit coupling: every re-iteration of a window keeps the free-surface flags, dry structure "
            "particles and colliding pairs of the window's first iteration (fluid_mps/switches.py), so that the "
            "fluid's response is a smooth function of the interface motion and the iterations can converge "
            "(docs/coupling.md); false decides them again in every iteration."),
        "adapter": Key("str", "mps", "",
            "Fluid participant of a coupled run (docs/coupling.md): \"mps\" (fluid_mps), \"external\" (the "
            "program of fluid.command, speaking docs/protocol.md) or any adapter registered under the entry-point "
            "group mpsfem.adapters. \"added_mass\" (adapters/toy.py, a linear stand-in fluid for testing schemes) is "
            "refused here: tests build it in Python with its options.",
            choices=_adapter_names("fluid")),
        "command": Key("strlist", [], "",
            "adapter = \"external\": the program and its arguments; the coupler's endpoint is appended as the "
            "last argument."),
    },
    "tank": {
        "interior": Key("box", REQUIRED, "m",
            "Inside of the rectangular tank, [[x0, y0], [x1, y1]]: lower-left and upper-right corners "
            "([[x0, y0, z0], [x1, y1, z1]] in 3D, where the two side walls normal to y get the floor's wall model). "
            "The wall particles stand on the lattice of the lower corner: a side that is not a whole number of "
            "spacings long moves to the nearest one (at most half a spacing; `mpsfem validate` names it), the "
            "height of an open tank stays."),
        "open_top": Key("bool", True, "", "No lid: particles that fly out over the walls are removed (and counted)."),
    },
    "output": {
        "frames": Key("bool", True, "",
            "Save particle frames (position, velocity, pressure, kind) every output_interval."),
        "xdmf": Key("bool", True, "",
            "Write results.xdmf next to results.h5 for ParaView (rewritten after the first frame, then at most "
            "every 10 s of wall time, and at the end)."),
        "checkpoint_interval": Key("float", 30.0, "s",
            "Fluid-only runs: wall time between checkpoints of the solver in OUT/checkpoints/ (0 = none; the "
            "first after the first step, the newest 2 kept); `mpsfem run --restart OUT` resumes from the last. "
            "Coupled runs take coupling.checkpoint_interval.", minimum=0.0),
        "checkpoint_steps": Key("int", 0, "steps",
            "Fluid-only runs: also checkpoint every this many steps (0 = by wall time only).", minimum=0),
    },
    "structure": {
        "dt": Key("float", 0.002, "s",
            "Structure time step (Newmark, docs/method.md eqs. 13-14); the last step is shortened to end at t_end. "
            f"Structure-only runs: a step below {MIN_DT:g} s, or more than {MAX_STEPS:.0e} steps, is refused.",
            positive=True),
        "static": Key("bool", False, "",
            "true: static analysis with load stepping (loads at full value, ramps and releases ignored); the "
            "load steps are saved with time = load factor x t_end."),
        "integrator": Key("str", SOLVER["scheme"], "",
            "\"newmark\" (beta, gamma below; 1/4, 1/2 = average acceleration), \"generalized-alpha\" (Chung & "
            "Hulbert 1993, rho_inf) or \"hht\" (Hilber-Hughes-Taylor 1977, hht_alpha).",
            choices=INTEGRATORS),
        "beta": Key("float", SOLVER["beta"], "", "Newmark beta (integrator = \"newmark\").", positive=True),
        "gamma": Key("float", SOLVER["gamma"], "", "Newmark gamma (integrator = \"newmark\"; >= 1/2).", minimum=0.5),
        "rho_inf": Key("float", SOLVER["rho_inf"], "",
            "Spectral radius at infinite frequency (integrator = \"generalized-alpha\").", minimum=0.0, maximum=1.0),
        "hht_alpha": Key("float", SOLVER["alpha"], "",
            "HHT alpha in [-1/3, 0] (integrator = \"hht\").", minimum=-0.3333333333333333, maximum=0.0),
        "newton_tolerance": Key("float", SOLVER["tol"], "",
            "Relative residual at which Newton-Raphson stops (co-rotational beams).", positive=True, maximum=0.01),
        "newton_max_iterations": Key("int", SOLVER["max_iter"], "",
            "Newton iterations per time or load step before the run is declared diverged.", positive=True),
        "newton_bisections": Key("int", SOLVER["bisections"], "",
            "A time step of a co-rotational beam whose Newton iteration fails is done again as two half steps "
            "under the same load, down to dt / 2**newton_bisections, before the run is declared diverged (0 = "
            "never).", minimum=0, maximum=20),
        "load_steps": Key("int", 10, "",
            "Equal load increments of a static analysis (also used for initial = \"static\"); a failed increment "
            "is bisected up to 6 times.", positive=True),
        "initial": Key("str", "rest", "",
            "Initial state of a dynamic run: \"rest\" (undeformed, at rest) or \"static\" (at rest in the static "
            "equilibrium under the full loads, e.g. a tip load released at t = 0 with release_time = 0).",
            choices=("rest", "static")),
        "output_every": Key("int", 1, "steps",
            "Save the structure state every this many time steps (and always the last one).", positive=True),
        "adapter": Key("str", "beam", "",
            "Structure participant of a coupled run (docs/coupling.md): \"beam\" (structure_fem beams), \"skfem\" "
            "(plane-strain continuum plate of scikit-fem, linear), \"external\" (the program of "
            "structure.command) or any adapter registered under the entry-point group mpsfem.adapters.",
            choices=_adapter_names("structure")),
        "command": Key("strlist", [], "",
            "adapter = \"external\": the program and its arguments, e.g. [\"python\", \"examples/external_beam.py\"];"
            " the coupler's endpoint is appended as the last argument."),
    },
    "coupling": {
        "k": Key("int", 10, "",
            "Fluid steps per structure step: structure.dt = k fluid.dt (docs/method.md eqs. 15-16); give either dt "
            "and the other is derived; a mismatch is refused, and so is a structure step longer than t_end.",
            positive=True),
        "scheme": Key("str", "serial-explicit", "",
            "\"serial-explicit\" (the paper: fluid k steps with eq. 16 motion, mean load of eq. 15, then the "
            "structure), \"parallel-explicit\" (both at once on the last exchanged data) or \"implicit\" (sub-"
            "iterations on the interface displacement).", choices=SCHEMES),
        "accelerator": Key("str", "iqn-ils", "",
            "implicit: update of the interface displacement, \"iqn-ils\" (quasi-Newton), \"aitken\" (dynamic "
            "relaxation) or \"constant\" (relaxation).", choices=ACCELERATORS),
        "relaxation": Key("float", 0.5, "",
            "implicit: initial (Aitken, IQN-ILS) or fixed (constant) relaxation factor.", positive=True, maximum=1.0),
        "tolerance": Key("float", 0.0001, "",
            "implicit: converged when |r| <= tolerance |d - d_n| (r = interface displacement residual, d - d_n "
            "its change over the window).", positive=True),
        "max_iterations": Key("int", 30, "",
            "implicit: iterations per window; a window that reaches them is not converged (see "
            "on_nonconvergence).", positive=True),
        "on_nonconvergence": Key("str", "stop", "",
            "implicit: a window that reaches max_iterations is logged with its residual and counted (results.h5"
            " attribute nonconverged_windows, /coupling/windows/converged); \"stop\" ends the run with status "
            "\"diverged\" and says what to change, \"warn\" accepts the window and goes on.", choices=("stop", "warn")),
        "iqn_columns": Key("int", 50, "",
            "implicit, IQN-ILS: largest number of secant columns used (this window's newest first, then earlier"
            " windows').", positive=True),
        "iqn_reuse": Key("int", 8, "windows",
            "implicit, IQN-ILS: earlier windows whose secant columns are reused (IQN-ILS(q)); 0 = this window's"
            " only.", minimum=0),
        "iqn_filter": Key("float", 0.001, "",
            "implicit, IQN-ILS: drop tolerance of the QR filter: a column whose part independent of the newer "
            "ones is below this fraction of its norm is left out (0 = no filter).", minimum=0.0, maximum=1.0),
        "trust_region": Key("float", 0.5, "l0",
            "implicit: no iterate may move an interface node farther than this many fluid particle spacings "
            "from the window's predictor (a longer quasi-Newton or Newton step is halved until it fits): keeps "
            "iterates within what the fluid can follow at low density ratio; 0 = off (also off when the fluid "
            "reports no spacing).", minimum=0.0),
        "newton_fallback": Key("bool", True, "",
            "implicit: a window the accelerator does not converge in max_iterations goes on by Newton's method, "
            "with the Jacobian of the interface fixed point by finite differences (one evaluation of both sides "
            "per interface unknown), Broyden updates and at most max_iterations more evaluations; only what it "
            "does not converge either counts as not converged (docs/coupling.md)."),
        "newton_max_unknowns": Key("int", 400, "",
            "implicit: the largest interface (unknowns of the displacement vector) newton_fallback applies to; "
            "a larger one stays with the accelerator.", positive=True),
        "window_splits": Key("int", 2, "",
            "implicit: a window that neither the accelerator nor newton_fallback converges is taken again as "
            "two half windows (k/2 fluid steps, the structure at dt/2), each of which may split again, up to "
            "this many times (and down to one fluid step); 0 = never.", minimum=0),
        "predictor": Key("str", "velocity", "",
            "implicit: the first iterate of a window's interface motion, \"velocity\" (x + dt v) or "
            "\"acceleration\" (x + dt v + dt^2 a / 2, the eq. 16 extrapolation). The converged window does not "
            "depend on it; at low density ratio the structure's acceleration changes sign from window to window "
            "and \"acceleration\" starts far off (docs/coupling.md).", choices=("velocity", "acceleration")),
        "transport": Key("str", "ipc", "",
            "mpsfem run: the three processes talk over \"ipc\" (a socket file) or \"tcp\" (loopback).",
            choices=("ipc", "tcp")),
        "heartbeat_timeout": Key("float", 5.0, "s",
            "A peer silent for this long (no heartbeat) is declared lost and the run stops with its name.",
            positive=True),
        "start_timeout": Key("float", 60.0, "s",
            "How long the coupler waits for both peers to connect.", positive=True),
        "instability_growth": Key("float", 1.5, "",
            "Explicit schemes: added-mass instability when the interface residual grows by this factor in each "
            "of instability_windows windows ...", minimum=1.0),
        "instability_windows": Key("int", 6, "",
            "... consecutive windows and is above instability_floor ...", positive=True),
        "instability_floor": Key("float", 0.001, "h",
            "... (in units of the structure thickness), or above instability_limit.", minimum=0.0),
        "instability_limit": Key("float", 0.5, "h",
            "Explicit schemes: a window whose structure ends this many thicknesses away from where eq. 16 moved"
            " its particles stops the run.", positive=True),
        "oscillation_windows": Key("int", 12, "windows",
            "Explicit schemes: an oscillation (limit cycle) is reported when the window-to-window change of the"
            " load flips sign in each of this many windows ... (0 = off)", minimum=0),
        "oscillation_threshold": Key("float", 0.02, "",
            "... and its median exceeds this fraction of the mean load; reported once, in run.log and the "
            "results.h5 attribute oscillation, with the advice.", minimum=0.0),
        "acceleration_relaxation": Key("float", 1.0, "",
            "Explicit schemes: the accelerations handed to eq. 16 are beta a_new + (1 - beta) a_previous (beta "
            "= this value; 1 = the structure's own).", positive=True, maximum=1.0),
        "checkpoint_interval": Key("float", 30.0, "s",
            "Wall time between checkpoints of the coupler and both solvers in OUT/checkpoints/ (0 = none; with "
            "checkpoint_windows = 0 the first comes after the first window); `mpsfem run --restart OUT` resumes "
            "from the last.", minimum=0.0),
        "checkpoint_windows": Key("int", 0, "windows",
            "Also checkpoint every this many windows (0 = by wall time only).", minimum=0),
        "checkpoint_keep": Key("int", 2, "", "Checkpoints kept (the oldest are deleted).", positive=True),
        "curve_keys": Key("str", "", "",
            "Folder of CurveZMQ key files made by `mpsfem keygen DIR coupler|fluid|structure`: the coupler "
            "admits only the keys DIR/fluid.key and DIR/structure.key, and `mpsfem run` gives each peer its "
            "DIR/<role>.key_secret (\"\" = no encryption)."),
    },
}

ARRAYS: dict[str, dict[str, Key]] = {
    "fluid.regions": {
        "box": Key("box", REQUIRED, "m",
            "Box filled with fluid particles on the lattice of the spacing, [[x0, y0], [x1, y1]]: lower-left "
            "and upper-right corners (three coordinates each in 3D)."),
    },
    "walls": {
        "name": Key("str", "", "", "Optional label."),
        "box": Key("box", REQUIRED, "m",
            "Rigid solid box (dividing wall, step, obstacle), [[x0, y0], [x1, y1]]: lower-left and upper-right "
            "corners (three coordinates each in 3D); its faces get wall and dummy layers. The fluid inside it is "
            "removed; walls that leave no fluid particle are refused."),
    },
    "probes": {
        "name": Key("str", REQUIRED, "", "Probe name; output under /probes/<name>."),
        "position": Key("vector", REQUIRED, "m",
            "Point sampled every fluid step; on a solid face it reads what a wall sensor reads."),
    },
    "structures": {
        "name": Key("str", REQUIRED, "", "Structure name; output under /structure/<name>."),
        "kind": Key("str", "beam", "",
            "Structure model: a clamped-free plate per unit width as a 2D beam.", choices=("beam",)),
        "root": Key("vector", REQUIRED, "m", "Centre of the clamped end. The centre line must not run inside a "
            "fluid region (it may touch one)."),
        "direction": Key("vector", [float(v) for v in BEAM["direction"]], "",
            "Vector from the root to the free end (normalised; must not be zero)."),
        "length": Key("float", REQUIRED, "m", "Length L from root to free end.", positive=True),
        "thickness": Key("float", REQUIRED, "m", "Thickness h (A = h, I = h^3/12 per unit width).", positive=True),
        "density": Key("float", REQUIRED, "kg/m^3", "Density rho (mass per length rho h).", positive=True),
        "youngs_modulus": Key("float", REQUIRED, "Pa", "Young's modulus E.", positive=True),
        "poisson_ratio": Key("float", BEAM["nu"], "",
            "Poisson's ratio nu, in (-1, 0.5); used with plane_strain.", minimum=-1.0, maximum=0.5),
        "plane_strain": Key("bool", BEAM["plane_strain"], "", "Use E / (1 - nu^2) (bending of a wide plate)."),
        "elements": Key("int", BEAM["n_elements"], "", "Number of equal beam elements.", positive=True, maximum=100000),
        "rayleigh": Key("pair", list(BEAM["rayleigh"]), "[1/s, s]",
            "[alpha1, alpha2]: Rayleigh damping C = alpha1 M + alpha2 K (docs/method.md eq. 12; K = material tangent"
            " at the start of each step).", minimum=0.0),
        "geometry": Key("str", BEAM["geometry"], "",
            "\"corotational\" (large rotations, small strains; Crisfield) or \"linear\" (small-displacement Euler-"
            "Bernoulli).", choices=GEOMETRIES),
        "damping_stiffness": Key("str", BEAM["rayleigh_stiffness"], "",
            "Which K enters alpha2 K: material tangent, full tangent or initial stiffness (docs/structure.md).",
            choices=RAYLEIGH_STIFFNESS),
    },
    "structures.loads": {
        "kind": Key("str", REQUIRED, "",
            "\"tip_force\" (force of fixed direction at the free end), \"pressure\" (uniform pressure on one face) "
            "or \"gravity\" (self weight rho h g).", choices=("tip_force", "pressure", "gravity")),
        "force": Key("vector", [0.0, 0.0], "N/m", "tip_force: [Fx, Fy] per unit width, fixed direction."),
        "value": Key("float", 0.0, "Pa", "pressure: value p, pushing on the face (towards the other face)."),
        "face": Key("str", "left", "",
            "pressure: face relative to direction (left = direction turned +90 degrees).", choices=("left", "right")),
        "follower": Key("bool", True, "",
            "pressure: follows the deformed face (with load stiffness) instead of acting on the undeformed one."),
        "acceleration": Key("vector", [0.0, -9.81], "m/s^2", "gravity: acceleration g."),
        "ramp_time": Key("float", 0.0, "s",
            "Dynamic runs: the load grows linearly from 0 to full over this time (0 = applied at once).", minimum=0.0),
        "release_time": Key("float_or_never", "never", "s",
            "Dynamic runs: the load is removed from this time on (\"never\" = kept)."),
    },
}


EDGES = ("x0", "x1", "y0", "y1")  # a plate's edges: x0, x1 the sides of width b at 0 and a along e1; y0, y1 likewise
ARRAYS["structures.plate"] = {  # [[structures]] of a 3D scene (scene.dim = 3): adapters.plate.PlateSpec
    "name": Key("str", REQUIRED, "", "Structure name; output under /structure/<name>."),
    "kind": Key("str", "plate", "",
        "Structure model in 3D: a rectangular Mindlin-Reissner plate (structure_fem, MITC4 elements; "
        "structure.adapter = \"plate\").", choices=("plate",)),
    "origin": Key("vector", REQUIRED, "m", "Corner (0, 0) of the plate's mid-surface, which must not lie inside a "
        "fluid region (it may touch one)."),
    "axis_a": Key("vector", REQUIRED, "", "Direction e1 of the side `length` from the origin (normalised)."),
    "axis_b": Key("vector", OPTIONAL, "",
        "Direction of the side `width` (made orthogonal to e1); give it or `normal` (then e2 = normal x e1)."),
    "normal": Key("vector", OPTIONAL, "", "The plate's normal n (the \"top\" face is on its side), instead of axis_b."),
    "length": Key("float", REQUIRED, "m", "Side a along e1.", positive=True),
    "width": Key("float", REQUIRED, "m", "Side b along e2.", positive=True),
    "thickness": Key("float", REQUIRED, "m", "Thickness h (>= 2 particle layers in a coupled scene).", positive=True),
    "density": Key("float", REQUIRED, "kg/m^3", "Density rho.", positive=True),
    "youngs_modulus": Key("float", REQUIRED, "Pa", "Young's modulus E.", positive=True),
    "poisson_ratio": Key("float", 0.3, "", "Poisson's ratio nu, in (-1, 0.5).", minimum=-1.0, maximum=0.5),
    "elements": Key("int", 8, "", "MITC4 elements along e1.", positive=True, maximum=10000),
    "elements_width": Key("int", 8, "", "MITC4 elements along e2.", positive=True, maximum=10000),
    "clamped": Key("strlist", ["x0"], "", "Clamped edges, of \"x0\", \"x1\" (the sides of width b at 0 and a along e1),"
                   " \"y0\", \"y1\" (the sides of length a at 0 and b along e2)."),
    "simply_supported": Key("strlist", [], "", "Simply supported edges (the same names); the others are free."),
    "faces": Key("strlist", ["top", "bottom"], "",
        "Wetted faces that get structure particles: \"top\" (the side of n = e1 x e2) and / or \"bottom\"."),
    "rayleigh": Key("pair", [0.0, 0.0], "[1/s, s]", "[alpha1, alpha2]: Rayleigh damping C = alpha1 M + alpha2 K.",
                    minimum=0.0),
    "membrane": Key("bool", True, "",
        "Give the plate its in-plane (plane-stress) part: it receives the in-plane forces of the fluid (on its free "
        "edges, on a deflected face) and moves its particles in its plane; false: bending only, the in-plane "
        "forces go straight to the supports."),
}
ARRAYS["structures.plate.loads"] = {
    "kind": Key("str", REQUIRED, "", "\"pressure\" (uniform, on one face) or \"gravity\" (self weight rho h g.n).",
                choices=("pressure", "gravity")),
    "value": Key("float", 0.0, "Pa", "pressure: value p, pushing on the face (towards the other face)."),
    "face": Key("str", "top", "", "pressure: the face it acts on.", choices=("top", "bottom")),
    "acceleration": Key("vector", [0.0, 0.0, -9.81], "m/s^2", "gravity: acceleration g."),
    "ramp_time": ARRAYS["structures.loads"]["ramp_time"],
    "release_time": ARRAYS["structures.loads"]["release_time"],
}
PLATE_LOAD_KEYS = {"pressure": ("kind", "value", "face", "ramp_time", "release_time"),
                   "gravity": ("kind", "acceleration", "ramp_time", "release_time")}

LOAD_KEYS = {  # keys of [[structures.loads]] that apply to each kind
    "tip_force": ("kind", "force", "ramp_time", "release_time"),
    "pressure": ("kind", "value", "face", "follower", "ramp_time", "release_time"),
    "gravity": ("kind", "acceleration", "ramp_time", "release_time"),
}

REQUIRED_SECTIONS = ("scene",)



def markdown() -> str:
    """The reference of every scene key (docs/scenes.md is this text; mpsfem/schema_docs.py writes it)."""
    return schema_docs.render(SCHEMA, ARRAYS, LOAD_KEYS, PLATE_LOAD_KEYS, REQUIRED, OPTIONAL)

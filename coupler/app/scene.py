"""Scene files: TOML in, a validated and fully defaulted scene dict out.

Every key is declared once in :data:`SCHEMA` with its type, default, unit and
meaning; ``docs/scenes.md`` is generated from it (``python -m coupler.app.scene``)
so the documentation cannot drift from the code. A bad scene raises
:class:`SceneError` naming the key and the reason; the command line turns it
into one line on stderr and exit code 2.
"""
from __future__ import annotations

import importlib.util

import copy
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
import tomllib
from typing import Any

from adapters.base import SceneError  # noqa: F401 (the scene errors are the adapters' own)


REQUIRED = object()


@dataclass(frozen=True)
class Key:
    type: str  # float | int | bool | str | vector | pair | box | float_or_auto | float_or_never
    default: Any
    unit: str
    doc: str
    choices: tuple = ()
    minimum: float | None = None  # inclusive
    positive: bool = False  # strictly > 0
    maximum: float | None = None


BOX_DOC = "[[x0, y0], [x1, y1]]: lower-left and upper-right corners"

SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "name": Key("str", REQUIRED, "", "Scene name; also the default output folder runs/<name>."),
        "description": Key("str", "", "", "One line shown by `mpsfem scenes`."),
        "dim": Key("int", 2, "", "Number of space dimensions (2; the kernels are written for any D).", choices=(2,)),
        "t_end": Key("float", REQUIRED, "s", "Simulated end time.", positive=True),
        "output_interval": Key("float", 0.05, "s", "Simulated time between saved particle frames.", positive=True),
    },
    "fluid": {
        "spacing": Key("float", REQUIRED, "m", "Initial particle spacing l0.", positive=True),
        "dt": Key("float_or_auto", "auto", "s", "Fluid time step, or \"auto\": dt = courant l0 / max(|u|max, sqrt(2 g H)), capped by 0.2 l0^2/nu."),
        "courant": Key("float", 0.2, "", "Courant number used when dt = \"auto\" (at most 0.5).", positive=True, maximum=0.5),
        "density": Key("float", 1000.0, "kg/m^3", "Fluid density rho.", positive=True),
        "viscosity": Key("float", 1.0e-6, "m^2/s", "Kinematic viscosity nu (0 skips the viscous term).", minimum=0.0),
        "gravity": Key("vector", [0.0, -9.81], "m/s^2", "Gravity vector g."),
        "re_ratio": Key("float", 2.1, "", "Influence radius re / l0 (the paper uses 2.1).", minimum=1.5, maximum=4.5),
        "gamma": Key("float", 0.01, "", "Weight of the number-density term in the mixed-source PPE (eq. 8).", minimum=0.0, maximum=1.0),
        "surface_threshold": Key("float", 0.9, "", "Free surface when |F| > surface_threshold |F|0 (eq. 10) and n < surface_beta n0.", positive=True),
        "surface_beta": Key("float", 0.97, "", "Particles with n >= surface_beta n0 are never free-surface particles.", positive=True, maximum=1.0),
        "surface_beta_low": Key("float", 0.8, "", "Particles with n < surface_beta_low n0 are always free-surface particles.", positive=True, maximum=1.0),
        "gradient": Key("str", "sum", "", "Pressure gradient model: \"sum\" (eq. 3, (P_i + P_j)) or \"min\" (Koshizuka 1998, P_j - P_min).", choices=("sum", "min")),
        "negative_pressure": Key("str", "clamp", "", "\"clamp\" sets negative PPE pressures to 0 (no tension in free-surface flow); \"keep\" keeps them.", choices=("clamp", "keep")),
        "compressibility": Key("float", 1.0e-8, "1/Pa", "Quasi-compressibility alpha of the PPE diagonal (Ikeda et al. 2001): -alpha rho/dt^2 P on the left of eq. 8; damps the pressure spikes that break dam breaks at fine spacing (docs/validation.md); 0 = off.", minimum=0.0),
        "wall_neumann": Key("bool", False, "", "Dummy particles enter the PPE rows as P_i + rho g.dr (hydrostatic Neumann wall) instead of being left out."),
        "collision": Key("bool", True, "", "Collision model of Lee et al. (2011) against particle clustering."),
        "collision_distance": Key("float", 0.85, "l0", "Pairs closer than this (in spacings) that approach are corrected.", positive=True, maximum=1.0),
        "restitution": Key("float", 0.2, "", "Restitution coefficient of the collision model.", minimum=0.0, maximum=1.0),
        "ppe_method": Key("str", "amg", "", "PPE solver: \"amg\" (CG + reused smoothed-aggregation AMG, numba), \"pyamg\" (the same with pyamg and scipy's CG), \"ic0\", \"jacobi\", \"direct\".", choices=("amg", "pyamg", "ic0", "jacobi", "direct")),
        "ppe_tolerance": Key("float", 1.0e-8, "", "Relative residual at which the PPE iteration stops.", positive=True, maximum=1e-2),
        "ppe_maxiter": Key("int", 2000, "", "Iteration limit of the PPE solver.", positive=True),
        "ppe_residual_limit": Key("float", 1.0e-5, "", "A PPE solve that stops at ppe_maxiter with a relative residual above ppe_tolerance is counted (results.h5 attributes ppe_missed, ppe_worst_residual); above max(ppe_residual_limit, ppe_tolerance) it has failed (see on_ppe_nonconvergence). Measured: every solve of the built-in scenes reaches 1e-8 in at most 17 iterations (docs/accuracy.md).", positive=True, maximum=1e-1),
        "on_ppe_nonconvergence": Key("str", "stop", "", "A failed PPE solve (above ppe_residual_limit): \"stop\" ends the run with status \"diverged\" and says what to change; \"warn\" logs it, counts it (results.h5 attribute ppe_failed) and goes on.", choices=("stop", "warn")),
        "warm_start": Key("bool", True, "", "Start the PPE iteration from the previous pressure."),
        "amg_rebuild_interval": Key("int", 20, "steps", "Steps between AMG hierarchy rebuilds (and cell reordering of particles).", positive=True),
        "velocity_limit": Key("float", 0.0, "m/s", "Speed beyond which the run is declared diverged; 0 = 10 sqrt(2 g H) + 10 m/s.", minimum=0.0),
        "max_particles": Key("int", 2_000_000, "", "Size guard: a scene whose tank, walls and fluid would make more particles than this is refused before anything is built (raise it to run such a scene).", positive=True),
        "threads": Key("int", 1, "", "Threads of the particle kernels (0 = all cores). More than 1 pays only on cores nobody else uses: a kernel waits for its slowest thread, and a descheduled one stalls the step (measured: 17x slower beside another simulation on 2 cores). Results are the same bits for any count.", minimum=0),
        "interface_load": Key("str", "reaction", "", "Load handed to the structures: \"reaction\" (each structure particle gets minus its share of the fluid's eq. 3 pressure force, so the structure receives exactly what the fluid loses) or \"pressure\" (wetted face pressures times face length; docs/method.md).", choices=("reaction", "pressure")),
        "adapter": Key("str", "mps", "", "Fluid participant of a coupled run (docs/coupling.md): \"mps\" (fluid_mps) or \"external\" (the program of fluid.command, speaking docs/protocol.md).", choices=("mps", "external")),
        "command": Key("strlist", [], "", "adapter = \"external\": the program and its arguments; the coupler's endpoint is appended as the last argument."),
    },
    "tank": {
        "interior": Key("box", REQUIRED, "m", "Inside of the rectangular tank, " + BOX_DOC + "."),
        "open_top": Key("bool", True, "", "No lid: particles that fly out over the walls are removed (and counted)."),
    },
    "output": {
        "frames": Key("bool", True, "", "Save particle frames (position, velocity, pressure, kind) every output_interval."),
        "xdmf": Key("bool", True, "", "Write results.xdmf next to results.h5 for ParaView (rewritten after the first frame, then at most every 10 s of wall time, and at the end)."),
    },
    "structure": {
        "dt": Key("float", 0.002, "s", "Structure time step (Newmark, METHOD.md eqs. 13-14); the last step is shortened to end at t_end.", positive=True),
        "static": Key("bool", False, "", "true: static analysis with load stepping (loads at full value, ramps and releases ignored); the load steps are saved with time = load factor x t_end."),
        "integrator": Key("str", "newmark", "", "\"newmark\" (beta, gamma below; 1/4, 1/2 = average acceleration), \"generalized-alpha\" (Chung & Hulbert 1993, rho_inf) or \"hht\" (Hilber-Hughes-Taylor 1977, hht_alpha).", choices=("newmark", "generalized-alpha", "hht")),
        "beta": Key("float", 0.25, "", "Newmark beta (integrator = \"newmark\").", positive=True),
        "gamma": Key("float", 0.5, "", "Newmark gamma (integrator = \"newmark\"; >= 1/2).", minimum=0.5),
        "rho_inf": Key("float", 0.9, "", "Spectral radius at infinite frequency (integrator = \"generalized-alpha\").", minimum=0.0, maximum=1.0),
        "hht_alpha": Key("float", -0.05, "", "HHT alpha in [-1/3, 0] (integrator = \"hht\").", minimum=-1.0 / 3.0, maximum=0.0),
        "newton_tolerance": Key("float", 1.0e-8, "", "Relative residual at which Newton-Raphson stops (co-rotational beams).", positive=True, maximum=1e-2),
        "newton_max_iterations": Key("int", 30, "", "Newton iterations per time or load step before the run is declared diverged.", positive=True),
        "load_steps": Key("int", 10, "", "Equal load increments of a static analysis (also used for initial = \"static\"); a failed increment is bisected up to 6 times.", positive=True),
        "initial": Key("str", "rest", "", "Initial state of a dynamic run: \"rest\" (undeformed, at rest) or \"static\" (at rest in the static equilibrium under the full loads, e.g. a tip load released at t = 0 with release_time = 0).", choices=("rest", "static")),
        "output_every": Key("int", 1, "steps", "Save the structure state every this many time steps (and always the last one).", positive=True),
        "adapter": Key("str", "beam", "", "Structure participant of a coupled run (docs/coupling.md): \"beam\" (structure_fem beams), \"skfem\" (plane-strain continuum plate of scikit-fem, linear) or \"external\" (the program of structure.command).", choices=("beam", "skfem", "external")),
        "command": Key("strlist", [], "", "adapter = \"external\": the program and its arguments, e.g. [\"python\", \"examples/external_beam.py\"]; the coupler's endpoint is appended as the last argument."),
    },
    "coupling": {
        "k": Key("int", 10, "", "Fluid steps per structure step: structure.dt = k fluid.dt (METHOD.md eqs. 15-16); give either dt and the other is derived; a mismatch is refused.", positive=True),
        "scheme": Key("str", "serial-explicit", "", "\"serial-explicit\" (the paper: fluid k steps with eq. 16 motion, mean load of eq. 15, then the structure), \"parallel-explicit\" (both at once on the last exchanged data) or \"implicit\" (sub-iterations on the interface displacement).", choices=("serial-explicit", "parallel-explicit", "implicit")),
        "accelerator": Key("str", "iqn-ils", "", "implicit: update of the interface displacement, \"iqn-ils\" (quasi-Newton), \"aitken\" (dynamic relaxation) or \"constant\" (relaxation).", choices=("iqn-ils", "aitken", "constant")),
        "relaxation": Key("float", 0.5, "", "implicit: initial (Aitken, IQN-ILS) or fixed (constant) relaxation factor.", positive=True, maximum=1.0),
        "tolerance": Key("float", 1.0e-4, "", "implicit: converged when |r| <= tolerance |d - d_n| (r = interface displacement residual, d - d_n its change over the window).", positive=True),
        "max_iterations": Key("int", 30, "", "implicit: iterations per window; a window that reaches them is not converged (see on_nonconvergence).", positive=True),
        "on_nonconvergence": Key("str", "stop", "", "implicit: a window that reaches max_iterations is logged with its residual and counted (results.h5 attribute nonconverged_windows, /coupling/windows/converged); \"stop\" ends the run with status \"diverged\" and says what to change, \"warn\" accepts the window and goes on.", choices=("stop", "warn")),
        "iqn_columns": Key("int", 50, "", "implicit, IQN-ILS: largest number of secant columns used (this window's newest first, then earlier windows').", positive=True),
        "iqn_reuse": Key("int", 8, "windows", "implicit, IQN-ILS: earlier windows whose secant columns are reused (IQN-ILS(q)); 0 = this window's only.", minimum=0),
        "iqn_filter": Key("float", 1.0e-3, "", "implicit, IQN-ILS: drop tolerance of the QR filter: a column whose part independent of the newer ones is below this fraction of its norm is left out (0 = no filter).", minimum=0.0, maximum=1.0),
        "transport": Key("str", "ipc", "", "mpsfem run: the three processes talk over \"ipc\" (a socket file) or \"tcp\" (loopback).", choices=("ipc", "tcp")),
        "heartbeat_timeout": Key("float", 5.0, "s", "A peer silent for this long (no heartbeat) is declared lost and the run stops with its name.", positive=True),
        "start_timeout": Key("float", 60.0, "s", "How long the coupler waits for both peers to connect.", positive=True),
        "instability_growth": Key("float", 1.5, "", "Explicit schemes: added-mass instability when the interface residual grows by this factor in each of instability_windows windows ...", minimum=1.0),
        "instability_windows": Key("int", 6, "", "... consecutive windows and is above instability_floor ...", positive=True),
        "instability_floor": Key("float", 1.0e-3, "h", "... (in units of the structure thickness), or above instability_limit.", minimum=0.0),
        "instability_limit": Key("float", 0.5, "h", "Explicit schemes: a window whose structure ends this many thicknesses away from where eq. 16 moved its particles stops the run.", positive=True),
        "oscillation_windows": Key("int", 12, "windows", "Explicit schemes: an oscillation (limit cycle) is reported when the window-to-window change of the load flips sign in each of this many windows ... (0 = off)", minimum=0),
        "oscillation_threshold": Key("float", 0.02, "", "... and its median exceeds this fraction of the mean load; reported once, in run.log and the results.h5 attribute oscillation, with the advice.", minimum=0.0),
        "acceleration_relaxation": Key("float", 1.0, "", "Explicit schemes: the accelerations handed to eq. 16 are beta a_new + (1 - beta) a_previous (beta = this value; 1 = the structure's own).", positive=True, maximum=1.0),
        "checkpoint_interval": Key("float", 30.0, "s", "Wall time between checkpoints of the coupler and both solvers in OUT/checkpoints/ (0 = none); `mpsfem run --restart OUT` resumes from the last.", minimum=0.0),
        "checkpoint_windows": Key("int", 0, "windows", "Also checkpoint every this many windows (0 = by wall time only).", minimum=0),
        "checkpoint_keep": Key("int", 2, "", "Checkpoints kept (the oldest are deleted).", positive=True),
        "curve_keys": Key("str", "", "", "Folder of CurveZMQ key files made by `mpsfem keygen DIR coupler|fluid|structure`: the coupler admits only the keys DIR/fluid.key and DIR/structure.key, and `mpsfem run` gives each peer its DIR/<role>.key_secret (\"\" = no encryption)."),
    },
}

ARRAYS: dict[str, dict[str, Key]] = {
    "fluid.regions": {
        "box": Key("box", REQUIRED, "m", "Box filled with fluid particles on the lattice of the spacing, " + BOX_DOC + "."),
    },
    "walls": {
        "name": Key("str", "", "", "Optional label."),
        "box": Key("box", REQUIRED, "m", "Rigid solid box (dividing wall, step, obstacle), " + BOX_DOC + "; its faces get wall and dummy layers."),
    },
    "probes": {
        "name": Key("str", REQUIRED, "", "Probe name; output under /probes/<name>."),
        "position": Key("vector", REQUIRED, "m", "Point sampled every fluid step; on a solid face it reads what a wall sensor reads."),
    },
    "structures": {
        "name": Key("str", REQUIRED, "", "Structure name; output under /structure/<name>."),
        "kind": Key("str", "beam", "", "Structure model: a clamped-free plate per unit width as a 2D beam.", choices=("beam",)),
        "root": Key("vector", REQUIRED, "m", "Centre of the clamped end."),
        "direction": Key("vector", [0.0, 1.0], "", "Vector from the root to the free end (normalised; must not be zero)."),
        "length": Key("float", REQUIRED, "m", "Length L from root to free end.", positive=True),
        "thickness": Key("float", REQUIRED, "m", "Thickness h (A = h, I = h^3/12 per unit width).", positive=True),
        "density": Key("float", REQUIRED, "kg/m^3", "Density rho (mass per length rho h).", positive=True),
        "youngs_modulus": Key("float", REQUIRED, "Pa", "Young's modulus E.", positive=True),
        "poisson_ratio": Key("float", 0.3, "", "Poisson's ratio nu, in (-1, 0.5); used with plane_strain.", minimum=-1.0, maximum=0.5),
        "plane_strain": Key("bool", False, "", "Use E / (1 - nu^2) (bending of a wide plate)."),
        "elements": Key("int", 20, "", "Number of equal beam elements.", positive=True, maximum=100_000),
        "rayleigh": Key("pair", [0.0, 0.0], "[1/s, s]", "[alpha1, alpha2]: Rayleigh damping C = alpha1 M + alpha2 K (METHOD.md eq. 12; K = material tangent at the start of each step).", minimum=0.0),
        "geometry": Key("str", "corotational", "", "\"corotational\" (large rotations, small strains; Crisfield) or \"linear\" (small-displacement Euler-Bernoulli).", choices=("corotational", "linear")),
        "damping_stiffness": Key("str", "material", "", "Which K enters alpha2 K: material tangent, full tangent or initial stiffness (docs/structure.md).", choices=("material", "tangent", "initial")),
    },
    "structures.loads": {
        "kind": Key("str", REQUIRED, "", "\"tip_force\" (force of fixed direction at the free end), \"pressure\" (uniform pressure on one face) or \"gravity\" (self weight rho h g).", choices=("tip_force", "pressure", "gravity")),
        "force": Key("vector", [0.0, 0.0], "N/m", "tip_force: [Fx, Fy] per unit width, fixed direction."),
        "value": Key("float", 0.0, "Pa", "pressure: value p, pushing on the face (towards the other face)."),
        "face": Key("str", "left", "", "pressure: face relative to direction (left = direction turned +90 degrees).", choices=("left", "right")),
        "follower": Key("bool", True, "", "pressure: follows the deformed face (with load stiffness) instead of acting on the undeformed one."),
        "acceleration": Key("vector", [0.0, -9.81], "m/s^2", "gravity: acceleration g."),
        "ramp_time": Key("float", 0.0, "s", "Dynamic runs: the load grows linearly from 0 to full over this time (0 = applied at once).", minimum=0.0),
        "release_time": Key("float_or_never", "never", "s", "Dynamic runs: the load is removed from this time on (\"never\" = kept)."),
    },
}

LOAD_KEYS = {  # keys of [[structures.loads]] that apply to each kind
    "tip_force": ("kind", "force", "ramp_time", "release_time"),
    "pressure": ("kind", "value", "face", "follower", "ramp_time", "release_time"),
    "gravity": ("kind", "acceleration", "ramp_time", "release_time"),
}

REQUIRED_SECTIONS = ("scene",)


# --------------------------------------------------------------------------- loading
def builtin_scenes() -> dict[str, Path]:
    """Built-in scene name -> path of its TOML file inside the package."""
    folder = resources.files("coupler.app") / "scenes"
    out = {}
    for entry in folder.iterdir():
        if entry.name.endswith(".toml"):
            out[entry.name[:-5]] = Path(str(entry))
    return dict(sorted(out.items()))


def read_scene_text(scene: str) -> tuple[str, str]:
    """Return (TOML text, source description) of a file path or built-in name."""
    p = Path(scene)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise SceneError("", f"scene file {scene!r} not found")
        try:
            return p.read_text(encoding="utf-8"), str(p)
        except UnicodeDecodeError as exc:
            raise SceneError("", f"scene file {scene!r} is not a text file (TOML is UTF-8; byte {exc.start} "
                             f"is {exc.object[exc.start:exc.start + 1]!r})") from None
        except OSError as exc:
            raise SceneError("", f"cannot read the scene file {scene!r}: {exc.strerror or exc}") from None
    known = builtin_scenes()
    if scene not in known:
        raise SceneError("", f"no scene file or built-in scene named {scene!r} (built-in: {', '.join(known)})")
    return known[scene].read_text(), f"built-in scene {scene}"


def parse_toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("", f"{source} is not valid TOML: {exc}") from None


def parse_value(text: str):
    """A --set value read as TOML (a bare word that is not TOML is taken as a string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(raw: dict, assignment: str) -> None:
    """Apply one ``KEY=VALUE`` override by dotted path; integers index arrays of tables."""
    if "=" not in assignment:
        raise SceneError(assignment, "an override must read KEY=VALUE")
    path, value = assignment.split("=", 1)
    parts = [p for p in path.strip().split(".") if p]
    if not parts:
        raise SceneError(assignment, "empty key")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if not isinstance(node, (dict, list)):
            raise SceneError(path, f"{'.'.join(parts[:i])} is a value ({node!r}), not a table or an array: "
                             f"it has no key {part!r}")
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise SceneError(path, f"index {part} is out of range (the array has {len(node)} entries)")
            node = node[int(part)]
            continue
        if part not in node:
            node[part] = [] if nxt.isdigit() else {}
        node = node[part]
    last = parts[-1]
    val = parse_value(value.strip())
    if not isinstance(node, (dict, list)):
        raise SceneError(path, f"{'.'.join(parts[:-1])} is a value ({node!r}), not a table or an array: "
                         f"it has no key {last!r}")
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise SceneError(path, f"index {last} is out of range")
        node[int(last)] = val
    else:
        node[last] = val


# --------------------------------------------------------------------------- checking
def _type_check(key: str, spec: Key, value, dim: int):
    t = spec.type
    if t == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(key, f"must be a number (got {value!r})")
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(key, f"must be finite (got {value!r})")
    elif t == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(key, f"must be an integer (got {value!r})")
    elif t == "bool":
        if not isinstance(value, bool):
            raise SceneError(key, f"must be true or false (got {value!r})")
    elif t == "str":
        if not isinstance(value, str):
            raise SceneError(key, f"must be a string (got {value!r})")
    elif t == "float_or_auto":
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(key, f"must be a number or \"auto\" (got {value!r})")
        value = float(value)
        if not value > 0:
            raise SceneError(key, f"must be > 0 (got {value!r})")
    elif t == "strlist":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise SceneError(key, f"must be a list of strings (got {value!r})")
        value = list(value)
    elif t == "float_or_never":
        if value == "never":
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise SceneError(key, f"must be a number or \"never\" (got {value!r})")
        value = float(value)
        if value < 0:
            raise SceneError(key, f"must be >= 0 (got {value!r})")
    elif t == "pair":
        if not isinstance(value, list) or len(value) != 2 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
            raise SceneError(key, f"must be a list of 2 numbers (got {value!r})")
        value = [float(v) for v in value]
        if spec.minimum is not None and min(value) < spec.minimum:
            raise SceneError(key, f"entries must be >= {spec.minimum} (got {value!r})")
    elif t == "vector":
        if not isinstance(value, list) or len(value) != dim or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise SceneError(key, f"must be a list of {dim} numbers (got {value!r})")
        value = [float(v) for v in value]
        if not all(math.isfinite(v) for v in value):
            raise SceneError(key, f"must be finite (got {value!r})")
    elif t == "box":
        ok = (isinstance(value, list) and len(value) == 2 and all(
            isinstance(c, list) and len(c) == dim and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in c)
            for c in value))
        if not ok:
            raise SceneError(key, f"must be [[x0, y0], [x1, y1]] (got {value!r})")
        value = [[float(v) for v in c] for c in value]
        if not all(math.isfinite(v) for c in value for v in c):
            raise SceneError(key, f"corners must be finite (got {value!r})")
        if not all(value[1][d] > value[0][d] for d in range(dim)):
            raise SceneError(key, f"upper corner must be above and right of the lower corner (got {value!r})")
    if spec.choices and value not in spec.choices:
        raise SceneError(key, f"must be one of {', '.join(map(repr, spec.choices))} (got {value!r})")
    if isinstance(value, (int, float)) and not isinstance(value, bool) and t in ("float", "int"):
        if spec.positive and not value > 0:
            raise SceneError(key, f"must be > 0 (got {value!r})")
        if spec.minimum is not None and value < spec.minimum:
            raise SceneError(key, f"must be >= {spec.minimum} (got {value!r})")
        if spec.maximum is not None and value > spec.maximum:
            raise SceneError(key, f"must be <= {spec.maximum} (got {value!r})")
    return value


def _fill_table(prefix: str, table: dict, spec: dict[str, Key], dim: int, skip=()) -> dict:
    if not isinstance(table, dict):
        raise SceneError(prefix, "must be a table")
    for k in table:
        if k not in spec and k not in skip:
            raise SceneError(f"{prefix}.{k}", f"unknown key (known: {', '.join(spec)})")
    out = {}
    for k, s in spec.items():
        key = f"{prefix}.{k}"
        if k in table:
            out[k] = _type_check(key, s, table[k], dim)
        elif s.default is REQUIRED:
            raise SceneError(key, "is required")
        else:
            out[k] = copy.deepcopy(s.default)
    for k in skip:
        if k in table:
            out[k] = table[k]
    return out


def _fill_array(prefix: str, value, spec: dict[str, Key], dim: int) -> list:
    if not isinstance(value, list):
        raise SceneError(prefix, "must be an array of tables ([[...]])")
    return [_fill_table(f"{prefix}.{i}", t, spec, dim) for i, t in enumerate(value)]


def _inside(box_lo, box_hi, lo, hi, tol):
    return all(lo[d] >= box_lo[d] - tol and hi[d] <= box_hi[d] + tol for d in range(len(lo)))


def resolve(raw: dict) -> dict:
    """Validate a raw scene dict and return it with every default filled in."""
    if not isinstance(raw, dict):
        raise SceneError("", "a scene must be a TOML table")
    known = set(SCHEMA) | {"walls", "probes", "structures"}
    for k in raw:
        if k not in known:
            raise SceneError(k, f"unknown section (known: {', '.join(sorted(known))})")
    for k in REQUIRED_SECTIONS:
        if k not in raw:
            raise SceneError(k, "section is required")
    dim_raw = raw.get("scene", {}).get("dim", 2) if isinstance(raw.get("scene"), dict) else 2
    dim = dim_raw if isinstance(dim_raw, int) and not isinstance(dim_raw, bool) else 2
    sc: dict = {}
    sc["scene"] = _fill_table("scene", raw["scene"], SCHEMA["scene"], dim)
    _check_plain_name("scene.name", sc["scene"]["name"])
    if "fluid" in raw:
        fl = _fill_table("fluid", raw["fluid"], SCHEMA["fluid"], dim, skip=("regions",))
        fl["regions"] = _fill_array("fluid.regions", fl.get("regions", []), ARRAYS["fluid.regions"], dim)
        if not fl["regions"]:
            raise SceneError("fluid.regions", "a fluid needs at least one [[fluid.regions]] box")
        if fl["surface_beta_low"] > fl["surface_beta"]:
            raise SceneError("fluid.surface_beta_low", "must not exceed fluid.surface_beta")
        if fl["ppe_method"] == "pyamg" and importlib.util.find_spec("pyamg") is None:
            raise SceneError("fluid.ppe_method", '"pyamg" needs the optional pyamg package '
                             '(pip install "mpsfem[pyamg]"); the default "amg" does not')
        sc["fluid"] = fl
        if "tank" not in raw:
            raise SceneError("tank", "a scene with fluid needs a [tank]")
    if "tank" in raw:
        sc["tank"] = _fill_table("tank", raw["tank"], SCHEMA["tank"], dim)
    sc["output"] = _fill_table("output", raw.get("output", {}), SCHEMA["output"], dim)
    sc["walls"] = _fill_array("walls", raw.get("walls", []), ARRAYS["walls"], dim)
    sc["probes"] = _fill_array("probes", raw.get("probes", []), ARRAYS["probes"], dim)
    _resolve_structures(raw, sc, dim)
    _resolve_coupling(raw, sc, dim)
    _check_consistency(sc)
    return sc


def _structure_label(raw_table, i) -> str:
    name = raw_table.get("name") if isinstance(raw_table, dict) else None
    return f'structure "{name}"' if isinstance(name, str) and name else f"structure {i}"


def _resolve_structures(raw: dict, sc: dict, dim: int) -> None:
    """Fill ``[[structures]]`` (with their ``[[structures.loads]]``) and ``[structure]``.

    Every error names the key (``structures.<i>.<key>``) and, in its reason, the structure.
    They are added to ``sc`` only when the scene has structures, so fluid-only scenes keep
    their resolved form.
    """
    items = raw.get("structures", [])
    if not isinstance(items, list):
        raise SceneError("structures", "must be an array of tables ([[structures]])")
    if "structure" in raw and not items:
        raise SceneError("structure", "is given but the scene has no [[structures]]")
    if not items:
        return
    out = []
    for i, t in enumerate(items):
        label = _structure_label(t, i)
        try:
            st = _fill_table(f"structures.{i}", t, ARRAYS["structures"], dim, skip=("loads",))
            loads = st.get("loads", [])
            if not isinstance(loads, list):
                raise SceneError(f"structures.{i}.loads", "must be an array of tables ([[structures.loads]])")
            st["loads"] = []
            for j, ld in enumerate(loads):
                key = f"structures.{i}.loads.{j}"
                filled = _fill_table(key, ld, ARRAYS["structures.loads"], dim)
                allowed = LOAD_KEYS[filled["kind"]]
                for k in ld:
                    if k not in allowed:
                        raise SceneError(f"{key}.{k}", f"does not apply to a load of kind \"{filled['kind']}\" "
                                         f"(its keys: {', '.join(allowed)})")
                st["loads"].append({k: filled[k] for k in allowed})
            _check_structure(f"structures.{i}", st)
        except SceneError as exc:
            raise SceneError(exc.key, f"{exc.reason} ({label})") from None
        out.append(st)
    names = [st["name"] for st in out]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise SceneError(f"structures.{i}.name", f"structure names must be unique ({n!r} is used twice)")
    sc["structures"] = out
    sc["structure"] = _fill_table("structure", raw.get("structure", {}), SCHEMA["structure"], dim)


def _resolve_coupling(raw: dict, sc: dict, dim: int) -> None:
    """Fill ``[coupling]`` of a scene with fluid and structures; tie the two time steps.

    structure.dt = k fluid.dt (METHOD.md "Coupling"): when both are given they must
    agree; when one is omitted (fluid.dt = "auto" counts as omitted) it is derived
    from the other; when both are, fluid.dt is the Courant step of the initial state
    (courant l0 / sqrt(2 g H)) and structure.dt = k times it.
    """
    coupled = "fluid" in sc and bool(sc.get("structures"))
    if "coupling" in raw and not coupled:
        raise SceneError("coupling", "applies to scenes with both a [fluid] and [[structures]]")
    if not coupled:
        return
    cp = _fill_table("coupling", raw.get("coupling", {}), SCHEMA["coupling"], dim)
    sc["coupling"] = cp
    k = cp["k"]
    fl = sc["fluid"]
    st = sc["structure"]
    raw_st = raw.get("structure", {}) if isinstance(raw.get("structure"), dict) else {}
    have_s = "dt" in raw_st
    have_f = fl["dt"] != "auto"
    if have_s and have_f:
        if abs(st["dt"] - k * fl["dt"]) > 1e-9 * st["dt"]:
            raise SceneError("structure.dt", f"{st['dt']:g} s does not equal coupling.k x fluid.dt = {k} x "
                             f"{fl['dt']:g} s = {k * fl['dt']:g} s (the structure step must be k fluid steps; "
                             f"omit one of the two to derive it)")
    elif have_s:
        fl["dt"] = st["dt"] / k
    elif have_f:
        st["dt"] = k * fl["dt"]
    else:
        g = math.sqrt(sum(v * v for v in fl["gravity"]))
        tlo = sc["tank"]["interior"][0]
        height = max(r["box"][1][-1] for r in fl["regions"]) - tlo[-1]
        u_ref = math.sqrt(2 * g * height) if g > 0 else 1.0
        dt_f = fl["courant"] * fl["spacing"] / u_ref
        if fl["viscosity"] > 0:
            dt_f = min(dt_f, 0.2 * fl["spacing"] ** 2 / fl["viscosity"])
        fl["dt"] = float(f"{dt_f:.3g}")
        st["dt"] = k * fl["dt"]
    if st["static"]:
        raise SceneError("structure.static", "a coupled run is dynamic (static = true is for structure-only scenes)")
    l0 = fl["spacing"]
    for i, s_ in enumerate(sc["structures"]):
        layers = int(round(s_["thickness"] / l0))
        if layers < 2:
            raise SceneError(f"structures.{i}.thickness",
                             f"{s_['thickness']:g} m is less than two particle layers at fluid.spacing {l0:g} m "
                             f"(the plate's particles need >= 2 layers: use fluid.spacing <= {s_['thickness'] / 2:g} m) "
                             f"(structure \"{s_['name']}\")")
    for key, sec in (("fluid", fl), ("structure", st)):
        if sec["adapter"] == "external" and not sec["command"]:
            raise SceneError(f"{key}.command", f"{key}.adapter = \"external\" needs the program to start")


def _check_plain_name(key: str, name: str) -> None:
    """A name that becomes a folder or an HDF5 group: non-empty, no path separator, no control
    characters, not "." or ".." (``scene.name = "/abs/path"`` must not write there)."""
    bad = [c for c in name if c in "/\\" or ord(c) < 32 or ord(c) == 127]
    if not name.strip() or bad or name.strip() in (".", "..") or name != name.strip():
        raise SceneError(key, f"must be a plain name (letters, digits, '_', '-', '.'; no '/', no spaces at the "
                         f"ends, not empty) (got {name!r})")


def _segment_distance(a0, a1, b0, b1) -> float:
    """Shortest distance between the 2D segments a0-a1 and b0-b1."""
    def point_seg(p, q0, q1):
        dx, dy = q1[0] - q0[0], q1[1] - q0[1]
        L2 = dx * dx + dy * dy
        u = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - q0[0]) * dx + (p[1] - q0[1]) * dy) / L2))
        return math.hypot(p[0] - q0[0] - u * dx, p[1] - q0[1] - u * dy)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    d1, d2 = cross(b0, b1, a0), cross(b0, b1, a1)
    d3, d4 = cross(a0, a1, b0), cross(a0, a1, b1)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 != 0 and d3 * d4 != 0:
        return 0.0
    return min(point_seg(a0, b0, b1), point_seg(a1, b0, b1), point_seg(b0, a0, a1), point_seg(b1, a0, a1))


def _check_structure_placement(sc: dict) -> None:
    """Plates of a coupled scene must not overlap each other or lie inside a [[walls]] box."""
    sts = sc.get("structures", [])
    if sc["scene"]["dim"] != 2 or not sts:
        return
    segs = [(st["root"], structure_tip(st)) for st in sts]
    for j in range(len(sts)):
        for i in range(j):
            gap = _segment_distance(*segs[i], *segs[j])
            if gap < 0.5 * (sts[i]["thickness"] + sts[j]["thickness"]) * (1 - 1e-9):
                raise SceneError(f"structures.{j}.root",
                                 f"structure \"{sts[j]['name']}\" overlaps structure \"{sts[i]['name']}\" (centre "
                                 f"lines {gap:.3g} m apart, less than half their thicknesses added)")
    for j, st in enumerate(sts):
        (x0, y0), (x1, y1) = segs[j]
        for i, w in enumerate(sc.get("walls", [])):
            (lo, hi) = w["box"]
            tol = 1e-9 * max(1.0, *(abs(v) for c in w["box"] for v in c))
            for k in range(1, 21):  # the centre line (the root may sit on the wall's face)
                u = k / 20
                x, y = x0 + u * (x1 - x0), y0 + u * (y1 - y0)
                if lo[0] + tol < x < hi[0] - tol and lo[1] + tol < y < hi[1] - tol:
                    raise SceneError(f"structures.{j}.root",
                                     f"structure \"{st['name']}\" lies inside walls.{i} {w['box']} (at "
                                     f"{[round(x, 9), round(y, 9)]})")
                    

def _estimate_particles(sc: dict) -> float:
    """Upper estimate of the particle count on the lattice of the spacing (the tank's wall layers,
    the walls' boxes with theirs, and the fluid regions) before anything is built."""
    fl = sc["fluid"]
    l0 = fl["spacing"]
    dim = sc["scene"]["dim"]
    layers = math.ceil(fl["re_ratio"]) + 1

    def count(lo, hi, pad):
        return math.prod((hi[d] - lo[d]) / l0 + 1 + 2 * pad for d in range(dim))

    tlo, thi = sc["tank"]["interior"]
    n = count(tlo, thi, layers) - count(tlo, thi, 0)  # the tank's wall and dummy layers
    n += sum(count(*w["box"], layers) for w in sc["walls"])
    n += sum(count(*r["box"], 0) for r in fl["regions"])
    return n


def _check_structure(prefix: str, st: dict) -> None:
    """Ranges that the per-key checks cannot express (beam model: structure_fem.Beam)."""
    name = st["name"]
    if not name.strip() or "/" in name or name in (".", ".."):
        raise SceneError(f"{prefix}.name", f"must be a non-empty name without '/' (got {name!r})")
    if math.hypot(*st["direction"]) == 0.0:
        raise SceneError(f"{prefix}.direction", "must not be the zero vector")
    if not -1.0 < st["poisson_ratio"] < 0.5:
        raise SceneError(f"{prefix}.poisson_ratio", f"must lie in (-1, 0.5) (got {st['poisson_ratio']!r})")


def structure_tip(st: dict) -> list:
    """Free-end centre of an undeformed structure: root + length * direction / |direction|."""
    d = st["direction"]
    n = math.hypot(*d)
    return [st["root"][k] + st["length"] * d[k] / n for k in range(len(d))]


def _check_consistency(sc: dict) -> None:
    dim = sc["scene"]["dim"]
    if "tank" in sc:
        tlo, thi = sc["tank"]["interior"]
        tol = 1e-9 * max(1.0, *(abs(v) for c in sc["tank"]["interior"] for v in c))
        for i, st in enumerate(sc.get("structures", [])):
            for what, x in (("root", st["root"]), ("free end", structure_tip(st))):
                if not all(tlo[d] - tol <= x[d] <= thi[d] + tol for d in range(dim)):
                    raise SceneError(f"structures.{i}.root" if what == "root" else f"structures.{i}.length",
                                     f"the {what} {[round(v, 12) for v in x]} lies outside the tank interior "
                                     f"{sc['tank']['interior']} (structure \"{st['name']}\")")
    if "fluid" not in sc:
        if not sc.get("structures"):
            raise SceneError("fluid", "section is required (or at least one [[structures]] for a structure-only scene)")
        for sec in ("walls", "probes"):
            if sc[sec]:
                raise SceneError(sec, "need a [fluid]; this scene has only structures")
        return
    fl = sc["fluid"]
    l0 = fl["spacing"]
    tlo, thi = sc["tank"]["interior"]
    tol = 1e-9 + 1e-6 * l0
    n_est = _estimate_particles(sc)
    if n_est > fl["max_particles"]:
        raise SceneError("fluid.spacing", f"{l0:g} m would make about {n_est:.3g} particles, more than "
                         f"fluid.max_particles = {fl['max_particles']} (use a coarser spacing, or raise "
                         f"fluid.max_particles to run it anyway)")
    _check_structure_placement(sc)
    if min(thi[d] - tlo[d] for d in range(dim)) < 4 * l0:
        raise SceneError("tank.interior", f"is smaller than 4 particle spacings ({l0} m) across")
    top = math.inf if sc["tank"]["open_top"] else thi[-1]
    for i, r in enumerate(fl["regions"]):
        lo, hi = r["box"]
        if not _inside(tlo, thi, lo, hi, tol):
            raise SceneError(f"fluid.regions.{i}.box", f"{r['box']} is not inside the tank interior {sc['tank']['interior']}")
        if min(hi[d] - lo[d] for d in range(dim)) < l0 - tol:
            raise SceneError(f"fluid.regions.{i}.box", f"is thinner than one particle spacing ({l0} m)")
    layers = math.ceil(fl["re_ratio"])
    for i, w in enumerate(sc["walls"]):
        lo, hi = w["box"]
        if min(hi[d] - lo[d] for d in range(dim)) < l0 - tol:
            raise SceneError(f"walls.{i}.box", f"is thinner than one particle spacing ({l0} m)")
    dlo = [tlo[d] - layers * l0 for d in range(dim)]
    dhi = [thi[d] + layers * l0 for d in range(dim)]
    if sc["tank"]["open_top"]:
        dhi[-1] = thi[-1] + 0.5 * (thi[-1] - tlo[-1])
    for i, pr in enumerate(sc["probes"]):
        x = pr["position"]
        if not all(dlo[d] - tol <= x[d] <= dhi[d] + tol for d in range(dim)):
            raise SceneError(f"probes.{i}.position", f"{x} lies outside the domain {[dlo, dhi]}")
    names = [p["name"] for p in sc["probes"]]
    if len(set(names)) != len(names):
        raise SceneError("probes", "probe names must be unique")
    g = math.sqrt(sum(v * v for v in fl["gravity"]))
    height = max(r["box"][1][-1] for r in fl["regions"]) - tlo[-1]
    u_ref = math.sqrt(2 * g * height) if g > 0 else 1.0
    if fl["dt"] != "auto":
        courant = fl["dt"] * u_ref / l0
        if courant > 0.5:
            raise SceneError("fluid.dt", f"{fl['dt']} s is above the stability limit: Courant number "
                             f"{courant:.2f} > 0.5 for sqrt(2 g H) = {u_ref:.3g} m/s at spacing {l0} m "
                             f"(use dt <= {0.5 * l0 / u_ref:.3g} s or dt = \"auto\")")
        if fl["viscosity"] > 0 and fl["dt"] > 0.2 * l0 * l0 / fl["viscosity"]:
            raise SceneError("fluid.dt", f"{fl['dt']} s is above the viscous limit 0.2 l0^2/nu = "
                             f"{0.2 * l0 * l0 / fl['viscosity']:.3g} s")
    fl["domain"] = [dlo, dhi]


def load_scene(scene: str, overrides=()) -> dict:
    """Read, override, validate and resolve a scene (file path or built-in name)."""
    text, source = read_scene_text(scene)
    raw = parse_toml(text, source)
    for ov in overrides:
        apply_override(raw, ov)
    return resolve(raw)


# --------------------------------------------------------------------------- writing
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def to_toml(sc: dict) -> str:
    """Serialise a resolved scene back to TOML (round-trips through :func:`resolve`).

    Written by tomli-w, so any string (newlines, quotes, backslashes, unicode) comes back
    as it went in; the derived ``domain`` keys are left out (:func:`resolve` computes them)."""
    import tomli_w

    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if k != "domain"}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return tomli_w.dumps(clean(sc))


def markdown() -> str:
    """The reference of every scene key (docs/scenes.md is this text)."""
    out = ["# Scene files", "",
           "A scene is a TOML file (or the name of a built-in scene, see `mpsfem scenes`).",
           "Every key, its unit, default and meaning, generated from `coupler/app/scene.py`",
           "(`python -m coupler.app.scene > docs/scenes.md`). Keys marked *required* have no default.",
           "Override any key on the command line by its dotted path:",
           "`mpsfem run dam_break --set fluid.spacing=0.004 --set scene.t_end=0.5`;",
           "a number indexes an array of tables (`--set probes.0.position=[0.5,0.0]`).", ""]

    def rows(prefix, spec, array=False):
        out.append(f"## `[[{prefix}]]`" if array else f"## `[{prefix}]`")
        out.append("")
        out.append("| key | type | unit | default | meaning |")
        out.append("|---|---|---|---|---|")
        for k, s in spec.items():
            default = "*required*" if s.default is REQUIRED else f"`{_toml_value(s.default)}`"
            typ = s.type.replace("_", " ")
            if s.choices:
                typ += " (" + " \\| ".join(map(str, s.choices)) + ")"
            out.append(f"| `{k}` | {typ} | {s.unit} | {default} | {s.doc} |")
        out.append("")

    for sec, spec in SCHEMA.items():
        rows(sec, spec)
        if sec == "fluid":
            rows("fluid.regions", ARRAYS["fluid.regions"], array=True)
    rows("walls", ARRAYS["walls"], array=True)
    rows("probes", ARRAYS["probes"], array=True)
    out += ["A scene needs a `[fluid]` (with `[tank]`), at least one `[[structures]]`, or both.",
            "A scene with structures and no fluid runs the structure alone (`mpsfem run cantilever_elastica`);",
            "its results are `/structure/<name>/time`, `nodes`, `tip`, `R` and `theta` in results.h5",
            "(docs/structure.md). Errors name the key and the structure, e.g.",
            "`structures.0.youngs_modulus: must be > 0 (got -1.0) (structure \"plate\")`.", ""]
    rows("structures", ARRAYS["structures"], array=True)
    out += ["Optional loads of a structure, each a `[[structures.loads]]` table after its `[[structures]]`;",
            "only the keys of its kind are allowed: "
            + "; ".join(f"{k}: {', '.join(f'`{x}`' for x in v[1:])}" for k, v in LOAD_KEYS.items()) + ".", ""]
    rows("structures.loads", ARRAYS["structures.loads"], array=True)
    out += ["## Example", "", "```toml", "[scene]", 'name = "my_dam_break"', "t_end = 0.5",
            "output_interval = 0.02", "", "[fluid]", "spacing = 0.005", 'dt = "auto"', "",
            "[[fluid.regions]]", "box = [[0.0, 0.0], [0.2, 0.4]]", "", "[tank]",
            "interior = [[0.0, 0.0], [1.0, 0.6]]", "open_top = true", "", "[[probes]]",
            'name = "right_wall"', "position = [1.0, 0.01]", "```", "",
            "A structure-only scene (the built-in `cantilever_elastica` is one):", "",
            "```toml", "[scene]", 'name = "my_cantilever"', "t_end = 1.0", "", "[structure]",
            "static = true", "load_steps = 10", "", "[[structures]]", 'name = "beam"',
            "root = [0.0, 0.0]", "direction = [1.0, 0.0]", "length = 1.0", "thickness = 0.01",
            "density = 1000.0", "youngs_modulus = 1.2e9", "elements = 30", "",
            "[[structures.loads]]", 'kind = "tip_force"', "force = [0.0, -1000.0]", "```", ""]
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover
    print(markdown(), end="")

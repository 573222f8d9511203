"""Scene files: TOML in, a validated and fully defaulted scene out.

Every key is declared once in :data:`mpsfem.schema.SCHEMA` with its type, default, unit and
meaning; ``docs/scenes.md`` is generated from it (``python -m mpsfem.scene``) so the
documentation cannot drift from the code. :func:`resolve` checks a raw TOML table against the
schema and fills in every default (the resolved table: plain data, what ``--set`` edits by dotted
path and what results.h5 stores as TOML); :func:`load` turns it into the typed
:class:`adapters.spec.Scene` once, which is all the layers below the application see. A bad scene
raises :class:`SceneError` naming the key and the reason; the command line turns it into one line
on stderr and exit code 2.
"""
from __future__ import annotations

import copy
import importlib.util
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from adapters.base import SceneError  # noqa: F401 (the scene errors are the adapters' own)
from adapters.spec import Scene, scene_toml

from fluid_mps.timestep import auto_dt, domain_height, reference_speed

from .scene_types import _type_check
from .scene_checks import _check_plain_name, _check_plate, _check_structure, check_scene, particle_domain, shown
from .schema import (ARRAYS, BOX_DOC, LOAD_KEYS, OPTIONAL, PLATE_LOAD_KEYS, REQUIRED, REQUIRED_SECTIONS,  # noqa: F401
                     SCHEMA, Key, dim_default, markdown)


# --------------------------------------------------------------------------- loading
def builtin_scenes() -> dict[str, Path]:
    """Built-in scene name -> path of its TOML file inside the package."""
    folder = resources.files("mpsfem") / "scenes"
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
    """The table of a scene's TOML text; a syntax error, or arrays and tables nested deeper than the
    parser can follow (5000 nested arrays: a RecursionError), is one SceneError naming ``source``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("", f"{source} is not valid TOML: {exc}") from None
    except RecursionError:
        raise SceneError("", f"{source} is not a scene: its arrays or tables are nested too deeply to read") from None


def parse_value(text: str):
    """A --set value read as TOML (a bare word that is not TOML is taken as a string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise SceneError("", "the value is nested too deeply to read") from None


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
            raise SceneError(path, f"{'.'.join(parts[:i])} is a value ({shown(node)}), not a table or an array: "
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
    try:
        val = parse_value(value.strip())
    except SceneError as exc:
        raise SceneError(path, exc.reason) from None
    if not isinstance(node, (dict, list)):
        raise SceneError(path, f"{'.'.join(parts[:-1])} is a value ({shown(node)}), not a table or an array: "
                         f"it has no key {last!r}")
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise SceneError(path, f"index {last} is out of range")
        node[int(last)] = val
    else:
        node[last] = val


# --------------------------------------------------------------------------- checking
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
        elif s.default is OPTIONAL:
            continue
        else:
            out[k] = dim_default(copy.deepcopy(s.default), dim) if s.type == "vector" else copy.deepcopy(s.default)
    for k in skip:
        if k in table:
            out[k] = table[k]
    return out


def _fill_array(prefix: str, value, spec: dict[str, Key], dim: int) -> list:
    if not isinstance(value, list):
        raise SceneError(prefix, "must be an array of tables ([[...]])")
    return [_fill_table(f"{prefix}.{i}", t, spec, dim) for i, t in enumerate(value)]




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
    if dim == 3 and raw.get("structures") and "fluid" not in raw:
        raise SceneError("scene.dim", "3 with [[structures]] needs a [fluid]: a 3D plate runs coupled (structure-only "
                         "scenes are 2D)")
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
    check_scene(sc)
    if "fluid" in sc:  # the box the solver keeps its particles in (its height is the auto dt's H)
        sc["fluid"]["domain"] = list(particle_domain(sc))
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
    plate = dim == 3  # 3D structures are plates (adapters.plate), 2D ones beams
    table, loads_table = ("structures.plate", "structures.plate.loads") if plate else ("structures", "structures.loads")
    load_keys = PLATE_LOAD_KEYS if plate else LOAD_KEYS
    for i, t in enumerate(items):
        label = _structure_label(t, i)
        try:
            st = _fill_table(f"structures.{i}", t, ARRAYS[table], dim, skip=("loads",))
            loads = st.get("loads", [])
            if not isinstance(loads, list):
                raise SceneError(f"structures.{i}.loads", "must be an array of tables ([[structures.loads]])")
            st["loads"] = []
            for j, ld in enumerate(loads):
                key = f"structures.{i}.loads.{j}"
                filled = _fill_table(key, ld, ARRAYS[loads_table], dim)
                allowed = load_keys[filled["kind"]]
                for k in ld:
                    if k not in allowed:
                        raise SceneError(f"{key}.{k}", f"does not apply to a load of kind \"{filled['kind']}\" "
                                         f"(its keys: {', '.join(allowed)})")
                st["loads"].append({k: filled[k] for k in allowed})
            (_check_plate if plate else _check_structure)(f"structures.{i}", st)
        except SceneError as exc:
            raise SceneError(exc.key, f"{exc.reason} ({label})") from None
        out.append(st)
    names = [st["name"] for st in out]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise SceneError(f"structures.{i}.name", f"structure names must be unique ({shown(n)} is used twice)")
    sc["structures"] = out
    sc["structure"] = _fill_table("structure", raw.get("structure", {}), SCHEMA["structure"], dim)
    if plate and sc["structure"]["adapter"] not in ("plate", "external"):
        raise SceneError("structure.adapter", f"a 3D scene's structures are plates: use \"plate\" (got "
                         f"{sc['structure']['adapter']!r})")
    if not plate and sc["structure"]["adapter"] == "plate":
        raise SceneError("structure.adapter", "\"plate\" is the 3D plate: it needs scene.dim = 3")


def initial_auto_dt(sc: dict) -> float:
    """The fluid's ``dt = "auto"`` at t = 0 (fluid at rest): :func:`fluid_mps.timestep.auto_dt` with
    H the height of the particle domain, the step MPSSolver.stable_dt takes first (docs/method.md,
    "The time step"). A coupled scene fixes its fluid.dt to it, since its window k dt_f is fixed."""
    fl = sc["fluid"]
    u_ref = reference_speed(fl["gravity"], domain_height(particle_domain(sc)))
    return auto_dt(fl["spacing"], fl["courant"], 0.0, u_ref, fl["viscosity"])


def _resolve_coupling(raw: dict, sc: dict, dim: int) -> None:
    """Fill ``[coupling]`` of a scene with fluid and structures; tie the two time steps.

    structure.dt = k fluid.dt (docs/method.md, eqs. 15-16): when both are given they must
    agree; when one is omitted (fluid.dt = "auto" counts as omitted) it is derived
    from the other; when both are, fluid.dt is :func:`initial_auto_dt` (the solver's auto step at
    t = 0) and structure.dt = k times it.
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
        fl["dt"] = initial_auto_dt(sc)
        st["dt"] = k * fl["dt"]
    if st["static"]:
        raise SceneError("structure.static", "a coupled run is dynamic (static = true is for structure-only scenes)")
    l0 = fl["spacing"]
    for i, s_ in enumerate(sc["structures"]):
        layers = int(round(s_["thickness"] / l0))
        if layers < 2:
            raise SceneError(f"structures.{i}.thickness",
                             f"{s_['thickness']:g} m is less than two particle layers at fluid.spacing {l0:g} m "
                             f"(the plate's particles need >= 2 layers: use fluid.spacing <= "
                             f"{s_['thickness'] / 2:g} m) "
                             f"(structure \"{s_['name']}\")")
    for key, sec in (("fluid", fl), ("structure", st)):
        if sec["adapter"] == "external" and not sec["command"]:
            raise SceneError(f"{key}.command", f"{key}.adapter = \"external\" needs the program to start")


def load_scene(scene: str, overrides=()) -> dict:
    """Read, override, validate and resolve a scene (file path or built-in name)."""
    text, source = read_scene_text(scene)
    raw = parse_toml(text, source)
    for ov in overrides:
        apply_override(raw, ov)
    return resolve(raw)


def load(scene: str, overrides=()) -> Scene:
    """The typed scene of :func:`load_scene` (what the run drivers take)."""
    return Scene.from_dict(load_scene(scene, overrides))


# --------------------------------------------------------------------------- writing
def to_toml(sc) -> str:
    """Serialise a resolved scene (table or :class:`~adapters.spec.Scene`) back to TOML; it
    round-trips through :func:`resolve`.

    Written by tomli-w, so any string (newlines, quotes, backslashes, unicode) comes back
    as it went in; the derived ``domain`` keys are left out (:func:`resolve` computes them)."""
    return sc.to_toml() if isinstance(sc, Scene) else scene_toml(sc)


def restart_scene(out, overrides=(), scene=None) -> tuple[Scene, Path, list[str]]:
    """The scene and the newest checkpoint of an earlier run in ``out`` (``mpsfem run --restart``),
    and the changes a restart applies, as ``KEY=VALUE`` overrides of the stored scene.

    The scene is the one stored in the checkpoint; ``overrides`` (``--set``) or a ``scene`` given
    beside ``--restart`` may change only the keys of
    :data:`coupler.io.checkpoint.RESTART_KEYS` (the end time, the output, the checkpoint and
    time-out settings): any other difference is refused naming the key, since the solvers' states
    are of the stored scene. A results.h5 of another run in ``out`` is refused too."""
    from coupler.io import checkpoint

    path = checkpoint.latest(out)
    if path is None:
        prev = Path(out) / checkpoint.PREVIOUS
        hint = (f"; {prev} holds an earlier run's, moved aside when a new run started (its results.h5 was "
                "replaced)" if checkpoint.latest_previous(out) else "")
        raise SceneError("--restart", f"{out} has no checkpoints (checkpoints/*{checkpoint.SUFFIX}) to restart "
                         f"from{hint}")
    try:
        st = checkpoint.load(path)
    except checkpoint.CheckpointError as exc:
        raise SceneError("--restart", str(exc)) from None
    stored = resolve(parse_toml(st["scene"], str(path)))
    if scene is not None:
        wanted = load_scene(scene, overrides)
    else:
        raw = parse_toml(st["scene"], str(path))
        for ov in overrides:
            apply_override(raw, ov)
        wanted = resolve(raw)
    changes = _restart_changes(stored, wanted, st, path, [ov.split("=", 1)[0].strip() for ov in overrides])
    foreign = checkpoint.foreign_results(out, st)
    if foreign:
        raise SceneError("--restart", foreign)
    return Scene.from_dict(wanted), path, changes


def _flat(node, prefix: str = "") -> dict:
    """{dotted key: value} of a resolved scene (arrays of tables by index)."""
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    if isinstance(node, list) and node and all(isinstance(v, dict) for v in node):
        out = {}
        for i, v in enumerate(node):
            out.update(_flat(v, f"{prefix}{i}."))
        return out
    return {prefix[:-1]: node}


def _restart_changes(stored: dict, wanted: dict, st: dict, path, given=()) -> list[str]:
    """The allowed differences of ``wanted`` from the checkpoint's scene as ``KEY=VALUE``; a
    difference in any other key (named: one of ``given``, the --set keys, if it is among them,
    else one not derived from others), or an end time not after the checkpoint, is a SceneError."""
    import tomli_w

    from coupler.io.checkpoint import RESTART_KEYS

    a, b = _flat(stored), _flat(wanted)
    changed = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    refused = [k for k in changed if not any(k == r or (r.endswith(".") and k.startswith(r)) for r in RESTART_KEYS)]
    if refused:
        key = next((k for k in refused if k in given), None) or next(
            (k for k in refused if not k.endswith(".domain")), refused[0])
        raise SceneError(key, f"cannot change on --restart ({a.get(key, '(none)')!r:.60} in the run of "
                         f"{path.name}, {b.get(key, '(none)')!r:.60} given): its solvers' states are of that "
                         f"scene; a restart may change only {', '.join(RESTART_KEYS)}")
    changes = [k + "=" + tomli_w.dumps({"v": b[k]})[4:].strip() for k in changed]
    t_end, t = b["scene.t_end"], st["time"]
    if t_end == a["scene.t_end"]:
        return changes
    if t_end <= t * (1 + 1e-12):
        raise SceneError("scene.t_end", f"{t_end:g} s is not after the checkpoint's t = {t:.6g} s ({path.name})")
    if "window" in st and "structure.dt" in a:
        h = a["structure.dt"]
        if abs(t - st["window"] * h) > 1e-9 * max(h, t):  # the last, shortened window of the earlier run
            raise SceneError("scene.t_end", f"the checkpoint {path.name} ends a shortened last window "
                             f"(t = {t:.6g} s), so the run cannot go on past it; restart from an earlier one")
    return changes


if __name__ == "__main__":  # pragma: no cover
    print(markdown(), end="")

"""docs/scenes.md, rendered from the scene schema's tables (mpsfem/schema.py passes them to :func:`render`):
every table's keys with their type, unit, default and meaning, the arrays of tables, the 3D plates and an
example (``python -m mpsfem.scene > docs/scenes.md``; tests/app/test_scene_cli.py holds the file equal to it).
It imports nothing of the schema, which imports it."""
from __future__ import annotations

import math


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


def render(SCHEMA, ARRAYS, LOAD_KEYS, PLATE_LOAD_KEYS, REQUIRED, OPTIONAL) -> str:
    """The reference of every scene key from the schema's tables of :class:`mpsfem.schema.Key` and its
    REQUIRED and OPTIONAL markers (docs/scenes.md is this text)."""
    out = ["# Scene files", "",
           "A scene is a TOML file (or the name of a built-in scene, see `mpsfem scenes`).",
           "Every key, its unit, default and meaning, generated from `mpsfem/schema.py`",
           "(`python -m mpsfem.scene > docs/scenes.md`). Keys marked *required* have no default.",
           "Override any key on the command line by its dotted path:",
           "`mpsfem run dam_break --set fluid.spacing=0.004 --set scene.t_end=0.5`;",
           "a number indexes an array of tables (`--set probes.0.position=[0.5,0.0]`).", ""]

    def rows(prefix, spec, array=False):
        out.append(f"## `[[{prefix}]]`" if array else f"## `[{prefix}]`")
        out.append("")
        out.append("| key | type | unit | default | meaning |")
        out.append("|---|---|---|---|---|")
        for k, s in spec.items():
            default = ("*required*" if s.default is REQUIRED else "*optional*" if s.default is OPTIONAL
                       else f"`{_toml_value(s.default)}`")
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
    out += ["### `[[structures]]` in 3D: plates", "",
            "In a scene with `scene.dim = 3` each `[[structures]]` entry is a plate (`kind = \"plate\"`, with",
            "`structure.adapter = \"plate\"`; the scene needs a `[fluid]`: a 3D plate runs coupled). Its loads take",
            "the kinds " + "; ".join(f"{k}: {', '.join(f'`{x}`' for x in v[1:])}" for k, v in PLATE_LOAD_KEYS.items())
            + ".", ""]
    rows("structures", ARRAYS["structures.plate"], array=True)
    rows("structures.loads", ARRAYS["structures.plate.loads"], array=True)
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

"""The type check of one scene key against its schema entry (mpsfem/schema.py ``Key``): one check
per schema type (:data:`TYPE_CHECKS`), then the key's choices and bounds. Every message names the
key and shows the value at most 80 characters long (mpsfem/scene_checks.py ``shown``)."""
from __future__ import annotations

import math

from adapters.base import SceneError

from .schema import Key
from .scene_checks import shown


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _as_float(key, spec, value, dim):
    if not _is_number(value):
        raise SceneError(key, f"must be a number (got {shown(value)})")
    if not math.isfinite(value):
        raise SceneError(key, f"must be finite (got {shown(value)})")
    return float(value)


def _as_int(key, spec, value, dim):
    if isinstance(value, bool) or not isinstance(value, int):
        raise SceneError(key, f"must be an integer (got {shown(value)})")
    return value


def _as_bool(key, spec, value, dim):
    if not isinstance(value, bool):
        raise SceneError(key, f"must be true or false (got {shown(value)})")
    return value


def _as_str(key, spec, value, dim):
    if not isinstance(value, str):
        raise SceneError(key, f"must be a string (got {shown(value)})")
    return value


def _as_float_or_auto(key, spec, value, dim):
    if not _is_number(value):
        raise SceneError(key, f"must be a number or \"auto\" (got {shown(value)})")
    if not float(value) > 0:
        raise SceneError(key, f"must be > 0 (got {shown(value)})")
    return float(value)


def _as_strlist(key, spec, value, dim):
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SceneError(key, f"must be a list of strings (got {shown(value)})")
    return list(value)


def _as_float_or_never(key, spec, value, dim):
    if not _is_number(value) or not math.isfinite(value):
        raise SceneError(key, f"must be a number or \"never\" (got {shown(value)})")
    if value < 0:
        raise SceneError(key, f"must be >= 0 (got {shown(value)})")
    return float(value)


def _as_pair(key, spec, value, dim):
    if not isinstance(value, list) or len(value) != 2 or not all(_is_number(v) and math.isfinite(v) for v in value):
        raise SceneError(key, f"must be a list of 2 numbers (got {shown(value)})")
    value = [float(v) for v in value]
    if spec.minimum is not None and min(value) < spec.minimum:
        raise SceneError(key, f"entries must be >= {spec.minimum} (got {shown(value)})")
    return value


def _as_vector(key, spec, value, dim):
    if not isinstance(value, list) or len(value) != dim or not all(_is_number(v) for v in value):
        raise SceneError(key, f"must be a list of {dim} numbers as scene.dim = {dim} (got {shown(value)})")
    value = [float(v) for v in value]
    if not all(math.isfinite(v) for v in value):
        raise SceneError(key, f"must be finite (got {shown(value)})")
    return value


def _as_box(key, spec, value, dim):
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(c, list) and len(c) == dim and all(_is_number(v) for v in c) for c in value))
    if not ok:
        form = "[[x0, y0], [x1, y1]]" if dim == 2 else "[[x0, y0, z0], [x1, y1, z1]]"
        raise SceneError(key, f"must be {form}, {dim} coordinates a corner as scene.dim = {dim} "
                         f"(got {shown(value)})")
    value = [[float(v) for v in c] for c in value]
    if not all(math.isfinite(v) for c in value for v in c):
        raise SceneError(key, f"corners must be finite (got {shown(value)})")
    if not all(value[1][d] > value[0][d] for d in range(dim)):
        raise SceneError(key, f"upper corner must be above and right of the lower corner (got {shown(value)})")
    return value


#: the check of each schema type: (key, spec, value, dim) -> the value in its canonical form
TYPE_CHECKS = {"float": _as_float, "int": _as_int, "bool": _as_bool, "str": _as_str,
               "float_or_auto": _as_float_or_auto, "strlist": _as_strlist, "float_or_never": _as_float_or_never,
               "pair": _as_pair, "vector": _as_vector, "box": _as_box}
#: the word a type accepts besides its values, taken as it is (no choices or bounds apply)
KEYWORDS = {"float_or_auto": "auto", "float_or_never": "never"}


def _check_bounds(key: str, spec: Key, value) -> None:
    """``spec``'s choices, and the positive / minimum / maximum of a float or int key."""
    if spec.choices and value not in spec.choices:
        raise SceneError(key, f"must be one of {', '.join(map(repr, spec.choices))} (got {shown(value)})")
    if _is_number(value) and spec.type in ("float", "int"):
        if spec.positive and not value > 0:
            raise SceneError(key, f"must be > 0 (got {shown(value)})")
        if spec.minimum is not None and value < spec.minimum:
            raise SceneError(key, f"must be >= {spec.minimum} (got {shown(value)})")
        if spec.maximum is not None and value > spec.maximum:
            raise SceneError(key, f"must be <= {spec.maximum} (got {shown(value)})")


def _type_check(key: str, spec: Key, value, dim: int):
    """``value`` of scene key ``key`` checked against its schema entry ``spec``; its canonical form."""
    if KEYWORDS.get(spec.type) is not None and value == KEYWORDS[spec.type]:
        return value
    check = TYPE_CHECKS.get(spec.type)
    if check is not None:
        value = check(key, spec, value, dim)
    _check_bounds(key, spec, value)
    return value

"""Data-only serialisation of solver states and checkpoints (no pickle, no code from the data).

A state is a tree of plain values, numpy arrays and instances of a few *named* classes, written
as one msgpack map::

    {"format": "mpsfem-state", "version": 1, "data": TREE}

``TREE`` is msgpack nil/bool/int/float/str/bin/array and maps with str keys; everything else is a
tagged map with the reserved key ``"__t__"``:

    {"__t__": "nd", "dtype": "<f8", "shape": [n, 2], "data": <bin>}      numpy array (C order)
    {"__t__": "np", "dtype": "<i8", "data": <bin>}                        numpy scalar
    {"__t__": "tuple", "items": [...]}                                    tuple
    {"__t__": "map", "items": [[key, value], ...]}                        dict with non-str keys
    {"__t__": "obj", "class": "module.Class", "attrs": {name: TREE}}      instance of a listed class

Loading (:func:`loads`) never imports or calls anything named by the data: array dtypes are
limited to booleans and fixed-size numbers (no object arrays), and an ``obj`` map is only
accepted for a class in the caller's allow-list, rebuilt as ``object.__new__(cls)`` with its
attributes set from the map (no ``__init__``, ``__setstate__`` or ``__reduce__`` runs). Anything
else - a pickle, an unknown tag or class, a malformed array - raises :class:`StateError` with a
one-line reason. :func:`check_like` validates a loaded tree against a template (the freshly
built participant), so a state of the wrong shape is refused before it is used.
"""
from __future__ import annotations

import math
import time

import msgpack
import numpy as np

FORMAT = "mpsfem-state"
VERSION = 1
_T = "__t__"
_ALLOWED_KINDS = "biufc"  # bool, signed/unsigned ints, floats, complex: fixed-size numbers only
MAX_DEPTH = 64

#: States larger than this are decoded PIECE bytes at a time, yielding the interpreter between the
#: pieces: one msgpack call over a big state holds the GIL throughout (a 379 MB checkpoint held it
#: past the 5 s heartbeat timeout), and the transport's heartbeat thread needs it (issue 23).
PIECES_ABOVE = 1 << 20
PIECE = 256 * 1024


class StateError(ValueError):
    """A state or checkpoint was refused (not data of this format, or not the expected data)."""


def _class_name(cls) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _dtype_str(dt: np.dtype) -> str:
    if dt.kind not in _ALLOWED_KINDS or dt.fields is not None or dt.subdtype is not None:
        raise StateError(f"array dtype {dt} cannot be stored (only booleans and numbers)")
    return dt.str


def _parse_dtype(s) -> np.dtype:
    if not isinstance(s, str) or len(s) > 8:
        raise StateError(f"bad array dtype {s!r:.40}")
    try:
        dt = np.dtype(s)
    except TypeError:
        raise StateError(f"bad array dtype {s!r:.40}") from None
    if dt.kind not in _ALLOWED_KINDS or dt.str != s:
        raise StateError(f"array dtype {s!r:.40} not allowed (only booleans and numbers)")
    return dt


def _enc(obj, classes: dict, depth: int):
    if depth > MAX_DEPTH:
        raise StateError(f"state nested deeper than {MAX_DEPTH} levels")
    if isinstance(obj, np.generic):  # before float: np.float64 is a float subclass
        a = np.asarray(obj)
        return {_T: "np", "dtype": _dtype_str(a.dtype), "data": a.tobytes()}
    if obj is None or isinstance(obj, (bool, str, bytes)):
        return obj
    if isinstance(obj, int):
        if not -(2**63) <= obj < 2**64:
            raise StateError(f"integer {obj} does not fit in 64 bits")
        return obj
    if isinstance(obj, float):
        return obj
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {_T: "nd", "dtype": _dtype_str(a.dtype), "shape": list(a.shape), "data": a.tobytes()}
    if isinstance(obj, (bytearray, memoryview)):
        return bytes(obj)
    if isinstance(obj, tuple):
        return {_T: "tuple", "items": [_enc(v, classes, depth + 1) for v in obj]}
    if isinstance(obj, list):
        return [_enc(v, classes, depth + 1) for v in obj]
    if isinstance(obj, dict):
        if all(isinstance(k, str) for k in obj) and _T not in obj:
            return {k: _enc(v, classes, depth + 1) for k, v in obj.items()}
        return {_T: "map", "items": [[_enc(k, classes, depth + 1), _enc(v, classes, depth + 1)]
                                     for k, v in obj.items()]}
    name = _class_name(type(obj))
    if classes.get(name) is not type(obj):
        raise StateError(f"a {name} cannot be stored (not in the list of state classes)")
    attrs = getattr(obj, "__dict__", None)
    if attrs is None:
        raise StateError(f"a {name} has no attribute dict")
    return {_T: "obj", "class": name, "attrs": {k: _enc(v, classes, depth + 1) for k, v in attrs.items()}}


def _dec_array(obj, classes: dict, depth: int):
    """An ndarray from its tagged form, after checking its shape and byte count agree."""
    dt = _parse_dtype(obj["dtype"])
    shape, data = obj["shape"], obj["data"]
    if not isinstance(shape, list) or len(shape) > 32 or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise StateError(f"bad array shape {shape!r:.60}")
    if not isinstance(data, bytes) or len(data) != math.prod(shape) * dt.itemsize:
        raise StateError(f"array data does not match shape {shape} of {dt.str}")
    if dt.kind == "b" and data.strip(b"\x00\x01"):
        raise StateError("bool array data must contain only bytes 0 and 1")
    return np.frombuffer(data, dtype=dt).reshape(shape).copy()


def _dec_scalar(obj, classes: dict, depth: int):
    """A numpy scalar from its tagged form."""
    dt = _parse_dtype(obj["dtype"])
    if not isinstance(obj["data"], bytes) or len(obj["data"]) != dt.itemsize:
        raise StateError(f"numpy scalar data does not match {dt.str}")
    return np.frombuffer(obj["data"], dtype=dt)[0]


def _dec_tuple(obj, classes: dict, depth: int):
    return tuple(_dec(v, classes, depth + 1) for v in obj["items"])


def _dec_map(obj, classes: dict, depth: int):
    """A dict with non-string keys from its list of [key, value] entries; unhashable keys refused."""
    out = {}
    for i, item in enumerate(obj["items"]):
        if not isinstance(item, list) or len(item) != 2:
            raise StateError("bad map entry in a state")
        k = _dec(item[0], classes, depth + 1)
        try:  # a list, map or array key, also one inside a tuple ([[1]] as a tuple: a TypeError before)
            hash(k)
        except TypeError:
            held = " holding a list, map or array" if isinstance(k, tuple) else ""
            raise StateError(f"unhashable map key (a {type(k).__name__}{held}) in entry {i} of a map "
                             "in a state") from None
        out[k] = _dec(item[1], classes, depth + 1)
    return out


def _dec_object(obj, classes: dict, depth: int):
    """An instance of an allowed class, built without calling its __init__, its attributes decoded."""
    name = obj["class"]
    cls = classes.get(name) if isinstance(name, str) else None
    if cls is None:
        raise StateError(f"class {name!r:.80} is not one this state may contain "
                         f"(allowed: {', '.join(sorted(classes)) or 'none'})")
    inst = object.__new__(cls)
    for k, v in obj["attrs"].items():
        if not k.isidentifier() or k.startswith("__"):
            raise StateError(f"bad attribute name {k!r:.40} for {name}")
        inst.__dict__[k] = _dec(v, classes, depth + 1)
    return inst


# tag -> (the exact keys of its dict, the type one of them must have or None, the decoder)
_TAGGED = {
    "nd": ({_T, "dtype", "shape", "data"}, None, _dec_array),
    "np": ({_T, "dtype", "data"}, None, _dec_scalar),
    "tuple": ({_T, "items"}, ("items", list), _dec_tuple),
    "map": ({_T, "items"}, ("items", list), _dec_map),
    "obj": ({_T, "class", "attrs"}, ("attrs", dict), _dec_object),
}


def _dec(obj, classes: dict, depth: int):
    if depth > MAX_DEPTH:
        raise StateError(f"state nested deeper than {MAX_DEPTH} levels")
    if obj is None or isinstance(obj, (bool, int, float, str, bytes)):
        return obj
    if isinstance(obj, list):
        return [_dec(v, classes, depth + 1) for v in obj]
    if not isinstance(obj, dict):
        raise StateError(f"msgpack value of type {type(obj).__name__} not allowed in a state")
    tag = obj.get(_T)
    if tag is None:
        return {k: _dec(v, classes, depth + 1) for k, v in obj.items()}
    entry = _TAGGED.get(tag) if isinstance(tag, str) else None
    if entry is not None:
        keys, typed, decode = entry
        if set(obj) == keys and (typed is None or isinstance(obj[typed[0]], typed[1])):
            return decode(obj, classes, depth)
    raise StateError(f"unknown or malformed tagged value {str(tag)[:40]!r} in a state")


def unpack_in_pieces(data, limits: dict, piece: int = PIECE):
    """``msgpack.unpackb(data, **limits)`` fed ``piece`` bytes at a time (msgpack's streaming
    unpacker resumes where it stopped), with ``time.sleep(0)`` between the pieces so that other
    threads get the GIL. The same object, and the same errors (msgpack.ExtraData for trailing
    bytes, ValueError for a truncated document), as one call."""
    view = memoryview(data).cast("B")
    size = view.nbytes
    u = msgpack.Unpacker(max_buffer_size=max(size, 1), **limits)
    obj, done = None, False
    for i in range(0, size, piece):
        if done:
            raise msgpack.ExtraData(obj, b"")
        u.feed(view[i:i + piece])
        try:
            obj, done = u.unpack(), True
        except msgpack.OutOfData:
            pass
        time.sleep(0)  # let other threads run
    if not done:
        raise ValueError("truncated document")
    try:
        u.unpack()
    except msgpack.OutOfData:
        return obj
    raise msgpack.ExtraData(obj, b"")


def _class_table(classes) -> dict:
    """{"module.Class": class} of a sequence of classes; a mapping is taken as it is (a caller's
    table may add old names of moved classes, e.g. coupler/io/checkpoint.py ``ALIASES``)."""
    if isinstance(classes, dict):
        return dict(classes)
    return {_class_name(c): c for c in classes}


def dumps(obj, classes=()) -> bytes:
    """``obj`` as bytes of this format; ``classes``: the classes whose instances may appear (a
    sequence, or a mapping {"module.Class": class})."""
    tree = _enc(obj, _class_table(classes), 0)
    return msgpack.packb({"format": FORMAT, "version": VERSION, "data": tree}, use_bin_type=True)


def loads(data, classes=(), what: str = "state"):
    """The tree in ``data`` (from :func:`dumps`); raises :class:`StateError` on anything else."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise StateError(f"{what}: expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if data[:1] == b"\x80" or data[:2] in (b"(d", b"(l", b"}q", b"]q", b"cp", b"c_"):
        raise StateError(f"{what}: looks like a Python pickle, which is refused (loading a pickle "
                         "can run arbitrary code); this program reads msgpack states only")
    n = len(data)
    limits = dict(raw=False, strict_map_key=True, use_list=True, max_bin_len=n, max_str_len=n,
                  max_array_len=n, max_map_len=n, max_ext_len=0)
    try:  # a big state in pieces: the heartbeat thread keeps running while it is decoded
        top = msgpack.unpackb(data, **limits) if n <= PIECES_ABOVE else unpack_in_pieces(data, limits)
    except Exception as exc:
        raise StateError(f"{what}: not a msgpack state ({type(exc).__name__}: {str(exc)[:80]})") from None
    if not isinstance(top, dict) or top.get("format") != FORMAT or set(top) != {"format", "version", "data"}:
        raise StateError(f"{what}: not an {FORMAT} document")
    if top["version"] != VERSION:
        raise StateError(f"{what}: format version {top['version']!r:.20} (this program reads {VERSION})")
    try:
        return _dec(top["data"], _class_table(classes), 0)
    except StateError as exc:
        raise StateError(f"{what}: {exc}") from None
    except RecursionError:
        raise StateError(f"{what}: nested too deeply") from None


def _like_array(template, value, path: str) -> None:
    if not isinstance(value, np.ndarray) or value.dtype != template.dtype or value.ndim != template.ndim:
        got = f"array {value.dtype} {value.ndim}-d" if isinstance(value, np.ndarray) else type(value).__name__
        raise StateError(f"{path}: expected a {template.ndim}-d {template.dtype} array, got {got}")


def _like_scalar(template, value, path: str) -> None:
    ok = type(value) is type(template) or (isinstance(template, float) and type(value) is int)
    if not ok:
        raise StateError(f"{path}: expected {type(template).__name__}, got {type(value).__name__}")


def _like_sequence(template, value, path: str) -> None:
    """A tuple of the template's length item by item; a list (or other tuple) of one item type against
    the template's first item."""
    if type(value) is not type(template):
        raise StateError(f"{path}: expected {type(template).__name__}, got {type(value).__name__}")
    if isinstance(template, tuple) and len(template) == len(value):
        for i, (a, b) in enumerate(zip(template, value)):
            check_like(a, b, f"{path}[{i}]")
    elif template and all(type(t) is type(template[0]) for t in template):
        for i, b in enumerate(value):
            check_like(template[0], b, f"{path}[{i}]")


def _like_dict(template, value, path: str) -> None:
    if not isinstance(value, dict):
        raise StateError(f"{path}: expected a map, got {type(value).__name__}")
    if all(isinstance(k, str) for k in template) and set(value) != set(template):
        raise StateError(f"{path}: keys {sorted(map(str, value))[:8]} differ from {sorted(template)[:8]}")
    for k, t in template.items():
        if k in value:
            check_like(t, value[k], f"{path}.{k}")


def _like_object(template, value, path: str) -> None:
    if type(value) is not type(template):
        raise StateError(f"{path}: expected a {_class_name(type(template))}, got {type(value).__name__}")
    ta, va = vars(template), vars(value)
    missing = set(ta) - set(va)
    if missing:  # (extra ones are caches a solver builds as it runs: data, decoded as such)
        raise StateError(f"{path}: attributes {sorted(missing)[:6]} of a {type(template).__name__} missing")
    for k, t in ta.items():
        check_like(t, va[k], f"{path}.{k}")


def check_like(template, value, path: str = "state") -> None:
    """Refuse ``value`` unless it has the structure of ``template``: the same class for objects
    (and every attribute the template has), the same keys for str-keyed dicts, the
    same dtype and number of dimensions for arrays, the same type for scalars. Where the template
    holds None (e.g. a cache not built yet) any value is accepted."""
    if template is None:
        return
    if isinstance(template, np.ndarray):
        _like_array(template, value, path)
    elif isinstance(template, (bool, int, float, str, bytes, np.generic)):
        _like_scalar(template, value, path)
    elif isinstance(template, (list, tuple)):
        _like_sequence(template, value, path)
    elif isinstance(template, dict):
        _like_dict(template, value, path)
    else:
        _like_object(template, value, path)

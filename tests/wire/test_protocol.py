"""Tests of coupler.wire.protocol: round trips, refusals (with reasons) and fuzzing."""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coupler.wire.protocol import (
    DEFAULT_MAX_BYTES,
    DTYPES,
    KINDS,
    MAX_DEPTH,
    PROTOCOL_VERSION,
    Message,
    ProtocolError,
    SequenceChecker,
    decode,
    encode,
    error_body,
)

FUZZ = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)

SHAPES = [(), (0,), (1,), (5,), (3, 0), (0, 4), (2, 3), (2, 1, 3), (1, 1, 1, 1)]


def wire(**over):
    """A valid header dict (as it goes into msgpack) with fields overridden."""
    d = {
        "version": PROTOCOL_VERSION,
        "sender": "fluid",
        "kind": "result",
        "window": 4,
        "time": 0.125,
        "seq": 9,
        "body": {"x": 1},
    }
    d.update(over)
    return d


def pack(d):
    return msgpack.packb(d, use_bin_type=True)


def refused(data, code, fragment=None, **kw):
    with pytest.raises(ProtocolError) as ei:
        decode(data, **kw)
    assert ei.value.code == code, ei.value
    if fragment is not None:
        assert fragment in ei.value.reason, ei.value.reason
    return ei.value


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("dtype", list(DTYPES))
@pytest.mark.parametrize("shape", SHAPES, ids=str)
def test_array_round_trip(dtype, shape):
    rng = np.random.default_rng(0)
    n = int(np.prod(shape))
    if dtype == "|b1":
        a = rng.integers(0, 2, n).astype(bool).reshape(shape)
    elif dtype[1] == "f":
        a = rng.standard_normal(n).astype(dtype).reshape(shape)
    else:
        a = rng.integers(0, 100, n).astype(dtype).reshape(shape)
    m = decode(encode(Message("fluid", "result", body={"a": a, "nested": [{"b": a}]})))
    for got in (m.body["a"], m.body["nested"][0]["b"]):
        assert got.dtype == np.dtype(dtype)
        assert got.shape == shape
        assert np.array_equal(got, a)
        assert got.flags.writeable


def test_header_round_trip_and_plain_values():
    body = {
        "none": None,
        "t": True,
        "i": -(2**63),
        "u": 2**64 - 1,
        "f": 1.5,
        "nan": math.nan,
        "s": "ünïcode",
        "b": b"\x00\xff",
        "l": [1, [2, [3]], ()],
        "d": {"k": {"k": {}}},
        "np_scalar": np.float32(0.5),
        "np_int": np.int64(7),
        "np_bool": np.bool_(True),
    }
    m = Message("structure", "advance", window=12, time=3.25, seq=41, body=body)
    d = decode(encode(m))
    assert (d.version, d.sender, d.kind, d.window, d.time, d.seq) == (
        1, "structure", "advance", 12, 3.25, 41)
    assert d.body["l"] == [1, [2, [3]], []]
    assert d.body["d"] == {"k": {"k": {}}}
    assert math.isnan(d.body["nan"])
    assert d.body["np_scalar"] == 0.5 and d.body["np_int"] == 7 and d.body["np_bool"] is True
    assert d.body["s"] == "ünïcode" and d.body["b"] == b"\x00\xff"


def test_non_contiguous_big_endian_and_fortran_arrays():
    a = np.arange(24.0).reshape(4, 6)
    for x in (a[::2, 1::2], np.asfortranarray(a), a.astype(">f8"), a.T):
        got = decode(encode(Message("fluid", "result", body={"a": x}))).body["a"]
        assert got.dtype == np.dtype("<f8") and np.array_equal(got, x)


def test_array_wire_layout_is_documented_tagged_map():
    raw = msgpack.unpackb(encode(Message("fluid", "result", body={"a": np.array([1.0, 2.0])})))
    assert raw["body"]["a"] == {
        "__nd__": True,
        "dtype": "<f8",
        "shape": [2],
        "data": np.array([1.0, 2.0], "<f8").tobytes(),
    }
    assert list(raw) == ["version", "sender", "kind", "window", "time", "seq", "body"]


def test_int_time_is_converted_on_encode():
    assert decode(encode(Message("fluid", "hello", time=2))).time == 2.0


def test_every_kind_round_trips():
    for k in KINDS:
        assert decode(encode(Message("coupler", k))).kind == k


def test_error_body():
    ref = Message("fluid", "advance", seq=3)
    assert error_body("bad_field", "x", ref) == {
        "code": "bad_field", "reason": "x", "ref_kind": "advance", "ref_seq": 3}


# ---------------------------------------------------------------- refusals


def test_refuse_wrong_version():
    e = refused(pack(wire(version=2)), "bad_version", "unsupported protocol version 2")
    assert "speaks 1" in e.reason
    # a foreign version is reported even if the rest of the header differs
    refused(pack({"version": 7, "whatever": 1}), "bad_version")
    refused(pack(wire(version="1")), "bad_field", "version must be an int")
    refused(pack(wire(version=True)), "bad_field", "version must be an int")


def test_refuse_unknown_kind():
    refused(pack(wire(kind="launch_missiles")), "unknown_kind", "launch_missiles")
    refused(pack(wire(kind=3)), "bad_field", "kind must be a str")


@pytest.mark.parametrize(
    "field,value,fragment",
    [
        ("sender", 5, "sender must be a str"),
        ("sender", "", "invalid sender name"),
        ("sender", "flu id", "invalid sender name"),
        ("sender", "x" * 65, "invalid sender name"),
        ("window", -1, "window must be a non-negative int"),
        ("window", 1.0, "window must be a non-negative int"),
        ("window", False, "window must be a non-negative int"),
        ("time", 1, "time must be a float"),
        ("time", "0.0", "time must be a float"),
        ("time", math.inf, "time must be finite"),
        ("time", math.nan, "time must be finite"),
        ("seq", -3, "seq must be a non-negative int"),
        ("seq", None, "seq must be a non-negative int"),
        ("body", [1, 2], "body must be a map"),
        ("body", None, "body must be a map"),
    ],
)
def test_refuse_wrong_field_types(field, value, fragment):
    refused(pack(wire(**{field: value})), "bad_field", fragment)


def test_refuse_missing_and_extra_fields():
    d = wire()
    del d["seq"]
    refused(pack(d), "bad_field", "missing ['seq']")
    refused(pack(wire(extra=1)), "bad_field", "unexpected")
    d = wire()
    del d["version"]
    refused(pack(d), "bad_field", "'version' missing")


def test_refuse_non_map_and_garbage():
    refused(b"", "malformed", "empty")
    refused(pack([1, 2, 3]), "malformed", "must be a msgpack map")
    refused(b"\xc1", "malformed", "not a valid msgpack")  # never-used byte
    refused(pack(wire()) + b"\x00", "malformed", "not a valid msgpack")  # trailing data
    refused(pack(wire())[:-1], "malformed", "not a valid msgpack")  # truncated
    refused(b"\xa3\xff\xfe\xfd", "malformed")  # invalid utf-8 str
    refused("a str", "malformed", "expected bytes")


def test_refuse_oversized():
    data = encode(Message("fluid", "result", body={"a": np.zeros(1000)}))
    refused(data, "too_large", f"{len(data)} bytes (limit 1000)", max_bytes=1000)
    assert decode(data, max_bytes=len(data)).kind == "result"
    with pytest.raises(ProtocolError) as ei:
        encode(Message("fluid", "result", body={"a": np.zeros(1000)}), max_bytes=1000)
    assert ei.value.code == "too_large"
    assert DEFAULT_MAX_BYTES == 256 * 1024 * 1024


def nd(**over):
    d = {"__nd__": True, "dtype": "<f8", "shape": [2], "data": bytes(16)}
    d.update(over)
    return pack(wire(body={"a": d}))


@pytest.mark.parametrize(
    "data,fragment",
    [
        (nd(dtype="<c16"), "dtype '<c16' not allowed"),
        (nd(dtype=">f8"), "dtype '>f8' not allowed"),
        (nd(dtype="O"), "not allowed"),
        (nd(dtype=8), "not allowed"),
        (nd(shape=[3]), "16 bytes but shape [3] of <f8 needs 24"),
        (nd(shape=[2, 2]), "needs 32"),
        (nd(shape=[]), "needs 8"),
        (nd(shape=[-2]), "shape entries must be ints >= 0"),
        (nd(shape=[2.0]), "shape entries must be ints >= 0"),
        (nd(shape=[True, 2]), "shape entries must be ints >= 0"),
        (nd(shape=2), "shape must be a list"),
        (nd(shape=[2**40, 2**40]), "needs"),
        (nd(shape=[1] * 33, data=bytes(8)), "33 dimensions"),
        (nd(data="0" * 16), "data must be msgpack bin"),
        (nd(__nd__=1), "must be true"),
        (nd(extra=1), "exactly the keys"),
        (pack(wire(body={"a": {"__nd__": True}})), "exactly the keys"),
        (pack(wire(body={"a": {"__nd__": True, "dtype": "|b1", "shape": [2],
                               "data": b"\x01\x02"}})), "only bytes 0 and 1"),
    ],
)
def test_refuse_bad_arrays(data, fragment):
    refused(data, "bad_array", fragment)


def test_refuse_bad_body_values():
    refused(pack(wire(body={"t": msgpack.ExtType(5, b"xx")})), "bad_field", "ExtType")
    refused(pack(wire(body={"t": msgpack.Timestamp(1, 0)})), "bad_field", "Timestamp")
    deep = {}
    cur = deep
    for _ in range(MAX_DEPTH + 2):
        cur["k"] = {}
        cur = cur["k"]
    refused(pack(wire(body=deep)), "bad_field", "nested deeper")
    # non-str map key inside the body (msgpack allows bytes keys)
    refused(pack(wire(body={b"k": 1})), "bad_field", "is not a str")


@pytest.mark.parametrize(
    "body,code,fragment",
    [
        ({1: 2}, "bad_field", "is not a str"),
        ({"__nd__": 1}, "bad_field", "reserved"),
        ({"x": object()}, "bad_field", "cannot be sent"),
        ({"x": {1, 2}}, "bad_field", "cannot be sent"),
        ({"x": 2**64}, "bad_field", "64 bits"),
        ({"x": np.zeros(3, complex)}, "bad_array", "not allowed"),
        ({"x": np.zeros(3, np.float16)}, "bad_array", "not allowed"),
        ({"x": np.zeros(3, object)}, "bad_array", "not allowed"),
        ({"x": np.complex128(1)}, "bad_field", "numpy scalar"),
    ],
)
def test_encode_refuses(body, code, fragment):
    with pytest.raises(ProtocolError) as ei:
        encode(Message("fluid", "result", body=body))
    assert ei.value.code == code and fragment in ei.value.reason


def test_encode_refuses_bad_header():
    for m, code in [
        (Message("fluid", "nope"), "unknown_kind"),
        (Message("fluid", "hello", version=2), "bad_version"),
        (Message("", "hello"), "bad_field"),
        (Message("fluid", "hello", time=math.nan), "bad_field"),
        (Message("fluid", "hello", seq=-1), "bad_field"),
        (Message("fluid", "hello", body=[]), "bad_field"),
    ]:
        with pytest.raises(ProtocolError) as ei:
            encode(m)
        assert ei.value.code == code


# ---------------------------------------------------------------- sequence


def test_sequence_checker():
    c = SequenceChecker()
    c.check("fluid", 5)  # baseline
    c.check("fluid", 6)
    c.check("structure", 0)  # senders are independent
    with pytest.raises(ProtocolError) as ei:
        c.check("fluid", 6)  # replay
    assert ei.value.code == "out_of_sequence" and "not after the last accepted seq 6" in ei.value.reason
    with pytest.raises(ProtocolError):
        c.check("fluid", 2)  # older
    assert c.last("fluid") == 6
    with pytest.raises(ProtocolError) as ei:
        c.check("fluid", 9)  # gap: refused once ...
    assert "skips 2 message(s)" in ei.value.reason
    c.check("fluid", 10)  # ... then resynchronised
    c.forget("fluid")
    c.check("fluid", 0)
    g = SequenceChecker(allow_gaps=True)
    g.check("a", 1)
    g.check("a", 10)
    with pytest.raises(ProtocolError):
        g.check("a", 10)


# ---------------------------------------------------------------- fuzzing


def decode_or_refuse(data):
    """The property: decode either returns a Message or raises ProtocolError."""
    try:
        m = decode(data, max_bytes=1 << 20)
    except ProtocolError as e:
        assert isinstance(e.reason, str) and isinstance(e.code, str)
        return None
    assert isinstance(m, Message)
    return m


@FUZZ
@given(st.binary(max_size=512))
def test_fuzz_random_bytes(data):
    decode_or_refuse(data)


msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20)
    | st.binary(max_size=40)
    | st.sampled_from(["<f8", "|b1", "__nd__", "hello", "result", 1, 0.0]),
    lambda children: st.lists(children, max_size=5)
    | st.dictionaries(
        st.sampled_from(["version", "sender", "kind", "window", "time", "seq", "body",
                         "__nd__", "dtype", "shape", "data"]) | st.text(max_size=8),
        children,
        max_size=7,
    ),
    max_leaves=30,
)


@FUZZ
@given(msgpack_values)
def test_fuzz_random_msgpack_objects(obj):
    decode_or_refuse(pack(obj))


@st.composite
def valid_messages(draw):
    arrays = st.sampled_from(list(DTYPES)).flatmap(
        lambda dt: st.sampled_from(SHAPES).map(lambda sh: np.zeros(sh, dtype=dt))
    )
    body = draw(st.dictionaries(st.text(max_size=6).filter(lambda k: k != "__nd__"),
                                arrays | st.integers(0, 1000) | st.text(max_size=5),
                                max_size=4))
    return Message(
        sender=draw(st.sampled_from(["coupler", "fluid", "structure"])),
        kind=draw(st.sampled_from(sorted(KINDS))),
        window=draw(st.integers(0, 2**40)),
        time=draw(st.floats(allow_nan=False, allow_infinity=False)),
        seq=draw(st.integers(0, 2**40)),
        body=body,
    )


@FUZZ
@given(valid_messages(), st.data())
def test_fuzz_mutated_valid_messages(msg, data):
    raw = bytearray(encode(msg))
    assert decode(bytes(raw)).kind == msg.kind
    n_mut = data.draw(st.integers(1, 4))
    for _ in range(n_mut):
        op = data.draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate"]))
        pos = data.draw(st.integers(0, max(len(raw) - 1, 0)))
        if op == "flip" and raw:
            raw[pos] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "set" and raw:
            raw[pos] = data.draw(st.integers(0, 255))
        elif op == "insert":
            raw[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
        elif op == "delete" and raw:
            del raw[pos : pos + data.draw(st.integers(1, 8))]
        elif op == "truncate":
            del raw[pos:]
    decode_or_refuse(bytes(raw))


@FUZZ
@given(valid_messages(), st.sampled_from(["version", "sender", "kind", "window", "time",
                                          "seq", "body"]), msgpack_values)
def test_fuzz_replaced_header_field(msg, key, value):
    d = msgpack.unpackb(encode(msg))
    d[key] = value
    decode_or_refuse(pack(d))


@pytest.mark.parametrize("arr", [np.arange(600.0).reshape(20, 30), np.arange(4096, dtype="<i4"),
                                 np.ones(5000, bool), np.arange(8192.0)[::2], np.zeros((0, 4096)),
                                 np.arange(1024.0).reshape(32, 32).T, np.arange(600.0).astype(">f8")])
def test_large_arrays_pack_from_their_memory_to_the_same_bytes(arr):
    """Arrays of ZERO_COPY_BYTES or more travel from a view of their memory (no tobytes copy); the
    message is byte for byte the one of the copy (C order, little endian), and decodes to the array."""
    from coupler.wire import protocol

    msg = Message("coupler", "advance", 1, 0.5, 2, {"a": arr, "n": [arr[:1]]})
    raw = encode(msg)
    tagged = {"__nd__": True, "dtype": arr.dtype.newbyteorder("<").str, "shape": list(arr.shape),
              "data": np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder("<")).tobytes()}
    first = {**tagged, "shape": list(arr[:1].shape),
             "data": np.ascontiguousarray(arr[:1]).astype(arr.dtype.newbyteorder("<")).tobytes()}
    assert raw == msgpack.packb({"version": 1, "sender": "coupler", "kind": "advance", "window": 1, "time": 0.5,
                                 "seq": 2, "body": {"a": tagged, "n": [first]}}, use_bin_type=True)
    got = decode(raw).body["a"]
    assert got.dtype == arr.dtype.newbyteorder("<") and np.array_equal(got, arr) and got.flags.writeable
    assert arr.nbytes < protocol.ZERO_COPY_BYTES or not arr.flags.c_contiguous or arr.dtype.byteorder == ">" \
        or isinstance(protocol._array_to_wire(arr)["data"], memoryview)

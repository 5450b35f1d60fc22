"""The wire codec and envelope, in-process: arrays, nested lists, malformed frames."""

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.wire.codec import CodecError, decode_array, decode_arrays, encode_array, pack, unpack
from engine.errors import ArgumentError
from engine.server.protocol import Args, decode_request, encode_error, encode_reply


@pytest.mark.parametrize("dtype", ["<f8", "<i4", "<i8", "<u4", "<f4"])
def test_array_maps_round_trip_every_wire_dtype(dtype):
    a = (np.arange(24).reshape(2, 3, 4) * 3).astype(dtype)
    m = {"dtype": dtype, "shape": [2, 3, 4], "data": a.tobytes()}
    out = decode_array(unpack(msgpack.packb(m)))
    assert out.dtype == np.dtype(dtype) and out.shape == (2, 3, 4)
    np.testing.assert_array_equal(out, a)


def test_nested_lists_are_accepted_as_arrays():
    np.testing.assert_array_equal(decode_array([[1, 2, 3], [4.5, 5, 6]]), [[1, 2, 3], [4.5, 5, 6]])


def test_replies_send_float32_unless_f8_is_asked():
    V = np.random.default_rng(0).random((5, 3))
    f4 = unpack(encode_reply(1, {"v": V}))["result"]["v"]
    f8 = unpack(encode_reply(1, {"v": V}, precision="f8"))["result"]["v"]
    assert f4["dtype"] == "<f4" and f8["dtype"] == "<f8"
    np.testing.assert_array_equal(decode_array(f8), V)
    np.testing.assert_allclose(decode_array(f4), V, rtol=1e-6)


def test_integer_arrays_go_as_int32_and_big_ones_as_int64():
    assert encode_array(np.array([1, 2], dtype=np.int64))["dtype"] == "<i4"
    assert encode_array(np.array([1 << 40]))["dtype"] == "<i8"


@pytest.mark.parametrize("bad, fragment", [
    ({"dtype": "<f2", "shape": [1], "data": b"\0\0"}, "dtype"),
    ({"dtype": ">f8", "shape": [1], "data": b"\0" * 8}, "dtype"),
    ({"dtype": "<f8", "shape": [2, 3], "data": b"\0" * 40}, "truncated"),
    ({"dtype": "<f8", "shape": [-1, 3], "data": b""}, "shape"),
    ({"dtype": "<f8", "shape": [1.5], "data": b""}, "shape"),
    ({"dtype": "<f8", "shape": [1 << 20, 1 << 20], "data": b""}, "limit"),
    ({"dtype": "<f8", "shape": [1], "data": "text"}, "binary"),
    ([[1, 2], [3]], "ragged"),
    (["a", "b"], "numbers"),
    ("text", "expected an array"),
])
def test_malformed_arrays_are_bad_array(bad, fragment):
    with pytest.raises(CodecError, match=fragment) as info:
        decode_array(bad)
    assert info.value.code == "bad_array"


def test_decode_arrays_replaces_maps_at_any_depth():
    out = decode_arrays({"a": [{"b": encode_array(np.eye(2))}]})
    np.testing.assert_array_equal(out["a"][0]["b"], np.eye(2))


def test_request_envelope_is_decoded_and_malformed_ones_are_bad_message():
    assert decode_request(pack({"id": 7, "cmd": "ping"})) == (7, "ping", {})
    for frame in (b"\xc1", pack([1, 2]), pack({"id": 1}), pack({"cmd": "ping", "args": [1]})):
        with pytest.raises(ArgumentError) as info:
            decode_request(frame)
        assert info.value.code == "bad_message"


def test_error_replies_carry_the_id_and_the_code():
    reply = unpack(encode_error("x", {"code": "unknown_mesh", "message": "no"}))
    assert reply == {"id": "x", "ok": False, "error": {"code": "unknown_mesh", "message": "no"}}


def test_args_give_coded_errors_for_missing_and_mistyped_values():
    args = Args({"n": "three", "v": [[0, 0, float("nan")]], "ids": [1.5]})
    cases = [(lambda: args.str("mesh"), "missing_argument"), (lambda: args.number("n"), "bad_argument"),
             (lambda: args.array("v", (None, 3)), "bad_argument_non_finite"),
             (lambda: args.array("v", (None, 2)), "bad_argument"),
             (lambda: args.array("ids", (None,), integer=True), "bad_argument")]
    for call, code in cases:
        with pytest.raises(ArgumentError) as info:
            call()
        assert info.value.code == code
    assert Args({}).number("fps", 24.0) == 24.0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_garbage_frames_only_ever_raise_coded_errors(frame):
    try:
        decode_request(frame)
    except ArgumentError as exc:
        assert exc.code in ("bad_message", "message_too_complex")  # a header may declare a huge list


_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5)
                       | st.binary(max_size=16),
                       lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
                       max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(st.fixed_dictionaries({"dtype": st.sampled_from(["<f4", "<f8", "<i4", "x"]), "shape": _values,
                              "data": _values}) | _values)
def test_garbage_arrays_only_ever_raise_bad_array(value):
    try:
        decode_array(value)
    except CodecError as exc:
        assert exc.code == "bad_array"

"""Codec and message checks of the wire protocol: no zenoh, no session, no node.

Encoding (bit-exact arrays, refused objects, malformed payloads) and the checks a node
makes of a request (:func:`parse_request`) and a proxy of a reply (:func:`reply_result`).
"""

from __future__ import annotations

import numpy as np
import pytest
from fake_node import FakeComponent
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from inflatables.wire.codec import (
    CALLS,
    PROTOCOL_VERSION,
    ProtocolError,
    RemoteError,
    RemoteValueError,
    RequestRefused,
    decode,
    encode,
    error_reply,
    make_request,
    ok_reply,
    parse_request,
    reply_result,
)

DTYPES = ["<f8", ">f8", "<f4", "<f2", "<i8", "<i4", ">i2", "|u1", "|i1", "|b1", "<c16", "<c8"]


def assert_bit_exact(a: np.ndarray, b: np.ndarray) -> None:
    assert isinstance(b, np.ndarray)
    assert a.dtype.str == b.dtype.str
    assert a.shape == b.shape
    assert np.ascontiguousarray(a).tobytes() == b.tobytes()



# --------------------------------------------------------------------------- encoding


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("shape", [(), (0,), (5,), (3, 2), (2, 3, 4), (0, 2)])
def test_array_round_trip_is_bit_exact(dtype: str, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(7)
    raw = rng.integers(0, 256, size=int(np.prod(shape)) * np.dtype(dtype).itemsize)
    array = np.frombuffer(raw.astype(np.uint8).tobytes(), dtype=dtype).reshape(shape)
    assert_bit_exact(array, decode(encode(array)))


def test_special_floats_non_contiguous_and_fortran_arrays() -> None:
    special = np.array([np.nan, -0.0, np.inf, -np.inf, 5e-324, 1.0 + 2**-52])
    back = decode(encode(special))
    assert back.tobytes() == special.tobytes()
    assert np.signbit(back[1])
    grid = np.arange(24.0).reshape(4, 6)
    assert_bit_exact(grid[:, ::2], decode(encode(grid[:, ::2])))
    fortran = np.asfortranarray(grid)
    assert np.array_equal(decode(encode(fortran)), grid)


def test_decoded_arrays_are_writable_copies() -> None:
    back = decode(encode({"X": np.zeros((3, 2))}))["X"]
    back[0, 0] = 1.0
    assert back.flags.writeable and back[0, 0] == 1.0


def test_nested_messages_round_trip() -> None:
    message = {
        "version": PROTOCOL_VERSION,
        "args": {
            "t": 0.44,
            "inputs": {
                "traction": np.arange(6.0).reshape(3, 2),
                "list": [1, -2, 3.5, None, True, "s", [np.int32(4)]],
                "bytes": b"\x00\xff raw",
                "nested": {"deeper": {"n": np.int64(2**62), "f": np.float32(0.1)}},
            },
        },
        7: "integer key",
    }
    back = decode(encode(message))
    inputs = back["args"]["inputs"]
    assert back[7] == "integer key"
    assert back["args"]["t"] == 0.44
    assert_bit_exact(message["args"]["inputs"]["traction"], inputs["traction"])
    assert inputs["list"][:6] == [1, -2, 3.5, None, True, "s"]
    assert inputs["list"][6][0] == 4 and inputs["list"][6][0].dtype == np.int32
    assert inputs["bytes"] == b"\x00\xff raw"
    assert inputs["nested"]["deeper"]["n"] == 2**62
    assert inputs["nested"]["deeper"]["f"].dtype == np.float32
    assert inputs["nested"]["deeper"]["f"] == np.float32(0.1)


@settings(max_examples=60, deadline=None)
@given(
    hnp.arrays(
        dtype=st.sampled_from([np.float64, np.float32, np.int64, np.uint16, np.complex128]),
        shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5),
        elements=None,
    )
)
def test_any_array_round_trips_bit_exactly(array: np.ndarray) -> None:
    assert_bit_exact(array, decode(encode({"a": [array]}))["a"][0])


def test_unencodable_objects_are_refused() -> None:
    with pytest.raises(TypeError, match="object"):
        encode({"a": np.array([{}, 1], dtype=object)})
    with pytest.raises(TypeError, match="FakeComponent"):
        encode(FakeComponent())


@pytest.mark.parametrize(
    "payload, match",
    [
        (b"\xc1\xc1\xc1", "malformed message"),
        (
            encode({"__ndarray__": True, "dtype": "<f8", "shape": [3], "bytes": b"1234"}),
            "4 bytes do not hold shape",
        ),
        (
            encode({"__ndarray__": True, "dtype": "|O", "shape": [1], "bytes": b"12345678"}),
            "not allowed",
        ),
        (encode({"__ndarray__": True, "dtype": "<f8"}), "malformed array message"),
    ],
    ids=["garbage", "short-bytes", "object-dtype", "missing-keys"],
)
def test_malformed_payloads_raise_protocol_error(payload: bytes, match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        decode(payload)


# --------------------------------------------------------------------------- checks


def test_a_request_parses_back_to_its_arguments_and_deferred_commands() -> None:
    T = np.arange(6.0).reshape(3, 2)
    message = make_request("do_step", (0.5, 0.25, {"traction": T}), [["set_state", 3]])
    assert message["version"] == PROTOCOL_VERSION
    assert list(message["args"]) == list(CALLS["do_step"])
    args, deferred = parse_request("do_step", encode(message))
    assert args[:2] == [0.5, 0.25]
    np.testing.assert_array_equal(args[2]["traction"], T)
    assert deferred == [["set_state", 3]]
    assert parse_request("terminate", encode(make_request("terminate", ()))) == ([], [])
    with pytest.raises(TypeError, match=r"do_step takes 3 arguments \['t', 'dt', 'inputs'\]"):
        make_request("do_step", (0.0,))


@pytest.mark.parametrize(
    "call, payload, error_type, match",
    [
        ("explode", b"", "UnknownCall", "unknown call 'explode'; accepted: instantiate, "),
        ("do_step", b"\xc1 not msgpack", "MalformedMessage", "malformed message"),
        ("do_step", encode([1, 2]), "MalformedMessage", "must be a msgpack map"),
        (
            "initialize",
            encode({"version": 1, "args": {"t0": 0.0}}),
            "VersionMismatch",
            "protocol version 1 not understood; this node speaks version 2",
        ),
        (
            "do_step",
            encode({"version": PROTOCOL_VERSION, "args": {"t": 0.0}}),
            "BadArguments",
            r"do_step takes the arguments \['t', 'dt', 'inputs'\], got \['t'\]",
        ),
        (
            "initialize",
            encode({"version": PROTOCOL_VERSION, "args": [0.0]}),
            "BadArguments",
            "got list",
        ),
        (
            "serialize_state",
            encode({"version": PROTOCOL_VERSION, "args": {}, "deferred": [["do_step", 0]]}),
            "MalformedMessage",
            r"'deferred' must be a list of \[call, handle\]",
        ),
    ],
    ids=["unknown", "garbage", "not-a-map", "version", "missing-args", "args-list", "deferred"],
)
def test_refused_requests_name_the_error_reply(call, payload, error_type, match) -> None:
    with pytest.raises(RequestRefused, match=match) as caught:
        parse_request(call, payload)
    assert caught.value.error_type == error_type
    assert isinstance(caught.value, ProtocolError)


def test_replies_give_the_result_or_raise_the_remote_error() -> None:
    assert reply_result("fake", "do_step", decode(encode(ok_reply({"a": 1})))) == {"a": 1}
    reply = error_reply("ValueError", "bad key", "Traceback ...")
    with pytest.raises(RemoteValueError, match="fake.do_step failed on the node: ValueError: bad"):
        reply_result("fake", "do_step", reply)
    reply = {**error_reply("RuntimeError", "no checkpoint"), "deferred": ["get_state", 4]}
    with pytest.raises(RemoteError) as caught:
        reply_result("fake", "serialize_state", reply)
    error = caught.value
    assert not isinstance(error, ValueError)
    assert (error.component, error.call) == ("fake", "get_state")
    assert error.sent_with == "serialize_state"
    assert "(deferred, executed by the node before serialize_state)" in str(error)
    with pytest.raises(ProtocolError, match="reply is not a protocol map"):
        reply_result("fake", "do_step", [1])
    with pytest.raises(ProtocolError, match="reply has protocol version 1, expected 2"):
        reply_result("fake", "do_step", {"version": 1, "ok": True})

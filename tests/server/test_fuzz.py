"""Malformed input against a live engine: every reply is coded and the engine keeps serving."""

import msgpack
import pytest
import zmq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine.wire.codec import pack, unpack
from tests.helpers import grid

COMMANDS = ["ping", "mesh.load", "mesh.upload", "mesh.get", "mesh.list", "mesh.delete", "handle.set",
            "handle.select", "handle.list", "handle.delete", "deform", "pose.create", "pose.step", "pose.blend",
            "drag", "animate", "walk", "job.status", "job.result", "job.cancel", "scene.save", "scene.load",
            "plugin.list"]
KEYS = ["mesh", "path", "vertices", "faces", "handle", "weights", "center", "sphere", "box", "component",
        "transforms", "deformed", "pose", "handles", "rotate", "translate", "constraints", "frames", "job"]

_leaf = (st.none() | st.booleans() | st.integers(-(1 << 63), (1 << 64) - 1) | st.floats()
         | st.text(max_size=8) | st.binary(max_size=32) | st.sampled_from(["fuzz", "left", "right"]))
_array_map = st.fixed_dictionaries({"dtype": st.sampled_from(["<f4", "<f8", "<i4", "<i8", "<u4", "<f2"]),
                                    "shape": st.lists(st.integers(-2, 1 << 40), max_size=3),
                                    "data": st.binary(max_size=64)})
_value = st.recursive(_leaf | _array_map, lambda inner: st.lists(inner, max_size=5)
                      | st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=4), inner, max_size=4),
                      max_leaves=15)
_request = st.fixed_dictionaries({"id": _leaf, "cmd": st.sampled_from(COMMANDS) | st.text(max_size=6),
                                  "args": st.dictionaries(st.sampled_from(KEYS), _value, max_size=5)})


@pytest.fixture(scope="module")
def sock(engine):
    s = zmq.Context.instance().socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(engine.endpoint)
    stock(engine)
    yield s
    s.close()


def stock(engine):
    """The mesh ``fuzz`` with a handle ``left``, as the fuzzed requests name them."""
    with engine.client() as c:
        V, F = grid(4)
        c.upload("fuzz", V, F)
        c.set_handle("fuzz", "left", [0, 4, 8])


def roundtrip(sock, frame):
    sock.send(frame)
    assert sock.poll(20000), "engine stopped answering"
    return unpack(sock.recv())


def assert_coded(reply):
    assert isinstance(reply, dict) and isinstance(reply.get("ok"), bool)
    if not reply["ok"]:
        assert isinstance(reply["error"]["code"], str) and isinstance(reply["error"]["message"], str)
        assert reply["error"]["code"] != "internal_error", reply["error"]


@settings(max_examples=250, deadline=None, suppress_health_check=list(HealthCheck))
@given(_request)
def test_fuzzed_requests_get_coded_replies(sock, request):
    if request["cmd"] == "shutdown":
        return
    frame = msgpack.packb(request, use_bin_type=True)
    reply = roundtrip(sock, frame)
    assert_coded(reply)
    assert msgpack.packb(reply["id"]) == msgpack.packb(request["id"]) or reply["id"] is None


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.binary(max_size=300))
def test_garbage_frames_get_bad_message(sock, frame):
    reply = roundtrip(sock, frame)
    assert_coded(reply)
    if not reply["ok"]:
        allowed = ("bad_message", "message_too_complex", "unknown_command")  # a header may declare a huge list
        assert reply["error"]["code"] in allowed or reply["id"] is not None


@pytest.mark.parametrize("frame, code", [
    (b"", "bad_message"),
    (b"\xc1\xc1", "bad_message"),
    (pack([1, 2, 3]), "bad_message"),
    (pack({"id": 1}), "bad_message"),
    (pack({"id": 1, "cmd": 5}), "bad_message"),
    (pack({"id": 1, "cmd": "ping", "args": "x"}), "bad_message"),
    (pack({"id": 1, "cmd": "mesh.upload", "args": {"mesh": "t", "vertices": {"dtype": "<f8", "shape": [1 << 30, 3],
                                                                             "data": b""}, "faces": []}}), "bad_array"),
    (pack({"id": 1, "cmd": "mesh.upload", "args": {"mesh": "t", "vertices": {"dtype": "<f8", "shape": [3, 3],
                                                                             "data": b"\0" * 71}, "faces": []}}), "bad_array"),
    (pack({"id": 1, "cmd": "mesh.upload", "args": {"mesh": "t", "vertices": [[0, 0, float("inf")]] * 3,
                                                   "faces": [[0, 1, 2]]}}), "bad_argument_non_finite"),
    (pack({"id": 1, "cmd": "handle.set", "args": {"mesh": "fuzz", "handle": "h", "vertices": [1 << 40]}}),
     "handle_vertex_out_of_range"),
    (pack({"id": 1, "cmd": "handle.set", "args": {"mesh": "fuzz", "handle": "h", "vertices": [-1]}}),
     "handle_vertex_out_of_range"),
    (pack({"id": 1, "cmd": "mesh.get", "args": {"mesh": ["list"]}}), "bad_argument"),
    (pack({"id": 1, "cmd": "deform", "args": {"mesh": "fuzz", "transforms": {"left": [[float("nan")] * 4] * 4}}}),
     "transform_non_finite"),
])
def test_hand_picked_malformed_requests(sock, engine, frame, code):
    stock(engine)   # the fuzzer may have deleted or replaced it
    reply = roundtrip(sock, frame)
    assert reply["ok"] is False and reply["error"]["code"] == code, reply


def test_engine_still_serves_after_the_fuzzing(sock):
    assert roundtrip(sock, pack({"id": "last", "cmd": "ping"}))["result"]["pong"] is True


@pytest.fixture(scope="module")
def knight(engine):
    """The tester's knight (``decimated-knight.off``) with handles ``a`` (ids 0-19) and ``b`` (100-119),
    and a 20 GiB sparse OBJ in the workspace."""
    from engine.core.geometry.mesh import Mesh
    from tests.helpers import shared_mesh_path

    mesh = Mesh.load(shared_mesh_path("decimated-knight.off"))
    with engine.client() as c:
        c.upload("k", mesh.vertices, mesh.faces)
        c.set_handle("k", "a", list(range(20)))
        c.set_handle("k", "b", list(range(100, 120)))
    with open(engine.workspace / "huge.obj", "wb") as f:
        f.truncate(20 << 30)
    return "k"


KNIGHT_WALK = {"mesh": "k", "left_foot": "a", "right_foot": "b", "steps": 1}
KNIGHT_TRACK = {"handle": "b", "vertex": 100, "path": {"points": [[0, 0, 0], [0, 0.1, 0]]}}


@pytest.mark.parametrize("cmd, args, code", [
    ("walk", {**KNIGHT_WALK, "cadence": 1e-300}, "job_too_large"),
    ("walk", {**KNIGHT_WALK, "cadence": 5e-324}, "job_too_large"),
    ("animate", {"mesh": "k", "tracks": [KNIGHT_TRACK], "duration": 1e16}, "job_too_large"),
    ("animate", {"mesh": "k", "tracks": [KNIGHT_TRACK], "duration": 1e308}, "job_too_large"),
    ("walk", {**KNIGHT_WALK, "hold": {"nope": 0.5}}, "unknown_pose"),
    ("walk", {**KNIGHT_WALK, "stance": 2}, "walk_bad_stance"),
    ("mesh.load", {"mesh": "h", "path": "huge.obj"}, "file_sparse"),
    ("mesh.upload", {"mesh": "e", "vertices": {"dtype": "<f8", "shape": [2 ** 62, 4, 0], "data": b""},
                     "faces": []}, "bad_array"),
])
def test_the_second_rounds_reproductions_get_coded_replies_and_the_engine_keeps_serving(sock, knight, cmd, args,
                                                                                        code):
    reply = roundtrip(sock, pack({"id": "r", "cmd": cmd, "args": args}))
    assert reply["ok"] is False and reply["error"]["code"] == code, reply
    assert roundtrip(sock, pack({"id": "after", "cmd": "mesh.list"}))["ok"] is True
    assert roundtrip(sock, pack({"id": "after", "cmd": "handle.list", "args": {"mesh": "k"}}))["ok"] is True

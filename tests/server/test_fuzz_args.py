"""Twenty thousand mutated requests in-process: every bad value anywhere in args gets a coded error."""

import collections
import json
import logging
import struct
import time
import warnings

import msgpack
import pytest

from engine.server.requests import answer
from engine.wire.codec import unpack
from tests.server.fuzzing import engine_context, requests, reset

MESSAGES = 20_000
SEED = 15
#: Seconds the whole run may take (about 60 on a busy 2-core machine).
BUDGET = 400


def test_twenty_thousand_mutated_requests_never_get_internal_error(tmp_path):
    ctx = engine_context(tmp_path)
    internal = collections.Counter()
    start = time.monotonic()
    logging.disable(logging.CRITICAL)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for i, (cmd, args) in enumerate(requests(SEED, MESSAGES, ctx.finished_job)):
                if i % 500 == 0:
                    reset(ctx)
                reply = unpack(answer(ctx, msgpack.packb({"id": i, "cmd": cmd, "args": args}, use_bin_type=True)))
                assert reply["id"] == i
                if not reply["ok"] and reply["error"]["code"] == "internal_error":
                    internal[(cmd, reply["error"]["message"][:80])] += 1
                assert time.monotonic() - start < BUDGET, f"fuzzing stalled at message {i} ({cmd})"
    finally:
        logging.disable(logging.NOTSET)
    assert not internal, internal.most_common(10)


BAD = {"dtype": "<f2", "shape": [3], "data": b"\0" * 6}  # an array map the codec refuses
RAGGED = [[1, 2], [3]]
LONG = "x" * 10_000
FEET = {"mesh": "m", "left_foot": "left", "right_foot": "right"}


def _nested(depth):
    value = 1
    for _ in range(depth):
        value = [value]
    return value


TRACK = {"handle": "right", "vertex": 5, "path": {"points": [[1, 0, 0], [1, 1, 0]]}}
EMPTY_HUGE = {"dtype": "<f8", "shape": [2 ** 62, 4, 0], "data": b""}  # no elements, an overflowing shape
FINISHED = object()  # stands for the context's finished job


def hostile_files(workspace):
    """The tester's files, small: scenes nested 100 000 (JSON) and 50 000 (TOML) deep, a folder
    named like a scene, a 2 GiB sparse OBJ, an OBJ of one face 20 000 times, an OFF and a glb
    declaring ten million vertices, glTF files whose buffers are /dev/zero, a folder and a
    sparse file."""
    (workspace / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (workspace / "deep.toml").write_text("a = " + "[" * 50_000 + "]" * 50_000 + "\n")
    (workspace / "folder.json").mkdir()
    (workspace / "sparse_mesh.json").write_text(json.dumps({"rigless_scene": 1, "meshes": [{"name": "s",
                                                                                           "path": "sparse.obj"}]}))
    with open(workspace / "sparse.obj", "wb") as f:
        f.truncate(2 << 30)
    (workspace / "one_face.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\n" * 20_000)
    (workspace / "many.off").write_text("OFF\n10000000 1 0\n0 0 0\n")
    (workspace / "zeros.obj").write_bytes(bytes(3 << 20))
    (workspace / "points.ply").write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
                                          "property float y\nproperty float z\nelement face 0\n"
                                          "property list uchar int vertex_indices\nend_header\n0 0 0\n")
    for name, uri in (("zero", "/dev/zero"), ("folder_buffer", "folder.json"), ("sparse_buffer", "sparse.obj")):
        (workspace / f"{name}.gltf").write_text(json.dumps({"buffers": [{"uri": uri, "byteLength": 1 << 30}]}))
    declared = json.dumps({"meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
                           "accessors": [{"count": 10_000_000}]}).encode() + b" "
    declared += b" " * (-len(declared) % 4)
    (workspace / "many.glb").write_bytes(b"glTF" + struct.pack("<II", 2, 20 + len(declared))
                                         + struct.pack("<I4s", len(declared), b"JSON") + declared)


@pytest.mark.parametrize("cmd, args, code", [
    ("handle.select", {"mesh": "m", "sphere": {"center": BAD, "radius": 1}}, "bad_array"),
    ("handle.select", {"mesh": "m", "sphere": {"center": RAGGED, "radius": 1}}, "selection_bad_point"),
    ("handle.select", {"mesh": "m", "box": {"min": BAD, "max": [1, 1, 1]}}, "bad_array"),
    ("handle.select", {"mesh": "m", "oriented_box": {"center": [0, 0, 0], "half_extents": [1, 1, 1],
                                                     "axes": [[1, 0, 0], [0, "a", 0], None]}}, "selection_bad_box"),
    ("handle.select", {"mesh": "m", "weights": {"values": RAGGED}}, "selection_bad_weights"),
    ("handle.select", {"mesh": "m", "weights": {"values": {"1": [1]}}}, "selection_bad_weights"),
    ("handle.select", {"mesh": "m", "grow": 10 ** 9, "of": {"vertices": [0]}}, None),
    ("plugin.select", {"mesh": "m", "tool": "below", "up": BAD}, "bad_array"),
    ("render", {"mesh": "m", "outputs": {"png": "a.png"}, "size": BAD}, "bad_array"),
    ("render", {"mesh": "m", "outputs": {"png": "a.png"}, "size": [float("nan"), float("nan")]}, "render_bad_spec"),
    ("render", {"mesh": "m", "outputs": {"png": "a.png"}, "size": [float("inf"), 32]}, "render_bad_spec"),
    ("walk", {**FEET, "direction": BAD}, "bad_array"),
    ("walk", {**FEET, "direction": RAGGED}, "walk_bad_direction"),
    ("walk", {**FEET, "cadence": "x"}, "walk_bad_cadence"),
    ("motion", {**FEET, "generator": "hop", "up": BAD}, "bad_array"),
    ("motion", {**FEET, "generator": "hop", "up": "x"}, "walk_bad_direction"),
    ("animate", {"mesh": "m", "tracks": []}, "animation_no_tracks"),
    ("mesh.list", {"deep": _nested(1000)}, "bad_argument"),
    ("scene.load", {"path": LONG}, "bad_argument"),
    ("scene.save", {"path": LONG + ".json"}, "bad_argument"),
    ("batch", {"path": LONG}, "bad_argument"),
    ("drag", {"mesh": "m", "constraints": [{"handle": "right", "vertex": 5, "target": [1, 0, 0]}],
              "energy": {"feet_above_ground": {3: 1}}}, "bad_energy"),  # found by the fuzzer
    ("plugin.select", {"mesh": "m", "tool": "below", 3: 1}, "bad_argument"),
    # issue 33: the outside tester's second round
    ("walk", {**FEET, "steps": 1, "cadence": 1e-300}, "job_too_large"),
    ("walk", {**FEET, "steps": 1, "cadence": 5e-324}, "job_too_large"),
    ("animate", {"mesh": "m", "tracks": [TRACK], "duration": 1e16}, "job_too_large"),
    ("animate", {"mesh": "m", "tracks": [TRACK], "duration": 1e308}, "job_too_large"),
    ("mesh.upload", {"mesh": "e", "vertices": EMPTY_HUGE, "faces": []}, "bad_array"),
    ("handle.set", {"mesh": "m", "handle": "h", "vertices": EMPTY_HUGE}, "bad_array"),
    ("deform", {"mesh": "m", "transforms": {"left": EMPTY_HUGE}}, "bad_array"),
    ("walk", {**FEET, "fps": None, "cadence": None, "slope_deg": None, "stance": None}, None),
    ("walk", {**FEET, "hold": {"nope": 0.5}}, "unknown_pose"),
    ("walk", {**FEET, "crouch": -1}, "walk_bad_gait"),
    ("walk", {**FEET, "crouch": 1e9}, "walk_bad_gait"),
    ("walk", {**FEET, "stance": 0.2}, "walk_bad_stance"),
    ("walk", {**FEET, "stance": 1.0}, "walk_bad_stance"),
    ("walk", {**FEET, "slope_deg": 60}, "walk_bad_slope"),
    ("walk", {**FEET, "step_length": 1e300}, "walk_bad_gait"),
    ("walk", {**FEET, "up": [0, 0, 1], "direction": [1, 0, 0]}, "walk_bad_gait"),  # the grid is flat along z
    ("walk", {**FEET, "crouch": 0.3}, "walk_bad_gait"),  # the grid's leg is 0.5
    ("deform", {"mesh": "m", "transforms": {"right": [[1, 0, 0, 1e308], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}},
     "deform_non_finite"),
    ("mesh.upload", {"mesh": "e", "vertices": [[0, 0, 0], [1e308, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]]},
     "mesh_non_finite"),
    ("scene.load", {"path": "deep.json"}, "scene_invalid"),
    ("scene.load", {"path": "deep.toml"}, "scene_invalid"),
    ("scene.load", {"path": "folder.json"}, "path_not_a_file"),
    ("mesh.load", {"mesh": "f", "path": "folder.json"}, "path_not_a_file"),
    ("mesh.load", {"mesh": "f", "path": "sparse.obj"}, "file_sparse"),
    ("mesh.load", {"mesh": "f", "path": "one_face.obj"}, "file_too_large"),
    ("mesh.load", {"mesh": "f", "path": "many.off"}, "file_too_large"),
    ("export", {"job": FINISHED, "path": "folder.json"}, "path_not_a_file"),
    ("mesh.load", {"mesh": "f", "path": "zero.gltf"}, "path_outside_workspace"),
    ("mesh.load", {"mesh": "f", "path": "folder_buffer.gltf"}, "path_not_a_file"),
    ("mesh.load", {"mesh": "f", "path": "sparse_buffer.gltf"}, "file_sparse"),
    ("mesh.load", {"mesh": "f", "path": "many.glb"}, "file_too_large"),
    ("scene.load", {"path": "sparse_mesh.json"}, "file_sparse"),
    ("mesh.load", {"mesh": "f", "path": "zeros.obj"}, "mesh_empty"),
    ("mesh.load", {"mesh": "f", "path": "points.ply"}, "mesh_empty"),
    ("render", {"scene": "sparse_mesh.json", "outputs": {"png": "a.png"}}, "file_sparse"),
])
def test_the_issues_internal_errors_are_coded(tmp_path, cmd, args, code):
    ctx = engine_context(tmp_path)
    hostile_files(tmp_path)
    if args.get("job") is FINISHED:
        args = {**args, "job": ctx.finished_job}
    reply = unpack(answer(ctx, msgpack.packb({"id": 1, "cmd": cmd, "args": args}, use_bin_type=True)))
    assert reply["ok"] if code is None else reply["error"]["code"] == code, reply

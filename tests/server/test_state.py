"""Durable state: kill -9 and restart on the same --state directory, journal corruption, snapshots."""

import numpy as np
import pytest

from tests.helpers import EngineProcess, grid
from engine.server import state as state_module
from engine.errors import RiglessError
from engine.core.geometry.mesh import Mesh
from engine.server.state import State, mesh_op


def test_every_acknowledged_change_survives_kill_9(tmp_path):
    engine = EngineProcess(tmp_path, state=tmp_path / "state").start()
    V, F = grid(6)
    with engine.client() as c:
        c.upload("a", V, F)
        c.upload("b", V * 2, F)
        c.set_handle("a", "left", [0, 6, 12], weights=[1, 0.5, 0.25])
        c.set_handle("a", "right", [5, 11], center=[1, 0, 0])
        c.delete_mesh("b")
        c.upload("c", V, F)
        expected = c.handles("a")
    engine.kill()
    engine.start()
    try:
        with engine.client() as c:
            assert sorted(m["mesh"] for m in c.meshes()) == ["a", "c"]
            got = c.handles("a")
            assert [(h["handle"], h["vertices"]) for h in got] == [(h["handle"], h["vertices"]) for h in expected]
            np.testing.assert_array_equal(c.get("a", precision="f8")[0], V)
            assert c.ping()["state"]["recovery"]["journal_ops"] == 6
    finally:
        engine.stop()
    engine.start()  # after a clean shutdown everything is in the snapshot
    try:
        with engine.client() as c:
            recovery = c.ping()["state"]["recovery"]
            assert (recovery["snapshot_ops"], recovery["journal_ops"]) == (4, 0)
    finally:
        engine.stop()


def _grid_op(name):
    V, F = grid(4)
    return mesh_op(name, Mesh(V, F))


def test_a_truncated_journal_tail_is_set_aside_and_reported(tmp_path, caplog):
    s = State(tmp_path)
    s.commit(_grid_op("a"))
    s.commit({"op": "handle.put", "mesh": "a", "handle": {"name": "h", "vertices": [0, 1]}})
    s._journal.close()
    journal = tmp_path / "journal"
    good = journal.read_bytes()
    journal.write_bytes(good + good[:30])  # a record cut short by a crash
    restored = State(tmp_path)
    assert list(restored.meshes) == ["a"] and list(restored.meshes["a"].handles) == ["h"]
    tail = restored.recovery["corrupt_tail"]
    assert tail["bytes"] == 30 and tail["offset"] == len(good)
    assert (tmp_path / tail["moved_to"].split("/")[-1]).read_bytes() == good[:30]
    assert "NOT loaded" in caplog.text


def test_a_corrupt_record_is_never_loaded(tmp_path):
    s = State(tmp_path)
    s.commit(_grid_op("a"))
    s.commit(_grid_op("b"))
    s._journal.close()
    data = bytearray((tmp_path / "journal").read_bytes())
    data[-5] ^= 0xFF  # flip bits inside the last record's payload
    (tmp_path / "journal").write_bytes(bytes(data))
    restored = State(tmp_path)
    assert list(restored.meshes) == ["a"]
    assert restored.recovery["corrupt_tail"] is not None


def test_snapshots_replace_the_journal_and_a_corrupt_snapshot_refuses_to_start(tmp_path, monkeypatch):
    monkeypatch.setattr(state_module, "SNAPSHOT_EVERY", 3)
    s = State(tmp_path)
    for name in "abcd":
        s.commit(_grid_op(name))
    s._journal.close()
    restored = State(tmp_path)
    assert list(restored.meshes) == list("abcd")
    assert (restored.recovery["snapshot_ops"], restored.recovery["journal_ops"]) == (3, 1)
    restored._journal.close()
    snapshot = tmp_path / "snapshot"
    snapshot.write_bytes(snapshot.read_bytes()[:-3])
    with pytest.raises(RiglessError) as info:
        State(tmp_path)
    assert info.value.code == "state_corrupt"


def test_a_failed_change_is_not_journaled(tmp_path):
    s = State(tmp_path)
    with pytest.raises(RiglessError):
        s.commit({"op": "handle.put", "mesh": "none", "handle": {"name": "h", "vertices": [0]}})
    s._journal.close()
    assert (tmp_path / "journal").read_bytes() == b""


def _frame(payload):
    import struct
    import zlib

    return struct.pack("<II", len(payload), zlib.crc32(payload)) + payload


@pytest.mark.parametrize("tail, reason", [
    (b"\0" * 8, "bad frame"),                                  # length 0 and CRC32 0 pass a bare CRC check
    (b"\0" * 4096, "bad frame"),                               # a zeroed block after a crash
    (_frame(b"\xc1\xc1\xc1 not msgpack"), "not a msgpack op"),  # a valid CRC around garbage
    (_frame(b"\x93\x01\x02\x03"), "not an op map"),            # msgpack, but a list
    (_frame(b"\x82\xa2op\xa5bogus\xa3seq\x63"), "does not apply"),  # an op the state does not know
], ids=["8 zero bytes", "4 KiB of zeros", "CRC-valid garbage", "msgpack list", "unknown op"])
def test_every_kind_of_corrupt_tail_is_set_aside_and_the_good_prefix_loads(tmp_path, tail, reason):
    s = State(tmp_path)
    s.commit(_grid_op("a"))
    s._journal.close()
    journal = tmp_path / "journal"
    good = journal.read_bytes()
    journal.write_bytes(good + tail)
    restored = State(tmp_path)
    assert list(restored.meshes) == ["a"]
    corrupt = restored.recovery["corrupt_tail"]
    assert (corrupt["offset"], corrupt["bytes"]) == (len(good), len(tail)) and reason in corrupt["reason"]
    assert (tmp_path / corrupt["moved_to"].split("/")[-1]).read_bytes() == tail
    assert journal.read_bytes() == good
    restored.commit(_grid_op("b"))  # the engine goes on journaling after the good prefix
    restored._journal.close()
    assert list(State(tmp_path).meshes) == ["a", "b"]


def test_the_engine_starts_on_a_journal_with_a_zeroed_tail(tmp_path):
    state = tmp_path / "state"
    engine = EngineProcess(tmp_path, state=state).start()
    V, F = grid(4)
    with engine.client() as c:
        c.upload("kept", V, F)
    engine.kill()
    with open(state / "journal", "ab") as f:
        f.write(b"\0" * 4096)
    engine.start()
    try:
        with engine.client() as c:
            assert [m["mesh"] for m in c.meshes()] == ["kept"]
            assert c.ping()["state"]["recovery"]["corrupt_tail"]["bytes"] == 4096
    finally:
        engine.stop()


def test_a_snapshot_that_is_not_msgpack_is_state_corrupt_not_a_traceback(tmp_path):
    import struct
    import zlib

    from engine.server.journal import _SNAPSHOT_MAGIC

    body = b"\xc1 garbage"
    (tmp_path / "snapshot").write_bytes(_SNAPSHOT_MAGIC + struct.pack("<II", len(body), zlib.crc32(body)) + body)
    with pytest.raises(RiglessError) as info:
        State(tmp_path)
    assert info.value.code == "state_corrupt"


def test_pose_edits_journal_only_the_change_and_replay_to_the_same_library(tmp_path):
    from tests.helpers import local_context

    ctx = local_context(tmp_path)
    ctx.state = State(tmp_path / "state")
    journal = tmp_path / "state" / "journal"
    V, F = grid(4)
    ctx.call("mesh.upload", {"mesh": "m", "vertices": V, "faces": F})
    ctx.call("handle.set", {"mesh": "m", "handle": "h", "vertices": [0, 1, 4]})
    growth = []
    for k in range(60):
        size = journal.stat().st_size
        ctx.call("pose.create", {"mesh": "m", "pose": f"p{k}"})
        ctx.call("pose.step", {"mesh": "m", "pose": f"p{k}", "handles": ["h"], "translate": [0, 0, 0.01 * k],
                               "rotate": {"axis": [0, 0, 1], "angle": k}})
        growth.append(journal.stat().st_size - size)
    assert max(growth) < 600 and growth[-1] <= growth[0] + 16  # not the whole library each time
    ctx.call("pose.undo", {"mesh": "m", "pose": "p3"})
    ctx.call("pose.delete", {"mesh": "m", "pose": "p5"})
    expected = ctx.state.entry("m").poses.to_dict()
    ctx.state._journal.close()
    restored = State(tmp_path / "state")
    assert restored.recovery["journal_ops"] == 2 + 120 + 2
    assert restored.meshes["m"].poses.to_dict() == expected


def test_the_recovery_event_reaches_a_subscriber_connected_before_start_up(tmp_path):
    import zmq

    from engine.wire.codec import unpack

    state = tmp_path / "state"
    engine = EngineProcess(tmp_path, state=state).start()
    with engine.client() as c:
        c.upload("kept", *grid(4))
    engine.kill()
    with open(state / "journal", "ab") as f:
        f.write(b"\0" * 8)
    sub = zmq.Context.instance().socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, b"log")
    sub.connect(engine.events)  # before the engine is there
    engine.start()
    try:
        assert sub.poll(10_000), "no log event arrived"
        topic, payload = sub.recv_multipart()
        event = unpack(payload)
        assert topic == b"log" and event["recovery"]["bytes"] == 8 and "set aside" in event["message"]
        with engine.client() as c:
            assert c.ping()["state"]["recovery"]["corrupt_tail"]["reason"].startswith("bad frame")
    finally:
        sub.close()
        engine.stop()

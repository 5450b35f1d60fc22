"""Durable state: kill -9 and restart on the same --state directory, journal corruption, snapshots."""

import numpy as np
import pytest

from tests.helpers import EngineProcess, grid
from engine.server import state as state_module
from engine.errors import RiglessError
from engine.core.mesh import Mesh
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

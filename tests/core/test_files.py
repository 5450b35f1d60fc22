"""Workspace confinement and atomic writes."""

import json
import os

import pytest

from engine.core.files import Workspace, atomic_write, write_json
from engine.errors import SecurityError


def test_paths_resolve_inside_the_root_and_links_out_are_refused(tmp_path):
    root = tmp_path / "ws"
    (root / "sub").mkdir(parents=True)
    ws = Workspace(root)
    assert ws.resolve("sub/a.obj") == root / "sub" / "a.obj"
    assert ws.relative(root / "sub" / "a.obj") == "sub/a.obj"
    os.symlink(tmp_path, root / "out")
    for bad in ("../x", "/etc/passwd", "out/x"):
        with pytest.raises(SecurityError) as err:
            ws.resolve(bad)
        assert err.value.code == "path_outside_workspace"
    for bad in ("", "a\x00b", 7):
        with pytest.raises(SecurityError) as err:
            ws.resolve(bad)
        assert err.value.code == "bad_argument"


def test_atomic_write_replaces_whole_files_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "state.bin"
    atomic_write(path, b"old")
    atomic_write(path, "new", durable=True)
    assert path.read_text() == "new"
    write_json(tmp_path / "r.json", {"a": [1, 2]})
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": [1, 2]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "state.bin"]

"""Workspace confinement and atomic writes."""

import json
import os
import shutil

import pytest

from engine.core.files import Workspace, atomic_write, staging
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
    Workspace(tmp_path).write_json("r.json", {"a": [1, 2]})
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": [1, 2]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "state.bin"]


def test_workspace_writes_create_folders_and_replace_whole_files(tmp_path):
    ws = Workspace(tmp_path)
    assert ws.write("a/b/c.txt", "one") == tmp_path / "a" / "b" / "c.txt"
    ws.write("a/b/c.txt", b"two")
    with staging() as folder:
        (folder / "big.bin").write_bytes(b"x" * 3_000_000)
        ws.publish(folder / "big.bin", "a/big.bin", mode=0o600)
    assert (tmp_path / "a" / "b" / "c.txt").read_text() == "two"
    assert (tmp_path / "a" / "big.bin").stat().st_size == 3_000_000
    assert (tmp_path / "a" / "big.bin").stat().st_mode & 0o777 == 0o600
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["b", "big.bin"]  # no temporaries left


def test_a_folder_swapped_for_a_link_after_the_check_is_never_followed(tmp_path, monkeypatch):
    root, outside = tmp_path / "ws", tmp_path / "outside"
    (root / "renders").mkdir(parents=True)
    outside.mkdir()
    ws = Workspace(root)
    checked = ws.resolve

    def swap_after_check(path):  # the attacker wins every race: the swap lands right after the check
        resolved = checked(path)
        if (root / "renders").is_dir() and not (root / "renders").is_symlink():
            (root / "renders").rename(root / "renders.old")
            os.symlink(outside, root / "renders")
        return resolved

    monkeypatch.setattr(ws, "resolve", swap_after_check)
    with pytest.raises(SecurityError) as err:
        ws.write("renders/frame_0000.png", b"png")
    assert err.value.code == "path_outside_workspace"
    with pytest.raises(SecurityError):
        ws.write("renders/frame_0001.png", b"png")  # later writes check again and are refused too
    assert list(outside.iterdir()) == []


def test_a_file_swapped_for_a_link_after_the_check_is_replaced_not_followed(tmp_path, monkeypatch):
    (tmp_path / "ws").mkdir()
    secret = tmp_path / "secret.txt"
    secret.write_text("keep")
    ws = Workspace(tmp_path / "ws")
    checked = ws.resolve

    def plant_after_check(path):
        resolved = checked(path)
        os.symlink(secret, tmp_path / "ws" / "out.txt")
        return resolved

    monkeypatch.setattr(ws, "resolve", plant_after_check)
    ws.write("out.txt", "new")
    assert secret.read_text() == "keep"
    assert not (tmp_path / "ws" / "out.txt").is_symlink() and (tmp_path / "ws" / "out.txt").read_text() == "new"


def test_publish_folder_replaces_a_whole_sequence_and_refuses_a_swapped_parent(tmp_path):
    ws = Workspace(tmp_path / "ws")
    (tmp_path / "ws").mkdir()
    with staging() as folder:
        for frames in (3, 2):  # a shorter second run leaves no stale third frame behind
            shutil.rmtree(folder / "walk.obj", ignore_errors=True)
            (folder / "walk.obj").mkdir()
            for k in range(frames):
                (folder / "walk.obj" / f"walk_{k:04d}.obj").write_text(f"frame {k} of {frames}")
            ws.publish_folder(folder / "walk.obj", "task/walk.obj")
    assert sorted(p.name for p in (tmp_path / "ws" / "task" / "walk.obj").iterdir()) == ["walk_0000.obj",
                                                                                         "walk_0001.obj"]
    assert sorted(p.name for p in (tmp_path / "ws" / "task").iterdir()) == ["walk.obj"]
    (tmp_path / "outside").mkdir()
    (tmp_path / "ws" / "task").rename(tmp_path / "ws" / "task.moved")
    os.symlink(tmp_path / "outside", tmp_path / "ws" / "task")
    with staging() as folder, pytest.raises(SecurityError):
        (folder / "walk.obj").mkdir()
        ws.publish_folder(folder / "walk.obj", "task/walk.obj")
    assert list((tmp_path / "outside").iterdir()) == []

"""glTF players for the export tests: our own (numpy accessors, the animation sampled at a time as
the glTF 2.0 spec says: STEP/LINEAR samplers, clamped outside their keys), three.js's, and the
Khronos glTF validator; the npm packages install into ``out/`` (git ignores it)."""

import base64
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import REPO

VALIDATOR = "gltf-validator@2.0.0-dev.3.10"
THREE = "three@0.187.0"


class Played:
    """A written glTF file, read with pygltflib: ``accessor(i)`` and ``pose(t)``."""

    def __init__(self, path):
        import pygltflib

        self.doc = pygltflib.GLTF2().load(str(path))
        if Path(path).suffix == ".glb":
            self.blob = self.doc.binary_blob()
        else:
            uri = json.loads(Path(path).read_text())["buffers"][0]["uri"]
            assert uri.startswith("data:application/octet-stream;base64,")
            self.blob = base64.b64decode(uri.split(",", 1)[1])
        (self.animation,) = self.doc.animations
        self.chunks = self.doc.nodes[self.doc.scenes[0].nodes[0]].children

    def accessor(self, index):
        """Accessor ``index`` as ``(count,)`` or ``(count, width)``."""
        accessor = self.doc.accessors[index]
        view = self.doc.bufferViews[accessor.bufferView]
        dtype = {5125: "<u4", 5126: "<f4"}[accessor.componentType]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[accessor.type]
        start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
        data = np.frombuffer(self.blob, dtype=dtype, count=accessor.count * width, offset=start)
        return data.reshape(accessor.count, width) if width > 1 else data

    def primitive(self, node):
        return self.doc.meshes[self.doc.nodes[node].mesh].primitives[0]

    def sample(self, node, path, t):
        """The animated ``path`` (``"scale"`` or ``"weights"``) of ``node`` at time ``t`` (s)."""
        (channel,) = [c for c in self.animation.channels if c.target.node == node and c.target.path == path]
        sampler = self.animation.samplers[channel.sampler]
        times = self.accessor(sampler.input).astype(np.float64)
        values = self.accessor(sampler.output).astype(np.float64).reshape(len(times), -1)
        i = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))
        if sampler.interpolation == "STEP" or i == len(times) - 1 or t <= times[0]:
            return values[i]
        alpha = (t - times[i]) / (times[i + 1] - times[i])
        return (1 - alpha) * values[i] + alpha * values[i + 1]

    def duration(self):
        return max(float(self.doc.accessors[s.input].max[0]) for s in self.animation.samplers)

    def pose(self, t):
        """``(positions (k,3), unit normals (k,3))`` of the one chunk shown at time ``t``."""
        shown = [node for node in self.chunks if self.sample(node, "scale", t)[0] != 0]
        assert len(shown) == 1, f"{len(shown)} chunks shown at t={t}"
        primitive = self.primitive(shown[0])
        weights = self.sample(shown[0], "weights", t)
        P, N = (self.accessor(getattr(primitive.attributes, a)).astype(np.float64) for a in ("POSITION", "NORMAL"))
        # pygltflib loads morph targets as plain dicts
        P = P + np.einsum("t,tkc->kc", weights, np.stack([self.accessor(x["POSITION"]) for x in primitive.targets]))
        N = N + np.einsum("t,tkc->kc", weights, np.stack([self.accessor(x["NORMAL"]) for x in primitive.targets]))
        return P, N / np.linalg.norm(N, axis=1, keepdims=True)


def npm_package(spec):
    """``(node, folder)``: ``spec`` (``name@version``) installed with npm into ``out/<name>`` on first
    use (git ignores ``out/``); skips the test when node or npm is missing."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if not (node and npm):
        pytest.skip(f"{spec} needs node and npm on PATH")
    name = spec.rsplit("@", 1)[0]
    folder = REPO / "out" / name
    if not (folder / "node_modules" / name).is_dir():
        # installed aside and renamed into place, so parallel test workers never see half an install
        staging = REPO / "out" / f".{name}-{os.getpid()}"
        done = subprocess.run([npm, "install", "--prefix", str(staging), "--no-audit", "--no-fund", "--no-save", spec],
                              capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            shutil.rmtree(staging, ignore_errors=True)
            pytest.fail(f"npm install {spec} failed: {done.stderr[-2000:]}")
        if not (folder / "node_modules" / name).is_dir():
            shutil.rmtree(folder, ignore_errors=True)  # a broken earlier install
        try:
            staging.rename(folder)
        except OSError:  # another worker's install landed first
            shutil.rmtree(staging)
    return node, folder


def output(*command):
    """What ``command`` prints; it must succeed."""
    done = subprocess.run([str(a) for a in command], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def played(text):
    """The JSON a player script prints after ``PLAYED ``."""
    (line,) = [x for x in text.splitlines() if x.startswith("PLAYED ")]
    return json.loads(line[len("PLAYED "):])


def validator():
    """``issues(path) -> dict`` of the Khronos glTF validator (``numErrors``, ``numWarnings``,
    ``messages``), installed on first use; skips the test when node or npm is missing."""
    node, folder = npm_package(VALIDATOR)
    script = Path(__file__).with_name("gltf_validate.js")
    return lambda path: json.loads(output(node, script, folder, path))


def three_player():
    """``play(path, times (s)) -> [{"time", "shown", "positions"}]``: three.js's GLTFLoader and
    AnimationMixer in node (``tests/core/three_gltf_play.mjs``); skips without node or npm."""
    node, folder = npm_package(THREE)
    script = Path(__file__).with_name("three_gltf_play.mjs")

    return lambda path, times: played(output(node, script, folder, path, *times))["frames"]


def blender_player():
    """``play(path, frames) -> [{"frame", "shown", "positions"}]``: Blender's glTF importer, in the
    Blender environment ``.venv-blender`` (tests/clients/test_blender.py); skips when it is missing.
    Blender maps glTF time 0 to its frame 0 and turns Y up into Z up."""
    python = REPO / ".venv-blender" / "bin" / "python"
    if not python.exists():
        pytest.skip(f"no Blender Python at {python} (scripts/blender-venv.sh makes it)")
    script = Path(__file__).with_name("blender_gltf_play.py")
    return lambda path, frames: played(output(python, script, path, *frames))["frames"]

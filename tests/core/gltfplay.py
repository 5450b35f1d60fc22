"""A small glTF player for the export tests: numpy accessors, the animation sampled at a time as a
viewer samples it (glTF 2.0 spec: STEP/LINEAR samplers, clamped outside their keys), and the
Khronos glTF validator installed with npm into ``out/`` (git ignores it)."""

import base64
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import REPO

VALIDATOR = "gltf-validator@2.0.0-dev.3.10"
VALIDATOR_DIR = REPO / "out" / "gltf-validator"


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


def validator():
    """``issues(path) -> dict`` of the Khronos glTF validator (``numErrors``, ``numWarnings``,
    ``messages``), installed on first use; skips the test when node or npm is missing."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if not (node and npm):
        pytest.skip("the Khronos glTF validator needs node and npm on PATH")
    if not (VALIDATOR_DIR / "node_modules" / "gltf-validator").is_dir():
        done = subprocess.run([npm, "install", "--prefix", str(VALIDATOR_DIR), "--no-audit", "--no-fund",
                               "--no-save", VALIDATOR], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f"npm install {VALIDATOR} failed: {done.stderr[-2000:]}"
    script = Path(__file__).with_name("gltf_validate.js")

    def issues(path):
        done = subprocess.run([node, str(script), str(VALIDATOR_DIR), str(path)], capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)

    return issues

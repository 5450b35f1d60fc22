"""A seeded mutation fuzzer for request arguments: valid requests of every command, then nested
and optional values replaced by malformed ones (bad arrays, NaN and infinite numbers, huge
integers, wrong types, 10 000-character strings, 1 000-deep nesting, empty lists).

:func:`engine_context` builds an in-process engine (shipped plugins, a workspace with a job
file, a mesh with handles and poses, one finished animation job) whose jobs are accepted but
never run; :func:`requests` yields ``(cmd, args)`` pairs; :func:`answer` in
:mod:`engine.server.requests` turns each into a reply exactly as the engine does.
"""

import copy
import json
import math
import random

import numpy as np

from engine.core.files import Workspace
from engine.pluginhost.registry import Registry
from engine.server.commands import builtin_commands
from engine.server.context import Context, Limits
from engine.server.jobs import Jobs
from engine.server.state import State
from tests.helpers import grid

MESH = "m"
N = 6  # the fuzzed mesh is an N x N grid, so the ids below are valid
LEFT, RIGHT = [0, 6, 12], [5, 11, 17]
_M = np.eye(4).tolist()


class AcceptedJobs(Jobs):
    """Jobs that are checked and accepted but never run (the fuzzer tests requests, not work)."""

    def _start(self, job):
        """Leave the job queued."""


def engine_context(workspace):
    """An in-process engine context on ``workspace`` (a pathlib.Path) with the fuzzed mesh set up.

    ``ctx.finished_job`` is the id of a finished animation job of that mesh.
    """
    commands = builtin_commands()
    publish = lambda topic, payload: None  # noqa: E731
    plugins = Registry(commands, shipped=True, entry_points=False)
    ctx = Context(state=State(), jobs=AcceptedJobs(publish, Limits(max_jobs=1 << 30)), workspace=Workspace(workspace),
                  publish=publish, commands=commands, plugins=plugins)
    plugins.reload()
    (workspace / "job.json").write_text(json.dumps({"rigless_batch": 1, "outputs": ["pc2"], "walk": {"steps": 1},
                                                    "scenes": [{"scene": "builtin:biped"}]}))
    reset(ctx)
    mesh = ctx.state.entry(MESH).mesh
    job = ctx.jobs.submit("animate", None, mesh)
    job.state, job.finished = "done", job.created
    job.result = {"frames": 2, "fps": 10.0, "vertices": np.stack([mesh.vertices] * 2)}
    ctx.finished_job = job.id
    return ctx


def reset(ctx):
    """Put the fuzzed mesh back: an N x N grid, handles ``left``/``right``, poses ``bend``/``lift``."""
    V, F = grid(N)
    ctx.call("mesh.upload", {"mesh": MESH, "vertices": V, "faces": F})
    ctx.call("handle.set", {"mesh": MESH, "handle": "left", "vertices": LEFT})
    ctx.call("handle.set", {"mesh": MESH, "handle": "right", "vertices": RIGHT})
    for pose, step in (("bend", {"rotate": {"axis": [0, 1, 0], "angle": 30}}), ("lift", {"translate": [0, 0, .1]})):
        ctx.call("pose.create", {"mesh": MESH, "pose": pose})
        ctx.call("pose.step", {"mesh": MESH, "pose": pose, "handles": ["right"], **step})


def corpus(finished_job):
    """Valid ``(cmd, args)`` requests of every command, with their nested and optional arguments."""
    V, F = grid(N)
    sphere = {"center": [0, 0, 0], "radius": 0.3}
    camera = {"position": [0.5, 0.5, 3], "target": [0.5, 0.5, 0], "up": [0, 1, 0], "fov": 50,
              "width": 64, "height": 48}
    track = {"handle": "right", "vertex": 5, "path": {"points": [[1, 0, 0], [1, 0, 0.2]], "kind": "polyline",
                                                      "ease": "in-out"}, "start": 0, "end": 0.5}
    m = {"mesh": MESH}
    return [
        ("ping", {}), ("mesh.list", {}), ("plugin.list", {}), ("job.list", {}),
        ("mesh.upload", {"mesh": "scratch", "vertices": V.tolist(), "faces": F.tolist(), "pin_unconstrained": True}),
        ("mesh.load", {"mesh": "scratch", "path": "missing.obj"}),
        ("mesh.get", {**m, "deformed": False, "precision": "f8"}),
        ("mesh.delete", {"mesh": "scratch"}),
        ("handle.set", {**m, "handle": "tmp", "vertices": [20, 21], "weights": [1, 0.5], "center": [0, 0, 0]}),
        ("handle.delete", {**m, "handle": "tmp"}), ("handle.list", m),
        ("handle.select", {**m, "sphere": sphere}),
        ("handle.select", {**m, "box": {"min": [0, 0, -1], "max": [0.5, 0.5, 1]}}),
        ("handle.select", {**m, "component": 3}),
        ("handle.select", {**m, "component": {"seed": 0, "within": {"sphere": sphere}}}),
        ("handle.select", {**m, "vertices": [1, 2, 3]}),
        ("handle.select", {**m, "oriented_box": {"center": [0.5, 0.5, 0], "half_extents": [0.2, 0.2, 0.2],
                                                 "axes": np.eye(3).tolist()}}),
        ("handle.select", {**m, "screen_box": {"camera": camera, "rect": [0, 0, 32, 24], "visible_only": False}}),
        ("handle.select", {**m, "weights": {"values": np.linspace(0, 1, N * N).tolist(), "threshold": 0.5}}),
        ("handle.select", {**m, "weights": {"values": {"3": 1.0, "4": 0.2}}}),
        ("handle.select", {**m, "grow": 2, "of": {"vertices": [0]}}),
        ("handle.select", {**m, "shrink": 1, "of": {"box": {"min": [-1, -1, -1], "max": [2, 2, 2]}}}),
        ("handle.select", {**m, "op": "subtract", "of": [{"sphere": sphere}, {"vertices": [0]}]}),
        ("handle.paint", {**m, "handle": "tmp", "at": 7, "radius": 0.3, "value": 0.5, "falloff": "linear",
                          "mode": "add"}),
        ("handle.paint", {**m, "handle": "tmp", "at": [0.2, 0.2, 0], "radius": 0.3}),
        ("deform", {**m, "transforms": {"right": _M}}),
        ("pose.create", {**m, "pose": "tmp"}), ("pose.list", m),
        ("pose.step", {**m, "pose": "tmp", "handles": ["right"], "rotate": {"axis": [0, 0, 1], "angle": 10,
                                                                            "center": [1, 0, 0]},
                       "translate": [0, 0, 0.1]}),
        ("pose.undo", {**m, "pose": "tmp"}), ("pose.delete", {**m, "pose": "tmp"}),
        ("pose.blend", {**m, "weights": {"bend": 0.5, "lift": 0.2}, "order": ["lift", "bend"]}),
        ("drag", {**m, "constraints": [{"handle": "right", "vertex": 5, "target": [1, 0, 0.2]}],
                  "energy": {"sum": 1e-3, "feet_above_ground": {"height": 0.0}}, "mode": "step",
                  "order": ["bend", "lift"], "bounds": [0, 1], "budget_ms": 50}),
        ("drag", {**m, "constraints": [{"handle": "right", "point": [1, 0, 0], "target": [1, 0, 0.2]}]}),
        ("animate", {**m, "frames": [{"right": _M}], "fps": 12}),
        ("animate", {**m, "weights": [{"bend": 0.5}, {"lift": 1}]}),
        ("animate", {**m, "tracks": [track], "duration": 0.5, "mode": "direct", "fps": 10}),
        ("animate", {**m, "tracks": [track], "mode": "pose", "bounds": [0, 1], "energy": {"last": 1e-3}}),
        ("walk", {**m, "left_foot": "left", "right_foot": "right", "steps": 2, "step_length": 0.1,
                  "slope_deg": 5, "cadence": 2.0, "lift": 0.05, "stance": 0.6, "fps": 10,
                  "direction": [1, 0, 0], "up": [0, 0, 1], "path": {"points": [[0, 0, 0], [1, 0, 0]]},
                  "mode": "direct"}),
        ("walk", {**m, "left_foot": "left", "right_foot": "right", "mode": "pose", "handles": ["left", "right"],
                  "in_place": True, "hold": {"bend": 0.2}, "joints": {"left_knee": [0, 0.5, 0]},
                  "leg_length": 0.5, "crouch": 0.1, "bounds": [-1, 2], "energy": {"sum": 1e-3}}),
        ("rig.humanoid", {**m, "up": [0, 0, 1], "front": [1, 0, 0], "amplitudes": {"knee": 40}, "apply": False}),
        ("stats.distortion", {**m, "job": finished_job}),
        ("motion", {**m, "generator": "hop", "left_foot": "left", "right_foot": "right", "hops": 1, "fps": 10,
                    "up": [0, 0, 1], "direction": [1, 0, 0]}),
        ("plugin.select", {**m, "tool": "below", "up": [0, 1, 0], "margin": 0.1}),
        ("render", {**m, "outputs": {"png": "r/still.png"}, "size": [64, 48], "camera": "side", "up": "z",
                    "fov": 40, "turntable": 3, "color": [0.5, 0.5, 0.5], "background": [1, 1, 1],
                    "targets": [[0, 0, 0]], "paths": [[[0, 0, 0], [1, 1, 1]]], "burn_in": False,
                    "contact_frames": 4, "contact_columns": 2, "frame_timeout": 5}),
        ("render", {**m, "job": finished_job, "weights": {"bend": 1}, "outputs": {"png_sequence": "r/seq"}}),
        ("export", {"job": finished_job, "path": "e/anim.pc2", "start_frame": 2}),
        ("export", {"job": finished_job, "path": "e/anim", "format": "obj"}),
        ("export", {"job": finished_job, "path": "e/anim.glb", "loop": True}),
        ("job.status", {"job": finished_job}), ("job.result", {"job": finished_job, "vertices": False}),
        ("job.cancel", {"job": finished_job}),
        ("scene.save", {"path": "s/scene.json", "meshes": [MESH]}), ("scene.load", {"path": "s/scene.json"}),
        ("batch", {"path": "job.json", "out": "b", "workers": 1}),
    ]


def nasty(rng):
    """One malformed value."""
    pick = rng.randrange(26)
    if pick == 0:
        return float("nan")
    if pick == 1:
        return rng.choice([float("inf"), float("-inf")])
    if pick == 2:
        return rng.choice([2 ** 64 - 1, -(2 ** 63), 10 ** 18, 1e20, 1e308, -1e308, 10 ** 9])
    if pick == 3:
        return rng.choice([0, -1, 1, 2, 0.5, -0.0, 3.7])
    if pick == 4:
        return rng.choice([True, False, None])
    if pick == 5:
        return "x" * rng.choice([0, 1, 10_000])
    if pick == 6:
        return rng.choice(["x", "../../etc", "/tmp", "a\x00b", "union", "pose", "direct", "left", "bend"])
    if pick == 7:
        return b"\x00\xff" * rng.randrange(4)
    if pick == 8:
        return []
    if pick == 9:
        return [[]]
    if pick == 10:
        return [[1, 2], [3]]
    if pick == 11:
        return [float("nan"), float("nan")]
    if pick == 12:
        return [float("inf"), 32]
    if pick == 13:
        return {}
    if pick == 14:
        return {"dtype": rng.choice(["<f8", "<f4", "<i4", "<u4", "<f2", ">f8", 5]),
                "shape": rng.choice([[3], [1, 3], [2, 2], [-1], [1 << 40], [1.5], "3", [3, 3, 3]]),
                "data": rng.choice([b"", b"\x00" * 24, b"\x00" * 12, "text"])}
    if pick == 15:
        return {"dtype": "<f8", "shape": [3], "data": np.array([np.nan, 1, 2]).tobytes()}
    if pick == 16:
        return deep(rng.choice([50, 1000]))
    if pick == 17:
        return [rng.random() for _ in range(rng.choice([2, 3, 4, 9, 16]))]
    if pick == 18:
        return np.full((rng.choice([1, 3, 4]), rng.choice([1, 3, 4])), rng.choice([0.0, 1.0, np.nan])).tolist()
    if pick == 19:
        return [1, "a", None]
    if pick == 20:
        return [[0, 0, 0] for _ in range(rng.choice([0, 1, 2, 1000]))]
    if pick == 21:
        return {"x": 1, 3: "y"}
    if pick == 23:
        return rng.choice([1e-300, 5e-324, 1e16, 1e308, -5e-324])
    if pick == 24:
        shape = rng.choice([[2 ** 62, 4, 0], [0, 2 ** 40], [2 ** 63 - 1, 0]])  # no elements, overflowing sides
        return {"dtype": rng.choice(["<f8", "<i4"]), "shape": shape, "data": b""}
    if pick == 22:
        return rng.choice([{"sphere": {"center": [0, 0, 0], "radius": 1}}, {"op": "union", "of": []},
                           {"grow": 10 ** 9, "of": {"vertices": [0]}}, {"shrink": 2 ** 64 - 1, "of": {"vertices": [0]}}])
    return rng.randrange(-5, 40)


def deep(depth):
    value = 1
    for _ in range(depth):
        value = [value] if depth % 2 else {"a": value}
    return value


def mutate(args, rng, count):
    """A copy of ``args`` with ``count`` values replaced, removed or added at random depths."""
    out = copy.deepcopy(args)
    for _ in range(count):
        containers = list(_containers(out))
        parent = rng.choice(containers)
        action = rng.randrange(6)
        if isinstance(parent, dict):
            keys = list(parent)
            if action == 0 or not keys:
                parent[rng.choice(keys + ["precision", "of", "up", "size", "job", "x"]) if keys else "x"] = nasty(rng)
            elif action == 1 and keys:
                del parent[rng.choice(keys)]
            else:
                parent[rng.choice(keys)] = nasty(rng)
        elif parent:
            i = rng.randrange(len(parent))
            if action == 1:
                del parent[i]
            elif action == 2:
                parent.append(nasty(rng))
            else:
                parent[i] = nasty(rng)
    return out


def _containers(value, depth=0):
    if depth > 20:
        return
    if isinstance(value, (dict, list)):
        yield value
        for child in (value.values() if isinstance(value, dict) else value):
            yield from _containers(child, depth + 1)


def requests(seed, count, finished_job):
    """``count`` fuzzed ``(cmd, args)`` pairs from ``seed``; one in twenty is left valid."""
    rng = random.Random(seed)
    base = corpus(finished_job)
    for _ in range(count):
        cmd, args = rng.choice(base)
        yield cmd, args if rng.random() < 0.05 else mutate(args, rng, 1 + int(-math.log(1 - rng.random())))

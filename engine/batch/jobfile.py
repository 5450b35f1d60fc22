"""Batch job files: scenes x walk-parameter grids x outputs, read, checked and planned into tasks.

The format is documented in ``docs/batch.md``. :func:`load_job` reads and checks a job file;
:func:`plan` expands it into one :class:`Task` per scene and variation, each with a
deterministic output directory ``OUT/<scene>/<variation key>/``.
"""

import hashlib
import itertools
import json
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from engine.core import checks
from engine.core.motion.animation import OFFLINE_REFINE
from engine.core.export import START_FRAME
from engine.core.files import Workspace
from engine.core.motion.gait import walk
from engine.errors import BatchError

FORMAT = 1
BIPED = "builtin:biped"
#: Output formats: an extension of :func:`engine.core.export.export`, or ``mp4`` (rendered).
OUTPUTS = ("usda", "usdc", "pc2", "glb", "gltf", "obj", "ply", "mp4")
#: The formats written as one file per frame, into a folder ``walk.<format>/``.
SEQUENCES = ("obj", "ply")
#: Written last into a task's directory; its presence (with the outputs) marks the task done.
RESULT = "result.json"
_JOB_KEYS = {"rigless_batch", "out", "outputs", "start_frame", "walk", "variations", "scenes", "render"}
_SCENE_KEYS = {"name", "scene", "mesh", "left_foot", "right_foot", "handles", "walk"}
#: What the built-in character uses when the scene entry does not say.
_BIPED_DEFAULTS = {"left_foot": "left_foot", "right_foot": "right_foot",
                   "handles": ["left_foot", "right_foot", "pelvis"], "walk": {"root": "pelvis"}}


@dataclass
class Job:
    """A checked job file: scene entries, variation grids, fixed walk arguments, outputs."""

    path: Path
    workspace: Path
    out: Path
    scenes: list
    grids: list
    walk: dict
    outputs: list
    render: dict
    start_frame: int = START_FRAME


@dataclass(frozen=True)
class Task:
    """One scene walked with one variation, written to ``directory``.

    ``scene`` is the resolved scene entry (absolute paths), ``walk`` the full keyword
    arguments of :func:`engine.core.motion.gait.walk` beyond the deformer and feet; ``anchor`` is the
    folder every write of the task goes through (see :func:`output_root`).
    """

    scene: dict
    variation: dict
    key: str
    walk: dict
    outputs: tuple
    render: dict
    directory: str
    run: str = ""
    start_frame: int = START_FRAME
    anchor: str = "/"

    @property
    def label(self):
        return f"{self.scene['name']}/{self.key}"

    @property
    def fingerprint(self):
        """Digest of what the task computes: a finished task whose fingerprint differs is redone."""
        what = {"scene": self.scene, "walk": self.walk, "render": self.render if "mp4" in self.outputs else None,
                "start_frame": self.start_frame}
        return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def load_job(path, workspace=None):
    """Read and check the job file ``path`` (``.toml`` or ``.json``).

    Parameters
    ----------
    path : str or os.PathLike
    workspace : str, os.PathLike or engine.server.security.Workspace, optional
        Every path in the job (scene files, ``out``) is relative to the job file and must stay
        inside this root; default the job file's directory.

    Raises
    ------
    BatchError
        ``batch_invalid`` (or ``batch_not_found``), naming the offending entry.
    """
    path = Path(path).resolve()
    if not isinstance(workspace, Workspace):
        workspace = Workspace(path.parent if workspace is None else workspace)
    path = workspace.resolve(path)
    spec = _read(path)
    unknown = sorted(set(spec) - _JOB_KEYS)
    if unknown:
        raise BatchError(f"job file keys {unknown} are unknown; known keys are {sorted(_JOB_KEYS)}")
    outputs = spec.get("outputs", ["usda"])
    if not isinstance(outputs, list) or not outputs or not set(outputs) <= set(OUTPUTS):
        raise BatchError(f"'outputs' must be a non-empty list of {list(OUTPUTS)}, got {outputs!r}")
    walk = _walk_args(spec.get("walk", {}), "walk")
    grids = spec.get("variations", {})
    grids = [grids] if isinstance(grids, dict) else grids
    if not isinstance(grids, list) or not all(isinstance(g, dict) for g in grids):
        raise BatchError("'variations' must be a table of parameter lists, or a list of such tables")
    for grid in grids:
        _walk_args(grid, "variations")
        if not all(isinstance(v, list) and v for v in grid.values()):
            raise BatchError("every parameter in 'variations' needs a non-empty list of values")
    scenes = spec.get("scenes")
    if not isinstance(scenes, list) or not scenes:
        raise BatchError("a job needs at least one [[scenes]] entry")
    scenes = [_scene_entry(s, k, path.parent, workspace) for k, s in enumerate(scenes)]
    names = [s["name"] for s in scenes]
    if len(set(names)) != len(names):
        raise BatchError(f"scene names must be unique (give each entry a 'name'), got {names}")
    render = spec.get("render", {})
    if not isinstance(render, dict):
        raise BatchError("'render' must be a table of renderer options")
    start_frame = checks.scalar(spec.get("start_frame", START_FRAME), "'start_frame'", BatchError, integer=True)
    return Job(path=path, workspace=workspace.root, out=workspace.resolve(path.parent / spec.get("out", "batch-out")),
               scenes=scenes, grids=grids, walk=walk, outputs=list(dict.fromkeys(outputs)), render=render,
               start_frame=start_frame)


def plan(job, out=None, run=""):
    """The tasks of ``job``: every scene x every variation of every grid (duplicates once).

    ``out`` overrides the job's output directory; ``run`` tags the tasks of one run (workers
    cache a scene's deformer per run).
    """
    root, anchor = output_root(job, out)
    tasks = []
    for scene in job.scenes:
        seen = set()
        for variation in _variations(job.grids):
            key = variation_key(variation)
            if key in seen:
                continue
            seen.add(key)
            walk = {"refine": OFFLINE_REFINE, **job.walk, **scene["walk"], **variation}
            tasks.append(Task(scene=scene, variation=variation, key=key, walk=walk, outputs=tuple(job.outputs),
                              render=job.render, directory=str(root / _safe(scene["name"]) / key), run=run,
                              start_frame=job.start_frame, anchor=str(anchor)))
    return tasks


def output_root(job, out=None):
    """``(output folder, anchor)`` of ``job``: ``out`` (default the job's ``out``) and the folder
    writes are checked from, the job's workspace when the output is inside it, else the output
    folder itself (``rigless batch --out`` elsewhere); see :class:`engine.core.files.Workspace`.
    ``out`` is taken as written (made absolute, links not followed): a folder swapped for a link
    after the job was accepted is then refused when written, not followed."""
    root = Path(os.path.abspath(out)) if out is not None else job.out
    return root, job.workspace if job.workspace in (root, *root.parents) else root


def variation_key(variation):
    """Directory name of a variation: ``cadence-2.0__slope_deg-10.0``, parameters sorted by name."""
    if not variation:
        return "default"
    return "__".join(f"{_safe(k)}-{_value_text(v)}" for k, v in sorted(variation.items()))


def _read(path):
    if not path.is_file():
        raise BatchError(f"no job file at '{path}'", code="batch_not_found")
    try:
        spec = tomllib.loads(path.read_text()) if path.suffix.lower() == ".toml" else json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise BatchError(f"cannot parse job file '{path.name}': {exc}") from exc
    if not isinstance(spec, dict) or spec.get("rigless_batch") != FORMAT:
        raise BatchError(f"'{path.name}' is not a rigless job file (needs rigless_batch = {FORMAT})")
    return spec


def _walk_args(args, where):
    if not isinstance(args, dict):
        raise BatchError(f"'{where}' must be a table of walk arguments, got {args!r}")
    return checks.options(args, walk, exclude={"deformer", "left_foot", "right_foot", "ground", "library",
                                               "progress", "cancel"}, what=f"'{where}': walk", error=BatchError)


def _scene_entry(spec, k, job_dir, workspace):
    if not isinstance(spec, dict) or not isinstance(spec.get("scene"), str):
        raise BatchError(f"scene entry {k} needs 'scene': a scene file or '{BIPED}'")
    unknown = sorted(set(spec) - _SCENE_KEYS)
    if unknown:
        raise BatchError(f"scene entry {k}: keys {unknown} are unknown; known keys are {sorted(_SCENE_KEYS)}")
    if spec["scene"] == BIPED:
        entry = {**_BIPED_DEFAULTS, "name": "biped", **spec}
    elif spec["scene"].startswith("builtin:"):
        raise BatchError(f"scene entry {k}: the only built-in scene is '{BIPED}', not '{spec['scene']}'")
    else:
        file = workspace.resolve(job_dir / spec["scene"])
        entry = {"name": file.stem, **spec, "scene": str(file), "workspace": str(workspace.root)}
    for foot in ("left_foot", "right_foot"):
        if not isinstance(entry.get(foot), str):
            raise BatchError(f"scene entry {k} ('{entry['name']}') needs '{foot}', a handle name")
    entry["walk"] = _walk_args(entry.get("walk", {}), f"scenes[{k}].walk")
    return entry


def _variations(grids):
    """Every parameter combination of every grid, as dicts; one empty variation if none."""
    out = []
    for grid in grids or [{}]:
        names = sorted(grid)
        out += [dict(zip(names, values)) for values in itertools.product(*(grid[n] for n in names))]
    return out


def _value_text(value):
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (int, float)):
        return repr(float(value))  # shortest round-trip text: equal values give equal keys
    if isinstance(value, list):
        return ",".join(_value_text(v) for v in value)
    return _safe(str(value))


def _safe(text):
    return re.sub(r"[^A-Za-z0-9._,+-]", "_", text)

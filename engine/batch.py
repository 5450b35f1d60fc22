"""Batch jobs: scenes x walk-parameter grids x outputs, run as tasks on a Dask cluster.

The job file format is documented in ``docs/batch.md``. :func:`load_job` reads and checks a
job file; :func:`plan` expands it into one :class:`Task` per scene and variation, each with a
deterministic output directory ``OUT/<scene>/<variation key>/``; :func:`run_batch` skips
the tasks a previous run finished (resume), submits the others to Dask ``distributed`` (a
``LocalCluster`` unless given a scheduler address) with one retry, collects one record per
task and writes ``report.json`` and ``report.csv``. :func:`run_task` is what a worker runs:
it loads the scene into an in-process engine state, walks, exports and renders.

Dask is imported only when a batch runs, so the engine starts without it.
"""

import csv
import hashlib
import inspect
import itertools
import json
import logging
import os
import re
import socket
import time
import tomllib
import traceback
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from engine.errors import RiglessError
from engine.security import Workspace

FORMAT = 1
BIPED = "builtin:biped"
#: Output formats: an extension of :func:`engine.export.export`, or ``mp4`` (rendered).
OUTPUTS = ("usda", "usdc", "pc2", "glb", "mp4")
#: Written last into a task's directory; its presence (with the outputs) marks the task done.
RESULT = "result.json"
_JOB_KEYS = {"rigless_batch", "out", "outputs", "walk", "variations", "scenes", "render"}
_SCENE_KEYS = {"name", "scene", "mesh", "left_foot", "right_foot", "handles", "walk"}
#: What the built-in character uses when the scene entry does not say.
_BIPED_DEFAULTS = {"left_foot": "left_foot", "right_foot": "right_foot",
                   "handles": ["left_foot", "right_foot", "pelvis"], "walk": {"root": "pelvis"}}


class BatchError(RiglessError):
    """A job file that cannot be used (``batch_invalid``), or a batch that was cancelled."""

    code = "batch_invalid"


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


@dataclass(frozen=True)
class Task:
    """One scene walked with one variation, written to ``directory``.

    ``scene`` is the resolved scene entry (absolute paths), ``walk`` the full keyword
    arguments of :func:`engine.animation.walk` beyond the deformer and feet.
    """

    scene: dict
    variation: dict
    key: str
    walk: dict
    outputs: tuple
    render: dict
    directory: str
    run: str = ""

    @property
    def label(self):
        return f"{self.scene['name']}/{self.key}"

    @property
    def fingerprint(self):
        """Digest of what the task computes: a finished task whose fingerprint differs is redone."""
        what = {"scene": self.scene, "walk": self.walk, "render": self.render if "mp4" in self.outputs else None}
        return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class Report:
    """The records of a batch, in task order, and where the report files went."""

    records: list
    json: Path
    csv: Path
    seconds: float
    counts: dict = field(default_factory=dict)

    @property
    def failed(self):
        return self.counts.get("failed", 0)

    def to_dict(self):
        return {"tasks": len(self.records), **self.counts, "seconds": self.seconds,
                "report": str(self.json), "csv": str(self.csv), "records": self.records}


# -- job files ----------------------------------------------------------------------------

def load_job(path, workspace=None):
    """Read and check the job file ``path`` (``.toml`` or ``.json``).

    Parameters
    ----------
    path : str or os.PathLike
    workspace : str, os.PathLike or engine.security.Workspace, optional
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
    return Job(path=path, workspace=workspace.root, out=workspace.resolve(path.parent / spec.get("out", "batch-out")),
               scenes=scenes, grids=grids, walk=walk, outputs=list(dict.fromkeys(outputs)), render=render)


def plan(job, out=None, run=""):
    """The tasks of ``job``: every scene x every variation of every grid (duplicates once).

    ``out`` overrides the job's output directory; ``run`` tags the tasks of one run (workers
    cache a scene's deformer per run).
    """
    root = Path(out).resolve() if out is not None else job.out
    tasks = []
    for scene in job.scenes:
        seen = set()
        for variation in _variations(job.grids):
            key = variation_key(variation)
            if key in seen:
                continue
            seen.add(key)
            walk = {**job.walk, **scene["walk"], **variation}
            tasks.append(Task(scene=scene, variation=variation, key=key, walk=walk, outputs=tuple(job.outputs),
                              render=job.render, directory=str(root / _safe(scene["name"]) / key), run=run))
    return tasks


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
    from engine.animation import walk

    accepted = set(inspect.signature(walk).parameters) - {"deformer", "left_foot", "right_foot", "ground",
                                                         "library", "progress", "cancel"}
    if not isinstance(args, dict) or set(args) - accepted:
        bad = sorted(set(args) - accepted) if isinstance(args, dict) else args
        raise BatchError(f"'{where}': walk does not take {bad}; it takes {sorted(accepted)}")
    return dict(args)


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


# -- one task (runs on a worker) ------------------------------------------------------------

def run_task(task):
    """Load ``task``'s scene, walk it, write its outputs; returns the task's record.

    Outputs are written under temporary names and renamed into place, and ``result.json`` is
    written last, so an interrupted task is never mistaken for a finished one.

    Raises
    ------
    RiglessError
        Any coded error of the scene, walk, export or render (the caller records it).
    """
    from engine.animation import walk
    from engine.export import export

    start = time.perf_counter()
    faces, deformer, library = _walker(task.run, json.dumps(task.scene, sort_keys=True))
    loaded = time.perf_counter()
    options = dict(task.walk)
    if options.get("mode") == "pose":
        options["library"] = library()
    anim = walk(deformer, task.scene["left_foot"], task.scene["right_foot"], **options)
    walked = time.perf_counter()
    directory = Path(task.directory)
    directory.mkdir(parents=True, exist_ok=True)
    seconds = {"load": loaded - start, "walk": walked - loaded, "export": 0.0, "render": 0.0}
    outputs = []
    for fmt in task.outputs:
        clock = time.perf_counter()
        target = directory / f"walk.{fmt}"
        partial = directory / f"walk.partial.{fmt}"
        try:
            if fmt == "mp4":
                render_video(partial, faces, anim.vertices, anim.fps, task.render, task.label)
                seconds["render"] += time.perf_counter() - clock
            else:
                export(partial, faces, anim.vertices, anim.fps)
                seconds["export"] += time.perf_counter() - clock
            os.replace(partial, target)
        finally:
            partial.unlink(missing_ok=True)
        outputs.append(str(target))
    seconds["total"] = time.perf_counter() - start
    record = {**_base_record(task), "status": "done", "outputs": outputs, "frames": int(anim.frames),
              "fps": float(anim.fps), "max_foot_slide": float(anim.max_foot_slide),
              "max_foot_error": float(anim.max_foot_error), "seconds": seconds,
              "worker": f"{socket.gethostname()}:{os.getpid()}", "error": None}
    _write_json(directory / RESULT, record)
    return record


def render_video(path, faces, frames_vertices, fps, options, name=None):
    """Render ``frames_vertices (N,n,3)`` (metres) with ``faces (m,3)`` to the MP4 ``path``.

    ``options`` are :mod:`engine.render` spec keys (``size``, ``camera``, ...); the camera
    follows the walk and ``name`` is burnt in unless ``options`` say otherwise.

    Raises
    ------
    RiglessError
        ``render_unavailable`` when this build has no :mod:`engine.render`, or the
        renderer's own ``render_*`` codes.
    """
    try:
        from engine import render
    except ImportError as exc:
        raise RiglessError(f"mp4 outputs need engine.render, which is not available in this build ({exc})",
                           code="render_unavailable") from exc
    spec = {"follow": True, "scene_name": name, "fps": fps, **options,
            "faces": faces, "vertices": frames_vertices, "outputs": {"mp4": str(path)}}
    return render.render_job({k: v for k, v in spec.items() if v is not None})


@lru_cache(maxsize=4)
def _walker(run, scene_json):
    """``(faces (m,3), Deformer, library())`` of a scene entry, built once per worker and run."""
    from engine.deformer import Deformer
    from engine.state import State

    scene = json.loads(scene_json)
    state = State()
    name = _load_scene(state, scene)
    entry = state.entry(name)
    if scene.get("handles"):
        missing = sorted(set(scene["handles"]) - set(entry.handles))
        if missing:
            raise RiglessError(f"scene '{scene['name']}': mesh '{name}' has no handles {missing}; "
                               f"it has {sorted(entry.handles)}", code="unknown_handle")
        deformer = Deformer(entry.mesh, [entry.handles[h] for h in scene["handles"]],
                            pin_unconstrained=entry.pin_unconstrained)
    else:
        deformer = entry.deformer()
    return entry.mesh.faces, deformer, entry.library


def _load_scene(state, scene):
    """Fill ``state`` from a scene entry; returns the name of the mesh to walk."""
    if scene["scene"] == BIPED:
        return _load_biped(state)
    from engine import scene as scenes
    from engine.commands.mesh import select

    names = scenes.load(state, scene["scene"], Workspace(scene["workspace"]), select)
    if not names:
        raise scenes.SceneError(f"scene '{scene['scene']}' has no meshes")
    name = scene.get("mesh", names[0])
    if name not in names:
        raise RiglessError(f"scene '{scene['scene']}' has no mesh '{name}'; it has {names}", code="unknown_mesh")
    return name


def _load_biped(state):
    from engine.characters import biped
    from engine.poses import PoseLibrary
    from engine.state import mesh_op

    c = biped()
    state.commit(mesh_op("biped", c.mesh))
    for h in c.handles:
        state.commit({"op": "handle.put", "mesh": "biped", "handle": h.to_dict()})
    library = PoseLibrary.from_steps(c.poses, state.entry("biped").centers)
    state.commit({"op": "poses.put", "mesh": "biped", "library": library.to_dict()})
    return "biped"


# -- running a batch ------------------------------------------------------------------------

def run_batch(job, out=None, scheduler=None, workers=None, client=None, progress=None, cancelled=None):
    """Run every unfinished task of ``job`` on Dask and write the reports.

    Parameters
    ----------
    job : Job
    out : str or os.PathLike, optional
        Output directory instead of the job's ``out``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); default a ``LocalCluster``.
    workers : int, optional
        ``LocalCluster`` worker processes; default the machine's cores.
    client : distributed.Client, optional
        Use this client instead of connecting (``scheduler`` and ``workers`` are then unused).
    progress : callable(done, total, record), optional
        Called once per finished (or skipped) task.
    cancelled : callable() -> bool, optional
        Polled while waiting; when true, pending tasks are cancelled and ``cancelled`` raised.

    Returns
    -------
    Report
    """
    start = time.perf_counter()
    tasks = plan(job, out, run=f"{os.getpid()}-{time.time_ns()}")
    records = [_finished(t) for t in tasks]
    pending = [i for i, r in enumerate(records) if r is None]
    done = 0
    for record in filter(None, records):
        done += 1
        if progress is not None:
            progress(done, len(tasks), record)
    if pending:
        with nullcontext(client) if client is not None else cluster(scheduler, workers) as dask:
            for i, record in _submit(dask, [tasks[i] for i in pending], pending, cancelled):
                records[i] = record
                done += 1
                if progress is not None:
                    progress(done, len(tasks), record)
    root = Path(out).resolve() if out is not None else job.out
    return write_report(records, root, time.perf_counter() - start)


def _finished(task):
    """The earlier record of the same task with all its outputs, marked ``skipped``; else ``None``."""
    directory = Path(task.directory)
    try:
        record = json.loads((directory / RESULT).read_text())
    except (OSError, ValueError):
        return None
    if (record.get("status") != "done" or record.get("fingerprint") != task.fingerprint
            or not all((directory / f"walk.{f}").is_file() for f in task.outputs)):
        return None
    return {**record, **_base_record(task), "status": "skipped"}


def _submit(dask, tasks, indices, cancelled):
    """Yield ``(index, record)`` as the tasks finish on the cluster, in completion order."""
    from distributed import as_completed

    futures = {dask.submit(run_task, t, retries=1, pure=False): (i, t) for i, t in zip(indices, tasks)}
    finished = as_completed(futures)
    try:
        while not finished.is_empty():
            if cancelled is not None and cancelled():
                raise BatchError(f"batch cancelled with {finished.count()} task(s) unfinished", code="cancelled")
            ready = finished.next_batch(block=False)
            if not ready:
                time.sleep(0.05)
            for future in ready:
                i, task = futures[future]
                if future.status == "finished":
                    yield i, future.result()
                else:
                    yield i, _failed(task, future.exception(), future.traceback())
    finally:
        dask.cancel(list(futures))


@contextmanager
def cluster(scheduler=None, workers=None):
    """A ``distributed.Client`` on the scheduler at ``scheduler``, or on a new ``LocalCluster``.

    The local cluster has ``workers`` processes (default: the machine's cores) of one thread
    each: the solvers release the GIL only partly, so processes give the parallelism.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise RiglessError(f"batch jobs need dask[distributed] ({exc})", code="not_available") from exc
    if scheduler:
        with Client(scheduler) as dask:
            yield dask
        return
    # workers' own error logs are silenced: every failure is in the report, with its traceback
    with LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.CRITICAL) as local, Client(local) as dask:
        yield dask


def _failed(task, exc, tb=None):
    """The record of a task that raised ``exc`` (twice: it was retried); bugs keep their traceback."""
    if isinstance(exc, RiglessError):
        error = exc.to_dict()
    else:
        error = {"code": "internal_error", "message": f"{type(exc).__name__}: {exc}",
                 "traceback": "".join(traceback.format_tb(tb)) if tb is not None else None}
    return {**_base_record(task), "status": "failed", "outputs": [], "error": error}


def _base_record(task):
    return {"scene": task.scene["name"], "key": task.key, "variation": task.variation,
            "directory": task.directory, "fingerprint": task.fingerprint}


# -- reports --------------------------------------------------------------------------------

def write_report(records, out, seconds):
    """Write ``out/report.json`` and ``out/report.csv``; returns the :class:`Report`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    counts = {s: sum(r["status"] == s for r in records) for s in ("done", "failed", "skipped")}
    report = Report(records, out / "report.json", out / "report.csv", seconds, counts)
    _write_json(report.json, {"rigless_batch_report": FORMAT, **report.to_dict()})
    params = sorted({k for r in records for k in r["variation"]})
    columns = ["scene", "key", "status", "frames", "fps", "max_foot_slide", "max_foot_error", "seconds",
               "outputs", "error_code", "error_message"] + params
    with open(report.csv, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for r in records:
            error = r.get("error") or {}
            writer.writerow([r["scene"], r["key"], r["status"], r.get("frames", ""), r.get("fps", ""),
                             r.get("max_foot_slide", ""), r.get("max_foot_error", ""),
                             r.get("seconds", {}).get("total", ""), ";".join(r["outputs"]),
                             error.get("code", ""), error.get("message", "")]
                            + [_csv_value(r["variation"].get(p, "")) for p in params])
    return report


def summary(report):
    """A plain-text table of a :class:`Report`: one row per task and a totals line."""
    rows = [("scene", "variation", "status", "frames", "slide mm", "seconds", "error")]
    for r in report.records:
        error = r.get("error") or {}
        rows.append((r["scene"], r["key"], r["status"], str(r.get("frames", "")),
                     f"{r['max_foot_slide'] * 1e3:.3f}" if "max_foot_slide" in r else "",
                     f"{r['seconds']['total']:.2f}" if "seconds" in r else "",
                     f"{error['code']}: {_clip(error['message'], 90)}" if error else ""))
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]) - 1)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[-1] for row in rows]
    c = report.counts
    lines.append(f"{len(report.records)} tasks: {c['done']} done, {c['skipped']} skipped (already done), "
                 f"{c['failed']} failed, in {report.seconds:.1f} s")
    return "\n".join(line.rstrip() for line in lines)


def _clip(text, width):
    return text if len(text) <= width else text[:width - 3] + "..."


def _csv_value(value):
    return json.dumps(value) if isinstance(value, list) else value


def _write_json(path, data):
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)

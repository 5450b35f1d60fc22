"""Batch jobs on Dask: a grid of walks on a 2-worker LocalCluster, failures, resume, CLI, command."""

import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from engine import batch
from engine.batch.jobfile import RESULT, variation_key
from engine.core.rigging.characters import biped
from engine.core.files import Workspace
from engine.core.poses.library import PoseLibrary
from engine.core.export.scenefile import SceneMesh, write_scene
from engine.errors import RiglessError
from tests.helpers import REPO as _REPO, local_context

REPO = str(_REPO)
#: Few steps at a low frame rate and the paper's single solve a frame keep every task well
#: under a second once a worker is warm (the refined default is the start-frame test's).
SMALL = {"steps": 2, "fps": 8, "refine": 0}


@pytest.fixture(scope="module")
def dask():
    with batch.cluster(workers=2) as client:
        yield client


def write_job(directory, variations, outputs=("usda", "pc2"), scenes=None, name="job.json", walk=SMALL, **extra):
    job = {"rigless_batch": 1, "out": "out", "outputs": list(outputs), "walk": walk,
           "variations": variations, "scenes": scenes or [{"scene": "builtin:biped"}], **extra}
    path = directory / name
    path.write_text(json.dumps(job))
    return path


def read_pc2(path):
    raw = path.read_bytes()
    assert raw[:12] == b"POINTCACHE2\0"
    points, samples = np.frombuffer(raw[16:20], "<i4")[0], np.frombuffer(raw[28:32], "<i4")[0]
    return np.frombuffer(raw[32:], "<f4").reshape(samples, points, 3)


def read_usd(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    (mesh,) = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    codes = range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    return np.array([np.asarray(mesh.GetPointsAttr().Get(t)) for t in codes])


GRID = {"step_length": [0.3, 0.4], "slope_deg": [0, 10], "cadence": [1.6, 2.2]}


def test_eight_variations_on_two_workers_complete_with_readable_outputs(tmp_path, dask):
    report = batch.run_batch(batch.load_job(write_job(tmp_path, GRID)), client=dask)

    assert report.counts == {"done": 8, "failed": 0, "skipped": 0}
    walks = set()
    for r in report.records:
        usd, pc2 = (tmp_path / "out" / "biped" / r["key"] / f"walk.{ext}" for ext in ("usda", "pc2"))
        assert r["outputs"] == [str(usd), str(pc2)]
        points, cache = read_usd(usd), read_pc2(pc2)
        assert points.shape == cache.shape and len(points) == r["frames"] > 1
        np.testing.assert_array_equal(points, cache)
        assert r["max_foot_slide"] < 1e-3
        assert r["quality"] == {"refine": 0, "volume": False}
        middle = points[len(points) // 2].mean(axis=0)
        walks.add((len(points), *np.round(middle, 4), *np.round(points[-1].mean(axis=0), 4)))
    assert len(walks) == 8, "every variation walks differently"
    rows = (tmp_path / "out" / "report.csv").read_text().splitlines()
    assert rows[0].startswith("scene,key,status") and len(rows) == 9
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert saved["done"] == 8 and len(saved["records"]) == 8


def test_output_directories_are_named_by_sorted_parameters(tmp_path):
    job = batch.load_job(write_job(tmp_path, {"step_length": [0.3], "cadence": [2]}))
    (task,) = batch.plan(job)
    assert task.directory == str(tmp_path / "out" / "biped" / "cadence-2.0__step_length-0.3")
    assert variation_key({"cadence": 2.0, "step_length": 0.3}) == task.key
    assert variation_key({}) == "default"


def test_a_failing_variation_is_reported_and_the_others_complete(tmp_path, dask):
    grids = [{"slope_deg": [0, 5]}, {"slope_deg": [75]}]  # 75 degrees is past the walk's limit
    report = batch.run_batch(batch.load_job(write_job(tmp_path, grids)), client=dask)

    assert report.counts == {"done": 2, "failed": 1, "skipped": 0}
    (bad,) = [r for r in report.records if r["status"] == "failed"]
    assert bad["variation"] == {"slope_deg": 75}
    assert bad["error"]["code"] == "walk_bad_slope" and "60 degrees" in bad["error"]["message"]
    assert not os.path.exists(os.path.join(bad["directory"], RESULT))
    assert "walk_bad_slope" in batch.summary(report)


def test_job_files_choose_sequence_outputs_and_the_start_frame(tmp_path, dask):
    path = write_job(tmp_path, {}, outputs=["obj", "pc2"], start_frame=1001, walk={"steps": 2, "fps": 8})
    (r,) = batch.run_batch(batch.load_job(path), client=dask).records
    assert r["status"] == "done", r.get("error")
    assert r["quality"] == {"refine": 2, "volume": False}, "batches refine like engine jobs by default"
    frames = sorted(os.listdir(os.path.join(r["directory"], "walk.obj")))
    assert frames[0] == "walk_1001.obj" and len(frames) == r["frames"]
    raw = open(os.path.join(r["directory"], "walk.pc2"), "rb").read()
    assert np.frombuffer(raw[20:24], "<f4")[0] == 1001.0
    again = batch.run_batch(batch.load_job(path), client=dask).records[0]
    assert again["status"] == "skipped"  # the sequence folder counts as the output


def test_coded_task_errors_are_records_so_dask_never_retries_them(tmp_path, monkeypatch):
    from engine.batch import runner

    (task,) = batch.plan(batch.load_job(write_job(tmp_path, {"slope_deg": [75]})))
    record = runner.attempt(task)  # no exception reaches Dask, so retries=1 does not run it again
    assert record["status"] == "failed" and record["error"]["code"] == "walk_bad_slope"

    def bug(task):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(runner, "run_task", bug)
    with pytest.raises(ZeroDivisionError):  # a bug (or a lost worker) is still Dask's to retry
        runner.attempt(task)


def test_resume_skips_finished_tasks_and_redoes_only_missing_work(tmp_path, dask):
    path = write_job(tmp_path, {"step_length": [0.3, 0.35, 0.4]})
    first = batch.run_batch(batch.load_job(path), client=dask)
    assert first.counts["done"] == 3
    stamps = {o: os.stat(o).st_mtime_ns for r in first.records for o in r["outputs"]}

    # nothing left to do: no cluster is contacted (this address has no scheduler)
    again = batch.run_batch(batch.load_job(path), scheduler="tcp://127.0.0.1:9")
    assert again.counts == {"done": 0, "failed": 0, "skipped": 3}
    assert {o: os.stat(o).st_mtime_ns for r in again.records for o in r["outputs"]} == stamps
    assert [r["frames"] for r in again.records] == [r["frames"] for r in first.records]

    os.remove(first.records[1]["outputs"][1])  # a lost output makes its task unfinished
    third = batch.run_batch(batch.load_job(path), client=dask)
    assert [r["status"] for r in third.records] == ["skipped", "done", "skipped"]

    spec = json.loads(path.read_text())
    spec["walk"]["steps"] = 3  # same directories, different walks: nothing is stale
    path.write_text(json.dumps(spec))
    fourth = batch.run_batch(batch.load_job(path), client=dask)
    assert fourth.counts["done"] == 3
    assert all(r["frames"] > f["frames"] for r, f in zip(fourth.records, first.records))


def test_a_scene_file_walks_like_the_builtin_character(tmp_path, dask):
    c = biped()
    poses = PoseLibrary.from_steps(c.poses, {h.name: h.center_in(c.mesh.vertices) for h in c.handles})
    write_scene("man.json", [SceneMesh("biped", c.mesh, handles=c.handles, poses=poses.to_dict())],
                Workspace(tmp_path))
    scenes = [{"scene": "builtin:biped"},
              {"scene": "man.json", "left_foot": "left_foot", "right_foot": "right_foot",
               "handles": ["left_foot", "right_foot", "pelvis"], "walk": {"root": "pelvis"}}]
    report = batch.run_batch(batch.load_job(write_job(tmp_path, {}, outputs=["pc2"], scenes=scenes)),
                             client=dask)

    assert [(r["scene"], r["key"], r["status"]) for r in report.records] == [
        ("biped", "default", "done"), ("man", "default", "done")]
    builtin, from_file = (read_pc2(tmp_path / "out" / s / "default" / "walk.pc2") for s in ("biped", "man"))
    np.testing.assert_allclose(from_file, builtin, atol=1e-5)


def test_mp4_outputs_are_review_videos_of_every_frame(tmp_path, dask):
    path = write_job(tmp_path, {}, outputs=["mp4"], render={"size": [160, 120]})
    (r,) = batch.run_batch(batch.load_job(path), client=dask).records
    import imageio.v2 as imageio

    assert r["status"] == "done", r.get("error")
    with imageio.get_reader(r["outputs"][0]) as video:
        frames = [image for image in video]
    assert len(frames) == r["frames"] and frames[0].shape == (120, 160, 3)


@pytest.mark.parametrize("change, words", [
    ({"outputs": ["avi"]}, "outputs"),
    ({"walk": {"stride": 1}}, "stride"),
    ({"variations": {"slope_deg": []}}, "non-empty"),
    ({"scenes": [{"scene": "builtin:robot"}]}, "builtin:biped"),
    ({"scenes": [{"scene": "../elsewhere.json", "left_foot": "l", "right_foot": "r"}]}, "outside"),
    ({"colour": "red"}, "colour"),
])
def test_bad_job_files_fail_before_any_task_runs(tmp_path, change, words):
    spec = {"rigless_batch": 1, "outputs": ["pc2"], "scenes": [{"scene": "builtin:biped"}], **change}
    (tmp_path / "job.json").write_text(json.dumps(spec))
    with pytest.raises(RiglessError) as caught:
        batch.load_job(tmp_path / "job.json")
    assert caught.value.code in ("batch_invalid", "path_outside_workspace") and words in str(caught.value)


def test_batch_command_runs_as_an_engine_job_with_progress_events(tmp_path, dask):
    write_job(tmp_path, {"step_length": [0.3, 0.4]}, name="walks.json")
    events, finished = [], threading.Event()

    def publish(topic, payload):
        events.append(payload)
        if payload["state"] in ("done", "failed", "cancelled"):
            finished.set()

    ctx = local_context(tmp_path, publish)
    job = ctx.call("batch", {"path": "walks.json", "out": "cmd-out",
                              "scheduler": dask.scheduler.address})["job"]
    assert finished.wait(60)
    result = ctx.call("job.result", {"job": job})
    assert result["done"] == 2 and result["report"] == str(tmp_path / "cmd-out" / "report.json")
    assert any(e.get("message", "").startswith("1/2 tasks") for e in events)
    with pytest.raises(RiglessError) as caught:
        ctx.call("batch", {"path": "/etc/passwd"})
    assert caught.value.code == "path_outside_workspace"


def test_cancelling_the_batch_job_cancels_its_unfinished_tasks(tmp_path, dask):
    spec = {"rigless_batch": 1, "outputs": ["pc2"], "walk": {"steps": 8, "fps": 30, "refine": 0},
            "variations": {"step_length": [0.2, 0.25, 0.3, 0.35, 0.4, 0.45]}, "scenes": [{"scene": "builtin:biped"}]}
    (tmp_path / "long.json").write_text(json.dumps(spec))
    states, first, finished = [], threading.Event(), threading.Event()

    def publish(topic, payload):
        states.append(payload["state"])
        if payload.get("message", "").startswith("1/6"):
            first.set()
        if payload["state"] in ("done", "failed", "cancelled"):
            finished.set()

    ctx = local_context(tmp_path, publish)
    job = ctx.call("batch", {"path": "long.json", "scheduler": dask.scheduler.address})["job"]
    assert first.wait(60), "the batch started"
    ctx.call("job.cancel", {"job": job})
    assert finished.wait(60) and states[-1] == "cancelled"
    assert 1 <= len(list((tmp_path / "batch-out").glob(f"*/*/{RESULT}"))) < 6


def test_cli_runs_a_batch_on_a_scheduler_and_exits_nonzero_on_failures(tmp_path, dask):
    (tmp_path / "job.toml").write_text(
        'rigless_batch = 1\nout = "out"\noutputs = ["pc2"]\n[walk]\nsteps = 1\nfps = 8\nrefine = 0\n'
        '[variations]\nslope_deg = [0, 80]\n[[scenes]]\nscene = "builtin:biped"\n')
    cli = subprocess.run([sys.executable, "-m", "clients.cli", "batch", str(tmp_path / "job.toml"),
                          "--scheduler", dask.scheduler.address], cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert cli.returncode == 1, cli.stderr
    assert "2/2 tasks, 1 failed" in cli.stderr
    assert "1 done" in cli.stdout and "walk_bad_slope" in cli.stdout
    assert (tmp_path / "out" / "report.csv").is_file()
    again = subprocess.run([sys.executable, "-m", "clients.cli", "batch", str(tmp_path / "job.toml"),
                            "--scheduler", dask.scheduler.address, "--json"], cwd=REPO, capture_output=True,
                           text=True, timeout=60)
    report = json.loads(again.stdout)
    assert again.returncode == 1 and (report["skipped"], report["failed"], report["tasks"]) == (1, 1, 2)


@pytest.mark.parametrize("args, message", [
    (["--port", "99999"], "bad_argument: port must be in 0..65535"),
    (["--workers", "0"], "bad_argument: workers must be a positive integer"),
    (["--host", "10.255.255.1"], "batch_cluster_failed: cannot start a LocalCluster on 10.255.255.1"),
])
def test_cli_batch_cluster_options_that_cannot_work_are_one_line_errors(tmp_path, args, message):
    (tmp_path / "job.toml").write_text('rigless_batch = 1\noutputs = ["pc2"]\n[[scenes]]\nscene = "builtin:biped"\n')
    cli = subprocess.run([sys.executable, "-m", "clients.cli", "batch", str(tmp_path / "job.toml"), *args],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert cli.returncode == 1 and message in cli.stderr and "Traceback" not in cli.stderr, cli.stderr


def test_an_unreachable_scheduler_is_a_coded_error():
    import dask

    from engine.batch.runner import cluster

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        with pytest.raises(RiglessError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9") as error:
            with cluster("tcp://127.0.0.1:9"):
                pass
    assert error.value.code == "batch_cluster_failed"

"""``rigless review`` in a real browser: Debian's Chromium, headless, driven over its DevTools protocol by
playwright-core (``tests/clients/review_drive.mjs``), against an engine with two biped walks."""

import io
import json
import shutil
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from tests.core.gltfplay import THREE, npm_package
from tests.helpers import REPO, EngineProcess

PLAYWRIGHT = "playwright-core@1.66.1"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = Path(__file__).with_name("review_drive.mjs")
A, B = "article[data-slot=A]", "article[data-slot=B]"


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """``drive(url, steps) -> results``: one Chromium session over ``steps`` (see review_drive.mjs)."""
    if not Path(CHROMIUM).exists():
        pytest.skip("no Chromium (/usr/bin/chromium): scripts/setup.sh installs Debian's chromium as root")
    node, driver = npm_package(PLAYWRIGHT)
    folder = tmp_path_factory.mktemp("drive")

    def drive(url, steps):
        steps = [{"goto": url}, {"wait": "body[data-state=ready]"}] + steps
        file = folder / "steps.json"
        file.write_text(json.dumps(steps))
        done = subprocess.run([node, DRIVER, driver, CHROMIUM, file], capture_output=True, text=True, timeout=180)
        (line,) = [x for x in done.stdout.splitlines() if x.startswith("DRIVEN ")]
        out = json.loads(line[len("DRIVEN "):])
        assert "error" not in out["results"][-1], (out["results"][-1], out["errors"], done.stderr[-2000:])
        assert out["offMachine"] == [] and out["errors"] == []
        return out["results"]

    return drive


@pytest.fixture(scope="module")
def review(tmp_path_factory):
    """An engine with state (two in-place biped walks, the second with higher steps) and
    ``rigless review`` on it: ``(engine, url, jobs)``."""
    workspace = tmp_path_factory.mktemp("review")
    shutil.copytree(REPO / "scenes", workspace / "scenes")
    engine = EngineProcess(workspace, state=workspace / "state").start()
    with engine.client() as c:
        c.load_scene("scenes/biped_walk.json")
        jobs = [c.call("walk", mesh="biped", in_place=True, steps=2, refine=0, lift=lift)["job"] for lift in (0.1, 0.2)]
        assert [c.wait(j)["state"] for j in jobs] == ["done", "done"]
    _, three = npm_package(THREE)
    server = subprocess.Popen([sys.executable, "-m", "clients.cli", "review", "--endpoint", engine.endpoint,
                               "--events", engine.events, "--workspace", str(workspace), "--assets", str(three)],
                              cwd=REPO, stdout=subprocess.PIPE, text=True)
    url = server.stdout.readline().split()[-1]
    yield engine, url, jobs
    server.terminate()
    server.wait(10)
    engine.stop()


def picture(path):
    """``(h,w,3)`` uint8 pixels of a PNG screenshot."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(Path(path).read_bytes())).convert("RGB"))


def silhouette(pixels):
    """Pixels that are not the viewer's background (0xd9dce0), ``(h,w) bool``."""
    return np.abs(pixels.astype(int) - (0xd9, 0xdc, 0xe0)).sum(axis=2) > 24


def test_the_page_lists_the_jobs_with_their_quality_figures(browser, review):
    engine, url, jobs = review
    rows = "[...document.querySelectorAll('#jobs tbody tr')].map(r => [...r.cells].map(c => c.textContent))"
    (listed,) = [r["value"] for r in browser(url, [{"eval": rows}])[2:]]
    assert sorted(row[0] for row in listed) == sorted(jobs)
    with engine.client() as c:
        strain = {j: c.call("job.result", job=j, vertices=False)["max_strain"] for j in jobs}
    for job, kind, mesh, frames, shown_strain, knee, slide, warnings, *_ in listed:
        assert (kind, mesh, frames) == ("walk", "biped", "27 @ 24")
        assert shown_strain == f"{100 * strain[job]:.1f} %" and knee.endswith("°") and float(slide) > 0
        assert "strained" in warnings  # refine 0 stretches the biped's edges past 30 %


def test_the_viewer_draws_the_character_and_the_slider_and_steps_move_the_pose(browser, review, tmp_path):
    _, url, _ = review
    shots = [tmp_path / f"{k}.png" for k in range(3)]
    frame = f"[document.querySelector('{A}').dataset.frame, document.querySelector('{B}').dataset.frame]"
    results = browser(url, [
        {"wait": f"{A}[data-state=ready]"}, {"wait": f"{B}[data-state=ready]"},
        {"shot": f"{A} .view", "path": str(shots[0])},
        {"fill": f"{A} .slider", "value": "9"}, {"eval": frame},
        {"shot": f"{A} .view", "path": str(shots[1])},
        {"click": f"{A} .next"}, {"click": f"{A} .next"}, {"click": f"{A} .prev"}, {"eval": frame},
        {"fill": f"{A} .slider", "value": "0"}, {"shot": f"{A} .view", "path": str(shots[2])},
        {"click": f"{A} .play"}, {"eval": f"""new Promise(done => {{ const seen = [];
            const id = setInterval(() => seen.push({frame}), 40); setTimeout(() => {{ clearInterval(id); done(seen); }}, 1000); }})"""},
        {"click": f"{A} .play"}, {"eval": f"new Promise(r => setTimeout(r, 100)).then(() => {frame})"},
        {"eval": f"new Promise(r => setTimeout(r, 500)).then(() => {frame})"},
    ])
    assert results[6]["value"] == ["9", "9"]     # the slider moved A, and B in sync
    assert results[11]["value"] == ["10", "10"]  # one frame forward, two steps and one back
    played, paused, later = (results[k]["value"] for k in (15, 17, 18))
    # playing moves A (a loaded machine may draw few frames a second, so only ask for several) and B with it
    assert len({a for a, _ in played}) >= 3 and all(a == b for a, b in played)
    assert paused == later                                 # and pausing stopped it
    masks = [silhouette(picture(p)) for p in shots]
    for mask in masks:
        assert 0.02 < mask.mean() < 0.6, "the viewer shows a figure, not a blank or filled canvas"
    moved = (masks[0] ^ masks[1]).sum()
    assert moved > 0.05 * masks[0].sum(), "the silhouette changes between frames 0 and 9"
    assert (masks[0] ^ masks[2]).sum() < 0.01 * moved, "frame 0 again is frame 0's pose"


def test_a_note_survives_an_engine_restart_and_is_listed(browser, review):
    engine, url, jobs = review
    notes = f"[...document.querySelectorAll('{A} .notes li')].map(li => li.lastChild.textContent)"
    results = browser(url, [
        {"wait": f"{A}[data-state=ready]"}, {"eval": f"document.querySelector('{A}').dataset.job"},
        {"fill": f"{A} .note-text", "value": "left knee pops at frame 9"},
        {"select": f"{A} .note-status", "value": "needs_work"}, {"click": f"{A} .note-save"},
        {"wait": f"{A}[data-status=needs_work] .notes li"}, {"eval": notes},
    ])
    job = results[3]["value"]
    assert job in jobs and results[-1]["value"] == ["left knee pops at frame 9"]
    engine.stop()
    engine.start()  # the same ports and state: jobs are gone, their reviews are not
    row = f"#jobs tr[data-job='{job}']"
    results = browser(url, [
        {"eval": f"document.querySelector(\"{row}\").textContent"},
        {"eval": f"document.querySelectorAll('#jobs tbody tr').length"},
        {"click": f"{row} .show-A"}, {"wait": f"{A}[data-state=ready][data-job='{job}']"}, {"eval": notes},
    ])
    assert "needs work" in results[2]["value"] and "1 note" in results[2]["value"]
    assert results[3]["value"] == 1  # the other walk, never reviewed, went with the restart
    assert results[-1]["value"] == ["left knee pops at frame 9"]  # and its clip still plays from its glTF
    listed = subprocess.run([sys.executable, "-m", "clients.cli", "list", "jobs", "--endpoint", engine.endpoint],
                            cwd=REPO, capture_output=True, text=True, timeout=60).stdout
    assert f'{job} walk gone 100% [needs_work] 1 note: "left knee pops at frame 9"' in listed


def test_the_api_wants_the_token_and_a_loopback_host(review):
    _, url, _ = review
    base, token = url.split("?token=")

    def status(path, headers=()):
        try:
            return urllib.request.urlopen(urllib.request.Request(base + path, headers=dict(headers))).status
        except urllib.error.HTTPError as exc:
            return exc.code

    assert base.startswith("http://127.0.0.1:") and len(token) >= 20
    assert status("api/overview") == 403
    wrong = token[:-1] + ("y" if token.endswith("x") else "x")
    assert status("api/overview?token=" + wrong) == 403
    assert status("api/overview", {"X-Rigless-Token": token}) == 200
    assert status("api/overview", {"X-Rigless-Token": token, "Host": "evil.example:80"}) == 403
    assert status("vendor/three/../../../etc/passwd") == 404
    assert status("api/clip/..%2Fx.glb", {"X-Rigless-Token": token}) == 404


def test_job_note_keeps_notes_and_status_through_a_kill_and_refuses_bad_ones(tmp_path):
    from clients.python.client import RemoteError
    from tests.helpers import grid

    engine = EngineProcess(tmp_path, state=tmp_path / "state").start()
    try:
        with engine.client() as c:
            V, F = grid(4)
            c.upload("g", V, F)
            c.set_handle("g", "left", np.flatnonzero(V[:, 0] < 1e-9))
            job = c.call("animate", mesh="g", frames=[{"left": np.eye(4)}] * 3, refine=0)["job"]
            assert c.wait(job)["state"] == "done"
            for args, code in [({}, "missing_argument"), ({"status": "great"}, "bad_argument"),
                               ({"text": ""}, "bad_argument"), ({"text": 3}, "bad_argument"),
                               ({"text": "x" * 4097}, "bad_argument")]:
                with pytest.raises(RemoteError) as info:
                    c.call("job.note", job=job, **args)
                assert info.value.code == code
            with pytest.raises(RemoteError) as info:
                c.call("job.note", job="nope", text="hello")
            assert info.value.code == "unknown_job"
            c.call("job.note", job=job, text="first")
            record = c.call("job.note", job=job, text="second", status="approved")
            assert (record["kind"], record["mesh"], record["figures"]["frames"]) == ("animate", "g", 3)
            (status,) = c.call("job.list")["jobs"]
            assert status["mesh"] == "g" and status["review"]["status"] == "approved"
            assert [n["text"] for n in status["review"]["notes"]] == ["first", "second"]
        engine.kill()
        engine.start()
        with engine.client() as c:
            assert c.call("job.list")["jobs"] == []
            (record,) = c.call("job.reviews")["reviews"]
            assert (record["job"], record["status"], [n["text"] for n in record["notes"]]) == \
                (job, "approved", ["first", "second"])
            assert c.call("job.note", job=job, status="none")["status"] is None  # a gone job's review still edits
    finally:
        engine.stop()

"""The ``rigless`` CLI against a real engine, run in-process: every client subcommand, --json, negative numbers."""

import json
from pathlib import Path

import numpy as np
import pytest

from clients.cli import _parser, main
from clients.cli.commands import SUBCOMMANDS
from tests.helpers import grid, shared_mesh_path


@pytest.fixture
def cli(engine, capsys):
    def run(*args):
        code = main([*args, "--endpoint", engine.endpoint, "--events", engine.events, "--timeout", "20"])
        out, err = capsys.readouterr()
        return code, out, err
    return run


@pytest.fixture
def arm(engine, client):
    (engine.workspace / "arm.obj").write_bytes(shared_mesh_path("arm.obj").read_bytes())
    return "cliarm"


@pytest.mark.parametrize("name", [s[0] for s in SUBCOMMANDS])
def test_every_client_subcommand_takes_json_and_the_endpoint_options(name):
    sub = next(a for a in _parser()._actions if a.dest == "command").choices[name]
    options = {o for a in sub._actions for o in a.option_strings}
    assert {"--json", "--endpoint", "--events", "--timeout"} <= options
    assert "example" in sub.description


def test_load_select_paint_and_list_with_negative_numbers(cli, arm):
    assert cli("load", arm, "arm.obj")[0] == 0
    code, out, _ = cli("select", arm, "shoulder", "--box", "-1,-1,-1,-0.5,1,1")
    assert code == 0 and "handle 'shoulder'" in out
    code, out, err = cli("select", arm, "hand", "--box", "0.7,-1,-1,1,1,1", "--json")
    assert code == 0, err
    assert json.loads(out)["handle"] == "hand"
    code, out, _ = cli("paint", arm, "hand", "--at", "0.8,0,0", "--radius", "0.05", "--value", "0.5", "--json")
    assert code == 0 and 0.0 <= json.loads(out)["weights"]["min"] <= 0.5
    code, out, _ = cli("list", "handles", arm)
    assert code == 0 and "shoulder:" in out and "hand:" in out
    code, out, _ = cli("list", "meshes", "--json")
    assert arm in [m["mesh"] for m in json.loads(out)["meshes"]]


def test_pose_blend_drag_undo_and_delete(cli, client):
    V, F = grid(8)
    client.upload("g", V, F)
    client.set_handle("g", "left", np.flatnonzero(V[:, 0] < 1e-9))
    client.set_handle("g", "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))
    assert cli("pose", "g", "lift", "--handles", "right", "--translate", "0,0,-0.2")[0] == 0
    assert cli("pose", "g", "lift", "--handles", "right", "--translate", "0,0,0.1")[0] == 0
    code, out, _ = cli("blend", "g", "lift=0.5", "--json")
    assert code == 0 and np.asarray(json.loads(out)["vertices"]).shape == (64, 3)
    v = int(np.flatnonzero(V[:, 0] > 1 - 1e-9)[0])
    code, out, _ = cli("drag", "g", "right", str(v), f"{V[v, 0]},{V[v, 1]},-0.05", "--json")
    r = json.loads(out)
    assert code == 0 and r["moved"] == ["lift"] and r["weights"]["lift"] == pytest.approx(0.5, abs=0.02)
    assert cli("undo", "g", "lift")[0] == 0
    assert len(client.call("pose.list", mesh="g")["poses"]) == 1
    assert cli("delete", "pose", "g", "lift")[0] == 0 and cli("list", "poses", "g")[1].strip() == "no poses"
    assert cli("delete", "handle", "g", "left")[0] == 0
    assert cli("delete", "mesh", "g")[0] == 0 and "g" not in [m["mesh"] for m in client.meshes()]


def test_a_hand_dragged_on_a_rigged_humanoid_moves_its_arm_alone(cli, engine, client):
    """`rigless drag` on a mesh `rigless rig humanoid` rigged: the hand reaches, through the
    arm's and the spine's posing poses only, the legs still."""
    from engine.core.geometry.mesh import Mesh
    from engine.core.rigging.characters import biped
    from engine.core.rigging.humanoid import rig_humanoid

    mesh = biped().mesh
    mesh.save(engine.workspace / "poser.obj")
    assert cli("load", "poser", "poser.obj")[0] == 0
    assert cli("rig", "humanoid", "poser")[0] == 0
    V, F = client.get("poser", deformed=False, precision="f8")
    hand = next(h for h in rig_humanoid(Mesh(V, F)).handles if h.name == "left_hand")   # the engine's
    v = int(hand.vertices[hand.weights >= 1][0])
    target = V[v] + [0.0, 0.0, 0.1]
    code, out, err = cli("drag", "poser", "left_hand", str(v), ",".join(map(str, target)), "--mode", "converge", "--json")
    assert code == 0, err
    r = json.loads(out)
    assert r["reached"] and r["error"] <= 0.01 * np.ptp(V[:, 1])
    assert r["moved"] and all(p.startswith(("left_", "spine_")) for p in r["moved"])
    assert not any(p.endswith(("hip_flexion", "knee_flexion", "knee_bend", "thigh_flexion")) for p in r["moved"])
    legs = V[:, 1] < 0.75
    assert np.abs(np.asarray(r["vertices"])[legs] - V[legs]).max() <= 0.001 * np.ptp(V[:, 1])


def test_errors_are_one_line_with_the_code(cli):
    code, _, err = cli("call", "mesh.get", "mesh=nope")
    assert code == 1 and err.strip().startswith("rigless: unknown_mesh:") and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit, match="must end in .mp4 or .png"):
        cli("render", "m", "--out", "x.gif")


def test_rig_prints_what_it_guessed(cli, engine):
    from engine.core.geometry.mesh import Mesh
    from engine.core.rigging.characters import biped

    c = biped()
    armless = ~np.isin(np.arange(c.mesh.n_vertices), np.concatenate([c.regions["left_arm"], c.regions["right_arm"]]))
    faces = c.mesh.faces[armless[c.mesh.faces].all(axis=1)]
    Mesh(c.mesh.vertices, faces).save(engine.workspace / "armless.obj")     # loading drops the arms' vertices
    assert cli("load", "armless", "armless.obj")[0] == 0
    code, out, _ = cli("rig", "humanoid", "armless")
    assert code == 0 and out.count("\n  guessed: no free") == 2 and "hangs by proportion" in out


def test_rig_and_walk_a_humanoid_print_the_job_and_its_quality_figures(cli, engine):
    from engine.core.rigging.characters import biped

    biped().mesh.save(engine.workspace / "biped.obj")
    assert cli("load", "walker", "biped.obj")[0] == 0
    code, out, _ = cli("rig", "humanoid", "walker")
    assert code == 0 and "left_knee_flexion" in out
    code, out, err = cli("walk", "walker", "--steps", "2", "--refine", "0", "--in-place")
    assert code == 0, err
    job = err.splitlines()[0].split()[1]
    assert out.startswith(f"job {job}: ") and "frames at 24 fps" in out
    for label in ("max strain", "max foot slide", "knee flexion", "folded faces", "loop error"):
        assert f", {label} " in out
    code, result, err = cli("call", "job.result", f"job={job}", "vertices=false", "--json")
    assert code == 0, err
    r = json.loads(result)
    assert f"max strain {r['max_strain']:.3g}," in out and f"knee flexion {r['knee_flexion']:.3g} deg" in out
    assert r["knee_flexion"] >= 30 and r["loop_error"] <= 1e-4
    assert r["strained"] == (r["max_strain"] > 0.3) and (r["warning"] is not None) == r["strained"]
    assert not r["strained"] or out.rstrip().endswith(r["warning"].upper())   # refine 0: strained
    code, out, err = cli("export", job, "cycle.glb", "--loop", "--json")
    assert code == 0, err
    assert [Path(p).name for p in json.loads(out)["paths"]] == ["cycle.glb"] and (engine.workspace / "cycle.glb").exists()
    code, out, _ = cli("walk", "walker", "--steps", "2", "--refine", "0", "--json")
    assert code == 0 and json.loads(out)["job"] != job and json.loads(out)["frames"] > 0
    code, _, err = cli("walk", "walker", "--steps", "2", "--direction", "0,1,0")
    assert code == 1 and "walk_bad_direction" in err and "along up" in err


def test_retarget_a_bvh_clip_prints_the_job_and_its_knee_correlation(cli, engine):
    """`rigless retarget MESH CLIP --in-place --fps N`: the job id first, then its frames at the
    asked rate and its quality figures with the knee's correlation with the clip."""
    from engine.core.rigging.characters import biped
    from tests.core.motion.test_clips import write_bvh

    biped().mesh.save(engine.workspace / "biped.obj")
    knees = [{"LeftUpLeg": (-30.0 * f / 8, 0.0, 0.0), "LeftLeg": (60.0 * f / 8, 0.0, 0.0)} for f in range(9)]
    write_bvh(engine.workspace / "knee.bvh", knees)
    assert cli("load", "walker", "biped.obj")[0] == 0 and cli("rig", "humanoid", "walker")[0] == 0
    code, out, err = cli("retarget", "walker", "knee.bvh", "--in-place", "--fps", "12", "--refine", "0")
    assert code == 0, err
    job = err.splitlines()[0].split()[1]
    assert out.startswith(f"job {job}: ") and "frames at 12 fps" in out and ", knee correlation with the clip " in out
    code, result, err = cli("call", "job.result", f"job={job}", "vertices=false", "--json")
    r = json.loads(result)
    assert code == 0 and r["fps"] == 12 and r["frames"] == 5 and r["knee_correlation"] > 0.9
    code, _, err = cli("retarget", "walker", "missing.bvh")
    assert code == 1 and "clip_file_not_found" in err and "Traceback" not in err


def test_a_reader_that_leaves_early_gets_no_traceback(engine):
    import subprocess
    import sys

    from tests.helpers import REPO

    cli = subprocess.Popen([sys.executable, "-m", "clients.cli", "list", "meshes", "--endpoint", engine.endpoint,
                            "--events", engine.events], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    cli.stdout.close()                     # as `rigless ... | head -c 0` would
    err = cli.stderr.read().decode()
    assert cli.wait(timeout=60) == 1 and "Traceback" not in err, err


def test_render_no_handles_turns_the_rigidity_colours_off():
    class Recorder:
        def call(self, command, **args):
            self.sent = (command, args)
            raise RuntimeError("sent")

    for flags, colours in ([], True), (["--no-handles"], False):
        opts = _parser().parse_args(["render", "m", "--out", "x.png", *flags])
        client = Recorder()
        with pytest.raises(RuntimeError, match="sent"):
            opts.run(client, opts)
        assert client.sent[0] == "render" and client.sent[1]["handles"] is colours


def test_list_jobs_says_which_results_were_evicted():
    """A finished job whose result the engine dropped (``max_job_results``) listed as plain
    'done 100%', so a user found out only on export."""
    from types import SimpleNamespace

    from clients.cli.commands import listing

    jobs = [{"job": "a1", "kind": "walk", "state": "done", "progress": 1.0, "evicted": True},
            {"job": "b2", "kind": "walk", "state": "done", "progress": 1.0, "evicted": False}]
    replies = {"job.list": {"jobs": jobs}, "job.reviews": {"reviews": []}}
    client = SimpleNamespace(call=lambda command, **args: replies[command])
    _, text = listing(client, SimpleNamespace(what="jobs", mesh=None))
    first, second = text.splitlines()
    assert first.endswith("(result evicted)") and "evicted" not in second


def test_call_keeps_a_declared_string_argument_as_text():
    """A job id is hex: one of digits alone (``451325323077``) parsed as JSON went out as a number
    and was refused (``'job' must be a non-empty string``)."""
    from clients.cli.commands import _key_values

    assert _key_values(["job=451325323077", "vertices=false"], "job.result") == {"job": "451325323077",
                                                                                "vertices": False}
    assert _key_values(["mesh=12", "refine=2"], "deform") == {"mesh": "12", "refine": 2}
    assert _key_values(['mesh="a b"'], "deform") == {"mesh": "a b"}
    assert _key_values(["x=12"], "plugin.own") == {"x": 12}    # undeclared: JSON as before

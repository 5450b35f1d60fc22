"""Plugins: discovery (shipped, entry points, --plugins DIR), fault isolation, reload, and the
shipped plugins (ground term, gaits, statistics); plus the drag search's Python path."""

import os
import time

import numpy as np
import pytest

from clients.python.client import RemoteError
from tests.helpers import EngineProcess, grid

from engine.core.motion.gait import walk
from engine.core.rigging.characters import biped
from engine.core.deformation.deformer import Deformer
from engine.errors import RiglessError
from engine.pluginhost.isolation import run_isolated
from engine.pluginhost.registry import Registry
from engine.server.commands import CommandTable, builtin_commands
from engine.core.poses.posespace import Constraint, DragSearch

HELLO = '''
from engine.errors import RiglessError

NAME, VERSION = "hello", "{version}"

def register(api):
    @api.command("hello.say")
    def say(engine, args):
        who = args.str("who")
        if who == "nobody":
            raise RiglessError("nobody to greet", code="hello_nobody")
        return {{"text": "hello " + who, "version": VERSION}}

    @api.command("hello.crash")
    def crash(engine, args):
        return {{"value": 1 / 0}}

    @api.command("hello.spin", timeout=0.5)
    def spin(engine, args):
        while True:
            pass

    @api.command("hello.spin_job", long_running=True)
    def spin_job(engine, args):
        while True:
            pass

    @api.command("hello.scribble")
    def scribble(engine, args):
        mesh = engine.mesh(args.str("mesh"))
        mesh.vertices[:] = 0.0
        return {{}}

    @api.on("after_deform")
    def fail_after_deform(event):
        raise ValueError("hook broke on " + event["mesh"])
'''

ENTRY = '''
NAME, VERSION = "installed", "2.0"

def register(api):
    @api.command("installed.hi")
    def hi(engine, args):
        return {"meshes": engine.meshes()}
'''


def remote_code(call, *args, **kwargs):
    with pytest.raises(RemoteError) as info:
        call(*args, **kwargs)
    return info.value.code


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    """A plugins directory (working, broken-syntax plugins) and a site dir with an installed dist."""
    plugins = tmp_path_factory.mktemp("plugins")
    (plugins / "hello.py").write_text(HELLO.format(version="1"))
    (plugins / "broken.py").write_text("def register(api:\n")
    site = tmp_path_factory.mktemp("site")
    (site / "rigless_test_ext.py").write_text(ENTRY)
    info = site / "rigless_test_ext-2.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: rigless-test-ext\nVersion: 2.0\n")
    (info / "entry_points.txt").write_text("[rigless.plugins]\ninstalled = rigless_test_ext\n")
    return plugins, site


@pytest.fixture(scope="module")
def engine(tmp_path_factory, dirs):
    plugins, site = dirs
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(site)] + ([old] if old else []))
    try:
        process = EngineProcess(tmp_path_factory.mktemp("workspace"), extra=["--plugins", str(plugins)]).start()
    finally:
        os.environ.pop("PYTHONPATH") if old is None else os.environ.update(PYTHONPATH=old)
    yield process
    process.stop()


def plugin_states(client):
    return {p["name"]: p for p in client.call("plugin.list")["plugins"]}


def test_plugin_list_shows_shipped_installed_and_directory_plugins_with_their_state(client):
    states = plugin_states(client)
    for name in ("gaits", "ground", "stats", "hello", "installed"):
        assert states[name]["state"] == "loaded", states[name]
    assert states["installed"]["source"] == "entry_point" and states["installed"]["version"] == "2.0"
    assert states["hello"]["commands"] == sorted(["hello.say", "hello.crash", "hello.spin", "hello.spin_job",
                                                  "hello.scribble"])
    assert states["broken"]["state"] == "failed" and "SyntaxError" in states["broken"]["error"]


def test_plugin_commands_answer_over_the_protocol_with_coded_errors(client):
    assert client.call("hello.say", who="rigless")["text"] == "hello rigless"
    assert client.call("installed.hi")["meshes"] == []
    assert remote_code(client.call, "hello.say") == "missing_argument"
    assert remote_code(client.call, "hello.say", who="nobody") == "hello_nobody"
    assert "hello.say" in client.ping()["commands"]


def test_a_plugin_exception_is_a_plugin_error_naming_the_plugin(client):
    with pytest.raises(RemoteError) as info:
        client.call("hello.crash")
    assert info.value.code == "plugin_error" and "hello" in info.value.message
    assert "ZeroDivisionError" in info.value.message
    assert client.ping()["pong"]


def test_an_endless_command_times_out_and_the_engine_keeps_serving(client):
    start = time.monotonic()
    assert remote_code(client.call, "hello.spin") == "plugin_timeout"
    assert time.monotonic() - start < 5
    assert client.call("hello.say", who="again")["text"] == "hello again"


def test_an_endless_long_running_command_is_a_job_that_cancel_stops(client):
    job = client.call("hello.spin_job")["job"]
    time.sleep(0.2)
    client.job_cancel(job)
    assert client.wait(job, timeout=10)["state"] == "cancelled"
    assert client.ping()["pong"]


def test_plugins_get_copies_and_cannot_change_engine_state(client):
    V, F = grid(4)
    client.upload("plate", V, F)
    assert remote_code(client.call, "hello.scribble", mesh="plate") == "plugin_error"
    np.testing.assert_allclose(client.get("plate", deformed=False)[0], V)


def test_a_failing_hook_is_reported_and_the_deform_still_answers(client):
    V, F = grid(4)
    client.upload("hooked", V, F)
    client.set_handle("hooked", "all", np.arange(len(V)))
    out = client.deform("hooked", {"all": np.eye(4)})
    np.testing.assert_allclose(out, V, atol=1e-5)
    deadline = time.monotonic() + 5
    while "last_error" not in plugin_states(client)["hello"] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "hook broke on hooked" in plugin_states(client)["hello"]["last_error"]
    assert plugin_states(client)["hello"]["state"] == "loaded"


def test_reload_picks_up_a_fix_and_a_change_without_losing_state(client, dirs):
    plugins, _ = dirs
    V, F = grid(4)
    client.upload("kept", V, F)
    (plugins / "broken.py").write_text("NAME = 'broken'\n\ndef register(api):\n"
                                       "    api.command('broken.ok')(lambda engine, args: {'ok': True})\n")
    (plugins / "hello.py").write_text(HELLO.format(version="2"))
    states = {p["name"]: p for p in client.call("plugin.reload")["plugins"]}
    assert states["broken"]["state"] == "loaded" and states["hello"]["version"] == "2"
    assert client.call("broken.ok") == {"ok": True}
    assert client.call("hello.say", who="x")["version"] == "2"
    (plugins / "broken.py").write_text("raise RuntimeError('not today')\n")
    states = {p["name"]: p for p in client.call("plugin.reload")["plugins"]}
    assert states["broken"]["state"] == "failed" and "not today" in states["broken"]["error"]
    assert remote_code(client.call, "broken.ok") == "unknown_command"
    assert "kept" in [m["mesh"] for m in client.meshes()]


def test_shipped_stats_hop_and_selection_over_the_protocol(client):
    character = biped()
    V = character.mesh.vertices
    client.upload("man", V, character.mesh.faces)
    for h in character.handles:
        if h.name in ("left_foot", "right_foot", "pelvis"):
            client.set_handle("man", h.name, h.vertices, weights=h.weights, center=h.center)
    soles = client.call("plugin.select", mesh="man", tool="below")["vertices"]
    assert len(soles) and np.allclose(V[soles, 1], V[:, 1].min(), atol=0.03 * np.ptp(V[:, 1]))
    assert remote_code(client.call, "plugin.select", mesh="man", tool="nope") == "unknown_selection"
    job = client.call("motion", mesh="man", generator="hop", left_foot="left_foot", right_foot="right_foot",
                      hops=1, root="pelvis", fps=12)["job"]
    assert client.wait(job, timeout=60)["state"] == "done"
    frames = client.job_result(job)["frames"]
    stats = client.call("stats.distortion", mesh="man", job=job)
    assert stats["frames"] == frames and stats["max"].shape == (frames,)
    assert 0 <= stats["mean"].max() <= stats["max"].max() < 1.0
    assert client.call("stats.distortion", mesh="man")["max"][0] == 0.0  # rest: no distortion
    exported = client.call("export", job=job, path="hop.pc2")                # motions export like walks
    assert exported["frames"] == frames and exported["paths"][0].endswith("hop.pc2")
    assert remote_code(client.call, "motion", mesh="man", generator="hop", bogus=1) == "bad_argument"


# -- in-process -------------------------------------------------------------------------------


def test_run_isolated_abandons_a_loop_and_keeps_coded_errors():
    with pytest.raises(RiglessError) as info:
        run_isolated(lambda: [None for _ in iter(int, 1)], "p", "loop", timeout=0.2)
    assert info.value.code == "plugin_timeout"
    with pytest.raises(RiglessError) as info:
        run_isolated(lambda: {}["x"], "p", "lookup")
    assert info.value.code == "plugin_error" and "KeyError" in info.value.message


EXPORTER = '''
NAME = "xyz"

def register(api):
    @api.exporter(".xyz")
    def write(path, faces, frames, fps, **options):
        if options.get("fail"):
            raise OSError("disk on fire")
        open(path, "w").write(f"{len(frames)} frames at {fps} fps")
        return [path]

    @api.command("xyz.count")
    def count(engine, args):
        return {"meshes": len(engine.meshes())}
'''


def test_a_registry_without_plugins_has_no_exporters(tmp_path):
    reg = Registry(None, [tmp_path], shipped=False, entry_points=False)
    assert reg.reload() == [] and reg.exporters() == {}


def test_plugin_exporters_are_passed_to_export_and_guarded(tmp_path):
    from engine.core.export import export

    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "xyz.py").write_text(EXPORTER)
    reg = Registry(None, [tmp_path / "plugins"], shipped=False, entry_points=False)
    reg.reload()
    V, F = grid(3)
    frames = np.stack([V, V + 0.1])
    assert export(tmp_path / "a.xyz", F, frames, 24, exporters=reg.exporters()) == [tmp_path / "a.xyz"]
    assert (tmp_path / "a.xyz").read_text() == "2 frames at 24 fps"
    with pytest.raises(RiglessError) as info:
        export(tmp_path / "b.xyz", F, frames, 24, exporters=reg.exporters(), fail=True)
    assert info.value.code == "plugin_error" and "disk on fire" in info.value.message


def test_each_engine_has_its_own_command_table_that_its_registry_fills_and_empties(tmp_path):
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "xyz.py").write_text(EXPORTER)
    first, second = builtin_commands(), builtin_commands()
    reg = Registry(first, [tmp_path / "plugins"], shipped=False, entry_points=False)
    reg.reload()
    assert "xyz.count" in first and "xyz.count" not in second and "deform" in second
    (tmp_path / "plugins" / "xyz.py").unlink()
    reg.reload()
    assert "xyz.count" not in first and "deform" in first


def test_a_plugin_cannot_take_a_built_in_command_name(tmp_path):
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "bad.py").write_text(
        "def register(api):\n    api.command('deform')(lambda engine, args: {})\n")
    table = CommandTable()
    table.add("deform", lambda ctx, args: {"real": True})
    (info,) = Registry(table, [tmp_path / "plugins"], shipped=False, entry_points=False).reload()
    assert info["state"] == "failed" and "deform" in info["error"]
    assert table.dispatch(None, "deform", None) == {"real": True}


def library(character, steps):
    """A pose library on ``character`` with one pose per ``(name, handle, rotate?, translate?)``."""
    from engine.core.poses.library import PoseLibrary

    lib = PoseLibrary({h.name: h.center_in(character.mesh.vertices) for h in character.handles})
    for name, handle, rotate, translate in steps:
        lib.create(name)
        lib.step(name, [handle], rotate=rotate, translate=translate)
    return lib


@pytest.fixture(scope="module")
def character():
    return biped()


@pytest.mark.parametrize("mode", ["step", "converge"])
def test_python_pass_and_compiled_pass_choose_the_same_weights(character, mode):
    rng = np.random.default_rng(7)
    moved = ["head", "left_foot", "right_hand"]
    lib = library(character, [(f"p{k}", moved[k % 3], {"axis": rng.normal(size=3), "angle": rng.uniform(-40, 40)},
                               rng.normal(0, 0.05, 3)) for k in range(7)])
    s = DragSearch(lib, character.mesh.vertices, character.handles)
    V = character.mesh.vertices
    zero = lambda points, weights: np.zeros(len(weights))  # noqa: E731 - forces the Python path
    for _ in range(3):
        cons = [Constraint(h, V[character.handle(h).vertices[0]] + rng.normal(0, 0.05, 3),
                           vertex=int(character.handle(h).vertices[0])) for h in moved]
        compiled, python = s.solve(cons, mode=mode), s.solve(cons, mode=mode, extra_terms=[zero])
        assert compiled.order == python.order
        assert max(abs(w) for w in compiled.weights.values()) > 0.01  # the search did move
        np.testing.assert_allclose([python.weights[p] for p in python.order],
                                   [compiled.weights[p] for p in compiled.order], rtol=0, atol=1e-12)
        assert python.passes == compiled.passes


def test_feet_above_ground_term_keeps_a_dragged_foot_out_of_the_ground(character):
    registry = Registry(None, entry_points=False)
    registry.reload()
    lib = library(character, [("stomp", "left_foot", None, [0.0, -0.3, 0.0])])
    s = DragSearch(lib, character.mesh.vertices, character.handles)
    V = character.mesh.vertices
    v = int(character.handle("left_foot").vertices[0])
    floor = float(V[:, 1].min())
    drag = [Constraint("left_foot", V[v] - [0.0, 0.3, 0.0], vertex=v)]
    free = s.solve(drag, mode="converge")
    assert free.points[0, 1] < floor - 0.2
    terms = registry.energy_terms({"feet_above_ground": {"height": floor, "weight": 100.0, "scale": s.scale}})
    held = s.solve(drag, mode="converge", extra_terms=terms)
    assert floor - 0.01 < held.points[0, 1] < V[v, 1]
    with pytest.raises(RiglessError) as info:
        registry.energy_terms({"feet_above_ground": {"weigth": 1.0}})
    assert info.value.code == "bad_energy"


def test_run_has_a_flight_phase_and_hop_moves_both_feet_together(character):
    from plugins.gaits import hop, run

    c = character
    d = Deformer(c.mesh, [c.handle("left_foot"), c.handle("right_foot"), c.handle("pelvis")])
    ran = run(d, "left_foot", "right_foot", steps=3, root="pelvis", fps=24)
    assert (~ran.stance).all(axis=1).any()  # both feet off the ground at once
    hopped = hop(d, "left_foot", "right_foot", hops=2, root="pelvis", fps=24)
    np.testing.assert_array_equal(hopped.stance[:, 0], hopped.stance[:, 1])
    assert hopped.max_foot_slide < 0.02 * c.mesh.bbox_diagonal
    walked = walk(d, "left_foot", "right_foot", steps=2, root="pelvis", fps=24)
    assert walked.stance.any(axis=1).all()  # a walk always has a foot down

"""The layering contract: the core library imports no engine layer above it, and clients stay thin.

``engine.core`` may import only ``engine.errors``, ``engine.core`` itself and third-party
libraries; clients import only ``engine.wire`` (and ``engine.errors``, which it needs) of the
engine. Checked two ways: statically, every import statement in the source; and at run time,
what a real deform-and-export (and a client start) loads into ``sys.modules``.
"""

import ast
import subprocess
import sys

import pytest

from tests.helpers import REPO

ENGINE_LAYERS = ("engine.server", "engine.render", "engine.pluginhost", "engine.batch", "engine.wire")


def imported_modules(path):
    """Every absolute module name imported anywhere in the file (top level or inside functions)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def offenders(folder, forbidden):
    found = {}
    for path in sorted((REPO / folder).rglob("*.py")):
        bad = sorted(n for n in imported_modules(path) if n.split(".")[0] == "clients" or n.startswith(forbidden))
        if bad:
            found[str(path.relative_to(REPO))] = bad
    return found


def test_the_core_imports_no_server_render_plugin_host_batch_wire_or_clients():
    assert offenders("engine/core", ENGINE_LAYERS) == {}


#: The core's sub-packages, lowest first: each imports only those before it (and engine.core.checks/files).
CORE_ORDER = ("geometry", "poses", "deformation", "rigging", "motion", "export")


def test_the_core_is_sub_packages_each_importing_only_those_below_it():
    core = REPO / "engine" / "core"
    assert sorted(p.name for p in core.glob("*.py")) == ["__init__.py", "checks.py", "files.py"]
    assert sorted(p.name for p in core.iterdir() if (p / "__init__.py").exists()) == sorted(CORE_ORDER)
    found = {}
    for rank, package in enumerate(CORE_ORDER):
        above = tuple(f"engine.core.{p}" for p in CORE_ORDER[rank + 1:])
        for path in sorted((core / package).rglob("*.py")):
            bad = sorted(n for n in imported_modules(path) if n.startswith(above))
            if bad:
                found[str(path.relative_to(REPO))] = bad
        assert (core / package / "__init__.py").read_text().startswith('"""'), f"{package} has no docstring"
    assert found == {}


def test_the_core_tests_mirror_its_sub_packages():
    tests = REPO / "tests" / "core"
    for package in CORE_ORDER:
        modules = {p.stem for p in (REPO / "engine" / "core" / package).glob("*.py")}
        for test in (tests / package).glob("test_*.py"):
            assert any(test.stem[5:].startswith(m) for m in modules) or package == "export", test
    assert not list(tests.glob("test_*.py")) or {p.stem for p in tests.glob("test_*.py")} <= {"test_checks", "test_files"}


def test_the_wire_codec_imports_nothing_of_the_engine_but_its_errors():
    assert offenders("engine/wire", ("engine.core",) + ENGINE_LAYERS[:-1]) == {}


def test_clients_import_only_the_wire_of_the_engine():
    allowed = ("engine.wire", "engine.errors")
    found = {}
    for path in sorted((REPO / "clients").rglob("*.py")):
        bad = sorted(n for n in imported_modules(path)
                     if n.split(".")[0] == "engine" and n != "engine" and not n.startswith(allowed))
        bad += sorted(n for n in imported_modules(path) if n.split(".")[0] in ("scipy", "open3d"))
        if bad:
            found[str(path.relative_to(REPO))] = bad
    assert found == {}


def loaded_after(code):
    probe = code + "\nimport sys; print(' '.join(sorted({m for m in sys.modules})))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return set(out.stdout.split())


def test_deforming_refined_and_exporting_usd_pc2_and_gltf_loads_no_zmq_msgpack_dask_or_open3d(tmp_path):
    modules = loaded_after(f"""
import numpy as np
from engine import Deformer, Handle, export
from engine.core.geometry.shapes import tube
mesh = tube(radius=0.1, height=1.0, resolution=12, split=12)
V = mesh.vertices
d = Deformer(mesh, [Handle("bottom", np.flatnonzero(V[:, 2] < -0.45)), Handle("top", np.flatnonzero(V[:, 2] > 0.45))])
M = np.eye(4); M[0, 3] = 0.2
frames = np.stack([d.deform({{}}), d.deform({{"top": M}}), d.deform({{"top": M}}, refine=3, volume=True)])
for ext in ("usda", "pc2", "glb"):
    export(r"{tmp_path}/walk." + ext, mesh.faces, frames, 24.0)
""")
    heavy = {m.split(".")[0] for m in modules} & {"zmq", "msgpack", "dask", "distributed", "open3d"}
    assert heavy == set()
    assert not {m for m in modules if m.startswith(ENGINE_LAYERS)}


def test_starting_the_cli_loads_neither_the_engine_library_nor_scipy_open3d_or_dask():
    modules = loaded_after("import clients.cli")
    assert {m.split(".")[0] for m in modules} & {"scipy", "open3d", "dask", "distributed", "numba"} == set()
    assert {m for m in modules if m.startswith("engine.")} <= {"engine.wire", "engine.wire.codec", "engine.wire.commands",
                                                              "engine.wire.declare", "engine.errors"}


@pytest.mark.parametrize("name", ["Mesh", "Handle", "Deformer", "PoseLibrary", "DragSearch", "Constraint",
                                  "walk", "animate", "export", "rig_humanoid", "HumanoidRig"])
def test_the_public_api_is_importable_from_the_top(name):
    import engine

    assert getattr(engine, name).__module__.startswith("engine.core")

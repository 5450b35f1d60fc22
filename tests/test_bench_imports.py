"""Every benchmark's imports from the project resolve (a module moved in a re-structure left
bench scripts failing at their first line, which no other test runs)."""

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("engine", "clients", "plugins", "tests")


def _project_imports(path):
    """``(module, name or None)`` for each import of a project module in ``path``."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module.split(".")[0] in PROJECT:
            yield from ((node.module, alias.name) for alias in node.names)
        elif isinstance(node, ast.Import):
            yield from ((alias.name, None) for alias in node.names if alias.name.split(".")[0] in PROJECT)


@pytest.mark.parametrize("path", sorted((ROOT / "bench").glob("*.py")), ids=lambda p: p.name)
def test_a_benchmarks_project_imports_resolve(path):
    imports = list(_project_imports(path))
    assert imports, f"{path.name} imports nothing of the project"
    for module, name in imports:
        imported = importlib.import_module(module)
        if name is not None and not hasattr(imported, name):
            importlib.import_module(f"{module}.{name}")   # a sub-module; raises if neither

"""The documents match the code: every error code the engine can send is listed in docs/protocol.md,
and the README's library example runs."""

import ast
import re

from tests.helpers import REPO


def emitted_codes():
    """Every error code written in the engine's source: ``code="..."`` arguments and class defaults."""
    codes = set()
    for path in list((REPO / "engine").rglob("*.py")) + list((REPO / "plugins").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "_fail":
                codes.add(node.args[1].value)  # the render worker's failure codes
            if isinstance(node, (ast.Call, ast.ClassDef)):
                for kw in node.keywords:
                    if kw.arg == "code" and isinstance(kw.value, ast.Constant) and isinstance(kw.value.value, str):
                        codes.add(kw.value.value)
    codes |= {"unknown_motion", "unknown_selection"}  # the registry's f"unknown_{what}"
    codes |= {"bad_carrier", "bad_rigidity", "bad_system"}  # the deformer's f"bad_{what}" choices
    return codes - {"error"}  # the base class's placeholder, never sent


def test_every_emitted_error_code_is_documented():
    section = (REPO / "docs" / "protocol.md").read_text().split("\n## Error codes", 1)[1]
    documented = set(re.findall(r"`([a-z][a-z0-9_]+)`", section))
    assert sorted(emitted_codes() - documented) == []


def test_the_readme_library_example_runs(tmp_path, monkeypatch):
    text = (REPO / "README.md").read_text()
    code = re.search(r"```python\n(from engine import.*?)```", text, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})

"""Build the installable add-on: ``out/rigless_bridge.zip`` (Blender: Install from Disk).

The zip holds the ``rigless_bridge`` package plus the project's one Python client and wire
codec as its submodules (``rigless_bridge.client``, ``.wire``, ``.codec`` and ``.errors``, from
``clients/python/client.py``, ``engine/wire/__init__.py``, ``engine/wire/codec.py`` and
``engine/errors.py``), their imports made relative, so the add-on needs nothing from the
repository.

Usage: ``python clients/blender/build.py [--out PATH]``
"""

import argparse
import sys
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
PACKAGE = HERE / "rigless_bridge"
#: Bundled module name -> (source file, the absolute imports it has and their relative form).
BUNDLED = {
    "client.py": (REPO / "clients" / "python" / "client.py",
                  (("from engine.wire.codec import", "from .codec import"), ("from engine.wire import", "from .wire import"))),
    "wire.py": (REPO / "engine" / "wire" / "__init__.py", ()),
    "codec.py": (REPO / "engine" / "wire" / "codec.py", (("from engine.errors import", "from .errors import"),)),
    "errors.py": (REPO / "engine" / "errors.py", ()),
}


def bundled_client():
    """``{name: source}`` of the client modules as they go into the add-on."""
    out = {}
    for name, (path, rewrites) in BUNDLED.items():
        source = path.read_text()
        for absolute, relative in rewrites:
            if absolute not in source:
                raise SystemExit(f"build.py: {path} no longer has '{absolute}'; update build.py")
            source = source.replace(absolute, relative)
        leftover = [line for line in source.splitlines()
                    if line.lstrip().startswith(("import ", "from ")) and ("engine" in line or "clients" in line)]
        if leftover:
            raise SystemExit(f"build.py: {name} still imports from the repository: {leftover}")
        out[name] = source
    return out


def build(out):
    """Write the add-on zip to ``out`` and return its path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(PACKAGE.glob("*.py")):
            if path.name in BUNDLED:
                raise SystemExit(f"build.py: {path} would shadow the bundled client; remove it")
            z.write(path, f"rigless_bridge/{path.name}")
        for name, source in bundled_client().items():
            z.writestr(f"rigless_bridge/{name}", source)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "out" / "rigless_bridge.zip"))
    path = build(parser.parse_args(argv).out)
    print(path)


if __name__ == "__main__":
    sys.exit(main())

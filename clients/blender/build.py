"""Build the installable add-on: ``out/rigless_bridge.zip`` (Blender: Install from Disk).

The zip holds the ``rigless_bridge`` package plus the project's Python client and codec
(``clients/python/client.py`` and ``codec.py``) as its submodules ``rigless_bridge.client`` and
``rigless_bridge.codec``, so the add-on needs nothing from the repository.

Usage: ``python clients/blender/build.py [--out PATH]``
"""

import argparse
import sys
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
PACKAGE = HERE / "rigless_bridge"
CLIENT = REPO / "clients" / "python"
#: The one absolute import in the client that must point inside the add-on once bundled.
CODEC_IMPORT = ("from clients.python.codec import", "from .codec import")


def bundled_client():
    """``{name: source}`` of the client modules as they go into the add-on."""
    codec = (CLIENT / "codec.py").read_text()
    client = (CLIENT / "client.py").read_text()
    if CODEC_IMPORT[0] not in client:
        raise SystemExit(f"build.py: {CLIENT / 'client.py'} no longer has '{CODEC_IMPORT[0]}'; update build.py")
    client = client.replace(*CODEC_IMPORT)
    for name, source in (("client.py", client), ("codec.py", codec)):
        leftover = [line for line in source.splitlines() if "import" in line and "clients." in line]
        if leftover:
            raise SystemExit(f"build.py: {name} still imports from the repository: {leftover}")
    return {"client.py": client, "codec.py": codec}


def build(out):
    """Write the add-on zip to ``out`` and return its path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(PACKAGE.glob("*.py")):
            if path.name in ("client.py", "codec.py"):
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

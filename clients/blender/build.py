"""Build the Blender extension ``out/rigless_bridge.zip`` (Blender 4.2+: Install from Disk).

The zip holds, at its root, the ``rigless_bridge`` modules and ``blender_manifest.toml``; the
project's one Python client and wire codec as submodules (``client``, ``wire``, ``codec`` and
``errors``, from ``clients/python/client.py``, ``engine/wire/__init__.py``,
``engine/wire/codec.py`` and ``engine/errors.py``) with their imports made relative; and
pyzmq and msgpack as wheels (``wheels/``) for every platform of :data:`PLATFORMS` the package
index serves. The manifest in the zip lists those wheels (``wheels``) and the platforms they
cover (``platforms``), so Blender installs them: nothing is pip-installed at run time.

Wheels are downloaded once per platform with ``pip download`` into a cache
(``out/wheels/<platform tag>/``, never committed); ``--refresh`` downloads them again. A platform
the index has no wheels for is left out with a note; an index that cannot be reached fails the
build (:class:`WheelsUnavailable`) unless every platform is cached already.

Usage: ``python clients/blender/build.py [--out PATH] [--wheels DIR] [--refresh]``
"""

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
PACKAGE = HERE / "rigless_bridge"
MANIFEST = "blender_manifest.toml"
WHEEL_CACHE = REPO / "out" / "wheels"
#: Bundled module name -> (source file, the absolute imports it has and their relative form).
BUNDLED = {
    "client.py": (REPO / "clients" / "python" / "client.py",
                  (("from engine.wire.codec import", "from .codec import"), ("from engine.wire import", "from .wire import"))),
    "wire.py": (REPO / "engine" / "wire" / "__init__.py", ()),
    "codec.py": (REPO / "engine" / "wire" / "codec.py", (("from engine.errors import", "from .errors import"),)),
    "errors.py": (REPO / "engine" / "errors.py", ()),
}
#: What the add-on needs beyond Blender's own Python (which has numpy).
DEPENDENCIES = ("pyzmq", "msgpack")
#: Blender 4.2 to 5.0 run Python 3.11.
PYTHON_VERSION = "3.11"
#: pip platform tag -> the Blender platform it serves; the first is required (see :func:`fetch_wheels`).
PLATFORMS = {
    "manylinux_2_28_x86_64": "linux-x64",
    "manylinux_2_28_aarch64": "linux-arm64",
    "macosx_11_0_arm64": "macos-arm64",
    "macosx_10_15_x86_64": "macos-x64",
    "win_amd64": "windows-x64",
    "win_arm64": "windows-arm64",
}
REFERENCE = next(iter(PLATFORMS))


class WheelsUnavailable(Exception):
    """The package index could not be reached for wheels that are not cached yet."""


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


def _cached(folder):
    """The wheels in ``folder`` if every dependency has one there, else ``[]``."""
    wheels = sorted(folder.glob("*.whl")) if folder.is_dir() else []
    names = [w.name.lower() for w in wheels]
    return wheels if all(any(n.startswith(f"{d}-") for n in names) for d in DEPENDENCIES) else []


def _download(folder, tag):
    """Download the dependencies' wheels for ``tag`` into ``folder``: ``(wheels, pip's last error line)``.

    pip says "no matching distribution" both for a platform without wheels and for an index it
    cannot reach, so an empty result is judged by :func:`fetch_wheels`.
    """
    folder.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder.parent) as partial:  # a failed download leaves no cache
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
               "--only-binary=:all:", "--python-version", PYTHON_VERSION, "--platform", tag,
               "--dest", partial, *DEPENDENCIES]
        try:
            run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except subprocess.TimeoutExpired as exc:
            return [], f"pip download timed out after {exc.timeout:.0f} s"
        if run.returncode != 0:
            return [], (run.stderr.strip().splitlines() or ["pip download failed"])[-1]
        shutil.rmtree(folder, ignore_errors=True)
        Path(partial).rename(folder)
    return _cached(folder), ""


def fetch_wheels(cache=WHEEL_CACHE, refresh=False):
    """``{pip platform tag: [wheel paths]}`` for every platform of :data:`PLATFORMS` that has wheels.

    The first platform (Linux x86-64) is required: without its wheels the index is taken to be
    unreachable. Another platform without wheels is left out, with a note, once a fresh download
    of the first shows that the index answers.

    Raises
    ------
    WheelsUnavailable
        The package index cannot be reached for wheels that are not cached.
    """
    def fetch(tag):
        wheels = [] if refresh else _cached(Path(cache) / tag)
        return (wheels, "") if wheels else _download(Path(cache) / tag, tag)

    wheels, error = fetch(REFERENCE)
    if not wheels:
        raise WheelsUnavailable(_unreachable(REFERENCE, error))
    found, missing = {REFERENCE: wheels}, {}
    others = [tag for tag in PLATFORMS if tag != REFERENCE]
    with ThreadPoolExecutor(max_workers=len(others)) as pool:  # each pip download mostly waits on the index
        for tag, (wheels, error) in zip(others, pool.map(fetch, others)):
            if wheels:
                found[tag] = wheels
            else:
                missing[tag] = error
    if missing:
        with tempfile.TemporaryDirectory() as probe:
            reachable, error = _download(Path(probe) / REFERENCE, REFERENCE)
        if not reachable:
            raise WheelsUnavailable(_unreachable(REFERENCE, error))
    for tag in missing:
        print(f"build.py: the package index has no {tag} wheels of {' and '.join(DEPENDENCIES)} for Python "
              f"{PYTHON_VERSION}; {PLATFORMS[tag]} is left out", file=sys.stderr)
    return found


def _unreachable(tag, error):
    return (f"cannot download {' and '.join(DEPENDENCIES)} wheels for {tag}: the package index is unreachable "
            f"(pip: {error})")


def manifest(wheel_names, platforms):
    """The extension's manifest text with ``wheels`` and ``platforms`` added (before its tables)."""
    text = (PACKAGE / MANIFEST).read_text()
    if {"wheels", "platforms"} & set(tomllib.loads(text)):
        raise SystemExit(f"build.py: {PACKAGE / MANIFEST} must not set wheels or platforms; build.py adds them")
    head, bracket, tables = text.partition("\n[")
    added = ["wheels = [", *(f"  {json.dumps('./wheels/' + name)}," for name in wheel_names), "]",
             f"platforms = {json.dumps(platforms)}"]
    out = head.rstrip("\n") + "\n\n" + "\n".join(added) + "\n" + (bracket + tables if bracket else "")
    tomllib.loads(out)
    return out


def build(out, wheel_cache=WHEEL_CACHE, refresh=False):
    """Write the extension zip to ``out`` and return its path."""
    out = Path(out)
    wheels = fetch_wheels(wheel_cache, refresh)
    files = {w.name: w for tag in wheels for w in wheels[tag]}  # a universal2 wheel serves two platforms
    platforms = sorted({PLATFORMS[tag] for tag in wheels}, key=list(PLATFORMS.values()).index)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(MANIFEST, manifest(sorted(files), platforms))
        for path in sorted(PACKAGE.glob("*.py")):
            if path.name in BUNDLED:
                raise SystemExit(f"build.py: {path} would shadow the bundled client; remove it")
            z.write(path, path.name)
        for name, source in bundled_client().items():
            z.writestr(name, source)
        for name in sorted(files):
            z.write(files[name], f"wheels/{name}")
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "out" / "rigless_bridge.zip"))
    parser.add_argument("--wheels", default=str(WHEEL_CACHE), help="wheel cache folder (default out/wheels)")
    parser.add_argument("--refresh", action="store_true", help="download the wheels again")
    args = parser.parse_args(argv)
    try:
        print(build(args.out, args.wheels, args.refresh))
    except WheelsUnavailable as exc:
        raise SystemExit(f"build.py: {exc}. The extension bundles pyzmq and msgpack, so the build needs the "
                         "package index once (then out/wheels caches them).") from exc


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env bash
# Creates .venv-blender: Blender as a Python module (bpy from PyPI) for the Blender bridge tests.
# bpy 5.0.1 needs Python 3.11 and numpy < 2, so it is kept out of the main environment. Like a real
# Blender it has no pyzmq or msgpack: the bridge extension brings them as bundled wheels, and the
# tests check that those are what it imports.
# Idempotent: does nothing when bpy is already importable there. Never fails the build when bpy
# cannot be installed on this platform; tests/clients/test_blender.py then skips and says why.
set -u
cd "$(dirname "$0")/.."
VENV=${BLENDER_VENV:-.venv-blender}
PY=${BLENDER_PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
BPY_VERSION=5.0.1
STAMP="$VENV/.rigless-bpy-$BPY_VERSION-no-deps"
BLENDERS_OWN="import bpy, numpy, importlib.util as u; assert not (u.find_spec('zmq') or u.find_spec('msgpack'))"

if [ -f "$STAMP" ] && "$VENV/bin/python" -c "$BLENDERS_OWN" >/dev/null 2>&1; then
    exit 0
fi

if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV" || { echo "blender-venv: could not create $VENV with $PY" >&2; exit 0; }
fi
if bash scripts/install.sh "$VENV" "bpy==$BPY_VERSION" "numpy<2"; then
    "$VENV/bin/python" -m pip uninstall -q -y pyzmq msgpack >/dev/null 2>&1 || true  # left by older versions
    touch "$STAMP"
else
    echo "blender-venv: bpy==$BPY_VERSION could not be installed on this platform;" \
         "the Blender bridge tests will be skipped" >&2
fi
exit 0

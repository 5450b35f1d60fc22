#!/usr/bin/env bash
# Creates .venv-blender: Blender as a Python module (bpy from PyPI) for the Blender bridge tests.
# bpy 5.0.1 needs Python 3.11 and numpy < 2, so it is kept out of the main environment.
# Idempotent: does nothing when bpy is already importable there. Never fails the build when bpy
# cannot be installed on this platform; tests/test_blender.py then skips and says why.
set -u
cd "$(dirname "$0")/.."
VENV=${BLENDER_VENV:-.venv-blender}
PY=${BLENDER_PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
BPY_VERSION=5.0.1
STAMP="$VENV/.rigless-bpy-$BPY_VERSION"

if [ -f "$STAMP" ] && "$VENV/bin/python" -c "import bpy, zmq, msgpack, numpy" >/dev/null 2>&1; then
    exit 0
fi

if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV" || { echo "blender-venv: could not create $VENV with $PY" >&2; exit 0; }
fi
"$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
if "$VENV/bin/python" -m pip install -q "bpy==$BPY_VERSION" pyzmq msgpack "numpy<2"; then
    touch "$STAMP"
else
    echo "blender-venv: bpy==$BPY_VERSION could not be installed on this platform;" \
         "the Blender bridge tests will be skipped" >&2
fi
exit 0

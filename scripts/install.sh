#!/usr/bin/env bash
# install.sh VENV REQUIREMENT...: install into the virtual environment VENV with uv (fetched from
# PyPI into VENV by its pip; it downloads and unpacks in parallel, about a third of pip's time for
# this project), or with pip when uv cannot be had or fails. Nothing is byte-compiled here:
# setup.sh compiles .venv's beside the numba kernels; .venv-blender's compiles as its single
# Blender process at a time loads it.
set -uo pipefail
venv=$1
shift
if "$venv/bin/python" -m pip install -q uv >/dev/null 2>&1 \
   && "$venv/bin/uv" pip install -q --python "$venv/bin/python" "$@"; then
    exit 0
fi
echo "install: uv unavailable or failed, installing with pip" >&2
"$venv/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
exec "$venv/bin/python" -m pip install -q --no-compile "$@"

#!/usr/bin/env bash
# install.sh VENV REQUIREMENT...: install into the virtual environment VENV with uv (fetched from
# PyPI into VENV by its pip; it downloads in parallel and byte-compiles on every core, about half
# pip's time for this project), or with pip when uv cannot be had or fails.
set -uo pipefail
venv=$1
shift
if "$venv/bin/python" -m pip install -q uv >/dev/null 2>&1 \
   && "$venv/bin/uv" pip install -q --python "$venv/bin/python" --compile-bytecode "$@"; then
    exit 0
fi
echo "install: uv unavailable or failed, installing with pip" >&2
"$venv/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
exec "$venv/bin/python" -m pip install -q "$@"

#!/usr/bin/env bash
# Set up rigless on Debian/Ubuntu: system libraries (when root), .venv, the project and its
# test extras. Called by `make`; safe to re-run. Prints what to install by hand when apt is
# not usable, and then falls back to cholespy/scipy so the library still works.
set -euo pipefail
cd "$(dirname "$0")/.."

# CHOLMOD; Open3D (import, and offscreen rendering on the CPU through Vulkan/llvmpipe);
# the X11/GL client libraries bpy (Blender as a module, for the bridge tests) links against;
# Chromium, the browser the review page's tests drive headless (tests/clients/test_review.py), and
# Node.js with npm where the machine has none, for the page's three.js; g++ and the Python
# headers, which the FBX and meshopt readers (pyufbx, meshoptimizer) build with.
PACKAGES="libsuitesparse-dev libusb-1.0-0 libgomp1 libvulkan1 mesa-vulkan-drivers \
libx11-6 libxrender1 libxfixes3 libxi6 libxkbcommon0 libxext6 libsm6 libgl1 chromium g++ python3-dev"
command -v node >/dev/null && command -v npm >/dev/null || PACKAGES="$PACKAGES nodejs npm"
missing=""
for p in $PACKAGES; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "setup: installing system packages:$missing"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
    elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then
        echo "setup: installing system packages with sudo:$missing"
        sudo apt-get update -qq
        sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
    else
        echo "setup: cannot install system packages (not root, no sudo). Please run:"
        echo "    sudo apt-get install$missing"
        echo "setup: continuing without them: the solver falls back to cholespy, rendering may not work"
    fi
fi

# The review page's viewer (three.js) and the browser driver of its tests (playwright-core, which
# drives the system Chromium: its own browser download cannot work offline), served and run from
# out/review/ (clients/review/server.py's ASSETS); git ignores out/.
REVIEW_NPM="three@0.187.0 playwright-core@1.66.1"
if command -v npm >/dev/null; then
    for spec in $REVIEW_NPM; do
        if [ ! -f "out/review/node_modules/${spec%@*}/package.json" ]; then
            echo "setup: installing the review page's npm packages into out/review: $REVIEW_NPM"
            mkdir -p out/review
            npm install --prefix out/review --no-audit --no-fund --loglevel=error $REVIEW_NPM >/dev/null \
                || echo "setup: npm install failed: rigless review cannot show clips in 3D, its tests skip"
            break
        fi
    done
else
    echo "setup: no npm: rigless review cannot show clips in 3D (install nodejs and npm, then re-run)"
fi

PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
extras="test"
if dpkg-query -W -f='${Status}' libsuitesparse-dev 2>/dev/null | grep -q "install ok installed"; then
    extras="test,cholmod"
fi
# The readers that build from source (FBX, meshopt-compressed glTF) come along where a C++
# compiler is; without one, or if they fail to build, those files are refused with what to do.
if command -v g++ >/dev/null && bash scripts/install.sh .venv -e ".[$extras,fbx,meshopt]"; then
    extras="$extras,fbx,meshopt"
else
    bash scripts/install.sh .venv -e ".[$extras]"
fi
echo "setup: .venv ready (extras: $extras); compiling the numba kernels and the bytecode once"
# Bytecode for site-packages, beside the kernels' compilation: the suite's concurrent processes
# would otherwise each compile what they import (26 s of CPU against 16 s for all of it here).
# Left out: test suites and the parts of Open3D's notebook stack that nothing here imports.
UNUSED='/(tests?|plotly|IPython|setuptools|jedi|parso|nbformat|flask)/'
.venv/bin/python -m compileall -q -j 0 -x "$UNUSED" .venv/lib >/dev/null 2>&1 &
bytecode=$!
env -u PYTHONDONTWRITEBYTECODE .venv/bin/python scripts/warm.py || { kill $bytecode 2>/dev/null; exit 1; }
wait $bytecode || true   # bytecode only saves time

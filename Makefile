# The two commands a newcomer needs: `make demo` and `make test`. Both set everything up first.
VENV := .venv
STAMP := $(VENV)/.rigless-installed
export EGL_PLATFORM ?= surfaceless
export OPEN3D_CPU_RENDERING ?= true

.PHONY: demo test setup bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh scripts/install.sh
	bash scripts/setup.sh
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/python scripts/demo.py

# The suite starts a few hundred Python processes (engines, render and batch workers): they may
# write bytecode, even where PYTHONDONTWRITEBYTECODE is set, so the project is compiled once,
# not once per process.
PYTEST := env -u PYTHONDONTWRITEBYTECODE $(VENV)/bin/python -m pytest -q

# Blender's environment installs while the main one is set up, and the bridge extension's
# bundled wheels download into out/wheels (its build test then finds them there); then the
# suite runs on every core (at most 4), each test module kept on one worker and handed out in
# the order tests/conftest.py gives (the slowest modules first), and then, alone, the tests
# that time latency (marked serial). The ten slowest tests are listed, to see where a slow run went.
test:
	@mkdir -p out; (bash scripts/blender-venv.sh; python3 clients/blender/build.py >out/wheels.log 2>&1 || \
	echo "make test: fetching the Blender extension's wheels failed (out/wheels.log); its test will retry") & \
	blender=$$!; \
	$(MAKE) -s --no-print-directory setup; rc=$$?; wait $$blender; exit $$rc
	@$(PYTEST) -n auto --maxprocesses 4 --dist loadscope --no-loadscope-reorder --durations 10 -m "not serial"; rc=$$?; \
	if [ $$rc = 0 ]; then $(PYTEST) -m serial tests; rc=$$?; fi; \
	if [ $$rc = 5 ]; then echo "make test: pytest collected no tests, which counts as a failure"; fi; \
	exit $$rc

bench: $(STAMP)
	$(VENV)/bin/python bench/deform.py

clean:
	rm -rf $(VENV) .venv-blender out .pytest_cache

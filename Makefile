# The two commands a newcomer needs: `make demo` and `make test`. Both set everything up first.
VENV := .venv
STAMP := $(VENV)/.rigless-installed
export EGL_PLATFORM ?= surfaceless
export OPEN3D_CPU_RENDERING ?= true

.PHONY: demo test setup bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/python scripts/demo.py

test: $(STAMP)
	@bash scripts/blender-venv.sh
	@$(VENV)/bin/python -m pytest -q; rc=$$?; \
	if [ $$rc = 5 ]; then echo "make test: pytest collected no tests, which counts as a failure"; fi; \
	exit $$rc

bench: $(STAMP)
	$(VENV)/bin/python bench/deform.py

clean:
	rm -rf $(VENV) .venv-blender out .pytest_cache

# One virtualenv in .venv holds everything; the stamp re-installs when the pins or the package change.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: install demo lint test test-slow bench clean

$(STAMP): requirements.txt pyproject.toml
	@echo "targo: creating $(VENV) and installing the pinned packages of requirements.txt (torch, Open3D,"
	@echo "targo: PyBullet, rerun...: about 1.5-3 minutes on 2 cores, quiet while pip works)"
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --disable-pip-version-check -q -r requirements.txt
	$(VENV)/bin/pip install --disable-pip-version-check -q --no-deps -e .
	@echo "targo: installed; the command is $(VENV)/bin/targo"
	touch $@

install: $(STAMP)

# The main job: three simulated trials at the hard level, recorded for review in rerun.
demo: $(STAMP)
	$(VENV)/bin/targo run-trial --level hard --trials 3 --protocol demo --seed 0
	$(VENV)/bin/targo protocol report --protocol demo

# ruff's lint rules and its formatter (pyproject [tool.ruff]), then mypy on every package with check_untyped_defs
# (pyproject [tool.mypy]); the layer contract is a test (tests/repository/test_layers.py)
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/python scripts/typecheck.py

# One pytest-xdist worker more than the cores: many tests wait on a subprocess, a browser or a sleep, and a
# third worker fills those gaps (benchmarks/suite_time.py measures the result)
WORKERS ?= $(shell echo $$(( $$(nproc) + 1 )))

test: lint
	$(PY) -m pytest -q -m "not slow" -n $(WORKERS) --dist worksteal --durations=25

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow -n $(WORKERS) --dist worksteal

bench: $(STAMP)
	$(PY) benchmarks/cli_startup.py
	$(PY) benchmarks/trial_stages.py
	$(PY) benchmarks/planning_latency.py
	$(PY) benchmarks/occlusion_estimate.py --scenes 50
	$(PY) benchmarks/calibration_accuracy.py

clean:
	rm -rf $(VENV) .pytest_cache

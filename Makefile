# make run | make test | make figures | make ui. Each sets up what it needs first;
# set-up is skipped when pyproject.toml and platform/setup_system.sh are unchanged.
VENV := .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
INSTALLED := $(VENV)/.installed
SYSTEM_OK := $(VENV)/.system-ok
# make run's job: SAC on the CPU insertion tier, ~10 min on 2 cores (README "CPU tier"); RUN_ARGS
# replaces it, ARGS adds to it (e.g. ARGS=resume=never).
RUN_ARGS ?= env=insertion method=sac budget=cpu_tier
FIGURE_ARGS := $(if $(EXPERIMENT),--experiment $(EXPERIMENT)) $(if $(TRACKING_URI),--tracking-uri $(TRACKING_URI)) $(if $(OUT),--out $(OUT))

.PHONY: setup run test figures ui clean

setup: $(SYSTEM_OK)

$(INSTALLED): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e .
	touch $@

$(SYSTEM_OK): $(INSTALLED) platform/setup_system.sh
	bash platform/setup_system.sh $(PY)
	touch $@

run: setup
	$(PY) -m platform.run $(RUN_ARGS) $(ARGS)

test: setup
	$(PY) -m pytest -q -n auto --maxprocesses 2 --dist loadfile --durations=25 $(PYTEST_ARGS)  # a module per worker; the slowest tests: CI must stay under 40 min

figures: setup
	$(PY) -m platform.report $(FIGURE_ARGS)

ui: setup
	$(VENV)/bin/mlflow ui --backend-store-uri sqlite:///$(CURDIR)/mlruns/mlflow.db --port 5000

clean:
	rm -rf outputs multirun reports/figures

# make run | make test | make figures | make ui | make server. Each sets up what it needs first;
# set-up is skipped when pyproject.toml and platform/setup_system.sh are unchanged.
VENV := .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
INSTALLED := $(VENV)/.installed
SYSTEM_OK := $(VENV)/.system-ok
# make run's job: CG-THWM on the CPU insertion tier, ~10 min on 2 cores (docs/cpu_tier.md); RUN_ARGS
# replaces it, ARGS adds to it (e.g. ARGS=resume=never).
RUN_ARGS ?= env=insertion budget=cpu_tier
# make server: an MLflow tracking server for jobs on other machines or many at once (jobs log to it
# with tracking.uri=http://HOST:PORT); artifacts are stored by it and served through it.
HOST ?= 127.0.0.1
PORT ?= 5000
SERVER_STORE ?= $(CURDIR)/mlruns/server
BACKEND_STORE ?= sqlite:///$(SERVER_STORE)/mlflow.db
FIGURE_ARGS := $(if $(EXPERIMENT),--experiment $(EXPERIMENT)) $(if $(TRACKING_URI),--tracking-uri $(TRACKING_URI)) $(if $(OUT),--out $(OUT)) $(if $(METRIC),--metric $(METRIC)) $(if $(TIER),--tier $(TIER))

.PHONY: setup run test figures ui server clean

setup: $(SYSTEM_OK)

$(INSTALLED): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $@

$(SYSTEM_OK): $(INSTALLED) platform/setup_system.sh
	bash platform/setup_system.sh $(PY)
	touch $@

run: setup
	$(PY) -m platform.run $(RUN_ARGS) $(ARGS)

test: setup
	$(PY) -m pytest -q -n auto --maxprocesses 2 --dist loadfile --no-loadscope-reorder --durations=25 $(PYTEST_ARGS)  # a module per worker, in collection order; the slowest tests: CI must stay under 40 min

figures: setup
	$(PY) -m platform.report $(FIGURE_ARGS)

ui: setup  # the embedded store (mlruns/mlflow.db), read-only use: browse while jobs write to it
	$(VENV)/bin/mlflow ui --backend-store-uri sqlite:///$(CURDIR)/mlruns/mlflow.db --host $(HOST) --port $(PORT)

server: setup  # one worker: enough for tens of jobs logging in batches; no job-execution backend
	mkdir -p $(SERVER_STORE)
	MLFLOW_SERVER_ENABLE_JOB_EXECUTION=false $(VENV)/bin/mlflow server --host $(HOST) --port $(PORT) --workers 1 \
		--backend-store-uri $(BACKEND_STORE) --artifacts-destination $(SERVER_STORE)/artifacts

clean:
	rm -rf outputs multirun reports/figures

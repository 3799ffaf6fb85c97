# Robot-dynamics course: `make lab` opens the notebooks, `make test` runs every test.
# Both create the virtual environment .venv when it is missing. Override the
# interpreter with PYTHON=/path/to/python3.11 (make PYTHON=... or an env var).

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
VENV_CFG := $(VENV)/pyvenv.cfg
RUNTIME_STAMP := $(VENV)/.runtime-installed
DEV_STAMP := $(VENV)/.dev-installed

# jupyter refuses to start as root without --allow-root
ALLOW_ROOT := $(if $(filter 0,$(shell id -u)),--allow-root,)

# Tests run on TEST_JOBS processes (pytest-xdist; default one per core): tests/conftest.py keeps each test
# file on one process, but the few whose tests are independent, and starts the longest files first.
# Each notebook's cells stay on one process (--dist loadfile), in order, in one kernel.
TEST_JOBS ?= auto
XDIST := -n $(TEST_JOBS) --dist loadgroup

# The nbval run replaces pyproject's addopts (-o addopts=): its --doctest-modules
# would otherwise import any .py file placed beside the notebooks.
NBVAL_ARGS := -o addopts= --strict-markers --nbval-lax --nbval-current-env -n $(TEST_JOBS) --dist loadfile \
	--nbval-cell-timeout=300 --nbval-sanitize-with notebooks/nbval_sanitize.cfg \
	-p no:cacheprovider notebooks/

.PHONY: lab test test-fast test-unit test-notebooks venv clean help

help:
	@echo "make lab    open the course in JupyterLab (creates .venv when missing)"
	@echo "make test   run unit tests, doctests and all notebooks (installs the dev extra when needed)"
	@echo "make test-fast  unit tests and doctests without the slow ones and without notebooks (edit-test loop)"
	@echo "make clean  remove .venv and caches"

$(VENV_CFG):
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
		{ echo "error: $(PYTHON) is older than Python 3.11; use make PYTHON=python3.11" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip

venv: $(VENV_CFG)

$(RUNTIME_STAMP): pyproject.toml | $(VENV_CFG)
	@start=$$(date +%s); \
	$(BIN)/python -m pip install -e ".[lab]" && \
	$(BIN)/python -m course_lib warm && \
	touch $@ && \
	echo "[time] install runtime deps: $$(( $$(date +%s) - start )) s"

$(DEV_STAMP): pyproject.toml | $(VENV_CFG)
	@start=$$(date +%s); \
	$(BIN)/python -m pip install -e ".[dev]" && \
	$(BIN)/python -m course_lib warm && \
	touch $@ $(RUNTIME_STAMP) && \
	echo "[time] install dev deps: $$(( $$(date +%s) - start )) s"

# Saved notebooks keep the widgets' still fallbacks (viewer snapshots), not dead widget views.
LAB_ARGS := --ContentsManager.pre_save_hook=course_lib.viz.saving.pre_save_hook
# The server's informational log (a line per extension loaded) is left out, so that what it prints at
# start is the block with its address and token; warnings and errors still show.
LAB_LOG := --ServerApp.log_level=WARN --LabApp.log_level=WARN

lab: $(RUNTIME_STAMP)
	@echo "Starting JupyterLab. It opens in your browser; if it does not, open the address printed below"
	@echo "under 'Or copy and paste one of these URLs' (http://localhost:8888/lab?token=..., with its token)."
	@echo "Ctrl-C here stops the server."
	$(BIN)/jupyter lab $(ALLOW_ROOT) $(LAB_LOG) $(LAB_ARGS) notebooks

# Unit tests and doctests: testpaths and addopts come from pyproject.toml; the 30 slowest tests are listed
# at the end (where CI time goes).
# Exit code 5 (nothing collected) is a failure here: the suite can never be empty.
test-unit: $(DEV_STAMP)
	@start=$$(date +%s); status=0; \
	$(BIN)/python -m pytest $(XDIST) --durations=30 || status=$$?; \
	echo "[time] unit tests and doctests: $$(( $$(date +%s) - start )) s (exit $$status)"; \
	exit $$status

# The edit-test loop: no notebooks, no tests marked slow.
test-fast: $(DEV_STAMP)
	@start=$$(date +%s); status=0; \
	$(BIN)/python -m pytest $(XDIST) -m "not slow" || status=$$?; \
	echo "[time] fast unit tests and doctests: $$(( $$(date +%s) - start )) s (exit $$status)"; \
	exit $$status

# Notebooks through nbval. A notebooks/ folder without any .ipynb is skipped with a
# message; with notebooks present, exit code 5 means nbval collected nothing (for
# example the plugin is missing) and fails like any other error.
test-notebooks: $(DEV_STAMP)
	@start=$$(date +%s); status=0; \
	if ls notebooks/*.ipynb >/dev/null 2>&1; then \
		$(BIN)/python -m pytest $(NBVAL_ARGS) || status=$$?; \
	else \
		echo "no notebooks/*.ipynb: nbval skipped"; \
	fi; \
	echo "[time] notebooks (nbval): $$(( $$(date +%s) - start )) s (exit $$status)"; \
	exit $$status

# Runs both parts even when the first fails, then fails if either did.
test: $(DEV_STAMP)
	@status=0; \
	$(MAKE) --no-print-directory test-unit || status=1; \
	$(MAKE) --no-print-directory test-notebooks || status=1; \
	if [ $$status -eq 0 ]; then echo "make test: all passed"; else echo "make test: FAILED" >&2; fi; \
	exit $$status

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache
	find . -path ./.git -prune -o \( -name __pycache__ -o -name .ipynb_checkpoints -o -name '*.egg-info' \) -type d -prune -exec rm -rf {} +

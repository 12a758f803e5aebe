# Every target creates and uses the local virtual environment $(VENV) by itself.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
PROFILE ?= default

.PHONY: install test test-fast check benchmark clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

test: install
	$(BIN)/python -m pytest

test-fast: install
	$(BIN)/python -m pytest -m "not sim and not slow"

check: install
	$(BIN)/ruff check modbench tasks baselines tests
	$(BIN)/ruff format --check modbench tasks baselines tests
	$(BIN)/mypy

benchmark: install
	@echo "make benchmark: NOT IMPLEMENTED YET - the experiment runner (issue 5) has not landed." >&2
	@echo "Available now: '$(BIN)/modbench tasks', '$(BIN)/modbench check TASK', '$(BIN)/modbench perf adapters'." >&2
	@exit 1

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache

# Every target creates and uses the local virtual environment $(VENV) by itself.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
PROFILE ?= default
# make benchmark and make regress train with one worker per core (modbench run alone leaves one
# core free); make test runs the test files on as many pytest-xdist workers
WORKERS ?= $(shell nproc 2>/dev/null || echo 2)

.PHONY: install browser test test-fast check benchmark regress regress-reference clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

PYTEST := $(BIN)/python -m pytest -n $(WORKERS) --dist loadfile --durations=15

# The report's browser test renders the HTML in Debian's Chromium, and a PDF test renders pages
# with poppler's pdftoppm: installed here when missing and this runs as root with apt-get (as CI
# does; a failed install fails the target); elsewhere those tests say what they need and skip.
BROWSER_PACKAGES := chromium poppler-utils fonts-dejavu-core
browser:
	@if command -v chromium >/dev/null && command -v pdftoppm >/dev/null; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  echo "installing $(BROWSER_PACKAGES) for the report's browser and PDF tests"; \
	  apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q \
	    --no-install-recommends $(BROWSER_PACKAGES) >/dev/null; \
	else echo "chromium or pdftoppm missing (installing them needs root and apt-get): the report's browser and PDF-page tests skip"; fi

test: install browser
	$(PYTEST)

test-fast: install
	$(PYTEST) -m "not sim and not slow"

check: install
	$(BIN)/ruff check modbench tasks baselines tests tools
	$(BIN)/ruff format --check modbench tasks baselines tests tools
	$(BIN)/mypy

# The matrix of the profile (default: thesis Scenarios 1 and 2) into results/$(PROFILE); finished
# runs are skipped, so an interrupted benchmark goes on where it stopped. Then the report
# (report.html, report.pdf, metrics.json, tables.md in the same folder), written even when some runs failed:
# it names them; the target then still fails with the runner's status.
benchmark: install
	$(BIN)/modbench run $(PROFILE) --results results/$(PROFILE) --workers $(WORKERS); status=$$?; \
	$(BIN)/modbench report results/$(PROFILE) && exit $$status

# The CI regression gate: the ci profile's transfer metrics against the committed reference.
GATE_REFERENCE := reports/reference/gate/ci.json
regress: install
	$(BIN)/modbench regress --profile ci --reference $(GATE_REFERENCE) --results results/ci --workers $(WORKERS)

# Rewrite the gate's reference from a fresh run of the ci profile (its command is recorded in it).
regress-reference: install
	rm -rf results/gate-reference
	$(BIN)/modbench regress --profile ci --reference $(GATE_REFERENCE) --results results/gate-reference --update-reference

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache

# --- fidelity of the DDPG+HER learner; results committed under reports/reference/fidelity, each a
# matrix (its file says the protocol); finished runs are skipped: remove a run's folder to redo it
FIDELITY := reports/reference/fidelity
.PHONY: fidelity-reach fidelity-push fidelity-summary
fidelity-reach: install
	$(BIN)/modbench run $(FIDELITY)/reach.toml --results $(FIDELITY)/reach --workers 1

fidelity-push: install
	$(BIN)/modbench run $(FIDELITY)/push.toml --results $(FIDELITY)/push --workers $(WORKERS)

fidelity-summary: install
	$(BIN)/modbench fidelity $(FIDELITY)

# --- the shipped module repository: M-DDPG from scratch on the source tasks, its modules saved
# into modbench/mddpg/shipped_modules; each a matrix under reports/reference/pretrain (its file says
# the budget); finished runs are skipped: remove a run's folder to train (and save) it again
PRETRAIN := reports/reference/pretrain
.PHONY: pretrain pretrain-metaworld
pretrain: install
	$(BIN)/modbench run $(PRETRAIN)/pretrain-reach.toml --results $(PRETRAIN)/reach --workers 1
	$(BIN)/modbench run $(PRETRAIN)/pretrain-fetch.toml --results $(PRETRAIN)/fetch --workers 1
	$(MAKE) pretrain-metaworld

# Reach modules of the other two simulators, in the shipped repository, so that a cross-simulator
# scenario has its sources out of the box: up to 20 epochs of 10 cycles, stopping at 0.9 test
# success (ddpg_her needed 16,000-48,000 steps on Meta-World reach-v3). The committed scenario
# xsim-mw-reach-to-fetch-push keeps reading its own copy (reports/reference/crosssim/modules).
pretrain-metaworld: install
	$(BIN)/modbench run $(PRETRAIN)/pretrain-xsim.toml --results $(PRETRAIN)/xsim --workers 1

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

# --- fidelity of the DDPG+HER learner; results committed under reports/reference/fidelity
FIDELITY := reports/reference/fidelity
.PHONY: fidelity-reach fidelity-push fidelity-summary
fidelity-reach: install
	for seed in 0 1 2; do for agent in ddpg_her sb3_ddpg_her; do \
	  rm -rf $(FIDELITY)/reach/$$agent-seed$$seed; \
	  $(BIN)/modbench train --agent $$agent --task modbench/FetchReach-v0 --epochs 2 --cycles 10 \
	    --seed $$seed --out $(FIDELITY)/reach/$$agent-seed$$seed || exit 1; done; done

fidelity-push: install
	for seed in 0 1; do \
	  rm -rf $(FIDELITY)/push/ddpg_her-seed$$seed $(FIDELITY)/push/sb3_ddpg_her-seed$$seed; \
	  $(BIN)/modbench train --agent ddpg_her --task modbench/FetchPush-v0 --epochs 100 --stop-at-success 0.5 \
	    --seed $$seed --out $(FIDELITY)/push/ddpg_her-seed$$seed || exit 1; \
	  $(BIN)/modbench train --agent sb3_ddpg_her --task modbench/FetchPush-v0 --epochs 20 \
	    --seed $$seed --out $(FIDELITY)/push/sb3_ddpg_her-seed$$seed || exit 1; done

fidelity-summary: install
	$(BIN)/modbench fidelity $(FIDELITY)

# --- the shipped module repository: M-DDPG from scratch on the thesis' source tasks
SHIPPED := modbench/mddpg/shipped_modules
PRETRAIN := reports/reference/pretrain
PRETRAIN_EPOCHS ?= 3
.PHONY: pretrain
pretrain: install
	rm -rf $(PRETRAIN)/ToyReach-v0 $(PRETRAIN)/FetchReach-v0 $(PRETRAIN)/FetchPush-v0 $(PRETRAIN)/FetchPickAndPlace-v0
	$(BIN)/modbench train --agent mddpg --task modbench/ToyReach-v0 --epochs 5 --cycles 10 --seed 0 \
	  --set transfer=none --set save_to=$(SHIPPED) --out $(PRETRAIN)/ToyReach-v0
	$(BIN)/modbench train --agent mddpg --task modbench/FetchReach-v0 --epochs 5 --cycles 10 --seed 0 \
	  --set transfer=none --set save_to=$(SHIPPED) --out $(PRETRAIN)/FetchReach-v0
	for task in FetchPush-v0 FetchPickAndPlace-v0; do \
	  $(BIN)/modbench train --agent mddpg --task modbench/$$task --epochs $(PRETRAIN_EPOCHS) --seed 0 \
	    --set transfer=none --set save_to=$(SHIPPED) --out $(PRETRAIN)/$$task || exit 1; done
	$(MAKE) pretrain-metaworld

# Reach modules of the other two simulators, in the shipped repository, so that a cross-simulator
# scenario has its sources out of the box: up to 20 epochs of 10 cycles, stopping at 0.9 test
# success (ddpg_her needed 16,000-48,000 steps on Meta-World reach-v3). The committed scenario
# xsim-mw-reach-to-fetch-push keeps reading its own copy (reports/reference/crosssim/modules).
.PHONY: pretrain-metaworld pretrain-robosuite
pretrain-metaworld: install
	rm -rf $(PRETRAIN)/MetaWorldReach-v0 $(SHIPPED)/MetaWorldReach-v0.reach.seed0
	$(BIN)/modbench train --agent mddpg --task modbench/MetaWorldReach-v0 --epochs 20 --cycles 10 --seed 0 \
	  --stop-at-success 0.9 --set transfer=none --set save_to=$(SHIPPED) --out $(PRETRAIN)/MetaWorldReach-v0
	$(MAKE) pretrain-robosuite

pretrain-robosuite: install
	rm -rf $(PRETRAIN)/RobosuiteReach-v0 $(SHIPPED)/RobosuiteReach-v0.reach.seed0
	$(BIN)/modbench train --agent mddpg --task modbench/RobosuiteReach-v0 --epochs 20 --cycles 10 --seed 0 \
	  --stop-at-success 0.9 --set transfer=none --set save_to=$(SHIPPED) --out $(PRETRAIN)/RobosuiteReach-v0

# Set-up is part of every target: the first run creates .venv and installs
# pherocom (editable) with its test and cluster extras; later runs reuse it.
# `kernels` compiles the mass engine's paper path ahead of time for the current
# sources (world/aot_build.py; nothing when current, docs/mass.md: its cost): runs then
# skip numba's start-up, and use the JIT whenever the build is missing or stale.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: kernels demo test test-slow test-study tune-study docs bench bench-swarm reproduce clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test,cluster,docs]'
	touch $(STAMP)

kernels: $(STAMP)
	$(BIN)/python -m pherocom.world.aot_build || true

# The main job: 3 robot processes, a pymunk world server and an embedded Zenoh
# router on loopback for 30 s; results and PNGs in runs/demo.
demo: $(STAMP) kernels
	$(BIN)/pherocom swarm --env E1 --robots 3 --strategies 552 --radius 6 --duration 30 --speedup 20 --out runs/demo

test: $(STAMP) kernels
	$(BIN)/python -m pytest -q

# The documentation site (README.md's pages in docs/) into site/; a broken link or page fails it.
docs: $(STAMP)
	$(BIN)/mkdocs build --strict --quiet

test-slow: $(STAMP) kernels
	$(BIN)/python -m pytest -q -m "slow and not study"

# The cross-engine check of issue 11 (20 swarm runs of 10,000 steps): its own command, not in CI.
test-study: $(STAMP) kernels
	$(BIN)/python -m pytest -q -m study

# The report section of issue 23: team size and beta tuned per environment (21 Optuna studies,
# ~30-40 min on this 2-core box; resumable). Writes runs/tune-study/STUDY.md and its figure.
tune-study: $(STAMP) kernels
	$(BIN)/pherocom study tune --out runs/tune-study

bench: $(STAMP) kernels
	$(BIN)/pherocom bench

bench-swarm: $(STAMP) kernels
	$(BIN)/pherocom bench-swarm

reproduce: $(STAMP) kernels
	$(BIN)/pherocom reproduce --quick --out runs/reproduce

clean:
	rm -rf $(VENV) runs site build *.egg-info

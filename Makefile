# Quick start: `make demo` (the node graph on the bundled sample ride), `make test`.
# `make setup` is idempotent: stamp files in the venv skip work already done; an existing venv is
# only added to, never recreated (several people may be using it).
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
PIP_STAMP := $(VENV)/.biro-pip.stamp
IFACE_STAMP := $(VENV)/.biro-interfaces.stamp
IFACE_SRCS := $(wildcard src/biro_interfaces/msg/*.msg) src/biro_interfaces/CMakeLists.txt src/biro_interfaces/package.xml
DEMO_LOG ?= bags/sample_ride.log.gz
# the sample ride's route (bags/make_sample_route.py): with it the mpc and predictor nodes join the demo
DEMO_ROUTE ?= bags/sample_route.csv
DEMO_RATE ?= 10
DEMO_OUT ?= out/demo

export VENV PYTHON

.PHONY: setup demo test lint bench clean distclean sample docs

setup: $(IFACE_STAMP)

$(PIP_STAMP): pyproject.toml scripts/setup.sh
	scripts/setup.sh
	touch $@

$(IFACE_STAMP): $(PIP_STAMP) $(IFACE_SRCS) scripts/build_interfaces.sh
	scripts/build_interfaces.sh
	touch $@

# lint-imports: the import contract in pyproject.toml ([tool.importlinter]: layers, biro_core alone, no cycles)
test: setup
	$(VENV)/bin/ruff check src tests bench scripts
	$(VENV)/bin/lint-imports --no-cache
	$(PY) -m pytest -q

lint: setup
	$(VENV)/bin/ruff check src tests bench scripts
	$(VENV)/bin/lint-imports --no-cache

demo: setup
	$(PY) -m biro_bringup.demo --log $(DEMO_LOG) --route $(DEMO_ROUTE) --rate $(DEMO_RATE) --out $(DEMO_OUT) $(if $(DEMO_VIEW),--view)

# Regenerate the bundled sample ride (the simulated paper route as a candump log, deterministic).
sample: setup
	$(VENV)/bin/biro simulate --cycle paper-route --seed 0 --csv out/sample_ride.csv --can out/sample_ride.log
	gzip -9 -n -c out/sample_ride.log > bags/sample_ride.log.gz

bench: setup
	$(PY) bench/bench_graph.py

# Every figure under docs/img and every number the docs quote, from the commands they describe
# (scripts/make_docs.py; a few minutes). DOCS_STEPS=walkthrough,catalog,breakdown,elevation,matrix,detection,real
docs: setup
	$(PY) scripts/make_docs.py $(if $(DOCS_STEPS),--steps $(DOCS_STEPS))

clean:
	rm -rf build out

distclean: clean
	rm -rf $(VENV)

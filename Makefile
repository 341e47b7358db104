# The two commands of the README: `make demo` (the main job) and `make test` (the whole suite).
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup demo console test bench clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(VENV)/bin/dearllava demo --out outputs/demo

console: setup
	$(VENV)/bin/dearllava console

test: setup
	$(PY) -m pytest -n 2 -q tests

bench: setup
	@for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) outputs .pytest_cache

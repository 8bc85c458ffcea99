# The two commands: `make demo` (set up, then the demo) and `make test` (set up, then the tests).
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test bench lock clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(BIN)/latte-ros demo

test: setup
	$(BIN)/python -m pytest -q -p no:cacheprovider tests

bench: setup
	$(BIN)/python benchmarks/bench_msgs.py

clean:
	rm -rf build $(VENV) *.egg-info

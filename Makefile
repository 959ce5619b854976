# hipwalk: the two commands are `make test` and `make demo` (see README).
SHELL := /bin/bash
.PHONY: setup test clean

setup:
	@scripts/setup.sh

test: setup
	@scripts/run_tests.sh

clean:
	rm -rf build install log .venv

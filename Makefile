# hipwalk: the two commands are `make test` and `make demo` (see README).
SHELL := /bin/bash
.PHONY: setup test demo clean

setup:
	@scripts/setup.sh

test: setup
	@scripts/run_tests.sh

clean:
	rm -rf build install log .venv

# The README's main command: the average walk in the simulator for 10 s, metrics printed.
demo: setup
	@source scripts/env.sh && install/hipwalk_bringup/lib/hipwalk_bringup/bringup --gait average --duration 10

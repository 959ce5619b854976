# hipwalk: the two commands are `make test` and `make demo` (see README).
SHELL := /bin/bash
.PHONY: setup test test-hil demo clean

setup:
	@scripts/setup.sh

test: setup
	@scripts/run_tests.sh

# Hardware-in-the-loop fault tests with the emulator on the wall clock (tests/realtime: a
# quiet machine). Their host-lockstep twins (tests/test_hil.py) are in make test.
test-hil: setup
	@source scripts/env.sh && python -m pytest -ra tests/realtime

clean:
	rm -rf build install log .venv

# The README's main command: the paper's three gaits (stroll, average, brisk) in the
# simulator, 10 s each, lockstep, one leg; a bag of each and the report of all three
# (figures and one table) in out/experiments/<date>/; prints each gait's and the joint table.
demo: setup
	@source scripts/env.sh && install/hipwalk_bringup/lib/hipwalk_bringup/experiments

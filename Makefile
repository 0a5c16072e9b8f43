# The two commands of the README: `make demo` and `make test`. Both run the set-up first
# (deploy/setup.sh is idempotent and quick when nothing changed).
VENV ?= .venv
export LFD_VENV := $(VENV)

.PHONY: setup demo test bench clean-logs
setup:
	bash deploy/setup.sh

demo: setup
	$(VENV)/bin/lfd demo

test: setup
	$(VENV)/bin/python -m pytest -q -ra

bench:
	bash deploy/setup.sh --bench
	$(VENV)/bin/lfd bench bus

clean-logs:
	rm -rf logs

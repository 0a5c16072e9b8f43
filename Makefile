# The two commands of the README: `make demo` and `make test`. Both run the set-up first
# (deploy/setup.sh is idempotent and quick when nothing changed).
VENV ?= .venv
export LFD_VENV := $(VENV)

.PHONY: setup demo test compose-test bench clean-logs
setup:
	bash deploy/setup.sh

demo: setup
	$(VENV)/bin/lfd demo

test: setup
	$(VENV)/bin/python -m pytest -q -ra

# The stack in containers, for real (about 30 min the first time, so `make test` skips it): a local base image (debootstrap),
# the image, `docker compose up`, one demonstration taught from the host, the recording and the
# Rerun view checked on the bind mount, `docker compose down`. Starts dockerd if none runs.
compose-test: setup
	LFD_COMPOSE_TEST=1 $(VENV)/bin/python -m pytest -q -ra -s tests/deploy/test_compose_stack.py

bench:
	bash deploy/setup.sh --bench
	$(VENV)/bin/lfd bench bus

clean-logs:
	rm -rf logs

# Two commands set everything up on a fresh machine: `make sim` and `make test`.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed

.PHONY: setup test sim bench lint vcan soak robust faults clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

test: setup
	$(VENV)/bin/ruff check .
	$(VPY) -m pytest -q

sim: setup
	$(VENV)/bin/boom-sim compare --scenario lab --report out/lab --json out/lab.json
	$(VENV)/bin/boom-sim compare --scenario field --report out/field --json out/field.json

bench: setup
	$(VPY) -m host_tools.bench --json bench.json

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy firmware hal

vcan:
	@if ! modprobe vcan 2>/dev/null; then \
	  echo "make vcan: this kernel has no CAN support (modprobe vcan failed)."; \
	  echo "Use the embedded default (python-can 'virtual') or python-can-remote; see README."; exit 1; fi
	@ip link show vcan0 >/dev/null 2>&1 || ip link add dev vcan0 type vcan
	ip link set up vcan0
	@echo "vcan0 is up: use --can 'interface=socketcan,channel=vcan0'"

robust: setup
	$(VPY) -m host_tools.robust --param-error 0.3 --seeds 1-10 --json out/robust.json

faults: setup
	$(VENV)/bin/boom-sim faults --json out/faults.json

soak: setup
	$(VPY) -m host_tools.soak --minutes $${MINUTES:-30} --json out/soak.json

clean:
	rm -rf out bench.json .pytest_cache .ruff_cache .mypy_cache

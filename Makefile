# Two commands set everything up on a fresh machine: `make sim` and `make test`.
# The interpreter .venv is made from (PY=... overrides): the distribution's /usr/bin/python3 where it is
# 3.11+ with venv and ensurepip (Debian: python3-venv), else python3 from PATH. Debian's interpreter has
# libpython linked in (pyenv's --enable-shared build calls it through a shared library): the suite took
# 257 s there against 285 s on pyenv's 3.11.7 on this 2-core box, same results. A .venv already made stays (rm -rf .venv to make it anew).
ifeq ($(origin PY),undefined)
PY := $(shell for p in /usr/bin/python3 python3; do $$p -c 'import sys, venv, ensurepip; \
        sys.exit(sys.version_info < (3, 11))' 2>/dev/null && { echo $$p; exit 0; }; done; echo python3)
endif
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed

.PHONY: setup test test-vcan sim bench lint vcan soak robust faults ident-sweep clean arm equiv ranges \
        doc-blocks dist-smoke ident-advice ident-sil campaign campaign-proof lib heldout replay-equiv divide fixedpoint faults-all faults-doc states

setup: $(STAMP)

$(STAMP): pyproject.toml setup.py
	@test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip "setuptools>=77" wheel
	$(VPY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

# Two workers (this box has 2 cores); every test is deterministic, so the split does not change results.
# loadgroup: a module sharing one cache of SIL runs stays on one worker; no reorder: the collection order
# (tests/conftest.py puts the longest work first) is the queue order.
test: setup
	$(VENV)/bin/ruff check .
	$(VPY) -m pytest -q -n $${JOBS:-2} --dist loadgroup --no-loadscope-reorder

# The SocketCAN tests (marked vcan) on a real kernel: directly where vcan0 exists, otherwise inside
# user-mode Linux (tools/uml/run-in-uml.sh boots a kernel with can, can-raw, can-bcm and vcan0).
# VCAN_MARK selects a subset (a pytest -m expression), e.g. VCAN_MARK='vcan and not flood'.
VCAN_MARK ?= vcan
test-vcan: setup
	@if [ -e /sys/class/net/vcan0 ]; then \
	  $(VPY) -m pytest -q -m "$(VCAN_MARK)" -p no:cacheprovider; \
	elif [ -x /usr/bin/linux.uml ]; then \
	  tools/uml/run-in-uml.sh -v $(VPY) -m pytest -q -m "$(VCAN_MARK)" -p no:cacheprovider; \
	else \
	  echo "make test-vcan: no vcan0 here and no user-mode Linux to make one:"; \
	  echo "  apt-get install user-mode-linux   (or, on a kernel with CAN: sudo make vcan)"; exit 2; fi

# exit 1 is a failed quality verdict (printed in the table and the report: e.g. field RFC-i's limit cycle at
# its inherited gains); make sim shows it and succeeds; a usage error (2) or a run fault (3) fails
sim: setup
	$(VENV)/bin/boom-sim compare --scenario lab --report out/lab --json out/lab.json; [ $$? -le 1 ]
	$(VENV)/bin/boom-sim compare --scenario field --report out/field --json out/field.json; [ $$? -le 1 ]

bench: setup
	$(VPY) -m host_tools.dev.perf --json bench.json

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

# issue 13's robustness sweep as a campaign (host_tools/sim/campaigns/robust.toml: 120 cells on Dask; RESUME=1
# after a kill); the report's verdicts are the targets. `boom-sim robust` still runs the same sweep serially.
robust: setup
	$(VENV)/bin/boom-sim campaign robust --out out/robust $(if $(RESUME),--resume,--fresh) \
	  $(if $(SCHEDULER),--scheduler $(SCHEDULER)) $(if $(WORKERS),--workers $(WORKERS))
	$(VENV)/bin/boom-sim campaign report out/robust

# issue 27: validation campaigns on Dask (docs/campaigns.md). CAMPAIGN=robust|heldout|faults_machines|identify|
# smoke or a spec file; WORKERS for the LocalCluster, SCHEDULER=tcp://HOST:PORT for a cluster. A killed run
# resumes (RESUME=1). The report (Markdown + HTML) goes beside the table.
CAMPAIGN ?= smoke
campaign: setup
	$(VENV)/bin/boom-sim campaign $(CAMPAIGN) --out out/campaign-$(notdir $(basename $(CAMPAIGN))) \
	  $(if $(RESUME),--resume,--fresh) $(if $(SCHEDULER),--scheduler $(SCHEDULER)) $(if $(WORKERS),--workers $(WORKERS))
	$(VENV)/bin/boom-sim campaign report out/campaign-$(notdir $(basename $(CAMPAIGN)))

# the runner's distributed promises (about 2 min here): SIGKILL half-way then --resume equals an
# uninterrupted run; LocalCluster vs a separately started `dask scheduler` + `dask worker`: equal tables
campaign-proof: setup
	OPENBOOM_CAMPAIGN_PROOF=1 $(VPY) -m pytest tests/test_campaign_dist.py -q -n 0 -p no:cacheprovider

# the whole C controller as a static library + headers (host, and arm-none-eabi when installed), every file
# compiled on its own with -Wpedantic -Werror, and boomctl-c (the Linux controller on SocketCAN): out/lib
lib: setup
	$(VPY) -m host_tools.dev.build_lib --out out/lib --json out/lib.json

# issue 28: commission every law by the one rule (host_tools/sim/commission.py: HELDOUT_BUDGET evaluations x
# 4 runs (lab: 2) x HELDOUT_CDUR s on seeds 1001-1002, the same for every law of a machine), then all of them
# on the held-out seeds 1-20 and the held-out excitations on every machine (lab, field, field24, compact15),
# one process; the README's tables from the results (host_tools/sim/readme_table.py). At the defaults
# (9 x 20 s, every field excitation) several hours of one core (a finished calibration in out/commission is
# reused: rm -rf out/commission for a fresh run); HELDOUT_EXCITATIONS=field (each machine's own
# terrain only), HELDOUT_BUDGET=6 HELDOUT_CDUR=15 is what docs/control_quality.md 5.9 ran (~1.5 h).
HELDOUT_LAWS ?= nrcdc flci rfci flc rfc vfpi
HELDOUT_MACHINES ?= field lab field24 compact15
HELDOUT_BUDGET ?= 9
HELDOUT_CDUR ?= 20
HELDOUT_DUR ?= 15
HELDOUT_EXCITATIONS ?=
heldout: setup sim
	mkdir -p out/commission
	set -e; for m in $(HELDOUT_MACHINES); do \
	  case $$m in lab) a="--scenario lab"; x=lab;; field) a="--scenario field"; x="$(HELDOUT_EXCITATIONS)";; \
	    *) a="--scenario field --plant $$m"; x="$(HELDOUT_EXCITATIONS)";; esac; \
	  for l in $(HELDOUT_LAWS); do [ -f out/commission/$${m}_$$l.toml ] || $(VENV)/bin/boom-sim commission $$a \
	    --law $$l --budget $(HELDOUT_BUDGET) --duration $(HELDOUT_CDUR) --out out/commission/$${m}_$$l.toml \
	    --json out/commission/$${m}_$$l.json; done; \
	  $(VENV)/bin/boom-sim commission --heldout $$a --law $$(echo $(HELDOUT_LAWS) | tr ' ' ,) --jobs 1 \
	    --duration $(HELDOUT_DUR) $${x:+--excitations $$(echo $$x | tr ' ' ,)} \
	    --gains $$(for l in $(HELDOUT_LAWS); do printf '%s=out/commission/%s_%s.toml,' $$l $$m $$l; done | sed 's/,$$//') \
	    --json out/commission/heldout_$$m.json; done
	$(VPY) -m host_tools.sim.readme_table $(foreach m,$(HELDOUT_MACHINES),--heldout out/commission/heldout_$(m).json)

# processor in the loop: the C core on a Cortex-M4F under QEMU vs the host build, bit for bit
# (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)
# (issue 25: every law through every mode, the bench law, every fault-matrix case; every output field; the
# M4-only mutants must be caught; --app: the whole C application, frames and bytes in, frames out, on every
# law's tour and a set of fault-matrix cases, frame for frame: host_tools/dev/app_pil.py)
arm: setup
	rm -rf out/pil
	$(VPY) -m host_tools.dev.pil --record out/pil/rec --work out/pil/work --mutants --compilers --app \
	    --coverage out/pil_coverage.txt --json out/pil.json
	$(VPY) -m host_tools.dev.cstatic --json out/cstatic.json

# issue 25's divide question: every binary32 division of the C core as a TI C28x does it (EINVF32 + two
# Newton steps, firmware/c/ob_fmath.c ob_div_c28x), closed loop: both scenarios' compare (Me, mu, sigma within
# 1 % of the IEEE C core, the same mode counts) and the whole fault matrix (the same reactions)
divide: setup
	$(VPY) -m host_tools.dev.divide --faults --work out/divide --json out/divide.json

# issue 25's fixed-point question: docs/fixedpoint.md, the bits every tick state would need in a Q-format,
# over the runs make arm recorded (out/pil/rec)
fixedpoint: setup
	@test -d out/pil/rec || { echo "make fixedpoint: run make arm first (it records out/pil/rec)"; exit 1; }
	$(VPY) -m host_tools.dev.fixedpoint out/pil/rec --out docs/fixedpoint.md --json out/fixedpoint.json

# issue 14's proof at full length: the whole fault matrix closed loop with each core (same reactions), both
# scenarios' full compare with each core (Me, mu, sigma within 1 %), every fault run's inputs through both
# cores. About 3.5 min on 2 cores; CI runs it (.ci/run). make test runs the shortened forms. The paper's table
# claims and the +-30 % parameter-error run (tests/test_sil.py, about 160 CPU s) run here, not in make test. Then the whole
# controller frame for frame (issue 24): every law's nominal run and every fault run replayed whole by both
# controllers (host_tools/dev/replay_equiv.py, boom-bench replay --whole).
equiv: setup
	$(VENV)/bin/boom-sim faults --core c --json out/faults_c.json
	$(VENV)/bin/boom-sim faults --core py --json out/faults_py.json
	for s in lab field; do for c in py c; do \
	  $(VENV)/bin/boom-sim compare --scenario $$s --controllers nrcdc,flc,rfc,vfpi,flci,rfci --core $$c \
	    --json out/compare_$${s}_$$c.json > /dev/null; rc=$$?; [ $$rc -le 1 ] || exit $$rc; done; done
	OPENBOOM_EQUIV_PROOFS=1 $(VPY) -m pytest -q -n $${JOBS:-2} --dist loadgroup -p no:cacheprovider tests/test_sil.py \
	    -k "claims or parameter_error"
	$(VPY) -m host_tools.dev.core_equiv --reactions out/faults_py.json out/faults_c.json \
	    --metrics out/compare_lab_py.json out/compare_lab_c.json \
	    --metrics out/compare_field_py.json out/compare_field_c.json --faults out/equiv --json out/equiv.json

# the whole controller replayed frame for frame (issue 24 item 8): each core's recorded runs through both
# cores. Reported this round, apart from make equiv: same-core replays are bit for bit, but the cross-core lab
# NRCDC replay exceeds its 16-LSB bound since the merges (67 and 3924 frames; the eighth session's note)
replay-equiv: setup
	$(VPY) -m host_tools.dev.replay_equiv --nominal out/replay --seconds $${REPLAY_SECONDS:-10} --faults out/equiv \
	    --json out/replay_equiv.json

# the C core's internal states against the Python core's (issue 25 item 4): every law on lab and field, recorded
# through STANDBY, the test stroke, ACTIVE, a pressure loss (DEGRADED) and a stroke loss (SAFE), replayed through
# both cores; the largest divergence per state (host_tools/dev/state_equiv.py). About 8 min on one core.
states: setup
	$(VPY) -m host_tools.dev.state_equiv --record out/states --seconds $${STATES_SECONDS:-8} --json out/states.json

# docs/ranges.md: designed bounds and observed extremes of every tick state (after make equiv: + faults)
ranges: setup
	$(VPY) -m host_tools.dev.ranges --seconds $${SECONDS_PER_RUN:-20} --faults out/equiv --out docs/ranges.md

# Bench identification on every machine (lab, field, field24, compact15) and seeds 1-3, through the real
# drivers, with the verdict and NRCDC on the identified calibration (issue 17); about 15 min on 2 cores. A
# campaign (host_tools/sim/campaigns/identify.toml, on Dask): the report's verdict is the exit code.
ident-sweep: setup
	$(VENV)/bin/boom-sim campaign identify --axis seed=$${SEEDS:-1-3} --out out/ident_sweep \
	  $(if $(RESUME),--resume,--fresh) $(if $(WORKERS),--workers $(WORKERS))
	$(VENV)/bin/boom-sim campaign report out/ident_sweep --strict

faults: setup
	$(VENV)/bin/boom-sim faults --json out/faults.json

# Issue 23 item 11: the whole fault matrix on every shipped machine with both cores, each case judged to 8 s
# after SAFE; cases whose detection is not on main yet run and are reported as pending, not counted. One flat
# pool of every (machine, core, case), longest first, on the campaign runner's LocalCluster (JOBS workers,
# default the CPUs): out/faults_<machine>_<core>.json and .txt each, out/faults_all.json (the summary and the
# CPU time); fails when any judged case fails. CI runs it (.ci/run); `make faults-doc` puts the detection
# times per class into docs/safety.md from those files.
FAULT_PLANTS ?= lab,field,field24,compact15
FAULT_CORES ?= py,c
faults-all: setup
	$(VPY) -m host_tools.sim.faults_all --plants $(FAULT_PLANTS) --cores $(FAULT_CORES) --out out -q \
	  $(if $(JOBS),--jobs $(JOBS))

faults-doc: setup
	$(VPY) -m host_tools.sim.faults_doc --dir out --write docs/safety.md

soak: setup
	$(VPY) -m host_tools.sim.soak --duration $$(( $${MINUTES:-30} * 60 )) --json out/soak.json

# Bench identification on the SIL, seeds 1-3 of both rigs (tests/test_identify_sil.py; make test runs seed 1)
ident-sil: setup
	IDENT_SEEDS=1-3 IDENT_FULL=1 $(VPY) -m pytest -q -n 0 tests/test_identify_sil.py

# The README's and docs/*.md's runnable blocks (```sh run) in a fresh worktree of HEAD (host_tools/dev/doc_blocks.py)
doc-blocks: setup
	$(VPY) -m host_tools.dev.doc_blocks

# python -m build: an sdist and a platform wheel, each installed in a fresh venv and smoke-tested (tools/dist_smoke.sh)
dist-smoke: setup
	PY=$(PY) tools/dist_smoke.sh

# The 24 m machine (field24): identification refuses on the data sheet alone and says what to run next; the
# advice followed (the measured dead volume) identifies it on two seeds (tools/ident_advice.sh)
ident-advice: setup
	tools/ident_advice.sh

clean:
	rm -rf out bench.json .pytest_cache .ruff_cache .mypy_cache

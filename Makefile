# Commands for a fresh machine with nothing but Python >= 3.11:
#   make demo     — create .venv, install, run scenario 1 (rooms) on the simulated robot, show the result
#   make test     — create .venv, install, run the test suite but the whole scenarios on every
#                   core (a few minutes)
#   make test-e2e — the three whole scenarios end to end, and the daemon in its own processes
#                   (tests marked e2e; CI runs them too)
#   make test-all — make test, then make test-e2e
#   make test-vcan — the socketcan tests in a small QEMU VM whose kernel has vcan (tools/vcan_vm);
#                   skipped, with the reason, where no VM can start
#   make test-deploy — the systemd unit as shipped, rehearsed in that VM with systemd as PID 1
#                   and two emulated Kvaser PCI CAN controllers (tests/deploy); skipped as
#                   test-vcan is. Not in CI yet: a whole run takes about 30 minutes of the
#                   loaded host (9 of 10 checks passed in the last, the tenth alone since)
#                   (docs/daemon.md#the-deployment-rehearsed-make-test-deploy)
#   make lint     — ruff, then mypy (strict on every package)
#   make validate — the paper's validation table: every body model beside the paper's points
#                   (make validate-varied: the MuJoCo rows in the varied world)
#   make turns    — the turning gaits compared in the MuJoCo world (docs/turning.md; minutes)
#   make docs     — the docs site (mkdocs, strict: a broken link or docstring fails) in site/
PY ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
OUT := out

.PHONY: install demo test test-e2e test-all test-vcan test-deploy lint docs bench maps maps-mujoco maps-mujoco-varied maps-mujoco-varied-tuned validate validate-varied turns examples clean

$(STAMP): pyproject.toml
	@$(PY) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "snakectl needs Python >= 3.11, found " + sys.version.split()[0])'
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: install
	@mkdir -p $(OUT)
	$(BIN)/snakectl gait tip --amplitude 100 --cycles 1 --rate 10 --plot $(OUT)/tip_gait.png > $(OUT)/tip_gait.txt
	$(BIN)/snakectl gait rectilinear --curvature 1e-3 --cycles 1 --rate 10 --plot $(OUT)/rectilinear_gait.png > $(OUT)/rectilinear_gait.txt
	@echo "gait pictures: $(OUT)/tip_gait.png $(OUT)/rectilinear_gait.png"
	@echo "scenario 1 (rooms): planning, then the whole robot in simulation (MuJoCo world, about 870 s simulated, about 2 minutes) ..."
	@MPLBACKEND=Agg $(BIN)/snakectl scenario rooms --record $(OUT)/rooms.mcap --plot $(OUT)/rooms.png; \
	  rc=$$?; test $$rc -le 1 || exit $$rc  # 1: ran, goal not reached (the summary says so)
	@echo "picture: $(OUT)/rooms.png  log (MCAP, opens in Foxglove): $(OUT)/rooms.mcap"

# make test runs the tests on one worker more than the cores (pytest-xdist: some tests wait on
# Zenoh, a subprocess or a socket, and the extra worker runs meanwhile: 3 min 14 s against
# 3 min 40 s on 2 cores; TEST_WORKERS=auto: one a core, TEST_WORKERS=0: in one process), then
# those marked processes by themselves: they start programs that keep deadlines on the wall
# clock, which a core busy with other tests would make them miss. The second run collects
# only the files that mark tests so (`pytest.mark.processes`; collecting all is 9 s of CPU).
TEST_WORKERS ?= $(shell echo $$(( $$(nproc 2>/dev/null || echo 1) + 1 )))
PROCESS_TEST_FILES = $(shell grep -rl --include='*.py' 'mark\.processes' tests)
test: install
	MPLBACKEND=Agg $(BIN)/python -m pytest -m "not e2e and not processes" -n $(TEST_WORKERS) --dist loadgroup
	MPLBACKEND=Agg $(BIN)/python -m pytest -m "processes and not e2e" $(PROCESS_TEST_FILES)

test-e2e: install
	MPLBACKEND=Agg $(BIN)/python -m pytest -m e2e

test-all: test test-e2e  # every test but the socketcan ones (make test-vcan)

# The runner exits 77 where it cannot run (the reason printed): the target then skips. In the
# VM SNAKECTL_REQUIRE_VCAN=1 makes a missing vcan0 a failure, not a skip; hypothesis is not
# loaded (no property tests here; its plugin costs about a minute of emulated CPU).
VCAN_TESTS := tests/drivers/test_can_vcan.py tests/drivers/test_can_bus.py::TestVcan
test-vcan: install
	@$(BIN)/python -m tools.vcan_vm -v --timeout 900 -- env MPLBACKEND=Agg SNAKECTL_REQUIRE_VCAN=1 \
	  $(BIN)/python -m pytest -p no:cacheprovider -p no:hypothesispytest -rs --durations=5 $(VCAN_TESTS); \
	  rc=$$?; if [ $$rc -eq 77 ]; then echo "make test-vcan: SKIPPED (reason above)"; exit 0; fi; \
	  exit $$rc

# The robot's deployment rehearsed (tests/deploy/test_deploy.py): systemd as PID 1 in the VM
# (--systemd: nothing of the host writable but the run's own directory), two emulated Kvaser
# PCI controllers on one CAN bus (--kvaser 2: the daemon on can0, the simulated drives on can1).
# The gaits' joint tables are built on the host first (--before; into out/tables, the
# simulation's table_cache, so a later run loads them) and copied into the run's directory:
# the same checkout and environment, so the same keys. The guest copies them into the unit's
# StateDirectory, where the docs' install step 'snakectl tables build' loads and checks them
# (fitting them there under TCG: tens of minutes).
DEPLOY_TESTS := tests/deploy/test_deploy.py
DEPLOY_ARGS ?=  # more pytest options (-x: stop at the first failure)
# compiled on the host first: the guest cannot write the read-only checkout's __pycache__, and
# would compile every module under the emulated CPU in each of its processes
DEPLOY_PKGS := drivers firmware_host gaits planner sim snakectl tests/__init__.py tests/deploy tests/firmware_host
# the run directory kept (boot.log, the guest's journal.txt and times.json), however it ends
DEPLOY_LOGS ?= $(OUT)/test-deploy
test-deploy: install
	@rm -rf $(DEPLOY_LOGS)
	@$(BIN)/python -m tools.vcan_vm -v --systemd --kvaser 2 --memory 3072 --timeout 3600 \
	  --keep $(DEPLOY_LOGS) \
	  --before '$(BIN)/python -m compileall -q $(DEPLOY_PKGS) && \
	    $(BIN)/snakectl tables build --cache $(OUT)/tables --json && \
	    cp -r $(OUT)/tables "$$VCANVM_RUN/tables"' -- \
	  env MPLBACKEND=Agg SNAKECTL_DEPLOY_VM=1 PYTHONDONTWRITEBYTECODE=1 \
	  $(BIN)/python -m pytest -p no:cacheprovider -p no:hypothesispytest -rs -s -v $(DEPLOY_ARGS) $(DEPLOY_TESTS); \
	  rc=$$?; if [ $$rc -eq 77 ]; then echo "make test-deploy: SKIPPED (reason above)"; exit 0; fi; \
	  exit $$rc

lint: install  # ruff, then mypy strict on every package ([tool.mypy] in pyproject.toml)
	$(BIN)/ruff check .
	$(BIN)/mypy

DOCS_STAMP := $(VENV)/.docs-stamp
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)  # the site in site/ (git-ignored); every warning fails the build
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

bench: install
	@for f in bench/*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

maps: install  # the articulated sweeps the simulated robot plans with (about a minute)
	$(BIN)/snakectl sweep tip --model articulated --out maps/tip_articulated.json --plot docs/img/tip_map.png --compare maps/tip_continuous.json
	$(BIN)/snakectl sweep rectilinear --model articulated --out maps/rectilinear_articulated.json --plot docs/img/rectilinear_map.png --compare maps/rectilinear_continuous.json
	$(BIN)/python maps/build_set.py articulated maps

maps-mujoco: install  # the MuJoCo world's sweeps, the turning gaits' too: what --world mujoco plans with (minutes)
	$(BIN)/snakectl sweep tip --model mujoco --out maps/tip_mujoco.json
	$(BIN)/snakectl sweep rectilinear --model mujoco --out maps/rectilinear_mujoco.json
	@for g in omega cmu-turn conical-sidewinding frequency-turning; do \
	  $(BIN)/snakectl sweep $$g --model mujoco --out maps/$${g}_mujoco.json || exit 1; done
	$(BIN)/python maps/build_set.py mujoco maps

maps-mujoco-varied: install  # the same in the varied world (--world-profile varied; minutes)
	$(BIN)/snakectl sweep tip --model mujoco --world-profile varied --out maps/tip_mujoco_varied.json
	$(BIN)/snakectl sweep rectilinear --model mujoco --world-profile varied --out maps/rectilinear_mujoco_varied.json
	$(BIN)/python maps/build_set.py mujoco_varied maps

maps-mujoco-varied-tuned: install  # the same with its servos tuned (Turn-in-Place's turn levels off: ω to the 5th degree)
	$(BIN)/snakectl sweep tip --model mujoco --world-profile varied-tuned --omega-degree 5 --out maps/tip_mujoco_varied-tuned.json
	$(BIN)/snakectl sweep rectilinear --model mujoco --world-profile varied-tuned --out maps/rectilinear_mujoco_varied-tuned.json
	$(BIN)/python maps/build_set.py mujoco_varied-tuned maps

validate: install  # the validation table and its figure (a minute or two)
	MPLBACKEND=Agg $(BIN)/snakectl validate --plot docs/img/validation.png

validate-varied: install  # the MuJoCo rows of the table in the varied world (a few minutes)
	$(BIN)/snakectl validate --models mujoco --world-profile varied

turns: install  # the turning gaits' table and figure of docs/turning.md (a few minutes)
	MPLBACKEND=Agg $(BIN)/snakectl compare turns --json --plot docs/img/turning.png > docs/data/turning.json

examples: install
	@for f in examples/[0-9]*.py; do echo "== $$f"; MPLBACKEND=Agg $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) $(OUT) site .pytest_cache .ruff_cache .mypy_cache

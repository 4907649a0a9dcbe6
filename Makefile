# The two commands of the README: `make demo` and `make test`.  Each creates .venv with
# python3 if it is missing and installs the pinned set (constraints.txt) into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out

.PHONY: demo test venv figures bench clean

$(STAMP): requirements.txt constraints.txt setup.py setup.cfg
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $@

venv: $(STAMP)

# The main demo: Fig. 4 (a = 1) through the ROS 2 node graph (lockstep, 200 s simulated),
# every node of the graph and the recorder composed into one process on one executor (the
# fastest composition; they still talk over DDS topics), recorded to a new bag under
# out/demo/ with its plot and check; then the offline simulator on the same scenario.
DEMO_BAG := $(OUT)/demo/fig4_disk_a1-$(shell date +%Y%m%d-%H%M%S)

demo: $(STAMP)
	@mkdir -p $(OUT)/demo
	$(BIN)/esdi run config/fig4_disk_a1.yaml --compose single --bag $(DEMO_BAG)
	$(BIN)/esdi check $(DEMO_BAG) --scenario config/fig4_disk_a1.yaml
	$(BIN)/esdi simulate config/fig4_disk_a1.yaml

test: $(STAMP)
	$(BIN)/python -m pytest -q test

figures: $(STAMP)
	$(BIN)/esdi figures --out $(OUT)/figures

bench: $(STAMP)
	$(BIN)/python bench/offline.py
	$(BIN)/python bench/graph.py
	$(BIN)/python bench/recorder.py
	$(BIN)/python bench/fleet.py

clean:
	rm -rf build install log $(OUT) .pytest_cache

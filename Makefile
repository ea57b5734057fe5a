# `make demo` and `make test` each set up .venv on a fresh machine, then run.
PY     ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test bench step-profile sidebyside oracle-table cliport-table cliport-bench agent-bench train-bench paper-control clean

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q torch==2.13.0
	$(VPY) -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

# A short headless evaluation batch (README, "make demo"): the scripted oracle on five tasks,
# then the privileged-state SlotDiT agent and the paper-method image agent on Block-4
# block-to-block with the same seeds, 10 DDIM steps a plan (as the README's results table);
# videos (the image agent's with its slot masks beside the camera), results.json, a results
# table and a bar chart for each. A few episodes only: a sample, not a measurement.
DEMO_TASKS := lt-block4-b2b,lt-block8-b2bR,lt-block8-separate,lt-nchoosek-test-b2R,cliport-unseen
demo: $(STAMP)
	@echo "== demo 1/3: the scripted oracle, 5 tasks x 4 episodes (about 10 s on 2 cores) -> runs/demo"
	$(VPY) -m sandbox eval --task $(DEMO_TASKS) --agent oracle --episodes 4 --seed 0 --workers 2 \
	  --caption --out runs/demo
	@echo "== demo 2/3: slotdit-state (SlotDiT on privileged state slots), lt-block4-b2b x 6 episodes (about 20 s) -> runs/demo-slotdit-state"
	$(VPY) -m sandbox eval --task lt-block4-b2b --agent slotdit-state --episodes 6 --seed 0 \
	  --workers 2 --agent-option sampling_steps=10 --caption --out runs/demo-slotdit-state
	@echo "== demo 3/3: slotdit (the paper's image agent), lt-block4-b2b x 6 episodes (about 2 min) -> runs/demo-slotdit"
	$(VPY) -m sandbox eval --task lt-block4-b2b --agent slotdit --episodes 6 --seed 0 --workers 2 \
	  --agent-option sampling_steps=10 --caption --out runs/demo-slotdit
	@cat runs/demo/results.md runs/demo-slotdit-state/results.md runs/demo-slotdit/results.md
	@echo "== 4 to 6 episodes a task are a small sample: 2 of 6 has a 95% interval of 10-70%, 4 of 6 of 30-90%."
	@echo "   The README's results table has 200 episodes a cell (make paper-control AGENT=...)."

test: $(STAMP)
	@{ ldconfig -p 2>/dev/null || /sbin/ldconfig -p 2>/dev/null; } | grep -q libOSMesa || \
	  echo "note: libosmesa6 missing: the OSMesa fallback tests will be skipped; apt-get install libosmesa6"
	$(VPY) -m pytest -q

bench: $(STAMP)
	$(VPY) bench/env_speed.py

# Speed against the PyBullet originals, one interleaved run (bench/sidebyside.sh).
ORIGINALS ?= ../shared/originals
SBS_OUT ?= runs/sidebyside
sidebyside: $(STAMP)
	bash bench/sidebyside.sh $(ORIGINALS) $(SBS_OUT)

# Where a step's time goes (IK's QP build and solve, MuJoCo's stages, rendering, the rest).
step-profile: $(STAMP)
	$(VPY) bench/step_profile.py

# The oracle table (docs/experiments.md): 200 seeded episodes for every family and block set.
oracle-table: $(STAMP)
	$(VPY) -m sandbox eval --task $$(cat bench/oracle_tasks.txt) --agent oracle --episodes 200 \
	  --seed 0 --workers 2 --no-video --image-size none --out runs/oracle-200

# The CLIPort oracle table (docs/experiments.md): 200 seeded test episodes of every colour variant.
cliport-table: $(STAMP)
	$(VPY) -m sandbox eval --task cliport-seen,cliport-unseen,cliport-full --agent oracle \
	  --episodes 200 --seed 0 --workers 2 --no-video --image-size none --out runs/cliport-200

cliport-bench: $(STAMP)
	$(VPY) bench/cliport_speed.py

# SlotDiT agent throughput: steps/s, episodes/hour, the encode/sample/IDM/IK/physics split.
agent-bench: $(STAMP)
	$(VPY) bench/agent_speed.py --agent slotdit --episodes 4 --workers 2

# Training throughput of SlotDiT and the IDM (steps/s, windows/s) on the CPU and, where torch
# sees one, the GPU (DEVICES="cpu cuda").
DEVICES ?= auto
train-bench: $(STAMP)
	$(VPY) bench/train_speed.py $(foreach d,$(DEVICES),--device $(d)) --batch 32 --batch 128 \
	  --steps 60

# The paper's robot-control grid for one agent (AGENT=slotdit, slotdit-state, gt-slots, ...);
# AGENT_OPTIONS="sampling_steps=10 execute=3" passes --agent-option for each.
AGENT ?= slotdit
AGENT_OPTIONS ?=
paper-control: $(STAMP)
	$(VPY) -m sandbox eval --suite paper-control --agent $(AGENT) --seed 0 --workers 2 \
	  $(foreach o,$(AGENT_OPTIONS),--agent-option $(o)) --out runs/paper-control-$(AGENT)

clean:
	rm -rf runs .pytest_cache

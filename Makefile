# One-command set-up: every target first creates/updates .venv (idempotent, fast when current).
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
TGN := $(VPY) -m tgn_ros.cli
STAMP := $(VENV)/.installed

.PHONY: venv demo test bench model ablations clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

# main job on the shipped defaults: demo bag -> node -> predictions MCAP, metrics, picture
demo: $(STAMP)
	$(TGN) demo --out work_data/demo

test: $(STAMP)
	$(VPY) -m pytest -q test

# figures, not pass/fail: graph building, node cycle latency per scene size, replay speed, RSS
bench: $(STAMP)
	$(TGN) bench-graph
	$(TGN) bench-node --out results/bench_node.md

# the shipped model from seeds (each step resumes where it stopped)
model: $(STAMP)
	$(TGN) simulate --preset full --out work_data/sim --workers 2
	$(TGN) build-dataset --bags work_data/sim --out work_data/ds_full --resolution 1.0 --stride 1.0 --workers 2
	$(TGN) train --data work_data/ds_full --preset tgn_fast --out runs/tgn_r80k8 --epochs 7 --batch-scenes 16 --workers 1 --threads 2 --max-val-samples 600 --actor-edge-radius 80 --max-actor-neighbors 8 --class-weight-power 0.5
	$(TGN) export runs/tgn_r80k8/best.pt --out tgn_ros/data/model.pt

# Table 3 rows and baselines on one equal budget (needs the datasets of `make model` plus the
# elements-in-raster variant), then the comparison table in results/ablations/
ablations: $(STAMP)
	$(TGN) build-dataset --bags work_data/sim --out work_data/ds_full_er --resolution 1.0 --stride 1.0 --elements-in-raster --workers 2 --no-report
	$(TGN) ablations --data work_data/ds_full --data-er work_data/ds_full_er --out runs/abl2 --results results/ablations --shipped tgn_ros/data/model.pt --train-scenes 2500 --epochs 3 --actor-edge-radius 80 --max-actor-neighbors 8 --class-weight-power 0.5 --max-eval-scenes 800

clean:
	rm -rf $(VENV) build install log

# One-command set-up: every target first creates/updates .venv (idempotent, fast when current).
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
TGN := $(VPY) -m tgn_ros.cli
PIP_STAMP := $(VENV)/.installed
# the venv is ready once the vendored interface packages (interfaces/) are built into it
STAMP := $(VENV)/.interfaces
INTERFACE_SOURCES := $(shell find interfaces -type f -not -path '*/__pycache__/*')

.PHONY: ablations-full oracle-val venv demo test bench model model-e7 ablations real-eval clean

venv: $(STAMP)

$(PIP_STAMP): requirements.txt setup.py
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $(PIP_STAMP)

$(STAMP): $(PIP_STAMP) $(INTERFACE_SOURCES)
	$(VPY) interfaces/build.py --prefix $(VENV)
	touch $(STAMP)

# main job on the shipped defaults: demo bag -> node -> predictions MCAP, metrics, picture
demo: $(STAMP)
	$(TGN) demo --out work_data/demo

# -rs: every skip with its reason (test/conftest.py fails the run on one not in test/allowed_skips.txt)
test: $(STAMP)
	$(VPY) -m pytest -q -rs test

# figures, not pass/fail: graph building, node cycle latency per scene size (ONNX Runtime and
# TorchScript side by side; the goals on the node's default backend), replay speed, RSS,
# then the end-to-end latency over DDS (node and probe processes, quiet and with one core busy)
# and the node process under bad input.
# The reports go to work_data/; `make bench BENCH_OUT=results/bench_node.md
# BENCH_CITY_OUT=results/bench_node_city.md BENCH_LATENCY_OUT=results/bench_latency.md
# BENCH_LIMIT_OUT=results/bench_input_limit.md` updates the committed ones.
BENCH_OUT ?= work_data/bench/bench_node.md
BENCH_LATENCY_OUT ?= work_data/bench/bench_latency.md
BENCH_CITY_OUT ?= work_data/bench/bench_node_city.md
BENCH_LIMIT_OUT ?= work_data/bench/bench_input_limit.md
bench: $(STAMP)
	$(TGN) bench-graph
	$(TGN) bench-node --backend both --out $(BENCH_OUT)
	$(TGN) bench-node --backend both --vehicles 128,256 --elements 32 --no-replay --out $(BENCH_CITY_OUT)
	$(TGN) bench-latency --report $(BENCH_LATENCY_OUT)
	$(TGN) bench-input-limit --out $(BENCH_LIMIT_OUT)

# training flags of the shipped model and of every full-budget comparison
GRAPH := --actor-edge-radius 80 --max-actor-neighbors 8 --class-weight-power 0.5
TRAIN := --batch-scenes 16 --workers 1 --threads 2 --max-val-samples 600 $(GRAPH)

# real-traffic robustness of the shipped model's fine-tuning (tgn_ros.training.augment): a mild first stage
# and a strong second one; every choice was made on validation (results/real/README.md)
AUGMENT1 := --element-drop-prob 0.3 --state-noise-pos 0.2 --state-noise-vel 0.3 --state-drop-prob 0.1
AUGMENT2 := --element-drop-prob 0.7 --state-noise-pos 0.3 --state-noise-vel 1.0 --state-drop-prob 0.1
FINETUNE := --lr 3e-4 --keep-epochs $(TRAIN) --threads 1

# the shipped model from seeds (each step resumes where it stopped): 10 epochs on SUMO, 3 epochs of
# fine-tuning with AUGMENT1 and 2 with AUGMENT2 (seed 1), then VARIED_EPOCH epochs with AUGMENT2 on
# SUMO traffic closer to real roads (the varied preset: halting vehicles, highway-like networks,
# mixed with one medium-density scenario per train network), then FREEWAY_EPOCH epochs on that data
# plus wide freeway-like SUMO traffic (the freeway preset) and the BSD-3 NGSIM scenarios (real
# US-101 traffic that may train the shipped model; NGSIM=<NGSIM CommonRoad folder>); epochs were
# picked on validation (results/real/README.md); export, interaction rule fitted on the validation split,
# blend with constant velocity fitted on NGSIM val
#   make model NGSIM=<NGSIM CommonRoad folder>
VARIED_EPOCH := 5
FREEWAY_EPOCH := 2
VARIED_DIRS := work_data/sim/train work_data/sim/val work_data/sim_varied
VARIED_INCLUDE := --include '*__medium__s1.mcap' --include '*__halts.mcap' --include 'hw_*.mcap'
VARIED_BAGS := --bags $(VARIED_DIRS) $(VARIED_INCLUDE)
# the 11 BSD-3 NGSIM scenarios that trained the shipped model (the train split of `tgn import ngsim`
# holds 45 now; training on all of them was tried and not shipped: results/real/README.md)
BSD3_NGSIM := USA_Lanker-1_4_T-1 USA_Peach-3_1_T-1 USA_US101-11_4_T-1 USA_US101-15_1_T-1 USA_US101-17_1_T-1 \
  USA_US101-1_1_T-1 USA_US101-1_2_T-1 USA_US101-24_2_T-1 USA_US101-5_1_T-1 USA_US101-6_1_T-1 USA_US101-8_1_T-1
FREEWAY_BAGS := --bags $(VARIED_DIRS) work_data/sim_freeway work_data/real/ngsim/train $(VARIED_INCLUDE) \
  --include 'fw_*__s1.mcap' $(foreach s,$(BSD3_NGSIM),--include '$(s).mcap') --stride 2.0 --stride-for 'fw_*=4.0' --stride-for 'USA_*=0.1'
model: $(STAMP)
	@test -n "$(NGSIM)" || { echo "usage: make model NGSIM=<NGSIM CommonRoad folder> (its bsd3/ scenarios train the model)"; exit 2; }
	$(TGN) simulate --preset full --out work_data/sim --workers 2
	$(TGN) build-dataset --bags work_data/sim --out work_data/ds_full --resolution 1.0 --stride 1.0 --workers 2
	$(TGN) train --data work_data/ds_full --preset tgn_fast --out runs/tgn_r80k8 --epochs 10 $(TRAIN)
	$(TGN) train --data work_data/ds_full --preset tgn_fast --init runs/tgn_r80k8/best.pt --out runs/ft_aug \
	  --epochs 3 $(FINETUNE) $(AUGMENT1)
	$(TGN) train --data work_data/ds_full --preset tgn_fast --init runs/ft_aug/epoch_3.pt --out runs/s2_strong \
	  --epochs 2 --seed 1 $(FINETUNE) $(AUGMENT2)
	$(TGN) simulate --preset varied --out work_data/sim_varied --workers 2
	$(TGN) build-dataset $(VARIED_BAGS) --out work_data/ds_varied --resolution 1.0 --stride 2.0 --workers 2 --no-report
	$(TGN) train --data work_data/ds_varied --preset tgn_fast --init runs/s2_strong/epoch_2.pt --out runs/ft_varied \
	  --epochs $(VARIED_EPOCH) --seed 2 $(FINETUNE) $(AUGMENT2)
	$(TGN) export runs/ft_varied/epoch_$(VARIED_EPOCH).pt --out work_data/model_varied_uncalibrated.pt
	$(TGN) calibrate work_data/model_varied_uncalibrated.pt --data work_data/ds_full --out work_data/model_varied.pt
	$(TGN) simulate --preset freeway --out work_data/sim_freeway --workers 2
	$(TGN) import ngsim $(NGSIM) --out work_data/real/ngsim
	$(TGN) build-dataset $(FREEWAY_BAGS) --out work_data/ds_freeway --resolution 1.0 --workers 2 --no-report
	$(TGN) train --data work_data/ds_freeway --preset tgn_fast --init work_data/model_varied.pt --out runs/ft_freeway \
	  --epochs $(FREEWAY_EPOCH) --seed 3 $(FINETUNE) $(AUGMENT2)
	$(TGN) export runs/ft_freeway/epoch_$(FREEWAY_EPOCH).pt --out work_data/model_uncalibrated.pt
	$(TGN) build-dataset --bags work_data/sim/val --out work_data/ds_val_v2 --resolution 1.0 --stride 1.0 --labels v2 \
	  --workers 2 --no-report
	$(TGN) calibrate work_data/model_uncalibrated.pt --data work_data/ds_val_v2 --data work_data/real/ngsim \
	  --labels v2 --rule predicted_paths --out work_data/model_calibrated.pt
	$(TGN) fit-cv-blend work_data/model_calibrated.pt --data work_data/real/ngsim --out work_data/model_single.pt
	$(TGN) build-dataset --bags work_data/sim/train work_data/sim/val work_data/sim_varied work_data/sim_freeway \
	  work_data/real/ngsim/train work_data/real/ngsim/val --include '*__medium__s1.mcap' --include '*__halts.mcap' \
	  --include 'hw_*.mcap' --include 'fw_*__s1.mcap' --include 'USA_*.mcap' --stride 2.0 --stride-for 'fw_*=4.0' \
	  --stride-for 'USA_*=0.1' --resolution 1.0 --workers 2 --no-report --out work_data/ds_mix
	$(TGN) train --data work_data/ds_mix --preset tgn_fast --init work_data/model_single.pt --modes 6 \
	  --init-set mode_rollout=anchored --freeze-base --out runs/k6a --epochs 8 --seed 5 --lr 1e-3 --keep-epochs \
	  --batch-scenes 16 --max-val-samples 300 --actor-edge-radius 80 --max-actor-neighbors 8 --class-weight-power 0.5 \
	  --threads 2 $(AUGMENT2)
	$(TGN) export runs/k6a/epoch_8.pt --set anchor_logit=3 --out work_data/model_k6a_uncalibrated.pt
	$(TGN) fit-cv-blend work_data/model_k6a_uncalibrated.pt --data work_data/real/ngsim --out work_data/model_k6a_blend.pt
	$(TGN) calibrate work_data/model_k6a_blend.pt --data work_data/ds_val_v2 --data work_data/real/ngsim \
	  --labels v2 --out tgn_ros/data/model.pt
	$(TGN) export tgn_ros/data/model.pt --format onnx --out tgn_ros/data/model.onnx

# real traffic (the data is not in the repository; see results/real/README.md):
#   make real-eval TAFBW=<TAF-BW dataset folder> NGSIM=<NGSIM CommonRoad folder>
# imports both, then scores the shipped model against constant velocity / acceleration / CTRV on
# the validation and test splits into results/real/
real-eval: $(STAMP)
	@test -n "$(TAFBW)" -a -n "$(NGSIM)" || { echo "usage: make real-eval TAFBW=<folder> NGSIM=<folder>"; exit 2; }
	$(TGN) import tafbw $(TAFBW) --out work_data/real/tafbw
	$(TGN) import ngsim $(NGSIM) --out work_data/real/ngsim
	for split in val test; do \
	  $(TGN) real-eval --data work_data/real/tafbw --split $$split --out results/real/tafbw_$$split --no-progress && \
	  $(TGN) real-eval --data work_data/real/ngsim --split $$split --out results/real/ngsim_$$split --no-progress \
	  || exit 1; \
	done

# the shipped model's run stopped after 7 epochs (same data, flags and seed; the learning rate is
# constant, so these are its first 7 epochs): the 7-epoch row 0 of oracle-val (needs `make model`'s
# dataset)
model-e7: $(STAMP)
	$(TGN) train --data work_data/ds_full --preset tgn_fast --out runs/tgn_r80k8_e7 --epochs 7 $(TRAIN)

# Table 3 rows and baselines on one equal budget (needs the datasets of `make model` plus the
# elements-in-raster variant), then the comparison table in results/ablations/
ablations: $(STAMP)
	$(TGN) build-dataset --bags work_data/sim --out work_data/ds_full_er --resolution 1.0 --stride 1.0 --elements-in-raster --workers 2 --no-report
	$(TGN) ablations --data work_data/ds_full --data-er work_data/ds_full_er --out runs/abl2 --results results/ablations \
	  --shipped tgn_ros/data/model.pt --train-scenes 2500 --epochs 3 $(GRAPH) --max-eval-scenes 800

# every Table 3 row and baseline at the shipped model's first 7 epochs (about 30 min each here),
# then SpAGNN and row 5 (the two ahead of row 0 at 7 epochs) trained on to 10 epochs like the
# shipped model; one table on the whole test split in
# results/ablations_full/ (every step resumes; evaluate --resume reuses models already scored)
ABL_RUNS := runs/abl_full
ABL_ROWS := row0_full row1_no_light_pred row2_elements_in_raster row3_no_velocity row4_no_velocity_no_edge_vel \
  row5_no_interaction row6_rnn_decoder row7_rnn_no_interaction row8_mlp_decoder row9_mlp_no_interaction \
  rasternet spagnn
ABL_MODELS_7EP := $(foreach row,$(ABL_ROWS),--model "$(row) (7 ep)=$(ABL_RUNS)/$(row)/best.pt")
ABL_MODELS_10EP := --model "row0_full (shipped) (10 ep)=runs/tgn_r80k8/best.pt" \
  --model "spagnn (10 ep)=runs/ext10/spagnn/best.pt" \
  --model "row5_no_interaction (10 ep)=runs/ext10/row5_no_interaction/best.pt"
ablations-full: $(STAMP)
	$(TGN) ablations --data work_data/ds_full --data-er work_data/ds_full_er --out $(ABL_RUNS) --train-scenes 0 --epochs 7 $(GRAPH) --no-eval
	mkdir -p runs/ext10 && ( [ -d runs/ext10/spagnn ] || cp -r $(ABL_RUNS)/spagnn runs/ext10/spagnn )
	$(TGN) train --data work_data/ds_full_er --preset spagnn --edge-hidden 32 --out runs/ext10/spagnn --epochs 10 $(TRAIN)
	( [ -d runs/ext10/row5_no_interaction ] || cp -r $(ABL_RUNS)/row5_no_interaction runs/ext10/row5_no_interaction )
	$(TGN) train --data work_data/ds_full --preset table3_row5 --edge-hidden 32 --out runs/ext10/row5_no_interaction --epochs 10 $(TRAIN)
	$(TGN) evaluate --data work_data/ds_full --data work_data/ds_full_er --constvel --resume --threads 1 --out results/ablations_full \
	  $(ABL_MODELS_7EP) $(ABL_MODELS_10EP)

# diagnostic on the validation split: the full model with its own interaction probabilities vs the
# autolabelled interactions (oracle) or the one-hot of its own (hard) fed to its decoder
# (results/oracle_val/{predicted,oracle,hard}); needs the runs of `make model`, `make model-e7`
# and `make ablations-full` (row 5)
ORACLE_MODELS := --model "row0_full (7 ep)=runs/tgn_r80k8_e7/best.pt" \
  --model "row0_full (shipped) (10 ep)=runs/tgn_r80k8/best.pt" \
  --model "row5_no_interaction (7 ep)=$(ABL_RUNS)/row5_no_interaction/best.pt"
oracle-val: model-e7
	for mode in predicted oracle hard; do \
	  $(TGN) evaluate --data work_data/ds_full --split val --constvel --threads 1 --resume --edge-probs $$mode \
	    $(ORACLE_MODELS) --out results/oracle_val/$$mode \
	  && rm -f results/oracle_val/$$mode/scene_*.png || exit 1; \
	done

clean:
	rm -rf $(VENV) build install log

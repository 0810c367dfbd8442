# swam-pipeline. Quick start: `make setup && make pipeline`, then `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
SWAM := $(VENV)/bin/swam

DATA ?= synthetic
PRESET ?= tiny
RUNS ?= runs
DATA_DIR ?= data/$(DATA)
SPACING ?=
# Raw robot logs (RECON HDF5, ROS 1 bags, ROS 2 bags) to decode instead of DATA_DIR's folder layout.
LOGS ?=
# A local LeRobot dataset folder (codebase v2.1 or v3.0) to decode instead; its run is $(RUNS)/$(DATA)_lerobot.
LEROBOT ?=
# A pretrained CogVideoX VAE folder (diffusers layout); without one the preset's VAE is fitted.
VAE ?=
# A pretrained CogVideoX transformer folder to start training from.
INIT_FROM ?=
# Depth from RGB: `learned` (the run's own monocular network, trained by fit-depth on the dataset's true depth: the
# synthetic world ships it), depth-anything-3 or depth-anything-v2 (DEPTH_WEIGHTS=DIR); `dataset` is the oracle.
DEPTH_BACKEND ?= $(if $(filter synthetic,$(DATA)),learned,depth-anything-3)
# Wall-clock training minutes of every learned method (SWAM, its world-model baseline, GNM, NoMaD, each ablation)
# instead of the preset's step counts (swam_pipeline.budget.PRESET_STEPS: what 4 minutes bought each on 2 cores).
BUDGET_MINUTES ?=
# torch's CPU threads for every stage (empty: torch's default, one a core). The models depend on it, as on a seed:
# with another thread count torch sums in another order (docs/pipeline.md). Each train_report.json records it.
THREADS ?=
ifneq ($(THREADS),)
ifeq ($(shell echo '$(THREADS)' | grep -Ex '[1-9][0-9]*'),)
$(error THREADS=$(THREADS): expected a positive integer, torch's CPU threads in every stage)
endif
export OMP_NUM_THREADS := $(THREADS)
endif
# Sampling seeds per evaluation query (the report averages over them, as the paper does over 3 runs).
SEEDS ?= 3
# Minutes of distilling the tiny preset's checkpoint into a one-step student (`swam distill`), the live model when val
# finds it planning as well as its teacher (`swam live --run-dir`); 0: no student, the checkpoint plans live.
DISTILL_MINUTES ?= 2
DEPTH_WEIGHTS ?=
# A folder with alexnet-owt-7be5be79.pth and alex.pth (LPIPS AlexNet v0.1); without it LPIPS is reported as null.
LPIPS_WEIGHTS ?=
# Synthetic data trains on a mix of world styles, as the paper trains on four datasets: MIX renders each style's world
# (MIX_TRAIN + MIX_TEST trajectories, MIX_QUERIES queries each) into $(DATA_DIR)_<style> and decodes them into one
# run, $(RUNS)/$(DATA)_mix, each with its own waypoint spacing; the fifth style is the zero-shot row. MIX= trains on
# the one default style (outdoor) in $(DATA_DIR) and $(RUNS)/$(DATA), with indoor as the zero-shot row.
comma := ,
MIX ?= $(if $(and $(filter synthetic,$(DATA)),$(if $(LEROBOT),,yes)),outdoor$(comma)sidewalk$(comma)offroad$(comma)indoor)
MIX_STYLES := $(subst $(comma), ,$(MIX))
MIX_TRAIN ?= $(if $(filter micro,$(PRESET)),4,150)
# Frames a trajectory of each MIX style (4 Hz; the style's own when empty: 40). Shorter trajectories give more
# distinct routes for as many frames, and as much depth-labelling and latent-caching time (docs/results.md).
MIX_FRAMES ?=
MIX_TEST ?= $(if $(filter micro,$(PRESET)),1,15)
MIX_QUERIES ?= $(if $(filter micro,$(PRESET)),2,25)
RUN_DIR := $(RUNS)/$(DATA)$(if $(LEROBOT),_lerobot,$(if $(MIX),_mix))
# The zero-shot row (synthetic data): the run's models, not retrained, on an unseen scene style; ZERO_SHOT= skips it.
ZERO_SHOT ?= $(if $(MIX),corridor,indoor)
# Queries of the zero-shot row and the unseen test trajectories they are drawn from (fewer than the main row's, to keep
# the pipeline in its budget; the micro smoke run's are smaller still).
ZERO_SHOT_QUERIES ?= $(if $(filter micro,$(PRESET)),8,30)
ZERO_SHOT_TRAJECTORIES ?= $(if $(filter micro,$(PRESET)),4,30)
ZERO_SHOT_DIR := $(RUN_DIR)/zero_shot
# Its world, apart from a MIX style's of the same name (which has training trajectories).
ZERO_SHOT_DATA := $(DATA_DIR)_unseen_$(ZERO_SHOT)

# Foxglove's own TypeScript MCAP reader, used by the tests as an independent check.
MCAPCHECK_SRC ?= $(abspath ../shared/tools/mcapcheck)
MCAPCHECK_DIR ?= .cache/mcapcheck

.PHONY: setup pipeline pipeline-data study study-data study-report study-status viewer-setup screenshots ablation seeds val horizons navigate sim world decode test docs-check lint format proto bench mcapcheck clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch is pinned in pyproject.toml (2.13.0, the CPU build on local disk); never unpin it.
	$(PY) -m pip install --quiet -e '.[dev]'
	# The reference LPIPS, for the parity test only: without torchvision (the registry's wheels are CUDA builds).
	$(PY) -m pip install --quiet --no-deps lpips==0.1.4
	touch $@

BUDGET := $(if $(BUDGET_MINUTES),--budget-minutes $(BUDGET_MINUTES))
DEPTH_MODEL := $(if $(filter learned,$(DEPTH_BACKEND)),$(if $(DEPTH_WEIGHTS),$(DEPTH_WEIGHTS),$(RUN_DIR)/depth_model),$(DEPTH_WEIGHTS))
DEPTH_ARGS := --backend $(DEPTH_BACKEND) $(if $(DEPTH_MODEL),--weights "$(DEPTH_MODEL)")
LPIPS := $(if $(LPIPS_WEIGHTS),--lpips-weights "$(LPIPS_WEIGHTS)")

# The data stages (worlds, decode, depth, the VAE, latents, and the zero-shot row's), then the models and the scores.
DATA_STEPS :=
ifeq ($(DATA)$(MIX)$(LEROBOT),synthetic)
DATA_STEPS += 'world --preset $(PRESET) --out "$(DATA_DIR)"'
endif
ifneq ($(and $(filter synthetic,$(DATA)),$(MIX)),)
DATA_STEPS += $(foreach style,$(MIX_STYLES),'world --preset $(PRESET) --style $(style) --train $(MIX_TRAIN) --test $(MIX_TEST) --queries $(MIX_QUERIES) $(if $(MIX_FRAMES),--frames $(MIX_FRAMES)) --out "$(DATA_DIR)_$(style)"')
SOURCES := $(foreach style,$(MIX_STYLES),--data-dir "$(DATA_DIR)_$(style)") --queries $(MIX_QUERIES)
else
SOURCES := $(if $(LEROBOT),--lerobot "$(LEROBOT)",$(if $(LOGS),--logs "$(LOGS)",--data-dir "$(DATA_DIR)"))
endif
DATA_STEPS += 'decode --data $(DATA) $(SOURCES) --run-dir "$(RUN_DIR)" $(if $(SPACING),--spacing $(SPACING))'
ifeq ($(DEPTH_BACKEND)$(DEPTH_WEIGHTS),learned)
DATA_STEPS += 'fit-depth --run-dir "$(RUN_DIR)" --preset $(PRESET)'
endif
DATA_STEPS += 'depth --run-dir "$(RUN_DIR)" $(DEPTH_ARGS)'
ifeq ($(VAE),)
DATA_STEPS += 'fit-vae --run-dir "$(RUN_DIR)" --preset $(PRESET)'
endif
DATA_STEPS += 'latents --run-dir "$(RUN_DIR)" $(if $(VAE),--vae "$(VAE)")'
ZERO_SHOT_DATA_STEPS :=
ifneq ($(and $(filter synthetic,$(DATA)),$(ZERO_SHOT)),)
ZERO_SHOT_DATA_STEPS += 'world --preset $(PRESET) --style $(ZERO_SHOT) --train 1 --test $(ZERO_SHOT_TRAJECTORIES) --queries $(ZERO_SHOT_QUERIES) --out "$(ZERO_SHOT_DATA)"'
ZERO_SHOT_DATA_STEPS += 'decode --data $(DATA) --data-dir "$(ZERO_SHOT_DATA)" --run-dir "$(ZERO_SHOT_DIR)" --queries $(ZERO_SHOT_QUERIES)'
ZERO_SHOT_DATA_STEPS += 'depth --run-dir "$(ZERO_SHOT_DIR)" $(DEPTH_ARGS)'
ZERO_SHOT_DATA_STEPS += 'latents --run-dir "$(ZERO_SHOT_DIR)" --vae "$(if $(VAE),$(VAE),$(RUN_DIR)/vae)"'
endif

# The pipeline's stage command lines; `swam chain` runs them in one process, so torch and diffusers are imported once
# (about 8 s a stage on 2 cores), and ends with each stage's wall time.
PIPELINE_STEPS := $(DATA_STEPS)
PIPELINE_STEPS += 'train --run-dir "$(RUN_DIR)" $(if $(INIT_FROM),--init-from "$(INIT_FROM)",--preset $(PRESET)) $(BUDGET)'
PIPELINE_STEPS += 'denoise --run-dir "$(RUN_DIR)" --seeds $(SEEDS)'
PIPELINE_STEPS += 'refine --run-dir "$(RUN_DIR)"'
ifneq ($(DISTILL_MINUTES),0)
PIPELINE_STEPS += 'distill --run-dir "$(RUN_DIR)" --preset $(PRESET) $(if $(filter tiny,$(PRESET)),--budget-minutes $(DISTILL_MINUTES))'
endif
PIPELINE_STEPS += 'live-bench --run-dir "$(RUN_DIR)"'
PIPELINE_STEPS += 'train --run-dir "$(RUN_DIR)" --preset $(PRESET) $(BUDGET) --world-model'
PIPELINE_STEPS += 'baselines --run-dir "$(RUN_DIR)" --preset $(PRESET) $(BUDGET) --seeds $(SEEDS) $(LPIPS)'
ifneq ($(and $(filter synthetic,$(DATA)),$(ZERO_SHOT)),)
PIPELINE_STEPS += $(ZERO_SHOT_DATA_STEPS)
PIPELINE_STEPS += 'denoise --run-dir "$(ZERO_SHOT_DIR)" --ckpt "$(RUN_DIR)/ckpt" --seeds $(SEEDS)'
PIPELINE_STEPS += 'refine --run-dir "$(ZERO_SHOT_DIR)" --ckpt "$(RUN_DIR)/ckpt" --no-frames'
PIPELINE_STEPS += 'baselines --run-dir "$(ZERO_SHOT_DIR)" --preset $(PRESET) --seeds $(SEEDS) --models-from "$(RUN_DIR)" --sequential-timing 0 $(LPIPS)'
PIPELINE_STEPS += 'score --run-dir "$(ZERO_SHOT_DIR)" --ckpt "$(RUN_DIR)/ckpt" --no-frames $(LPIPS)'
endif
PIPELINE_STEPS += 'score --run-dir "$(RUN_DIR)" $(LPIPS)'

pipeline: setup
	$(SWAM) chain $(PIPELINE_STEPS)
	@echo "pipeline done: $(RUN_DIR)/report.md, scores.json; open the .mcap files in Foxglove"

# The data stages alone (for a run whose models train apart, as the study's).
pipeline-data: setup
	$(SWAM) chain $(DATA_STEPS) $(ZERO_SHOT_DATA_STEPS)

# The study (docs/study.md): the paper's comparison on a world of many distinct routes, every learned method trained
# by one budget rule (swam_pipeline.budget.StudyBudget) over TRAINING_RUNS training runs. STUDY_TRAIN trajectories a
# style (a tenth held out as val: 8,100 training routes), STUDY_QUERIES test and val queries a style (300 of each),
# STUDY_ZERO_SHOT_QUERIES on the unseen corridors.
STUDY_RUNS ?= runs/study
# micro: the whole study in minutes, to try its chain.
STUDY_PRESET ?= tiny
STUDY_DATA_DIR ?= data/study
STUDY_TRAIN ?= 2250
STUDY_TEST ?= 75
STUDY_QUERIES ?= 75
STUDY_ZERO_SHOT_QUERIES ?= 100
STUDY_MAKE = $(MAKE) --no-print-directory RUNS=$(STUDY_RUNS) DATA_DIR=$(STUDY_DATA_DIR) PRESET=$(STUDY_PRESET) MIX_TRAIN=$(STUDY_TRAIN) \
	MIX_TEST=$(STUDY_TEST) MIX_QUERIES=$(STUDY_QUERIES) ZERO_SHOT_QUERIES=$(STUDY_ZERO_SHOT_QUERIES) \
	ZERO_SHOT_TRAJECTORIES=$(STUDY_ZERO_SHOT_QUERIES) SEEDS=$(STUDY_SAMPLING_SEEDS)

study-data: setup
	$(STUDY_MAKE) pipeline-data

# The budget rule (swam_pipeline.budget.StopRule): every learned method trains to STUDY_MAX_EXAMPLES examples seen, or
# until its val score has not improved for STUDY_PATIENCE checks (one every STUDY_CHECK_EVERY examples), and keeps its
# best check's weights. The world model sees SWAM's clips: a fifth of the examples (16 clips of SWAM's 80 a step).
STUDY_MAX_EXAMPLES ?= 1280000
STUDY_CHECK_EVERY ?= 64000
STUDY_PATIENCE ?= 4
study_rule = --max-examples $(1) --check-every $(2) --patience $(STUDY_PATIENCE)
STUDY_RULE = $(call study_rule,$(STUDY_MAX_EXAMPLES),$(STUDY_CHECK_EVERY))
STUDY_WORLD_RULE = $(call study_rule,$(shell echo $$(($(STUDY_MAX_EXAMPLES) / 5))),$(shell echo $$(($(STUDY_CHECK_EVERY) / 5))))
# SWAM's training options, as val chose them (docs/study.md).
STUDY_SWAM_FLAGS ?=
STUDY_METHODS := mean_path,gnm,nomad,nwm_nomad,nwm_cem,condition_encoder_only
# Closed loop: every method drives the same episodes.
STUDY_NAV_METHODS := oracle,mean_path,gnm,nomad,swam,nwm_nomad_x16,nwm_cem,condition_encoder_only
STUDY_BASELINES = --threads $(STUDY_THREADS) --seeds $(SEEDS) --methods $(STUDY_METHODS) --max-episodes 1000000 --sequential-timing 0
# Training runs: SEED=k one of them (in <run>/seeds/k, sharing the run's data), else all TRAINING_RUNS of them,
# STUDY_JOBS side by side (one torch thread each); sampling seeds per query STUDY_SAMPLING_SEEDS (300 queries a run).
SEED ?=
STUDY_SEEDS = $(if $(SEED),$(SEED),$(shell seq 0 $$(( $(TRAINING_RUNS) - 1 ))))
STUDY_JOBS ?= 2
# Torch threads a training run takes: one while two run side by side; a run left alone may take both cores
# (STUDY_THREADS=2: a training goes on from its last check with them). The table's minutes and times are run 0's.
STUDY_THREADS ?= 1
STUDY_SAMPLING_SEEDS ?= 1
STUDY_RESULTS ?= docs/results/study
# The README's study table is written from the committed rows only (a trial's rows elsewhere leave it alone).
STUDY_README = $(if $(filter docs/results/study,$(STUDY_RESULTS)),--readme README.md)
study_folder = $(RUN_DIR)/seeds/$(1)
# Each training's report on record (to be committed) the moment it ends: $(STUDY_RESULTS)/training_run<k>.json.
study_training = $(PY) scripts/study_rows.py --run-dir "$(call study_folder,$(1))" --training-run $(1) --out "$(STUDY_RESULTS)" --save-training

study: study-data
	$(STUDY_MAKE) -j$(STUDY_JOBS) $(addprefix study-run-,$(STUDY_SEEDS))
	$(STUDY_MAKE) study-report

# One training run k: every method trained by the rule, planned and scored on test and zero-shot, its closed-loop
# episodes driven, and its per-query rows and training reports copied to $(STUDY_RESULTS)/run<k>/ (to be committed).
study-run-%: export OMP_NUM_THREADS := $(STUDY_THREADS)
study-run-%: setup
	mkdir -p "$(call study_folder,$*)" && for shared in 01_decoded.mcap 02_depth.mcap 03_latents.mcap vae; do \
		ln -sfn ../../$$shared "$(call study_folder,$*)/$$shared"; done
	$(SWAM) train --run-dir "$(call study_folder,$*)" --preset $(PRESET) $(STUDY_RULE) $(STUDY_SWAM_FLAGS) --seed $* --threads $(STUDY_THREADS)
	$(call study_training,$*)
	$(SWAM) chain \
		'denoise --run-dir "$(call study_folder,$*)" --seeds $(SEEDS)' \
		'refine --run-dir "$(call study_folder,$*)" --no-frames' \
		'train --run-dir "$(call study_folder,$*)" --preset $(PRESET) --world-model $(STUDY_WORLD_RULE) --seed $* --threads $(STUDY_THREADS)'
	$(call study_training,$*)
	$(SWAM) baselines --run-dir "$(call study_folder,$*)" --preset $(PRESET) $(STUDY_RULE) --seed $* $(STUDY_BASELINES)
	$(call study_training,$*)
	$(call zero_shot_of,$(call study_folder,$*),$(call zero_shot_swam,$(call study_folder,$*)) \
		$(call zero_shot_baselines,$(call study_folder,$*),--methods $(STUDY_METHODS)))
	$(SWAM) score --run-dir "$(call study_folder,$*)" --no-frames $(LPIPS)
	$(SWAM) navigate --run-dir "$(call study_folder,$*)" $(NAV_DATA) --methods $(STUDY_NAV_METHODS) --episodes-per-band $(NAV_EPISODES)
	$(PY) scripts/study_rows.py --run-dir "$(call study_folder,$*)" --training-run $* --out "$(STUDY_RESULTS)"

# Where each training run of the study stands: the steps of its chain done, the one under way, its rows.
study-status: setup
	$(PY) scripts/study_rows.py --status "$(STUDY_RUNS)/synthetic_mix" --out "$(STUDY_RESULTS)"

# The study's table from the committed rows of every finished training run: $(STUDY_RESULTS)/README.md and the
# README's headline.
study-report: setup
	$(PY) scripts/study_rows.py --report "$(STUDY_RESULTS)" $(STUDY_README)

# The paper's Table 5: each variant is trained with the full model's budget in <run>/ablation/<name>, a run folder that
# shares the run's decoded frames, depth, latents and VAE; score then adds the Table 5 analogue to report.md.
# swam_oracle_depth is the full model on the dataset's true depth (its own depth labels and latents);
# swam_no_condition_encoder the full model without the ConditionEncoder beside the transformer, and
# condition_encoder_only that encoder trained alone as a regressor (what joint modelling adds to it), swam_blend_prior
# the full model diffusing the frames' residual from the blend of start and goal latents instead of the latents,
# swam_condition_tokens the full model whose action tokens read the ConditionEncoder's feature map through attention
# instead of having its vector added, swam_no_depth the full model without depth (its one switch), swam_long the full
# model trained twice as long, swam_tsr_on_diffusion the full model whose TSR also acts on the diffusion's own x0
# estimate of the actions (the paper's loss) besides VGAR's output, swam_no_frame_loss the full model trained without
# the frames' losses (no world modelling: what predicting the frames adds to the actions). On a mix of three or more
# styles, the mix's breadth: swam_two_styles and swam_one_style train the full model, with the same budget, on the
# segments of the mix's first two styles or its first style only (scored on every style's test queries and zero-shot
# as the others).
ABLATIONS := cogvideox_joint swam_depth swam_tsr swam_depth_tsr swam_oracle_depth swam_no_condition_encoder condition_encoder_only swam_vgar \
	swam_diffusion_actions swam_no_frame_loss swam_blend_prior swam_distilled swam_condition_tokens swam_no_depth swam_long swam_tsr_on_diffusion \
	$(if $(word 3,$(MIX_STYLES)),swam_two_styles swam_one_style)
ablation_flags_cogvideox_joint := --no-depth --no-tsr --no-vgar
ablation_flags_swam_depth := --no-tsr --no-vgar
ablation_flags_swam_tsr := --no-depth --no-vgar
ablation_flags_swam_depth_tsr := --no-vgar
ablation_flags_swam_no_condition_encoder := --no-condition-encoder
ablation_flags_swam_no_frame_loss := --no-frame-loss
ablation_flags_swam_blend_prior := --frame-prior blend
ablation_flags_swam_condition_tokens := --condition-tokens encoder
ablation_flags_swam_no_depth := --no-depth
ablation_flags_swam_tsr_on_diffusion := --tsr-on-diffusion
ablation_flags_swam_two_styles := --episodes $(word 1,$(MIX_STYLES))_*,$(word 2,$(MIX_STYLES))_*
ablation_flags_swam_one_style := --episodes $(word 1,$(MIX_STYLES))_*
# Twice the budget of every other method: BUDGET_MINUTES or the preset's (its steps where it has no budget, as micro).
ablation_budget_swam_long = $(shell $(PY) -c "from swam_pipeline.model.presets import TRAIN_PRESETS; \
	c = TRAIN_PRESETS['$(PRESET)']; m = $(or $(BUDGET_MINUTES),c.budget_s / 60); \
	print(f'--budget-minutes {2 * m:g}' if m else f'--steps {2 * c.steps}')")
ablation_shared_swam_oracle_depth := 01_decoded.mcap vae
ablation_steps_swam_oracle_depth = 'depth --run-dir "$(2)" --backend dataset' 'latents --run-dir "$(2)"'
# $(1): the variant, $(2): its run folder, $(3): more training options (a training seed).
ablation_chain = $(ablation_steps_$(1)) 'train --run-dir "$(2)" --preset $(PRESET) $(or $(ablation_budget_$(1)),$(BUDGET)) $(ablation_flags_$(1)) $(3)' \
	'denoise --run-dir "$(2)" --seeds $(SEEDS)' 'refine --run-dir "$(2)" --method $(1) --no-frames'
# swam_vgar and swam_diffusion_actions: the run's own model and samples, planned with VGAR's actions or with the
# diffusion's own, whichever the checkpoint's val chose for swam.
ablation_shared_swam_vgar := 01_decoded.mcap 02_depth.mcap 03_latents.mcap vae 04_denoised.mcap ckpt
ablation_shared_swam_diffusion_actions := $(ablation_shared_swam_vgar)
planned_with_actions = 'refine --run-dir "$(RUN_DIR)/ablation/$(1)" --method $(1) --actions $(2) --no-frames'
ablation_chain_swam_vgar := $(call planned_with_actions,swam_vgar,vgar)
ablation_chain_swam_diffusion_actions := $(call planned_with_actions,swam_diffusion_actions,diffusion)
# swam_distilled: the run's model distilled into one sampling step (`swam distill`), planning the same queries.
ablation_chain_swam_distilled := 'distill --run-dir "$(RUN_DIR)" --preset $(PRESET) $(BUDGET) --out "$(RUN_DIR)/ablation/swam_distilled/ckpt"' \
	'denoise --run-dir "$(RUN_DIR)/ablation/swam_distilled" --seeds $(SEEDS)' 'refine --run-dir "$(RUN_DIR)/ablation/swam_distilled" --method swam_distilled --no-frames'
ablation_chain_condition_encoder_only = 'baselines --run-dir "$(2)" --preset $(PRESET) $(BUDGET) --methods condition_encoder_only $(3)'

ablation: pipeline $(addprefix ablation-,$(ABLATIONS))
	$(SWAM) score --run-dir "$(RUN_DIR)" $(LPIPS)
	@echo "ablation done: $(RUN_DIR)/report.md has the Table 5 analogue"

ablation-%: setup
	mkdir -p "$(RUN_DIR)/ablation/$*"
	for shared in $(or $(ablation_shared_$*),01_decoded.mcap 02_depth.mcap 03_latents.mcap vae); do ln -sfn ../../$$shared "$(RUN_DIR)/ablation/$*/$$shared"; done
	$(SWAM) chain $(call $(if $(ablation_chain_$*),ablation_chain_$*,ablation_chain),$*,$(RUN_DIR)/ablation/$*)
	$(call ablation_zero_shot,$*)

# A variant's spread over training runs: trained again with training seeds 1 and 2 in <run>/ablation/<name>/seeds/<k>
# (sharing the variant's 01-03 files and VAE), as `make seeds` does for the run's methods; `swam score` (or `make
# ablation`) then gives its row the mean and std over the three training runs. Not swam_vgar, swam_diffusion_actions
# nor swam_distilled, which plan with the run's own model.
ablation-seeds-%: ablation-%
	$(if $(filter swam_vgar swam_diffusion_actions swam_distilled,$*),$(error $* plans with the run's own model: it has no training runs of its own))
	$(foreach k,$(TRAINING_SEEDS),mkdir -p "$(RUN_DIR)/ablation/$*/seeds/$(k)" && \
		for shared in 01_decoded.mcap 02_depth.mcap 03_latents.mcap vae; do \
		ln -sfn ../../$$shared "$(RUN_DIR)/ablation/$*/seeds/$(k)/$$shared"; done && $(SWAM) chain $(call $(if \
		$(ablation_chain_$*),ablation_chain_$*,ablation_chain),$*,$(RUN_DIR)/ablation/$*/seeds/$(k),--seed $(k)) && ) true

# Long horizons (the paper's M9): a world of longer trajectories (synthetic data), a model trained on segments of 9, 17,
# 33 and 65 frames with its rotary positions interpolated in time, and plans of 8 and HORIZONS steps on the test
# queries with the goal that far ahead -> $(LONG_DIR)/report.md, "Long horizons" (docs/model.md, "Long horizons").
HORIZONS ?= 16,32,64
LONG_FRAMES ?= $(if $(filter micro,$(PRESET)),20,96)
LONG_TRAIN ?= $(if $(filter micro,$(PRESET)),3,150)
LONG_TEST ?= $(if $(filter micro,$(PRESET)),1,15)
LONG_QUERIES ?= $(if $(filter micro,$(PRESET)),2,25)
space := $(subst ,, )
LONG_LENGTHS ?= $(subst $(space),$(comma),$(strip 9 $(foreach h,$(subst $(comma), ,$(HORIZONS)),$(shell echo $$(($(h) + 1))))))
LONG_DIR := $(RUNS)/$(DATA)_long
LONG_DEPTH := --backend $(DEPTH_BACKEND) $(if $(filter learned,$(DEPTH_BACKEND)),--weights "$(if $(DEPTH_WEIGHTS),$(DEPTH_WEIGHTS),$(LONG_DIR)/depth_model)",$(if $(DEPTH_WEIGHTS),--weights "$(DEPTH_WEIGHTS)"))

horizons: setup
	$(SWAM) chain 'world --preset $(PRESET) --frames $(LONG_FRAMES) --train $(LONG_TRAIN) --test $(LONG_TEST) --queries $(LONG_QUERIES) --out "$(DATA_DIR)_long"' \
		'decode --data $(DATA) --data-dir "$(DATA_DIR)_long" --run-dir "$(LONG_DIR)" --queries $(LONG_QUERIES) --horizons $(HORIZONS)' \
		$(if $(and $(filter learned,$(DEPTH_BACKEND)),$(if $(DEPTH_WEIGHTS),,1)),'fit-depth --run-dir "$(LONG_DIR)" --preset $(PRESET)') \
		'depth --run-dir "$(LONG_DIR)" $(LONG_DEPTH)' \
		$(if $(VAE),,'fit-vae --run-dir "$(LONG_DIR)" --preset $(PRESET)') \
		'latents --run-dir "$(LONG_DIR)" --segment-lengths $(LONG_LENGTHS) $(if $(VAE),--vae "$(VAE)")' \
		'train --run-dir "$(LONG_DIR)" --preset $(PRESET) $(BUDGET) --variable-length' \
		$(foreach h,8 $(subst $(comma), ,$(HORIZONS)),'denoise --run-dir "$(LONG_DIR)" --seeds $(SEEDS) --horizon $(h)' 'refine --run-dir "$(LONG_DIR)" --horizon $(h)') \
		'score --run-dir "$(LONG_DIR)" --no-frames $(LPIPS)'
	@echo "horizons done: $(LONG_DIR)/report.md has the per-horizon table; 05_plan_h<H>.mcap the H-step rollouts"

# Closed-loop navigation on a finished run: each method drives the embedded world's robot from a start pose to a goal
# image on the seeded episode set of the test scenes (docs/navigation.md) -> $(RUN_DIR)/07_navigate.mcap, navigate.json.
NAV_METHODS ?= oracle,mean_path,gnm,nomad,swam
# Episodes per goal band (of each world of a MIX run, each driven with its own spacing: about as many in all).
NAV_EPISODES ?= $(if $(MIX),9,34)
NAV_DATA := $(if $(MIX),$(foreach style,$(MIX_STYLES),--data-dir "$(DATA_DIR)_$(style)"),--data-dir "$(DATA_DIR)")

# Then `make seeds`' models (where they exist) drive the same episodes: the report's spread over training runs.
NAV_SEED_METHODS ?= gnm,nomad,swam

navigate: setup
	$(SWAM) navigate --run-dir "$(RUN_DIR)" $(NAV_DATA) --methods $(NAV_METHODS) --episodes-per-band $(NAV_EPISODES)
	for k in $(TRAINING_SEEDS); do if [ -d "$(RUN_DIR)/seeds/$$k/ckpt" ]; then \
		$(SWAM) navigate --run-dir "$(RUN_DIR)/seeds/$$k" $(NAV_DATA) --methods $(NAV_SEED_METHODS) \
			--episodes-per-band $(NAV_EPISODES) || exit 1; fi; done

# The same episodes across processes: `swam live` plans on loopback and `swam sim` drives the robot at the world's rate
# with its plans (SIM_CLOCK=lockstep waits for each frame's plan) -> $(RUN_DIR)/07_sim.mcap, sim.json.
SIM_CLOCK ?= realtime

# A MIX run's robot is the first style's, planned at its waypoint spacing.
SIM_STYLE := $(firstword $(MIX_STYLES))
SIM_DATA := $(if $(MIX),$(DATA_DIR)_$(SIM_STYLE),$(DATA_DIR))
SIM_SPACING = $(if $(MIX),--spacing $(shell $(PY) -c "from swam_pipeline.world.style import load_style; \
	print(load_style('$(SIM_STYLE)').world.waypoint_spacing_m)"))

sim: setup
	$(SWAM) live --ckpt "$(RUN_DIR)/ckpt" --no-record $(SIM_SPACING) & live=$$!; \
	$(SWAM) sim --run-dir "$(RUN_DIR)" --data-dir "$(SIM_DATA)" --episodes-per-band $(NAV_EPISODES) --clock $(SIM_CLOCK) \
		--label swam_live; status=$$?; kill -INT $$live; wait $$live; exit $$status

# The spread over training runs: every learned method trained again with training seeds 1 and 2 (seed 0 is the run
# itself) in <run>/seeds/<k>, on the run's data; score then reports mean ± std over the three training runs.
# Training runs behind the headline rows: the run itself (seed 0) and TRAINING_RUNS - 1 more from `make seeds`.
TRAINING_RUNS ?= 3
TRAINING_SEEDS := $(shell seq 1 $$(( $(TRAINING_RUNS) - 1 )))

seeds: pipeline $(addprefix seed-,$(TRAINING_SEEDS))
	$(SWAM) score --run-dir "$(RUN_DIR)" $(LPIPS)
	@echo "seeds done: $(RUN_DIR)/report.md shows the spread over training runs"

# Queries of another run folder, $(1)/$(2) (zero_shot, val), planned and scored with the models trained in $(1):
# $(3) goes to every step, $(4) to refine alone.
planned_by_swam = 'denoise --run-dir "$(1)/$(2)" --ckpt "$(1)/ckpt" --seeds $(SEEDS) $(3)' \
	'refine --run-dir "$(1)/$(2)" --ckpt "$(1)/ckpt" --no-frames $(3) $(4)'
planned_by_baselines = 'baselines --run-dir "$(1)/$(2)" --preset $(PRESET) --seeds $(SEEDS) --models-from "$(1)" \
	--sequential-timing 0 $(3) $(LPIPS)'
scored_with = 'score --run-dir "$(1)/$(2)" --ckpt "$(1)/ckpt" --no-frames $(3) $(LPIPS)'

# The zero-shot row over training runs and per ablation: models trained on the run's data in $(1) plan the unseen
# style's queries in $(1)/zero_shot (sharing the run's zero_shot/ 01-03 files) with the chain steps $(2).
ifneq ($(and $(filter synthetic,$(DATA)),$(ZERO_SHOT)),)
zero_shot_of = mkdir -p "$(1)/zero_shot" && \
	for shared in 01_decoded.mcap 02_depth.mcap 03_latents.mcap; do \
		ln -sfn ../../../zero_shot/$$shared "$(1)/zero_shot/$$shared"; done && \
	$(SWAM) chain $(2) $(call scored_with,$(1),zero_shot,$(3))
# $(1): the folder of a SWAM checkpoint; $(2): refine's options.
zero_shot_swam = $(call planned_by_swam,$(1),zero_shot,,$(2))
zero_shot_baselines = $(call planned_by_baselines,$(1),zero_shot,$(2))
seed_zero_shot = $(call zero_shot_of,$(RUN_DIR)/seeds/$(1),$(call zero_shot_swam,$(RUN_DIR)/seeds/$(1)) $(call zero_shot_baselines,$(RUN_DIR)/seeds/$(1)))
# Every variant with models of its own trained on the run's depth (not swam_oracle_depth, nor swam_vgar: the run's model).
ZERO_SHOT_ABLATIONS := $(filter-out swam_oracle_depth swam_vgar swam_diffusion_actions,$(ABLATIONS))
ablation_zero_shot = $(if $(filter $(ZERO_SHOT_ABLATIONS),$(1)),$(call zero_shot_of,$(RUN_DIR)/ablation/$(1),$(if \
	$(filter condition_encoder_only,$(1)),$(call zero_shot_baselines,$(RUN_DIR)/ablation/$(1),--methods $(1)),$(call \
	zero_shot_swam,$(RUN_DIR)/ablation/$(1),--method $(1))),--no-diagnostics))
endif

seed-%: setup
	mkdir -p "$(RUN_DIR)/seeds/$*"
	for shared in 01_decoded.mcap 02_depth.mcap 03_latents.mcap vae; do ln -sfn ../../$$shared "$(RUN_DIR)/seeds/$*/$$shared"; done
	$(SWAM) chain 'train --run-dir "$(RUN_DIR)/seeds/$*" --preset $(PRESET) $(BUDGET) --seed $*' \
		'denoise --run-dir "$(RUN_DIR)/seeds/$*" --seeds $(SEEDS)' 'refine --run-dir "$(RUN_DIR)/seeds/$*" --no-frames' \
		'train --run-dir "$(RUN_DIR)/seeds/$*" --preset $(PRESET) $(BUDGET) --world-model --seed $*' \
		'baselines --run-dir "$(RUN_DIR)/seeds/$*" --preset $(PRESET) $(BUDGET) --seed $* --seeds $(SEEDS) $(LPIPS)'
	$(call seed_zero_shot,$*)

# The run's models (and `make seeds`' where they exist) on the run's val queries, each in <folder>/val: every method's
# val ATE beside its test ATE and the mean path's in the report, where "better than the mean path" is judged without
# reading test (the chain runs with the test split held out).
val_of = mkdir -p "$(1)/val" && for shared in 01_decoded.mcap 02_depth.mcap 03_latents.mcap vae; do \
		ln -sfn ../$$shared "$(1)/val/$$shared"; done && SWAM_HELD_OUT=test $(SWAM) chain \
	$(call planned_by_swam,$(1),val,--split val) $(call planned_by_baselines,$(1),val,--split val) \
	$(call scored_with,$(1),val,--split val --no-diagnostics)

val: setup
	$(call val_of,$(RUN_DIR))
	$(foreach k,$(TRAINING_SEEDS),$(if $(wildcard $(RUN_DIR)/seeds/$(k)/ckpt),$(call val_of,$(RUN_DIR)/seeds/$(k)) && )) true
	$(SWAM) score --run-dir "$(RUN_DIR)" $(LPIPS)
	@echo "val done: $(RUN_DIR)/report.md compares every method with the mean path on val"

test: setup mcapcheck viewer-setup lint docs-check
	MCAPCHECK=$(abspath $(MCAPCHECK_DIR))/check.mjs $(PY) -m pytest -q

# Every make and swam command in README.md and docs/ names what exists, every link resolves, and the README's
# headline figures equal docs/results/ (after a new measured run: python scripts/docs_check.py --snapshot RUN_DIR).
docs-check: setup
	$(PY) scripts/docs_check.py

# ruff's formatter and linter (pyproject's [tool.ruff]); `make format` rewrites, `make lint` only checks.
lint: setup
	$(PY) -m ruff format --check --quiet .
	$(PY) -m ruff check --quiet .

format: setup
	$(PY) -m ruff format --quiet .
	$(PY) -m ruff check --fix --quiet .

# Rerun's web viewer in headless Chromium (tools/viewer: @sparticuz/chromium and puppeteer-core, pinned), for
# `make screenshots` and the viewer test; skipped without npm.
VIEWER_TOOLS := tools/viewer
viewer-setup:
	@if [ -f $(VIEWER_TOOLS)/node_modules/.package-lock.json ]; then :; \
	elif command -v npm >/dev/null; then (cd $(VIEWER_TOOLS) && npm ci --silent --no-audit --no-fund); \
	else echo "viewer-setup: npm not found; the screenshot test will be skipped"; fi

# A screenshot of every file kind of RUN_DIR in Rerun's web viewer, each judged (not blank, no error, every panel):
# docs/images/viewer/<file>.png and checks.json (docs/foxglove.md shows them). Runs the pipeline first where RUN_DIR
# has no scores, and a few closed-loop episodes where it has no 07_navigate.mcap.
SCREENSHOT_FILES ?=
screenshots: setup viewer-setup
	test -n "$(SCREENSHOT_FILES)" || test -f "$(RUN_DIR)/06_scores.mcap" || $(MAKE) pipeline
	test -n "$(SCREENSHOT_FILES)" || test -f "$(RUN_DIR)/07_navigate.mcap" || $(SWAM) navigate --run-dir "$(RUN_DIR)" \
		$(NAV_DATA) --methods oracle,mean_path,gnm,swam --episodes-per-band 1 --bands 8,16
	$(PY) scripts/screenshots.py --run-dir "$(RUN_DIR)" $(SCREENSHOT_FILES)

mcapcheck:
	@if [ -f $(MCAPCHECK_DIR)/node_modules/.package-lock.json ]; then :; \
	elif command -v npm >/dev/null && [ -f $(MCAPCHECK_SRC)/check.mjs ]; then \
		rm -rf $(MCAPCHECK_DIR) && mkdir -p $(dir $(MCAPCHECK_DIR)) && cp -r $(MCAPCHECK_SRC) $(MCAPCHECK_DIR) && chmod -R u+w $(MCAPCHECK_DIR) \
		&& (cd $(MCAPCHECK_DIR) && npm ci --silent --no-audit --no-fund); \
	else echo "mcapcheck: node/npm or $(MCAPCHECK_SRC) not found; the MCAP cross-check tests will be skipped"; fi

proto: setup
	$(PY) scripts/gen_proto.py

bench: setup
	$(PY) bench/bench_render.py
	$(PY) bench/bench_decode.py
	$(PY) bench/bench_vae.py
	$(PY) bench/bench_train.py
	$(PY) bench/bench_plan.py
	$(PY) bench/bench_live.py

clean:
	rm -rf $(RUNS) .pytest_cache

# Two commands on a fresh machine: `make demo` and `make test`. Both install into .venv when needed.
PYTHON ?= python3
VENV ?= .venv
TORCH_VERSION ?= 2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(TORCH_VERSION)

.PHONY: install demo test lint format bench clean docs docs-serve docs-figures

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first, pinned: an unpinned torch pulls a multi-GB CUDA build on this machine class
	$(BIN)/python -m pip install -q torch==$(TORCH_VERSION)
	$(BIN)/python -m pip install -q -e '.[dev,docs,ray,onnx,openvino,fast]'
	touch $@

install: $(STAMP)

demo: install
	PYTHONDONTWRITEBYTECODE= $(BIN)/vilam-viz demo

# The whole suite, in parallel on the available cores (pytest-xdist; TEST_WORKERS=0 runs it serially).
# loadgroup: one test at a time to whichever worker is free, the Ray tests on one worker
# (tests/conftest.py orders the slow modules first and names that group).
# PYTHONDONTWRITEBYTECODE emptied: where the environment sets it, every test's `vilam-viz` child
# process would compile the package's sources again (0.1-0.4 s each, measured on the sample replay).
TEST_WORKERS ?= auto
test: install
	PYTHONDONTWRITEBYTECODE= $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

lint: install
	$(BIN)/ruff check vilam_viz tests benchmarks docs/hooks
	$(BIN)/ruff format --check vilam_viz tests benchmarks docs/hooks
	$(BIN)/mypy

format: install
	$(BIN)/ruff format vilam_viz tests benchmarks docs/hooks
	$(BIN)/ruff check --fix vilam_viz tests benchmarks docs/hooks

clean:
	rm -rf $(VENV) runs site .pytest_cache .mypy_cache .ruff_cache

# The manual (docs/, mkdocs.yml): built strictly, so a warning, a broken link or anchor fails.
export NO_MKDOCS_2_WARNING := 1
docs: install
	$(BIN)/mkdocs build --strict --site-dir site

docs-serve: install
	$(BIN)/mkdocs serve

# The manual's pictures, made by the project's own commands: the demo run and its attention grid;
# the Rerun viewer at frame 55 where a Vulkan driver is present; the Spot bag's attention grid
# (docs/recordings.md) where the real recordings lie beside the clone. Pictures that cannot be made
# here keep their committed version.
DOCS_FIG_RUN ?= runs/docs-figures
DOCS_REALBAGS ?= $(or $(VILAM_REALBAGS),../shared/realbags)
DOCS_SPOT_BAG := $(DOCS_REALBAGS)/cv_image_transport/test/data/compressed.bag
docs-figures: install
	rm -rf $(DOCS_FIG_RUN) $(DOCS_FIG_RUN)-spot
	$(BIN)/vilam-viz demo --out $(DOCS_FIG_RUN)
	$(BIN)/vilam-viz export $(DOCS_FIG_RUN) --screenshot 55
	if [ -f $(DOCS_SPOT_BAG) ]; then \
	  $(BIN)/vilam-viz replay $(DOCS_SPOT_BAG) --out $(DOCS_FIG_RUN)-spot && \
	  $(BIN)/vilam-viz export $(DOCS_FIG_RUN)-spot || exit 1; fi
	$(BIN)/python docs/hooks/figures.py \
	  $(DOCS_FIG_RUN)/figures/attention_grid.png=docs/demo_attention_grid.jpg \
	  '$(DOCS_FIG_RUN)/figures/viewer_frame_55.png?=docs/replay_demo.jpg' \
	  '$(DOCS_FIG_RUN)-spot/figures/attention_grid.png?=docs/realbag_spot_grid.jpg'

# The sample teacher (models): synthetic recordings of the four scenarios (trials 100-107, kept
# apart from the low trial numbers the demo and evaluation use), then `vilam-viz pretrain` with
# the small preset for SAMPLE_TEACHER_EPOCHS epochs; the result is committed under
# recordings/models/sample_teacher/ (SAMPLE_TEACHER_EXPORT). Recordings already written are
# reused (delete SAMPLE_TEACHER_DIR to regenerate them). Prints its wall time: about 41 min on the
# shared 2-core machine under load 9-17 (32 recordings, then 5 epochs of 73 steps; no LR schedule).
SAMPLE_TEACHER_DIR ?= runs/sample-teacher
# Which worlds the sample models' training recordings come from: empty for the v1-v4 tables'
# scenario<N>.yaml (the committed recordings/models/sample_*), or v2 (the calibrated worlds,
# configs/scenarios/scenario<N>_v2.yaml; `make sample-models-v2` sets it).
SAMPLE_WORLD ?=
SAMPLE_WORLD_FLAG = $(if $(SAMPLE_WORLD),--world $(SAMPLE_WORLD))
SAMPLE_TEACHER_TRIALS ?= 100 101 102 103 104 105 106 107
SAMPLE_TEACHER_EPOCHS ?= 5
SAMPLE_TEACHER_EXPORT ?= recordings/models/sample_teacher
.PHONY: sample-teacher
sample-teacher: install
	mkdir -p $(SAMPLE_TEACHER_DIR)/recordings
	date +%s > $(SAMPLE_TEACHER_DIR)/started
	for s in 1 2 3 4; do for t in $(SAMPLE_TEACHER_TRIALS); do \
	  test -s $(SAMPLE_TEACHER_DIR)/recordings/scenario$$s-trial$$t.bag.scenario.yaml || \
	  $(BIN)/vilam-viz simulate --scenario $$s --seed $$t $(SAMPLE_WORLD_FLAG) \
	    --out $(SAMPLE_TEACHER_DIR)/recordings/scenario$$s-trial$$t.bag || exit 1; \
	done; done
	@echo "sample-teacher: recordings after $$(( $$(date +%s) - $$(cat $(SAMPLE_TEACHER_DIR)/started) )) s"
	rm -rf $(SAMPLE_TEACHER_DIR)/run
	$(BIN)/vilam-viz pretrain --config configs/models/vanp_small.yaml --no-resume \
	  --set pretrain.epochs=$(SAMPLE_TEACHER_EPOCHS) \
	  $(SAMPLE_TEACHER_DIR)/recordings/*.bag --out $(SAMPLE_TEACHER_DIR)/run \
	  --export $(SAMPLE_TEACHER_EXPORT) --export-half
	@echo "sample-teacher: took $$(( $$(date +%s) - $$(cat $(SAMPLE_TEACHER_DIR)/started) )) s wall"

# The committed synthetic sample recording (scenario 2, trial 0, 15 s; expert driver as the human).
SAMPLE_RECORDING := recordings/sample/scenario2_seed0.bag
.PHONY: sample-recording
sample-recording: install
	$(BIN)/vilam-viz simulate --scenario 2 --seed 0 --duration 15 --out $(SAMPLE_RECORDING) \
		--set rates.jpeg_quality=60 --set rates.odom_hz=30

# The sample students (train): synthetic recordings of the four scenarios (trials 200-209, apart
# from the teacher's 100-107 and the low trial numbers the demo and evaluation use), driven by the
# expert, plus the training trials 200-207 driven once more by the dwa_lidar planner
# (`simulate --driver dwa_lidar`: the states a learned planner reaches, into the curb and up to the
# fence, which the expert never shows; chosen on training seeds, docs/distillation.md), annotated by
# the scene-aware ORACLE oracle-scene-v1 (people, curbs, obstacles, dead ends; a stand-in for the
# VLM) and, for the ablation, the people-only oracle-gt-v1; then `vilam-viz distill` from the
# committed sample teacher: with image history (motion map), without it, and with history toward
# the people-only target. Trials 208-209 of each scenario are held out. Committed under
# recordings/models/sample_student/, sample_student_no_history/ and sample_student_people_only/.
# Recordings and annotations already made are reused (delete SAMPLE_STUDENT_DIR to redo them).
SAMPLE_STUDENT_DIR ?= runs/sample-student
SAMPLE_STUDENT_TRIALS ?= 200 201 202 203 204 205 206 207 208 209
SAMPLE_STUDENT_DRIVEN ?= 200 201 202 203 204 205 206 207
SAMPLE_STUDENT_VAL ?= [scenario1-trial208,scenario2-trial208,scenario3-trial208,scenario4-trial208,scenario1-trial209,scenario2-trial209,scenario3-trial209,scenario4-trial209]
SAMPLE_STUDENT_TEACHER ?= recordings/models/sample_teacher
SAMPLE_STUDENT_EXPORT ?= recordings/models
SAMPLE_STUDENT_VARIANTS ?= small:scene:sample_student no_history:scene:sample_student_no_history small:people:sample_student_people_only
.PHONY: sample-student sample-student-data
sample-student-data: install
	mkdir -p $(SAMPLE_STUDENT_DIR)/recordings
	date +%s > $(SAMPLE_STUDENT_DIR)/started
	for s in 1 2 3 4; do for t in $(SAMPLE_STUDENT_TRIALS); do \
	  test -s $(SAMPLE_STUDENT_DIR)/recordings/scenario$$s-trial$$t.bag.scenario.yaml || \
	  $(BIN)/vilam-viz simulate --scenario $$s --seed $$t $(SAMPLE_WORLD_FLAG) \
	    --out $(SAMPLE_STUDENT_DIR)/recordings/scenario$$s-trial$$t.bag || exit 1; \
	done; done
	mkdir -p $(SAMPLE_STUDENT_DIR)/recordings-dwa
	for s in 1 2 3 4; do for t in $(SAMPLE_STUDENT_DRIVEN); do \
	  test -s $(SAMPLE_STUDENT_DIR)/recordings-dwa/scenario$$s-trial$$t-dwa.bag.scenario.yaml || \
	  $(BIN)/vilam-viz simulate --scenario $$s --seed $$t --driver dwa_lidar $(SAMPLE_WORLD_FLAG) \
	    --out $(SAMPLE_STUDENT_DIR)/recordings-dwa/scenario$$s-trial$$t-dwa.bag || exit 1; \
	done; done
	$(BIN)/vilam-viz annotate $(SAMPLE_STUDENT_DIR)/recordings/*.bag $(SAMPLE_STUDENT_DIR)/recordings-dwa/*.bag \
	  --vlm oracle --every 0.25s \
	  --set oracle.model=oracle-scene-v1 --out $(SAMPLE_STUDENT_DIR)/annotations-scene.jsonl
	$(BIN)/vilam-viz annotate $(SAMPLE_STUDENT_DIR)/recordings/*.bag $(SAMPLE_STUDENT_DIR)/recordings-dwa/*.bag \
	  --vlm oracle --every 0.25s \
	  --set oracle.model=oracle-gt-v1 --out $(SAMPLE_STUDENT_DIR)/annotations-people.jsonl
	@echo "sample-student: data after $$(( $$(date +%s) - $$(cat $(SAMPLE_STUDENT_DIR)/started) )) s"
sample-student: sample-student-data
	for v in $(SAMPLE_STUDENT_VARIANTS); do \
	  preset=$${v%%:*}; rest=$${v#*:}; target=$${rest%%:*}; name=$${rest#*:}; \
	  rm -rf $(SAMPLE_STUDENT_DIR)/$$name; \
	  $(BIN)/vilam-viz distill --config configs/models/vilam_$$preset.yaml --no-resume --no-merged \
	    --teacher $(SAMPLE_STUDENT_TEACHER) \
	    --annotations $(SAMPLE_STUDENT_DIR)/annotations-$$target.jsonl \
	    $(SAMPLE_STUDENT_DIR)/recordings/*.bag $(SAMPLE_STUDENT_DIR)/recordings-dwa/*.bag \
	    --set 'distill.val_recordings=$(SAMPLE_STUDENT_VAL)' \
	    --out $(SAMPLE_STUDENT_DIR)/$$name --export $(SAMPLE_STUDENT_EXPORT)/$$name || exit 1; \
	done
	@echo "sample-student: took $$(( $$(date +%s) - $$(cat $(SAMPLE_STUDENT_DIR)/started) )) s wall"

# The v2 sample models (issue 24; configs/evaluate_v2.yaml; recordings/models/v2/): the teacher
# and the students' data as above on the v2 worlds (the same trials), then the students by the
# recipe round 7 kept on training seeds (docs/distillation.md): one DAgger iteration, the
# committed recipe's student driving trials 200-207 in closed loop, its states annotated and
# added. About 75 min of wall time on the 2-core machine.
SAMPLE_V2_EXPORT ?= recordings/models/v2
.PHONY: sample-models-v2
sample-models-v2: install
	$(MAKE) sample-teacher SAMPLE_WORLD=v2 SAMPLE_TEACHER_DIR=runs/v2/sample-teacher \
	  SAMPLE_TEACHER_EXPORT=runs/v2/models/sample_teacher
	$(MAKE) sample-student-data SAMPLE_WORLD=v2 SAMPLE_STUDENT_DIR=runs/v2/sample-student
	docs/sweeps/issue24-curb/build-students.sh $(SAMPLE_V2_EXPORT)
	rm -rf $(SAMPLE_V2_EXPORT)/sample_teacher && cp -r runs/v2/models/sample_teacher $(SAMPLE_V2_EXPORT)/

# The attention probe of the sample models on the students' held-out trials (208-209): mean map
# value on people / curbs+obstacles / elsewhere from ground truth, per model and for both oracles.
.PHONY: sample-probe
sample-probe: install
	$(BIN)/python -m vilam_viz.train.probe_models --teacher $(SAMPLE_STUDENT_TEACHER) \
	  --student vilam=$(SAMPLE_STUDENT_EXPORT)/sample_student \
	  --student vilam_no_history=$(SAMPLE_STUDENT_EXPORT)/sample_student_no_history \
	  --student vilam_people_only=$(SAMPLE_STUDENT_EXPORT)/sample_student_people_only \
	  --out $(SAMPLE_STUDENT_DIR)/probe.json $(SAMPLE_STUDENT_DIR)/recordings/scenario?-trial20[89].bag

# The closed-loop table (docs/evaluation.md): 4 simulated scenarios × 10 trials × 5 methods plus
# two ViLAM rows (people-only target; the paper's soc = max), with the sample models; episodes in EVAL_WORKERS processes; re-running resumes the missing episodes.
# EVAL_WORLD=v2 runs it in the calibrated worlds (configs/scenarios/scenario<N>_v2.yaml) with the
# models rebuilt on them (configs/evaluate_v2.yaml); empty (the default): the v1-v4 tables'
# scenario<N>.yaml and models.
EVAL_OUT ?= runs/eval_full
EVAL_WORKERS ?= 2
# The rows are configs/evaluate.yaml's methods.run (the one list of the table's methods).
EVAL_TRIALS ?= 10
EVAL_WORLD ?=
# A world with its own evaluate config (configs/evaluate_v2.yaml: the v2 worlds and the models
# rebuilt on them) uses it; another world runs the default models in it.
EVAL_CONFIG ?= $(if $(EVAL_WORLD),$(wildcard configs/evaluate_$(EVAL_WORLD).yaml))
# Extra evaluate options, e.g. EVAL_FLAGS='--no-rrd --set first_seed=5000'.
EVAL_FLAGS ?=
.PHONY: eval-table
eval-table: install
	$(BIN)/vilam-viz evaluate --scenarios 1,2,3,4 --trials $(EVAL_TRIALS) \
	  --workers $(EVAL_WORKERS) \
	  $(if $(EVAL_CONFIG),--config $(EVAL_CONFIG),$(if $(EVAL_WORLD),--world $(EVAL_WORLD) \
	    --set rerun.candidates_reach_m=1.0)) \
	  $(EVAL_FLAGS) --out $(EVAL_OUT)

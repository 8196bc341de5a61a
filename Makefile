# hdreprel: `make demo` and `make test` set everything up themselves (scripts/bootstrap.sh).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.bootstrapped
DOMAIN ?= taxi
# a bundled domain's name, or the path of a domain file (its NAME.toml beside it)
DOMAIN_NAME = $(basename $(notdir $(DOMAIN)))
TASK ?= 1
AGENT ?= hdreprel
SEED ?= 0
STEPS ?= 100000
RUN ?= runs/$(DOMAIN_NAME)-$(TASK)-$(AGENT)-s$(SEED)
ARGS ?=
# pytest's workers (pytest-xdist): one a CPU; a test file stays on one worker, so a file's
# module fixtures (a trained run, a built wheel) are made once
TEST_WORKERS ?= auto
PYTEST := $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile
SWIPL_TEST := swipl --on-error=status -g run_knowledge_tests -t halt tests/prolog/test_knowledge.pl

.PHONY: setup demo test test-prolog test-python lint bench repl train resume eval explain \
	transfer reproduce figures baselines plan-choice replay-ratio clean

$(STAMP): pyproject.toml scripts/bootstrap.sh
	VENV=$(VENV) bash scripts/bootstrap.sh
	touch $@

setup: $(STAMP)

demo: setup
	$(VENV)/bin/hdreprel plan taxi --passengers 3 --seed 0
	$(VENV)/bin/hdreprel abstraction taxi 'drop(p1)'
	$(VENV)/bin/hdreprel plan craftworld --task make_bread --seed 0
	$(VENV)/bin/hdreprel abstraction craftworld 'go_to(axe)'
	$(VENV)/bin/hdreprel train --domain taxi --task 1 --steps 30000 --eval-every 5000 \
		--out runs/demo-$$(date +%Y%m%d-%H%M%S)

# Both suites run; the target fails if either fails.
test: setup
	@status=0; \
	$(SWIPL_TEST) || status=1; \
	$(PYTEST) || status=1; \
	exit $$status

test-prolog: setup
	$(SWIPL_TEST)

test-python: setup
	$(PYTEST)

lint: setup
	$(VENV)/bin/ruff check hdreprel tests benchmarks
	$(VENV)/bin/mypy

bench: setup
	$(PY) benchmarks/bench_prolog.py
	$(PY) benchmarks/bench_envs.py
	$(PY) benchmarks/bench_check.py
	$(PY) benchmarks/bench_updates.py
	$(PY) benchmarks/bench_train.py
	$(PY) benchmarks/bench_baselines.py

# Training: make train DOMAIN=taxi TASK=1 AGENT=hdreprel SEED=0 [STEPS=100000] [RUN=folder]
# (DOMAIN=path/to/office.pl trains a domain outside the package: runs/office-...)
train: setup
	$(VENV)/bin/hdreprel train --domain $(DOMAIN) --task $(TASK) --agent $(AGENT) \
		--seed $(SEED) --steps $(STEPS) --out $(RUN) $(ARGS)

# Continue an interrupted run (same variables, or RUN=folder)
resume: setup
	$(VENV)/bin/hdreprel train --out $(RUN) --resume

# Greedy evaluation of a run: make eval RUN=folder [PASSENGERS=3] [EPISODES=100] [CHECKPOINT=best]
eval: setup
	$(VENV)/bin/hdreprel eval $(RUN) $(if $(PASSENGERS),--passengers $(PASSENGERS)) \
		$(if $(EPISODES),--episodes $(EPISODES)) $(if $(CHECKPOINT),--checkpoint $(CHECKPOINT))

# Watch one greedy episode of a run, step by step: make explain RUN=folder [PASSENGERS=3]
# [CHECKPOINT=best] [ARGS="--seed 7 --gif episode.gif"] (ARGS="--probe": its networks on fresh maps)
explain: setup
	$(VENV)/bin/hdreprel explain $(RUN) $(if $(PASSENGERS),--passengers $(PASSENGERS)) \
		$(if $(CHECKPOINT),--checkpoint $(CHECKPOINT)) $(ARGS)

# Transfer (+T): make transfer FROM=runs/taxi-1-hdreprel-s0 TASK=2 [AGENT=hdreprel SEED=0]
transfer: setup
	$(VENV)/bin/hdreprel train --domain $(DOMAIN) --task $(TASK) --agent $(AGENT) \
		--seed $(SEED) --steps $(STEPS) --from $(FROM) --out $(RUN)+T $(ARGS)

# The paper's Figures 5 and 6: every (task, agent, seed) of GRID on Ray (a local cluster, or
# RAY_ADDRESS's); run it again to resume. Then the report from the runs' committed results.
GRID ?= experiments/paper.toml
reproduce: setup
	$(VENV)/bin/hdreprel experiment $(GRID) $(ARGS)

# The README's results table and docs/results.md, docs/office/results.md,
# docs/craftworld-lr/results.md and docs/baselines/results.md with their figures.
figures: setup
	$(VENV)/bin/hdreprel report results/paper --out docs --readme README.md
	$(VENV)/bin/hdreprel report results/office --out docs/office
	$(VENV)/bin/hdreprel report results/craftworld-lr --out docs/craftworld-lr
	$(VENV)/bin/hdreprel report results/sb3-ppo-settings --out docs/sb3-ppo-settings
	$(MAKE) baselines

# docs/baselines/: Q1 against the SB3 baselines and the ablation ladder, the runs of
# experiments/baselines.toml (make reproduce GRID=experiments/baselines.toml) reported with
# the paper's and the office grid's HDRePReL and DQN runs of the same tasks, on its tasks
# alone (tests/test_grid.py checks that BASELINE_TASKS are the grid file's).
BASELINE_TASKS := taxi-1,taxi-2,make_bread,deliver_both
baselines: setup
	$(VENV)/bin/hdreprel report results/paper results/office results/baselines \
		--tasks $(BASELINE_TASKS) --out docs/baselines

# docs/plan-choice/: --plan-choice learned against the planner's first plan, the runs of
# experiments/plan-choice.toml reported with the paper's and the office grid's HDRePReL runs of
# the same tasks, with the greedy episode lengths against the shortest possible.
PLAN_CHOICE_TASKS := taxi-2,taxi-3,deliver_both
plan-choice: setup
	$(VENV)/bin/hdreprel report results/paper results/office results/plan-choice \
		--tasks $(PLAN_CHOICE_TASKS) --out docs/plan-choice

# docs/replay-ratio/: updates_per_step 0.25 and 0.5, the runs of experiments/replay-ratio.toml,
# reported with the paper's and the office grid's HDRePReL runs (ratio 1) of the same tasks.
REPLAY_RATIO_TASKS := taxi-2,make_bread,deliver_both
replay-ratio: setup
	$(VENV)/bin/hdreprel report results/paper results/office results/replay-ratio \
		--tasks $(REPLAY_RATIO_TASKS) --out docs/replay-ratio

# A Prolog prompt with the planner, the reasoner and one domain loaded (DOMAIN=taxi, craftworld
# or a path to a domain file).
repl: setup
	@file='$(subst ','\'',$(DOMAIN))'; case "$$file" in *.pl) ;; *) file=domains/$$file.pl ;; esac; \
	swipl -q -g "use_module(prolog/hdreprel)" \
		-g "current_prolog_flag(argv, [File|_]), repl(File)" -- "$$file"

clean:
	rm -rf build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache

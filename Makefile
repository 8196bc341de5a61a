# hdreprel: `make demo` and `make test` set everything up themselves (scripts/bootstrap.sh).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.bootstrapped
DOMAIN ?= taxi
SWIPL_TEST := swipl --on-error=status -g run_knowledge_tests -t halt tests/prolog/test_knowledge.pl

.PHONY: setup demo test test-prolog test-python lint bench repl wheel-test clean

$(STAMP): pyproject.toml scripts/bootstrap.sh
	VENV=$(VENV) bash scripts/bootstrap.sh
	touch $@

setup: $(STAMP)

demo: setup
	$(VENV)/bin/hdreprel plan taxi --passengers 3 --seed 0
	$(VENV)/bin/hdreprel abstraction taxi 'drop(p1)'
	$(VENV)/bin/hdreprel plan craftworld --task make_bread --seed 0
	$(VENV)/bin/hdreprel abstraction craftworld 'go_to(axe)'

# Both suites run; the target fails if either fails.
test: setup
	@status=0; \
	$(SWIPL_TEST) || status=1; \
	$(PY) -m pytest -q || status=1; \
	exit $$status

test-prolog: setup
	$(SWIPL_TEST)

test-python: setup
	$(PY) -m pytest -q

lint: setup
	$(VENV)/bin/ruff check hdreprel tests benchmarks
	$(VENV)/bin/mypy

bench: setup
	$(PY) benchmarks/bench_prolog.py
	$(PY) benchmarks/bench_envs.py

# A Prolog prompt with the planner, the reasoner and one domain loaded (DOMAIN=taxi|craftworld
# or a path to a domain file).
repl: setup
	@file=$(DOMAIN); case "$$file" in *.pl) ;; *) file=domains/$$file.pl ;; esac; \
	swipl -q -g "use_module(prolog/hdreprel), repl('$$file')"

clean:
	rm -rf build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache

# mjx-cdpr: `make test` and `make train` work on a fresh machine (they install first).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
PYTEST_ARGS ?=
TRAIN_ARGS ?=
EVAL_ARGS ?=
BENCH_ARGS ?=

.PHONY: install lint test train eval bench clean

install: $(STAMP)

# The CUDA build of JAX (the `cuda` extra) where `nvidia-smi -L` lists a GPU, else CPU JAX; EXTRAS=test
# chooses the CPU build on a GPU machine. (Shell builtins only, so a stand-in nvidia-smi can test it.)
EXTRAS ?= $(shell out=$$(nvidia-smi -L 2>/dev/null) && case "$$out" in (*GPU*) echo test,cuda ;; (*) echo test ;; esac || echo test)

$(STAMP): pyproject.toml
	@echo "[install] extras .[$(EXTRAS)] (test,cuda where nvidia-smi -L lists a GPU)"
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[$(EXTRAS)]'
	touch $(STAMP)

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# TEST_WORKERS pytest-xdist processes (0: one process), a fresh JAX compile cache for the run, shared by them; the
# order they take the test files in: tests/conftest.py (LONGEST_FILES_FIRST).
TEST_WORKERS ?= 2
test: install lint
	cache=$$(mktemp -d) && MJX_CDPR_TEST_JAX_CACHE=$$cache \
	XLA_FLAGS="$${XLA_FLAGS:---xla_force_host_platform_device_count=4}" $(PY) -m pytest -q --durations=15 \
	  -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder $(PYTEST_ARGS); status=$$?; rm -rf $$cache; exit $$status

train: install
	$(VENV)/bin/mjx-cdpr-train $(TRAIN_ARGS)

eval: install
	$(VENV)/bin/mjx-cdpr-eval $(EVAL_ARGS)

bench: install
	$(VENV)/bin/mjx-cdpr-bench $(BENCH_ARGS)

clean:
	rm -rf $(VENV) runs .pytest_cache

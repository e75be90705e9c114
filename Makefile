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

# scripts/install.sh: the CUDA build of JAX (extra `cuda`) when `nvidia-smi -L` lists a GPU, else CPU JAX.
$(STAMP): pyproject.toml scripts/install.sh
	PYTHON=$(PYTHON) VENV=$(VENV) sh scripts/install.sh
	touch $(STAMP)

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: install lint
	XLA_FLAGS="$${XLA_FLAGS:---xla_force_host_platform_device_count=4}" $(PY) -m pytest -q $(PYTEST_ARGS)

train: install
	$(VENV)/bin/mjx-cdpr-train $(TRAIN_ARGS)

eval: install
	$(VENV)/bin/mjx-cdpr-eval $(EVAL_ARGS)

bench: install
	$(VENV)/bin/mjx-cdpr-bench $(BENCH_ARGS)

clean:
	rm -rf $(VENV) runs .pytest_cache

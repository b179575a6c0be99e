# Set-up installs the pinned torch first, then the package with every extra. From PyPI, torch on Linux is the CUDA
# build (it runs on a CPU too); for the CPU-only build: make setup TORCH_INDEX=https://download.pytorch.org/whl/cpu
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH := torch==2.13.0
TORCH_INDEX ?=

.PHONY: setup demo test test-fast lint docs bench

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	@echo "set-up: creating the virtual environment $(VENV)"
	python3 -m venv $(VENV)
	@echo "set-up: installing $(TORCH)$(if $(TORCH_INDEX), from $(TORCH_INDEX)) (a few minutes; pip is quiet meanwhile)"
	$(PY) -m pip install --quiet $(TORCH)$(if $(TORCH_INDEX), --index-url $(TORCH_INDEX))
	@echo "set-up: installing the package with every extra and the test and docs tools (a few minutes more)"
	$(PY) -m pip install --quiet -e ".[all,test,docs]"
	@echo "set-up: done ($(VENV) is ready)"
	touch $@

demo: setup
	$(VENV)/bin/sb3-equivariant compare --algo ppo --env CartPole-v1 --seeds 6 --timesteps 30000 --eval-freq 1500 --eval-episodes 5 --jobs 2 --out results/demo

# one test process per core (pytest-xdist), each test file in one process, so that its module fixtures are made once
test: setup
	$(PY) -m pytest -q -n auto --dist loadfile

test-fast: setup
	$(PY) -m pytest -q -n auto --dist loadfile -m "not slow"

lint: setup
	$(VENV)/bin/ruff check sb3_equivariant tests examples benchmarks
	$(VENV)/bin/ruff format --check sb3_equivariant tests examples benchmarks
	$(VENV)/bin/mypy sb3_equivariant
	$(PY) .ci/complexity.py sb3_equivariant

# the documentation site, strict: any warning fails the build
docs: setup
	$(VENV)/bin/sphinx-build -W --keep-going -b html docs docs/_build/html

bench: setup
	$(PY) benchmarks/overhead.py

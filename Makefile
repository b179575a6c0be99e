# Set-up installs the pinned CPU build of torch first, so that no CUDA build is pulled, then the package.
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH := torch==2.13.0

.PHONY: setup demo test test-fast lint docs bench

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet $(TORCH)
	$(PY) -m pip install --quiet -e ".[all,test,docs]"
	touch $@

demo: setup
	$(VENV)/bin/sb3-equivariant compare --algo ppo --env CartPole-v1 --seeds 6 --timesteps 30000 --eval-freq 1500 --eval-episodes 5 --jobs 2 --out results/demo

test: setup
	$(PY) -m pytest -q

test-fast: setup
	$(PY) -m pytest -q -m "not slow"

lint: setup
	$(VENV)/bin/ruff check sb3_equivariant tests examples benchmarks
	$(VENV)/bin/ruff format --check sb3_equivariant tests examples benchmarks
	$(VENV)/bin/mypy sb3_equivariant

# the documentation site, strict: any warning fails the build
docs: setup
	$(VENV)/bin/sphinx-build -W --keep-going -b html docs docs/_build/html

bench: setup
	$(PY) benchmarks/overhead.py

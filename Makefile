# Set-up and everyday commands; `make run` and `make test` do all the set-up themselves.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
TORCH_VERSION   ?= 2.13.0
# Where torch's CPU-only wheel comes from when none is on the machine: pip's default index
# would bring a multi-GB CUDA build on Linux x86_64.  Only torch itself comes from here
# (--no-deps); its dependencies and everything else come from pip's configured index.
TORCH_CPU_INDEX ?= https://download.pytorch.org/whl/cpu

.PHONY: setup run test test-fast bench lint docs clean

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	@# torch first: a local CPU wheel if pip can see one (find-links / cache), else the CPU index.
	@if $(PY) -c "import torch" 2>/dev/null; then \
	  echo "torch already installed"; \
	elif $(PIP) download --no-index --no-deps -q -d $(VENV)/.wheels torch==$(TORCH_VERSION) >/dev/null 2>&1; then \
	  $(PIP) install -q torch==$(TORCH_VERSION); \
	else \
	  $(PIP) install -q --no-deps torch==$(TORCH_VERSION) --index-url $(TORCH_CPU_INDEX); \
	fi
	rm -rf $(VENV)/.wheels
	$(PIP) install -q -c constraints.txt -e ".[dev,cluster,rl]"
	@# The kernels once, now, so that no first command pauses a minute to compile them.
	$(PY) -m shepherd2d warmup
	touch $@

setup: $(VENV)/.installed

# The main job into runs/noise-0.6-seed-0, or, when an earlier run is there, into the next
# free runs/noise-0.6-seed-0-N: an earlier run is never replaced (evolve --overwrite does that).
RUN_OUT ?= runs/noise-0.6-seed-0
run: setup
	@mkdir -p $(dir $(RUN_OUT)); out=$(RUN_OUT); n=1; \
	while [ -e "$$out" ]; do n=$$((n + 1)); out=$(RUN_OUT)-$$n; done; \
	if [ "$$out" != "$(RUN_OUT)" ]; then echo "make run: $(RUN_OUT) holds an earlier run, kept; this one writes $$out"; fi; \
	$(PY) -m evolve --noise 0.6 --out "$$out"

test: setup
	$(PY) -m pytest -q

test-fast: setup
	$(PY) -m pytest -q -m "not slow"

bench: setup
	$(PY) -m shepherd2d bench

docs: setup  # the documentation site, into site/; a broken link or a page missing from the nav fails
	$(VENV)/bin/mkdocs build --strict --site-dir site

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest -q tests/test_layers.py  # the import-layer contract

clean:
	rm -rf $(VENV) build site *.egg-info .pytest_cache

# The two commands of the README: `make demo` and `make test`.
# Both create .venv when it is missing and install the package into it.
VENV ?= .venv
PYTHON ?= python3
TORCH_SPEC ?= torch==2.13.0
PY := $(VENV)/bin/python
STAMP := $(VENV)/.reinead-installed

# The timm backbones' tests in an environment of their own: timm needs torchvision, which has no
# build matching the CPU torch 2.13.0, so a torch 2.14.1 with its torchvision 0.29.1 (about 5.5 GB
# in the venv, on this machine's disk; a download elsewhere).
TIMM_VENV ?= .venv-timm
TIMM_TORCH_SPEC ?= torch==2.14.1 torchvision==0.29.1
TIMM_PY := $(TIMM_VENV)/bin/python
TIMM_STAMP := $(TIMM_VENV)/.reinead-installed

.PHONY: install demo test test-timm lint bench clean

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(VENV)/bin/reinead demo

test: install
	$(PY) -m pytest -q

$(TIMM_STAMP): pyproject.toml Makefile
	test -x $(TIMM_PY) || $(PYTHON) -m venv $(TIMM_VENV)
	$(TIMM_PY) -m pip install --quiet --upgrade pip
	$(TIMM_PY) -m pip install --quiet $(TIMM_TORCH_SPEC)
	$(TIMM_PY) -m pip install --quiet -e ".[dev,timm]"
	touch $(TIMM_STAMP)

test-timm: $(TIMM_STAMP)
	$(TIMM_PY) -m pytest -q tests/test_backbone.py

lint: install
	$(PY) -m ruff check src tests

bench: install
	$(VENV)/bin/reinead bench render

clean:
	rm -rf $(VENV) $(TIMM_VENV) reports build src/*.egg-info

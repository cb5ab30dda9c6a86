# The two commands of the README: `make demo` and `make test`.
# Both create .venv when it is missing and install the package into it.
VENV ?= .venv
PYTHON ?= python3
TORCH_SPEC ?= torch==2.13.0
PY := $(VENV)/bin/python
STAMP := $(VENV)/.reinead-installed

.PHONY: install demo test lint bench clean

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

lint: install
	$(PY) -m ruff check src tests

bench: install
	$(VENV)/bin/reinead bench render

clean:
	rm -rf $(VENV) reports build src/*.egg-info

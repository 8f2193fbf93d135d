# The README's Quick start: `make demo` (set up + run on the shipped data), `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
JOBS ?= 2  # pytest-xdist processes (the ROS and browser tests stay in one each: tests/conftest.py)
DOCS_STAMP := $(VENV)/.installed-docs

.PHONY: demo test test-fast bench lint docs clean

$(STAMP): pyproject.toml
	bash scripts/system-deps.sh
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,ros]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/dnbv serve

test: $(STAMP)
	bash scripts/browser-deps.sh
	bash scripts/ros1-deps.sh
	$(PY) -m pytest -n $(JOBS) --dist loadgroup

# The unit tests alone (the integration files of tests/conftest.py's SLOW_FILES left out): the edit loop.
test-fast: $(STAMP)
	$(PY) -m pytest -m "not slow" -n $(JOBS) --dist loadgroup

bench: $(STAMP)
	$(VENV)/bin/dnbv bench

# ruff (lint + format check) on the whole checkout, pyright (basic) on the packages; settings in pyproject.toml.
# The pyright wheel bundles pyright itself and runs it on the system's node (Debian nodejs): nothing is
# downloaded, and PYRIGHT_PYTHON_IGNORE_WARNINGS skips its "newer version on PyPI?" query.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports --no-cache  # planner's rooms: a lower one never imports a higher one
	@command -v node >/dev/null || { echo "lint: pyright needs node on PATH (apt-get install nodejs)" >&2; exit 1; }
	PYRIGHT_PYTHON_IGNORE_WARNINGS=1 $(VENV)/bin/pyright planner dnbv_viz

# The documentation site (docs/, mkdocs.yml) into site/, strict: a broken link, anchor or API path fails.
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install --quiet -e '.[test,docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis site

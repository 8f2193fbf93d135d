# The README's Quick start: `make demo` (set up + run on the shipped data), `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	bash scripts/system-deps.sh
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/dnbv serve

test: $(STAMP)
	bash scripts/browser-deps.sh
	$(PY) -m pytest

bench: $(STAMP)
	$(VENV)/bin/dnbv bench

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis

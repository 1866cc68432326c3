# The README's two commands. Both create .venv and install what they need themselves.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test venv system clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

system:
	@bash tools/system_deps.sh

demo: venv system
	$(VENV)/bin/impress demo -o build/demo

test: venv system
	$(VENV)/bin/ruff check pipeline tests tools
	$(PY) -m pytest -n auto --maxprocesses 4 --dist loadfile  # a file's tests share one process and its fixtures

clean:
	rm -rf build .pytest_cache

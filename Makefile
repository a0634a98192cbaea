# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
DEMO_OUT ?= runs/demo
DEMO_TASK ?= cube_in_box

.PHONY: demo test bench venv clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	bash tools/system_deps.sh
	$(VENV)/bin/drake-twin demo --task $(DEMO_TASK) --out $(DEMO_OUT)

test: $(STAMP)
	bash tools/system_deps.sh --with-browser
	$(PY) -m pytest -q -n auto tests

bench: $(STAMP)
	bash tools/system_deps.sh --with-browser
	$(PY) -m pytest -q -m slow tests benchmarks

clean:
	rm -rf $(VENV) runs .pytest_cache
